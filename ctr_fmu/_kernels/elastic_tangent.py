"""Exact Jacobian ``dK/dq`` of the generalised elastic force of :mod:`ctr_fmu._kernels.elastic`.

Forward-mode differentiation written out by hand, section by section over the section table
(docs/ntubes.md §5.5). A gradient is a row over the section's **local columns**: the N insertions
D, the section's own blocks (contiguous in q) and, outside the guide, one column per inner tube t
for the coefficient of the dense row ``dA_t/dq`` (every exterior strain depends on the other
coordinates only through the angle base ``A_t``). Each update ``K[r] += s phi(X)`` of the elastic
force becomes

    dK[r, :] += phi(X) ds/dq + s phi'(X) dX/dq,

where the Gauss abscissa ``X`` of each tube moves with D (the grid of its section is stretched by
the insertions, docs/model.md §5.2). Every ``s`` of a Gauss point is a function of a few
**primaries**: the backbone's strains ``k_a`` and their X-derivatives ``d_a``, and per inner tube
its strain ``t1`` (and X-derivative), its angle theta and the abscissae. A strain
``xi = phi(X) . q_b`` has the gradient ``phi(X)`` on its block's columns plus
``(phi'(X) . q_b) dX/dD`` on the D columns, the angle ``anti(X) . q_t`` plus its base ``A_t``, so
``ds/dq`` is the sum of the partial derivatives of ``s`` (written out in :func:`_section_tangent`,
with the inner tube's precurvature rotated into the backbone's axes, ``p = R_x(theta) k_t^o``)
times these sparse rows (:func:`_add_gradient`). The energy variant's grid terms
``1/2 [dh/dq e + h de/dX dX/dq]`` are differentiated the same way, which needs the second
derivatives of the strains and of the precurvature in X. The torsional coupling
``K += (sum w tq) dA_t/dq`` adds ``dA_t (x) d(sum w tq) + (sum w tq) d^2 A_t/dq^2``, the Hessian of
the angle (:func:`~ctr_fmu._kernels.strain.angle_hessian`). The products whose coefficient is a
stiffness times the section's constant weight w are summed over the Gauss points as basis products
and placed once per section; they are also the part of dK that depends on D alone
(:func:`add_grid_stiffness`, docs/model.md §6.7).

The per-point loops index the scratch rows and the local block through ``unsigned(...)``: numba
tests a signed index for a negative value (Python's wraparound) at every access, and an offset plus
a loop variable is not known to be non-negative, so each access paid the test and the loops stayed
scalar; no index here is negative (docs/benchmarks.md, session 17).
"""

import numpy as np
from numpy import uint64 as unsigned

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
    M_MAX,
    MAX_TUBES,
    length_rate,
    point_rate,
    precurvature_derivatives,
    section_span,
    tube_constant,
)
from .strain import GAUSS, angle_gradient, angle_hessian, block_basis, mode_value, mode_values

NL_ELASTIC = 2 * MAX_TUBES + (MAX_TUBES + 2) * M_MAX  # >= N + (N + 2) m_max + N - 1: a section's local columns
# the rows of the flat scratch ``g``, NL_ELASTIC apart: the D columns' rates (1/2 dh/dD, and dX/dD of
# the backbone's and of the current inner tube's material point), the gradients of the backbone's
# summed moments times w (M0..M2: not on the backbone's blocks), of the energy density (E, all
# tubes) and of w times its X-derivative (DB: the backbone's, DT: the inner tube's), those of an
# inner tube's w sl and w tq (SL, TQ) and the D part of that of its w nx (NX)
N_ROWS = 12
GDW, GRB, GRT, GM0, GM1, GM2, GE, GDB, GDT, GSL, GTQ, GNX = [NL_ELASTIC * k for k in range(N_ROWS)]
# then the section's Gauss sums of basis products (m_max x m_max each): val (x) val of the backbone,
# and per inner tube tv (x) val and tv (x) tv (the terms of dK whose coefficient is constant in a section)
MM = M_MAX * M_MAX
GMASS = N_ROWS * NL_ELASTIC
G_SIZE = GMASS + MM * (2 * MAX_TUBES - 1)


