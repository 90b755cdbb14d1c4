"""Kinematics and generalised forces with moving section boundaries (seed eqs. 9-11, 14; docs/model.md §3, §4,
docs/ntubes.md §5.4).

The N exterior sections (section N + p has backbone tube p, material X_p from the end of tube p - 1,
or the orifice, to L_p) are integrated on grids whose ends move with D, by 4th-order Zanna-Magnus
steps with two Gauss points per step:

    Om_k = (h/2)(xa + xb) + (sqrt3 h^2/12) ad_xa xb,        g_{k+1} = g_k exp(Om_k).

The first node frame is the orifice frame ``g_x(roll)``; at the end of tube p the next backbone's
frame is ``g_p(L_p) g_x(I_p)``, ``I_p`` tube p + 1's relative angle there (the interface angle of the
angle table). The grid Jacobian recursion of docs/model.md §4.3 (exact for the discretised kinematics),

    J_{k+1} = Ad_{exp(-Om_k)} [ J_k + T(Om_k) dOm_k/dq ]
    dOm_k/dq = [(xa + xb)/2 + (sqrt3 h/6) ad_xa xb] dh/dq + (h/2)(Ma + Mb)
               + (sqrt3 h^2/12)(ad_xa Mb - ad_xb Ma),   Mi = d xi/dq|_X (x_i) + xi'(x_i) dx_i/dq,

starts from the orifice frame's ``Jo = e1 droll/dq`` (docs/model.md §4.2 item 3) and, at each
interface, from ``Ad_{g_x(-I_p)} J + e1 dI_p/dq`` (item 7, the total derivative of the angle at
the moving point). It is never formed column by column here: the generalised force of node
wrenches ``w_n`` (tip force, gravity), ``Q = sum_n J_n^T w_n`` (seed eq. 14), is accumulated by the
transposed recursion, a backward sweep of the wrench ``Lambda``:

    mu_k = Ad_{exp(-Om_k)}^T Lambda_{k+1},   Q += dOm_k^T T(Om_k)^T mu_k,   Lambda_k = mu_k + w_k,

ending at each interface with ``Q += (e1 . Lambda) dI_p/dq`` and the wrench rotated into the outer
tube's frame, and at the orifice with ``Q += (e1 . Lambda) droll/dq``. The tip Jacobian is the same
sweep with unit tip wrenches. Gravity is the exact derivative of the discrete potential
``-sum_n s_n h mu a_g . r_n`` (Simpson weights ``s_n`` on the grid nodes, ``mu`` the mass per
length of the section's tubes), consistent with the discrete elastic energy.
"""

import numpy as np

from ._jit import njit
from .layout import (
    FP_MU,
    IP_BSEC,
    IP_EXI,
    IP_M,
    IP_N,
    IP_NT,
    IP_OFF,
    IP_SB0,
    M_MAX,
    length_rate,
    point_rate,
    section_span,
    tube_constant,
)
from .se3 import ad_into, expmap_into, rot_x_into, tangent_coefficients
from .strain import GAUSS, angle_gradient, angle_value, block_basis, mode_value

SQRT3 = np.sqrt(3.0)

# per-step record of the forward sweep: the Gauss points' strains (xa, xb), their X-derivatives
# (angular), the increment, its exponential and the basis values at both points (va, vb)
TR_XA, TR_XB, TR_DXA, TR_DXB, TR_OM, TR_R, TR_P, TR_VA = 0, 6, 12, 15, 18, 24, 33, 36
TR_MMAX = M_MAX  # functions per mode of the highest basis order
# the optional second record, for the analytic Jacobian: the basis' X-derivatives at both Gauss
# points (DR_DA, then DR_DA + TR_MMAX) and the strains' second X-derivatives (angular) at each
DR_DA, DR_DDA, DR_DDB = 0, 2 * TR_MMAX, 2 * TR_MMAX + 3
DR_WIDTH = DR_DDB + 3


def trajectory_width(mmax: int = TR_MMAX) -> int:
    """Columns of the per-step record (two basis vectors of ``mmax`` entries at the end)."""
    return TR_VA + 2 * mmax


