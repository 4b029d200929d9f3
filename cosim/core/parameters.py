"""Parameters as data: ``--set INSTANCE.NAME=VALUE`` and parameter files, for every command.

A parameter file is TOML, one table per instance (or group: ``drives`` is the four drives),
``name = value`` inside; the names are the settings of :data:`cosim.core.system.SETTINGS` (and,
on the co-simulation, any other parameter of the instance's FMU)::

    # docs/model-notes.md, "Readings": the effective valve gain the feed-forward gains imply
    [dipper]
    k_a_scale = 0.77

    [ctrl]
    smc_lambda_on = "e"

    [arm]
    b_dipper = 95889.0

``--set`` assignments apply on top of the files, in the order given. The result is the
``{instance: {name: value}}`` mapping the engines take (option ``parameters``); it is checked
against the system (:func:`cosim.core.system.check_overrides`) before anything runs.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ParameterFileError(ValueError):
    """A parameter file or assignment cannot be read; the message names it."""


def parse_value(text: str):
    """``text`` as an int, a float, or else the string itself (quotes removed)."""
    t = text.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    for kind in (int, float):
        try:
            return kind(t)
        except ValueError:
            pass
    return t


def parse_assignment(item: str) -> tuple[str, str, object]:
    """``INSTANCE.NAME=VALUE`` -> (instance, name, value)."""
    target, sep, value = item.partition("=")
    inst, dot, name = target.strip().partition(".")
    if not sep or not dot or not _NAME.match(inst) or not _NAME.match(name) or not value.strip():
        raise ParameterFileError(f"--set expects INSTANCE.NAME=VALUE (e.g. "
                                 f"dipper.k_a_scale=0.77), got {item!r}")
    return inst, name, parse_value(value)


def read_parameter_file(path: str | Path) -> dict[str, dict]:
    """The ``{instance: {name: value}}`` of a TOML parameter file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise ParameterFileError(f"--params {path}: cannot read it ({exc.strerror or exc})") \
            from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterFileError(f"--params {path}: not valid TOML ({exc})") from None
    out: dict[str, dict] = {}
    for inst, table in doc.items():
        if not isinstance(table, dict):
            raise ParameterFileError(f"--params {path}: {inst!r} must be a table [{inst}] of "
                                     f"name = value pairs, got {table!r}")
        for name, value in table.items():
            if isinstance(value, (dict, list)) or not _NAME.match(name):
                raise ParameterFileError(f"--params {path}: [{inst}] {name} must be a "
                                         f"number or a string, got {value!r}")
        out[inst] = dict(table)
    return out


def collect(files=(), assignments=()) -> dict[str, dict]:
    """Parameter files, then ``--set`` assignments on top, as one mapping."""
    out: dict[str, dict] = {}
    for f in files or ():
        for inst, values in read_parameter_file(f).items():
            out.setdefault(inst, {}).update(values)
    for item in assignments or ():
        inst, name, value = parse_assignment(item)
        out.setdefault(inst, {})[name] = value
    return out


def with_values(parameters: dict | None, values) -> dict[str, dict]:
    """``{instance: {name: value}}``: a copy of ``parameters`` with ``values`` (pairs or a
    mapping of ``"INSTANCE.NAME": value``) set on top."""
    out = {inst: dict(v) for inst, v in (parameters or {}).items()}
    for target, value in (values.items() if hasattr(values, "items") else values):
        inst, _, name = target.partition(".")
        out.setdefault(inst, {})[name] = value
    return out


def write_parameter_file(path: str | Path, parameters: dict[str, dict],
                         header: str = "") -> Path:
    """Write ``parameters`` as a TOML parameter file (what :func:`read_parameter_file`
    reads back)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for inst, values in parameters.items():
        if lines:
            lines.append("")
        lines.append(f"[{inst}]")
        for name, value in values.items():
            if isinstance(value, str):
                text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
            elif isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, int):
                text = str(value)
            else:
                text = repr(float(value))
            lines.append(f"{name} = {text}")
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


__all__ = ["ParameterFileError", "collect", "parse_assignment", "parse_value",
           "read_parameter_file", "with_values", "write_parameter_file"]
