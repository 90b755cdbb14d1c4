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

from ._jit import njit
from .layout import (
    FP_EI,
    FP_GJ,
    IP_BW,
    IP_EXA,
    IP_M,
    IP_N,
    IP_NT,
    IP_OFF,
    IP_SB0,
    IP_SBB,
    MAX_TUBES,
    length_rate,
    point_rate,
    precurvature_derivatives,
    section_span,
    tube_constant,
)
from .strain import GAUSS, angle_gradient, angle_hessian, block_basis, mode_value, mode_values

NL_ELASTIC = 2 * MAX_TUBES + (MAX_TUBES + 2) * 9  # >= N + (N + 2) m_max + N - 1: a section's local columns
# the rows of the flat gradient scratch ``g``, one per differentiated quantity of a Gauss point
# (offsets into g, NL_ELASTIC apart): the strains (K) and their X-derivatives (D), the backbone's
# moments (MX..MZ) and the weighted sums of its rows (M0..M2), the energy density and its
# X-derivative (E, DE), an inner tube's angle, strains and moments (TH, T1, T2, R1, R2, NX..NZ), the
# weighted axial moment, coupling and sliding terms (WN, TQ, SL), and the D columns' rates: 1/2
# dh/dD (DW), dX/dD of the backbone's and of the tube's material point (RB, RT)
N_GRAD = 28
(GK0, GK1, GK2, GD0, GD1, GD2, GMX, GMY, GMZ, GE, GDE, GM0, GM1, GM2, GTH, GT1, GT2, GR1, GR2, GNX, GNY, GNZ,
 GWN, GTQ, GSL, GDW, GRB, GRT) = [NL_ELASTIC * k for k in range(N_GRAD)]


@njit(inline="always")
def _strain_gradient(g, row, loc, m, vec, d, rate, n):
    """The gradient of a strain ``vec . q_b[mode]`` at a moving material point
    (``g[rate + j] = dX/dD_j``) on the local columns, in the row of ``g`` at ``row``: ``vec`` at
    ``loc``, ``d dX/dD_j`` on the D columns (``d = vec' . q_b[mode]``, the strain's X-derivative);
    the row's other columns are left as they are (zero: set once per section or tube)."""
    for i in range(m):
        g[row + loc + i] = vec[i]
    for j in range(n):
        g[row + j] = d * g[rate + j]


@njit(inline="always")
def _local_rows(dKl, r0, m, vec, dvec, sv, g, gs, nl, rate):
    """Derivative of ``K[r0 + i] += sv vec_i(X)``: ``dKl[r0 + i] += vec_i gs + sv vec_i' dX/dD``
    (``gs``, ``rate``: rows of ``g``; the rate is zero beyond the D columns)."""
    for i in range(m):
        r = r0 + i
        v = vec[i]
        e = sv * dvec[i]
        for j in range(nl):
            dKl[r, j] += v * g[gs + j] + e * g[rate + j]


