"""The forward problem against independent facts: closed forms, identities, energy derivatives."""

import numpy as np
import pytest
from conftest import TABLE2_FORCES, TABLE2_Q_B
from scipy.integrate import quad, solve_ivp

import ctr_fmu
from ctr_fmu._kernels.bases import evaluate
from ctr_fmu._kernels.layout import FP_C, FP_S, model_arrays
from ctr_fmu._kernels.residual import StaticModel


@pytest.mark.parametrize("frame", ["local", "spatial"])
@pytest.mark.parametrize("force", TABLE2_FORCES)
def test_table2_loads_converge(robot, force, frame):
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, force, frame=frame)
    assert eq.converged and eq.residual_norm < 1e-10
    # re-evaluate the residual independently of the solver
    R = StaticModel(robot, frame, "energy").residual(eq.q, np.asarray(force, float))
    assert np.abs(R[4:]).max() < 1e-10 * (robot.outer.bending_stiffness + robot.inner.bending_stiffness)
    assert np.allclose(eq.tau_b, [-R[0], -R[1], R[2], R[3]])


@pytest.mark.parametrize("q_b", [[0.04, 0.08, 0.0, 0.0], [0.03, 0.09, 0.6, -0.9], [0.06, 0.07, 2.0, 1.0]])
@pytest.mark.parametrize("force", [[0.0, 0.0, -0.5], [0.5, 0.5, 0.5], [-0.3, 0.8, 0.2]])
def test_actuator_torques_balance_the_axial_moment_of_the_tip_force(robot, q_b, force):
    """tau_a1 + tau_a2 = -(r_tip x f_s) . e_x (docs/model.md §5.5): a common rotation is rigid."""
    eq = ctr_fmu.forward(robot, q_b, force)
    f_s = eq.tip_rotation @ np.asarray(force)
    assert eq.converged
    assert eq.tau_b[2] + eq.tau_b[3] == pytest.approx(-np.cross(eq.tip_position, f_s)[0], abs=1e-12)


def _planar_unloaded(robot, q_b):
    """Independent closed forms of docs/model.md §7.2 (a = 0, coplanar precurvature about local z)."""
    D1, D2 = q_b[:2]
    dD = D2 - D1
    L1, L2 = robot.outer.length, robot.inner.length
    EI1, EI2 = robot.outer.bending_stiffness, robot.inner.bending_stiffness
    k1 = lambda X: float(robot.outer.precurvature.magnitude(X))
    k2 = lambda X: float(robot.inner.precurvature.magnitude(X))
    dk2 = lambda X: (k2(X + 1e-6) - k2(X - 1e-6)) / 2e-6
    kb = lambda X1: (EI1 * k1(X1) + EI2 * k2(X1 + dD)) / (EI1 + EI2)
    keff = EI1 * EI2 / (EI1 + EI2)
    f = lambda X1: k1(X1) - k2(X1 + dD)
    I = quad(lambda X1: f(X1) * dk2(X1 + dD), D1, L1, epsabs=1e-14)[0]
    tau_a = -(EI1 * EI2**2 / (EI1 + EI2) ** 2) * I
    tau_b1 = 0.5 * keff * f(D1) ** 2 - keff * I - 0.5 * EI1 * k1(D1) ** 2  # H1: straight parts store energy
    tau_b2 = keff * I - 0.5 * EI2 * k2(D2) ** 2

    def planar(s, y):  # arc length from the orifice
        kappa = kb(D1 + s) if s < L1 - D1 else k2(D2 + s)
        return [np.cos(y[2]), np.sin(y[2]), kappa]

    sol = solve_ivp(planar, (0.0, L2 - D2), [0.0, 0.0, 0.0], rtol=1e-12, atol=1e-14, max_step=1e-3)
    tip = np.array([sol.y[0, -1], sol.y[1, -1], 0.0])
    return tip, (tau_a, -tau_a), (tau_b1, tau_b2)


