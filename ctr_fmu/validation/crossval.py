"""Cross-validation of the three models: ``ctr-fmu crossval [--links ...] [--basis-orders ...]``.

The same cases (the seed's six Table II loads in both force frames, non-zero base rotations,
gravity, other insertions) go through

* the GVS model (:func:`ctr_fmu.forward`, ``variant="energy"``) at every basis order asked for, and
  once in the seed's ``"projection"`` variant at the highest order;
* the Cosserat shooting reference (:mod:`reference.cosserat`), the most accurate of the three;
* the Pinocchio rigid-link reference (:mod:`reference.rigid_link`) at every link count asked for.

Three-tube cases (``models/three-tube.toml``, docs/ntubes.md) go through the three models too:
GVS at basis order 3 against Cosserat (issue 13's targets :data:`THREE_TUBE_GVS_TOLERANCE`) and the
rigid-link model's convergence in N (:func:`run_three_tube`, :func:`report_three_tube`).

The three share no physics code. Errors are taken against the Cosserat solution:
``tip`` = |r_tip - r_ref| (m), ``tau_D`` = max_j |tau_Dj - ref| (N), ``tau_a`` = max_j |tau_aj - ref|
(N m). The observed order of the rigid-link model in N is ``log(e_N / e_N') / log(N' / N)`` between
successive link counts of the worst case over all cases (expected 2: joints at segment midpoints);
for GVS the log-log slope against the basis order and the error ratio per order are shown.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from ..model.description import load_robot
from ..model.shipped import shipped_models
from ..statics.forward import forward as gvs_forward

__all__ = ["AIM", "CASES", "Case", "EXPECTED_ORDER", "EXPLANATION", "GVS_TOLERANCE", "NOISE_FLOOR", "PROJECTION_MIN_GAP",
           "QUANTITIES", "RIGID_LINK_CONSTANT", "ROBOT", "THREE_TUBE_CASES", "THREE_TUBE_GVS_ORDER",
           "THREE_TUBE_GVS_TOLERANCE", "THREE_TUBE_RIGID_LINK_CONSTANT", "THREE_TUBE_ROBOT", "add_parser", "cmd_crossval",
           "observed_orders", "plot_convergence", "report", "report_three_tube", "rigid_link_tolerance", "run",
           "run_three_tube", "solve_case"]

ROBOT = shipped_models() / "table1.toml"
THREE_TUBE_ROBOT = shipped_models() / "three-tube.toml"
QUANTITIES = ("tip_m", "tau_D_N", "tau_a_Nm")
NOISE_FLOOR = (1e-12, 1e-10, 1e-12)  # below these an error is round-off (no order is computed)

# Stated tolerances. GVS at its highest order against Cosserat; the rigid-link model against both:
# its measured worst errors over the full case set, N = 25...200, are 0.09 m/N^2 (tip), 0.88 N/N^2
# (tau_D) and 0.019 N m/N^2 (tau_a); the bound is about three times that, and never looser than
# the aims (0.1 mm, 1e-4 N m).
GVS_TOLERANCE = {"tip_m": 1e-6, "tau_D_N": 1e-4, "tau_a_Nm": 1e-5}
RIGID_LINK_CONSTANT = {"tip_m": 0.3, "tau_D_N": 3.0, "tau_a_Nm": 0.06}
AIM = {"tip_m": 1e-4, "tau_D_N": math.inf, "tau_a_Nm": 1e-4}
EXPECTED_ORDER = (1.7, 2.3)
PROJECTION_MIN_GAP = 1e-2  # N: the projection variant's tau_D must differ at least this much


@dataclass(frozen=True)
class Case:
    """One load case: base kinematics (m, rad), tip force (N) in ``frame``, gravity (m/s^2) or None."""

    label: str
    q_b: tuple
    force: tuple
    frame: str
    gravity: tuple | None = None


_TABLE2_Q_B = (0.040, 0.080, 0.0, 0.0)
_TABLE2_FORCES = ((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -0.5), (-1.0, 0.5, 0.0),
                  (0.5, 0.5, 0.5))
CASES = tuple(Case(f"T2 F={list(f)} {fr}", _TABLE2_Q_B, f, fr)
              for f in _TABLE2_FORCES for fr in ("local", "spatial")) + (
    Case("rotated a=(0.6,-0.9)", (0.03, 0.09, 0.6, -0.9), (0.5, -0.5, 0.5), "local"),
    Case("rotated a=(-0.4,0.7)", (0.04, 0.08, -0.4, 0.7), (0.0, -0.5, 0.3), "spatial"),
    Case("gravity -y", (0.05, 0.07, 0.0, 0.3), (0.2, 0.3, 0.0), "spatial", (0.0, -9.81, 0.0)),
    Case("gravity -z", (0.04, 0.08, 0.2, -0.2), (0.0, 0.0, -0.3), "local", (0.0, 0.0, -9.81)),
    Case("deep D=(10,30)mm", (0.01, 0.03, 0.0, 0.0), (0.3, 0.2, 0.0), "local"),
    Case("retracted D=(120,150)mm", (0.12, 0.15, 0.3, 0.3), (0.0, 0.4, 0.2), "spatial"),
)


_Q3 = (0.02, 0.04, 0.08, 0.3, -0.2, 0.5)
THREE_TUBE_CASES = (
    Case("3T nominal F=0", (0.02, 0.04, 0.08, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "local"),
    Case("3T rotated F local", _Q3, (0.3, -0.2, 0.2), "local"),
    Case("3T rotated F spatial gravity", _Q3, (0.2, -0.3, 0.1), "spatial", (0.0, -9.81, 0.0)),
    Case("3T D=(40,70,120)mm", (0.04, 0.07, 0.12, -0.5, 0.4, 0.9), (0.0, 0.4, -0.2), "spatial"),
)
# Three tubes, rigid-link against Cosserat: about three times the worst constants e N^2 measured over
# THREE_TUBE_CASES at N = 25...200, 0.038 m (tip), 0.23 N (tau_D), 0.0068 N m (tau_a) (docs/ntubes.md).
THREE_TUBE_RIGID_LINK_CONSTANT = {"tip_m": 0.12, "tau_D_N": 0.7, "tau_a_Nm": 0.02}
# Three tubes, GVS at basis order 3 on the default grid against Cosserat: issue 13's targets
THREE_TUBE_GVS_ORDER = 3
THREE_TUBE_GVS_TOLERANCE = {"tip_m": 1e-7, "tau_D_N": 1e-5, "tau_a_Nm": 1e-6}


def rigid_link_tolerance(quantity: str, links: int, constant=None) -> float:
    """Stated bound on the rigid-link error at ``links`` links: ``3 x (measured constant) / N^2``
    (``constant``: the two-tube :data:`RIGID_LINK_CONSTANT` unless given), and never looser than the
    issue's aim."""
    constant = RIGID_LINK_CONSTANT if constant is None else constant
    return min(constant[quantity] / links**2, AIM[quantity])


