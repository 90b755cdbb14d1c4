"""Co-simulation faults: the streamed run log, fault injection through the units' inputs, and
continuing from the last good state (components here; the FMU long run at the end)."""

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import MODELS

import ctr_fmu
from ctr_fmu.cosim import Component, CosimResult, EstimatorUnit, Injection, Master, RobotUnit
from ctr_fmu.cosim.components import DISCARD, OK
from ctr_fmu.cosim.runlog import RunLog, events_path, read_events, read_signals
from ctr_fmu.cosim.variables import Variable, VariableTable

ROBOT_FILE = MODELS / "table1.toml"
SAMPLES = 4
Q_B = ("D1_m", "D2_m", "a1_rad", "a2_rad")
TAU_B = ("tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm")


def q_b(t):
    """A base trajectory (m, rad): the inner tube retracts while both tubes turn."""
    return [0.04, 0.078 - 0.01 * t, 0.3 * t, -0.2 * t]


def tip_force(t):
    """The robot's tip force (N, local frame)."""
    return [0.1 * math.sin(5 * t), -0.05 + 0.1 * t, 0.03]


def robot_estimator(on_fault="continue", trajectory=q_b, estimator_fmu=None, faults=None):
    """Robot component -> estimator component (or ``estimator_fmu``) on ``trajectory``, both in the
    local frame, with ``faults`` ((unit, input) -> Injection) injected."""
    m = Master(0.01, on_fault=on_fault)
    m.add_component("robot", Component(RobotUnit(ROBOT_FILE, SAMPLES)))
    if estimator_fmu is None:
        m.add_component("estimator", Component(EstimatorUnit(ROBOT_FILE, SAMPLES)))
    else:
        m.add_fmu("estimator", estimator_fmu)
    for j, name in enumerate(Q_B):
        m.set_input("robot", name, lambda t, j=j: trajectory(t)[j])
        m.set_input("estimator", name, lambda t, j=j: trajectory(t)[j])
    for j, c in enumerate("xyz"):
        m.set_input("robot", f"tip_force_{c}_N", lambda t, j=j: tip_force(t)[j])
    m.connect("robot", "estimator")
    for (unit, name), injection in (faults or {}).items():
        m.inject(unit, name, injection)
    return m


def assert_same_signals(a: CosimResult, b: CosimResult):
    assert list(a.signals) == list(b.signals)
    assert np.array_equal(a.time, b.time)
    for name in a.signals:
        assert a[name].dtype.kind == b[name].dtype.kind, name
        assert np.array_equal(a[name], b[name], equal_nan=True), name


