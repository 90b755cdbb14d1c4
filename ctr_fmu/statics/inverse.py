"""Inverse kinematics (seed Section IV, eq. 17): desired tip position + known tip force -> q_b, q_s.

The n shape rows plus ``r_tip(q) - r_d = 0`` are n + 3 equations in n + 2N unknowns. The shape rows
are kept satisfied (a warm-started forward solve at every iterate), and the base kinematics move
by damped, minimum-norm Gauss-Newton steps on the tip error,

    dq_b = W^-1 J^T (J W^-1 J^T + lam I)^-1 (r_d - r_tip),    J = d r_tip / d q_b along equilibria,

with ``J`` from implicit differentiation (``dq_s/dq_b = -A_s^-1 dR_s/dq_b``) and ``W`` weighting
rotations by a length scale, so that the step is the smallest motion of the bases. Steps are
clipped to the feasible set with a margin on every section length; a target that cannot be
reached is reported with the closest point found.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .._kernels.layout import check_gvs_robot
from ..errors import InvalidInputError, check_finite, check_solver_limits, check_vector
from ..model.robot import MIN_GUIDE_SECTION, Robot, section_lengths, validate_q_b
from .equilibrium import Equilibrium
from .forward import forward
from .solve import gravity_key, static_model
from .warmup import ensure_compiled

__all__ = ["POSITION_TOL", "ROTATION_LENGTH", "SECTION_MARGIN", "feasible_box", "inverse_kinematics",
           "relative_rotation_rows", "section_length_rows", "tip_position_jacobian"]

SECTION_MARGIN = 2e-3  # m: minimum length of S3 and S4, and of the guide parts S1 and S2
ROTATION_LENGTH = 0.05  # m: a base rotation of 1 rad weighs as a 50 mm insertion in the norm
POSITION_TOL = 1e-9  # m


def feasible_box(robot: Robot, q_b: np.ndarray, step: np.ndarray, margin: float) -> np.ndarray:
    """Largest ``t`` in [0, 1] such that ``q_b + t step`` keeps every section ``margin`` long."""
    g0 = section_lengths(robot, q_b) - margin  # constraints g(q) >= 0, linear in q
    dg = section_lengths(robot, q_b + step) - margin - g0
    t = 1.0
    for a, b in zip(g0, dg):
        if b < 0:
            t = min(t, max(0.0, a) / -b)
    return t


def inverse_kinematics(robot: Robot, target_position, tip_force=(0.0, 0.0, 0.0), *, guess=None,
                       frame: str = "local", variant: str = "energy", gravity=None, tol: float = POSITION_TOL,
                       max_iter: int = 60, margin: float = SECTION_MARGIN, max_time: float = 60.0,
                       hold_relative_rotations: bool = False) -> Equilibrium:
    """Base kinematics and shape that put the tip at ``target_position`` (m, spatial frame).

    ``guess``: the current :class:`Equilibrium` (the motion is the smallest from it) or base
    kinematics ``q_b``; default a mid-range insertion. ``converged`` is True when the tip is within
    ``tol`` of the target; otherwise the result is the closest reachable point found and its
    ``message`` says how far the target is. Iterations are bounded by ``max_iter`` and wall time by
    ``max_time`` (s, checked between iterations and handed to every forward solve).
    ``hold_relative_rotations``: keep every ``aj - a1`` at the guess's value (the tubes turn together;
    N + 1 inputs remain): a navigation that keeps the tubes' relative rotation, and with it the
    readings' sensitivity to the tip force, where it was.
    """
    check_gvs_robot(robot)
    ensure_compiled()  # before the clock (docs/discretisation.md section 6)
    t0 = time.perf_counter()
    check_solver_limits(tol, max_iter, max_time)
    if not check_finite("margin", margin) >= MIN_GUIDE_SECTION:
        raise InvalidInputError("margin", margin, f">= {MIN_GUIDE_SECTION:g} m (the shortest feasible guide section)")
    target = check_vector("target_position", target_position, 3)
    force = check_vector("tip_force", tip_force, 3)
    grav = np.zeros(3) if gravity is None else check_vector("gravity", gravity, 3)
    if isinstance(guess, Equilibrium):
        if guess.robot != robot:
            raise InvalidInputError("guess", "(an Equilibrium of another robot)", "a state of the same robot and discretisation")
        q_b = validate_q_b(robot, guess.q_b, name="guess.q_b")
        same_load = (guess.frame == frame and guess.variant == variant and np.array_equal(guess.gravity, grav)
                     and np.allclose(guess.tip_force, force))
        eq = guess if guess.converged and same_load else None
    elif guess is None:
        q_b = np.concatenate([robot.nominal_d, np.zeros(robot.n_tubes)])
        eq = None
    else:
        q_b = validate_q_b(robot, guess, name="guess")
        eq = None
    if np.any(section_lengths(robot, q_b) < margin * (1.0 - 1e-9)):
        raise InvalidInputError("guess", q_b.tolist(), f"base kinematics with every section at least {margin:g} m long")
    kw = dict(frame=frame, variant=variant, gravity=gravity)

    def left():
        return max(max_time - (time.perf_counter() - t0), 1e-3)

    if eq is None:
        eq = forward(robot, q_b, force, max_time=left(), **kw)
    if not eq.converged:
        return replace(eq, converged=False, message=f"forward solve failed at the start: {eq.message}")
    scale = np.concatenate([np.ones(robot.n_tubes), np.full(robot.n_tubes, ROTATION_LENGTH)])
    lam = 1e-6
    err = target - eq.tip_position
    iterations = 0
    timed_out = False
    for iterations in range(1, max_iter + 1):
        if np.linalg.norm(err) <= tol:
            return replace(eq, converged=True, message=f"target reached within {np.linalg.norm(err):.1e} m",
                           iterations=iterations - 1)
        if time.perf_counter() - t0 > max_time:
            timed_out = True
            break
        J = tip_position_jacobian(eq) * (1.0 / scale)  # columns in scaled base coordinates
        accepted = False
        for _ in range(10):
            step = _constrained_step(robot, eq.q_b, J, err, lam, scale, margin, hold_relative_rotations)
            t = feasible_box(robot, eq.q_b, step, margin)
            trial = forward(robot, eq.q_b + t * step, force, guess=eq, max_time=left(), **kw)
            if trial.converged and np.linalg.norm(target - trial.tip_position) < np.linalg.norm(err):
                accepted = True
                break
            lam = max(lam * 10.0, 1e-9)
        if not accepted:
            break
        eq, err = trial, target - trial.tip_position
        lam = max(lam / 10.0, 1e-12)
    dist = float(np.linalg.norm(err))
    reached = dist <= tol
    msg = (f"target reached within {dist:.1e} m" if reached else
           f"time limit of {max_time:g} s reached {dist * 1e3:.3f} mm from the target" if timed_out else
           f"target unreachable from here: the closest tip position found is {dist * 1e3:.3f} mm away "
           f"(within the feasible set, every section at least {margin * 1e3:g} mm long)")
    return replace(eq, converged=reached, message=msg, iterations=iterations)


def section_length_rows(robot: Robot) -> np.ndarray:
    """``d(section lengths)/d q_b`` (2N x 2N; the lengths are affine in q_b, model.robot.section_lengths)."""
    nb = 2 * robot.n_tubes
    zero = section_lengths(robot, np.zeros(nb))
    return np.column_stack([section_lengths(robot, np.eye(nb)[k]) - zero for k in range(nb)])


def relative_rotation_rows(n_tubes: int) -> np.ndarray:
    """``d(aj - a1)/d q_b`` for j = 2..N ((N - 1) x 2N)."""
    rows = np.zeros((n_tubes - 1, 2 * n_tubes))
    rows[:, n_tubes] = -1.0
    rows[np.arange(n_tubes - 1), n_tubes + 1 + np.arange(n_tubes - 1)] = 1.0
    return rows


def _constrained_step(robot, q_b, J, err, lam, scale, margin, hold_relative_rotations=False):
    """Damped minimum-norm step that slides along the feasibility bounds it would cross.

    Constraints at their margin whose step would violate them are made active (``c . dq = 0``) and
    the step is recomputed in their null space, until no active bound is violated; held relative
    rotations are active from the start.
    """
    bounds = section_length_rows(robot)
    nb = bounds.shape[0]
    held = relative_rotation_rows(robot.n_tubes) if hold_relative_rotations else np.zeros((0, nb))
    rows = np.vstack([bounds, held])
    active = list(range(nb, rows.shape[0]))
    for _ in range(nb + 1):
        if active:
            C = rows[active] / scale  # rows in scaled coordinates
            N = np.linalg.svd(C)[2][len(active):].T  # null-space basis of the active rows
        else:
            N = np.eye(nb)
        JN = J @ N
        dz = N @ (JN.T @ np.linalg.solve(JN @ JN.T + lam * np.eye(3), err))
        step = dz / scale
        g = section_lengths(robot, q_b) - margin
        blocked = [i for i in range(nb) if i not in active and g[i] <= 1e-9 and rows[i] @ step < 0]
        if not blocked:
            return step
        active += blocked
    return step


def tip_position_jacobian(eq: Equilibrium) -> np.ndarray:
    """``d r_tip / d q_b`` (3 x 2N) along the equilibrium manifold (implicit differentiation)."""
    model = static_model(eq.robot, eq.frame, eq.variant, gravity_key(eq.gravity if eq.gravity.any() else None))
    q = eq.q
    nb = model.n_act
    A = model.jacobian(q, eq.tip_force)  # (n + 2N) x (n + 2N)
    try:
        dqs = -np.linalg.solve(A[nb:, nb:], A[nb:, :nb])
    except np.linalg.LinAlgError:  # a mode of zero stiffness (a bifurcation): the minimum-norm tangent,
        dqs = -np.linalg.lstsq(A[nb:, nb:], A[nb:, :nb], rcond=None)[0]  # a search direction only
    J = model.evaluate(q, eq.tip_force).J_tip  # body Jacobian of the tip
    Jr = eq.tip_rotation @ J[3:, :]  # d r_tip / d q in the spatial frame
    return Jr[:, :nb] + Jr[:, nb:] @ dqs
