"""The estimation's results: :class:`Estimate`, what a caller gets, and :class:`FitResult`, what
each solver returns to the estimator."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..statics.equilibrium import Equilibrium
from ..statics.solve import gravity_key, static_model
from .readings import sensitivity

__all__ = ["CONSISTENCY_LIMIT", "OBSERVABILITY_LIMIT", "Estimate", "FitResult"]

OBSERVABILITY_LIMIT = 1e8  # condition number of the weighted sensitivity G beyond which F is unobservable
CONSISTENCY_LIMIT = 6.0  # weighted misfit (in reading_std units) beyond which readings and model disagree


@dataclass(frozen=True)
class FitResult:
    """One solver's answer: the shape ``q_s``, the tip force (N), the solver's Jacobian (reused by a
    warm start of the same method), whether it converged, the weighted misfit of the readings, the
    iterations and the solver's message; ``evaluation``, if the solver has one, is the residual's
    evaluation at exactly ``(q_s, tip_force)`` (the estimator then need not evaluate there again);
    ``settled``: converged only to a fraction of the force's noise, not to the step tolerance (the
    warm tracking step, docs/estimation.md "The warm path")."""

    q_s: np.ndarray
    tip_force: np.ndarray
    jacobian: np.ndarray | None
    converged: bool
    misfit: float
    iterations: int
    message: str
    evaluation: object = None
    settled: bool = False


@dataclass(frozen=True)
class Estimate:
    """An estimated tip force and the equilibrium it implies.

    ``tip_force`` is in ``frame`` (N). ``residual_norm`` is the weighted misfit of the readings,
    ``|(tau_model - tau_b) / reading_std|`` (0 for consistent noise-free readings); the shape rows
    always satisfy the forward tolerance when ``converged``. ``covariance``/``std`` (N^2, N) are the
    first-order uncertainty of the force for readings of standard deviation ``reading_std``.
    """

    tip_force: np.ndarray
    frame: str
    method: str
    equilibrium: Equilibrium
    converged: bool
    residual_norm: float
    iterations: int
    reading_std: np.ndarray
    message: str = ""
    jacobian: np.ndarray = field(default=None, repr=False)
    alternatives: tuple = ()
    search_complete: bool = False

    @property
    def unique(self) -> bool | None:
        """Whether the tip force is the only stable one that explains the readings within
        ``CONSISTENCY_LIMIT`` reading_std, as far as the cold search tells (docs/estimation.md "What
        the readings can tell"): ``False`` when it found other forces (``alternatives``); ``True``
        when every start ran (``search_complete``) and found none; ``None`` when nothing was looked
        for: a warm estimate, or a cold one that stopped at its first exact fit (pass
        ``check_uniqueness=True`` to :func:`~ctr_fmu.estimation.estimator.estimate`)."""
        if self.alternatives:
            return False
        return True if self.search_complete else None

    @cached_property
    def sensitivity(self) -> np.ndarray:
        """``G``: d(readings / reading_std)/dF at the estimate, from the exact Jacobian."""
        model = static_model(self.equilibrium.robot, self.frame, self.equilibrium.variant,
                             gravity_key(self.equilibrium.gravity if self.equilibrium.gravity.any() else None))
        return sensitivity(model, self.equilibrium.q, self.tip_force, self.method, self.reading_std)

    @cached_property
    def singular_values(self) -> np.ndarray:
        return np.linalg.svd(self.sensitivity, compute_uv=False)

    @property
    def condition_number(self) -> float:
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")

    @property
    def observable(self) -> bool:
        """False where the readings cannot determine all three force components (rank loss)."""
        return bool(self.condition_number < OBSERVABILITY_LIMIT)

    @cached_property
    def covariance(self) -> np.ndarray:
        """First-order covariance of the force, ``(G^T G)^{-1}`` (N^2); inf where unobservable."""
        G = self.sensitivity
        if not self.observable:
            return np.full((3, 3), np.inf)
        return np.linalg.inv(G.T @ G)

    @property
    def std(self) -> np.ndarray:
        """Standard deviation of each force component (N)."""
        return np.sqrt(np.diag(self.covariance))

    def to_dict(self) -> dict:
        d = {
            "method": self.method,
            "frame": self.frame,
            "tip_force_N": self.tip_force.tolist(),
            "tip_force_std_N": self.std.tolist(),
            "observable": self.observable,
            "tip_position_mm": (self.equilibrium.tip_position * 1e3).tolist(),
            "converged": bool(self.converged),
            "residual_norm": self.residual_norm,
            "iterations": int(self.iterations),
            "unique": self.unique,
            "alternative_tip_forces_N": [a.tolist() for a in self.alternatives],
        }
        if not self.converged:
            d["message"] = self.message
        return d
