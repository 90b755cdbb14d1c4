"""The FMUs: built by the command line, valid for fmpy, simulated by fmpy.simulate_fmu and by the
master, numerically identical to the in-process components, and failing cleanly."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import FMU_FILES as FILES
from conftest import FMU_SHAPE_SAMPLES, MODELS, ctr_fmu_main
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

import ctr_fmu
from ctr_fmu.cli.cosim import load_scenario, scenario_master
from ctr_fmu.cosim import Component, EstimatorUnit
from ctr_fmu.cosim.variables import contact_robot_table, environment_table, estimator_table, robot_table

ROBOT_FILE = MODELS / "table1.toml"
SCENARIO = MODELS / "scenario-palpate.toml"
SAMPLES = FMU_SHAPE_SAMPLES  # the scenario's
TABLES = {"estimator": estimator_table, "robot": robot_table,
          "contact": lambda shape_samples: contact_robot_table("table1.toml", (0.0,) * 3, 1.0, (0.0,) * 3),
          "environment": lambda shape_samples: environment_table((0.0,) * 3, 1.0, (0.0,) * 3)}


@pytest.mark.parametrize("unit", FILES)
def test_fmpy_validate_finds_no_problems(fmu_dir, unit):
    assert validate_fmu(str(fmu_dir / FILES[unit])) == []


@pytest.mark.parametrize("unit", FILES)
def test_model_description_is_the_variable_table(fmu_dir, unit):
    md = read_model_description(str(fmu_dir / FILES[unit]), validate_model_structure=True)
    table = TABLES[unit](shape_samples=SAMPLES)
    described = [(v.name, v.valueReference, v.type, v.causality, v.variability, v.unit or "") for v in md.modelVariables]
    assert described == [(v.name, vr, v.type, v.causality, v.variability, v.unit) for vr, v in enumerate(table)]
    assert [u.variable.name for u in md.initialUnknowns] == list(table.names("output"))


def test_simulate_fmu_runs_the_estimator_and_equals_the_component(fmu_dir, tmp_path, robot):
    """fmpy.simulate_fmu with an input signal: the estimates recover the applied force, and the
    in-process component fed the same inputs gives the same numbers (difference 0)."""
    h, t = 0.01, np.linspace(0.0, 0.3, 31)
    q_b = np.column_stack([0.04 + 0 * t, 0.078 - 0.02 * t, 0.2 * t, -0.1 * t])
    force = np.column_stack([0.2 * np.sin(8 * t), -0.1 + 0.3 * t, 0.05 * np.cos(5 * t)])
    eq, taus = None, []
    for q, F in zip(q_b, force):
        eq = ctr_fmu.forward(robot, q, F, frame="spatial", guess=eq)
        taus.append(eq.tau_b)
    inputs = estimator_table(shape_samples=SAMPLES).names("input")[:8]  # q_b and the readings (readings_* unset)
    signal = np.zeros(t.size, dtype=[("time", float)] + [(n, float) for n in inputs])
    signal["time"] = t
    for j, name in enumerate(inputs):
        signal[name] = q_b[:, j] if j < 4 else np.array(taus)[:, j - 4]
    outputs = estimator_table(shape_samples=SAMPLES).names("output")
    unzipped = extract(str(fmu_dir / FILES["estimator"]), unzipdir=tmp_path / "estimator")
    res = simulate_fmu(unzipped, start_time=0.0, stop_time=0.3, output_interval=h, input=signal,
                       start_values={"frame": "spatial"}, output=list(inputs + outputs))
    assert res["converged"].all()
    # row k + 1 holds the outputs of the step from t_k, with the inputs applied at t_k
    assert np.abs(np.column_stack([res[f"tip_force_{c}_N"] for c in "xyz"])[1:] - force[:-1]).max() < 1e-6

    c = Component(EstimatorUnit(ROBOT_FILE, shape_samples=SAMPLES), "estimator")
    c.instantiate()
    c.setupExperiment(startTime=0.0, stopTime=0.3)
    c.setString([c.variables.vr("frame")], ["spatial"])
    c.enterInitializationMode()
    in_vr, out_vr = [c.variables.vr(n) for n in inputs], list(c.variables.vrs("output", "Real"))
    conv_vr = [c.variables.vr("converged")]
    for k, row in enumerate(res):
        c.setReal(in_vr, [row[n] for n in inputs])
        if k == 0:
            c.exitInitializationMode()
        else:
            c.doStep(res["time"][k - 1], h)
        assert c.getReal(out_vr) == [row[n] for n in outputs if n not in ("converged", "readings_paired")]
        assert c.getBoolean(conv_vr) == [int(row["converged"])]
    c.terminate()
    c.freeInstance()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_master_gives_identical_outputs_for_fmus_and_components(fmu_dir, algorithm):
    """The palpation scenario run on the FMUs and on the Python components: every logged signal
    equal (difference 0); with Gauss-Seidel the estimator recovers the contact force to 1e-6 N."""
    scenario = load_scenario(SCENARIO)
    scenario = dataclasses.replace(scenario, algorithm=algorithm)
    runs = [scenario_master(scenario, fmu).run(0.0, scenario.stop_time) for fmu in (None, fmu_dir)]
    for r in runs:
        assert r.completed and not r.faults
    python, fmu = runs
    assert python.signals.keys() == fmu.signals.keys()
    assert all(np.array_equal(python[n], fmu[n]) for n in python.signals)
    true = np.column_stack([python[f"robot.tip_force_{c}_N"] for c in "xyz"])
    estimated = np.column_stack([python[f"estimator.tip_force_{c}_N"] for c in "xyz"])
    if algorithm == "gauss-seidel":
        assert np.abs(estimated - true).max() < 1e-6
        assert 0.1 < np.linalg.norm(true, axis=1).max() < 1.0  # a modest contact force
        assert np.abs(true[:, 2]).max() > 0.01  # the rotation turns it out of the plane
        assert np.all(true[0] == 0) and np.all(true[-1] == 0)  # out of contact at both ends


_FAULT_SCRIPT = r"""
import json, math, sys
from pathlib import Path
from ctr_fmu.cosim import Master

