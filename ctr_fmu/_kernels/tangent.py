"""Exact Jacobian ``dR/dq`` of the static residual ``R = K - Q_e`` (seed eqs. 13-14), all columns
in one pass: the derivative of the forward frame sweep and of the backward wrench sweep of
:mod:`ctr_fmu._kernels.kinematics`, plus ``dK/dq`` of :mod:`ctr_fmu._kernels.elastic_tangent`.

Forward sweep: the body Jacobians of every grid node, by the grid recursion of docs/model.md §4.3,

    J_{k+1} = Ad_{exp(-Om_k)} [J_k + T(Om_k) G_k],        G_k = dOm_k/dq,

started from ``J_0 = e1 droll/dq`` (the orifice frame) in the first exterior section and, at the
end of each tube p but the innermost, from ``Ad_{g_x(-I_p)} J + e1 dI_p/dq`` (docs/model.md §4.2
items 3 and 7, docs/ntubes.md §5.4; ``I_p`` the interface angle of the angle table). ``G_k`` has
columns D1..DN and the section's own block only.

Backward sweep: the generalised force is ``Q = sum_k G_k^T T_k^T mu_k + sum_p e1.Lambda(I_p) dI_p/dq
+ e1.Lambda_0 droll/dq`` (+ the gravity grid terms), with ``mu_k`` the wrench beyond node k in
node k's frame. With ``Lambda^s`` the same wrench in the spatial frame (the sum of the node loads
``[r_n x F_n; F_n]`` and of the tip wrench beyond node k), ``mu_k = Ad_{g_k}^T Lambda^s`` and

    d mu_k = ad^T_{J_k dq} mu_k + Ad_{g_k}^T d Lambda^s,
    d Lambda^s = sum_n [dr_n x F_n + r_n x dF_n; dF_n],        dr_n = R_n J_n^v dq,

so that

    dQ = sum_k [ (T_k G_k)^T d mu_k + G_k^T (d(T^T mu_k)/dOm) G_k + d^2(Om_k . nu_k)/dq^2 ]
         + sum_p [dI_p/dq (x) d(e1.Lambda(I_p)) + e1.Lambda(I_p) d^2 I_p/dq^2] + (same at the orifice),

with ``nu_k = T_k^T mu_k``. Inside a section both sweeps work in split form: ``J_k = Phi_k J_0 +
Lam_k`` (``Phi_k`` the 6 x 6 transport of the section's first node Jacobian, ``Lam_k`` the section's
own steps on its local columns) and ``d Lambda^s_k = d Lambda^s_N + S_k J_0 + sigma_k`` (the node
loads inside the section), so that a step's ``(T_k G_k)^T d mu_k`` and ``G_k^T (d(T^T mu_k)/dOm) G_k``
are ``G_k^T`` times one 6-row factor on the local columns and ``J_0`` together, plus a factor (nl x 6)
on ``d Lambda^s_N``: the factors on ``J_0`` and ``d Lambda^s_N`` are summed over the section's steps
and applied to the nq columns once per section (:func:`_section_wrench_tangents`); in the first
exterior section, whose ``J_0`` is the orifice frame's roll row, both sweeps carry one column of
``Phi_k`` and of the factor on ``J_0`` instead of six (:func:`_first_node_columns`). The second
derivative of the Zanna-Magnus increment ``Om = (h/2)(xa + xb) + (sqrt3 h^2/12) ad_xa xb`` (h and the
Gauss points move with D) is local to the step: its (D, D), (D, block) and (block, block) entries are written out in
:func:`_increment_hessian`. Every formula is the derivative of the discrete model, exact to
round-off. The angles' second derivatives come from the angle table
(:func:`~ctr_fmu._kernels.strain.angle_hessian`).
"""

import numpy as np

from ._jit import njit
from .buffers import aligned_zeros
from .elastic_tangent import G_SIZE, NL_ELASTIC, elastic_jacobian
from .kinematics import (
    DR_DA,
    DR_DDA,
    DR_DDB,
    DR_WIDTH,
    TR_DXA,
    TR_DXB,
    TR_MMAX,
    TR_OM,
    TR_P,
    TR_R,
    TR_VA,
    TR_XA,
    TR_XB,
    ad_transpose,
    forward_kinematics,
    simpson_weight,
)
from .layout import (
    FP_MU,
    IP_EXI,
    IP_M,
    IP_N,
    IP_NT,
    IP_OFF,
    IP_SB0,
    M_MAX,
    MAX_TUBES,
    VECTOR_WIDTH,
    length_rate,
    padded_width,
    point_rate,
    section_span,
    tube_constant,
    vector_padded,
)
from .se3 import ad_into, tangent_coefficient_derivatives, tangent_coefficients
from .strain import GAUSS, angle_gradient, angle_hessian

SQRT3 = np.sqrt(3.0)
C_ZANNA = SQRT3 / 12.0
NL_MAX = MAX_TUBES + 3 * TR_MMAX  # local columns of a step: D1..DN, one block of 3 modes
NL_PAD = vector_padded(NL_MAX)  # the workspaces' width for them
# rows of the ``rows`` workspace
RW_THETA, RW_LS, RW_MU, RW_DR, RW_DA = 0, 1, 7, 13, 16
N_ROWS = RW_DA + MAX_TUBES  # the last MAX_TUBES rows: the angle bases' gradients of a section
V_ROWS = 30  # rows of the small vector scratch ``v``
# the flat scratch ``wacc`` of the backward sweep: the transpose of a section's summed factor on dLs_N
# (W_L, 6 rows NL_PAD apart)
FW_L = 0
# the width of the backward sweep's local sums: a section's local columns (padded), then the six of
# its factor W_J on J_0 and two zero columns (a whole number of vectors)
HW_WIDTH = NL_PAD + VECTOR_WIDTH


def jacobian_workspace(nq: int, n_frames: int, n_tubes: int, mmax: int):
    """Preallocated arrays for :func:`residual_jacobian` (a robot of ``n_tubes`` tubes, nq coordinates),
    each on a cache line (:mod:`ctr_fmu._kernels.buffers`)."""
    n_steps = n_frames - n_tubes
    shapes = ((n_frames, 6, nq), (3, n_steps, 6, NL_PAD), (N_ROWS, nq), G_SIZE, (2, 4, mmax), (V_ROWS, max(6, MAX_TUBES)),
              (3, NL_MAX, HW_WIDTH), (NL_ELASTIC, NL_ELASTIC), (MAX_TUBES, NL_ELASTIC), (2, MAX_TUBES), (n_frames, 6, 6),
              (n_frames, 6, NL_PAD), 6 * NL_PAD, (6, 6 + NL_PAD), (n_steps, DR_WIDTH))
    return tuple(aligned_zeros(shape) for shape in shapes)


@njit(inline="always")
def _glob(l, off, n):
    """Global column of local column l of a step (0..n-1: D1..DN, n + t: the block's t-th)."""
    return l if l < n else off + l - n


@njit(inline="always")
def _first_node_columns(s, n, nl, nlp):
    """``(nphi, oj, width)`` of exterior section s: how many columns of ``J_0`` (the section's first
    node Jacobian) its sweeps carry, where the factor on them starts in the backward sweep's local
    sums, and the width of those sums' vector loops. The first exterior section starts at the
    orifice frame, ``J_0 = e1 droll/dq`` (module docstring), whose rows 1..5 are zero: only the first
    column of ``Phi_k`` and of the factor W_J is needed, and that column takes the first padding
    column of the local block when there is one. Other sections carry all six."""
    if s == n:
        oj = nl if nl < nlp else nlp
        return 1, oj, padded_width(oj + 1)
    return 6, nlp, nlp + VECTOR_WIDTH


