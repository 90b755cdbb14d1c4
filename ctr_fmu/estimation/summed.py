"""``method="summed"``: the friction-free variant of seed eq. (15) (docs/model.md §5.6): the
insertion rows summed. For two tubes that is n + 3 equations in n + 3 unknowns, solved by Newton's
method here; for N > 2 tubes the N + 1 summed readings over-determine the 3 force components and the
estimator fits them in least squares (``solve_lm(..., method="summed")``)."""

from __future__ import annotations

import numpy as np

from ..statics import newton
from ..statics.solve import broyden_kernel
from .readings import measured, reading_rows, reading_target
from .result import FitResult

__all__ = ["solve_summed"]


def solve_summed(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time) -> FitResult:
    """Newton's method on the square friction-free system of two tubes (n shape rows + 3 summed readings)."""
    EI = model.robot.stiffness_scale
    meas = measured("summed", tau_b, sigma)
    P = reading_rows("summed", sigma)
    nb = model.n_act
    n = model.nq - nb
    # rows: shape rows / (EI1 + EI2), then the three summed readings in units of their std: a
    # converged norm means both are matched to the tolerance (the system is square)

    def fun(y):
        R = model.residual(np.concatenate([q_b, y[:n]]), y[n:])
        return np.concatenate([R[nb:] / EI, meas(R[:nb])])

    def jac(y):
        q = np.concatenate([q_b, y[:n]])
        A = model.jacobian(q, y[n:], model.shape_cols)
        B = model.force_jacobian(model.evaluate(q, y[n:]))
        top = np.hstack([A[nb:], B[nb:]]) / EI
        bottom = P @ np.hstack([A[:nb], B[:nb]])
        return np.vstack([top, bottom])

    done, y0 = 0, np.concatenate([q_s, F])
    if A is not None:  # the warm start's full Broyden steps, compiled whole (statics.solve.broyden_kernel)
        q, F = np.concatenate([q_b, q_s]), np.array(F, dtype=float)
        fast, ev = broyden_kernel(model, q, F, A, P, reading_target("summed", tau_b, sigma), EI, model.gravity, 1.0,
                                  tol, max_iter, lambda q, F: jac(np.concatenate([q[nb:], F])))
        if fast.converged:
            return FitResult(q[nb:], F, fast.jacobian, True, float(np.linalg.norm(meas(ev.R[:nb]))), fast.iterations,
                             "converged", ev)
        y0, A, done = np.concatenate([q[nb:], F]), None, fast.iterations  # newton.solve's next move: the exact Jacobian
        if done >= max_iter:
            return FitResult(y0[:n], y0[n:], fast.jacobian, False, np.inf, done, f"no convergence in {max_iter} iterations")
    r = newton.solve(fun, jac, y0, scale=1.0, tol=tol, max_iter=max_iter - done, jacobian=A, max_time=max_time)
    y = r.x
    misfit = float(np.linalg.norm(meas(model.residual(np.concatenate([q_b, y[:n]]), y[n:])[:nb])))
    return FitResult(y[:n], y[n:], r.jacobian, r.converged, misfit, r.iterations + done, r.message)
