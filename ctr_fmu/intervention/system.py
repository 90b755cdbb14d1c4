"""The intervention's closed loop (stage 3, hybrid position/force control) as an SSP 1.0 system
file, and its run under OSP libcosim (docs/toolchains.md, "The intervention system").

``ctr-fmu build-ssp --system intervention`` runs stages 1 and 2 of the scenario (navigation until
contact, palpation, perception; :mod:`ctr_fmu.intervention.scenario`) and the plan of stage 3
(:func:`ctr_fmu.intervention.control.plan_control`), then writes ``<name>.ssp`` holding

* ``SystemStructure.ssd`` with two FMUs: ``robot``, ``CtrContactRobot.fmu`` (the plant: the GVS
  robot in contact with the true sphere, its reading noise and the contact force it starts from as
  parameters) and ``estimator``, ``CtrEstimator.fmu``; the connections robot ``tau_*`` -> estimator
  and robot ``readings_*`` -> the estimator's ``readings_*`` and ``q_b`` inputs (the wiring that
  pairs readings with their ``q_b`` under any master); the robot's ``q_b`` inputs open (the
  controller's commands) and the estimator's ``tip_force_*_N`` and ``tip_*_m`` outputs declared
  (what the controller reads);
* ``resources/controller.ssv``: the parameters of the controller (SSV 1.0, SI): the perceived
  sphere, the path, the force loop, the path's start;
* ``resources/<robot>.toml`` (and the files it extends): the robot description of the controller's model.

The controller is not an FMU: it is :class:`~ctr_fmu.intervention.hybrid.HybridControllerUnit`, a
unit of the intervention layer (which an FMU does not ship: docs/toolchains.md), configured from the
perception, i.e. from the results of stages 1 and 2. The master that runs the file runs the
controller next to the FMUs: :func:`run_libcosim` (libcosim's fixed-step Jacobi algorithm on the
FMUs, the controller stepped in this process with the same Jacobi timing), :func:`ssp_master`
(:class:`~ctr_fmu.cosim.master.Master`, Jacobi, from the same file).

The FMU plant has no inter-tube friction and is the GVS model, so stages 1 and 2 run with
``plant = "gvs"`` and ``friction_n = 0`` whatever the scenario file says (the rigid-link plant is
an in-process component only).
"""

from __future__ import annotations

import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from ..cosim.components import Component
from ..cosim.fmu import MODELS as FMU_MODELS
from ..cosim.fmu import build_fmu
from ..cosim.master import Master
from ..cosim.osp import output_table, record_outputs
from ..cosim.ssp import parameter_set, system_description
from ..cosim.variables import TIP_FORCE, TIP_POSITION, q_b_rows, reading_std_names, readings_q_b_rows, tau_b_rows
from ..model.description import load_robot, robot_files
from ..statics.forward import forward
from .blas import single_threaded_blas
from .config import MODELS, ScenarioConfig, load_scenario
from .control import ControlPlan, plan_control
from .force_control import design_force_loop
from .hybrid import HybridControllerUnit, PathSpec, contact_parameters
from .perception import Perception
from .scenario import Intervention, configure

__all__ = ["CONTROLLER_SSV", "ELEMENTS", "StageThree", "build_intervention_ssp", "controller_connections",
           "controller_from_parameters", "controller_parameters", "intervention_connections", "prepare", "read_ssp",
           "run_libcosim", "ssp_master"]

ELEMENTS = {"robot": "contact", "estimator": "estimator"}  # SSP element -> FMU unit
CONTROLLER_SSV = "resources/controller.ssv"
ESTIMATOR_SHAPE_SAMPLES = 2  # as stage 3 builds it (ctr_fmu.intervention.control.hybrid_control)
_SSV_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
           "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_SSV_READ = {"Real": float, "Integer": int, "Boolean": lambda text: text == "true", "String": str}


def _names(rows) -> list[str]:
    return [name for name, _, _ in rows]


def intervention_connections(n_tubes: int = 2) -> list[tuple[str, str, str, str]]:
    """``(start element, output, end element, input)`` between the two FMUs of the system file of a
    robot of ``n_tubes`` tubes (its 2N readings and base kinematics)."""
    readings_q_b = _names(readings_q_b_rows(n_tubes))
    links = [("robot", n, "estimator", n) for n in _names(tau_b_rows(n_tubes)) + readings_q_b]
    links += [("robot", paired, "estimator", name) for paired, name in zip(readings_q_b, _names(q_b_rows(n_tubes)))]
    return links


