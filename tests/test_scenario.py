"""The intervention scenario (seed IV-A, IV-B): navigation until contact, then perception."""

import numpy as np
import pytest
from conftest import MODELS

from ctr_fmu import InvalidInputError
from ctr_fmu.cli.main import main
from ctr_fmu.intervention.config import load_scenario
from ctr_fmu.intervention.scenario import run


def reduced_scenario(folder, tiny=False, realistic=False, source="scenario.toml"):
    """The default scenario (or the shipped scenario file ``source``) with fewer palpation moves and
    steps and a shorter control run (``tiny``: three palpation moves and five control steps), on the
    chain check's conditions (GVS plant, noise-free readings, no friction) unless ``realistic`` (the
    file's noise and friction, on the GVS plant: the rigid-link plant is for the scripts)."""
    text = (MODELS / source).read_text()
    robot = load_scenario(MODELS / source).robot_file.name
    old = f'robot = "{robot}"'
    assert old in text, old
    text = text.replace(old, f'robot = "{(MODELS / robot).as_posix()}"')
    chain = () if realistic else (("reading_noise_n = 0.001 ", "reading_noise_n = 0.0 "),
                                  ("friction_n = 0.1 ", "friction_n = 0.0 "))
    for old, new in (("steps_per_move = 6", "steps_per_move = 5"), ("duration_s = 1.2", "duration_s = 0.6"),
                     ("[-3.0, -3.0]]", "]"), (", [3.0, 3.0]", ""), ('model = "rigid-link"', 'model = "gvs"')) + chain:
        assert old in text, old
        text = text.replace(old, new)
    if tiny:
        text = text.replace(", [0.0, -4.0]", "").replace(", [-4.0, 0.0]", "").replace("duration_s = 0.6", "duration_s = 0.1")
    path = folder / source
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return reduced_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def full(scenario_file):
    return run(scenario_file, progress=lambda *_: None)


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
    assert track.plan.design.stable and track.plan.stiffness_margin > 0
    assert track.result.completed and not track.result.faults
    # the path really moves (an ellipse of several mm) and the tip follows it
    assert np.ptp(track.desired, axis=0).max() > 5e-3
    assert track.rmse_position.max() < 1e-5  # m
    assert track.rmse_force < 1e-3  # N, desired 0.2 N
    assert np.allclose(track.normal_force[1:], job.cfg.desired_force, atol=2e-3)


