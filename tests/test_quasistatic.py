"""Quasi-static path following: snaps against the classical bifurcation threshold and the Cosserat
reference, feasibility stops and honest solver failures."""

import numpy as np
import pytest
from conftest import TABLE2_Q_B
from ctr_fmu_reference import cosserat
from scipy.optimize import brentq

import ctr_fmu
from ctr_fmu.statics.follow import follow
from ctr_fmu.statics.stiffness import stiffness


def _rotation(a_end, num, q_b=TABLE2_Q_B):
    return np.array([[q_b[0], q_b[1], 0.0, a] for a in np.linspace(0.0, a_end, num)])


def constant_curvature_robot(kappa, order=1):
    """Table I tubes with the same constant precurvature ``kappa`` (1/m) along both tubes."""
    def tube(name, L, ri, ro):
        return ctr_fmu.Tube(name, L, ri, ro, 58e9, 21.5e9, 6450.0, ctr_fmu.Precurvature((kappa,)))
    return ctr_fmu.Robot(tubes=(tube("outer", 0.2, 1.005e-3, 1.195e-3), tube("inner", 0.3, 0.0, 0.8e-3)),
                         discretisation=ctr_fmu.Discretisation(basis_order=(order,) * 4, nominal_d=(0.04, 0.08)))


def classical_critical_curvature(robot, D1, D2):
    """Torsion-only two-tube model (Dupont et al. 2010, Webster et al.): in the exposed overlap of
    length L the relative twist obeys psi'' = c sin(psi), c = kappa^2 EI1 EI2/(EI1 + EI2)
    (1/GJ1 + 1/GJ2); psi'(L) = 0 at the free end, and the straight guide parts give the Robin
    condition psi(0) = alpha + L_eff psi'(0), L_eff = (D1/GJ1 + D2/GJ2)/(1/GJ1 + 1/GJ2). The
    planar state alpha = pi loses stability (snapping appears) at (L_eff/L) x tan(x) = 1, x = sqrt(c) L."""
    EI1, EI2 = robot.outer.bending_stiffness, robot.inner.bending_stiffness
    GJ1, GJ2 = robot.outer.torsional_stiffness, robot.inner.torsional_stiffness
    L = robot.outer.length - D1
    L_eff = (D1 / GJ1 + D2 / GJ2) / (1 / GJ1 + 1 / GJ2)
    x = brentq(lambda x: L_eff / L * x * np.tan(x) - 1.0, 1e-9, np.pi / 2 - 1e-12)
    return x / L / np.sqrt(EI1 * EI2 / (EI1 + EI2) * (1 / GJ1 + 1 / GJ2))


def test_rotation_of_the_table1_robot_snaps_at_a_fold_that_cosserat_confirms(robot):
    r = robot.with_discretisation(basis_order=3, steps=(4, 6, 32, 16))
    path = _rotation(2 * np.pi, 33)
    res = follow(r, path)
    assert res.reason == "snap" and not res.completed and "fold" in res.message
    good = res.last_good
    assert good.converged and np.all(res.converged) and len(res.equilibria) == res.stopped_at
    a_fold = np.interp(res.fold_parameter, np.arange(33), path[:, 3])
    assert 3.3 < good.q_b[3] <= a_fold < good.q_b[3] + 2e-3  # the fold lies just past pi, not at 2.4-2.8
    assert stiffness(good).singular_ratio < 0.05 < stiffness(res.equilibria[-1]).singular_ratio
    after = res.after_snap  # the robot snaps to the mirror branch: twist and tip z change sign
    assert after.converged and stiffness(after).stable and after.tau_b[3] < 0 < good.tau_b[3]
    assert after.tip_position[2] < 0 < good.tip_position[2]
    # Cosserat shooting from the GVS guide torsion (unloaded: n(0) = m(0) = 0, m_1x(0) = -tau_a2)
    def shoot(a2):
        cfg, loads = cosserat._prepare(r, [0.04, 0.08, 0.0, a2], [0, 0, 0], "local", None, 1e-11)
        x = np.zeros(cosserat.N_UNKNOWNS)
        x[6] = -good.tau_b[3] / cfg.l
        return cosserat._equilibrium(cfg, loads, 1e-11, x, ramp=False)
    ref = shoot(good.q_b[3])
    assert ref.converged and np.linalg.norm(ref.tip_position - good.tip_position) < 5e-6
    assert ref.base_torsion[1] == pytest.approx(-good.tau_b[3], abs=1e-5)
    before = ctr_fmu.forward(r, good.q_b - [0, 0, 0, 0.01], [0, 0, 0], guess=good)
    assert np.linalg.norm(shoot(good.q_b[3] - 0.01).tip_position - before.tip_position) < 5e-6
    past = shoot(a_fold + 0.01)  # past the fold Cosserat has no nearby equilibrium either
    assert not past.converged or np.linalg.norm(past.tip_position - good.tip_position) > 0.01


