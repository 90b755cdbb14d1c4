"""The co-simulation units and their in-process FMI 2 face.

A *unit* is the step logic of one variable table (:mod:`ctr_fmu.cosim.variables`), free of any FMI
library: it holds its values by value reference and answers ``set``, ``initialize`` and ``step``
with an FMI status and log lines, never with an exception.

* :class:`EstimatorUnit`: ``q_b`` and the 2N base-load readings in, tip force, tip and shape out
  (:class:`ctr_fmu.EstimatorTracker`, warm-started from its last good estimate). Its optional
  ``readings_*`` inputs take the ``q_b`` the readings belong to (a robot unit's ``readings_*``
  outputs): once a master sets them, every step checks them against the ``q_b`` inputs, and a
  difference above :data:`~ctr_fmu.cosim.variables.PAIRING_TOL` (a Jacobi master feeding the
  readings of ``q_b(t - h)`` with ``q_b(t)``) is flagged: ``readings_paired`` False and fmi2Warning.
* :class:`RobotUnit`: ``q_b`` and the tip force in, the readings, the ``q_b`` they belong to
  (``readings_*``), tip and shape out (:func:`ctr_fmu.forward`, warm-started from its last equilibrium).
* :class:`EnvironmentUnit`: the tip position in, the soft sphere's contact force out (seed eqs. 18-20).
* :class:`ContactRobotUnit`: ``q_b`` in, the robot pressing on a soft sphere: the base-load
  readings (with sensor noise), tip and true contact force out
  (:func:`ctr_fmu.statics.contact.forward_in_contact`, warm-started from its last equilibrium).

The model units follow the number of tubes N of the robot file they are made for (read once, at
construction: the variables are structural): ``D1_m..DN_m, a1_rad..aN_rad`` in,
``tau_D1_N..tau_DN_N, tau_a1_Nm..tau_aN_Nm`` (and ``readings_*``) in or out, the q_b inputs
starting at the robot's nominal insertion, unrotated (two tubes: the seed's Table II values);
a ``robot_file`` parameter naming a robot of another N is refused at initialisation.

Initialisation mode: the outputs are defined there, as FMI 2 allows a master to read them: the
first read after an input or parameter changed solves for the current inputs (from the unloaded
state, so the result does not depend on how often a master reads), and ``exitInitializationMode``
keeps that solution if nothing changed since.

Faults: a NaN or infinite input is flagged when it is set and, like an infeasible ``q_b``, rejected
by the next step; a solve that does not converge or raises is reported. Either way the step returns
``fmi2Discard`` with a log line naming the time and the cause, the physical outputs keep the last
good values, and the ``converged`` output turns False until a step succeeds again. The unit stays
usable: the next step (for example a retry with a smaller input increment) starts from its last
good state.

:class:`Component` runs a unit in-process behind the method names and the FMI 2 co-simulation call
sequence of fmpy's ``FMU2Slave``, so that a master written for fmpy drives it unchanged; the FMU
(:mod:`ctr_fmu.cosim.fmu`) runs the same unit behind pythonfmu, and the FMI 3 FMU
(:mod:`ctr_fmu.cosim.fmu3`) behind pythonfmu3, which is why all three give identical numbers.
:func:`fmu_unit` makes the unit of each FMU.
"""

from __future__ import annotations

import math
import traceback
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError, check_finite
from ..estimation.tracker import EstimatorTracker
from ..model.conventions import FRAMES, METHODS
from ..model.description import load_robot
from ..model.environment import SoftSphere
from ..statics.contact import forward_in_contact
from ..statics.forward import forward
from .variables import (
    PAIRING_TOL,
    TYPES,
    VariableTable,
    contact_robot_table,
    environment_table,
    estimator_table,
    q_b_rows,
    q_b_start,
    reading_std_names,
    readings_q_b_rows,
    robot_table,
)

__all__ = ["Component", "ContactRobotUnit", "EnvironmentUnit", "EstimatorUnit", "LOG_CATEGORIES",
           "RobotUnit", "STATUS_LABELS", "StepFailure", "UNIT_DESCRIPTIONS", "Unit", "fmu_unit"]

OK, WARNING, DISCARD, ERROR, FATAL = range(5)  # fmi2Status
STATUS_LABELS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL")
LOG_CATEGORIES = ("logAll", "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal")
fmi2Terminated, fmi2LastSuccessfulTime = 3, 2  # fmi2StatusKind


