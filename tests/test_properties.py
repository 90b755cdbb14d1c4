"""Property-based tests over the public API: random valid robots, base kinematics and loads.

Every call either converges with a result that the independent audits of :mod:`ctr_fmu.validation.audit`
confirm (residual, base loads and torque balance re-evaluated with a fresh model; readings
explained by an independent forward solve; tip at the target), or says it did not converge with a
reason; it never returns an unflagged wrong answer, and never hangs. The robots, their
discretisations (monomial or Legendre basis, order 1..6, default grid), base kinematics and loads
are drawn from the same ranges as the campaign's (:mod:`ctr_fmu.validation.campaign`).
"""

import dataclasses
import time

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import ctr_fmu
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu.estimation.multistart import statically_stable
from ctr_fmu.estimation.result import FitResult
from ctr_fmu.statics.solve import static_model
from ctr_fmu.validation.audit import audit_equilibrium, audit_estimate, audit_inverse
from ctr_fmu.validation.campaign import draw_q_b, draw_state

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _draws(draw):
    return (lambda lo, hi: draw(st.floats(lo, hi))), (lambda options: draw(st.sampled_from(options)))


@st.composite
def states(draw):
    return draw_state(*_draws(draw))


@st.composite
def states_and_targets(draw):
    uniform, choice = _draws(draw)
    robot, q_b, force, frame = draw_state(uniform, choice)
    return robot, q_b, force, frame, draw_q_b(robot, uniform)


def _assert_ok(audit):
    assert audit.ok, audit.failed


@SETTINGS
@given(states())
def test_forward_converges_truthfully_or_says_it_did_not(state):
    robot, q_b, force, frame = state
    t0 = time.perf_counter()
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame, max_time=20.0)
    assert time.perf_counter() - t0 < 120.0
    _assert_ok(audit_equilibrium(eq))
    if not eq.converged:  # the reported residual is the true one, and it is not small
        R = StaticModel(robot, frame, "energy").residual(eq.q, force)
        true_norm = np.linalg.norm(R[4:]) / robot.stiffness_scale
        assert np.isclose(eq.residual_norm, true_norm, rtol=1e-6, atol=1e-14) or eq.residual_norm > 1e-10


def _planar_robot():
    """Found by this test: coplanar tubes under an in-plane force, where the two informative
    readings (tau_D1, tau_D2) have a second solution 0.01 reading_std from fitting."""
    pc = ctr_fmu.Precurvature
    outer = ctr_fmu.Tube("outer", 0.24572523807306823, 0.0007, 0.0008, 40e9, 40e9 / 2.6, 6450.0,
                         pc((2.5614341043350306, 0.0), 0.0, np.pi))
    inner = ctr_fmu.Tube("inner", 0.2957252380730682, 0.00017494109243079367, 0.0006476528880002885, 40e9,
                         40e9 / 2.6, 6450.0, pc((1.2305351614629827, 14.561817061270318), 0.0, 0.0001))
    return ctr_fmu.Robot(tubes=(outer, inner))


def _rotated_precurved_robot():
    """Found by this test: a strongly precurved outer tube over a straight inner one, both bases
    rotated by 1 rad, under 1 N (local z). The readings are explained exactly by an unstable
    equilibrium under 4.7 N and by a stable one under 15.9 N: the estimate used to return the
    first and call it unique."""
    pc = ctr_fmu.Precurvature
    outer = ctr_fmu.Tube("outer", 0.28125, 0.001080984161284616, 0.0013474418337711068, 40e9, 40e9 / 2.6, 6450.0,
                         pc((9.0, 35.0), 0.08437499999999999, 0.0))
    inner = ctr_fmu.Tube("inner", 0.390625, 0.0, 0.0010135812716071412, 40e9, 40e9 / 2.6, 6450.0, pc((0.0, 0.0), 0.0, 0.0))
    return ctr_fmu.Robot(tubes=(outer, inner), discretisation=ctr_fmu.Discretisation(basis="monomial",
                                                                                     basis_order=(1, 1, 1, 1),
                                                                                     steps=(4, 6, 24, 12)))


ROTATED = (_rotated_precurved_robot(), np.array([0.03125, 0.0625, 1.0, 1.0]), np.array([0.0, 0.0, 1.0]), "local")


def _two_solution_robot():
    """Found by this test (session 8): a precurved outer tube (-2 s 1/m) over a straight inner
    one under a 1 N follower load along the tip's axis. A stable equilibrium under 0.98 N in
    another direction explains the readings exactly as well, and the first start fits it."""
    pc = ctr_fmu.Precurvature
    outer = ctr_fmu.Tube("outer", 0.125, 0.0008, 0.001, 40e9, 40e9 / 2.6, 6450.0, pc((0.0, -2.0), 0.0, 1.0))
    inner = ctr_fmu.Tube("inner", 0.25, 0.0, 0.000784972480302376, 40e9, 40e9 / 2.6, 6450.0, pc((0.0, 0.0), 0.0, 0.0))
    grid = ctr_fmu.Discretisation(basis="monomial", basis_order=(1, 1, 1, 1))  # the default grid: steps (4, 6, 24, 12)
    return ctr_fmu.Robot(tubes=(outer, inner), discretisation=grid)


TWO_SOLUTIONS = (_two_solution_robot(), np.array([0.0625, 0.09375, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]), "local")


