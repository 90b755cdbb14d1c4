"""Quasi-static path following from a cold start: the first point by
:func:`~ctr_fmu.statics.forward.forward`, the rest by the continuation of
:func:`~ctr_fmu.statics.quasistatic.track` (docs/model.md §6.5)."""

from __future__ import annotations

import time

from .._kernels.layout import check_gvs_robot
from ..errors import InvalidInputError
from ..model.robot import MIN_GUIDE_SECTION, Robot, check_sections
from .forward import forward
from .quasistatic import PathResult, path_arrays, track
from .solve import TOL, gravity_key, static_model, time_left

__all__ = ["follow"]


def follow(robot: Robot, q_b_path, tip_force=(0.0, 0.0, 0.0), *, frame: str = "local", variant: str = "energy",
           gravity=None, guess=None, min_section: float = MIN_GUIDE_SECTION, min_substep: float = 1.0 / 1024,
           max_correction: float = 0.5, tol: float = TOL, max_iter: int = 30, max_time: float = 30.0) -> PathResult:
    """Track the equilibrium quasi-statically along ``q_b_path`` ((K, 2N), m and rad) under
    ``tip_force`` (N; one 3-vector or one per point, in ``frame``) and ``gravity`` (m/s^2).

    The first point is solved by :func:`~ctr_fmu.statics.forward.forward` (from ``guess`` if given), the
    rest by :func:`~ctr_fmu.statics.quasistatic.track`. Returns a :class:`PathResult`; the path stops at the
    first snap, infeasible state or solver failure, never silently. ``max_time`` (s) bounds the whole call.
    """
    deadline = time.perf_counter() + max_time
    check_gvs_robot(robot)
    path, forces = path_arrays(q_b_path, tip_force, robot.n_tubes)
    model = static_model(robot, frame, variant, gravity_key(gravity))
    try:
        check_sections(robot, path[0], min_section, "q_b_path[0]")
    except InvalidInputError as e:
        return PathResult([], [], False, "infeasible", f"the path starts outside the feasible set: {e}", 0,
                          None, 0.0, error=e)
    start = forward(robot, path[0], forces[0], frame=frame, variant=variant, gravity=gravity, guess=guess,
                    tol=tol, max_time=max_time)
    return track(model, path, forces, start, min_section=min_section, min_substep=min_substep,
                 max_correction=max_correction, tol=tol, max_iter=max_iter,
                 max_time=time_left(deadline), time_limit=max_time)
