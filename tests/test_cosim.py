"""The FMUs: built by the command line, valid for fmpy, simulated by fmpy.simulate_fmu and by the
master, numerically identical to the in-process components, and failing cleanly."""

import argparse
import dataclasses
import importlib
import json
import subprocess
import sys
import time
from functools import partial

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

import ctr_fmu
from ctr_fmu.cosim import Component, EstimatorUnit
from ctr_fmu.cosim.cli import add_parsers, load_scenario, scenario_master
from ctr_fmu.cosim.master import getter, setter
from ctr_fmu.cosim.variables import estimator_table, robot_table

from conftest import MODELS

ROBOT_FILE = MODELS / "table1.toml"
SCENARIO = MODELS / "scenario-palpate.toml"
SAMPLES = 20  # the scenario's
FILES = {"estimator": "CtrEstimator.fmu", "robot": "CtrRobot.fmu"}
TABLES = {"estimator": estimator_table, "robot": robot_table}


def ctr_fmu_main(argv):
    """``ctr-fmu`` with the co-simulation subcommands (what ctr_fmu/cli.py registers)."""
    parser = argparse.ArgumentParser(prog="ctr-fmu")
    add_parsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Both FMUs, built once per session with ``ctr-fmu build-fmu``."""
    d = tmp_path_factory.mktemp("fmus")
    for unit in FILES:
        assert ctr_fmu_main(["build-fmu", "--unit", unit, "--robot", str(ROBOT_FILE), "-o", str(d),
                             "--shape-samples", str(SAMPLES)]) == 0
    return d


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
    inputs = estimator_table(shape_samples=SAMPLES).names("input")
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
    in_vr, out_vr = list(c.variables.vrs("input")), list(c.variables.vrs("output", "Real"))
    conv_vr = [c.variables.vr("converged")]
    for k, row in enumerate(res):
        c.setReal(in_vr, [row[n] for n in inputs])
        if k == 0:
            c.exitInitializationMode()
        else:
            c.doStep(res["time"][k - 1], h)
        assert c.getReal(out_vr) == [row[n] for n in outputs if n != "converged"]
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
    assert "forward solve did not converge: load ramping stalled" in reason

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


def per_step_costs(fmu_path, unzip_dir, steps: int = 200) -> dict:
    """Median wall time (s) of one warm estimator step, interleaved step by step on the same inputs:
    ``component``, ``fmu`` (fmpy's FMU2Slave list API) and ``fmu_master_io`` (the master's reads,
    through preallocated arrays): setReal of the 8 inputs, doStep, getReal of every Real output,
    getBoolean of ``converged``; next to ``direct`` and ``direct_fmu_code``, the library calls the
    unit makes (tracker step and backbone samples) with the same copy of the model code (the
    installed ctr_fmu, the FMU's shipped package), so that each difference is the FMI layer alone."""
    robot = ctr_fmu.load_robot(ROBOT_FILE)
    md = read_model_description(str(fmu_path))
    model = md.coSimulation.modelIdentifier
    samples = int({v.name: v for v in md.modelVariables}["shape_samples"].start)
    rows, eq = [], None
    for k in range(steps + 1):
        q = [0.04, 0.078 - 1e-5 * k, 0.002 * k, -0.001 * k]
        eq = ctr_fmu.forward(robot, q, [0.1 + 1e-3 * k, -0.2, 0.05], guess=eq)
        rows.append(q + eq.tau_b.tolist())
    unzipped = extract(str(fmu_path), unzipdir=unzip_dir)
    fmus = [FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=model, instanceName=f"estimator{i}")
            for i in range(2)]
    component = Component(EstimatorUnit(ROBOT_FILE, shape_samples=samples), "estimator")
    table = component.variables
    in_vr, out_vr, conv_vr = list(table.vrs("input")), list(table.vrs("output", "Real")), [table.vr("converged")]
    for slave in fmus + [component]:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal(in_vr, rows[0])
        slave.exitInitializationMode()
    # the FMU's copy of the model, as its script imported it into this process
    shipped = importlib.import_module(getattr(sys.modules[model], model).__mro__[1].__module__.split(".")[0])
    trackers = {"direct": ctr_fmu.EstimatorTracker(robot),
                "direct_fmu_code": shipped.EstimatorTracker(shipped.load_robot(ROBOT_FILE))}
    for tracker in trackers.values():
        tracker.step(rows[0][:4], rows[0][4:])
    def io(slave, master_io):
        """(set inputs, get Real outputs, get converged): fmpy's list API or the master's."""
        if not master_io:
            return (partial(slave.setReal, in_vr), partial(slave.getReal, out_vr), partial(slave.getBoolean, conv_vr))
        return setter(slave, "Real", in_vr), getter(slave, "Real", out_vr), getter(slave, "Boolean", conv_vr)

    paths = (("direct", None, trackers["direct"]), ("component", component, io(component, False)),
             ("direct_fmu_code", None, trackers["direct_fmu_code"]), ("fmu", fmus[0], io(fmus[0], False)),
             ("fmu_master_io", fmus[1], io(fmus[1], True)))
    times = {name: [] for name, _, _ in paths}
    for k, row in enumerate(rows[1:]):
        for name, slave, how in paths:
            t0 = time.perf_counter()
            if slave is None:
                how.step(row[:4], row[4:]).equilibrium.backbone(samples)
            else:
                set_inputs, get_outputs, get_converged = how
                set_inputs(row)
                slave.doStep(k * 0.01, 0.01)
                get_outputs()
                get_converged()
            times[name].append(time.perf_counter() - t0)
    for slave in fmus + [component]:
        slave.terminate()
        slave.freeInstance()
    return {name: float(np.median(v)) for name, v in times.items()}


def test_fmi_layer_adds_under_ten_percent_to_a_warm_estimation_step(fmu_dir, tmp_path):
    costs = per_step_costs(fmu_dir / FILES["estimator"], tmp_path / "estimator")
    print("median per-step cost: " + ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in costs.items()))
    assert costs["fmu_master_io"] - costs["direct_fmu_code"] < 0.1 * costs["direct_fmu_code"]
    assert costs["component"] - costs["direct"] < 0.1 * costs["direct"]


if __name__ == "__main__":  # OMP_NUM_THREADS=1 python tests/test_cosim.py [steps [shape samples]]
    import tempfile
    from pathlib import Path

    from ctr_fmu.cosim.fmu import build_fmu

    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    samples = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu("estimator", ROBOT_FILE, tmp, shape_samples=samples)
        costs = per_step_costs(path, Path(tmp) / "unzipped", steps)
    print(f"estimator, {samples} shape samples, median of {steps} warm steps:")
    for name, base in (("direct", None), ("component", "direct"), ("direct_fmu_code", None),
                       ("fmu", "direct_fmu_code"), ("fmu_master_io", "direct_fmu_code")):
        value = costs[name]
        extra = "" if base is None else (f"  FMI layer +{(value - costs[base]) * 1e6:.0f} us "
                                         f"= +{100 * (value - costs[base]) / costs[base]:.1f} % over {base}")
        print(f"  {name:<16} {value * 1e3:8.3f} ms{extra}")
