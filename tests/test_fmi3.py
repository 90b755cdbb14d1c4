"""The FMI 3.0 units (``ctr-fmu build-fmu --fmi-version 3``, pythonfmu3): valid for fmpy, simulated
by fmpy.simulate_fmu with the shape as one Float64 array, equal to the FMI 2.0 units under the same
inputs, failing as they fail, and as self-contained as they are."""

import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from conftest import FMU_FILES as FILES
from conftest import FMU_SHAPE_SAMPLES as SAMPLES
from conftest import MODELS, ctr_fmu_main
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from test_cosim_toolchains import _check_runs, _run_fmus

import ctr_fmu
from ctr_fmu.cli.main import build_parser
from ctr_fmu.cosim.fmu3 import SHAPE_ARRAY, fmi3_layout
from ctr_fmu.cosim.fmubuild import SLAVE_CLASSES
from ctr_fmu.cosim.variables import contact_robot_table, environment_table, estimator_table, robot_table

TABLES = {"estimator": lambda: estimator_table(shape_samples=SAMPLES), "robot": lambda: robot_table(shape_samples=SAMPLES),
          "contact": lambda: contact_robot_table("table1.toml", (0.0,) * 3, 1.0, (0.0,) * 3),
          "environment": lambda: environment_table((0.0,) * 3, 1.0, (0.0,) * 3)}
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
H, STOP = 0.01, 0.1  # s: the communication step and the end of the runs
T = np.linspace(0.0, STOP, 11)


def test_build_fmu_defaults_to_fmi2_and_takes_3():
    parser = build_parser()
    assert parser.parse_args(["build-fmu", "--unit", "robot"]).fmi_version == 2
    assert parser.parse_args(["build-fmu", "--unit", "robot", "--fmi-version", "3"]).fmi_version == 3
    with pytest.raises(SystemExit):
        parser.parse_args(["build-fmu", "--unit", "robot", "--fmi-version", "1"])


def test_both_faces_define_every_slave_class():
    from ctr_fmu.cosim import fmu, fmu3

    for name in SLAVE_CLASSES.values():
        assert issubclass(getattr(fmu3, name), fmu3.UnitSlave) and issubclass(getattr(fmu, name), fmu.UnitSlave)


@pytest.mark.parametrize("unit", FILES)
def test_fmpy_validate_finds_no_problems(fmu3_dir, unit):
    assert validate_fmu(str(fmu3_dir / FILES[unit])) == []


@pytest.mark.parametrize("unit", FILES)
def test_model_description_is_the_fmi2_table_with_time_and_the_shape_array(fmu3_dir, fmu_dir, unit):
    """FMI 3.0; ``time`` first; every FMI 2 scalar with its name, unit, causality and variability
    (types renamed), but the 3 x 20 shape scalars, which are the one (20, 3) array ``shape_m``."""
    md3 = read_model_description(str(fmu3_dir / FILES[unit]), validate_model_structure=True)
    md2 = read_model_description(str(fmu_dir / FILES[unit]), validate_model_structure=True)
    assert md3.fmiVersion == "3.0" and md2.fmiVersion == "2.0"
    capabilities = ("modelIdentifier", "canHandleVariableCommunicationStepSize", "needsExecutionTool",
                    "canBeInstantiatedOnlyOncePerProcess", "canGetAndSetFMUstate")
    assert [getattr(md3.coSimulation, a) for a in capabilities] == [getattr(md2.coSimulation, a) for a in capabilities]
    assert md3.description == md2.description and md3.author == md2.author == "ctr-fmu"
    v3 = md3.modelVariables
    assert (v3[0].name, v3[0].causality, v3[0].type, v3[0].unit, v3[0].valueReference) == ("time", "independent", "Float64",
                                                                                            "s", 0)
    shape = [v for v in md2.modelVariables if v.name.startswith("shape_") and v.name != "shape_samples"]
    scalars2 = [(v.name, FMI3_TYPES[v.type], v.causality, v.variability, v.unit, v.start)
                for v in md2.modelVariables if v not in shape]
    scalars3 = [(v.name, v.type, v.causality, v.variability, v.unit, v.start) for v in v3[1:] if v.name != SHAPE_ARRAY]
    assert scalars3 == scalars2
    assert [v.valueReference for v in v3] == list(range(len(v3)))
    arrays = [v for v in v3 if v.dimensions]
    if unit in ("robot", "estimator"):
        assert len(shape) == 3 * SAMPLES
        (array,) = arrays
        assert (array.name, array.type, array.causality, array.unit) == (SHAPE_ARRAY, "Float64", "output", "m")
        assert [int(d.start) for d in array.dimensions] == [SAMPLES, 3]
        # at the place of the first shape scalar
        names2 = [v.name for v in md2.modelVariables]
        assert [v.name for v in v3].index(SHAPE_ARRAY) == names2.index("shape_x_m[0]") + 1
    else:
        assert not shape and not arrays
    outputs = [v.name for v in v3 if v.causality == "output"]
    assert [u.variable.name for u in md3.initialUnknowns] == [u.variable.name for u in md3.outputs] == outputs
    assert {u.name for u in md3.unitDefinitions} == {v.unit for v in v3 if v.unit}


