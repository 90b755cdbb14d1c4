"""Flat numeric layout of a robot for the compiled kernels (Pinocchio's "Data" side).

:func:`model_arrays` turns an immutable :class:`~ctr_fmu.model.robot.Robot` of N tubes into an
integer array ``ip`` and a float array ``fp`` that every kernel reads; the index constants below
name their entries. The generalised coordinates are ``q = [D1..DN, a1..aN, blocks]``
(docs/model.md §2.4, docs/ntubes.md §5): the 2N sections, proximal to distal, each hold one block
per tube in them, the section's backbone (outermost tube) first. Outside the guide the backbone's
block is a full Kirchhoff block (torsion, bending y, bending z), inside the guide a torsion block;
each inner tube carries a relative twist rate block. Each mode has ``order + 1`` coefficients. For
two tubes the blocks are ``q21, q12, qt2, q13, qt3, q24``.

The **section table** gives for each section its backbone tube, its first block, its steps and
functions per mode, and its two ends as affine functions of D in the spatial arc length ``x``
(from the orifice, negative in the guide): ``x = c0 + sum_j c_j Dj``. Tube t's material abscissa
at ``x`` is ``X_t = x + D_t``. The **angle table** holds the relative twist angles as sums of
antiderivative terms of 1-mode blocks at material abscissae affine in D (:func:`angle_expressions`):
the orifice roll, the angle base ``A`` of each inner tube in each exterior section and the
interface angle at the end of each tube but the innermost.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import InvalidInputError
from ..model.robot import MAX_BASIS_ORDER, MAX_PRECURVATURE_TERMS, MAX_TUBES, Robot
from ._jit import njit
from .bases import basis_id

MAX_SECTIONS = 2 * MAX_TUBES
M_MAX = MAX_BASIS_ORDER + 1  # basis functions per mode, at most
MAX_BLOCKS = MAX_TUBES * (MAX_TUBES + 1)  # N (N + 1) blocks: N (N + 1) / 2 in the guide and as many outside
MAX_ANGLES = 1 + MAX_TUBES * (MAX_TUBES - 1) // 2 + MAX_TUBES - 1  # orifice roll, A_{p,t}, interfaces

# ip entries
IP_KIND = 0
IP_NT = 1  # number of tubes N
IP_TERM_IP = 2  # start of the angle terms' block ids in ip
IP_TERM_FP = 3  # start of the angle terms' coefficients in fp
IP_M = 4  # per section: functions per mode
IP_N = IP_M + MAX_SECTIONS  # per section: grid steps
IP_SBB = IP_N + MAX_SECTIONS  # per section: backbone tube (0-based)
IP_SB0 = IP_SBB + MAX_SECTIONS  # per section: its first block (the backbone's)
IP_OFF = IP_SB0 + MAX_SECTIONS  # per block: offset in q
IP_BSEC = IP_OFF + MAX_BLOCKS  # per block: section
IP_BW = IP_BSEC + MAX_BLOCKS  # per block: strain modes (1 or 3)
IP_EXA = IP_BW + MAX_BLOCKS  # angle index of A_{p,t}: IP_EXA + p MAX_TUBES + t
IP_EXI = IP_EXA + MAX_TUBES * MAX_TUBES  # angle index of the interface angle at the end of tube p
IP_EX = IP_EXI + MAX_TUBES  # per angle: first term, number of terms
IP_PCN = IP_EX + 2 * MAX_ANGLES  # per tube: terms of its precurvature polynomial, up to the last nonzero
IP_SIZE = IP_PCN + MAX_TUBES  # then the terms' block ids

# fp entries
TUBE_STRIDE = 3
FP_TUBE = 0  # per tube: GJ, EI, mass per length
FP_GJ, FP_EI, FP_MU = range(3)
FP_C = FP_TUBE + TUBE_STRIDE * MAX_TUBES  # block centres
FP_S = FP_C + MAX_BLOCKS  # block scales
FP_PC = FP_S + MAX_BLOCKS  # per tube: straight_length, cos and sin of the plane angle, the coefficients
PC_STRIDE = 3 + MAX_PRECURVATURE_TERMS
AFF = 1 + MAX_TUBES  # an affine function of D: c0, c_1..c_N
FP_SEC = FP_PC + PC_STRIDE * MAX_TUBES  # per section: start then end, each AFF entries
FP_EXA = FP_SEC + 2 * AFF * MAX_SECTIONS  # per angle: its coefficients of a1..aN
FP_SIZE = FP_EXA + MAX_TUBES * MAX_ANGLES  # then the terms: sign, then the affine abscissa (AFF)
TERM_STRIDE = 1 + AFF

WORK_WIDTH = MAX_BASIS_ORDER + 2  # columns of a basis workspace (the size limits come from model.robot)

MIN_SCALE = 5e-3  # m: floor of a block's half-width when its nominal section is (nearly) empty


def block_table(n: int) -> tuple[tuple[str, int, int, int], ...]:
    """``(name, section, tube, modes)`` of every block of an n-tube robot, in q order (0-based
    sections and tubes; module docstring). A backbone's block is ``q{tube}{section}``, an inner
    tube's relative twist ``qt{section}`` when it is its section's only inner tube, else
    ``qt{tube}{section}`` (1-based numbers)."""
    out = []
    for s in range(2 * n):
        b = section_backbone(n, s)
        for t in range(b, n):
            if t == b:
                name = f"q{t + 1}{s + 1}"
            else:
                name = f"qt{s + 1}" if n - b == 2 else f"qt{t + 1}{s + 1}"
            out.append((name, s, t, 3 if (t == b and s >= n) else 1))
    return tuple(out)


def section_backbone(n: int, s: int) -> int:
    """The backbone (outermost tube, 0-based) of section s: tube ``n - 1 - s`` in the guide, ``s - n`` outside."""
    return n - 1 - s if s < n else s - n


def section_ends(n: int, s: int, lengths) -> tuple[np.ndarray, np.ndarray]:
    """The spatial ends of section s as affine functions of D, ``[c0, c_1..c_n]`` each: guide section
    of backbone o from ``-D_o`` to ``-D_{o-1}`` (the orifice for o = 0); exterior section of backbone p
    from ``L_{p-1} - D_{p-1}`` (the orifice for p = 0) to ``L_p - D_p`` (docs/ntubes.md §2)."""
    a = np.zeros(1 + n)
    e = np.zeros(1 + n)
    b = section_backbone(n, s)
    if s < n:
        a[1 + b] = -1.0
        if b > 0:
            e[1 + b - 1] = -1.0
    else:
        if b > 0:
            a[0] = lengths[b - 1]
            a[1 + b - 1] = -1.0
        e[0] = lengths[b]
        e[1 + b] = -1.0
    return a, e


def section_interval(n: int, s: int, lengths, D) -> tuple[float, float]:
    """The spatial ends of section s at the insertions ``D`` (m): :func:`section_ends` evaluated."""
    a, e = section_ends(n, s, lengths)
    D = np.asarray(D, dtype=float)
    return float(a[0] + a[1:] @ D), float(e[0] + e[1:] @ D)


class _Angle:
    """A relative twist angle as ``sum_j c_j aj + sum sign Psi_block(X) . q_block`` with X affine in D."""

    def __init__(self, n: int):
        self.a = np.zeros(n)
        self.terms: dict = {}

    def add(self, other: _Angle, sign: float) -> _Angle:
        self.a += sign * other.a
        for key, v in other.terms.items():
            self._put(key, sign * v)
        return self

    def antiderivative(self, sign: float, block: int, tube: int, x: np.ndarray) -> _Angle:
        """Add ``sign Psi_block(X_tube) . q_block`` at the spatial point ``x`` (affine in D)."""
        c = x.copy()
        c[1 + tube] += 1.0
        self._put((block, tuple(c)), sign)
        return self

    def _put(self, key, v):
        w = self.terms.get(key, 0.0) + v
        if w == 0.0:
            self.terms.pop(key, None)
        else:
            self.terms[key] = w

    def copy(self) -> _Angle:
        out = _Angle(len(self.a))
        return out.add(self, 1.0)


def angle_expressions(n: int, lengths) -> tuple[list, dict, list]:
    """The orifice roll, the angle bases ``A[(p, t)]`` and the interface angles ``I[p]`` of an n-tube
    robot (docs/ntubes.md §5.2). In the guide a tube's absolute roll grows with the backbone's
    torsion plus its own relative twist rate; at the orifice ``theta_t = phi_t - phi_1``; in exterior
    section p, ``theta_t(X_t) = A[(p, t)] + Psi(X_t) . q``; at the end of tube p the angles become
    relative to tube p + 1: ``theta_t - theta_{p+1}``, and ``I[p] = theta_{p+1}`` rotates the frame."""
    blocks = block_table(n)
    index = {(s, t): k for k, (_, s, t, _) in enumerate(blocks)}
    ends = [section_ends(n, s, lengths) for s in range(2 * n)]
    phi = [_Angle(n) for _ in range(n)]
    for t in range(n):
        phi[t].a[t] = 1.0
    for s in range(n):
        o = section_backbone(n, s)
        xa, xb = ends[s]
        for t in range(o, n):
            phi[t].antiderivative(1.0, index[(s, o)], o, xb).antiderivative(-1.0, index[(s, o)], o, xa)
            if t > o:
                phi[t].antiderivative(1.0, index[(s, t)], t, xb).antiderivative(-1.0, index[(s, t)], t, xa)
    theta = {t: phi[t].copy().add(phi[0], -1.0) for t in range(1, n)}
    A = {}
    I = []
    for p in range(n):
        s = n + p
        xa, xb = ends[s]
        end = {}
        for t in range(p + 1, n):
            A[(p, t)] = theta[t].copy().antiderivative(-1.0, index[(s, t)], t, xa)
            end[t] = A[(p, t)].copy().antiderivative(1.0, index[(s, t)], t, xb)
        if p < n - 1:
            I.append(end[p + 1])
            theta = {t: end[t].copy().add(end[p + 1], -1.0) for t in range(p + 2, n)}
    return [phi[0]], A, I


@dataclass(frozen=True)
class ModelArrays:
    """The compiled kernels' view of a robot, plus the block bookkeeping for Python code."""

    ip: np.ndarray
    fp: np.ndarray
    nq: int
    n_tubes: int
    block_slices: tuple[slice, ...]
    block_names: tuple[str, ...]
    block_sections: tuple[int, ...]
    block_widths: tuple[int, ...]
    n_frames: int  # node frames of the exterior sections (their steps + 1 each)

    @property
    def n_act(self) -> int:
        return 2 * self.n_tubes

    @property
    def n_shape(self) -> int:
        return self.nq - self.n_act


