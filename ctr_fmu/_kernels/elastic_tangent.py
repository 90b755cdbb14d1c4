"""Exact Jacobian ``dK/dq`` of the generalised elastic force of :mod:`ctr_fmu._kernels.elastic`.

Forward-mode differentiation written out by hand: every quantity of a Gauss point of
:func:`~ctr_fmu._kernels.elastic.elastic_force` carries its gradient over all of q (a dense row of
``nq`` entries), and each update ``K[r] += s phi(X)`` of the elastic force becomes

    dK[r, :] += phi(X) ds/dq + s phi'(X) dX/dq,

where the Gauss abscissa ``X`` moves with D1, D2 (the grid of its section is stretched by the
insertions, docs/model.md §5.3). Strains ``xi = phi(X) . q_b`` have gradient ``phi(X)`` on the block's
columns plus ``(phi'(X) . q_b) dX/dD`` on the D columns; the energy variant's grid terms
``1/2 [dh/dq e + h de/dX dX/dq]`` are differentiated the same way, which needs the second
derivatives of the strains and of the precurvature in X. ``theta_base`` (docs/model.md §3) does not depend
on X: its Hessian enters once per section (:func:`add_theta_base_hessian`).
"""

import numpy as np

from ._jit import njit
from .layout import (
    B12,
    B13,
    B21,
    B24,
    BLOCK_SECTION,
    BT2,
    BT3,
    FP_EI,
    FP_GJ,
    FP_L,
    FP_PC,
    IP_EXA,
    IP_M,
    IP_N,
    IP_OFF,
    PC_STRIDE,
    precurvature,
    tube_constant,
)
from .strain import GAUSS, angle_gradient, block_basis, mode_value

# rows of the gradient scratch ``G`` (one per differentiated quantity)
N_GRAD = 40
NL_ELASTIC = 48  # >= 3 + 4 m_max: local columns of S3 (D, q13, qt3, theta)


@njit(inline="always")
def precurvature_second(fp, tube, X):
    """``(d^2 k_y/dX^2, d^2 k_z/dX^2)`` of ``tube``'s precurvature (layout.precurvature's k'')."""
    base = FP_PC + PC_STRIDE * tube
    s = X - fp[base]
    if s < 0.0:
        return 0.0, 0.0
    k = 0.0
    dk = 0.0
    ddk = 0.0
    for i in range(7, -1, -1):
        ddk = ddk * s + 2.0 * dk
        dk = dk * s + k
        k = k * s + fp[base + 3 + i]
    return -fp[base + 2] * ddk, fp[base + 1] * ddk


@njit(inline="always")
def mode_gradient(out, q, ip, b, mode, m, vec, dvec, dX0, dX1):
    """Value ``vec . q_b[mode]`` of a strain at a moving abscissa X, and its gradient in ``out``:
    ``vec`` on the block's columns, ``(dvec . q_b[mode]) dX/dD`` on the D columns."""
    for j in range(out.shape[0]):
        out[j] = 0.0
    off = ip[IP_OFF + b] + mode * m
    for i in range(m):
        out[off + i] = vec[i]
    d = mode_value(q, ip, b, mode, m, dvec)
    out[0] += d * dX0
    out[1] += d * dX1
    return mode_value(q, ip, b, mode, m, vec)


@njit(inline="always")
def _rows(dK, off, m, vec, dvec, s, gs, dX0, dX1):
    """Derivative of ``K[off + i] += s vec_i(X)``: ``dK[off + i] += vec_i ds + s vec_i' dX``."""
    nq = gs.shape[0]
    for i in range(m):
        r = off + i
        v = vec[i]
        for j in range(nq):
            dK[r, j] += v * gs[j]
        dK[r, 0] += s * dvec[i] * dX0
        dK[r, 1] += s * dvec[i] * dX1


@njit(inline="always")
def _scaled(out, a, x, dw0, dw1, s):
    """``out = a x`` plus ``s dw`` on the D columns: the gradient of ``w a`` for a weight ``w``."""
    for j in range(out.shape[0]):
        out[j] = a * x[j]
    out[0] += s * dw0
    out[1] += s * dw1


