"""Estimation of the tip force and shape from actuation readings alone (seed III-B)."""

import numpy as np
import pytest
from conftest import TABLE2_Q_B

import ctr_fmu
from ctr_fmu import InvalidInputError

Q_B = np.array([0.04, 0.08, 0.2, -0.3])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("frame", ["local", "spatial"])
def test_noise_free_round_trip(robot, seed, frame):
    F = np.random.default_rng(seed).uniform(-2.0, 2.0, 3)
    eq = ctr_fmu.forward(robot, Q_B, F, frame=frame)
    est = ctr_fmu.estimate(robot, Q_B, eq.tau_b, frame=frame)
    assert est.converged, est.message
    assert np.abs(est.tip_force - F).max() < 1e-6
    assert np.abs(est.equilibrium.tip_position - eq.tip_position).max() < 1e-6
    assert est.residual_norm < 1e-6 and est.observable


def test_summed_method_follows_a_quasi_static_history(robot):
    """Slow force ramp while the tubes move: warm-started friction-free estimates track it exactly."""
    tracker = ctr_fmu.EstimatorTracker(robot, method="summed")
    eq = None
    worst_F, worst_tip = 0.0, 0.0
    for k in range(25):
        s = k / 24
        q_b = TABLE2_Q_B + np.array([0.01 * s, 0.005 * s, 0.4 * s, -0.2 * s])
        F = np.array([1.0, -0.8, 0.6]) * s
        eq = ctr_fmu.forward(robot, q_b, F, guess=eq)
        # friction between the tubes corrupts tau_D1 and tau_D2 individually, not their sum
        tau = eq.tau_b + np.array([0.3, -0.3, 0.0, 0.0])
        est = tracker.step(q_b, tau)
        assert est.converged, (k, est.message)
        worst_F = max(worst_F, np.abs(est.tip_force - F).max())
        worst_tip = max(worst_tip, np.abs(est.equilibrium.tip_position - eq.tip_position).max())
    assert worst_F < 1e-6 and worst_tip < 1e-6


def test_summed_method_without_warm_start_says_so(robot):
    eq = ctr_fmu.forward(robot, Q_B, [0.5, 0.2, -0.4])
    with pytest.raises(InvalidInputError, match="guess"):
        ctr_fmu.estimate(robot, Q_B, eq.tau_b, method="summed")


def test_predicted_std_matches_monte_carlo_spread(robot):
    """First-order covariance against the empirical spread of noisy estimates (within 20 %)."""
    F = np.array([0.8, -0.5, 0.4])
    eq = ctr_fmu.forward(robot, Q_B, F)
    sigma = np.array([0.02, 0.02, 2e-4, 2e-4])
    rng = np.random.default_rng(7)
    est0 = ctr_fmu.estimate(robot, Q_B, eq.tau_b, reading_std=sigma)
    samples = []
    for _ in range(120):
        noisy = eq.tau_b + rng.normal(size=4) * sigma
        est = ctr_fmu.estimate(robot, Q_B, noisy, reading_std=sigma, guess=est0)
        assert est.converged
        samples.append(est.tip_force)
    spread = np.std(samples, axis=0, ddof=1)
    assert np.all(np.abs(spread / est0.std - 1.0) < 0.2), (spread, est0.std)


def test_unobservable_force_is_flagged(robot):
    """Straight tubes on the insertion axis: lateral tip forces do not reach the readings to first order."""
    from dataclasses import replace

    straight = replace(robot, tubes=tuple(replace(t, precurvature=ctr_fmu.Precurvature()) for t in robot.tubes))
    eq = ctr_fmu.forward(straight, TABLE2_Q_B, [0.3, 0.0, 0.0])
    est = ctr_fmu.estimate(straight, TABLE2_Q_B, eq.tau_b)
    assert not est.observable and not np.all(np.isfinite(est.std))
    # the precurved robot sees every component
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [0.3, 0.0, 0.0])
    assert ctr_fmu.estimate(robot, TABLE2_Q_B, eq.tau_b).observable


@pytest.mark.parametrize("tau_b, field", [([0.0, 1.0, np.nan, 0.0], "tau_b[2]"), ([0.0, 1.0, 0.0], "tau_b")])
def test_bad_readings(robot, tau_b, field):
    with pytest.raises(InvalidInputError) as err:
        ctr_fmu.estimate(robot, Q_B, tau_b)
    assert err.value.field == field


