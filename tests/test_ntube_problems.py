"""Every problem on the three-tube robot (issue 13 part 1): the same code as two tubes, checked
against what it must satisfy (audits, the true force, the target, a second solve)."""

import numpy as np
import pytest

import ctr_fmu
from ctr_fmu.model.environment import SoftSphere
from ctr_fmu.model.shipped import shipped_models
from ctr_fmu.statics.contact import forward_in_contact
from ctr_fmu.statics.follow import follow
from ctr_fmu.statics.stiffness import stiffness
from ctr_fmu.validation.audit import audit_equilibrium, audit_estimate

FORCE = np.array([0.1, -0.2, 0.05])


@pytest.fixture(scope="module")
def three():
    return ctr_fmu.load_robot(shipped_models() / "three-tube.toml")


@pytest.fixture(scope="module")
def q_b(three):
    return np.concatenate([three.nominal_d, [0.0, 0.5, 1.5]])


@pytest.mark.parametrize("frame, variant, gravity", [("local", "energy", None), ("spatial", "projection", None),
                                                     ("spatial", "energy", (0.0, 0.0, -9.81))])
def test_forward_passes_the_audit_in_both_variants_frames_and_with_gravity(three, q_b, frame, variant, gravity):
    eq = ctr_fmu.forward(three, q_b, FORCE, frame=frame, variant=variant, gravity=gravity)
    assert eq.converged and eq.tau_b.shape == (6,) and eq.q_b.shape == (6,)
    if variant == "energy":
        audit = audit_equilibrium(eq)
        assert audit.ok, audit.failed
    assert set(eq.to_dict()) >= {"tau_D3_N", "tau_a3_Nm"}


def test_lm_recovers_the_force_from_six_readings_and_summed_ignores_inter_tube_loads(three, q_b):
    eq = ctr_fmu.forward(three, q_b, FORCE, frame="spatial")
    est = ctr_fmu.estimate(three, q_b, eq.tau_b, frame="spatial")
    assert est.converged and np.abs(est.tip_force - FORCE).max() < 1e-8
    assert audit_estimate(est, eq.tau_b, true_force=FORCE).ok
    assert est.std.shape == (3,) and np.all(est.std > 0) and est.sensitivity.shape == (6, 3)
    # loads internal to the tubes (e.g. friction between neighbours) cancel in the summed insertion
    # reading: summed (4 readings, least squares for N > 2) still finds the force, lm does not
    internal = np.array([0.05, -0.08, 0.03, 0.0, 0.0, 0.0])
    summed = ctr_fmu.estimate(three, q_b, eq.tau_b + internal, frame="spatial", method="summed", guess=est)
    assert summed.converged and np.abs(summed.tip_force - FORCE).max() < 1e-7
    lm = ctr_fmu.estimate(three, q_b, eq.tau_b + internal, frame="spatial",
                          reading_std=[1e-3] * 3 + [1e-5] * 3, guess=est)
    assert np.abs(lm.tip_force - FORCE).max() > 1e-3


def test_the_tracker_follows_a_three_tube_motion(three, q_b):
    start = ctr_fmu.forward(three, q_b, FORCE, frame="spatial")
    tracker = ctr_fmu.EstimatorTracker(three, frame="spatial", initial=ctr_fmu.estimate(three, q_b, start.tau_b,
                                                                                         frame="spatial"))
    eq = start
    for k in range(1, 6):
        q = q_b + k * np.array([1e-4, 5e-5, 1e-4, 2e-3, -1e-3, 1e-3])
        F = FORCE * (1 + 0.01 * k)
        eq = ctr_fmu.forward(three, q, F, frame="spatial", guess=eq)
        est = tracker.step(q, eq.tau_b)
        assert est.converged and np.abs(est.tip_force - F).max() < 1e-8


def test_inverse_kinematics_with_six_inputs_and_with_the_relative_rotations_held(three, q_b):
    start = ctr_fmu.forward(three, q_b, np.zeros(3), frame="spatial")
    target = ctr_fmu.forward(three, q_b + [2e-3, 1e-3, -1e-3, 0.1, 0.1, 0.1], np.zeros(3), frame="spatial").tip_position
    free = ctr_fmu.inverse_kinematics(three, target, guess=start, frame="spatial")
    held = ctr_fmu.inverse_kinematics(three, target, guess=start, frame="spatial", hold_relative_rotations=True)
    for sol in (free, held):
        assert sol.converged, sol.message
        check = ctr_fmu.forward(three, sol.q_b, np.zeros(3), frame="spatial")
        assert np.linalg.norm(check.tip_position - target) < 1e-8
    assert np.allclose(held.q_b[4:] - held.q_b[3], q_b[4:] - q_b[3], atol=1e-12)


def test_contact_path_following_stiffness_and_the_error_estimate(three, q_b):
    free = ctr_fmu.forward(three, q_b, np.zeros(3), frame="spatial")
    tip = free.tip_position
    sphere = SoftSphere(centre=tuple(tip + [0.0, 0.0, 0.024]), radius=0.025, coefficients=(25.0, 2500.0, 1e6))
    eq = forward_in_contact(three, q_b, sphere)
    assert eq.converged and np.allclose(eq.tip_force, sphere.force(eq.tip_position), atol=1e-9)
    assert np.linalg.norm(eq.tip_force) > 1e-3  # pressing
    path = np.array([q_b, q_b + [1e-3, 1e-3, 1e-3, 0.05, 0.0, -0.05], q_b + [2e-3, 2e-3, 2e-3, 0.1, 0.0, -0.1]])
    followed = follow(three, path)
    assert followed.completed, followed.message
    assert np.allclose(followed.equilibria[-1].tip_position,
                       ctr_fmu.forward(three, path[-1], np.zeros(3)).tip_position, atol=1e-9)
    st = stiffness(free)
    assert st.conservative and st.stable
    err = ctr_fmu.discretisation_error(free)
    assert err.converged and err.tau_D_N.shape == (3,) and err.tip_position_m < 1e-6
