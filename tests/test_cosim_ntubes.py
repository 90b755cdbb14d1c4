"""Co-simulation units of a three-tube robot (models/three-tube.toml): the variables follow the robot
file's N (``D1_m..D3_m``, ``a1_rad..a3_rad``, ``tau_D1_N..tau_D3_N``, ``tau_a1_Nm..tau_a3_Nm``), the
FMUs built by ``ctr-fmu build-fmu`` (FMI 2.0 and 3.0) are valid for fmpy, the robot unit gives
``ctr_fmu.forward`` on the same inputs, the estimator fed its readings recovers the tip force
(Gauss-Seidel; the readings_* pairing under Jacobi), a robot file of another N is refused, and
``ctr-fmu cosim`` runs the three-tube palpation scenario. The two-tube tables are unchanged."""

import dataclasses
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from conftest import MODELS, ctr_fmu_main
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from test_cosim_toolchains import _LIBCOSIM, needs_libcosim
from test_fmi3 import _Run

import ctr_fmu
from ctr_fmu.cli.cosim import load_scenario, scenario_master
from ctr_fmu.cosim import EstimatorUnit, RobotUnit
from ctr_fmu.cosim.fmu3 import SHAPE_ARRAY, fmi3_layout
from ctr_fmu.cosim.fmubuild import warm_up_path
from ctr_fmu.cosim.ssp import palpation_connections, schema_errors, system_structure
from ctr_fmu.cosim.variables import (
    Q_B_START,
    contact_robot_table,
    estimator_table,
    q_b_rows,
    readings_q_b_rows,
    robot_table,
    tau_b_rows,
)

ROBOT_FILE = MODELS / "three-tube.toml"
SCENARIO = MODELS / "scenario-palpate-three-tube.toml"
SAMPLES = 20  # the scenario's shape samples
FILES = {"robot": "CtrRobot.fmu", "estimator": "CtrEstimator.fmu", "contact": "CtrContactRobot.fmu"}
NOMINAL = (0.02, 0.04, 0.08, 0.0, 0.0, 0.0)  # the q_b start values: the robot's nominal insertion, unrotated
H, STOP = 0.01, 0.1
T = np.linspace(0.0, STOP, 11)
Q_B = np.column_stack([0.02 + 0 * T, 0.04 + 0.01 * T, 0.078 - 0.02 * T, 0.2 * T, -0.1 * T, 0.15 * T])
FORCE = np.column_stack([0.2 * np.sin(8 * T), -0.1 + 0.3 * T, 0.05 * np.cos(5 * T)])
TABLES = {"robot": lambda: robot_table("three-tube.toml", SAMPLES, n_tubes=3, q_start=NOMINAL),
          "estimator": lambda: estimator_table("three-tube.toml", SAMPLES, n_tubes=3, q_start=NOMINAL),
          "contact": lambda: contact_robot_table("three-tube.toml", (0.1, 0.15, 0.0), 0.025, (0.0,) * 3, n_tubes=3,
                                                 q_start=NOMINAL)}


@pytest.fixture(scope="module")
def three_tube():
    return ctr_fmu.load_robot(ROBOT_FILE)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """version -> directory of the three-tube robot, estimator and contact FMUs, built once by
    ``ctr-fmu build-fmu --robot models/three-tube.toml`` (FMI 2.0, and FMI 3.0 with --fmi-version 3)."""
    dirs = {}
    for version in (2, 3):
        d = dirs[version] = tmp_path_factory.mktemp(f"three_tube_fmi{version}")
        for unit in FILES:
            assert ctr_fmu_main(["build-fmu", "--unit", unit, "--robot", str(ROBOT_FILE), "-o", str(d),
                                 "--shape-samples", str(SAMPLES), "--fmi-version", str(version)]) == 0
    return dirs


def _names(rows):
    return [name for name, _, _ in rows]