def test_infeasible_base_kinematics_and_method(robot):
    with pytest.raises(InvalidInputError, match="D1"):
        ctr_fmu.estimate(robot, [0.3, 0.35, 0, 0], [0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="method"):
        ctr_fmu.estimate(robot, Q_B, [0, 0, 0, 0], method="fsolve")


def test_summed_readings_are_matched_to_tolerance_at_fixed_base_kinematics(robot):
    """Regression: the summed rows must match the readings to the tolerance, not to one reading_std."""
    q_b = np.array([0.04, 0.08, 0.3, -0.2])
    tracker = ctr_fmu.EstimatorTracker(robot, method="summed")
    for k in range(6):
        F = np.array([0.01, -0.01, 0.005]) * k
        est = tracker.step(q_b, ctr_fmu.forward(robot, q_b, F).tau_b)
        assert est.converged and np.abs(est.tip_force - F).max() < 1e-7


def test_one_warm_path_whose_cost_does_not_grow_with_the_step():
    """A tracker step and estimate(guess=previous) share one warm path (an exact Jacobian at the new
    base kinematics, then the tracking iteration): along the real-time benchmark's trajectory every
    step takes at most 4 iterations, and so does a 1 mm step of D1 (docs/benchmarks.md)."""
    from ctr_fmu.model.shipped import shipped_models
    from ctr_fmu.validation.realtime import D1_STEP, START_FORCE_N, tracker_trajectory

    robot = ctr_fmu.load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=3)
    path = tracker_trajectory(robot, 12)
    q0, F0, eq0 = path[0]
    first = ctr_fmu.estimate(robot, q0, eq0.tau_b, frame="spatial")
    tracker = ctr_fmu.EstimatorTracker(robot, method="lm", frame="spatial", initial=first)
    for q_b, F, eq in path[1:]:
        est = tracker.step(q_b, eq.tau_b)
        assert est.converged and est.iterations <= 4 and np.abs(est.tip_force - F).max() < 1e-8
    moved = q0 + D1_STEP
    eq_moved = ctr_fmu.forward(robot, moved, START_FORCE_N, frame="spatial", guess=eq0)
    est = ctr_fmu.estimate(robot, moved, eq_moved.tau_b, frame="spatial", guess=first)
    assert est.converged and est.iterations <= 4 and np.abs(est.tip_force - F0).max() < 1e-8


def test_tracking_kernels_are_the_numpy_linearisation():
    """The compiled step and Broyden update of the warm path compute what the numpy expressions of
    ``linearise``/``lstsq`` and the rank-one update do (random, well-conditioned systems)."""
    from ctr_fmu._kernels.gauss_newton import broyden_update, constrained_step
    from ctr_fmu.estimation.readings import linearise

    rng = np.random.default_rng(3)
    n = 12
    A = rng.normal(size=(n + 4, n))
    A[4:] += 5.0 * np.eye(n)
    B, R, m = rng.normal(size=(n + 4, 3)), rng.normal(size=n + 4), rng.normal(size=4)
    w = np.array([-100.0, -100.0, 1e4, 1e4])
    dq, dF = np.empty(n), np.empty(3)
    constrained_step(A, B, R, w, m, 4 * np.finfo(float).eps, dq, dF)
    u, V, G, Pu = linearise(lambda X: np.linalg.solve(A[4:], X), A, B, R, np.diag(w))
    ref_dF = np.linalg.lstsq(G, -(m + Pu), rcond=None)[0]
    assert np.allclose(dF, ref_dF, rtol=1e-12, atol=0) and np.allclose(dq, u + V @ ref_dF, rtol=1e-12, atol=1e-14)
    R_n, B_n = rng.normal(size=n + 4), rng.normal(size=(n + 4, 3))
    dR = R_n - R - 0.5 * (B + B_n) @ dF
    ref_A = A + np.outer(dR - A @ dq, dq) / float(dq @ dq)
    broyden_update(A, dq, dF, R, R_n, B, B_n)
    assert np.allclose(A, ref_A, rtol=1e-13, atol=1e-13)
    singular = A.copy()
    singular[4:] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        constrained_step(singular, B, R, w, m, 1e-15, dq, dF)


def test_a_warm_estimate_reports_the_state_it_returns(robot):
    """The warm path hands its last evaluation to the estimate instead of evaluating again: the
    readings, tip and residual of the equilibrium are those of a fresh evaluation at its state."""
    from ctr_fmu.statics.solve import static_model, stiffness_scale

    F = np.array([0.2, -0.1, 0.3])
    eq0 = ctr_fmu.forward(robot, Q_B, F, frame="spatial")
    first = ctr_fmu.estimate(robot, Q_B, eq0.tau_b, frame="spatial")
    moved = Q_B + np.array([1e-3, 0.0, 0.01, 0.0])
    est = ctr_fmu.estimate(robot, moved, ctr_fmu.forward(robot, moved, F, frame="spatial", guess=eq0).tau_b,
                           frame="spatial", guess=first)
    assert est.converged and est.iterations >= 1
    ev = static_model(robot, "spatial", "energy", None).evaluate(est.equilibrium.q, est.tip_force)
    eq = est.equilibrium
    assert np.array_equal(eq.tau_b, [-ev.R[0], -ev.R[1], ev.R[2], ev.R[3]])
    assert np.array_equal(eq.tip_position, ev.g_tip[:3, 3]) and np.array_equal(eq.frames, ev.frames)
    assert eq.residual_norm == np.linalg.norm(ev.R[4:]) / stiffness_scale(robot) and eq.energy == ev.energy