def test_layout_maps_the_array_to_the_fmi2_scalars_row_major():
    table = TABLES["robot"]()
    layout = dict(fmi3_layout(table))
    elements = layout[SHAPE_ARRAY]
    assert len(elements) == 3 * SAMPLES and len(set(elements)) == 3 * SAMPLES
    assert [table[e].name for e in elements[:4]] == ["shape_x_m[0]", "shape_y_m[0]", "shape_z_m[0]", "shape_x_m[1]"]
    assert layout["time"] == () and layout["tip_x_m"] == (table.vr("tip_x_m"),)
    assert len(layout) == len(table) - 3 * SAMPLES + 2


def _inputs(unit, robot):
    """(input signal, start values) of a 0.1 s run of ``unit``: loaded, time-varying, non-planar."""
    q_b = np.column_stack([0.04 + 0 * T, 0.078 - 0.02 * T, 0.2 * T, -0.1 * T])
    force = np.column_stack([0.2 * np.sin(8 * T), -0.1 + 0.3 * T, 0.05 * np.cos(5 * T)])
    names = TABLES[unit]().names("input")
    if unit == "robot":
        columns, starts = np.column_stack([q_b, force]), {"frame": "spatial"}
    elif unit == "estimator":
        eq, taus = None, []
        for q, F in zip(q_b, force):
            eq = ctr_fmu.forward(robot, q, F, frame="spatial", guess=eq)
            taus.append(eq.tau_b)
        columns, starts, names = np.column_stack([q_b, taus]), {"frame": "spatial"}, names[:8]
    elif unit == "contact":  # the sphere placed 2 mm into the unloaded tip's way, as in the build's check
        tip = ctr_fmu.forward(robot, q_b[0], np.zeros(3), frame="spatial").tip_position + np.array([0.0, 0.0, 0.023])
        columns = q_b
        starts = {f"centre_{c}_m": float(x) for c, x in zip("xyz", tip)} | {"radius_m": 0.025, "a1_N_per_m1": 25.0,
                                                                             "a2_N_per_m2": 2500.0, "a3_N_per_m3": 1e6}
    else:
        columns = np.column_stack([0.1 + 0 * T, 0.15 + 0 * T, 0.02 + 0.04 * T])
        starts = {"centre_x_m": 0.1, "centre_y_m": 0.15, "a1_N_per_m1": 25.0, "a2_N_per_m2": 2500.0}
    signal = np.zeros(T.size, dtype=[("time", float)] + [(n, float) for n in names])
    signal["time"] = T
    for j, name in enumerate(names):
        signal[name] = columns[:, j]
    return signal, starts


