"""Command line of the co-simulation: ``ctr-fmu build-fmu``, ``ctr-fmu build-ssp`` and ``ctr-fmu cosim``.

``build-fmu`` writes ``CtrEstimator.fmu``, ``CtrRobot.fmu``, ``CtrContactRobot.fmu`` or
``CtrEnvironment.fmu``, FMI 2.0 or (``--fmi-version 3``) FMI 3.0 (:mod:`ctr_fmu.cosim.fmubuild`);
``build-ssp`` writes the scenario's system as an SSP 1.0 archive
(:mod:`ctr_fmu.cosim.ssp`). ``cosim`` runs a scenario file
(``models/scenario-palpate.toml``): the robot unit, the soft sphere and the estimator unit under
the :class:`~ctr_fmu.cosim.master.Master`, streaming every logged signal to a CSV (and the faults
and log lines to an events file) as it runs, then plots the true (robot input) against the
estimated tip force to a PNG. ``--faults`` injects the faults of a faults file
(``models/faults-palpate.toml``) into the units' inputs; ``--resume`` continues a logged run from
its last row (:meth:`~ctr_fmu.cosim.master.Master.resume`). Units are converted here, at the edge.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cosim.components import Component, EnvironmentUnit, EstimatorUnit, RobotUnit
from ..cosim.injection import Injection
from ..cosim.master import ALGORITHMS, FAULT_POLICIES, CosimResult, Master
from ..cosim.runlog import events_path
from ..cosim.variables import TIP_FORCE, TIP_POSITION, q_b_rows, readings_q_b_rows, tau_b_rows
from ..errors import InvalidInputError, check_finite
from ..model.description import load_robot, read_toml
from ..model.environment import SoftSphere
from ..model.shipped import model_path, shipped_models

__all__ = ["MODELS", "SYSTEMS", "Scenario", "add_parsers", "cmd_build_fmu", "cmd_build_ssp", "cmd_cosim", "load_faults",
           "load_scenario", "plot_forces", "scenario_master", "trajectory_keys"]

MODELS = shipped_models()
_TOP_KEYS = {"name", "robot", "step_s", "stop_time_s", "algorithm", "method", "shape_samples", "on_fault",
             "retries", "trajectory", "sphere"}
_SPHERE_KEYS = {"centre_mm", "radius_mm", "force_coefficients_n_per_m_i"}
_FAULT_KEYS = {"unit", "input", "start_s", "stop_s", "value", "offset"}


@dataclass(frozen=True)
class Scenario:
    """A palpation scenario in SI units: waypoints ``times`` (s) and ``q_b`` rows (m, rad), each of
    the 2N base kinematics ``D1..DN, a1..aN`` of the robot file's N tubes."""

    name: str
    robot_file: Path
    step: float
    stop_time: float
    algorithm: str
    method: str
    shape_samples: int
    on_fault: str
    retries: int
    times: tuple[float, ...]
    q_b: tuple[tuple[float, ...], ...]
    sphere: SoftSphere

    @property
    def n_tubes(self) -> int:
        """N, the robot file's number of tubes (the trajectory has 2N columns)."""
        return len(self.q_b[0]) // 2

    def q_b_signal(self, j: int):
        """``t -> q_b[j](t)``, linear between the waypoints and held outside them."""
        column = np.array([row[j] for row in self.q_b])
        return lambda t: float(np.interp(t, self.times, column))


def _numbers(table: dict, key: str, where: str, scale: float = 1.0) -> tuple[float, ...]:
    if key not in table:
        raise InvalidInputError(f"{where}.{key}", "(missing)", "present")
    values = table[key] if isinstance(table[key], list) else [table[key]]
    return tuple(check_finite(f"{where}.{key}[{i}]", v) * scale for i, v in enumerate(values))


def _choice(table: dict, key: str, options, default):
    value = table.get(key, default)
    if value not in options:
        raise InvalidInputError(f"scenario.{key}", value, f"one of {tuple(options)}")
    return value


