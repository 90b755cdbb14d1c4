"""Issue 14's figures in one command: ``OMP_NUM_THREADS=1 python -m ctr_fmu.bench [--json]
[--orders 1 3] [--repeats 30] [--steps 200]`` (docs/benchmarks.md, "Real time").

A thin entry onto the validation layer: at each basis order of the Table I robot, the real-time
figures of :mod:`ctr_fmu.validation.realtime` (the tracker's median, p90, p99 and max step on the
issue's trajectory, ``estimate(guess=previous)`` and a warm forward solve after a 1 mm step, a
cold forward solve, a cold ``lm`` estimate, an inverse-kinematics solve to a target 1 mm away, and
beside them the machine's warm Cosserat shooting solve in the same run), the cost of one residual
and of the analytic Jacobian from :mod:`ctr_fmu.validation.bench`, and issue 14's targets with
whether each figure meets it. Times are medians of wall time in ms (``..._ms``), the residual in us.
"""

from __future__ import annotations

import argparse
import json
import os

from .model.description import load_robot
from .model.shipped import shipped_models
from .validation.bench import kernel_figures
from .validation.realtime import order_figures, print_rows

__all__ = ["TARGETS_MS", "figures", "main"]

# issue 14 part 4, at basis order 3: figure -> upper bound (ms)
TARGETS_MS = {
    "tracker_step_median_ms": 0.5,
    "tracker_step_p99_ms": 1.5,
    "warm_estimate_after_1mm_ms": 2.0,
    "warm_forward_after_1mm_ms": 0.3,
    "cold_forward_ms": 3.0,
    "cold_lm_estimate_ms": 30.0,
    "inverse_kinematics_1mm_ms": 5.0,
}


def figures(orders=(1, 3), repeats: int = 30, steps: int = 200) -> dict:
    """Every figure at each basis order (a dict per order under ``"orders"``), with the targets
    and, at order 3, which of them are met (``"targets_met"``)."""
    base = load_robot(shipped_models() / "table1.toml")
    rows = []
    for k in orders:
        robot = base.with_discretisation(basis_order=k)
        rows.append(order_figures(robot, repeats, steps) | kernel_figures(robot, repeats))
    out = {"omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "repeats": repeats, "tracker_steps": steps,
           "targets_order_3_ms": dict(TARGETS_MS), "orders": rows}
    third = next((r for r in rows if r["basis_order"] == 3), None)
    if third is not None:
        out["targets_met"] = {key: bool(third[key] <= bound) for key, bound in TARGETS_MS.items()}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--orders", type=int, nargs="+", default=[1, 3], help="basis orders (default: 1 3)")
    parser.add_argument("--repeats", type=int, default=30, help="runs per timed figure (default: 30)")
    parser.add_argument("--steps", type=int, default=200, help="tracker trajectory steps (default: 200)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    out = figures(args.orders, args.repeats, args.steps)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"issue 14 figures, OMP_NUM_THREADS={out['omp_num_threads'] or 'unset'}, medians of {args.repeats} runs")
    print_rows(out["orders"], TARGETS_MS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