class StepFailure(Exception):
    """A solve that did not converge, with the residual it reached."""

    def __init__(self, message: str, residual_norm: float = math.nan):
        super().__init__(message)
        self.residual_norm = residual_norm


def _coerce(type_: str, value):
    """``value`` as the Python value of an FMI type (bytes are decoded for String)."""
    if type_ == "Real":
        return float(value)
    if type_ == "Integer":
        if int(value) != value:
            raise ValueError(f"{value!r} is not an integer")
        return int(value)
    if type_ == "Boolean":
        return bool(value)
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


class Unit:
    """FMI-agnostic step logic of one variable table. Subclasses provide ``_configure`` and ``_solve``.

    ``values[vr]`` holds every variable; outputs start as NaN (Real) or False (Boolean) until the
    initial solve (see :meth:`refresh` for initialisation mode). ``drain()`` hands the log lines
    ``(status, message)`` to the face.
    """

    def __init__(self, table: VariableTable, resources=None):
        self.table = table
        self.resources = None if resources is None else Path(resources)
        self._inputs = table.vrs("input")
        outputs = table.vrs("output")
        if not outputs or outputs != tuple(range(outputs[0], len(table))):
            raise ValueError(f"unit {table.unit}: its table must end with its outputs")
        self._outputs = slice(outputs[0], len(table))
        self._converged = table.vr("converged") if "converged" in table.names("output") else None
        self._residual = table.vr("residual_norm") if "residual_norm" in table.names("output") else None
        self.reset()

    def reset(self) -> None:
        """Back to the start values, unconfigured (fmi2Reset)."""
        self.values = [v.start if v.causality != "output" else (math.nan if v.type == "Real" else False)
                       for v in self.table]
        self.messages: list[tuple[int, str]] = []
        self.initialized = False
        self.in_initialization = False
        self._initial: int | None = None  # status of the initial solve for the current values, None: stale
        self.where = ""  # the call being solved, for the log lines of _solve
        self.config_error: str | None = None

    def log(self, status: int, message: str) -> None:
        self.messages.append((status, message))

    def drain(self) -> list[tuple[int, str]]:
        """The log lines since the last call, oldest first."""
        out, self.messages = self.messages, []
        return out

    def parameter(self, name: str):
        return self.values[self.table.vr(name)]

    def get(self, vr: int):
        if vr >= self._outputs.start:
            self.refresh()
        return self.values[vr]

    def enter_initialization(self) -> None:
        """enterInitializationMode: from now on until :meth:`initialize`, reading an output solves
        for the current inputs first (:meth:`refresh`)."""
        self.in_initialization = True
        self._initial = None

    def refresh(self) -> None:
        """In initialisation mode, make the outputs those of the current parameters and inputs:
        configure and solve from the unloaded state if anything was set since the last solve."""
        if self.in_initialization and self._initial is None:
            self._initial = self._initial_solve()

    def set(self, vr: int, value) -> int:
        """Store an input or (before initialisation) a parameter. A non-finite Real is stored but
        flagged with a warning: the next step rejects it. Returns the call's status."""
        if not 0 <= vr < len(self.table):
            self.log(ERROR, f"no variable with value reference {vr}")
            return ERROR
        var = self.table[vr]
        if var.causality == "output":
            self.log(ERROR, f"{var.name} is an output and cannot be set")
            return ERROR
        if var.causality == "parameter" and self.initialized:
            self.log(ERROR, f"parameter {var.name} is fixed after initialisation: value {value!r} ignored")
            return ERROR
        try:
            value = _coerce(var.type, value)
        except (TypeError, ValueError) as exc:
            self.log(ERROR, f"{var.name} = {value!r} rejected: not a {var.type} ({exc})")
            return ERROR
        if not value == self.values[vr]:  # a changed value makes an initialisation-mode solution stale
            self._initial = None
        self.values[vr] = value
        if var.type == "Real" and not math.isfinite(value):
            self.log(WARNING, f"{var.name} = {value!r} rejected: must be finite; the next step will be discarded")
            return WARNING
        return OK

    def initialize(self) -> int:
        """exitInitializationMode: configure from the parameters, then solve for the current inputs.

        A bad parameter (robot file, method, frame, ...) returns fmi2Error and makes every later
        step fail with the same reason; a failed initial solve returns fmi2Discard. A successful
        solve made in initialisation mode for the current values (:meth:`refresh`) is kept."""
        status = self._initial if self._initial is not None and self._initial <= WARNING else self._initial_solve()
        self.initialized, self.in_initialization, self._initial = True, False, None
        return status

    def _initial_solve(self) -> int:
        """Configure from the parameters and solve for the current inputs; the status."""
        self.config_error = None
        try:
            self._configure()
        except Exception as exc:  # a bad parameter must be reported, never raised into the FMI layer
            self.config_error = f"configuration failed: {exc}"
            self.log(ERROR, self.config_error)
            return ERROR
        return self._solve_step("initialisation")

    def step(self, current_time: float, step_size: float) -> int:
        """doStep: solve for the current inputs; the outputs then hold at ``current_time + step_size``."""
        where = f"doStep(t = {current_time:.9g} s, h = {step_size:.6g} s)"
        if not self.initialized or self.config_error:
            reason = self.config_error or "the unit was not initialised"
            self.log(DISCARD, f"{where} discarded: {reason}")
            return DISCARD
        return self._solve_step(where)

    def _solve_step(self, where: str) -> int:
        """Solve for the current inputs: OK, fmi2Warning if the solve logged a warning (naming
        ``where``), or fmi2Discard after a failure."""
        self.where, logged = where, len(self.messages)
        try:
            x = [check_finite(self.table[vr].name, self.values[vr]) for vr in self._inputs]
            outputs = self._solve(x)
        except InvalidInputError as exc:
            return self._fail(f"{where} discarded: input rejected: {exc}")
        except StepFailure as exc:
            return self._fail(f"{where} discarded: {exc}", exc.residual_norm)
        except Exception as exc:  # an unexpected error must not escape into the FMI layer (it would crash the host)
            detail = "".join(traceback.format_exception(exc)).rstrip()
            return self._fail(f"{where} discarded: {type(exc).__name__}: {exc}\n{detail}")
        self.values[self._outputs] = outputs
        return max((status for status, _ in self.messages[logged:]), default=OK)

    def _fail(self, message: str, residual_norm: float = math.nan) -> int:
        """Keep the last good outputs, mark them stale (converged = False), log the reason."""
        if self._converged is not None:
            self.values[self._converged] = False
        if self._residual is not None:
            self.values[self._residual] = float(residual_norm)
        self.log(DISCARD, message + "; the outputs hold the last good state")
        return DISCARD

    def _configure(self) -> None:
        raise NotImplementedError

    def _solve(self, x: list[float]) -> list:
        """The output values (in value-reference order) for the input values ``x``."""
        raise NotImplementedError


