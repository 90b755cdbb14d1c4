"""Errors raised by ctr-fmu.

Every invalid input raises :class:`InvalidInputError`, a ``ValueError`` that names the offending
field and the range it must lie in, so that a caller (or a co-simulation log) can say exactly what
was wrong.
"""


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


def check_finite(field: str, value: float) -> float:
    """Return ``float(value)`` or raise naming ``field`` if it is NaN, infinite or not a number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(field, value, "a real number") from None
    if v != v or v in (float("inf"), float("-inf")):
        raise InvalidInputError(field, value, "finite (not NaN or infinite)")
    return v
