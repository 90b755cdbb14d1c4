"""The scenario file of the intervention (``models/scenario.toml``, unit-suffixed keys): read,
checked field by field, converted to SI."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError, check_finite
from ..estimation.readings import reading_std
from ..model import fields
from ..model.conventions import METHODS
from ..model.description import load_robot, read_toml
from ..model.environment import SoftSphere
from ..model.robot import Robot
from ..model.shipped import shipped_models

__all__ = ["ESTIMATORS", "FITS", "MODELS", "PLANTS", "ScenarioConfig", "load_scenario"]

MODELS = shipped_models()
PLANTS = ("gvs", "rigid-link")  # the robot in the loop: the estimator's own model, or the rigid-link model
ESTIMATORS = METHODS + ("auto",)  # "auto": summed with friction in the plant, else lm (scenario.choose_method)
FITS = ("likelihood", "two-stage")  # perception: ML fit of the sphere to the readings, or radial lines + eq. (21)


@dataclass(frozen=True)
class ScenarioConfig:
    """A scenario file in SI units."""

    name: str
    robot_file: Path
    robot: Robot
    sphere: SoftSphere
    start_q_b: np.ndarray
    waypoints: np.ndarray  # (k, 3) m
    steps_per_segment: int
    contact_threshold: float  # N
    contact_significance: float  # how many reading stds the force must move the readings by (noisy readings)
    reading_std: np.ndarray  # (2N,) N..., N m...: noise of one sample of the base-load sensors
    lever_arm: float  # m: torque noise = force noise x lever arm
    samples_per_reading: int  # sensor samples averaged into the reading of one pose (or control step)
    noise_seed: int
    method: str  # one of ESTIMATORS
    palpation_depth: float  # m
    palpation_offsets: np.ndarray  # (k, 2) m, tangential
    steps_per_move: int
    field_order: int
    desired_force: float  # N
    ellipse_semi_axes: tuple[float, float]  # rad
    period: float  # s
    control_step: float  # s
    duration: float  # s
    loop_gains: tuple[float, float]  # k_eff Kp, k_eff Ki Ts (dimensionless, ctr_fmu.intervention.force_control)
    plant: str  # one of PLANTS
    friction: float  # N: Coulomb level of the plant's inter-tube axial friction (ctr_fmu.intervention.friction)
    rigid_link_links: int  # links of the rigid-link plant (``--plant rigid-link``)
    perception_fit: str  # one of FITS

    @property
    def reading_std_mean(self) -> np.ndarray:
        """The noise of a reading: the mean of ``samples_per_reading`` samples (N, N, N m, N m)."""
        return self.reading_std / np.sqrt(self.samples_per_reading)


def load_scenario(path) -> ScenarioConfig:
    """Read and validate an intervention scenario file."""
    path = Path(path)
    data = read_toml(path, "scenario file")
    sp, nav, per = data.get("sphere", {}), data.get("navigation", {}), data.get("perception", {})
    ctl, plant = data.get("control", {}), data.get("plant", {})
    axes = np.radians(np.asarray(ctl.get("ellipse_semi_axes_deg", [np.nan, np.nan]), float))
    if axes.shape != (2,) or not np.all((axes > 0) & (axes < 1.2)):
        raise InvalidInputError("control.ellipse_semi_axes_deg", ctl.get("ellipse_semi_axes_deg"), "two angles in (0, 69) deg")
    robot_file = path.parent / data.get("robot", "table1.toml")
    robot = load_robot(robot_file)
    sphere = SoftSphere(centre=tuple(np.asarray(sp.get("centre_mm", [np.nan] * 3), float) * 1e-3),
                        radius=check_finite("sphere.radius_mm", sp.get("radius_mm")) * 1e-3,
                        coefficients=tuple(sp.get("force_coefficients_n_per_m_i", ())))
    n = robot.n_tubes
    d = np.asarray(nav.get("start_d_mm", [np.nan] * n), float) * 1e-3
    a = np.radians(np.asarray(nav.get("start_alpha_deg", [0.0] * n), float))
    for key, value in (("start_d_mm", d), ("start_alpha_deg", a)):
        if value.shape != (n,):
            raise InvalidInputError(f"navigation.{key}", nav.get(key), f"{n} values, one per tube of {robot_file.name}")
    lever_arm = check_finite("navigation.lever_arm_mm", nav.get("lever_arm_mm", 10.0)) * 1e-3
    method = fields.choice(nav, "method", "navigation", ESTIMATORS, "auto")
    return ScenarioConfig(
        name=str(data.get("name", path.stem)), robot_file=robot_file, robot=robot, sphere=sphere,
        start_q_b=np.concatenate([d, a]),
        waypoints=fields.rows(nav, "waypoints_mm", "navigation", 3, 1e-3),
        steps_per_segment=fields.integer(nav, "steps_per_segment", "navigation", 1),
        contact_threshold=check_finite("navigation.contact_threshold_n", nav.get("contact_threshold_n")),
        contact_significance=fields.non_negative(nav, "contact_significance", "navigation", 3.0),
        reading_std=reading_std(fields.non_negative(nav, "reading_noise_n", "navigation", 0.0), lever_arm, n),
        lever_arm=lever_arm,
        samples_per_reading=fields.integer(nav, "samples_per_reading", "navigation", 1, 1),
        noise_seed=fields.integer(nav, "noise_seed", "navigation", 0) if "noise_seed" in nav else 0,
        method=method,
        palpation_depth=check_finite("perception.palpation_depth_mm", per.get("palpation_depth_mm")) * 1e-3,
        palpation_offsets=fields.rows(per, "palpation_offsets_mm", "perception", 2, 1e-3),
        steps_per_move=fields.integer(per, "steps_per_move", "perception", 1),
        field_order=fields.integer(per, "field_order", "perception", 1),
        desired_force=check_finite("control.desired_force_n", ctl.get("desired_force_n")),
        ellipse_semi_axes=(float(axes[0]), float(axes[1])),
        period=check_finite("control.period_s", ctl.get("period_s")),
        control_step=check_finite("control.step_s", ctl.get("step_s")),
        duration=check_finite("control.duration_s", ctl.get("duration_s")),
        loop_gains=(check_finite("control.kp_gain", ctl.get("kp_gain", 0.1)),
                    check_finite("control.ki_gain", ctl.get("ki_gain", 0.3))),
        plant=fields.choice(plant, "model", "plant", PLANTS, "gvs"),
        friction=fields.non_negative(plant, "friction_n", "plant", 0.0),
        rigid_link_links=fields.integer(plant, "rigid_link_links", "plant", 4) if "rigid_link_links" in plant else 100,
        perception_fit=fields.choice(per, "fit", "perception", FITS, "likelihood"),
    )