def test_scenario_command_writes_logs_figures_and_the_json_summary(tmp_path, capsys):
    import json

    tiny = reduced_scenario(tmp_path, tiny=True)
    assert main(["scenario", "--scenario", str(tiny), "--out", str(tmp_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("centre_error_mm", "radius_error_mm", "coefficients_true", "coefficients_estimated", "rmse_x_mm",
                "rmse_y_mm", "rmse_z_mm", "rmse_force_n", "contact_detected_at_step", "wall_time_s", "field_error_relative",
                "rmse_true_path_x_mm", "rmse_true_force_n", "two_stage_centre_error_mm"):
        assert key in summary, key
    assert summary["plant"] == "gvs" and summary["friction_n"] == 0.0 and summary["reading_noise_n"] == 0.0
    assert summary["noise_seeds"] == {"stages_1_2": 0, "stage_3": 1} and summary["estimator"] == "lm"
    assert summary["perception_fit"] == "likelihood" and summary["palpation_poses"] > summary["radial_lines"]
    assert summary["centre_error_mm"] < 1e-3 and summary["radius_error_mm"] < 1e-3
    assert np.allclose(summary["coefficients_estimated"], summary["coefficients_true"], rtol=1e-3)
    assert max(summary[f"rmse_{c}_mm"] for c in "xyz") < 1e-3 and summary["rmse_force_n"] < 1e-4
    assert max(summary[f"rmse_true_path_{c}_mm"] for c in "xyz") < 1e-3 and summary["rmse_true_force_n"] < 1e-4
    assert summary["contact_detected_at_step"] > 1
    rows = (tmp_path / "intervention.csv").read_text().count("\n") - 1  # every pose of stages 1 and 2
    assert rows >= summary["contact_detected_at_step"] + summary["palpation_poses"], rows
    assert (tmp_path / "intervention-control.csv").read_text().count("\n") == 1 + 6  # header, start, 5 steps
    assert (tmp_path / "perception.png").stat().st_size > 10_000
    assert (tmp_path / "tracking.png").stat().st_size > 10_000


def test_bad_scenario_fields(tmp_path):
    good = reduced_scenario(tmp_path).read_text()
    for old, new, field in (("steps_per_segment = 12", "steps_per_segment = 0", "steps_per_segment"),
                            ("rigid_link_links = 100", "rigid_link_links = 2", "rigid_link_links"),
                            ("ki_gain = 0.3", "ki_gain = nan", "ki_gain"),
                            ("contact_significance = 3.0", "contact_significance = -1.0", "contact_significance"),
                            ("friction_n = 0.0 ", "friction_n = -0.1 ", "friction_n"),
                            ("samples_per_reading = 20", "samples_per_reading = 0", "samples_per_reading"),
                            ('model = "gvs"', 'model = "cosserat"', "plant.model"),
                            ('fit = "likelihood"', 'fit = "best"', "perception.fit"),
                            ('method = "auto"', 'method = "ml"', "navigation.method")):
        (tmp_path / "bad.toml").write_text(good.replace(old, new))
        with pytest.raises(InvalidInputError, match=field):
            load_scenario(tmp_path / "bad.toml")


def test_hybrid_control_with_noisy_readings_holds_the_force(full):
    """With 0.01 N of reading noise (1e-4 N m on the torques) the force loop keeps the tip on the
    path within a few hundredths of a millimetre and the normal force within a few mN."""
    import dataclasses

    from ctr_fmu.estimation import reading_std
    from ctr_fmu.intervention.control import hybrid_control

    job, per, _ = full
    job.cfg = dataclasses.replace(job.cfg, reading_std=reading_std(0.01, 0.01))
    track = hybrid_control(job, per)
    assert track.result.completed and not track.result.faults
    assert track.rmse_position.max() < 1e-4 and track.rmse_force < 0.01
    assert track.rmse_force > 1e-4  # the noise really reaches the loop


def test_hybrid_control_with_the_fmus_equals_the_components(full):
    """--fmu: the loop closed through built FMI 2.0 FMUs of the estimator and of the robot in
    contact (with reading noise: the FMU's seeded sensor noise is the component's) gives the same
    signals."""
    import dataclasses

    from ctr_fmu.estimation import reading_std
    from ctr_fmu.intervention.control import hybrid_control

    job, per, _ = full
    job.cfg = dataclasses.replace(job.cfg, reading_std=reading_std(0.002, 0.01), duration=0.2)
    component = hybrid_control(job, per)
    fmu = hybrid_control(job, per, fmu=True)
    assert component.result.completed and fmu.result.completed
    for name in ("controller.D1_m", "controller.a2_rad", "estimator.tip_force_y_N", "robot.tau_D1_N",
                 "robot.contact_force_z_N"):
        assert np.array_equal(component.result[name], fmu.result[name]), name


def test_hybrid_control_around_the_rigid_link_plant(full):
    """--plant rigid-link: the GVS-based estimator and controller hold the force on a robot they
    were not built from (the Pinocchio rigid-link model, 100 links)."""
    import dataclasses

    from ctr_fmu.intervention.control import hybrid_control

    job, per, _ = full
    job.cfg = dataclasses.replace(job.cfg, reading_std=np.zeros(4), duration=0.3)
    job.plant_kind = "rigid-link"
    try:
        track = hybrid_control(job, per)
    finally:
        job.plant_kind = "gvs"
    assert track.result.completed and not track.result.faults
    # the plant differs from the model by ~5e-5 N in the estimate and ~5e-6 m at the tip
    assert track.rmse_force < 2e-3 and track.rmse_position.max() < 1e-4
    assert not np.allclose(track.result["robot.tau_D1_N"], track.result["robot.tau_D1_N"][0])  # it moves


def test_noisy_navigation_detects_contact_by_its_significance(scenario_file, tmp_path):
    """With 1 mN of reading noise (one sample per reading, lm) the free-motion estimate of the
    barely observable F_x at coplanar tubes reaches ~0.03 N (above the 0.01 N threshold), but it
    moves the readings by less than one standard deviation: contact is declared where the
    noise-free run declares it, not before."""
    from ctr_fmu.intervention.scenario import Intervention

    noisy = tmp_path / "noisy.toml"
    text = scenario_file.read_text().replace("reading_noise_n = 0.0 ", "reading_noise_n = 0.001 ")
    text = text.replace("start_alpha_deg = [0.0, 125.0]", "start_alpha_deg = [0.0, 0.0]")
    text = text.replace("samples_per_reading = 20", "samples_per_reading = 1").replace('method = "auto"', 'method = "lm"')
    noisy.write_text(text)
    cfg = load_scenario(noisy)
    assert cfg.reading_std[0] == 0.001
    job = Intervention(cfg)
    assert job.navigate()
    free = [e for e in job.estimates[:-1]]
    assert max(np.linalg.norm(e.tip_force) for e in free) > cfg.contact_threshold  # the threshold alone would fire
    clean = tmp_path / "clean.toml"  # the same path (the navigation holds a2 - a1 = 0) without noise
    clean.write_text(text.replace("reading_noise_n = 0.001 ", "reading_noise_n = 0.0 "))
    reference = Intervention(load_scenario(clean))
    assert reference.navigate()
    assert abs(len(job.log.rows) - len(reference.log.rows)) <= 1


def test_perception_holds_up_under_noise_and_friction(tmp_path):
    """The default file's conditions on the GVS plant (1 mN / 1e-5 N m per sample, 20 samples per
    reading, 0.1 N of inter-tube friction), five palpation moves: the estimator is summed, the
    likelihood fit puts centre and radius within 0.1 mm and the field within 5 %; on the same
    readings lm takes the friction for a tip force."""
    from ctr_fmu.estimation.tracker import EstimatorTracker
    from ctr_fmu.intervention.report import field_error_relative

    job, per, _ = run(reduced_scenario(tmp_path, realistic=True), progress=lambda *_: None, control=False)
    sphere = job.cfg.sphere
    assert job.method == "summed" and job.cfg.friction == 0.1 and job.cfg.samples_per_reading == 20
    assert per.fit == "likelihood" and per.start is not None
    assert np.linalg.norm(per.centre - sphere.centre) < 1e-4 and abs(per.radius - sphere.radius) < 1e-4
    assert field_error_relative(per, sphere) < 0.05
    lm = EstimatorTracker(job.cfg.robot, method="lm", frame="spatial", reading_std=job.cfg.reading_std_mean)
    rows = [r for r in job.log.rows if r["stage"] == "navigation"][5:15]  # free space, tubes sliding
    lm_bias = max(np.linalg.norm(lm.step(r["q_b"], r["reading"]).tip_force - r["true_force"]) for r in rows)
    summed_bias = max(np.linalg.norm(r["est_force"] - r["true_force"]) for r in rows)
    assert lm_bias > 10 * summed_bias and lm_bias > 0.01


def test_command_line_overrides_are_checked(scenario_file):
    from ctr_fmu.intervention.scenario import configure

    cfg = load_scenario(scenario_file)
    over = configure(cfg, plant="rigid-link", reading_noise=0.002, friction=0.05, noise_seed=7)
    assert (over.plant, over.friction, over.noise_seed) == ("rigid-link", 0.05, 7)
    assert np.allclose(over.reading_std, [0.002, 0.002, 2e-5, 2e-5])
    assert np.allclose(over.reading_std_mean, over.reading_std / np.sqrt(20))
    for kwargs, field in ((dict(plant="cosserat"), "plant"), (dict(reading_noise=-1e-3), "reading_noise"),
                          (dict(friction=float("nan")), "friction"), (dict(noise_seed=-1), "noise_seed")):
        with pytest.raises(InvalidInputError, match=field):
            configure(cfg, **kwargs)
