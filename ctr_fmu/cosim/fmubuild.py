"""The FMU builder shared by the FMI 2.0 (pythonfmu, :mod:`ctr_fmu.cosim.fmu`) and FMI 3.0
(pythonfmu3, :mod:`ctr_fmu.cosim.fmu3`) faces of the units.

:func:`build_fmu` ships a copy of the layers of ``ctr_fmu`` the units run (:data:`FMU_LAYERS`:
not the intervention, validation, command line or shipped files) under a unique, versioned package
name (``ctr_fmu_v<version>_<source hash>``), so that the FMU never runs another copy of the model
that happens to be imported in the host, together with the robot file and the numba cache *of that
copy*: the copy is compiled under its own name in the build (:func:`compiled_copy`, kept in the build
cache for the next build of the same sources, FMI 2 and FMI 3 alike), never from the source tree's
cache. numba accepts a cache only for sources of the size and modification time it was compiled
from, and an FMU importer extracts the files with new times; so every ``.py`` of the copy carries
the fixed time :data:`SOURCE_STAMP`, and the FMU's entry script gives it back to the extracted
sources before it imports them. Where it cannot (a read-only extraction) or the host's CPU differs
from the build machine's, numba recompiles at the first call (about 2 minutes).

The two FMI versions differ only in the entry script (:data:`SCRIPTS`: which face module of the
copy it imports) and in the builder the child process calls (``pythonfmu.FmuBuilder`` or
``pythonfmu3.FmuBuilder``); the copy, its compilation, the check of the unit (:func:`warm_up`), the
robot files, ``requirements.txt`` and the numba cache are the same code. This module imports
neither pythonfmu nor pythonfmu3 (the child does, from the FMI version it builds).

Builds of the same sources share the compiled copy, and with it one numba cache; numba does not
lock its cache index, so two processes compiling the same kernel at once could leave an index
entry naming the other's machine code. :func:`build_fmu` therefore holds an exclusive lock on the
copy (``<package>.lock`` beside it, POSIX ``flock``) while its child compiles and while the cache
is packed: concurrent builds (parallel ``make`` jobs, test workers) wait for each other.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import numpy as np

from .. import __version__
from .._kernels._jit import JIT
from ..estimation import estimate
from ..model.description import load_robot, robot_files
from ..model.environment import SoftSphere
from ..statics.contact import forward_in_contact
from ..statics.forward import forward
from .components import OK, ContactRobotUnit, EnvironmentUnit, EstimatorUnit, RobotUnit

__all__ = ["FMI_VERSIONS", "FMU_LAYERS", "MODELS", "RUNTIME_REQUIREMENTS", "SCRIPTS", "SLAVE_CLASSES", "SOURCE_STAMP",
           "build_cache_dir", "build_fmu", "build_staged", "compiled_copy", "copy_lock", "layer_sources", "package_name",
           "warm_up", "warm_up_path"]

MODELS = {"estimator": "CtrEstimator", "robot": "CtrRobot", "contact": "CtrContactRobot",
          "environment": "CtrEnvironment"}  # unit -> modelIdentifier
# unit -> the name of its slave class, the same in the FMI 2 face (cosim/fmu.py) and the FMI 3 face (cosim/fmu3.py)
SLAVE_CLASSES = {"estimator": "EstimatorSlave", "robot": "RobotSlave", "contact": "ContactRobotSlave",
                 "environment": "EnvironmentSlave"}
FMI_VERSIONS = (2, 3)
RUNTIME_REQUIREMENTS = ("numpy", "scipy", "numba")  # what the shipped model code imports
FMU_LAYERS = ("__init__.py", "errors.py", "model", "_kernels", "statics", "estimation", "cosim")  # what the units run
_HOST_ONLY = ("cosim/ssp.py", "cosim/osp.py")  # the system file writer and the libcosim driver stay out of the copy
SOURCE_STAMP = 1577836800  # s since the epoch (2020-01-01): the modification time of every source of the copy

_PREAMBLE = '''import os
import sys
from pathlib import Path

_COPY = Path(__file__).resolve().parent / {package!r}  # this FMU's copy of the model code
# numba accepts the shipped cache only for sources of the time it was compiled from: give the
# extracted sources that time back before importing them (if the files are read-only, numba
# recompiles at the first call instead)
for _source in _COPY.rglob("*.py"):
    try:
        os.utime(_source, ({stamp}, {stamp}))
    except OSError:
        pass
# a host that already imported the copy (same name, hence the same sources) from another FMU, whose
# extraction may be gone by now, finds the modules it has not imported yet in this FMU's copy
for _name, _module in list(sys.modules.items()):
    if _name.split(".")[0] == {package!r} and isinstance(getattr(_module, "__path__", None), list):
        _directory = str(_COPY.joinpath(*_name.split(".")[1:]))
        if _directory not in _module.__path__:
            _module.__path__.append(_directory)
'''
_CLASS_BODY = '''    """The {unit} unit for robot file {robot}, with {samples} backbone samples per coordinate."""

    robot_file = {robot!r}
    shape_samples = {samples}
    field_degree = {degree}
'''
# the FMU's entry script per FMI version. FMI 2: pythonfmu 0.7.0 takes the deepest Fmi2Slave
# subclass, and its findClass drops a reference to this module's namespace (see
# _give_back_reference in cosim/fmu.py). FMI 3: pythonfmu3 0.3.4 finds the class by a regular
# expression that wants ``Fmi3Slave`` among the bases written on the class line.
SCRIPTS = {
    2: '"""pythonfmu entry point of the ctr-fmu {unit} unit, FMI 2.0 (generated by ctr-fmu build-fmu)."""\n\n'
       + _PREAMBLE + '''
from {package}.cosim.fmu import {base}  # noqa: E402 (after the times are restored)

_NAMESPACE = globals()  # a reference to this namespace, see _give_back_reference in {package}.cosim.fmu


class {model}({base}):
''' + _CLASS_BODY,
    3: '"""pythonfmu3 entry point of the ctr-fmu {unit} unit, FMI 3.0 (generated by ctr-fmu build-fmu '
       '--fmi-version 3)."""\n\n' + _PREAMBLE + '''
from pythonfmu3 import Fmi3Slave  # noqa: E402

from {package}.cosim.fmu3 import {base}  # noqa: E402 (after the times are restored)


class {model}({base}, Fmi3Slave):
''' + _CLASS_BODY,
}
_CHILD = ("import importlib, sys; sys.path[:0] = sys.argv[1:3]; "
          "importlib.import_module(sys.argv[3] + '.cosim.fmubuild').build_staged(*sys.argv[1:])")