@njit(inline="always")
def _step_operator(row, h, fp, s, N, n, p, fa, fb, m, G, v):
    """``G = dOm/dq`` of one Zanna-Magnus step of exterior section s (backbone p) on its local
    columns (module docstring); ``fa``/``fb`` are the Gauss points' fractions of the section."""
    xa = row[TR_XA:TR_XA + 6]
    xb = row[TR_XB:TR_XB + 6]
    c = C_ZANNA * h * h
    lead, ua, ub, dxa, dxb, pa, pb, e = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
    ad_into(xa, xb, lead)
    for r in range(6):
        dxa[r] = row[TR_DXA + r] if r < 3 else 0.0
        dxb[r] = row[TR_DXB + r] if r < 3 else 0.0
    ad_into(xb, dxa, ua)
    ad_into(xa, dxb, ub)
    for j in range(n):
        dh = length_rate(fp, s, j) / N
        ca = point_rate(fp, s, fa, p, j)
        cb = point_rate(fp, s, fb, p, j)
        for r in range(6):
            base = 0.5 * (xa[r] + xb[r]) + 2.0 * C_ZANNA * h * lead[r]
            G[r, j] = base * dh + 0.5 * h * (dxa[r] * ca + dxb[r] * cb) + c * (ub[r] * cb - ua[r] * ca)
    for a in range(3):
        for r in range(6):
            e[r] = 0.0
        e[a] = 1.0
        ad_into(xa, e, pa)
        ad_into(xb, e, pb)
        for i in range(m):
            va = row[TR_VA + i]
            vb = row[TR_VA + TR_MMAX + i]
            col = n + a * m + i
            for r in range(6):
                G[r, col] = c * (vb * pa[r] - va * pb[r])
            G[a, col] += 0.5 * h * (va + vb)


@njit
def _section_frame_tangents(q, ip, fp, s, traj, s0, Jn, f0, steps, v, YZ, phis, lams):
    """The grid recursion of exterior section s in the split form ``J_k = Phi_k J_0 + Lam_k``
    (docs/model.md §4.3): ``Phi_{k+1} = Ad_k Phi_k`` (6 x 6, ``Phi_0 = I``) carries the section's
    first node Jacobian ``J_0 = Jn[f0]``, ``Lam_{k+1} = Ad_k (Lam_k + T_k G_k)`` (``Lam_0 = 0``) the
    section's own steps on its local columns, ``Ad_k = Ad_{exp(-Om_k)}``. Stores them per node in
    ``phis``/``lams`` (of ``Phi``, the columns :func:`_first_node_columns` names), and per step
    (``steps[0..2]``) ``G_k``, ``T(Om_k) G_k`` (local columns) and the first three columns
    ``[T_w; T_vw]`` of ``T(Om_k)``; the full Jacobian of the section's last node goes to ``Jn[f0 + N]``."""
    n = ip[IP_NT]
    p = s - n
    off = ip[IP_OFF + ip[IP_SB0 + s]]
    m = ip[IP_M + s]
    N = ip[IP_N + s]
    nl = n + 3 * m
    nlp = padded_width(nl)
    nphi = _first_node_columns(s, n, nl, nlp)[0]
    nq = q.shape[0]
    xa, xb = section_span(q, ip, fp, s)
    h = (xb - xa) / N
    Y = YZ[0]
    Z = YZ[1]
    P0 = phis[f0]
    L0 = lams[f0]
    for r in range(6):
        for c in range(6):
            P0[r, c] = 1.0 if r == c else 0.0
        for l in range(nlp):
            L0[r, l] = 0.0
    for k in range(N):
        row = traj[s0 + k]
        G = steps[0, s0 + k]
        _step_operator(row, h, fp, s, N, n, p, (k + GAUSS[0]) / N, (k + GAUSS[1]) / N, m, G, v)
        om = row[TR_OM:TR_OM + 6]
        a1, a2, a3, a4 = tangent_coefficients(om[0] * om[0] + om[1] * om[1] + om[2] * om[2])
        _tangent_apply(om, a1, a2, a3, a4, G, lams[f0 + k], steps[1, s0 + k], Y, steps[2, s0 + k], Z, nlp)
        Rs = row[TR_R:TR_R + 9]
        pp = row[TR_P:TR_P + 3]
        _ad_inverse_exp_rows(Rs, pp, phis[f0 + k], phis[f0 + k + 1], nphi)
        _ad_inverse_exp_rows(Rs, pp, Y, lams[f0 + k + 1], nlp)
    # J_N = Phi_N J_0 + Lam_N
    PN = phis[f0 + N]
    LN = lams[f0 + N]
    J0 = Jn[f0]
    JN = Jn[f0 + N]
    for r in range(6):
        if nphi == 1:
            p0 = PN[r, 0]
            for j in range(nq):
                JN[r, j] = p0 * J0[0, j]
        else:
            for j in range(nq):
                acc = 0.0
                for c in range(6):
                    acc += PN[r, c] * J0[c, j]
                JN[r, j] = acc
        for l in range(nl):
            JN[r, _glob(l, off, n)] += LN[r, l]


@njit(inline="always")
def _ad_rows(om, X, out, n):
    """``out[:, :n] = ad_om X[:, :n]``, ``ad_om = [[w^, 0], [v^, w^]]``."""
    w0, w1, w2, v0, v1, v2 = om[0], om[1], om[2], om[3], om[4], om[5]
    for l in range(n):
        out[0, l] = w1 * X[2, l] - w2 * X[1, l]
        out[1, l] = w2 * X[0, l] - w0 * X[2, l]
        out[2, l] = w0 * X[1, l] - w1 * X[0, l]
        out[3, l] = w1 * X[5, l] - w2 * X[4, l] + v1 * X[2, l] - v2 * X[1, l]
        out[4, l] = w2 * X[3, l] - w0 * X[5, l] + v2 * X[0, l] - v0 * X[2, l]
        out[5, l] = w0 * X[4, l] - w1 * X[3, l] + v0 * X[1, l] - v1 * X[0, l]


