"""Strain fields of the sections and the relative twist angles (seed eqs. 6-9; docs/model.md §2.3-3,
docs/ntubes.md §5).

All functions are compiled kernels over the flat layout of :mod:`ctr_fmu._kernels.layout` and accept
real or complex ``q`` (complex-step differentiation).
"""

import numpy as np

from ._jit import njit
from .bases import basis_eval
from .layout import (
    FP_C,
    FP_EXA,
    FP_S,
    IP_BSEC,
    IP_EX,
    IP_KIND,
    IP_M,
    IP_NT,
    IP_OFF,
    IP_TERM_FP,
    IP_TERM_IP,
    MAX_TUBES,
    TERM_STRIDE,
    affine_value,
)

GAUSS = (0.5 - np.sqrt(3.0) / 6.0, 0.5 + np.sqrt(3.0) / 6.0)


@njit(inline="always")
def block_basis(ip, fp, b, X, val, der, der2, anti):
    """Evaluate block ``b``'s basis at ``X``; return the number of functions per mode."""
    m = ip[IP_M + ip[IP_BSEC + b]]
    basis_eval(ip[IP_KIND], X, fp[FP_C + b], fp[FP_S + b], m, val, der, der2, anti)
    return m


@njit(inline="always")
def mode_value(q, ip, b, mode, m, vec):
    """``vec . q_block[mode]`` for the already-evaluated basis vector ``vec`` of block ``b``."""
    off = ip[IP_OFF + b] + mode * m
    s = 0.0 * q[0]
    for i in range(m):
        s += vec[i] * q[off + i]
    return s


@njit(inline="always")
def mode_values(q, ip, b, mode, m, basis):
    """``(phi . q_block[mode], phi' . q_block[mode], phi'' . q_block[mode])`` for the basis rows
    ``basis[0:3]`` of block ``b`` as :func:`block_basis` leaves them (values, first and second
    X-derivatives): a strain and its two X-derivatives in one pass over the coordinates."""
    off = ip[IP_OFF + b] + mode * m
    v, d, dd = basis[0], basis[1], basis[2]
    s0 = 0.0 * q[0]
    s1 = 0.0 * q[0]
    s2 = 0.0 * q[0]
    for i in range(m):
        x = q[off + i]
        s0 += v[i] * x
        s1 += d[i] * x
        s2 += dd[i] * x
    return s0, s1, s2


@njit
def angle_value(q, ip, fp, e, work):
    """Value of angle ``e`` of the angle table (docs/ntubes.md §5.2):
    ``sum_j c_j aj + sum sign Psi_block(X) . q_block``, each X affine in D."""
    n = ip[IP_NT]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    v = 0.0 * q[0]
    for j in range(n):
        v += fp[FP_EXA + MAX_TUBES * e + j] * q[n + j]
    t0 = ip[IP_EX + 2 * e]
    for t in range(t0, t0 + ip[IP_EX + 2 * e + 1]):
        b = ip[ip[IP_TERM_IP] + t]
        at = ip[IP_TERM_FP] + TERM_STRIDE * t
        m = block_basis(ip, fp, b, affine_value(fp, at + 1, q, n), val, der, der2, anti)
        v += fp[at] * mode_value(q, ip, b, 0, m, anti)
    return v


@njit
def angle_gradient(q, ip, fp, e, grad, work):
    """Value of angle ``e`` and its gradient over q in ``grad`` (overwritten): ``sign anti_i`` on the
    block's columns, ``sign (phi(X) . q_block) dX/dD_j`` on the D columns (the point moves with D)."""
    n = ip[IP_NT]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    for i in range(grad.shape[0]):
        grad[i] = 0.0
    v = 0.0 * q[0]
    for j in range(n):
        c = fp[FP_EXA + MAX_TUBES * e + j]
        v += c * q[n + j]
        grad[n + j] = c
    t0 = ip[IP_EX + 2 * e]
    for t in range(t0, t0 + ip[IP_EX + 2 * e + 1]):
        b = ip[ip[IP_TERM_IP] + t]
        at = ip[IP_TERM_FP] + TERM_STRIDE * t
        sign = fp[at]
        m = block_basis(ip, fp, b, affine_value(fp, at + 1, q, n), val, der, der2, anti)
        v += sign * mode_value(q, ip, b, 0, m, anti)
        off = ip[IP_OFF + b]
        for i in range(m):
            grad[off + i] += sign * anti[i]
        k = sign * mode_value(q, ip, b, 0, m, val)
        for j in range(n):
            grad[j] += k * fp[at + 2 + j]
    return v


@njit
def angle_hessian(q, ip, fp, e, scale, M, work):
    """``M += scale d^2(angle e)/dq^2``: per term ``sign Psi(X) . q_block`` with ``X = c0 + sum_j c_j Dj``,
    ``sign phi_i(X) c_j`` in the (block, D_j) entries and ``sign (phi'(X) . q_block) c_j c_k`` in the
    (D_j, D_k) ones (the a and block-block entries vanish)."""
    n = ip[IP_NT]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    t0 = ip[IP_EX + 2 * e]
    for t in range(t0, t0 + ip[IP_EX + 2 * e + 1]):
        b = ip[ip[IP_TERM_IP] + t]
        at = ip[IP_TERM_FP] + TERM_STRIDE * t
        sign = scale * fp[at]
        m = block_basis(ip, fp, b, affine_value(fp, at + 1, q, n), val, der, der2, anti)
        off = ip[IP_OFF + b]
        dd = sign * mode_value(q, ip, b, 0, m, der)
        for j in range(n):
            cj = fp[at + 2 + j]
            if cj != 0.0:
                for i in range(m):
                    v = sign * val[i] * cj
                    M[off + i, j] += v
                    M[j, off + i] += v
                for k in range(n):
                    M[j, k] += dd * cj * fp[at + 2 + k]