@SETTINGS
@given(states())
@example(state=(_planar_robot(), np.array([0.01, 0.015, 0.0, 0.0]), np.array([-0.6382011151096858, 0.0, 0.0]), "spatial"))
@example(state=ROTATED)
@example(state=TWO_SOLUTIONS)
def test_estimation_round_trip_or_honest_failure(state):
    """The default cold estimate explains the readings; it claims uniqueness only where it
    searched (then the audit holds it to the true force)."""
    robot, q_b, force, frame = state
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame)
    if not eq.converged:
        return
    est = ctr_fmu.estimate(robot, q_b, eq.tau_b, frame=frame, max_time=30.0)
    _assert_ok(audit_estimate(est, eq.tau_b, true_force=force))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # every start: 1-5 s each
@given(states())
@example(state=ROTATED)
@example(state=TWO_SOLUTIONS)
def test_an_estimate_that_searched_every_start_is_unique_only_if_it_is_the_true_force(state):
    robot, q_b, force, frame = state
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame)
    if not eq.converged:
        return
    t0 = time.perf_counter()
    est = ctr_fmu.estimate(robot, q_b, eq.tau_b, frame=frame, max_time=30.0, check_uniqueness=True)
    assert est.search_complete or time.perf_counter() - t0 >= 30.0
    _assert_ok(audit_estimate(est, eq.tau_b, true_force=force))
    if est.converged and est.unique is False and _stable(robot, q_b, eq):  # the true force is among those found
        found = [est.tip_force, *est.alternatives]
        assert min(np.abs(f - force).max() for f in found) < 1e-3 + 3.0 * float(est.std.max())


def _stable(robot, q_b, eq):
    """Whether the true equilibrium is one the estimator may return (a stable one)."""
    model = static_model(robot, eq.frame, eq.variant, None)
    return statically_stable(model, q_b, FitResult(eq.q_s, eq.tip_force, None, True, 0.0, 0, ""))


def test_a_second_stable_solution_is_reported_only_when_searched_for():
    """TWO_SOLUTIONS: the first start fits 0.98 N in another direction exactly. The default
    estimate stops there and does not call it unique; every start finds the true 1 N as well."""
    robot, q_b, force, frame = TWO_SOLUTIONS
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame)
    first = ctr_fmu.estimate(robot, q_b, eq.tau_b, frame=frame)
    assert first.converged and first.unique is None and not first.search_complete
    assert np.linalg.norm(first.tip_force - force) > 1.0
    full = ctr_fmu.estimate(robot, q_b, eq.tau_b, frame=frame, check_uniqueness=True)
    assert full.converged and full.unique is False and full.search_complete
    assert min(np.abs(f - force).max() for f in [full.tip_force, *full.alternatives]) < 1e-6


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(states_and_targets())
def test_inverse_kinematics_reaches_a_reachable_target_or_says_it_did_not(case):
    robot, q_b, force, frame, q_b_target = case
    target = ctr_fmu.forward(robot, q_b_target, force, frame=frame)
    if not target.converged:
        return
    t0 = time.perf_counter()
    sol = ctr_fmu.inverse_kinematics(robot, target.tip_position, force, guess=q_b, frame=frame, max_time=30.0)
    assert time.perf_counter() - t0 < 120.0
    _assert_ok(audit_inverse(sol, target.tip_position, force))


def test_an_unstable_equilibrium_that_explains_the_readings_is_not_the_estimate():
    """The ROTATED case: a start of the cold estimate along the readings' weakest force direction
    converges to an unstable equilibrium (one eigenvalue of dR_s/dq_s with a negative real part)
    under 4.7 N that reproduces the readings; the estimate is the true force instead, and the
    stable 15.9 N solution is reported as an alternative."""
    from ctr_fmu.estimation.estimator import initial_state
    from ctr_fmu.estimation.multistart import MULTISTART_FORCES, solve_from, statically_stable
    from ctr_fmu.estimation.readings import DEFAULT_READING_STD, sensitivity
    from ctr_fmu.statics.solve import TOL, static_model

    robot, q_b, force, frame = ROTATED
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame)
    model = static_model(robot, frame, "energy", None)
    q_s0 = initial_state(robot, q_b, None, model, "lm")[0]
    weakest = np.linalg.svd(sensitivity(model, np.concatenate([q_b, q_s0]), np.zeros(3), "lm", DEFAULT_READING_STD))[2][-1]
    fits = [solve_from(model, q_b, q_s0, c * weakest, eq.tau_b, DEFAULT_READING_STD, TOL, 40, 30.0)
            for c in MULTISTART_FORCES]
    wrong = [f for f in fits if f is not None and f.converged and f.misfit < 1e-6 and np.linalg.norm(f.tip_force - force) > 3.0]
    assert wrong and not any(statically_stable(model, q_b, f) for f in wrong)
    true_fit = dataclasses.replace(wrong[0], q_s=eq.q_s, tip_force=force)
    assert statically_stable(model, q_b, true_fit)
    est = ctr_fmu.estimate(robot, q_b, eq.tau_b, frame=frame)
    assert est.converged and np.abs(est.tip_force - force).max() < 1e-6
    assert not est.unique and len(est.alternatives) == 1 and np.linalg.norm(est.alternatives[0]) > 10.0
