"""Command line: ``ctr-fmu forward | table2 | estimate | estimate-study | tune | scenario | bench |
crossval | convergence | build-fmu | build-ssp | cosim``. Units are converted here, at the edge."""

from __future__ import annotations

import argparse
import json
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError
from ..model.description import load_robot
from ..model.shipped import shipped_models
from ..statics.forward import forward
from ..validation.cluster import INSTALL_HINT, SchedulerUnavailable, scheduler_executor
from ..validation.convergence import add_parser as add_convergence_parser
from ..validation.crossval import add_parser as add_crossval_parser
from .cosim import add_parsers as add_cosim_parsers

__all__ = ["DEFAULT_ROBOT", "build_parser", "cmd_bench", "cmd_estimate", "cmd_estimate_study", "cmd_forward",
           "cmd_scenario", "cmd_table2", "cmd_tune", "main"]

DEFAULT_ROBOT = shipped_models() / "table1.toml"


def _robot(args):
    robot = load_robot(args.robot)
    steps = args.steps
    if steps is not None and len(steps) not in (1, 2 * robot.n_tubes):
        raise InvalidInputError("--steps", len(steps), f"1 or {2 * robot.n_tubes} values (one per section of {robot.name})")
    if args.basis_order is not None or steps is not None:
        robot = robot.with_discretisation(basis_order=args.basis_order,
                                          steps=None if steps is None else steps[0] if len(steps) == 1 else tuple(steps))
    return robot


def _add_uniqueness_arg(p):
    p.add_argument("--check-uniqueness", action="store_true",
                   help="run every start of the cold search, so that `unique` says whether another force fits (10-50x slower)")


def _add_robot_args(p):
    p.add_argument("--robot", default=str(DEFAULT_ROBOT), help="robot description file (TOML)")
    p.add_argument("--basis-order", type=int, default=None, help="strain-basis order of every section")
    p.add_argument("--steps", type=int, nargs="+", default=None, metavar="S",
                   help="grid steps: one for every section, or one per section (2N values, S1..S2N)")


def _q_b(args, robot=None):
    """``q_b`` (m, rad) from ``--d-mm`` (default: the robot's nominal insertion) and ``--alpha-deg``
    (default: zeros), each with one value per tube."""
    n = robot.n_tubes if robot is not None else len(args.d_mm)
    d = np.array(robot.nominal_d) if args.d_mm is None else np.array(args.d_mm) * 1e-3
    a = np.zeros(n) if args.alpha_deg is None else np.radians(args.alpha_deg)
    for option, values in (("--d-mm", d), ("--alpha-deg", a)):
        if values.size != n:
            raise InvalidInputError(option, values.size, f"{n} values, one per tube of the robot")
    return np.concatenate([d, a])


def _print_equilibrium(eq):
    t = eq.tau_b
    n = eq.robot.n_tubes
    print(f"converged      {eq.converged}  (residual {eq.residual_norm:.2e}, {eq.iterations} iterations)")
    if not eq.converged:
        print(f"               {eq.message}")
    for j in range(n):
        print(f"tau_D{j + 1}  [N]    {t[j]: .6f}")
    for j in range(n):
        print(f"tau_a{j + 1}  [N m]  {t[n + j]: .6f}")
    print(f"{' + '.join(f'tau_D{j + 1}' for j in range(n))} [N] (friction-free sum, eq. 15) {t[:n].sum(): .6f}")
    x, y, z = eq.tip_position * 1e3
    print(f"tip     [mm]   ({x:.4f}, {y:.4f}, {z:.4f})")


def cmd_forward(args):
    robot = _robot(args)
    gravity = None if args.gravity_mps2 is None else np.array(args.gravity_mps2)
    eq = forward(robot, _q_b(args, robot), np.array(args.force_n), frame=args.frame, variant=args.variant, gravity=gravity)
    if args.json:
        print(json.dumps(eq.to_dict(), indent=2))
    else:
        _print_equilibrium(eq)
    if args.plot:
        from .plotting import plot_robots

        plot_robots([eq], args.plot, labels=[f"F = {args.force_n} N ({args.frame})"])
        print(f"plot written to {args.plot}", file=sys.stderr)
    return 0 if eq.converged else 1


