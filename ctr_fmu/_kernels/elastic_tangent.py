"""Exact Jacobian ``dK/dq`` of the generalised elastic force of :mod:`ctr_fmu._kernels.elastic`.

Forward-mode differentiation written out by hand, section by section over the section table
(docs/ntubes.md §5.5): every quantity of a Gauss point of :func:`~ctr_fmu._kernels.elastic._section`
carries its gradient over the section's **local columns**, the N insertions D, the section's own
blocks (contiguous in q) and, outside the guide, one column per inner tube t for the coefficient
of the dense row ``dA_t/dq`` (every exterior strain depends on the other coordinates only through
the angle base ``A_t``). Each update ``K[r] += s phi(X)`` of the elastic force becomes

    dK[r, :] += phi(X) ds/dq + s phi'(X) dX/dq,

where the Gauss abscissa ``X`` of each tube moves with D (the grid of its section is stretched by
the insertions, docs/model.md §5.2). Strains ``xi = phi(X) . q_b`` have gradient ``phi(X)`` on the
block's columns plus ``(phi'(X) . q_b) dX/dD`` on the D columns; the energy variant's grid terms
``1/2 [dh/dq e + h de/dX dX/dq]`` are differentiated the same way, which needs the second
derivatives of the strains and of the precurvature in X. The torsional coupling
``K += (sum w tq) dA_t/dq`` adds ``dA_t (x) d(sum w tq) + (sum w tq) d^2 A_t/dq^2``, the Hessian of
the angle (:func:`~ctr_fmu._kernels.strain.angle_hessian`).
"""

import numpy as np

from ..model.robot import MAX_PRECURVATURE_TERMS
from ._jit import njit
from .layout import (
    FP_EI,
    FP_GJ,
    FP_PC,
    IP_BW,
    IP_EXA,
    IP_M,
    IP_N,
    IP_NT,
    IP_OFF,
    IP_SB0,
    IP_SBB,
    MAX_TUBES,
    PC_STRIDE,
    length_rate,
    point_rate,
    precurvature,
    section_span,
    tube_constant,
)
from .strain import GAUSS, angle_gradient, angle_hessian, block_basis, mode_value

# rows of the gradient scratch ``G`` (one per differentiated quantity)
N_GRAD = 32
NL_ELASTIC = 2 * MAX_TUBES + (MAX_TUBES + 2) * 9  # >= N + (N + 2) m_max + N - 1: a section's local columns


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
    for i in range(MAX_PRECURVATURE_TERMS - 1, -1, -1):
        ddk = ddk * s + 2.0 * dk
        dk = dk * s + k
        k = k * s + fp[base + 3 + i]
    return -fp[base + 2] * ddk, fp[base + 1] * ddk


@njit(inline="always")
def _strain_gradient(out, loc, q, ip, b, mode, m, vec, dvec, rate, n):
    """Value ``vec . q_b[mode]`` of a strain at a moving material point (``rate[j] = dX/dD_j``) and
    its gradient on the local columns: ``vec`` at ``loc``, ``(dvec . q_b[mode]) dX/dD_j`` on the D
    columns; the other columns of ``out`` are left as they are (zero: set once per section or tube)."""
    for i in range(m):
        out[loc + i] = vec[i]
    d = mode_value(q, ip, b, mode, m, dvec)
    for j in range(n):
        out[j] = d * rate[j]
    return mode_value(q, ip, b, mode, m, vec)


@njit(inline="always")
def _local_rows(dKl, r0, m, vec, dvec, sv, gs, nl, rate):
    """Derivative of ``K[r0 + i] += sv vec_i(X)``: ``dKl[r0 + i] += vec_i gs + sv vec_i' dX/dD``
    (``rate`` zero beyond the D columns)."""
    for i in range(m):
        r = r0 + i
        v = vec[i]
        e = sv * dvec[i]
        for j in range(nl):
            dKl[r, j] += v * gs[j] + e * rate[j]


