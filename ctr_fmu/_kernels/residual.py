"""The static residual ``R(q) = K(q) - Q_e(q)`` (seed eqs. 13-14) and its exact Jacobian.

``R`` has n + 2N rows: D1..DN, a1..aN, then the shape rows. At equilibrium the shape rows vanish
and the first 2N give the base loads (docs/model.md §5.5): ``tau_Dj = -R[j - 1]``,
``tau_aj = R[N + j - 1]``.

``Q_e = J_tip^T [0; F_body] + Q_gravity`` where ``F_body`` is the tip force in the tip frame: the
given force for ``frame="local"`` (a follower load, the seed's), ``R_tip^T f`` for
``frame="spatial"``.

The Jacobian ``dR/dq`` is analytic by default (:mod:`ctr_fmu._kernels.tangent`: the forward frame sweep
and the backward wrench sweep differentiated by hand, all columns in one pass, exact for the
discrete model). ``method="complex_step"`` is the independent oracle: each column is
``Im R(q + i e_j 1e-30) / 1e-30``, exact to round-off (no truncation error, no cancellation) at the
cost of one complex residual per column. ``dR/dF`` is exact and linear: ``-J_tip^T [0; I]``
(times ``R_tip^T`` in the spatial frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError, check_vector
from ..model.conventions import check_frame, check_variant
from ..model.robot import Robot
from ._jit import njit
from .buffers import aligned_zeros
from .elastic import elastic_force
from .elastic_tangent import add_grid_stiffness
from .kinematics import forward_kinematics, generalised_force, tip_jacobian, trajectory_width
from .layout import IP_NT, WORK_WIDTH, ModelArrays, model_arrays
from .tangent import jacobian_workspace, residual_jacobian

JACOBIAN_METHODS = ("analytic", "complex_step")
_CS_STEP = 1e-30
TRAJ_WIDTH = trajectory_width()
WS_ROWS = 24  # work (4), work2 (4), dth, Q, W, tmp (11), th0, stq


def residual_workspace(nq: int, dtype=float) -> np.ndarray:
    """Scratch rows of :func:`evaluate` (and of the tip Jacobian), for ``nq`` coordinates, on a cache
    line (:mod:`ctr_fmu._kernels.buffers`)."""
    return aligned_zeros((WS_ROWS, max(nq, WORK_WIDTH)), dtype=dtype)


@njit
def evaluate(q, force, spatial, grav, variant_energy, ip, fp, R, frames, traj, ws):
    """Fill ``R`` (nq) and the node ``frames``; return the elastic energy E.

    ``traj`` is the per-step record of :func:`~ctr_fmu._kernels.kinematics.forward_kinematics`, ``ws`` a
    :func:`residual_workspace` of q's dtype.
    """
    nq = q.shape[0]
    work = ws[0:4]
    dth = ws[8]
    Q = ws[9]
    W = ws[10]
    E = elastic_force(q, ip, fp, variant_energy, R, work, ws[4:8], dth, ws[22], ws[23])
    forward_kinematics(q, ip, fp, frames, traj, work)
    nf = frames.shape[0]
    for a in range(3):
        W[a] = 0.0
        if spatial:  # f_body = R_tip^T f
            W[3 + a] = frames[nf - 1, 0, a] * force[0] + frames[nf - 1, 1, a] * force[1] + frames[nf - 1, 2, a] * force[2]
        else:
            W[3 + a] = force[a]
    generalised_force(q, ip, fp, W, grav, frames, traj, Q, work, ws[11:22], dth)
    for i in range(nq):
        R[i] -= Q[i]
    return E


@njit
def evaluate_with_force_jacobian(q, force, spatial, grav, variant_energy, ip, fp, R, frames, traj, B, ws):
    """:func:`evaluate`, and ``B = dR/dF`` (nq x 3, the force in the frame ``spatial`` names):
    ``-J_tip^T [0; f_body(e_b)]`` for each unit force ``e_b``, by three backward sweeps on the
    frames just computed. Returns the elastic energy."""
    nq = q.shape[0]
    E = evaluate(q, force, spatial, grav, variant_energy, ip, fp, R, frames, traj, ws)
    nf = frames.shape[0]
    tmp = ws[11:22]
    W = tmp[9]
    zero = tmp[10, :3]
    Q = ws[9]
    for b in range(3):
        for a in range(3):
            zero[a] = 0.0
            W[a] = 0.0
            if spatial:  # f_body = R_tip^T e_b
                W[3 + a] = frames[nf - 1, b, a]
            else:
                W[3 + a] = 1.0 if a == b else 0.0
        generalised_force(q, ip, fp, W, zero, frames, traj, Q, ws[0:4], tmp, ws[8])
        for i in range(nq):
            B[i, b] = -Q[i]
    return E


@njit(allocates=True)
def jacobian_columns(q, force, spatial, grav, variant_energy, ip, fp, cols, jac, n_frames, ws):
    """``jac[:, k] = dR/dq[cols[k]]`` by complex steps of :func:`evaluate` (``ws``: complex)."""
    nq = q.shape[0]
    qc = q.astype(np.complex128)
    Rc = np.zeros(nq, dtype=np.complex128)
    fc = np.zeros((n_frames, 4, 4), dtype=np.complex128)
    tc = np.zeros((n_frames - ip[IP_NT], TRAJ_WIDTH), dtype=np.complex128)
    for k in range(cols.shape[0]):
        j = cols[k]
        qc[j] = q[j] + 1j * _CS_STEP
        evaluate(qc, force, spatial, grav, variant_energy, ip, fp, Rc, fc, tc, ws)
        qc[j] = q[j]
        for i in range(nq):
            jac[i, k] = Rc[i].imag / _CS_STEP


@dataclass
class Evaluation:
    """One residual evaluation: the residual, elastic energy, tip frame and Jacobian, node frames."""

    R: np.ndarray
    energy: float
    g_tip: np.ndarray
    J_tip: np.ndarray
    frames: np.ndarray


class StaticModel:
    """A robot's residual with preallocated buffers, for one load setting.

    ``StaticModel(robot, frame, variant, gravity)`` is what every solver holds: the residual, its
    Jacobian columns and the tip-force derivative, all without re-packing the robot.
    """

    def __init__(self, robot: Robot, frame: str = "local", variant: str = "energy", gravity=None):
        self.robot = robot
        self.arrays: ModelArrays = model_arrays(robot)
        self.spatial = check_frame(frame)
        self.frame = frame
        self.variant_energy = check_variant(variant)
        self.variant = variant
        self.gravity = np.zeros(3) if gravity is None else check_vector("gravity", gravity, 3)
        nq = self.arrays.nq
        self.n_act = self.arrays.n_act  # q_b = [D1..DN, a1..aN]: the base rows of R come first
        n_frames = self.arrays.n_frames
        self._R = aligned_zeros(nq)
        self._J = aligned_zeros((6, nq))
        self._frames = aligned_zeros((n_frames, 4, 4))
        self._traj = aligned_zeros((n_frames - self.arrays.n_tubes, TRAJ_WIDTH))
        self._ws = residual_workspace(nq)
        self._jac = aligned_zeros((nq, nq))
        self._jac_ws = jacobian_workspace(nq, n_frames, self.arrays.n_tubes, WORK_WIDTH)
        self.shape_cols = np.arange(self.n_act, nq, dtype=np.int64)
        self.all_cols = np.arange(nq, dtype=np.int64)

    @property
    def nq(self) -> int:
        return self.arrays.nq

    @property
    def buffers(self) -> tuple:
        """``(R, frames, traj, ws)``: the preallocated buffers every evaluation writes (the residual,
        the node frames, the per-step record, the scratch rows), for the compiled loops of
        :mod:`ctr_fmu._kernels.warm`; their contents are those of the last evaluation."""
        return self._R, self._frames, self._traj, self._ws

    def evaluate(self, q: np.ndarray, force: np.ndarray, load_scale: float = 1.0) -> Evaluation:
        """Residual and kinematics at ``q`` for tip force ``load_scale * force`` (N, in
        ``self.frame``) and gravity ``load_scale * self.gravity``."""
        a = self.arrays
        ws = self._ws
        force_s, gravity_s = self._scaled_loads(force, load_scale)
        E = evaluate(q, force_s, self.spatial, gravity_s, self.variant_energy, a.ip, a.fp, self._R, self._frames,
                     self._traj, ws)
        R = self._R.copy()
        # the frames and the per-step record are those of q already: only the six backward sweeps
        tip_jacobian(q, a.ip, a.fp, self._frames, self._traj, self._J, ws[0:4], ws[11:22], ws[8])
        return Evaluation(R, float(E), self._frames[-1].copy(), self._J.copy(), self._frames.copy())

    def evaluate_loads(self, q: np.ndarray, force: np.ndarray) -> tuple[Evaluation, np.ndarray]:
        """The residual, energy and frames at ``q`` under the full load, and ``dR/dF`` (nq x 3),
        by :func:`evaluate_with_force_jacobian` (three backward sweeps instead of the tip
        Jacobian's six). The evaluation's ``J_tip`` is ``None``."""
        a = self.arrays
        B = np.empty((self.nq, 3))
        E = evaluate_with_force_jacobian(q, force, self.spatial, self.gravity, self.variant_energy, a.ip, a.fp,
                                         self._R, self._frames, self._traj, B, self._ws)
        return Evaluation(self._R.copy(), float(E), self._frames[-1].copy(), None, self._frames.copy()), B

    def residual(self, q: np.ndarray, force: np.ndarray, load_scale: float = 1.0) -> np.ndarray:
        """R(q) for tip force and gravity scaled by ``load_scale``."""
        a = self.arrays
        force_s, gravity_s = self._scaled_loads(force, load_scale)
        evaluate(q, force_s, self.spatial, gravity_s, self.variant_energy, a.ip, a.fp, self._R, self._frames,
                 self._traj, self._ws)
        return self._R.copy()

    def _scaled_loads(self, force: np.ndarray, load_scale: float) -> tuple[np.ndarray, np.ndarray]:
        """``(load_scale * force, load_scale * gravity)`` as float arrays, without new arrays at full load."""
        if load_scale == 1.0 and isinstance(force, np.ndarray) and force.dtype == np.float64:
            return force, self.gravity
        return load_scale * np.asarray(force, dtype=float), load_scale * self.gravity

    def jacobian(self, q: np.ndarray, force: np.ndarray, cols=None, load_scale: float = 1.0,
                 method: str = "analytic") -> np.ndarray:
        """``dR/dq[:, cols]`` (default: all columns), exact to round-off; ``method`` is "analytic"
        (all columns in one pass) or "complex_step" (one complex residual per column, the oracle)."""
        if method not in JACOBIAN_METHODS:
            raise InvalidInputError("method", method, f"one of {JACOBIAN_METHODS}")
        a = self.arrays
        if method == "analytic":
            force_s, gravity_s = self._scaled_loads(force, load_scale)
            if residual_jacobian(q, force_s, self.spatial, gravity_s, self.variant_energy, a.ip, a.fp, self._frames,
                                 self._traj, self._jac, *self._jac_ws):
                return self._jac.copy() if cols is None else self._jac[:, np.asarray(cols, dtype=np.int64)]
            # overflow far outside the model's range (strains ~1e15 1/m, a diverging iterate): the
            # complex step carries its derivatives scaled by 1e-30 and stays finite longer
        cols = self.all_cols if cols is None else np.asarray(cols, dtype=np.int64)
        jac = np.zeros((self.nq, cols.size))
        jacobian_columns(q, load_scale * force, self.spatial, load_scale * self.gravity, self.variant_energy,
                         a.ip, a.fp, cols, jac, self._frames.shape[0], residual_workspace(self.nq, np.complex128))
        return jac

    def moved_grid_jacobian(self, jacobian: np.ndarray, q_b_from: np.ndarray, q_b_to: np.ndarray, row: int = 0,
                            scale: float = 1.0) -> np.ndarray:
        """A Jacobian taken at the base ``q_b_from`` carried to ``q_b_to``: its block ``dR_s/dq_s`` (the
        rows from ``row`` on, the first columns; times ``scale``) plus the change of the part of
        dK/dq that depends on the insertions alone (the stiffness sums of
        :func:`~ctr_fmu._kernels.elastic_tangent.add_grid_stiffness`), most of what a move of the grid
        changes in it. A new array; the same one where the insertions are equal. For the start of a
        warm solve, whose iterations correct the rest (docs/model.md §6.7)."""
        n = self.arrays.n_tubes
        if q_b_from[:n].tolist() == q_b_to[:n].tolist():
            return jacobian
        a = self.arrays
        out = np.array(jacobian, dtype=float, order="C")
        ws = self._jac_ws
        add_grid_stiffness(q_b_to, q_b_from, a.ip, a.fp, scale, out, row, self.n_act, ws[4][0], ws[4][1], ws[3])
        return out

    def force_jacobian(self, evaluation: Evaluation) -> np.ndarray:
        """``dR/dF`` (nq x 3) at an evaluation: ``-J_tip[3:]^T`` (local) or ``-J_tip[3:]^T R^T`` (spatial)."""
        Jl = evaluation.J_tip[3:, :].T
        if self.spatial:
            return -Jl @ evaluation.g_tip[:3, :3].T
        return -Jl