def _robot_at(robot_file, resources):
    """The robot of a ``robot_file`` (relative: in the unit's resources directory, else the working directory)."""
    path = Path(robot_file).expanduser()
    if not path.is_absolute():
        path = (Path(resources) if resources is not None else Path.cwd()) / path
    return load_robot(path)


def _tube_count(robot_file, resources) -> tuple[int, tuple | None]:
    """(N, start values of the q_b inputs) of the robot file a unit is built for: the variable
    names follow N (``D1_m..DN_m``, ...); two tubes keep the seed's Table II start values. A file
    that cannot be read gives the two-tube table: the unit then reports the loader's error when it
    is initialised, as for any bad ``robot_file``."""
    try:
        robot = _robot_at(robot_file, resources)
    except (OSError, ValueError):  # InvalidInputError is a ValueError
        return 2, None
    return robot.n_tubes, (None if robot.n_tubes == 2 else q_b_start(robot))


def _robot_from_parameter(unit: Unit):
    """The robot of the unit's ``robot_file`` parameter; it must have the unit's number of tubes
    (the variables are structural: fixed when the unit is built)."""
    robot = _robot_at(unit.parameter("robot_file"), unit.resources)
    if robot.n_tubes != unit.n_tubes:
        raise InvalidInputError("robot_file", unit.parameter("robot_file"),
                                f"a robot of {unit.n_tubes} tubes (the unit's variables are those of {unit.n_tubes} tubes, "
                                f"fixed when it is built; this file has {robot.n_tubes})")
    return robot


