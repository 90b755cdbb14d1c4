"""Bad input gets a clear error naming the field and its valid range: every field of the robot
file, and NaN, infinities, wrong shapes and wrong types at every public entry point."""

import math

import numpy as np
import pytest
from conftest import MODELS, TABLE2_Q_B

import ctr_fmu
from ctr_fmu import InvalidInputError
from ctr_fmu.model.description import robot_from_dict
from ctr_fmu.model.environment import SoftSphere
from ctr_fmu.statics.contact import forward_in_contact

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

NAN, INF = math.nan, math.inf
TUBE_NUMBERS = ["length_mm", "inner_radius_mm", "outer_radius_mm", "youngs_modulus_gpa", "shear_modulus_gpa",
                "density_kg_per_m3"]
NOT_NUMBERS = [NAN, INF, -INF, "abc", True, [1.0], {}]


def table1():
    with open(MODELS / "table1.toml", "rb") as fh:
        return tomllib.load(fh)


def _field_of(edit) -> str:
    data = table1()
    edit(data)
    with pytest.raises(InvalidInputError) as err:
        robot_from_dict(data)
    assert "must be" in str(err.value)
    return err.value.field


@pytest.mark.parametrize("q_b, field", [
    ([0.2, 0.25, 0, 0], "q_b[0] (D1)"),  # tube 1 retracted past its length
    ([-0.01, 0.05, 0, 0], "q_b[0] (D1)"),
    ([0.0, 0.05, 0, 0], "q_b[0] (D1)"),  # guide section S2 of zero length
    ([0.04, 0.03, 0, 0], "q_b[1] (D2)"),  # tube 2's base ahead of tube 1's
    ([0.04, 0.04, 0, 0], "q_b[1] (D2)"),  # guide section S1 of zero length
    ([0.04, 0.15, 0, 0], "q_b[1] (D2)"),  # inner tube no longer protrudes
    ([np.nan, 0.08, 0, 0], "q_b[0] (D1)"),
    ([0.04, 0.08, math.inf, 0], "q_b[2] (a1)"),
    ([0.04, 0.08, 0, -math.inf], "q_b[3] (a2)"),
])
def test_infeasible_base_kinematics(robot, q_b, field):
    with pytest.raises(InvalidInputError) as err:
        ctr_fmu.forward(robot, q_b, [0, 0, 0])
    assert err.value.field == field and "must be" in str(err.value)


# --- the robot file: every field -----------------------------------------------------------------

@pytest.mark.parametrize("j", [0, 1])
@pytest.mark.parametrize("key", TUBE_NUMBERS)
@pytest.mark.parametrize("value", NOT_NUMBERS, ids=repr)
def test_every_tube_number_must_be_a_finite_number(j, key, value):
    assert _field_of(lambda d: d["tube"][j].update({key: value})) == f"tube[{j}].{key}"


@pytest.mark.parametrize("j", [0, 1])
@pytest.mark.parametrize("key", ["straight_length_mm", "bending_plane_deg"])
@pytest.mark.parametrize("value", NOT_NUMBERS, ids=repr)
def test_every_precurvature_number_must_be_a_finite_number(j, key, value):
    assert _field_of(lambda d: d["tube"][j]["precurvature"].update({key: value})) == f"tube[{j}].precurvature.{key}"


@pytest.mark.parametrize("value", NOT_NUMBERS, ids=repr)
def test_every_curvature_coefficient_must_be_a_finite_number(value):
    field = _field_of(lambda d: d["tube"][1]["precurvature"].update(curvature_coefficients_per_m=[5.0, value]))
    assert field == "tube[1].precurvature.curvature_coefficients_per_m[1]"


@pytest.mark.parametrize("j", [0, 1])
@pytest.mark.parametrize("key", ["length_mm", "inner_radius_mm", "outer_radius_mm", "youngs_modulus_gpa",
                                 "shear_modulus_gpa"])
