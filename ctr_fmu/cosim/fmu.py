"""The FMI 2.0 face of the estimator, robot, contact-robot and environment units (pythonfmu
co-simulation slaves); the FMI 3.0 face is :mod:`ctr_fmu.cosim.fmu3`, the builder of both
:mod:`ctr_fmu.cosim.fmubuild`.

:class:`UnitSlave` is a pythonfmu ``Fmi2Slave`` generated from a unit's variable table: every
variable is registered in table order (so the value references equal the table's) with a getter
and setter on the unit, ``exitInitializationMode`` and ``doStep`` call the unit, and its log lines
go to the FMI logger. The unit never raises, so no Python exception reaches pythonfmu (which would
turn it into fmi2Fatal and can crash the host at fmi2FreeInstance); a failed step returns False,
which pythonfmu reports as fmi2Discard. ``to_xml`` adds what pythonfmu 0.7.0 leaves out: the
``<InitialUnknowns>`` (the outputs, defined in initialisation mode), the units of the Real
variables and their ``<UnitDefinitions>``.

:func:`build_fmu` (that of :mod:`ctr_fmu.cosim.fmubuild`, FMI 2 by default) builds the FMUs.
"""

from __future__ import annotations

import ctypes
import sys
from functools import partial
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

from .. import __version__
from .components import UNIT_DESCRIPTIONS, WARNING, fmu_unit
from .fmubuild import MODELS, RUNTIME_REQUIREMENTS, build_fmu, build_staged, package_name, warm_up
from .library_exit import guard_library_exit
from .variables import BASE_UNITS

__all__ = ["ContactRobotSlave", "EnvironmentSlave", "EstimatorSlave", "MODELS", "RUNTIME_REQUIREMENTS", "RobotSlave",
           "UnitSlave", "build_fmu", "build_staged", "package_name", "warm_up"]  # the builder's names: re-exported

_SCALARS = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "discrete": Fmi2Variability.discrete,
                "continuous": Fmi2Variability.continuous}
# pythonfmu 0.7.0's findClass ends with Py_DECREF on the *borrowed* namespace dict of the FMU script
# module, once per instantiation: left alone, the dict is freed under its module at the first
# instantiation and the host crashes later (seen here as a segfault in the garbage collector, and as
# "module has no attribute" at the second instantiation). UnitSlave.__init__ gives one reference
# back per instance (_give_back_reference); the generated script holds one more, for the moment in
# between. The references given back are permanent: held in a Python list, they were dropped when
# the interpreter cleared this module at exit, while a master may free its instances after that
# (libcosimpy destroys an execution still referenced at exit in the interpreter's last collection).
_incref = ctypes.pythonapi.Py_IncRef
_incref.argtypes, _incref.restype = [ctypes.py_object], None


def _give_back_reference(namespace: dict) -> None:
    """One permanent reference to ``namespace``, for the one pythonfmu's findClass takes."""
    _incref(namespace)


class UnitSlave(Fmi2Slave):
    """A co-simulation unit behind pythonfmu. Subclasses give ``kind`` (which unit); the generated
    FMU script subclasses once more to fix ``robot_file``, ``shape_samples`` and ``field_degree``."""

    kind = ""
    author = "ctr-fmu"
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)
    robot_file = "table1.toml"
    shape_samples = 50
    field_degree = 3  # the contact robot's number of force-polynomial coefficients

    def __init__(self, **kwargs):
        script = sys.modules.get(type(self).__module__)  # absent only for pythonfmu's build-time instance
        if script is not None:
            _give_back_reference(vars(script))
        super().__init__(**kwargs)
        if self.resources is not None:  # None: pythonfmu's build-time instance
            guard_library_exit(self.resources)
        self.unit = self.make_unit()
        for vr, var in enumerate(self.unit.table):
            scalar = _SCALARS[var.type](var.name, causality=_CAUSALITY[var.causality],
                                        variability=_VARIABILITY[var.variability], description=var.description or None,
                                        getter=partial(self._get, vr), setter=partial(self._set, vr))
            self.register_variable(scalar)
            assert scalar.value_reference == vr, "value references must follow the variable table"
        self._reals = frozenset(self.unit.table.vrs(type="Real"))

    def make_unit(self):
        """The unit of ``kind`` (a subclass's) for the script's robot file, samples and degree."""
        return fmu_unit(self.kind, self.robot_file, self.shape_samples, self.field_degree, self.resources)

    def get_real(self, vrs):
        """pythonfmu's get_real (the hot path: every output at every step) without a getter call
        per variable; a value reference that is not Real goes to pythonfmu's, which names it."""
        if not self._reals.issuperset(vrs):
            return super().get_real(vrs)
        self.unit.refresh()
        values = self.unit.values
        result = [float(values[vr]) for vr in vrs]
        self._flush()  # the log lines of a solve in initialisation mode
        return result

    def set_real(self, vrs, values):
        """pythonfmu's set_real (every input at every step) with one log flush per call."""
        if not self._reals.issuperset(vrs):
            return super().set_real(vrs, values)
        for vr, value in zip(vrs, values):
            self.unit.set(vr, value)
        self._flush()

    def _get(self, vr: int):
        value = self.unit.get(vr)
        self._flush()
        return value

    def _set(self, vr: int, value) -> None:
        self.unit.set(vr, value)
        self._flush()

    def _flush(self) -> None:
        for status, message in self.unit.drain():
            # FMI hosts treat the message as a printf format: escape the percent signs
            self.log(message.replace("%", "%%"), Fmi2Status(status))

    def enter_initialization_mode(self):
        self.unit.enter_initialization()

    def exit_initialization_mode(self):
        self.unit.initialize()
        self._flush()

    def do_step(self, current_time: float, step_size: float) -> bool:
        status = self.unit.step(current_time, step_size)
        self._flush()
        return status <= WARNING

    def to_xml(self, model_options=dict()) -> Element:
        root = super().to_xml(model_options)
        table = self.unit.table
        used = sorted({v.unit for v in table if v.unit})
        definitions = Element("UnitDefinitions")
        for name in used:
            SubElement(SubElement(definitions, "Unit", name=name), "BaseUnit", BASE_UNITS[name])
        root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
        for node in root.find("ModelVariables"):
            unit = table[table.vr(node.get("name"))].unit
            if unit:
                node.find("Real").set("unit", unit)
        structure = root.find("ModelStructure")
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in structure.find("Outputs"):
            SubElement(initial, "Unknown", index=unknown.get("index"))
        return root


class EstimatorSlave(UnitSlave):
    """The estimator unit as an FMU."""

    kind = "estimator"
    description = UNIT_DESCRIPTIONS[kind]


class RobotSlave(UnitSlave):
    """The robot (plant) unit as an FMU."""

    kind = "robot"
    description = UNIT_DESCRIPTIONS[kind]


class ContactRobotSlave(UnitSlave):
    """The robot pressing on a soft sphere as an FMU (sphere, noise and start are parameters)."""

    kind = "contact"
    description = UNIT_DESCRIPTIONS[kind]


class EnvironmentSlave(UnitSlave):
    """The soft sphere as an FMU (its centre, radius and ``field_degree`` coefficients are parameters)."""

    kind = "environment"
    description = UNIT_DESCRIPTIONS[kind]
