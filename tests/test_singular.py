"""Near-singular equilibria: the last good state of a stalled load ramp, the stiffness indicator
against a fold and a classical bifurcation, and guide sections shrinking to zero length."""

import numpy as np
import pytest
from conftest import TABLE2_Q_B
from scipy.optimize import brentq
from test_quasistatic import classical_critical_curvature, constant_curvature_robot

import ctr_fmu
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu.statics.forward import MIN_RAMP_STEP, unloaded_guess
from ctr_fmu.statics.stiffness import stiffness

FOLLOWER = np.array([4.0, -5.0, 5.0])


def test_stalled_ramp_keeps_its_last_good_state(robot):
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, FOLLOWER, frame="local")
    good = eq.last_good
    assert not eq.converged and good.converged and 0.7 < eq.load_factor == good.load_factor < 0.8
    assert f"{100 * eq.load_factor:.1f} %" in eq.message and "last_good" in eq.message
    assert np.allclose(good.tip_force, eq.load_factor * FOLLOWER, rtol=1e-15)
    R = StaticModel(robot, "local", "energy").residual(good.q, good.tip_force)  # re-evaluated independently
    assert np.linalg.norm(R[4:]) / robot.stiffness_scale < 1e-10
    assert np.allclose(good.tau_b, [-R[0], -R[1], R[2], R[3]])
    again = ctr_fmu.forward(robot, TABLE2_Q_B, good.tip_force, guess=good.q_s)
    assert again.converged and again.load_factor == 1.0 and again.last_good is None
    assert np.allclose(again.tip_position, good.tip_position, atol=1e-12)


def test_stiffness_vanishes_at_the_fold_where_the_ramp_stalls(robot):
    """Near a fold sigma^2 falls linearly in the load factor: its zero is the ramp's limit point."""
    stalled = ctr_fmu.forward(robot, TABLE2_Q_B, FOLLOWER)
    lam_fold = stalled.load_factor
    ratios, eq = [], None
    for lam in (lam_fold - 0.004, lam_fold - 0.002):
        eq = ctr_fmu.forward(robot, TABLE2_Q_B, lam * FOLLOWER, guess=eq)
        st = stiffness(eq)
        assert not st.conservative and st.stable is None
        ratios.append(st.singular_ratio)
    slope = (ratios[1] ** 2 - ratios[0] ** 2) / 0.002
    zero = lam_fold - 0.002 - ratios[1] ** 2 / slope
    assert lam_fold - 1e-4 < zero < lam_fold + 4 * MIN_RAMP_STEP  # the ramp stops short of the fold
    assert stiffness(stalled.last_good).singular_ratio < ratios[1] < ratios[0] < 0.05
    assert stiffness(ctr_fmu.forward(robot, TABLE2_Q_B, [0, 0, 0])).singular_ratio > 0.8


@pytest.mark.parametrize("order, rel", [(1, 2e-3), (3, 1e-6)])
def test_stiffness_ratio_vanishes_at_the_classical_bifurcation(order, rel):
    """Planar symmetric state a2 - a1 = pi of two constant-curvature tubes: stable below the
    classical threshold (torsion-only model, guide lengths as a Robin condition), unstable above."""
    q_b = [0.04, 0.08, 0.0, np.pi]
    k_crit = classical_critical_curvature(constant_curvature_robot(1.0), 0.04, 0.08)

    def ratio(kappa):
        r = constant_curvature_robot(kappa, order)
        eq = ctr_fmu.forward(r, q_b, [0, 0, 0], guess=unloaded_guess(r, np.array(q_b)))  # the planar state
        assert eq.converged and np.allclose(eq.tip_position[2], 0.0, atol=1e-12)
        st = stiffness(eq)
        assert st.conservative and st.stable == (st.stiffness_ratio > 0)
        return st.stiffness_ratio

    assert ratio(0.9 * k_crit) > 0.05 and ratio(1.1 * k_crit) < -0.05
    # a cold solve does not return the unstable planar state: it rotates the bases from alignment
    cold = ctr_fmu.forward(constant_curvature_robot(1.1 * k_crit, order), q_b, [0, 0, 0])
    assert cold.converged and abs(cold.tip_position[2]) > 1e-3 and stiffness(cold).stable
    assert brentq(ratio, 0.9 * k_crit, 1.1 * k_crit, xtol=1e-10) == pytest.approx(k_crit, rel=rel)


