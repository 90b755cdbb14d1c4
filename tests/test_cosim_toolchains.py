"""The FMUs in other tool chains: a fresh venv without ctr-fmu, a host that has it, a master that
reads outputs in initialisation mode, a Jacobi master, OSP libcosim with the SSP system file."""

import dataclasses
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from conftest import FMU_FILES, MODELS, ctr_fmu_main

import ctr_fmu
from ctr_fmu.cli.cosim import load_scenario, scenario_master
from ctr_fmu.cosim import Component, RobotUnit
from ctr_fmu.cosim.osp import EXIT_CHECK
from ctr_fmu.cosim.ssp import palpation_connections, schema_errors

SCENARIO = MODELS / "scenario-palpate.toml"
Q_B = [0.04, 0.076, 0.15, -0.05]
FORCE = [0.05, -0.1, 0.03]  # N, spatial

# Runs every FMU with fmpy.simulate_fmu; prints what it saw as JSON. It imports nothing of ctr_fmu.
_RUN_FMUS = r"""
import importlib.util, json, sys, time
from pathlib import Path
from fmpy import extract, simulate_fmu

fmu_dir, q_b, force, tau_b = Path(sys.argv[1]), *json.loads(sys.argv[2])
q = dict(zip(["D1_m", "D2_m", "a1_rad", "a2_rad"], q_b))
starts = {
    "estimator": q | dict(zip(["tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm"], tau_b)) | {"frame": "spatial"},
    "robot": q | dict(zip(["tip_force_x_N", "tip_force_y_N", "tip_force_z_N"], force)) | {"frame": "spatial"},
    "contact": q,
    "environment": {"tip_x_m": 0.1, "tip_y_m": 0.15, "tip_z_m": 0.024, "a1_N_per_m1": 25.0},
}
out = {"ctr_fmu_findable": importlib.util.find_spec("ctr_fmu") is not None, "units": {}}
for unit, name in json.loads(sys.argv[3]).items():
    unzipped = Path(extract(str(fmu_dir / name)))
    cache = {p: p.stat().st_mtime_ns for p in unzipped.rglob("*.nb[ic]")}
    t0 = time.perf_counter()
    res = simulate_fmu(unzipped, stop_time=0.02, output_interval=0.01, start_values=starts[unit])
    wall = time.perf_counter() - t0
    after = {p: p.stat().st_mtime_ns for p in unzipped.rglob("*.nb[ic]")}
    written = sum(after.get(p) != t for p, t in cache.items()) + len(set(after) - set(cache))
    out["units"][unit] = {"wall_s": wall, "cache_files": len(cache), "cache_written": written,
                          "rows": {n: res[n].tolist() for n in res.dtype.names}}
out["modules"] = sorted({m.split(".")[0] for m in sys.modules if m.startswith("ctr_fmu")})
guards = [m for name, m in sys.modules.items() if name.endswith(".cosim.library_exit")]
out["guarded"] = [Path(p).name for g in guards for p in g.guard_library_exit(unzipped / "resources")]
print(json.dumps(out))
"""


def _run_fmus(python, fmu_dir, robot, **env) -> dict:
    tau_b = ctr_fmu.forward(robot, Q_B, FORCE, frame="spatial").tau_b.tolist()
    done = subprocess.run([str(python), "-c", _RUN_FMUS, str(fmu_dir), json.dumps([Q_B, FORCE, tau_b]),
                           json.dumps(FMU_FILES)], capture_output=True, text=True, timeout=900,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | env, cwd=fmu_dir)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def _check_runs(seen: dict) -> None:
    """Every unit converged on its shipped cache (nothing recompiled), the estimator recovered FORCE;
    the exit guard holds the binary of every unit (the process exited with 0: _run_fmus)."""
    assert sorted(seen["guarded"]) == sorted(f"{Path(name).stem}.so" for name in FMU_FILES.values())
    for unit, run in seen["units"].items():
        assert run["cache_written"] == 0 and run["cache_files"] > 0, unit  # every FMU ships the copy's cache
        if unit != "environment":
            assert all(run["rows"]["converged"]), unit
    estimator = seen["units"]["estimator"]["rows"]
    assert np.abs(np.array([estimator[f"tip_force_{c}_N"][-1] for c in "xyz"]) - FORCE).max() < 1e-6
    assert seen["units"]["environment"]["rows"]["tip_force_z_N"][-1] > 0.0


