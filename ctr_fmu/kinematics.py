"""Kinematics and Jacobians with moving section boundaries (seed eqs. 9-11; design note 3, 4.3).

The exterior sections S3 (backbone = tube 1) and S4 (tube 2) are integrated on grids whose ends
move with D1, D2, by 4th-order Zanna-Magnus steps with two Gauss points per step. The grid
Jacobian recursion of note 4.3 is exact for the discretised kinematics:

    J_{k+1} = Ad_{exp(-Om_k)} [ J_k + T(Om_k) dOm_k/dq ]
    dOm_k/dq = [(xa + xb)/2 + (sqrt3 h/6) ad_xa xb] dh/dq + (h/2)(Ma + Mb)
               + (sqrt3 h^2/12)(ad_xa Mb - ad_xb Ma),   Mi = d xi/dq|_X (x_i) + xi'(x_i) dx_i/dq

starting from the orifice frame's Jacobian ``Jo`` (note 4.2 item 3) in S3 and from the S3/S4
interface frame of tube 2, ``J2b4`` (item 7), in S4. The grid ends L1 and L2 are fixed material
points, so ``J_tip`` is the material Jacobian of the tip.

While sweeping, the kernel also accumulates the gravity generalised force as the exact derivative
of the discrete gravitational potential ``-sum_n s_n h mu a_g . r_n`` (Simpson weights ``s_n`` on
the grid nodes), consistent with the discrete elastic energy.
"""

import numpy as np

from ._jit import njit
from .layout import B13, B24, BLOCK_SECTION, BT3, FP_L1, FP_L2, FP_MU1, FP_MU2, IP_M, IP_N, IP_OFF
from .se3 import Ad, ad_into, expmap_into, rot_x, tangent_coefficients
from .strain import GAUSS, block_basis, mode_value, orifice_roll, theta_base

SQRT3 = np.sqrt(3.0)


@njit
def simpson_weight(n, N):
    """Weight (times h) of node n of a uniform N-step grid: Simpson, with a 3/8 tail for odd N."""
    if N == 1:
        return 0.5
    if N % 2 == 0:
        if n == 0 or n == N:
            return 1.0 / 3.0
        return 4.0 / 3.0 if n % 2 == 1 else 2.0 / 3.0
    if N == 3:
        return (3.0 / 8.0) * (1.0 if n == 0 or n == 3 else 3.0)
    M = N - 3  # Simpson on [0, M], 3/8 on [M, N]
    w = 0.0
    if n <= M:
        if n == 0 or n == M:
            w += 1.0 / 3.0
        else:
            w += 4.0 / 3.0 if n % 2 == 1 else 2.0 / 3.0
    if n >= M:
        w += (3.0 / 8.0) * (1.0 if n == M or n == N else 3.0)
    return w