# --------------------------------------------------------------------------------------------------
# Solving and comparing
# --------------------------------------------------------------------------------------------------

def _record(result, seconds) -> dict:
    return {"tip_position_m": np.asarray(result.tip_position).tolist(), "tau_b": np.asarray(result.tau_b).tolist(),
            "converged": bool(result.converged), "seconds": seconds}


def _timed(fn, *args, **kwargs) -> dict:
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    return _record(result, time.perf_counter() - t0)


def _differences(a: dict, b: dict, tubes: int = 2) -> dict:
    """``tip_m``, ``tau_D_N``, ``tau_a_Nm`` differences between two solve records of a ``tubes``-tube robot."""
    ta, tb = np.array(a["tau_b"]), np.array(b["tau_b"])
    return {"tip_m": float(np.linalg.norm(np.subtract(a["tip_position_m"], b["tip_position_m"]))),
            "tau_D_N": float(np.abs(ta[:tubes] - tb[:tubes]).max()),
            "tau_a_Nm": float(np.abs(ta[tubes:] - tb[tubes:]).max())}


def solve_case(robot, case: Case, links, basis_orders) -> dict:
    """All solves of one case: Cosserat, GVS per order (+ projection at the highest), rigid-link per N."""
    from ctr_fmu_reference import cosserat, rigid_link

    kw = {"frame": case.frame, "gravity": case.gravity}
    top = max(basis_orders)
    return {
        "case": case,
        "cosserat": _timed(cosserat.forward, robot, case.q_b, case.force, **kw),
        "gvs": {p: _timed(gvs_forward, robot.with_discretisation(basis_order=p), case.q_b, case.force, **kw)
                for p in basis_orders},
        "projection": _timed(gvs_forward, robot.with_discretisation(basis_order=top), case.q_b, case.force,
                             variant="projection", **kw),
        "rigid_link": {n: _timed(rigid_link.forward, robot, case.q_b, case.force, links=n, **kw) for n in links},
    }