def test_fmus_run_in_a_fresh_venv_without_ctr_fmu_on_their_shipped_cache(fmu_dir, bare_python, robot):
    seen = _run_fmus(bare_python, fmu_dir, robot)
    assert not seen["ctr_fmu_findable"]
    _check_runs(seen)
    assert seen["modules"] == [f"ctr_fmu_v{ctr_fmu.__version__.replace('.', '_')}_{_hash(fmu_dir)}"]


def test_fmus_never_import_the_hosts_ctr_fmu(fmu_dir, robot):
    seen = _run_fmus(sys.executable, fmu_dir, robot)
    assert seen["ctr_fmu_findable"]  # the host has ctr_fmu installed ...
    _check_runs(seen)
    assert "ctr_fmu" not in seen["modules"] and len(seen["modules"]) == 1  # ... and the FMUs run their copy


def test_fmus_load_their_shipped_cache_in_a_host_that_sets_numba_cache_dir(fmu_dir, robot, tmp_path):
    """A host whose ``NUMBA_CACHE_DIR`` points elsewhere: the FMUs still run on the cache they ship
    (``_kernels._jit.IN_TREE_CACHE``): nothing recompiled in the extraction, nothing written there."""
    user_cache = tmp_path / "numba-cache"
    user_cache.mkdir()
    _check_runs(_run_fmus(sys.executable, fmu_dir, robot, NUMBA_CACHE_DIR=str(user_cache)))
    assert not any(p.suffix in (".nbi", ".nbc") for p in user_cache.rglob("*"))


def _hash(fmu_dir) -> str:
    """The source hash of the package copy inside the estimator FMU."""
    with zipfile.ZipFile(fmu_dir / FMU_FILES["estimator"]) as z:
        packages = {n.split("/")[1] for n in z.namelist() if n.startswith("resources/ctr_fmu_v")}
    (package,) = packages
    return package.rsplit("_", 1)[1]


def test_the_copy_holds_only_the_layers_the_units_run_and_no_cache_of_ctr_fmu(fmu_dir):
    with zipfile.ZipFile(fmu_dir / FMU_FILES["robot"]) as z:
        names = z.namelist()
        package = next(n.split("/")[1] for n in names if n.startswith("resources/ctr_fmu_v"))
        layers = {n.split("/")[2] for n in names if n.startswith(f"resources/{package}/")}
        assert layers == {"__init__.py", "errors.py", "model", "_kernels", "statics", "estimation", "cosim"}
        assert f"resources/{package}/cosim/fmu.py" in names and f"resources/{package}/cosim/ssp.py" not in names
        caches = [n for n in names if n.endswith((".nbi", ".nbc"))]
        assert caches and all(n.startswith(f"resources/{package}/") for n in caches)
        # the compiled code names its modules (pickled strings): those of the copy, never the host's
        pickled = b" ".join(m for n in caches if n.endswith(".nbc")
                            for m in re.findall(rb"\x8c.(ctr_fmu[._][\w.]*)", z.read(n), re.S))
        assert package.encode() in pickled and b"ctr_fmu." not in pickled



def test_a_build_under_a_user_numba_cache_dir_still_ships_the_copys_cache(fmu_dir, tmp_path, monkeypatch):
    """``NUMBA_CACHE_DIR`` set in the builder's environment (a CI runner's, a container's) must not
    send the copy's compiled kernels there: the FMU ships them in ``resources/<package>``, as one
    built without it does, and nothing of the copy lands in the user's cache directory."""
    from ctr_fmu.cosim.fmubuild import build_fmu

    user_cache = tmp_path / "numba-cache"
    user_cache.mkdir()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(user_cache))
    fmu = build_fmu("robot", MODELS / "table1.toml", tmp_path / "out")
    with zipfile.ZipFile(fmu) as built, zipfile.ZipFile(fmu_dir / FMU_FILES["robot"]) as reference:
        shipped = sorted(n for n in built.namelist() if n.endswith((".nbi", ".nbc")))
        assert shipped and shipped == sorted(n for n in reference.namelist() if n.endswith((".nbi", ".nbc")))
    assert not any(p.suffix in (".nbi", ".nbc") for p in user_cache.rglob("*"))

