"""The real-time figures of the estimator and the solvers (docs/benchmarks.md, "Real time"):
``OMP_NUM_THREADS=1 python -m ctr_fmu.validation.realtime [--orders 1 3] [--steps 200] [--noise-n N] [--json]``.

At each basis order, on the Table I robot:

* the tracker: an ``EstimatorTracker(method="lm", frame="spatial")`` follows a smooth trajectory
  from ``q_b = [40 mm, 80 mm, 0, 0]`` under ``F = [0.2, 0.3, -0.2] N`` (spatial), each step
  +0.1 mm in D1, +0.05 mm in D2, +0.1 deg in a1, -0.1 deg in a2 and +1 % of the force, the readings
  from :func:`~ctr_fmu.statics.forward.forward` at each step (``--noise-n``: plus seeded Gaussian
  noise, and the tracker's ``reading_std`` to match): median, p90, p99 and max step time,
  and the worst force error; also the median and p99 of the step's thread CPU time
  (``time.thread_time``), which leaves out the preemptions of a shared machine;
* ``estimate(guess=previous)`` after a 1 mm step of D1; a warm forward solve after the same step;
  a cold forward solve; a cold ``lm`` estimate; an inverse-kinematics solve to a target 1 mm away;
* beside them, in the same run, a warm Cosserat shooting solve (``reference/cosserat.py``,
  Newton from the previous shooting unknowns, no insertion forces) after the same 1 mm step.

Every figure is the median of repeated runs (wall time, after one untimed call).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from ..errors import SolveFailure
from ..estimation import EstimatorTracker, estimate
from ..estimation.readings import LEVER_ARM, reading_std
from ..model.description import load_robot
from ..model.shipped import shipped_models
from ..statics.forward import forward
from ..statics.inverse import inverse_kinematics
from .bench import median_time

__all__ = ["START_FORCE_N", "START_Q_B", "TRAJECTORY_STEP", "main", "order_figures", "print_rows", "tracker_trajectory"]

START_Q_B = np.array([0.040, 0.080, 0.0, 0.0])
START_FORCE_N = np.array([0.2, 0.3, -0.2])
TRAJECTORY_STEP = np.array([1e-4, 5e-5, np.radians(0.1), -np.radians(0.1)])
FORCE_GROWTH = 0.01  # per step
D1_STEP = np.array([1e-3, 0.0, 0.0, 0.0])


def tracker_trajectory(robot, steps: int):
    """The trajectory's ``(q_b, spatial tip force, forward equilibrium)`` at every step."""
    out, eq = [], None
    for k in range(steps + 1):
        q_b = START_Q_B + k * TRAJECTORY_STEP
        F = START_FORCE_N * (1.0 + FORCE_GROWTH) ** k
        eq = forward(robot, q_b, F, frame="spatial", guess=eq)
        if not eq.converged:
            raise SolveFailure(f"the benchmark trajectory has no equilibrium at step {k}: {eq.message}")
        out.append((q_b, F, eq))
    return out


def _tracker_figures(robot, steps: int, noise_n: float = 0.0) -> dict:
    path = tracker_trajectory(robot, steps)
    sigma = reading_std(noise_n, LEVER_ARM, robot.n_tubes) if noise_n > 0 else None
    rng = np.random.default_rng(0)
    readings = [eq.tau_b + (0.0 if sigma is None else rng.normal(size=sigma.size) * sigma) for _, _, eq in path]
    q0 = path[0][0]
    tracker = EstimatorTracker(robot, method="lm", frame="spatial", reading_std=sigma,
                               initial=estimate(robot, q0, readings[0], frame="spatial", reading_std=sigma))
    times, cpu, errors, failed = [], [], [], 0
    for (q_b, F, _), tau_b in zip(path[1:], readings[1:]):
        t0, c0 = time.perf_counter(), time.thread_time()
        est = tracker.step(q_b, tau_b)
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
        failed += not est.converged
        errors.append(float(np.linalg.norm(est.tip_force - F)))
    t, c = np.array(times), np.array(cpu)
    return {"tracker_step_median_ms": 1e3 * float(np.median(t)), "tracker_step_p90_ms": 1e3 * float(np.percentile(t, 90)),
            "tracker_step_p99_ms": 1e3 * float(np.percentile(t, 99)), "tracker_step_max_ms": 1e3 * float(t.max()),
            "tracker_step_cpu_median_ms": 1e3 * float(np.median(c)), "tracker_step_cpu_p99_ms": 1e3 * float(np.percentile(c, 99)),
            "tracker_steps": len(times), "tracker_failed_steps": failed, "tracker_worst_force_error_N": max(errors)}


