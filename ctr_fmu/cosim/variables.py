"""The variable table of each co-simulation unit: the single source of both of its faces.

A :class:`VariableTable` lists a unit's variables (name, type, causality, variability, start, unit,
description) in value-reference order: the variable at index ``i`` has value reference ``i`` in the
in-process component (:mod:`ctr_fmu.cosim.components`) and in the FMU's modelDescription.xml
(:mod:`ctr_fmu.cosim.fmu`), which are both generated from it, so the two faces cannot disagree. The
FMI 3 FMU (:mod:`ctr_fmu.cosim.fmu3`) is generated from it too, with the independent ``time`` first
and the shape scalars as one array (:func:`ctr_fmu.cosim.fmu3.fmi3_layout`).

Names carry their SI unit (``D1_m``, ``tau_a1_Nm``); the ``unit`` field repeats it in FMI's notation
(``"N.m"``). FMI 2 rules enforced here: inputs and outputs of type Real are ``continuous``, all other
inputs and outputs ``discrete``; parameters are ``fixed`` (set before initialisation only).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..estimation.readings import reading_std as reading_std_default

__all__ = ["BASE_UNITS", "CAUSALITIES", "Q_B", "Q_B_START", "READING_STD", "TAU_B", "TIP_FORCE", "TIP_POSITION",
           "TYPES", "Variable", "VariableTable", "contact_robot_table", "environment_table", "estimator_table", "q_b_rows",
           "q_b_start", "reading_std_names", "readings_q_b_rows", "robot_table", "shape_names", "signal_variables",
           "tau_b_rows"]

TYPES = ("Real", "Integer", "Boolean", "String")
# the SI base-unit exponents of the units the tables use (the <BaseUnit> of their FMI unit definitions)
BASE_UNITS = {"s": {"s": "1"}, "m": {"m": "1"}, "rad": {"rad": "1"}, "N": {"kg": "1", "m": "1", "s": "-2"},
              "N.m": {"kg": "1", "m": "2", "s": "-2"}, "N/m": {"kg": "1", "s": "-2"}}
BASE_UNITS |= {f"N/m{i}": {"kg": "1", "m": str(1 - i), "s": "-2"} for i in range(2, 10)}  # force-field coefficients
CAUSALITIES = ("parameter", "input", "output")


def _base(j: int, n_tubes: int) -> str:
    """How a description names the base of tube j (1-based, outermost first): "the outer tube's
    base" / "the inner tube's base" for two tubes, else "the base of tube j", the first marked
    (outermost) and the last (innermost)."""
    if n_tubes == 2:
        return "the outer tube's base" if j == 1 else "the inner tube's base"
    return f"the base of tube {j}" + (" (outermost)" if j == 1 else " (innermost)" if j == n_tubes else "")


def q_b_rows(n_tubes: int = 2) -> tuple:
    """(name, unit, description) of the 2N base kinematics ``D1_m..DN_m, a1_rad..aN_rad``."""
    return (tuple((f"D{j}_m", "m", f"distance from {_base(j, n_tubes)} to the orifice") for j in range(1, n_tubes + 1))
            + tuple((f"a{j}_rad", "rad", f"rotation of {_base(j, n_tubes)} about +x") for j in range(1, n_tubes + 1)))


def readings_q_b_rows(n_tubes: int = 2) -> tuple:
    """The base kinematics a robot unit's readings belong to (its q_b inputs at its last good solve):
    outputs of the robot units, inputs of the estimator, which checks them against its own q_b inputs."""
    return tuple((f"readings_{name}", unit, f"{text}, at which the base loads were read")
                 for name, unit, text in q_b_rows(n_tubes))


def tau_b_rows(n_tubes: int = 2) -> tuple:
    """(name, unit, description) of the 2N base loads ``tau_D1_N..tau_DN_N, tau_a1_Nm..tau_aN_Nm``."""
    return (tuple((f"tau_D{j}_N", "N", f"axial force on {_base(j, n_tubes)}, positive toward the orifice")
                  for j in range(1, n_tubes + 1))
            + tuple((f"tau_a{j}_Nm", "N.m", f"torque about +x on {_base(j, n_tubes)}") for j in range(1, n_tubes + 1)))


def reading_std_names(n_tubes: int = 2) -> tuple[str, ...]:
    """``tau_D1_std_N..tau_DN_std_N, tau_a1_std_Nm..tau_aN_std_Nm``."""
    return tuple(name.replace("_N", "_std_N") if "_D" in name else name.replace("_Nm", "_std_Nm")
                 for name, _, _ in tau_b_rows(n_tubes))


def q_b_start(robot) -> tuple:
    """Start values of the q_b inputs: the robot's nominal insertion, no rotation (the seed's Table II
    ``(0.04, 0.08, 0, 0)`` for Table I)."""
    return tuple(float(d) for d in robot.nominal_d) + (0.0,) * robot.n_tubes


Q_B = q_b_rows(2)
Q_B_START = (0.04, 0.08, 0.0, 0.0)  # the seed's Table II base kinematics
READINGS_Q_B = readings_q_b_rows(2)
PAIRING_TOL = 1e-9  # m and rad: the largest difference the estimator accepts between q_b and readings_q_b
TAU_B = tau_b_rows(2)
READING_STD = reading_std_names(2)
TIP_FORCE = tuple((f"tip_force_{c}_N", "N", f"tip force, {c} component in the unit's frame") for c in "xyz")
TIP_POSITION = tuple((f"tip_{c}_m", "m", f"tip position, {c} (spatial frame at the orifice)") for c in "xyz")


@dataclass(frozen=True)
class Variable:
    """One scalar FMI 2 variable. ``start`` is required for inputs and parameters."""

    name: str
    type: str
    causality: str
    start: object = None
    unit: str = ""
    description: str = ""

    def __post_init__(self):
        if self.type not in TYPES:
            raise ValueError(f"variable {self.name}: type {self.type!r} is not one of {TYPES}")
        if self.causality not in CAUSALITIES:
            raise ValueError(f"variable {self.name}: causality {self.causality!r} is not one of {CAUSALITIES}")
        if self.causality != "output" and self.start is None:
            raise ValueError(f"variable {self.name}: an {self.causality} needs a start value")

    @property
    def variability(self) -> str:
        """``fixed`` for parameters, ``continuous`` for Real signals, ``discrete`` for the others."""
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


@dataclass(frozen=True)
class VariableTable:
    """The variables of one unit in value-reference order, looked up by name with :meth:`vr`."""

    unit: str
    variables: tuple[Variable, ...]
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        index = {v.name: vr for vr, v in enumerate(self.variables)}
        if len(index) != len(self.variables):
            raise ValueError(f"unit {self.unit}: duplicate variable names")
        object.__setattr__(self, "_index", index)

    def __len__(self):
        return len(self.variables)

    def __iter__(self):
        return iter(self.variables)

    def __getitem__(self, vr: int) -> Variable:
        return self.variables[vr]

    def vr(self, name: str) -> int:
        """The value reference of ``name``; ``KeyError`` naming the unit if there is none."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"unit {self.unit!r} has no variable {name!r}") from None

    def names(self, causality: str | None = None, type: str | None = None) -> tuple[str, ...]:
        """Variable names, optionally of one causality and/or type, in value-reference order."""
        return tuple(v.name for v in self.variables
                     if (causality is None or v.causality == causality) and (type is None or v.type == type))

    def vrs(self, causality: str | None = None, type: str | None = None) -> tuple[int, ...]:
        """Value references matching :meth:`names`."""
        return tuple(self._index[n] for n in self.names(causality, type))