def _reading_std(unit: Unit, positive: bool) -> np.ndarray:
    """The ``tau_*_std_*`` parameters (N..., N m...), each > 0 (``positive``) or >= 0."""
    names = reading_std_names(unit.n_tubes)
    std = np.array([check_finite(name, unit.parameter(name)) for name in names])
    for name, sd in zip(names, std):
        if sd < 0 or (positive and sd == 0):
            raise InvalidInputError(name, sd, "> 0" if positive else ">= 0")
    return std


def _sphere_from_parameters(unit: Unit, degree: int) -> SoftSphere:
    return SoftSphere(centre=tuple(unit.parameter(f"centre_{c}_m") for c in "xyz"), radius=unit.parameter("radius_m"),
                      coefficients=tuple(unit.parameter(f"a{i}_N_per_m{i}") for i in range(1, degree + 1)))


class _ModelUnit(Unit):
    """A unit around the robot model: loads the robot file and checks frame and shape samples."""

    def _load(self):
        """(robot, frame) from the parameters; raises InvalidInputError / OSError naming the cause."""
        samples = self.table[self.table.vr("shape_samples")].start
        if self.parameter("shape_samples") != samples:
            raise InvalidInputError("shape_samples", self.parameter("shape_samples"),
                                    f"{samples}: the number of shape outputs is fixed when the unit is built")
        frame = self.parameter("frame")
        if frame not in FRAMES:
            raise InvalidInputError("frame", frame, f"one of {FRAMES}")
        self.samples = samples
        return _robot_from_parameter(self), frame

    def _shape(self, equilibrium) -> list[float]:
        return equilibrium.backbone(self.samples).T.ravel().tolist()


class EstimatorUnit(_ModelUnit):
    """The estimator unit: tip force and shape from ``q_b`` and the 2N base-load readings."""

    def __init__(self, robot_file="table1.toml", shape_samples: int = 50, resources=None, method: str = "lm",
                 frame: str = "local"):
        self.n_tubes, start = _tube_count(robot_file, resources)
        super().__init__(estimator_table(str(robot_file), shape_samples, method, frame, n_tubes=self.n_tubes,
                                         q_start=start), resources)
        self._pairing = frozenset(self.table.vr(name) for name, _, _ in readings_q_b_rows(self.n_tubes))

    def reset(self) -> None:
        super().reset()
        self.paired_inputs_set = False  # a master has set the readings_* inputs: check the pairing

    def set(self, vr: int, value) -> int:
        status = super().set(vr, value)
        if vr in self._pairing and status <= WARNING:
            self.paired_inputs_set = True
        return status

    def _configure(self):
        robot, frame = self._load()
        method = self.parameter("method")
        if method not in METHODS:
            raise InvalidInputError("method", method, f"one of {METHODS}")
        self.tracker = EstimatorTracker(robot, method=method, frame=frame, reading_std=_reading_std(self, positive=True))

    def _solve(self, x):
        nb = 2 * self.n_tubes
        paired = self._check_pairing(x[:nb], x[2 * nb:3 * nb])
        est = self.tracker.step(x[:nb], x[nb:2 * nb])
        if not est.converged:
            raise StepFailure(f"estimation did not converge: {est.message} (reading misfit {est.residual_norm:.3g})",
                              est.residual_norm)
        eq = est.equilibrium
        return est.tip_force.tolist() + eq.tip_position.tolist() + self._shape(eq) + [paired, True, est.residual_norm]

    def _check_pairing(self, q_b, readings_q_b) -> bool:
        """True unless the readings_* inputs were set and differ from ``q_b`` by more than
        PAIRING_TOL; a mismatch is logged as a warning naming the step and the largest difference."""
        if not self.paired_inputs_set:
            return True
        gap = np.abs(np.subtract(q_b, readings_q_b))
        if not gap.max() > PAIRING_TOL:
            return True
        j = int(np.argmax(gap))
        paired_name, name = readings_q_b_rows(self.n_tubes)[j][0], q_b_rows(self.n_tubes)[j][0]
        self.log(WARNING, f"{self.where}: the readings belong to another q_b: {paired_name} = "
                          f"{readings_q_b[j]!r} but {name} = {q_b[j]!r} (difference {gap[j]:.3g} > {PAIRING_TOL:g}); "
                          f"the estimate pairs them (readings_paired False)")
        return False