def controller_connections(n_tubes: int = 2) -> list[tuple[str, str, str, str]]:
    """The controller's connections, made by the master that runs the file: its ``q_b`` commands (2N)
    to the robot, the estimator's tip force and position to it."""
    return ([("controller", n, "robot", n) for n in _names(q_b_rows(n_tubes))]
            + [("estimator", n, "controller", n) for n in _names(TIP_FORCE) + _names(TIP_POSITION)])


@dataclass(frozen=True)
class StageThree:
    """What stage 3 starts from: the configured scenario, the stages' job (plant state after the
    approach to the path's start), the perception and the plan."""

    cfg: ScenarioConfig
    job: Intervention
    perception: Perception
    plan: ControlPlan

    @property
    def start_force(self) -> np.ndarray:
        """The true contact force at the path's start (N, spatial): the plant's first solve starts from it."""
        return np.asarray(self.job.plant.tip_force, dtype=float)


def prepare(path=MODELS / "scenario.toml", progress=None) -> StageThree:
    """Stages 1 and 2 of the scenario file with the FMU plant (GVS, no friction), the plan of stage
    3 and the approach to its start, as :func:`ctr_fmu.intervention.control.hybrid_control` does."""
    say = progress or (lambda line: None)
    cfg = configure(load_scenario(path), plant="gvs", friction=0.0)
    with single_threaded_blas():
        job = Intervention(cfg)
        say(f"[1/3] navigation through {len(cfg.waypoints)} way-points (GVS plant, no friction) ...")
        if not job.navigate():
            raise RuntimeError("no contact detected during navigation: stage 3 has no start")
        say(f"[2/3] palpation: {len(cfg.palpation_offsets)} moves ...")
        per = job.palpate()
        say("[3/3] plan of the hybrid control and approach to its start ...")
        plan = plan_control(job, per)
        job.move_to(plan.start.q_b, cfg.steps_per_move, "approach")
    return StageThree(cfg, job, per, plan)


def _coefficient(i: int) -> str:
    """The name of the perceived field's coefficient ``a_i`` (N / m^i)."""
    return "perceived_a0_N" if i == 0 else f"perceived_a{i}_N_per_m{i}"


def controller_parameters(stage: StageThree, robot_name: str) -> dict:
    """The controller's parameters (SI, unit-suffixed; ``path_normal_*`` is a unit vector and
    ``kp_gain``, ``ki_gain`` are the dimensionless loop gains ``k_eff Kp`` and ``k_eff Ki Ts``)."""
    per, plan, cfg = stage.perception, stage.plan, stage.cfg
    values = {"robot": robot_name}
    values |= {f"perceived_centre_{c}_m": float(x) for c, x in zip("xyz", per.centre)}
    values["perceived_radius_m"] = float(per.radius)
    values |= {_coefficient(i): float(a) for i, a in enumerate(per.coefficients)}
    values |= {f"path_normal_{c}": float(x) for c, x in zip("xyz", plan.path.normal)}
    values |= {f"path_semi_axis_{i}_rad": float(a) for i, a in enumerate(plan.path.semi_axes, start=1)}
    values |= {"path_period_s": float(plan.path.period), "desired_force_N": float(plan.path.force),
               "k_eff_N_per_m": float(plan.design.k_eff), "kp_gain": float(cfg.loop_gains[0]),
               "ki_gain": float(cfg.loop_gains[1]), "step_s": float(cfg.control_step)}
    values |= {f"start_{name}": float(v) for name, v in zip(_names(q_b_rows(cfg.robot.n_tubes)), plan.start.q_b)}
    return values


def controller_from_parameters(values: dict, robot_file) -> HybridControllerUnit:
    """The controller of :func:`controller_parameters`' values; its first inverse kinematics starts
    from the forward solve at ``start_*`` under the force the perceived field implies there."""
    robot = load_robot(robot_file)
    n = sum(1 for k in values if k.startswith("perceived_a"))
    coefficients = [values[_coefficient(i)] for i in range(n)]
    path = PathSpec(normal=np.array([values[f"path_normal_{c}"] for c in "xyz"]),
                    semi_axes=(values["path_semi_axis_1_rad"], values["path_semi_axis_2_rad"]),
                    period=values["path_period_s"], force=values["desired_force_N"])
    design = design_force_loop(values["k_eff_N_per_m"], values["step_s"], values["kp_gain"], values["ki_gain"])
    centre = np.array([values[f"perceived_centre_{c}_m"] for c in "xyz"])
    unit = HybridControllerUnit(robot, centre, values["perceived_radius_m"], coefficients, path, design, None)
    q_b = np.array([values[f"start_{name}"] for name in _names(q_b_rows(robot.n_tubes))])
    force = unit.field_magnitude(unit.radius - unit.distance) * path.direction(0.0)
    start = forward(robot, q_b, force, frame="spatial")
    if not start.converged:
        raise RuntimeError(f"the controller's start does not solve: {start.message}")
    unit.start_eq = start
    return unit


