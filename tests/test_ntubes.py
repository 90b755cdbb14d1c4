"""Robots of N >= 2 tubes (docs/ntubes.md): the description, its feasible set and sections, the
three-tube robot file, and the GVS kernels' model of N tubes."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import MODELS, TABLE2_Q_B

import ctr_fmu
from ctr_fmu import InvalidInputError
from ctr_fmu.model.description import read_toml, robot_from_dict
from ctr_fmu.model.grid import BASE_STEPS, base_steps, default_steps
from ctr_fmu.model.robot import check_sections, q_b_names, section_expressions, section_lengths, section_names, validate_q_b
from ctr_fmu.statics.solve import static_model

Q3 = np.array([0.02, 0.04, 0.08, 0.3, -0.2, 0.5])  # the three-tube file's nominal insertion, rotated


@pytest.fixture(scope="module")
def three():
    return ctr_fmu.load_robot(MODELS / "three-tube.toml")


def test_three_tube_file_nests_table1_inside_a_third_tube(robot, three):
    assert three.n_tubes == 3 and robot.n_tubes == 2
    assert three.tubes[1:] == tuple(replace(t, name=n) for t, n in zip(robot.tubes, ("middle", "inner")))
    assert three.outer is three.tubes[0] and three.inner is three.tubes[2]
    assert three.discretisation.basis_order == (3,) * 6
    assert three.discretisation.steps == (4, 4, 6, 24, 12, 12) == base_steps(6)
    assert three.nominal_d == pytest.approx((0.02, 0.04, 0.08))
    for t0, t1 in zip(three.tubes, three.tubes[1:]):
        assert t1.outer_radius < t0.inner_radius and t1.length > t0.length


def test_two_tube_names_and_grid_are_the_general_ones_at_n_2(robot):
    assert section_names(2) == ("S1", "S2", "S3", "S4")
    assert section_expressions(2) == ("D2 - D1", "D1", "L1 - D1", "(L2 - D2) - (L1 - D1)")
    assert q_b_names(2) == ("D1", "D2", "a1", "a2") and q_b_names(3) == ("D1", "D2", "D3", "a1", "a2", "a3")
    assert base_steps(4) == BASE_STEPS == (4, 6, 24, 12)
    assert robot.inner is robot.tubes[1]


def test_sections_proximal_to_distal(three):
    lengths = section_lengths(three, Q3)
    assert lengths == pytest.approx([0.04, 0.02, 0.02, 0.10, 0.06, 0.06])
    assert section_expressions(3) == ("D3 - D2", "D2 - D1", "D1", "L1 - D1", "(L2 - D2) - (L1 - D1)",
                                      "(L3 - D3) - (L2 - D2)")
    # the guide sections add up to the innermost tube's guided length, the exterior ones to its exposed length
    assert lengths[:3].sum() == pytest.approx(Q3[2]) and lengths[3:].sum() == pytest.approx(0.30 - Q3[2])
    with pytest.raises(InvalidInputError, match=r"section S5 length \(\(L2 - D2\) - \(L1 - D1\)\)"):
        check_sections(three, [0.02, 0.095, 0.135, 0, 0, 0], 0.01, "q_b")  # S5 = 5 mm, the others >= 20 mm


@pytest.mark.parametrize("q_b, field, says", [
    ([0.0, 0.04, 0.08, 0, 0, 0], "q_b[0] (D1)", "guide section S3"),
    ([0.13, 0.2, 0.28, 0, 0, 0], "q_b[0] (D1)", "retracted past its length"),
    ([0.02, 0.02, 0.08, 0, 0, 0], "q_b[1] (D2)", "guide section S2"),
    ([0.02, 0.04, 0.035, 0, 0, 0], "q_b[2] (D3)", "tube 3's base lies behind tube 2's"),
    ([0.02, 0.11, 0.2, 0, 0, 0], "q_b[1] (D2)", "tube 2 must protrude from tube 1"),
    ([0.02, 0.04, 0.15, 0, 0, 0], "q_b[2] (D3)", "tube 3 must protrude from tube 2"),
    ([0.02, 0.04, 0.08, 0, np.nan, 0], "q_b[4] (a2)", "finite"),
    ([0.04, 0.08, 0, 0], "q_b", "6 values [D1 m, D2 m, D3 m, a1 rad, a2 rad, a3 rad]"),
])
def test_three_tube_feasible_set(three, q_b, field, says):
    with pytest.raises(InvalidInputError) as err:
        validate_q_b(three, q_b)
    assert err.value.field == field and says in str(err.value)


def _three_tube_data():
    return read_toml(MODELS / "three-tube.toml")


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["tube"][1].update(outer_radius_mm=1.40), "tube[1].outer_radius"),  # no clearance
    (lambda d: d["tube"][2].update(outer_radius_mm=1.1), "tube[2].outer_radius"),
    (lambda d: d["tube"][1].update(length_mm=100.0), "tube[1].length"),
    (lambda d: d["tube"][2].update(length_mm=200.0), "tube[2].length"),
    (lambda d: d["tube"].insert(1, dict(d["tube"][1])), "tube"),  # a copied table
    (lambda d: d.update(tube=d["tube"][:1]), "tube"),
    (lambda d: d["discretisation"].update(basis_order=[3, 3, 3, 3]), "discretisation.basis_order"),
    (lambda d: d["discretisation"].update(steps=[4, 6, 24, 12]), "discretisation.steps"),
    (lambda d: d["discretisation"].update(basis_order=[3, 3, 3, 3, 3, 12]), "discretisation.basis_order[5] (S6)"),
    (lambda d: d["discretisation"].update(nominal_d_mm=[20.0, 40.0]), "discretisation.nominal_d_mm"),
    (lambda d: d["discretisation"].update(nominal_d_mm=[20.0, 40.0, 30.0]), "discretisation.nominal_d[2] (D3)"),
])
def test_three_tube_file_errors_name_the_field(edit, field):
    data = _three_tube_data()
    edit(data)
    with pytest.raises(InvalidInputError) as err:
        robot_from_dict(data)
    assert err.value.field == field and "must be" in str(err.value)


def test_discretisation_of_six_sections(three):
    r = three.with_discretisation(basis_order=5)
    assert r.discretisation.basis_order == (5,) * 6 and r.discretisation.steps == default_steps((5,) * 6)
    assert default_steps((5,) * 6)[2:4] == default_steps((5,) * 4)[1:3]  # S3/S4 of 6 = S2/S3 of 4
    explicit = three.with_discretisation(steps=(4, 4, 6, 48, 24, 24))
    assert explicit.with_discretisation(basis_order=2).discretisation.steps == (4, 4, 6, 48, 24, 24)
    with pytest.raises(InvalidInputError, match=r"an int or 6 ints \(S1..S6\)"):
        three.with_discretisation(basis_order=(1, 1, 1, 1))
    with pytest.raises(InvalidInputError, match=r"discretisation\.steps\[4\] \(S5\)"):
        three.with_discretisation(basis_order=8, steps=(5, 5, 6, 24, 4, 12))
    # a robot built without a discretisation gets the seed's linear bases in all 2N sections
    assert ctr_fmu.Robot(tubes=three.tubes).discretisation.basis_order == (1,) * 6
    with pytest.raises(InvalidInputError, match="at least 2 Tubes"):
        ctr_fmu.Robot(tubes=three.tubes[:1])


def test_the_gvs_kernels_take_three_tubes(three):
    """The kernels' model builds for N tubes (docs/ntubes.md §5; the solvers above it still take two)."""
    model = static_model(three, "local", "energy", None)
    assert model.nq == 78 and model.arrays.n_act == 6 and model.arrays.n_shape == 72
    q = np.concatenate([Q3, np.zeros(72)])
    assert np.isfinite(model.residual(q, np.array([0.0, 0.0, 0.1]))).all()


def test_more_tubes_than_the_kernels_hold_are_refused(three):
    tubes = tuple(replace(three.tubes[0], name=f"t{j}", length=0.1 + 0.02 * j, outer_radius=3e-3 - 0.3e-3 * j,
                          inner_radius=2.8e-3 - 0.3e-3 * j) for j in range(7))
    with pytest.raises(InvalidInputError) as err:
        ctr_fmu.Robot(tubes=tubes)
    assert err.value.field == "robot.tubes" and "2 to 6 tubes" in str(err.value)


def test_two_tube_robot_still_builds_the_gvs_model(robot):
    assert static_model(robot, "local", "energy", None).nq == 24
    validate_q_b(robot, TABLE2_Q_B)