@njit
def add_theta_base_hessian(q, ip, fp, scale, M, work):
    """``M += scale * d^2 theta_base/dq^2`` (theta_base of :func:`~ctr_fmu._kernels.strain.theta_base`).

    ``theta_base = a2 - a1 + (Psi21(dD) - Psi21(0)) q21 + (Psi_t2(D2) - Psi_t2(dD)) qt2
    - Psi_t3(D2) qt3`` with ``dD = D2 - D1``: only (block, D) and (D, D) entries.
    """
    D2 = q[1]
    dD = D2 - q[0]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    # (Psi21(dD) q21): d/dD_j = phi21(dD) q21 (-1, +1)_j
    m = block_basis(ip, fp, B21, dD, val, der, der2, anti)
    off = ip[IP_OFF + B21]
    for i in range(m):
        v = scale * val[i]
        M[off + i, 0] -= v
        M[0, off + i] -= v
        M[off + i, 1] += v
        M[1, off + i] += v
    dd = scale * mode_value(q, ip, B21, 0, m, der)
    M[0, 0] += dd
    M[0, 1] -= dd
    M[1, 0] -= dd
    M[1, 1] += dd
    # Psi_t2(D2) qt2
    off = ip[IP_OFF + BT2]
    m = block_basis(ip, fp, BT2, D2, val, der, der2, anti)
    for i in range(m):
        M[off + i, 1] += scale * val[i]
        M[1, off + i] += scale * val[i]
    M[1, 1] += scale * mode_value(q, ip, BT2, 0, m, der)
    # -Psi_t2(dD) qt2
    m = block_basis(ip, fp, BT2, dD, val, der, der2, anti)
    for i in range(m):
        v = scale * val[i]
        M[off + i, 0] += v
        M[0, off + i] += v
        M[off + i, 1] -= v
        M[1, off + i] -= v
    dd = scale * mode_value(q, ip, BT2, 0, m, der)
    M[0, 0] -= dd
    M[0, 1] += dd
    M[1, 0] += dd
    M[1, 1] -= dd
    # -Psi_t3(D2) qt3
    off = ip[IP_OFF + BT3]
    m = block_basis(ip, fp, BT3, D2, val, der, der2, anti)
    for i in range(m):
        M[off + i, 1] -= scale * val[i]
        M[1, off + i] -= scale * val[i]
    M[1, 1] -= scale * mode_value(q, ip, BT3, 0, m, der)


@njit
def _guide_tube_torsion_tangent(q, ip, fp, variant_energy, dK, work, G, tube_is_outer):
    """Derivative of :func:`~ctr_fmu._kernels.elastic._guide_tube_torsion` (S1 tube 2 or S2 tube 1)."""
    D1 = q[0]
    D2 = q[1]
    if tube_is_outer:
        N = ip[IP_N + 1]
        h = D1 / N
        dh1, dh2 = 1.0 / N, 0.0
        b = B12
        GJ = tube_constant(fp, 0, FP_GJ)
        EI = tube_constant(fp, 0, FP_EI)
        tube = 0
    else:
        N = ip[IP_N + 0]
        h = (D2 - D1) / N
        dh1, dh2 = -1.0 / N, 1.0 / N
        b = B21
        GJ = tube_constant(fp, 1, FP_GJ)
        EI = tube_constant(fp, 1, FP_EI)
        tube = 1
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    off = ip[IP_OFF + b]
    nq = q.shape[0]
    gkx, gkxd, gs, gf = G[0], G[1], G[2], G[3]
    w = 0.5 * h
    for k in range(N):
        for c in GAUSS:
            X = (k + c) * h
            dX0 = (k + c) * dh1
            dX1 = (k + c) * dh2
            m = block_basis(ip, fp, b, X, val, der, der2, anti)
            kx = mode_gradient(gkx, q, ip, b, 0, m, val, der, dX0, dX1)
            # K[off + i] += w GJ kx val_i
            _scaled(gs, w * GJ, gkx, 0.5 * dh1, 0.5 * dh2, GJ * kx)
            _rows(dK, off, m, val, der, w * GJ * kx, gs, dX0, dX1)
            if variant_energy:
                # K[0:2] += 1/2 dh (e + X de/dX)
                kxd = mode_gradient(gkxd, q, ip, b, 0, m, der, der2, dX0, dX1)
                ky0, kz0, dky0, dkz0 = precurvature(fp, tube, X)
                ddky0, ddkz0 = precurvature_second(fp, tube, X)
                kk = ky0 * dky0 + kz0 * dkz0
                dedX = GJ * kx * kxd + EI * kk
                for j in range(nq):
                    gf[j] = GJ * kx * gkx[j] + X * GJ * (kxd * gkx[j] + kx * gkxd[j])
                t = EI * kk + dedX + X * EI * (dky0 * dky0 + dkz0 * dkz0 + ky0 * ddky0 + kz0 * ddkz0)
                gf[0] += t * dX0
                gf[1] += t * dX1
                for j in range(nq):
                    dK[0, j] += 0.5 * dh1 * gf[j]
                    dK[1, j] += 0.5 * dh2 * gf[j]


