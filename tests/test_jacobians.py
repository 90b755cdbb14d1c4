"""Every Jacobian of the model against central finite differences (docs/model.md §7.1 items 2-4)."""

import numpy as np
import pytest
from conftest import random_state

from ctr_fmu._kernels.elastic import elastic_force
from ctr_fmu._kernels.layout import MAX_TUBES
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu._kernels.se3 import inverse

H = 1e-6
CASES = [
    dict(order=1, basis="monomial"),
    dict(order=3, basis="monomial"),
    dict(order=2, basis="legendre"),
]


def central(f, q, h=H):
    cols = []
    for j in range(q.size):
        e = np.zeros(q.size)
        e[j] = h
        cols.append((f(q + e) - f(q - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def vee(M):
    return np.array([M[2, 1], M[0, 2], M[1, 0], M[0, 3], M[1, 3], M[2, 3]])


@pytest.fixture(params=CASES, ids=lambda c: f"{c['basis']}-{c['order']}")
def model(request, robot):
    r = robot.with_discretisation(basis_order=request.param["order"], basis=request.param["basis"])
    return StaticModel(r, "local", "energy", gravity=[0.3, -9.81, 0.5])


def test_tip_jacobian_all_columns_including_sliding_and_rotation(model):
    """Body Jacobian of the tip material frame, D1, D2, a1, a2 and shape columns (seed eq. 10-11)."""
    q = random_state(model)
    F = np.zeros(3)
    ev = model.evaluate(q, F)
    g_inv = inverse(ev.g_tip)
    fd = np.stack([vee(g_inv @ d) for d in np.moveaxis(central(lambda x: model.evaluate(x, F).g_tip, q), -1, 0)], 1)
    assert np.abs(ev.J_tip - fd).max() < 1e-8 * max(1.0, np.abs(fd).max())


@pytest.mark.parametrize("frame", ["local", "spatial"])
@pytest.mark.parametrize("variant", ["energy", "projection"])
def test_residual_jacobian(model, frame, variant):
    m = StaticModel(model.robot, frame, variant, gravity=model.gravity)
    q = random_state(m, seed=3)
    F = np.array([0.5, 0.3, -0.4])
    exact = m.jacobian(q, F)
    fd = central(lambda x: m.residual(x, F), q)
    assert np.abs(exact - fd).max() < 2e-8 * np.abs(fd).max()


def test_force_jacobian_is_exact_and_linear(model):
    for frame in ("local", "spatial"):
        m = StaticModel(model.robot, frame, "energy")
        q = random_state(m, seed=4)
        F = np.array([0.2, -0.7, 0.4])
        ev = m.evaluate(q, F)
        fd = central(lambda f: m.residual(q, f), F)
        assert np.allclose(m.force_jacobian(ev), fd, atol=1e-8)


def _energy_and_K(model, q, energy_variant):
    K = np.zeros(model.nq)
    E = elastic_force(q, model.arrays.ip, model.arrays.fp, energy_variant, K, np.zeros((4, 10)),
                      np.zeros((4, 10)), np.zeros(model.nq), np.zeros(MAX_TUBES), np.zeros(MAX_TUBES))
    return E, K


def test_energy_variant_is_the_gradient_of_the_discrete_energy(model):
    """Variant "energy": K = dE/dq in every row, the D rows included (moving section boundaries)."""
    q = random_state(model, seed=5)
    _, K = _energy_and_K(model, q, True)
    dE = central(lambda x: np.array([_energy_and_K(model, x, True)[0]]), q)[0]
    assert np.abs(K - dE).max() < 1e-8 * np.abs(K).max()


def test_projection_variant_differs_only_in_the_sliding_rows(model):
    """Variant "projection" (the seed's): q_s and a rows equal dE/dq; D rows lack the interface terms."""
    q = random_state(model, seed=6)
    _, KA = _energy_and_K(model, q, False)
    _, KB = _energy_and_K(model, q, True)
    assert np.allclose(KA[2:], KB[2:], atol=1e-12)
    assert np.abs(KA[:2] - KB[:2]).min() > 1e-3


def _discrete_gravity_potential(model, q):
    """Independent evaluation of the discrete gravitational potential from the node frames."""
    from ctr_fmu._kernels.kinematics import simpson_weight

    robot = model.robot
    ag = model.gravity
    mu1, mu2 = robot.outer.mass_per_length, robot.inner.mass_per_length
    D1, D2 = q[0], q[1]
    L1, L2 = robot.outer.length, robot.inner.length
    N3, N4 = robot.discretisation.steps[2:]
    frames = model.evaluate(q, np.zeros(3)).frames
    V = 0.5 * ag[0] * (mu1 * D1**2 + mu2 * D2**2)  # straight parts in the guide
    h3 = (L1 - D1) / N3
    h4 = (L2 - (L1 + D2 - D1)) / N4
    for n in range(N3 + 1):
        V -= simpson_weight(n, N3) * h3 * (mu1 + mu2) * ag @ frames[n][:3, 3]
    for n in range(N4 + 1):
        V -= simpson_weight(n, N4) * h4 * mu2 * ag @ frames[N3 + 1 + n][:3, 3]
    return V


def test_gravity_force_is_the_gradient_of_the_discrete_potential(model):
    """Distributed loads: Q_gravity = -dV/dq (exercises every grid-node Jacobian)."""
    q = random_state(model, seed=7)
    no_g = StaticModel(model.robot, "local", "energy")
    Qg = no_g.residual(q, np.zeros(3)) - model.residual(q, np.zeros(3))
    dV = central(lambda x: np.array([_discrete_gravity_potential(model, x)]), q)[0]
    assert np.abs(Qg + dV).max() < 1e-8 * np.abs(dV).max()


@pytest.mark.parametrize("frame", ["local", "spatial"])
def test_evaluate_loads_is_evaluate_with_the_force_jacobian(model, frame):
    """The warm estimation's evaluation (residual and dR/dF from three backward sweeps) against
    ``evaluate`` (six sweeps, the tip Jacobian) and ``force_jacobian``, with gravity."""
    m = StaticModel(model.robot, frame, "energy", gravity=model.gravity)
    q = random_state(m, seed=5)
    F = np.array([0.4, -0.3, 0.7])
    ev = m.evaluate(q, F)
    light, B = m.evaluate_loads(q, F)
    assert light.J_tip is None
    assert np.array_equal(light.R, ev.R) and light.energy == ev.energy
    assert np.array_equal(light.frames, ev.frames) and np.array_equal(light.g_tip, ev.g_tip)
    exact = m.force_jacobian(ev)
    assert np.abs(B - exact).max() <= 1e-13 * np.abs(exact).max()