@pytest.mark.parametrize("unit", FILES)
def test_simulate_fmu_gives_the_fmi2_outputs_and_the_shape_as_the_array(fmu3_dir, fmu_dir, tmp_path, robot, unit):
    """fmpy.simulate_fmu on the FMI 3 and the FMI 2 unit with the same inputs and start values:
    every scalar output equal (to 1e-12; the same code runs, so in fact bit for bit), the array
    ``shape_m[i, c]`` equal to the scalar ``shape_c_m[i]``; the outputs move."""
    signal, starts = _inputs(unit, robot)
    outputs2 = TABLES[unit]().names("output")
    outputs3 = [name for name, _ in fmi3_layout(TABLES[unit]())[1:] if name in outputs2 or name == SHAPE_ARRAY]
    runs = {}
    for version, d, outputs in ((2, fmu_dir, outputs2), (3, fmu3_dir, outputs3)):
        unzipped = extract(str(d / FILES[unit]), unzipdir=tmp_path / f"fmi{version}")
        runs[version] = simulate_fmu(unzipped, start_time=0.0, stop_time=STOP, output_interval=H, input=signal,
                                     start_values=starts, output=list(outputs))
    r2, r3 = runs[2], runs[3]
    assert len(r2) == len(r3) == T.size and np.array_equal(r2["time"], r3["time"])
    scalars = [n for n in outputs2 if not n.startswith("shape_")]
    for name in scalars:
        assert np.abs(r3[name].astype(float) - r2[name].astype(float)).max() <= 1e-12, name
    if "converged" in scalars:
        assert r3["converged"].all()
    moving = {"robot": "tau_D1_N", "estimator": "tip_force_x_N", "contact": "contact_force_z_N",
              "environment": "tip_force_z_N"}[unit]
    assert np.ptp(r3[moving]) > 1e-3 and np.isfinite(r3[moving]).all()
    if unit in ("robot", "estimator"):
        shape3 = r3[SHAPE_ARRAY]
        assert shape3.shape == (T.size, SAMPLES, 3)
        shape2 = np.stack([np.column_stack([r2[f"shape_{c}_m[{i}]"] for c in "xyz"]) for i in range(SAMPLES)], axis=1)
        assert np.abs(shape3 - shape2).max() <= 1e-12
        assert np.abs(shape3[:, -1, :] - np.column_stack([r3[f"tip_{c}_m"] for c in "xyz"])).max() < 1e-12  # tip last
        assert np.ptp(shape3[:, -1, 2]) > 1e-4  # the shape moves out of the plane


class _Run:
    """One FMU (FMI 2 or 3) driven by hand with fmpy, collecting its log lines (status, message)."""

    def __init__(self, path, tmp_path):
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi3 import FMU3Slave

        self.md = read_model_description(str(path))
        self.version = int(self.md.fmiVersion[0])
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.lines = []
        unzipped = extract(str(path), unzipdir=tmp_path / f"{path.stem}{self.version}")
        kind = FMU3Slave if self.version == 3 else FMU2Slave
        self.fmu = kind(guid=self.md.guid, unzipDirectory=unzipped, modelIdentifier=self.md.coSimulation.modelIdentifier,
                        instanceName="unit")
        if self.version == 3:
            self.fmu.instantiate(loggingOn=True, logMessage=lambda env, status, category, message:
                                 self.lines.append((status, message.decode())))
        else:  # an FMI 2 message is a printf format: pythonfmu's slave escaped "%"
            logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message:
                                            self.lines.append((status, message.decode().replace("%%", "%"))))
            self.fmu.instantiate(loggingOn=True, callbacks=fmi2CallbackFunctions(logger=logger))
            self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def set(self, name, value):
        kind = {"Real": "Float64", "Float64": "Float64", "String": "String"}[self.md_type(name)]
        if kind == "String":  # fmpy encodes
            self.fmu.setString([self.vr[name]], [value])
        elif self.version == 3:
            self.fmu.setFloat64([self.vr[name]], [value])
        else:
            self.fmu.setReal([self.vr[name]], [value])

    def md_type(self, name):
        return next(v.type for v in self.md.modelVariables if v.name == name)

    def get(self, names):
        vrs = [self.vr[n] for n in names]
        return self.fmu.getFloat64(vrs) if self.version == 3 else self.fmu.getReal(vrs)

    def converged(self):
        get = self.fmu.getBoolean
        return bool(get([self.vr["converged"]])[0])

    def step(self, t):
        """The status of doStep at ``t`` (fmpy raises above warning)."""
        try:
            self.fmu.doStep(t, H)
        except FMICallException as exc:
            return exc.status
        return 0

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