fmu_dir = Path(sys.argv[1])
Q_B = {"D1_m": 0.04, "D2_m": 0.075, "a1_rad": 0.1, "a2_rad": -0.1}

def run(on_fault, frame, robot_signals, method="lm"):
    m = Master(0.01, on_fault=on_fault)
    m.add_fmu("robot", fmu_dir / "CtrRobot.fmu", {"frame": frame})
    m.add_fmu("estimator", fmu_dir / "CtrEstimator.fmu", {"frame": frame, "method": method})
    for name, value in Q_B.items():
        m.set_input("robot", name, robot_signals.get(name, lambda t, v=value: v))
        m.set_input("estimator", name, lambda t, v=value: v)
    for c in "xyz":
        m.set_input("robot", f"tip_force_{c}_N", robot_signals.get(f"tip_force_{c}_N", lambda t: 0.05))
    m.connect("robot", "estimator")
    r = m.run(0.0, 0.1)
    return {"completed": r.completed, "last_time": float(r.time[-1]) if len(r.time) else None,
            "faults": [[f.time, f.unit, f.call, f.status, f.reason, f.action] for f in r.faults],
            "robot_status": r["robot.status"].tolist() if len(r.time) else None,
            "estimator_status": r["estimator.status"].tolist() if len(r.time) else None,
            "warnings": [text for _, unit, status, text in r.messages if status == 1]}

