"""Property-based tests over the public API: random valid robots, base kinematics and loads.

Every call either converges with a residual that, re-evaluated independently here, really is
small, or says it did not converge; it never returns an unflagged wrong answer, and never hangs.
"""

import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ctr_fmu
from ctr_fmu.forward import stiffness_scale
from ctr_fmu.residual import StaticModel

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def robots(draw):
    ro1 = draw(st.floats(0.8e-3, 1.5e-3))
    ri1 = ro1 - draw(st.floats(0.1e-3, 0.3e-3))
    ro2 = ri1 - draw(st.floats(0.01e-3, 0.1e-3))
    ri2 = draw(st.floats(0.0, 0.6)) * ro2
    L1 = draw(st.floats(0.1, 0.3))
    L2 = L1 + draw(st.floats(0.05, 0.15))
    E = draw(st.floats(40e9, 80e9))

    def tube(name, L, ri, ro, kmax):
        k0 = draw(st.floats(0.0, kmax))
        k1 = draw(st.floats(-kmax / L, kmax / L))
        straight = draw(st.sampled_from([0.0, 0.3 * L]))
        pc = ctr_fmu.Precurvature(coefficients=(k0, k1), straight_length=straight,
                                  plane_angle=draw(st.floats(-np.pi, np.pi)))
        return ctr_fmu.Tube(name, L, ri, ro, E, E / 2.6, 6450.0, pc)

    return ctr_fmu.Robot(tubes=(tube("outer", L1, ri1, ro1, 12.0), tube("inner", L2, ri2, ro2, 12.0)))


@st.composite
def states(draw):
    robot = draw(robots())
    L1, L2 = robot.outer.length, robot.inner.length
    D1 = draw(st.floats(0.01, 0.5 * L1))
    dD = draw(st.floats(0.005, min(0.05, L2 - L1 - 0.01)))
    q_b = np.array([D1, D1 + dD, draw(st.floats(-np.pi, np.pi)), draw(st.floats(-np.pi, np.pi))])
    force = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    frame = draw(st.sampled_from(["local", "spatial"]))
    return robot, q_b, force, frame


@SETTINGS
@given(states())
def test_forward_converges_truthfully_or_says_it_did_not(state):
    robot, q_b, force, frame = state
    t0 = time.perf_counter()
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame, max_time=20.0)
    assert time.perf_counter() - t0 < 120.0
    R = StaticModel(robot, frame, "energy").residual(eq.q, force)
    true_norm = np.linalg.norm(R[4:]) / stiffness_scale(robot)
    if eq.converged:
        assert true_norm <= 1e-9
        assert np.allclose(eq.tau_b, [-R[0], -R[1], R[2], R[3]], rtol=1e-8, atol=1e-12)
        # tau_a1 + tau_a2 balances the axial moment of the tip force (design note 5.5)
        f_s = force if frame == "spatial" else eq.tip_rotation @ force
        assert abs(eq.tau_b[2] + eq.tau_b[3] + np.cross(eq.tip_position, f_s)[0]) < 1e-9
    else:
        assert eq.message and np.isclose(eq.residual_norm, true_norm, rtol=1e-6, atol=1e-14) or eq.residual_norm > 1e-10


@SETTINGS
@given(states())
def test_estimation_round_trip_or_honest_failure(state):
    robot, q_b, force, frame = state
    eq = ctr_fmu.forward(robot, q_b, force, frame=frame)
    if not eq.converged:
        return
    est = ctr_fmu.estimate(robot, q_b, eq.tau_b, frame=frame, max_time=30.0)
    if est.converged:
        R = StaticModel(robot, frame, "energy").residual(est.equilibrium.q, est.tip_force)
        assert np.linalg.norm(R[4:]) / stiffness_scale(robot) <= 1e-9
        tau = np.array([-R[0], -R[1], R[2], R[3]])
        misfit = (tau - eq.tau_b) / est.reading_std
        assert np.linalg.norm(misfit) <= 6.0  # the readings really are explained
        if est.unique and est.observable:
            assert np.abs(est.tip_force - force).max() < 1e-5 + 10 * est.std.max()
    else:
        assert est.message