def trajectory_keys(n_tubes: int) -> tuple[tuple[str, float], ...]:
    """The trajectory's columns for N tubes and their scale to SI: ``d1_mm..dN_mm`` (1e-3),
    ``a1_deg..aN_deg`` (pi / 180)."""
    return (tuple((f"d{j}_mm", 1e-3) for j in range(1, n_tubes + 1))
            + tuple((f"a{j}_deg", math.pi / 180) for j in range(1, n_tubes + 1)))


def load_scenario(path, robot=None) -> Scenario:
    """Read a scenario file (unit-suffixed keys, see ``models/scenario-palpate.toml``). The
    trajectory has one column per base kinematic of the robot file's N tubes (:func:`trajectory_keys`);
    ``robot``: a robot file replacing the scenario's ``robot`` (a path, or a shipped ``models/NAME``)."""
    path = model_path(path)
    data = read_toml(path, "scenario file")
    extra = sorted(set(data) - _TOP_KEYS)
    if extra:
        raise InvalidInputError(f"scenario.{extra[0]}", "(unknown key)", f"one of {sorted(_TOP_KEYS)}")
    robot_file = model_path(robot) if robot is not None else path.parent / data.get("robot", "table1.toml")
    n_tubes = load_robot(robot_file).n_tubes
    keys = trajectory_keys(n_tubes)
    trajectory, sphere = data.get("trajectory", {}), data.get("sphere", {})
    extra = sorted(set(trajectory) - {"time_s"} - {k for k, _ in keys})
    if extra:
        raise InvalidInputError(f"scenario.trajectory.{extra[0]}", "(unknown key)",
                                f"one of time_s, {', '.join(k for k, _ in keys)} (the robot file {robot_file.name} "
                                f"has {n_tubes} tubes)")
    extra = sorted(set(sphere) - _SPHERE_KEYS)
    if extra:
        raise InvalidInputError(f"scenario.{extra[0]}", "(unknown key)", "a key of the example scenario")
    missing = [k for k, _ in keys if k not in trajectory]
    if missing:
        raise InvalidInputError(f"scenario.trajectory.{missing[0]}", "(missing)",
                                f"present: one column per base kinematic of the {n_tubes} tubes of {robot_file.name} "
                                f"({', '.join(k for k, _ in keys)})")
    times = _numbers(trajectory, "time_s", "scenario.trajectory")
    columns = [_numbers(trajectory, key, "scenario.trajectory", scale) for key, scale in keys]
    if any(len(c) != len(times) for c in columns) or any(b <= a for a, b in zip(times, times[1:])):
        raise InvalidInputError("scenario.trajectory", "(waypoints)",
                                f"increasing time_s and one value per time in each of {', '.join(k for k, _ in keys)}")
    step = _numbers(data, "step_s", "scenario")[0]
    stop_time = _numbers(data, "stop_time_s", "scenario")[0]
    samples = data.get("shape_samples", 20)
    if not isinstance(samples, int) or samples < 2:
        raise InvalidInputError("scenario.shape_samples", samples, "an integer >= 2")
    retries = data.get("retries", 0)
    if not isinstance(retries, int) or retries < 0:
        raise InvalidInputError("scenario.retries", retries, "an integer >= 0")
    if not step > 0 or not stop_time > 0:
        raise InvalidInputError("scenario.step_s", step, "> 0, with stop_time_s > 0")
    return Scenario(
        name=str(data.get("name", path.stem)), robot_file=robot_file,
        step=step, stop_time=stop_time, algorithm=_choice(data, "algorithm", ALGORITHMS, "gauss-seidel"),
        method=_choice(data, "method", ("lm", "summed"), "lm"), shape_samples=samples,
        on_fault=_choice(data, "on_fault", FAULT_POLICIES, "stop"), retries=retries, times=times,
        q_b=tuple(zip(*columns)),
        sphere=SoftSphere(centre=_numbers(sphere, "centre_mm", "scenario.sphere", 1e-3),
                          radius=_numbers(sphere, "radius_mm", "scenario.sphere", 1e-3)[0],
                          coefficients=_numbers(sphere, "force_coefficients_n_per_m_i", "scenario.sphere")))


