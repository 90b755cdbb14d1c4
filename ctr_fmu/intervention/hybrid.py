"""Stage 3 of the intervention (seed IV-C): hybrid position/force control along an ellipse
projected on the perceived sphere, closed around the co-simulated robot through the master.

Units, stepped Gauss-Seidel in this order every communication step ``Ts``:

* ``controller`` (this module): reads the estimator's tip force and tip position of the previous
  step; the position part puts the target on the path ``c + D n(t)`` (``c`` the perceived centre,
  ``n(t)`` the direction of a projected ellipse), the force part is the PI loop of
  :mod:`ctr_fmu.intervention.force_control` on the normal force, which moves the target's depth; constrained
  inverse kinematics with the perceived force field (the tip force the target implies) gives q_b.
* ``robot``: the plant, the robot in contact with the true sphere: the GVS model
  (:class:`ctr_fmu.cosim.components.ContactRobotUnit`, or its FMU ``CtrContactRobot.fmu``) or the
  rigid-link model (:class:`RigidLinkContactRobotUnit`); out: the four base-load readings.
* ``estimator``: the estimator unit of :mod:`ctr_fmu.cosim.components` (tip force from q_b and
  the base loads alone).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from ..cosim.components import Component, ContactRobotUnit, EstimatorUnit, StepFailure, Unit
from ..cosim.master import Master
from ..cosim.variables import (
    TIP_FORCE,
    TIP_POSITION,
    Variable,
    VariableTable,
    q_b_rows,
    reading_std_names,
    signal_variables,
    tau_b_rows,
)
from ..errors import InvalidInputError
from ..model.description import load_robot
from ..model.environment import SoftSphere, tangent_basis
from ..statics.contact import forward_in_contact
from ..statics.inverse import inverse_kinematics
from .force_control import DiscretePI, ForceLoopDesign
from .friction import AxialFriction

__all__ = ["FrictionContactRobotUnit", "HybridControllerUnit", "PathSpec", "RigidLinkContactPlant",
           "RigidLinkContactRobotUnit",
           "contact_parameters", "controller_table", "hybrid_master", "identify_stiffness"]


@dataclass(frozen=True)
class PathSpec:
    """The ellipse projected on the sphere: ``n(t) ~ n0 + tan(a) cos(w t) t1 + tan(b) sin(w t) t2``."""

    normal: np.ndarray  # n0, unit, out of the sphere
    semi_axes: tuple[float, float]  # rad
    period: float  # s
    force: float  # desired normal force, N

    def direction(self, t: float) -> np.ndarray:
        n0 = self.normal
        t1, t2 = tangent_basis(n0)
        w = 2 * np.pi / self.period
        v = n0 + np.tan(self.semi_axes[0]) * (np.cos(w * t) - 1.0) * t1 + np.tan(self.semi_axes[1]) * np.sin(w * t) * t2
        return v / np.linalg.norm(v)


def controller_table(n_tubes: int = 2) -> VariableTable:
    inputs = signal_variables(TIP_FORCE, "input", (0.0,) * 3) + signal_variables(TIP_POSITION, "input", (0.0,) * 3)
    outputs = signal_variables(q_b_rows(n_tubes), "output") + tuple(
        Variable(f"target_{c}_m", "Real", "output", None, "m", f"commanded tip target, {c}") for c in "xyz")
    outputs += (Variable("desired_force_N", "Real", "output", None, "N", "desired normal force"),
                Variable("normal_force_N", "Real", "output", None, "N", "estimated normal force"),
                Variable("depth_command_m", "Real", "output", None, "m", "force-loop correction of the depth"))
    return VariableTable("controller", inputs + outputs)


class HybridControllerUnit(Unit):
    """Hybrid position/force controller (see the module docstring) as a co-simulation unit."""

    def __init__(self, robot, centre, radius, coefficients, path: PathSpec, design: ForceLoopDesign, start_eq):
        super().__init__(controller_table(robot.n_tubes))
        self.robot, self.centre, self.radius = robot, np.asarray(centre), radius
        self.coefficients = np.asarray(coefficients)  # a_0..a_n of the perceived field
        self.path, self.design, self.start_eq = path, design, start_eq
        self.distance = self.radius - self._depth_for(path.force)

    def field_magnitude(self, s):
        """The perceived field P(s) (eq. 19), N, zero outside the sphere."""
        return float(np.polynomial.polynomial.polyval(s, self.coefficients)) if s > 0 else 0.0

    def _depth_for(self, force):
        """Penetration at which the perceived field gives ``force`` (monotone bisection)."""
        lo, hi = 0.0, self.radius
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.field_magnitude(mid) < force else (lo, mid)
        return 0.5 * (lo + hi)

    def _configure(self):
        self.pi = DiscretePI(self.design)
        self.eq = self.start_eq
        self.t = 0.0
        self.first = True  # the initial solve has no force reading yet

    def step(self, current_time, step_size):
        self.t = current_time + step_size
        return super().step(current_time, step_size)

    def _solve(self, x):
        F, tip = np.array(x[:3]), np.array(x[3:])
        n = self.path.direction(self.t)
        radial = tip - self.centre
        normal_force = float(F @ (radial / np.linalg.norm(radial)))
        delta = 0.0 if self.first else self.pi.step(self.path.force - normal_force)
        self.first = False
        D = self.distance - delta
        target = self.centre + D * n
        model_force = self.field_magnitude(self.radius - D) * n  # what the perceived field pushes back with
        sol = inverse_kinematics(self.robot, target, model_force, guess=self.eq, frame="spatial")
        if not sol.converged:
            raise StepFailure(f"constrained inverse kinematics failed: {sol.message}")
        self.eq = sol
        return sol.q_b.tolist() + target.tolist() + [self.path.force, normal_force, delta]


def contact_parameters(sphere: SoftSphere, reading_std=None, seed: int = 0, start_force=None, n_tubes: int = 2) -> dict:
    """The parameters of a contact robot unit (FMU or component) for this sphere, noise and start."""
    std = np.zeros(2 * n_tubes) if reading_std is None else np.asarray(reading_std, dtype=float)
    params = {f"centre_{c}_m": x for c, x in zip("xyz", sphere.centre)} | {"radius_m": sphere.radius}
    params |= {f"a{i}_N_per_m{i}": a for i, a in enumerate(sphere.coefficients, start=1)}
    params |= dict(zip(reading_std_names(n_tubes), std.tolist())) | {"noise_seed": int(seed)}
    start = np.zeros(3) if start_force is None else start_force
    return params | {f"start_contact_force_{c}_N": float(f) for c, f in zip("xyz", start)}


def hybrid_master(robot_file, true_sphere, perceived, path: PathSpec, design: ForceLoopDesign, start_force,
                  start_ik, plant: str = "gvs", reading_std=None, seed: int = 0, fmus=None,
                  links: int = 100, method: str = "lm", friction: AxialFriction | None = None) -> Master:
    """controller -> robot (true contact; ``plant`` "gvs" or "rigid-link" with ``links`` links) ->
    estimator (``method``), Gauss-Seidel with step ``design.Ts``. ``start_force``: the contact force
    (N, spatial) the plant's first contact solve starts from. ``reading_std``: the noise of one
    reading (2N values: N..., N m...). ``friction``: the plant's inter-tube friction, in the state the
    earlier stages left it (copied). ``fmus``: ``{"estimator": path, "contact": path}`` of built
    FMUs (``CtrEstimator.fmu``, ``CtrContactRobot.fmu``) to run instead of the in-process
    components (the rigid-link plant is a component only; the contact FMU has no friction)."""
    fmus = fmus or {}
    friction = AxialFriction(0.0) if friction is None else friction
    robot = load_robot(robot_file)
    m = Master(design.Ts, algorithm="gauss-seidel", on_fault="stop")
    m.add_component("controller", Component(HybridControllerUnit(robot, perceived.centre, perceived.radius,
                                                                 perceived.coefficients, path, design, start_ik)))
    n = robot.n_tubes
    params = contact_parameters(true_sphere, reading_std, seed, start_force, n)
    if plant == "rigid-link":
        m.add_component("robot", Component(RigidLinkContactRobotUnit(robot_file, true_sphere, links, friction)), params)
    elif "contact" in fmus:
        if friction.level > 0:
            raise InvalidInputError("plant.friction_n", friction.level, "0 N with --fmu (the contact FMU has no friction)")
        m.add_fmu("robot", fmus["contact"], params)
    else:
        m.add_component("robot", Component(FrictionContactRobotUnit(robot_file, true_sphere, friction)), params)
    est_params = {"frame": "spatial", "method": method}
    if reading_std is not None and np.all(np.asarray(reading_std) > 0):  # the estimator weights the sensors' noise
        est_params |= dict(zip(reading_std_names(n), np.asarray(reading_std, dtype=float).tolist()))
    if "estimator" in fmus:
        m.add_fmu("estimator", fmus["estimator"], est_params)
    else:
        m.add_component("estimator", Component(EstimatorUnit(robot_file, shape_samples=2, frame="spatial")), est_params)
    q_names = [name for name, _, _ in q_b_rows(n)]
    m.connect("controller", "robot", q_names)
    m.connect("controller", "estimator", q_names)
    m.connect("robot", "estimator", [name for name, _, _ in tau_b_rows(n)])
    m.connect("estimator", "controller", [name for name, _, _ in TIP_FORCE] + [name for name, _, _ in TIP_POSITION])
    return m


def identify_stiffness(robot, sphere, perceived_ctrl: HybridControllerUnit, eq, step=2e-4) -> float:
    """``d F_n / d depth`` (N/m) through the plant: two contact solves at commanded depths differing
    by ``step`` along the initial normal (the series stiffness of robot and tissue)."""
    n = perceived_ctrl.path.direction(0.0)
    forces = []
    for dD in (0.0, step):
        D = perceived_ctrl.distance - dD
        target = perceived_ctrl.centre + D * n
        sol = inverse_kinematics(robot, target, perceived_ctrl.field_magnitude(perceived_ctrl.radius - D) * n, guess=eq,
                                 frame="spatial")
        plant = forward_in_contact(robot, sol.q_b, sphere, guess=sol)  # the branch the command aims at
        forces.append(float(plant.tip_force @ n))
    return (forces[1] - forces[0]) / step



class RigidLinkContactPlant:
    """The Pinocchio rigid-link model (``reference/rigid_link.py``) pressing on the true sphere: a
    robot the estimator and the controller were not built from.

    The contact ``g(F) = F - f_env(r_tip(F)) = 0`` (spatial tip force ``F``, eq. 20) is solved by
    Newton iterations on F with the Jacobian ``I - (df/dr) C``, where the tip compliance
    ``C = dr/dF`` is the GVS model's (:func:`ctr_fmu.statics.contact.tip_compliance`; the two models agree
    to ~1e-5 m, so the iteration converges fast; the fixed point itself is the rigid-link model's),
    with backtracking on ``|g|`` (the contact law is one-sided). Every rigid-link solve is warm
    started from the last one; the base loads are computed once, at the solution.
    """

    def __init__(self, robot, sphere: SoftSphere, links: int = 100, tol: float = 1e-10, max_iter: int = 30,
                 force=None):
        self.robot, self.sphere, self.links, self.tol, self.max_iter = robot, sphere, links, tol, max_iter
        self.force = np.zeros(3) if force is None else np.array(force, dtype=float)
        self.last = None  # the last rigid-link equilibrium (warm start)
        self.gvs = None  # the GVS equilibrium whose compliance drives the iteration

    def solve(self, q_b):
        """``(rigid-link result, contact force F (N, spatial), iterations)`` at base kinematics ``q_b``;
        raises :class:`StepFailure` with ``|g|`` if the contact is not resolved."""
        from ctr_fmu_reference import rigid_link

        from ..statics.contact import sphere_force_jacobian, tip_compliance
        from ..statics.forward import forward

        def residual(F, guess):
            res = rigid_link.forward(self.robot, q_b, F, frame="spatial", links=self.links, guess=guess)
            if not res.converged:
                raise StepFailure(f"rigid-link solve did not converge at F = {F} N (|r| = {res.residual_norm:.3g})",
                                  res.residual_norm)
            return res, F - self.sphere.force(res.tip_position)

        F = self.force.copy()
        res, g = residual(F, self.last)
        C = None
        for it in range(1, self.max_iter + 1):
            if np.linalg.norm(g) <= self.tol:
                self.force, self.last = F, res
                return res, F, it
            if C is None:
                self.gvs = forward(self.robot, q_b, F, frame="spatial", guess=self.gvs)
                C = tip_compliance(self.gvs)
            step = -np.linalg.solve(np.eye(3) - sphere_force_jacobian(self.sphere, res.tip_position) @ C, g)
            for _ in range(12):
                res_n, g_n = residual(F + step, res)
                if np.linalg.norm(g_n) < np.linalg.norm(g):
                    break
                step *= 0.5
            else:
                break
            F, res, g = F + step, res_n, g_n
        raise StepFailure(f"rigid-link contact did not converge in {it} iterations (|g| = {np.linalg.norm(g):.3g} N)",
                          float(np.linalg.norm(g)))


class FrictionContactRobotUnit(ContactRobotUnit):
    """:class:`~ctr_fmu.cosim.components.ContactRobotUnit` whose readings carry the plant's
    inter-tube axial friction (:mod:`ctr_fmu.intervention.friction`), from the given state on."""

    def __init__(self, robot_file, sphere: SoftSphere, friction: AxialFriction):
        super().__init__(robot_file, sphere)
        self.friction_start = friction

    def _configure(self):
        super()._configure()
        self.friction = copy.copy(self.friction_start)

    def _solve(self, x):
        nb = 2 * self.n_tubes
        out = super()._solve(x)
        return (np.asarray(out[:nb]) + self.friction.loads(x[:nb])).tolist() + out[nb:]


class RigidLinkContactRobotUnit(FrictionContactRobotUnit):
    """:class:`FrictionContactRobotUnit` with the rigid-link model as the plant."""

    def __init__(self, robot_file, sphere: SoftSphere, links: int = 100, friction: AxialFriction | None = None):
        super().__init__(robot_file, sphere, AxialFriction(0.0) if friction is None else friction)
        self.links = links

    def _configure(self):
        super()._configure()
        self.plant = RigidLinkContactPlant(self.robot, self.sphere, self.links, force=self.start_force)

    def _solve(self, x):
        nb = 2 * self.n_tubes
        res, F, _ = self.plant.solve(np.array(x[:nb]))
        readings = np.asarray(self.readings(res.tau_b)) + self.friction.loads(x[:nb])
        return (readings.tolist() + list(x[:nb]) + res.tip_position.tolist() + F.tolist()
                + [True, res.residual_norm])  # the readings, the q_b they belong to, tip, contact force