def cmd_table2(args):
    from ..validation.published import TABLE2, TABLE2_EXPLANATION, TABLE2_Q_B

    robot = _robot(args)
    rows, eqs = [], []
    head = (f"{'F_tip (N, local)':>18} {'variant':>10} | {'':>8}{'tau_D1 N':>10}{'tau_D2 N':>10}{'tau_a1 Nm':>11}"
            f"{'tau_a2 Nm':>11} | tip (mm)")
    print(f"Seed Table II, base kinematics D1 = 40 mm, D2 = 80 mm, a1 = a2 = 0, robot {robot.name}, "
          f"bases of order {robot.discretisation.basis_order}")
    print(head)
    print("-" * len(head))
    ok = True
    for F, paper in TABLE2:
        print(f"{str(list(F)):>18} {'seed':>10} | {'paper':>8}" + "".join(f"{v:>10.4f}" if i < 2 else f"{v:>11.4f}"
                                                                   for i, v in enumerate(paper)))
        for variant in ("energy", "projection"):
            eq = forward(robot, TABLE2_Q_B, np.array(F), variant=variant)
            ok &= eq.converged
            t = eq.tau_b
            d = t - np.array(paper)
            tip = eq.tip_position * 1e3
            print(f"{'':>18} {variant:>10} | {'ours':>8}" + "".join(f"{v:>10.4f}" if i < 2 else f"{v:>11.4f}"
                                                               for i, v in enumerate(t))
                  + f" | ({tip[0]:.1f}, {tip[1]:.1f}, {tip[2]:.1f})")
            print(f"{'':>18} {'':>10} | {'diff':>8}" + "".join(f"{v:>10.4f}" if i < 2 else f"{v:>11.4f}"
                                                            for i, v in enumerate(d)))
            rows.append({"tip_force_N": list(F), "variant": variant, "paper": list(paper), "ours": t.tolist(),
                         "tip_position_mm": tip.tolist(), "converged": eq.converged})
            if variant == "energy":
                eqs.append(eq)
    print()
    print(TABLE2_EXPLANATION)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    if args.plot:
        from .plotting import plot_robots

        plot_robots(eqs, args.plot, labels=[str(list(F)) for F, _ in TABLE2], title="Table II loads (Fig. 2)")
        print(f"plot written to {args.plot}", file=sys.stderr)
    return 0 if ok else 1


def cmd_estimate(args):
    from ..estimation import estimate

    robot = _robot(args)
    tau = np.array(args.tau_b)
    if tau.size != 2 * robot.n_tubes:
        raise InvalidInputError("--tau-b", tau.size, f"{2 * robot.n_tubes} values (tau_D1..tau_DN N, tau_a1..tau_aN N m)")
    est = estimate(robot, _q_b(args, robot), tau, method=args.method, frame=args.frame, variant=args.variant,
                   reading_std=None if args.noise_n is None else _study_std(args, robot.n_tubes),
                   check_uniqueness=args.check_uniqueness)
    if args.json:
        print(json.dumps(est.to_dict(), indent=2))
    else:
        print(f"converged      {est.converged}  (misfit {est.residual_norm:.2e} reading_std, {est.iterations} iterations)")
        if est.message and est.message != "converged":
            print(f"               {est.message}")
        for name, f, sd in zip("xyz", est.tip_force, est.std):
            print(f"F_{name}  [N]      {f: .6f}  +- {sd:.2e}")
        x, y, z = est.equilibrium.tip_position * 1e3
        print(f"tip     [mm]   ({x:.4f}, {y:.4f}, {z:.4f})")
        unique = {True: "yes", False: f"no ({len(est.alternatives)} other force(s) fit)",
                  None: "not checked (--check-uniqueness)"}[est.unique]
        print(f"observable     {est.observable} (condition number {est.condition_number:.3g}), unique {unique}")
    return 0 if est.converged else 1


def _study_std(args, n_tubes: int = 2):
    from ..estimation.readings import reading_std

    return reading_std(args.noise_n, args.lever_arm_mm * 1e-3, n_tubes)


def cmd_estimate_study(args):
    from ..validation.published import TABLE2_Q_B
    from ..validation.study import plot, report, run_study

    robot = _robot(args)
    q_b = TABLE2_Q_B if args.d_mm is None else _q_b(args)
    t0 = time.perf_counter()
    run = partial(run_study, robot, q_b, samples=args.samples, seed=args.seed, force_range=args.force_range_n,
                  frame=args.frame, noise_n=args.noise_n, lever_arm=args.lever_arm_mm * 1e-3,
                  check_uniqueness=args.check_uniqueness)
    if args.scheduler is not None:
        with scheduler_executor(args.scheduler) as executor:
            study = run(executor=executor)
    else:
        study = run(executor=None if args.workers != 1 else _Serial())
    print(report(study))
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    plot(study, args.plot)
    print(f"plot written to {args.plot}", file=sys.stderr)
    return 0 if study.converged == len(study.samples) else 1


