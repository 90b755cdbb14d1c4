"""Elastic energy and generalised elastic force K(q) (docs/model.md §5.1-5.3, docs/ntubes.md §5.3;
the seed's lost Appendix), one generic loop over the 2N sections of the section table.

Energy: ``E = sum over (tube, section) of int 1/2 (k - k^o)^T C (k - k^o) dX`` with
``C = diag(GJ, EI, EI)``, by two-point Gauss quadrature on each section's grid (which moves with
D). At a Gauss point of section s at the spatial abscissa x, the backbone b (the section's
outermost tube) has the strain of its block at ``X_b = x + D_b``; an inner tube t, at
``X_t = x + D_t``, is the backbone rolled by its relative angle theta_t,
``k_t = R_x(-theta_t) k_b + theta_t' e1``. Inside the guide every strain is a torsion, so the
angle drops out, and the tubes store their precurvature energy ``1/2 EI |k^o|^2``
(docs/model.md §5.3).

Two variants of K:

* ``projection`` (variant A, the seed's d'Alembert projection): the integrals of
  ``(d xi/d q at fixed material X)^T m`` over the current domains: the block's basis, the sliding
  term ``k_b'(X_b) (dD_b - dD_t)`` of an inner tube over its backbone and the torsional coupling
  ``(d e_t/d theta_t) d theta_t/dq``.
* ``energy`` (variant B, the default): ``K = dE/dq`` exactly, for the discrete energy. It adds to
  A the derivative of the moving quadrature grid, ``1/2 [dh/dq e + h de/dX dX/dq]`` per Gauss
  point, whose sum tends to the interface energy jumps of docs/model.md §5.2 (the sleeve's
  configurational force) as the grid is refined. ``K_s`` and ``K_a`` rows coincide in both variants.
"""

import numpy as np

from ._jit import njit
from .layout import (
    FP_EI,
    FP_GJ,
    IP_BW,
    IP_EXA,
    IP_N,
    IP_NT,
    IP_OFF,
    IP_SB0,
    IP_SBB,
    MAX_TUBES,
    length_rate,
    point_rate,
    precurvature,
    section_span,
    tube_constant,
)
from .strain import GAUSS, angle_gradient, angle_value, block_basis, mode_value, mode_values


@njit(inline="always")
def _grid_terms(fp, s, N, n, f, tube, w, e, de, K):
    """Energy variant: ``K[D_j] += 1/2 dh/dD_j e + w de/dX dX/dD_j`` for one Gauss point (module docstring)."""
    for j in range(n):
        K[j] += 0.5 * length_rate(fp, s, j) / N * e + w * de * point_rate(fp, s, f, tube, j)


