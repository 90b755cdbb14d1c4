"""The stiffness sums of a section's grid (``_kernels.elastic_tangent.add_grid_stiffness``) and the warm
starts that carry a Jacobian to new insertions with them (docs/model.md §6.7)."""

from dataclasses import replace

import numpy as np
import pytest
from test_analytic_jacobian import random_q, random_robot
from test_ntube_gvs import nested_robot
from test_ntube_gvs import random_q as random_ntube_q
from test_ntube_gvs import random_robot as random_ntube_robot

import ctr_fmu
from ctr_fmu._kernels.elastic_tangent import G_SIZE, add_grid_stiffness
from ctr_fmu._kernels.layout import M_MAX
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu.validation.realtime import START_FORCE_N, START_Q_B


def straight(robot):
    """``robot`` with straight tubes: no precurvature."""
    return replace(robot, tubes=tuple(replace(t, precurvature=ctr_fmu.Precurvature()) for t in robot.tubes))


def grid_stiffness(model, q_b):
    """The sums L at ``q_b``'s grid, on the shape block."""
    n = model.nq - model.n_act
    out = np.zeros((n, n))
    add_grid_stiffness(np.asarray(q_b, dtype=float), np.zeros(0), model.arrays.ip, model.arrays.fp, 1.0, out, 0,
                       model.n_act, np.zeros((4, M_MAX)), np.zeros((4, M_MAX)), np.zeros(G_SIZE))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_grid_stiffness_is_the_shape_jacobian_of_a_straight_unloaded_robot(robot, seed):
    """Without precurvature, strains and loads, every other term of dR_s/dq_s vanishes (the moments,
    the torsional coupling and the wrenches are zero), so the complex-step oracle's shape block is L:
    random orders 1..6, both bases, random grids and insertions, two to five tubes."""
    rng = np.random.default_rng(300 + seed)
    if seed < 3:
        r = straight(random_robot(robot, rng))
        model = StaticModel(r, "local", ("energy", "projection")[seed % 2])
        q = random_q(r, model.nq, rng)
    else:
        r = straight(random_ntube_robot(nested_robot(seed - 1), rng))
        model = StaticModel(r, "spatial", ("energy", "projection")[seed % 2])
        q = random_ntube_q(r, model.nq, rng)
    q[model.n_act:] = 0.0
    oracle = model.jacobian(q, np.zeros(3), model.shape_cols, method="complex_step")[model.n_act:]
    L = grid_stiffness(model, q[:model.n_act])
    assert np.abs(L - oracle).max() <= 1e-9 * np.abs(oracle).max()
    assert np.allclose(L, L.T, rtol=0.0, atol=1e-12 * np.abs(L).max())


def test_moved_grid_jacobian_places_the_change_and_keeps_a_jacobian_whose_grid_did_not_move(robot):
    model = StaticModel(robot.with_discretisation(basis_order=3), "spatial")
    n, nb = model.nq - model.n_act, model.n_act
    q_b = np.array([0.04, 0.08, 0.3, -0.2])
    moved = q_b + np.array([1e-3, 0.0, 0.0, 0.0])
    change = grid_stiffness(model, moved) - grid_stiffness(model, q_b)
    assert np.abs(change).max() > 0.0
    J = np.random.default_rng(5).normal(size=(model.nq, n)) * np.abs(change).max()
    assert model.moved_grid_jacobian(J, q_b, q_b + np.array([0.0, 0.0, 0.1, 0.2]), nb) is J  # rotations only
    out = model.moved_grid_jacobian(J, q_b, moved, nb, 0.5)
    assert np.array_equal(out[:nb], J[:nb])  # the base rows are left as they are
    assert np.allclose(out[nb:] - J[nb:], 0.5 * change, rtol=0.0, atol=1e-12 * np.abs(change).max())


def test_a_warm_forward_after_a_move_of_the_grid_takes_fewer_iterations_with_the_moved_jacobian(robot, monkeypatch):
    """The warm forward of the bench after steps of D1 of 0.5 to 2 mm: the same equilibrium, in fewer
    Broyden iterations than from the carried Jacobian alone (docs/model.md §6.7)."""
    r = robot.with_discretisation(basis_order=3)
    eq = ctr_fmu.forward(r, START_Q_B, START_FORCE_N, frame="spatial")
    for step in (0.5e-3, 1e-3, 2e-3):
        moved = START_Q_B + np.array([step, 0.0, 0.0, 0.0])
        with_change = ctr_fmu.forward(r, moved, START_FORCE_N, frame="spatial", guess=eq)
        with monkeypatch.context() as m:
            m.setattr(StaticModel, "moved_grid_jacobian", lambda self, J, *args: J)
            without = ctr_fmu.forward(r, moved, START_FORCE_N, frame="spatial", guess=eq)
        assert with_change.converged and without.converged
        assert with_change.iterations < without.iterations, step
        assert np.allclose(with_change.q_s, without.q_s, rtol=0.0, atol=1e-8 * np.abs(without.q_s).max())


def test_a_quasistatic_path_takes_fewer_iterations_with_the_moved_jacobian(robot, monkeypatch):
    """``follow`` over 10 mm of insertion in 1 mm points at order 3 under the bench's force: each
    substep starts from the previous point's exact Jacobian moved to its insertions, and the path
    reaches the same equilibria in fewer Broyden iterations than from the unmoved Jacobian."""
    r = robot.with_discretisation(basis_order=3)
    path = np.column_stack([np.linspace(0.040, 0.050, 11), np.linspace(0.080, 0.090, 11), np.zeros(11), np.zeros(11)])

    def iterations_and_end():
        res = ctr_fmu.follow(r, path, START_FORCE_N, frame="spatial")
        assert res.completed, res.message
        return sum(e.iterations for e in res.equilibria[1:]), res.equilibria[-1].q_s

    with_change, end = iterations_and_end()
    with monkeypatch.context() as m:
        m.setattr(StaticModel, "moved_grid_jacobian", lambda self, J, *args: J)
        without, end_without = iterations_and_end()
    assert with_change < without
    assert np.allclose(end, end_without, rtol=0.0, atol=1e-7 * np.abs(end_without).max())
