"""The small dense algebra of the warm solves (docs/estimation.md, docs/benchmarks.md "Real time"):
triangular solves with LAPACK ``getrf`` factors, Broyden's good update kept in product form on
those factors, the constrained Gauss-Newton step of the warm estimation and the explicit Broyden
update of the solver Jacobian. The loops that use them are :mod:`ctr_fmu._kernels.warm`.

**Product form.** With ``A_0 = P L U`` factorised once, Broyden's good update
``A_{k+1} = A_k + (y_k - A_k s_k) s_k^T / (s_k^T s_k)`` has the inverse (Sherman-Morrison)

    H_{k+1} = (I + z_k s_k^T) H_k,        z_k = (s_k - H_k y_k) / (s_k^T H_k y_k),

so ``H_k v`` costs one pair of triangular solves and k dot products instead of a refactorisation
(Kelley, *Iterative Methods for Linear and Nonlinear Equations*, SIAM 1995, §7.3).

``A`` is the solver Jacobian ``dR/dq_s`` ((nb + n) x n: the nb reading rows, then the n shape
rows), ``B = dR/dF`` ((nb + n) x 3) and ``R`` the residual.
"""

import numpy as np

from ._jit import njit

__all__ = ["apply_inverse", "broyden_update", "constrained_step", "lu_substitute", "push_inverse_update", "push_step_update",
           "secant_update"]


@njit
def lu_substitute(lu, piv, b):
    """``b <- A^-1 b`` in place for ``A = P L U`` as LAPACK ``getrf`` leaves it (``lu``: unit lower
    L below the diagonal, U on and above, column-major; ``piv``: 0-based row interchanges, applied in
    order). Both triangular solves go column by column: their inner loops run down a contiguous
    column of ``lu`` and update independent entries of ``b``, where a row-by-row solve reads ``lu``
    across its columns and sums each entry as one chain of dependent subtractions."""
    n = lu.shape[0]
    for i in range(n):
        p = piv[i]
        if p != i:
            t = b[i]
            b[i] = b[p]
            b[p] = t
    for k in range(n):  # L y = P b
        bk = b[k]
        for i in range(k + 1, n):
            b[i] -= lu[i, k] * bk
    for k in range(n - 1, -1, -1):  # U x = y
        bk = b[k] / lu[k, k]
        b[k] = bk
        for i in range(k):
            b[i] -= lu[i, k] * bk


@njit
def apply_inverse(lu, piv, S, Z, k, v):
    """``v <- H_k v`` in place: the factorised ``A_0^-1``, then the k product-form updates
    ``(I + z_i s_i^T)`` (rows ``S[i]``, ``Z[i]``) in the order they were made."""
    lu_substitute(lu, piv, v)
    n = v.shape[0]
    for i in range(k):
        t = 0.0
        for p in range(n):
            t += S[i, p] * v[p]
        for p in range(n):
            v[p] += Z[i, p] * t


@njit
def push_inverse_update(lu, piv, S, Z, k, s, y, work):
    """Record Broyden's good update for the step ``s`` and residual change ``y`` as update ``k``
    (``S[k] = s``, ``Z[k] = (s - H_k y) / (s^T H_k y)``). Returns ``False``, recording nothing, where
    the updated matrix would be singular to working precision (``s^T H_k y`` vanishes)."""
    n = s.shape[0]
    for p in range(n):
        work[p] = y[p]
    apply_inverse(lu, piv, S, Z, k, work)
    den, ss, hh = 0.0, 0.0, 0.0
    for p in range(n):
        den += s[p] * work[p]
        ss += s[p] * s[p]
        hh += work[p] * work[p]
    if not abs(den) > 1e-13 * np.sqrt(ss * hh):
        return False
    for p in range(n):
        S[k, p] = s[p]
        Z[k, p] = (s[p] - work[p]) / den
    return True