def test_outputs_are_defined_in_initialisation_mode(fmu_dir, robot, tmp_path):
    """An FMU master may read the outputs in initialisation mode: they solve the inputs set so far,
    change when an input changes, and exitInitializationMode keeps them."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = fmu_dir / FMU_FILES["robot"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=tmp_path / "robot"),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="robot")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    names = ["D1_m", "D2_m", "a1_rad", "a2_rad", "tip_force_x_N", "tip_force_y_N", "tip_force_z_N"]
    readings = [vr[n] for n in ["tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm",
                                "readings_D1_m", "readings_D2_m", "readings_a1_rad", "readings_a2_rad"]]
    at_start = fmu.getReal(readings)  # the start values' solution
    unloaded = ctr_fmu.forward(robot, [0.04, 0.08, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert at_start == pytest.approx(unloaded.tau_b.tolist() + [0.04, 0.08, 0.0, 0.0], abs=1e-9)
    fmu.setReal([vr[n] for n in names], Q_B + FORCE)
    in_init = fmu.getReal(readings)
    expected = ctr_fmu.forward(robot, Q_B, FORCE)
    assert in_init == pytest.approx(expected.tau_b.tolist() + Q_B, abs=1e-9)
    assert fmu.getBoolean([vr["converged"]]) == [True]
    fmu.exitInitializationMode()
    assert fmu.getReal(readings) == in_init
    fmu.terminate()
    fmu.freeInstance()


def test_component_outputs_are_defined_in_initialisation_mode_and_the_same_as_after_it():
    c = Component(RobotUnit(MODELS / "table1.toml", shape_samples=4))
    c.instantiate()
    c.setupExperiment()
    c.enterInitializationMode()
    tau = [c.variables.vr(n) for n in ("tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm")]
    c.setReal([c.variables.vr("D2_m")], [0.075])
    first = c.getReal(tau)
    assert np.isfinite(first).all() and first == c.getReal(tau)
    c.exitInitializationMode()
    assert c.getReal(tau) == first


def _tip_forces(result, unit):
    return np.column_stack([result[f"{unit}.tip_force_{c}_N"] for c in "xyz"])


@pytest.mark.parametrize("fmu", [False, True])
def test_jacobi_with_the_naive_wiring_flags_every_row_whose_readings_belong_to_another_q_b(fmu_dir, fmu):
    """Jacobi: the estimator reads the robot's outputs of the previous communication point. Fed the
    trajectory's q_b(t) with the readings of q_b(t - h), every row whose estimate is off is flagged
    (readings_paired False, a warning); the unflagged rows are right. Wired with the q_b the readings
    belong to, no row is flagged and every estimate is the robot's force of the previous row."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), algorithm="jacobi")
    naive, paired = (scenario_master(scenario, fmu_dir if fmu else None, wiring=w).run(0.0, scenario.stop_time)
                     for w in ("signals", "readings"))
    for run in (naive, paired):
        assert run.completed and not run.faults
    true = _tip_forces(naive, "robot")[:-1]  # the force the readings of the next row belong to
    error = np.abs(_tip_forces(naive, "estimator")[1:] - true).max(axis=1)
    flagged = naive["estimator.readings_paired"][1:] == 0
    assert error.max() > 1e-4 and flagged.sum() > 50  # the naive wiring is wrong while q_b moves ...
    assert flagged[error > 1e-6].all() and (error[~flagged] < 1e-6).all()  # ... and says so where it is
    warnings = [text for _, unit, status, text in naive.messages if unit == "estimator" and status == 1]
    assert len(warnings) == flagged.sum() and all("the readings belong to another q_b" in w for w in warnings)
    assert (paired["estimator.readings_paired"] == 1).all()
    assert np.abs(_tip_forces(paired, "estimator")[1:] - _tip_forces(paired, "robot")[:-1]).max() < 1e-6


