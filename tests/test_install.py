"""The product as a user gets it: the built wheel installed into a fresh virtual environment and run
from a directory that is not the checkout (docs/architecture.md, "Packaging").

The environment sees the host's third-party packages (``system_site_packages``) so that nothing is
downloaded, but ctr-fmu itself comes only from the wheel: the test checks where it is imported from.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


FIRST_FORWARD = ("ctr-fmu", "forward", "--robot", "models/table1.toml", "--d-mm", "40", "80", "--alpha-deg", "0", "0",
                 "--force-n", "0", "0", "-0.5", "--json")


def prepare_install(folder) -> Path:
    """Build the wheel, install it into a fresh venv and run :data:`FIRST_FORWARD` there once, from
    an empty directory: the venv's first call, which compiles its kernels into an empty numba
    cache. Its exit code and output go to ``first-forward.json``. Run by the background job of
    tests/conftest.py when the session collects these tests (or by the fixture, without one)."""
    tmp = Path(folder)
    tmp.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q",
                    "-w", str(tmp / "dist")], check=True, capture_output=True, text=True)
    wheel = next((tmp / "dist").glob("ctr_fmu-*.whl"))
    venv.create(tmp / "venv", system_site_packages=True, with_pip=True, clear=True)
    bindir = tmp / "venv" / "bin"
    subprocess.run([str(bindir / "python"), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
                   check=True, capture_output=True, text=True)
    work = tmp / "elsewhere"
    work.mkdir()
    done = subprocess.run(FIRST_FORWARD, cwd=work, env=_environment(bindir), capture_output=True, text=True,
                          timeout=1800)
    (tmp / "first-forward.json").write_text(json.dumps({"returncode": done.returncode, "stdout": done.stdout,
                                                       "stderr": done.stderr}))
    (tmp / ".done").write_text("")
    return tmp


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python of the venv, its bin directory, an empty working directory, the wheel, the record of
    the venv's first call) after :func:`prepare_install`."""
    from conftest import background_result

    tmp = background_result("install", "installed") or prepare_install(tmp_path_factory.mktemp("install"))
    bindir = tmp / "venv" / "bin"
    first = json.loads((tmp / "first-forward.json").read_text())
    return bindir / "python", bindir, tmp / "elsewhere", next((tmp / "dist").glob("ctr_fmu-*.whl")), first


def _environment(bindir) -> dict:
    """This process's environment without its import path and numba cache, the venv first on PATH."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env["PATH"] = f"{bindir}{os.pathsep}{env['PATH']}"
    return env


def _run(installed, *args, timeout=900):
    _, bindir, work, _, _ = installed
    done = subprocess.run(list(args), cwd=work, env=_environment(bindir), capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, f"{' '.join(map(str, args))} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


def test_the_wheel_holds_every_layer_the_models_and_the_references(installed):
    names = set(zipfile.ZipFile(installed[3]).namelist())
    for package in ("model", "_kernels", "statics", "estimation", "cosim", "intervention", "validation", "cli"):
        assert f"ctr_fmu/{package}/__init__.py" in names
    for model in (ROOT / "models").glob("*.toml"):
        assert f"ctr_fmu/models/{model.name}" in names
    assert "ctr_fmu_reference/cosserat.py" in names and "ctr_fmu_reference/rigid_link.py" in names
    assert not any(n.startswith(("reference/", "tests/", "models/")) for n in names)


def test_the_installed_package_is_imported_from_the_environment(installed):
    python = installed[0]
    where = _run(installed, str(python), "-c", "import ctr_fmu, ctr_fmu_reference, ctr_fmu.models as m; "
                 "print(ctr_fmu.__file__); print(ctr_fmu_reference.__file__); print(m.__file__)").split()
    venv_dir = python.parents[1]
    assert all(Path(w).is_relative_to(venv_dir) for w in where), where


def test_the_command_line_runs_from_another_directory(installed):
    first = installed[4]  # the venv's first call: the kernels compiled into an empty cache, then the solve
    assert first["returncode"] == 0, f"{' '.join(FIRST_FORWARD)} failed:\n{first['stdout']}\n{first['stderr']}"
    assert "compiling the numba kernels" in first["stderr"]
    assert json.loads(first["stdout"])["converged"] is True
    assert "build-fmu" in _run(installed, "ctr-fmu", "--help")
    again = json.loads(_run(installed, *FIRST_FORWARD))  # now from the venv's cache
    assert again == json.loads(first["stdout"])
    dest = installed[2] / "dist"
    _run(installed, "ctr-fmu", "build-fmu", "--unit", "robot", "-o", str(dest))
    assert (dest / "CtrRobot.fmu").is_file()
