"""A bounded, damped quasi-Newton solver for square systems F(x) = 0.

Newton steps with the exact Jacobian, reused between iterations through Broyden's rank-one update
while it keeps making progress, refreshed when it does not; a backtracking line search on
``|F|^2`` guards every step. When even the exact Jacobian's step finds no descent, the
minimum-norm (truncated SVD) step is tried before giving up: it leaves out the directions a nearly
singular Jacobian cannot resolve (e.g. the higher coefficients of a section of nearly zero length).
Iterations and wall time are bounded, and the result always says whether it converged and how small
the residual got (a failure gives the Jacobian's condition number).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import dger as _ger
from scipy.linalg.lapack import dgetrf as _getrf
from scipy.linalg.lapack import dgetrs as _getrs

__all__ = ["MIN_NORM_RCOND", "NewtonResult", "solve"]


MIN_NORM_RCOND = 1e-13


@dataclass
class NewtonResult:
    """A solve's answer; ``evaluation``, where the solver kept one, is the residual's evaluation at
    exactly ``x`` (:class:`ctr_fmu._kernels.residual.Evaluation`, without the tip Jacobian)."""

    x: np.ndarray
    f: np.ndarray
    jacobian: np.ndarray
    converged: bool
    norm: float
    iterations: int
    jacobian_evaluations: int
    message: str
    evaluation: object = None


def solve(fun, jac, x0, *, scale: float, tol: float, max_iter: int = 50, jacobian=None,
          max_time: float = 10.0, time_limit: float | None = None) -> NewtonResult:
    """Solve ``fun(x) = 0`` from ``x0``; convergence is ``|fun(x)| / scale <= tol``.

    ``jac(x)`` returns the exact Jacobian; ``jacobian`` (optional) is a good approximation to start
    from (e.g. the previous solution's), updated by Broyden's formula until a step fails.
    ``max_time`` (s) bounds this solve; ``time_limit`` is the limit a timeout message names (the
    caller's whole budget when ``max_time`` is what is left of it; default ``max_time``).
    """
    t0 = time.perf_counter()
    x = np.array(x0, dtype=float)
    f = fun(x)
    norm = float(np.linalg.norm(f)) / scale
    if not np.isfinite(norm):
        return NewtonResult(x, f, jacobian, False, norm, 0, 0, "residual is not finite at the initial guess")
    B = jacobian
    owned = False  # whether B is this solve's own array (updated in place)
    exact = False
    n_jac = 0
    for it in range(1, max_iter + 1):
        if norm <= tol:
            return NewtonResult(x, f, B, True, norm, it - 1, n_jac, "converged")
        if time.perf_counter() - t0 > max_time:
            limit = max_time if time_limit is None else time_limit
            return NewtonResult(x, f, B, False, norm, it - 1, n_jac, f"time limit of {limit:g} s reached")
        if B is None:
            B = jac(x)
            n_jac += 1
            exact = True
            owned = False  # jac() may return an array its caller keeps
        accepted, x_new, f_new, norm_new = _line_search(fun, x, _newton_step(B, f), norm, scale, exact)
        if not accepted and exact:
            # a nearly singular Jacobian (e.g. a section of nearly zero length): the minimum-norm
            # step leaves out the directions the Jacobian cannot resolve
            step, cond = _min_norm_step(B, f)
            accepted, x_new, f_new, norm_new = _line_search(fun, x, step, norm, scale, exact)
            if not accepted:
                return NewtonResult(x, f, B, False, norm, it, n_jac, "line search failed with the exact Jacobian "
                                    f"(no descent; its condition number is {cond:.3g})")
        if not accepted:
            B = None  # the approximate Jacobian misled us: recompute exactly and retry from the same point
            continue
        dx = x_new - x
        df = f_new - f
        # Broyden's good update keeps the model consistent with the step just taken: in place (BLAS ger
        # on the transposed, Fortran-ordered view) on a private copy, never on the caller's array
        if not owned:
            B, owned = np.array(B, dtype=float), True
        B = _ger(1.0 / float(dx @ dx), dx, df - B @ dx, a=B.T, overwrite_a=1).T
        exact = False
        x, f, norm = x_new, f_new, norm_new
    return NewtonResult(x, f, B, norm <= tol, norm, max_iter, n_jac,
                        "converged" if norm <= tol else f"no convergence in {max_iter} iterations")


def _line_search(fun, x, step, norm, scale, exact):
    """Backtracking on ``|F|^2``: halving down to 1/64 with an exact Jacobian, the full step only
    with an approximate one (it is refreshed instead).
    Returns ``(accepted, x_new, f_new, norm_new)``."""
    lam = 1.0
    while step is not None and lam >= 1.0 / 64:
        x_new = x + step if lam == 1.0 else x + lam * step
        f_new = fun(x_new)
        # numpy.linalg.norm's sqrt(f . f), without its overhead; a trial far off may overflow (inf or
        # nan, no warning from the dot product): rejected below
        norm_new = math.sqrt(float(f_new @ f_new)) / scale
        if math.isfinite(norm_new) and norm_new < (1.0 - 1e-4 * lam) * norm:
            return True, x_new, f_new, norm_new
        if not exact:
            break
        lam *= 0.5
    return False, None, None, None


def _min_norm_step(B, f):
    """Truncated-SVD step ``-B^+ f`` (singular values below ``MIN_NORM_RCOND`` times the largest
    dropped) and the condition number of ``B``; ``(None, inf)`` where ``B`` is not finite or its SVD
    does not converge (entries so large that LAPACK overflows: a state far off the branch)."""
    if not (np.isfinite(B).all() and np.isfinite(f).all()):
        return None, float("inf")
    try:
        U, sv, Vt = np.linalg.svd(B)
    except np.linalg.LinAlgError:
        return None, float("inf")
    keep = sv > MIN_NORM_RCOND * sv[0]
    step = -Vt[keep].T @ ((U[:, keep].T @ f) / sv[keep])
    cond = sv[0] / sv[-1] if sv[-1] > 0 else float("inf")
    return (step if np.all(np.isfinite(step)) else None), cond


def _newton_step(B, f):
    """``-B^-1 f`` by LAPACK ``getrf``/``getrs`` (what ``numpy.linalg.solve`` runs, without its
    wrapper's overhead); the least-squares step where ``B`` is exactly singular; ``None`` if not
    finite."""
    lu, piv, info = _getrf(B)
    if info == 0:
        step = -_getrs(lu, piv, f)[0]
    else:
        step = -np.linalg.lstsq(B, f, rcond=None)[0]
    return step if np.isfinite(step).all() else None
