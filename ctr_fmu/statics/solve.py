"""The shared core of every static solve: the cached static model of a robot and load setting, a
Newton solve of the shape rows at fixed base kinematics (seed eq. 13, docs/model.md §6.1), and the
:class:`~ctr_fmu.statics.equilibrium.Equilibrium` built from its result."""

from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dgetrf as _getrf

from .._kernels.residual import Evaluation, StaticModel
from .._kernels.warm import CONVERGED, broyden_square
from ..errors import check_vector
from ..model.robot import Robot
from . import newton
from .equilibrium import Equilibrium
from .warmup import ensure_compiled

__all__ = ["TOL", "broyden_kernel", "equilibrium_from", "gravity_key", "make_equilibrium", "solve_shape", "static_model",
           "time_left"]

TOL = 1e-10  # shape-row residual / (EI1 + ... + EIN)


@lru_cache(maxsize=32)
def static_model(robot: Robot, frame: str, variant: str, gravity: tuple | None) -> StaticModel:
    """One preallocated model per (robot, load setting), reused by every solve; the kernels are
    compiled (or loaded from numba's cache) first, before any solver reads its clock."""
    ensure_compiled()
    return StaticModel(robot, frame, variant, None if gravity is None else np.array(gravity))


def gravity_key(gravity) -> tuple | None:
    """The hashable cache key of a gravity vector (m/s^2): ``None`` for none or zero gravity."""
    if gravity is None:
        return None
    g = check_vector("gravity", gravity, 3)
    return None if not g.any() else tuple(g.tolist())


def time_left(deadline: float) -> float:
    """Seconds left until ``deadline`` (a ``time.perf_counter()`` reading), at least 1e-9: the
    ``max_time`` a solver hands to the solves it makes, so that its own ``max_time`` bounds the
    whole call."""
    return max(deadline - time.perf_counter(), 1e-9)


def solve_shape(model: StaticModel, q_b, force, x0, jacobian=None, *, load_scale: float = 1.0, tol: float = TOL,
                max_iter: int = 50, max_time: float = 30.0, time_limit=None) -> newton.NewtonResult:
    """Newton solve of the n shape rows at fixed ``q_b`` and load (no ramping), from ``x0``
    (``time_limit``: see :func:`ctr_fmu.statics.newton.solve`)."""
    cols = model.shape_cols
    nb = model.n_act
    scale = model.robot.stiffness_scale
    done = 0
    if jacobian is not None:
        fast = _broyden_shape(model, q_b, force, x0, jacobian, load_scale, scale, tol, max_iter)
        if fast.converged or fast.iterations >= max_iter:
            return fast
        # a full step was refused: newton.solve's own next move, the exact Jacobian at the last accepted point
        x0, jacobian, done = fast.x, None, fast.iterations

    def fun(x):
        return model.residual(np.concatenate([q_b, x]), force, load_scale)[nb:]

    def jac(x):
        return model.jacobian(np.concatenate([q_b, x]), force, cols, load_scale)[nb:, :]

    r = newton.solve(fun, jac, x0, scale=scale, tol=tol, max_iter=max_iter - done, jacobian=jacobian,
                     max_time=max_time, time_limit=time_limit)
    r.iterations += done
    return r


def _broyden_shape(model: StaticModel, q_b, force, x0, jacobian, load_scale, scale, tol, max_iter) -> newton.NewtonResult:
    """The iterations of :func:`ctr_fmu.statics.newton.solve` on the shape rows while they are
    full Broyden steps that decrease ``|R_s|`` sufficiently, from ``jacobian`` and then once from
    the exact Jacobian, compiled whole (:func:`broyden_kernel`). Converged, or stopped at its last
    accepted point (``jacobian`` there is the updated approximation)."""
    q = np.concatenate([q_b, np.asarray(x0, dtype=float)])
    F = load_scale * np.asarray(force, dtype=float)
    nb = model.n_act
    no_rows = np.zeros((0, nb))  # P of the shape rows alone: no force unknowns

    def refresh(q, F):
        return model.jacobian(q, force, model.shape_cols, load_scale)[nb:, :]

    r, ev = broyden_kernel(model, q, F, jacobian, no_rows, np.zeros(0), 1.0, load_scale * model.gravity, scale, tol,
                           max_iter, refresh)
    r.x = q[model.n_act:]
    if ev is not None:
        r.f = ev.R[model.n_act:].copy()
    return r