@njit
def _guide_inner_over_outer_tangent(q, ip, fp, variant_energy, dK, work, work2, G):
    """Derivative of :func:`~ctr_fmu._kernels.elastic._guide_inner_over_outer` (tube 2 in S2)."""
    D1 = q[0]
    D2 = q[1]
    dD = D2 - D1
    N = ip[IP_N + 1]
    h = D1 / N
    dh1 = 1.0 / N
    w = 0.5 * h
    GJ = tube_constant(fp, 1, FP_GJ)
    EI = tube_constant(fp, 1, FP_EI)
    nq = q.shape[0]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    tv, td, td2, ta = work2[0], work2[1], work2[2], work2[3]
    o12 = ip[IP_OFF + B12]
    ot2 = ip[IP_OFF + BT2]
    gk1x, gdk1x, gt2, gdt2, gs, gsl, gde, gdedX = G[0], G[1], G[2], G[3], G[4], G[5], G[6], G[7]
    for k in range(N):
        for c in GAUSS:
            X1 = (k + c) * h
            X2 = X1 + dD
            f1 = (k + c) / N  # dX1/dD1; dX2/dD = (f1 - 1, 1)
            m = block_basis(ip, fp, B12, X1, val, der, der2, anti)
            mt = block_basis(ip, fp, BT2, X2, tv, td, td2, ta)
            k1x = mode_gradient(gk1x, q, ip, B12, 0, m, val, der, f1, 0.0)
            dk1x = mode_gradient(gdk1x, q, ip, B12, 0, m, der, der2, f1, 0.0)
            t2 = mode_gradient(gt2, q, ip, BT2, 0, mt, tv, td, f1 - 1.0, 1.0)
            dt2 = mode_gradient(gdt2, q, ip, BT2, 0, mt, td, td2, f1 - 1.0, 1.0)
            kx = k1x + t2
            mx = GJ * kx
            # s = w mx: ds = mx dw + w GJ (dk1x + dt2)
            for j in range(nq):
                gs[j] = w * GJ * (gk1x[j] + gt2[j])
            gs[0] += mx * 0.5 * dh1
            _rows(dK, o12, m, val, der, w * mx, gs, f1, 0.0)
            _rows(dK, ot2, mt, tv, td, w * mx, gs, f1 - 1.0, 1.0)
            # K[0] += w mx dk1x, K[1] -= w mx dk1x
            for j in range(nq):
                gsl[j] = dk1x * gs[j] + w * mx * gdk1x[j]
                dK[0, j] += gsl[j]
                dK[1, j] -= gsl[j]
            if variant_energy:
                ky0, kz0, dky0, dkz0 = precurvature(fp, 1, X2)
                ddky0, ddkz0 = precurvature_second(fp, 1, X2)
                kk = ky0 * dky0 + kz0 * dkz0
                dedX = mx * (dk1x + dt2) + EI * kk
                t = EI * (dky0 * dky0 + dkz0 * dkz0 + ky0 * ddky0 + kz0 * ddkz0)
                for j in range(nq):
                    gkx = gk1x[j] + gt2[j]
                    gde[j] = mx * gkx
                    gdedX[j] = GJ * gkx * (dk1x + dt2) + mx * (gdk1x[j] + gdt2[j])
                gde[0] += EI * kk * (f1 - 1.0)
                gde[1] += EI * kk
                gdedX[0] += t * (f1 - 1.0)
                gdedX[1] += t
                # K[0] += 1/2 (e/N + h dedX (f1 - 1)), K[1] += 1/2 h dedX
                for j in range(nq):
                    dK[0, j] += 0.5 * (gde[j] / N + (f1 - 1.0) * h * gdedX[j])
                    dK[1, j] += 0.5 * h * gdedX[j]
                dK[0, 0] += 0.5 * (f1 - 1.0) * dh1 * dedX
                dK[1, 0] += 0.5 * dh1 * dedX