def _ssv_value(value):
    return value if isinstance(value, (bool, int, str)) else float(value)


def build_intervention_ssp(path, dest, progress=None) -> Path:
    """Run :func:`prepare` on the scenario file ``path``, build the two FMUs and write
    ``<dest>/<scenario name>.ssp`` (see the module docstring); returns its path."""
    stage = prepare(path, progress)
    cfg = stage.cfg
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    sources = {element: f"resources/{FMU_MODELS[unit]}.fmu" for element, unit in ELEMENTS.items()}
    robot_name = f"resources/{Path(cfg.robot_file).name}"
    n = cfg.robot.n_tubes
    robot = contact_parameters(cfg.sphere, cfg.reading_std_mean, cfg.noise_seed + 1, stage.start_force, n)
    estimator = {"frame": "spatial", "method": stage.job.method}
    if np.all(cfg.reading_std_mean > 0):
        estimator |= dict(zip(reading_std_names(n), cfg.reading_std_mean.tolist()))
    parameters = {"robot": {k: _ssv_value(v) for k, v in robot.items()},
                  "estimator": {k: _ssv_value(v) for k, v in estimator.items()}}
    ssd = system_description(cfg.name, sources, intervention_connections(n), parameters, cfg.duration, cfg.control_step,
                             open_inputs={"robot": _names(q_b_rows(n))},
                             open_outputs={"estimator": _names(TIP_FORCE) + _names(TIP_POSITION)})
    out = dest / f"{cfg.name}.ssp"
    with tempfile.TemporaryDirectory(prefix="ctr_fmu_ssp_") as tmp:
        fmus = {"robot": build_fmu("contact", cfg.robot_file, Path(tmp) / "robot",
                                   field_degree=len(cfg.sphere.coefficients)),
                "estimator": build_fmu("estimator", cfg.robot_file, Path(tmp) / "estimator",
                                       shape_samples=ESTIMATOR_SHAPE_SAMPLES)}
        with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            z.writestr(CONTROLLER_SSV, parameter_set("controller", controller_parameters(stage, robot_name)))
            for f in robot_files(cfg.robot_file):  # the file and those it extends (same directory)
                z.write(f, arcname=f"resources/{f.name}")
            for element, fmu in fmus.items():
                z.write(fmu, arcname=sources[element])
    return out


def _parameter_values(pset) -> dict:
    values = {}
    for p in pset.iterfind(".//ssv:Parameter", _SSV_NS):
        (typed,) = list(p)
        values[p.get("name")] = _SSV_READ[typed.tag.split("}")[1]](typed.get("value"))
    return values


def read_ssp(ssp_path) -> dict:
    """What a master needs from an intervention system file: ``{"name", "stop_time", "step",
    "components": {element: (FMU path in the archive, parameters)}, "connections": [...],
    "controller": parameters}`` (values in SI, as written)."""
    with zipfile.ZipFile(ssp_path) as z:
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
        controller = _parameter_values(ElementTree.fromstring(z.read(CONTROLLER_SSV)))
    components = {}
    for c in ssd.iterfind(".//ssd:Component", _SSV_NS):
        pset = c.find(".//ssv:ParameterSet", _SSV_NS)
        components[c.get("name")] = (c.get("source"), {} if pset is None else _parameter_values(pset))
    links = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in ssd.iterfind(".//ssd:Connection", _SSV_NS)]
    experiment = ssd.find("ssd:DefaultExperiment", _SSV_NS)
    step = next(e for e in experiment.iter() if e.tag.endswith("FixedStepAlgorithm")).get("baseStepSize")
    return {"name": ssd.get("name"), "stop_time": float(experiment.get("stopTime")), "step": float(step),
            "components": components, "connections": links, "controller": controller}


def _controller(ssp_path, workdir: Path) -> HybridControllerUnit:
    system = read_ssp(ssp_path)
    with zipfile.ZipFile(ssp_path) as z:
        z.extractall(workdir, [n for n in z.namelist() if n.endswith(".toml")])
    robot_file = Path(workdir) / system["controller"]["robot"]
    return controller_from_parameters(system["controller"], robot_file)


