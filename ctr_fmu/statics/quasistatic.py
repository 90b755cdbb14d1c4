"""Quasi-static path following: a sequence of base kinematics (and tip forces) tracked along one
equilibrium branch, with snap, feasibility and solver-failure detection.

The path is piecewise linear in the path parameter ``s`` (point ``k`` at ``s = k``):
``q_b(s) = (1 - t) q_b[k] + t q_b[k+1]``, ``t = s - k``, and the tip force likewise. Each
substep ``s -> s + h`` starts from the tangent predictor of the branch,

    x_pred = x + h dx/ds,   H dx/ds = -(dR_s/dq_b dq_b/ds + dR_s/dF dF/ds),

where ``H = dR_s/dq_s`` is the exact shape Jacobian (computed at every accepted state anyway, for
the stiffness check of :mod:`ctr_fmu.stiffness`), then corrects it by Newton's method. A substep
is accepted when Newton converges, the correction is small against the predicted change
(``|x - x_pred|_M <= max_correction |x_pred - x_prev|_M``, ``M`` the material stiffness), and
``sign(det H)`` did not flip (no fold or bifurcation crossed). Otherwise the step is halved. A
substep shorter than ``min_substep`` ends the path:

* ``"snap"``: the branch ends at a fold (the solution jumps to another branch, ``det H`` flips,
  or Newton fails while the stiffness ratio has fallen below ``FOLD_RATIO``); the fold's
  parameter is estimated from the last two states by ``ratio^2`` falling linearly to zero;
* ``"solver failure"``: Newton fails on a branch that is not near a fold;
* ``"infeasible"``: the next state leaves the feasible set or has a section shorter than
  ``min_section`` (the message names the field and its valid range).

The path also ends, as a ``"solver failure"`` naming the limit, when its time is up: ``max_time``
bounds the whole call (every Newton solve gets what is left, and no substep starts after the
deadline).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidInputError, check_vector
from ..model.robot import MIN_GUIDE_SECTION, check_sections
from .equilibrium import Equilibrium
from .solve import TOL, equilibrium_from, solve_shape, time_left
from .stiffness import Stiffness, insertions, material_stiffness, stiffness

__all__ = ["FOLD_RATIO", "PathResult", "SNAP_PUSH", "path_arrays", "track"]

FOLD_RATIO = 0.1  # singular_ratio below which a Newton failure is read as the end of the branch
SNAP_PUSH = (0.3, 1.0, 3.0, 10.0)  # pushes along the softest mode tried to find the state past a fold


@dataclass
class PathResult:
    """What :func:`~ctr_fmu.statics.follow.follow` found along the path.

    ``equilibria[k]``, ``stiffness[k]``, ``converged[k]`` and ``residual_norms[k]`` belong to path
    point ``k`` for every point reached; ``stopped_at`` is the first point not reached (``None``
    if the path was completed). ``last_good`` is the last accepted state, at path parameter
    ``last_good_parameter`` (it may lie between two points). For a snap, ``fold_parameter`` is the
    estimated parameter of the fold and ``after_snap`` an equilibrium found just past it, if any
    (stable for conservative loads, where it is the state the robot snaps to; under a follower
    load only the dynamics can tell where the robot goes).
    """

    equilibria: list[Equilibrium]
    stiffness: list[Stiffness]
    completed: bool
    reason: str
    message: str
    stopped_at: int | None
    last_good: Equilibrium | None
    last_good_parameter: float
    fold_parameter: float | None = None
    after_snap: Equilibrium | None = None
    error: InvalidInputError | None = field(default=None, repr=False)

    @property
    def converged(self) -> np.ndarray:
        return np.array([e.converged for e in self.equilibria], dtype=bool)

    @property
    def residual_norms(self) -> np.ndarray:
        return np.array([e.residual_norm for e in self.equilibria])


def path_arrays(q_b_path, tip_force, n_tubes: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The path ((K, 2N), m and rad) and one tip force (N) per point, checked."""
    path = np.asarray(q_b_path, dtype=float)
    nb = 2 * n_tubes
    if path.ndim != 2 or path.shape[1] != nb or path.shape[0] < 1:
        names = ", ".join([f"D{j + 1} m" for j in range(n_tubes)] + [f"a{j + 1} rad" for j in range(n_tubes)])
        raise InvalidInputError("q_b_path", np.shape(q_b_path), f"a (K, {nb}) array of [{names}]")
    for k in range(path.shape[0]):
        check_vector(f"q_b_path[{k}]", path[k], nb)
    forces = np.asarray(tip_force, dtype=float)
    if forces.shape == (3,):
        forces = np.tile(forces, (path.shape[0], 1))
    if forces.shape != (path.shape[0], 3):
        raise InvalidInputError("tip_force", np.shape(tip_force), f"shape (3,) or ({path.shape[0]}, 3)")
    for k in range(path.shape[0]):
        check_vector(f"tip_force[{k}]", forces[k], 3)
    return path, forces