def load_faults(path) -> tuple[tuple[str, str, Injection], ...]:
    """Read a faults file: ``[[fault]]`` tables with ``unit``, ``input`` (a unit-suffixed input
    name), ``start_s``, ``stop_s`` and ``value`` (SI, ``nan`` allowed) or ``offset``."""
    path = Path(path)
    data = read_toml(path, "faults file")
    if set(data) - {"fault"}:
        raise InvalidInputError(f"faults.{min(set(data) - {'fault'})}", "(unknown key)", "fault")
    faults = []
    for k, table in enumerate(data.get("fault", [])):
        where = f"faults.fault[{k}]"
        extra = sorted(set(table) - _FAULT_KEYS)
        if extra:
            raise InvalidInputError(f"{where}.{extra[0]}", "(unknown key)", f"one of {sorted(_FAULT_KEYS)}")
        for key in ("unit", "input"):
            if not isinstance(table.get(key), str):
                raise InvalidInputError(f"{where}.{key}", table.get(key, "(missing)"), "a unit or input name")
        times = [_numbers(table, key, where)[0] for key in ("start_s", "stop_s")]
        change = {}
        for key in ("value", "offset"):
            if key in table:
                if isinstance(table[key], bool) or not isinstance(table[key], (int, float)):
                    raise InvalidInputError(f"{where}.{key}", table[key], "a number, in the SI unit of the input")
                change[key] = float(table[key])
        faults.append((table["unit"], table["input"], Injection(*times, **change)))
    return tuple(faults)


WIRINGS = ("signals", "readings")


def scenario_master(scenario: Scenario, fmu_dir=None, faults=(), wiring: str = "signals") -> Master:
    """The master of a scenario: robot -> environment -> estimator, all tip forces spatial.

    With ``fmu_dir`` (holding ``CtrRobot.fmu`` and ``CtrEstimator.fmu`` built with the scenario's
    robot and shape samples, which they ship) the two model units are the FMUs, else the in-process
    components. ``faults``: ``(unit, input, Injection)`` triples (:func:`load_faults`).

    ``wiring``: where the estimator's ``q_b`` comes from. ``"signals"``: the trajectory, as the
    robot's, with the robot's ``readings_*`` outputs connected to the estimator's ``readings_*``
    inputs so that it flags readings of another ``q_b`` (every moving step under Jacobi);
    ``"readings"``: the robot's ``readings_*`` outputs, the ``q_b`` its readings belong to (the
    wiring of the SSP file, consistent under any master).
    """
    if wiring not in WIRINGS:
        raise InvalidInputError("wiring", wiring, f"one of {WIRINGS}")
    m = Master(scenario.step, algorithm=scenario.algorithm, on_fault=scenario.on_fault, retries=scenario.retries)
    robot_file, n = scenario.robot_file.resolve(), scenario.shape_samples
    if fmu_dir is None:
        m.add_component("robot", Component(RobotUnit(robot_file, n)), {"frame": "spatial"})
    else:
        m.add_fmu("robot", Path(fmu_dir) / "CtrRobot.fmu", {"frame": "spatial"})
    m.add_component("environment", Component(EnvironmentUnit(scenario.sphere)))
    parameters = {"frame": "spatial", "method": scenario.method}
    if fmu_dir is None:
        m.add_component("estimator", Component(EstimatorUnit(robot_file, n)), parameters)
    else:
        m.add_fmu("estimator", Path(fmu_dir) / "CtrEstimator.fmu", parameters)
    q_b, readings_q_b = q_b_rows(scenario.n_tubes), readings_q_b_rows(scenario.n_tubes)
    for j, (name, _, _) in enumerate(q_b):
        m.set_input("robot", name, scenario.q_b_signal(j))
        if wiring == "signals":
            m.set_input("estimator", name, scenario.q_b_signal(j))
    m.connect("robot", "environment", [name for name, _, _ in TIP_POSITION])
    m.connect("environment", "robot", [name for name, _, _ in TIP_FORCE])
    m.connect("robot", "estimator", [name for name, _, _ in tau_b_rows(scenario.n_tubes) + readings_q_b])
    if wiring == "readings":
        m.connect("robot", "estimator", [(paired, name) for (paired, _, _), (name, _, _) in zip(readings_q_b, q_b)])
    for k, (unit, name, injection) in enumerate(faults):
        try:
            m.inject(unit, name, injection)
        except InvalidInputError:
            raise
        except ValueError as exc:
            raise InvalidInputError(f"faults.fault[{k}]", f"{unit}.{name}", f"a Real input of a unit ({exc})") from None
    return m


