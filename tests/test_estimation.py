"""Estimation of the tip force and shape from actuation readings alone (seed III-B)."""

import numpy as np
import pytest
from conftest import TABLE2_Q_B

import ctr_fmu
from ctr_fmu import InvalidInputError

Q_B = np.array([0.04, 0.08, 0.2, -0.3])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("frame", ["local", "spatial"])
def test_noise_free_round_trip(robot, seed, frame):
    F = np.random.default_rng(seed).uniform(-2.0, 2.0, 3)
    eq = ctr_fmu.forward(robot, Q_B, F, frame=frame)
    est = ctr_fmu.estimate(robot, Q_B, eq.tau_b, frame=frame)
    assert est.converged, est.message
    assert np.abs(est.tip_force - F).max() < 1e-6
    assert np.abs(est.equilibrium.tip_position - eq.tip_position).max() < 1e-6
    assert est.residual_norm < 1e-6 and est.observable


def test_summed_method_follows_a_quasi_static_history(robot):
    """Slow force ramp while the tubes move: warm-started friction-free estimates track it exactly."""
    tracker = ctr_fmu.EstimatorTracker(robot, method="summed")
    eq = None
    worst_F, worst_tip = 0.0, 0.0
    for k in range(25):
        s = k / 24
        q_b = TABLE2_Q_B + np.array([0.01 * s, 0.005 * s, 0.4 * s, -0.2 * s])
        F = np.array([1.0, -0.8, 0.6]) * s
        eq = ctr_fmu.forward(robot, q_b, F, guess=eq)
        # friction between the tubes corrupts tau_D1 and tau_D2 individually, not their sum
        tau = eq.tau_b + np.array([0.3, -0.3, 0.0, 0.0])
        est = tracker.step(q_b, tau)
        assert est.converged, (k, est.message)
        worst_F = max(worst_F, np.abs(est.tip_force - F).max())
        worst_tip = max(worst_tip, np.abs(est.equilibrium.tip_position - eq.tip_position).max())
    assert worst_F < 1e-6 and worst_tip < 1e-6


def test_summed_method_without_warm_start_says_so(robot):
    eq = ctr_fmu.forward(robot, Q_B, [0.5, 0.2, -0.4])
    with pytest.raises(InvalidInputError, match="guess"):
        ctr_fmu.estimate(robot, Q_B, eq.tau_b, method="summed")


def test_predicted_std_matches_monte_carlo_spread(robot):
    """First-order covariance against the empirical spread of noisy estimates (within 20 %)."""
    F = np.array([0.8, -0.5, 0.4])
    eq = ctr_fmu.forward(robot, Q_B, F)
    sigma = np.array([0.02, 0.02, 2e-4, 2e-4])
    rng = np.random.default_rng(7)
    est0 = ctr_fmu.estimate(robot, Q_B, eq.tau_b, reading_std=sigma)
    samples = []
    for _ in range(120):
        noisy = eq.tau_b + rng.normal(size=4) * sigma
        est = ctr_fmu.estimate(robot, Q_B, noisy, reading_std=sigma, guess=est0)
        assert est.converged
        samples.append(est.tip_force)
    spread = np.std(samples, axis=0, ddof=1)
    assert np.all(np.abs(spread / est0.std - 1.0) < 0.2), (spread, est0.std)


def test_unobservable_force_is_flagged(robot):
    """Straight tubes on the insertion axis: lateral tip forces do not reach the readings to first order."""
    from dataclasses import replace

    straight = replace(robot, tubes=tuple(replace(t, precurvature=ctr_fmu.Precurvature()) for t in robot.tubes))
    eq = ctr_fmu.forward(straight, TABLE2_Q_B, [0.3, 0.0, 0.0])
    est = ctr_fmu.estimate(straight, TABLE2_Q_B, eq.tau_b)
    assert not est.observable and not np.all(np.isfinite(est.std))
    # the precurved robot sees every component
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [0.3, 0.0, 0.0])
    assert ctr_fmu.estimate(robot, TABLE2_Q_B, eq.tau_b).observable


