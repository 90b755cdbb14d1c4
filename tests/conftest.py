"""Shared fixtures: the seed's Table I robot, random non-planar states and the FMUs, FMI 2.0 and
FMI 3.0 (each built once per session).

The slowest preparations are separate processes that compile code of their own (the FMUs' copy of
the model, the wheel's install) or download packages (the bare venv), and none of them shares a
numba cache with this process. So when the collected tests need them, they start in the background
as soon as collection ends (:func:`pytest_collection_finish`: one job for the FMUs and the bare
venv, one for the wheel's install, see tests/test_install.py), on the second core while this process
runs the other tests; the fixtures wait for the job's result, and build it themselves when no job was
started. Concurrent FMU builds of one copy wait for each other (``ctr_fmu.cosim.fmubuild.copy_lock``).
"""

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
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


class BackgroundJob:
    """A preparation running in a child interpreter: ``python -c script``, with this directory on
    ``sys.path``; its output goes to ``log``. Each result it completes is announced by a marker file
    ``<directory>/.done``, which :meth:`wait_for` waits for."""

    def __init__(self, name: str, script: str, folder: Path):
        self.name = name
        self.log = folder / f"{name}.log"
        with open(self.log, "w") as log:
            self.process = subprocess.Popen([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(TESTS)!r}); "
                                             + script], stdout=log, stderr=subprocess.STDOUT, cwd=folder,
                                            start_new_session=True)  # its own process group: stop() ends its children too

    def wait_for(self, result: Path, timeout: float = 3600.0) -> Path:
        """``result`` once its marker exists; fails with the job's log if the job ended without it."""
        deadline = time.monotonic() + timeout
        while not (result / ".done").is_file():
            if self.process.poll() is not None or time.monotonic() > deadline:
                assert (result / ".done").is_file(), f"background job {self.name} ended without {result}:\n" \
                                                     f"{self.log.read_text()[-4000:]}"
            time.sleep(0.5)
        return result

    def stop(self) -> None:
        """End the job and every process it started, if it is still running."""
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.process.wait()


TESTS = Path(__file__).resolve().parent
_JOBS: dict = {}  # name -> (BackgroundJob, its results by name)
_FOLDERS: list = []  # the jobs' working directories, removed at the session's end


def pytest_collection_finish(session):
    """Start the background jobs the collected tests need (module docstring)."""
    if session.config.option.collectonly or not session.items:
        return
    needed = set().union(*(getattr(item, "fixturenames", ()) for item in session.items))
    folder = Path(tempfile.mkdtemp(prefix="ctr-fmu-test-jobs-"))
    _FOLDERS.append(folder)
    if needed & {"fmu_dir", "fmu3_dir", "bare_python"}:
        results = {"fmu_dir": folder / "fmus", "fmu3_dir": folder / "fmus3", "bare_python": folder / "venv"}
        script = (f"import conftest; conftest.prepare_fmus({str(results['fmu_dir'])!r}, "
                  f"{str(results['fmu3_dir']) if 'fmu3_dir' in needed else None!r}, "
                  f"{str(results['bare_python']) if 'bare_python' in needed else None!r})")
        _JOBS["fmus"] = (BackgroundJob("fmus", script, folder), results)
    if "installed" in needed:
        results = {"installed": folder / "install"}
        script = f"import test_install; test_install.prepare_install({str(results['installed'])!r})"
        _JOBS["install"] = (BackgroundJob("install", script, folder), results)


def pytest_sessionfinish(session):
    for job, _ in _JOBS.values():
        job.stop()
    _JOBS.clear()
    while _FOLDERS:
        shutil.rmtree(_FOLDERS.pop(), ignore_errors=True)


def background_result(job: str, result: str):
    """The directory of a background job's result, once ready; ``None`` if no such job was started."""
    if job not in _JOBS:
        return None
    background, results = _JOBS[job]
    return background.wait_for(results[result])


def _done(folder: Path) -> None:
    (folder / ".done").write_text("")


def prepare_fmus(fmi2: str, fmi3=None, bare=None) -> None:
    """The FMUs job (in a child): the FMI 2.0 FMUs, the bare venv if asked (it reads their
    requirements), then the FMI 3.0 FMUs if asked."""
    _done(_build_fmus(Path(fmi2)))
    if bare is not None:
        Path(bare).mkdir()
        try:
            bare_venv(Path(fmi2))
        except pytest.skip.Exception:
            pass  # the fixture tries again and skips with the reason
        _done(Path(bare))
    if fmi3 is not None:
        _done(_build_fmus(Path(fmi3), "--fmi-version", "3"))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """The four FMI 2.0 FMUs, built once per session (the numba cache of the copy is the build cache's)."""
    return background_result("fmus", "fmu_dir") or _build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def fmu3_dir(tmp_path_factory):
    """The four FMI 3.0 FMUs (``--fmi-version 3``), built once per session from the same compiled copy."""
    return background_result("fmus", "fmu3_dir") or _build_fmus(tmp_path_factory.mktemp("fmus3"), "--fmi-version", "3")


@pytest.fixture(scope="session")
def bare_python(fmu_dir):
    """A venv with only what the FMU's requirements.txt names, and fmpy: no ctr-fmu (:func:`bare_venv`)."""
    background_result("fmus", "bare_python")  # the background job may be making it: wait for it first
    return bare_venv(fmu_dir)


def bare_venv(fmu_dir: Path) -> Path:
    """The python of a venv with only what the FMU's requirements.txt names, and fmpy. Kept in the
    user's cache, keyed by the requirements; skips the test only if pip cannot install them."""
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