def check_gvs_robot(robot: Robot) -> None:
    """Refuse a robot the kernels cannot pack: more than ``MAX_TUBES`` tubes (the robot's own
    validation refuses it too; called first by the entry points that check ``q_b``-shaped inputs)."""
    if isinstance(robot, Robot) and not 2 <= len(robot.tubes) <= MAX_TUBES:  # other types: validate_q_b names them
        raise InvalidInputError("robot.tubes", f"{len(robot.tubes)} tubes", f"2 to {MAX_TUBES} tubes (MAX_TUBES)")


def _affine(fp, at, c):
    fp[at:at + len(c)] = c


@lru_cache(maxsize=64)
def model_arrays(robot: Robot) -> ModelArrays:
    """Pack ``robot`` (cached per robot: robots are immutable and hashable); :func:`check_gvs_robot` first."""
    check_gvs_robot(robot)
    n = robot.n_tubes
    disc = robot.discretisation
    m = [o + 1 for o in disc.basis_order]
    lengths = [t.length for t in robot.tubes]
    blocks = block_table(n)
    roll, A, I = angle_expressions(n, lengths)
    angles = roll + [A[(p, t)] for p in range(n) for t in range(p + 1, n)] + I
    n_terms = sum(len(e.terms) for e in angles)
    ip = np.zeros(IP_SIZE + n_terms, dtype=np.int64)
    fp = np.zeros(FP_SIZE + TERM_STRIDE * n_terms)
    ip[IP_KIND] = basis_id(disc.basis)
    ip[IP_NT] = n
    ip[IP_M:IP_M + 2 * n] = m
    ip[IP_N:IP_N + 2 * n] = disc.steps
    off = 2 * n
    slices = []
    first = {}
    for b, (_, s, _, width) in enumerate(blocks):
        first.setdefault(s, b)
        ip[IP_OFF + b] = off
        ip[IP_BSEC + b] = s
        ip[IP_BW + b] = width
        slices.append(slice(off, off + width * m[s]))
        off += width * m[s]
    d_nom = np.asarray(robot.nominal_d)
    for s in range(2 * n):
        ip[IP_SBB + s] = section_backbone(n, s)
        ip[IP_SB0 + s] = first[s]
        xa, xb = section_ends(n, s, lengths)
        _affine(fp, FP_SEC + 2 * AFF * s, xa)
        _affine(fp, FP_SEC + 2 * AFF * s + AFF, xb)
    for b, (_, s, t, _) in enumerate(blocks):
        lo, hi = (x + d_nom[t] for x in section_interval(n, s, lengths, d_nom))
        fp[FP_C + b] = 0.5 * (lo + hi)
        fp[FP_S + b] = max(0.5 * (hi - lo), MIN_SCALE)
    for j, tube in enumerate(robot.tubes):
        base = FP_TUBE + TUBE_STRIDE * j
        fp[base + FP_GJ] = tube.torsional_stiffness
        fp[base + FP_EI] = tube.bending_stiffness
        fp[base + FP_MU] = tube.mass_per_length
        base = FP_PC + PC_STRIDE * j
        pc = tube.precurvature
        fp[base] = pc.straight_length
        fp[base + 1] = np.cos(pc.plane_angle)
        fp[base + 2] = np.sin(pc.plane_angle)
        fp[base + 3:base + 3 + len(pc.coefficients)] = pc.coefficients
        ip[IP_PCN + j] = len(np.trim_zeros(np.asarray(pc.coefficients, dtype=float), "b"))
    k = 0
    for p in range(n):
        for t in range(p + 1, n):
            ip[IP_EXA + p * MAX_TUBES + t] = 1 + k
            k += 1
    for p in range(n - 1):
        ip[IP_EXI + p] = 1 + k + p
    ip[IP_TERM_IP] = IP_SIZE
    ip[IP_TERM_FP] = FP_SIZE
    term = 0
    for e, angle in enumerate(angles):
        ip[IP_EX + 2 * e] = term
        ip[IP_EX + 2 * e + 1] = len(angle.terms)
        fp[FP_EXA + MAX_TUBES * e:FP_EXA + MAX_TUBES * e + n] = angle.a
        for (block, c), sign in sorted(angle.terms.items()):
            ip[IP_SIZE + term] = block
            fp[FP_SIZE + TERM_STRIDE * term] = sign
            _affine(fp, FP_SIZE + TERM_STRIDE * term + 1, np.asarray(c))
            term += 1
    n_frames = sum(disc.steps[n + p] + 1 for p in range(n))
    return ModelArrays(ip=ip, fp=fp, nq=int(off), n_tubes=n, block_slices=tuple(slices),
                       block_names=tuple(b[0] for b in blocks), block_sections=tuple(b[1] for b in blocks),
                       block_widths=tuple(b[3] for b in blocks), n_frames=int(n_frames))