def shape_names(samples: int) -> tuple[str, ...]:
    """``shape_x_m[0..n-1]``, then the y and then the z samples of the backbone."""
    return tuple(f"shape_{c}_m[{i}]" for c in "xyz" for i in range(samples))


def signal_variables(rows, causality, starts=None):
    """The Real variables of ``rows`` ((name, unit, description) triples) with one causality."""
    return tuple(Variable(name, "Real", causality, None if starts is None else starts[k], unit, description)
                 for k, (name, unit, description) in enumerate(rows))


def _check_samples(shape_samples: int) -> int:
    if int(shape_samples) != shape_samples or shape_samples < 2:
        raise ValueError(f"shape_samples = {shape_samples!r}: must be an integer >= 2")
    return int(shape_samples)


def _parameters(robot_file: str, frame: str, shape_samples: int, method: str | None = None) -> tuple[Variable, ...]:
    """robot_file, [method,] frame, shape_samples."""
    params = (Variable("robot_file", "String", "parameter", str(robot_file), "",
                       "robot description (TOML); a relative path is looked up in the unit's resources directory"),)
    if method is not None:
        params += (Variable("method", "String", "parameter", method, "",
                            "lm (all 2N readings, least squares) or summed (friction-free, seed eq. 15)"),)
    return params + (
        Variable("frame", "String", "parameter", frame, "", "frame of the tip force: local (tip frame) or spatial"),
        Variable("shape_samples", "Integer", "parameter", shape_samples, "",
                 "number of backbone samples per coordinate (structural: fixed when the unit is built)"),
    )