def ssp_master(ssp_path, workdir) -> Master:
    """:class:`~ctr_fmu.cosim.master.Master` (Jacobi, the file's step) of an intervention system file:
    the controller (a component, from ``controller.ssv``), then the file's FMUs (extracted to
    ``workdir``) with their parameter bindings, the file's connections and the controller's."""
    workdir = Path(workdir)
    system = read_ssp(ssp_path)
    m = Master(system["step"], algorithm="jacobi", on_fault="stop")
    controller = _controller(ssp_path, workdir)
    m.add_component("controller", Component(controller))
    with zipfile.ZipFile(ssp_path) as z:
        for element, (source, parameters) in system["components"].items():
            m.add_fmu(element, z.extract(source, workdir / element), parameters)
    for start, out, end, inp in system["connections"] + controller_connections(controller.robot.n_tubes):
        m.connect(start, end, [(out, inp)])
    return m


def run_libcosim(ssp_path, steps: int | None = None, verbose: bool = False) -> dict[str, np.ndarray]:
    """Run an intervention system file under OSP libcosim for ``steps`` communication steps (default:
    to the file's stop time): ``{"time": ..., "<element>.<output>": ...}`` for the robot, the
    estimator and the controller, one row per communication point after the initial one (rows 1..n
    of :func:`ssp_master`'s log).

    libcosim steps the FMUs with its fixed-step algorithm (Jacobi); the controller runs in this
    process with the same timing: over the step from ``t`` the robot gets the controller's command of
    ``t`` (through an override manipulator) and the controller the estimator's outputs at ``t``
    (through a last-value observer)."""
    import gc

    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    system = read_ssp(ssp_path)
    h = system["step"]
    n_steps = round(system["stop_time"] / h) if steps is None else int(steps)
    log_output_level(CosimLogLevel.DEBUG if verbose else CosimLogLevel.WARNING)
    with tempfile.TemporaryDirectory(prefix="ctr_fmu_libcosim_") as tmp:
        unit = _controller(ssp_path, Path(tmp))
        q_names = _names(q_b_rows(unit.robot.n_tubes))
        controller = Component(unit, "controller")
        table = controller.variables
        ctrl_in = [table.vr(n) for n in _names(TIP_FORCE) + _names(TIP_POSITION)]
        ctrl_out = table.names("output")
        ctrl_out_vrs = [table.vr(n) for n in ctrl_out]
        q_index = [ctrl_out.index(n) for n in q_names]
        controller.instantiate()
        controller.setupExperiment(startTime=0.0, stopTime=n_steps * h)
        controller.enterInitializationMode()
        controller.exitInitializationMode()
        command = controller.getReal(ctrl_out_vrs)

        execution = CosimExecution.from_ssp_file(str(Path(ssp_path)), step_size=round(h * 1e9))
        observer = CosimObserver.create_last_value()
        initial = CosimObserver.create_time_series()  # the estimator's outputs at initialisation (step 0)
        manipulator = CosimManipulator.create_override()
        execution.add_observer(observer)
        execution.add_observer(initial)
        execution.add_manipulator(manipulator)
        try:
            outputs = output_table(execution)
            robot = execution.slave_index_from_instance_name("robot")
            estimator = execution.slave_index_from_instance_name("estimator")
            robot_vrs = {v.name.decode(): v.reference for v in execution.slave_variables(robot)}
            robot_q = [robot_vrs[n] for n in q_names]
            estimator_vrs = {v.name.decode(): v.reference for v in execution.slave_variables(estimator)}
            read_vrs = [estimator_vrs[n] for n in _names(TIP_FORCE) + _names(TIP_POSITION)]
            for vr in read_vrs:
                initial.start_time_series(estimator, vr, CosimVariableType.REAL)
            for vr, j in zip(robot_q, q_index):
                execution.real_initial_value(robot, vr, command[j])
            rows: dict[str, list] = {"time": []}
            for k in range(n_steps):
                t = k * h
                manipulator.slave_real_values(robot, robot_q, [command[j] for j in q_index])
                seen = observer.last_real_values(estimator, read_vrs) if k else None  # the estimator at t
                if not execution.step():  # the first step initialises the FMUs first
                    raise RuntimeError(f"libcosim: the step from t = {t:.9g} s failed")
                if not k:
                    seen = []
                    for vr in read_vrs:
                        _, step_numbers, samples = initial.time_series_real_samples(estimator, vr, from_step=0, sample_count=2)
                        if not step_numbers or step_numbers[0] != 0:
                            raise RuntimeError("libcosim recorded no initial value of the estimator's outputs")
                        seen.append(samples[0])
                controller.setReal(ctrl_in, list(seen))
                controller.doStep(t, h)
                command = controller.getReal(ctrl_out_vrs)
                rows["time"].append(t + h)
                for name, value in zip(ctrl_out, command):
                    rows.setdefault(f"controller.{name}", []).append(value)
                record_outputs(observer, outputs, rows)
            return {name: np.array(values) for name, values in rows.items()}
        finally:
            del observer, initial, manipulator, execution
            gc.collect()
            controller.terminate()
            controller.freeInstance()
