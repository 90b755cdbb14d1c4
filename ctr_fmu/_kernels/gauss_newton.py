"""The small dense algebra of the warm estimation step (:func:`ctr_fmu.estimation.lm.track_lm`,
docs/estimation.md): the constrained Gauss-Newton step and the Broyden update of the solver
Jacobian, one compiled call each. The same arithmetic as the numpy expressions they replace
(``numpy.linalg.solve`` and ``numpy.linalg.lstsq`` are LAPACK's ``gesv`` and ``gelsd`` here too),
without a dozen wrapper calls per iteration, which were most of a warm step's time.

``A`` is the solver Jacobian ``dR/dq_s`` ((nb + n) x n: the nb reading rows, then the n shape rows),
``B = dR/dF`` ((nb + n) x 3) and ``R`` the residual.
"""

import numpy as np

from ._jit import njit

__all__ = ["broyden_update", "constrained_step"]


@njit
def constrained_step(A, B, R, weights, m, rcond, dq, dF):
    """The constrained Gauss-Newton step of :func:`ctr_fmu.estimation.readings.linearise`.

    With the shape rows held, ``dq = u + V dF``, ``u = -A_s^-1 R_s``, ``V = -A_s^-1 B_s``; ``dF``
    is the least-squares solution (``numpy.linalg.lstsq`` with ``rcond``) of ``G dF = -(m + P A_b u)``,
    ``G = P (B_b + A_b V)``, ``P = diag(weights)`` the scaled reading rows and ``m`` the scaled
    misfit. Fills ``dq`` (n) and ``dF`` (3); raises ``numpy.linalg.LinAlgError`` where ``A_s`` is
    singular (or, compiled, not finite) or the SVD does not converge.
    """
    nq, n = A.shape
    nb = nq - n
    k = B.shape[1]
    rhs = np.empty((n, 1 + k))
    for i in range(n):
        rhs[i, 0] = R[nb + i]
        for j in range(k):
            rhs[i, 1 + j] = B[nb + i, j]
    X = np.linalg.solve(np.ascontiguousarray(A[nb:]), rhs)  # A_s^-1 [R_s B_s] = -[u V]
    G = np.empty((nb, k))
    r = np.empty(nb)
    for i in range(nb):
        s = 0.0
        for p in range(n):
            s += A[i, p] * X[p, 0]
        r[i] = weights[i] * s - m[i]  # -(m + P A_b u)
        for j in range(k):
            t = B[i, j]
            for p in range(n):
                t -= A[i, p] * X[p, 1 + j]
            G[i, j] = weights[i] * t
    sol = np.linalg.lstsq(G, r, rcond)[0]
    for j in range(k):
        dF[j] = sol[j]
    for i in range(n):
        t = -X[i, 0]
        for j in range(k):
            t -= X[i, 1 + j] * sol[j]
        dq[i] = t


@njit
def broyden_update(A, dq, dF, R_old, R_new, B_old, B_new):
    """Broyden's good update of ``A`` in place, the force part taken exactly (trapezoidal
    ``dR/dF``): ``A += (dR - A dq) dq^T / |dq|^2``, ``dR = R_new - R_old - (B_old + B_new) dF / 2``."""
    nq, n = A.shape
    k = dF.shape[0]
    ss = 0.0
    for p in range(n):
        ss += dq[p] * dq[p]
    for i in range(nq):
        t = R_new[i] - R_old[i]
        for j in range(k):
            t -= 0.5 * (B_old[i, j] + B_new[i, j]) * dF[j]
        for p in range(n):
            t -= A[i, p] * dq[p]
        t /= ss
        for p in range(n):
            A[i, p] += t * dq[p]