def package_name(source: Path) -> str:
    """``ctr_fmu_v<version>_<first 8 hex digits of the SHA-256 of the .py sources of FMU_LAYERS>``."""
    digest = hashlib.sha256()
    for path in layer_sources(source):
        digest.update(path.relative_to(source).as_posix().encode() + b"\0" + path.read_bytes())
    return f"ctr_fmu_v{__version__.replace('.', '_')}_{digest.hexdigest()[:8]}"


def layer_sources(source: Path) -> list[Path]:
    """The ``.py`` files of :data:`FMU_LAYERS` under the package directory ``source``, sorted,
    without the host-only modules."""
    out = []
    for layer in FMU_LAYERS:
        path = source / layer
        out += [path] if path.suffix == ".py" else sorted(path.rglob("*.py"))
    return [path for path in out if path.relative_to(source).as_posix() not in _HOST_ONLY]


def build_cache_dir() -> Path:
    """Where compiled copies are kept between builds: ``$CTR_FMU_BUILD_CACHE``, else
    ``$XDG_CACHE_HOME/ctr-fmu/fmu-build`` (``~/.cache/ctr-fmu/fmu-build``)."""
    if os.environ.get("CTR_FMU_BUILD_CACHE"):
        return Path(os.environ["CTR_FMU_BUILD_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ctr-fmu" / "fmu-build"


def compiled_copy(source: Path, package: str) -> Path:
    """The directory holding ``<package>/``: the renamed copy of the layers of ``source`` the FMU
    runs, its sources stamped with :data:`SOURCE_STAMP`, in the build cache. Made (atomically) if
    absent; the builds compile into its ``__pycache__`` directories, so that only the first build of
    a version of the sources pays for numba's compilation."""
    root = build_cache_dir()
    if not (root / package / "__init__.py").is_file():
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{package}_", dir=root))
        _stage_package(source, tmp / package)
        try:
            os.replace(tmp / package, root / package)
        except OSError:  # another build made it in the meantime
            if not (root / package / "__init__.py").is_file():
                raise
        shutil.rmtree(tmp, ignore_errors=True)
    return root


def build_fmu(unit: str, robot_file, dest, *, shape_samples: int = 50, field_degree: int = 3, fmi_version: int = 2) -> Path:
    """Build ``<dest>/CtrEstimator.fmu``, ``CtrRobot.fmu``, ``CtrContactRobot.fmu`` or
    ``CtrEnvironment.fmu`` (``field_degree`` coefficients of the sphere's force polynomial) for the
    robot file, as an FMI 2.0 (``fmi_version=2``, pythonfmu) or FMI 3.0 (``fmi_version=3``,
    pythonfmu3) co-simulation FMU.

    The build runs in a child interpreter that imports the renamed copy (:func:`compiled_copy`),
    compiles its numba kernels without a practical time limit, then checks the unit with the time
    limits of its solvers; so the calling process imports nothing of the FMU's code, and a cold
    build does not fail for numba's compilation time.
    """
    if unit not in MODELS:
        raise ValueError(f"unit = {unit!r}: must be one of {tuple(MODELS)}")
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version = {fmi_version!r}: must be one of {FMI_VERSIONS}")
    if fmi_version == 3 and importlib.util.find_spec("pythonfmu3") is None:
        raise RuntimeError("FMI 3.0 builds need pythonfmu3: pip install pythonfmu3 (or ctr-fmu[fmi3])")
    robot_file = Path(robot_file)
    load_robot(robot_file)  # a bad robot file fails here, with the loader's message
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    source = Path(__file__).resolve().parents[1]
    package = package_name(source)
    root = compiled_copy(source, package)
    with tempfile.TemporaryDirectory(prefix="ctr_fmu_build_") as tmp:
        stage = Path(tmp)
        for f in robot_files(robot_file):  # the file and those it extends (same directory)
            (stage / f.name).write_bytes(f.read_bytes())
        (stage / "requirements.txt").write_text(
            "# the FMU's model code runs in the host's Python and needs these (the versions it was built with)\n"
            + "".join(f"{name}=={metadata.version(name)}\n" for name in RUNTIME_REQUIREMENTS))
        model = MODELS[unit]
        text = SCRIPTS[fmi_version].format(unit=unit, package=package, base=SLAVE_CLASSES[unit], model=model,
                                           stamp=SOURCE_STAMP, robot=robot_file.name, samples=int(shape_samples),
                                           degree=int(field_degree))
        # the script's module name must differ between builds: a host keeps one module per name, so
        # two FMUs of the same unit with other parameters would otherwise share the first one's class
        files = b"".join(f.read_bytes() for f in robot_files(robot_file))
        digest = hashlib.sha256((text + package).encode() + files).hexdigest()[:8]
        script = f"{model.lower()}_{digest}" if fmi_version == 2 else f"{model.lower()}_fmi3_{digest}"
        (stage / f"{script}.py").write_text(text)
        with copy_lock(root, package):
            done = subprocess.run([sys.executable, "-c", _CHILD, str(stage), str(root), package, unit,
                                   robot_file.name, str(int(shape_samples)), str(dest.resolve()), script,
                                   str(fmi_version)], capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"building the {unit} FMU (FMI {fmi_version}.0) failed:\n{done.stdout}{done.stderr}")
            fmu = dest / f"{model}.fmu"
            _add_numba_cache(fmu, root, package)
    return fmu


@contextmanager
def copy_lock(root: Path, package: str):
    """Hold the exclusive lock of the compiled copy ``root/package`` (module docstring): blocks
    until no other build of the same sources compiles into its numba cache. Where ``fcntl`` is
    missing (Windows) builds are not serialised."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with open(root / f"{package}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _stage_package(source: Path, target: Path) -> None:
    """Copy the sources of :data:`FMU_LAYERS` (no bytecode, no numba cache) to ``target``, each
    with the modification time :data:`SOURCE_STAMP`."""
    for path in layer_sources(source):
        out = target / path.relative_to(source)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(path.read_bytes())
        os.utime(out, (SOURCE_STAMP, SOURCE_STAMP))


def _add_numba_cache(fmu: Path, root: Path, package: str) -> None:
    """Append the compiled copy's numba cache to ``resources/<package>`` (pythonfmu and pythonfmu3
    skip __pycache__); a compiled copy without one is an error (the build compiled it somewhere else:
    the copy keeps its cache in its tree, ``_kernels._jit.IN_TREE_CACHE``)."""
    files = sorted(p for p in (root / package).rglob("__pycache__/*") if p.suffix in (".nbi", ".nbc", ".nbstamp"))
    if JIT and not any(p.suffix == ".nbi" for p in files):
        raise RuntimeError(f"the compiled copy {root / package} holds no numba cache to ship: the build's kernels "
                           "were compiled elsewhere")
    with zipfile.ZipFile(fmu, "a", compression=zipfile.ZIP_DEFLATED) as z:
        for path in files:
            z.write(path, arcname=f"resources/{path.relative_to(root).as_posix()}")


def build_staged(stage: str, root: str, package: str, unit: str, robot: str, shape_samples: str, dest: str,
                 script: str, fmi_version: str = "2") -> None:
    """Child-process half of :func:`build_fmu`, run from the renamed copy in ``root``: compile and
    check the unit (:func:`warm_up`), then let pythonfmu (FMI 2) or pythonfmu3 (FMI 3) write the FMU
    from the script in ``stage``."""
    if int(fmi_version) == 3:
        from pythonfmu3 import FmuBuilder
    else:
        from pythonfmu import FmuBuilder

    stage_dir = Path(stage)
    warm_up(unit, stage_dir / robot, int(shape_samples))
    # pythonfmu 0.7.0 declares canHandleVariableCommunicationStepSize true by default; pythonfmu3
    # 0.3.4 writes false (its default is true, but it writes another option's value): say it
    options = dict(canHandleVariableCommunicationStepSize=True) if int(fmi_version) == 3 else {}
    FmuBuilder.build_FMU(stage_dir / f"{script}.py", dest=dest,
                         project_files=[Path(root) / package, *robot_files(stage_dir / robot), stage_dir / "requirements.txt"],
                         **options)


_COMPILE_TIME = 3600.0  # s: the time limit of the compiling solves, which pay for numba's compilation


def warm_up(unit: str, robot_file: Path, shape_samples: int) -> None:
    """Compile every numba kernel the unit uses (:func:`_compile`), then initialise the unit
    unloaded and take one loaded step in every frame (and estimation method) with the unit's own
    time limits; raises if a call fails."""
    if unit == "environment":
        u = EnvironmentUnit(SoftSphere(centre=(0.0, 0.0, 0.0), radius=0.025, coefficients=(25.0, 2500.0, 1e6)))
        if not _drive(u, [[0.0, 0.0, 0.024], [0.0, 0.0, 0.023]]) or not u.values[u.table.vr("tip_force_z_N")] > 0.0:
            raise RuntimeError(f"warm-up of the environment unit failed: {u.drain()}")
        return
    robot = load_robot(robot_file)
    path = warm_up_path(robot)
    _compile(unit, robot, path)
    if unit == "contact":
        _warm_up_contact(robot, robot_file, path[0][0])
        return
    variants = ([dict(method=m, frame=f) for m in ("lm", "summed") for f in ("local", "spatial")]
                if unit == "estimator" else [dict(frame=f) for f in ("local", "spatial")])
    for variant in variants:
        u = (EstimatorUnit if unit == "estimator" else RobotUnit)(robot_file, shape_samples, **variant)
        inputs = [np.concatenate([q_b, forward(robot, q_b, force, frame=variant["frame"]).tau_b
                                  if unit == "estimator" else force]) for q_b, force in path]
        if not _drive(u, inputs):
            raise RuntimeError(f"warm-up of the {unit} unit ({variant}) failed: {u.drain()}")


def warm_up_path(robot) -> list[tuple[np.ndarray, np.ndarray]]:
    """The warm-up's two ``(q_b, tip force)`` pairs for a robot of N tubes, a quasi-static history
    (as "summed" needs): the robot's nominal insertion with the innermost tube 5 mm, then 4 mm,
    back; the bases rotated by 0.1, -0.1, 0.1, ... rad, then by 0.15, -0.05, 0.15, ... rad;
    unloaded, then a small tip force. For Table I: ``(0.04, 0.075, 0.1, -0.1)`` and
    ``(0.04, 0.076, 0.15, -0.05)``, the two-tube warm-up's."""
    n = robot.n_tubes
    d = np.array(robot.nominal_d, dtype=float)
    back = np.zeros(n)
    back[-1] = 1.0
    odd = np.arange(n) % 2 == 1
    return [(np.concatenate([d - 0.005 * back, np.where(odd, -0.1, 0.1)]), np.zeros(3)),
            (np.concatenate([d - 0.004 * back, np.where(odd, -0.05, 0.15)]), np.array([0.01, -0.01, 0.005]))]


def _compile(unit: str, robot, path) -> None:
    """The solves of the unit's warm-up with a time limit of :data:`_COMPILE_TIME`: the first call
    of each kernel compiles it (minutes in a cold build), which must not count against the solver
    time limits that the check then applies."""
    for frame in ("local", "spatial"):
        cold = forward(robot, path[0][0], path[0][1], frame=frame, max_time=_COMPILE_TIME)
        warm = forward(robot, path[1][0], path[1][1], frame=frame, guess=cold, max_time=_COMPILE_TIME)
        if unit == "estimator":
            for method in ("lm", "summed"):
                estimate(robot, path[1][0], warm.tau_b, method=method, frame=frame, guess=cold, max_time=_COMPILE_TIME)
    if unit == "contact":
        tip = forward(robot, path[0][0], np.zeros(3), frame="spatial", max_time=_COMPILE_TIME).tip_position
        sphere = SoftSphere(centre=tuple(tip + np.array([0.0, 0.0, 0.023])), radius=0.025, coefficients=(25.0, 2500.0, 1e6))
        forward_in_contact(robot, path[0][0], sphere, max_time=_COMPILE_TIME)


def _drive(u, inputs) -> bool:
    """Set each input vector in turn, initialising on the first and stepping on the others; True
    if every call returned OK."""
    statuses = []
    for k, values in enumerate(inputs):
        for name, value in zip(u.table.names("input"), values):
            statuses.append(u.set(u.table.vr(name), value))
        statuses.append(u.initialize() if k == 0 else u.step(0.0, 0.01))
    return all(s == OK for s in statuses)


def _warm_up_contact(robot, robot_file: Path, q_b: np.ndarray) -> None:
    """Two steps of the contact robot pressing 2 mm into a sphere placed on its unloaded tip."""
    tip = forward(robot, q_b, np.zeros(3), frame="spatial").tip_position
    sphere = SoftSphere(centre=tuple(tip + np.array([0.0, 0.0, 0.023])), radius=0.025, coefficients=(25.0, 2500.0, 1e6))
    u = ContactRobotUnit(robot_file, sphere)
    if not _drive(u, [q_b, q_b + 1e-4]) or not abs(u.values[u.table.vr("contact_force_z_N")]) > 0.0:
        raise RuntimeError(f"warm-up of the contact unit failed: {u.drain()}")