def _shape_outputs(shape_samples: int) -> tuple[Variable, ...]:
    return tuple(Variable(name, "Real", "output", None, "m", "backbone sample along the inner tube, base to tip")
                 for name in shape_names(shape_samples))


def _reading_std_parameters(reading_std, what: str, n_tubes: int) -> tuple[Variable, ...]:
    if len(reading_std) != 2 * n_tubes:
        raise ValueError(f"reading_std has {len(reading_std)} values: must have 2N = {2 * n_tubes}")
    return tuple(Variable(std_name, "Real", "parameter", float(sd), unit, f"standard deviation of the {name} reading noise{what}")
                 for std_name, (name, unit, _), sd in zip(reading_std_names(n_tubes), tau_b_rows(n_tubes), reading_std))


def _starts(q_start, n_tubes: int) -> tuple:
    if q_start is None:
        return Q_B_START if n_tubes == 2 else (0.0,) * (2 * n_tubes)
    if len(q_start) != 2 * n_tubes:
        raise ValueError(f"q_start has {len(q_start)} values: must have 2N = {2 * n_tubes}")
    return tuple(float(x) for x in q_start)


def estimator_table(robot_file: str = "table1.toml", shape_samples: int = 50, method: str = "lm",
                    frame: str = "local", reading_std=None, n_tubes: int = 2, q_start=None) -> VariableTable:
    """Estimator unit: ``q_b`` and the 2N base-load readings in; tip force, tip and shape out.
    ``reading_std``: the readings' noise (default 0.01 N, 1e-4 N m), which weights them (lm) and
    bounds a consistent misfit; ``q_start``: the q_b inputs' start values (default :data:`Q_B_START`
    for two tubes)."""
    n = _check_samples(shape_samples)
    std = tuple(reading_std_default(0.01, n_tubes=n_tubes)) if reading_std is None else reading_std
    params = _parameters(robot_file, frame, n, method) + _reading_std_parameters(std, " (weights the fit)", n_tubes)
    start = _starts(q_start, n_tubes)
    return VariableTable("estimator", params + signal_variables(q_b_rows(n_tubes), "input", start)
                         + signal_variables(tau_b_rows(n_tubes), "input", (0.0,) * (2 * n_tubes))
                         + signal_variables(readings_q_b_rows(n_tubes), "input", start)
                         + signal_variables(TIP_FORCE, "output") + signal_variables(TIP_POSITION, "output") + _shape_outputs(n)
                         + (Variable("readings_paired", "Boolean", "output", None, "",
                                     f"False if the readings_* inputs were set and differ from the q_b inputs by more "
                                     f"than {PAIRING_TOL:g} m or rad (the readings belong to another q_b)"),
                            Variable("converged", "Boolean", "output", None, "", "the outputs solve the current inputs"),
                            Variable("residual_norm", "Real", "output", None, "",
                                     "weighted misfit of the readings, |(tau_model - tau_b) / reading_std|")))


