"""The simulated intervention of the seed's Section IV: navigation until contact, then perception.

Stage 1 (IV-A): inverse kinematics to each way-point with zero tip force, linear ramping of q_b in
small steps; at every step the robot (the plant: the forward problem in contact with the true
sphere) produces the base loads, the estimator turns them into a tip force, and contact is
detected when its magnitude exceeds a threshold set above the free-motion estimation noise.

Stage 2 (IV-B): palpation moves from the first contact (targets past the contact point, at
tangential offsets), estimation at every step; the centre is the least-squares intersection of
the radial lines through the estimated contact points along the estimated forces, the radius and
the polynomial force field come from eq. (21).

The scenario file (``models/scenario.toml``) holds the sphere, way-points, thresholds and steps,
in unit-suffixed keys.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError, check_finite
from ..estimation.readings import reading_std
from ..estimation.tracker import EstimatorTracker
from ..model.environment import tangent_basis
from ..statics.contact import forward_in_contact, tip_compliance
from ..statics.forward import forward
from ..statics.inverse import inverse_kinematics
from .blas import single_threaded_blas
from .config import MODELS, PLANTS, ScenarioConfig, load_scenario
from .control import hybrid_control
from .friction import AxialFriction
from .perception import Perception, PoseRecord, fit_force_field, fit_sphere_likelihood, intersect_radial_lines
from .report import Log, field_error, field_error_relative

__all__ = ["Intervention", "PlantState", "choose_method", "configure", "describe_conditions", "run"]


@dataclass(frozen=True)
class PlantState:
    """What the plant reports at a step (SI): base loads, true tip and true contact force."""

    tau_b: np.ndarray
    tip_position: np.ndarray
    tip_force: np.ndarray
    converged: bool


class Intervention:
    """The plant (the true sphere in contact) and the estimator stepped together along q_b paths.

    ``plant``: "gvs" or "rigid-link" (default: the scenario's ``plant.model``). The plant's
    readings carry its inter-tube axial friction (:mod:`ctr_fmu.intervention.friction`) and the
    sensors' noise: each reading is the mean of ``samples_per_reading`` samples of standard
    deviation ``reading_std``.
    """

    def __init__(self, cfg: ScenarioConfig, plant: str | None = None):
        plant = cfg.plant if plant is None else plant
        if plant not in PLANTS:
            raise InvalidInputError("plant", plant, f"one of {PLANTS}")
        self.cfg = cfg
        self.plant_kind = plant
        self.log = Log()
        self.estimates = []  # every estimate of move_to, in order
        self._rigid = None
        if plant == "rigid-link":
            from .hybrid import RigidLinkContactPlant

            self._rigid = RigidLinkContactPlant(cfg.robot, cfg.sphere, cfg.rigid_link_links)
        self.rng = np.random.default_rng(cfg.noise_seed)
        self.friction = AxialFriction(cfg.friction)
        self.plant = self._plant(cfg.start_q_b, None)
        self.noise_free = not np.any(cfg.reading_std > 0)
        self.method, self.method_reason = choose_method(cfg)
        self.tracker = EstimatorTracker(cfg.robot, method=self.method, frame="spatial", initial=None,
                                        reading_std=None if self.noise_free else cfg.reading_std_mean)
        self.estimate = self.tracker.step(cfg.start_q_b, self.reading(cfg.start_q_b))
        self.q_b = cfg.start_q_b.copy()

    def move_to(self, q_target, steps, stage, stop_on_contact=False):
        """Ramp q_b linearly to ``q_target``; return True if contact was detected on the way."""
        q0 = self.q_b.copy()
        for k in range(1, steps + 1):
            q = q0 + (q_target - q0) * k / steps
            self.plant = self._plant(q, self.plant)
            if not self.plant.converged:
                raise RuntimeError(f"{stage}: plant did not converge at q_b = {q}")
            tau = self.reading(q)
            self.estimate = self.tracker.step(q, tau)
            self.estimates.append(self.estimate)
            self.q_b = q
            self.log.add(stage, q, self.plant, self.estimate, tau)
            if stop_on_contact and self.in_contact(self.estimate):
                return True
        return False

    def in_contact(self, est) -> bool:
        """Contact: a converged estimate above ``contact_threshold``, and, with noisy readings, one
        that moves the readings by more than ``contact_significance`` standard deviations
        (``|G F|``, G the estimate's sensitivity): where a force direction is barely observable
        (F_x at coplanar tubes: std up to 0.15 N at 1 mN of noise) its estimate is large but
        insignificant."""
        if not (est.converged and np.linalg.norm(est.tip_force) > self.cfg.contact_threshold):
            return False
        return self.noise_free or np.linalg.norm(est.sensitivity @ est.tip_force) > self.cfg.contact_significance

    def reading(self, q_b):
        """The base loads the actuators measure at ``q_b`` (the pose the plant was just solved at):
        the plant's, its friction, and the mean of ``samples_per_reading`` noise samples."""
        std = self.cfg.reading_std
        noise = self.rng.normal(size=(self.cfg.samples_per_reading, std.size)).mean(axis=0) * std
        return self.plant.tau_b + self.friction.loads(q_b) + noise

    def _plant(self, q_b, guess):
        """The true robot at ``q_b`` against the true sphere: base loads, tip, contact force."""
        if self._rigid is None:
            return forward_in_contact(self.cfg.robot, q_b, self.cfg.sphere, guess=guess)
        res, F, _ = self._rigid.solve(np.asarray(q_b))
        return PlantState(tau_b=res.tau_b, tip_position=res.tip_position, tip_force=F, converged=res.converged)

    def ik(self, target):
        eq = forward(self.cfg.robot, self.q_b, np.zeros(3), frame="spatial")
        sol = inverse_kinematics(self.cfg.robot, target, np.zeros(3), guess=eq, frame="spatial",
                                 hold_relative_rotations=True)
        return sol.q_b, sol

    def navigate(self) -> bool:
        """Stage 1: way-points with zero-force inverse kinematics until contact."""
        for p in self.cfg.waypoints:
            q_target, _ = self.ik(p)
            if self.move_to(q_target, self.cfg.steps_per_segment, "navigation", stop_on_contact=True):
                return True
        return False

    def palpate(self) -> Perception:
        """Stage 2: palpation moves around the first contact; perceive centre, radius and field:
        the two-stage method (radial lines through the contacts, then eq. 21), and from it the
        maximum-likelihood fit to every palpation pose (``perception.fit = "likelihood"``)."""
        est = self.estimate
        p0 = est.equilibrium.tip_position.copy()
        n = est.tip_force / np.linalg.norm(est.tip_force)  # out of the sphere
        t1, t2 = tangent_basis(n)
        first = len(self.estimates)
        contacts = []
        back = p0 + n * 1e-3  # lift off between palpations
        for u, v in self.cfg.palpation_offsets:
            for target, record in ((back + u * t1 + v * t2, False),
                                   (p0 - n * self.cfg.palpation_depth + u * t1 + v * t2, True)):
                q_target, _ = self.ik(target)
                self.move_to(q_target, self.cfg.steps_per_move, "palpation")
                if record:  # every step of the press that sees contact: points and forces for eq. (21)
                    contacts += [(e.equilibrium.tip_position, e.tip_force) for e in self.estimates[-self.cfg.steps_per_move:]
                                 if self.in_contact(e)]
        pts = np.array([c[0] for c in contacts])
        frc = np.array([c[1] for c in contacts])
        centre = intersect_radial_lines(pts, frc, weights=np.sum(frc**2, axis=1))
        fit = fit_force_field(pts, frc, centre.centre, order=self.cfg.field_order)
        two = Perception(centre=centre.centre, radius=fit.radius, coefficients=fit.coefficients,
                         lines=len(pts), centre_rms_distance=centre.rms_distance,
                         max_penetration=float(fit.radius - np.linalg.norm(pts - centre.centre, axis=1).min()),
                         first_contact=p0)
        self.palpation_estimates = [e for e in self.estimates[first:] if e.converged]
        if self.cfg.perception_fit == "two-stage":
            return two
        records = [PoseRecord(force=e.tip_force, tip=e.equilibrium.tip_position, compliance=tip_compliance(e.equilibrium),
                              sensitivity=e.sensitivity) for e in self.palpation_estimates]
        ml = fit_sphere_likelihood(records, two.centre, two.radius, two.coefficients[1:],
                                   depth_scale=max(two.max_penetration, 1e-4),
                                   force_scale=float(np.linalg.norm(frc, axis=1).max()))
        depth = ml.radius - np.linalg.norm(ml.tips - ml.centre, axis=1)
        return replace(two, centre=ml.centre, radius=ml.radius, coefficients=ml.coefficients,
                       max_penetration=float(depth.max()), fit="likelihood", poses=len(records),
                       centre_std=ml.centre_std, radius_std=ml.radius_std, start=two)


def choose_method(cfg: ScenarioConfig) -> tuple[str, str]:
    """The estimator the conditions call for, and why (``navigation.method = "auto"``): ``summed``
    when the plant has inter-tube axial friction (it cancels in ``tau_D1 + ... + tau_DN``, the sum
    ``summed`` fits: docs/intervention.md, "The friction study"), else ``lm`` (all 2N readings)."""
    if cfg.method != "auto":
        return cfg.method, "set by the scenario's navigation.method"
    n = cfg.robot.n_tubes
    total = " + ".join(f"tau_D{j + 1}" for j in range(n))
    if cfg.friction > 0:
        return "summed", (f"the plant has inter-tube axial friction ({cfg.friction:g} N): it cancels in {total}, "
                          "which summed fits, while lm would read it as a tip force")
    return "lm", f"no friction in the plant: lm uses all {2 * n} readings"


def configure(cfg: ScenarioConfig, plant: str | None = None, reading_noise: float | None = None,
              friction: float | None = None, noise_seed: int | None = None) -> ScenarioConfig:
    """The scenario with the command line's overrides (None: the file's value): ``plant`` (one of
    PLANTS), ``reading_noise`` (N per sample, replacing ``navigation.reading_noise_n``; the torques
    get it times ``lever_arm_mm``), ``friction`` (N, ``plant.friction_n``), ``noise_seed``."""
    if plant is not None:
        if plant not in PLANTS:
            raise InvalidInputError("plant", plant, f"one of {PLANTS}")
        cfg = replace(cfg, plant=plant)
    if reading_noise is not None:
        noise = check_finite("reading_noise (N)", reading_noise)
        if noise < 0:
            raise InvalidInputError("reading_noise (N)", noise, ">= 0 N")
        cfg = replace(cfg, reading_std=reading_std(noise, cfg.lever_arm, cfg.robot.n_tubes))
    if friction is not None:
        level = check_finite("friction (N)", friction)
        if level < 0:
            raise InvalidInputError("friction (N)", level, ">= 0 N")
        cfg = replace(cfg, friction=level)
    if noise_seed is not None:
        if isinstance(noise_seed, bool) or not isinstance(noise_seed, (int, np.integer)) or noise_seed < 0:
            raise InvalidInputError("noise_seed", noise_seed, "an integer >= 0")
        cfg = replace(cfg, noise_seed=int(noise_seed))
    return cfg


def describe_conditions(job: Intervention) -> list[str]:
    """The run's conditions in words: plant, sensors, friction, and the estimator with its reason."""
    cfg = job.cfg
    plant = "GVS model (the estimator's own: a chain check)" if job.plant_kind == "gvs" else \
        f"Pinocchio rigid-link model, {cfg.rigid_link_links} links (reference/rigid_link.py)"
    std, mean, n = cfg.reading_std, cfg.reading_std_mean, cfg.robot.n_tubes
    return [f"plant: {plant} in contact with the true sphere; estimator, inverse kinematics and controller: GVS model",
            f"readings ({2 * n}: {n} insertion forces, {n} torques): noise {std[0]:g} N, {std[n]:g} N m per sample "
            f"(seed {cfg.noise_seed}), the mean of {cfg.samples_per_reading} samples per pose: {mean[0]:.3g} N, "
            f"{mean[n]:.3g} N m",
            f"friction: inter-tube axial Coulomb friction {cfg.friction:g} N",
            f"estimator: {job.method} ({job.method_reason})"]


def run(path=MODELS / "scenario.toml", out=None, progress=print, control=True, plant: str | None = None,
        fmu: bool = False, reading_noise: float | None = None, friction: float | None = None,
        noise_seed: int | None = None):
    """Run navigation, perception and (``control``) hybrid control; return
    ``(Intervention, Perception or None, Tracking or None)``. ``plant``, ``reading_noise`` (N),
    ``friction`` (N) and ``noise_seed`` replace the file's values (:func:`configure`). Runs with one
    BLAS thread (:mod:`ctr_fmu.intervention.blas`)."""
    with single_threaded_blas():
        return _run(configure(load_scenario(path), plant, reading_noise, friction, noise_seed), out, progress,
                    control, fmu)


def _run(cfg: ScenarioConfig, out, progress, control: bool, fmu: bool):
    """:func:`run` on a configured scenario."""
    job = Intervention(cfg)
    for line in describe_conditions(job):
        progress(line)
    progress(f"[1/3] navigation through {len(cfg.waypoints)} way-points ...")
    touched = job.navigate()
    if not touched:
        progress("      no contact detected")
        return job, None, None
    job.contact_step = len(job.log.rows)
    f = job.estimate.tip_force
    progress(f"      contact detected at step {job.contact_step}: |F_est| = {np.linalg.norm(f):.4f} N "
             f"(true {np.linalg.norm(job.plant.tip_force):.4f} N)")
    progress(f"[2/3] palpation: {len(cfg.palpation_offsets)} moves ...")
    per = job.palpate()
    sp = cfg.sphere
    cond = [e.condition_number for e in job.palpation_estimates]
    n = cfg.robot.n_tubes
    rel = np.degrees([e.equilibrium.q_b[n + 1:] - e.equilibrium.q_b[n] for e in job.palpation_estimates])
    spans = ", ".join(f"a{j + 2} - a1 {rel[:, j].min():.1f} to {rel[:, j].max():.1f} deg" for j in range(n - 1))
    progress(f"      {len(job.palpation_estimates)} poses, relative tube rotation {spans}; "
             f"condition number of the readings' sensitivity to the tip force {min(cond):.3g} to {max(cond):.3g}")
    for p_, label in (((per.start, "two-stage (radial lines, eq. 21)"), (per, "maximum likelihood"))
                      if per.start is not None else ((per, "two-stage (radial lines, eq. 21)"),)):
        progress(f"      {label}: centre error {np.linalg.norm(p_.centre - sp.centre) * 1e3:.4f} mm, radius error "
                 f"{abs(p_.radius - sp.radius) * 1e3:.4f} mm, field error {field_error_relative(p_, sp) * 100:.2f} % "
                 f"over the palpated 0-{p_.max_penetration * 1e3:.2f} mm")
    progress(f"      centre  perceived {np.round(per.centre * 1e3, 4)} mm, true {np.round(np.array(sp.centre) * 1e3, 4)} mm"
             + ("" if per.centre_std is None else f" (std {np.array2string(per.centre_std * 1e3, precision=3)} mm)"))
    progress(f"      radius  perceived {per.radius * 1e3:.4f} mm, true {sp.radius * 1e3:.4f} mm"
             + ("" if per.radius_std is None else f" (std {per.radius_std * 1e3:.3f} mm)"))
    progress(f"      field   perceived a = {np.array2string(per.coefficients, precision=4)}, "
             f"true a = {np.array2string(np.concatenate([[0.0], sp.coefficients]), precision=4)}; "
             f"max |P - P_true| {field_error(per, sp) * 1e3:.3f} mN over the palpated 0-{per.max_penetration * 1e3:.2f} mm")
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        job.log.write_csv(out / f"{cfg.name}.csv")
    track = None
    if control:
        progress(f"[3/3] hybrid position/force control: {cfg.duration:g} s in steps of {cfg.control_step * 1e3:g} ms "
                 f"through the co-simulation master (estimator{' and robot' if job.plant_kind == 'gvs' else ''}: "
                 f"{('FMU' if fmu else 'Python component') + ('s' if job.plant_kind == 'gvs' else '')}) ...")
        track = hybrid_control(job, per, fmu=fmu, log=None if out is None else out / f"{cfg.name}-control.csv")
        for line in track.plan.design.summary().splitlines():
            progress("      " + line)
        progress("      path         statically stable: smallest contact stiffness eigenvalue "
                 f"{track.plan.stiffness_margin:.3g} N/m "
                 f"(t = {track.plan.weakest_time:.3g} s)")
        for r, f, label in ((track.rmse_position_true * 1e3, track.rmse_force_true, "against the true sphere's path"),
                            (track.rmse_position * 1e3, track.rmse_force, "against the perceived path")):
            progress(f"      tracking RMSE x {r[0]:.4f} mm, y {r[1]:.4f} mm, z {r[2]:.4f} mm, normal force "
                     f"{f:.5f} N (desired {cfg.desired_force:g} N), {label}")
        if out is not None:  # again, with the approach to the path's start
            job.log.write_csv(out / f"{cfg.name}.csv")
    return job, per, track


