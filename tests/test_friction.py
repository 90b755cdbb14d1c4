"""The plant's inter-tube axial friction (ctr_fmu.intervention.friction)."""

import numpy as np
import pytest

from ctr_fmu import InvalidInputError
from ctr_fmu.intervention.friction import AxialFriction


def test_friction_opposes_the_relative_sliding_and_sticks_when_it_stops():
    f = AxialFriction(0.1)
    q = np.array([0.06, 0.10, 0.0, 1.0])
    assert np.array_equal(f.loads(q), np.zeros(4))  # no sliding yet
    # the inner tube retracts relative to the outer (D2 - D1 grows): the friction on it points to
    # the orifice, so its actuator reads 0.1 N less (tau_D toward the orifice), the outer's 0.1 N more
    assert np.allclose(f.loads(q + [0.0, 1e-3, 0.0, 0.0]), [0.1, -0.1, 0.0, 0.0])
    assert np.allclose(f.loads(q + [0.0, 1e-3, 0.0, 0.3]), [0.1, -0.1, 0.0, 0.0])  # rotation only: stick
    assert np.allclose(f.loads(q + [2e-3, 1e-3, 0.0, 0.3]), [-0.1, 0.1, 0.0, 0.0])  # reversed sliding
    assert np.allclose(f.loads(q + [3e-3, 2e-3, 0.0, 0.3]), [-0.1, 0.1, 0.0, 0.0])  # both move together: stick
    loads = f.loads(q)
    assert loads[0] + loads[1] == 0.0  # internal to the tube pair: the summed insertion reading is free of it


def test_a_negative_friction_level_is_rejected():
    with pytest.raises(InvalidInputError, match="friction"):
        AxialFriction(-0.01)


def test_three_tubes_feel_the_friction_of_each_sliding_pair_and_the_sum_is_free_of_it():
    f = AxialFriction(0.1)
    q = np.array([0.02, 0.04, 0.08, 0.0, 0.0, 0.0])
    assert np.array_equal(f.loads(q), np.zeros(6))
    # tube 3 retracts relative to tube 2 (xi_2 grows), tubes 1 and 2 stick: only the pair (2, 3) loads
    assert np.allclose(f.loads(q + [0.0, 0.0, 1e-3, 0, 0, 0]), [0.0, 0.1, -0.1, 0, 0, 0])
    # tube 2 advances alone: xi_1 grows, xi_2 shrinks: pair (1, 2) +, pair (2, 3) reverses
    loads = f.loads(q + [0.0, 2e-3, 1e-3, 0, 0, 0])
    assert np.allclose(loads, [0.1, -0.1 - 0.1, 0.1, 0, 0, 0])
    assert abs(loads[:3].sum()) < 1e-15  # internal to the robot: the summed insertion reading is free of it