def broyden_kernel(model: StaticModel, q, F, jacobian, P, t, row_scale, gravity, scale, tol, max_iter, refresh=None):
    """:func:`ctr_fmu._kernels.warm.broyden_square` from the approximate Jacobian ``jacobian``
    (copied), ``q`` and ``F`` updated in place. Where it stops with iterations left, ``refresh(q,
    F)`` (optional) gives the exact Jacobian at the last accepted point and the kernel goes on
    from there once: what :func:`ctr_fmu.statics.newton.solve` does after a refused Broyden step,
    while the exact Jacobian's full steps are accepted (its line search would take them first).
    Returns ``(NewtonResult, Evaluation at the solution or None)``; the result's ``x`` and ``f``
    are the caller's to fill."""
    total, exact = 0, 0
    a = model.arrays
    R, frames, traj, ws = model.buffers
    while True:
        A = np.array(jacobian, dtype=float, order="C")  # updated in place: never the caller's array
        lu, piv, info = _getrf(A)
        if info != 0:
            return newton.NewtonResult(None, None, A, False, np.inf, total, exact, "singular Jacobian"), None
        status, it, norm, energy = broyden_square(q, F, P, t, row_scale, model.spatial, gravity, model.variant_energy,
                                                  a.ip, a.fp, R, frames, traj, ws, A, lu, piv, scale, tol,
                                                  max_iter - total)
        total += it
        if status == CONVERGED:
            fr = frames.copy()
            ev = Evaluation(R.copy(), float(energy), fr[-1], None, fr)  # at (q, F): the last evaluated
            return newton.NewtonResult(None, None, A, True, float(norm), total, exact, "converged", ev), ev
        if refresh is None or exact or total >= max_iter:
            return newton.NewtonResult(None, None, A, False, float(norm), total, exact,
                                       f"no convergence in {total} iterations"), None
        jacobian, exact = refresh(q, F), 1


def equilibrium_from(model: StaticModel, q_b, force, result, iterations, load_factor: float = 1.0) -> Equilibrium:
    """The :class:`Equilibrium` of a Newton result of the shape rows (:func:`solve_shape`)."""
    q = np.concatenate([q_b, result.x])
    if result.evaluation is not None:  # the solver's own evaluation at x, under the load it solved for
        ev = result.evaluation
    elif load_factor == 1.0:  # the full load: no tip Jacobian (the equilibrium keeps none), three sweeps instead of six
        ev, _ = model.evaluate_loads(q, force)
    else:
        ev = model.evaluate(q, force, load_factor)
    return make_equilibrium(model, q_b, result.x, force, ev, result.converged, result.norm, iterations,
                            result.message, result.jacobian, load_factor=load_factor)


def make_equilibrium(model: StaticModel, q_b, q_s, force, ev, converged, norm, iterations, message,
                     shape_jacobian=None, *, load_factor: float = 1.0) -> Equilibrium:
    """An :class:`Equilibrium` from an evaluation of the residual at the solved state; the state
    carries ``load_factor`` times the tip force ``force`` and the model's gravity (``ev`` must
    have been evaluated with that load scale)."""
    R = ev.R
    g = ev.g_tip
    n = model.robot.n_tubes
    tau_b = R[:2 * n].copy()
    tau_b[:n] *= -1.0
    full = load_factor == 1.0
    return Equilibrium(
        robot=model.robot, q_b=np.array(q_b, dtype=float), q_s=np.array(q_s, dtype=float),
        tip_force=np.array(force, dtype=float) if full else load_factor * np.asarray(force, dtype=float),
        frame=model.frame, variant=model.variant, gravity=model.gravity.copy() if full else load_factor * model.gravity,
        tau_b=tau_b, tip_position=g[:3, 3].copy(), tip_rotation=g[:3, :3].copy(), energy=ev.energy,
        converged=bool(converged) and math.isfinite(float(R @ R)), residual_norm=float(norm),
        iterations=int(iterations), message=message, frames=ev.frames, shape_jacobian=shape_jacobian,
        load_factor=float(load_factor))