@pytest.mark.parametrize("tau_b, field", [([0.0, 1.0, np.nan, 0.0], "tau_b[2]"), ([0.0, 1.0, 0.0], "tau_b")])
def test_bad_readings(robot, tau_b, field):
    with pytest.raises(InvalidInputError) as err:
        ctr_fmu.estimate(robot, Q_B, tau_b)
    assert err.value.field == field


def test_infeasible_base_kinematics_and_method(robot):
    with pytest.raises(InvalidInputError, match="D1"):
        ctr_fmu.estimate(robot, [0.3, 0.35, 0, 0], [0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="method"):
        ctr_fmu.estimate(robot, Q_B, [0, 0, 0, 0], method="fsolve")


def test_summed_readings_are_matched_to_tolerance_at_fixed_base_kinematics(robot):
    """Regression: the summed rows must match the readings to the tolerance, not to one reading_std."""
    q_b = np.array([0.04, 0.08, 0.3, -0.2])
    tracker = ctr_fmu.EstimatorTracker(robot, method="summed")
    for k in range(6):
        F = np.array([0.01, -0.01, 0.005]) * k
        est = tracker.step(q_b, ctr_fmu.forward(robot, q_b, F).tau_b)
        assert est.converged and np.abs(est.tip_force - F).max() < 1e-7


def test_one_warm_path_whose_cost_does_not_grow_with_the_step(monkeypatch):
    """A tracker step and estimate(guess=previous) share one warm path (docs/estimation.md, "The
    warm path"): the tracking iteration from the carried Jacobian, the exact one only where that
    contracts too slowly. Along the real-time benchmark's trajectory no step takes more than one
    exact Jacobian and the two attempts' iterations, most take none, and a 1 mm step of D1 is
    served the same way; every estimate is the true force."""
    from ctr_fmu._kernels.residual import StaticModel
    from ctr_fmu.estimation.lm import CARRIED_ITERATIONS, TRACK_ITERATIONS
    from ctr_fmu.model.shipped import shipped_models
    from ctr_fmu.validation.realtime import D1_STEP, START_FORCE_N, tracker_trajectory

    robot = ctr_fmu.load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=3)
    path = tracker_trajectory(robot, 12)
    q0, F0, eq0 = path[0]
    first = ctr_fmu.estimate(robot, q0, eq0.tau_b, frame="spatial")
    calls = []
    exact = StaticModel.jacobian
    monkeypatch.setattr(StaticModel, "jacobian", lambda self, *a, **k: calls.append(1) or exact(self, *a, **k))
    tracker = ctr_fmu.EstimatorTracker(robot, method="lm", frame="spatial", initial=first)
    refreshed, most = 0, CARRIED_ITERATIONS + TRACK_ITERATIONS
    for q_b, F, eq in path[1:]:
        calls.clear()
        est = tracker.step(q_b, eq.tau_b)
        assert est.converged and len(calls) <= 1 and est.iterations <= most and np.abs(est.tip_force - F).max() < 1e-8
        refreshed += len(calls)
    assert refreshed < (len(path) - 1) // 2  # most steps run on the carried Jacobian alone
    moved = q0 + D1_STEP
    eq_moved = ctr_fmu.forward(robot, moved, START_FORCE_N, frame="spatial", guess=eq0)
    calls.clear()
    est = ctr_fmu.estimate(robot, moved, eq_moved.tau_b, frame="spatial", guess=first)
    assert est.converged and len(calls) <= 1 and est.iterations <= most and np.abs(est.tip_force - F0).max() < 1e-8