class RobotUnit(_ModelUnit):
    """The robot (plant) unit: base loads, tip and shape from ``q_b`` and the tip force."""

    def __init__(self, robot_file="table1.toml", shape_samples: int = 50, resources=None, frame: str = "local"):
        self.n_tubes, start = _tube_count(robot_file, resources)
        super().__init__(robot_table(str(robot_file), shape_samples, frame, self.n_tubes, start), resources)

    def _configure(self):
        self.robot, self.frame = self._load()
        self.last = None

    def _solve(self, x):
        nb = 2 * self.n_tubes
        eq = forward(self.robot, x[:nb], x[nb:nb + 3], frame=self.frame, guess=self.last)
        if not eq.converged:
            raise StepFailure(f"forward solve did not converge: {eq.message} (residual {eq.residual_norm:.3g})",
                              eq.residual_norm)
        self.last = eq
        return eq.tau_b.tolist() + list(x[:nb]) + eq.tip_position.tolist() + self._shape(eq) + [True, eq.residual_norm]


class EnvironmentUnit(Unit):
    """The soft sphere as a unit: spatial contact force and penetration from the tip position."""

    def __init__(self, sphere: SoftSphere, resources=None):
        super().__init__(environment_table(sphere.centre, sphere.radius, sphere.coefficients), resources)
        self._degree = len(sphere.coefficients)

    def _configure(self):
        self.sphere = _sphere_from_parameters(self, self._degree)

    def _solve(self, x):
        return self.sphere.force(x).tolist() + [self.sphere.penetration(x)]


class ContactRobotUnit(Unit):
    """The robot pressing on a soft sphere, the contact resolved inside the step; the readings are
    the true base loads plus Gaussian noise of the ``*_std_*`` parameters (seeded)."""

    def __init__(self, robot_file, sphere: SoftSphere, reading_std=None, noise_seed: int = 0,
                 start_force=(0.0,) * 3, resources=None):
        self.n_tubes, start = _tube_count(robot_file, resources)
        super().__init__(contact_robot_table(str(robot_file), sphere.centre, sphere.radius, sphere.coefficients,
                                             reading_std, noise_seed, start_force, self.n_tubes, start), resources)
        self._degree = len(sphere.coefficients)

    def _configure(self):
        self.robot = _robot_from_parameter(self)
        self.sphere = _sphere_from_parameters(self, self._degree)
        self.reading_std = _reading_std(self, positive=False)
        self.rng = np.random.default_rng(self.parameter("noise_seed"))
        self.start_force = np.array([check_finite(f"start_contact_force_{c}_N", self.parameter(f"start_contact_force_{c}_N"))
                                     for c in "xyz"])
        self.last = None

    def readings(self, tau_b) -> list[float]:
        """The base-load sensors: the true loads plus the noise."""
        return (np.asarray(tau_b) + self.rng.normal(size=2 * self.n_tubes) * self.reading_std).tolist()

    def _solve(self, x):
        nb = 2 * self.n_tubes
        guess = self.last
        if guess is None and self.start_force.any():  # the branch near the given contact force
            guess = forward(self.robot, x[:nb], self.start_force, frame="spatial")
        eq = forward_in_contact(self.robot, x[:nb], self.sphere, guess=guess)
        if not eq.converged:
            raise StepFailure(f"contact solve did not converge: {eq.message} (residual {eq.residual_norm:.3g})",
                              eq.residual_norm)
        self.last = eq
        return (self.readings(eq.tau_b) + list(x[:nb]) + eq.tip_position.tolist() + eq.tip_force.tolist()
                + [True, eq.residual_norm])


UNIT_DESCRIPTIONS = {  # the description of each unit's FMU (FMI 2 and FMI 3)
    "estimator": "CTR shape and tip-force estimation from actuation readings (ctr-fmu, GVS model)",
    "robot": "CTR forward statics: base loads, tip and shape from base kinematics and tip force (ctr-fmu)",
    "contact": "CTR in contact with a soft sphere: base-load readings, tip and contact force from base kinematics (ctr-fmu)",
    "environment": "Soft sphere (seed eqs. 18-20): contact force and penetration from the tip position (ctr-fmu)",
}


