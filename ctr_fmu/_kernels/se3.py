"""SE(3) toolbox (docs/model.md §1), compiled with numba.

Twists and wrenches are 6-vectors ``[angular; linear]``. Every function is written so that it also
runs on complex arrays (complex-step differentiation of the residual, :mod:`ctr_fmu._kernels.residual`):
no ``abs``, no conjugation, branches on real parts only, and the trigonometric coefficients are
functions of ``t^2 = w . w`` so that ``t = 0`` is never a branch point.
"""

import numpy as np

from ._jit import njit

# Taylor coefficients in t^2 of the closed-form coefficients (docs/model.md §1).
_ALPHA = (1 / 2, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800, -1 / 479001600, 1 / 87178291200)
_BETA = (1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800, -1 / 6227020800, 1 / 1307674368000)
_A1 = (1 / 2, 0.0, -1 / 720, 1 / 20160, -1 / 1209600, 1 / 119750400, -1 / 17435658240)
_A2 = (1 / 6, 0.0, -1 / 5040, 1 / 181440, -1 / 13305600, 1 / 1556755200, -1 / 261534873600)
_A3 = (1 / 24, -1 / 360, 1 / 13440, -1 / 907200, 1 / 95800320, -1 / 14529715200, 1 / 2988969984000)
_A4 = (1 / 120, -1 / 2520, 1 / 120960, -1 / 9979200, 1 / 1245404160, -1 / 217945728000, 1 / 50812489728000)
_SERIES_T2 = 0.09  # series below t = 0.3 rad: truncation < 1e-17, no cancellation above


@njit(inline="always")
def _series(c, t2):
    s = c[6]
    for i in range(5, -1, -1):
        s = s * t2 + c[i]
    return s


@njit(allocates=True)
def skew(a):
    """3x3 matrix with ``skew(a) @ b = a x b``."""
    S = np.zeros((3, 3), dtype=a.dtype)
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


@njit(allocates=True)
def hat(xi):
    """4x4 se(3) matrix of the twist ``xi = [k; nu]``."""
    H = np.zeros((4, 4), dtype=xi.dtype)
    H[:3, :3] = skew(xi[:3])
    H[:3, 3] = xi[3:]
    return H


@njit(allocates=True)
def ad(xi):
    """Adjoint of se(3): ``ad_xi = [[skew(k), 0], [skew(nu), skew(k)]]``."""
    A = np.zeros((6, 6), dtype=xi.dtype)
    K = skew(xi[:3])
    A[:3, :3] = K
    A[3:, 3:] = K
    A[3:, :3] = skew(xi[3:])
    return A


@njit(allocates=True)
def Ad(g):
    """Adjoint of SE(3): ``Ad_g = [[R, 0], [skew(r) R, R]]``."""
    R = g[:3, :3]
    A = np.zeros((6, 6), dtype=g.dtype)
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = skew(g[:3, 3].copy()) @ R
    return A


@njit(allocates=True)
def inverse(g):
    """Inverse of a homogeneous transform."""
    out = np.zeros((4, 4), dtype=g.dtype)
    Rt = g[:3, :3].T.copy()
    out[:3, :3] = Rt
    out[:3, 3] = -(Rt @ g[:3, 3].copy())
    out[3, 3] = 1.0
    return out


@njit
def rot_x_into(angle, g):
    """Write the homogeneous rotation ``g_x(angle)`` about the x axis (seed eq. 4) into ``g``."""
    c = np.cos(angle)
    s = np.sin(angle)
    for r in range(4):
        for k in range(4):
            g[r, k] = 0.0
    g[0, 0] = 1.0
    g[1, 1] = c
    g[1, 2] = -s
    g[2, 1] = s
    g[2, 2] = c
    g[3, 3] = 1.0


@njit(allocates=True)
def expmap(om):
    """``exp(hat om) = I + H + (1 - cos t)/t^2 H^2 + (t - sin t)/t^3 H^3``, ``t = |om_w|``."""
    t2 = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
    if t2.real < _SERIES_T2:
        a = _series(_ALPHA, t2)
        b = _series(_BETA, t2)
    else:
        t = np.sqrt(t2)
        a = (1.0 - np.cos(t)) / t2
        b = (t - np.sin(t)) / (t2 * t)
    H = hat(om)
    H2 = H @ H
    g = H + a * H2 + b * (H2 @ H)
    for i in range(4):
        g[i, i] += 1.0
    return g


@njit(allocates=True)
def tangent(om):
    """Left-trivialised tangent of exp: ``T(om) = sum_k ad_om^k / (k+1)!`` (docs/model.md §1).

    ``d/de exp(om + e dom) = hat(T(om) dom) exp(om)``.
    """
    t2 = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
    if t2.real < _SERIES_T2:
        a1 = _series(_A1, t2)
        a2 = _series(_A2, t2)
        a3 = _series(_A3, t2)
        a4 = _series(_A4, t2)
    else:
        t = np.sqrt(t2)
        c = np.cos(t)
        s = np.sin(t)
        a1 = (4.0 - 4.0 * c - t * s) / (2.0 * t2)
        a2 = (4.0 * t - 5.0 * s + t * c) / (2.0 * t2 * t)
        a3 = (2.0 - 2.0 * c - t * s) / (2.0 * t2 * t2)
        a4 = (2.0 * t - 3.0 * s + t * c) / (2.0 * t2 * t2 * t)
    A = ad(om)
    A2 = A @ A
    A3 = A2 @ A
    T = a1 * A + a2 * A2 + a3 * A3 + a4 * (A3 @ A)
    for i in range(6):
        T[i, i] += 1.0
    return T