# -- the tables ------------------------------------------------------------------------------------
def test_the_unit_takes_n_from_its_robot_file():
    """The in-process units read N from the robot file: 2N q_b inputs starting at the nominal
    insertion, 2N base loads and readings_*; the names are those of q_b_rows(3) and tau_b_rows(3)."""
    robot, estimator = RobotUnit(ROBOT_FILE, SAMPLES), EstimatorUnit(ROBOT_FILE, SAMPLES)
    assert robot.n_tubes == estimator.n_tubes == 3
    assert _names(q_b_rows(3)) == ["D1_m", "D2_m", "D3_m", "a1_rad", "a2_rad", "a3_rad"]
    assert _names(tau_b_rows(3)) == ["tau_D1_N", "tau_D2_N", "tau_D3_N", "tau_a1_Nm", "tau_a2_Nm", "tau_a3_Nm"]
    assert robot.table.names("input") == tuple(_names(q_b_rows(3))) + ("tip_force_x_N", "tip_force_y_N", "tip_force_z_N")
    assert robot.table.names("output")[:12] == tuple(_names(tau_b_rows(3)) + _names(readings_q_b_rows(3)))
    assert estimator.table.names("input") == tuple(_names(q_b_rows(3)) + _names(tau_b_rows(3)) + _names(readings_q_b_rows(3)))
    assert tuple(robot.table[vr].start for vr in robot.table.vrs("input"))[:6] == NOMINAL
    assert tuple(estimator.table[estimator.table.vr(f"readings_{n}")].start for n in _names(q_b_rows(3))) == NOMINAL
    assert estimator.table.names("parameter")[-6:] == ("tau_D1_std_N", "tau_D2_std_N", "tau_D3_std_N", "tau_a1_std_Nm",
                                                        "tau_a2_std_Nm", "tau_a3_std_Nm")
    described = {v.name: v.description for v in robot.table}
    assert described["D1_m"] == "distance from the base of tube 1 (outermost) to the orifice"
    assert described["tau_a3_Nm"] == "torque about +x on the base of tube 3 (innermost)"
    assert described["a2_rad"] == "rotation of the base of tube 2 about +x"


def test_the_two_tube_tables_keep_their_names_and_starts():
    """The generalised tables and units give a two-tube robot file the names, order, start values
    (the seed's Table II) and descriptions they had (so its FMUs' modelDescription is unchanged)."""
    table = robot_table("table1.toml", SAMPLES)
    assert table.names("input") == ("D1_m", "D2_m", "a1_rad", "a2_rad", "tip_force_x_N", "tip_force_y_N", "tip_force_z_N")
    assert tuple(table[vr].start for vr in table.vrs("input"))[:4] == Q_B_START == (0.04, 0.08, 0.0, 0.0)
    assert table.names("output")[:8] == ("tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm", "readings_D1_m",
                                         "readings_D2_m", "readings_a1_rad", "readings_a2_rad")
    assert table[table.vr("D1_m")].description == "distance from the outer tube's base to the orifice"
    unit = RobotUnit(MODELS / "table1.toml", SAMPLES)
    assert [(v.name, v.start, v.description) for v in unit.table] == [(v.name, v.start, v.description)
                                                                       for v in robot_table(str(MODELS / "table1.toml"),
                                                                                            SAMPLES)]


def test_the_warm_up_path_is_table_1s_for_two_tubes_and_feasible_for_three(three_tube):
    table1 = ctr_fmu.load_robot(MODELS / "table1.toml")
    (q0, f0), (q1, f1) = warm_up_path(table1)
    assert q0.tolist() == [0.04, 0.075, 0.1, -0.1] and q1.tolist() == [0.04, 0.076, 0.15, -0.05]
    assert f0.tolist() == [0.0, 0.0, 0.0] and f1.tolist() == [0.01, -0.01, 0.005]
    (q0, _), (q1, force) = warm_up_path(three_tube)
    assert q0.tolist() == [0.02, 0.04, 0.075, 0.1, -0.1, 0.1]
    eq = ctr_fmu.forward(three_tube, q1, force, guess=ctr_fmu.forward(three_tube, q0, np.zeros(3)))
    assert eq.converged


