"""The estimation problem (seed Section III-B, docs/estimation.md): base kinematics and the 2N
base-load readings -> the tip force and the shape, by the method the caller names, cold or warm."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .._kernels.layout import check_gvs_robot
from ..errors import InvalidInputError, check_solver_limits, check_vector
from ..model.conventions import check_method
from ..model.robot import Robot, validate_q_b
from ..statics.equilibrium import Equilibrium
from ..statics.forward import forward
from ..statics.solve import TOL, gravity_key, make_equilibrium, static_model
from .lm import CARRIED_ITERATIONS, CARRIED_RATIO, COARSE_STEP, EXACT_MISFIT, TRACK_ITERATIONS, solve_lm, track_lm
from .multistart import multistart
from .readings import checked_reading_std
from .result import CONSISTENCY_LIMIT, Estimate, FitResult
from .summed import solve_summed

__all__ = ["estimate", "initial_state", "square_summed", "warm_lm"]


def square_summed(robot: Robot) -> bool:
    """Whether the summed problem is square (two tubes: 3 summed readings, 3 force components) and
    solved by Newton's method; beyond two tubes its N + 1 readings are fitted in least squares."""
    return robot.n_tubes == 2


def estimate(robot: Robot, q_b, tau_b, *, method: str = "lm", frame: str = "local", variant: str = "energy",
             guess=None, reading_std=None, gravity=None, tol: float = TOL, max_iter: int = 100,
             max_time: float = 30.0, check_uniqueness: bool = False) -> Estimate:
    """Estimate the tip force (in ``frame``) and the shape from ``q_b`` and ``tau_b`` (SI units).

    ``tau_b = [tau_D1..tau_DN N, tau_a1..tau_aN N m]`` (2N readings) with the sign conventions of
    :class:`~ctr_fmu.statics.equilibrium.Equilibrium`. ``guess`` (a previous :class:`Estimate` or an
    :class:`Equilibrium`) warm-starts the solve and is required by ``method="summed"``.
    ``reading_std`` (2N values, default 0.01 N and 1e-4 N m) weights the readings and sets the
    reported covariance. A cold ``lm`` estimate stops at its first exact, stable fit unless
    ``check_uniqueness``: then every start runs (10-50 times the time), and ``Estimate.unique``
    says whether another force explains the readings (docs/estimation.md "What the readings can
    tell").
    """
    check_method(method)
    check_solver_limits(tol, max_iter, max_time)
    q_b = validate_q_b(robot, q_b)
    check_gvs_robot(robot)
    tau_b = check_vector("tau_b", tau_b, 2 * robot.n_tubes)
    sigma = checked_reading_std(reading_std, robot.n_tubes)
    if check_uniqueness and (guess is not None or method != "lm"):
        raise InvalidInputError("check_uniqueness", check_uniqueness,
                                "False unless the estimate is cold (guess=None) with method='lm'")
    model = static_model(robot, frame, variant, gravity_key(gravity))
    q_s, F, A = initial_state(robot, q_b, guess, model, method)
    alternatives, complete = [], False
    if method == "summed" and not square_summed(robot):
        fit = solve_lm(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time, method="summed")
    elif method == "summed":
        fit = solve_summed(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time)
    elif guess is None:
        fit, alternatives, complete = multistart(model, q_b, q_s, tau_b, sigma, tol, max_iter, max_time,
                                                 every_start=check_uniqueness)
    else:
        fit = warm_lm(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time)
    q_s, F, A, converged, norm, it, msg = (fit.q_s, fit.tip_force, fit.jacobian, fit.converged, fit.misfit,
                                           fit.iterations, fit.message)
    if converged and norm > CONSISTENCY_LIMIT:
        converged = False
        msg = (f"readings inconsistent with the model: weighted misfit {norm:.3g} > {CONSISTENCY_LIMIT:g} "
               "(a spurious local minimum, a wrong reading_std, or unmodelled loads)")
    q = np.concatenate([q_b, q_s])
    ev = fit.evaluation if fit.evaluation is not None else model.evaluate(q, F)
    R_s = ev.R[model.n_act:]
    shape_norm = math.sqrt(float(R_s @ R_s)) / robot.stiffness_scale
    converged = bool(converged and shape_norm <= tol and all(math.isfinite(f) for f in F))
    square = method == "summed" and square_summed(robot)
    shape_jac = None if A is None else (A[:-3, :-3] * robot.stiffness_scale if square else A[model.n_act:])
    eq = make_equilibrium(model, q_b, q_s, F, ev, converged, shape_norm, it, msg, shape_jac)
    if alternatives:
        msg += (f"; {len(alternatives)} other force(s) explain the readings within {CONSISTENCY_LIMIT:g} reading_std:"
                " not unique at this noise level")
    return Estimate(tip_force=F.copy(), frame=frame, method=method, equilibrium=eq, converged=converged,
                    residual_norm=float(norm), iterations=int(it), reading_std=sigma, message=msg, jacobian=A,
                    alternatives=tuple(np.array(a) for a in alternatives), search_complete=complete)