@njit
def push_step_update(lu, piv, S, Z, k, s, f_new, step):
    """Broyden's good update after the full step ``s = -H_k f``, recorded as update ``k``, and the
    next full step ``step = -H_{k+1} f_new``, with one application of ``H_k`` where
    :func:`push_inverse_update` and :func:`apply_inverse` take two (Kelley 1995, §7.3): with
    ``w = H_k f_new``, ``H_k y = w + s`` (``y = f_new - f``), so

        z_k = -w / (s.s + s.w),        H_{k+1} f_new = w + z_k (s.w) = w (s.s) / (s.s + s.w).

    Returns ``False``, recording nothing, where the updated matrix would be singular to working
    precision (``s^T H_k y`` vanishes); ``step`` is then scratch."""
    n = s.shape[0]
    for p in range(n):
        step[p] = f_new[p]
    apply_inverse(lu, piv, S, Z, k, step)  # w
    ss, sw, hh = 0.0, 0.0, 0.0
    for p in range(n):
        ss += s[p] * s[p]
        sw += s[p] * step[p]
        hh += (step[p] + s[p]) * (step[p] + s[p])
    den = ss + sw
    if not abs(den) > 1e-13 * np.sqrt(ss * hh):
        return False
    c = -ss / den
    for p in range(n):
        S[k, p] = s[p]
        Z[k, p] = -step[p] / den
        step[p] *= c
    return True


@njit
def secant_update(A, s, f_new):
    """Broyden's good update of ``A`` (n x n) in place after the full step ``s = -A^-1 f``:
    ``A += (y - A s) s^T / |s|^2`` with ``y - A s = f_new - f + f = f_new``, no product with ``A``."""
    n = s.shape[0]
    ss = 0.0
    for p in range(n):
        ss += s[p] * s[p]
    for i in range(n):
        t = f_new[i] / ss
        for p in range(n):
            A[i, p] += t * s[p]


@njit(allocates=True)
def constrained_step(A, B, R, weights, m, rcond, lu, piv, S, Z, k, dq, dF):
    """The constrained Gauss-Newton step of :func:`ctr_fmu.estimation.readings.linearise`.

    With the shape rows held, ``dq = u + V dF``, ``u = -A_s^-1 R_s``, ``V = -A_s^-1 B_s`` (``A_s^-1``
    applied as ``H_k``, :func:`apply_inverse`); ``dF`` is the least-squares solution
    (``numpy.linalg.lstsq`` with ``rcond``) of ``G dF = -(m + P A_b u)``, ``G = P (B_b + A_b V)``,
    ``P = diag(weights)`` the scaled reading rows and ``m`` the scaled misfit. Fills ``dq`` (n) and
    ``dF`` (3) and returns the largest singular value of ``G`` (``1 / s_max`` is the standard
    deviation of the best-determined force direction, in N); raises ``numpy.linalg.LinAlgError``
    where the SVD does not converge.
    """
    nq, n = A.shape
    nb = nq - n
    nf = B.shape[1]
    X = np.empty((1 + nf, n))  # rows: A_s^-1 R_s, A_s^-1 B_s[:, j] (= -u, -V[:, j])
    for i in range(n):
        X[0, i] = R[nb + i]
        for j in range(nf):
            X[1 + j, i] = B[nb + i, j]
    for j in range(1 + nf):
        apply_inverse(lu, piv, S, Z, k, X[j])
    G = np.empty((nb, nf))
    r = np.empty(nb)
    for i in range(nb):
        s = 0.0
        for p in range(n):
            s += A[i, p] * X[0, p]
        r[i] = weights[i] * s - m[i]  # -(m + P A_b u)
        for j in range(nf):
            t = B[i, j]
            for p in range(n):
                t -= A[i, p] * X[1 + j, p]
            G[i, j] = weights[i] * t
    sol, _, _, sv = np.linalg.lstsq(G, r, rcond)
    for j in range(nf):
        dF[j] = sol[j]
    for i in range(n):
        t = -X[0, i]
        for j in range(nf):
            t -= X[1 + j, i] * sol[j]
        dq[i] = t
    return sv[0]


@njit
def broyden_update(A, dq, dF, R_old, R_new, B_old, B_new, y):
    """Broyden's good update of ``A`` in place, the force part taken exactly (trapezoidal
    ``dR/dF``): ``A += (y - A dq) dq^T / |dq|^2``, ``y = R_new - R_old - (B_old + B_new) dF / 2``,
    which it leaves in ``y`` (nq)."""
    nq, n = A.shape
    nf = dF.shape[0]
    ss = 0.0
    for p in range(n):
        ss += dq[p] * dq[p]
    for i in range(nq):
        t = R_new[i] - R_old[i]
        for j in range(nf):
            t -= 0.5 * (B_old[i, j] + B_new[i, j]) * dF[j]
        y[i] = t
        for p in range(n):
            t -= A[i, p] * dq[p]
        t /= ss
        for p in range(n):
            A[i, p] += t * dq[p]
