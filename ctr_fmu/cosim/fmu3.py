"""The FMI 3.0 face of the estimator, robot, contact-robot and environment units (pythonfmu3
co-simulation slaves), built by :func:`ctr_fmu.cosim.fmubuild.build_fmu` with ``fmi_version=3``.

:class:`UnitSlave` is a pythonfmu3 ``Fmi3Slave`` generated from the same variable table as the
FMI 2 face (:mod:`ctr_fmu.cosim.fmu`), around the same unit: the same names, units, causalities,
variabilities and start values, with the FMI 3 types (Real -> Float64, Integer -> Int32). Two
differences, both FMI 3's:

* the independent variable ``time`` (s) comes first (value reference 0), as FMI 3.0 requires one;
  it holds the end of the last completed step (0 before the first: pythonfmu3 0.3.4 does not pass
  the start time of ``fmi3EnterInitializationMode`` on to the slave);
* the ``3 n`` scalar shape outputs ``shape_{x,y,z}_m[i]`` of the robot and estimator units are one
  Float64 array :data:`SHAPE_ARRAY` of dimensions ``(n, 3)`` (``<Dimension start="n"/>``,
  ``<Dimension start="3"/>``), row-major: row ``i`` is the point ``(x, y, z)`` of sample ``i``
  (base to tip), equal to ``shape_x_m[i], shape_y_m[i], shape_z_m[i]`` of the FMI 2 unit.

So the value references are those of the table shifted by one, up to the shape array, and less
``3 n - 1`` after it (:func:`fmi3_layout`). ``doStep`` returns the unit's status (fmi3OK,
fmi3Warning, fmi3Discard, through ``Fmi3StepResult``); ``exitInitializationMode`` cannot return a
status in pythonfmu3 either, so a bad parameter is an error log line there and fmi3Discard at every
later step, as in FMI 2. The log messages go to the FMI 3 logger unescaped (``fmi3LogMessage`` takes
no printf format). As in FMI 2 no Python exception reaches pythonfmu3 from the unit (pythonfmu3
0.3.4, like pythonfmu 0.7.0, turns one into fmi3Fatal and frees its Python objects twice).
"""

from __future__ import annotations

from functools import partial

from pythonfmu3 import (
    Boolean,
    DefaultExperiment,
    Dimension,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Status,
    Fmi3StepResult,
    Fmi3Variability,
    Int32,
    String,
)
from pythonfmu3 import Unit as Fmi3Unit

from .. import __version__
from .components import ERROR, UNIT_DESCRIPTIONS, WARNING, fmu_unit
from .library_exit import guard_library_exit
from .variables import BASE_UNITS, VariableTable, shape_names

__all__ = ["ContactRobotSlave", "EnvironmentSlave", "EstimatorSlave", "RobotSlave", "SHAPE_ARRAY", "TIME",
           "UnitSlave", "fmi3_layout"]

SHAPE_ARRAY = "shape_m"  # the FMI 3 array variable of the backbone samples, (samples, 3), m
TIME = "time"  # the independent variable, s
_TYPES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
_CAUSALITY = {"parameter": Fmi3Causality.parameter, "input": Fmi3Causality.input, "output": Fmi3Causality.output}
_VARIABILITY = {"fixed": Fmi3Variability.fixed, "discrete": Fmi3Variability.discrete,
                "continuous": Fmi3Variability.continuous}


def fmi3_layout(table: VariableTable) -> list[tuple[str, tuple[int, ...]]]:
    """The FMI 3 variables of a unit in value-reference order, each as ``(name, table value
    references of its elements)``: ``time`` (no element of the table), then the table's variables,
    the shape scalars replaced by :data:`SHAPE_ARRAY` at the place of the first (its elements
    row-major: sample by sample, x, y, z)."""
    names = table.names()
    layout: list[tuple[str, tuple[int, ...]]] = [(TIME, ())]
    shape = set()
    if "shape_samples" in names and "shape_x_m[0]" in names:
        n = table[table.vr("shape_samples")].start
        shape = set(shape_names(n))
        elements = tuple(table.vr(f"shape_{c}_m[{i}]") for i in range(n) for c in "xyz")
    for vr, name in enumerate(names):
        if name not in shape:
            layout.append((name, (vr,)))
        elif name == "shape_x_m[0]":
            layout.append((SHAPE_ARRAY, elements))
    return layout