@njit(inline="always")
def _lglob(l, m, oa, ob):
    """Global column of local column l: 0, 1 = D1, D2; then block a (3m), then block b (m)."""
    if l < 2:
        return l
    if l < 2 + 3 * m:
        return oa + l - 2
    return ob + l - 2 - 3 * m


@njit(inline="always")
def _local_gradient(out, nl, loc, q, ip, b, mode, m, vec, dvec, dX0, dX1):
    """:func:`mode_gradient` on a section's local columns (block's functions at ``loc``)."""
    for j in range(nl):
        out[j] = 0.0
    for i in range(m):
        out[loc + i] = vec[i]
    d = mode_value(q, ip, b, mode, m, dvec)
    out[0] += d * dX0
    out[1] += d * dX1
    return mode_value(q, ip, b, mode, m, vec)


@njit(inline="always")
def _local_rows(dKl, r0, m, vec, dvec, s, gs, dX0, dX1, nl):
    """:func:`_rows` on local rows and columns."""
    for i in range(m):
        r = r0 + i
        v = vec[i]
        for j in range(nl):
            dKl[r, j] += v * gs[j]
        dKl[r, 0] += s * dvec[i] * dX0
        dKl[r, 1] += s * dvec[i] * dX1


@njit
def _scatter_local(dK, dKl, nr, nc, m, oa, ob, theta_col, dth):
    """``dK[rows, cols] += dKl`` for local rows/columns (:func:`_lglob`); the local column
    ``theta_col`` (if >= 0) is the coefficient of the dense row ``dtheta_base/dq``."""
    nq = dK.shape[1]
    for r in range(nr):
        gr = _lglob(r, m, oa, ob)
        for c in range(nc):
            dK[gr, _lglob(c, m, oa, ob)] += dKl[r, c]
        if theta_col >= 0:
            t = dKl[r, theta_col]
            for j in range(nq):
                dK[gr, j] += t * dth[j]