@pytest.mark.parametrize("q_b", [[0.04, 0.08, 0.0, 0.0], [0.02, 0.11, 0.0, 0.0], [0.1, 0.13, 0.0, 0.0]])
def test_unloaded_planar_closed_forms(robot, q_b):
    """Linear precurvature and linear bases: the unloaded planar solution is exact (docs/model.md §7.2)."""
    tip, tau_proj, tau_energy = _planar_unloaded(robot, q_b)
    eq_b = ctr_fmu.forward(robot, q_b, [0, 0, 0], variant="energy")
    eq_a = ctr_fmu.forward(robot, q_b, [0, 0, 0], variant="projection")
    assert np.allclose(eq_b.tip_position, tip, atol=1e-7)
    assert np.allclose(eq_a.tau_b[:2], tau_proj, atol=1e-9)
    assert np.allclose(eq_b.tau_b[:2], tau_energy, atol=1e-9)
    assert np.allclose(eq_b.tau_b[2:], 0.0, atol=1e-12)


def _total_potential(robot, q_b, f_s, gravity, guess):
    """Pi = E_elastic - f_s . r_tip + V_gravity at the re-solved equilibrium."""
    from test_jacobians import _discrete_gravity_potential

    eq = ctr_fmu.forward(robot, q_b, f_s, frame="spatial", gravity=gravity, guess=guess)
    assert eq.converged
    model = StaticModel(robot, "spatial", "energy", gravity=gravity)
    return eq.energy - f_s @ eq.tip_position + _discrete_gravity_potential(model, eq.q), eq


@pytest.mark.parametrize("order", [1, 3])
def test_base_loads_are_the_derivative_of_the_total_potential(robot, order):
    """Energy consistency (envelope theorem over re-solved equilibria): tau_D = -dPi/dD, tau_a = dPi/da."""
    r = robot.with_discretisation(basis_order=order)
    q_b = np.array([0.035, 0.085, 0.4, -0.3])
    f_s = np.array([0.4, -0.6, 0.3])
    gravity = [0.0, -9.81, 2.0]
    _, eq = _total_potential(r, q_b, f_s, gravity, None)
    h = 1e-6
    grad = []
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        grad.append((_total_potential(r, q_b + e, f_s, gravity, eq)[0]
                     - _total_potential(r, q_b - e, f_s, gravity, eq)[0]) / (2 * h))
    grad = np.array(grad)
    assert np.allclose(eq.tau_b, [-grad[0], -grad[1], grad[2], grad[3]], atol=2e-7, rtol=1e-6)


def test_local_follower_force_equals_its_frozen_spatial_force(robot):
    """A local tip force and the spatial force it equals at equilibrium give the same state."""
    F = np.array([0.5, 0.5, 0.5])
    eq = ctr_fmu.forward(robot, [0.03, 0.09, 0.6, -0.9], F, frame="local")
    eq_s = ctr_fmu.forward(robot, [0.03, 0.09, 0.6, -0.9], eq.tip_rotation @ F, frame="spatial", guess=eq)
    assert np.allclose(eq.tip_position, eq_s.tip_position, atol=1e-12)
    assert np.allclose(eq.tau_b, eq_s.tau_b, atol=1e-10)


@pytest.mark.parametrize("force", [[1.5, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.5, 0.0]])
def test_summed_sliding_rows_projection_variant_eq15(robot, force):
    """Seed eq. (15), planar, variant "projection": tau_D1 + tau_D2 = -(f_x + k(D1+) . M_orifice)."""
    eq = ctr_fmu.forward(robot.with_discretisation(basis_order=3, steps=(4, 6, 48, 24)), TABLE2_Q_B, force,
                         variant="projection")
    f_s = eq.tip_rotation @ np.asarray(force)
    M = np.cross(eq.tip_position, f_s)  # moment about the orifice, orifice frame = spatial (a = 0)
    # backbone bending curvature just outside the orifice, k_z(D1+) = phi(D1) . q13_z
    a = model_arrays(eq.robot)
    order = eq.robot.discretisation.basis_order[2]
    B13 = a.block_names.index("q13")  # tube 1's Kirchhoff block in S3
    phi = evaluate(eq.robot.discretisation.basis, [eq.q_b[0]], a.fp[FP_C + B13], a.fp[FP_S + B13], order)[0][0]
    sl = a.block_slices[B13]
    kz = phi @ eq.q[sl][2 * (order + 1):]
    assert eq.tau_summed[0] == pytest.approx(-(f_s[0] + kz * M[2]), rel=1e-4)


