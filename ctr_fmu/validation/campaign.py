"""A randomised campaign over the public API: do the solvers ever return an unflagged wrong answer?

    OMP_NUM_THREADS=1 python -m ctr_fmu.validation.campaign --cases 300 --seed 0 [--workers 2] [--json]
    python -m ctr_fmu.validation.campaign --cases 300 --seed 0 --scheduler tcp://host:8786   # a Dask cluster

Case ``k`` of seed ``S`` draws, from ``numpy.random.default_rng([S, k])``, a random valid robot
(radii, wall thickness, clearance, lengths, Young's modulus, precurvature with or without a
straight proximal part, in a random bending plane), random feasible base kinematics ``q_b`` and a
random tip force in a random frame (local or spatial) and a random discretisation (monomial or
Legendre basis of order 1..6 in every section, on the order's default grid), in the ranges of :func:`draw_robot` and
:func:`draw_state`, which the hypothesis property tests draw from too. It then runs

* ``forward`` at ``q_b`` under the force;
* ``discretisation_error`` of that equilibrium (refined by one basis order), audited against a
  solve refined once more;
* ``estimate`` (``method="lm"``, cold, every start: ``check_uniqueness``) from that equilibrium's base loads;
* ``forward`` at a second random ``q_b`` of the same robot under the same force, whose tip is a
  reachable target, and ``inverse_kinematics`` to it from the first equilibrium;

and classifies every call (timed, after a warm-up that compiles the kernels in every process)
with the audits of :mod:`ctr_fmu.validation.audit`: converged and the audit holds
(``ok``); a reported failure (``converged=False`` or an :class:`~ctr_fmu.errors.InvalidInputError`,
with its reason); an **unflagged wrong** answer (converged, but the audit fails: a bug); or an
unexpected exception (a bug too). The exit code is 1 if there was any bug.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
import traceback
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from functools import partial
from math import pi

import numpy as np

from ..errors import InvalidInputError
from ..estimation import estimate
from ..model.robot import Precurvature, Robot, Tube
from ..statics.accuracy import discretisation_error
from ..statics.forward import forward
from ..statics.inverse import inverse_kinematics
from .audit import audit_discretisation_error, audit_equilibrium, audit_estimate, audit_inverse
from .cluster import INSTALL_HINT, SchedulerUnavailable, scheduler_executor

__all__ = ["CALLS", "CallRecord", "CaseResult", "ESTIMATE_MAX_TIME", "FORCE_RANGE", "FORWARD_MAX_TIME",
           "IK_MAX_TIME", "MAX_CURVATURE", "OUTCOMES", "classify", "command", "draw_q_b", "draw_robot",
           "draw_state", "main", "reason_class", "report", "rng_draws", "run_campaign", "run_case",
           "run_warm_case", "summarise", "TUBE_COUNTS", "warm_up"]

CALLS = ("forward", "discretisation_error", "estimate", "inverse_kinematics")
OUTCOMES = ("ok", "reported", "unflagged_wrong", "exception")
MAX_CURVATURE = 12.0  # 1/m: bound of the constant precurvature term (and of its slope times L)
FORCE_RANGE = 1.0  # N per component
FORWARD_MAX_TIME = 20.0  # s
ESTIMATE_MAX_TIME = 30.0  # s
IK_MAX_TIME = 60.0  # s
BASES = ("monomial", "legendre")
TUBE_COUNTS = (2, 3, 4)
ORDERS = (1, 2, 3, 4, 5, 6)
WARM_UP_SEED, WARM_UP_CASES = 0, 2  # cases run (and discarded) by every process before timing


def draw_robot(uniform, choice) -> Robot:
    """A random valid robot of N tubes, N drawn from :data:`TUBE_COUNTS`; ``uniform(lo, hi)`` and
    ``choice(options)`` supply the draws.

    Two tubes: outer radius 0.8-1.5 mm, walls 0.1-0.3 mm, clearance 0.01-0.1 mm, inner tube hollow
    up to 60 % of its radius or solid, outer length 0.1-0.3 m, inner tube 0.05-0.15 m longer. Each
    further tube nests inside the last one drawn (clearance 0.01-0.1 mm, wall 0.1-0.2 mm, the
    innermost solid or hollow as above; the outer radius is drawn 0.35 mm larger per extra tube) and
    is 0.03-0.1 m longer. E 40-80 GPa (G = E / 2.6, NiTi density), precurvature ``k0 + k1 s`` with
    ``0 <= k0 <= 12 1/m``, ``|k1| L <= 12 1/m``, straight for the first 0 or 30 % of the tube, in a
    random bending plane.
    """
    n = choice(TUBE_COUNTS)
    extra = (n - 2) * 0.35e-3
    ro, ri = [uniform(0.8e-3 + extra, 1.5e-3 + extra)], []
    ri.append(ro[0] - uniform(0.1e-3, 0.3e-3))
    for _ in range(n - 2):
        ro.append(ri[-1] - uniform(0.01e-3, 0.1e-3))
        ri.append(ro[-1] - uniform(0.1e-3, 0.2e-3))
    ro.append(ri[-1] - uniform(0.01e-3, 0.1e-3))
    ri.append(uniform(0.0, 0.6) * ro[-1])
    lengths = [uniform(0.1, 0.3)]
    lengths.append(lengths[0] + uniform(0.05, 0.15))
    for _ in range(n - 2):
        lengths.append(lengths[-1] + uniform(0.03, 0.1))
    E = uniform(40e9, 80e9)

    def tube(name, L, ri, ro):
        k0 = uniform(0.0, MAX_CURVATURE)
        k1 = uniform(-MAX_CURVATURE / L, MAX_CURVATURE / L)
        pc = Precurvature(coefficients=(k0, k1), straight_length=choice((0.0, 0.3 * L)),
                          plane_angle=uniform(-pi, pi))
        return Tube(name, L, ri, ro, E, E / 2.6, 6450.0, pc)

    names = ("outer", "inner") if n == 2 else tuple(f"tube{j + 1}" for j in range(n))
    return Robot(tubes=tuple(tube(name, L, a, b) for name, L, a, b in zip(names, lengths, ri, ro)))


def draw_q_b(robot: Robot, uniform) -> np.ndarray:
    """Random feasible base kinematics: D1 in [10 mm, L1 / 2], each D(j+1) - Dj in [5, 50] mm with at
    least 10 mm of tube j+1 protruding from tube j, rotations in [-pi, pi]."""
    L = [t.length for t in robot.tubes]
    D = [uniform(0.01, 0.5 * L[0])]
    for j in range(1, len(L)):
        D.append(D[-1] + uniform(0.005, min(0.05, L[j] - L[j - 1] - 0.01)))
    return np.array(D + [uniform(-pi, pi) for _ in L])


def draw_state(uniform, choice):
    """``(robot, q_b, tip force N, frame)``: a random robot, base kinematics and tip load; the
    robot's basis (:data:`BASES`) and order (:data:`ORDERS`, all sections) are drawn last."""
    robot = draw_robot(uniform, choice)
    q_b = draw_q_b(robot, uniform)
    force = np.array([uniform(-FORCE_RANGE, FORCE_RANGE) for _ in range(3)])
    frame = choice(("local", "spatial"))
    robot = robot.with_discretisation(basis=choice(BASES), basis_order=choice(ORDERS))
    return robot, q_b, force, frame