@njit(inline="always")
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
def _forward_section(q, ip, fp, block, N, a0, b0, frames, f0, traj, s0, work, rec):
    """Zanna-Magnus sweep of one section from the node frame ``frames[f0]`` (set by the caller):
    records each step in ``traj[s0 + k]`` (and, unless ``rec`` is None, its basis' derivatives in
    ``rec[s0 + k]``: ``DR_*``) and the node frames ``frames[f0 + k + 1]``."""
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    m = ip[IP_M + ip[IP_BSEC + block]]
    h = (b0 - a0) / N
    c = SQRT3 * h * h / 12.0
    for k in range(N):
        row = traj[s0 + k]
        for gi in range(2):
            X = a0 + (k + GAUSS[gi]) * h
            block_basis(ip, fp, block, X, val, der, der2, anti)
            xo = TR_XA if gi == 0 else TR_XB
            do = TR_DXA if gi == 0 else TR_DXB
            vo = TR_VA + gi * TR_MMAX
            for a in range(3):
                row[xo + a] = mode_value(q, ip, block, a, m, val)
                row[do + a] = mode_value(q, ip, block, a, m, der)
                row[xo + 3 + a] = 0.0
            row[xo + 3] = 1.0
            for i in range(m):
                row[vo + i] = val[i]
            if rec is not None:  # a compile-time branch: rec is None or an array
                dr = rec[s0 + k]
                for i in range(m):
                    dr[DR_DA + gi * TR_MMAX + i] = der[i]
                for a in range(3):
                    dr[(DR_DDA if gi == 0 else DR_DDB) + a] = mode_value(q, ip, block, a, m, der2)
        xa = row[TR_XA:TR_XA + 6]
        xb = row[TR_XB:TR_XB + 6]
        om = row[TR_OM:TR_OM + 6]
        ad_into(xa, xb, om)
        for r in range(6):
            om[r] = 0.5 * h * (xa[r] + xb[r]) + c * om[r]
        Rs = row[TR_R:TR_R + 9].reshape((3, 3))
        ps = row[TR_P:TR_P + 3]
        expmap_into(om, Rs, ps)
        g = frames[f0 + k]
        g1 = frames[f0 + k + 1]
        for r in range(3):
            g1[r, 3] = g[r, 3] + g[r, 0] * ps[0] + g[r, 1] * ps[1] + g[r, 2] * ps[2]
            for cc in range(3):
                g1[r, cc] = g[r, 0] * Rs[0, cc] + g[r, 1] * Rs[1, cc] + g[r, 2] * Rs[2, cc]
            g1[3, r] = 0.0
        g1[3, 3] = 1.0


@njit
def forward_kinematics(q, ip, fp, frames, traj, work, rec=None):
    """Node frames of the exterior sections (``frames``, their steps + 1 each, section by section;
    the first node of each is the backbone's frame at the section's start) and the per-step record
    (and unless ``rec`` is None, an (n_steps, DR_WIDTH) array, the basis' derivatives at the Gauss
    points: ``DR_*``)."""
    n = ip[IP_NT]
    rot_x_into(angle_value(q, ip, fp, 0, work), frames[0])  # g_x(roll), seed eq. 4
    f0 = 0
    for p in range(n):
        s = n + p
        N = ip[IP_N + s]
        xa, xb = section_span(q, ip, fp, s)
        _forward_section(q, ip, fp, ip[IP_SB0 + s], N, xa + q[p], xb + q[p], frames, f0, traj, f0 - p, work, rec)
        if p < n - 1:  # the next backbone's frame at the interface: g_p(L_p) g_x(I_p)
            theta = angle_value(q, ip, fp, ip[IP_EXI + p], work)
            g = frames[f0 + N]
            g1 = frames[f0 + N + 1]
            ct = np.cos(theta)
            st = np.sin(theta)
            for r in range(4):
                g1[r, 0] = g[r, 0]
                g1[r, 1] = ct * g[r, 1] + st * g[r, 2]
                g1[r, 2] = -st * g[r, 1] + ct * g[r, 2]
                g1[r, 3] = g[r, 3]
        f0 += N + 1


@njit(inline="always")
def _node_gravity(fp, s, N, n, g, grav, weight, lam, Q, pot):
    """Add the node load ``[0; weight R^T a_g]`` to ``lam`` and the grid-motion terms
    ``pot (a_g . r) dh/dD_j`` to the D rows of Q (``pot``: Simpson weight times mass per length)."""
    for a in range(3):
        lam[3 + a] += weight * (g[0, a] * grav[0] + g[1, a] * grav[1] + g[2, a] * grav[2])
    ag = grav[0] * g[0, 3] + grav[1] * g[1, 3] + grav[2] * g[2, 3]
    for j in range(n):
        Q[j] += ag * pot * length_rate(fp, s, j) / N