@njit(inline="always")
def _tangent_apply(om, a1, a2, a3, a4, G, L, TG, Y, Tm, Z, nl):
    """``TG = T(om) G`` and ``Y = TG + L`` on nl columns, with ``T = I + a1 A + a2 A^2 + a3 A^3 + a4 A^4``
    (``A = ad_om``) formed once as its blocks ``[[T_w, 0], [T_vw, T_w]]``: its first three columns
    ``[T_w; T_vw]`` by the Horner form on the unit twists ``[e_c; 0]`` (the other three are
    ``[0; T_w]``, since A maps ``[0; v]`` to ``[0; w x v]``)."""
    for r in range(6):
        for c in range(3):
            Tm[r, c] = a4 if r == c else 0.0
    for coef in (a3, a2, a1, 1.0):
        _ad_rows(om, Tm, Z, 3)
        for r in range(6):
            for c in range(3):
                Tm[r, c] = Z[r, c] + (coef if r == c else 0.0)
    w00, w01, w02, w10, w11, w12, w20, w21, w22 = (Tm[0, 0], Tm[0, 1], Tm[0, 2], Tm[1, 0], Tm[1, 1], Tm[1, 2],
                                                   Tm[2, 0], Tm[2, 1], Tm[2, 2])
    v00, v01, v02, v10, v11, v12, v20, v21, v22 = (Tm[3, 0], Tm[3, 1], Tm[3, 2], Tm[4, 0], Tm[4, 1], Tm[4, 2],
                                                   Tm[5, 0], Tm[5, 1], Tm[5, 2])
    for l in range(nl):
        g0, g1, g2, g3, g4, g5 = G[0, l], G[1, l], G[2, l], G[3, l], G[4, l], G[5, l]
        t0 = w00 * g0 + w01 * g1 + w02 * g2
        t1 = w10 * g0 + w11 * g1 + w12 * g2
        t2 = w20 * g0 + w21 * g1 + w22 * g2
        t3 = v00 * g0 + v01 * g1 + v02 * g2 + w00 * g3 + w01 * g4 + w02 * g5
        t4 = v10 * g0 + v11 * g1 + v12 * g2 + w10 * g3 + w11 * g4 + w12 * g5
        t5 = v20 * g0 + v21 * g1 + v22 * g2 + w20 * g3 + w21 * g4 + w22 * g5
        TG[0, l] = t0
        TG[1, l] = t1
        TG[2, l] = t2
        TG[3, l] = t3
        TG[4, l] = t4
        TG[5, l] = t5
        Y[0, l] = t0 + L[0, l]
        Y[1, l] = t1 + L[1, l]
        Y[2, l] = t2 + L[2, l]
        Y[3, l] = t3 + L[3, l]
        Y[4, l] = t4 + L[4, l]
        Y[5, l] = t5 + L[5, l]


