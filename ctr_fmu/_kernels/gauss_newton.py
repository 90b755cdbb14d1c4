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

__all__ = ["apply_inverse", "broyden_update", "constrained_step", "inverse_products", "lu_substitute", "push_step_update",
           "record_update", "secant_update", "small_lstsq"]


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
def record_update(S, Z, k, s, hy):
    """Record Broyden's good update for the step ``s`` as update ``k`` from ``hy = H_k y`` (``y`` the
    residual change): ``S[k] = s``, ``Z[k] = (s - H_k y) / (s^T H_k y)``. Returns ``False``,
    recording nothing, where the updated matrix would be singular to working precision
    (``s^T H_k y`` vanishes)."""
    n = s.shape[0]
    den, ss, hh = 0.0, 0.0, 0.0
    for p in range(n):
        den += s[p] * hy[p]
        ss += s[p] * s[p]
        hh += hy[p] * hy[p]
    if not abs(den) > 1e-13 * np.sqrt(ss * hh):
        return False
    for p in range(n):
        S[k, p] = s[p]
        Z[k, p] = (s[p] - hy[p]) / den
    return True


@njit
def push_step_update(lu, piv, S, Z, k, s, f_new, step):
    """Broyden's good update after the full step ``s = -H_k f``, recorded as update ``k``, and the
    next full step ``step = -H_{k+1} f_new``, with one application of ``H_k`` where computing
    ``H_k y`` and then the step would take two (Kelley 1995, §7.3): with
    ``w = H_k f_new``, ``H_k y = w + s`` (``y = f_new - f``), so

        z_k = (s - H_k y) / (s . H_k y) = -w / (s.s + s.w),        H_{k+1} f_new = w + z_k (s.w).

    Returns ``False``, recording nothing, where the updated matrix would be singular to working
    precision (:func:`record_update`); ``step`` is then scratch."""
    n = s.shape[0]
    for p in range(n):
        step[p] = f_new[p]
    apply_inverse(lu, piv, S, Z, k, step)  # w
    sw = 0.0
    for p in range(n):
        sw += s[p] * step[p]
        step[p] += s[p]  # H_k y
    if not record_update(S, Z, k, s, step):
        return False
    for p in range(n):
        step[p] = -(step[p] - s[p] + Z[k, p] * sw)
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


@njit
def inverse_products(lu, piv, S, Z, k, R, B, X):
    """``X = H_k [R_s, B_s]^T`` (rows: ``H_k R_s``, ``H_k B_s[:, j]``; ``R_s``, ``B_s`` the shape rows,
    the last n of ``R`` and ``B``): what :func:`constrained_step` takes."""
    n = X.shape[1]
    nb = R.shape[0] - n
    nf = B.shape[1]
    for i in range(n):
        X[0, i] = R[nb + i]
        for j in range(nf):
            X[1 + j, i] = B[nb + i, j]
    for j in range(1 + nf):
        apply_inverse(lu, piv, S, Z, k, X[j])


@njit
def constrained_step(A, B, R, weights, m, rcond, X, G, r, V, dq, dF):
    """The constrained Gauss-Newton step of :func:`ctr_fmu.estimation.readings.linearise`.

    With the shape rows held, ``dq = u + V dF``, ``u = -A_s^-1 R_s``, ``V = -A_s^-1 B_s``, from
    ``X = A_s^-1 [R_s, B_s]^T`` (:func:`inverse_products`; ``A_s^-1`` is ``H_k``); ``dF`` is the
    least-squares solution (:func:`small_lstsq`, numpy.linalg.lstsq's truncation at ``rcond``) of
    ``G dF = -(m + P A_b u)``, ``G = P (B_b + A_b V)``, ``P = diag(weights)`` the scaled reading
    rows and ``m`` the scaled misfit. ``G`` (nb x 3), ``r`` (nb) and ``V`` (3 x 3) are scratch.
    Fills ``dq`` (n) and ``dF`` (3) and returns the largest singular value of ``G`` (``1 / s_max``
    is the standard deviation of the best-determined force direction, in N); raises
    ``numpy.linalg.LinAlgError`` where the SVD does not converge.
    """
    nq, n = A.shape
    nb = nq - n
    nf = B.shape[1]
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
    s_max = small_lstsq(G, r, rcond, V, dF)
    for i in range(n):
        t = -X[0, i]
        for j in range(nf):
            t -= X[1 + j, i] * dF[j]
        dq[i] = t
    return s_max


JACOBI_SWEEPS = 30  # one-sided Jacobi on three columns converges in a handful


@njit
def small_lstsq(G, r, rcond, V, x):
    """``x`` = the least-squares solution of ``G x = r`` (G: nb x nf, nb >= nf, overwritten) as
    ``numpy.linalg.lstsq`` gives it: singular values at most ``rcond s_max`` count as zero. Returns
    ``s_max``. The SVD is one-sided Jacobi (Hestenes; Demmel and Veselic, SIAM J. Matrix Anal. Appl.
    13, 1992): plane rotations of G's column pairs until every pair is orthogonal to working
    precision leave ``G = U Sigma`` with the rotations accumulated in V (nf x nf), and then
    ``x = sum_i V_i (g_i . r) / sigma_i^2`` over the kept ``sigma_i = |g_i|``. It is accurate to
    round-off relative to each singular value, and allocates nothing."""
    nb, nf = G.shape
    for i in range(nf):
        for j in range(nf):
            V[i, j] = 1.0 if i == j else 0.0
    for sweep in range(JACOBI_SWEEPS + 1):
        if sweep == JACOBI_SWEEPS:
            raise np.linalg.LinAlgError("SVD did not converge")
        rotated = False
        for p in range(nf - 1):
            for q in range(p + 1, nf):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for i in range(nb):
                    alpha += G[i, p] * G[i, p]
                    beta += G[i, q] * G[i, q]
                    gamma += G[i, p] * G[i, q]
                if not abs(gamma) > 1e-15 * np.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                c = 1.0 / np.sqrt(1.0 + t * t)
                sn = c * t
                for i in range(nb):
                    gp, gq = G[i, p], G[i, q]
                    G[i, p] = c * gp - sn * gq
                    G[i, q] = sn * gp + c * gq
                for i in range(nf):
                    vp, vq = V[i, p], V[i, q]
                    V[i, p] = c * vp - sn * vq
                    V[i, q] = sn * vp + c * vq
        if not rotated:
            break
    s_max = 0.0
    for j in range(nf):
        ss = 0.0
        for i in range(nb):
            ss += G[i, j] * G[i, j]
        s_max = max(s_max, np.sqrt(ss))
    for j in range(nf):
        x[j] = 0.0
    for j in range(nf):
        ss, gr = 0.0, 0.0
        for i in range(nb):
            ss += G[i, j] * G[i, j]
            gr += G[i, j] * r[i]
        if np.sqrt(ss) > rcond * s_max:
            c = gr / ss
            for i in range(nf):
                x[i] += c * V[i, j]
    return s_max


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