def test_noisy_readings_are_tracked_to_the_least_squares_optimum():
    """With noisy readings (1 mN, 1e-5 N m) the misfit stays finite, so the warm path must end on
    the exact sensitivity: every tracker step along the real-time trajectory converges without the
    safeguarded solver (bounded iterations, at most two exact Jacobians) to the optimum that
    ``solve_lm`` polishes from it, within 1e-3 of the estimate's smallest std."""
    from ctr_fmu._kernels.residual import StaticModel
    from ctr_fmu.estimation.lm import CARRIED_ITERATIONS, TRACK_ITERATIONS, solve_lm
    from ctr_fmu.estimation.readings import reading_std
    from ctr_fmu.model.shipped import shipped_models
    from ctr_fmu.statics.solve import TOL, static_model
    from ctr_fmu.validation.realtime import tracker_trajectory

    robot = ctr_fmu.load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=3)
    sigma = reading_std(1e-3, 0.01, 2)
    rng = np.random.default_rng(4)
    path = [(q_b, eq.tau_b + rng.normal(size=4) * sigma) for q_b, _, eq in tracker_trajectory(robot, 12)]
    model = static_model(robot, "spatial", "energy", None)
    tracker = ctr_fmu.EstimatorTracker(robot, method="lm", frame="spatial", reading_std=sigma,
                                       initial=ctr_fmu.estimate(robot, *path[0], frame="spatial", reading_std=sigma))
    calls = []
    exact = StaticModel.jacobian
    for q_b, tau_b in path[1:]:
        calls.clear()
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(StaticModel, "jacobian", lambda self, *a, **k: calls.append(1) or exact(self, *a, **k))
            est = tracker.step(q_b, tau_b)
        assert est.converged and est.residual_norm > 0.01 and len(calls) <= 2
        assert est.iterations <= CARRIED_ITERATIONS + 2 * TRACK_ITERATIONS
        ref = solve_lm(model, q_b, est.equilibrium.q_s, est.tip_force, None, tau_b, sigma, TOL, 100, 30.0)
        assert ref.converged and np.linalg.norm(ref.tip_force - est.tip_force) < 1e-3 * est.std.min()