@pytest.mark.parametrize("factor, snaps", [(0.93, False), (1.07, True)])
def test_snapping_appears_at_the_classical_threshold(factor, snaps):
    """Full rotations of two constant-curvature tubes snap only above the classical threshold."""
    kappa = factor * classical_critical_curvature(constant_curvature_robot(1.0), 0.04, 0.08)
    res = follow(constant_curvature_robot(kappa), _rotation(2 * np.pi, 41))
    assert res.reason == ("snap" if snaps else "completed")
    if not snaps:  # the relative twist passes pi smoothly and the branch stays stable
        assert all(st.stable for st in res.stiffness) and np.all(res.residual_norms < 1e-10)


def test_path_stops_before_leaving_the_feasible_set(robot):
    path = np.array([[0.01, 0.05, 0.0, 0.3], [-0.01, 0.03, 0.0, 0.3]])  # tube 1's base crosses the orifice
    res = follow(robot, path)
    assert res.reason == "infeasible" and res.stopped_at == 1 and res.error.field.endswith("(D1)")
    assert "1e-06" in res.error.valid and "D1" in res.message
    D1 = res.last_good.q_b[0]
    assert res.last_good.converged and 1e-6 <= D1 < 1e-6 + 4 * 0.02 / 1024  # within a few min_substep


def test_min_section_names_the_section(robot):
    path = np.array([[0.04, 0.08, 0.0, 0.0], [0.04, 0.041, 0.0, 0.0]])
    res = follow(robot, path, [0.2, 0.1, 0.0], min_section=0.005)
    assert res.reason == "infeasible" and "S1" in res.error.field and "0.005" in res.error.valid
    assert res.last_good.q_b[1] - res.last_good.q_b[0] >= 0.005


def test_path_with_loads_follows_forward_solutions(robot):
    path = np.array([[0.04, 0.08, 0.0, 0.0], [0.03, 0.09, 0.4, -0.6], [0.05, 0.07, 1.0, 0.2]])
    forces = np.array([[0.0, 0.0, 0.0], [0.5, -0.5, 0.3], [1.0, 0.5, -0.5]])
    res = follow(robot, path, forces, frame="spatial")
    assert res.completed and res.reason == "completed" and res.stopped_at is None
    for q_b, F, eq in zip(path, forces, res.equilibria):
        ref = ctr_fmu.forward(robot, q_b, F, frame="spatial")
        assert np.allclose(eq.tip_position, ref.tip_position, atol=1e-10) and np.allclose(eq.tip_force, F)


def test_solver_failure_is_reported_with_its_residual(robot):
    res = follow(robot, _rotation(0.5, 3), max_iter=0)
    assert res.reason == "solver failure" and "residual" in res.message and res.last_good.converged
    assert res.stopped_at == 1 and res.last_good_parameter == 0.0


def test_max_time_bounds_the_whole_path_not_each_solve(robot, monkeypatch):
    """``track``'s ``max_time`` is a deadline for the whole call: no substep starts after it (it
    used to be each Newton solve's budget, and the compiled warm solves never look at the clock,
    so a path given 1 us ran to its end, and forward's rotation from the alignment, handed the
    last microseconds of a 1 ms budget, took a second)."""
    from ctr_fmu.statics import quasistatic
    from ctr_fmu.statics.solve import static_model

    path = _rotation(1.0, 6)
    start = ctr_fmu.forward(robot, path[0], np.zeros(3))
    model = static_model(robot, "local", "energy", None)
    solves = []
    solve_shape = quasistatic.solve_shape
    monkeypatch.setattr(quasistatic, "solve_shape", lambda *a, **k: solves.append(k["max_time"]) or solve_shape(*a, **k))
    full = quasistatic.track(model, path, np.zeros((6, 3)), start)
    assert full.completed and len(solves) >= 5 and max(solves) <= 30.0
    solves.clear()
    res = quasistatic.track(model, path, np.zeros((6, 3)), start, max_time=1e-6, time_limit=0.5)
    assert not res.completed and res.reason == "solver failure" and solves == []
    assert "time limit of 0.5 s reached at path parameter 0 " in res.message and res.stopped_at == 1


def test_malformed_path_is_rejected(robot):
    with pytest.raises(ctr_fmu.InvalidInputError, match="q_b_path"):
        follow(robot, [0.04, 0.08, 0.0, 0.0])
    with pytest.raises(ctr_fmu.InvalidInputError, match="tip_force"):
        follow(robot, _rotation(1.0, 3), np.zeros((2, 3)))


def test_growing_follower_load_snaps_where_the_forward_ramp_stalls(robot):
    """A path in the load alone: the fold is the limit point of forward()'s load ramp."""
    F = np.array([4.0, -5.0, 5.0])
    res = follow(robot, [TABLE2_Q_B] * 11, np.outer(np.linspace(0.0, 1.0, 11), F))
    ramp = ctr_fmu.forward(robot, TABLE2_Q_B, F)
    assert res.reason == "snap" and res.stopped_at == 8 and not ramp.converged
    assert res.fold_parameter / 10 == pytest.approx(ramp.load_factor, abs=2e-3)
    assert np.allclose(res.last_good.tip_force, res.last_good_parameter / 10 * F)
    after = res.after_snap  # a distant equilibrium under the same load: the tip jumps
    assert after.converged and np.linalg.norm(after.tip_position - res.last_good.tip_position) > 0.05
    assert np.allclose(after.tip_force, res.last_good.tip_force, atol=0.01)
