"""What the intervention reports: the per-step log and its CSV, the perceived field's error and the
run's summary in unit-suffixed keys (``ctr-fmu scenario --json``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..estimation.readings import reading_names
from ..model.environment import SoftSphere
from .control import Tracking
from .perception import Perception

__all__ = ["Log", "field_error", "field_error_relative", "summary"]


@dataclass
class Log:
    """Every step of the run (SI units): stage, base kinematics, the readings, true and estimated
    tip and force."""

    rows: list = field(default_factory=list)

    def add(self, stage, q_b, plant, est, reading):
        self.rows.append(dict(stage=stage, q_b=np.array(q_b), reading=np.array(reading), true_tip=plant.tip_position.copy(),
                              true_force=plant.tip_force.copy(), est_tip=est.equilibrium.tip_position.copy(),
                              est_force=est.tip_force.copy(), converged=bool(est.converged)))

    def write_csv(self, path):
        n = self.rows[0]["q_b"].size // 2 if self.rows else 2
        head = (["stage"] + [f"d{j}_mm" for j in range(1, n + 1)] + [f"a{j}_deg" for j in range(1, n + 1)]
                + [f"reading_{name}" for name in reading_names(n)]) + [f"{w}_{c}_{u}" for w, u in
                                                                    (("true_tip", "mm"), ("true_force", "N"),
                                                                     ("est_tip", "mm"), ("est_force", "N"))
                                                                    for c in "xyz"] + ["estimate_converged"]
        with open(path, "w") as fh:
            fh.write(",".join(head) + "\n")
            for r in self.rows:
                vals = [r["stage"], *(r["q_b"][:n] * 1e3), *np.degrees(r["q_b"][n:]), *r["reading"], *(r["true_tip"] * 1e3),
                        *r["true_force"], *(r["est_tip"] * 1e3), *r["est_force"], int(r["converged"])]
                fh.write(",".join(v if isinstance(v, str) else f"{v:.9g}" for v in vals) + "\n")


def field_error(per: Perception, sphere: SoftSphere, samples: int = 201) -> float:
    """``max |P(s) - P_true(s)|`` (N) over the palpated penetrations ``0 <= s <= max_penetration``:
    what the perceived field is good for (its coefficients alone are ill-conditioned: over a few mm
    the monomials ``s, s^2, s^3`` are nearly collinear)."""
    s = np.linspace(0.0, per.max_penetration, samples)
    P = np.polynomial.polynomial.polyval
    return float(np.abs(P(s, per.coefficients) - P(s, [0.0, *sphere.coefficients])).max())


def field_error_relative(per: Perception, sphere: SoftSphere, samples: int = 201) -> float:
    """:func:`field_error` over the true field's force at the deepest palpated penetration: the
    field's error relative to the palpated force range (the issue's 5 % bar)."""
    return field_error(per, sphere, samples) / sphere.field(per.max_penetration)


def summary(job, per: Perception | None, track: Tracking | None, wall_time: float) -> dict:
    """The run in unit-suffixed keys (``ctr-fmu scenario --json``); None where a stage did not run."""
    cfg, sp = job.cfg, job.cfg.sphere
    n = cfg.robot.n_tubes
    out = {"scenario": cfg.name, "plant": job.plant_kind, "tubes": n,
           "rigid_link_links": cfg.rigid_link_links if job.plant_kind == "rigid-link" else None,
           "reading_noise_n": float(cfg.reading_std[0]), "reading_noise_nm": float(cfg.reading_std[n]),
           "samples_per_reading": cfg.samples_per_reading, "reading_noise_mean_n": float(cfg.reading_std_mean[0]),
           "reading_noise_mean_nm": float(cfg.reading_std_mean[n]), "friction_n": cfg.friction,
           "noise_seeds": {"stages_1_2": cfg.noise_seed, "stage_3": cfg.noise_seed + 1},
           "estimator": job.method, "estimator_reason": job.method_reason,
           "contact_detected_at_step": getattr(job, "contact_step", None),
           "coefficients_true": [0.0, *sp.coefficients], "coefficients_unit": "N/m^i (a_0..a_n)"}
    if per is not None:
        out |= {"perception_fit": per.fit, "centre_error_mm": float(np.linalg.norm(per.centre - sp.centre) * 1e3),
                "radius_error_mm": float(abs(per.radius - sp.radius) * 1e3),
                "coefficients_estimated": per.coefficients.tolist(), "field_error_n": field_error(per, sp),
                "field_error_relative": field_error_relative(per, sp),
                "palpated_depth_mm": per.max_penetration * 1e3, "radial_lines": per.lines, "palpation_poses": per.poses}
        if per.start is not None:
            out |= {"two_stage_centre_error_mm": float(np.linalg.norm(per.start.centre - sp.centre) * 1e3),
                    "two_stage_radius_error_mm": float(abs(per.start.radius - sp.radius) * 1e3),
                    "two_stage_field_error_relative": field_error_relative(per.start, sp),
                    "centre_std_mm": (per.centre_std * 1e3).tolist(), "radius_std_mm": per.radius_std * 1e3}
    if track is not None:
        r, rt = track.rmse_position * 1e3, track.rmse_position_true * 1e3
        out |= {"rmse_x_mm": float(r[0]), "rmse_y_mm": float(r[1]), "rmse_z_mm": float(r[2]),
                "rmse_force_n": track.rmse_force,
                "rmse_true_path_x_mm": float(rt[0]), "rmse_true_path_y_mm": float(rt[1]),
                "rmse_true_path_z_mm": float(rt[2]), "rmse_true_force_n": track.rmse_force_true,
                "desired_force_n": cfg.desired_force,
                "closed_loop_poles_abs": np.abs(track.plan.design.poles).tolist(),
                "gain_margin_db": float(20 * np.log10(track.plan.design.gain_margin)),
                "phase_margin_deg": float(track.plan.design.phase_margin)}
    return out | {"wall_time_s": float(wall_time)}