@njit
def _exterior_overlap_tangent(q, ip, fp, variant_energy, dK, work, work2, dth, G, dKl):
    """Derivative of :func:`~ctr_fmu._kernels.elastic._exterior_overlap` (S3, both tubes).

    Local columns: D1, D2, q13 (3m), qt3 (m) and, last, the coefficient of
    ``dtheta_base/dq`` (every S3 strain depends on the other coordinates only through theta).
    """
    D1 = q[0]
    D2 = q[1]
    dD = D2 - D1
    L1 = tube_constant(fp, 0, FP_L)
    N = ip[IP_N + 2]
    h = (L1 - D1) / N
    dh1 = -1.0 / N
    w = 0.5 * h
    dw1 = 0.5 * dh1
    GJ1, EI1 = tube_constant(fp, 0, FP_GJ), tube_constant(fp, 0, FP_EI)
    GJ2, EI2 = tube_constant(fp, 1, FP_GJ), tube_constant(fp, 1, FP_EI)
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    tv, td, td2, ta = work2[0], work2[1], work2[2], work2[3]
    o13 = ip[IP_OFF + B13]
    ot3 = ip[IP_OFF + BT3]
    m = ip[IP_M + BLOCK_SECTION[B13]]
    mt3 = ip[IP_M + BLOCK_SECTION[BT3]]
    lt3 = 2 + 3 * m  # local offset of qt3
    lth = lt3 + mt3  # local theta column
    nl = lth + 1
    nr = lth  # local rows: D1, D2, q13, qt3
    nq = q.shape[0]
    th0 = angle_gradient(q, ip, fp, ip[IP_EXA + 1], dth, work2)
    for r in range(nr):
        for j in range(nl):
            dKl[r, j] = 0.0
    gk1x, gk1y, gk1z = G[0], G[1], G[2]
    gd1x, gd1y, gd1z = G[3], G[4], G[5]
    gth, gt1, gt2 = G[6], G[7], G[8]
    gr1, gr2 = G[9], G[10]
    gm2x, gm2y, gm2z = G[11], G[12], G[13]
    gby, gbz = G[14], G[15]
    gs, gsl_sum, gtq, gtq_sum = G[16], G[17], G[18], G[19]
    gsa, gsb = G[20], G[21]
    ge, gde, gs1, gs2 = G[22], G[23], G[24], G[25]
    for j in range(nl):
        gsl_sum[j] = 0.0
        gtq_sum[j] = 0.0
    S_tq = 0.0
    for k in range(N):
        for c in GAUSS:
            X1 = D1 + (k + c) * h
            X2 = X1 + dD
            f1 = 1.0 - (k + c) / N  # dX1/dD1; dX2/dD = (f1 - 1, 1)
            f2 = f1 - 1.0
            m = block_basis(ip, fp, B13, X1, val, der, der2, anti)
            k1x = _local_gradient(gk1x, nl, 2, q, ip, B13, 0, m, val, der, f1, 0.0)
            k1y = _local_gradient(gk1y, nl, 2 + m, q, ip, B13, 1, m, val, der, f1, 0.0)
            k1z = _local_gradient(gk1z, nl, 2 + 2 * m, q, ip, B13, 2, m, val, der, f1, 0.0)
            d1x = _local_gradient(gd1x, nl, 2, q, ip, B13, 0, m, der, der2, f1, 0.0)
            d1y = _local_gradient(gd1y, nl, 2 + m, q, ip, B13, 1, m, der, der2, f1, 0.0)
            d1z = _local_gradient(gd1z, nl, 2 + 2 * m, q, ip, B13, 2, m, der, der2, f1, 0.0)
            # tube 1
            ky0, kz0, dky0, dkz0 = precurvature(fp, 0, X1)
            m1x = GJ1 * k1x
            m1y = EI1 * (k1y - ky0)
            m1z = EI1 * (k1z - kz0)
            # tube 2
            mt = block_basis(ip, fp, BT3, X2, tv, td, td2, ta)
            otv = _local_gradient(gth, nl, lt3, q, ip, BT3, 0, mt, ta, tv, f2, 1.0)
            theta = th0 + otv
            gth[lth] = 1.0
            t1 = _local_gradient(gt1, nl, lt3, q, ip, BT3, 0, mt, tv, td, f2, 1.0)
            t2 = _local_gradient(gt2, nl, lt3, q, ip, BT3, 0, mt, td, td2, f2, 1.0)
            ct = np.cos(theta)
            st = np.sin(theta)
            r1 = ct * k1y + st * k1z
            r2 = -st * k1y + ct * k1z
            ay0, az0, day0, daz0 = precurvature(fp, 1, X2)
            m2x = GJ2 * (k1x + t1)
            m2y = EI2 * (r1 - ay0)
            m2z = EI2 * (r2 - az0)
            by = ct * m2y - st * m2z
            bz = st * m2y + ct * m2z
            for j in range(nl):
                gr1[j] = ct * gk1y[j] + st * gk1z[j] + r2 * gth[j]
                gr2[j] = -st * gk1y[j] + ct * gk1z[j] - r1 * gth[j]
                gm2x[j] = GJ2 * (gk1x[j] + gt1[j])
                gm2y[j] = EI2 * gr1[j]
                gm2z[j] = EI2 * gr2[j]
            gm2y[0] -= EI2 * day0 * f2
            gm2y[1] -= EI2 * day0
            gm2z[0] -= EI2 * daz0 * f2
            gm2z[1] -= EI2 * daz0
            for j in range(nl):
                gby[j] = ct * gm2y[j] - st * gm2z[j] - bz * gth[j]
                gbz[j] = st * gm2y[j] + ct * gm2z[j] + by * gth[j]
            # K[o13 + a m + i] += w (m1_a + b_a) val_i, mode by mode
            for a in range(3):
                if a == 0:
                    Ma = m1x + m2x
                    for j in range(nl):
                        gs[j] = w * (GJ1 * gk1x[j] + gm2x[j])
                elif a == 1:
                    Ma = m1y + by
                    for j in range(nl):
                        gs[j] = w * (EI1 * gk1y[j] + gby[j])
                    gs[0] -= w * EI1 * dky0 * f1
                else:
                    Ma = m1z + bz
                    for j in range(nl):
                        gs[j] = w * (EI1 * gk1z[j] + gbz[j])
                    gs[0] -= w * EI1 * dkz0 * f1
                gs[0] += Ma * dw1
                _local_rows(dKl, 2 + a * m, m, val, der, w * Ma, gs, f1, 0.0, nl)
            # sliding of tube 2 along tube 1: K[0] += w sl, K[1] -= w sl
            sl = m2x * d1x + by * d1y + bz * d1z
            for j in range(nl):
                gsl_sum[j] += w * (gm2x[j] * d1x + m2x * gd1x[j] + gby[j] * d1y + by * gd1y[j]
                                   + gbz[j] * d1z + bz * gd1z[j])
            gsl_sum[0] += sl * dw1
            # torsional coupling: K += w tq dtheta_base, K[ot3 + i] += w (tq ta_i + m2x tv_i)
            tq = m2y * r2 - m2z * r1
            for j in range(nl):
                gtq[j] = gm2y[j] * r2 + m2y * gr2[j] - gm2z[j] * r1 - m2z * gr1[j]
                gtq_sum[j] += w * gtq[j]
                gsa[j] = w * gtq[j]
                gsb[j] = w * gm2x[j]
            gtq_sum[0] += tq * dw1
            gsa[0] += tq * dw1
            gsb[0] += m2x * dw1
            S_tq += w * tq
            for i in range(mt):
                r = lt3 + i
                for j in range(nl):
                    dKl[r, j] += ta[i] * gsa[j] + tv[i] * gsb[j]
                e = w * (tq * tv[i] + m2x * td[i])
                dKl[r, 0] += e * f2
                dKl[r, 1] += e
            if variant_energy:
                ddky0, ddkz0 = precurvature_second(fp, 0, X1)
                dday0, ddaz0 = precurvature_second(fp, 1, X2)
                # tube 1: K[0] += 1/2 (-e1/N + h de1 f1)
                de1 = m1x * d1x + m1y * (d1y - dky0) + m1z * (d1z - dkz0)
                for j in range(nl):
                    ge[j] = m1x * gk1x[j] + m1y * gk1y[j] + m1z * gk1z[j]
                    gde[j] = (GJ1 * gk1x[j] * d1x + m1x * gd1x[j] + EI1 * gk1y[j] * (d1y - dky0) + m1y * gd1y[j]
                              + EI1 * gk1z[j] * (d1z - dkz0) + m1z * gd1z[j])
                ge[0] -= (m1y * dky0 + m1z * dkz0) * f1
                gde[0] -= (EI1 * (dky0 * (d1y - dky0) + dkz0 * (d1z - dkz0)) + m1y * ddky0 + m1z * ddkz0) * f1
                for j in range(nl):
                    dKl[0, j] += 0.5 * (-ge[j] / N + f1 * h * gde[j])
                dKl[0, 0] += 0.5 * f1 * dh1 * de1
                # tube 2: K[0] += 1/2 (-e2/N + h de2 f2), K[1] += 1/2 h de2
                s1 = ct * d1y + st * d1z + t1 * r2
                s2 = -st * d1y + ct * d1z - t1 * r1
                de2 = m2x * (d1x + t2) + m2y * (s1 - day0) + m2z * (s2 - daz0)
                u1 = -st * d1y + ct * d1z
                u2 = ct * d1y + st * d1z
                for j in range(nl):
                    gs1[j] = ct * gd1y[j] + st * gd1z[j] + u1 * gth[j] + r2 * gt1[j] + t1 * gr2[j]
                    gs2[j] = -st * gd1y[j] + ct * gd1z[j] - u2 * gth[j] - r1 * gt1[j] - t1 * gr1[j]
                gs1[0] -= dday0 * f2
                gs1[1] -= dday0
                gs2[0] -= ddaz0 * f2
                gs2[1] -= ddaz0
                for j in range(nl):
                    ge[j] = m2x * (gk1x[j] + gt1[j]) + m2y * gr1[j] + m2z * gr2[j]
                    gde[j] = (gm2x[j] * (d1x + t2) + m2x * (gd1x[j] + gt2[j]) + gm2y[j] * (s1 - day0)
                              + m2y * gs1[j] + gm2z[j] * (s2 - daz0) + m2z * gs2[j])
                ge[0] -= (m2y * day0 + m2z * daz0) * f2
                ge[1] -= m2y * day0 + m2z * daz0
                for j in range(nl):
                    dKl[0, j] += 0.5 * (-ge[j] / N + f2 * h * gde[j])
                    dKl[1, j] += 0.5 * h * gde[j]
                dKl[0, 0] += 0.5 * f2 * dh1 * de2
                dKl[1, 0] += 0.5 * dh1 * de2
    for j in range(nl):
        dKl[0, j] += gsl_sum[j]
        dKl[1, j] -= gsl_sum[j]
    _scatter_local(dK, dKl, nr, nl - 1, m, o13, ot3, lth, dth)
    # K += S_tq dtheta_base: dK[i] += dtheta_i dS_tq + S_tq d^2 theta_base
    for i in range(nq):
        if dth[i] != 0.0:
            di = dth[i]
            for c in range(nl - 1):
                dK[i, _lglob(c, m, o13, ot3)] += di * gtq_sum[c]
            t = di * gtq_sum[lth]
            for j in range(nq):
                dK[i, j] += t * dth[j]
    add_theta_base_hessian(q, ip, fp, S_tq, dK, work2)