@njit
def _backward_section(q, ip, fp, s, traj, s0, frames, f0, lam, Q, mu_line, grav, tmp):
    """Transposed Jacobian recursion over exterior section s (module docstring).

    ``lam`` enters as the wrench at the section's last node (its own node load not yet added)
    and leaves as the wrench at node 0, node load included. ``mu_line`` is the mass per length
    (0 skips gravity); ``tmp`` is a (8, 6) scratch array.
    """
    n = ip[IP_NT]
    block = ip[IP_SB0 + s]
    off = ip[IP_OFF + block]
    m = ip[IP_M + s]
    N = ip[IP_N + s]
    xa, xb = section_span(q, ip, fp, s)
    h = (xb - xa) / N
    c = SQRT3 * h * h / 12.0
    mu = tmp[0]
    nu = tmp[1]
    rho_a = tmp[2]
    rho_b = tmp[3]
    u = tmp[4]
    w = tmp[5]
    lead = tmp[6]
    p = s - n
    if mu_line != 0.0:
        sw = simpson_weight(N, N) * mu_line
        _node_gravity(fp, s, N, n, frames[f0 + N], grav, sw * h, lam, Q, sw)
    for k in range(N - 1, -1, -1):
        row = traj[s0 + k]
        Rs = row[TR_R:TR_R + 9].reshape((3, 3))
        ps = row[TR_P:TR_P + 3]
        # mu = Ad_{exp(-om)}^T lam = [R m + p x (R f); R f]
        for r in range(3):
            w[r] = Rs[r, 0] * lam[0] + Rs[r, 1] * lam[1] + Rs[r, 2] * lam[2]
            w[3 + r] = Rs[r, 0] * lam[3] + Rs[r, 1] * lam[4] + Rs[r, 2] * lam[5]
        mu[0] = w[0] + ps[1] * w[5] - ps[2] * w[4]
        mu[1] = w[1] + ps[2] * w[3] - ps[0] * w[5]
        mu[2] = w[2] + ps[0] * w[4] - ps[1] * w[3]
        mu[3] = w[3]
        mu[4] = w[4]
        mu[5] = w[5]
        # nu = T(om)^T mu, with ad^T y = -[k x y_w + v x y_v; k x y_v]
        om = row[TR_OM:TR_OM + 6]
        t2 = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
        a1, a2, a3, a4 = tangent_coefficients(t2)
        for r in range(6):
            nu[r] = mu[r]
            u[r] = mu[r]
        coefs = (a1, a2, a3, a4)
        for pw in range(4):
            ad_transpose(om, u, w)
            for r in range(6):
                u[r] = w[r]
                nu[r] += coefs[pw] * w[r]
        xa_ = row[TR_XA:TR_XA + 6]
        xb_ = row[TR_XB:TR_XB + 6]
        ad_transpose(xa_, nu, rho_a)
        ad_transpose(xb_, nu, rho_b)
        # Q += dOm^T nu: block columns (mode a, function i) ...
        for a in range(3):
            for i in range(m):
                va = row[TR_VA + i]
                vb = row[TR_VA + TR_MMAX + i]
                Q[off + a * m + i] += 0.5 * h * (va + vb) * nu[a] + c * (vb * rho_a[a] - va * rho_b[a])
        # ... and the D columns: lead dh/dD + moving Gauss points xi'(x_i) dx_i/dD
        ad_into(xa_, xb_, lead)
        ln = 0.0 * nu[0]
        for r in range(6):
            ln += (0.5 * (xa_[r] + xb_[r]) + (SQRT3 * h / 6.0) * lead[r]) * nu[r]
        sa = 0.0 * nu[0]
        sb = 0.0 * nu[0]
        for a in range(3):
            dxa = row[TR_DXA + a]
            dxb = row[TR_DXB + a]
            sa += dxa * (0.5 * h * nu[a] - c * rho_b[a])
            sb += dxb * (0.5 * h * nu[a] + c * rho_a[a])
        fa = (k + GAUSS[0]) / N
        fb = (k + GAUSS[1]) / N
        for j in range(n):
            Q[j] += (ln * length_rate(fp, s, j) / N + sa * point_rate(fp, s, fa, p, j)
                     + sb * point_rate(fp, s, fb, p, j))
        for r in range(6):
            lam[r] = mu[r]
        if mu_line != 0.0:
            sw = simpson_weight(k, N) * mu_line
            _node_gravity(fp, s, N, n, frames[f0 + k], grav, sw * h, lam, Q, sw)