def observed_orders(sizes, errors, floor) -> list:
    """``log(e_k / e_k+1) / log(n_k+1 / n_k)`` between successive sizes (None where an error is below
    ``floor``, i.e. round-off)."""
    out = []
    for (n0, e0), (n1, e1) in zip(zip(sizes, errors), zip(sizes[1:], errors[1:])):
        out.append(math.log(e0 / e1) / math.log(n1 / n0) if min(e0, e1) > floor else None)
    return out


def _convergence(solved, key, sizes, tubes: int = 2) -> dict:
    """Worst errors over the cases against Cosserat for each size, and their observed orders."""
    worst = {q: [max(_differences(s[key][n], s["cosserat"], tubes)[q] for s in solved) for n in sizes]
             for q in QUANTITIES}
    orders = {q: observed_orders(list(sizes), worst[q], f) for q, f in zip(QUANTITIES, NOISE_FLOOR)}
    return {"sizes": list(sizes), "worst": worst, "orders": orders}


def _check(claim, value, bound, passed=None) -> dict:
    """A claim with its measured value; ``bound`` is the upper limit unless ``passed`` (with ``bound``
    then a text) is given."""
    if passed is None:
        passed, bound = value <= bound, f"<= {bound:.3g}"
    return {"claim": claim, "value": float(value), "bound": bound, "passed": bool(passed)}


def _checks(solved, links, basis_orders, rl_conv) -> list:
    """The claims of the harness, each with its measured value, bound and verdict."""
    top, n = max(basis_orders), max(links)
    pairs = {
        f"GVS(order {top}) vs Cosserat": [_differences(s["gvs"][top], s["cosserat"]) for s in solved],
        f"rigid-link(N={n}) vs Cosserat": [_differences(s["rigid_link"][n], s["cosserat"]) for s in solved],
        f"rigid-link(N={n}) vs GVS(order {top})": [_differences(s["rigid_link"][n], s["gvs"][top]) for s in solved],
    }
    checks = []
    for name, diffs in pairs.items():
        for q in QUANTITIES:
            bound = GVS_TOLERANCE[q] if name.startswith("GVS") else rigid_link_tolerance(q, n)
            checks.append(_check(f"{q}: {name}", max(d[q] for d in diffs), bound))
    gap = min(_differences(s["projection"], s["cosserat"])["tau_D_N"] for s in solved)
    checks.append(_check("tau_D_N: projection variant differs from Cosserat (smallest gap over the cases)",
                         gap, f">= {PROJECTION_MIN_GAP:g}", passed=gap >= PROJECTION_MIN_GAP))
    same = max(max(_differences(s["projection"], s["gvs"][top])[q] for s in solved) for q in ("tip_m", "tau_a_Nm"))
    checks.append(_check("tip_m, tau_a_Nm: projection variant equals the energy variant", same, 1e-9))
    if len(links) > 1:
        for q in QUANTITIES:
            order = rl_conv["orders"][q][-1]
            lo, hi = EXPECTED_ORDER
            if order is not None:
                checks.append(_check(f"{q}: rigid-link observed order, N={links[-2]}->{links[-1]}", order,
                                     f"in [{lo}, {hi}]", passed=lo <= order <= hi))
    failed = sum(not r["converged"] for s in solved for r in _records(s))
    checks.append(_check("number of solves that did not converge", failed, 0))
    return checks


def _records(s):
    return [s["cosserat"], s["projection"], *s["gvs"].values(), *s["rigid_link"].values()]