def test_a_robot_file_of_another_n_is_refused_naming_robot_file():
    """A two-tube unit given the three-tube file (and vice versa) fails to initialise, the error
    naming robot_file and both tube counts."""
    for unit_file, other in ((MODELS / "table1.toml", ROBOT_FILE), (ROBOT_FILE, MODELS / "table1.toml")):
        unit = RobotUnit(unit_file, SAMPLES)
        unit.set(unit.table.vr("robot_file"), str(other))
        assert unit.initialize() == 3
        (status, message), = unit.drain()
        n, m = (2, 3) if unit_file.name == "table1.toml" else (3, 2)
        assert status == 3 and "invalid robot_file" in message and f"a robot of {n} tubes" in message
        assert f"this file has {m}" in message


# -- the FMUs --------------------------------------------------------------------------------------
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("unit", FILES)
def test_fmpy_validate_finds_no_problems(fmus, version, unit):
    assert validate_fmu(str(fmus[version] / FILES[unit])) == []


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("unit", FILES)
def test_the_model_description_has_the_variables_of_three_tubes(fmus, version, unit):
    """Names, order, causalities and start values of the three-tube table (FMI 3: with ``time``
    first and the shape array); the q_b inputs start at the nominal insertion."""
    md = read_model_description(str(fmus[version] / FILES[unit]), validate_model_structure=True)
    table = TABLES[unit]()
    names = [name for name, _ in fmi3_layout(table)] if version == 3 else list(table.names())
    assert [v.name for v in md.modelVariables] == names
    starts = {v.name: v.start for v in md.modelVariables if v.name in _names(q_b_rows(3))}
    assert [float(starts[n]) for n in _names(q_b_rows(3))] == list(NOMINAL)
    by_name = {v.name: v for v in md.modelVariables}
    for name in _names(q_b_rows(3)) + _names(tau_b_rows(3)):
        var = table[table.vr(name)]
        assert (by_name[name].causality, by_name[name].unit, by_name[name].description) == (var.causality, var.unit,
                                                                                             var.description)
    assert by_name["tau_a3_Nm"].unit == "N.m" and by_name["D3_m"].causality == "input"


def _signal(names, columns):
    signal = np.zeros(T.size, dtype=[("time", float)] + [(n, float) for n in names])
    signal["time"] = T
    for j, name in enumerate(names):
        signal[name] = columns[:, j]
    return signal


def _simulate(fmus, version, unit, tmp_path, signal, starts, outputs):
    unzipped = extract(str(fmus[version] / FILES[unit]), unzipdir=tmp_path / f"{unit}{version}")
    return simulate_fmu(unzipped, start_time=0.0, stop_time=STOP, output_interval=H, input=signal,
                        start_values=starts, output=list(outputs))


def _forward_chain(robot, q_b, force):
    """ctr_fmu.forward along the rows as the unit solves them: row 0 from the unloaded state (the
    initial solve), row k + 1 the step from t_k with the inputs of t_k, warm-started."""
    eq = ctr_fmu.forward(robot, q_b[0], force[0], frame="spatial")
    chain = [eq]
    for q, f in zip(q_b[:-1], force[:-1]):
        eq = ctr_fmu.forward(robot, q, f, frame="spatial", guess=eq)
        chain.append(eq)
    return chain


@pytest.mark.parametrize("version", [2, 3])
def test_the_robot_fmu_gives_forward_on_the_same_inputs(fmus, version, tmp_path, three_tube):
    """fmpy.simulate_fmu with signals of the 6 base kinematics and the tip force: base loads,
    readings_* and tip equal ctr_fmu.forward on the same inputs to 1e-12; the loads move."""
    names = _names(q_b_rows(3)) + [f"tip_force_{c}_N" for c in "xyz"]
    outputs = _names(tau_b_rows(3)) + _names(readings_q_b_rows(3)) + [f"tip_{c}_m" for c in "xyz"] + ["converged"]
    outputs += [SHAPE_ARRAY] if version == 3 else [f"shape_{c}_m[{SAMPLES - 1}]" for c in "xyz"]
    res = _simulate(fmus, version, "robot", tmp_path, _signal(names, np.column_stack([Q_B, FORCE])),
                    {"frame": "spatial"}, outputs)
    assert len(res) == T.size and res["converged"].all()
    chain = _forward_chain(three_tube, Q_B, FORCE)
    tau = np.column_stack([res[n] for n in _names(tau_b_rows(3))])
    assert np.abs(tau - [eq.tau_b for eq in chain]).max() <= 1e-12
    assert np.ptp(tau, axis=0).min() > 1e-6  # every one of the six loads moves
    readings = np.column_stack([res[n] for n in _names(readings_q_b_rows(3))])
    assert np.abs(readings - np.vstack([Q_B[:1], Q_B[:-1]])).max() <= 1e-15
    tip = np.column_stack([res[f"tip_{c}_m"] for c in "xyz"])
    assert np.abs(tip - [eq.tip_position for eq in chain]).max() <= 1e-12
    if version == 3:
        assert res[SHAPE_ARRAY].shape == (T.size, SAMPLES, 3)
        assert np.abs(res[SHAPE_ARRAY] - [eq.backbone(SAMPLES) for eq in chain]).max() <= 1e-12
    else:
        assert np.abs(np.column_stack([res[f"shape_{c}_m[{SAMPLES - 1}]"] for c in "xyz"]) - tip).max() <= 1e-12