def test_required_tube_keys(j, key):
    assert _field_of(lambda d: d["tube"][j].pop(key)) == f"tube[{j}].{key}"


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["tube"][0].update(length_mm=0.0), "tube[0].length"),
    (lambda d: d["tube"][0].update(length_mm=-1.0), "tube[0].length"),
    (lambda d: d["tube"][1].update(length_mm=2e4), "tube[1].length"),  # above 10 m
    (lambda d: d["tube"][1].update(length_mm=150.0), "tube[1].length"),  # shorter than the outer tube
    (lambda d: d["tube"][0].update(outer_radius_mm=-1.0), "tube[0].outer_radius"),
    (lambda d: d["tube"][0].update(outer_radius_mm=0.0), "tube[0].outer_radius"),
    (lambda d: d["tube"][0].update(outer_radius_mm=60.0), "tube[0].outer_radius"),
    (lambda d: d["tube"][1].update(outer_radius_mm=1.1), "tube[1].outer_radius"),  # does not fit in tube 0
    (lambda d: d["tube"][0].update(inner_radius_mm=-0.1), "tube[0].inner_radius"),
    (lambda d: d["tube"][1].update(inner_radius_mm=0.9), "tube[1].inner_radius"),  # above its outer radius
    (lambda d: d["tube"][0].update(youngs_modulus_gpa=0.0), "tube[0].youngs_modulus"),
    (lambda d: d["tube"][1].update(youngs_modulus_gpa=-58.0), "tube[1].youngs_modulus"),
    (lambda d: d["tube"][0].update(youngs_modulus_gpa=1e5), "tube[0].youngs_modulus"),
    (lambda d: d["tube"][0].update(shear_modulus_gpa=0.0), "tube[0].shear_modulus"),
    (lambda d: d["tube"][1].update(shear_modulus_gpa=1e5), "tube[1].shear_modulus"),
    (lambda d: d["tube"][0].update(density_kg_per_m3=-1.0), "tube[0].density"),
    (lambda d: d["tube"][1].update(density_kg_per_m3=2e5), "tube[1].density"),
    (lambda d: d["tube"][1]["precurvature"].update(curvature_coefficients_per_m=[500.0]), "tube[1].precurvature"),
    (lambda d: d["tube"][0]["precurvature"].update(curvature_coefficients_per_m=[]),
     "tube[0].precurvature.coefficients"),
    (lambda d: d["tube"][0]["precurvature"].update(curvature_coefficients_per_m=[0.0] * 9),
     "tube[0].precurvature.coefficients"),
    (lambda d: d["tube"][0]["precurvature"].update(curvature_coefficients_per_m=[1e7]),
     "tube[0].precurvature.coefficients[0]"),
    (lambda d: d["tube"][1]["precurvature"].update(straight_length_mm=400.0), "tube[1].precurvature.straight_length"),
    (lambda d: d["tube"][1]["precurvature"].update(straight_length_mm=-1.0), "tube[1].precurvature.straight_length"),
    (lambda d: d["tube"][0]["precurvature"].update(bending_plane_deg=800.0), "tube[0].precurvature.plane_angle"),
    (lambda d: d["tube"][0].update(colour="red"), "tube[0].colour"),
    (lambda d: d["tube"][0]["precurvature"].update(kappa=1.0), "tube[0].precurvature.kappa"),
    (lambda d: d["discretisation"].update(order=1), "discretisation.order"),
    (lambda d: d.update(colour="red"), "robot.colour"),
    (lambda d: d.pop("tube"), "tube"),
    (lambda d: d["tube"].append(d["tube"][1]), "tube"),
    (lambda d: d.update(tube=5), "tube"),
    (lambda d: d.update(tube=[1, 2]), "tube[0]"),
    (lambda d: d["tube"][1].update(precurvature=5.0), "tube[1].precurvature"),
    (lambda d: d.update(discretisation=[1, 1, 1, 1]), "discretisation"),
    (lambda d: d.update(name=["table1"]), "name"),
    (lambda d: d["tube"][0].update(name=5), "tube[0].name"),
])
def test_robot_file_ranges_and_structure(edit, field):
    assert _field_of(edit) == field


@pytest.mark.parametrize("key, value, field", [
    ("basis", "chebyshev", "discretisation.basis"),
    ("basis", 5, "discretisation.basis"),
    ("basis_order", [1, 1, 12, 1], "discretisation.basis_order[2] (S3)"),
    ("basis_order", -1, "discretisation.basis_order[0] (S1)"),
    ("basis_order", 1.5, "discretisation.basis_order[0]"),
    ("basis_order", "a", "discretisation.basis_order[0]"),
    ("basis_order", True, "discretisation.basis_order[0]"),
    ("basis_order", [1, 1, 1, NAN], "discretisation.basis_order[3]"),
    ("basis_order", [1, 1, 1], "discretisation.basis_order"),
    ("steps", [4, 0, 24, 12], "discretisation.steps[1] (S2)"),
    ("steps", 401, "discretisation.steps[0] (S1)"),
    ("steps", 2.5, "discretisation.steps[0]"),
    ("steps", "x", "discretisation.steps[0]"),
    ("steps", [4, 6, 24, INF], "discretisation.steps[3]"),
    ("steps", [4, 6, 24, 12, 1], "discretisation.steps"),
    ("nominal_d_mm", [40.0], "discretisation.nominal_d_mm"),
    ("nominal_d_mm", "ab", "discretisation.nominal_d_mm"),
    ("nominal_d_mm", [NAN, 80.0], "discretisation.nominal_d_mm[0]"),
    ("nominal_d_mm", [40.0, "x"], "discretisation.nominal_d_mm[1]"),
    ("nominal_d_mm", [300.0, 400.0], "discretisation.nominal_d[0] (D1)"),
    ("nominal_d_mm", [40.0, 30.0], "discretisation.nominal_d[1] (D2)"),
])
def test_discretisation_fields(key, value, field):
    assert _field_of(lambda d: d["discretisation"].update({key: value})) == field