@njit(inline="always")
def _zero(g, o, nl):
    for j in range(nl):
        g[unsigned(o + j)] = 0.0


@njit(inline="always")
def _reaches_d_columns(j, n, nd):
    """Whether local column j of a D row is computed in the section: the D columns and those from
    ``nd`` on (``nd = nr`` in the energy variant: the angle bases' only, :func:`elastic_jacobian`)."""
    return j < n or j >= nd


@njit(inline="always")
def _add_rates(g, o, n, cb, ct, cw):
    """The D part of :func:`_add_gradient`: ``g[o + j] += cb dX_b/dD_j + ct dX_t/dD_j + cw 1/2 dh/dD_j``."""
    for j in range(n):
        g[unsigned(o + j)] += cb * g[unsigned(GRB + j)] + ct * g[unsigned(GRT + j)] + cw * g[unsigned(GDW + j)]


@njit(inline="always")
def _add_d_gradient(g, o, n, la, exterior, cb, ct, cw, th):
    """The part of :func:`_add_gradient` that reaches the D columns of dK: the D rates and, outside
    the guide, the angle base's column ``la`` (``dA_t`` has D entries); for the rows of the
    insertions in the energy variant (:func:`elastic_jacobian`)."""
    _add_rates(g, o, n, cb, ct, cw)
    if exterior:
        g[o + la] += th


@njit(inline="always")
def _add_gradient(g, o, n, m, width, lt, la, exterior, val, der, tv, td, ta, cb, ct, cw, k0, k1, k2, d0, d1, d2,
                  t1, t2, th):
    """Add to the row of ``g`` at ``o`` the gradient, on a section's local columns, of a quantity
    whose partial derivatives are ``k0..k2`` (backbone strains), ``d0..d2`` (their X-derivatives),
    ``t1``, ``t2``, ``th`` (an inner tube's strain, its X-derivative, its angle: the block at ``lt``,
    the angle base's column ``la``): each primary's gradient is its basis row on its block (``val``,
    ``der``; ``tv``, ``td``, ``ta``) and its D-rate, all collected by the caller in ``cb dX_b/dD +
    ct dX_t/dD + cw 1/2 dh/dD`` (module docstring)."""
    _add_rates(g, o, n, cb, ct, cw)
    if width >= 1:
        for i in range(m):
            g[unsigned(o + n + i)] += k0 * val[i] + d0 * der[i]
    if width == 3:
        for i in range(m):
            g[unsigned(o + n + m + i)] += k1 * val[i] + d1 * der[i]
            g[unsigned(o + n + 2 * m + i)] += k2 * val[i] + d2 * der[i]
    if lt >= 0:
        if exterior:
            for i in range(m):
                g[unsigned(o + lt + i)] += t1 * tv[i] + t2 * td[i] + th * ta[i]
            g[o + la] += th
        else:
            for i in range(m):
                g[unsigned(o + lt + i)] += t1 * tv[i] + t2 * td[i]