@pytest.mark.parametrize("version", [2, 3])
def test_the_estimator_fmu_fed_the_robot_fmus_readings_recovers_the_tip_force(fmus, version, tmp_path):
    """simulate_fmu chains: the robot FMU's base loads and readings_* outputs as the estimator FMU's
    inputs (its q_b the same signals) recover the robot's tip force to 1e-6 N, every row paired."""
    names = _names(q_b_rows(3)) + [f"tip_force_{c}_N" for c in "xyz"]
    loads = _names(tau_b_rows(3)) + _names(readings_q_b_rows(3))
    robot = _simulate(fmus, version, "robot", tmp_path, _signal(names, np.column_stack([Q_B, FORCE])),
                      {"frame": "spatial"}, loads)
    # the robot's row k + 1 answers its inputs of t_k: the estimator gets them with q_b(t_k) at t_k
    # (the last row, never stepped from, repeats the one before)
    paired = np.column_stack([np.vstack([Q_B[:-1], Q_B[-2:-1]])] + [np.append(robot[n][1:], robot[n][-1]) for n in loads])
    inputs = _names(q_b_rows(3)) + loads
    est = _simulate(fmus, version, "estimator", tmp_path, _signal(inputs, paired), {"frame": "spatial"},
                    [f"tip_force_{c}_N" for c in "xyz"] + ["converged", "readings_paired"])
    assert est["converged"].all() and est["readings_paired"].all()
    estimated = np.column_stack([est[f"tip_force_{c}_N"] for c in "xyz"])
    # estimator row k + 1 answers its inputs of t_k: the robot's loads under the force of t_k
    assert np.abs(estimated - np.vstack([FORCE[:1], FORCE[:-1]])).max() < 1e-6
    assert np.ptp(estimated, axis=0).min() > 1e-3


@pytest.mark.parametrize("version", [2, 3])
def test_the_contact_fmu_gives_forward_in_contact(fmus, version, tmp_path, three_tube):
    """The contact robot pressing 2 mm into a sphere on its unloaded tip: its readings (no noise)
    and contact force equal forward_in_contact on the same q_b, warm-started as the unit is."""
    from ctr_fmu.model.environment import SoftSphere
    from ctr_fmu.statics.contact import forward_in_contact

    tip = ctr_fmu.forward(three_tube, Q_B[0], np.zeros(3), frame="spatial").tip_position + np.array([0.0, 0.0, 0.023])
    sphere = SoftSphere(centre=tuple(tip), radius=0.025, coefficients=(25.0, 2500.0, 1e6))
    starts = {f"centre_{c}_m": float(x) for c, x in zip("xyz", tip)} | {"radius_m": 0.025, "a1_N_per_m1": 25.0,
                                                                         "a2_N_per_m2": 2500.0, "a3_N_per_m3": 1e6}
    res = _simulate(fmus, version, "contact", tmp_path, _signal(_names(q_b_rows(3)), Q_B), starts,
                    _names(tau_b_rows(3)) + [f"contact_force_{c}_N" for c in "xyz"] + ["converged"])
    assert res["converged"].all()
    eq = forward_in_contact(three_tube, Q_B[0], sphere)
    chain = [eq]
    for q in Q_B[:-1]:
        eq = forward_in_contact(three_tube, q, sphere, guess=eq)
        chain.append(eq)
    assert np.abs(np.column_stack([res[n] for n in _names(tau_b_rows(3))]) - [e.tau_b for e in chain]).max() <= 1e-12
    force = np.column_stack([res[f"contact_force_{c}_N"] for c in "xyz"])
    assert np.abs(force - [e.tip_force for e in chain]).max() <= 1e-12 and np.abs(force[:, 2]).max() > 1e-3


