"""Force observability along the intervention's navigation, two tubes against three (issue 13).

The estimator recovers the tip force from the 2N base-load readings through the sensitivity of the
readings to the force along the equilibria (docs/estimation.md),

    G = P (B_b + A_b V),    V = -A_s^-1 B_s,    P = diag(sign / reading_std),

(:func:`ctr_fmu.estimation.readings.sensitivity`, the constrained Gauss-Newton linearisation of
docs/model.md §6.2): 2N rows for ``lm`` (every reading), N + 1 for ``summed`` (the summed insertion
force and the N torques: the friction-free rows), 3 columns. Its condition number says how evenly
the readings see the three force components, and ``sqrt(diag((G^T G)^-1))`` is the first-order
standard deviation of each component for readings of the given noise (docs/observability.md §1).

This module drives each scenario's navigation (noise-free, frictionless GVS plant, so that the
path is the scenario's own and not a noise realisation) and evaluates G at every step for 1 mN on
the force readings and 1e-5 N m on the torques, for each estimator's rows, the same scenario started
with coplanar tubes beside it: ``python -m ctr_fmu.validation.observability --plot FILE.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, replace

import numpy as np

from ..estimation.readings import reading_std, sensitivity
from ..intervention.config import load_scenario
from ..intervention.scenario import Intervention
from ..model.shipped import model_path
from ..statics.solve import static_model

__all__ = ["DEFAULT_SCENARIOS", "Observability", "along_navigation", "force_observability", "main", "plot"]

DEFAULT_SCENARIOS = ("models/scenario.toml", "models/scenario-three-tube.toml")
NOISE_N = 1e-3  # N, one reading sample
LEVER_ARM = 1e-2  # m: torque noise 1e-5 N m


@dataclass(frozen=True)
class Observability:
    """G along one navigation: per step the base kinematics (m, rad), cond(G) and the predicted
    force std (N, spatial frame) for readings of ``reading_std``."""

    scenario: str
    tubes: int
    coplanar: bool
    method: str  # the estimator whose rows G has: "lm" (2N) or "summed" (N + 1)
    q_b: np.ndarray  # (K, 2N)
    condition: np.ndarray  # (K,)
    force_std_N: np.ndarray  # (K, 3)
    reading_std: np.ndarray  # (2N,)

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "tubes": self.tubes, "coplanar_start": self.coplanar, "method": self.method,
                "steps": int(self.condition.size), "condition_median": float(np.median(self.condition)),
                "condition_max": float(self.condition.max()),
                "force_std_median_N": np.median(self.force_std_N, axis=0).tolist(),
                "force_std_max_N": self.force_std_N.max(axis=0).tolist(),
                "reading_std": self.reading_std.tolist()}


def along_navigation(scenario, coplanar: bool = False, noise_n: float = NOISE_N, lever_arm: float = LEVER_ARM,
                     methods=("lm",)) -> list[Observability]:
    """G at every step of ``scenario``'s navigation for each estimator of ``methods`` (module
    docstring); ``coplanar`` starts it with every base rotation zero (the tubes' precurvature planes
    together: the blind spot of two tubes)."""
    cfg = load_scenario(model_path(scenario))
    n = cfg.robot.n_tubes
    start = cfg.start_q_b.copy()
    if coplanar:
        start[n:] = 0.0
    cfg = replace(cfg, plant="gvs", friction=0.0, reading_std=np.zeros(2 * n), method="lm", start_q_b=start)
    job = Intervention(cfg)
    job.navigate()
    sigma = reading_std(noise_n, lever_arm, n)
    model = static_model(cfg.robot, "spatial", "energy", None)
    q_bs = np.array([est.equilibrium.q_b for est in job.estimates])
    out = []
    for method in methods:
        conds, stds = zip(*(force_observability(cfg.robot, est.equilibrium, est.tip_force, sigma, method, model)
                            for est in job.estimates))
        out.append(Observability(str(scenario), n, coplanar, method, q_bs, np.array(conds), np.array(stds), sigma))
    return out


def force_observability(robot, eq, tip_force, sigma, method: str = "lm", model=None) -> tuple[float, np.ndarray]:
    """``(cond(G), predicted std of F_x, F_y, F_z (N))`` at the equilibrium ``eq`` (spatial tip
    force ``tip_force``) for readings of standard deviations ``sigma`` (2N values): G of the module
    docstring, the std ``sqrt(diag((G^T G)^-1))``, the first-order spread of ``method``'s estimate
    (docs/observability.md §1)."""
    model = static_model(robot, "spatial", "energy", None) if model is None else model
    G = sensitivity(model, eq.q, np.asarray(tip_force, dtype=float), method, np.asarray(sigma, dtype=float))
    _, s, Vt = np.linalg.svd(G, full_matrices=False)
    s = np.maximum(s, s[0] * np.finfo(float).eps)  # a singular G: a finite, huge std (not a NaN from rounding)
    return float(s[0] / s[-1]), np.sqrt(np.sum((Vt.T / s) ** 2, axis=1))


def plot(results: list[Observability], path) -> None:
    """cond(G) and the predicted std of F_x, F_y, F_z along each navigation (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 4.6))
    for r in results:
        style = "-" if r.method == "lm" else ":"
        label = f"{r.tubes} tubes, {'coplanar' if r.coplanar else 'scenario'} start, {r.method}"
        colour = {(2, False): "C0", (2, True): "C1", (3, False): "C2", (3, True): "C3"}.get((r.tubes, r.coplanar), None)
        steps = np.arange(1, r.condition.size + 1)
        axes[0].semilogy(steps, r.condition, style, color=colour, label=label)
        for c in range(3):
            axes[1 + c].semilogy(steps, r.force_std_N[:, c] * 1e3, style, color=colour, label=label)
    axes[0].set_title("condition number of G")
    axes[0].set_ylim(1.0, 1e6)
    for ax in axes[1:]:
        ax.set_ylim(0.05, 1e3)
    for ax in axes:  # a singular G (summed at coplanar tubes) runs off the top
        ax.text(0.02, 0.97, "off the top: singular G", transform=ax.transAxes, va="top", fontsize=7, color="0.4")
    for c, name in enumerate("xyz"):
        axes[1 + c].set_title(f"predicted std of F_{name} (mN)")
    for ax in axes:
        ax.set_xlabel("navigation step")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    r0 = results[0]
    fig.suptitle(f"Force observability along each scenario's navigation: readings {r0.reading_std[0] * 1e3:g} mN, "
                 f"{r0.reading_std[r0.tubes]:.0e} N m per sample (solid: lm, all 2N readings; dotted: summed, N + 1)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ctr_fmu.validation.observability", description=__doc__.split("\n")[0])
    p.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), metavar="FILE.toml")
    p.add_argument("--noise-n", type=float, default=NOISE_N, help="force reading noise per sample (N)")
    p.add_argument("--lever-arm-mm", type=float, default=LEVER_ARM * 1e3, help="torque noise = force noise x lever arm")
    p.add_argument("--methods", nargs="+", default=["lm", "summed"], choices=("lm", "summed"),
                   help="the estimators whose readings G is formed from")
    p.add_argument("--plot", default=None, metavar="FILE.png")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = p.parse_args(argv)
    results = [r for s in args.scenarios for coplanar in (False, True)
               for r in along_navigation(s, coplanar, args.noise_n, args.lever_arm_mm * 1e-3, args.methods)]
    if args.json:
        print(json.dumps([r.to_dict() for r in results], indent=2))
    else:
        for r in results:
            d = r.to_dict()
            print(f"{r.scenario} ({r.tubes} tubes, {'coplanar' if r.coplanar else 'scenario'} start, {r.method}), "
                  f"{d['steps']} steps: "
                  f"cond(G) median {d['condition_median']:.3g}, max {d['condition_max']:.3g}; std F "
                  f"median {np.round(np.array(d['force_std_median_N']) * 1e3, 3)} mN, "
                  f"max {np.round(np.array(d['force_std_max_N']) * 1e3, 3)} mN")
    if args.plot:
        plot(results, args.plot)
        print(f"plot written to {args.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
