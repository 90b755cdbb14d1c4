"""Inter-tube axial friction of the plant (docs/intervention.md, "The plant's friction").

Coulomb friction of level ``f_c`` (N) between each pair of neighbouring tubes j, j+1, opposing
their relative sliding ``xi_j = D(j+1) - Dj`` (q_b of seed eq. 13; D_j the tube's length behind the
orifice). On the inner tube of the pair it is the generalized force ``-f_c s_j`` in D(j+1), on the
outer one ``+f_c s_j`` in Dj, ``s_j = sign(d xi_j)``. The actuators balance it: with the sign
convention of the base loads (``tau_Dj`` toward the orifice, ``tau_Dj = -dPi/dD_j + Q_j``) the
readings change by (two tubes)::

    tau_D1 += f_c s,    tau_D2 -= f_c s,    tau_a1, tau_a2 unchanged,

and for N tubes by the sum of those of the N - 1 pairs. It is an internal force of each pair, so it
changes neither the shape nor the tip force, and it cancels in ``tau_D1 + ... + tau_DN``: the sum
the friction-free ``summed`` estimator fits (seed eq. 15, docs/model.md §5.6), while ``lm`` fits the
two insertion readings apart and takes it for a tip force. Quasi-statically, when the tubes do not
slide (``|d xi| <= tol``) the friction keeps the value of the last sliding step (stick); before any
sliding it is zero.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError, check_finite

__all__ = ["AxialFriction"]


class AxialFriction:
    """The friction state of a plant moving along a q_b path (module docstring)."""

    def __init__(self, level: float, tol: float = 1e-12):
        level = check_finite("friction level (N)", level)
        if level < 0:
            raise InvalidInputError("friction level (N)", level, ">= 0 N")
        self.level, self.tol = level, tol
        self.sign = None  # per pair: the sign of the last sliding (0 before any)
        self.xi = None  # per pair: the last relative position D(j+1) - Dj (m)

    def loads(self, q_b) -> np.ndarray:
        """The change of the 2N readings (N..., N m...) at ``q_b``, the next pose of the path."""
        q_b = np.asarray(q_b, dtype=float)
        n = q_b.size // 2
        xi = q_b[1:n] - q_b[:n - 1]
        if self.xi is None:
            self.sign = np.zeros(n - 1)
        else:
            moved = np.abs(xi - self.xi) > self.tol
            self.sign = np.where(moved, np.sign(xi - self.xi), self.sign)
        self.xi = xi
        f = self.level * self.sign
        out = np.zeros(2 * n)
        out[:n - 1] += f
        out[1:n] -= f
        return out
