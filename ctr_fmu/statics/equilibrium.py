"""The result of a static solve: shape, base loads and the solver's own account of itself."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._kernels.backbone import backbone_positions
from .._kernels.layout import model_arrays
from ..model.robot import Robot

__all__ = ["Equilibrium"]


@dataclass(frozen=True)
class Equilibrium:
    """A static equilibrium of the robot (SI units).

    ``tau_b = [tau_D1..tau_DN N, tau_a1..tau_aN N m]``: tau_Dj pushes tube j's base toward
    the orifice, tau_aj is the torque about +x on base j. ``tip_position`` is in the spatial frame
    at the orifice (x along insertion). ``residual_norm`` is the 2-norm of the shape rows divided
    by ``EI1 + ... + EIN`` (an integrated curvature error, rad). ``converged`` is False whenever that
    norm did not reach the tolerance: such a result is reported, never hidden.

    ``load_factor`` is the fraction of the requested load (tip force and gravity) reached in
    equilibrium: 1.0 for a converged solve. A failed solve keeps the last converged state of its
    load ramp in ``last_good`` (``None`` if even the unloaded state failed, ``load_factor`` 0.0):
    an equilibrium of ``load_factor`` times the requested load, whose ``tip_force`` and
    ``gravity`` are those scaled loads.
    """

    robot: Robot
    q_b: np.ndarray
    q_s: np.ndarray
    tip_force: np.ndarray
    frame: str
    variant: str
    gravity: np.ndarray
    tau_b: np.ndarray
    tip_position: np.ndarray
    tip_rotation: np.ndarray
    energy: float
    converged: bool
    residual_norm: float
    iterations: int
    message: str = ""
    frames: np.ndarray = field(default=None, repr=False)
    shape_jacobian: np.ndarray = field(default=None, repr=False)
    load_factor: float = 1.0
    last_good: "Equilibrium | None" = field(default=None, repr=False)

    @property
    def q(self) -> np.ndarray:
        """All generalised coordinates ``[q_b; q_s]``."""
        return np.concatenate([self.q_b, self.q_s])

    @property
    def tau_summed(self) -> np.ndarray:
        """Friction-free base loads of seed eq. (15): ``[tau_D1 + ... + tau_DN, tau_a1, ..., tau_aN]``."""
        n = self.robot.n_tubes
        return np.concatenate([[np.sum(self.tau_b[:n])], self.tau_b[n:]])

    @property
    def tip_force_spatial(self) -> np.ndarray:
        """The tip force in the spatial frame (N)."""
        return self.tip_force if self.frame == "spatial" else self.tip_rotation @ self.tip_force

    def backbone(self, num: int = 50) -> np.ndarray:
        """``(num, 3)`` positions along the innermost tube N from its base (x = -DN) to its tip,
        evenly spaced in its material abscissa (m)."""
        a = model_arrays(self.robot)
        X2 = np.linspace(0.0, self.robot.inner.length, int(num))
        out = np.zeros((X2.size, 3))
        backbone_positions(self.q, a.ip, a.fp, self.frames, X2, out)
        return out

    def outer_backbone(self, num: int = 50) -> np.ndarray:
        """``(num, 3)`` positions along tube 1 from its base to its tip (shares the innermost tube's backbone)."""
        return self.tube_backbone(0, num)

    def tube_backbone(self, j: int, num: int = 50) -> np.ndarray:
        """``(num, 3)`` positions along tube ``j + 1`` (0: the outermost) from its base to its tip:
        the innermost tube's backbone over the material abscissae ``X + DN - D(j+1)`` that tube
        covers (the tubes share one backbone, docs/ntubes.md)."""
        a = model_arrays(self.robot)
        n = self.robot.n_tubes
        if not 0 <= j < n:
            raise IndexError(f"tube index {j} outside 0..{n - 1}")
        dD = self.q_b[n - 1] - self.q_b[j]
        X2 = np.linspace(0.0, self.robot.tubes[j].length, int(num)) + dD
        out = np.zeros((X2.size, 3))
        backbone_positions(self.q, a.ip, a.fp, self.frames, X2, out)
        return out

    def to_dict(self) -> dict:
        """Plain, unit-suffixed summary (for JSON output and logs)."""
        n = self.robot.n_tubes
        loads = {f"tau_D{j + 1}_N": float(self.tau_b[j]) for j in range(n)}
        loads.update({f"tau_a{j + 1}_Nm": float(self.tau_b[n + j]) for j in range(n)})
        return {
            "d_mm": (self.q_b[:n] * 1e3).tolist(),
            "alpha_deg": np.degrees(self.q_b[n:]).tolist(),
            "tip_force_N": self.tip_force.tolist(),
            "frame": self.frame,
            "variant": self.variant,
            **loads,
            "tip_position_mm": (self.tip_position * 1e3).tolist(),
            "energy_J": self.energy,
            "converged": bool(self.converged),
            "residual_norm": self.residual_norm,
            "iterations": int(self.iterations),
            "load_factor": float(self.load_factor),
        }