@njit
def _section_tangent(q, ip, fp, s, variant_energy, dK, work, work2, dA, g, dKl, gstq, th0, stq):
    """dK/dq of section s's terms of :func:`~ctr_fmu._kernels.elastic._section` (module docstring).

    At a Gauss point every term of K is a function of a few primaries: the backbone's strains, their
    X-derivatives and its material abscissa, and per inner tube its strain (and X-derivative), its
    angle and abscissa; each term's gradient is the sum of its partial derivatives (written out
    below, in the rotated-precurvature form ``p = R_x(theta) k_t^o``) times the primaries' sparse
    gradients (:func:`_add_gradient`), and the rows of K are updated by the outer products of the
    basis with these gradients. The outer products whose coefficient is constant in the section
    (the stiffnesses times w: the backbone's blocks with themselves, an inner tube's torsion block
    with itself and with the backbone's torsion) are the section's Gauss sums of basis products
    times that coefficient, added once at the end."""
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
    lt0 = n + width * m  # the first inner tube's block
    nd = nr if variant_energy else n  # the D rows skip the block columns nd..nr-1 (elastic_jacobian)
    ob = ip[IP_OFF + bb]
    xa, xb = section_span(q, ip, fp, s)
    h = (xb - xa) / N
    w = 0.5 * h
    GJb = tube_constant(fp, bt, FP_GJ)
    EIb = tube_constant(fp, bt, FP_EI)
    GJs, EIs = _summed_stiffnesses(fp, bt, n)  # dM_a/dk_a
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    tv, td, td2, ta = work2[0], work2[1], work2[2], work2[3]
    p = s - n
    for r in range(nr):
        for j in range(nl):
            dKl[r, j] = 0.0
    for j in range((2 * nb - 1) * MM):
        g[GMASS + j] = 0.0
    for t in range(bt + 1, n):
        stq[t] = 0.0
        for j in range(nl):
            gstq[t, j] = 0.0
        th0[t] = angle_gradient(q, ip, fp, ip[IP_EXA + p * MAX_TUBES + t], dA[t], work2) if exterior else 0.0
    for j in range(n):
        g[GDW + j] = 0.5 * length_rate(fp, s, j) / N  # 1/2 dh/dD_j
        g[GRT + j] = 0.0
    for k in range(N):
        for c in GAUSS:
            f = (k + c) / N
            for j in range(n):
                g[GRB + j] = point_rate(fp, s, f, bt, j)  # dX_b/dD_j
            x = xa + (k + c) * h
            Xb = x + q[bt]
            block_basis(ip, fp, bb, Xb, val, der, der2, anti)
            _add_products(g, GMASS, m, 1.0, val, val)
            k0, d0, e0 = mode_values(q, ip, bb, 0, m, work)  # strain, X-derivative, second
            k1 = k2 = d1 = d2 = e1 = e2 = 0.0
            if width == 3:
                k1, d1, e1 = mode_values(q, ip, bb, 1, m, work)
                k2, d2, e2 = mode_values(q, ip, bb, 2, m, work)
            # the backbone: m = C (k - k^o), M_a = m_a + sum_t (R_x(theta_t) m_t)_a; the rows of w M_a
            # off the backbone's blocks (on them: w C_a val, in the Gauss sums)
            ky0, kz0, dky0, dkz0, ddky0, ddkz0 = precurvature_derivatives(ip, fp, bt, Xb)
            mx = GJb * k0
            my = EIb * (k1 - ky0)
            mz = EIb * (k2 - kz0)
            M0 = mx
            M1 = my
            M2 = mz
            for j in range(n):
                g[GM0 + j] = w * GJs * d0 * g[GRB + j]
            if width == 3:
                for j in range(n):
                    g[GM1 + j] = w * (EIs * d1 - EIb * dky0) * g[GRB + j]
                    g[GM2 + j] = w * (EIs * d2 - EIb * dkz0) * g[GRB + j]
                for j in range(lt0, nl):
                    g[GM1 + j] = 0.0
                    g[GM2 + j] = 0.0
            de_b = 0.0
            if variant_energy:  # e = 1/2 (k - k^o) . m and w de/dX along the backbone's material point
                de_b = mx * d0 + my * (d1 - dky0) + mz * (d2 - dkz0)
                ee = GJb * d0 * d0 + EIb * ((d1 - dky0) ** 2 + (d2 - dkz0) ** 2) + mx * e0 + my * (e1 - ddky0) \
                    + mz * (e2 - ddkz0)
                _zero(g, GE, nl)  # the D rows' gradients: their D columns alone (elastic_jacobian)
                _add_rates(g, GE, n, de_b, 0.0, 0.0)
                _zero(g, GDB, nl)
                _add_rates(g, GDB, n, w * ee, 0.0, de_b)
            # the inner tubes: u = k_b - p (p = R_x(theta) k^o_t, its X-rate q, second rate sq),
            # m_t in the backbone's axes (nx, by, bz) = (GJ (k0 + t1), EI u1, EI u2)
            for t in range(bt + 1, n):
                blk = bb + t - bt
                lt = lt0 + (t - bt - 1) * m
                la = nr + t - bt - 1
                for j in range(n):
                    g[GRT + j] = point_rate(fp, s, f, t, j)  # dX_t/dD_j
                Xt = x + q[t]
                block_basis(ip, fp, blk, Xt, tv, td, td2, ta)
                gm = _tube_sums(bt, t)
                _add_products(g, gm, m, 1.0, tv, val)
                _add_products(g, gm + MM, m, 1.0, tv, tv)
                t1, dt1, ddt1 = mode_values(q, ip, blk, 0, m, work2)
                ct = 1.0
                st = 0.0
                tt = 0.0  # theta' = t1 outside the guide
                if exterior:
                    theta = th0[t] + mode_value(q, ip, blk, 0, m, ta)
                    ct = np.cos(theta)
                    st = np.sin(theta)
                    tt = t1
                ay0, az0, day0, daz0, dday0, ddaz0 = precurvature_derivatives(ip, fp, t, Xt)
                GJ = tube_constant(fp, t, FP_GJ)
                EI = tube_constant(fp, t, FP_EI)
                p1 = ct * ay0 - st * az0
                p2 = st * ay0 + ct * az0
                q1 = ct * day0 - st * daz0
                q2 = st * day0 + ct * daz0
                u0 = k0 + t1
                u1 = k1 - p1
                u2 = k2 - p2
                nx = GJ * u0
                by = EI * u1
                bz = EI * u2
                M0 += nx
                M1 += by
                M2 += bz
                wG = w * GJ
                wE = w * EI
                # the summed moments' rows: the tube's D rates (its torsion block: in the Gauss sums)
                # and, for the bending moments, its angle
                for j in range(n):
                    g[GM0 + j] += wG * dt1 * g[GRT + j]
                if width == 3:
                    _add_gradient(g, GM1, n, m, 0, lt, la, exterior, val, der, tv, td, ta, 0.0,
                                  wE * (p2 * tt - q1), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, wE * p2)
                    _add_gradient(g, GM2, n, m, 0, lt, la, exterior, val, der, tv, td, ta, 0.0,
                                  -wE * (p1 * tt + q2), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -wE * p1)
                # sliding along the backbone: K[bt] += w sl, K[t] -= w sl
                sl = nx * d0 + by * d1 + bz * d2
                c_th = EI * (p2 * d1 - p1 * d2)
                c_xt = -EI * (q1 * d1 + q2 * d2)
                c_b = w * (GJ * d0 * d0 + EI * (d1 * d1 + d2 * d2) + nx * e0 + by * e1 + bz * e2)
                c_t = w * (GJ * d0 * dt1 + c_th * tt + c_xt)
                _zero(g, GSL, nl)
                if variant_energy:
                    _add_d_gradient(g, GSL, n, la, exterior, c_b, c_t, sl, w * c_th)
                else:
                    _add_gradient(g, GSL, n, m, width, lt, la, exterior, val, der, tv, td, ta, c_b, c_t, sl,
                                  wG * d0, wE * d1, wE * d2, w * nx, w * by, w * bz, wG * d0, 0.0, w * c_th)
                for j in range(nl):
                    if _reaches_d_columns(j, n, nd):
                        gsl = g[unsigned(GSL + j)]
                        dKl[unsigned(bt), unsigned(j)] += gsl
                        dKl[unsigned(t), unsigned(j)] -= gsl
                # the tube's own rows K[lt + i] += w (tq ta_i + nx tv_i) and the coupling stq += w tq:
                # w nx's gradient is wG on the backbone's and the tube's torsion blocks (in the Gauss
                # sums) and its D rates
                for j in range(n):
                    g[GNX + j] = wG * (d0 * g[GRB + j] + dt1 * g[GRT + j]) + nx * g[GDW + j]
                tq = 0.0  # d e_t / d theta_t: zero in the guide
                if exterior:
                    tq = EI * (k1 * p2 - k2 * p1)
                    c_th = EI * (k1 * p1 + k2 * p2)
                    c_xt = EI * (k1 * q2 - k2 * q1)
                    stq[t] += w * tq
                    _zero(g, GTQ, nl)
                    _add_gradient(g, GTQ, n, m, width, lt, la, exterior, val, der, tv, td, ta,
                                  wE * (p2 * d1 - p1 * d2), w * (c_th * t1 + c_xt), tq, 0.0, wE * p2, -wE * p1,
                                  0.0, 0.0, 0.0, 0.0, 0.0, w * c_th)
                    for j in range(nl):
                        gstq[unsigned(t), unsigned(j)] += g[unsigned(GTQ + j)]
                    for i in range(m):
                        a_i = ta[i]
                        for j in range(nl):
                            dKl[unsigned(lt + i), unsigned(j)] += a_i * g[unsigned(GTQ + j)]
                for i in range(m):
                    v_i = tv[i]
                    ev = w * (tq * tv[i] + nx * td[i])
                    for j in range(n):
                        dKl[unsigned(lt + i), unsigned(j)] += v_i * g[unsigned(GNX + j)] + ev * g[unsigned(GRT + j)]
                if variant_energy:  # e_t = 1/2 (GJ u0^2 + EI |u|^2) and w de_t/dX along the tube
                    c_th = EI * (u1 * p2 - u2 * p1) if exterior else 0.0
                    _add_d_gradient(g, GE, n, la, exterior, nx * d0 + by * d1 + bz * d2,
                                    nx * dt1 + c_th * tt - EI * (u1 * q1 + u2 * q2), 0.0, c_th)
                    s1q = ct * dday0 - st * ddaz0
                    s2q = st * dday0 + ct * ddaz0
                    v0 = d0 + dt1
                    v1 = d1 - q1 + tt * p2
                    v2 = d2 - q2 - tt * p1
                    det = GJ * u0 * v0 + EI * (u1 * v1 + u2 * v2)
                    c_k0 = GJ * v0
                    c_k1 = EI * v1
                    c_k2 = EI * v2
                    c_t1 = c_k0 + c_th  # dv/dt1 . u is e_t's theta partial again: theta' = t1
                    c_th = EI * (p2 * v1 + u1 * (q2 + t1 * p1) - p1 * v2 + u2 * (t1 * p2 - q1)) if exterior else 0.0
                    c_xt = EI * (-q1 * v1 + u1 * (tt * q2 - s1q) - q2 * v2 - u2 * (s2q + tt * q1))
                    _zero(g, GDT, nl)
                    _add_d_gradient(g, GDT, n, la, exterior,
                                    w * (c_k0 * d0 + c_k1 * d1 + c_k2 * d2 + nx * e0 + by * e1 + bz * e2),
                                    w * (c_t1 * dt1 + nx * ddt1 + c_th * tt + c_xt), det, w * c_th)
                    for j in range(n):
                        rt = g[GRT + j]
                        for i in range(nl):
                            if _reaches_d_columns(i, n, nd):
                                dKl[unsigned(j), unsigned(i)] += rt * g[unsigned(GDT + i)]
            # the backbone's rows K[ob + a m + i] += w M_a val_i: on the D columns, and for the bending
            # moments on the inner tubes' blocks and angles
            for j in range(n):
                g[GM0 + j] += M0 * g[GDW + j]
            _torsion_rows(dKl, n, n, m, val, der, w * M0, g)
            if width == 3:
                for j in range(n):
                    g[GM1 + j] += M1 * g[GDW + j]
                    g[GM2 + j] += M2 * g[GDW + j]
                _bending_rows(dKl, n + m, n, m, val, der, w * M1, w * M2, g, lt0, nl)
            if variant_energy:  # K[D_j] += 1/2 dh/dD_j e + w de/dX dX_b/dD_j
                for j in range(n):
                    dw = g[GDW + j]
                    rb = g[GRB + j]
                    for i in range(nl):
                        if _reaches_d_columns(i, n, nd):
                            dKl[unsigned(j), unsigned(i)] += dw * g[unsigned(GE + i)] + rb * g[unsigned(GDB + i)]
    _place_gauss_sums(dKl, n, n, m, width, fp, bt, n, w, g)  # times w, constant in the section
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
def _torsion_rows(dKl, r0, n, m, vec, dvec, sv, g):
    """Derivative of the backbone's torsion rows ``K[r0 + i] += sv vec_i(X_b)`` off the Gauss sums:
    ``dKl[r0 + i] += vec_i d(sv) + sv vec_i' dX_b/dD`` on the D columns, its only columns there
    (``d(sv)`` the row of ``g`` at GM0)."""
    for i in range(m):
        r = r0 + i
        v = vec[i]
        e = sv * dvec[i]
        for j in range(n):
            dKl[unsigned(r), unsigned(j)] += v * g[unsigned(GM0 + j)] + e * g[unsigned(GRB + j)]


