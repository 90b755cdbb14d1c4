"""The forward problem (seed Section III-A): base kinematics + tip force -> shape and base loads.

The n shape rows of ``K(q) - Q_e(q) = tau`` (seed eq. 13) are solved for ``q_s`` at the given
``q_b``; the four base rows then give ``tau_b`` (docs/model.md §6.1). Large loads are applied by automatic
load ramping: continuation in a load factor ``lam`` scaling the tip force and gravity, with a
secant predictor, warm start and step-size control (docs/model.md §6.5).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .._kernels.bases import evaluate as evaluate_basis
from .._kernels.layout import FP_C, FP_S, model_arrays, section_interval
from ..errors import check_solver_limits, check_vector
from ..model.robot import Robot, validate_q_b
from . import newton
from .equilibrium import Equilibrium
from .guide import relax_guide_torsion
from .quasistatic import track
from .solve import TOL, equilibrium_from, gravity_key, solve_shape, static_model, time_left

__all__ = ["MIN_RAMP_STEP", "SETTLED", "aligned", "forward", "unloaded_guess"]

MIN_RAMP_STEP = 1.0 / 4096
SETTLED = 1e-12  # relative change of the shape coordinates below which the guide's torsion is at its minimiser


def _fit(robot: Robot, block: int, X: np.ndarray, w: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of ``target(X)`` in block ``block``'s basis (L2 projection)."""
    a = model_arrays(robot)
    order = robot.discretisation.basis_order[a.block_sections[block]]
    phi = evaluate_basis(robot.discretisation.basis, X, a.fp[FP_C + block], a.fp[FP_S + block], order)[0]
    sw = np.sqrt(w)  # least squares on the weighted values, not the normal equations: the Gram matrix
    return np.linalg.lstsq(sw[:, None] * phi, sw * target, rcond=None)[0]  # of a high-order basis is singular


def unloaded_guess(robot: Robot, q_b: np.ndarray) -> np.ndarray:
    """Shape coordinates of the torsion-free unloaded state (docs/model.md §6.5): in each exterior
    section of backbone p the backbone bends with the stiffness-weighted precurvature of the tubes in
    it, ``sum_t EIt R_x(at - ap) kto / sum_t EIt`` (two tubes: ``(EI1 k1o + EI2 R_x(a2 - a1) k2o)/(EI1 +
    EI2)`` in S3, ``k2o`` in S4); torsions and relative twist rates are zero. Exact for planar linear
    precurvature.
    """
    a = model_arrays(robot)
    n = robot.n_tubes
    D, alpha = np.asarray(q_b[:n], dtype=float), np.asarray(q_b[n:], dtype=float)
    lengths = [t.length for t in robot.tubes]
    q_s = np.zeros(a.nq - a.n_act)
    gx, gw = np.polynomial.legendre.leggauss(12)
    first_block = {}
    for blk, sec in enumerate(a.block_sections):
        first_block.setdefault(sec, blk)
    for sec in range(n, 2 * n):
        p = sec - n  # the backbone, 0-based
        start, end = section_interval(n, sec, lengths, D)
        x = 0.5 * (end - start) * (gx + 1.0) + start  # spatial arc length from the orifice
        w = 0.5 * (end - start) * gw
        stiff = [robot.tubes[t].bending_stiffness for t in range(p, n)]
        kb = np.zeros((x.size, 2))
        for t, EI in zip(range(p, n), stiff):
            k = robot.tubes[t].precurvature.vector(x + D[t])
            c, s = np.cos(alpha[t] - alpha[p]), np.sin(alpha[t] - alpha[p])
            kb += EI * np.stack([c * k[:, 0] - s * k[:, 1], s * k[:, 0] + c * k[:, 1]], axis=1)
        kb /= sum(stiff)
        block = first_block[sec]
        sl = a.block_slices[block]
        m = (sl.stop - sl.start) // 3
        for mode in (1, 2):
            lo = sl.start - a.n_act + mode * m
            q_s[lo:lo + m] = _fit(robot, block, x + D[p], w, kb[:, mode - 1])
    return q_s


def _guess_vector(robot: Robot, guess, n: int):
    """(q_s, shape Jacobian or None) from an Equilibrium, an array, or None."""
    if guess is None:
        return None, None
    if isinstance(guess, Equilibrium):
        if not (guess.robot is robot or guess.robot == robot):  # identity first: this runs in every warm step
            return None, None
        return np.array(guess.q_s, dtype=float), guess.shape_jacobian
    g = check_vector("guess", guess, n)
    return g, None


