"""Independent checks of solver results: one function per claim a result makes.

A converged :class:`~ctr_fmu.statics.equilibrium.Equilibrium`, :class:`~ctr_fmu.estimation.result.Estimate` or
inverse-kinematics solution claims facts that can be re-checked without trusting the solver that
produced them: the checks here re-evaluate the model from the result's own coordinates with a
freshly built :class:`~ctr_fmu._kernels.residual.StaticModel` (its own buffers, not the solvers' cached
model), or solve again by another path, and compare. They never look at the solver's Jacobians,
iteration history or reported norms except to test them. A result that says it did not converge
claims only that, with a reason: its audit checks that the reason is given.

Each audit returns an :class:`Audit`: the individual checks with their errors and allowances,
``ok``, the ``worst`` ratio of error to allowance, and the names of the failed checks. The
property tests (``tests/test_properties.py``) and the campaign (:mod:`ctr_fmu.validation.campaign`) use the
same functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._kernels.residual import StaticModel
from ..errors import InvalidInputError
from ..estimation.result import CONSISTENCY_LIMIT, Estimate
from ..model.robot import section_lengths
from ..statics.accuracy import DiscretisationError, discretisation_error
from ..statics.equilibrium import Equilibrium
from ..statics.forward import forward
from ..statics.inverse import POSITION_TOL, SECTION_MARGIN

__all__ = ["Audit", "BALANCE_ATOL", "Check", "MISFIT_ATOL", "SAME_STATE", "SHAPE_TOL", "TIP_ATOL",
           "audit_equilibrium", "audit_estimate", "audit_inverse", "fresh_model", "reading_misfit"]

SHAPE_TOL = 1e-9  # shape rows / (EI1 + ... + EIN): ten times the solvers' default tolerance
TAU_RTOL, TAU_ATOL = 1e-8, 1e-12  # base loads against the re-evaluated residual (N, N m)
TIP_ATOL = 1e-12  # m: reported tip position against the re-evaluated kinematics
BALANCE_ATOL = 1e-9  # N m: axial moment balance tau_a1 + tau_a2 + (r_tip x f) . e_x
MISFIT_ATOL = 1e-3  # reading_std units: slack on a reported reading misfit
SAME_STATE = 1e-6  # m: two equilibria with tips closer than this are taken as the same state
FORCE_ATOL, FORCE_STD = 1e-5, 10.0  # N, and multiples of the predicted std: estimate vs true force


@dataclass(frozen=True)
class Check:
    """One checked claim: ``error`` against ``allowed`` (same unit); NaN fails."""

    name: str
    error: float
    allowed: float

    @property
    def ok(self) -> bool:
        return bool(self.error <= self.allowed)

    @property
    def ratio(self) -> float:
        if not np.isfinite(self.error):
            return float("inf")
        return float(self.error / self.allowed) if self.allowed > 0 else (0.0 if self.error <= 0 else float("inf"))


@dataclass(frozen=True)
class Audit:
    """The checks of one result, plus ``notes`` (facts worth reporting that are not failures)."""

    checks: tuple[Check, ...]
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def worst(self) -> float:
        """The largest error / allowance over the checks (at most 1 when ``ok``)."""
        return max((c.ratio for c in self.checks), default=0.0)

    @property
    def failed(self) -> tuple[str, ...]:
        """``"name: error > allowed"`` for every failed check."""
        return tuple(f"{c.name}: {c.error:.3g} > {c.allowed:.3g}" for c in self.checks if not c.ok)

    def __add__(self, other: "Audit") -> "Audit":
        return Audit(self.checks + other.checks, self.notes + other.notes)


def _reported_failure(result) -> Audit:
    """A non-converged result's only claim: it says why."""
    return Audit((Check("failure reported with a reason", 0.0 if result.message else 1.0, 0.0),))


def fresh_model(eq: Equilibrium) -> StaticModel:
    """A new :class:`StaticModel` for ``eq``'s load setting (not the solvers' cached one)."""
    return StaticModel(eq.robot, eq.frame, eq.variant, eq.gravity if eq.gravity.any() else None)


