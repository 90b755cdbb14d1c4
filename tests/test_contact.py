"""Forward problem with a model-based tip force: the soft sphere of seed eqs. (18-20)."""

import numpy as np
import pytest

import ctr_fmu
from ctr_fmu.contact import forward_in_contact, sphere_force_jacobian
from ctr_fmu.environment import SoftSphere

from conftest import TABLE2_Q_B


@pytest.fixture(scope="module")
def sphere(robot):
    tip = ctr_fmu.forward(robot, TABLE2_Q_B, [0, 0, 0]).tip_position
    direction = np.array([1.0, 0.3, 0.0]) / np.linalg.norm([1.0, 0.3, 0.0])
    # the unloaded tip penetrates 3 mm into a 25 mm sphere
    return SoftSphere(centre=tuple(tip + direction * (0.025 - 0.003)), radius=0.025, coefficients=(25.0, 2500.0, 1e6))


def test_contact_equilibrium_is_consistent(robot, sphere):
    eq = forward_in_contact(robot, TABLE2_Q_B, sphere)
    assert eq.converged and eq.frame == "spatial"
    # the tip force is the sphere's reaction at the equilibrium tip, and the shape is in equilibrium under it
    assert np.allclose(eq.tip_force, sphere.force(eq.tip_position), atol=1e-10)
    check = ctr_fmu.forward(robot, TABLE2_Q_B, eq.tip_force, frame="spatial", guess=eq)
    assert np.allclose(check.tip_position, eq.tip_position, atol=1e-10)
    # pushed back: less penetration than the unloaded tip, but still in contact
    assert 0.0 < sphere.penetration(eq.tip_position) < 0.003


def test_sphere_force_jacobian_against_finite_differences(sphere):
    tip = np.array(sphere.centre) + np.array([0.01, -0.015, 0.008])
    h = 1e-7
    fd = np.stack([(sphere.force(tip + h * e) - sphere.force(tip - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    assert np.allclose(sphere_force_jacobian(sphere, tip), fd, rtol=1e-6, atol=1e-6)


def test_no_contact_gives_the_free_equilibrium(robot):
    far = SoftSphere(centre=(0.0, -0.2, 0.0), radius=0.01, coefficients=(25.0,))
    eq = forward_in_contact(robot, TABLE2_Q_B, far)
    free = ctr_fmu.forward(robot, TABLE2_Q_B, [0, 0, 0])
    assert eq.converged and np.allclose(eq.tip_force, 0) and np.allclose(eq.tip_position, free.tip_position)
