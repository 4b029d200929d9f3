"""Project exceptions. They subclass the built-ins so callers can catch ``ValueError``."""


class ParameterError(ValueError):
    """A parameter set has a bad field; the message names the set, the field and the value."""


class InputRangeError(ValueError):
    """A run-time input is outside its valid range (or not finite); the message names it."""