@njit(inline="always")
def _bending_rows(dKl, r0, n, m, vec, dvec, s1, s2, g, c0, nl):
    """The same for both bending moments in one pass, ``K[r0 + i] += s1 vec_i`` and ``K[r0 + m + i] +=
    s2 vec_i`` (the gradients of s1, s2 the rows of ``g`` at GM1, GM2), on the D columns and on the
    inner tubes' columns ``c0 .. nl - 1``: the two rows share the basis values and the D rates."""
    for i in range(m):
        r = r0 + i
        v = vec[i]
        e1 = s1 * dvec[i]
        e2 = s2 * dvec[i]
        for j in range(n):
            rb = g[unsigned(GRB + j)]
            dKl[unsigned(r), unsigned(j)] += v * g[unsigned(GM1 + j)] + e1 * rb
            dKl[unsigned(r + m), unsigned(j)] += v * g[unsigned(GM2 + j)] + e2 * rb
        for j in range(c0, nl):
            dKl[unsigned(r), unsigned(j)] += v * g[unsigned(GM1 + j)]
            dKl[unsigned(r + m), unsigned(j)] += v * g[unsigned(GM2 + j)]


@njit(inline="always")
def _summed_stiffnesses(fp, bt, n):
    """``(GJ, EI)`` summed over the tubes ``bt .. n - 1`` of a section (backbone bt)."""
    GJs = tube_constant(fp, bt, FP_GJ)
    EIs = tube_constant(fp, bt, FP_EI)
    for t in range(bt + 1, n):
        GJs += tube_constant(fp, t, FP_GJ)
        EIs += tube_constant(fp, t, FP_EI)
    return GJs, EIs