@njit
def _exterior_inner_tangent(q, ip, fp, variant_energy, dK, work, G, dKl):
    """Derivative of :func:`~ctr_fmu._kernels.elastic._exterior_inner` (S4, tube 2 alone); local
    columns D1, D2, q24."""
    D1 = q[0]
    D2 = q[1]
    L1 = tube_constant(fp, 0, FP_L)
    L2 = tube_constant(fp, 1, FP_L)
    b4 = L1 + D2 - D1
    N = ip[IP_N + 3]
    h = (L2 - b4) / N
    dh1, dh2 = 1.0 / N, -1.0 / N
    w = 0.5 * h
    GJ, EI = tube_constant(fp, 1, FP_GJ), tube_constant(fp, 1, FP_EI)
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    o24 = ip[IP_OFF + B24]
    m = ip[IP_M + BLOCK_SECTION[B24]]
    nl = 2 + 3 * m
    for r in range(nl):
        for j in range(nl):
            dKl[r, j] = 0.0
    gkx, gky, gkz, gdx, gdy, gdz, gs, ge, gde = G[0], G[1], G[2], G[3], G[4], G[5], G[6], G[7], G[8]
    for k in range(N):
        for c in GAUSS:
            X2 = b4 + (k + c) * h
            f = 1.0 - (k + c) / N  # dX2/dD = (-f, f)
            m = block_basis(ip, fp, B24, X2, val, der, der2, anti)
            kx = _local_gradient(gkx, nl, 2, q, ip, B24, 0, m, val, der, -f, f)
            ky = _local_gradient(gky, nl, 2 + m, q, ip, B24, 1, m, val, der, -f, f)
            kz = _local_gradient(gkz, nl, 2 + 2 * m, q, ip, B24, 2, m, val, der, -f, f)
            ky0, kz0, dky0, dkz0 = precurvature(fp, 1, X2)
            mx = GJ * kx
            my = EI * (ky - ky0)
            mz = EI * (kz - kz0)
            for a in range(3):
                if a == 0:
                    Ma = mx
                    _scaled(gs, w * GJ, gkx, 0.5 * dh1, 0.5 * dh2, Ma)
                elif a == 1:
                    Ma = my
                    _scaled(gs, w * EI, gky, 0.5 * dh1, 0.5 * dh2, Ma)
                    gs[0] += w * EI * dky0 * f
                    gs[1] -= w * EI * dky0 * f
                else:
                    Ma = mz
                    _scaled(gs, w * EI, gkz, 0.5 * dh1, 0.5 * dh2, Ma)
                    gs[0] += w * EI * dkz0 * f
                    gs[1] -= w * EI * dkz0 * f
                _local_rows(dKl, 2 + a * m, m, val, der, w * Ma, gs, -f, f, nl)
            if variant_energy:
                dx = _local_gradient(gdx, nl, 2, q, ip, B24, 0, m, der, der2, -f, f)
                dy = _local_gradient(gdy, nl, 2 + m, q, ip, B24, 1, m, der, der2, -f, f)
                dz = _local_gradient(gdz, nl, 2 + 2 * m, q, ip, B24, 2, m, der, der2, -f, f)
                ddky0, ddkz0 = precurvature_second(fp, 1, X2)
                de = mx * dx + my * (dy - dky0) + mz * (dz - dkz0)
                for j in range(nl):
                    ge[j] = mx * gkx[j] + my * gky[j] + mz * gkz[j]
                    gde[j] = (GJ * gkx[j] * dx + mx * gdx[j] + EI * gky[j] * (dy - dky0) + my * gdy[j]
                              + EI * gkz[j] * (dz - dkz0) + mz * gdz[j])
                t1 = my * dky0 + mz * dkz0
                t2 = EI * (dky0 * (dy - dky0) + dkz0 * (dz - dkz0)) + my * ddky0 + mz * ddkz0
                ge[0] += t1 * f
                ge[1] -= t1 * f
                gde[0] += t2 * f
                gde[1] -= t2 * f
                # K[0] += 1/2 (e/N - h de f), K[1] = -that
                for j in range(nl):
                    v = 0.5 * (ge[j] / N - f * h * gde[j])
                    dKl[0, j] += v
                    dKl[1, j] -= v
                v0 = -0.5 * f * dh1 * de
                v1 = -0.5 * f * dh2 * de
                dKl[0, 0] += v0
                dKl[0, 1] += v1
                dKl[1, 0] -= v0
                dKl[1, 1] -= v1
    _scatter_local(dK, dKl, nl, nl, m, o24, o24, -1, dK[0])


@njit
def elastic_jacobian(q, ip, fp, variant_energy, dK, work, work2, dth, G, dKl):
    """Fill ``dK`` (nq x nq, zeroed here) with dK/dq of :func:`~ctr_fmu._kernels.elastic.elastic_force`.

    ``work``/``work2`` are (4, m_max) scratch arrays, ``dth`` an nq vector, ``G`` an
    ``(N_GRAD, nq)`` gradient scratch and ``dKl`` a local (NL_ELASTIC, NL_ELASTIC) block.
    """
    dK[:, :] = 0.0
    _guide_tube_torsion_tangent(q, ip, fp, variant_energy, dK, work, G, False)
    _guide_tube_torsion_tangent(q, ip, fp, variant_energy, dK, work, G, True)
    _guide_inner_over_outer_tangent(q, ip, fp, variant_energy, dK, work, work2, G)
    _exterior_overlap_tangent(q, ip, fp, variant_energy, dK, work, work2, dth, G, dKl)
    _exterior_inner_tangent(q, ip, fp, variant_energy, dK, work, G, dKl)