@njit(inline="always")
def ad_transpose(x, y, out):
    """``out = ad_x^T y = -[k x y_w + v x y_v; k x y_v]`` for ``x = [k; v]``."""
    o0 = -(x[1] * y[2] - x[2] * y[1]) - (x[4] * y[5] - x[5] * y[4])
    o1 = -(x[2] * y[0] - x[0] * y[2]) - (x[5] * y[3] - x[3] * y[5])
    o2 = -(x[0] * y[1] - x[1] * y[0]) - (x[3] * y[4] - x[4] * y[3])
    o3 = -(x[1] * y[5] - x[2] * y[4])
    o4 = -(x[2] * y[3] - x[0] * y[5])
    o5 = -(x[0] * y[4] - x[1] * y[3])
    out[0] = o0
    out[1] = o1
    out[2] = o2
    out[3] = o3
    out[4] = o4
    out[5] = o5


@njit
def _add_angle_force(q, ip, fp, e, lam0, Q, dth, work):
    """``Q += lam0 d(angle e)/dq``: the roll of a frame about its x axis does work against the moment."""
    angle_gradient(q, ip, fp, e, dth, work)
    for i in range(q.shape[0]):
        Q[i] += lam0 * dth[i]


@njit
def generalised_force(q, ip, fp, W_tip, grav, frames, traj, Q, work, tmp, dth):
    """``Q = J_tip^T W_tip + Q_gravity`` (seed eq. 14) by the backward sweep; ``Q`` is overwritten.

    ``W_tip`` is the tip wrench ``[m; f]`` in the tip frame; ``grav`` the gravity acceleration in
    the spatial frame (zero skips it). ``frames``/``traj`` come from :func:`forward_kinematics` at
    the same ``q``. ``tmp`` is a (9, 6) and ``dth`` an nq scratch.
    """
    n = ip[IP_NT]
    nq = q.shape[0]
    for i in range(nq):
        Q[i] = 0.0
    has_g = grav[0] != 0.0 or grav[1] != 0.0 or grav[2] != 0.0
    if has_g:  # straight parts in the guide: potential mu g_x D^2 / 2 per tube
        for j in range(n):
            Q[j] -= tube_constant(fp, j, FP_MU) * grav[0] * q[j]
    lam = tmp[8]
    for r in range(6):
        lam[r] = W_tip[r]
    f0 = frames.shape[0]
    s0 = traj.shape[0]
    mu_line = 0.0
    for p in range(n - 1, -1, -1):
        s = n + p
        N = ip[IP_N + s]
        f0 -= N + 1
        s0 -= N
        if has_g:
            mu_line += tube_constant(fp, p, FP_MU)
        _backward_section(q, ip, fp, s, traj, s0, frames, f0, lam, Q, mu_line, grav, tmp)
        if p == 0:  # Jo = e1 droll/dq  (docs/model.md §4.2 item 3)
            _add_angle_force(q, ip, fp, 0, lam[0], Q, dth, work)
        else:  # Ad_{g_x(-I)} J + e1 dI/dq at the end of tube p - 1  (docs/model.md §4.2 item 7)
            e = ip[IP_EXI + p - 1]
            _add_angle_force(q, ip, fp, e, lam[0], Q, dth, work)
            theta = angle_value(q, ip, fp, e, work)
            ct = np.cos(theta)
            st = np.sin(theta)
            for base in (0, 3):  # the wrench in tube p - 1's frame: R_x(theta)
                y = lam[base + 1]
                zz = lam[base + 2]
                lam[base + 1] = ct * y - st * zz
                lam[base + 2] = st * y + ct * zz


@njit
def tip_jacobian(q, ip, fp, frames, traj, J, work, tmp, dth):
    """Body Jacobian of the tip material frame (6 x nq), row i = ``Q`` of the unit tip wrench e_i.

    ``tmp`` is a (11, 6) scratch (rows 9, 10: the unit wrench and a zero gravity), ``dth`` nq.
    """
    W = tmp[9]
    grav = tmp[10, :3]
    grav[:] = 0.0
    for i in range(6):
        W[:] = 0.0
        W[i] = 1.0
        generalised_force(q, ip, fp, W, grav, frames, traj, J[i], work, tmp, dth)