def test_missing_or_malformed_file(tmp_path):
    with pytest.raises(InvalidInputError, match="robot file"):
        ctr_fmu.load_robot(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[tube]\n")
    with pytest.raises(InvalidInputError, match="valid TOML"):
        ctr_fmu.load_robot(bad)


def test_robot_is_immutable_and_refinable(robot):
    fine = robot.with_discretisation(basis_order=3, steps=(4, 6, 48, 24))
    assert fine.discretisation.basis_order == (3, 3, 3, 3) and robot.discretisation.basis_order == (1, 1, 1, 1)
    assert hash(fine) != hash(robot)
    with pytest.raises(Exception):
        robot.name = "other"


# --- every public entry point: NaN, infinities, wrong shapes and types ---------------------------

@pytest.fixture(scope="module")
def unloaded(robot):
    return ctr_fmu.forward(robot, TABLE2_Q_B, [0.0, 0.0, 0.0])


SPHERE = SoftSphere((0.1, 0.0, 0.0), 0.05, (10.0,))
# name -> (call with the bad value in the named argument, size of that argument)
VECTOR_ARGUMENTS = {
    "forward q_b": (lambda r, eq, v: ctr_fmu.forward(r, v, [0, 0, 0]), 4),
    "forward tip_force": (lambda r, eq, v: ctr_fmu.forward(r, TABLE2_Q_B, v), 3),
    "forward gravity": (lambda r, eq, v: ctr_fmu.forward(r, TABLE2_Q_B, [0, 0, 0], gravity=v), 3),
    "forward guess": (lambda r, eq, v: ctr_fmu.forward(r, TABLE2_Q_B, [0, 0, 0], guess=v), None),
    "estimate q_b": (lambda r, eq, v: ctr_fmu.estimate(r, v, eq.tau_b), 4),
    "estimate tau_b": (lambda r, eq, v: ctr_fmu.estimate(r, TABLE2_Q_B, v), 4),
    "estimate reading_std": (lambda r, eq, v: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, reading_std=v), 4),
    "estimate gravity": (lambda r, eq, v: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, gravity=v), 3),
    "inverse_kinematics target_position": (lambda r, eq, v: ctr_fmu.inverse_kinematics(r, v), 3),
    "inverse_kinematics tip_force": (lambda r, eq, v: ctr_fmu.inverse_kinematics(r, eq.tip_position, v), 3),
    "inverse_kinematics guess": (lambda r, eq, v: ctr_fmu.inverse_kinematics(r, eq.tip_position, guess=v), 4),
    "inverse_kinematics gravity": (lambda r, eq, v: ctr_fmu.inverse_kinematics(r, eq.tip_position, gravity=v), 3),
    "forward_in_contact q_b": (lambda r, eq, v: forward_in_contact(r, v, SPHERE), 4),
    "forward_in_contact gravity": (lambda r, eq, v: forward_in_contact(r, TABLE2_Q_B, SPHERE, gravity=v), 3),
    "EstimatorTracker.step q_b": (lambda r, eq, v: ctr_fmu.EstimatorTracker(r).step(v, eq.tau_b), 4),
    "EstimatorTracker.step tau_b": (lambda r, eq, v: ctr_fmu.EstimatorTracker(r).step(TABLE2_Q_B, v), 4),
    "EstimatorTracker reading_std": (lambda r, eq, v: ctr_fmu.EstimatorTracker(r, reading_std=v), 4),
    "EstimatorTracker gravity": (lambda r, eq, v: ctr_fmu.EstimatorTracker(r, gravity=v), 3),
}


def _valid(robot, unloaded, name, size):
    """A valid value of the argument: the point of departure for each corruption."""
    return {"q_b": TABLE2_Q_B, "tau_b": unloaded.tau_b, "reading_std": [0.01, 0.01, 1e-4, 1e-4],
            "target_position": unloaded.tip_position, "guess": unloaded.q_s if size is None else TABLE2_Q_B,
            }.get(name, np.zeros(size or 3))


CORRUPTIONS = {
    "nan": lambda v: np.where(np.arange(v.size) == 1, np.nan, v),
    "+inf": lambda v: np.where(np.arange(v.size) == 0, np.inf, v),
    "-inf": lambda v: np.where(np.arange(v.size) == v.size - 1, -np.inf, v),
    "too short": lambda v: v[:-1],
    "too long": lambda v: np.append(v, 0.0),
    "2-d": lambda v: v[None, :],
    "text": lambda v: "abc",
}