@njit(inline="always")
def tube_constant(fp, tube, which):
    """``FP_GJ``, ``FP_EI`` or ``FP_MU`` of ``tube`` (0-based, outermost first)."""
    return fp[FP_TUBE + TUBE_STRIDE * tube + which]


@njit(inline="always")
def affine_value(fp, at, q, n):
    """``c0 + sum_j c_j q[j]`` of the affine function stored at ``fp[at:]``."""
    v = fp[at] + 0.0 * q[0]
    for j in range(n):
        v += fp[at + 1 + j] * q[j]
    return v


@njit(inline="always")
def section_span(q, ip, fp, s):
    """``(x_a, x_b)``: the spatial ends of section s at q (module docstring)."""
    n = ip[IP_NT]
    at = FP_SEC + 2 * AFF * s
    return affine_value(fp, at, q, n), affine_value(fp, at + AFF, q, n)


@njit(inline="always")
def point_rate(fp, s, f, tube, j):
    """``dX/dD_j`` of tube's material point at the fraction ``f`` of section s (its grid moves with D):
    ``dx_a/dD_j + f (dx_b/dD_j - dx_a/dD_j) + [tube == j]``."""
    at = FP_SEC + 2 * AFF * s + 1 + j
    r = fp[at] + f * (fp[at + AFF] - fp[at])
    return r + 1.0 if tube == j else r