def test_monomial_and_legendre_bases_give_the_same_equilibrium(robot):
    """The solution depends on the span of the bases, not on the family (parametrisation invariance)."""
    q_b, F = [0.03, 0.09, 0.6, -0.9], [0.5, -0.5, 0.5]
    a = ctr_fmu.forward(robot.with_discretisation(basis_order=3), q_b, F)
    b = ctr_fmu.forward(robot.with_discretisation(basis_order=3, basis="legendre"), q_b, F)
    assert np.allclose(a.tip_position, b.tip_position, atol=1e-11)
    assert np.allclose(a.tau_b, b.tau_b, atol=1e-9)


def test_large_force_needs_and_gets_load_ramping(robot):
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [4.0, -5.0, 5.0], frame="spatial")
    assert eq.converged and eq.residual_norm < 1e-10 and eq.iterations > 20


def test_follower_force_past_a_limit_point_is_reported_not_hidden(robot):
    """This 8 N follower load meets a limit point of the equilibrium path at about 75 % of its value."""
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [4.0, -5.0, 5.0], frame="local")
    assert not eq.converged and eq.residual_norm > 1e-10
    assert "limit point" in eq.message


def test_warm_start_after_small_motion(robot):
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [0.5, 0.5, 0.5])
    warm = ctr_fmu.forward(robot, TABLE2_Q_B + [0.001, 0, 0, 0], [0.5, 0.5, 0.5], guess=eq)
    cold = ctr_fmu.forward(robot, TABLE2_Q_B + [0.001, 0, 0, 0], [0.5, 0.5, 0.5])
    assert warm.converged and np.allclose(warm.tip_position, cold.tip_position, atol=1e-10)


def test_backbone_runs_from_tube_base_to_tip(robot):
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [0.5, 0.5, 0.5])
    pts = eq.backbone(80)
    assert pts.shape == (80, 3)
    assert np.allclose(pts[0], [-TABLE2_Q_B[1], 0, 0]) and np.allclose(pts[-1], eq.tip_position, atol=1e-12)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)  # inextensible: chords <= arc length
    assert np.all(seg <= robot.inner.length / 79 + 1e-12) and seg.sum() > 0.999 * robot.inner.length


@pytest.mark.parametrize("step", [np.array([1e-3, 0.0, 0.0, 0.0]), np.array([0.0, -2e-3, 0.3, -0.2])])
def test_compiled_warm_start_takes_the_interpreted_solvers_steps(robot, step):
    """The warm start's compiled Broyden iterations (``_kernels.warm.broyden_shape``) are those of
    ``statics.newton.solve`` with an approximate Jacobian: from the same guess and Jacobian both
    take the same number of steps to the same state (round-off apart), and the compiled loop hands
    back the updated Jacobian; where its first full step is refused it goes on from the exact
    Jacobian, as ``newton.solve`` does."""
    from ctr_fmu.statics import newton
    from ctr_fmu.statics.solve import _broyden_shape, static_model

    q_b, F = np.array([0.04, 0.08, 0.2, -0.3]), np.array([0.2, -0.3, 0.1])
    eq = ctr_fmu.forward(robot, q_b, F, frame="spatial")
    model = static_model(robot, "spatial", "energy", None)
    moved, scale = q_b + step, robot.stiffness_scale
    fast = _broyden_shape(model, moved, F, eq.q_s, eq.shape_jacobian, 1.0, scale, 1e-10, 50)
    ref = newton.solve(lambda x: model.residual(np.concatenate([moved, x]), F)[4:], None, eq.q_s, scale=scale,
                       tol=1e-10, jacobian=eq.shape_jacobian)
    assert fast.converged and ref.converged and ref.jacobian_evaluations == 0
    assert fast.iterations == ref.iterations
    assert np.allclose(fast.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())
    assert np.allclose(fast.jacobian, ref.jacobian, rtol=0, atol=1e-6 * np.abs(ref.jacobian).max())  # Broyden: round-off grows
    bad = -eq.shape_jacobian  # every full step goes uphill: refused at once, then the exact Jacobian there
    refreshed = _broyden_shape(model, moved, F, eq.q_s, bad, 1.0, scale, 1e-10, 50)
    assert refreshed.converged and refreshed.jacobian_evaluations == 1 and fast.jacobian_evaluations == 0
    assert np.allclose(refreshed.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())