def plot_forces(result: CosimResult, path, title: str) -> Path:
    """True (the robot's input) and estimated tip force, per spatial component, against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for c, color in zip("xyz", ("tab:blue", "tab:orange", "tab:green")):
        true, est = result[f"robot.tip_force_{c}_N"], result[f"estimator.tip_force_{c}_N"]
        axes[0].plot(result.time, true, color=color, lw=2.5, alpha=0.5, label=f"true F{c}")
        axes[0].plot(result.time, est, color=color, ls="--", lw=1.2, label=f"estimated F{c}")
        axes[1].semilogy(result.time, np.abs(est - true) + 1e-18, color=color, label=f"|error F{c}|")
    axes[0].set_ylabel("tip force (N, spatial)")
    axes[0].set_title(title)
    axes[0].legend(ncol=2, fontsize=8)
    axes[1].set_ylabel("|error| (N)")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _reported(command):
    """Run a command; a missing or malformed file, or a failed FMU build, is an error message and
    exit code 2 (InvalidInputError is reported by ctr-fmu's main the same way)."""
    @functools.wraps(command)
    def run(args) -> int:
        try:
            return command(args)
        except (OSError, RuntimeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

    return run


@_reported
def cmd_build_fmu(args) -> int:
    """ctr-fmu build-fmu: write the FMU and print its path."""
    from ..cosim.fmubuild import build_fmu

    path = build_fmu(args.unit, args.robot, args.out, shape_samples=args.shape_samples, field_degree=args.field_degree,
                     fmi_version=args.fmi_version)
    print(path)
    return 0


SYSTEMS = ("palpation", "intervention")


@_reported
def cmd_build_ssp(args) -> int:
    """ctr-fmu build-ssp: write <out>/<name>.ssp and print its path: the palpation scenario's system
    and its three FMUs, or (``--system intervention``) the intervention's closed loop of stage 3
    (:mod:`ctr_fmu.intervention.system`), after running its stages 1 and 2."""
    if args.system == "intervention":
        from ..intervention.system import build_intervention_ssp

        scenario = args.scenario or str(MODELS / "scenario.toml")
        print(build_intervention_ssp(scenario, args.out, progress=lambda line: print(line, file=sys.stderr)))
        return 0
    from ..cosim.ssp import build_ssp

    print(build_ssp(load_scenario(args.scenario or str(MODELS / "scenario-palpate.toml")), args.out))
    return 0


@_reported
def cmd_cosim(args) -> int:
    """ctr-fmu cosim: run (or with --resume continue) the scenario streaming <name>.csv and
    <name>.events.jsonl, plot <name>.png; exit code 1 on a fault."""
    scenario = load_scenario(args.scenario, args.robot)
    if args.on_fault is not None:
        scenario = dataclasses.replace(scenario, on_fault=args.on_fault)
    faults = load_faults(args.faults) if args.faults else ()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ctr_fmu_cosim_") as tmp:
        fmu_dir = None
        if args.fmu:
            from ..cosim.fmu import build_fmu

            fmu_dir = Path(tmp)
            for unit in ("robot", "estimator"):
                build_fmu(unit, scenario.robot_file, fmu_dir, shape_samples=scenario.shape_samples)
        csv_path = out / f"{scenario.name}.csv"
        master = scenario_master(scenario, fmu_dir, faults)
        result = (master.resume(csv_path, scenario.stop_time) if args.resume
                  else master.run(0.0, scenario.stop_time, log=csv_path))
    face = "FMUs" if args.fmu else "Python components"
    png_path = plot_forces(result, out / f"{scenario.name}.png",
                           f"{scenario.name}: true vs estimated tip force ({scenario.algorithm}, {face})")
    good = np.all([result[f"{u}.status"] == 0 for u in ("robot", "environment", "estimator")], axis=0) \
        if len(result.time) else np.zeros(0, bool)  # rows without a discarded step
    true = np.column_stack([result[f"robot.tip_force_{c}_N"][good] for c in "xyz"]) if good.any() else np.zeros((0, 3))
    estimated = np.column_stack([result[f"estimator.tip_force_{c}_N"][good] for c in "xyz"]) if good.any() else true
    error = float(np.max(np.abs(estimated - true))) if len(true) else math.nan
    peak = float(np.max(np.linalg.norm(true, axis=1))) if len(true) else math.nan
    rows = "" if good.all() else f" (over the {good.sum()} of {len(good)} rows without a discarded step)"
    print(f"{scenario.name}: {len(result.time) - 1} steps of {scenario.step:g} s ({scenario.algorithm}, {face}), "
          f"peak contact force {peak:.4f} N, max |estimated - true| {error:.2e} N{rows}")
    for fault in result.faults:
        print(f"fault: {fault}", file=sys.stderr)
    print(f"signals written to {csv_path}, faults and log lines to {events_path(csv_path)}, plot to {png_path}",
          file=sys.stderr)
    return 0 if result.completed and not result.faults else 1


def add_parsers(subparsers) -> None:
    """Register ``build-fmu``, ``build-ssp`` and ``cosim`` on the ``ctr-fmu`` argument parser's subparsers."""
    p = subparsers.add_parser("build-fmu", help="build the estimator, robot, contact-robot or environment unit as an "
                                                "FMI 2.0 (default) or FMI 3.0 co-simulation FMU")
    p.add_argument("--unit", choices=("estimator", "robot", "contact", "environment"), required=True,
                   help="contact: the robot pressing on a soft sphere (sphere, noise and start are parameters); "
                        "environment: the soft sphere alone")
    p.add_argument("--robot", default=str(MODELS / "table1.toml"), help="robot description file (TOML), shipped inside")
    p.add_argument("-o", "--out", default="dist", help="output directory (default: dist)")
    p.add_argument("--shape-samples", type=int, default=50, help="backbone samples per coordinate (default: 50)")
    p.add_argument("--field-degree", type=int, default=3,
                   help="contact unit: number of coefficients a_1..a_n of the sphere's force polynomial (default: 3)")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                   help="2: FMI 2.0 (pythonfmu), the shape as 3 x n scalars shape_{x,y,z}_m[i]; 3: FMI 3.0 (pythonfmu3), "
                        "the shape as one Float64 array shape_m of n x 3 (default: 2)")
    p.set_defaults(func=cmd_build_fmu)

    p = subparsers.add_parser("build-ssp", help="write a system as an SSP 1.0 archive holding its FMUs: the palpation "
                                                "scenario's (robot, soft sphere, estimator) or the intervention's closed loop")
    p.add_argument("--system", choices=SYSTEMS, default="palpation",
                   help="palpation (default): a palpation scenario file; intervention: an intervention scenario file, "
                        "whose stages 1 and 2 run first (contact robot and estimator FMUs, the controller's parameters)")
    p.add_argument("--scenario", default=None,
                   help="scenario file (TOML; default: models/scenario-palpate.toml, or models/scenario.toml for "
                        "--system intervention)")
    p.add_argument("-o", "--out", default="dist", help="output directory (default: dist)")
    p.set_defaults(func=cmd_build_ssp)

    p = subparsers.add_parser("cosim", help="co-simulate a scenario: robot unit -> soft sphere -> estimator unit")
    p.add_argument("--scenario", default=str(MODELS / "scenario-palpate.toml"), help="scenario file (TOML)")
    p.add_argument("--robot", default=None,
                   help="robot description file (TOML) replacing the scenario's robot; the scenario's trajectory must "
                        "name its N tubes (d1_mm..dN_mm, a1_deg..aN_deg)")
    p.add_argument("--out", default="out", help="directory for <name>.csv and <name>.png (default: out)")
    p.add_argument("--fmu", action="store_true", help="build and run the robot and estimator as FMUs")
    p.add_argument("--faults", help="faults file (TOML, [[fault]] tables) to inject into the units' inputs")
    p.add_argument("--on-fault", choices=FAULT_POLICIES, help="override the scenario's on_fault (stop or continue)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run logged in <out>/<name>.csv (e.g. stopped by a fault) from its last row")
    p.set_defaults(func=cmd_cosim)
