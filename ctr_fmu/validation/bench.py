"""Timing benchmark: ``OMP_NUM_THREADS=1 python -m ctr_fmu.validation.bench [--repeats N]``.

Prints the median wall time (over N runs, after a warm-up that triggers compilation) of

* one residual, and one residual with its exact shape Jacobian; the analytic Jacobian alone and
  the complex-step one, also in units of one residual;
* a cold forward solve (unloaded guess, load ramping) for each of the seed's Table II loads;
* a warm-started forward solve after a 1 mm change of D1 (the tracking use);
* the Cosserat shooting reference on the same loads,

with the tip-position error of each against a tightly converged Cosserat solution, so that the
speed ratio is read at comparable accuracy. ``--orders 1 2 ... 8`` instead times the GVS rows at
those basis orders on their default grids (the cost table of docs/discretisation.md section 4).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ..model.description import load_robot
from ..model.shipped import shipped_models
from ..statics.forward import forward
from ..statics.solve import static_model
from .published import TABLE2, TABLE2_Q_B

__all__ = ["ROBOT", "alternated_times", "kernel_figures", "main", "median_time"]

ROBOT = shipped_models() / "table1.toml"


def median_time(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in seconds, after one untimed warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def alternated_times(fn, reference, calls: int, rounds: int) -> tuple[float, float, float]:
    """``fn`` and ``reference`` called alternately, ``calls`` times each per round, after one untimed
    warm-up call of each: ``(median time of fn, median time of reference, ratio)`` in seconds, the
    ratio the median over rounds of the rounds' median ratios. A machine whose speed drifts (a shared
    VM's can change by 2-3x within minutes) slows both alike, so the ratio keeps its value."""
    fn()
    reference()
    t_fn, t_ref, ratios = [], [], []
    for _ in range(rounds):
        a, b = [], []
        for _ in range(calls):
            t0 = time.perf_counter()
            fn()
            t1 = time.perf_counter()
            reference()
            t2 = time.perf_counter()
            a.append(t1 - t0)
            b.append(t2 - t1)
        ratios.append(np.median(a) / np.median(b))
        t_fn += a
        t_ref += b
    return float(np.median(t_fn)), float(np.median(t_ref)), float(np.median(ratios))


def kernel_figures(robot, repeats: int) -> dict:
    """The model's own cost on ``robot`` (at the Table II state under 0.5 N per axis): one residual
    (us) and the analytic Jacobian, all columns (ms, and in units of one residual, the two called
    alternately: :func:`alternated_times`)."""
    model = static_model(robot, "local", "energy", None)
    eq = forward(robot, TABLE2_Q_B, [0.5, 0.5, 0.5])
    q, F = eq.q, np.array([0.5, 0.5, 0.5])
    t_jac, t_res, ratio = alternated_times(lambda: model.jacobian(q, F), lambda: model.residual(q, F),
                                           calls=10 * repeats, rounds=11)
    return {"residual_us": 1e6 * t_res, "analytic_jacobian_ms": 1e3 * t_jac, "analytic_jacobian_residuals": ratio}