def rng_draws(rng: np.random.Generator):
    """``(uniform, choice)`` drawing from ``rng``."""
    return (lambda lo, hi: float(rng.uniform(lo, hi))), (lambda options: options[int(rng.integers(len(options)))])


@dataclass(frozen=True)
class CallRecord:
    """One classified call: ``outcome`` in :data:`OUTCOMES`, ``reason`` of a failure, wall time."""

    call: str
    outcome: str
    reason: str
    seconds: float
    worst: float = 0.0
    failed: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class CaseResult:
    """The inputs of a case (SI units) and its classified calls."""

    index: int
    robot: dict
    q_b: list
    tip_force: list
    frame: str
    target_q_b: list
    calls: tuple[CallRecord, ...] = field(default=())


def reason_class(message: str) -> str:
    """A failure message with its numbers replaced by ``#`` and cut before details, for counting."""
    text = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", message)
    return re.split(r"[(;]", text, maxsplit=1)[0].strip()[:90]


def classify(call: str, fn, audit):
    """Run ``fn()``, time it and classify the result with ``audit(result)``: ``(result, record)``."""
    t0 = time.perf_counter()
    try:
        result = fn()
    except InvalidInputError as exc:
        return None, CallRecord(call, "reported", f"InvalidInputError: {exc.field}", time.perf_counter() - t0)
    except Exception as exc:  # anything else is a bug: record it, keep the campaign going
        return None, CallRecord(call, "exception", f"{type(exc).__name__}: {exc}", time.perf_counter() - t0,
                                failed=(traceback.format_exc(limit=-3),))
    seconds = time.perf_counter() - t0
    try:
        a = audit(result)
    except Exception as exc:
        return result, CallRecord(call, "exception", f"audit raised {type(exc).__name__}: {exc}", seconds,
                                  failed=(traceback.format_exc(limit=-3),))
    if not result.converged:  # its only claim is the failure; a missing reason is counted as such
        outcome, reason = "reported", reason_class(result.message) or "(no reason given)"
    else:
        outcome, reason = ("ok" if a.ok else "unflagged_wrong"), ""
    return result, CallRecord(call, outcome, reason, seconds, a.worst, a.failed, a.notes)