def warm_lm(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time) -> FitResult:
    """The warm path of ``lm``, shared by a tracker step and ``estimate(guess=previous)``
    (docs/estimation.md, "The warm path"): the tracking iteration from the guess's own Jacobian
    ``A`` (Broyden-updated along the stream; skipped if ``None``), which gives up early where it
    contracts too slowly; then from the exact (analytic) Jacobian at the new base kinematics; the
    safeguarded solver only if neither settles. Where the readings are not fitted exactly (noise),
    the sensitivity must be exact at the optimum: a settled approach is polished by the iteration
    from the exact Jacobian at its state. ``iterations`` counts every attempt's."""
    spent = 0

    def finish(fit):
        """``fit`` if final, its polished successor, or ``None`` (the polish failed)."""
        nonlocal spent
        if not fit.settled and fit.misfit <= EXACT_MISFIT:
            return fit
        spent += fit.iterations
        exact = model.jacobian(np.concatenate([q_b, fit.q_s]), fit.tip_force, model.shape_cols)
        polished = track_lm(model, q_b, fit.q_s, fit.tip_force, exact, tau_b, sigma, tol, max_time=max_time)
        spent += 0 if polished.converged else polished.iterations
        return polished if polished.converged else None

    attempts = [] if A is None else [(A, CARRIED_ITERATIONS, CARRIED_RATIO)]
    attempts.append((None, TRACK_ITERATIONS, float("inf")))
    x, f = q_s, F  # where the next attempt starts: the last accepted iterate of a stopped one (monotone so far)
    for start, iterations, ratio in attempts:
        if start is None:
            start = model.jacobian(np.concatenate([q_b, x]), f, model.shape_cols)
        fit = track_lm(model, q_b, x, f, start, tau_b, sigma, tol, iterations, max_time, ratio, COARSE_STEP)
        if fit.converged:
            final = finish(fit)
            if final is not None:
                return final if spent == 0 else replace(final, iterations=final.iterations + spent)
        else:
            spent += fit.iterations
            x, f = fit.q_s, fit.tip_force
    A = model.jacobian(np.concatenate([q_b, q_s]), F, model.shape_cols)  # the safeguarded solver starts exact
    fit = solve_lm(model, q_b, q_s, F, A, tau_b, sigma, tol, max_iter, max_time)
    return replace(fit, iterations=fit.iterations + spent)


def initial_state(robot, q_b, guess, model, method):
    """Initial (q_s, F, solver Jacobian or None) from an Estimate, an Equilibrium, or the unloaded state.

    The solver Jacobian is ``dR/dq_s`` ((n+2N) x n) for "lm" (and "summed" beyond two tubes) and the
    scaled square Jacobian of the two-tube summed system ((n+3) x (n+3)); it is reused only by the
    same method.
    """
    if isinstance(guess, Estimate):
        eq, F = guess.equilibrium, guess.tip_force
        A = guess.jacobian if guess.method == method and guess.frame == model.frame else None
    elif isinstance(guess, Equilibrium):
        eq, F, A = guess, guess.tip_force if guess.frame == model.frame else np.zeros(3), None
    elif guess is None:
        if method == "summed":
            raise InvalidInputError("guess", None, "an Estimate or Equilibrium to start from: the summed problem is "
                                    "multi-valued (seed III-B) and is solved only by continuation from a previous step")
        eq, F, A = forward(robot, q_b, np.zeros(3), frame=model.frame, variant=model.variant,
                           gravity=model.gravity if model.gravity.any() else None), np.zeros(3), None
    else:
        raise InvalidInputError("guess", type(guess).__name__, "an Estimate, an Equilibrium or None")
    if eq.robot != robot:
        raise InvalidInputError("guess", "(another robot)", "a state of the same robot and discretisation")
    n = model.nq - model.n_act
    square = method == "summed" and square_summed(robot)
    if A is not None and A.shape != ((n + 3, n + 3) if square else (model.nq, n)):
        A = None
    if A is not None:  # its grid moved to q_b's insertions: the shape rows of dR/dq_s, or the scaled square system's
        A = model.moved_grid_jacobian(A, eq.q_b, q_b, 0 if square else model.n_act,
                                      1.0 / robot.stiffness_scale if square else 1.0)
    return eq.q_s.copy(), np.array(F, dtype=float), A
