"""Project exceptions. They subclass the built-ins so callers can catch ``ValueError``."""


class ParameterError(ValueError):
    """A parameter set has a bad field; the message names the set, the field and the value."""


class InputRangeError(ValueError):
    """A run-time input is outside its valid range (or not finite); the message names it."""


def finite(value, what: str, unit: str = "") -> float:
    """``value`` as a float; :class:`InputRangeError` naming ``what`` if it is not finite.

    ``what`` names the quantity and its owner, e.g. ``"drive dipper: command u"``.
    """
    import math

    u = f" {unit}" if unit else ""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputRangeError(f"{what} = {value!r}{u} is not a real number") from None
    if not math.isfinite(v):
        raise InputRangeError(f"{what} = {v!r}{u} is not finite")
    return v