def forward(robot: Robot, q_b, tip_force, *, frame: str = "local", variant: str = "energy", guess=None,
            gravity=None, tol: float = TOL, max_iter: int = 50, max_time: float = 30.0) -> Equilibrium:
    """Solve the forward problem (SI units: m, rad, N; ``gravity`` in m/s^2, spatial frame).

    ``guess`` may be a previous :class:`Equilibrium` (warm start, reusing its Jacobian) or a
    vector of shape coordinates. Without a guess, or if the warm start fails, the load is ramped
    from the unloaded state; if Newton cannot find a stable one from :func:`unloaded_guess`, it is
    reached by rotating the bases from their torsion-free alignment (:func:`aligned`). The result
    has ``converged=False`` and its residual if no solution within ``tol`` was found (or none within
    ``max_time`` s, which bounds the whole call, ramp included); then
    ``load_factor`` says how much of the load the ramp carried in equilibrium and ``last_good``
    is that equilibrium (:class:`Equilibrium`).
    """
    q_b = validate_q_b(robot, q_b)
    force = check_vector("tip_force", tip_force, 3)
    check_solver_limits(tol, max_iter, max_time)
    model = static_model(robot, frame, variant, gravity_key(gravity))
    nb = model.n_act
    n = model.nq - nb
    cols = model.shape_cols
    total = {"it": 0}
    deadline = time.perf_counter() + max_time  # for the whole call: every solve gets what is left

    def attempt(lam, x0, B, at=q_b):
        r = solve_shape(model, at, force, x0, B, load_scale=lam, tol=tol, max_iter=max_iter, max_time=time_left(deadline),
                        time_limit=max_time)
        total["it"] += r.iterations
        return r

    def exact_jacobian(lam, x, at=q_b):
        return model.jacobian(np.concatenate([at, x]), force, cols, lam)[nb:, :]

    x0, B = _guess_vector(robot, guess, n)
    result = None
    if x0 is not None:
        if B is not None:  # the guess's Jacobian, with its grid moved to q_b's insertions
            B = model.moved_grid_jacobian(B, guess.q_b, q_b)
        result = attempt(1.0, x0, B)
    if result is not None and result.converged:
        return equilibrium_from(model, q_b, force, result, total["it"])
    def rotate(start):  # the unloaded state reached from the alignment ``start``, by continuation
        unloaded = static_model(robot, frame, variant, None)
        at_start = forward(robot, start, np.zeros(3), frame=frame, variant=variant, tol=tol, max_time=time_left(deadline))
        return track(unloaded, np.array([start, q_b]), np.zeros((2, 3)), at_start, tol=tol, max_iter=max_iter,
                     max_time=time_left(deadline), time_limit=max_time)

    result, lam, good = _unloaded_state(robot, q_b, attempt, exact_jacobian, rotate), 0.0, None
    if result.converged:
        result, lam, good = _ramp(attempt, result, exact_jacobian)
    if result.converged:
        result = _settled_guide(robot, q_b, result, attempt)
    eq = equilibrium_from(model, q_b, force, result, total["it"])
    if result.converged:
        return eq
    last_good = None
    if good is not None:
        last_good = equilibrium_from(model, q_b, force, good, total["it"], load_factor=lam)
        eq = replace(eq, message=eq.message + f"; last_good holds the equilibrium at {100 * lam:.1f} % of the load")
    return replace(eq, load_factor=lam, last_good=last_good)


