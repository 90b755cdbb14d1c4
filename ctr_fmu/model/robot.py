"""Immutable description of a concentric tube robot of N >= 2 tubes (the "Model" of Pinocchio's split).

SI units throughout: m, Pa, kg/m^3, rad, 1/m. Conversion from the unit-suffixed keys of the robot
files happens in :mod:`ctr_fmu.model.description`.

Conventions (docs/model.md §2.1-2.3):

* ``robot.tubes[j - 1]`` is tube j, outermost first (two tubes: tube 0 the outer tube, the seed's
  tube 1, and tube 1 the inner one, the seed's tube 2); ``q_b = [D1..DN, a1..aN]``;
* 2N sections whose boundaries move with ``q_b``, numbered proximal to distal along the innermost
  tube (docs/ntubes.md): N guide sections ``D_N - D_{N-1}, ..., D2 - D1, D1`` (the last holds all
  tubes), then N exterior ones ``L1 - D1, (L2 - D2) - (L1 - D1), ..., (LN - DN) - (L_{N-1} - D_{N-1})``;
  two tubes: S1..S4 of docs/model.md §2.2;
* the material abscissa ``X`` of a tube runs from its base (0) to its tip (length);
* a tube's precurvature is a material property ``[k_y(X), k_z(X)]`` in its body frame,
  ``kappa(X) * [-sin(phi), cos(phi)]`` with ``kappa`` a polynomial in ``s = X - straight_length``
  (zero on the straight proximal part ``X < straight_length``) and ``phi`` the bending-plane angle;
  ``phi = 0`` bends about local z, toward local +y.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from math import cos, pi, sin

import numpy as np

from ..errors import InvalidInputError, check_finite, first_nonfinite
from .grid import default_steps, minimum_steps

__all__ = ["BASIS_NAMES", "Discretisation", "MAX_BASIS_ORDER", "MAX_PRECURVATURE_TERMS", "MAX_STEPS", "MIN_GUIDE_SECTION",
           "Precurvature", "Q_B_NAMES", "Robot", "SECTION_LENGTHS", "SECTION_NAMES", "Tube",
           "check_sections", "q_b_names", "section_expressions", "section_lengths", "section_names",
           "validate_q_b", "validate_robot"]


def section_names(n_tubes: int) -> tuple[str, ...]:
    """``("S1", ..., "S2N")``."""
    return tuple(f"S{k + 1}" for k in range(2 * n_tubes))


def section_expressions(n_tubes: int) -> tuple[str, ...]:
    """The section lengths as functions of ``q_b``, proximal to distal (module docstring)."""
    n = n_tubes
    guide = tuple(f"D{j + 1} - D{j}" for j in range(n - 1, 0, -1)) + ("D1",)
    exterior = ("L1 - D1",) + tuple(f"(L{j + 1} - D{j + 1}) - (L{j} - D{j})" for j in range(1, n))
    return guide + exterior


def q_b_names(n_tubes: int) -> tuple[str, ...]:
    """``("D1", ..., "DN", "a1", ..., "aN")``."""
    return tuple(f"D{j + 1}" for j in range(n_tubes)) + tuple(f"a{j + 1}" for j in range(n_tubes))


SECTION_NAMES = section_names(2)
BASIS_NAMES = ("monomial", "legendre")  # the strain-basis families (docs/model.md §2.4)
SECTION_LENGTHS = section_expressions(2)  # two tubes: ("D2 - D1", "D1", "L1 - D1", "(L2 - D2) - (L1 - D1)")
MAX_BASIS_ORDER = 8  # the kernels' workspaces are sized from these three limits (_kernels.layout, kinematics)
MAX_TUBES = 6  # tubes of a robot (the kernels' section and block tables are sized from it)
MAX_PRECURVATURE_TERMS = 8  # coefficients of a precurvature polynomial
MAX_STEPS = 400


@dataclass(frozen=True)
class Precurvature:
    """Precurvature of one tube as a function of its own material abscissa ``X`` (m).

    ``kappa(X) = sum_i coefficients[i] * (X - straight_length)**i`` for ``X >= straight_length``
    and 0 before it; ``coefficients[i]`` is in 1/m**(i+1).
    """

    coefficients: tuple[float, ...] = (0.0,)
    straight_length: float = 0.0
    plane_angle: float = 0.0

    def magnitude(self, X):
        """kappa(X) in 1/m (vectorised over ``X``)."""
        X = np.asarray(X, dtype=float)
        s = X - self.straight_length
        value = np.polynomial.polynomial.polyval(s, self.coefficients)
        return np.where(s >= 0.0, value, 0.0)

    def vector(self, X):
        """``[k_y, k_z]`` in the tube's body frame, shape ``X.shape + (2,)``."""
        k = self.magnitude(X)
        return np.stack([-sin(self.plane_angle) * k, cos(self.plane_angle) * k], axis=-1)