@pytest.mark.parametrize("corruption", CORRUPTIONS)
@pytest.mark.parametrize("where", VECTOR_ARGUMENTS)
def test_every_vector_argument_is_checked(robot, unloaded, where, corruption):
    call, size = VECTOR_ARGUMENTS[where]
    name = where.split()[-1]
    value = CORRUPTIONS[corruption](np.array(_valid(robot, unloaded, name, size), dtype=float))
    with pytest.raises(InvalidInputError) as err:
        call(robot, unloaded, value)
    index = {"nan": 1, "+inf": 0, "-inf": np.size(value) - 1}.get(corruption)
    expected = name if index is None else f"{name}[{index}]"
    assert err.value.field.startswith(expected) and "must be" in str(err.value), (err.value.field, str(err.value))


@pytest.mark.parametrize("call, field", [
    (lambda r, eq: ctr_fmu.forward(r, TABLE2_Q_B, [0, 0, 0], frame="body"), "frame"),
    (lambda r, eq: ctr_fmu.forward(r, TABLE2_Q_B, [0, 0, 0], variant="seed"), "variant"),
    (lambda r, eq: ctr_fmu.forward(r, TABLE2_Q_B, [0, 0, 0], guess=object()), "guess"),
    (lambda r, eq: ctr_fmu.forward(None, TABLE2_Q_B, [0, 0, 0]), "robot"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, method="kalman"), "method"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, frame="body"), "frame"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, variant="seed"), "variant"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, reading_std=[0.01, 0.0, 1e-4, 1e-4]), "reading_std[1]"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, guess="last"), "guess"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, method="summed"), "guess"),  # needs a warm start
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, guess=eq, check_uniqueness=True), "check_uniqueness"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, guess=eq, method="summed", check_uniqueness=True),
     "check_uniqueness"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, guess=eq, tol=math.nan), "tol"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, tol=-1.0), "tol"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, max_iter=0), "max_iter"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, max_iter=2.5), "max_iter"),
    (lambda r, eq: ctr_fmu.estimate(r, TABLE2_Q_B, eq.tau_b, max_time=math.nan), "max_time"),
    (lambda r, eq: ctr_fmu.estimate(None, TABLE2_Q_B, eq.tau_b), "robot"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, frame="body"), "frame"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, [0, 0, 0.1], variant="seed"), "variant"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, guess=[0.001, 0.08, 0, 0]), "guess"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, guess=[0.3, 0.4, 0, 0]), "guess[0] (D1)"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, margin=math.nan), "margin"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, margin=-1e-3), "margin"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, tol=math.nan), "tol"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, max_iter=-1), "max_iter"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position, max_time=math.inf), "max_time"),
    (lambda r, eq: ctr_fmu.inverse_kinematics(r, eq.tip_position,
                                              guess=ctr_fmu.forward(r.with_discretisation(basis_order=2), TABLE2_Q_B,
                                                                    [0, 0, 0])), "guess"),
    (lambda r, eq: forward_in_contact(r, TABLE2_Q_B, SPHERE, variant="seed"), "variant"),
    (lambda r, eq: forward_in_contact(None, TABLE2_Q_B, SPHERE), "robot"),
    (lambda r, eq: SoftSphere((math.nan, 0.0, 0.0), 0.05, (10.0,)), "centre[0]"),
    (lambda r, eq: SoftSphere((0.0, 0.0), 0.05, (10.0,)), "centre"),
    (lambda r, eq: SoftSphere((0.0, 0.0, 0.0), 0.0, (10.0,)), "radius"),
    (lambda r, eq: SoftSphere((0.0, 0.0, 0.0), math.inf, (10.0,)), "radius"),
    (lambda r, eq: SoftSphere((0.0, 0.0, 0.0), 0.05, ()), "coefficients"),
    (lambda r, eq: SoftSphere((0.0, 0.0, 0.0), 0.05, (10.0, math.nan)), "coefficients[1] (a_2)"),
    (lambda r, eq: ctr_fmu.EstimatorTracker(r, method="kalman"), "method"),
    (lambda r, eq: ctr_fmu.EstimatorTracker(r, frame="body"), "frame"),
    (lambda r, eq: ctr_fmu.EstimatorTracker(r, variant="seed"), "variant"),
    (lambda r, eq: ctr_fmu.EstimatorTracker(r, initial="last"), "initial"),
    (lambda r, eq: ctr_fmu.EstimatorTracker(r.with_discretisation(basis_order=2), initial=eq), "initial"),
])
def test_options_and_types_are_checked(robot, unloaded, call, field):
    with pytest.raises(InvalidInputError) as err:
        call(robot, unloaded)
    assert err.value.field == field and "must be" in str(err.value), (err.value.field, str(err.value))