Q_B = {"D1_m": 0.04, "D2_m": 0.075, "a1_rad": 0.1, "a2_rad": -0.1}
LOADS = ["tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm", "tip_x_m", "tip_y_m", "tip_z_m"]


def _faulty_robot_run(path, tmp_path):
    """A robot unit through a NaN tip force, a recovery and an out-of-range D1: what it saw."""
    run = _Run(path, tmp_path)
    run.set("frame", "spatial")
    for name, value in Q_B.items():
        run.set(name, value)
    run.set("tip_force_z_N", 0.05)
    run.fmu.exitInitializationMode()
    seen = {"first": run.step(0.0), "good": run.get(LOADS)}
    run.set("tip_force_x_N", float("nan"))
    seen |= {"nan": run.step(0.01), "held": run.get(LOADS), "nan_converged": run.converged()}
    run.set("tip_force_x_N", 0.02)
    seen |= {"recovered": run.step(0.02), "recovered_converged": run.converged()}
    run.set("D1_m", 0.25)
    seen |= {"out_of_range": run.step(0.03), "lines": run.lines}
    if run.version == 3:
        seen["time_s"] = run.get(["time"])
    run.close()
    return seen


def test_bad_inputs_fail_as_in_fmi2(fmu3_dir, fmu_dir, tmp_path):
    """A NaN input: a warning when set, fmi3Discard at the next step, the outputs held and
    ``converged`` False; the next good step recovers; an infeasible q_b is discarded. The statuses,
    the outputs and every log line are the FMI 2 unit's."""
    seen3 = _faulty_robot_run(fmu3_dir / FILES["robot"], tmp_path)
    seen2 = _faulty_robot_run(fmu_dir / FILES["robot"], tmp_path)
    assert seen3.pop("time_s") == [0.03]  # the end of the last completed step (the one from 0.02 s)
    assert (seen3["first"], seen3["nan"], seen3["recovered"], seen3["out_of_range"]) == (0, 2, 0, 2)
    assert seen3["held"] == seen3["good"] and not seen3["nan_converged"] and seen3["recovered_converged"]
    messages = [m for _, m in seen3["lines"]]
    assert any("tip_force_x_N = nan rejected: must be finite" in m for m in messages)
    assert any("doStep(t = 0.01 s, h = 0.01 s) discarded: input rejected: invalid tip_force_x_N = nan: must be finite" in m
               for m in messages)
    assert any("input rejected: invalid q_b[0] (D1) = 0.25: must be in [" in m for m in messages)
    assert seen3 == seen2


def test_a_bad_parameter_is_an_error_line_and_every_step_is_discarded_as_in_fmi2(fmu3_dir, fmu_dir, tmp_path):
    seen = {}
    for version, d in ((3, fmu3_dir), (2, fmu_dir)):
        run = _Run(d / FILES["estimator"], tmp_path)
        run.set("method", "newton")
        run.fmu.exitInitializationMode()  # pythonfmu3, like pythonfmu, cannot return fmi3Error here
        seen[version] = ([run.step(0.0), run.step(0.01)], run.lines)
        run.close()
    statuses, lines = seen[3]
    assert statuses == [2, 2]
    assert (3, "configuration failed: invalid method = 'newton': must be one of ('lm', 'summed')") in lines
    assert sum("discarded: configuration failed: invalid method = 'newton'" in m for _, m in lines) == 2
    assert seen[3] == seen[2]


