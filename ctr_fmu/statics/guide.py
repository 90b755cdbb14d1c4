"""The torsion inside the guide, solved exactly for its total twists (docs/model.md §6.6).

Inside the guide (sections S1..SN) the tubes are straight, and a block's torsion field ``f = phi c``
reaches the rest of the model only through its integral over the section, the twist
``Theta = It(a, b) c`` (the angles at the section's ends). With the twists held, the shape rows of
a guide section are the stationarity conditions of its discrete torsion energy
``sum_k w_k sum_t 1/2 GJ_t (absolute torsion of tube t)^2`` alone, whose minimiser is known: every
block's field is ``Theta_b rho``, with ``rho`` the unit-integral field of least discrete norm
(``sum_k w_k g rho = int g`` for every g of the section's polynomial space; the constant
``1 / length`` where two-point Gauss integrates the basis exactly, order 3 and below).

A solver cannot find that minimiser reliably where a block's basis is ill-conditioned on its
section: a high-order block whose fixed abscissa (scaled for the nominal insertion) spans a
section far shorter than the nominal one has a Gram matrix of condition 1e16 and more. The shape
rows then hardly see a torsion field that is 100 % wrong, and the base loads (the energy at the
section's ends) follow it. :func:`relax_guide_torsion` replaces the guide blocks by the exact
minimiser, computed in a basis orthonormal on the section, so a continuation's drift is removed;
one Newton step then settles the exterior again.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre

from .._kernels.bases import evaluate as evaluate_basis
from .._kernels.layout import FP_C, FP_S, block_table, model_arrays, section_interval
from .._kernels.strain import GAUSS

__all__ = ["relax_guide_torsion"]

EXACT_ORDER = 3  # two-point Gauss integrates polynomials up to this degree exactly: rho is constant


def relax_guide_torsion(robot, q: np.ndarray) -> np.ndarray:
    """``q`` with every guide block replaced by its torsion energy's minimiser at the block's twist
    ``Theta_b = It_b(a, b) c_b`` (module docstring; the twists, and so the exterior, are unchanged)."""
    q = np.array(q, dtype=float)
    a = model_arrays(robot)
    disc = robot.discretisation
    n = robot.n_tubes
    D = q[:n]
    lengths = [t.length for t in robot.tubes]
    rho, section = None, -1
    for b, (_, s, t, _) in enumerate(block_table(n)):
        if s >= n:  # the guide's sections come first in q
            break
        p = disc.basis_order[s]
        if s != section:  # the section's ends, and rho where it is not the constant
            section = s
            start, end = section_interval(n, s, lengths, D)
            x = None if p <= EXACT_ORDER else _gauss_points(start, end, disc.steps[s])
            rho = None if x is None else _least_norm_unit_field(x, start, end, p, disc.steps[s])
        sl = a.block_slices[b]
        c, l = a.fp[FP_C + b], a.fp[FP_S + b]
        anti = evaluate_basis(disc.basis, np.array([start, end]) + D[t], c, l, p)[3]
        theta = (anti[1] - anti[0]) @ q[sl]
        if rho is None:  # the constant theta / length: phi_0 = 1 in every family
            q[sl] = 0.0
            q[sl.start] = theta / (end - start)
        else:
            V = evaluate_basis(disc.basis, x + D[t], c, l, p)[0]
            q[sl] = np.linalg.lstsq(V, theta * rho, rcond=None)[0]
    return q


def _gauss_points(start: float, end: float, steps: int) -> np.ndarray:
    """The section's quadrature abscissae (spatial), as the elastic kernel places them."""
    h = (end - start) / steps
    return (start + (np.arange(steps)[:, None] + np.array(GAUSS)[None, :]) * h).ravel()


def _least_norm_unit_field(x: np.ndarray, start: float, end: float, p: int, steps: int) -> np.ndarray:
    """Values at ``x`` of ``rho``: the field of degree ``p`` with unit integral over the section and
    least discrete norm ``sum_k w_k rho_k^2``, ``rho = sum_j (int psi_j) psi_j / sum_j (int psi_j)^2``
    for ``psi_j`` orthonormal in the discrete inner product (Legendre on the section, QR)."""
    half = 0.5 * (end - start)
    w = np.full(x.size, (end - start) / (2 * steps))
    P = legendre.legvander((x - 0.5 * (start + end)) / half, p)
    R = np.linalg.qr(np.sqrt(w)[:, None] * P, mode="r")
    Rinv = np.linalg.inv(R)
    integrals = 2.0 * half * Rinv[0, :]  # int psi_j = half * int_-1^1 P_i du (Rinv)_ij, int P_i = 2 delta_i0
    return P @ (Rinv @ integrals) / (integrals @ integrals)
