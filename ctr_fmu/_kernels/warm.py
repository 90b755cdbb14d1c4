"""The warm solves' inner loops, compiled whole: each iteration is one residual evaluation and one
pair of triangular solves, with no interpreter in between (docs/benchmarks.md "Real time").

* :func:`broyden_square`: a square system, the shape rows ``R_s(q_b, q_s) = 0`` at fixed base
  kinematics and load (seed eq. 13), or with the tip force as unknown and the summed readings as
  rows (the two-tube ``summed`` estimation), by full Broyden steps from a factorised approximate
  Jacobian: exactly the inexact-Jacobian iterations of :func:`ctr_fmu.statics.newton.solve` (a
  step is taken only if it decreases the residual's norm by the same sufficient-decrease test). It
  stops at the first step that does not, and the caller goes on from the last accepted point with
  the exact Jacobian.
* :func:`track_readings`: the warm tracking step of the ``lm`` estimation
  (:func:`ctr_fmu.estimation.lm.track_lm`): undamped constrained Gauss-Newton on ``(q_s, F)``
  (docs/estimation.md) with Broyden updates of ``dR/dq_s``; ``dR/dF`` is taken exactly at the
  starting point and held (its three backward sweeps cost most of a residual; over one warm step it
  barely changes, and the converged state is the residual's own zero whatever the step matrix).

Both keep the Jacobian's inverse in product form on one ``getrf`` factorisation
(:mod:`ctr_fmu._kernels.gauss_newton`) and update the explicit Jacobian as well, which the caller
keeps for the next warm start. Each iteration applies the inverse once: what the update needs
besides is known from the step (``H_k y`` from ``H_k`` of the new residual and of the vectors the
step was made of), and the products the next step needs follow from the update's own rank-one
form (:func:`~ctr_fmu._kernels.gauss_newton.push_step_update`, :func:`_push_tracking_update`).
"""

import numpy as np

from ._jit import njit
from .gauss_newton import (
    apply_inverse,
    broyden_update,
    constrained_step,
    inverse_products,
    push_step_update,
    record_update,
    secant_update,
)
from .residual import evaluate, evaluate_with_force_jacobian

__all__ = ["CONVERGED", "SETTLED", "STOPPED", "broyden_square", "track_readings"]

CONVERGED = 1
SETTLED = 2  # track_readings: the force steps settled below the noise floor, not below step_tol
STOPPED = 0  # a step was refused, a Jacobian update was singular, or the iterations ran out
SUFFICIENT_DECREASE = 1e-4  # statics.newton's test for a full step: |R_s| < (1 - 1e-4) |R_s| before


@njit
def _norm(x):
    s = 0.0
    for v in x:
        s += v * v
    return np.sqrt(s)