@dataclass(frozen=True)
class Tube:
    """One elastic tube (SI units). ``inner_radius = 0`` is a solid wire."""

    name: str
    length: float
    inner_radius: float
    outer_radius: float
    youngs_modulus: float
    shear_modulus: float
    density: float
    precurvature: Precurvature = field(default_factory=Precurvature)

    @property
    def second_moment(self) -> float:
        """I = pi/4 (ro^4 - ri^4), m^4."""
        return pi / 4.0 * (self.outer_radius**4 - self.inner_radius**4)

    @property
    def polar_moment(self) -> float:
        """Jp = 2 I, m^4."""
        return 2.0 * self.second_moment

    @property
    def area(self) -> float:
        """Cross-section area, m^2."""
        return pi * (self.outer_radius**2 - self.inner_radius**2)

    @property
    def bending_stiffness(self) -> float:
        """E I, N m^2."""
        return self.youngs_modulus * self.second_moment

    @property
    def torsional_stiffness(self) -> float:
        """G Jp, N m^2."""
        return self.shear_modulus * self.polar_moment

    @property
    def mass_per_length(self) -> float:
        """rho A, kg/m."""
        return self.density * self.area


@dataclass(frozen=True)
class Discretisation:
    """Strain bases and integration grid of the 2N sections S1..S2N (four, S1..S4, for two tubes;
    the number of sections is ``len(basis_order)``).

    ``basis_order[k]`` is the polynomial degree of every strain block of section k (1 = the seed's
    linear bases of eq. 8); ``steps[k]`` the number of grid steps (Magnus steps in S3/S4, quadrature
    cells in S1/S2, two Gauss points each). ``steps=None`` (the default) derives the grid from the
    orders (:func:`ctr_fmu.model.grid.default_steps`, docs/discretisation.md section 3) and keeps
    it following them through :meth:`Robot.with_discretisation`; ``steps_follow_order`` records
    that. Explicit steps are kept, and refused below :func:`~ctr_fmu.model.grid.minimum_steps`.
    ``basis`` names an entry of :data:`ctr_fmu._kernels.bases.BASES`. ``nominal_d`` (D1..DN in m)
    fixes the constant centre and scale of each block's polynomial variable (docs/model.md §2.4); it
    changes the conditioning only, never the solution.
    """

    basis: str = "monomial"
    basis_order: tuple[int, ...] = (1, 1, 1, 1)
    steps: tuple[int, ...] | None = None
    nominal_d: tuple[float, ...] | None = None
    steps_follow_order: bool = field(default=False, init=False)  # compared: it changes what a refinement does

    def __post_init__(self):
        if self.steps is None:
            n = len(self.basis_order) if np.ndim(self.basis_order) == 1 else 4
            order = _per_section(self.basis_order, "basis_order", n)
            for k in range(n):
                _check_order(k, order[k], n)
            object.__setattr__(self, "steps", default_steps(order))
            object.__setattr__(self, "steps_follow_order", True)

    @property
    def n_sections(self) -> int:
        return len(self.basis_order)


