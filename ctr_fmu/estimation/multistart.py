"""Cold ``lm`` estimates: several starts, the best fit, and the other forces that explain the
readings as well (docs/estimation.md)."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..statics.forward import forward
from .lm import solve_lm
from .readings import sensitivity
from .result import CONSISTENCY_LIMIT, FitResult

__all__ = ["EXACT_FIT", "MULTISTART_FAR", "MULTISTART_FORCES", "MULTISTART_ITERATIONS", "MULTISTART_NEAR",
           "STABILITY_MARGIN", "multistart", "solve_from", "statically_stable"]

MULTISTART_FORCES = (-6.0, -3.0, 3.0, 6.0)  # N along the weakest direction, for cold starts
MULTISTART_NEAR = 1.0  # N: then along every force direction, both ways
MULTISTART_FAR = 3.0  # N: then along the two stronger directions, both ways
MULTISTART_ITERATIONS = 40  # iteration budget of each extra start
EXACT_FIT = 1e-6  # weighted misfit below which the readings are reproduced (noise-free data)
STABILITY_MARGIN = 1e-9  # an eigenvalue of dR_s/dq_s with real part below -margin * max|dR_s/dq_s| is unstable


def statically_stable(model, q_b, fit: FitResult) -> bool:
    """Whether the fit's equilibrium is statically stable: no eigenvalue of the shape rows' exact
    Jacobian ``dR_s/dq_s`` at ``(q_b, q_s, F)`` has a negative real part (an unstable equilibrium
    explains the readings as well, but a robot does not rest in it: a small disturbance moves it
    away; docs/estimation.md "What the readings can tell")."""
    q = np.concatenate([q_b, fit.q_s])
    J = model.jacobian(q, fit.tip_force, model.shape_cols)[model.n_act:, :]
    if not np.isfinite(J).all():
        return False
    return bool(np.linalg.eigvals(J).real.min() > -STABILITY_MARGIN * np.abs(J).max())


def multistart(model, q_b, q_s0, tau_b, sigma, tol, max_iter, max_time,
               every_start: bool = False) -> tuple[FitResult, list[np.ndarray], bool]:
    """Cold start: Levenberg-Marquardt from the unloaded state, then (until one fits the readings
    exactly) from equilibria loaded along the readings' weakest force direction, along every
    direction by ``MULTISTART_NEAR`` and along the two stronger ones by ``MULTISTART_FAR``; the
    smallest misfit wins. Noisy readings, which no start fits exactly, run every start: that is
    what the uniqueness check needs (a misfit within the noise says nothing of other solutions).

    Far from the unloaded state (large follower loads) the misfit has spurious local minima along
    the force direction the readings see least; starting on both sides of it finds the basin of
    the true solution. Some robots (non-coplanar precurvatures, straight proximal parts) also
    have spurious minima within a few reading_std of fitting, next to the unloaded state, along
    the other directions (found by ``python -m ctr_fmu.validation.campaign``: noise-free readings, a cold
    estimate 0.45-4.2 N off that called itself unique); the near and far starts find the true
    basin there; a planar robot under an in-plane force has two informative readings for two
    unknowns, and a second solution 0.01 reading_std from fitting that only these starts reveal
    (found by the property tests). A fit counts only if its equilibrium is statically stable
    (:func:`statically_stable`): strongly precurved tubes rotated far from each other can explain
    noise-free readings exactly with an unstable equilibrium under another force (found by the
    property tests: 4.7 N instead of 1 N, and a stable one under 15.9 N). A start that converges to
    an unstable equilibrium says that the readings have several solutions: every start runs then,
    even after an exact fit, and of several exact fits the least force wins. Otherwise an exact
    stable fit ends the search unless ``every_start`` (running every start costs 10-50 times a cold
    estimate), so a second stable solution that no unstable one betrays is then not looked for: the
    property tests found a two-tube robot under a 1 N follower load whose readings a stable 0.98 N
    load in another direction fits exactly (docs/estimation.md "What the readings can tell").

    Returns the best stable solution, the forces of the other consistent stable ones, and whether
    every start ran (the search for other solutions is then complete; it is not when the search
    stopped at an exact fit or the time limit cut it short).
    """
    t0 = time.perf_counter()
    directions = np.linalg.svd(sensitivity(model, np.concatenate([q_b, q_s0]), np.zeros(3), "lm", sigma))[2]
    starts = ([np.zeros(3)] + [c * directions[-1] for c in MULTISTART_FORCES]
              + [c * v for v in directions for c in (-MULTISTART_NEAR, MULTISTART_NEAR)]
              + [c * v for v in directions[:2] for c in (-MULTISTART_FAR, MULTISTART_FAR)])
    results, total, multiple, complete = [], 0, False, False
    with np.errstate(over="ignore", invalid="ignore"):  # a start may diverge: it is then discarded
        for k, F0 in enumerate(starts):
            budget = max_iter if k == 0 else min(max_iter, MULTISTART_ITERATIONS)
            r = solve_from(model, q_b, q_s0, F0, tau_b, sigma, tol, budget, max_time - (time.perf_counter() - t0),
                           max_time)
            if r is None:
                continue
            total += r.iterations
            stable = r.converged and statically_stable(model, q_b, r)
            results.append((r, stable))
            multiple |= r.converged and not stable  # several equilibria: search every start for the stable ones
            if stable and r.misfit <= EXACT_FIT and not (multiple or every_start):
                break
        else:  # every start ran, unless the limit cut some short (solve_from skips them then)
            complete = time.perf_counter() - t0 < max_time
    good = [r for r, stable in results if stable]
    if not good:
        unstable = [r for r, _ in results if r.converged]
        if unstable:
            best = min(unstable, key=lambda r: r.misfit)
            message = ("only statically unstable equilibria explain the readings (the starts found no stable one): "
                       "a robot does not rest in them")
        else:
            best = (min((r for r, _ in results), key=lambda r: r.misfit) if results
                    else FitResult(q_s0, np.zeros(3), None, False, np.inf, 0, f"time limit of {max_time:g} s reached"))
            message = f"no start converged: {best.message}"
        return replace(best, converged=False, iterations=total, message=message), [], complete
    exact = [r for r in good if r.misfit <= EXACT_FIT]  # several exact fits: the least force (the nearest to unloaded)
    best = min(exact, key=lambda r: np.linalg.norm(r.tip_force)) if exact else min(good, key=lambda r: r.misfit)
    others = []  # the other consistent forces, each once (several starts may reach the same one)
    for r in sorted(good, key=lambda r: r.misfit):
        if r.misfit <= CONSISTENCY_LIMIT and all(np.linalg.norm(r.tip_force - f) > 1e-3 * (1.0 + np.linalg.norm(f))
                                                 for f in [best.tip_force, *others]):
            others.append(r.tip_force)
    return replace(best, iterations=total), others, complete


def solve_from(model, q_b, q_s0, F0, tau_b, sigma, tol, max_iter, left, time_limit=None) -> FitResult | None:
    """One start of :func:`multistart`: the equilibrium under F0, then Levenberg-Marquardt."""
    if left <= 0:
        return None
    q_start = q_s0
    if F0.any():
        eq = forward(model.robot, q_b, F0, frame=model.frame, variant=model.variant,
                     gravity=model.gravity if model.gravity.any() else None)
        if not eq.converged:
            return None
        q_start = eq.q_s
    return solve_lm(model, q_b, q_start, F0, None, tau_b, sigma, tol, max_iter, left, time_limit)