class _Serial:
    """A minimal in-process executor (``--workers 1``): same interface, no processes."""

    def submit(self, fn, *a):
        from concurrent.futures import Future

        fut = Future()
        fut.set_result(fn(*a))
        return fut


def cmd_tune(args):
    from ..intervention.force_control import design_force_loop

    gains = {k: v for k, v in (("kp_gain", args.kp_gain), ("ki_gain", args.ki_gain)) if v is not None}
    if args.scenario is None:
        d = design_force_loop(args.stiffness_n_per_mm * 1e3, args.ts_ms * 1e-3, **gains)
    else:  # the design stage 3 of the scenario runs: navigation and perception first, on the model
        from ..intervention.control import plan_control
        from ..intervention.scenario import run

        job, per, _ = run(args.scenario, control=False, progress=lambda line: print(line, file=sys.stderr))
        if per is None:
            print("error: no contact in the scenario: nothing to tune on", file=sys.stderr)
            return 1
        base = plan_control(job, per).design
        d = design_force_loop(base.k_eff, base.Ts, **{"kp_gain": base.kp_gain, "ki_gain": base.ki_gain, **gains})
        print(f"scenario {job.cfg.name}: stiffness identified at the start of the path, step {base.Ts * 1e3:g} ms")
    print(d.summary())
    return 0 if d.stable else 1


def cmd_scenario(args):
    import time

    from ..intervention.report import summary
    from ..intervention.scenario import run
    from .plotting import plot_perception, plot_tracking

    out = Path(args.out)
    progress = (lambda line: print(line, file=sys.stderr)) if args.json else print
    t0 = time.perf_counter()
    try:
        job, per, track = run(args.scenario, out=out, plant=args.plant, fmu=args.fmu, progress=progress,
                              reading_noise=args.reading_noise_n, friction=args.friction_n, noise_seed=args.noise_seed)
    except RuntimeError as exc:  # a stage that cannot go on says why, with no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    if per is not None:
        plot_perception(job, per, out / "perception.png")
        plot_tracking(track, out / "tracking.png")
        progress(f"logs written to {out}/{job.cfg.name}.csv and {job.cfg.name}-control.csv, figures to "
                 f"{out}/perception.png (Fig. 5) and {out}/tracking.png (Fig. 6); {wall:.1f} s")
    if args.json:
        print(json.dumps(summary(job, per, track, wall), indent=2))
    return 0 if per is not None else 1


def cmd_bench(args):
    from ..validation.bench import main as bench_main

    return bench_main(repeats=args.repeats)