@dataclass(frozen=True)
class Robot:
    """A CTR of N >= 2 tubes, ``tubes`` outermost first (two tubes: ``(outer, inner)``), and its
    discretisation of the 2N sections (default: the seed's linear bases in every section).
    Immutable and hashable."""

    tubes: tuple[Tube, ...]
    discretisation: Discretisation | None = None
    name: str = "ctr"

    def __post_init__(self):
        if self.discretisation is None and isinstance(self.tubes, tuple):
            object.__setattr__(self, "discretisation", Discretisation(basis_order=(1,) * (2 * len(self.tubes))))
        validate_robot(self)

    @property
    def n_tubes(self) -> int:
        return len(self.tubes)

    @cached_property
    def stiffness_scale(self) -> float:
        """``EI1 + ... + EIN`` (N m^2), the scale of the shape rows of the residual (computed once:
        every solve's convergence test reads it)."""
        return float(sum(tube.bending_stiffness for tube in self.tubes))

    @property
    def outer(self) -> Tube:
        """The outermost tube (tube 1)."""
        return self.tubes[0]

    @property
    def inner(self) -> Tube:
        """The innermost tube (tube N)."""
        return self.tubes[-1]

    @property
    def nominal_d(self) -> tuple[float, ...]:
        """Nominal (D1..DN) used to centre the bases: the file's, or a mid-range default
        ``D1 = 0.2 L1``, ``D_{j+1} = D_j + 0.4 (L_{j+1} - L_j)`` (feasible: each tube keeps 0.6 of
        its extra length beyond the next outer one)."""
        if self.discretisation.nominal_d is not None:
            return self.discretisation.nominal_d
        d = [0.2 * self.tubes[0].length]
        for t0, t1 in zip(self.tubes, self.tubes[1:]):
            d.append(d[-1] + 0.4 * (t1.length - t0.length))
        return tuple(d)

    def with_discretisation(self, basis_order=None, steps=None, basis=None, nominal_d=None) -> "Robot":
        """A copy with another discretisation; ints apply to all 2N sections. Without ``steps``
        the grid follows the new orders unless this robot's steps were explicit
        (docs/discretisation.md section 3)."""
        d = self.discretisation
        n = 2 * len(self.tubes)
        if steps is not None:
            steps = _per_section(steps, "steps", n)
        elif not d.steps_follow_order:
            steps = d.steps
        d = Discretisation(
            basis=d.basis if basis is None else basis,
            basis_order=d.basis_order if basis_order is None else _per_section(basis_order, "basis_order", n),
            steps=steps,
            nominal_d=d.nominal_d if nominal_d is None else tuple(float(x) for x in nominal_d))
        return replace(self, discretisation=d)


def _per_section(value, name, n) -> tuple[int, ...]:
    """``value`` as ``n`` integers, one per section (a scalar applies to every section)."""
    if np.ndim(value) == 0:
        value = (value,) * n
    value = tuple(value)
    if len(value) != n:
        raise InvalidInputError(f"discretisation.{name}", value, f"an int or {n} ints (S1..S{n})")
    out = []
    for k, v in enumerate(value):
        try:
            ok = not isinstance(v, (bool, str)) and int(v) == v
        except (TypeError, ValueError, OverflowError):
            ok = False
        if not ok:
            raise InvalidInputError(f"discretisation.{name}[{k}]", v, "an integer")
        out.append(int(v))
    return tuple(out)


def _check_order(k, order, n_sections):
    _check_range(f"discretisation.basis_order[{k}] ({section_names(n_sections // 2)[k]})", order, 0, MAX_BASIS_ORDER)


def _check_range(name, value, lo, hi, lo_open=False, hi_open=False):
    value = check_finite(name, value)
    bad_lo = value <= lo if lo_open else value < lo
    bad_hi = value >= hi if hi_open else value > hi
    if bad_lo or bad_hi:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise InvalidInputError(name, value, f"in {lb}{lo:g}, {hi:g}{rb}")


