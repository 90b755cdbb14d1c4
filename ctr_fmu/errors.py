"""Errors raised by ctr-fmu.

Every invalid input raises :class:`InvalidInputError`, a ``ValueError`` that names the offending
field and the range it must lie in, so that a caller (or a co-simulation log) can say exactly what
was wrong.
"""

import math
import operator

import numpy as np

__all__ = ["InvalidInputError", "SolveFailure", "check_finite", "check_solver_limits", "check_vector", "first_nonfinite"]


class InvalidInputError(ValueError):
    """An input value outside its valid range.

    Attributes
    ----------
    field:
        Dotted name of the offending field (``"tube[1].outer_radius_mm"``, ``"q_b[0] (D1)"``).
    valid:
        Human-readable statement of the valid range.
    """

    def __init__(self, field: str, value, valid: str):
        self.field = field
        self.value = value
        self.valid = valid
        shown = value.item() if hasattr(value, "item") and getattr(value, "ndim", 1) == 0 else value
        super().__init__(f"invalid {field} = {shown!r}: must be {valid}")


class SolveFailure(RuntimeError):
    """A computation that could not produce a trustworthy answer (a build's warm-up solve, a
    required equilibrium); the message says which and with what residual. Solvers themselves
    do not raise it: they return a result with ``converged=False``."""


def check_finite(field: str, value: float) -> float:
    """Return ``float(value)`` or raise naming ``field`` if it is NaN, infinite or not a number
    (a boolean is not a number here: ``true`` in a file is a mistake, not 1)."""
    try:
        if isinstance(value, bool):
            raise TypeError
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(field, value, "a real number") from None
    if not math.isfinite(v):
        raise InvalidInputError(field, value, "finite (not NaN or infinite)")
    return v


def check_solver_limits(tol: float, max_iter: int, max_time: float) -> None:
    """A clear error unless ``tol > 0`` is finite, ``max_iter >= 1`` is an integer and
    ``max_time > 0`` s is finite: with a NaN tolerance nothing converges, with a NaN time limit
    there is none."""
    if not check_finite("tol", tol) > 0:
        raise InvalidInputError("tol", tol, "> 0")
    try:
        n = -1 if isinstance(max_iter, bool) else operator.index(max_iter)
    except TypeError:
        n = -1
    if n < 1:
        raise InvalidInputError("max_iter", max_iter, "an integer >= 1")
    if not check_finite("max_time", max_time) > 0:
        raise InvalidInputError("max_time", max_time, "> 0 s")


def first_nonfinite(values: list) -> int | None:
    """The index of the first NaN or infinite entry of a list of floats, or ``None``."""
    for k, v in enumerate(values):
        if not math.isfinite(v):
            return k
    return None


def check_vector(name: str, value, size: int) -> np.ndarray:
    """A finite float vector of the given size, or a clear error naming ``name``."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(name, value, f"{size} real numbers") from None
    if v.shape != (size,):
        raise InvalidInputError(name, np.shape(value), f"shape ({size},)")
    k = first_nonfinite(v.tolist())
    if k is not None:
        raise InvalidInputError(f"{name}[{k}]", v[k], "finite (not NaN or infinite)")
    return v