def _gvs_rows(robot, label, repeats, reference_tips):
    model = static_model(robot, "local", "energy", None)
    eq0 = forward(robot, TABLE2_Q_B, [0.5, 0.5, 0.5])
    q, F = eq0.q, np.array([0.5, 0.5, 0.5])
    t_res = median_time(lambda: model.residual(q, F), repeats * 10)
    t_jac = median_time(lambda: (model.residual(q, F), model.jacobian(q, F, model.shape_cols)), repeats)
    t_an = median_time(lambda: model.jacobian(q, F), repeats * 4)
    t_cs = median_time(lambda: model.jacobian(q, F, model.shape_cols, method="complex_step"), max(3, repeats // 5))
    cold, warm, err = [], [], []
    shifted = TABLE2_Q_B + np.array([0.001, 0.0, 0.0, 0.0])
    for (force, _), tip_ref in zip(TABLE2, reference_tips):
        force = np.array(force)
        cold.append(median_time(lambda: forward(robot, TABLE2_Q_B, force), repeats))
        eq = forward(robot, TABLE2_Q_B, force)
        eq_warm = forward(robot, shifted, force, guess=eq)
        eq_warm = forward(robot, shifted, force, guess=eq_warm)  # a tracked state carries its Jacobian
        warm.append(median_time(lambda: forward(robot, TABLE2_Q_B, force, guess=eq_warm), repeats))
        err.append(np.linalg.norm(eq.tip_position - tip_ref))
    print(f"GVS {label:<28} n = {model.nq - model.n_act:>3}: residual {t_res * 1e6:8.1f} us | residual + Jacobian "
          f"{t_jac * 1e3:6.2f} ms | cold solve {np.median(cold) * 1e3:6.2f} ms (max {max(cold) * 1e3:.2f}) | "
          f"warm solve {np.median(warm) * 1e3:6.2f} ms | worst tip error {max(err):.1e} m")
    print(f"    analytic Jacobian (all {model.nq} columns) {t_an * 1e6:7.1f} us = {t_an / t_res:4.1f} residuals | "
          f"complex step (shape columns) {t_cs * 1e3:6.2f} ms = {t_cs / t_res:5.0f} residuals")
    return np.median(cold), np.median(warm), max(err)


def _estimation_rows(robot, repeats):
    """Cold estimates of the Table II loads, and warm tracking steps (readings of a slowly moving,
    slowly loaded robot, each step warm-started from the last)."""
    from ..estimation import estimate

    cold = []
    for force, _ in TABLE2:
        eq = forward(robot, TABLE2_Q_B, force)
        cold.append(median_time(lambda: estimate(robot, TABLE2_Q_B, eq.tau_b), max(3, repeats // 5)))
    path = [(TABLE2_Q_B + np.array([1e-4 * k, 0.0, 2e-3 * k, 0.0]), np.array([0.5, 0.5, 0.5]) * (1 + 0.01 * k))
            for k in range(repeats + 2)]
    eqs, e = [], None
    for q_b, F in path:
        e = forward(robot, q_b, F, guess=e)
        eqs.append(e)
    for method in ("lm", "summed"):
        prev = estimate(robot, path[0][0], eqs[0].tau_b)
        times = []
        for (q_b, _), eq in zip(path[1:], eqs[1:]):
            t0 = time.perf_counter()
            prev = estimate(robot, q_b, eq.tau_b, method=method, guess=prev)
            times.append(time.perf_counter() - t0)
        print(f"estimation ({method}): warm tracking step {np.median(times[1:]) * 1e3:6.2f} ms "
              f"(0.1 mm, 0.1 deg and 1 % force per step)" + (f" | cold estimate {np.median(cold) * 1e3:6.1f} ms "
                                                             f"(max {max(cold) * 1e3:.1f})" if method == "lm" else ""))


def main(repeats: int = 50, orders=None, robot_file=ROBOT) -> int:
    from ctr_fmu_reference import cosserat

    robot = load_robot(robot_file)
    print(f"ctr-fmu benchmark, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, median of "
          f"{repeats} runs, Table II base kinematics, the six Table II loads (local frame)")
    reference = [cosserat.forward(robot, TABLE2_Q_B, f, rtol=1e-12) for f, _ in TABLE2]
    ref_tips = [r.tip_position for r in reference]
    if orders:
        for order in orders:
            r = robot.with_discretisation(basis_order=order)
            _gvs_rows(r, f"order {order}, steps {r.discretisation.steps}", repeats, ref_tips)
        return 0
    rows = {}
    for order, steps in ((1, None), (2, None), (3, (4, 6, 32, 16))):
        r = robot.with_discretisation(basis_order=order, steps=steps)
        rows[order] = _gvs_rows(r, f"order {order}, steps {r.discretisation.steps}", repeats, ref_tips)
    _estimation_rows(robot, repeats)
    cos_times, cos_err = {}, {}
    for rtol in (1e-6, 1e-8):
        ts, errs = [], []
        for (force, _), tip_ref in zip(TABLE2, ref_tips):
            ts.append(median_time(lambda: cosserat.forward(robot, TABLE2_Q_B, force, rtol=rtol), max(3, repeats // 10)))
            errs.append(np.linalg.norm(cosserat.forward(robot, TABLE2_Q_B, force, rtol=rtol).tip_position - tip_ref))
        cos_times[rtol], cos_err[rtol] = float(np.median(ts)), max(errs)
        print(f"Cosserat shooting, rtol {rtol:.0e} (tip and tau_b incl. FD insertion forces): "
              f"{np.median(ts) * 1e3:8.1f} ms per forward | worst tip error {max(errs):.1e} m")
    print()
    for order in rows:
        cold, warm, err = rows[order]
        better = [rt for rt in cos_err if cos_err[rt] <= max(err, 1e-12) * 10] or [min(cos_err)]
        rt = max(better)
        print(f"order {order}: tip error {err:.1e} m; Cosserat at rtol {rt:.0e} ({cos_err[rt]:.1e} m) is "
              f"{cos_times[rt] / cold:6.0f}x slower than a cold GVS solve, {cos_times[rt] / warm:6.0f}x slower than a warm one")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--orders", type=int, nargs="+", default=None, help="time these basis orders (default grids)")
    parser.add_argument("--robot", default=str(ROBOT), help="robot description file (TOML)")
    args = parser.parse_args()
    raise SystemExit(main(args.repeats, args.orders, args.robot))