@njit
def _section_tangent(q, ip, fp, s, variant_energy, dK, work, work2, dA, G, dKl, gstq, th0, stq):
    """dK/dq of section s's terms of :func:`~ctr_fmu._kernels.elastic._section` (module docstring)."""
    n = ip[IP_NT]
    nq = q.shape[0]
    bt = ip[IP_SBB + s]
    bb = ip[IP_SB0 + s]
    width = ip[IP_BW + bb]
    exterior = s >= n
    nb = n - bt  # tubes in the section
    N = ip[IP_N + s]
    m = ip[IP_M + s]
    nbc = width * m + (nb - 1) * m  # the section's block columns
    nr = n + nbc  # local rows: D, blocks
    nl = nr + (nb - 1 if exterior else 0)  # local columns: and the angle bases
    ob = ip[IP_OFF + bb]
    xa, xb = section_span(q, ip, fp, s)
    h = (xb - xa) / N
    w = 0.5 * h
    GJb = tube_constant(fp, bt, FP_GJ)
    EIb = tube_constant(fp, bt, FP_EI)
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    tv, td, td2, ta = work2[0], work2[1], work2[2], work2[3]
    p = s - n
    for r in range(nr):
        for j in range(nl):
            dKl[r, j] = 0.0
    for t in range(bt + 1, n):
        stq[t] = 0.0
        for j in range(nl):
            gstq[t, j] = 0.0
        th0[t] = angle_gradient(q, ip, fp, ip[IP_EXA + p * MAX_TUBES + t], dA[t], work2) if exterior else 0.0
    gk0, gk1, gk2, gd0, gd1, gd2 = G[0], G[1], G[2], G[3], G[4], G[5]
    gmx, gmy, gmz, ge, gde = G[6], G[7], G[8], G[9], G[10]
    gM0, gM1, gM2 = G[12], G[13], G[14]
    gth, gt1, gt2, gr1, gr2 = G[15], G[16], G[17], G[18], G[19]
    gnx, gny, gnz, gwn, gtq = G[20], G[21], G[22], G[23], G[24]
    gs1, gs2 = G[26], G[27]
    dw, rb, rt = G[28], G[29], G[30]  # 1/2 dh/dD_j, dX_b/dD_j, dX_t/dD_j: zero beyond the D columns
    need_d = variant_energy or nb > 1
    for r in (0, 1, 2, 3, 4, 5, 28, 29, 30):  # the backbone's strains: zero outside their block and D
        for j in range(nl):
            G[r, j] = 0.0
    for j in range(n):
        dw[j] = 0.5 * length_rate(fp, s, j) / N
    for k in range(N):
        for c in GAUSS:
            f = (k + c) / N
            for j in range(n):
                rb[j] = point_rate(fp, s, f, bt, j)
            x = xa + (k + c) * h
            Xb = x + q[bt]
            block_basis(ip, fp, bb, Xb, val, der, der2, anti)
            k0 = _strain_gradient(gk0, n, q, ip, bb, 0, m, val, der, rb, n)
            k1 = 0.0
            k2 = 0.0
            d0 = 0.0
            d1 = 0.0
            d2 = 0.0
            if width == 3:
                k1 = _strain_gradient(gk1, n + m, q, ip, bb, 1, m, val, der, rb, n)
                k2 = _strain_gradient(gk2, n + 2 * m, q, ip, bb, 2, m, val, der, rb, n)
            if need_d:  # the strains' X-derivatives: for the sliding terms and the grid terms
                d0 = _strain_gradient(gd0, n, q, ip, bb, 0, m, der, der2, rb, n)
                if width == 3:
                    d1 = _strain_gradient(gd1, n + m, q, ip, bb, 1, m, der, der2, rb, n)
                    d2 = _strain_gradient(gd2, n + 2 * m, q, ip, bb, 2, m, der, der2, rb, n)
            # the backbone
            ky0, kz0, dky0, dkz0 = precurvature(fp, bt, Xb)
            mx = GJb * k0
            my = EIb * (k1 - ky0)
            mz = EIb * (k2 - kz0)
            M0 = mx
            M1 = my
            M2 = mz
            for j in range(nl):  # the moments' gradients, and those of w M_a (the backbone's rows)
                gmx[j] = GJb * gk0[j]
                gmy[j] = EIb * (gk1[j] - dky0 * rb[j])
                gmz[j] = EIb * (gk2[j] - dkz0 * rb[j])
                gM0[j] = w * gmx[j] + mx * dw[j]
                gM1[j] = w * gmy[j] + my * dw[j]
                gM2[j] = w * gmz[j] + mz * dw[j]
            if variant_energy:
                e = 0.5 * (k0 * mx + (k1 - ky0) * my + (k2 - kz0) * mz)
                de = mx * d0 + my * (d1 - dky0) + mz * (d2 - dkz0)
                ddky0, ddkz0 = precurvature_second(fp, bt, Xb)
                c0 = my * dky0 + mz * dkz0
                c1 = my * ddky0 + mz * ddkz0
                for j in range(nl):
                    ge[j] = mx * gk0[j] + my * gk1[j] + mz * gk2[j] - c0 * rb[j]
                    gde[j] = (gmx[j] * d0 + mx * gd0[j] + gmy[j] * (d1 - dky0) + my * gd1[j]
                              + gmz[j] * (d2 - dkz0) + mz * gd2[j] - c1 * rb[j])
                _grid_tangent(dKl, n, nl, dw, rb, w, e, de, ge, gde)
            # the inner tubes
            for t in range(bt + 1, n):
                blk = bb + t - bt
                lt = n + width * m + (t - bt - 1) * m
                for j in range(n):
                    rt[j] = point_rate(fp, s, f, t, j)
                Xt = x + q[t]
                block_basis(ip, fp, blk, Xt, tv, td, td2, ta)
                for j in range(nl):  # the tube's strains, zero outside its block and the D columns
                    gt1[j] = 0.0
                    gt2[j] = 0.0
                    gth[j] = 0.0
                t1 = _strain_gradient(gt1, lt, q, ip, blk, 0, m, tv, td, rt, n)
                t2 = 0.0
                if variant_energy:
                    t2 = _strain_gradient(gt2, lt, q, ip, blk, 0, m, td, td2, rt, n)
                ct = 1.0
                st = 0.0
                if exterior:
                    theta = th0[t] + _strain_gradient(gth, lt, q, ip, blk, 0, m, ta, tv, rt, n)
                    gth[nr + t - bt - 1] = 1.0
                    ct = np.cos(theta)
                    st = np.sin(theta)
                r1 = ct * k1 + st * k2
                r2 = -st * k1 + ct * k2
                ay0, az0, day0, daz0 = precurvature(fp, t, Xt)
                GJ = tube_constant(fp, t, FP_GJ)
                EI = tube_constant(fp, t, FP_EI)
                nx = GJ * (k0 + t1)
                ny = EI * (r1 - ay0)
                nz = EI * (r2 - az0)
                by = ct * ny - st * nz
                bz = st * ny + ct * nz
                for j in range(nl):
                    gr1[j] = ct * gk1[j] + st * gk2[j] + r2 * gth[j]
                    gr2[j] = -st * gk1[j] + ct * gk2[j] - r1 * gth[j]
                    gnx[j] = GJ * (gk0[j] + gt1[j])
                    gny[j] = EI * (gr1[j] - day0 * rt[j])
                    gnz[j] = EI * (gr2[j] - daz0 * rt[j])
                # the backbone's rows take w R_x(theta) m_t, the sliding K[bt] += w sl, K[t] -= w sl,
                # the coupling stq += w tq and the tube's own rows K[ot + i] += w (tq ta_i + nx tv_i)
                M0 += nx
                M1 += by
                M2 += bz
                sl = nx * d0 + by * d1 + bz * d2
                tq = ny * r2 - nz * r1
                stq[t] += w * tq
                for j in range(nl):  # gsl, gtq, gwn: the gradients of w sl, w tq, w nx
                    gy = ct * gny[j] - st * gnz[j] - bz * gth[j]
                    gz = st * gny[j] + ct * gnz[j] + by * gth[j]
                    dj = dw[j]
                    gM0[j] += w * gnx[j] + nx * dj
                    gM1[j] += w * gy + by * dj
                    gM2[j] += w * gz + bz * dj
                    gsl = w * (gnx[j] * d0 + nx * gd0[j] + gy * d1 + by * gd1[j] + gz * d2 + bz * gd2[j]) + sl * dj
                    dKl[bt, j] += gsl
                    dKl[t, j] -= gsl
                    gtq[j] = w * (gny[j] * r2 + ny * gr2[j] - gnz[j] * r1 - nz * gr1[j]) + tq * dj
                    gwn[j] = w * gnx[j] + nx * dj
                    gstq[t, j] += gtq[j]
                for i in range(m):
                    r = lt + i
                    a_i = ta[i]
                    v_i = tv[i]
                    ev = w * (tq * tv[i] + nx * td[i])
                    for j in range(nl):
                        dKl[r, j] += a_i * gtq[j] + v_i * gwn[j] + ev * rt[j]
                if variant_energy:
                    et = 0.5 * ((k0 + t1) * nx + (r1 - ay0) * ny + (r2 - az0) * nz)
                    s1 = ct * d1 + st * d2 + t1 * r2
                    s2 = -st * d1 + ct * d2 - t1 * r1
                    de = nx * (d0 + t2) + ny * (s1 - day0) + nz * (s2 - daz0)
                    u1 = -st * d1 + ct * d2
                    u2 = ct * d1 + st * d2
                    dday0, ddaz0 = precurvature_second(fp, t, Xt)
                    c0 = ny * day0 + nz * daz0
                    for j in range(nl):
                        gs1[j] = ct * gd1[j] + st * gd2[j] + u1 * gth[j] + r2 * gt1[j] + t1 * gr2[j] - dday0 * rt[j]
                        gs2[j] = -st * gd1[j] + ct * gd2[j] - u2 * gth[j] - r1 * gt1[j] - t1 * gr1[j] - ddaz0 * rt[j]
                        ge[j] = nx * (gk0[j] + gt1[j]) + ny * gr1[j] + nz * gr2[j] - c0 * rt[j]
                    for j in range(nl):
                        gde[j] = (gnx[j] * (d0 + t2) + nx * (gd0[j] + gt2[j]) + gny[j] * (s1 - day0) + ny * gs1[j]
                                  + gnz[j] * (s2 - daz0) + nz * gs2[j])
                    _grid_tangent(dKl, n, nl, dw, rt, w, et, de, ge, gde)
            _local_rows(dKl, n, m, val, der, w * M0, gM0, nl, rb)
            if width == 3:
                _local_rows(dKl, n + m, m, val, der, w * M1, gM1, nl, rb)
                _local_rows(dKl, n + 2 * m, m, val, der, w * M2, gM2, nl, rb)
    # scatter the local block: D rows and columns, the section's blocks, the angle-base columns
    for r in range(nr):
        gr = r if r < n else ob + r - n
        for cl in range(nr):
            dK[gr, cl if cl < n else ob + cl - n] += dKl[r, cl]
        if exterior:
            for t in range(bt + 1, n):
                v = dKl[r, nr + t - bt - 1]
                for j in range(nq):
                    dK[gr, j] += v * dA[t, j]
    if exterior:  # K += stq_t dA_t: dA_t (x) d stq_t + stq_t d^2 A_t
        for t in range(bt + 1, n):
            for i in range(nq):
                di = dA[t, i]
                if di != 0.0:
                    for cl in range(nr):
                        dK[i, cl if cl < n else ob + cl - n] += di * gstq[t, cl]
                    for u in range(bt + 1, n):
                        v = di * gstq[t, nr + u - bt - 1]
                        for j in range(nq):
                            dK[i, j] += v * dA[u, j]
            angle_hessian(q, ip, fp, ip[IP_EXA + p * MAX_TUBES + t], stq[t], dK, work2)