def track(model, path: np.ndarray, forces: np.ndarray, start: Equilibrium, *,
          min_section: float = MIN_GUIDE_SECTION, min_substep: float = 1.0 / 1024, max_correction: float = 0.5,
          tol: float = TOL, max_iter: int = 30, max_time: float = 30.0, time_limit: float | None = None) -> PathResult:
    """Continue the equilibrium ``start`` (at ``path[0]`` under ``forces[0]``) along the rest of the
    path by continuation (module docstring), on the static model ``model``. Returns a
    :class:`PathResult`; the path stops at the first snap, infeasible state or solver failure, or
    when ``max_time`` (s, for the whole call) is up; ``time_limit`` is the limit its message then
    names (default ``max_time``; a caller's own limit, when it hands on the time it has left)."""
    deadline = time.perf_counter() + max_time
    limit = max_time if time_limit is None else time_limit

    robot = model.robot
    scale = robot.stiffness_scale
    n_pts = path.shape[0]

    def at(s):  # q_b, force and their derivatives d/ds at path parameter s (N > 1)
        k = min(int(np.floor(s)), n_pts - 2)
        t = s - k
        return ((1 - t) * path[k] + t * path[k + 1], (1 - t) * forces[k] + t * forces[k + 1],
                path[k + 1] - path[k], forces[k + 1] - forces[k])

    def done(reason, message, stopped_at, error=None, fold=None, after=None):
        return PathResult(eqs, stiffs, reason == "completed", reason, message, stopped_at,
                          cur, s, fold, after, error)

    eqs, stiffs, cur, s = [], [], None, 0.0
    if not start.converged:
        return done("solver failure", f"no equilibrium at the first point: {start.message}", 0)
    cur, cur_jac = start, _full_jacobian(model, start)
    nb = model.n_act
    cur_st = stiffness(cur, cur_jac[nb:, nb:])
    eqs.append(cur)
    stiffs.append(cur_st)
    prev_ratio = None  # (s, singular_ratio) of the state before cur
    h = 1.0
    for k in range(1, n_pts):
        while s < k:
            if time.perf_counter() > deadline:
                return done("solver failure", f"time limit of {limit:g} s reached at path parameter {s:.6g} "
                            f"(between points {k - 1} and {k})", k)
            t = min(float(k), s + h)
            _, _, dq_b, dF = at(s)
            q_t, F_t, _, _ = at(t)
            try:
                check_sections(robot, q_t, min_section, f"q_b_path at parameter {t:.6g}")
            except InvalidInputError as e:
                if h > 2 * min_substep:  # approach the bound before stopping
                    h *= 0.5
                    continue
                return done("infeasible", f"stopped before leaving the feasible set: {e}", k, e)
            x_pred = cur.q_s + (t - s) * _tangent(model, cur, cur_jac, dq_b, dF)
            # the previous point's shape Jacobian, its grid moved to q_t's insertions (docs/model.md §6.7)
            start_jac = model.moved_grid_jacobian(cur_jac[nb:, nb:], cur.q_b, q_t)
            r = solve_shape(model, q_t, F_t, x_pred, start_jac, tol=tol, max_iter=max_iter, max_time=time_left(deadline),
                            time_limit=limit)
            trial = trial_jac = trial_st = None
            verdict = "newton failed"
            if r.converged:
                trial = equilibrium_from(model, q_t, F_t, r, r.iterations)
                trial_jac = _full_jacobian(model, trial)
                trial_st = stiffness(trial, trial_jac[nb:, nb:])
                M = material_stiffness(robot, insertions(q_t))
                predicted = _m_norm(M, x_pred - cur.q_s, scale)
                correction = _m_norm(M, trial.q_s - x_pred, scale)
                if trial_st.determinant_sign != cur_st.determinant_sign:
                    verdict = "fold crossed"
                elif correction > max_correction * predicted + 1e-8:
                    verdict = "jump"
                else:
                    verdict = "ok"
            if verdict == "ok":
                prev_ratio = (s, cur_st.singular_ratio)
                s, cur, cur_jac, cur_st = t, trial, trial_jac, trial_st
                if r.iterations <= 4:
                    h = min(2.0 * h, 1.0)
                continue
            h *= 0.5
            if h >= min_substep:
                continue
            fold = _fold_estimate(prev_ratio, (s, cur_st.singular_ratio))
            near_fold = cur_st.singular_ratio < FOLD_RATIO or verdict in ("jump", "fold crossed")
            if not near_fold:
                return done("solver failure", f"Newton failed at path parameter {t:.6g} (between points {k - 1} "
                            f"and {k}) with residual {r.norm:.3g} ({r.message}); the branch is not near a fold "
                            f"(stiffness ratio {cur_st.singular_ratio:.3g})", k)
            after = _after_snap(model, cur, cur_st, q_t, F_t, scale, tol, max_iter, deadline, limit)
            where = "" if fold is None else f", fold estimated at path parameter {fold:.6g}"
            jumped = ("" if after is None else f"; after_snap holds an equilibrium past the fold (the tip moves by "
                      f"{1e3 * np.linalg.norm(after.tip_position - cur.tip_position):.3g} mm)")
            return done("snap", f"the equilibrium branch ends at a fold between path parameters {s:.6g} and "
                        f"{t:.6g} (points {k - 1} and {k}{where}): {verdict}; stiffness ratio of the last good "
                        f"state {cur_st.singular_ratio:.3g}{jumped}", k, fold=fold, after=after)
        eqs.append(cur)
        stiffs.append(cur_st)
    return done("completed", f"followed all {n_pts} points", None)