@njit(inline="always")
def _tube_sums(bt, t):
    """Offset in ``g`` of inner tube t's two Gauss sums (``tv (x) val``, then ``tv (x) tv``)."""
    return GMASS + (2 * (t - bt) - 1) * MM


@njit(inline="always")
def _add_products(g, o, m, w, a, b):
    """``S += w a (x) b`` for the m x m block of ``g`` at ``o`` (rows M_MAX apart)."""
    for i in range(m):
        ai = w * a[i]
        for j in range(m):
            g[unsigned(o + i * M_MAX + j)] += ai * b[j]


@njit(inline="always")
def _place_gauss_sums(out, r0, c0, m, width, fp, bt, n, scale, g):
    """Add a section's Gauss sums (in ``g`` from :data:`GMASS`) times ``scale`` and the stiffnesses
    to ``out``, whose backbone block a starts at row ``r0 + a m`` and column ``c0 + a m`` and whose
    inner tubes' blocks follow: ``C_a S`` on the backbone's blocks (``C_0`` the summed GJ, ``C_1 =
    C_2`` the summed EI), ``GJ_t (tv (x) val)`` between tube t's torsion block and the backbone's, both
    ways, and ``GJ_t (tv (x) tv)`` on tube t's."""
    GJs, EIs = _summed_stiffnesses(fp, bt, n)
    for a in range(width):
        ca = scale * (GJs if a == 0 else EIs)
        for i in range(m):
            for j in range(m):
                out[r0 + a * m + i, c0 + a * m + j] += ca * g[GMASS + i * M_MAX + j]
    for t in range(bt + 1, n):
        lt = (width + t - bt - 1) * m
        gm = _tube_sums(bt, t)
        cg = scale * tube_constant(fp, t, FP_GJ)
        for i in range(m):
            for j in range(m):
                v = cg * g[gm + i * M_MAX + j]
                out[r0 + lt + i, c0 + j] += v
                out[r0 + j, c0 + lt + i] += v
                out[r0 + lt + i, c0 + lt + j] += cg * g[gm + MM + i * M_MAX + j]


