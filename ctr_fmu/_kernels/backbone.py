"""Positions along the innermost tube at arbitrary material abscissae (the robot's shape output).

Inside the guide the tube lies on the x axis, ``r(X) = (X - D_N, 0, 0)``. Outside, a point in
grid step k of an exterior section is reached from node k's frame by one 4th-order Zanna-Magnus
step of the section's backbone over the partial interval, with the same strain polynomial: the
sampled shape has the accuracy of the sweep itself (docs/model.md §3).
"""

import numpy as np

from ._jit import njit
from .layout import IP_BSEC, IP_M, IP_N, IP_NT, IP_SB0, WORK_WIDTH, section_span
from .se3 import ad_into, expmap_into
from .strain import GAUSS, block_basis, mode_value

SQRT3 = np.sqrt(3.0)


@njit(allocates=True)
def _partial_step(q, ip, fp, block, x0, x1, frame, out, work):
    """Position at material abscissa ``x1`` from the node frame at ``x0`` (one Zanna step)."""
    val, der, der2, anti = work[0], work[1], work[2], work[3]
    m = ip[IP_M + ip[IP_BSEC + block]]
    h = x1 - x0
    xa = np.zeros(6)
    xb = np.zeros(6)
    om = np.zeros(6)
    for gi in range(2):
        block_basis(ip, fp, block, x0 + GAUSS[gi] * h, val, der, der2, anti)
        x = xa if gi == 0 else xb
        for a in range(3):
            x[a] = mode_value(q, ip, block, a, m, val)
        x[3] = 1.0
    ad_into(xa, xb, om)
    for r in range(6):
        om[r] = 0.5 * h * (xa[r] + xb[r]) + SQRT3 * h * h / 12.0 * om[r]
    R = np.zeros((3, 3))
    p = np.zeros(3)
    expmap_into(om, R, p)
    for r in range(3):
        out[r] = frame[r, 3] + frame[r, 0] * p[0] + frame[r, 1] * p[1] + frame[r, 2] * p[2]


@njit(allocates=True)
def backbone_positions(q, ip, fp, frames, X, out):
    """Fill ``out[i]`` with the spatial position of the innermost tube's material point ``X[i]`` (m)."""
    n = ip[IP_NT]
    work = np.zeros((4, WORK_WIDTH))
    for i in range(X.shape[0]):
        x = X[i] - q[n - 1]  # spatial arc length from the orifice
        if x <= 0.0:
            out[i, 0] = x
            out[i, 1] = 0.0
            out[i, 2] = 0.0
            continue
        f0 = 0
        for p in range(n):  # the exterior section holding x, or the last one
            s = n + p
            N = ip[IP_N + s]
            xa, xb = section_span(q, ip, fp, s)
            if x <= xb or p == n - 1:
                h = (xb - xa) / N
                k = min(int((x - xa) / h), N - 1)
                _partial_step(q, ip, fp, ip[IP_SB0 + s], xa + k * h + q[p], x + q[p], frames[f0 + k], out[i], work)
                break
            f0 += N + 1