def validate_robot(robot: Robot) -> None:
    """Reject non-physical robots with an error naming the field (SI names) and its valid range."""
    if not isinstance(robot.tubes, tuple) or len(robot.tubes) < 2 or not all(isinstance(t, Tube) for t in robot.tubes):
        raise InvalidInputError("tubes", robot.tubes, "a tuple of at least 2 Tubes, outermost first")
    if len(robot.tubes) > MAX_TUBES:
        raise InvalidInputError("robot.tubes", f"{len(robot.tubes)} tubes", f"2 to {MAX_TUBES} tubes (MAX_TUBES)")
    if not isinstance(robot.discretisation, Discretisation):
        raise InvalidInputError("discretisation", robot.discretisation, "a Discretisation")
    for j, t in enumerate(robot.tubes):
        p = f"tube[{j}]"
        _check_range(f"{p}.length", t.length, 0.0, 10.0, lo_open=True)
        _check_range(f"{p}.outer_radius", t.outer_radius, 0.0, 0.05, lo_open=True)
        _check_range(f"{p}.inner_radius", t.inner_radius, 0.0, t.outer_radius, hi_open=True)
        _check_range(f"{p}.youngs_modulus", t.youngs_modulus, 0.0, 1e13, lo_open=True)
        _check_range(f"{p}.shear_modulus", t.shear_modulus, 0.0, 1e13, lo_open=True)
        _check_range(f"{p}.density", t.density, 0.0, 1e5)
        pc = t.precurvature
        if len(pc.coefficients) == 0 or len(pc.coefficients) > MAX_PRECURVATURE_TERMS:
            raise InvalidInputError(f"{p}.precurvature.coefficients", pc.coefficients,
                                    f"1 to {MAX_PRECURVATURE_TERMS} coefficients")
        for i, c in enumerate(pc.coefficients):
            _check_range(f"{p}.precurvature.coefficients[{i}]", c, -1e6, 1e6)
        _check_range(f"{p}.precurvature.straight_length", pc.straight_length, 0.0, t.length)
        _check_range(f"{p}.precurvature.plane_angle", pc.plane_angle, -4 * pi, 4 * pi)
        kmax = float(np.max(np.abs(pc.magnitude(np.linspace(0.0, t.length, 201)))))
        if kmax * t.outer_radius > 0.1:
            raise InvalidInputError(
                f"{p}.precurvature", f"max strain {kmax * t.outer_radius:.3g}",
                "a peak bending strain kappa*outer_radius below 0.1 (elastic tubes)")
    for j, (outer, inner) in enumerate(zip(robot.tubes, robot.tubes[1:])):
        if inner.outer_radius >= outer.inner_radius:
            raise InvalidInputError(f"tube[{j + 1}].outer_radius", inner.outer_radius,
                                    f"< tube[{j}].inner_radius = {outer.inner_radius:g} m (the inner tube must fit "
                                    "with a positive clearance)")
        if inner.length <= outer.length:
            raise InvalidInputError(f"tube[{j + 1}].length", inner.length,
                                    f"> tube[{j}].length = {outer.length:g} m (the inner tube must protrude)")
    d = robot.discretisation
    n = 2 * len(robot.tubes)
    if d.basis not in BASIS_NAMES:
        raise InvalidInputError("discretisation.basis", d.basis, f"one of {sorted(BASIS_NAMES)}")
    _per_section(d.basis_order, "basis_order", n)
    _per_section(d.steps, "steps", n)
    names = section_names(len(robot.tubes))
    for k in range(n):
        _check_order(k, d.basis_order[k], n)
        _check_range(f"discretisation.steps[{k}] ({names[k]})", d.steps[k], 1, MAX_STEPS)
        least = minimum_steps(d.basis_order[k])
        if d.steps[k] < least:
            raise InvalidInputError(
                f"discretisation.steps[{k}] ({names[k]})", d.steps[k],
                f">= {least} for basis order {d.basis_order[k]}: its {d.basis_order[k] + 1} functions per mode need "
                f"as many Gauss points (2 per step), else a strain is invisible to the energy and the kinematics "
                f"(docs/discretisation.md section 2); omit steps to use {default_steps(d.basis_order)[k]}")
    if d.nominal_d is not None:
        if len(d.nominal_d) != len(robot.tubes):
            raise InvalidInputError("discretisation.nominal_d", d.nominal_d, f"{len(robot.tubes)} values (D1..DN, m)")
        validate_q_b(robot, tuple(d.nominal_d) + (0.0,) * len(robot.tubes), name="discretisation.nominal_d")


Q_B_NAMES = q_b_names(2)
MIN_GUIDE_SECTION = 1e-6  # m


