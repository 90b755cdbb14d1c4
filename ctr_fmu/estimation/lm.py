"""``method="lm"``: constrained Gauss-Newton / Levenberg-Marquardt on (q_s, F) (seed eq. 16,
docs/estimation.md): the shape rows are held exactly, the 2N readings fitted in weighted least
squares; a fast warm tracking step and the safeguarded solver."""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgetrf as _getrf

from .._kernels.residual import Evaluation
from .._kernels.warm import SETTLED, STOPPED, track_readings
from ..statics.solve import solve_shape
from .readings import linearise, measured, reading_rows, reading_target, signs
from .result import FitResult

__all__ = ["CARRIED_ITERATIONS", "CARRIED_RATIO", "COARSE_STEP", "EXACT_MISFIT", "INITIAL_FORCE_STEP",
           "MAX_FORCE_STEP", "NEAR_STEP", "RESTORE_TOL", "NOISE_STEP", "STEP_TOL", "TRACK_ITERATIONS", "solve_lm",
           "track_lm"]

INITIAL_FORCE_STEP = 0.5  # N: trust radius of the force update, doubled after each success
MAX_FORCE_STEP = 2.0  # N
TRACK_ITERATIONS = 8  # iterations of the unsafeguarded warm tracking step
# A tracking step from a carried (Broyden-updated) Jacobian gives up, for the exact one, when a force
# step is not below this fraction of the one before: on the Table I trajectory of docs/benchmarks.md
# ("Real time", order 3) a carried Jacobian then converges in 4-6 iterations or is refreshed after
# 2-3 (8 % of steps); at 0.5 or without the test the slow steps ran on to 7 or 8 iterations.
CARRIED_RATIO = 0.25
CARRIED_ITERATIONS = 6  # and it has this many iterations (99 % of those steps converge within them)
STEP_TOL = 1e-10  # relative size of the last force step at convergence
NOISE_STEP = 1e-3  # or, in the warm tracking step, this fraction of the best-determined force direction's std
COARSE_STEP = 0.1  # the same fraction for the approach from an approximate Jacobian, before the exact one polishes
EXACT_MISFIT = 1e-3  # weighted misfit above which an approximate Jacobian's sensitivity would bias the estimate
RESTORE_TOL = 1e-3  # restoration tolerance near the optimum, relative to the forward tolerance
NEAR_STEP = 1e-5  # relative force step below which the iterate counts as near the optimum


