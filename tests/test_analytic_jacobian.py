"""The analytic residual Jacobian (ctr_fmu._kernels.tangent) against the complex-step oracle on random robots
of two, three and four tubes."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import MODELS
from test_ntube_gvs import four_tube, nested_robot
from test_ntube_gvs import random_q as random_ntube_q
from test_ntube_gvs import random_robot as random_ntube_robot

import ctr_fmu
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu._kernels.tangent import residual_jacobian
from ctr_fmu.errors import InvalidInputError
from ctr_fmu.model.grid import minimum_steps
from ctr_fmu.model.robot import Precurvature

TOL = 1e-9  # max abs difference / max abs entry


def random_robot(base, rng):
    """Table I tubes with random precurvature polynomials (straight proximal parts, bending planes),
    random basis orders 1..6 per section, a random basis family and random grids."""
    tubes = []
    for tube, kmax in zip(base.tubes, (60.0, 90.0)):
        n = int(rng.integers(1, 5))
        coef = rng.uniform(-1.0, 1.0, n) * kmax / 4.0 / np.array([0.3**i for i in range(n)])
        pc = Precurvature(coefficients=tuple(coef), straight_length=float(rng.uniform(0.0, 0.3 * tube.length)),
                          plane_angle=float(rng.uniform(-np.pi, np.pi)))
        tubes.append(replace(tube, precurvature=pc))
    robot = replace(base, tubes=tuple(tubes))
    orders = tuple(int(o) for o in rng.integers(1, 7, 4))
    steps = (int(rng.integers(1, 6)), int(rng.integers(1, 8)), int(rng.integers(3, 28)), int(rng.integers(2, 18)))
    return robot.with_discretisation(basis_order=orders, basis=str(rng.choice(["monomial", "legendre"])),
                                     steps=tuple(max(s, minimum_steps(k)) for s, k in zip(steps, orders)))


def random_q(robot, nq, rng):
    """A random feasible base (0 < D1 < L1, D1 < D2, L2 - D2 > L1 - D1) and random shape coordinates."""
    L1, L2 = robot.outer.length, robot.inner.length
    D1 = rng.uniform(0.05, 0.75) * L1
    D2 = D1 + rng.uniform(0.05, 0.95) * (L2 - L1)
    q = np.zeros(nq)
    q[:4] = [D1, D2, rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)]
    q[4:] = rng.normal(size=nq - 4) * 3.0
    return q


@pytest.mark.parametrize("seed", range(8))
def test_analytic_jacobian_matches_complex_step(robot, seed):
    rng = np.random.default_rng(100 + seed)
    r = random_robot(robot, rng)
    force = rng.normal(size=3)
    for frame in ("local", "spatial"):
        for variant in ("energy", "projection"):
            for gravity in (None, rng.normal(size=3) * 9.81):
                m = StaticModel(r, frame, variant, gravity=gravity)
                q = random_q(r, m.nq, rng)
                oracle = m.jacobian(q, force, method="complex_step")
                exact = m.jacobian(q, force)
                err = np.abs(exact - oracle).max() / np.abs(oracle).max()
                assert err < TOL, (r.discretisation, frame, variant, gravity is not None, err)


@pytest.mark.parametrize("n_tubes,seed", [(3, 0), (3, 1), (4, 0)])
def test_analytic_jacobian_matches_complex_step_for_n_tubes(n_tubes, seed):
    """Random precurvatures, orders 1..6 per section, both bases, random grids (tests/test_ntube_gvs.py)."""
    three = ctr_fmu.load_robot(MODELS / "three-tube.toml")
    rng = np.random.default_rng(200 + 10 * n_tubes + seed)
    r = random_ntube_robot(three if n_tubes == 3 else four_tube(three), rng)
    force = rng.normal(size=3)
    for frame in ("local", "spatial"):
        for variant in ("energy", "projection"):
            for gravity in (None, rng.normal(size=3) * 9.81):
                m = StaticModel(r, frame, variant, gravity=gravity)
                q = random_ntube_q(r, m.nq, rng)
                oracle = m.jacobian(q, force, method="complex_step")
                err = np.abs(m.jacobian(q, force) - oracle).max() / np.abs(oracle).max()
                assert err < TOL, (r.discretisation, frame, variant, gravity is not None, err)


def test_columns_load_scale_and_method(robot):
    m = StaticModel(robot.with_discretisation(basis_order=3), "spatial", "energy", gravity=[0.0, -9.81, 0.0])
    rng = np.random.default_rng(7)
    q = random_q(m.robot, m.nq, rng)
    F = np.array([0.3, -0.2, 0.5])
    cols = [0, 1, 5, m.nq - 1]
    full = m.jacobian(q, F, load_scale=0.4)
    assert np.array_equal(m.jacobian(q, F, cols, load_scale=0.4), full[:, cols])
    oracle = m.jacobian(q, F, cols, load_scale=0.4, method="complex_step")
    assert np.abs(full[:, cols] - oracle).max() < TOL * np.abs(oracle).max()
    # the Jacobian leaves the residual's buffers consistent: a residual after it is unchanged
    R = m.residual(q, F)
    m.jacobian(q + 0.01, F)
    assert np.array_equal(m.residual(q, F), R)
    with pytest.raises(InvalidInputError):
        m.jacobian(q, F, method="finite_differences")
    # at full load the caller's force goes to the kernel as it is (an integer array is converted)
    m0 = StaticModel(m.robot, "spatial", "energy")
    assert np.array_equal(m0.jacobian(q, F), m0.jacobian(q, 2.0 * F, load_scale=0.5))
    assert np.array_equal(m0.jacobian(q, np.array([1, 0, -2])), m0.jacobian(q, np.array([1.0, 0.0, -2.0])))
    assert np.array_equal(m0.residual(q, np.array([1, 0, -2])), m0.residual(q, np.array([2.0, 0.0, -4.0]), 0.5))


def test_an_overflowing_analytic_jacobian_falls_back_to_the_complex_step(robot):
    """Far outside the model's range (a diverging iterate) the analytic pass overflows; the kernel says
    so and ``jacobian`` returns the complex step's columns, which stay finite longer."""
    m = StaticModel(robot.with_discretisation(basis_order=1), "local", "energy")
    q = random_q(m.robot, m.nq, np.random.default_rng(3))
    F = np.array([0.3, -0.2, 0.5])
    a = m.arrays
    assert residual_jacobian(q, F, m.spatial, m.gravity, m.variant_energy, a.ip, a.fp, m._frames, m._traj, m._jac,
                             *m._jac_ws)
    q[m.n_act:] = 1e160  # strains of 1e160 1/m: their squares overflow
    assert not residual_jacobian(q, F, m.spatial, m.gravity, m.variant_energy, a.ip, a.fp, m._frames, m._traj,
                                 m._jac, *m._jac_ws)
    assert not np.isfinite(m._jac).all()
    assert np.array_equal(m.jacobian(q, F), m.jacobian(q, F, method="complex_step"), equal_nan=True)


