"""The intervention with the three-tube robot (models/scenario-three-tube.toml; docs/intervention.md,
"Three tubes"): navigation, perception and hybrid control meet the seed's bar under the default
file's noise and friction."""

import contextlib
import io
import json

import numpy as np
import pytest
from conftest import MODELS
from test_scenario import reduced_scenario

from ctr_fmu.cli.main import main
from ctr_fmu.intervention.config import load_scenario

SOURCE = "scenario-three-tube.toml"
BAR_RMSE_MM = {"x": 0.0154, "y": 0.0239, "z": 0.0694}  # the seed's tracking bar (docs/intervention.md)
BAR_FORCE_N = 0.0019


@pytest.fixture(scope="module")
def realistic(tmp_path_factory):
    """``ctr-fmu scenario --json`` on the reduced three-tube scenario (five palpation moves, 0.6 s of
    control) with the file's noise (1 mN / 1e-5 N m per sample, 20 samples) and friction (0.1 N
    between each pair of neighbouring tubes), on the GVS plant."""
    folder = tmp_path_factory.mktemp("three")
    path = reduced_scenario(folder, realistic=True, source=SOURCE)
    out = folder / "out"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(["scenario", "--scenario", str(path), "--out", str(out), "--json"])
    return path, out, code, json.loads(stdout.getvalue())


def test_three_tube_file_is_a_three_tube_non_coplanar_scenario():
    cfg = load_scenario(MODELS / SOURCE)
    n = cfg.robot.n_tubes
    assert n == 3 and cfg.start_q_b.size == 6 and cfg.reading_std.size == 6
    assert cfg.plant == "rigid-link" and cfg.friction == 0.1 and cfg.reading_std[0] == 0.001
    rel = np.degrees(cfg.start_q_b[n + 1:] - cfg.start_q_b[n])
    assert np.all(np.abs(np.sin(np.radians(rel))) > 0.5)  # no two tubes' planes together
    assert all(order == 3 for order in cfg.robot.discretisation.basis_order)  # cubic bases, as table1-cubic


def test_three_tube_intervention_meets_the_bar(realistic):
    path, out, code, summary = realistic
    assert code == 0
    assert summary["tubes"] == 3 and summary["estimator"] == "summed" and summary["friction_n"] == 0.1
    assert summary["reading_noise_n"] == 0.001 and summary["reading_noise_nm"] == pytest.approx(1e-5)
    assert summary["contact_detected_at_step"] > 1
    _meets_the_bar(summary)
    # the logs carry every tube's columns
    name = load_scenario(path).name
    head = (out / f"{name}.csv").read_text().splitlines()[0].split(",")
    for col in ("d3_mm", "a3_deg", "reading_tau_D3_N", "reading_tau_a3_Nm"):
        assert col in head, (col, head)
    control = (out / f"{name}-control.csv").read_text().splitlines()[0]
    assert "D3_m" in control and "tau_a3_Nm" in control
    assert (out / "perception.png").stat().st_size > 10_000 and (out / "tracking.png").stat().st_size > 10_000


def _meets_the_bar(summary):
    """The issue's perception bar and the seed's tracking bar (against the true sphere's path)."""
    assert summary["centre_error_mm"] < 0.1 and summary["radius_error_mm"] < 0.1
    assert summary["field_error_relative"] < 0.05
    for c, bar in BAR_RMSE_MM.items():
        assert summary[f"rmse_true_path_{c}_mm"] < bar, (c, summary[f"rmse_true_path_{c}_mm"])
    assert summary["rmse_true_force_n"] < BAR_FORCE_N