# -- the run log ---------------------------------------------------------------------------------
def test_streamed_log_reads_back_as_the_in_memory_result(tmp_path):
    """Every row, the statuses (ints), the injected NaN, the faults and the messages: the streamed
    files read back into the same CosimResult, and to_csv writes the same files."""
    m = robot_estimator()
    m.inject("estimator", "tau_D1_N", Injection(0.05, 0.07, value=math.nan))
    result = m.run(0.0, 0.1, log=tmp_path / "run.csv")
    assert result.completed and [f.time for f in result.faults] == pytest.approx([0.05, 0.06])
    back = CosimResult.read_csv(tmp_path / "run.csv")
    assert_same_signals(back, result)
    assert back.faults == result.faults and back.messages == result.messages and back.completed
    assert math.isnan(back["estimator.tau_D1_N"][6]) and back["estimator.status"].tolist()[5:9] == [0, 2, 2, 0]
    header = (tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "robot.status", "robot.D1_m"] and "estimator.tip_force_z_N" in header
    events = read_events(events_path(tmp_path / "run.csv"))
    assert events[0]["event"] == "start" and events[0]["step_s"] == 0.01
    (injected,) = events[0]["injections"]
    assert math.isnan(injected.pop("value"))  # written as JSON's NaN
    assert injected == {"input": "estimator.tau_D1_N", "start_s": 0.05, "stop_s": 0.07}
    assert events[-1] == {"event": "end", "completed": True, "time_s": pytest.approx(0.1), "rows": 11}
    assert [e["time_s"] for e in events if e["event"] == "fault"] == pytest.approx([0.05, 0.06])
    result.to_csv(tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_text() == (tmp_path / "run.csv").read_text()
    assert_same_signals(CosimResult.read_csv(tmp_path / "again.csv"), result)


def test_a_stopped_run_leaves_a_complete_log_up_to_the_fault(tmp_path):
    m = robot_estimator(on_fault="stop")
    m.inject("estimator", "D1_m", Injection(0.04, 0.05, value=0.25))
    result = m.run(0.0, 0.1, log=tmp_path / "run.csv")
    assert not result.completed and result.time[-1] == pytest.approx(0.04)
    back = CosimResult.read_csv(tmp_path / "run.csv")
    assert_same_signals(back, result)
    assert not back.completed and len(back.time) == 5
    (fault,) = back.faults
    assert (fault.time, fault.unit, fault.status, fault.action) == (pytest.approx(0.04), "estimator", DISCARD, "stopped")
    assert "invalid q_b[0] (D1) = 0.25: must be in [" in fault.reason
    assert read_events(events_path(tmp_path / "run.csv"))[-1]["completed"] is False


_KILLED = r"""
import os, signal, sys
sys.path.insert(0, sys.argv[2])
from test_cosim_faults import q_b, robot_estimator
def trajectory(t):  # kills the process when asked for t = 0.05 s
    if t > 0.045:
        os.kill(os.getpid(), signal.SIGKILL)
    return q_b(t)
robot_estimator(trajectory=trajectory).run(0.0, 0.1, log=sys.argv[1])
"""


def test_a_killed_run_leaves_every_completed_row_readable_and_can_be_resumed(tmp_path):
    """SIGKILL in the middle of a run (while the step from t = 0.05 s gathers its inputs): the CSV
    holds the rows 0 ... 0.05 s, equal to those of a run that went on, and no end event. Resumed
    from its last row, the run goes on as if never killed (to solver tolerance)."""
    path = tmp_path / "run.csv"
    done = subprocess.run([sys.executable, "-c", _KILLED, str(path), str(MODELS.parent / "tests")],
                          check=False, capture_output=True, text=True, timeout=120, cwd=MODELS.parent)
    assert done.returncode == -9, done.stderr
    killed = CosimResult.read_csv(path)
    assert not killed.completed and killed.time == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    full = robot_estimator().run(0.0, 0.1)
    for name in full.signals:
        assert np.array_equal(killed[name], full[name][:6]), name
    assert [e["event"] for e in read_events(events_path(path))] == ["start"]

    resumed = robot_estimator().resume(path, 0.1)
    assert resumed.completed and resumed.time == pytest.approx(full.time, abs=1e-12)
    assert [e["event"] for e in read_events(events_path(path)) if e["event"] != "message"] == ["start", "resume", "end"]
    for name in full.signals:
        assert np.array_equal(resumed[name][:6], killed[name]), name
        if not name.endswith("residual_norm"):  # a misfit near 0, not a physical value
            assert np.abs(resumed[name][6:] - full[name][6:]).max() < 1e-9, name
    with pytest.raises(ValueError, match="columns are not those of this master's units"):
        Master(0.01).resume(path, 0.2)


def test_resuming_after_discarded_steps_starts_from_each_units_last_good_row(tmp_path):
    """A run whose last two estimator steps were discarded (NaN readings), resumed without the
    fault: the estimator restarts from the inputs of its last good row, not the NaN ones, and the
    resumed rows equal those of a fault-free run."""
    path = tmp_path / "run.csv"
    m = robot_estimator()
    m.inject("estimator", "tau_a1_Nm", Injection(0.04, 0.06, value=math.nan))
    first = m.run(0.0, 0.06, log=path)
    assert first["estimator.status"].tolist() == [0, 0, 0, 0, 0, 2, 2]
    resumed = robot_estimator().resume(path, 0.1)
    full = robot_estimator().run(0.0, 0.1)
    assert resumed.completed and len(resumed.time) == 11 and len(resumed.faults) == 2
    for name in full.signals:
        if not name.endswith("residual_norm"):
            assert np.abs(resumed[name][7:] - full[name][7:]).max() < 1e-9, name
    with pytest.raises(ValueError, match="unit robot has no row of status OK"):
        path.write_text(path.read_text().splitlines()[0] + "\n")
        robot_estimator().resume(path, 0.1)


def test_reading_drops_a_partial_last_row_and_rejects_a_malformed_one(tmp_path):
    path = tmp_path / "run.csv"
    with RunLog(path, ["u.x_m", "u.status"]) as log:
        log.row(0.0, [1.5, 0])
        log.row(0.1, [math.inf, 2])
    with path.open("a") as f:
        f.write("0.2,3.")  # what a write cut short leaves
    time, signals, truncated = read_signals(path)
    assert truncated and time.tolist() == [0.0, 0.1]
    assert signals["u.x_m"].tolist() == [1.5, math.inf] and signals["u.status"].tolist() == [0, 2]
    assert signals["u.status"].dtype.kind == "i"
    with RunLog(path, ["u.x_m", "u.status"], append=True) as log:  # continuing cuts the partial row off
        log.row(0.2, [-2.0, 0])
    assert path.read_text().splitlines()[-2:] == ["0.1,inf,2", "0.2,-2.0,0"]
    with pytest.raises(ValueError, match="its header is not time_s and the 1 columns"):
        RunLog(path, ["u.x_m"], append=True)
    path.write_text("time_s,u.x_m\n0.0,1.0,2.0\n")
    with pytest.raises(ValueError, match="line 2: 3 fields, the header has 2"):
        read_signals(path)


# -- injection -----------------------------------------------------------------------------------
def test_injections_are_checked():
    with pytest.raises(ctr_fmu.InvalidInputError, match="injection.stop_s"):
        Injection(0.2, 0.1, value=1.0)
    with pytest.raises(ctr_fmu.InvalidInputError, match="exactly one"):
        Injection(0.0, 0.1, value=1.0, offset=2.0)
    with pytest.raises(ctr_fmu.InvalidInputError, match="injection.offset"):
        Injection(0.0, 0.1, offset=math.nan)
    m = robot_estimator()
    m.inject("estimator", "D1_m", Injection(0.1, 0.2, value=0.3))
    with pytest.raises(ctr_fmu.InvalidInputError, match=r"disjoint from \[0.1, 0.2\) s"):
        m.inject("estimator", "D1_m", Injection(0.15, 0.3, value=0.3))
    with pytest.raises(ValueError, match="no input 'tip_force_x_N'"):
        m.inject("estimator", "tip_force_x_N", Injection(0.0, 0.1, value=0.0))
    m.add_unit("labelled", SimpleNamespace(), VariableTable("labelled", (Variable("label", "String", "input", "a"),)))
    with pytest.raises(ValueError, match="only Real inputs"):
        m.inject("labelled", "label", Injection(0.0, 0.1, value=0.0))


def test_an_injected_input_nobody_drives_returns_to_its_start_value():
    """robot.tip_force_x_N is left at its start value 0 N: 0.5 N in [0.02, 0.04) s, then 0 again;
    an offset shifts the driven estimator.tau_a1_Nm by 1e-5 N m (from the initialisation on)."""
    m = Master(0.01)
    m.add_component("robot", Component(RobotUnit(ROBOT_FILE, SAMPLES)))
    for name, value in zip(Q_B, q_b(0.0)):
        m.set_input("robot", name, lambda t, v=value: v)
    m.add_component("estimator", Component(EstimatorUnit(ROBOT_FILE, SAMPLES)))
    m.connect("robot", "estimator", list(TAU_B))
    for name, value in zip(Q_B, q_b(0.0)):
        m.set_input("estimator", name, lambda t, v=value: v)
    m.inject("robot", "tip_force_x_N", Injection(0.02, 0.04, value=0.5))
    m.inject("estimator", "tau_a1_Nm", Injection(0.0, 0.02, offset=1e-5))
    r = m.run(0.0, 0.06)
    assert r["robot.tip_force_x_N"].tolist() == [0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0]
    shift = r["estimator.tau_a1_Nm"] - r["robot.tau_a1_Nm"]
    assert shift[:3] == pytest.approx([1e-5] * 3, abs=1e-15) and np.all(shift[3:] == 0)


def test_cosim_command_injects_a_faults_file_streams_the_log_and_resumes(tmp_path, capsys):
    """``ctr-fmu cosim --faults models/faults-palpate.toml`` stops at the first fault (t = 0.2 s)
    with its log written up to it; ``--resume --on-fault continue`` goes on from there through the
    file's other faults, each reported at its time, to the end of the scenario."""
    from ctr_fmu.cli.main import main

    faults = ["--faults", str(MODELS / "faults-palpate.toml"), "--out", str(tmp_path)]
    assert main(["cosim", *faults]) == 1
    stopped = CosimResult.read_csv(tmp_path / "palpate.csv")
    assert not stopped.completed and len(stopped.time) == 21
    assert [(round(f.time, 6), f.unit, f.action) for f in stopped.faults] == [(0.2, "estimator", "stopped")]
    assert main(["cosim", *faults, "--resume", "--on-fault", "continue"]) == 1
    run = CosimResult.read_csv(tmp_path / "palpate.csv")
    assert run.completed and len(run.time) == 101
    assert [(round(f.time, 6), f.unit) for f in run.faults] == [(0.2, "estimator"),  # the stopped part's
        (0.2, "estimator"), (0.21, "estimator"), (0.35, "estimator"), (0.45, "estimator"),
        (0.55, "estimator"), (0.56, "estimator"), (0.57, "estimator"), (0.8, "robot")]
    out = capsys.readouterr()
    assert "rows without a discarded step" in out.out and "fault: t = 0.55 s, unit estimator" in out.err
    assert main(["cosim", *faults, "--resume"]) == 2  # nothing left to run
    assert "invalid stop_time = 1.0: must be > 1.0 s, where the run in" in capsys.readouterr().err


@pytest.mark.parametrize("text, field", [
    ('[[fault]]\nunit = "robot"\ninput = "D1_m"\nstart_s = 0.1\nstop_s = 0.2\nvalue = "x"\n', "faults.fault[0].value"),
    ('[[fault]]\nunit = "robot"\ninput = "D1_m"\nstart_s = 0.1\nstop_s = 0.2\nvalue = 1.0\nwhen = 3\n',
     "faults.fault[0].when"),
    ('[[fault]]\nunit = "robot"\nstart_s = 0.1\nstop_s = 0.2\nvalue = 1.0\n', "faults.fault[0].input"),
    ('[[fault]]\nunit = "robot"\ninput = "D1_m"\nstart_s = 0.1\nvalue = 1.0\n', "faults.fault[0].stop_s"),
    ('[[fault]]\nunit = "robot"\ninput = "tau_D1_N"\nstart_s = 0.1\nstop_s = 0.2\nvalue = 1.0\n', "faults.fault[0]"),
    ('[[fault]]\nunit = "camera"\ninput = "D1_m"\nstart_s = 0.1\nstop_s = 0.2\nvalue = 1.0\n', "faults.fault[0]"),
])
def test_a_bad_faults_file_is_an_error_naming_the_field(tmp_path, text, field):
    from ctr_fmu.cli.cosim import load_faults, load_scenario, scenario_master

    path = tmp_path / "faults.toml"
    path.write_text(text)
    with pytest.raises(ctr_fmu.InvalidInputError) as err:
        scenario_master(load_scenario(MODELS / "scenario-palpate.toml"), faults=load_faults(path))
    assert err.value.field == field


# -- continuing from the last good state -----------------------------------------------------------
def _unit_run(unit, inputs):
    """Initialise ``unit`` on ``inputs[0]`` and step it through the rest: the statuses, outputs and
    log lines of every row."""
    statuses, outputs, logs = [], [], []
    outs = unit.table.vrs("output")
    for k, row in enumerate(inputs):
        for name, value in row.items():
            unit.set(unit.table.vr(name), value)
        statuses.append(unit.initialize() if k == 0 else unit.step(0.01 * (k - 1), 0.01))
        outputs.append([unit.get(vr) for vr in outs])
        logs.append(" ".join(m for _, m in unit.drain()))
    return statuses, outputs, logs


def _history(robot, n=8):
    """Unit inputs along the trajectory: (robot rows, estimator rows)."""
    robot_rows, estimator_rows = [], []
    for k in range(n):
        t = 0.01 * k
        eq = ctr_fmu.forward(robot, q_b(t), tip_force(t))
        robot_rows.append(dict(zip(Q_B, q_b(t))) | dict(zip(("tip_force_x_N", "tip_force_y_N", "tip_force_z_N"), tip_force(t))))
        estimator_rows.append(dict(zip(Q_B, q_b(t))) | dict(zip(TAU_B, eq.tau_b.tolist())))
    return robot_rows, estimator_rows


@pytest.mark.parametrize("unit, name, value, cause", [
    ("estimator", "tau_a2_Nm", math.nan, "input rejected: invalid tau_a2_Nm = nan"),
    ("estimator", "D1_m", 0.25, "input rejected: invalid q_b[0] (D1) = 0.25"),
    ("estimator", "D2_m", 0.03, "input rejected: invalid q_b[1] (D2) = 0.03"),
    ("estimator", "tau_a2_Nm", 0.05,  # an offset
     "estimation did not converge: readings inconsistent with the model: weighted misfit"),
    ("robot", "tip_force_x_N", math.nan, "input rejected: invalid tip_force_x_N = nan"),
    ("robot", "D1_m", 0.25, "input rejected: invalid q_b[0] (D1) = 0.25"),
    ("robot", "tip_force_z_N", 1e3, "forward solve did not converge: "),
])
def test_a_discarded_step_leaves_the_warm_start_state_untouched(robot, unit, name, value, cause):
    """A unit fed a faulty input at row 4 discards that step and then gives, bit for bit, the
    outputs of a unit that never saw row 4: the failed solve changed nothing it starts from."""
    rows = _history(robot)[unit == "estimator"]
    make = (lambda: EstimatorUnit(ROBOT_FILE, SAMPLES)) if unit == "estimator" else (lambda: RobotUnit(ROBOT_FILE, SAMPLES))
    faulty = [dict(r) for r in rows]
    if name == "tau_a2_Nm" and not math.isnan(value):
        faulty[4][name] += value  # a reading no tip force explains
    else:
        faulty[4][name] = value
    statuses, outputs, logs = _unit_run(make(), faulty)
    skipped = _unit_run(make(), rows[:4] + rows[5:])[1]
    assert statuses == [OK] * 4 + [DISCARD] + [OK] * 3
    assert f"doStep(t = 0.03 s, h = 0.01 s) discarded: {cause}" in logs[4]
    if "converge" in cause:  # a genuine solver failure, with the residual it reached
        assert "(reading misfit " in logs[4] if unit == "estimator" else "(residual " in logs[4]
        assert outputs[4][-1] > (6.0 if unit == "estimator" else 1e-6)  # residual_norm output
    assert outputs[:4] == skipped[:4] and outputs[5:] == skipped[4:]
    assert outputs[4][:-2] == outputs[3][:-2] and outputs[4][-2] is False  # last good outputs, marked stale


# -- a long run of the estimator FMU with injected faults ------------------------------------------------
@pytest.fixture(scope="module")
def estimator_fmu(tmp_path_factory):
    from ctr_fmu.cosim.fmu import build_fmu

    return build_fmu("estimator", ROBOT_FILE, tmp_path_factory.mktemp("fmu"), shape_samples=SAMPLES)


STOP_S = 2.5  # 250 communication steps
FAULTS = {  # input -> injection; the estimator's q_b and readings, and the robot's tip force
    ("estimator", "tau_D1_N"): Injection(0.50, 0.52, value=math.nan),  # a NaN reading for two steps
    ("estimator", "D1_m"): Injection(0.90, 0.91, value=0.25),  # beyond the outer tube's 0.2 m
    ("estimator", "D2_m"): Injection(1.20, 1.21, value=0.03),  # D2 < D1
    ("estimator", "tau_a2_Nm"): Injection(1.50, 1.53, offset=0.05),  # a reading no tip force explains
    ("robot", "tip_force_z_N"): Injection(1.80, 1.81, value=1e3),  # beyond what the forward solve reaches
}

_LONG_RUN = r"""
import json, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, sys.argv[3])
from test_cosim_faults import FAULTS, STOP_S, robot_estimator

fmu, out = sys.argv[1], Path(sys.argv[2])
master = lambda on_fault, faults: robot_estimator(on_fault, estimator_fmu=fmu, faults=faults)

def run(name, on_fault, faults):
    r = master(on_fault, faults).run(0.0, STOP_S, log=out / f"{name}.csv")
    np.savez(out / f"{name}.npz", time=r.time, **r.signals)
    return {"completed": r.completed, "faults": [[f.time, f.unit, f.call, f.status, f.reason, f.action] for f in r.faults]}

runs = {"reference": run("reference", "stop", {}), "continued": run("continued", "continue", FAULTS),
        "stopped": run("stopped", "stop", FAULTS)}
for suffix in (".csv", ".events.jsonl"):  # resume a copy of the stopped run without its faults
    (out / f"resumed{suffix}").write_bytes((out / f"stopped{suffix}").read_bytes())
master("stop", {}).resume(out / "resumed.csv", STOP_S)
print(json.dumps(runs))
"""


def _in_memory(path):
    with np.load(path) as saved:
        return {name: saved[name] for name in saved.files}


def test_long_fmu_run_reports_every_injected_fault_and_resumes_from_the_last_good_state(estimator_fmu, tmp_path):
    """250 steps of the estimator FMU fed by the robot component, with NaN, out-of-range and
    solver-failure faults injected: every fault reported (time, unit, cause); the streamed CSV
    equals the in-memory log; outside the faulty rows the outputs equal a fault-free run; with
    on_fault="stop" the log ends at the first fault. In a child process (a crash fails the test)."""
    done = subprocess.run([sys.executable, "-c", _LONG_RUN, str(estimator_fmu), str(tmp_path), str(MODELS.parent / "tests")],
                          check=False, capture_output=True, text=True, timeout=300, cwd=MODELS.parent)
    assert done.returncode == 0, done.stderr
    runs = json.loads(done.stdout.splitlines()[-1])
    assert runs["reference"] == {"completed": True, "faults": []}

    continued = runs["continued"]
    assert continued["completed"]
    reported = [(round(t, 6), unit) for t, unit, *_ in continued["faults"]]
    assert reported == [(0.5, "estimator"), (0.51, "estimator"), (0.9, "estimator"), (1.2, "estimator"),
                        (1.5, "estimator"), (1.51, "estimator"), (1.52, "estimator"), (1.8, "robot")]
    causes = [reason for *_, reason, _ in continued["faults"]]
    assert all("input rejected: invalid tau_D1_N = nan: must be finite" in c for c in causes[:2])
    assert "invalid q_b[0] (D1) = 0.25: must be in [" in causes[2] and "0.2) m" in causes[2]
    assert "invalid q_b[1] (D2) = 0.03: must be >= D1 + " in causes[3]
    assert all("estimation did not converge: readings inconsistent with the model: weighted misfit" in c
               and "(reading misfit " in c for c in causes[4:7])
    assert "forward solve did not converge: " in causes[7] and "(residual " in causes[7]
    for t, unit, call, status, reason, action in continued["faults"]:
        assert call == "fmi2DoStep" and status == DISCARD and action.startswith("continued")
        assert f"doStep(t = {t:.9g} s, h = 0.01 s) discarded" in reason

    reference = _in_memory(tmp_path / "reference.npz")
    result = _in_memory(tmp_path / "continued.npz")
    streamed = CosimResult.read_csv(tmp_path / "continued.csv")
    assert streamed.completed and len(streamed.time) == 251 and list(streamed.signals) == list(result)[1:]
    assert all(np.array_equal(streamed[n], result[n], equal_nan=True) for n in streamed.signals)
    assert [(round(f.time, 6), f.unit) for f in streamed.faults] == reported

    faulty_rows = np.flatnonzero(result["estimator.status"] + result["robot.status"])
    assert (np.round(result["time"][faulty_rows] - 0.01, 6).tolist()
            == [t for t, _ in reported])  # the row after each faulty step
    outputs = [n for n in result if n.startswith("estimator.") and n.split(".")[1][:3] in ("tip", "sha")]
    good = np.setdiff1d(np.arange(251), faulty_rows)
    held = faulty_rows[result["estimator.status"][faulty_rows] != 0]  # the estimator's own discarded steps
    for name in outputs:
        assert np.abs(result[name][good] - reference[name][good]).max() < 1e-8, name
        assert np.array_equal(result[name][held], result[name][held - 1]), name  # held at the last good state
    assert np.all(result["estimator.residual_norm"][faulty_rows[4:7]] > 6.0)

    stopped = CosimResult.read_csv(tmp_path / "stopped.csv")
    assert not stopped.completed and len(stopped.time) == 51 and stopped.time[-1] == pytest.approx(0.5)
    assert [(round(f.time, 6), f.unit, f.action) for f in stopped.faults] == [(0.5, "estimator", "stopped")]
    assert all(np.array_equal(stopped[n], reference[n][:51]) for n in stopped.signals)

    resumed = CosimResult.read_csv(tmp_path / "resumed.csv")  # the stopped run continued from t = 0.5 s
    assert resumed.completed and np.allclose(resumed.time, reference["time"], rtol=0, atol=1e-12)
    assert [(round(f.time, 6), f.unit) for f in resumed.faults] == [(0.5, "estimator")]  # the one that stopped it
    assert [e["event"] for e in read_events(events_path(tmp_path / "resumed.csv")) if e["event"] != "message"] == [
        "start", "fault", "end", "resume", "end"]
    for name in stopped.signals:
        assert np.array_equal(resumed[name][:51], stopped[name]), name
        if not name.endswith("residual_norm"):  # a misfit near 0 (1e-7 reading_std), not a physical value
            # the resumed estimator's warm path starts afresh at 0.5 s: both runs are within their
            # convergence accuracy of the applied force (up to 6-7e-9 N, from opposite sides at 0.97 s)
            assert np.abs(resumed[name][51:] - reference[name][51:]).max() < 2e-8, name