def build_parser():
    parser = argparse.ArgumentParser(prog="ctr-fmu", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("forward", help="forward problem: base kinematics + tip force -> shape and base loads")
    _add_robot_args(p)
    p.add_argument("--d-mm", type=float, nargs="+", default=None, metavar="D",
                   help="D1..DN, one per tube (default: the robot's nominal insertion, 40 80 for Table I)")
    p.add_argument("--alpha-deg", type=float, nargs="+", default=None, metavar="A", help="a1..aN (default: zeros)")
    p.add_argument("--force-n", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("FX", "FY", "FZ"))
    p.add_argument("--frame", choices=("local", "spatial"), default="local")
    p.add_argument("--variant", choices=("energy", "projection"), default="energy")
    p.add_argument("--gravity-mps2", type=float, nargs=3, default=None, metavar=("GX", "GY", "GZ"))
    p.add_argument("--json", action="store_true", help="print JSON with unit-suffixed keys")
    p.add_argument("--plot", default=None, metavar="FILE.png")
    p.set_defaults(func=cmd_forward)

    p = sub.add_parser("table2", help="the seed's Table II side by side with this model, both variants")
    _add_robot_args(p)
    p.add_argument("--json", default=None, metavar="FILE.json")
    p.add_argument("--plot", default=None, metavar="FILE.png")
    p.set_defaults(func=cmd_table2)

    p = sub.add_parser("estimate", help="estimate shape and tip force from base kinematics and base loads")
    _add_robot_args(p)
    p.add_argument("--d-mm", type=float, nargs="+", default=None, metavar="D",
                   help="D1..DN, one per tube (default: the robot's nominal insertion, 40 80 for Table I)")
    p.add_argument("--alpha-deg", type=float, nargs="+", default=None, metavar="A", help="a1..aN (default: zeros)")
    p.add_argument("--tau-b", type=float, nargs="+", required=True, metavar="TAU",
                   help="the 2N readings: tau_D1..tau_DN (N), then tau_a1..tau_aN (N m)")
    p.add_argument("--method", choices=("lm", "summed"), default="lm")
    p.add_argument("--frame", choices=("local", "spatial"), default="local")
    p.add_argument("--variant", choices=("energy", "projection"), default="energy")
    p.add_argument("--noise-n", type=float, default=None, help="reading noise std on the forces (N)")
    p.add_argument("--lever-arm-mm", type=float, default=10.0, help="torque noise = force noise x lever arm")
    _add_uniqueness_arg(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("estimate-study", help="the seed's Fig. 3: random tip forces, forward, then estimate")
    _add_robot_args(p)
    p.add_argument("--samples", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force-range-n", type=float, default=5.0, help="forces uniform in [-R, R] N per axis")
    p.add_argument("--d-mm", type=float, nargs=2, default=None, metavar=("D1", "D2"))
    p.add_argument("--alpha-deg", type=float, nargs=2, default=[0.0, 0.0], metavar=("A1", "A2"))
    p.add_argument("--frame", choices=("local", "spatial"), default="local")
    p.add_argument("--noise-n", type=float, default=0.0, help="Gaussian reading noise on the forces (N)")
    p.add_argument("--lever-arm-mm", type=float, default=10.0, help="torque noise = force noise x lever arm")
    _add_uniqueness_arg(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=0, help="0: a process pool over all cores; 1: in-process")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run the samples on a Dask cluster: its scheduler's address (tcp://host:port) or scheduler "
                            f"file ({INSTALL_HINT})")
    p.add_argument("--plot", default="estimate_study.png", metavar="FILE.png")
    p.set_defaults(func=cmd_estimate_study)

    p = sub.add_parser("tune", help="design the normal-force PI loop (python-control) and print its margins")
    p.add_argument("--stiffness-n-per-mm", type=float, default=0.03,
                   help="effective contact stiffness seen by the normal command (robot and tissue in series)")
    p.add_argument("--ts-ms", type=float, default=10.0, help="communication step")
    p.add_argument("--kp-gain", type=float, default=None, help="k_eff Kp (dimensionless loop gain; default 0.1 "
                   "or the scenario's control.kp_gain)")
    p.add_argument("--ki-gain", type=float, default=None, help="k_eff Ki Ts (dimensionless loop gain; default 0.3 "
                   "or the scenario's control.ki_gain)")
    p.add_argument("--scenario", default=None, metavar="FILE.toml",
                   help="design on the stiffness the scenario's stage 3 identifies (runs navigation and perception "
                        "first; --stiffness-n-per-mm and --ts-ms are then taken from it)")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("scenario", help="the seed's intervention: navigation until contact, palpation, perception")
    p.add_argument("--scenario", default=str(DEFAULT_ROBOT.parent / "scenario.toml"), help="scenario file (TOML)")
    p.add_argument("--out", default="out", help="directory for the CSV log and the figures")
    p.add_argument("--plant", choices=("gvs", "rigid-link"), default=None,
                   help="the robot in the loop: the GVS model (the estimator's own: a chain check), or the Pinocchio "
                        "rigid-link model (default: the file's plant.model)")
    p.add_argument("--fmu", action="store_true", help="run the estimator of the control loop as a built FMI 2.0 FMU")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (progress goes to stderr)")
    p.add_argument("--reading-noise-n", type=float, default=None,
                   help="Gaussian noise of one sensor sample on the force readings in every stage (N; torques: "
                        "x lever_arm_mm), replacing the file's navigation.reading_noise_n")
    p.add_argument("--friction-n", type=float, default=None,
                   help="the plant's inter-tube axial Coulomb friction (N), replacing the file's plant.friction_n")
    p.add_argument("--noise-seed", type=int, default=None,
                   help="seed of the reading noise (stage 3 uses seed + 1), replacing the file's navigation.noise_seed")
    p.set_defaults(func=cmd_scenario)

    p = sub.add_parser("bench", help="timing benchmark (same as python -m ctr_fmu.validation.bench)")
    p.add_argument("--repeats", type=int, default=50)
    p.set_defaults(func=cmd_bench)

    add_crossval_parser(sub)
    add_convergence_parser(sub)
    add_cosim_parsers(sub)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (InvalidInputError, SchedulerUnavailable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
