"""Declarative, checked parameter fields for frozen dataclasses.

Every thesis parameter is a dataclass field made with :func:`param`, which records its unit,
its source (table or equation of the thesis, or a reading of ``docs/model-notes.md``) and its
admissible range.
:class:`Checked` validates every such field in ``__post_init__`` and raises
:class:`~components.errors.ParameterError` naming the class, the field and the offending value.

Example
-------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Tank(Checked):
...     volume: float = param(1e-3, "m^3", "Table 3.5", gt=0.0)
>>> Tank(volume=-1.0)
Traceback (most recent call last):
...
components.errors.ParameterError: Tank.volume = -1.0 m^3 is invalid: must be > 0.0
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from ..errors import ParameterError


def param(
    default: Any,
    unit: str,
    source: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with unit, source and bounds kept in its metadata."""
    return dataclasses.field(
        default=default,
        metadata={"unit": unit, "source": source, "gt": gt, "ge": ge, "lt": lt, "le": le,
                  "doc": doc},
    )


def _check_value(owner: str, name: str, value: Any, meta: dict) -> None:
    unit = meta.get("unit", "")
    where = f"{owner}.{name} = {value!r} {unit}".rstrip()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{where} is invalid: must be a real number")
    if not math.isfinite(value):
        raise ParameterError(f"{where} is invalid: must be finite")
    for key, ok, text in (
        ("gt", lambda v, b: v > b, ">"),
        ("ge", lambda v, b: v >= b, ">="),
        ("lt", lambda v, b: v < b, "<"),
        ("le", lambda v, b: v <= b, "<="),
    ):
        bound = meta.get(key)
        if bound is not None and not ok(value, bound):
            raise ParameterError(f"{where} is invalid: must be {text} {bound}")


class Checked:
    """Mixin for frozen dataclasses whose numeric fields were declared with :func:`param`."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for f in dataclasses.fields(self):
            if "unit" not in f.metadata:
                continue
            _check_value(owner, f.name, getattr(self, f.name), f.metadata)
        self._check_consistency()

    def _check_consistency(self) -> None:
        """Cross-field checks; subclasses override and raise ParameterError."""

    def replace(self, **changes: Any):
        """A copy with some fields changed (validated again). Unknown names are an error."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ParameterError(
                f"{type(self).__name__} has no field(s) {', '.join(unknown)}; "
                f"known fields: {', '.join(sorted(names))}"
            )
        return dataclasses.replace(self, **changes)

    @classmethod
    def describe(cls) -> list[dict[str, Any]]:
        """Rows (name, default, unit, source, doc) for documentation and FMU generation."""
        rows = []
        for f in dataclasses.fields(cls):
            if "unit" in f.metadata:
                rows.append({"name": f.name, "default": f.default, "unit": f.metadata["unit"],
                             "source": f.metadata["source"], "doc": f.metadata["doc"]})
        return rows