def test_stiffness_does_not_depend_on_the_basis_family(robot):
    q_b, F = [0.03, 0.09, 0.6, -0.9], [0.5, -0.5, 0.5]
    a = stiffness(ctr_fmu.forward(robot.with_discretisation(basis_order=2), q_b, F, frame="spatial"))
    b = stiffness(ctr_fmu.forward(robot.with_discretisation(basis_order=2, basis="legendre"), q_b, F, frame="spatial"))
    assert a.conservative and a.stable
    assert a.stiffness_ratio == pytest.approx(b.stiffness_ratio, rel=1e-8)
    assert a.singular_ratio == pytest.approx(b.singular_ratio, rel=1e-8)


@pytest.mark.parametrize("order", [1, 3])
@pytest.mark.parametrize("section", ["S1", "S2"])
def test_guide_section_shrinking_to_the_feasible_bound_is_continuous(robot, section, order):
    """D2 - D1 -> 1 um or D1 -> 1 um: tau_b and the tip tend linearly to their limit; the
    material stiffness' condition number reports the degeneracy, the stiffness ratio does not drop.
    (At order 3 the shape Jacobian's condition number reaches 1e16-1e19 there: Newton's
    minimum-norm fallback step is what converges.)"""
    F = [0.5, 0.5, 0.5]
    r = robot.with_discretisation(basis_order=order)

    def solve(e):
        q_b = [0.04, 0.04 + e, 0.3, -0.4] if section == "S1" else [e, 0.08, 0.3, -0.4]
        eq = ctr_fmu.forward(r, q_b, F)
        assert eq.converged
        return eq

    a, b, c = solve(4e-5), solve(2e-5), solve(3e-6 if order == 3 else 1e-6)
    e_c = c.q_b[1] - c.q_b[0] if section == "S1" else c.q_b[0]
    for f in (lambda e: e.tau_b, lambda e: e.tip_position):
        extrapolated = f(b) + (f(b) - f(a)) * (e_c - 2e-5) / (2e-5 - 4e-5)
        assert np.allclose(f(c), extrapolated, atol=1e-7)
    sa, sc = stiffness(a), stiffness(c)
    # the higher coefficients of a section a few um long no longer change its strain field
    assert sc.degenerate_modes > 0 and sc.degenerate_modes >= sa.degenerate_modes
    if order == 1:
        assert sc.material_condition > 1e3 * sa.material_condition
    assert sc.singular_ratio == pytest.approx(sa.singular_ratio, rel=1e-3)


@pytest.mark.parametrize("a2", [2.5, 3.0, -3.2])
def test_cold_solve_at_large_relative_rotation_is_the_stable_branch_from_alignment(robot, a2):
    """Newton from the torsion-free guess fails (2.3-2.85 rad) or lands on an unstable state
    (2.9-3.35 rad); the cold solve then follows the rotation the shortest way from the aligned bases."""
    q_b = [0.04, 0.08, 0.0, a2]
    cold = ctr_fmu.forward(robot, q_b, [0, 0, 0])
    a_start = 2 * np.pi * round(a2 / (2 * np.pi))  # the nearest alignment (-2 pi for -3.2)
    tracked = ctr_fmu.follow(robot, np.array([[0.04, 0.08, 0.0, a] for a in np.linspace(a_start, a2, 12)]))
    assert cold.converged and tracked.completed and stiffness(cold).stable
    assert np.allclose(cold.tip_position, tracked.equilibria[-1].tip_position, atol=1e-10)