@pytest.mark.parametrize("version", [2, 3])
def test_an_fmu_refuses_a_robot_file_of_another_n(fmus, version, tmp_path):
    """The three-tube FMU given the two-tube robot file: an error line naming robot_file, then
    every step discarded."""
    run = _Run(fmus[version] / FILES["robot"], tmp_path)
    run.set("robot_file", str(MODELS / "table1.toml"))
    run.fmu.exitInitializationMode()
    statuses = [run.step(0.0), run.step(0.01)]
    run.close()
    errors = [m for status, m in run.lines if status == 3]
    assert statuses == [2, 2]
    assert len(errors) == 1 and "configuration failed: invalid robot_file" in errors[0]
    assert "a robot of 3 tubes" in errors[0] and "this file has 2" in errors[0]


# -- the master, the command line, the SSP wiring -------------------------------------------------
def _forces(run, unit):
    return np.column_stack([run[f"{unit}.tip_force_{c}_N"] for c in "xyz"])


def test_master_gauss_seidel_on_the_fmus_equals_the_components_and_recovers_the_force(fmus):
    """The three-tube palpation scenario (robot -> sphere -> robot, readings -> estimator) on the
    FMI 2 FMUs and on the in-process components: every logged signal equal; the estimator recovers
    the contact force to 1e-6 N, which is out of the plane and zero at both ends."""
    scenario = load_scenario(SCENARIO)
    assert scenario.n_tubes == 3 and scenario.algorithm == "gauss-seidel"
    python, fmu = (scenario_master(scenario, d).run(0.0, scenario.stop_time) for d in (None, fmus[2]))
    for run in (python, fmu):
        assert run.completed and not run.faults
    assert python.signals.keys() == fmu.signals.keys() and "estimator.tau_a3_Nm" in python.signals
    assert all(np.array_equal(python[n], fmu[n]) for n in python.signals)
    true, estimated = _forces(python, "robot"), _forces(python, "estimator")
    assert np.abs(estimated - true).max() < 1e-6
    assert 0.1 < np.linalg.norm(true, axis=1).max() < 1.0 and np.abs(true[:, 2]).max() > 0.01
    assert np.all(true[0] == 0) and np.all(true[-1] == 0)


