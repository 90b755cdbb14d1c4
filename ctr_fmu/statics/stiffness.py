"""How near an equilibrium is to a fold (limit point) or a bifurcation, and whether it is stable.

At fixed base kinematics the shape rows ``R_s(q_s) = 0`` have the Jacobian ``H = dR_s/dq_s``. For
the energy variant under conservative loads (gravity, a spatial tip force, no tip force)
``R_s = dPi/dq_s``, so ``H`` is the Hessian of the total potential ``Pi``: the equilibrium is
stable iff ``H`` is positive definite, and folds and bifurcations are where ``H`` is singular.
A follower (local) tip force is not conservative; ``H`` is then not symmetric, but it is still
singular at every fold and bifurcation.

``H`` is measured against the material stiffness ``M``: the Hessian of the elastic energy of the
same robot with straight tubes at ``q_s = 0`` (the quadratic form ``int Phi^T C Phi dX`` of the
strain bases over the four sections, symmetric positive definite, independent of the state).
With ``M = L L^T`` and ``A = L^-1 H L^-T`` (the generalised eigenproblem ``H v = mu M v``):

* ``stiffness_ratio = min eig((A + A^T)/2)``: 1 for a purely material stiffness, 0 at a fold or
  bifurcation, negative on an unstable branch (meaningful for conservative loads only);
* ``singular_ratio = sigma_min(A)``: vanishes at every fold or bifurcation, for any load.

Both are dimensionless and unchanged by a change of the strain bases (congruence). Near a fold
in a load or path parameter ``s``, ``ratio^2`` falls linearly in ``s`` to 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from ..model.robot import Precurvature, Robot
from .equilibrium import Equilibrium
from .solve import gravity_key, static_model

__all__ = ["MODE_CUTOFF", "Stiffness", "insertions", "is_conservative", "material_stiffness", "stiffness", "straightened"]


@dataclass(frozen=True)
class Stiffness:
    """The shape stiffness of an equilibrium relative to the material stiffness (dimensionless).

    ``stable`` is ``stiffness_ratio > 0`` for conservative loads and ``None`` otherwise (a
    follower load needs a dynamic criterion). ``determinant_sign`` is the sign of ``det H``: it
    flips where the path crosses a fold, for any load. ``mode`` is the softest mode (shape
    coordinates, unit ``M``-norm). ``material_condition`` is the condition number of the
    Jacobi-scaled ``M``: it grows as a section shrinks to zero length, and ``degenerate_modes``
    counts the directions left out as no longer resolved (see :func:`stiffness`).
    """

    stiffness_ratio: float
    singular_ratio: float
    conservative: bool
    stable: bool | None
    determinant_sign: int
    mode: np.ndarray
    material_condition: float
    degenerate_modes: int


MODE_CUTOFF = 1e-10  # relative eigenvalue of the Jacobi-scaled M below which a direction is degenerate


def straightened(robot: Robot) -> Robot:
    """The same robot with precurvature-free tubes (its elastic energy is quadratic in ``q_s``)."""
    return replace(robot, tubes=tuple(replace(t, precurvature=Precurvature()) for t in robot.tubes))


@lru_cache(maxsize=64)
def material_stiffness(robot: Robot, insertions: tuple) -> np.ndarray:
    """``M``: the Hessian of the straightened robot's elastic energy at ``q_s = 0`` (n x n); it
    depends on the insertions ``(D1, ..., DN)`` only (a straight robot's energy does not see the
    base rotations)."""
    model = static_model(straightened(robot), "local", "energy", None)
    nb = model.n_act
    q = np.concatenate([insertions, np.zeros(model.nq - len(insertions))])
    M = model.jacobian(q, np.zeros(3), model.shape_cols)[nb:, :]
    return 0.5 * (M + M.T)


def insertions(q_b) -> tuple:
    """``(D1, ..., DN)`` of ``q_b = [D1..DN, a1..aN]`` as a hashable key of :func:`material_stiffness`."""
    return tuple(float(d) for d in q_b[:len(q_b) // 2])


def is_conservative(eq: Equilibrium) -> bool:
    """Energy variant with gravity and a spatial (or no) tip force: the shape Jacobian is a Hessian."""
    return eq.variant == "energy" and (eq.frame == "spatial" or not np.any(eq.tip_force))


def stiffness(eq: Equilibrium, shape_jacobian=None) -> Stiffness:
    """:class:`Stiffness` of ``eq`` from the exact shape Jacobian ``dR_s/dq_s`` (given, or computed
    here: the solvers' ``eq.shape_jacobian`` may be a Broyden approximation and is not used).

    ``M`` is Jacobi-scaled, ``M_s = S M S``, and factored ``M_s = U W U^T``; directions with
    ``W < MODE_CUTOFF max(W)`` (coordinates of a section shrunk to nearly zero length, which no
    longer change the strain field) are left out, so ``A = T^T H T`` with ``T = S U W^-1/2``.
    """
    H = shape_jacobian
    if H is None:
        model = static_model(eq.robot, eq.frame, eq.variant, gravity_key(eq.gravity))
        H = model.jacobian(eq.q, eq.tip_force, model.shape_cols)[model.n_act:, :]
    M = material_stiffness(eq.robot, insertions(eq.q_b))
    S = 1.0 / np.sqrt(np.diag(M))
    W, U = np.linalg.eigh(S[:, None] * M * S[None, :])
    keep = W > MODE_CUTOFF * W[-1]
    T = S[:, None] * U[:, keep] / np.sqrt(W[keep])
    A = T.T @ H @ T
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    sv = np.linalg.svd(A, compute_uv=False)
    conservative = is_conservative(eq)
    condition = float(W[-1] / W[0]) if W[0] > 0.0 else float("inf")
    return Stiffness(stiffness_ratio=float(w[0]), singular_ratio=float(sv[-1]), conservative=conservative,
                     stable=bool(w[0] > 0.0) if conservative else None, mode=T @ V[:, 0],
                     determinant_sign=int(np.sign(np.linalg.det(A))), material_condition=condition,
                     degenerate_modes=int(np.count_nonzero(~keep)))