@njit(allocates=True)
def broyden_square(q, F, P, t, row_scale, spatial, grav, variant_energy, ip, fp, R, frames, traj, ws, A, lu, piv,
                   scale, tol, max_iter):
    """Full Broyden steps on a square system from ``A`` (``getrf`` factors ``lu``, ``piv``;
    updated in place). The unknowns are ``y = [q_s, F[:k]]``, ``k = P.shape[0]``, updated in place
    in ``q[nb:]`` and ``F`` to the last accepted iterate; the rows are
    ``f = [R_s / row_scale, P R_b - t]``. ``k = 0`` is the forward problem's shape rows at the
    fixed load ``F``; ``k = 3`` with the summed reading rows ``P`` (3 x 4) the two-tube summed
    estimation (docs/model.md §5.6).

    Convergence is ``|f| / scale <= tol``. Returns ``(status, iterations, norm, energy)``:
    :data:`CONVERGED` with ``R`` the residual at ``(q, F)``, or :data:`STOPPED` (``R`` is then
    scratch).
    """
    m = A.shape[0]
    k = P.shape[0]
    n = m - k
    nq = q.shape[0]
    nb = nq - n
    S = np.empty((max_iter, m))
    Z = np.empty((max_iter, m))
    f = np.empty(m)
    s = np.empty(m)
    step = np.empty(m)
    q_n = q.copy()
    F_n = F.copy()
    E = evaluate(q, F, spatial, grav, variant_energy, ip, fp, R, frames, traj, ws)
    _square_rows(R, P, t, row_scale, nb, f)
    norm = _norm(f) / scale
    if not np.isfinite(norm):
        return STOPPED, 0, norm, E
    if norm > tol:
        for i in range(m):
            step[i] = -f[i]
        apply_inverse(lu, piv, S, Z, 0, step)
    it = 0
    while norm > tol:
        if it >= max_iter:
            return STOPPED, it, norm, E
        for i in range(n):
            q_n[nb + i] = q[nb + i] + step[i]
        for i in range(k):
            F_n[i] = F[i] + step[n + i]
        E_n = evaluate(q_n, F_n, spatial, grav, variant_energy, ip, fp, R, frames, traj, ws)
        _square_rows(R, P, t, row_scale, nb, f)
        norm_n = _norm(f) / scale
        if not (np.isfinite(norm_n) and norm_n < (1.0 - SUFFICIENT_DECREASE) * norm):
            return STOPPED, it, norm, E
        secant_update(A, step, f)
        q[nb:] = q_n[nb:]
        F[:] = F_n
        norm, E = norm_n, E_n
        it += 1
        if norm > tol:
            s[:] = step
            if not push_step_update(lu, piv, S, Z, it - 1, s, f, step):
                return STOPPED, it, norm, E
    return CONVERGED, it, norm, E


@njit
def _square_rows(R, P, t, row_scale, nb, f):
    """``f = [R_s / row_scale, P R_b - t]`` (:func:`broyden_square`)."""
    k = P.shape[0]
    n = f.shape[0] - k
    for i in range(n):
        f[i] = R[nb + i] / row_scale
    for i in range(k):
        r = -t[i]
        for j in range(nb):
            r += P[i, j] * R[j]
        f[n + i] = r


