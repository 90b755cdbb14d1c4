"""The intervention's closed loop (stage 3) as an SSP 1.0 system file: ``ctr-fmu build-ssp --system
intervention`` runs stages 1 and 2, writes the contact robot and estimator FMUs, their wiring and
parameters, and the controller's parameters; the file validates against the SSP 1.0 schemas, and
OSP libcosim runs it (the controller in the loop) equal to ctr_fmu's Master (Jacobi) on the same
file, with the contact force held at the desired force."""

import subprocess
import sys
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from conftest import MODELS, ctr_fmu_main

from ctr_fmu.cosim.ssp import schema_errors
from ctr_fmu.cosim.variables import Q_B, READING_STD
from ctr_fmu.intervention.config import load_scenario
from ctr_fmu.intervention.system import (
    CONTROLLER_SSV,
    controller_connections,
    controller_from_parameters,
    intervention_connections,
    read_ssp,
    ssp_master,
)

SCENARIO = MODELS / "scenario.toml"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
needs_libcosim = pytest.mark.skipif(not (sys.version_info[:2] == (3, 11) and sys.platform == "linux"),
                                    reason="libcosimpy 0.0.6 ships wheels for CPython 3.11 on Linux only")
# a fresh process per libcosim run, as in tests/test_cosim_toolchains.py (libcosim frees the FMU instances at exit)
_LIBCOSIM = r"""
import sys
import numpy as np
from ctr_fmu.intervention.system import run_libcosim

np.savez(sys.argv[2], **run_libcosim(sys.argv[1]))
"""


@pytest.fixture(scope="module")
def ssp_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("intervention-ssp")
    assert ctr_fmu_main(["build-ssp", "--system", "intervention", "--scenario", str(SCENARIO), "-o", str(d)]) == 0
    return d / "intervention.ssp"


def test_the_archive_holds_the_two_fmus_the_controller_and_the_robot(ssp_file):
    with zipfile.ZipFile(ssp_file) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/CtrContactRobot.fmu", "resources/CtrEstimator.fmu",
                                        "resources/controller.ssv", "resources/table1-cubic.toml", "resources/table1.toml"]
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    components = {c.get("name"): c.get("source") for c in ssd.iterfind(".//ssd:Component", NS)}
    assert components == {"robot": "resources/CtrContactRobot.fmu", "estimator": "resources/CtrEstimator.fmu"}
    connectors = {(c.get("name"), c.get("kind")) for c in ssd.iterfind(".//ssd:Component[@name='robot']//ssd:Connector", NS)}
    assert {(name, "input") for name, _, _ in Q_B} <= connectors  # the controller's commands: open inputs


def test_the_wiring_and_the_parameters_are_the_intervention_s(ssp_file):
    cfg = load_scenario(SCENARIO)
    system = read_ssp(ssp_file)
    assert system["connections"] == intervention_connections()
    assert ("robot", "readings_a2_rad", "estimator", "a2_rad") in system["connections"]
    assert system["step"] == cfg.control_step and system["stop_time"] == cfg.duration
    robot = system["components"]["robot"][1]
    assert [robot[f"centre_{c}_m"] for c in "xyz"] == list(cfg.sphere.centre) and robot["radius_m"] == cfg.sphere.radius
    assert robot["noise_seed"] == cfg.noise_seed + 1
    assert [robot[n] for n in READING_STD] == cfg.reading_std_mean.tolist()
    assert 0.1 < np.linalg.norm([robot[f"start_contact_force_{c}_N"] for c in "xyz"]) < 0.4  # in contact at the start
    estimator = system["components"]["estimator"][1]
    assert estimator["frame"] == "spatial" and estimator["method"] == "lm"  # no friction in the FMU plant
    controller = system["controller"]
    assert controller["desired_force_N"] == cfg.desired_force and controller["step_s"] == cfg.control_step
    assert abs(controller["perceived_radius_m"] - cfg.sphere.radius) < 1e-4  # perceived in stage 2
    assert np.linalg.norm([controller[f"perceived_centre_{c}_m"] - x for c, x in zip("xyz", cfg.sphere.centre)]) < 1e-4
    assert abs(np.linalg.norm([controller[f"path_normal_{c}"] for c in "xyz"]) - 1.0) < 1e-12
    assert {end for _, _, end, _ in controller_connections()} == {"robot", "controller"}