def test_the_size_limits_fit_the_kernels_workspaces(robot):
    """The largest basis order and the longest precurvature polynomial the description accepts
    (model.robot, the one place the kernels size their workspaces from) give a finite residual and
    an exact Jacobian: numba does not bounds-check, so a workspace one column short would not say so."""
    from ctr_fmu.model.robot import MAX_BASIS_ORDER, MAX_PRECURVATURE_TERMS

    rng = np.random.default_rng(3)
    coef = tuple(rng.uniform(-1.0, 1.0, MAX_PRECURVATURE_TERMS) * 5.0 / 0.3 ** np.arange(MAX_PRECURVATURE_TERMS))
    tubes = tuple(replace(t, precurvature=Precurvature(coefficients=coef)) for t in robot.tubes)
    r = replace(robot, tubes=tubes).with_discretisation(basis_order=MAX_BASIS_ORDER)
    m = StaticModel(r, "spatial", "energy", gravity=[0.0, 0.0, -9.81])
    q = random_q(r, m.nq, rng)
    F = np.array([0.2, -0.1, 0.3])
    assert np.isfinite(m.residual(q, F)).all()
    oracle = m.jacobian(q, F, method="complex_step")
    assert np.abs(m.jacobian(q, F) - oracle).max() < TOL * np.abs(oracle).max()


def test_the_tube_limit_fits_the_kernels_workspaces():
    """``MAX_TUBES`` tubes at the largest basis order (on the coarsest grid it allows): the section,
    block and angle tables and every local workspace sized from MAX_TUBES hold them."""
    from ctr_fmu.model.robot import MAX_BASIS_ORDER, MAX_TUBES

    robot = nested_robot(MAX_TUBES).with_discretisation(basis_order=MAX_BASIS_ORDER, steps=minimum_steps(MAX_BASIS_ORDER))
    m = StaticModel(robot, "local", "energy", gravity=[0.0, -9.81, 0.0])
    q = random_ntube_q(robot, m.nq, np.random.default_rng(5))
    F = np.array([0.1, 0.2, -0.1])
    assert np.isfinite(m.residual(q, F)).all()
    oracle = m.jacobian(q, F, method="complex_step")
    assert np.abs(m.jacobian(q, F) - oracle).max() < TOL * np.abs(oracle).max()