@njit
def _section_tangent(q, ip, fp, s, variant_energy, dK, work, work2, dA, g, dKl, gstq, th0, stq):
    """dK/dq of section s's terms of :func:`~ctr_fmu._kernels.elastic._section` (module docstring).

    The gradients of a Gauss point's quantities are rows of the flat scratch ``g`` at offsets fixed
    when the kernel is compiled (:data:`GK0` ...), so that LLVM can tell that a loop's rows do not
    overlap and run it as a vector loop without run-time checks; the sliding term's row is added to
    the D rows of ``dKl`` in a loop of its own (docs/benchmarks.md, session 12)."""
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
    need_d = variant_energy or nb > 1
    for r in (GK0, GK1, GK2, GD0, GD1, GD2, GDW, GRB, GRT):  # the backbone's strains: zero outside their block and D
        for j in range(nl):
            g[r + j] = 0.0
    for j in range(n):
        g[GDW + j] = 0.5 * length_rate(fp, s, j) / N  # 1/2 dh/dD_j
    for k in range(N):
        for c in GAUSS:
            f = (k + c) / N
            for j in range(n):
                g[GRB + j] = point_rate(fp, s, f, bt, j)  # dX_b/dD_j
            x = xa + (k + c) * h
            Xb = x + q[bt]
            block_basis(ip, fp, bb, Xb, val, der, der2, anti)
            k0, d0, e0 = mode_values(q, ip, bb, 0, m, work)  # strain, X-derivative, second
            _strain_gradient(g, GK0, n, m, val, d0, GRB, n)
            k1 = 0.0
            k2 = 0.0
            d1 = 0.0
            d2 = 0.0
            e1 = 0.0
            e2 = 0.0
            if width == 3:
                k1, d1, e1 = mode_values(q, ip, bb, 1, m, work)
                k2, d2, e2 = mode_values(q, ip, bb, 2, m, work)
                _strain_gradient(g, GK1, n + m, m, val, d1, GRB, n)
                _strain_gradient(g, GK2, n + 2 * m, m, val, d2, GRB, n)
            if need_d:  # the strains' X-derivatives: for the sliding terms and the grid terms
                _strain_gradient(g, GD0, n, m, der, e0, GRB, n)
                if width == 3:
                    _strain_gradient(g, GD1, n + m, m, der, e1, GRB, n)
                    _strain_gradient(g, GD2, n + 2 * m, m, der, e2, GRB, n)
            # the backbone
            ky0, kz0, dky0, dkz0, ddky0, ddkz0 = precurvature_derivatives(ip, fp, bt, Xb)
            mx = GJb * k0
            my = EIb * (k1 - ky0)
            mz = EIb * (k2 - kz0)
            M0 = mx
            M1 = my
            M2 = mz
            for j in range(nl):  # the moments' gradients, and those of w M_a (the backbone's rows)
                gmx = GJb * g[GK0 + j]
                gmy = EIb * (g[GK1 + j] - dky0 * g[GRB + j])
                gmz = EIb * (g[GK2 + j] - dkz0 * g[GRB + j])
                g[GMX + j] = gmx
                g[GMY + j] = gmy
                g[GMZ + j] = gmz
                dj = g[GDW + j]
                g[GM0 + j] = w * gmx + mx * dj
                g[GM1 + j] = w * gmy + my * dj
                g[GM2 + j] = w * gmz + mz * dj
            if variant_energy:
                e = 0.5 * (k0 * mx + (k1 - ky0) * my + (k2 - kz0) * mz)
                de = mx * d0 + my * (d1 - dky0) + mz * (d2 - dkz0)
                c0 = my * dky0 + mz * dkz0
                c1 = my * ddky0 + mz * ddkz0
                for j in range(nl):
                    g[GE + j] = mx * g[GK0 + j] + my * g[GK1 + j] + mz * g[GK2 + j] - c0 * g[GRB + j]
                    g[GDE + j] = (g[GMX + j] * d0 + mx * g[GD0 + j] + g[GMY + j] * (d1 - dky0) + my * g[GD1 + j]
                                  + g[GMZ + j] * (d2 - dkz0) + mz * g[GD2 + j] - c1 * g[GRB + j])
                _grid_tangent(dKl, n, nl, g, GRB, w, e, de)
            # the inner tubes
            for t in range(bt + 1, n):
                blk = bb + t - bt
                lt = n + width * m + (t - bt - 1) * m
                for j in range(n):
                    g[GRT + j] = point_rate(fp, s, f, t, j)  # dX_t/dD_j
                Xt = x + q[t]
                block_basis(ip, fp, blk, Xt, tv, td, td2, ta)
                for j in range(nl):  # the tube's strains, zero outside its block and the D columns
                    g[GT1 + j] = 0.0
                    g[GT2 + j] = 0.0
                    g[GTH + j] = 0.0
                t1, dt1, ddt1 = mode_values(q, ip, blk, 0, m, work2)
                _strain_gradient(g, GT1, lt, m, tv, dt1, GRT, n)
                t2 = 0.0
                if variant_energy:
                    t2 = dt1
                    _strain_gradient(g, GT2, lt, m, td, ddt1, GRT, n)
                ct = 1.0
                st = 0.0
                if exterior:  # the angle: the antiderivative's value, its X-derivative the strain t1
                    theta = th0[t] + mode_value(q, ip, blk, 0, m, ta)
                    _strain_gradient(g, GTH, lt, m, ta, t1, GRT, n)
                    g[GTH + nr + t - bt - 1] = 1.0
                    ct = np.cos(theta)
                    st = np.sin(theta)
                r1 = ct * k1 + st * k2
                r2 = -st * k1 + ct * k2
                ay0, az0, day0, daz0, dday0, ddaz0 = precurvature_derivatives(ip, fp, t, Xt)
                GJ = tube_constant(fp, t, FP_GJ)
                EI = tube_constant(fp, t, FP_EI)
                nx = GJ * (k0 + t1)
                ny = EI * (r1 - ay0)
                nz = EI * (r2 - az0)
                by = ct * ny - st * nz
                bz = st * ny + ct * nz
                for j in range(nl):
                    gth = g[GTH + j]
                    gr1 = ct * g[GK1 + j] + st * g[GK2 + j] + r2 * gth
                    gr2 = -st * g[GK1 + j] + ct * g[GK2 + j] - r1 * gth
                    g[GR1 + j] = gr1
                    g[GR2 + j] = gr2
                    g[GNX + j] = GJ * (g[GK0 + j] + g[GT1 + j])
                    g[GNY + j] = EI * (gr1 - day0 * g[GRT + j])
                    g[GNZ + j] = EI * (gr2 - daz0 * g[GRT + j])
                # the backbone's rows take w R_x(theta) m_t, the sliding K[bt] += w sl, K[t] -= w sl,
                # the coupling stq += w tq and the tube's own rows K[ot + i] += w (tq ta_i + nx tv_i)
                M0 += nx
                M1 += by
                M2 += bz
                sl = nx * d0 + by * d1 + bz * d2
                tq = ny * r2 - nz * r1
                stq[t] += w * tq
                for j in range(nl):  # the gradients of w sl, w tq, w nx
                    gnx = g[GNX + j]
                    gny = g[GNY + j]
                    gnz = g[GNZ + j]
                    gth = g[GTH + j]
                    gy = ct * gny - st * gnz - bz * gth
                    gz = st * gny + ct * gnz + by * gth
                    dj = g[GDW + j]
                    g[GM0 + j] += w * gnx + nx * dj
                    g[GM1 + j] += w * gy + by * dj
                    g[GM2 + j] += w * gz + bz * dj
                    g[GSL + j] = (w * (gnx * d0 + nx * g[GD0 + j] + gy * d1 + by * g[GD1 + j] + gz * d2
                                       + bz * g[GD2 + j]) + sl * dj)
                    g[GTQ + j] = w * (gny * r2 + ny * g[GR2 + j] - gnz * r1 - nz * g[GR1 + j]) + tq * dj
                    g[GWN + j] = w * gnx + nx * dj
                for j in range(nl):  # rows known only at run time, apart
                    gsl = g[GSL + j]
                    dKl[bt, j] += gsl
                    dKl[t, j] -= gsl
                    gstq[t, j] += g[GTQ + j]
                for i in range(m):
                    r = lt + i
                    a_i = ta[i]
                    v_i = tv[i]
                    ev = w * (tq * tv[i] + nx * td[i])
                    for j in range(nl):
                        dKl[r, j] += a_i * g[GTQ + j] + v_i * g[GWN + j] + ev * g[GRT + j]
                if variant_energy:
                    et = 0.5 * ((k0 + t1) * nx + (r1 - ay0) * ny + (r2 - az0) * nz)
                    s1 = ct * d1 + st * d2 + t1 * r2
                    s2 = -st * d1 + ct * d2 - t1 * r1
                    de = nx * (d0 + t2) + ny * (s1 - day0) + nz * (s2 - daz0)
                    u1 = -st * d1 + ct * d2
                    u2 = ct * d1 + st * d2
                    c0 = ny * day0 + nz * daz0
                    for j in range(nl):
                        gth = g[GTH + j]
                        gt1 = g[GT1 + j]
                        rt = g[GRT + j]
                        gs1 = ct * g[GD1 + j] + st * g[GD2 + j] + u1 * gth + r2 * gt1 + t1 * g[GR2 + j] - dday0 * rt
                        gs2 = -st * g[GD1 + j] + ct * g[GD2 + j] - u2 * gth - r1 * gt1 - t1 * g[GR1 + j] - ddaz0 * rt
                        g[GE + j] = nx * (g[GK0 + j] + gt1) + ny * g[GR1 + j] + nz * g[GR2 + j] - c0 * rt
                        g[GDE + j] = (g[GNX + j] * (d0 + t2) + nx * (g[GD0 + j] + g[GT2 + j]) + g[GNY + j] * (s1 - day0)
                                      + ny * gs1 + g[GNZ + j] * (s2 - daz0) + nz * gs2)
                    _grid_tangent(dKl, n, nl, g, GRT, w, et, de)
            _local_rows(dKl, n, m, val, der, w * M0, g, GM0, nl, GRB)
            if width == 3:
                _local_rows(dKl, n + m, m, val, der, w * M1, g, GM1, nl, GRB)
                _local_rows(dKl, n + 2 * m, m, val, der, w * M2, g, GM2, nl, GRB)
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
def _grid_tangent(dKl, n, nl, g, rate, w, e, de):
    """Derivative of the energy variant's ``K[D_j] += dw_j e + w de dX/dD_j`` (``dw_j = 1/2 dh/dD_j``
    in the row GDW of ``g``, ``dX/dD_j`` in the row ``rate``, the gradients of e and de in GE and GDE)."""
    for j in range(n):
        a = g[GDW + j]
        b = g[rate + j]
        for i in range(nl):
            dKl[j, i] += a * g[GE + i] + b * w * g[GDE + i]
        for i in range(n):
            dKl[j, i] += b * de * g[GDW + i]


@njit
def elastic_jacobian(q, ip, fp, variant_energy, dK, work, work2, dA, g, dKl, gstq, th0, stq):
    """Fill ``dK`` (nq x nq, zeroed here) with dK/dq of :func:`~ctr_fmu._kernels.elastic.elastic_force`.

    ``work``/``work2`` are (4, m_max) scratch arrays, ``dA`` a (MAX_TUBES, nq) and ``g`` a flat
    ``N_GRAD * NL_ELASTIC`` scratch (its rows: :data:`GK0` ...), ``dKl`` and ``gstq`` local (NL_ELASTIC, NL_ELASTIC) and
    (MAX_TUBES, NL_ELASTIC) blocks, ``th0``/``stq`` MAX_TUBES vectors.
    """
    dK[:, :] = 0.0
    for s in range(2 * ip[IP_NT]):
        _section_tangent(q, ip, fp, s, variant_energy, dK, work, work2, dA, g, dKl, gstq, th0, stq)
