"""Compile the kernels before any solver starts its clock (docs/discretisation.md, section 6).

numba compiles a kernel specialisation on its first call and caches it on disk; on a cold cache
(the first call after an install or an edit of the kernels) that takes minutes. Every solver
obtains its :class:`~ctr_fmu._kernels.residual.StaticModel` from
:func:`~ctr_fmu.statics.solve.static_model` before it reads the clock, and that calls
:func:`ensure_compiled` first: it solves nothing, it runs the residual, the tip Jacobian
and the analytic residual Jacobian once on a tiny robot (same argument types as every real call, so the
same specialisations), printing one line to stderr when the cache is cold. Compilation therefore
never counts against ``max_time``.
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.linalg.lapack import dgetrf

from .._kernels._jit import JIT
from .._kernels.bases import evaluate as evaluate_basis
from .._kernels.elastic_tangent import add_grid_stiffness
from .._kernels.kinematics import tip_jacobian
from .._kernels.residual import StaticModel, evaluate, evaluate_with_force_jacobian
from .._kernels.tangent import residual_jacobian
from .._kernels.warm import broyden_square, track_readings
from ..model.robot import Discretisation, Precurvature, Robot, Tube

__all__ = ["ensure_compiled", "cache_is_warm", "COLD_COMPILE_SECONDS"]

COLD_COMPILE_SECONDS = (60, 240)  # measured: 77 s on an idle core to 228 s on a loaded one (docs/discretisation.md section 6)
_state = {"done": False}


def cache_is_warm() -> bool:
    """``True`` if numba's on-disk cache holds the entry kernels for the current sources (loading
    them takes about a second); ``False`` if they would be compiled."""
    for kernel in (evaluate, evaluate_with_force_jacobian, tip_jacobian, residual_jacobian, add_grid_stiffness,
                   broyden_square, track_readings):
        if kernel.signatures:
            continue
        try:
            if not kernel._cache._cache_file._load_index():  # numba's index, checked against the source stamp
                return False
        except AttributeError:  # another numba layout: assume cold, the message is harmless
            return False
    return True


def ensure_compiled() -> None:
    """Compile (or load from the cache) every kernel specialisation a solve uses, once per process."""
    if _state["done"] or not JIT:
        return
    _state["done"] = True
    if not cache_is_warm():
        lo, hi = COLD_COMPILE_SECONDS
        print(f"ctr_fmu: compiling the numba kernels (first call after an install: about {lo}-{hi} s; "
              "cached for later runs)", file=sys.stderr, flush=True)
    _exercise()


def _exercise() -> None:
    tube = dict(youngs_modulus=5e10, shear_modulus=2e10, density=6e3)
    robot = Robot((Tube("o", 0.1, 1e-3, 1.2e-3, precurvature=Precurvature((1.0,)), **tube),
                   Tube("i", 0.2, 0.0, 0.8e-3, precurvature=Precurvature((1.0, 1.0)), **tube)),
                  Discretisation(basis_order=(1, 1, 1, 1), steps=(1, 1, 1, 1)))
    model = StaticModel(robot, "spatial", "energy", [0.0, 0.0, -9.81])
    q = np.zeros(model.nq)
    q[:4] = (0.02, 0.05, 0.1, 0.2)
    force = np.array([0.1, 0.0, 0.0])
    model.residual(q, force)
    model.evaluate(q, force)
    A = np.ascontiguousarray(model.jacobian(q, force, model.shape_cols))
    model.evaluate_loads(q, force)
    # the warm loops (statics.solve, estimation.lm), with the argument types of their callers
    a, (R, frames, traj, ws) = model.arrays, model.buffers
    A_s = np.array(A[4:], order="C")
    model.moved_grid_jacobian(A_s, q[:4], q[:4] + np.array([1e-3, 0.0, 0.0, 0.0]))
    lu, piv, _ = dgetrf(A_s)
    broyden_square(q.copy(), force.copy(), np.zeros((0, 4)), np.zeros(0), 1.0, True, model.gravity, True, a.ip, a.fp, R,
                   frames, traj, ws, A_s, lu, piv, 1.0, 1e-10, 2)
    lu, piv, _ = dgetrf(A[4:])
    track_readings(q.copy(), force.copy(), A.copy(), lu, piv, np.ones(4), np.zeros(4), 1e-15, 1.0, 1e-10, 1e-10, 1e-3,
                   1e-3, 2, 0.5, True, model.gravity, True, a.ip, a.fp, R, frames, traj, np.empty((model.nq, 3)), ws)
    evaluate_basis("monomial", [0.01], 0.0, 0.1, 1)  # the Python-side fits of the unloaded guess

