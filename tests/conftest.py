"""Shared fixtures: the seed's Table I robot and random non-planar states."""

from pathlib import Path

import numpy as np
import pytest

import ctr_fmu

MODELS = Path(__file__).resolve().parents[1] / "models"
TABLE2_Q_B = np.array([0.04, 0.08, 0.0, 0.0])
TABLE2_FORCES = [
    [0.0, 0.0, 0.0],
    [1.5, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, -0.5],
    [-1.0, 0.5, 0.0],
    [0.5, 0.5, 0.5],
]


@pytest.fixture(scope="session")
def robot():
    return ctr_fmu.load_robot(MODELS / "table1.toml")


def random_state(model, seed=0, scale=2.0):
    """A generic, non-planar configuration: rotated bases, random strains."""
    rng = np.random.default_rng(seed)
    q = np.zeros(model.nq)
    q[:4] = [0.04, 0.08, 0.3, -0.5]
    q[4:] = rng.normal(size=model.nq - 4) * scale
    return q
