"""The intervention scenario (seed IV-A, IV-B): navigation until contact, then perception."""

import numpy as np
import pytest

from ctr_fmu import InvalidInputError
from ctr_fmu.cli import main
from ctr_fmu.scenario import load_scenario, run

from conftest import MODELS


@pytest.fixture(scope="module")
def full():
    return run(MODELS / "scenario.toml", progress=lambda *_: None)


@pytest.fixture(scope="module")
def result(full):
    return full[:2]


def test_navigation_detects_contact_and_stays_free_before_it(result):
    job, per = result
    nav = [r for r in job.log.rows if r["stage"] == "navigation"]
    assert per is not None
    threshold = job.cfg.contact_threshold
    # before detection the robot is in free space and the estimate stays below the threshold
    assert all(np.linalg.norm(r["est_force"]) <= threshold for r in nav[:-1])
    assert np.linalg.norm(nav[-1]["true_force"]) > 0 and np.linalg.norm(nav[-1]["est_force"]) > threshold


def test_perceived_sphere_matches_the_truth(result):
    job, per = result
    sphere = job.cfg.sphere
    assert per.lines >= 3
    assert np.linalg.norm(per.centre - sphere.centre) < 1e-5  # m
    assert abs(per.radius - sphere.radius) < 1e-5
    assert np.allclose(per.coefficients[1:], sphere.coefficients, rtol=2e-2)


def test_estimates_follow_the_true_contact_force(result):
    job, _ = result
    err = max(np.abs(r["est_force"] - r["true_force"]).max() for r in job.log.rows if r["converged"])
    assert err < 1e-6


def test_hybrid_control_holds_the_force_and_follows_the_path(full):
    job, per, track = full
    assert track.design.stable
    assert track.result.completed and not track.result.faults
    # the path really moves (an ellipse of several mm) and the tip follows it
    assert np.ptp(track.desired, axis=0).max() > 5e-3
    assert track.rmse_position.max() < 1e-5  # m
    assert track.rmse_force < 1e-3  # N, desired 0.2 N
    assert np.allclose(track.normal_force[1:], job.cfg.desired_force, atol=2e-3)


def test_scenario_command_writes_logs_and_figures(tmp_path, capsys):
    assert main(["scenario", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "intervention.csv").read_text().count("\n") > 50
    assert (tmp_path / "intervention-control.csv").read_text().count("\n") > 50
    assert (tmp_path / "perception.png").stat().st_size > 10_000
    assert (tmp_path / "tracking.png").stat().st_size > 10_000


def test_bad_scenario_fields(tmp_path):
    bad = tmp_path / "s.toml"
    text = (MODELS / "scenario.toml").read_text().replace("steps_per_segment = 12", "steps_per_segment = 0")
    bad.write_text(text.replace('robot = "table1.toml"', f'robot = "{MODELS / "table1.toml"}"'))
    with pytest.raises(InvalidInputError, match="steps_per_segment"):
        load_scenario(bad)


def test_hybrid_control_with_noisy_readings_holds_the_force(full):
    """With 0.01 N of reading noise (1e-4 N m on the torques) the force loop keeps the tip on the
    path within a few hundredths of a millimetre and the normal force within a few mN."""
    import dataclasses

    from ctr_fmu.scenario import hybrid_control
    from ctr_fmu.study import reading_std

    job, per, _ = full
    job.cfg = dataclasses.replace(job.cfg, reading_std=reading_std(0.01, 0.01))
    track = hybrid_control(job, per)
    assert track.result.completed and not track.result.faults
    assert track.rmse_position.max() < 1e-4 and track.rmse_force < 0.01
    assert track.rmse_force > 1e-4  # the noise really reaches the loop


def test_hybrid_control_with_the_estimator_fmu_equals_the_component(full):
    """--fmu: the loop closed through a built FMI 2.0 estimator FMU gives the same signals."""
    import dataclasses

    from ctr_fmu.scenario import hybrid_control

    job, per, _ = full
    job.cfg = dataclasses.replace(job.cfg, reading_std=np.zeros(4))
    component = hybrid_control(job, per)
    fmu = hybrid_control(job, per, fmu=True)
    for name in ("controller.D1_m", "controller.a2_rad", "estimator.tip_force_y_N", "robot.tau_D1_N"):
        assert np.array_equal(component.result[name], fmu.result[name]), name