# --- allocation-free forms used by the sweeps -------------------------------------------------


@njit(inline="always")
def exp_coefficients(t2):
    """``(sin t / t, (1 - cos t)/t^2, (t - sin t)/t^3)`` as functions of ``t^2``."""
    if t2.real < _SERIES_T2:
        b = _series(_ALPHA, t2)
        c = _series(_BETA, t2)
    else:
        t = np.sqrt(t2)
        b = (1.0 - np.cos(t)) / t2
        c = (t - np.sin(t)) / (t2 * t)
    return 1.0 - c * t2, b, c


@njit(inline="always")
def expmap_into(om, R, p):
    """Rotation ``R`` and translation ``p`` of ``exp(hat om)``, in place (Rodrigues form).

    ``R = I + A W + B W^2``, ``p = (I + B W + C W^2) v`` with ``W = skew(w)``, ``om = [w; v]``.
    """
    w0, w1, w2 = om[0], om[1], om[2]
    t2 = w0 * w0 + w1 * w1 + w2 * w2
    A, B, C = exp_coefficients(t2)
    # W^2 = w w^T - t2 I
    R[0, 0] = 1.0 + B * (w0 * w0 - t2)
    R[1, 1] = 1.0 + B * (w1 * w1 - t2)
    R[2, 2] = 1.0 + B * (w2 * w2 - t2)
    R[0, 1] = -A * w2 + B * w0 * w1
    R[1, 0] = A * w2 + B * w0 * w1
    R[0, 2] = A * w1 + B * w0 * w2
    R[2, 0] = -A * w1 + B * w0 * w2
    R[1, 2] = -A * w0 + B * w1 * w2
    R[2, 1] = A * w0 + B * w1 * w2
    v0, v1, v2 = om[3], om[4], om[5]
    c0 = w1 * v2 - w2 * v1  # w x v
    c1 = w2 * v0 - w0 * v2
    c2 = w0 * v1 - w1 * v0
    wv = w0 * v0 + w1 * v1 + w2 * v2
    p[0] = v0 + B * c0 + C * (w0 * wv - t2 * v0)
    p[1] = v1 + B * c1 + C * (w1 * wv - t2 * v1)
    p[2] = v2 + B * c2 + C * (w2 * wv - t2 * v2)


@njit(inline="always")
def tangent_coefficients(t2):
    """Coefficients ``a1..a4`` of ``T = I + a1 ad + a2 ad^2 + a3 ad^3 + a4 ad^4``."""
    if t2.real < _SERIES_T2:
        return _series(_A1, t2), _series(_A2, t2), _series(_A3, t2), _series(_A4, t2)
    t = np.sqrt(t2)
    c = np.cos(t)
    s = np.sin(t)
    return ((4.0 - 4.0 * c - t * s) / (2.0 * t2), (4.0 * t - 5.0 * s + t * c) / (2.0 * t2 * t),
            (2.0 - 2.0 * c - t * s) / (2.0 * t2 * t2), (2.0 * t - 3.0 * s + t * c) / (2.0 * t2 * t2 * t))


@njit(inline="always")
def _series_derivative(c, t2):
    s = 6.0 * c[6]
    for i in range(5, 0, -1):
        s = s * t2 + i * c[i]
    return s


@njit(inline="always")
def tangent_coefficient_derivatives(t2):
    """``d a_i / d t^2`` of :func:`tangent_coefficients` (the same series below ``_SERIES_T2``).

    ``a1' = (8 cos t - 8 + 5 t sin t - t^2 cos t) / (4 t^4)``, ``a3' = a1' / t^2``;
    ``a2' = (15 sin t - 8 t - 7 t cos t - t^2 sin t) / (4 t^5)``, ``a4' = a2' / t^2``.
    """
    if t2.real < _SERIES_T2:
        return (_series_derivative(_A1, t2), _series_derivative(_A2, t2), _series_derivative(_A3, t2),
                _series_derivative(_A4, t2))
    t = np.sqrt(t2)
    c = np.cos(t)
    s = np.sin(t)
    d1 = (8.0 * c - 8.0 + 5.0 * t * s - t2 * c) / (4.0 * t2 * t2)
    d2 = (15.0 * s - 8.0 * t - 7.0 * t * c - t2 * s) / (4.0 * t2 * t2 * t)
    return d1, d2, d1 / t2, d2 / t2


@njit(inline="always")
def ad_into(a, b, out):
    """``out = ad_a b`` in place."""
    o0 = a[1] * b[2] - a[2] * b[1]
    o1 = a[2] * b[0] - a[0] * b[2]
    o2 = a[0] * b[1] - a[1] * b[0]
    o3 = a[1] * b[5] - a[2] * b[4] + a[4] * b[2] - a[5] * b[1]
    o4 = a[2] * b[3] - a[0] * b[5] + a[5] * b[0] - a[3] * b[2]
    o5 = a[0] * b[4] - a[1] * b[3] + a[3] * b[1] - a[4] * b[0]
    out[0] = o0
    out[1] = o1
    out[2] = o2
    out[3] = o3
    out[4] = o4
    out[5] = o5