def test_the_file_validates_against_the_ssp_schemas(ssp_file, tmp_path):
    assert schema_errors(ssp_file) == []
    broken = tmp_path / "broken.ssp"  # the validator does reject what breaks the schema
    with zipfile.ZipFile(ssp_file) as src, zipfile.ZipFile(broken, "w") as dst:
        dst.writestr("SystemStructure.ssd", src.read("SystemStructure.ssd").replace(b'kind="output"', b'kind="out"', 1))
        dst.writestr(CONTROLLER_SSV, src.read(CONTROLLER_SSV).replace(b"<ssv:Real ", b"<ssv:Float ", 1))
    errors = schema_errors(broken)
    assert any(e.startswith("SystemStructure.ssd:") and "'kind'" in e for e in errors), errors
    assert any(e.startswith(CONTROLLER_SSV) and "Float" in e for e in errors), errors


def test_the_controller_rebuilt_from_its_parameters_starts_on_the_path(ssp_file, tmp_path):
    with zipfile.ZipFile(ssp_file) as z:
        z.extractall(tmp_path)
    values = read_ssp(ssp_file)["controller"]
    unit = controller_from_parameters(values, tmp_path / values["robot"])
    centre = np.array([values[f"perceived_centre_{c}_m"] for c in "xyz"])
    tip = unit.start_eq.tip_position
    assert unit.start_eq.converged
    assert np.linalg.norm(tip - (centre + unit.distance * unit.path.direction(0.0))) < 1e-6  # the path's start


@needs_libcosim
def test_libcosim_runs_the_loop_equal_to_the_master_and_holds_the_force(ssp_file, tmp_path):
    """libcosim (Jacobi) runs the two FMUs, the controller runs beside it with the same timing; the
    Master runs controller and FMUs Jacobi from the same file: every output within 1e-12."""
    done = subprocess.run([sys.executable, "-c", _LIBCOSIM, str(ssp_file), str(tmp_path / "libcosim.npz")],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    osp = np.load(tmp_path / "libcosim.npz")
    system = read_ssp(ssp_file)
    ours = ssp_master(ssp_file, tmp_path / "master").run(0.0, system["stop_time"])
    assert ours.completed and not ours.faults
    np.testing.assert_allclose(osp["time"], ours.time[1:], rtol=0, atol=1e-12)
    compared = [n for n in osp.files if n != "time"]
    assert {"controller.D1_m", "robot.contact_force_z_N", "estimator.tip_force_z_N"} <= set(compared)
    assert len(compared) >= 40 and len(osp["time"]) == round(system["stop_time"] / system["step"])
    for name in compared:
        np.testing.assert_allclose(osp[name], ours[name][1:], rtol=0, atol=1e-12, err_msg=name)
    assert osp["estimator.readings_paired"].all()
    # closed around the FMU plant, the loop holds the true contact force at the desired 0.2 N
    force = np.linalg.norm([osp[f"robot.contact_force_{c}_N"] for c in "xyz"], axis=0)
    desired = system["controller"]["desired_force_N"]
    assert np.sqrt(np.mean((force - desired) ** 2)) < 1e-3 and np.abs(force - desired).max() < 5e-3


def test_a_palpation_scenario_is_no_intervention_scenario(tmp_path, capsys):
    code = ctr_fmu_main(["build-ssp", "--system", "intervention", "--scenario", str(MODELS / "scenario-palpate.toml"),
                         "-o", str(tmp_path)])
    assert code == 2 and "error: invalid control." in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