def run(links=(25, 50, 100, 200), basis_orders=(1, 2, 3, 4), plot=None, progress=True, *, cases=CASES,
        robot=None) -> dict:
    """Run every case through the three models; return the solves, the convergence of the rigid-link
    model in N and of GVS in basis order, and the checked claims. ``plot``: PNG path or None."""
    links, basis_orders = _sizes("links", links, 4), _sizes("basis_orders", basis_orders, 0)
    robot = load_robot(ROBOT) if robot is None else robot
    solved = []
    for k, case in enumerate(cases):
        t0 = time.perf_counter()
        solved.append(solve_case(robot, case, links, basis_orders))
        if progress:
            print(f"[{k + 1}/{len(cases)}] {case.label}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    rl_conv = _convergence(solved, "rigid_link", links)
    gvs_conv = _convergence(solved, "gvs", basis_orders)
    checks = _checks(solved, links, basis_orders, rl_conv)
    out = {"links": list(links), "basis_orders": list(basis_orders), "solved": solved,
           "rigid_link_convergence": rl_conv, "gvs_convergence": gvs_conv, "checks": checks,
           "passed": all(c["passed"] for c in checks), "plot": None}
    if plot is not None:
        out["plot"] = str(plot_convergence(rl_conv, gvs_conv, plot))
    return out


def run_three_tube(links=(25, 50, 100, 200), progress=True, *, cases=THREE_TUBE_CASES, robot=None) -> dict:
    """The three-tube cases through GVS (basis order :data:`THREE_TUBE_GVS_ORDER`), Cosserat and the
    rigid-link model: the solves, the rigid-link convergence in N against Cosserat and the checked
    claims (GVS within :data:`THREE_TUBE_GVS_TOLERANCE` of Cosserat, rigid-link within
    :data:`THREE_TUBE_RIGID_LINK_CONSTANT` / N^2, observed order in :data:`EXPECTED_ORDER`, every
    solve converged)."""
    from ctr_fmu_reference import cosserat, rigid_link

    links = _sizes("links", links, 4)
    robot = load_robot(THREE_TUBE_ROBOT) if robot is None else robot
    solved = []
    for k, case in enumerate(cases):
        t0 = time.perf_counter()
        kw = {"frame": case.frame, "gravity": case.gravity}
        gvs_robot = robot.with_discretisation(basis_order=THREE_TUBE_GVS_ORDER)
        solved.append({"case": case, "cosserat": _timed(cosserat.forward, robot, case.q_b, case.force, **kw),
                       "gvs": _timed(gvs_forward, gvs_robot, case.q_b, case.force, variant="energy", **kw),
                       "rigid_link": {n: _timed(rigid_link.forward, robot, case.q_b, case.force, links=n, **kw)
                                      for n in links}})
        if progress:
            print(f"[3 tubes {k + 1}/{len(cases)}] {case.label}: {time.perf_counter() - t0:.1f} s", file=sys.stderr,
                  flush=True)
    n = len(robot.tubes)
    conv = _convergence(solved, "rigid_link", links, n)
    top = max(links)
    checks = []
    for q in QUANTITIES:
        value = max(_differences(s["gvs"], s["cosserat"], n)[q] for s in solved)
        checks.append(_check(f"{q}: GVS(order {THREE_TUBE_GVS_ORDER}) vs Cosserat, {n} tubes", value,
                             THREE_TUBE_GVS_TOLERANCE[q]))
        value = max(_differences(s["rigid_link"][top], s["cosserat"], n)[q] for s in solved)
        checks.append(_check(f"{q}: rigid-link(N={top}) vs Cosserat, {n} tubes", value,
                             rigid_link_tolerance(q, top, THREE_TUBE_RIGID_LINK_CONSTANT)))
        order = conv["orders"][q][-1] if len(links) > 1 else None
        if order is not None:
            lo, hi = EXPECTED_ORDER
            checks.append(_check(f"{q}: rigid-link observed order, {n} tubes, N={links[-2]}->{links[-1]}", order,
                                 f"in [{lo}, {hi}]", passed=lo <= order <= hi))
    failed = sum(not r["converged"] for s in solved for r in (s["cosserat"], s["gvs"], *s["rigid_link"].values()))
    checks.append(_check(f"number of {n}-tube solves that did not converge", failed, 0))
    return {"links": list(links), "tubes": n, "solved": solved, "rigid_link_convergence": conv, "checks": checks,
            "passed": all(c["passed"] for c in checks)}


def report_three_tube(result) -> str:
    """The text report of :func:`run_three_tube`."""
    n, top = result["tubes"], max(result["links"])
    head = f"{'case':<30}|{'GVS(' + str(THREE_TUBE_GVS_ORDER) + ') - Cosserat':^30}|{'RL(' + str(top) + ') - Cosserat':^30}"
    sub = f"{'':<30}|" + "|".join("".join(f"{h:>10}" for h in ("tip m", "tau_D N", "tau_a Nm")) for _ in range(2))
    lines = [f"Cross-validation, {n} tubes ({THREE_TUBE_ROBOT.name}): GVS and Pinocchio rigid-link (RL) vs Cosserat shooting",
             "", head, sub, "-" * len(sub)]
    for s in result["solved"]:
        pair = (_differences(s["gvs"], s["cosserat"], n), _differences(s["rigid_link"][top], s["cosserat"], n))
        cells = "|".join("".join(f"{d[q]:10.2e}" for q in QUANTITIES) for d in pair)
        lines.append(f"{s['case'].label:<30}|{cells}")
    lines += [""] + _convergence_table(f"Rigid-link model, {n} tubes: worst error over the cases against Cosserat, "
                                       "observed order in N", "N", result["rigid_link_convergence"])
    lines += ["", "Claims (value, bound, verdict):"]
    for c in result["checks"]:
        lines.append(f" {'PASS' if c['passed'] else 'FAIL'}  {c['claim']}: {c['value']:.3g} ({c['bound']})")
    return "\n".join(lines)


def _sizes(name, values, lowest) -> tuple:
    """Sorted distinct integers ``>= lowest``, or an error naming ``name``."""
    values = tuple(values)
    if not values or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= lowest
                             for v in values):
        raise InvalidInputError(name, values, f"a non-empty list of integers >= {lowest}")
    return tuple(sorted(set(int(v) for v in values)))