@njit(inline="always")
def length_rate(fp, s, j):
    """``d(x_b - x_a)/dD_j`` of section s."""
    at = FP_SEC + 2 * AFF * s + 1 + j
    return fp[at + AFF] - fp[at]


@njit(inline="always")
def precurvature_derivatives(ip, fp, tube, X):
    """``(k_y, k_z, dk_y/dX, dk_z/dX, d2k_y/dX2, d2k_z/dX2)`` of ``tube`` (0-based, outermost first) at
    its material abscissa X: Horner's scheme over the polynomial's terms up to its last nonzero one
    (``ip[IP_PCN + tube]``), the value and both derivatives in one pass."""
    base = FP_PC + PC_STRIDE * tube
    s = X - fp[base]
    if s.real < 0.0:
        z = 0.0 * s
        return z, z, z, z, z, z
    k = 0.0 * s
    dk = 0.0 * s
    ddk = 0.0 * s
    for i in range(ip[IP_PCN + tube] - 1, -1, -1):
        ddk = ddk * s + 2.0 * dk
        dk = dk * s + k
        k = k * s + fp[base + 3 + i]
    ca = fp[base + 1]
    sa = fp[base + 2]
    return -sa * k, ca * k, -sa * dk, ca * dk, -sa * ddk, ca * ddk


@njit(inline="always")
def precurvature(ip, fp, tube, X):
    """``(k_y, k_z, dk_y/dX, dk_z/dX)`` of ``tube`` at X (:func:`precurvature_derivatives`)."""
    ky, kz, dky, dkz, _, _ = precurvature_derivatives(ip, fp, tube, X)
    return ky, kz, dky, dkz


VECTOR_WIDTH = 8  # doubles per padded group of local columns (docs/benchmarks.md, session 10)


def vector_padded(nl):
    """``nl`` rounded up to a multiple of ``VECTOR_WIDTH``: the length of the derivative kernels'
    loops over a step's local columns, and so their workspaces' width. The columns beyond nl hold
    zeros and are never scattered. LLVM runs a loop's vector body over 8 or 16 doubles at a time (on
    an AVX-512 machine) and the remainder one column at a time, so a loop over 14 columns took longer
    than one over 16 (docs/benchmarks.md, session 10)."""
    return (nl + VECTOR_WIDTH - 1) // VECTOR_WIDTH * VECTOR_WIDTH


padded_width = njit(inline="always")(vector_padded)  # the same, for the compiled kernels