def robot_table(robot_file: str = "table1.toml", shape_samples: int = 50, frame: str = "local", n_tubes: int = 2,
                q_start=None) -> VariableTable:
    """Robot (plant) unit: ``q_b`` and the tip force in; the 2N base loads, the ``q_b`` they
    belong to (``readings_*``), tip and shape out."""
    n = _check_samples(shape_samples)
    return VariableTable("robot", _parameters(robot_file, frame, n)
                         + signal_variables(q_b_rows(n_tubes), "input", _starts(q_start, n_tubes))
                         + signal_variables(TIP_FORCE, "input", (0.0,) * 3) + signal_variables(tau_b_rows(n_tubes), "output")
                         + signal_variables(readings_q_b_rows(n_tubes), "output") + signal_variables(TIP_POSITION, "output")
                         + _shape_outputs(n)
                         + (Variable("converged", "Boolean", "output", None, "", "the outputs solve the current inputs"),
                            Variable("residual_norm", "Real", "output", None, "",
                                     "2-norm of the forward solve's shape rows / (EI1 + ... + EIN): a convergence measure "
                                     "with no single unit (rad for the constant strain modes, m^k for the s^k modes)")))


def _sphere_parameters(centre, radius: float, coefficients) -> tuple[Variable, ...]:
    """``centre_{x,y,z}_m``, ``radius_m``, ``a<i>_N_per_m<i>`` (the count of coefficients is structural)."""
    params = tuple(Variable(f"centre_{c}_m", "Real", "parameter", float(x), "m", f"sphere centre, {c}")
                   for c, x in zip("xyz", centre))
    params += (Variable("radius_m", "Real", "parameter", float(radius), "m", "sphere radius"),)
    return params + tuple(Variable(f"a{i}_N_per_m{i}", "Real", "parameter", float(a), f"N/m{i}" if i > 1 else "N/m",
                                   f"coefficient of s^{i} in the force polynomial P_n(s)")
                          for i, a in enumerate(coefficients, start=1))


def environment_table(centre, radius: float, coefficients) -> VariableTable:
    """Soft-sphere unit (seed eqs. 18-20): tip position in, spatial tip force and penetration out.

    The start values are the sphere's (SI); the number of polynomial coefficients is structural.
    """
    outputs = tuple(Variable(f"tip_force_{c}_N", "Real", "output", None, "N", f"contact force on the tip, spatial {c}")
                    for c in "xyz")
    outputs += (Variable("penetration_m", "Real", "output", None, "m", "R - D: depth of the tip inside the sphere"),)
    return VariableTable("environment", _sphere_parameters(centre, radius, coefficients)
                         + signal_variables(TIP_POSITION, "input", (0.0,) * 3) + outputs)


def contact_robot_table(robot_file: str, centre, radius: float, coefficients, reading_std=None,
                        noise_seed: int = 0, start_force=(0.0,) * 3, n_tubes: int = 2, q_start=None) -> VariableTable:
    """Robot pressing on a soft sphere (the forward problem with the sphere's reaction as the tip
    force): ``q_b`` in; the base-load readings (true loads plus Gaussian noise), tip and true
    contact force out. ``start_contact_force``: where the first contact solve starts (contact
    equilibria are not unique: it selects the branch)."""
    params = (Variable("robot_file", "String", "parameter", str(robot_file), "",
                       "robot description (TOML); a relative path is looked up in the unit's resources directory"),)
    params += _sphere_parameters(centre, radius, coefficients)
    params += _reading_std_parameters((0.0,) * (2 * n_tubes) if reading_std is None else reading_std,
                                      " (added to the true load)", n_tubes)
    params += (Variable("noise_seed", "Integer", "parameter", int(noise_seed), "", "seed of the reading noise"),)
    params += tuple(Variable(f"start_contact_force_{c}_N", "Real", "parameter", float(f), "N",
                             f"contact force the first solve starts from, spatial {c}") for c, f in zip("xyz", start_force))
    outputs = (signal_variables(tau_b_rows(n_tubes), "output") + signal_variables(readings_q_b_rows(n_tubes), "output")
               + signal_variables(TIP_POSITION, "output")) + tuple(
        Variable(f"contact_force_{c}_N", "Real", "output", None, "N", f"true contact force, spatial {c}") for c in "xyz")
    outputs += (Variable("converged", "Boolean", "output", None, "", "the outputs solve the current inputs"),
                Variable("residual_norm", "Real", "output", None, "", "residual of the contact solve"))
    return VariableTable("robot", params + signal_variables(q_b_rows(n_tubes), "input", _starts(q_start, n_tubes)) + outputs)
