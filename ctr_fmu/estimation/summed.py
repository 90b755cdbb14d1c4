"""``method="summed"``: the friction-free variant of seed eq. (15) (docs/model.md §5.6): the
insertion rows summed. For two tubes that is n + 3 equations in n + 3 unknowns, solved by Newton's
method here; for N > 2 tubes the N + 1 summed readings over-determine the 3 force components and the
estimator fits them in least squares (``solve_lm(..., method="summed")``)."""

from __future__ import annotations

import numpy as np

from ..statics import newton
from ..statics.solve import stiffness_scale
from .readings import measured, reading_rows
from .result import FitResult

__all__ = ["solve_summed"]


def solve_summed(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time) -> FitResult:
    """Newton's method on the square friction-free system of two tubes (n shape rows + 3 summed readings)."""
    EI = stiffness_scale(model.robot)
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

    r = newton.solve(fun, jac, np.concatenate([q_s, F]), scale=1.0, tol=tol, max_iter=max_iter,
                     jacobian=A, max_time=max_time)
    y = r.x
    misfit = float(np.linalg.norm(meas(model.residual(np.concatenate([q_b, y[:n]]), y[n:])[:nb])))
    return FitResult(y[:n], y[n:], r.jacobian, r.converged, misfit, r.iterations, r.message)