# --------------------------------------------------------------------------------------------------
# Report and plot
# --------------------------------------------------------------------------------------------------

def _case_table(result) -> list:
    top, n = max(result["basis_orders"]), max(result["links"])
    head = (f"{'case':<30}|{'GVS(' + str(top) + ') - Cosserat':^30}|{'RL(' + str(n) + ') - Cosserat':^30}|"
            f"{'RL(' + str(n) + ') - GVS(' + str(top) + ')':^30}| proj-Cos")
    sub = f"{'':<30}|" + f"{'tip m':>10}{'tau_D N':>10}{'tau_a Nm':>10}|" * 3 + f"{'tau_D N':>9}"
    lines = [head, sub, "-" * len(sub)]
    for s in result["solved"]:
        rows = [_differences(s["gvs"][top], s["cosserat"]), _differences(s["rigid_link"][n], s["cosserat"]),
                _differences(s["rigid_link"][n], s["gvs"][top])]
        cells = "|".join("".join(f"{d[q]:10.2e}" for q in QUANTITIES) for d in rows)
        proj = _differences(s["projection"], s["cosserat"])["tau_D_N"]
        lines.append(f"{s['case'].label:<30}|{cells}|{proj:9.3f}")
    return lines


def _convergence_table(title, label, conv) -> list:
    columns = " | ".join(f"{name:>9} {'order':>6}" for name in ("tip m", "tau_D N", "tau_a Nm"))
    lines = [title, f"{label:>6} | {columns}"]
    for k, size in enumerate(conv["sizes"]):
        cells = []
        for q in QUANTITIES:
            order = conv["orders"][q][k - 1] if k > 0 else None
            cells.append(f"{conv['worst'][q][k]:9.2e} {'' if order is None else f'{order:6.2f}':>6}")
        lines.append(f"{size:>6} | " + " | ".join(cells))
    return lines


def _gvs_notes(conv) -> list:
    """Error ratio per basis order, and a note wherever the error stops falling."""
    w, sizes = conv["worst"]["tip_m"], conv["sizes"]
    ratios = [f"{a / b:.3g}x" if b > 0 else "n/a" for a, b in zip(w, w[1:])]
    lines = ["GVS tip error ratio per basis order: " + (", ".join(ratios) or "n/a")]
    for p0, p1, a, b in zip(sizes, sizes[1:], w, w[1:]):
        if b >= a:
            lines.append(f"Note: the GVS tip error does not fall from order {p0} to {p1}: at that accuracy it is "
                         "limited by the GVS integration grid (robot.discretisation.steps), not by the basis.")
    return lines