@njit(inline="always")
def _ad_inverse_exp_rows(Rs, p, X, out, n):
    """``out[:, :n] = Ad_{exp(-Om)} X[:, :n]``: ``[w; v] -> [R^T w; R^T (v - p x w)]`` (R row-major in Rs)."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = Rs[0], Rs[1], Rs[2], Rs[3], Rs[4], Rs[5], Rs[6], Rs[7], Rs[8]
    p0, p1, p2 = p[0], p[1], p[2]
    for j in range(n):
        w0, w1, w2 = X[0, j], X[1, j], X[2, j]
        u0 = X[3, j] - (p1 * w2 - p2 * w1)
        u1 = X[4, j] - (p2 * w0 - p0 * w2)
        u2 = X[5, j] - (p0 * w1 - p1 * w0)
        out[0, j] = R00 * w0 + R10 * w1 + R20 * w2
        out[1, j] = R01 * w0 + R11 * w1 + R21 * w2
        out[2, j] = R02 * w0 + R12 * w1 + R22 * w2
        out[3, j] = R00 * u0 + R10 * u1 + R20 * u2
        out[4, j] = R01 * u0 + R11 * u1 + R21 * u2
        out[5, j] = R02 * u0 + R12 * u1 + R22 * u2


@njit(inline="always")
def _body_wrench(g, Ls, out):
    """``out = Ad_g^T Ls = [R^T (m - r x f); R^T f]``: a spatial wrench in the frame g."""
    m0 = Ls[0] - (g[1, 3] * Ls[5] - g[2, 3] * Ls[4])
    m1 = Ls[1] - (g[2, 3] * Ls[3] - g[0, 3] * Ls[5])
    m2 = Ls[2] - (g[0, 3] * Ls[4] - g[1, 3] * Ls[3])
    for a in range(3):
        out[a] = g[0, a] * m0 + g[1, a] * m1 + g[2, a] * m2
        out[3 + a] = g[0, a] * Ls[3] + g[1, a] * Ls[4] + g[2, a] * Ls[5]


@njit
def _wrench_tangent_axial(g, J, mu, dLs, dmu):
    """Row 0 of ``dmu = ad^T_{J dq} mu + Ad_g^T dLs`` (the axial moment's derivative, 1 x nq), with
    ``ad_x^T mu = [mu_w x k + mu_v x v; mu_v x k]`` for ``x = [k; v]``."""
    nq = J.shape[1]
    R00, R10, R20 = g[0, 0], g[1, 0], g[2, 0]
    r0, r1, r2 = g[0, 3], g[1, 3], g[2, 3]
    w1, w2, u1, u2 = mu[1], mu[2], mu[4], mu[5]
    for j in range(nq):
        f0, f1, f2 = dLs[3, j], dLs[4, j], dLs[5, j]
        m0 = dLs[0, j] - (r1 * f2 - r2 * f1)
        m1 = dLs[1, j] - (r2 * f0 - r0 * f2)
        m2 = dLs[2, j] - (r0 * f1 - r1 * f0)
        dmu[0, j] = (R00 * m0 + R10 * m1 + R20 * m2 + w1 * J[2, j] - w2 * J[1, j]
                     + u1 * J[5, j] - u2 * J[4, j])


@njit(inline="always")
def _rotate(g, x0, x1, x2):
    """``R x`` for the rotation block ``R`` of the frame g."""
    return (g[0, 0] * x0 + g[0, 1] * x1 + g[0, 2] * x2, g[1, 0] * x0 + g[1, 1] * x1 + g[1, 2] * x2,
            g[2, 0] * x0 + g[2, 1] * x1 + g[2, 2] * x2)


@njit(inline="always")
def _add_point_wrench(g, F0, F1, F2, Ls):
    """``Ls += [r x F; F]``: a force F (spatial) at the frame g's origin r."""
    r0, r1, r2 = g[0, 3], g[1, 3], g[2, 3]
    Ls[0] += r1 * F2 - r2 * F1
    Ls[1] += r2 * F0 - r0 * F2
    Ls[2] += r0 * F1 - r1 * F0
    Ls[3] += F0
    Ls[4] += F1
    Ls[5] += F2


@njit
def _point_force_tangent(g, J, F, dF_body, Ls, dLs, dr):
    """Add a force ``F`` (spatial) at the frame g's origin: ``Ls += [r x F; F]``, and
    ``dLs += [dr x F + r x dF; dF]`` with ``dr = R J^v`` and ``dF = R (J^w x dF_body)``
    (``dF_body`` the body force of a follower load, zero for a spatially fixed force)."""
    nq = J.shape[1]
    r0, r1, r2 = g[0, 3], g[1, 3], g[2, 3]
    _add_point_wrench(g, F[0], F[1], F[2], Ls)
    follower = dF_body[0] != 0.0 or dF_body[1] != 0.0 or dF_body[2] != 0.0
    for j in range(nq):
        d0, d1, d2 = _rotate(g, J[3, j], J[4, j], J[5, j])
        dr[0, j] = d0
        dr[1, j] = d1
        dr[2, j] = d2
        dLs[0, j] += d1 * F[2] - d2 * F[1]
        dLs[1, j] += d2 * F[0] - d0 * F[2]
        dLs[2, j] += d0 * F[1] - d1 * F[0]
        if follower:
            w0, w1, w2 = J[0, j], J[1, j], J[2, j]
            e0, e1, e2 = _rotate(g, w1 * dF_body[2] - w2 * dF_body[1], w2 * dF_body[0] - w0 * dF_body[2],
                                 w0 * dF_body[1] - w1 * dF_body[0])
            dLs[0, j] += r1 * e2 - r2 * e1
            dLs[1, j] += r2 * e0 - r0 * e2
            dLs[2, j] += r0 * e1 - r1 * e0
            dLs[3, j] += e0
            dLs[4, j] += e1
            dLs[5, j] += e2


@njit
def _node_gravity_tangent(g, J, grav, sw, h, fp, s, N, n, Ls, dLs, dr, jac, v):
    """Node load ``F = sw h a_g`` (sw: Simpson weight times mass per length) and the grid-motion
    rows ``Q[D_j] += sw (a_g . r) dh/dD_j`` of :func:`~ctr_fmu._kernels.kinematics._node_gravity`, differentiated."""
    F = v[10]
    zero = v[11]
    for a in range(3):
        F[a] = sw * h * grav[a]
        zero[a] = 0.0
    _point_force_tangent(g, J, F, zero, Ls, dLs, dr)
    nq = J.shape[1]
    for col in range(n):
        sd = sw * length_rate(fp, s, col) / N
        _add_point_wrench(g, sd * grav[0], sd * grav[1], sd * grav[2], dLs[:, col])
        for j in range(nq):
            jac[col, j] -= sd * (grav[0] * dr[0, j] + grav[1] * dr[1, j] + grav[2] * dr[2, j])


@njit(inline="always")
def _adt_axpy(om, y, coef, mu, out, z):
    """``out = coef mu + ad_om^T y`` (``out`` may be ``y``)."""
    ad_transpose(om, y, z)
    for r in range(6):
        out[r] = coef * mu[r] + z[r]


@njit(inline="always")
def _skew_column(y, o, s):
    """Column s of the cross-product matrix of ``y[o:o + 3]``: ``y x e_s``."""
    if s == 0:
        return 0.0, y[o + 2], -y[o + 1]
    if s == 1:
        return -y[o + 2], 0.0, y[o]
    return y[o + 1], -y[o], 0.0


@njit(inline="always")
def _tangent_transpose_derivative(om, mu, Dm, v):
    """``Dm = d(T(om)^T mu)/d om`` (6 x 6) at fixed mu, from the Horner form
    ``T^T mu = mu + A y1``, ``y1 = a1 mu + A y2``, ``y2 = a2 mu + A y3``, ``y3 = a3 mu + A y4``,
    ``y4 = a4 mu`` (``A = ad_om^T``): with ``B(y) delta = ad_delta^T y``,

        Dm = B(y1) + A (B(y2) + A (B(y3) + A B(y4))) + c (2 [w; 0])^T,
        c = A (a1' mu + A (a2' mu + A (a3' mu + A a4' mu))),   a_i' = d a_i/d t^2.

    The recursion runs on 3 x 3 blocks: ``B(y) = [[y_w^, y_v^], [y_v^, 0]]``, and for
    ``om = [k; v]``, ``A [[P, Q], [Q, 0]] = -[[k^ P + v^ Q, k^ Q], [k^ Q, 0]]`` keeps that form, so
    only P (in ``Dm[:3, :3]``) and Q (in ``Dm[:3, 3:]``) are carried; the last term adds to the
    first three columns, and the (v, v) block of Dm is zero.
    """
    t2 = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
    a1, a2, a3, a4 = tangent_coefficients(t2)
    d1, d2, d3, d4 = tangent_coefficient_derivatives(t2)
    y4, y3, y2, y1, z, cv = v[12], v[13], v[14], v[15], v[16], v[17]
    for r in range(6):
        y4[r] = a4 * mu[r]
        cv[r] = d4 * mu[r]
    _adt_axpy(om, y4, a3, mu, y3, z)
    _adt_axpy(om, cv, d3, mu, cv, z)
    _adt_axpy(om, y3, a2, mu, y2, z)
    _adt_axpy(om, cv, d2, mu, cv, z)
    _adt_axpy(om, y2, a1, mu, y1, z)
    _adt_axpy(om, cv, d1, mu, cv, z)
    ad_transpose(om, cv, z)
    for s in range(3):  # B(y4)
        Dm[0, s], Dm[1, s], Dm[2, s] = _skew_column(y4, 0, s)
        Dm[0, 3 + s], Dm[1, 3 + s], Dm[2, 3 + s] = _skew_column(y4, 3, s)
    k0, k1, k2, v0, v1, v2 = om[0], om[1], om[2], om[3], om[4], om[5]
    for y in (y3, y2, y1):  # [[P, Q], [Q, 0]] <- A [[P, Q], [Q, 0]] + B(y), column by column
        for s in range(3):
            p0, p1, p2 = Dm[0, s], Dm[1, s], Dm[2, s]
            c0, c1, c2 = Dm[0, 3 + s], Dm[1, 3 + s], Dm[2, 3 + s]
            e0, e1, e2 = _skew_column(y, 0, s)
            f0, f1, f2 = _skew_column(y, 3, s)
            Dm[0, s] = e0 - (k1 * p2 - k2 * p1) - (v1 * c2 - v2 * c1)
            Dm[1, s] = e1 - (k2 * p0 - k0 * p2) - (v2 * c0 - v0 * c2)
            Dm[2, s] = e2 - (k0 * p1 - k1 * p0) - (v0 * c1 - v1 * c0)
            Dm[0, 3 + s] = f0 - (k1 * c2 - k2 * c1)
            Dm[1, 3 + s] = f1 - (k2 * c0 - k0 * c2)
            Dm[2, 3 + s] = f2 - (k0 * c1 - k1 * c0)
    for r in range(3):
        for s in range(3):
            Dm[3 + r, s] = Dm[r, 3 + s]
            Dm[3 + r, 3 + s] = 0.0
    for r in range(6):
        for s in range(3):
            Dm[r, s] += 2.0 * z[r] * om[s]


@njit(inline="always")
def _increment_hessian(fp, row, drow, nu, h, s, N, n, p, fa, fb, m, HD, U, BB, v):
    """``d^2 (Om . nu)/dq^2`` on a step's local columns, at fixed nu (module docstring), added to the
    section's sums: its D rows on and above the diagonal to ``HD`` (the symmetric rest is placed once
    per section, :func:`_add_symmetric_rows`) and its block-block entries to ``BB``
    (:func:`_add_block_pairs`).

    With ``ua_l``/``ub_l`` the derivatives of the Gauss-point strains xa, xb (angular only),
    ``P_l = (ua_l + ub_l) . nu_w``, ``S_l = ub_l . ra - ua_l . rb`` (``ra = ad_xa^T nu``), ``c = sqrt3 h^2/12``:

        H_lm = (dh_l P_m + dh_m P_l)/2 + (sqrt3/6)[dh_l dh_m (ad_xa xb).nu + h (dh_l S_m + dh_m S_l)]
               + c (ua_l x ub_m + ua_m x ub_l) . nu_w + (h/2)(d2xa_lm + d2xb_lm) . nu_w
               + c (d2xb_lm . ra - d2xa_lm . rb),

    where ``d2x`` is ``phi_i'(X) dX/dD e_a`` for (D, block) and ``xi''(X) dX dX`` for (D, D), the basis'
    derivatives and the strains' second derivatives read from the step's second record ``drow``
    (``forward_kinematics`` with a ``rec``). The last two terms share, per mode a, the coefficients
    ``(h/2) nu_a - c rb_a`` of ``d2xa`` and ``(h/2) nu_a + c ra_a`` of ``d2xb``, formed once per step.
    For the block column (a, i), ``ua = va_i e_a`` and ``ub = vb_i e_a`` (the basis' values at the Gauss
    points), so only the D columns' ``ua``/``ub`` are kept, in the rows 0..5 of ``U`` (an (8, NL_PAD)
    scratch; rows 6, 7: their P and S). The block-block entries are the cross term alone, ``c (va_i vb_j
    - va_j vb_i) (e_a x e_b) . nu_w``, and ``BB[i, k M + j]`` (M = M_MAX, k = 0..2) sums ``nu_k va_i
    vb_j`` over the section's steps.
    """
    xa = row[TR_XA:TR_XA + 6]
    xb = row[TR_XB:TR_XB + 6]
    c = C_ZANNA * h * h
    c2 = 2.0 * C_ZANNA
    ra, rb, lead, dda, ddb = v[20], v[21], v[22], v[23], v[24]
    ca, cb, dh = v[25], v[26], v[27]
    kg, kd = v[28], v[29]  # per mode a: the coefficients of phi'(X) (kg) and of dh (kd), at xa then xb
    ad_transpose(xa, nu, ra)
    ad_transpose(xb, nu, rb)
    ad_into(xa, xb, lead)
    B = 0.0
    for r in range(6):
        B += lead[r] * nu[r]
    for a in range(3):  # xi''(X) at both Gauss points
        dda[a] = drow[DR_DDA + a]
        ddb[a] = drow[DR_DDB + a]
    for j in range(n):
        ca[j] = point_rate(fp, s, fa, p, j)
        cb[j] = point_rate(fp, s, fb, p, j)
        dh[j] = length_rate(fp, s, j) / N
    n0, n1, n2 = nu[0], nu[1], nu[2]
    ra0, ra1, ra2, rb0, rb1, rb2 = ra[0], ra[1], ra[2], rb[0], rb[1], rb[2]
    Sa = 0.0
    Sb = 0.0
    for a in range(3):
        kg[a] = 0.5 * h * nu[a] - c * rb[a]
        kg[3 + a] = 0.5 * h * nu[a] + c * ra[a]
        kd[a] = 0.5 * nu[a] - c2 * h * rb[a]
        kd[3 + a] = 0.5 * nu[a] + c2 * h * ra[a]
        Sa += dda[a] * kg[a]
        Sb += ddb[a] * kg[3 + a]
    for j in range(n):
        for a in range(3):
            U[a, j] = row[TR_DXA + a] * ca[j]
            U[3 + a, j] = row[TR_DXB + a] * cb[j]
        U[6, j] = (U[0, j] + U[3, j]) * n0 + (U[1, j] + U[4, j]) * n1 + (U[2, j] + U[5, j]) * n2
        U[7, j] = (U[3, j] * ra0 - U[0, j] * rb0) + (U[4, j] * ra1 - U[1, j] * rb1) + (U[5, j] * ra2 - U[2, j] * rb2)
    for i in range(m):
        va_i = row[TR_VA + i]
        for cc in range(3):
            x = nu[cc] * va_i
            for jj in range(m):
                BB[i, cc * M_MAX + jj] += x * row[TR_VA + TR_MMAX + jj]
    # (D, D) entries
    for j in range(n):
        for l in range(j, n):
            x0 = U[1, j] * U[5, l] - U[2, j] * U[4, l] + U[1, l] * U[5, j] - U[2, l] * U[4, j]
            x1 = U[2, j] * U[3, l] - U[0, j] * U[5, l] + U[2, l] * U[3, j] - U[0, l] * U[5, j]
            x2 = U[0, j] * U[4, l] - U[1, j] * U[3, l] + U[0, l] * U[4, j] - U[1, l] * U[3, j]
            val = (0.5 * (dh[j] * U[6, l] + dh[l] * U[6, j]) + c2 * (dh[j] * dh[l] * B + h * (dh[j] * U[7, l] + dh[l] * U[7, j]))
                   + c * (x0 * nu[0] + x1 * nu[1] + x2 * nu[2]) + Sa * ca[j] * ca[l] + Sb * cb[j] * cb[l])
            HD[j, l] += val
    # (D, block) entries: for the column (a, i) the entry is al va_i + be vb_i + ga phi_i'(Xa) +
    # de phi_i'(Xb), with four coefficients per D column and mode
    for j in range(n):
        for a in range(3):
            b1 = (a + 1) % 3
            b2 = (a + 2) % 3
            # (ua_j x e_a) . nu_w and (e_a x ub_j) . nu_w
            xa_nu = nu[b1] * U[b2, j] - nu[b2] * U[b1, j]
            xb_nu = U[3 + b1, j] * nu[b2] - U[3 + b2, j] * nu[b1]
            al = dh[j] * kd[a] + c * xb_nu
            be = dh[j] * kd[3 + a] + c * xa_nu
            ga = ca[j] * kg[a]
            de = cb[j] * kg[3 + a]
            for i in range(m):
                l = n + a * m + i
                val = (al * row[TR_VA + i] + be * row[TR_VA + TR_MMAX + i] + ga * drow[DR_DA + i]
                       + de * drow[DR_DA + TR_MMAX + i])
                HD[j, l] += val


@njit(inline="always")
def _add_symmetric_rows(HD, n, nl, H):
    """Add to ``H`` the D rows of the section's increment Hessians (:func:`_increment_hessian`), summed
    in ``HD`` on and above the diagonal, and their mirror images: ``H[j, l] += HD[j, l]`` and, off the
    diagonal, ``H[l, j] += HD[j, l]`` for the D columns ``j <= l < n`` and the block columns ``l >= n``."""
    for j in range(n):
        for l in range(j, nl):
            x = HD[j, l]
            H[j, l] += x
            if l != j:
                H[l, j] += x


@njit(inline="always")
def _add_block_pairs(BB, c, n, m, H):
    """Add to ``H`` the block-block entries of the section's increment Hessians
    (:func:`_increment_hessian`): with ``S_k = c (BB_k - BB_k^T)`` (``BB_k[i, j] = BB[i, k M_MAX + j]``,
    c the section's constant ``sqrt3 h^2/12``), the mode pairs (a, b) = (0, 1), (1, 2), (2, 0) take
    ``S_2``, ``S_0``, ``S_1`` and (b, a) the opposite sign: ``(e_a x e_b) . nu_w`` summed over the steps."""
    for i in range(m):
        r0 = n + i
        r1 = r0 + m
        r2 = r1 + m
        for jj in range(m):
            s0 = c * (BB[i, jj] - BB[jj, i])
            s1 = c * (BB[i, M_MAX + jj] - BB[jj, M_MAX + i])
            s2 = c * (BB[i, 2 * M_MAX + jj] - BB[jj, 2 * M_MAX + i])
            j0 = n + jj
            j1 = j0 + m
            j2 = j1 + m
            H[r0, j1] += s2
            H[r1, j0] -= s2
            H[r1, j2] += s0
            H[r2, j1] -= s0
            H[r2, j0] += s1
            H[r0, j2] -= s1


@njit(inline="always")
def _step_wrench_rows(TG, g, nl, w):
    """Add a step's factor on the spatial wrench's derivative, ``B = (T G)^T Ad_g^T`` (nl x 6), to the
    section's sum ``W_L^T`` (stored transposed in the flat scratch ``w`` at :data:`FW_L`: six rows
    NL_PAD apart, so that the loop over the columns l runs as a vector loop)."""
    r0, r1, r2 = g[0, 3], g[1, 3], g[2, 3]
    g00, g01, g02 = g[0, 0], g[0, 1], g[0, 2]
    g10, g11, g12 = g[1, 0], g[1, 1], g[1, 2]
    g20, g21, g22 = g[2, 0], g[2, 1], g[2, 2]
    for l in range(nl):
        t0, t1, t2, t3, t4, t5 = TG[0, l], TG[1, l], TG[2, l], TG[3, l], TG[4, l], TG[5, l]
        # (Ad_g^T)^T t = [R t_w; r x (R t_w) + R t_v]
        a0 = g00 * t0 + g01 * t1 + g02 * t2
        a1 = g10 * t0 + g11 * t1 + g12 * t2
        a2 = g20 * t0 + g21 * t1 + g22 * t2
        w[FW_L + l] += a0
        w[FW_L + NL_PAD + l] += a1
        w[FW_L + 2 * NL_PAD + l] += a2
        w[FW_L + 3 * NL_PAD + l] += r1 * a2 - r2 * a1 + g00 * t3 + g01 * t4 + g02 * t5
        w[FW_L + 4 * NL_PAD + l] += r2 * a0 - r0 * a2 + g10 * t3 + g11 * t4 + g12 * t5
        w[FW_L + 5 * NL_PAD + l] += r0 * a1 - r1 * a0 + g20 * t3 + g21 * t4 + g22 * t5


@njit(inline="always")
def _apply_blocks(PQ, lower_q, X, V, o, nc):
    """``V[:, o + l] += M X[:, l]`` for l < nc, with ``M = [[P, Q], [Q, 0]]`` (``lower_q``) or
    ``[[P, Q], [0, P]]``, ``P = PQ[:3]``, ``Q = PQ[3:]`` (3 x 3): the forms of ``T^T C(mu)`` and of
    ``T^T Ad_g^T`` (:func:`_step_wrench_columns`)."""
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = (PQ[0, 0], PQ[0, 1], PQ[0, 2], PQ[1, 0], PQ[1, 1], PQ[1, 2],
                                                   PQ[2, 0], PQ[2, 1], PQ[2, 2])
    q00, q01, q02, q10, q11, q12, q20, q21, q22 = (PQ[3, 0], PQ[3, 1], PQ[3, 2], PQ[4, 0], PQ[4, 1], PQ[4, 2],
                                                   PQ[5, 0], PQ[5, 1], PQ[5, 2])
    for l in range(nc):
        x0, x1, x2, x3, x4, x5 = X[0, l], X[1, l], X[2, l], X[3, l], X[4, l], X[5, l]
        V[0, o + l] += p00 * x0 + p01 * x1 + p02 * x2 + q00 * x3 + q01 * x4 + q02 * x5
        V[1, o + l] += p10 * x0 + p11 * x1 + p12 * x2 + q10 * x3 + q11 * x4 + q12 * x5
        V[2, o + l] += p20 * x0 + p21 * x1 + p22 * x2 + q20 * x3 + q21 * x4 + q22 * x5
        if lower_q:
            V[3, o + l] += q00 * x0 + q01 * x1 + q02 * x2
            V[4, o + l] += q10 * x0 + q11 * x1 + q12 * x2
            V[5, o + l] += q20 * x0 + q21 * x1 + q22 * x2
        else:
            V[3, o + l] += p00 * x3 + p01 * x4 + p02 * x5
            V[4, o + l] += p10 * x3 + p11 * x4 + p12 * x5
            V[5, o + l] += p20 * x3 + p21 * x4 + p22 * x5


@njit(inline="always")
def _step_wrench_columns(Tm, mu, g, Dm, G, Phi, Lam, SG, gravity, nlp, nphi, oj, width, V, PQ):
    """The right factor ``V`` (6 x width) of a step's terms of dQ: the step adds ``G^T V`` to its
    section's sums (:func:`_section_wrench_tangents`), with

        V[:, :nlp]           = Dm G + T^T C(mu) Lam + T^T Ad_g^T sigma,
        V[:, oj:oj + nphi]  += T^T C(mu) Phi + T^T Ad_g^T S,

    and zeros in its other columns (:func:`_first_node_columns`: ``oj = nl`` is the first of the local
    columns' zero padding, where V's first part is zero, or ``nlp``). The first are the local columns of
    ``G^T (d(T^T mu)/dOm) G`` and of ``(T G)^T dmu``, ``dmu = C(mu) (Phi J_0 + Lam) + Ad_g^T (dLs_N + S
    J_0 + sigma)`` (``C(mu) x = ad_x^T mu``; S and sigma, the node loads inside the section, with
    gravity only, in ``SG``); the second the step's part of the section's factor W_J on J_0. With ``T =
    [[T_w, 0], [T_vw, T_w]]`` (``Tm``: its first three columns), ``C(mu) = [[mu_w^, mu_v^], [mu_v^,
    0]]`` and ``Ad_g^T = [[R^T, -R^T r^], [0, R^T]]``, the 6 x 6 products are formed once per step as 3
    x 3 blocks in ``PQ`` ((12, 3) scratch): ``T^T C(mu) = [[P, Q], [Q, 0]]`` with ``P = T_w^T mu_w^ +
    T_vw^T mu_v^``, ``Q = T_w^T mu_v^``, and ``T^T Ad_g^T = [[P', Q'], [0, P']]`` with ``P' = T_w^T
    R^T``, ``Q' = T_vw^T R^T - P' r^``."""
    for c in range(3):
        w0, w1, w2 = _skew_column(mu, 0, c)  # mu_w x e_c
        u0, u1, u2 = _skew_column(mu, 3, c)  # mu_v x e_c
        for r in range(3):
            tw = Tm[0, r] * u0 + Tm[1, r] * u1 + Tm[2, r] * u2
            PQ[r, c] = Tm[0, r] * w0 + Tm[1, r] * w1 + Tm[2, r] * w2 + Tm[3, r] * u0 + Tm[4, r] * u1 + Tm[5, r] * u2
            PQ[3 + r, c] = tw
    # V = Dm G (Dm's (v, v) block is zero), then the products
    for r in range(3):
        d0, d1, d2, d3, d4, d5 = Dm[r, 0], Dm[r, 1], Dm[r, 2], Dm[r, 3], Dm[r, 4], Dm[r, 5]
        for lc in range(nlp):
            V[r, lc] = d0 * G[0, lc] + d1 * G[1, lc] + d2 * G[2, lc] + d3 * G[3, lc] + d4 * G[4, lc] + d5 * G[5, lc]
    for r in range(3, 6):
        d0, d1, d2 = Dm[r, 0], Dm[r, 1], Dm[r, 2]
        for lc in range(nlp):
            V[r, lc] = d0 * G[0, lc] + d1 * G[1, lc] + d2 * G[2, lc]
    for r in range(6):
        for c in range(nlp, width):
            V[r, c] = 0.0
    _apply_blocks(PQ, True, Lam, V, 0, nlp)
    _apply_blocks(PQ, True, Phi, V, oj, nphi)
    if gravity:
        Pg = PQ[6:]
        r0, r1, r2 = g[0, 3], g[1, 3], g[2, 3]
        for c in range(3):  # column c of R^T: row c of R
            e0, e1, e2 = g[c, 0], g[c, 1], g[c, 2]
            for r in range(3):
                Pg[r, c] = Tm[0, r] * e0 + Tm[1, r] * e1 + Tm[2, r] * e2
                Pg[3 + r, c] = Tm[3, r] * e0 + Tm[4, r] * e1 + Tm[5, r] * e2
        for r in range(3):  # Q' -= P' r^, column c of r^ being r x e_c
            a0, a1, a2 = Pg[r, 0], Pg[r, 1], Pg[r, 2]
            Pg[3 + r, 0] -= a1 * r2 - a2 * r1
            Pg[3 + r, 1] -= a2 * r0 - a0 * r2
            Pg[3 + r, 2] -= a0 * r1 - a1 * r0
        _apply_blocks(Pg, False, SG[:, 6:], V, 0, nlp)
        _apply_blocks(Pg, False, SG, V, oj, nphi)


@njit
def _node_gravity_split(g, Phi, Lam, grav, sw, h, rate, n, nl, nphi, oj, off, Ls, SG, H, jac):
    """The node load ``F = sw h a_g`` of a section's inner node, differentiated in the split form
    ``J = Phi J_0 + Lam`` (:func:`_section_frame_tangents`): ``Ls += [r x F; F]``; the derivative
    of the wrench, ``[dr x F; 0]`` with ``dr = R J^v``, and the grid terms on the D columns (those of
    :func:`_node_gravity_tangent`) go to ``S = SG[:, :6]`` (times ``J_0``) and ``sigma = SG[:, 6:]``
    (local columns); the D rows ``Q[D_j] += sw (a_g . r) dh/dD_j`` to ``W_J`` (times ``J_0``; the
    columns ``oj .. oj + nphi - 1`` of the section's sums ``H``, :func:`_first_node_columns`) and to
    ``jac`` (local columns). ``rate[j] = dh/dD_j`` (the section's, the same at every node)."""
    F0, F1, F2 = sw * h * grav[0], sw * h * grav[1], sw * h * grav[2]
    _add_point_wrench(g, F0, F1, F2, Ls)
    for c in range(nphi + nl):  # dr x F = -F x (R J^v), J^v = rows 3..5 of Phi (c < nphi) or Lam
        if c < nphi:
            d0, d1, d2 = _rotate(g, Phi[3, c], Phi[4, c], Phi[5, c])
            cs = c
        else:
            d0, d1, d2 = _rotate(g, Lam[3, c - nphi], Lam[4, c - nphi], Lam[5, c - nphi])
            cs = 6 + c - nphi
        SG[0, cs] += d1 * F2 - d2 * F1
        SG[1, cs] += d2 * F0 - d0 * F2
        SG[2, cs] += d0 * F1 - d1 * F0
        gd = sw * (grav[0] * d0 + grav[1] * d1 + grav[2] * d2)
        for col in range(n):
            if c < nphi:
                H[col, oj + c] += rate[col] * gd
            else:
                jac[col, _glob(c - nphi, off, n)] -= rate[col] * gd
    for col in range(n):
        sd = sw * rate[col]
        _add_point_wrench(g, sd * grav[0], sd * grav[1], sd * grav[2], SG[:, 6 + col])


@njit
def _section_wrench_tangents(q, ip, fp, s, traj, drec, s0, frames, f0, Jn, steps, Ls, dLs, dr, jac, mu_line,
                             grav, v, Hl, phis, lams, wacc, SG):
    """Backward sweep of exterior section s: subtracts from ``jac`` the step terms of dQ (module
    docstring) and carries ``Ls``/``dLs`` (spatial wrench beyond the current node) to node 0, whose
    own load is included on exit; the last node's load is added on entry.

    With ``J_k = Phi_k J_0 + Lam_k`` (:func:`_section_frame_tangents`) and, inside the section,
    ``dLs_k = dLs_N + S_k J_0 + sigma_k`` (the node loads beyond node k), each step's term
    ``(T G)^T dmu_k`` splits into ``G^T T^T [C(mu_k) Phi_k + Ad^T S_k] J_0 + (T G)^T Ad^T dLs_N`` and a
    local part ``G^T T^T [C(mu_k) Lam_k + Ad^T sigma_k]``, which joins ``G^T (d(T^T mu)/dOm) G``: the
    step adds ``G^T V_k`` (:func:`_step_wrench_columns`) to the section's sums ``H`` (its local
    columns, then the factor W_J on J_0) and ``(T G)^T Ad^T`` to the factor W_L on dLs_N
    (:func:`_step_wrench_rows`); the factors are applied to the nq columns once per section, so that
    a step costs O(nl^2) instead of O(nl nq)."""
    n = ip[IP_NT]
    p = s - n
    block = ip[IP_SB0 + s]
    off = ip[IP_OFF + block]
    m = ip[IP_M + s]
    N = ip[IP_N + s]
    nl = n + 3 * m
    nlp = padded_width(nl)
    nphi, oj, width = _first_node_columns(s, n, nl, nlp)
    nq = q.shape[0]
    xa0, xb0 = section_span(q, ip, fp, s)
    h = (xb0 - xa0) / N
    mu = v[0]
    nu = v[1]
    H = Hl[0]
    U = Hl[1]
    BB = Hl[1, 8:8 + M_MAX, :3 * M_MAX]  # the block-block sums of the increment Hessians
    HD = Hl[1, 8 + M_MAX:8 + M_MAX + MAX_TUBES]  # and the sums of their D rows
    Dm = Hl[2]
    PQ = Hl[2, 6:18, :3]
    rate = v[8]  # dh/dD_j of the section's grid
    gravity = mu_line != 0.0
    for j in range(n):
        rate[j] = length_rate(fp, s, j) / N
    for c in range(6):
        for l in range(nl):
            wacc[FW_L + c * NL_PAD + l] = 0.0
    for l in range(nl):
        for c in range(nlp + VECTOR_WIDTH):
            H[l, c] = 0.0
    for r in range(6):
        for c in range(6 + nlp):
            SG[r, c] = 0.0
    for i in range(M_MAX):
        for c in range(3 * M_MAX):
            BB[i, c] = 0.0
    for j in range(n):
        for c in range(nl):
            HD[j, c] = 0.0
    if gravity:
        _node_gravity_tangent(frames[f0 + N], Jn[f0 + N], grav, simpson_weight(N, N) * mu_line, h, fp, s, N, n,
                              Ls, dLs, dr, jac, v)
    for k in range(N - 1, -1, -1):
        row = traj[s0 + k]
        g = frames[f0 + k]
        G = steps[0, s0 + k]
        Tm = steps[2, s0 + k]
        Phi = phis[f0 + k]
        Lam = lams[f0 + k]
        _body_wrench(g, Ls, mu)
        m0, m1, m2, m3, m4, m5 = mu[0], mu[1], mu[2], mu[3], mu[4], mu[5]
        for r in range(3):  # nu = T^T mu = [T_w^T mu_w + T_vw^T mu_v; T_w^T mu_v]
            nu[r] = (Tm[0, r] * m0 + Tm[1, r] * m1 + Tm[2, r] * m2 + Tm[3, r] * m3 + Tm[4, r] * m4
                     + Tm[5, r] * m5)
            nu[3 + r] = Tm[0, r] * m3 + Tm[1, r] * m4 + Tm[2, r] * m5
        # the step's local Hessian d^2(Om . nu)/dq^2, then G^T V: the rest of its terms
        _increment_hessian(fp, row, drec[s0 + k], nu, h, s, N, n, p, (k + GAUSS[0]) / N, (k + GAUSS[1]) / N, m, HD,
                           U, BB, v)
        _tangent_transpose_derivative(row[TR_OM:TR_OM + 6], mu, Dm, v)
        _step_wrench_columns(Tm, mu, g, Dm, G, Phi, Lam, SG, gravity, nlp, nphi, oj, width, U, PQ)
        for lr in range(nl):
            g0, g1, g2, g3, g4, g5 = G[0, lr], G[1, lr], G[2, lr], G[3, lr], G[4, lr], G[5, lr]
            for lc in range(width):
                H[lr, lc] += (g0 * U[0, lc] + g1 * U[1, lc] + g2 * U[2, lc] + g3 * U[3, lc] + g4 * U[4, lc]
                              + g5 * U[5, lc])
        _step_wrench_rows(steps[1, s0 + k], g, nl, wacc)
        if gravity:
            _node_gravity_split(g, Phi, Lam, grav, simpson_weight(k, N) * mu_line, h, rate, n, nl, nphi, oj, off, Ls,
                                SG, H, jac)
    _add_block_pairs(BB, C_ZANNA * h * h, n, m, H)
    _add_symmetric_rows(HD, n, nl, H)
    # the summed local terms and factors, once: jac[local] -= H, jac[rows] -= W_J J_0 + W_L dLs_N;
    # then dLs_0 = dLs_N + S J_0 + sigma
    for lr in range(nl):
        rr = _glob(lr, off, n)
        for j in range(n):
            jac[rr, j] -= H[lr, j]
        for t in range(3 * m):
            jac[rr, off + t] -= H[lr, n + t]
    J0 = Jn[f0]
    for l in range(nl):
        rr = _glob(l, off, n)
        if nphi == 1:  # J_0's roll row alone; each branch keeps constant inner bounds (vector loops over j)
            h0 = H[l, oj]
            for j in range(nq):
                acc = h0 * J0[0, j]
                for c in range(6):
                    acc += wacc[FW_L + c * NL_PAD + l] * dLs[c, j]
                jac[rr, j] -= acc
        else:
            for j in range(nq):
                acc = 0.0
                for c in range(6):
                    acc += H[l, nlp + c] * J0[c, j] + wacc[FW_L + c * NL_PAD + l] * dLs[c, j]
                jac[rr, j] -= acc
    if gravity:
        S = SG[:, :6]
        sigma = SG[:, 6:]
        for r in range(6):
            for j in range(nq):
                acc = 0.0
                for c in range(nphi):
                    acc += S[r, c] * J0[c, j]
                dLs[r, j] += acc
            for l in range(nl):
                dLs[r, _glob(l, off, n)] += sigma[r, l]


@njit
def residual_jacobian(q, force, spatial, grav, variant_energy, ip, fp, frames, traj, jac,
                      Jn, steps, rows, G, work, v, Hl, dKl, gstq, sc, phis, lams, wacc, SG, drec):
    """Fill ``jac`` (nq x nq) with dR/dq of :func:`~ctr_fmu._kernels.residual.evaluate` at ``q``; also
    refreshes ``frames``/``traj``. The other arguments are the arrays of :func:`jacobian_workspace`.
    Returns whether every entry of ``jac`` is finite."""
    n = ip[IP_NT]
    nq = q.shape[0]
    nf = frames.shape[0]
    w0 = work[0]
    w1 = work[1]
    elastic_jacobian(q, ip, fp, variant_energy, jac, w0, w1, rows[RW_DA:RW_DA + MAX_TUBES], G, dKl, gstq, sc[0], sc[1])
    forward_kinematics(q, ip, fp, frames, traj, w0, drec)
    # forward sweep of the node Jacobians: the orifice frame, the sections and their interfaces
    th_row = rows[RW_THETA]
    angle_gradient(q, ip, fp, 0, th_row, w0)
    for r in range(6):
        for j in range(nq):
            Jn[0, r, j] = th_row[j] if r == 0 else 0.0
    f0 = 0
    for p in range(n):
        N = ip[IP_N + n + p]
        _section_frame_tangents(q, ip, fp, n + p, traj, f0 - p, Jn, f0, steps, v, Hl, phis, lams)
        if p < n - 1:  # Ad_{g_x(-I)} J + e1 dI/dq
            theta = angle_gradient(q, ip, fp, ip[IP_EXI + p], th_row, w0)
            ct = np.cos(theta)
            st = np.sin(theta)
            a = f0 + N
            for base in (0, 3):
                for j in range(nq):
                    yv = Jn[a, base + 1, j]
                    zv = Jn[a, base + 2, j]
                    Jn[a + 1, base, j] = Jn[a, base, j]
                    Jn[a + 1, base + 1, j] = ct * yv + st * zv
                    Jn[a + 1, base + 2, j] = -st * yv + ct * zv
            for j in range(nq):
                Jn[a + 1, 0, j] += th_row[j]
        f0 += N + 1
    # backward sweep: the tip load, then each section and the angle at its start
    Ls = v[4]
    lam = v[5]
    fb = v[6]
    Fs = v[7]
    dLs = rows[RW_LS:RW_LS + 6]
    dmu = rows[RW_MU:RW_MU + 6]
    dr = rows[RW_DR:RW_DR + 3]
    gt = frames[nf - 1]
    for r in range(6):
        Ls[r] = 0.0
        for j in range(nq):
            dLs[r, j] = 0.0
    for a in range(3):
        if spatial:
            fb[a] = gt[0, a] * force[0] + gt[1, a] * force[1] + gt[2, a] * force[2]
        else:
            fb[a] = force[a]
    for a in range(3):
        Fs[a] = gt[a, 0] * fb[0] + gt[a, 1] * fb[1] + gt[a, 2] * fb[2]
    if spatial:
        for a in range(3):
            fb[a] = 0.0  # a spatially fixed force: no follower term
    _point_force_tangent(gt, Jn[nf - 1], Fs, fb, Ls, dLs, dr)
    has_g = grav[0] != 0.0 or grav[1] != 0.0 or grav[2] != 0.0
    mu_line = 0.0
    s0 = traj.shape[0]
    for p in range(n - 1, -1, -1):
        N = ip[IP_N + n + p]
        f0 -= N + 1
        s0 -= N
        if has_g:
            mu_line += tube_constant(fp, p, FP_MU)
        _section_wrench_tangents(q, ip, fp, n + p, traj, drec, s0, frames, f0, Jn, steps, Ls, dLs, dr, jac, mu_line,
                                 grav, v, Hl, phis, lams, wacc, SG)
        # Q += (e1 . Lambda) d(angle)/dq at the section's first node: the orifice roll or an interface angle
        e = 0 if p == 0 else ip[IP_EXI + p - 1]
        _body_wrench(frames[f0], Ls, lam)
        _wrench_tangent_axial(frames[f0], Jn[f0], lam, dLs, dmu)
        angle_gradient(q, ip, fp, e, th_row, w0)
        for i in range(nq):
            if th_row[i] != 0.0:
                for j in range(nq):
                    jac[i, j] -= th_row[i] * dmu[0, j]
        angle_hessian(q, ip, fp, e, -lam[0], jac, w0)
    if has_g:  # straight parts in the guide: Q[D_j] -= mu_j g_x D_j
        for j in range(n):
            jac[j, j] += tube_constant(fp, j, FP_MU) * grav[0]
    for i in range(nq):
        for j in range(nq):
            if not np.isfinite(jac[i, j]):
                return False
    return True