@njit
def elastic_jacobian(q, ip, fp, variant_energy, dK, work, work2, dA, g, dKl, gstq, th0, stq):
    """Fill ``dK`` (nq x nq, zeroed here) with dK/dq of :func:`~ctr_fmu._kernels.elastic.elastic_force`.

    In the energy variant K is the gradient of the discrete elastic energy (docs/model.md §6.8), so
    dK/dq is symmetric: the sections compute the rows of the insertions D (the grid terms and the
    sliding terms, the costliest gradients) on the columns that reach the D columns of dK only (the D
    columns, and outside the guide the angle bases', whose rows dA_t have D entries), and their other
    entries are copied from the D columns, which every other row has in full.

    ``work``/``work2`` are (4, m_max) scratch arrays, ``dA`` a (MAX_TUBES, nq) and ``g`` a flat
    :data:`G_SIZE` scratch (its rows: :data:`GDW` ..., then the Gauss sums), ``dKl`` and ``gstq``
    local (NL_ELASTIC, NL_ELASTIC) and (MAX_TUBES, NL_ELASTIC) blocks, ``th0``/``stq`` MAX_TUBES
    vectors.
    """
    dK[:, :] = 0.0
    n = ip[IP_NT]
    for s in range(2 * n):
        _section_tangent(q, ip, fp, s, variant_energy, dK, work, work2, dA, g, dKl, gstq, th0, stq)
    if variant_energy:  # the Hessian of the discrete energy: the D rows are the D columns
        for j in range(n):
            for c in range(n, q.shape[0]):
                dK[j, c] = dK[c, j]