def order_figures(robot, repeats: int, steps: int, noise_n: float = 0.0) -> dict:
    """Every figure of the module docstring for ``robot`` (its discretisation as given); the tracker
    with Gaussian reading noise of ``noise_n`` N (and ``noise_n`` times the 10 mm lever arm in N m,
    seeded, ``reading_std`` set to match) where ``noise_n > 0``."""
    from ctr_fmu_reference import cosserat

    F = START_FORCE_N
    eq = forward(robot, START_Q_B, F, frame="spatial")
    moved = START_Q_B + D1_STEP
    eq_moved = forward(robot, moved, F, frame="spatial", guess=eq)
    est = estimate(robot, START_Q_B, eq.tau_b, frame="spatial")
    target = eq.tip_position + np.array([0.0, 0.0, 1e-3])
    cos_eq = cosserat.equilibrium(robot, START_Q_B, F, frame="spatial", rtol=1e-8)
    figures = {
        "basis_order": int(robot.discretisation.basis_order[2]), "steps": list(robot.discretisation.steps),
        "shape_coordinates": int(eq.q_s.size),
        "warm_estimate_after_1mm_ms": 1e3 * median_time(
            lambda: estimate(robot, moved, eq_moved.tau_b, frame="spatial", guess=est), repeats),
        "warm_forward_after_1mm_ms": 1e3 * median_time(lambda: forward(robot, moved, F, frame="spatial", guess=eq), repeats),
        "cold_forward_ms": 1e3 * median_time(lambda: forward(robot, START_Q_B, F, frame="spatial"), repeats),
        "cold_lm_estimate_ms": 1e3 * median_time(lambda: estimate(robot, START_Q_B, eq.tau_b, frame="spatial"),
                                                  max(3, repeats // 5)),
        "inverse_kinematics_1mm_ms": 1e3 * median_time(
            lambda: inverse_kinematics(robot, target, F, frame="spatial", guess=eq), max(3, repeats // 5)),
        "cosserat_warm_solve_after_1mm_ms": 1e3 * median_time(
            lambda: cosserat.equilibrium(robot, moved, F, frame="spatial", rtol=1e-8, guess=cos_eq), max(3, repeats // 5)),
    }
    return figures | _tracker_figures(robot, steps, noise_n)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--orders", type=int, nargs="+", default=[1, 3], help="basis orders (default: 1 3)")
    parser.add_argument("--repeats", type=int, default=30, help="runs per timed figure (default: 30)")
    parser.add_argument("--steps", type=int, default=200, help="tracker trajectory steps (default: 200)")
    parser.add_argument("--noise-n", type=float, default=0.0,
                        help="tracker readings' noise, N on forces (x 10 mm on torques); default 0: exact readings")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    if not args.noise_n >= 0:
        parser.error(f"--noise-n must be >= 0 N, got {args.noise_n}")
    base = load_robot(shipped_models() / "table1.toml")
    rows = [order_figures(base.with_discretisation(basis_order=k), args.repeats, args.steps, args.noise_n)
            for k in args.orders]
    if args.json:
        print(json.dumps({"omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "orders": rows}, indent=2))
        return 0
    print(f"real-time figures, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, median of {args.repeats} runs")
    print_rows(rows)
    return 0


def print_rows(rows, targets_ms=None) -> None:
    """The figures of :func:`order_figures` rows as a table: every ``_ms``/``_us`` time, every
    ``_residuals`` ratio, the tracker's summary; at order 3 each time with a target in ``targets_ms``
    marked met or missed (``python -m ctr_fmu.bench``)."""
    for r in rows:
        print(f"order {r['basis_order']} (n = {r['shape_coordinates']}, steps {r['steps']}):")
        for key, value in r.items():
            if key.endswith(("_ms", "_us")):
                unit = key.rsplit("_", 1)[1]
                target = (targets_ms or {}).get(key) if r["basis_order"] == 3 else None
                mark = "" if target is None else f"   target {target:g} ms: {'met' if value <= target else 'MISSED'}"
                print(f"  {key[:-3].replace('_', ' '):<36} {value:9.3f} {unit}{mark}")
            elif key.endswith("_residuals"):
                print(f"  {key.replace('_', ' '):<36} {value:9.1f}")
        print(f"  tracker: {r['tracker_steps']} steps, {r['tracker_failed_steps']} failed, worst force error "
              f"{r['tracker_worst_force_error_N']:.2e} N")


if __name__ == "__main__":
    raise SystemExit(main())