def test_three_tube_intervention_around_the_rigid_link_plant(tmp_path):
    """The file's plant, the rigid-link model (100 links, N tubes), under the same noise and friction
    on the same reduced scenario: a robot the estimator and controller were not built from."""
    from ctr_fmu.intervention.report import summary
    from ctr_fmu.intervention.scenario import run

    path = reduced_scenario(tmp_path, realistic=True, source=SOURCE)
    path.write_text(path.read_text().replace('model = "gvs"', 'model = "rigid-link"'))
    job, per, track = run(path, progress=lambda *_: None)
    assert job.plant_kind == "rigid-link" and job.method == "summed"
    result = summary(job, per, track, 0.0)
    _meets_the_bar(result)
    # the plant really differs from the estimator's model (it is not the chain check)
    rows = [r for r in job.log.rows if r["stage"] == "navigation"][:5]
    assert max(np.abs(r["est_tip"] - r["true_tip"]).max() for r in rows) > 1e-7


def test_overrides_and_conditions_name_every_tube():
    """``--reading-noise-n`` gives the 2N = 6 readings their noise (forces N, torques N x lever arm),
    and the printed conditions read the torque noise from the torque rows."""
    from dataclasses import replace

    from ctr_fmu.intervention.scenario import Intervention, configure, describe_conditions

    cfg = configure(load_scenario(MODELS / SOURCE), reading_noise=0.002)
    assert np.allclose(cfg.reading_std, [0.002] * 3 + [2e-5] * 3)
    lines = describe_conditions(Intervention(replace(cfg, plant="gvs")))
    assert "6: 3 insertion forces, 3 torques" in lines[1] and "0.002 N, 2e-05 N m per sample" in lines[1]
    assert "tau_D1 + tau_D2 + tau_D3" in lines[3]


def test_friction_between_every_pair_cancels_in_the_summed_estimate():
    """0.1 N of friction between each pair of neighbouring tubes along the three-tube navigation (GVS
    plant, noise-free readings): summed, which fits tau_D1 + tau_D2 + tau_D3, is at the solver's
    tolerance; lm, which fits the three insertion readings apart, takes the friction for a tip force."""
    from ctr_fmu.validation.intervention_study import friction_bias

    row = friction_bias(MODELS / SOURCE, 0.1)
    assert row["summed"]["max_n"] < 1e-6 and row["summed"]["flagged"] == 0
    assert row["lm"]["max_n"] > 0.05
    assert np.allclose(row["relative_rotations_deg"], [(60.0, 60.0), (120.0, 120.0)], atol=1e-6)


def test_fmu_warm_up_path_takes_every_tube():
    """``--fmu`` builds the units with a warm-up along two poses (ctr_fmu.cosim.fmubuild): they have
    2N base kinematics, are feasible and solve for the three-tube robot, and are the former constants
    for Table I."""
    import ctr_fmu
    from ctr_fmu.cosim.fmubuild import warm_up_path

    (q0, f0), (q1, f1) = warm_up_path(ctr_fmu.load_robot(MODELS / "table1.toml"))
    assert np.array_equal(q0, [0.04, 0.075, 0.1, -0.1]) and np.allclose(q1, [0.04, 0.076, 0.15, -0.05])
    robot = ctr_fmu.load_robot(MODELS / "three-tube.toml")
    (q0, f0), (q1, f1) = warm_up_path(robot)
    assert q0.size == q1.size == 6
    cold = ctr_fmu.forward(robot, q0, f0)
    assert cold.converged and ctr_fmu.forward(robot, q1, f1, guess=cold).converged


def test_the_intervention_system_file_wires_every_tube():
    """``build-ssp --system intervention`` on a three-tube scenario: the robot's six readings and
    the six q_b they belong to go to the estimator, the controller's six q_b to the robot."""
    from ctr_fmu.intervention.system import controller_connections, intervention_connections

    links = intervention_connections(3)
    assert ("robot", "tau_D3_N", "estimator", "tau_D3_N") in links and ("robot", "tau_a3_Nm", "estimator", "tau_a3_Nm") in links
    assert ("robot", "readings_a3_rad", "estimator", "a3_rad") in links
    assert len(links) == 3 * 6 and intervention_connections() == intervention_connections(2) != links
    to_robot = [inp for start, _, end, inp in controller_connections(3) if (start, end) == ("controller", "robot")]
    assert to_robot == ["D1_m", "D2_m", "D3_m", "a1_rad", "a2_rad", "a3_rad"]