def track_lm(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter: int = TRACK_ITERATIONS,
             max_time: float = float("inf"), max_ratio: float = float("inf"),
             noise_step: float = NOISE_STEP) -> FitResult:
    """Warm tracking step: undamped constrained Gauss-Newton with Broyden updates and no
    projection, for a state close to the last solution. Converged only if it converges
    monotonically within ``max_iter`` iterations and ``max_time`` s, each force step below
    ``max_ratio`` times the one before (:func:`~ctr_fmu._kernels.warm.track_readings`); otherwise
    the caller goes on with a better Jacobian or the safeguarded solver, which reports a time
    limit. A converged result carries the evaluation at its state (without the tip Jacobian), so
    that the caller need not evaluate there again; ``iterations`` counts the residuals evaluated
    after the first, spent whether it converged or not.

    The iteration is compiled whole (:func:`ctr_fmu._kernels.warm.track_readings`): per iteration
    one residual with ``dR/dF`` (three backward sweeps), the constrained step on one factorisation
    of the shape rows of ``A`` (Broyden's update in product form) and the update of ``A``.
    """
    t0 = time.perf_counter()
    nb = model.n_act
    weights = signs(len(sigma) // 2) / sigma  # the diagonal of reading_rows("lm", sigma)
    target = reading_target("lm", tau_b, sigma)  # m = weights * R_b - target (readings.measured)
    rcond = _EPS * max(A.shape[0] - A.shape[1], 3)  # numpy.linalg.lstsq's rcond=None
    A = np.array(A, dtype=float, order="C")  # updated in place below: never the caller's array
    lu, piv, info = _getrf(A[nb:])
    if info != 0:
        return FitResult(q_s, F, A, False, np.inf, 0, "singular shape Jacobian")
    q = np.concatenate([q_b, q_s])
    F = np.array(F, dtype=float)
    a = model.arrays
    R, frames, traj, ws = model.buffers
    B = np.empty((model.nq, 3))
    try:
        status, it, energy = track_readings(q, F, A, lu, piv, weights, target, rcond, model.robot.stiffness_scale, tol,
                                            STEP_TOL, noise_step, EXACT_MISFIT, max_iter, max_ratio, model.spatial,
                                            model.gravity, model.variant_energy, a.ip, a.fp, R, frames, traj, B, ws)
    except np.linalg.LinAlgError:
        return FitResult(q_s, F, A, False, np.inf, 0, "the SVD of the step did not converge")
    if status == STOPPED or time.perf_counter() - t0 > max_time:
        return FitResult(q[nb:], F, A, False, np.inf, int(it), "no monotone convergence of the tracking iteration")
    ev = Evaluation(R.copy(), float(energy), frames[-1].copy(), None, frames.copy())
    m = weights * ev.R[:nb] - target
    settled = status == SETTLED
    return FitResult(q[nb:], F, A, True, _norm(m), int(it), "converged to the noise floor" if settled else "converged",
                     ev, settled)


def _norm(x: np.ndarray) -> float:
    """``numpy.linalg.norm`` of a real vector (the same ``sqrt(x . x)``), without its overhead."""
    return math.sqrt(float(x @ x))


_EPS = float(np.finfo(float).eps)


def solve_lm(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time, time_limit=None,
             method: str = "lm") -> FitResult:
    """Constrained Gauss-Newton / Levenberg-Marquardt on (q_s, F) (module docstring).

    Every trial point is first restored onto the equilibrium manifold (a few Newton corrections of
    the shape rows at fixed F with the current factorised ``A_s``) and judged by its reading misfit
    alone, so the iteration converges to the constrained least-squares optimum. ``method`` chooses
    the readings fitted: the 2N of "lm", or the N + 1 summed ones of "summed"
    (:func:`~ctr_fmu.estimation.readings.measured`).
    """
    t0 = time.perf_counter()
    EI = model.robot.stiffness_scale
    meas = measured(method, tau_b, sigma)
    P = reading_rows(method, sigma)
    nb = model.n_act

    def restore(q_s, F, lu, tight):
        """Project (q_s, F) onto the equilibrium manifold: chord steps, else quasi-Newton steps.

        Returns the projected shape, its evaluation (with the tip Jacobian) and the misfit. The
        chord steps use the current point's factorisation; where it is too far from the trial point
        they can diverge, and Newton's method then restarts from the trial point (not from the
        diverged iterate, whose residual can overflow); after six contracting chord steps it goes on
        from the last one."""
        start, previous = q_s, np.inf
        for _ in range(6):
            R = model.residual(np.concatenate([q_b, q_s]), F)
            norm = np.linalg.norm(R[nb:]) / EI if np.isfinite(R).all() else np.inf
            if norm <= tight:
                break
            if not norm < previous:  # not contracting
                q_s = start
                break
            previous = norm
            q_s = q_s - scipy.linalg.lu_solve(lu, R[nb:])
        if norm > tight:
            r = solve_shape(model, q_b, F, q_s, A_shape[0], tol=tight, max_iter=30)
            if not r.converged:
                return q_s, None, np.inf
            q_s = r.x
        ev = model.evaluate(np.concatenate([q_b, q_s]), F)
        m = meas(ev.R[:nb])
        return q_s, ev, float(m @ m)

    ev = model.evaluate(np.concatenate([q_b, q_s]), F)
    m = meas(ev.R[:nb])
    phi = float(m @ m) if np.linalg.norm(ev.R[nb:]) / EI <= tol else np.inf
    B = model.force_jacobian(ev)
    exact = False
    mu = 1e-6
    radius = INITIAL_FORCE_STEP
    A_shape = [None]  # the current shape Jacobian, shared with restore()
    tight_here = False  # whether the current point was projected with the tight tolerance
    for it in range(1, max_iter + 1):
        if time.perf_counter() - t0 > max_time:
            limit = max_time if time_limit is None else time_limit  # the caller's whole budget, if it passed one
            return FitResult(q_s, F, A, False, float(np.linalg.norm(m)), it - 1, f"time limit of {limit:g} s reached")
        if A is None:
            A = model.jacobian(np.concatenate([q_b, q_s]), F, model.shape_cols)
            exact = True
            tight_here = False
        A_shape[0] = A[nb:]
        try:
            lu = scipy.linalg.lu_factor(A[nb:], check_finite=True)
        except (ValueError, np.linalg.LinAlgError):
            return FitResult(q_s, F, A, False, float(np.linalg.norm(m)), it, "singular or non-finite shape Jacobian")
        u, V, G, Pu = linearise(lambda X: scipy.linalg.lu_solve(lu, X), A, B, ev.R, P)
        m0 = m + Pu
        H = G.T @ G
        g = G.T @ m0
        shape_ok = np.linalg.norm(ev.R[nb:]) / EI <= tol
        dF_gn = np.linalg.lstsq(G, -m0, rcond=None)[0]
        if shape_ok and np.linalg.norm(dF_gn) <= STEP_TOL * (1.0 + np.linalg.norm(F)):
            return FitResult(q_s, F, A, True, float(np.linalg.norm(m)), it - 1, "converged")
        accepted = False
        for _ in range(12):
            dF = -np.linalg.solve(H + mu * np.diag(np.diag(H) + 1e-30), g)
            if np.linalg.norm(dF) > radius:  # trust region: stay in the basin of the current state
                dF *= radius / np.linalg.norm(dF)
            # far from the optimum the forward tolerance suffices; near it a tighter projection keeps
            # the misfit smooth enough to compare round-off-level improvements
            near = np.linalg.norm(dF) <= NEAR_STEP * (1.0 + np.linalg.norm(F))
            q_n, ev_n, phi_n = restore(q_s + u + V @ dF, F + dF, lu, RESTORE_TOL * tol if near else tol)
            if np.isfinite(phi_n) and phi_n <= phi * (1.0 + 1e-12) + 1e-28:
                accepted = True
                break
            if not exact:
                break
            mu *= 10.0
            radius *= 0.5
        if not accepted and exact and not tight_here:
            # the current point may sit only loosely on the manifold (it came from a loose
            # projection): its misfit is then biased low; project it tightly and try again
            q_r, ev_r, phi_r = restore(q_s, F, lu, RESTORE_TOL * tol)
            if ev_r is None or not np.isfinite(phi_r):
                return FitResult(q_s, F, A, False, float(np.linalg.norm(m)), it, "tight projection onto the equilibria failed")
            q_s, ev, phi = q_r, ev_r, phi_r
            m = meas(ev.R[:nb])
            B = model.force_jacobian(ev)
            tight_here = True
            continue
        if not accepted:
            if exact:
                # at the optimum the misfit only moves by round-off: accept a tiny remaining
                # Gauss-Newton correction, or one whose predicted gain is below round-off; fail otherwise
                gain = float(m0 @ m0 - np.sum((m0 + G @ dF_gn) ** 2)) if phi < np.inf else np.inf
                tiny = np.linalg.norm(dF_gn) <= 1e3 * STEP_TOL * (1.0 + np.linalg.norm(F))
                if shape_ok and (tiny or gain <= 1e-9 * phi + 1e-24):
                    return FitResult(q_s, F, A, True, float(np.linalg.norm(m)), it - 1, "converged (misfit at round-off)")
                return FitResult(q_s, F, A, False, float(np.linalg.norm(m)), it, "no descent with the exact Jacobian")
            A = None  # refresh, then either converge (tiny Gauss-Newton step) or descend exactly
            continue
        B_n = model.force_jacobian(ev_n)
        dq = q_n - q_s
        # Broyden update of dR/dq_s with the force part taken exactly
        if dq @ dq > 0:
            dR = ev_n.R - ev.R - 0.5 * (B + B_n) @ dF
            A = A + np.outer(dR - A @ dq, dq) / float(dq @ dq)
        exact = False
        stalled = phi - phi_n <= 1e-12 * phi  # the misfit no longer moves beyond round-off
        q_s, F, ev, phi, B = q_n, F + dF, ev_n, phi_n, B_n
        tight_here = near
        m = meas(ev.R[:nb])
        mu = max(mu / 10.0, 1e-12)
        radius = min(2.0 * radius, MAX_FORCE_STEP)
        step = np.linalg.norm(dF) / (1.0 + np.linalg.norm(F))
        if step <= STEP_TOL or np.linalg.norm(m) <= 1e-10 or (stalled and step <= 1e3 * STEP_TOL):
            return FitResult(q_s, F, A, True, float(np.linalg.norm(m)), it, "converged")
    return FitResult(q_s, F, A, False, float(np.linalg.norm(m)), max_iter, f"no convergence in {max_iter} iterations")