@njit
def _section(q, ip, fp, s, variant_energy, K, work, work2, dth, th0, stq):
    """Energy of section s, and its terms of K (module docstring); ``th0``/``stq`` are N-entry
    scratch vectors (angle bases, summed torsional couplings)."""
    n = ip[IP_NT]
    bt = ip[IP_SBB + s]
    bb = ip[IP_SB0 + s]
    width = ip[IP_BW + bb]
    exterior = s >= n
    N = ip[IP_N + s]
    xa, xb = section_span(q, ip, fp, s)
    h = (xb - xa) / N
    w = 0.5 * h
    ob = ip[IP_OFF + bb]
    GJb = tube_constant(fp, bt, FP_GJ)
    EIb = tube_constant(fp, bt, FP_EI)
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    tv, td, td2, ta = work2[0], work2[1], work2[2], work2[3]
    p = s - n
    for t in range(bt + 1, n):
        stq[t] = 0.0
        th0[t] = angle_value(q, ip, fp, ip[IP_EXA + p * MAX_TUBES + t], work2) if exterior else 0.0 * q[0]
    E = 0.0 * q[0]
    for k in range(N):
        for c in GAUSS:
            f = (k + c) / N
            x = xa + (k + c) * h
            Xb = x + q[bt]
            m = block_basis(ip, fp, bb, Xb, val, der, der2, anti)
            k0, d0, _ = mode_values(q, ip, bb, 0, m, work)  # a strain and its X-derivative in one pass
            k1 = 0.0 * k0
            k2 = 0.0 * k0
            d1 = 0.0 * k0
            d2 = 0.0 * k0
            if width == 3:
                k1, d1, _ = mode_values(q, ip, bb, 1, m, work)
                k2, d2, _ = mode_values(q, ip, bb, 2, m, work)
            # the backbone
            ky0, kz0, dky0, dkz0 = precurvature(ip, fp, bt, Xb)
            mx = GJb * k0
            my = EIb * (k1 - ky0)
            mz = EIb * (k2 - kz0)
            e = 0.5 * (k0 * mx + (k1 - ky0) * my + (k2 - kz0) * mz)
            E += w * e
            M0 = mx  # the backbone's rows take the sum of the moments in its axes, once per point
            M1 = my
            M2 = mz
            if variant_energy:
                de = mx * d0 + my * (d1 - dky0) + mz * (d2 - dkz0)
                _grid_terms(fp, s, N, n, f, bt, w, e, de, K)
            # the inner tubes
            for t in range(bt + 1, n):
                blk = bb + t - bt
                ot = ip[IP_OFF + blk]
                Xt = x + q[t]
                mt = block_basis(ip, fp, blk, Xt, tv, td, td2, ta)
                t1, t2, _ = mode_values(q, ip, blk, 0, mt, work2)
                ct = 1.0 + 0.0 * k0
                st = 0.0 * k0
                if exterior:
                    theta = th0[t] + mode_value(q, ip, blk, 0, mt, ta)
                    ct = np.cos(theta)
                    st = np.sin(theta)
                r1 = ct * k1 + st * k2  # R_x(-theta) k_b
                r2 = -st * k1 + ct * k2
                ay0, az0, day0, daz0 = precurvature(ip, fp, t, Xt)
                GJ = tube_constant(fp, t, FP_GJ)
                EI = tube_constant(fp, t, FP_EI)
                nx = GJ * (k0 + t1)
                ny = EI * (r1 - ay0)
                nz = EI * (r2 - az0)
                et = 0.5 * ((k0 + t1) * nx + (r1 - ay0) * ny + (r2 - az0) * nz)
                E += w * et
                # the moment in the backbone's axes: R_x(theta) m_t
                by = ct * ny - st * nz
                bz = st * ny + ct * nz
                M0 += nx
                M1 += by
                M2 += bz
                sl = w * (nx * d0 + by * d1 + bz * d2)  # sliding of tube t along the backbone
                K[bt] += sl
                K[t] -= sl
                tq = ny * r2 - nz * r1  # d e_t / d theta_t: the CTR torsional coupling
                stq[t] += w * tq
                for i in range(mt):
                    K[ot + i] += w * (tq * ta[i] + nx * tv[i])
                if variant_energy:
                    # d k_t/d X_t = R_x(-theta) k_b' + theta' (0, r2, -r1) + theta'' e1
                    s1 = ct * d1 + st * d2 + t1 * r2
                    s2 = -st * d1 + ct * d2 - t1 * r1
                    de = nx * (d0 + t2) + ny * (s1 - day0) + nz * (s2 - daz0)
                    _grid_terms(fp, s, N, n, f, t, w, et, de, K)
            for i in range(m):
                K[ob + i] += w * M0 * val[i]
            if width == 3:
                for i in range(m):
                    K[ob + m + i] += w * M1 * val[i]
                    K[ob + 2 * m + i] += w * M2 * val[i]
    if exterior:
        nq = q.shape[0]
        for t in range(bt + 1, n):
            angle_gradient(q, ip, fp, ip[IP_EXA + p * MAX_TUBES + t], dth, work2)
            for i in range(nq):
                K[i] += stq[t] * dth[i]
    return E


@njit
def elastic_force(q, ip, fp, variant_energy, K, work, work2, dth, th0, stq):
    """Fill ``K`` (zeroed here) with K(q) and return the elastic energy E(q) (J).

    ``work``/``work2`` are (4, m_max) scratch arrays, ``dth`` an ``nq`` and ``th0``/``stq``
    ``MAX_TUBES`` scratch vectors, all of ``q``'s dtype.
    """
    for i in range(K.shape[0]):
        K[i] = 0.0
    E = 0.0 * q[0]
    for s in range(2 * ip[IP_NT]):
        E += _section(q, ip, fp, s, variant_energy, K, work, work2, dth, th0, stq)
    return E