class UnitSlave(Fmi3Slave):
    """A co-simulation unit behind pythonfmu3. Subclasses give ``kind`` (which unit); the generated
    FMU script subclasses once more to fix ``robot_file``, ``shape_samples`` and ``field_degree``."""

    kind = ""
    robot_file = "table1.toml"
    shape_samples = 50
    field_degree = 3  # the contact robot's number of force-polynomial coefficients

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if self.resources is not None:  # None: pythonfmu3's build-time instance
            guard_library_exit(self.resources)
        # pythonfmu3 sets these in its __init__ (class attributes would be shadowed)
        self.author, self.version, self.description = "ctr-fmu", __version__, UNIT_DESCRIPTIONS[self.kind]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)
        self.unit = self.make_unit()
        self.current_time = 0.0
        table = self.unit.table
        self.layout = fmi3_layout(table)
        self.register_variable(Float64(TIME, causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
                                       description="simulation time (end of the last completed step)", unit="s",
                                       getter=lambda: self.current_time), nested=False)
        for name, elements in self.layout[1:]:
            var = table[elements[0]]
            common = dict(causality=_CAUSALITY[var.causality], variability=_VARIABILITY[var.variability],
                          getter=partial(self._get, elements[0]), setter=partial(self._set, elements[0]))
            if name == SHAPE_ARRAY:
                common.update(getter=partial(self._get_array, elements), setter=partial(self._set_array, name),
                              description="backbone points along the inner tube, base to tip: row i = (x, y, z) of "
                                          "sample i (spatial frame at the orifice)")
                fmi3 = Float64(name, unit="m", dimensions=[Dimension(start=str(len(elements) // 3)), Dimension(start="3")],
                               **common)
            elif var.type == "Real":
                fmi3 = Float64(name, unit=var.unit or None, description=var.description or None, **common)
            else:
                fmi3 = _TYPES[var.type](name, description=var.description or None, **common)
            self.register_variable(fmi3, nested=False)
        self.register_units([Fmi3Unit(u, **{k: int(e) for k, e in BASE_UNITS[u].items()})
                             for u in sorted({v.unit for v in table if v.unit} | {"s"})])
        self._floats = frozenset(vr for vr, (name, elements) in enumerate(self.layout)
                                 if elements and table[elements[0]].type == "Real")
        self._settable = frozenset(vr for vr in self._floats if table[self.layout[vr][1][0]].causality != "output")

    def make_unit(self):
        """The unit of ``kind`` (a subclass's) for the script's robot file, samples and degree."""
        return fmu_unit(self.kind, self.robot_file, self.shape_samples, self.field_degree, self.resources)

    def get_float64(self, vrs):
        """pythonfmu3's get_float64 (the hot path: every output at every step) without a getter
        call per variable; ``time`` and a value reference that is not Float64 go to pythonfmu3's."""
        if not self._floats.issuperset(vrs):
            return super().get_float64(vrs)
        self.unit.refresh()
        values, layout = self.unit.values, self.layout
        result = [float(values[e]) for vr in vrs for e in layout[vr][1]]
        self._flush()  # the log lines of a solve in initialisation mode
        return result

    def set_float64(self, vrs, values):
        """pythonfmu3's set_float64 (every input at every step) with one log flush per call."""
        if not self._settable.issuperset(vrs):
            return super().set_float64(vrs, values)
        for vr, value in zip(vrs, values):  # every settable Float64 is a scalar
            self.unit.set(self.layout[vr][1][0], value)
        self._flush()

    def _get(self, vr: int):
        value = self.unit.get(vr)
        self._flush()
        return value

    def _get_array(self, elements: tuple[int, ...]) -> list[float]:
        self.unit.refresh()
        values = self.unit.values
        self._flush()
        return [float(values[e]) for e in elements]

    def _set(self, vr: int, value) -> None:
        self.unit.set(vr, value)
        self._flush()

    def _set_array(self, name: str, value) -> None:
        self.unit.log(ERROR, f"{name} is an output and cannot be set")
        self._flush()

    def _flush(self) -> None:
        for status, message in self.unit.drain():
            self.log(message, Fmi3Status(status))

    def enter_initialization_mode(self):
        self.unit.enter_initialization()

    def exit_initialization_mode(self):
        self.unit.initialize()
        self._flush()

    def do_step(self, current_time: float, step_size: float) -> Fmi3StepResult:
        status = self.unit.step(current_time, step_size)
        self._flush()
        if status <= WARNING:
            self.current_time = current_time + step_size
        return Fmi3StepResult(status=Fmi3Status(status))


class EstimatorSlave(UnitSlave):
    """The estimator unit as an FMI 3 FMU."""

    kind = "estimator"


class RobotSlave(UnitSlave):
    """The robot (plant) unit as an FMI 3 FMU."""

    kind = "robot"


class ContactRobotSlave(UnitSlave):
    """The robot pressing on a soft sphere as an FMI 3 FMU (sphere, noise and start are parameters)."""

    kind = "contact"


class EnvironmentSlave(UnitSlave):
    """The soft sphere as an FMI 3 FMU (its centre, radius and ``field_degree`` coefficients are parameters)."""

    kind = "environment"