def audit_equilibrium(eq: Equilibrium) -> Audit:
    """Check a converged equilibrium against the model, re-evaluated from ``eq.q`` and ``eq.tip_force``.

    Independent of the solver: a fresh :class:`StaticModel` evaluates the residual and tip frame.
    Checks: the shape rows vanish (``|R_s| / (EI1 + ... + EIN) <= SHAPE_TOL``); ``tau_b`` equals
    ``[-R_0..-R_(N-1), R_N..R_(2N-1)]``; the tip position equals the re-evaluated one; without gravity,
    the base torques balance the tip force's axial moment, ``sum_j tau_aj = -(r_tip x f) . e_x``
    (``f`` spatial, rotated with the re-evaluated tip frame for a follower load), a statics fact
    that holds for any correct residual.
    """
    if not eq.converged:
        return _reported_failure(eq)
    model = fresh_model(eq)
    ev = model.evaluate(eq.q, eq.tip_force)
    R = ev.R
    n = eq.robot.n_tubes
    shape = float(np.linalg.norm(R[2 * n:])) / eq.robot.stiffness_scale
    tau = np.concatenate([-R[:n], R[n:2 * n]])
    tau_err = float(np.max(np.abs(eq.tau_b - tau) / (TAU_ATOL + TAU_RTOL * np.abs(tau))))
    tip = ev.g_tip[:3, 3]
    checks = [
        Check("shape rows vanish (|R_s|/(EI1+...+EIN))", shape, SHAPE_TOL),
        Check("tau_b equals the re-evaluated base rows (error / (atol + rtol |tau|))", tau_err, 1.0),
        Check("tip position equals the re-evaluated kinematics (m)", float(np.linalg.norm(eq.tip_position - tip)),
              TIP_ATOL + 1e-12 * float(np.linalg.norm(tip))),
    ]
    if not eq.gravity.any():
        f = eq.tip_force if eq.frame == "spatial" else ev.g_tip[:3, :3] @ eq.tip_force
        balance = abs(tau[n:].sum() + np.cross(tip, f)[0])
        checks.append(Check("the sum of the tau_aj balances the axial moment of the tip force (N m)", float(balance),
                            BALANCE_ATOL))
    return Audit(tuple(checks))


def reading_misfit(eq: Equilibrium, readings, reading_std) -> float:
    """``|(tau_b(eq) - readings) / reading_std|`` with ``tau_b`` re-evaluated by a fresh model."""
    R = fresh_model(eq).residual(eq.q, eq.tip_force)
    n = eq.robot.n_tubes
    tau = np.concatenate([-R[:n], R[n:2 * n]])
    return float(np.linalg.norm((tau - np.asarray(readings, dtype=float)) / np.asarray(reading_std, dtype=float)))


def audit_estimate(est: Estimate, readings, true_force=None) -> Audit:
    """Check that a converged ``lm`` estimate explains ``readings`` (the 2N measured base loads).

    Independent of the estimator: its equilibrium is audited by :func:`audit_equilibrium` (fresh
    model); the base loads re-evaluated there must fit the readings within the reported misfit
    (``est.residual_norm``, in ``reading_std`` units) and within the consistency limit; and a
    cold forward solve (load ramping from the unloaded state, sharing nothing with the estimator's
    iterates) at the estimated force must, when it reaches the same state, fit them as well. A
    forward solve that reaches another equilibrium or fails is a note, not a failure (the model
    may have several equilibria under one force; the readings pick one). With ``true_force``
    (known in a simulation), an estimate that calls itself unique and observable must lie within
    ``FORCE_ATOL + FORCE_STD * std`` of it.
    """
    if not est.converged:
        return _reported_failure(est)
    eq = est.equilibrium
    audit = audit_equilibrium(eq)
    allowed = min(est.residual_norm * (1.0 + 1e-6) + MISFIT_ATOL, CONSISTENCY_LIMIT)
    checks = [
        Check("equilibrium carries the estimated force (N)", float(np.abs(eq.tip_force - est.tip_force).max()), 0.0),
        Check("readings explained within the reported misfit (reading_std)",
              reading_misfit(eq, readings, est.reading_std), allowed),
    ]
    notes = []
    gravity = eq.gravity if eq.gravity.any() else None
    fwd = forward(eq.robot, eq.q_b, est.tip_force, frame=eq.frame, variant=eq.variant, gravity=gravity)
    if not fwd.converged:
        notes.append(f"cold forward solve at the estimated force failed: {fwd.message}")
    elif np.linalg.norm(fwd.tip_position - eq.tip_position) > SAME_STATE:
        notes.append("cold forward solve at the estimated force reached another equilibrium "
                     f"(tip {np.linalg.norm(fwd.tip_position - eq.tip_position):.3g} m away)")
    else:
        misfit = float(np.linalg.norm((fwd.tau_b - np.asarray(readings, dtype=float)) / est.reading_std))
        checks.append(Check("cold forward solve at the estimated force explains the readings (reading_std)",
                            misfit, allowed))
    if true_force is not None and est.unique is None:
        notes.append("uniqueness not checked (the search stopped at its first exact fit): the true force is not compared")
    if true_force is not None and est.unique and est.observable:
        checks.append(Check("a unique, observable estimate matches the true force (N)",
                            float(np.abs(est.tip_force - np.asarray(true_force, dtype=float)).max()),
                            FORCE_ATOL + FORCE_STD * float(est.std.max())))
    return audit + Audit(tuple(checks), tuple(notes))