def test_tracking_kernels_are_the_numpy_linearisation():
    """The compiled step and Broyden update of the warm path compute what the numpy expressions of
    ``linearise``/``lstsq`` and the rank-one update do (random, well-conditioned systems), the step
    on ``getrf`` factors of the shape rows."""
    from scipy.linalg.lapack import dgetrf

    from ctr_fmu._kernels.gauss_newton import broyden_update, constrained_step, inverse_products
    from ctr_fmu.estimation.readings import linearise

    rng = np.random.default_rng(3)
    n = 12
    A = rng.normal(size=(n + 4, n))
    A[4:] += 5.0 * np.eye(n)
    B, R, m = rng.normal(size=(n + 4, 3)), rng.normal(size=n + 4), rng.normal(size=4)
    w = np.array([-100.0, -100.0, 1e4, 1e4])
    dq, dF = np.empty(n), np.empty(3)
    lu, piv, info = dgetrf(A[4:])
    assert info == 0
    S, Z, X = np.zeros((2, n)), np.zeros((2, n)), np.empty((4, n))
    inverse_products(lu, piv, S, Z, 0, R, B, X)
    constrained_step(A, B, R, w, m, 4 * np.finfo(float).eps, X, np.empty((4, 3)), np.empty(4), np.empty((3, 3)), dq, dF)
    u, V, G, Pu = linearise(lambda X: np.linalg.solve(A[4:], X), A, B, R, np.diag(w))
    ref_dF = np.linalg.lstsq(G, -(m + Pu), rcond=None)[0]
    assert np.allclose(dF, ref_dF, rtol=1e-10, atol=0) and np.allclose(dq, u + V @ ref_dF, rtol=1e-10, atol=1e-14)
    R_n, B_n = rng.normal(size=n + 4), rng.normal(size=(n + 4, 3))
    dR = R_n - R - 0.5 * (B + B_n) @ dF
    ref_A = A + np.outer(dR - A @ dq, dq) / float(dq @ dq)
    y = np.empty(n + 4)
    broyden_update(A, dq, dF, R, R_n, B, B_n, y)
    assert np.allclose(A, ref_A, rtol=1e-13, atol=1e-13) and np.allclose(y, dR, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("rows", [4, 6])
def test_small_lstsq_is_numpys_lstsq(rows):
    """The compiled least squares of the tracking step (one-sided Jacobi SVD) against
    ``numpy.linalg.lstsq`` and the exact solution: full rank with condition numbers up to 1e12, rank 2 (one singular value
    at round-off, truncated at ``rcond``: the minimum-norm solution), and a zero matrix; the
    largest singular value is numpy's."""
    from ctr_fmu._kernels.gauss_newton import small_lstsq

    rng = np.random.default_rng(rows)
    eps = np.finfo(float).eps
    for cond in (1.0, 1e3, 1e8, 1e12):
        for _ in range(5):
            U, _ = np.linalg.qr(rng.normal(size=(rows, 3)))
            W, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            sv = np.array([1.0, cond ** -0.5, 1.0 / cond]) * 10.0 ** rng.uniform(-3, 3)
            G, r = (U * sv) @ W.T, rng.normal(size=rows)
            x, V = np.empty(3), np.empty((3, 3))
            s_max = small_lstsq(G.copy(), r, eps * rows, V, x)
            ref, _, _, ref_sv = np.linalg.lstsq(G, r, rcond=eps * rows)
            assert s_max == pytest.approx(ref_sv[0], rel=1e-13)
            # against the solution of the G as built: round-off amplified by the condition number,
            # as numpy's is
            exact = W @ ((U.T @ r) / sv)
            for v in (x, ref):
                assert np.linalg.norm(v - exact) <= (1e-14 * cond + 1e-15) * np.linalg.norm(exact)
    G = rng.normal(size=(rows, 3))
    G[:, 2] = G[:, 0] - 2.0 * G[:, 1]  # rank 2
    r, x, V = rng.normal(size=rows), np.empty(3), np.empty((3, 3))
    small_lstsq(G.copy(), r, eps * rows, V, x)
    ref = np.linalg.lstsq(G, r, rcond=eps * rows)[0]
    assert np.allclose(x, ref, rtol=0, atol=1e-10 * np.abs(ref).max())  # the minimum-norm solution
    x[:] = 1.0
    assert small_lstsq(np.zeros((rows, 3)), r, eps * rows, V, x) == 0.0 and np.all(x == 0.0)


def test_tracking_update_keeps_the_inverse_products_current():
    """The tracking iteration's update (``warm._push_tracking_update``) leaves ``X = H_{k+1} [R_s,
    B_s]^T`` at the new residual, as recomputing it with the recorded update does, and records the
    good-Broyden update of the shape rows for ``y = R_s(new) - R_s(old) - B_s dF`` (random
    well-conditioned systems, three updates in a row)."""
    from scipy.linalg.lapack import dgetrf

    from ctr_fmu._kernels.gauss_newton import apply_inverse, inverse_products
    from ctr_fmu._kernels.warm import _push_tracking_update

    rng = np.random.default_rng(9)
    n, nb = 10, 4
    As = rng.normal(size=(n, n)) + 5.0 * np.eye(n)
    lu, piv, _ = dgetrf(As)
    B, R = rng.normal(size=(nb + n, 3)), rng.normal(size=nb + n)
    S, Z, X, X_ref, w = np.zeros((3, n)), np.zeros((3, n)), np.empty((4, n)), np.empty((4, n)), np.empty(n)
    inverse_products(lu, piv, S, Z, 0, R, B, X)
    A = As.copy()
    for k in range(3):
        dq, dF, R_new = rng.normal(size=n), rng.normal(size=3), rng.normal(size=nb + n)
        assert _push_tracking_update(lu, piv, S, Z, k, dq, dF, R_new, X, w)
        inverse_products(lu, piv, S, Z, k + 1, R_new, B, X_ref)
        assert np.allclose(X, X_ref, rtol=0, atol=1e-11 * np.abs(X_ref).max())
        y = R_new[nb:] - R[nb:] - B[nb:] @ dF
        A = A + np.outer(y - A @ dq, dq) / float(dq @ dq)
        b = rng.normal(size=n)
        x = b.copy()
        apply_inverse(lu, piv, S, Z, k + 1, x)
        assert np.allclose(A @ x, b, rtol=0, atol=1e-10)
        R = R_new


def test_product_form_broyden_is_the_inverse_of_the_updated_matrix():
    """``apply_inverse`` after k updates recorded by ``record_update`` (from ``H_k y``) solves with
    the matrix that k explicit good-Broyden updates give (Sherman-Morrison, random
    well-conditioned matrices); a singular update is refused and leaves the record as it was."""
    from scipy.linalg.lapack import dgetrf

    from ctr_fmu._kernels.gauss_newton import apply_inverse, lu_substitute, record_update

    rng = np.random.default_rng(11)
    n, k = 9, 5
    A0 = rng.normal(size=(n, n)) + 4.0 * np.eye(n)
    lu, piv, _ = dgetrf(A0)
    b = rng.normal(size=n)
    x = b.copy()
    lu_substitute(lu, piv, x)
    assert np.allclose(A0 @ x, b, rtol=0, atol=1e-12)
    S, Z = np.zeros((k + 1, n)), np.zeros((k + 1, n))
    A = A0.copy()
    for i in range(k):
        s, y = rng.normal(size=n), A @ rng.normal(size=n) + rng.normal(size=n)
        hy = y.copy()
        apply_inverse(lu, piv, S, Z, i, hy)
        assert record_update(S, Z, i, s, hy)
        A = A + np.outer(y - A @ s, s) / float(s @ s)
        x = b.copy()
        apply_inverse(lu, piv, S, Z, i + 1, x)
        assert np.allclose(A @ x, b, rtol=0, atol=1e-10)
    s = rng.normal(size=n)  # y = 0: the update A + (0 - A s) s^T / |s|^2 maps s to zero
    before = S.copy(), Z.copy()
    assert not record_update(S, Z, k, s, np.zeros(n))
    assert np.array_equal(S, before[0]) and np.array_equal(Z, before[1])


def test_one_solve_broyden_step_is_the_explicit_update_and_its_next_step():
    """After full steps ``s = -H_k f``, ``push_step_update`` records the same good-Broyden update as
    the explicit formula ``A + (y - A s) s^T / |s|^2`` (``secant_update``, which leaves out ``A s``),
    and hands back the next full step ``-A_{k+1}^-1 f_new`` (random well-conditioned matrices)."""
    from scipy.linalg.lapack import dgetrf

    from ctr_fmu._kernels.gauss_newton import apply_inverse, push_step_update, secant_update

    rng = np.random.default_rng(12)
    n, k = 8, 5
    A0 = rng.normal(size=(n, n)) + 4.0 * np.eye(n)
    lu, piv, _ = dgetrf(A0)
    S, Z, step = np.zeros((k + 1, n)), np.zeros((k + 1, n)), np.empty(n)
    A, A_fast = A0.copy(), A0.copy()
    f = rng.normal(size=n)
    s = -np.linalg.solve(A0, f)
    for i in range(k):
        f_new = rng.normal(size=n)
        A = A + np.outer(f_new - f - A @ s, s) / float(s @ s)
        secant_update(A_fast, s, f_new)
        assert np.allclose(A_fast, A, rtol=0, atol=1e-12 * np.abs(A).max())
        assert push_step_update(lu, piv, S, Z, i, s, f_new, step)
        assert np.allclose(step, -np.linalg.solve(A, f_new), rtol=0, atol=1e-10 * np.abs(step).max())
        b = rng.normal(size=n)
        x = b.copy()
        apply_inverse(lu, piv, S, Z, i + 1, x)
        assert np.allclose(A @ x, b, rtol=0, atol=1e-10)
        s, f = step.copy(), f_new
    u = rng.normal(size=n)  # H f_new = -s + u with u orthogonal to s: s^T H y = s . u = 0, a singular update
    u -= (u @ s) / (s @ s) * s
    before = S.copy(), Z.copy()
    assert not push_step_update(lu, piv, S, Z, k, s, A @ (u - s), step)
    assert np.array_equal(S, before[0]) and np.array_equal(Z, before[1])


def test_a_warm_estimate_reports_the_state_it_returns(robot):
    """The warm path hands its last evaluation to the estimate instead of evaluating again: the
    readings, tip and residual of the equilibrium are those of a fresh evaluation at its state."""
    from ctr_fmu.statics.solve import static_model

    F = np.array([0.2, -0.1, 0.3])
    eq0 = ctr_fmu.forward(robot, Q_B, F, frame="spatial")
    first = ctr_fmu.estimate(robot, Q_B, eq0.tau_b, frame="spatial")
    moved = Q_B + np.array([1e-3, 0.0, 0.01, 0.0])
    est = ctr_fmu.estimate(robot, moved, ctr_fmu.forward(robot, moved, F, frame="spatial", guess=eq0).tau_b,
                           frame="spatial", guess=first)
    assert est.converged and est.iterations >= 1
    ev = static_model(robot, "spatial", "energy", None).evaluate(est.equilibrium.q, est.tip_force)
    eq = est.equilibrium
    assert np.array_equal(eq.tau_b, [-ev.R[0], -ev.R[1], ev.R[2], ev.R[3]])
    assert np.array_equal(eq.tip_position, ev.g_tip[:3, 3]) and np.array_equal(eq.frames, ev.frames)
    assert eq.residual_norm == np.linalg.norm(ev.R[4:]) / robot.stiffness_scale and eq.energy == ev.energy


def test_the_readings_target_makes_the_misfit_affine():
    """``reading_rows @ R_b - reading_target`` is ``measured`` for both methods, two and three tubes
    (the compiled warm loops use the affine form)."""
    from ctr_fmu.estimation.readings import measured, reading_rows, reading_std, reading_target

    rng = np.random.default_rng(8)
    for n in (2, 3):
        sigma = reading_std(1e-3, 0.01, n) * rng.uniform(0.5, 2.0, 2 * n)
        tau_b, R_b = rng.normal(size=2 * n), rng.normal(size=2 * n)
        for method in ("lm", "summed"):
            affine = reading_rows(method, sigma) @ R_b - reading_target(method, tau_b, sigma)
            assert np.allclose(affine, measured(method, tau_b, sigma)(R_b), rtol=1e-13, atol=1e-13)


def test_summed_tracking_runs_compiled_broyden_steps_to_the_exact_solution():
    """The two-tube ``summed`` tracker's warm start takes the compiled Broyden steps
    (``_kernels.warm.broyden_square`` with the summed rows): along the real-time trajectory with
    noisy readings most steps need no exact Jacobian, and each estimate solves the square summed
    system: the same force as a cold-started Newton solve with exact Jacobians (``newton.solve``
    from the previous estimate, no Jacobian given) within 1e-9 N."""
    from ctr_fmu._kernels.residual import StaticModel
    from ctr_fmu.estimation.readings import reading_std
    from ctr_fmu.estimation.summed import solve_summed
    from ctr_fmu.model.shipped import shipped_models
    from ctr_fmu.statics.solve import TOL, static_model
    from ctr_fmu.validation.realtime import tracker_trajectory

    robot = ctr_fmu.load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=3)
    sigma = reading_std(1e-3, 0.01, 2)
    rng = np.random.default_rng(5)
    path = [(q_b, eq.tau_b + rng.normal(size=4) * sigma, eq) for q_b, _, eq in tracker_trajectory(robot, 10)]
    model = static_model(robot, "spatial", "energy", None)
    tracker = ctr_fmu.EstimatorTracker(robot, method="summed", frame="spatial", reading_std=sigma, initial=path[0][2])
    calls, exact, refreshed = [], StaticModel.jacobian, 0
    previous = tracker.step(*path[0][:2])
    for q_b, tau_b, _ in path[1:]:
        calls.clear()
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(StaticModel, "jacobian", lambda self, *a, **k: calls.append(1) or exact(self, *a, **k))
            est = tracker.step(q_b, tau_b)
        refreshed += len(calls)
        ref = solve_summed(model, q_b, previous.equilibrium.q_s, previous.tip_force, None, tau_b, sigma, TOL, 50, 30.0)
        assert est.converged and ref.converged and np.abs(est.tip_force - ref.tip_force).max() < 1e-9
        previous = est
    assert refreshed < (len(path) - 1) // 2
