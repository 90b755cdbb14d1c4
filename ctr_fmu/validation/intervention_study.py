"""The intervention's studies (docs/intervention.md, "Perception under noise" and "The friction
study"), too long for the tests:

* ``seeds``: the default scenario (rigid-link plant, noisy readings, friction) over several noise
  seeds: perception errors and tracking RMSE against the true sphere's path, per seed, median and
  worst, with the issue's bars.
* ``friction``: along the navigation (tubes non-coplanar), the bias of the ``lm`` and ``summed``
  estimates under the plant's inter-tube axial friction at several levels, noise-free readings
  on the GVS plant (so the bias is the friction's alone), as a table and a plot.

    python -m ctr_fmu.validation.intervention_study seeds [--seeds 10] [--workers 1]
    python -m ctr_fmu.validation.intervention_study friction [--levels 0 0.01 0.03 0.1 0.3] [--plot FILE.png]
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from ..estimation.tracker import EstimatorTracker
from ..intervention.blas import single_threaded_blas
from ..intervention.config import MODELS, load_scenario
from ..intervention.report import summary
from ..intervention.scenario import Intervention, configure, run

__all__ = ["friction_bias", "main", "seed_row"]

BARS = {"centre_error_mm": 0.1, "radius_error_mm": 0.1, "field_error_relative": 0.05, "rmse_true_path_x_mm": 0.0154,
        "rmse_true_path_y_mm": 0.0239, "rmse_true_path_z_mm": 0.0694, "rmse_true_force_n": 0.0019}


def seed_row(scenario, seed: int) -> dict:
    """One run of the scenario with reading-noise seed ``seed``: its summary (report.summary)."""
    t0 = time.perf_counter()
    job, per, track = run(scenario, progress=lambda *_: None, noise_seed=seed)
    return summary(job, per, track, time.perf_counter() - t0)


def _seeds(args) -> int:
    seeds = list(range(args.seeds))
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(seed_row, [args.scenario] * len(seeds), seeds))
    else:
        rows = []
        for s in seeds:
            rows.append(seed_row(args.scenario, s))
            print(f"seed {s} done ({rows[-1]['wall_time_s']:.0f} s)", file=sys.stderr, flush=True)
    r0 = rows[0]
    print(f"scenario {args.scenario}: plant {r0['plant']}, reading noise {r0['reading_noise_n']:g} N / "
          f"{r0['reading_noise_nm']:g} N m per sample, {r0['samples_per_reading']} samples per reading, friction "
          f"{r0['friction_n']:g} N, estimator {r0['estimator']}, perception {r0['perception_fit']}")
    keys = list(BARS)
    head = ["seed", "centre mm", "radius mm", "field %", "RMSE x mm", "RMSE y mm", "RMSE z mm", "RMSE |F| N",
            "2-stage centre mm", "wall s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))

    def fmt(vals):
        return [f"{v * 100:.3g}" if k == "field_error_relative" else f"{v:.4g}" for k, v in zip(keys, vals)]

    table = np.array([[r[k] for k in keys] for r in rows])
    for s, r, vals in zip(seeds, rows, table):
        print(f"| {s} | " + " | ".join(fmt(vals)) + f" | {r['two_stage_centre_error_mm']:.4g} | {r['wall_time_s']:.0f} |")
    two = [r["two_stage_centre_error_mm"] for r in rows]
    wall = [r["wall_time_s"] for r in rows]
    print("| median | " + " | ".join(fmt(np.median(table, axis=0))) + f" | {np.median(two):.4g} | {np.median(wall):.0f} |")
    print("| worst | " + " | ".join(fmt(table.max(axis=0))) + f" | {max(two):.4g} | {max(wall):.0f} |")
    print("| bar | " + " | ".join(fmt([BARS[k] for k in keys])) + " | | |")
    ok = bool(np.all(table.max(axis=0) <= np.array([BARS[k] for k in keys])))
    print(f"every seed within every bar: {ok}")
    return 0 if ok else 1


def friction_bias(scenario, level: float) -> dict:
    """Navigation with the plant's friction at ``level`` (N), noise-free readings on the GVS plant;
    the ``summed`` and ``lm`` estimates of the same readings against the true tip force (N)."""
    cfg = configure(load_scenario(scenario), plant="gvs", reading_noise=0.0, friction=level)
    with single_threaded_blas():
        job = Intervention(cfg)  # estimates with cfg's estimator ("auto": summed with friction, else lm)
        job.navigate()
        trackers = {m: EstimatorTracker(cfg.robot, method=m, frame="spatial") for m in ("lm", "summed")}
        est = {m: [] for m in trackers}
        for r in job.log.rows:
            for m, tr in trackers.items():
                e = tr.step(r["q_b"], r["reading"])
                est[m].append((e.tip_force - r["true_force"], e.converged))
    n = cfg.robot.n_tubes
    rel = np.degrees([r["q_b"][n + 1:] - r["q_b"][n] for r in job.log.rows])  # (steps, N - 1): a2 - a1 .. aN - a1
    spans = [(float(rel[:, j].min()), float(rel[:, j].max())) for j in range(n - 1)]
    out = {"level_n": level, "steps": len(job.log.rows), "relative_rotation_deg": spans[0], "relative_rotations_deg": spans}
    for m, e in est.items():
        bias = np.array([b for b, _ in e])
        out[m] = {"bias": bias, "max_n": float(np.linalg.norm(bias, axis=1).max()),
                  "rms_n": float(np.sqrt(np.mean(np.sum(bias**2, axis=1)))), "flagged": int(sum(not c for _, c in e))}
    return out


def _friction(args) -> int:
    rows = [friction_bias(args.scenario, level) for level in args.levels]
    r0 = rows[0]
    spans = ", ".join(f"a{j + 2} - a1 {lo:.0f} to {hi:.0f} deg" for j, (lo, hi) in enumerate(r0["relative_rotations_deg"]))
    print(f"navigation of {args.scenario} on the GVS plant, noise-free readings, {r0['steps']} steps, relative tube "
          f"rotation {spans}")
    head = ["friction N", "lm bias max N", "lm bias rms N", "lm flagged", "summed bias max N", "summed bias rms N",
            "summed flagged"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print(f"| {r['level_n']:g} | {r['lm']['max_n']:.3g} | {r['lm']['rms_n']:.3g} | {r['lm']['flagged']}/{r['steps']} | "
              f"{r['summed']['max_n']:.3g} | {r['summed']['rms_n']:.3g} | {r['summed']['flagged']}/{r['steps']} |")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
        for k, r in enumerate(rows):
            colour = plt.cm.viridis(k / max(len(rows) - 1, 1))
            a.plot(np.linalg.norm(r["lm"]["bias"], axis=1), color=colour, label=f"lm, {r['level_n']:g} N")
            a.plot(np.linalg.norm(r["summed"]["bias"], axis=1), color=colour, ls=":", lw=2)
        a.set_yscale("log")
        a.set_xlabel("navigation step")
        a.set_ylabel("|F_est - F_true| (N)")
        a.set_title("bias along the navigation (solid: lm, dotted: summed, at the solver's tolerance)", fontsize=9)
        a.legend(fontsize=7)
        levels = [r["level_n"] for r in rows]
        b.plot(levels, [r["lm"]["max_n"] for r in rows], "o-", label="lm, max")
        b.plot(levels, [r["lm"]["rms_n"] for r in rows], "s--", label="lm, rms")
        b.plot(levels, [r["summed"]["max_n"] for r in rows], "o-", label="summed, max")
        b.set_xscale("symlog", linthresh=1e-2)
        b.set_yscale("log")
        b.set_xlabel("inter-tube axial friction (N)")
        b.set_ylabel("tip-force bias (N)")
        b.set_title("bias of the estimate against the friction level", fontsize=9)
        b.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        plt.close(fig)
        print(f"plot: {args.plot}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ctr_fmu.validation.intervention_study", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="study", required=True)
    p = sub.add_parser("seeds", help="the default scenario over noise seeds: perception and tracking")
    p.add_argument("--scenario", default=str(MODELS / "scenario.toml"))
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--workers", type=int, default=1, help="processes (each runs one seed at a time)")
    p.set_defaults(func=_seeds)
    p = sub.add_parser("friction", help="bias of lm and summed under the plant's friction")
    p.add_argument("--scenario", default=str(MODELS / "scenario.toml"))
    p.add_argument("--levels", type=float, nargs="+", default=[0.0, 0.01, 0.03, 0.1, 0.3], help="friction levels (N)")
    p.add_argument("--plot", default="friction_bias.png", metavar="FILE.png")
    p.set_defaults(func=_friction)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
