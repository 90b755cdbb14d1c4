"""The actuation readings and their noise (docs/estimation.md): the 2N base loads
``tau_b = signs(N) * R[:2N]`` (seed eq. 13, docs/model.md §5.5), their standard deviations, the scaled
misfit of each method and the linearised response of the readings to the tip force along the
equilibrium manifold (the sensitivity ``G`` of the constrained Gauss-Newton step)."""

from __future__ import annotations

import numpy as np

from .._kernels.residual import StaticModel
from ..errors import InvalidInputError, check_vector

__all__ = ["DEFAULT_READING_STD", "LEVER_ARM", "READINGS", "SIGN", "checked_reading_std", "linearise", "measured",
           "reading_names", "reading_rows", "reading_std", "reading_target", "sensitivity", "signs"]

LEVER_ARM = 0.01  # m: default ratio of torque to force reading noise


def reading_names(n_tubes: int = 2) -> tuple[str, ...]:
    """``("tau_D1_N", ..., "tau_DN_N", "tau_a1_Nm", ..., "tau_aN_Nm")``: the 2N readings."""
    return tuple(f"tau_D{j + 1}_N" for j in range(n_tubes)) + tuple(f"tau_a{j + 1}_Nm" for j in range(n_tubes))


def signs(n_tubes: int = 2) -> np.ndarray:
    """``tau_b = signs(N) * R[:2N]`` (docs/model.md §5.5): -1 on the N insertion rows, +1 on the N rotations."""
    return np.concatenate([-np.ones(n_tubes), np.ones(n_tubes)])


def reading_std(noise_n: float, lever_arm: float = LEVER_ARM, n_tubes: int = 2) -> np.ndarray:
    """Reading noise: ``noise_n`` N on the N forces, ``noise_n * lever_arm`` N m on the N torques."""
    return np.concatenate([np.full(n_tubes, float(noise_n)), np.full(n_tubes, noise_n * lever_arm)])


READINGS = reading_names(2)
DEFAULT_READING_STD = reading_std(0.01)  # two tubes; ``reading_std(0.01, n_tubes=N)`` for N
SIGN = signs(2)


def checked_reading_std(values, n_tubes: int = 2) -> np.ndarray:
    """The 2N readings' standard deviations (N..., N m...), checked; the default (0.01 N, 1e-4 N m) when ``None``."""
    if values is None:
        return reading_std(0.01, LEVER_ARM, n_tubes)
    s = check_vector("reading_std", values, 2 * n_tubes)
    bad = np.flatnonzero(s <= 0)
    if bad.size:
        raise InvalidInputError(f"reading_std[{bad[0]}]", s[bad[0]], "> 0")
    return s


def measured(method, tau_b, sigma):
    """The scaled misfit as a function of the base rows ``R[:2N]``: all 2N readings for "lm"; for
    "summed" the sum of the N insertion forces and the N torques (seed eq. 15, docs/model.md §5.6)."""
    n = len(tau_b) // 2
    if method == "lm":
        sign = signs(n)
        return lambda Rb: (sign * Rb - tau_b) / sigma
    target = np.concatenate([[np.sum(tau_b[:n])], tau_b[n:]])
    scale = np.concatenate([[np.sqrt(np.sum(sigma[:n] ** 2))], sigma[n:]])
    return lambda Rb: (np.concatenate([[-np.sum(Rb[:n])], Rb[n:2 * n]]) - target) / scale


def reading_target(method, tau_b, sigma):
    """``t`` with ``measured(method, tau_b, sigma)(R_b) = reading_rows(method, sigma) @ R_b - t``:
    the scaled misfit as an affine map of the base rows, for the compiled warm loops."""
    n = len(tau_b) // 2
    if method == "lm":
        return np.asarray(tau_b, dtype=float) / sigma
    return np.concatenate([[np.sum(tau_b[:n]) / np.sqrt(np.sum(sigma[:n] ** 2))], tau_b[n:] / sigma[n:]])


def reading_rows(method, sigma):
    """Matrix mapping ``R[:2N]`` increments to scaled reading increments (2N rows for "lm", N + 1 for "summed")."""
    n = len(sigma) // 2
    if method == "lm":
        return np.diag(signs(n) / sigma)
    rows = np.zeros((n + 1, 2 * n))
    rows[0, :n] = -1.0 / np.sqrt(np.sum(sigma[:n] ** 2))  # the summed insertion force
    rows[1:, n:] = np.diag(1.0 / sigma[n:])
    return rows


def linearise(solve_shape_rows, A, B, R, P):
    """The constrained Gauss-Newton linearisation (module docstring): with the shape rows held,
    ``dq = u + V dF`` with ``u = -A_s^{-1} R_s``, ``V = -A_s^{-1} B_s``; the scaled readings then
    change by ``P A_b u + G dF`` with ``G = P (B_b + A_b V)``. ``solve_shape_rows(X)`` returns
    ``A_s^{-1} X``. Returns ``(u, V, G, P A_b u)``."""
    nb = P.shape[1]
    rhs = solve_shape_rows(np.column_stack([R[nb:], B[nb:]]))
    u, V = -rhs[:, 0], -rhs[:, 1:]
    return u, V, P @ (B[:nb] + A[:nb] @ V), P @ (A[:nb] @ u)


def sensitivity(model: StaticModel, q, F, method, sigma) -> np.ndarray:
    """``G`` at (q, F): the scaled readings' response to F along equilibria, from the exact Jacobian."""
    A = model.jacobian(q, F, model.shape_cols)
    ev = model.evaluate(q, F)
    return linearise(lambda X: np.linalg.solve(A[model.n_act:], X), A, model.force_jacobian(ev), ev.R,
                      reading_rows(method, sigma))[2]