def test_the_fmi3_fmus_ship_the_same_compiled_copy_and_pythonfmu3(fmu3_dir, fmu_dir):
    def package(path):
        with zipfile.ZipFile(path) as z:
            return {n.split("/")[1] for n in z.namelist() if n.startswith("resources/ctr_fmu_v")}

    for unit, name in FILES.items():
        assert package(fmu3_dir / name) == package(fmu_dir / name) and len(package(fmu_dir / name)) == 1
        with zipfile.ZipFile(fmu3_dir / name) as z:
            names = z.namelist()
            (pkg,) = package(fmu3_dir / name)
            assert f"resources/{pkg}/cosim/fmu3.py" in names and "resources/pythonfmu3/fmi3slave.py" in names
            assert not any(n.startswith("resources/pythonfmu/") for n in names)  # the FMI 2 library stays out
            assert any(n.endswith(".nbc") for n in names) and "resources/requirements.txt" in names
            assert "binaries/x86_64-linux/CtrEstimator.so".replace("CtrEstimator", name[:-4]) in names
            script = z.read("resources/" + z.read("resources/slavemodule.txt").decode() + ".py").decode()
            assert f"from {pkg}.cosim.fmu3 import {SLAVE_CLASSES[unit]}" in script and "import ctr_fmu\n" not in script


def test_fmi3_fmus_never_import_the_hosts_ctr_fmu(fmu3_dir, robot):
    seen = _run_fmus(sys.executable, fmu3_dir, robot)
    assert seen["ctr_fmu_findable"]
    _check_runs(seen)
    assert "ctr_fmu" not in seen["modules"] and len(seen["modules"]) == 1
    assert np.array(seen["units"]["robot"]["rows"][SHAPE_ARRAY]).shape == (3, SAMPLES, 3)


def test_fmi3_fmus_run_in_a_fresh_venv_without_ctr_fmu(fmu3_dir, bare_python, robot):
    seen = _run_fmus(bare_python, fmu3_dir, robot)
    assert not seen["ctr_fmu_findable"]
    _check_runs(seen)


# simulate_fmu on each FMU in turn, each extracted to a temporary directory that fmpy removes after the run
_ONE_AFTER_THE_OTHER = r"""
import json, sys
from fmpy import simulate_fmu

tips = []
for path in sys.argv[1:]:
    res = simulate_fmu(path, stop_time=0.02, output_interval=0.01, start_values={"frame": "spatial", "tip_force_z_N": 0.05})
    tips.append([float(res[f"tip_{c}_m"][-1]) for c in "xyz"] + [bool(res["converged"].all())])
print(json.dumps(tips))
"""


@pytest.mark.parametrize("order", [(2, 3), (3, 2)], ids=["fmi2-then-fmi3", "fmi3-then-fmi2"])
def test_one_process_runs_an_fmi2_and_an_fmi3_unit_one_after_the_other(fmu3_dir, fmu_dir, order):
    """Both ship the copy under the same name: the second finds the face module the first did not
    import in its own extraction, though the first's is gone (the host keeps one module per name)."""
    dirs = {2: fmu_dir, 3: fmu3_dir}
    done = subprocess.run([sys.executable, "-c", _ONE_AFTER_THE_OTHER, *(str(dirs[v] / FILES["robot"]) for v in order)],
                          capture_output=True, text=True, timeout=600,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert done.returncode == 0, done.stderr[-3000:]
    first, second = json.loads(done.stdout)
    assert first == second and first[3] and first[2] != 0.0


def test_a_bad_fmi_version_is_refused(tmp_path):
    from ctr_fmu.cosim.fmubuild import build_fmu

    with pytest.raises(ValueError, match="fmi_version = 4"):
        build_fmu("robot", MODELS / "table1.toml", tmp_path, fmi_version=4)
    assert ctr_fmu_main(["build-fmu", "--unit", "robot", "--fmi-version", "3", "--robot", str(tmp_path / "none.toml"),
                         "-o", str(tmp_path)]) != 0


def test_without_pythonfmu3_the_fmi3_build_says_what_to_install(tmp_path, monkeypatch, capsys):
    import importlib.util

    from ctr_fmu.cosim import fmubuild

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(fmubuild.importlib.util, "find_spec", lambda name, *a: None if name == "pythonfmu3" else
                        find_spec(name, *a))
    assert ctr_fmu_main(["build-fmu", "--unit", "environment", "--fmi-version", "3", "-o", str(tmp_path)]) == 2
    assert "FMI 3.0 builds need pythonfmu3: pip install pythonfmu3" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())