EXPLANATION = """\
What agrees and why:
 * Tip positions: all three models agree. The rigid-link error falls as O(1/N^2) (joints at
   segment midpoints, rotation-vector strains: a midpoint rule for the strain integrals), the GVS
   error faster than algebraically with the basis order (polynomial strains of a smooth field).
 * Base torques tau_a: all three agree; each model returns dPi/da_j, minus the torsional moment of
   tube j in the guide, and tau_a1 + tau_a2 balances the external moment about the insertion axis.
 * Insertion forces tau_D in the energy variant: all three agree. All are -dPi/dD_j of the same total
   potential: GVS as the exact derivative K = dE/dq of its discrete energy, Cosserat by difference
   quotients of Pi over re-solved equilibria, the rigid-link model by difference quotients at fixed
   coordinates (envelope theorem). Each contains the sleeve's configurational force: the energy
   1/2 EI |k^o|^2 stored (H1) by precurved material straightened in the guide, released or paid
   as the tubes slide through the orifice.
What does not agree and why:
 * tau_D in the "projection" variant (the seed's d'Alembert projection at fixed material points)
   differs from all of the above by the column proj-Cos: its D rows omit the energy jumps at the
   moving section interfaces (orifice and tube 1's base and tip), i.e. the configurational force.
   Its shapes and tau_a are those of the energy variant (only the D rows differ).
 * The seed's linear bases (GVS order 1) are coarse: see the GVS convergence table."""


def report(result) -> str:
    """The text report: per-case differences, convergence tables, claims and explanation."""
    lines = ["Cross-validation: GVS (ctr_fmu) vs Cosserat shooting vs Pinocchio rigid-link (RL); "
             "differences in SI units", ""]
    lines += _case_table(result) + [""]
    lines += _convergence_table("Rigid-link model: worst error over the cases against Cosserat, observed order in N",
                                "N", result["rigid_link_convergence"]) + [""]
    lines += _convergence_table("GVS model: worst error over the cases against Cosserat, log-log slope in the basis "
                                "order", "order", result["gvs_convergence"])
    lines += _gvs_notes(result["gvs_convergence"]) + ["", "Claims (value, bound, verdict):"]
    for c in result["checks"]:
        lines.append(f" {'PASS' if c['passed'] else 'FAIL'}  {c['claim']}: {c['value']:.3g} ({c['bound']})")
    lines += ["", EXPLANATION]
    if result["plot"]:
        lines.append(f"\nconvergence plot: {result['plot']}")
    return "\n".join(lines)


def plot_convergence(rl_conv, gvs_conv, path):
    """Log-log error against N (rigid-link, with an O(N^-2) guide) and against basis order (GVS)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401  (NullFormatter below)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    names = {"tip_m": "tip (m)", "tau_D_N": "tau_D (N)", "tau_a_Nm": "tau_a (N m)"}
    for ax, conv, xlabel, title in ((axes[0], rl_conv, "links N", "rigid-link vs Cosserat"),
                                    (axes[1], gvs_conv, "basis order", "GVS vs Cosserat")):
        x = np.array(conv["sizes"], dtype=float)
        for q in QUANTITIES:
            y = np.array(conv["worst"][q])
            keep = y > 0
            ax.loglog(x[keep], y[keep], "o-", label=names[q])
        if conv is rl_conv:
            ax.loglog(x, conv["worst"]["tip_m"][0] * (x[0] / x) ** 2, "k--", lw=1, label="O(N^-2)")
        ax.set_xticks(x, [str(int(v)) for v in x])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(xlabel)
        ax.set_ylabel("worst error over the cases")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------------

def cmd_crossval(args) -> int:
    robot = load_robot(args.robot)
    result = run(links=args.links, basis_orders=args.basis_orders, plot=args.plot, robot=robot)
    print(report(result))
    passed = result["passed"]
    if args.three_tube_robot != "none":
        three = run_three_tube(links=args.links, robot=load_robot(args.three_tube_robot))
        print("\n" + report_three_tube(three))
        passed = passed and three["passed"]
    return 0 if passed else 1


def add_parser(subparsers):
    """Register ``crossval`` on an argparse ``subparsers`` object."""
    p = subparsers.add_parser("crossval", help="cross-validate GVS against the Cosserat and rigid-link references")
    p.add_argument("--robot", default=str(ROBOT), help="robot description file (TOML)")
    p.add_argument("--links", type=int, nargs="+", default=[25, 50, 100, 200], help="rigid-link link counts N")
    p.add_argument("--basis-orders", type=int, nargs="+", default=[1, 2, 3, 4], help="GVS basis orders")
    p.add_argument("--plot", default="crossval.png", metavar="FILE.png", help="convergence plot (log-log)")
    p.add_argument("--three-tube-robot", default=str(THREE_TUBE_ROBOT), metavar="FILE.toml",
                   help="robot of the three-tube cases (references only), or 'none' to skip them")
    p.set_defaults(func=cmd_crossval)
    return p