def test_jacobi_flags_the_readings_of_another_q_b_and_the_readings_wiring_pairs_them(fmus):
    """Jacobi on the FMUs: fed the trajectory's q_b with the readings of the previous point, the rows
    whose estimate is off are flagged (readings_paired False); wired with readings_* as the
    estimator's q_b, every row is paired and the estimate is the robot's force of the row before."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), algorithm="jacobi")
    naive, paired = (scenario_master(scenario, fmus[2], wiring=w).run(0.0, scenario.stop_time)
                     for w in ("signals", "readings"))
    for run in (naive, paired):
        assert run.completed and not run.faults
    error = np.abs(_forces(naive, "estimator")[1:] - _forces(naive, "robot")[:-1]).max(axis=1)
    flagged = naive["estimator.readings_paired"][1:] == 0
    assert error.max() > 1e-4 and flagged.sum() > 50
    assert flagged[error > 1e-6].all() and (error[~flagged] < 1e-6).all()
    assert any("readings_D3_m" in text or "readings_a3_rad" in text for _, unit, status, text in naive.messages
               if unit == "estimator" and status == 1)
    assert (paired["estimator.readings_paired"] == 1).all()
    assert np.abs(_forces(paired, "estimator")[1:] - _forces(paired, "robot")[:-1]).max() < 1e-6


def test_cosim_command_runs_the_three_tube_scenario(tmp_path, capsys):
    assert ctr_fmu_main(["cosim", "--scenario", str(SCENARIO), "--out", str(tmp_path)]) == 0
    lines = (tmp_path / "palpate-three-tube.csv").read_text().splitlines()
    assert len(lines) == 102 and lines[0].startswith("time_s,robot.status,robot.D1_m,robot.D2_m,robot.D3_m,robot.a1_rad,")
    assert "robot.tau_a3_Nm" in lines[0] and "estimator.readings_a3_rad" in lines[0]
    out = capsys.readouterr().out
    error = float(out.split("max |estimated - true| ")[1].split(" N")[0])
    assert error < 1e-6 and "peak contact force 0.4" in out


def test_cosim_robot_option_needs_a_trajectory_of_its_tubes(tmp_path, capsys):
    """--robot replaces the scenario's robot; a trajectory not of its N tubes is refused naming the key."""
    assert ctr_fmu_main(["cosim", "--robot", str(ROBOT_FILE), "--out", str(tmp_path)]) == 2
    assert "scenario.trajectory.d3_mm" in capsys.readouterr().err
    assert ctr_fmu_main(["cosim", "--scenario", str(SCENARIO), "--robot", str(MODELS / "table1.toml"),
                         "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "scenario.trajectory.a3_deg" in err and "has 2 tubes" in err
    assert not list(tmp_path.iterdir())
    scenario = load_scenario(MODELS / "scenario-palpate.toml", MODELS / "table1-cubic.toml")
    assert scenario.robot_file == MODELS / "table1-cubic.toml" and scenario.n_tubes == 2


def test_the_ssp_wiring_follows_n(tmp_path):
    """The palpation system of the three-tube scenario: robot readings_* -> estimator q_b and
    readings_*, the 2N base loads, the six q_b inputs open; valid against the SSP schemas."""
    links = palpation_connections(3)
    assert ("robot", "readings_a3_rad", "estimator", "a3_rad") in links and ("robot", "tau_D3_N", "estimator",
                                                                             "tau_D3_N") in links
    assert len(links) == 3 + 3 + 6 * 3 and palpation_connections() == palpation_connections(2)
    scenario = load_scenario(SCENARIO)
    ssd = system_structure(scenario, {"robot": "resources/CtrRobot.fmu", "environment": "resources/CtrEnvironment.fmu",
                                      "estimator": "resources/CtrEstimator.fmu"}).decode()
    for name in _names(q_b_rows(3)):
        assert f'<ssd:Connector name="{name}" kind="input">' in ssd
    path = tmp_path / "three.ssp"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
    assert schema_errors(path) == []


@needs_libcosim
def test_libcosim_runs_the_three_tube_ssp_file_as_the_master_under_jacobi(tmp_path):
    """``ctr-fmu build-ssp`` on the three-tube scenario: a schema-valid archive whose system libcosim
    (Jacobi) runs to the outputs of ctr_fmu.cosim.Master on its FMUs (Jacobi, the readings wiring),
    within 1e-12, in contact and off the plane."""
    assert ctr_fmu_main(["build-ssp", "--scenario", str(SCENARIO), "-o", str(tmp_path)]) == 0
    ssp = tmp_path / "palpate-three-tube.ssp"
    assert schema_errors(ssp) == []
    done = subprocess.run([sys.executable, "-c", _LIBCOSIM, str(ssp), str(SCENARIO), str(tmp_path / "osp.npz")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    osp = np.load(tmp_path / "osp.npz")
    with zipfile.ZipFile(ssp) as z:
        for name in ("CtrRobot.fmu", "CtrEstimator.fmu"):
            (tmp_path / name).write_bytes(z.read(f"resources/{name}"))
    scenario = dataclasses.replace(load_scenario(SCENARIO), algorithm="jacobi")
    ours = scenario_master(scenario, tmp_path, wiring="readings").run(0.0, scenario.stop_time)
    assert ours.completed and not ours.faults
    compared = [n for n in osp.files if n != "time"]
    assert {"robot.tau_a3_Nm", "robot.readings_D3_m", "estimator.tip_force_z_N"} <= set(compared)
    for name in compared:
        np.testing.assert_allclose(osp[name], ours[name][1:], rtol=0, atol=1e-12, err_msg=name)
    assert np.abs(osp["estimator.tip_force_z_N"]).max() > 0.01
