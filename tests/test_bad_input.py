"""Bad input gets a clear error naming the field and its valid range."""

import math

import numpy as np
import pytest

import ctr_fmu
from ctr_fmu import InvalidInputError
from ctr_fmu.description import robot_from_dict

from conftest import MODELS, TABLE2_Q_B

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


def table1():
    with open(MODELS / "table1.toml", "rb") as fh:
        return tomllib.load(fh)


@pytest.mark.parametrize(
    "q_b, field",
    [
        ([0.2, 0.25, 0, 0], "q_b[0] (D1)"),  # tube 1 retracted past its length
        ([-0.01, 0.05, 0, 0], "q_b[0] (D1)"),
        ([0.04, 0.03, 0, 0], "q_b[1] (D2)"),  # tube 2's base ahead of tube 1's
        ([0.04, 0.15, 0, 0], "q_b[1] (D2)"),  # inner tube no longer protrudes
        ([np.nan, 0.08, 0, 0], "q_b[0] (D1)"),
        ([0.04, 0.08, math.inf, 0], "q_b[2] (a1)"),
    ],
)
def test_infeasible_base_kinematics(robot, q_b, field):
    with pytest.raises(InvalidInputError) as err:
        ctr_fmu.forward(robot, q_b, [0, 0, 0])
    assert err.value.field == field and "must be" in str(err.value)


def test_wrong_shapes_and_nan_forces(robot):
    with pytest.raises(InvalidInputError, match=r"q_b"):
        ctr_fmu.forward(robot, [0.04, 0.08, 0], [0, 0, 0])
    with pytest.raises(InvalidInputError, match=r"tip_force\[1\]"):
        ctr_fmu.forward(robot, TABLE2_Q_B, [0, np.nan, 0])
    with pytest.raises(InvalidInputError, match=r"gravity"):
        ctr_fmu.forward(robot, TABLE2_Q_B, [0, 0, 0], gravity=[0, 1])


@pytest.mark.parametrize("kw, field", [({"frame": "body"}, "frame"), ({"variant": "seed"}, "variant")])
def test_unknown_frame_or_variant(robot, kw, field):
    with pytest.raises(InvalidInputError) as err:
        ctr_fmu.forward(robot, TABLE2_Q_B, [0, 0, 0], **kw)
    assert err.value.field == field


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d["tube"][0].update(outer_radius_mm=-1.0), "tube[0].outer_radius"),
        (lambda d: d["tube"][1].update(inner_radius_mm=0.9), "tube[1].inner_radius"),
        (lambda d: d["tube"][1].update(outer_radius_mm=1.1), "tube[1].outer_radius"),
        (lambda d: d["tube"][1].update(length_mm=150.0), "tube[1].length"),
        (lambda d: d["tube"][0].update(youngs_modulus_gpa=0.0), "tube[0].youngs_modulus"),
        (lambda d: d["tube"][0].update(length_mm=float("nan")), "tube[0].length_mm"),
        (lambda d: d["tube"][0].pop("shear_modulus_gpa"), "tube[0].shear_modulus_gpa"),
        (lambda d: d["tube"][0].update(colour="red"), "tube[0].colour"),
        (lambda d: d["tube"][1]["precurvature"].update(curvature_coefficients_per_m=[500.0]), "tube[1].precurvature"),
        (lambda d: d["tube"][1]["precurvature"].update(straight_length_mm=400.0),
         "tube[1].precurvature.straight_length"),
        (lambda d: d["discretisation"].update(basis_order=[1, 1, 12, 1]), "discretisation.basis_order[2] (S3)"),
        (lambda d: d["discretisation"].update(steps=[4, 0, 24, 12]), "discretisation.steps[1] (S2)"),
        (lambda d: d["discretisation"].update(basis="chebyshev"), "discretisation.basis"),
        (lambda d: d.pop("tube"), "tube"),
    ],
)
def test_robot_file_fields_are_validated(edit, field):
    data = table1()
    edit(data)
    with pytest.raises(InvalidInputError) as err:
        robot_from_dict(data)
    assert err.value.field == field, str(err.value)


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