@njit(allocates=True)
def track_readings(q, F, A, lu, piv, weights, target, rcond, scale, tol, step_tol, noise_step, exact_misfit, max_iter,
                   max_ratio, spatial, grav, variant_energy, ip, fp, R, frames, traj, B, ws):
    """The warm tracking iteration from ``(q, F)`` (both updated in place to the last accepted
    iterate), ``A`` ((nb + n) x n) updated in place, ``lu``/``piv`` the ``getrf`` factors of its
    shape rows ``A[nb:]``. The readings' scaled misfit is ``m = weights * R[:nb] - target``.

    Converged when the shape rows satisfy ``|R_s| / scale <= tol`` and the next force step is below
    ``step_tol (1 + |F|)``; or, where the misfit ``|m|`` is above ``exact_misfit`` (noisy
    readings), below ``noise_step / s_max(G)``, that fraction of the standard deviation of the
    best-determined force direction: the misfit then stays finite, and the force steps of an
    approximate Jacobian settle only to that level (docs/estimation.md, "The warm path"). An
    iterate is refused (:data:`STOPPED`) when its residual is not finite or, after the first step,
    when its shape rows grew beyond ``max(|R_s| before, tol)``: the state was too far for an
    undamped step. The iteration also stops when a force step is not below
    ``max_ratio`` times the one before (while both are above ``100 step_tol (1 + |F|)``): the
    Jacobian it started from is too far off to be worth updating (a contraction test as in the
    chord method's Jacobian refresh; ``inf`` never stops). Returns ``(status, iterations, energy)``:
    :data:`CONVERGED` (below ``step_tol``) or :data:`SETTLED` (below the noise floor only), with
    ``R``, ``B``, ``frames`` those of ``(q, F)``, or :data:`STOPPED`.
    """
    nq, n = A.shape
    nb = nq - n
    S = np.empty((max_iter, n))
    Z = np.empty((max_iter, n))
    X = np.empty((4, n))  # H_k [R_s, B_s]^T, kept up to date by the updates' own product form
    G = np.empty((nb, 3))
    r = np.empty(nb)
    V = np.empty((3, 3))
    m = np.empty(nb)
    dq = np.empty(n)
    dF = np.empty(3)
    y = np.empty(nq)
    w = np.empty(n)
    q_n = q.copy()
    F_n = F.copy()
    R_o = np.empty(nq)
    E = evaluate_with_force_jacobian(q, F, spatial, grav, variant_energy, ip, fp, R, frames, traj, B, ws)
    inverse_products(lu, piv, S, Z, 0, R, B, X)
    shape = _norm(R[nb:]) / scale
    previous = np.inf  # the last force step
    for it in range(1, max_iter + 1):
        for i in range(nb):
            m[i] = weights[i] * R[i] - target[i]
        s_max = constrained_step(A, B, R, weights, m, rcond, X, G, r, V, dq, dF)
        step = _norm(dF)
        if not (np.isfinite(_norm(dq)) and np.isfinite(step)):
            return STOPPED, it - 1, E
        tight = step_tol * (1.0 + _norm(F))
        floor = max(tight, noise_step / s_max) if _norm(m) > exact_misfit else tight
        if shape <= tol and step <= floor:
            return (CONVERGED if step <= tight else SETTLED), it - 1, E
        if it == max_iter or (step > max_ratio * previous and step > 100.0 * floor):
            break
        previous = step
        for i in range(n):
            q_n[nb + i] = q[nb + i] + dq[i]
        for j in range(3):
            F_n[j] = F[j] + dF[j]
        R_o[:] = R
        E_n = evaluate(q_n, F_n, spatial, grav, variant_energy, ip, fp, R, frames, traj, ws)
        shape_n = _norm(R[nb:]) / scale
        if not np.isfinite(_norm(R)) or (shape_n > max(shape, tol) and it > 1):
            return STOPPED, it - 1, E
        broyden_update(A, dq, dF, R_o, R, B, B, y)
        if not _push_tracking_update(lu, piv, S, Z, it - 1, dq, dF, R, X, w):
            return STOPPED, it - 1, E
        q[nb:] = q_n[nb:]
        F[:] = F_n
        shape, E = shape_n, E_n
    return STOPPED, max_iter, E


@njit
def _push_tracking_update(lu, piv, S, Z, k, dq, dF, R, X, w):
    """Broyden's good update of the shape rows after the step ``(dq, dF)`` (:func:`track_readings`),
    recorded as update ``k``, and ``X = H_{k+1} [R_s, B_s]^T`` at the new residual ``R``, with one
    application of ``H_k``: with ``w = H_k R_s(new)`` and ``X`` still ``H_k [R_s(old), B_s]^T``,
    ``H_k y = w - X_0 - sum_j X_j dF_j`` (``y = R_s(new) - R_s(old) - B_s dF``, B held), and each row
    ``x`` of X moves to ``x + z_k (s . x)`` (``H_{k+1} = (I + z_k s^T) H_k``, ``s = dq``).
    Returns ``False`` where the update would be singular (:func:`record_update`)."""
    n = dq.shape[0]
    nb = R.shape[0] - n
    for i in range(n):
        w[i] = R[nb + i]
    apply_inverse(lu, piv, S, Z, k, w)
    for i in range(n):
        X[0, i] = w[i] - X[0, i] - X[1, i] * dF[0] - X[2, i] * dF[1] - X[3, i] * dF[2]  # H_k y
    if not record_update(S, Z, k, dq, X[0]):
        return False
    for i in range(n):
        X[0, i] = w[i]
    for j in range(4):
        t = 0.0
        for i in range(n):
            t += dq[i] * X[j, i]
        for i in range(n):
            X[j, i] += Z[k, i] * t
    return True
