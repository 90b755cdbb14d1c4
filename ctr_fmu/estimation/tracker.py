"""A stream of estimates, each warm-started from the last good one (docs/estimation.md)."""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError, check_vector
from ..model.conventions import check_frame, check_method, check_variant
from ..model.robot import Robot
from ..statics.equilibrium import Equilibrium
from ..statics.forward import forward
from .estimator import estimate
from .readings import checked_reading_std
from .result import Estimate

__all__ = ["EstimatorTracker"]


class EstimatorTracker:
    """Estimates along a stream of readings, each warm-started from the last good one.

    ``initial`` (an Estimate or Equilibrium) seeds the first step; without it the robot is assumed
    to start unloaded at the first ``q_b``. A step that fails is reported (``converged=False``) and
    does not replace the last good state.
    """

    def __init__(self, robot: Robot, *, method: str = "lm", frame: str = "local", variant: str = "energy",
                 reading_std=None, gravity=None, initial=None):
        check_method(method)
        check_frame(frame)
        check_variant(variant)
        checked_reading_std(reading_std, robot.n_tubes if isinstance(robot, Robot) else 2)
        if gravity is not None:
            check_vector("gravity", gravity, 3)
        if not (initial is None or isinstance(initial, (Estimate, Equilibrium))):
            raise InvalidInputError("initial", type(initial).__name__, "an Estimate, an Equilibrium or None")
        if initial is not None and (initial.equilibrium if isinstance(initial, Estimate) else initial).robot != robot:
            raise InvalidInputError("initial", "(a state of another robot)", "a state of the same robot and discretisation")
        self.robot = robot
        self.method = method
        self.frame = frame
        self.variant = variant
        self.reading_std = reading_std
        self.gravity = gravity
        self.last = initial

    def step(self, q_b, tau_b) -> Estimate:
        """The estimate for the readings ``tau_b`` at ``q_b``, warm-started from the last good one."""
        guess = self.last
        if guess is None:
            guess = forward(self.robot, q_b, np.zeros(3), frame=self.frame, variant=self.variant, gravity=self.gravity)
        est = estimate(self.robot, q_b, tau_b, method=self.method, frame=self.frame, variant=self.variant,
                       guess=guess, reading_std=self.reading_std, gravity=self.gravity)
        if est.converged:
            self.last = est
        return est