@njit
def add_grid_stiffness(q_to, q_from, ip, fp, scale, out, row, off, work, work2, g):
    """``out[row + r - off, c - off] += scale * (L(q_to) - L(q_from))[r, c]`` for ``r, c >= off`` (the
    shape coordinates of a robot whose first is ``off``; ``L(q_to)`` alone where ``q_from`` is empty),
    with L the part of dK/dq whose coefficients are constant in a section (:func:`_section_tangent`):
    ``C_a sum_k w_k val (x) val`` on each backbone block and, per inner tube, ``GJ_t sum_k w_k tv (x)
    val`` between its torsion block and the backbone's and ``GJ_t sum_k w_k tv (x) tv`` on its own,
    over the Gauss points of the grid at the insertions of ``q_to`` (or ``q_from``: only their first N
    entries are read). L depends on the insertions D alone (the grid, docs/model.md §5.2), and most
    of the change of the shape Jacobian when D moves is its change, which a warm start from other
    insertions adds to the Jacobian it carries (docs/model.md §6.7,
    ``StaticModel.moved_grid_jacobian``). A section whose grid did not move is skipped.
    ``work``/``work2``: (4, m_max) scratch; ``g``: a flat scratch of :data:`G_SIZE`."""
    n = ip[IP_NT]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    tv, td, td2, ta = work2[0], work2[1], work2[2], work2[3]
    both = q_from.shape[0] > 0
    for s in range(2 * n):
        bt = ip[IP_SBB + s]
        bb = ip[IP_SB0 + s]
        width = ip[IP_BW + bb]
        N = ip[IP_N + s]
        m = ip[IP_M + s]
        nb = n - bt
        xa, xb = section_span(q_to, ip, fp, s)
        if both:
            ya, yb = section_span(q_from, ip, fp, s)
            moved = ya != xa or yb != xb
            for t in range(bt, n):
                moved = moved or q_from[t] != q_to[t]
            if not moved:
                continue
        for j in range((2 * nb - 1) * MM):
            g[GMASS + j] = 0.0
        for side in range(2 if both else 1):
            q = q_to if side == 0 else q_from
            if side == 1:
                xa, xb = ya, yb
            h = (xb - xa) / N
            w = 0.5 * h if side == 0 else -0.5 * h
            for k in range(N):
                for c in GAUSS:
                    x = xa + (k + c) * h
                    block_basis(ip, fp, bb, x + q[bt], val, der, der2, anti)
                    _add_products(g, GMASS, m, w, val, val)
                    for t in range(bt + 1, n):
                        block_basis(ip, fp, bb + t - bt, x + q[t], tv, td, td2, ta)
                        gm = _tube_sums(bt, t)
                        _add_products(g, gm, m, w, tv, val)
                        _add_products(g, gm + MM, m, w, tv, tv)
        ob = ip[IP_OFF + bb] - off  # the section's blocks are contiguous in q: its inner tubes' follow
        _place_gauss_sums(out, row + ob, ob, m, width, fp, bt, n, scale, g)
