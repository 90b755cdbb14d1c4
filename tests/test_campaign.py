"""The campaign finds no unflagged wrong answer, and its audits do catch corrupted results."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import TABLE2_Q_B

import ctr_fmu
from ctr_fmu.validation.audit import audit_discretisation_error, audit_equilibrium, audit_estimate, audit_inverse
from ctr_fmu.validation.campaign import BASES, CALLS, ORDERS, classify, draw_state, main, rng_draws, run_campaign, summarise

FORCE = np.array([0.3, -0.4, 0.2])


def test_tiny_campaign_has_no_bug():
    results = run_campaign(4, seed=1)
    summary = summarise(results, seed=1, workers=1, wall_seconds=0.0)
    assert summary["unflagged_wrong"] == 0 and summary["unexpected_exceptions"] == 0, summary["bugs"]
    assert set(summary["calls"]) == set(CALLS)
    assert summary["calls"]["forward"]["tried"] == 8 and summary["calls"]["forward"]["ok"] >= 6
    assert "--cases 4 --seed 1" in summary["command"]


@pytest.fixture(scope="module")
def loaded(robot):
    return ctr_fmu.forward(robot, TABLE2_Q_B, FORCE, frame="spatial")


def _classified(result, audit):
    return classify("call", lambda: result, audit)[1].outcome


def test_correct_results_pass_the_audits(robot, loaded):
    assert loaded.converged and _classified(loaded, audit_equilibrium) == "ok"
    est = ctr_fmu.estimate(robot, TABLE2_Q_B, loaded.tau_b, frame="spatial")
    assert _classified(est, lambda e: audit_estimate(e, loaded.tau_b, true_force=FORCE)) == "ok"
    target = loaded.tip_position + [0.0, 0.002, 0.001]
    sol = ctr_fmu.inverse_kinematics(robot, target, FORCE, guess=loaded, frame="spatial")
    assert _classified(sol, lambda s: audit_inverse(s, target, FORCE)) == "ok"


@pytest.mark.parametrize("corrupt, failed", [
    (lambda eq: replace(eq, q_s=eq.q_s + 1e-3), "shape rows vanish"),
    (lambda eq: replace(eq, tau_b=eq.tau_b + [0, 1e-6, 0, 0]), "tau_b equals"),
    (lambda eq: replace(eq, tip_position=eq.tip_position + 1e-9), "tip position"),
    (lambda eq: replace(eq, tip_force=eq.tip_force * 1.01), "shape rows vanish"),
])
def test_a_corrupted_equilibrium_is_unflagged_wrong(loaded, corrupt, failed):
    bad = corrupt(loaded)
    assert bad.converged
    audit = audit_equilibrium(bad)
    assert not audit.ok and any(f.startswith(failed) for f in audit.failed), audit.failed
    assert _classified(bad, audit_equilibrium) == "unflagged_wrong"


def test_a_wrong_estimate_is_unflagged_wrong(robot, loaded):
    est = ctr_fmu.estimate(robot, TABLE2_Q_B, loaded.tau_b, frame="spatial")
    wrong_force = replace(est, tip_force=est.tip_force + [0.01, 0, 0])
    assert "equilibrium carries the estimated force" in audit_estimate(wrong_force, loaded.tau_b).failed[0]
    other_readings = loaded.tau_b + [0.1, 0, 0, 0]  # 10 reading_std away from what the estimate explains
    assert any(f.startswith("readings explained") for f in audit_estimate(est, other_readings).failed)
    # a claim of uniqueness (every start ran, no other force found) far from the truth
    claimed = replace(est, search_complete=True, alternatives=())
    assert any(f.startswith("a unique") for f in audit_estimate(claimed, loaded.tau_b, true_force=-FORCE).failed)
    assert not audit_estimate(replace(claimed, search_complete=False), loaded.tau_b, true_force=-FORCE).failed
    assert _classified(est, lambda e: audit_estimate(e, other_readings)) == "unflagged_wrong"


def test_a_wrong_inverse_solution_is_unflagged_wrong(robot, loaded):
    target = loaded.tip_position + [0.0, 0.002, 0.001]
    sol = ctr_fmu.inverse_kinematics(robot, target, FORCE, guess=loaded, frame="spatial")
    assert _classified(sol, lambda s: audit_inverse(s, target + 1e-6, FORCE)) == "unflagged_wrong"
    assert _classified(sol, lambda s: audit_inverse(s, target, FORCE * 0.5)) == "unflagged_wrong"
    assert not audit_inverse(sol, target, FORCE, margin=0.5).ok  # sections shorter than a 0.5 m margin


def test_failures_and_exceptions_are_classified(loaded):
    failed = replace(loaded, converged=False, message="no convergence in 50 iterations")
    rec = classify("forward", lambda: failed, audit_equilibrium)[1]
    assert rec.outcome == "reported" and rec.reason == "no convergence in # iterations"

    def invalid():
        raise ctr_fmu.InvalidInputError("q_b[0] (D1)", 1.0, "in [0, 0.2) m")

    def broken():
        raise ZeroDivisionError("bug")

    assert classify("forward", invalid, audit_equilibrium)[1].reason == "InvalidInputError: q_b[0] (D1)"
    assert classify("forward", broken, audit_equilibrium)[1].outcome == "exception"


def test_command_line_json(capsys):
    assert main(["--cases", "1", "--seed", "2", "--start", "3", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["cases"] == 1 and out["case_results"][0]["index"] == 3 and "--start 3" in out["command"]


def test_cases_draw_the_basis_and_the_order():
    drawn = set()
    for k in range(60):
        robot = draw_state(*rng_draws(np.random.default_rng([0, k])))[0]
        d = robot.discretisation
        assert d.steps_follow_order and len(set(d.basis_order)) == 1
        drawn.add((d.basis, d.basis_order[0]))
    assert {b for b, _ in drawn} == set(BASES) and {k for _, k in drawn} == set(ORDERS)


def test_a_wrong_error_estimate_is_unflagged_wrong(robot):
    eq = ctr_fmu.forward(robot.with_discretisation(basis_order=2), TABLE2_Q_B, FORCE, frame="spatial")
    err = ctr_fmu.discretisation_error(eq)
    assert _classified(err, lambda e: audit_discretisation_error(e, eq)) == "ok"
    understated = replace(err, tip_position_m=err.tip_position_m / 10, tau_D_N=err.tau_D_N / 10)
    audit = audit_discretisation_error(understated, eq)
    assert any(f.startswith("the estimate is the refined-minus-coarse") for f in audit.failed)
    assert any(f.startswith("tip_position_m estimate within x3") for f in audit.failed)
    assert _classified(understated, lambda e: audit_discretisation_error(e, eq)) == "unflagged_wrong"