def audit_inverse(sol: Equilibrium, target_position, tip_force, *, tol: float = POSITION_TOL,
                  margin: float = SECTION_MARGIN) -> Audit:
    """Check a converged inverse-kinematics solution for ``target_position`` (m) under ``tip_force``.

    Independent of the IK iteration: the equilibrium is audited by :func:`audit_equilibrium`
    (fresh model), and the tip re-evaluated there must be within ``tol`` of the target; the
    solution must carry the requested force and its base kinematics must be feasible with every
    section at least ``margin`` long (the section lengths computed from ``q_b`` here).
    """
    if not sol.converged:
        return _reported_failure(sol)
    ev = fresh_model(sol).evaluate(sol.q, sol.tip_force)
    short = margin * (1.0 - 1e-9) - section_lengths(sol.robot, sol.q_b).min()  # NaN stays NaN
    checks = (
        Check("tip at the target (m)", float(np.linalg.norm(ev.g_tip[:3, 3] - np.asarray(target_position))),
              tol * (1.0 + 1e-6)),
        Check("solution carries the requested tip force (N)",
              float(np.abs(sol.tip_force - np.asarray(tip_force, dtype=float)).max()), 0.0),
        Check("every section at least the margin long (m short)",
              float(np.maximum(short, 0.0)), 0.0),
    )
    return audit_equilibrium(sol) + Audit(checks)


ESTIMATE_FACTOR = 3.0  # the error estimate against the difference to a solve refined once more
ESTIMATE_FLOOR = {"tip_position_m": 1e-10, "tau_D_N": 1e-8, "tau_a_Nm": 1e-10}  # below: solver resolution


def audit_discretisation_error(err: DiscretisationError, eq: Equilibrium) -> Audit:
    """Check an error estimate of ``eq`` (docs/discretisation.md section 5).

    Checks: the refined equilibrium passes :func:`audit_equilibrium`; the reported figures are its
    differences to ``eq``; and they are within :data:`ESTIMATE_FACTOR` of the differences between
    ``eq`` and a solve refined once more (the same refinement applied to the refined robot, or twice
    the steps at the highest order), wherever those exceed :data:`ESTIMATE_FLOOR` (below it the
    estimate must stay under ``ESTIMATE_FACTOR`` times the floor). The last claim is made for a
    smooth precurvature only (``err.smooth_precurvature``); otherwise it is a note.
    """
    if not err.converged:
        return _reported_failure(err)
    audit = audit_equilibrium(err.refined)
    ref = err.refined
    diff = np.concatenate([[np.linalg.norm(ref.tip_position - eq.tip_position)], np.abs(ref.tau_b - eq.tau_b)])
    reported = np.concatenate([[err.tip_position_m], err.tau_b])
    audit = audit + Audit((Check("the estimate is the refined-minus-coarse difference", float(np.abs(reported - diff).max()),
                                 1e-15 * (1.0 + float(np.abs(diff).max()))),))
    again = None
    for refine in dict.fromkeys((err.refinement, "steps")):  # at the highest order: twice the steps
        try:
            again = discretisation_error(ref, refine)
            break
        except InvalidInputError:
            continue
    if again is None or not again.converged:
        return audit + Audit((), ("no second refinement to compare the estimate with",))
    if not err.smooth_precurvature:
        return audit + Audit((), ("precurvature with a kink inside a section: no factor-3 claim",))
    finer = again.refined
    truth = {"tip_position_m": float(np.linalg.norm(finer.tip_position - eq.tip_position)),
             "tau_D_N": float(np.abs(finer.tau_b[:eq.robot.n_tubes] - eq.tau_b[:eq.robot.n_tubes]).max()),
             "tau_a_Nm": float(np.abs(finer.tau_b[eq.robot.n_tubes:] - eq.tau_b[eq.robot.n_tubes:]).max())}
    estimate = {"tip_position_m": err.tip_position_m, "tau_D_N": float(err.tau_D_N.max()),
                "tau_a_Nm": float(err.tau_a_Nm.max())}
    checks = []
    for q, floor in ESTIMATE_FLOOR.items():
        t, e = truth[q], estimate[q]
        if t > floor:
            off = max(e / t, t / max(e, 1e-300))
            checks.append(Check(f"{q} estimate within x{ESTIMATE_FACTOR:g} of the difference to a finer solve (ratio)",
                                float(off), ESTIMATE_FACTOR))
        else:
            checks.append(Check(f"{q} estimate below x{ESTIMATE_FACTOR:g} the floor where the error is below it",
                                float(e), ESTIMATE_FACTOR * floor))
    return audit + Audit(tuple(checks))