@njit
def _sweep(q, ip, fp, block, N, a0, da1, da2, b0, db1, db2, g, J, mu, grav, Qg, frames, f0, work, buf):
    """Integrate one exterior section on its moving grid, updating ``g``, ``J`` and ``Qg`` in place.

    The section spans material abscissa [a0(q), b0(q)] of the block's tube with
    ``da/dD = (da1, da2)`` and ``db/dD = (db1, db2)``; ``frames[f0 + k]`` receives node k's frame.
    Only the columns that ``dOm/dq`` touches (D1, D2 and the block's own) get the T-term.
    ``buf`` is a (24 + 3 * nact, 6) scratch array of ``q``'s dtype.
    """
    nq = q.shape[0]
    off = ip[IP_OFF + block]
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    m = ip[IP_M + BLOCK_SECTION[block]]
    nact = 2 + 3 * m
    h = (b0 - a0) / N
    dh1 = (db1 - da1) / N
    dh2 = (db2 - da2) / N
    xa, xb, dxa, dxb = buf[0], buf[1], buf[2], buf[3]
    om, lead, u, v = buf[4], buf[5], buf[6], buf[7]
    Rs = buf[8:11, :3]
    ps = buf[11, :3]
    Rg = buf[12:15, :3]
    va, vb = buf[16], buf[17]  # basis values at the two Gauss points
    ca, cb = buf[18], buf[19]  # d x_i / d(D1, D2) at the Gauss points
    adx = buf[20:26]  # ad_xa columns
    dom = buf[26:26 + nact]  # active columns of dOm/dq, one per row of this block
    c = SQRT3 * h * h / 12.0
    frames[f0, :, :] = g
    for k in range(N + 1):
        if mu != 0.0:
            s = simpson_weight(k, N) * mu
            ag0 = g[0, 0] * grav[0] + g[1, 0] * grav[1] + g[2, 0] * grav[2]  # R^T a_g
            ag1 = g[0, 1] * grav[0] + g[1, 1] * grav[1] + g[2, 1] * grav[2]
            ag2 = g[0, 2] * grav[0] + g[1, 2] * grav[1] + g[2, 2] * grav[2]
            pot = grav[0] * g[0, 3] + grav[1] * g[1, 3] + grav[2] * g[2, 3]
            Qg[0] += s * pot * dh1
            Qg[1] += s * pot * dh2
            for i in range(nq):
                Qg[i] += s * h * (ag0 * J[3, i] + ag1 * J[4, i] + ag2 * J[5, i])
        if k == N:
            break
        for gi in range(2):
            frac = (k + GAUSS[gi]) / N
            X = a0 + (k + GAUSS[gi]) * h
            block_basis(ip, fp, block, X, val, der, der2, anti)
            x = xa if gi == 0 else xb
            dx = dxa if gi == 0 else dxb
            vv = va if gi == 0 else vb
            cc = ca if gi == 0 else cb
            for a in range(3):
                x[a] = mode_value(q, ip, block, a, m, val)
                dx[a] = mode_value(q, ip, block, a, m, der)
                x[3 + a] = 0.0
            x[3] = 1.0
            for i in range(m):
                vv[i] = val[i]
            cc[0] = da1 + frac * (db1 - da1)
            cc[1] = da2 + frac * (db2 - da2)
        ad_into(xa, xb, u)  # [xa, xb]
        for r in range(6):
            om[r] = 0.5 * h * (xa[r] + xb[r]) + c * u[r]
            lead[r] = 0.5 * (xa[r] + xb[r]) + (SQRT3 * h / 6.0) * u[r]
        # dOm/dq on the active columns: D1, D2, then (mode a, function i) of the block
        for col in range(nact):
            for r in range(6):
                u[r] = 0.0
                v[r] = 0.0
            if col < 2:
                for a in range(3):  # Mi = xi'(x_i) dx_i/dD
                    u[a] = dxa[a] * ca[col]
                    v[a] = dxb[a] * cb[col]
                for r in range(6):
                    dom[col, r] = lead[r] * (dh1 if col == 0 else dh2)
            else:
                a = (col - 2) // m
                i = (col - 2) - a * m
                u[a] = va[i]
                v[a] = vb[i]
                for r in range(6):
                    dom[col, r] = 0.0
            # 0.5 h (Ma + Mb) + c (ad_xa Mb - ad_xb Ma)
            ad_into(xa, v, adx[0])
            ad_into(xb, u, adx[1])
            for r in range(6):
                dom[col, r] += 0.5 * h * (u[r] + v[r]) + c * (adx[0, r] - adx[1, r])
        # J <- J + T(om) dOm on the active columns
        t2 = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
        a1, a2, a3, a4 = tangent_coefficients(t2)
        for col in range(nact):
            j = col if col < 2 else off + col - 2
            w = dom[col]
            ad_into(om, w, adx[0])
            ad_into(om, adx[0], adx[1])
            ad_into(om, adx[1], adx[2])
            ad_into(om, adx[2], adx[3])
            for r in range(6):
                J[r, j] += w[r] + a1 * adx[0, r] + a2 * adx[1, r] + a3 * adx[2, r] + a4 * adx[3, r]
        # J <- Ad_{exp(-om)} J = [[Rs^T, 0], [-Rs^T skew(ps), Rs^T]] J ;  g <- g exp(om)
        expmap_into(om, Rs, ps)
        for i in range(nq):
            w0, w1, w2 = J[0, i], J[1, i], J[2, i]
            e0 = J[3, i] - (ps[1] * w2 - ps[2] * w1)
            e1 = J[4, i] - (ps[2] * w0 - ps[0] * w2)
            e2 = J[5, i] - (ps[0] * w1 - ps[1] * w0)
            for r in range(3):
                J[r, i] = Rs[0, r] * w0 + Rs[1, r] * w1 + Rs[2, r] * w2
                J[3 + r, i] = Rs[0, r] * e0 + Rs[1, r] * e1 + Rs[2, r] * e2
        for r in range(3):
            for cidx in range(3):
                Rg[r, cidx] = g[r, 0] * Rs[0, cidx] + g[r, 1] * Rs[1, cidx] + g[r, 2] * Rs[2, cidx]
        for r in range(3):
            g[r, 3] += g[r, 0] * ps[0] + g[r, 1] * ps[1] + g[r, 2] * ps[2]
        for r in range(3):
            for cidx in range(3):
                g[r, cidx] = Rg[r, cidx]
        frames[f0 + k + 1, :, :] = g