def _unloaded_state(robot: Robot, q_b, attempt, exact_jacobian, rotate) -> newton.NewtonResult:
    """The unloaded equilibrium: Newton from :func:`unloaded_guess`; if that fails, or (bases not
    aligned) converges to an unstable state (e.g. near the planar state of opposed precurvatures),
    the branch reached by ``rotate(start)``: following the base rotation quasi-statically from the
    alignment ``start`` (:func:`aligned`) to ``q_b``. Unloaded, the shape rows of both variants
    are the gradient of the elastic energy, so their Jacobian is its Hessian."""
    r = attempt(0.0, unloaded_guess(robot, q_b), None)
    start = aligned(robot, q_b)
    at_alignment = bool(np.all(np.abs(start - q_b) < 1e-12))  # the guess is exact there
    if r.converged and not at_alignment:
        r.jacobian = exact_jacobian(0.0, r.x)  # exact at the solution: also the ramp's best start
        stable = not _unstable(r.jacobian)
    else:
        stable = r.converged
    if at_alignment or stable:
        if not r.converged:
            r.message = "unloaded state: " + r.message
        return r
    path = rotate(start)
    if path.completed:
        return attempt(0.0, path.equilibria[-1].q_s, None)
    if r.converged:
        r.message = f"converged to an unstable unloaded state (rotating the bases from their alignment: {path.message})"
        return r
    r.message = f"unloaded state: {r.message}; rotating the bases from their torsion-free alignment: {path.message}"
    return r


def _settled_guide(robot: Robot, q_b, result, attempt) -> newton.NewtonResult:
    """The converged end of a continuation with the guide's torsion at its exact minimiser
    (:func:`~ctr_fmu.statics.guide.relax_guide_torsion`), the drift of ill-conditioned guide blocks
    removed; a Newton solve from there settles the rest. ``result`` itself where the minimiser is
    already there (to ``SETTLED`` relative: a well-conditioned guide) or the solve does not converge."""
    x = relax_guide_torsion(robot, np.concatenate([q_b, result.x]))[len(q_b):]
    if np.abs(x - result.x).max() <= SETTLED * (1.0 + np.abs(result.x).max()):
        return result
    settled = attempt(1.0, x, result.jacobian)
    return settled if settled.converged else result


def _unstable(H: np.ndarray) -> bool:
    """``True`` if the symmetric part of the Hessian ``H`` is not positive (semi)definite: a
    non-positive diagonal entry, or a negative eigenvalue of the Jacobi-scaled matrix."""
    d = np.diag(H)
    if np.any(d <= 0.0):
        return True
    s = 1.0 / np.sqrt(d)
    return bool(np.linalg.eigvalsh(0.5 * (H + H.T) * s[:, None] * s[None, :])[0] < -1e-8)


def aligned(robot: Robot, q_b: np.ndarray) -> np.ndarray:
    """``q_b`` with each inner tube's rotation ``aj`` (j >= 2) moved to the torsion-free relative
    rotation nearest to ``aj - a1``: ``aj - a1 = phi1 - phij + 2 pi k`` (``phi`` the precurvature
    planes), where the bending planes coincide and :func:`unloaded_guess` is the exact unloaded state.
    Rotating the bases from there the shortest way (at most pi) stays on the branch that is stable at
    the alignment."""
    n = robot.n_tubes
    out = np.array(q_b, dtype=float)
    for j in range(1, n):
        a0 = robot.outer.precurvature.plane_angle - robot.tubes[j].precurvature.plane_angle
        d = q_b[n + j] - q_b[n] - a0
        out[n + j] -= d - 2.0 * np.pi * np.round(d / (2.0 * np.pi))
    return out


def _ramp(attempt, start, exact_jacobian):
    """Continuation in the load factor ``lam`` from 0 to 1 with secant predictor and step control;
    ``attempt(lam, x0, B)`` solves at ``lam``, ``start`` is the converged unloaded solution.

    Returns ``(result, lam, good)``: the last attempt, the factor reached and the Newton result
    converged there.
    """
    r = good = start
    lam = 0.0
    lam_prev, x_prev = None, None
    step = 1.0
    while lam < 1.0:
        target = min(1.0, lam + step)
        x = good.x
        x0 = x if lam_prev is None else x + (target - lam) / (lam - lam_prev) * (x - x_prev)
        r = attempt(target, x0, good.jacobian)
        if r.converged:
            lam_prev, x_prev = lam, x
            lam, good = target, r
            if r.iterations <= 6:
                step = min(2.0 * step, 1.0)
        else:
            step *= 0.25
            if step < MIN_RAMP_STEP:
                sv = np.linalg.svd(exact_jacobian(lam, x), compute_uv=False)
                r.message = (f"converged up to {100 * lam:.1f} % of the load (load factor {lam:.4f}), then the "
                             f"continuation stalled ({r.message}); the shape Jacobian there has condition number "
                             f"{sv[0] / sv[-1]:.3g}, growing near a limit point or bifurcation of the equilibrium path")
                return r, lam, good
    return r, lam, good