def fmu_unit(kind: str, robot_file="table1.toml", shape_samples: int = 50, field_degree: int = 3, resources=None) -> Unit:
    """The unit an FMU of ``kind`` (a key of :data:`UNIT_DESCRIPTIONS`) runs, with the table's start
    values; the sphere of the contact robot and the environment (``field_degree`` coefficients) is
    a placeholder their parameters replace."""
    sphere = SoftSphere(centre=(0.1, 0.15, 0.0), radius=0.025, coefficients=(0.0,) * field_degree)
    if kind == "estimator":
        return EstimatorUnit(robot_file, shape_samples, resources=resources)
    if kind == "robot":
        return RobotUnit(robot_file, shape_samples, resources=resources)
    if kind == "contact":
        return ContactRobotUnit(robot_file, sphere, resources=resources)
    if kind == "environment":
        return EnvironmentUnit(sphere, resources=resources)
    raise ValueError(f"unit = {kind!r}: must be one of {tuple(UNIT_DESCRIPTIONS)}")


def _call_exception(function: str, status: int) -> Exception:
    """The exception fmpy's FMU2Slave raises for a status above fmi2Warning (fmpy imported only here)."""
    from fmpy.fmi1 import FMICallException

    return FMICallException(function=function, status=status)


_SETTABLE = {"instantiated", "initializationMode", "stepComplete"}
_READABLE = {"initializationMode", "stepComplete", "terminated", "error"}