def _robot_dict(robot: Robot) -> dict:
    d = robot.discretisation
    tubes = {f"tube{j}": {"length_m": t.length, "inner_radius_m": t.inner_radius, "outer_radius_m": t.outer_radius,
                         "youngs_modulus_pa": t.youngs_modulus, "curvature_coefficients_per_m": list(t.precurvature.coefficients),
                         "straight_length_m": t.precurvature.straight_length,
                         "bending_plane_rad": t.precurvature.plane_angle}
             for j, t in enumerate(robot.tubes)}
    return {"basis": d.basis, "basis_order": list(d.basis_order), "steps": list(d.steps), **tubes}


def run_case(seed: int, index: int) -> CaseResult:
    """Draw case ``index`` of ``seed`` and classify its four calls (a pure function of its inputs)."""
    uniform, choice = rng_draws(np.random.default_rng([seed, index]))
    robot, q_b, force, frame = draw_state(uniform, choice)
    q_b2 = draw_q_b(robot, uniform)
    calls = []
    eq, rec = classify("forward", lambda: forward(robot, q_b, force, frame=frame, max_time=FORWARD_MAX_TIME),
                       audit_equilibrium)
    calls.append(rec)
    if eq is not None and eq.converged and rec.outcome == "ok":
        _, rec = classify("discretisation_error", lambda: discretisation_error(eq, max_time=FORWARD_MAX_TIME),
                          lambda err: audit_discretisation_error(err, eq))
        calls.append(rec)
        cold_estimate = partial(estimate, robot, q_b, eq.tau_b, frame=frame, max_time=ESTIMATE_MAX_TIME,
                                check_uniqueness=True)  # every start: the audit compares a unique one with the truth
        _, rec = classify("estimate", cold_estimate,
                          lambda est: audit_estimate(est, eq.tau_b, true_force=force))
        calls.append(rec)
    eq2, rec = classify("forward", lambda: forward(robot, q_b2, force, frame=frame, max_time=FORWARD_MAX_TIME),
                        audit_equilibrium)
    calls.append(rec)
    if eq2 is not None and eq2.converged and rec.outcome == "ok":
        target = eq2.tip_position
        start = eq if eq is not None and eq.converged else q_b
        _, rec = classify("inverse_kinematics",
                          lambda: inverse_kinematics(robot, target, force, guess=start, frame=frame, max_time=IK_MAX_TIME),
                          lambda sol: audit_inverse(sol, target, force))
        calls.append(rec)
    return CaseResult(index, _robot_dict(robot), q_b.tolist(), force.tolist(), frame, q_b2.tolist(), tuple(calls))


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel the calls use, so that no call's time,
    nor its time limit, includes compilation: a few cases of a fixed seed, results discarded."""
    for k in range(WARM_UP_CASES):
        run_case(WARM_UP_SEED, k)


_warmed = {"done": False}


def run_warm_case(seed: int, index: int) -> CaseResult:
    """:func:`run_case`, after :func:`warm_up` on this process's first call: what a worker of a
    cluster (``--scheduler``), which has no pool initializer, runs."""
    if not _warmed["done"]:
        warm_up()
        _warmed["done"] = True
    return run_case(seed, index)


def run_campaign(cases: int, seed: int = 0, workers: int = 1, start: int = 0, progress: bool = False,
                 executor: Executor | None = None) -> list[CaseResult]:
    """Cases ``start .. start + cases - 1`` of ``seed``, in-process (``workers=1``), in a process
    pool, or through ``executor`` (e.g. a Dask cluster's, :mod:`ctr_fmu.validation.cluster`; then
    ``workers`` is ignored); every process first runs :func:`warm_up`. The results do not depend
    on where the cases ran (only the call times do)."""
    indices = range(start, start + cases)
    results = []
    pool = None
    if executor is not None:
        stream = executor.map(run_warm_case, [seed] * cases, indices)
    elif workers <= 1:
        warm_up()
        stream = (run_case(seed, k) for k in indices)
    else:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=warm_up)
        stream = pool.map(run_case, [seed] * cases, indices)
    try:
        for done, r in enumerate(stream, 1):
            results.append(r)
            if progress and (done == cases or done % max(1, cases // 20) == 0):
                print(f"{done}/{cases} cases", file=sys.stderr, flush=True)
    finally:
        if pool is not None:
            pool.shutdown()
    return results


def command(cases: int, seed: int, workers: int, start: int = 0) -> str:
    """The command that reproduces a campaign."""
    extra = f" --start {start}" if start else ""
    return f"OMP_NUM_THREADS=1 python -m ctr_fmu.validation.campaign --cases {cases} --seed {seed} --workers {workers}{extra}"


def summarise(results: list[CaseResult], seed: int, workers: int, wall_seconds: float) -> dict:
    """Counts per call and outcome, failure reasons, times, and every bug with its inputs."""
    calls = {}
    bugs = []
    notes = {}
    for case in results:
        for rec in case.calls:
            c = calls.setdefault(rec.call, {"tried": 0, **{o: 0 for o in OUTCOMES}, "reported_by_reason": {},
                                            "seconds": []})
            c["tried"] += 1
            c[rec.outcome] += 1
            c["seconds"].append(rec.seconds)
            if rec.outcome == "reported":
                c["reported_by_reason"][rec.reason] = c["reported_by_reason"].get(rec.reason, 0) + 1
            if rec.outcome in ("unflagged_wrong", "exception"):
                bugs.append({"case": case.index, "call": rec.call, "outcome": rec.outcome, "reason": rec.reason,
                             "failed": list(rec.failed), "robot": case.robot, "q_b": case.q_b,
                             "tip_force_N": case.tip_force, "frame": case.frame, "target_q_b": case.target_q_b,
                             "rerun": command(1, seed, 1, case.index)})
            for n in rec.notes:
                key = f"{rec.call}: {reason_class(n)}"
                notes[key] = notes.get(key, 0) + 1
    for c in calls.values():
        s = np.array(c.pop("seconds"))
        c["converged"] = c["ok"] + c["unflagged_wrong"]
        c["median_s"], c["max_s"] = float(np.median(s)), float(s.max())
    start = min((r.index for r in results), default=0)
    return {"command": command(len(results), seed, workers, start), "seed": seed, "cases": len(results),
            "wall_s": wall_seconds, "calls": calls, "unflagged_wrong": sum(c["unflagged_wrong"] for c in calls.values()),
            "unexpected_exceptions": sum(c["exception"] for c in calls.values()), "bugs": bugs, "notes": notes}


def report(summary: dict) -> str:
    """The summary as a table."""
    lines = [f"{'call':<20}{'tried':>7}{'converged':>11}{'audit ok':>10}{'reported':>10}{'unflagged':>11}"
             f"{'exception':>11}{'median ms':>11}{'max s':>8}"]
    for name in CALLS:
        c = summary["calls"].get(name)
        if c is None:
            continue
        lines.append(f"{name:<20}{c['tried']:>7}{c['converged']:>11}{c['ok']:>10}{c['reported']:>10}"
                     f"{c['unflagged_wrong']:>11}{c['exception']:>11}{c['median_s'] * 1e3:>11.1f}{c['max_s']:>8.2f}")
    for name in CALLS:
        for reason, n in sorted(summary["calls"].get(name, {}).get("reported_by_reason", {}).items(), key=lambda x: -x[1]):
            lines.append(f"  reported by {name}: {n} x {reason}")
    for note, n in sorted(summary["notes"].items(), key=lambda x: -x[1]):
        lines.append(f"  note, {n} x {note}")
    for b in summary["bugs"]:
        detail = "; ".join(b["failed"]) if b["outcome"] == "unflagged_wrong" else "(traceback in --json)"
        lines.append(f"BUG case {b['case']} {b['call']} {b['outcome']}: {b['reason']} {detail}\n"
                     f"    q_b {b['q_b']} force {b['tip_force_N']} N ({b['frame']}), rerun: {b['rerun']}")
    lines.append(f"{summary['cases']} cases, {summary['unflagged_wrong']} unflagged wrong, "
                 f"{summary['unexpected_exceptions']} unexpected exceptions, wall {summary['wall_s']:.0f} s")
    lines.append(f"reproduce: {summary['command']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ctr_fmu.validation.campaign", description=__doc__.split("\n")[0])
    p.add_argument("--cases", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, help="processes (1: in this process)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run the cases on a Dask cluster: its scheduler's address (tcp://host:port) or scheduler "
                            f"file ({INSTALL_HINT})")
    p.add_argument("--start", type=int, default=0, help="index of the first case (rerun case K: --cases 1 --start K)")
    p.add_argument("--json", action="store_true", help="machine-readable summary on stdout")
    args = p.parse_args(argv)
    if args.cases < 1 or args.workers < 1 or args.start < 0:
        p.error("--cases and --workers must be >= 1 and --start >= 0")
    t0 = time.perf_counter()
    if args.scheduler is None:
        results = run_campaign(args.cases, args.seed, args.workers, args.start, progress=True)
    else:
        try:
            with scheduler_executor(args.scheduler) as executor:
                results = run_campaign(args.cases, args.seed, start=args.start, progress=True, executor=executor)
        except SchedulerUnavailable as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    summary = summarise(results, args.seed, args.workers, time.perf_counter() - t0)
    if args.scheduler is not None:
        summary["scheduler"] = args.scheduler
    if args.json:
        summary["case_results"] = [asdict(r) for r in results]
        print(json.dumps(summary, indent=1))
    else:
        print(report(summary))
    return 1 if summary["unflagged_wrong"] or summary["unexpected_exceptions"] else 0


if __name__ == "__main__":
    sys.exit(main())