@njit(inline="always")
def _grid_tangent(dKl, n, nl, dw, rate, w, e, de, ge, gde):
    """Derivative of the energy variant's ``K[D_j] += dw_j e + w de dX/dD_j`` (``dw_j = 1/2 dh/dD_j``)."""
    for j in range(n):
        a = dw[j]
        b = rate[j]
        for i in range(nl):
            dKl[j, i] += a * ge[i] + b * w * gde[i]
        for i in range(n):
            dKl[j, i] += b * de * dw[i]


@njit
def elastic_jacobian(q, ip, fp, variant_energy, dK, work, work2, dA, G, dKl, gstq, th0, stq):
    """Fill ``dK`` (nq x nq, zeroed here) with dK/dq of :func:`~ctr_fmu._kernels.elastic.elastic_force`.

    ``work``/``work2`` are (4, m_max) scratch arrays, ``dA`` a (MAX_TUBES, nq) and ``G`` an
    ``(N_GRAD, NL_ELASTIC)`` scratch, ``dKl`` and ``gstq`` local (NL_ELASTIC, NL_ELASTIC) and
    (MAX_TUBES, NL_ELASTIC) blocks, ``th0``/``stq`` MAX_TUBES vectors.
    """
    dK[:, :] = 0.0
    for s in range(2 * ip[IP_NT]):
        _section_tangent(q, ip, fp, s, variant_energy, dK, work, work2, dA, G, dKl, gstq, th0, stq)
