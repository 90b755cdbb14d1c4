"""The kernels' precurvature (``_kernels.layout.precurvature``, Horner's scheme over the terms up to
the last nonzero one, ``ip[IP_PCN + tube]``) against the description's own polynomial
(``Precurvature.vector``, numpy's ``polyval``), with zeros among the coefficients."""

from dataclasses import replace

import numpy as np
import pytest

from ctr_fmu._kernels.layout import IP_PCN, model_arrays, precurvature
from ctr_fmu.model.robot import MAX_PRECURVATURE_TERMS, Precurvature

COEFFICIENTS = [
    (10.0,),
    (5.0, 2.5),
    (0.0, 0.0, 40.0),  # leading zeros count
    (3.0, 0.0, -20.0, 0.0, 0.0),  # trailing zeros do not
    (0.0,),
    tuple(np.linspace(-4.0, 6.0, MAX_PRECURVATURE_TERMS)),
]


@pytest.mark.parametrize("coef", COEFFICIENTS)
def test_kernel_precurvature_matches_the_description(robot, coef):
    pc = Precurvature(coefficients=coef, straight_length=0.02, plane_angle=0.7)
    r = replace(robot, tubes=(robot.tubes[0], replace(robot.tubes[1], precurvature=pc)))
    a = model_arrays(r)
    nonzero = [i for i, c in enumerate(coef) if c != 0.0]
    assert a.ip[IP_PCN + 1] == (nonzero[-1] + 1 if nonzero else 0)
    for X in (0.0, 0.019, 0.02, 0.05, 0.13, 0.3):
        ky, kz, dky, dkz = precurvature(a.ip, a.fp, 1, X)
        assert np.allclose([ky, kz], pc.vector(X), rtol=1e-13, atol=1e-12)
        h = 1e-6
        if X - h > pc.straight_length:  # the derivative, where the polynomial is smooth
            slope = (pc.vector(X + h) - pc.vector(X - h)) / (2.0 * h)
            assert np.allclose([dky, dkz], slope, rtol=1e-6, atol=1e-6)
        elif X < pc.straight_length:
            assert (ky, kz, dky, dkz) == (0.0, 0.0, 0.0, 0.0)