@njit
def kinematics(q, ip, fp, grav, g_tip, J_tip, Qg, frames, work, work2, dth):
    """Tip frame, tip material Jacobian (6 x nq) and gravity force; fills ``frames`` with the nodes.

    ``frames`` has ``N3 + N4 + 2`` entries: the S3 grid nodes from the orifice to X1 = L1, then
    the S4 grid nodes of tube 2 from the interface to the tip. ``Qg`` is zeroed here; gravity is
    skipped when ``grav`` is zero.
    """
    nq = q.shape[0]
    D1 = q[0]
    D2 = q[1]
    L1 = fp[FP_L1]
    L2 = fp[FP_L2]
    N3 = ip[IP_N + 2]
    N4 = ip[IP_N + 3]
    has_g = grav[0] != 0.0 or grav[1] != 0.0 or grav[2] != 0.0
    for i in range(nq):
        Qg[i] = 0.0
    if has_g:
        # straight parts in the guide: potential mu g_x D^2 / 2 per tube
        Qg[0] -= fp[FP_MU1] * grav[0] * D1
        Qg[1] -= fp[FP_MU2] * grav[0] * D2
    # orifice frame (note 4.2 item 3)
    roll, k12 = orifice_roll(q, ip, fp, work)
    g = rot_x(roll)
    J = np.zeros((6, nq)) + 0.0 * q[0]
    J[0, 2] = 1.0
    J[0, 0] = k12
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    m12 = block_basis(ip, fp, 1, D1, val, der, der2, anti)
    o12 = ip[IP_OFF + 1]
    for i in range(m12):
        J[0, o12 + i] += anti[i]
    block_basis(ip, fp, 1, 0.0 * D1, val, der, der2, anti)
    for i in range(m12):
        J[0, o12 + i] -= anti[i]
    mmax = max(ip[IP_M + 2], ip[IP_M + 3])
    buf = np.zeros((28 + 3 * mmax, 6)) + 0.0 * q[0]
    mu3 = (fp[FP_MU1] + fp[FP_MU2]) if has_g else 0.0
    _sweep(q, ip, fp, B13, N3, D1, 1.0, 0.0, L1 + 0.0 * D1, 0.0, 0.0, g, J, mu3, grav, Qg, frames, 0, work, buf)
    # S3/S4 interface frame of tube 2 (note 4.2 item 7)
    b4 = L1 + D2 - D1
    th0 = theta_base(q, ip, fp, dth, work2)
    mt = block_basis(ip, fp, BT3, b4, val, der, der2, anti)
    theta = th0 + mode_value(q, ip, BT3, 0, mt, anti)
    t3 = mode_value(q, ip, BT3, 0, mt, val)
    g = g @ rot_x(theta)
    J = Ad(rot_x(-theta)) @ J
    ot3 = ip[IP_OFF + BT3]
    for i in range(nq):
        J[0, i] += dth[i]
    for i in range(mt):
        J[0, ot3 + i] += anti[i]
    J[0, 0] -= t3
    J[0, 1] += t3
    mu4 = fp[FP_MU2] if has_g else 0.0
    _sweep(q, ip, fp, B24, N4, b4, -1.0, 1.0, L2 + 0.0 * D1, 0.0, 0.0, g, J, mu4, grav, Qg, frames, N3 + 1, work, buf)
    g_tip[:, :] = g
    J_tip[:, :] = J