# -- OSP libcosim with the SSP file ------------------------------------------------------------------
# libcosimpy (a dev dependency) has wheels for CPython 3.11 on Linux only; there it must be installed
needs_libcosim = pytest.mark.skipif(not (sys.version_info[:2] == (3, 11) and sys.platform == "linux"),
                                    reason="libcosimpy 0.0.6 ships wheels for CPython 3.11 on Linux only")
_LIBCOSIM = r"""
import sys
import numpy as np
from ctr_fmu.cli.cosim import load_scenario
from ctr_fmu.cosim.osp import run_libcosim

rows = run_libcosim(sys.argv[1], load_scenario(sys.argv[2]))
if len(sys.argv) > 3:
    np.savez(sys.argv[3], **rows)
"""


@pytest.fixture(scope="module")
def ssp_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("ssp")
    assert ctr_fmu_main(["build-ssp", "--scenario", str(SCENARIO), "-o", str(d)]) == 0
    return d / "palpate.ssp"


def test_the_ssp_archive_holds_the_system_and_its_fmus(ssp_file):
    with zipfile.ZipFile(ssp_file) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/CtrEnvironment.fmu",
                                        "resources/CtrEstimator.fmu", "resources/CtrRobot.fmu"]
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    components = {c.get("name"): c for c in ssd.iterfind(".//ssd:Component", ns)}
    assert list(components) == ["robot", "environment", "estimator"]
    links = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in ssd.iterfind(".//ssd:Connection", ns)]
    assert links == palpation_connections() and ("robot", "readings_D2_m", "estimator", "D2_m") in links
    bound = {(name, p.get("name")) for name, c in components.items() for p in c.iterfind(".//ssv:Parameter", ns)}
    assert {("robot", "frame"), ("estimator", "method"), ("environment", "radius_m"), ("environment", "a3_N_per_m3")} <= bound


def test_the_ssp_file_validates_against_the_ssp_schemas(ssp_file):
    assert schema_errors(ssp_file) == []


def _libcosim_run(ssp_file, out=None):
    return subprocess.run([sys.executable, "-c", _LIBCOSIM, str(ssp_file), str(SCENARIO)] + ([str(out)] if out else []),
                          capture_output=True, text=True, timeout=600)


@needs_libcosim
def test_libcosim_runs_the_ssp_file_equal_to_the_master_with_jacobi(ssp_file, fmu_dir, tmp_path):
    """libcosim (its fixed-step algorithm is Jacobi) on the SSP file against ctr_fmu.cosim.Master
    (Jacobi, the same wiring) on the same FMUs: every output of robot and estimator within 1e-12."""
    done = _libcosim_run(ssp_file, tmp_path / "libcosim.npz")
    assert done.returncode == 0, done.stderr[-3000:]
    osp = np.load(tmp_path / "libcosim.npz")
    scenario = dataclasses.replace(load_scenario(SCENARIO), algorithm="jacobi")
    ours = scenario_master(scenario, fmu_dir, wiring="readings").run(0.0, scenario.stop_time)
    assert ours.completed and not ours.faults
    np.testing.assert_allclose(osp["time"], ours.time[1:], rtol=0, atol=1e-12)
    compared = [n for n in osp.files if n != "time"]
    assert len(compared) > 100 and "estimator.tip_force_z_N" in compared and "robot.readings_D2_m" in compared
    for name in compared:
        np.testing.assert_allclose(osp[name], ours[name][1:], rtol=0, atol=1e-12, err_msg=name)
    assert np.abs(osp["estimator.tip_force_z_N"]).max() > 0.01  # a run in contact, off the plane


@needs_libcosim
def test_libcosim_runs_exit_cleanly(ssp_file):
    """Five runs in fresh processes that leave the execution to the interpreter's exit, the order that
    aborted now and then before the exit guard (:mod:`ctr_fmu.cosim.library_exit`; docs/toolchains.md
    "Exit codes under libcosim"): each exits with 0 and nothing on stderr.
    benchmarks/libcosim_exit.py runs a hundred."""
    for _ in range(5):
        done = subprocess.run([sys.executable, "-c", EXIT_CHECK, str(ssp_file), "5"], capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0 and "corrupted" not in done.stderr, done.stderr[-3000:]
