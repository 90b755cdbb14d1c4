"""Inverse kinematics (seed eq. 17): reach a tip position under a known tip force."""

import numpy as np
import pytest
from conftest import TABLE2_Q_B

import ctr_fmu
from ctr_fmu.statics.inverse import tip_position_jacobian


@pytest.mark.parametrize("q_b, force", [([0.05, 0.09, 0.4, -0.2], [0, 0, 0]), ([0.03, 0.12, 1.0, 0.5], [0.2, -0.3, 0.1])])
def test_reaches_a_reachable_target_and_satisfies_equilibrium(robot, q_b, force):
    target = ctr_fmu.forward(robot, q_b, force).tip_position
    ik = ctr_fmu.inverse_kinematics(robot, target, force)
    assert ik.converged, ik.message
    assert np.linalg.norm(ik.tip_position - target) < 1e-9
    # an independent forward solve at the returned base kinematics lands on the target
    check = ctr_fmu.forward(robot, ik.q_b, force)
    assert np.linalg.norm(check.tip_position - target) < 1e-8


def test_minimum_norm_motion_from_the_current_configuration(robot):
    start = ctr_fmu.forward(robot, TABLE2_Q_B, [0, 0, 0])
    target = start.tip_position + np.array([0.0, 0.0, 2e-3])
    ik = ctr_fmu.inverse_kinematics(robot, target, guess=start)
    assert ik.converged
    assert np.abs(ik.q_b - start.q_b).max() < 0.05  # a small motion, not a jump to another branch


def test_unreachable_target_is_reported_with_the_closest_point(robot):
    ik = ctr_fmu.inverse_kinematics(robot, [0.5, 0.0, 0.0])
    assert not ik.converged and "unreachable" in ik.message
    assert np.linalg.norm(ik.tip_position - [0.5, 0, 0]) > 0.1


def test_tip_position_jacobian_against_finite_differences(robot):
    q_b = np.array([0.045, 0.095, 0.3, -0.4])
    F = np.array([0.3, 0.2, -0.2])
    eq = ctr_fmu.forward(robot, q_b, F)
    J = tip_position_jacobian(eq)
    h = 1e-5
    fd = np.zeros((3, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        fd[:, j] = (ctr_fmu.forward(robot, q_b + e, F, guess=eq, tol=1e-14).tip_position
                    - ctr_fmu.forward(robot, q_b - e, F, guess=eq, tol=1e-14).tip_position) / (2 * h)
    assert np.allclose(J, fd, atol=1e-7)


def test_holding_the_relative_rotation_reaches_the_target_with_the_tubes_turning_together(robot):
    """hold_relative_rotations: a2 - a1 stays at the guess's value exactly, the target is still
    reached (N + 1 = 3 inputs for 3 coordinates), and the free solve moves the relative rotation."""
    start = ctr_fmu.forward(robot, [0.04, 0.08, 0.0, 1.2], [0, 0, 0])
    target = ctr_fmu.forward(robot, [0.03, 0.09, 0.4, 1.6], [0, 0, 0]).tip_position  # a2 - a1 = 1.2 there too
    held = ctr_fmu.inverse_kinematics(robot, target, guess=start, hold_relative_rotations=True)
    assert held.converged, held.message
    assert abs((held.q_b[3] - held.q_b[2]) - 1.2) < 1e-12
    assert np.linalg.norm(held.tip_position - target) < 1e-9
    free = ctr_fmu.inverse_kinematics(robot, target, guess=start)
    assert free.converged and abs((free.q_b[3] - free.q_b[2]) - 1.2) > 1e-3


def test_feasibility_bounds_pair_each_section_with_its_own_row(robot):
    """The bound rows are d(section length)/d q_b in section_lengths' order (a row paired with
    another section's length let the insertion D1 run into its margin and stop the motion)."""
    from ctr_fmu.model.robot import section_lengths
    from ctr_fmu.statics.inverse import section_length_rows

    rows = section_length_rows(robot)
    q_b, dq = np.array([0.04, 0.08, 0.1, 0.2]), np.array([1e-3, -2e-3, 0.3, 0.1])
    assert np.allclose(section_lengths(robot, q_b + dq) - section_lengths(robot, q_b), rows @ dq, atol=1e-15)
    # a target that needs D1 below its 2 mm margin: the tip gets there sliding along D1 = 2 mm
    start = ctr_fmu.forward(robot, [0.004, 0.08, 0.0, 0.5], [0, 0, 0])
    target = ctr_fmu.forward(robot, [0.0005, 0.0775, 0.0, 0.5], [0, 0, 0]).tip_position + np.array([0.0, 0.0, 1e-3])
    ik = ctr_fmu.inverse_kinematics(robot, target, guess=start)
    assert section_lengths(robot, ik.q_b).min() >= 2e-3 * (1 - 1e-9)
    assert np.linalg.norm(ik.tip_position - target) < np.linalg.norm(start.tip_position - target)