def _after_snap(model, cur, cur_st, q_b, F, scale, tol, max_iter, deadline, limit):
    """The equilibrium past the fold: Newton from the last good state pushed along its softest
    mode by ``delta`` (``M``-norm, rad) of either sign; the first one found that is not soft.
    ``deadline`` is the path's (a ``time.perf_counter()`` reading), ``limit`` the limit a timeout names."""
    for delta in SNAP_PUSH:
        for sign in (1.0, -1.0):
            x0 = cur.q_s + sign * delta * np.sqrt(scale) * cur_st.mode
            r = solve_shape(model, q_b, F, x0, None, tol=tol, max_iter=max_iter, max_time=time_left(deadline), time_limit=limit)
            if r.converged:
                eq = equilibrium_from(model, q_b, F, r, r.iterations)
                st = stiffness(eq)
                if st.singular_ratio > FOLD_RATIO and st.stable is not False:
                    return eq
    return None


def _full_jacobian(model, eq):
    return model.jacobian(eq.q, eq.tip_force)


def _tangent(model, eq, jac, dq_b, dF):
    """``dq_s/ds`` of the branch: ``-H^-1 (dR_s/dq_b dq_b/ds + dR_s/dF dF/ds)``."""
    ev = model.evaluate(eq.q, eq.tip_force)
    nb = model.n_act
    rhs = jac[nb:, :nb] @ dq_b + model.force_jacobian(ev)[nb:] @ dF
    try:
        return -np.linalg.solve(jac[nb:, nb:], rhs)
    except np.linalg.LinAlgError:
        return np.zeros_like(eq.q_s)


def _m_norm(M, dx, scale):
    return float(np.sqrt(max(dx @ M @ dx, 0.0) / scale))


def _fold_estimate(a, b):
    """Parameter where ``ratio^2``, linear through the two ``(s, ratio)`` points, reaches zero."""
    if a is None:
        return None
    (s0, r0), (s1, r1) = a, b
    slope = (r1**2 - r0**2) / (s1 - s0)
    if slope >= 0.0:
        return None
    return s1 - r1**2 / slope
