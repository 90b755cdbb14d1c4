"""The force observability of docs/observability.md: the predicted std of the tip force from the
sensitivity G (ctr_fmu.validation.observability) is the spread of real estimates from noisy readings."""

import numpy as np
import pytest
from conftest import MODELS

import ctr_fmu
from ctr_fmu.estimation.readings import reading_std
from ctr_fmu.intervention.config import load_scenario
from ctr_fmu.validation.observability import LEVER_ARM, NOISE_N, force_observability


@pytest.mark.parametrize("scenario", ["scenario.toml", "scenario-three-tube.toml"])
def test_predicted_force_std_is_the_spread_of_noisy_estimates(scenario):
    """At the scenario's start pose with a tip force of ~0.07 N, 300 lm estimates from readings
    with 1 mN / 1e-5 N m of Gaussian noise: their std per force component within 20 % of
    ``sqrt(diag((G^T G)^-1))`` (the sampling error of a std from 300 draws is ~4 %)."""
    cfg = load_scenario(MODELS / scenario)
    robot, n = cfg.robot, cfg.robot.n_tubes
    sigma = reading_std(NOISE_N, LEVER_ARM, n)
    force = np.array([0.05, -0.03, 0.04])
    eq = ctr_fmu.forward(robot, cfg.start_q_b, force, frame="spatial")
    assert eq.converged
    cond, predicted = force_observability(robot, eq, force, sigma)
    rng = np.random.default_rng(1)
    estimates = []
    for _ in range(300):
        est = ctr_fmu.estimate(robot, cfg.start_q_b, eq.tau_b + rng.normal(size=2 * n) * sigma, method="lm",
                               frame="spatial", guess=eq, reading_std=sigma)
        assert est.converged, est.message
        estimates.append(est.tip_force)
    estimates = np.array(estimates)
    empirical = estimates.std(axis=0, ddof=1)
    assert np.allclose(estimates.mean(axis=0), force, atol=4 * predicted.max() / np.sqrt(300))  # unbiased
    assert np.all(np.abs(empirical / predicted - 1) < 0.2), (empirical, predicted)
    assert 1 < cond < 1e3
    # the estimator reports the same covariance (its own G at the estimate)
    est = ctr_fmu.estimate(robot, cfg.start_q_b, eq.tau_b, method="lm", frame="spatial", guess=eq, reading_std=sigma)
    assert np.allclose(est.std, predicted, rtol=1e-3)
