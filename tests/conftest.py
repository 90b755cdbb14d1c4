"""Shared fixtures: the seed's Table I robot, random non-planar states and the FMUs, FMI 2.0 and
FMI 3.0 (each built once per session)."""

import hashlib
import os
import subprocess
import sys
import venv
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import ctr_fmu

MODELS = Path(__file__).resolve().parents[1] / "models"
FMU_FILES = {"estimator": "CtrEstimator.fmu", "robot": "CtrRobot.fmu", "contact": "CtrContactRobot.fmu",
             "environment": "CtrEnvironment.fmu"}
FMU_SHAPE_SAMPLES = 20  # the palpation scenario's
TABLE2_Q_B = np.array([0.04, 0.08, 0.0, 0.0])
TABLE2_FORCES = [
    [0.0, 0.0, 0.0],
    [1.5, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, -0.5],
    [-1.0, 0.5, 0.0],
    [0.5, 0.5, 0.5],
]


@pytest.fixture(scope="session")
def robot():
    return ctr_fmu.load_robot(MODELS / "table1.toml")


def random_state(model, seed=0, scale=2.0):
    """A generic, non-planar configuration: rotated bases, random strains."""
    rng = np.random.default_rng(seed)
    q = np.zeros(model.nq)
    q[:4] = [0.04, 0.08, 0.3, -0.5]
    q[4:] = rng.normal(size=model.nq - 4) * scale
    return q


def ctr_fmu_main(argv):
    """The ``ctr-fmu`` command line, in process."""
    from ctr_fmu.cli.main import main

    return main(argv)


def _build_fmus(d, *options):
    """The four FMUs (table1 robot, 20 shape samples) in ``d``, built with ``ctr-fmu build-fmu``."""
    for unit in FMU_FILES:
        assert ctr_fmu_main(["build-fmu", "--unit", unit, "--robot", str(MODELS / "table1.toml"), "-o", str(d),
                             "--shape-samples", str(FMU_SHAPE_SAMPLES), *options]) == 0
    return d


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """The four FMI 2.0 FMUs, built once per session (the numba cache of the copy is the build cache's)."""
    return _build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def fmu3_dir(tmp_path_factory):
    """The four FMI 3.0 FMUs (``--fmi-version 3``), built once per session from the same compiled copy."""
    return _build_fmus(tmp_path_factory.mktemp("fmus3"), "--fmi-version", "3")


@pytest.fixture(scope="session")
def bare_python(fmu_dir):
    """A venv with only what the FMU's requirements.txt names, and fmpy: no ctr-fmu. Kept in the
    pytest cache, keyed by the requirements; the test is skipped only if pip cannot install them."""
    with zipfile.ZipFile(fmu_dir / FMU_FILES["estimator"]) as z:
        requirements = z.read("resources/requirements.txt").decode()
    requirements += f"fmpy=={metadata.version('fmpy')}\n"
    key = hashlib.sha256((sys.version + requirements).encode()).hexdigest()[:12]
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ctr-fmu" / f"test-venv-{key}"
    python = root / "bin" / "python"
    if not (root / "installed").is_file():
        try:
            venv.create(root, with_pip=True, clear=True)
        except (OSError, subprocess.CalledProcessError) as exc:
            pytest.skip(f"cannot create a venv with pip here: {exc}")
        (root / "requirements.txt").write_text(requirements)
        done = subprocess.run([str(python), "-m", "pip", "install", "-q", "-r", str(root / "requirements.txt")],
                              capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            pytest.skip(f"cannot install the FMU's requirements in a fresh venv: {done.stderr[-500:]}")
        (root / "installed").write_text(requirements)
    return python
