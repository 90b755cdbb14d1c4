"""ctr-fmu: sliding-tube Geometric Variable-Strain model of two-tube concentric tube robots."""

from .description import load_robot
from .equilibrium import Equilibrium
from .errors import InvalidInputError
from .estimation import EstimatorTracker, Estimate, estimate
from .forward import forward
from .inverse import inverse_kinematics
from .quasistatic import PathResult, follow
from .robot import Discretisation, Precurvature, Robot, Tube
from .stiffness import Stiffness, stiffness

__all__ = ["load_robot", "forward", "Equilibrium", "estimate", "Estimate", "EstimatorTracker", "inverse_kinematics", "follow", "PathResult", "stiffness", "Stiffness", "InvalidInputError", "Discretisation", "Precurvature", "Robot", "Tube"]
__version__ = "0.1.0"