def validate_q_b(robot: Robot, q_b, name: str = "q_b") -> np.ndarray:
    """Check base kinematics ``[D1..DN, a1..aN]`` (m, rad) against the feasible set (docs/model.md
    §2.2, docs/ntubes.md).

    ``0 < D1 < L1`` (tube 1 not retracted past its length), ``D_{j+1} > D_j`` (tube j+1's base behind
    tube j's), ``L_{j+1} - D_{j+1} > L_j - D_j`` (tube j+1 protrudes from tube j), rotations finite.
    The guide sections (``D1`` and every ``D_{j+1} - D_j``) must be at least ``MIN_GUIDE_SECTION``
    long: at zero length their torsion coordinates drop out of the equations and the insertion
    forces would be undetermined.
    """
    if not isinstance(robot, Robot):
        raise InvalidInputError("robot", type(robot).__name__, "a ctr_fmu.Robot (e.g. from ctr_fmu.load_robot)")
    n = len(robot.tubes)

    def expected():  # the messages are built only for an error: this check runs in every real-time step
        return f"an array of {2 * n} values [" + ", ".join(f"{v} {'m' if v[0] == 'D' else 'rad'}" for v in q_b_names(n)) + "]"

    try:
        q = np.asarray(q_b, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(name, q_b, expected()) from None
    if q.shape != (2 * n,):
        raise InvalidInputError(name, np.shape(q_b), expected())
    values = q.tolist()  # Python floats: the checks below compare scalars
    k = first_nonfinite(values)
    if k is not None:
        raise InvalidInputError(f"{name}[{k}] ({q_b_names(n)[k]})", q[k], "finite (not NaN or infinite)")
    L = [t.length for t in robot.tubes]
    if not (MIN_GUIDE_SECTION <= values[0] < L[0]):
        raise InvalidInputError(f"{name}[0] (D1)", q[0],
                                f"in [{MIN_GUIDE_SECTION:g}, {L[0]:g}) m: tube 1 cannot be retracted past its length, "
                                f"and a guide section {section_names(n)[n - 1]} of zero length would leave its torsion "
                                "undetermined")
    for j in range(1, n):
        D0, D = values[j - 1], values[j]
        if D < D0 + MIN_GUIDE_SECTION:
            raise InvalidInputError(f"{name}[{j}] (D{j + 1})", D,
                                    f">= D{j} + {MIN_GUIDE_SECTION:g} = {D0 + MIN_GUIDE_SECTION:g} m: tube {j + 1}'s "
                                    f"base lies behind tube {j}'s, and a guide section {section_names(n)[n - 1 - j]} of zero "
                                    "length would leave its torsion undetermined")
        if not (L[j] - D > L[j - 1] - D0):
            raise InvalidInputError(f"{name}[{j}] (D{j + 1})", D,
                                    f"< {L[j] - L[j - 1] + D0:g} m (= L{j + 1} - L{j} + D{j}): tube {j + 1} must "
                                    f"protrude from tube {j}")
    return q


def section_lengths(robot: Robot, q_b) -> np.ndarray:
    """Lengths (m) of the 2N sections, proximal to distal (:func:`section_expressions`): two tubes
    ``D2 - D1``, ``D1``, ``L1 - D1``, ``(L2 - D2) - (L1 - D1)`` (docs/model.md §2.2)."""
    n = len(robot.tubes)
    D = [q_b[j] for j in range(n)]
    exposed = [t.length - d for t, d in zip(robot.tubes, D)]  # L_j - D_j
    guide = [D[j] - D[j - 1] for j in range(n - 1, 0, -1)] + [D[0]]
    exterior = [exposed[0]] + [exposed[j] - exposed[j - 1] for j in range(1, n)]
    return np.array(guide + exterior)


def check_sections(robot: Robot, q_b, min_section: float, name: str) -> None:
    """:func:`validate_q_b`, and every section at least ``min_section`` (m) long."""
    validate_q_b(robot, q_b, name=name)
    n = len(robot.tubes)
    for sec, expr, length in zip(section_names(n), section_expressions(n), section_lengths(robot, q_b)):
        if length < min_section:
            raise InvalidInputError(f"{name}: section {sec} length ({expr})", length,
                                    f">= min_section = {min_section:g} m")
