"""Cost by number of tubes: ``OMP_NUM_THREADS=1 python -m ctr_fmu.validation.ntube_bench [--json]``.

For the two-tube robot of Table I and the three-tube robot of models/three-tube.toml (docs/ntubes.md
§3), at basis orders 1 and 3 on their default grids: the number of shape coordinates n, the median
wall time of one residual, of the analytic Jacobian (all n + 2N columns), of a cold forward solve
(unloaded guess and load ramping) and of a warm forward solve after a 1 mm insertion step, with
the Cosserat shooting reference's warm solve of the same robot in the same run beside them
(issue 13 part 6: the cost should grow no faster than n). Each robot sits at its nominal insertion
with tube j rotated by 0.5 (j - 1) rad under a 0.2 N tip force in every axis.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..model.description import load_robot
from ..model.shipped import shipped_models
from ..statics.forward import forward
from ..statics.solve import static_model
from .bench import median_time

__all__ = ["ROBOTS", "main", "robot_row"]

ROBOTS = ("table1.toml", "three-tube.toml")
FORCE = np.array([0.2, 0.2, 0.2])  # N, local frame


def _pose(robot):
    return np.concatenate([robot.nominal_d, 0.5 * np.arange(robot.n_tubes)])


def robot_row(robot, order: int, repeats: int, cosserat_warm_s: float) -> dict:
    """The figures of one robot at one basis order (module docstring), in ms and per coordinate."""
    r = robot.with_discretisation(basis_order=order)
    model = static_model(r, "local", "energy", None)
    q_b = _pose(r)
    eq = forward(r, q_b, FORCE)
    q = eq.q
    t_res = median_time(lambda: model.residual(q, FORCE), repeats * 10)
    t_jac = median_time(lambda: model.jacobian(q, FORCE), repeats * 4)
    t_cold = median_time(lambda: forward(r, q_b, FORCE), max(3, repeats // 5))
    shifted = q_b + np.concatenate([[1e-3], np.zeros(q_b.size - 1)])
    warm_start = forward(r, shifted, FORCE, guess=forward(r, shifted, FORCE, guess=eq))
    t_warm = median_time(lambda: forward(r, q_b, FORCE, guess=warm_start), repeats)
    n = model.nq - model.n_act
    return {"robot": robot.name, "tubes": r.n_tubes, "basis_order": order, "shape_coordinates": int(n),
            "steps": list(r.discretisation.steps), "converged": bool(eq.converged),
            "residual_us": t_res * 1e6, "jacobian_us": t_jac * 1e6, "jacobian_in_residuals": t_jac / t_res,
            "cold_forward_ms": t_cold * 1e3, "warm_forward_ms": t_warm * 1e3,
            "residual_us_per_coordinate": t_res * 1e6 / n, "jacobian_us_per_coordinate": t_jac * 1e6 / n,
            "cosserat_warm_ms": cosserat_warm_s * 1e3}


def _cosserat_warm(robot, repeats: int) -> float:
    import ctr_fmu_reference.cosserat as cosserat

    q_b = _pose(robot)
    ref = cosserat.equilibrium(robot, q_b, FORCE, rtol=1e-8)
    shifted = q_b + np.concatenate([[1e-3], np.zeros(q_b.size - 1)])
    return median_time(lambda: cosserat.equilibrium(robot, shifted, FORCE, rtol=1e-8, guess=ref), max(3, repeats // 10))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ctr_fmu.validation.ntube_bench", description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--orders", type=int, nargs="+", default=[1, 3])
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = p.parse_args(argv)
    rows = []
    for name in ROBOTS:
        robot = load_robot(shipped_models() / name)
        warm = _cosserat_warm(robot, args.repeats)
        rows += [robot_row(robot, order, args.repeats, warm) for order in args.orders]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'robot':>16} {'N':>2} {'order':>5} {'n':>4} {'residual us':>12} {'Jacobian us':>12} {'(residuals)':>11} "
          f"{'cold fwd ms':>11} {'warm fwd ms':>11} {'Cosserat warm ms':>16}")
    for r in rows:
        print(f"{r['robot']:>16} {r['tubes']:>2} {r['basis_order']:>5} {r['shape_coordinates']:>4} {r['residual_us']:>12.1f} "
              f"{r['jacobian_us']:>12.1f} {r['jacobian_in_residuals']:>11.1f} {r['cold_forward_ms']:>11.2f} "
              f"{r['warm_forward_ms']:>11.3f} {r['cosserat_warm_ms']:>16.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