class Component:
    """A unit run in-process behind the method names of fmpy's ``FMU2Slave`` (FMI 2 co-simulation).

    Call sequence: ``instantiate``, ``setupExperiment``, ``enterInitializationMode``, set
    parameters and inputs, ``exitInitializationMode``, then ``setReal`` / ``doStep`` / ``getReal``
    per step, ``terminate``, ``freeInstance``. A call out of sequence, and any status above
    fmi2Warning, raises fmpy's ``FMICallException`` exactly as ``FMU2Slave`` does. Log lines go to
    ``callbacks.logger`` (fmpy's ``fmi2CallbackFunctions``) or are printed as fmpy's default logger
    does, and only with ``loggingOn=True``, as in a pythonfmu FMU.

    One deliberate extension of FMI 2: after a discarded ``doStep`` the component stays in
    ``stepComplete`` at its last good state, so that a master may step again (a retry).
    """

    def __init__(self, unit: Unit, instanceName: str = "instance"):
        self.unit = unit
        self.variables = unit.table
        self._vrs_of_type = {t: frozenset(unit.table.vrs(type=t)) for t in TYPES}
        self.instanceName = instanceName
        self.state = "loaded"
        self._callbacks = None
        self._logging_on = False
        self._last_discarded = False
        self._last_successful_time = 0.0

    # -- creation, experiment, initialisation ---------------------------------------------------
    def instantiate(self, visible=False, callbacks=None, loggingOn=False):
        self._check("fmi2Instantiate", {"loaded"})
        self._callbacks, self._logging_on = callbacks, bool(loggingOn)
        self.state = "instantiated"

    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):
        self._check("fmi2SetupExperiment", {"instantiated"})
        self._last_successful_time = float(startTime)

    def enterInitializationMode(self):
        self._check("fmi2EnterInitializationMode", {"instantiated"})
        self.unit.enter_initialization()
        self.state = "initializationMode"

    def exitInitializationMode(self):
        self._check("fmi2ExitInitializationMode", {"initializationMode"})
        status = self.unit.initialize()
        self.state = "stepComplete"
        # a failed initial solve (fmi2Discard) is logged, not raised: fmi2Discard is not a valid
        # status of fmi2ExitInitializationMode, and the pythonfmu face cannot return it either
        self._finish("fmi2ExitInitializationMode", status if status != DISCARD else OK)

    def terminate(self):
        self._check("fmi2Terminate", {"initializationMode", "stepComplete", "error"})
        self.state = "terminated"

    def reset(self):
        self._check("fmi2Reset", {"instantiated", "initializationMode", "stepComplete", "terminated", "error"})
        self.unit.reset()
        self.state = "instantiated"

    def freeInstance(self):
        self.unit = None
        self.state = "freed"

    # -- stepping -------------------------------------------------------------------------------
    def doStep(self, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint=True):
        self._check("fmi2DoStep", {"stepComplete"})
        status = self.unit.step(float(currentCommunicationPoint), float(communicationStepSize))
        self._last_discarded = status == DISCARD
        if status <= WARNING:
            self._last_successful_time = float(currentCommunicationPoint) + float(communicationStepSize)
        self._finish("fmi2DoStep", status)

    def getBooleanStatus(self, kind):
        """``fmi2Terminated``: True after a discarded step (as pythonfmu answers)."""
        self._check("fmi2GetBooleanStatus", {"stepComplete", "error"})
        if kind != fmi2Terminated:
            self._finish("fmi2GetBooleanStatus", self._unsupported(kind))
        return self._last_discarded

    def getRealStatus(self, kind):
        """``fmi2LastSuccessfulTime``: the end of the last successful step."""
        self._check("fmi2GetRealStatus", {"stepComplete", "error"})
        if kind != fmi2LastSuccessfulTime:
            self._finish("fmi2GetRealStatus", self._unsupported(kind))
        return self._last_successful_time

    # -- values ---------------------------------------------------------------------------------
    def getReal(self, vr):
        return self._get("fmi2GetReal", vr, "Real", float)

    def getInteger(self, vr):
        return self._get("fmi2GetInteger", vr, "Integer", int)

    def getBoolean(self, vr):
        return self._get("fmi2GetBoolean", vr, "Boolean", int)

    def getString(self, vr):
        return self._get("fmi2GetString", vr, "String", lambda s: s.encode("utf-8"))

    def setReal(self, vr, value):
        self._set("fmi2SetReal", vr, value, "Real")

    def setInteger(self, vr, value):
        self._set("fmi2SetInteger", vr, value, "Integer")

    def setBoolean(self, vr, value):
        self._set("fmi2SetBoolean", vr, value, "Boolean")

    def setString(self, vr, value):
        self._set("fmi2SetString", vr, value, "String")

    # -- internals ------------------------------------------------------------------------------
    def _get(self, function, vr, type_, convert):
        self._check(function, _READABLE)
        vr = list(vr)
        if not self._vrs_of_type[type_].issuperset(vr):
            bad = next(v for v in vr if v not in self._vrs_of_type[type_])
            self.unit.log(ERROR, f"{function}: value reference {bad} is not a {type_} variable")
            self._finish(function, ERROR)
        self.unit.refresh()
        values = self.unit.values
        result = [convert(values[v]) for v in vr]
        self._finish(function, OK)  # the log lines of a solve in initialisation mode
        return result

    def _set(self, function, vr, value, type_):
        self._check(function, _SETTABLE)
        status = OK
        for v, x in zip(vr, value):
            if 0 <= v < len(self.variables) and self.variables[v].type != type_:
                self.unit.log(ERROR, f"{function}: {self.variables[v].name} is a {self.variables[v].type} variable")
                status = ERROR
                continue
            status = max(status, self.unit.set(v, x))
        self._finish(function, status)

    def _unsupported(self, kind) -> int:
        self.unit.log(DISCARD, f"status kind {kind} is not provided")
        return DISCARD

    def _check(self, function: str, allowed: set) -> None:
        """fmi2Error for a call out of the FMI 2 co-simulation sequence."""
        if self.state in allowed:
            return
        if self.unit is None:
            raise _call_exception(function, ERROR)
        self.unit.log(ERROR, f"{function} called in state {self.state!r} (allowed in {sorted(allowed)})")
        self._finish(function, ERROR)

    def _finish(self, function: str, status: int) -> None:
        """Deliver the log lines, then raise for a status above fmi2Warning as fmpy does; fmi2Error
        puts the instance in the error state (only get, terminate, reset and free are then allowed)."""
        for level, message in self.unit.drain():
            self._emit(level, message)
        if status >= ERROR and self.state != "loaded":
            self.state = "error"
        if status > WARNING:
            raise _call_exception(function, status)

    def _emit(self, status: int, message: str) -> None:
        if not self._logging_on:
            return
        cb = self._callbacks
        if cb is not None and cb.logger:  # the message is a printf format, as from an FMU: escape "%"
            cb.logger(cb.componentEnvironment, self.instanceName.encode("utf-8"), status,
                      LOG_CATEGORIES[status].encode("utf-8"), message.replace("%", "%%").encode("utf-8"))
        else:
            print(f"[{STATUS_LABELS[status]}] {message}")