at = lambda t0, bad, good: (lambda t: bad if abs(t - t0) < 1e-9 else good)
print(json.dumps({
    "nan": run("continue", "spatial", {"tip_force_x_N": at(0.05, math.nan, 0.05)}),
    "out_of_range": run("stop", "spatial", {"D1_m": lambda t: 0.25 if t > 0.045 else 0.04}),
    "diverging": run("continue", "local", {"tip_force_z_N": at(0.05, 50.0, 0.05)}),
    "bad_parameter": run("continue", "spatial", {}, method="newton"),
}))
"""


def test_faults_are_reported_with_time_and_cause_and_the_process_exits_cleanly(fmu_dir):
    """NaN, out-of-range and diverging (a follower load past a limit point) inputs to the robot
    FMU and a bad estimator parameter, run in a child process so that a crash would fail the test."""
    done = subprocess.run([sys.executable, "-c", _FAULT_SCRIPT, str(fmu_dir)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    runs = json.loads(done.stdout)

    nan = runs["nan"]
    assert nan["completed"] and len(nan["faults"]) == 1
    t, unit, call, status, reason, action = nan["faults"][0]
    assert (t, unit, call, status) == (pytest.approx(0.05), "robot", "fmi2DoStep", 2)
    assert "input rejected: invalid tip_force_x_N = nan: must be finite" in reason
    assert action == "continued with the unit's outputs held at its last good state"
    assert nan["robot_status"][6] == 2 and set(nan["robot_status"][:6] + nan["robot_status"][7:]) == {0}
    assert set(nan["estimator_status"]) == {0}  # it went on from the robot's held (last good) readings
    assert any("tip_force_x_N = nan rejected: must be finite" in w for w in nan["warnings"])  # flagged at setReal

    stop = runs["out_of_range"]
    assert not stop["completed"] and stop["last_time"] == pytest.approx(0.05)
    t, unit, call, status, reason, action = stop["faults"][0]
    assert (t, unit, status, action) == (pytest.approx(0.05), "robot", 2, "stopped")
    assert "input rejected: invalid q_b[0] (D1) = 0.25: must be in [" in reason and "0.2) m" in reason

    diverging = runs["diverging"]
    assert diverging["completed"] and len(diverging["faults"]) == 1
    t, unit, call, status, reason, action = diverging["faults"][0]
    assert (t, unit, status) == (pytest.approx(0.05), "robot", 2)
    assert "forward solve did not converge: " in reason and "(residual " in reason
    assert "%%" not in reason  # the FMU's printf escape is undone by the master

    bad = runs["bad_parameter"]  # pythonfmu cannot return fmi2Error: the master reads the error log line
    assert not bad["completed"] and bad["last_time"] is None
    t, unit, call, status, reason, action = bad["faults"][0]
    assert (t, unit, call, status, action) == (0.0, "estimator", "fmi2ExitInitializationMode", 3, "stopped")
    assert "configuration failed: invalid method = 'newton': must be one of ('lm', 'summed')" in reason


def test_cosim_command_writes_the_signals_and_the_force_plot(tmp_path, capsys):
    assert ctr_fmu_main(["cosim", "--scenario", str(SCENARIO), "--out", str(tmp_path)]) == 0
    header = (tmp_path / "palpate.csv").read_text().splitlines()
    assert len(header) == 102 and header[0].startswith("time_s,robot.status,robot.D1_m,")
    assert "estimator.tip_force_z_N" in header[0] and "environment.penetration_m" in header[0]
    assert (tmp_path / "palpate.png").stat().st_size > 10_000
    assert "max |estimated - true|" in capsys.readouterr().out


def test_builds_of_one_compiled_copy_wait_for_each_other(monkeypatch, tmp_path, fmu_dir):
    """``build_fmu`` starts its compiling child only while it holds the copy's lock: a build
    started while another process holds it waits, and its child starts after the release."""
    import threading
    import time
    from pathlib import Path

    from ctr_fmu.cosim import fmubuild

    started = []
    run = fmubuild.subprocess.run
    monkeypatch.setattr(fmubuild.subprocess, "run", lambda *a, **k: started.append(time.monotonic()) or run(*a, **k))
    source = Path(fmubuild.__file__).resolve().parents[1]
    package = fmubuild.package_name(source)
    root = fmubuild.compiled_copy(source, package)
    errors = []

    def build():
        try:
            fmubuild.build_fmu("environment", MODELS / "table1.toml", tmp_path)
        except Exception as exc:  # reported below, in the test's thread
            errors.append(exc)

    with fmubuild.copy_lock(root, package):
        worker = threading.Thread(target=build)
        worker.start()
        time.sleep(2.0)  # far longer than the build's steps before its child (staging a few files)
        assert started == [] and worker.is_alive()
        released = time.monotonic()
    worker.join(timeout=600)
    assert not errors, errors
    assert started and started[0] >= released
    assert (tmp_path / "CtrEnvironment.fmu").is_file()
