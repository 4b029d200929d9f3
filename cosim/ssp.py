"""Read an SSP file into plain data and check it against the FMUs' modelDescriptions.

Parse, then build (STYLE.md): :func:`read_system` unpacks the archive safely, reads
``SystemStructure.ssd`` with fmpy's SSP reader, and returns a :class:`SystemSpec` of plain
dataclasses (components, their FMU paths and parameter values, connections). :func:`check_system`
then checks every connection (variables exist, output -> input, same type, same unit) and every
parameter binding, raising :class:`SystemDescriptionError` with a message naming the culprit.
Replacing an instance's FMU (:func:`replace_fmu`) re-runs the same checks, so a replacement
that does not honour the interface is rejected with the list of what is missing or mismatched.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath


class SystemDescriptionError(ValueError):
    """The system file is invalid or inconsistent with its FMUs; the message names the part."""


@dataclass(frozen=True)
class VariableSpec:
    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    unit: str | None
    start: str | None


@dataclass(frozen=True)
class FmuSpec:
    """What the master needs of one FMU's modelDescription."""

    path: Path
    model_identifier: str
    guid: str
    can_get_set_state: bool
    variables: dict[str, VariableSpec]
    #: inputs that must be known before the FMU leaves initialisation mode: those its
    #: InitialUnknowns depend on, less those it feeds through directly in step mode
    init_inputs: frozenset[str] = frozenset()


@dataclass(frozen=True)
class ComponentSpec:
    name: str
    fmu_path: Path
    parameters: dict[str, float | str] = field(default_factory=dict)


@dataclass(frozen=True)
class ConnectionSpec:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    def __str__(self) -> str:
        return (f"{self.start_element}.{self.start_connector} -> "
                f"{self.end_element}.{self.end_connector}")


@dataclass(frozen=True)
class SystemSpec:
    name: str
    components: dict[str, ComponentSpec]
    connections: list[ConnectionSpec]
    stop_time: float | None
    root: Path  # folder the archive was unpacked to


def _safe_extract(ssp: Path, dest: Path) -> None:
    with zipfile.ZipFile(ssp) as z:
        for member in z.namelist():
            p = PurePosixPath(member)
            if p.is_absolute() or ".." in p.parts:
                raise SystemDescriptionError(
                    f"{ssp}: archive member {member!r} escapes the archive folder")
        z.extractall(dest)


def read_system(path: str | Path, workdir: str | Path | None = None) -> SystemSpec:
    """Unpack ``path`` (an ``.ssp``) and read its system structure into plain data."""
    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    if not path.exists():
        raise SystemDescriptionError(f"system file {path} does not exist")
    root = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="backhoe_ssp_"))
    try:
        _safe_extract(path, root)
    except zipfile.BadZipFile as exc:
        raise SystemDescriptionError(f"{path} is not an SSP (zip) archive: {exc}") from None
    ssd_file = root / "SystemStructure.ssd"
    if not ssd_file.exists():
        raise SystemDescriptionError(f"{path} has no SystemStructure.ssd")
    try:
        ssd = read_ssd(str(path))
    except Exception as exc:
        raise SystemDescriptionError(f"{path}: SystemStructure.ssd is invalid: {exc}") from None
    components: dict[str, ComponentSpec] = {}
    for e in ssd.system.elements:
        src = PurePosixPath(e.source)
        if src.is_absolute() or ".." in src.parts:
            raise SystemDescriptionError(
                f"component {e.name}: source {e.source!r} escapes the archive folder")
        fmu = root / src
        params: dict[str, float | str] = {}
        for binding in e.parameterBindings or []:
            if binding.source:
                raise SystemDescriptionError(
                    f"component {e.name}: external parameter files are not supported "
                    f"({binding.source})")
            for pset in binding.parameterValues or []:
                for p in pset.parameters:
                    value = p.value
                    params[p.name] = value if p.type == "String" else float(value)
        components[e.name] = ComponentSpec(e.name, fmu, params)
    conns = [ConnectionSpec(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in ssd.system.connections]
    stop = None
    if ssd.defaultExperiment is not None and ssd.defaultExperiment.stopTime is not None:
        stop = float(ssd.defaultExperiment.stopTime)
    return SystemSpec(ssd.name, components, conns, stop, root)


def read_fmu(path: Path, component: str) -> FmuSpec:
    """The modelDescription of ``path`` as an :class:`FmuSpec`; errors name the component."""
    from fmpy import read_model_description

    path = Path(path)
    if not path.exists():
        raise SystemDescriptionError(f"component {component}: FMU {path} not found")
    try:
        md = read_model_description(str(path))
    except Exception as exc:
        raise SystemDescriptionError(
            f"component {component}: {path.name} is not a readable FMU: {exc}") from None
    if md.coSimulation is None:
        raise SystemDescriptionError(
            f"component {component}: {path.name} is not a co-simulation FMU")
    if md.fmiVersion != "2.0":
        raise SystemDescriptionError(
            f"component {component}: {path.name} is FMI {md.fmiVersion}, expected 2.0")
    variables = {v.name: VariableSpec(v.name, v.valueReference, v.type, v.causality,
                                      v.variability, v.unit, v.start)
                 for v in md.modelVariables}
    init = {d.name for u in md.initialUnknowns for d in u.dependencies
            if d.causality == "input"}
    feedthrough = {d.name for u in md.outputs for d in u.dependencies if d.causality == "input"}
    return FmuSpec(path, md.coSimulation.modelIdentifier, md.guid,
                   bool(md.coSimulation.canGetAndSetFMUstate), variables,
                   frozenset(init - feedthrough))


def check_system(system: SystemSpec) -> dict[str, FmuSpec]:
    """Check components, parameters and connections; return the FMU specs by component."""
    fmus = {name: read_fmu(c.fmu_path, name) for name, c in system.components.items()}
    problems: list[str] = []
    for name, comp in system.components.items():
        variables = fmus[name].variables
        for p, value in comp.parameters.items():
            v = variables.get(p)
            if v is None:
                problems.append(f"component {name}: parameter {p} not in {fmus[name].path.name}")
            elif v.causality != "parameter":
                problems.append(f"component {name}: {p} is a {v.causality}, not a parameter")
            elif (v.type == "String") != isinstance(value, str):
                problems.append(f"component {name}: parameter {p} is {v.type}, "
                                f"got {type(value).__name__} {value!r}")
    ends: dict[tuple[str, str], ConnectionSpec] = {}
    for c in system.connections:
        for element in (c.start_element, c.end_element):
            if element not in fmus:
                problems.append(f"connection {c}: unknown component {element!r}")
        if c.start_element not in fmus or c.end_element not in fmus:
            continue
        src = fmus[c.start_element].variables.get(c.start_connector)
        dst = fmus[c.end_element].variables.get(c.end_connector)
        if src is None:
            problems.append(f"connection {c}: {c.start_element} has no variable "
                            f"{c.start_connector!r}")
        if dst is None:
            problems.append(f"connection {c}: {c.end_element} has no variable "
                            f"{c.end_connector!r}")
        if src is None or dst is None:
            continue
        if src.causality != "output":
            problems.append(f"connection {c}: start {c.start_connector} is a {src.causality}, "
                            "not an output")
        if dst.causality != "input":
            problems.append(f"connection {c}: end {c.end_connector} is a {dst.causality}, "
                            "not an input")
        if src.type != dst.type:
            problems.append(f"connection {c}: type {src.type} -> {dst.type}")
        if (src.unit or "") != (dst.unit or ""):
            problems.append(f"connection {c}: unit {src.unit!r} -> {dst.unit!r}")
        key = (c.end_element, c.end_connector)
        if key in ends:
            problems.append(f"connection {c}: input already driven by {ends[key]}")
        ends[key] = c
    if problems:
        raise SystemDescriptionError("invalid system:\n  " + "\n  ".join(problems))
    return fmus


def replace_fmu(system: SystemSpec, component: str, fmu_path: str | Path) -> SystemSpec:
    """A copy of ``system`` with ``component`` using ``fmu_path``; checked like the original.

    The replacement must offer every variable the system uses (connections and parameters)
    with the same causality, type and unit; otherwise the error lists all that differ.
    """
    if component not in system.components:
        raise SystemDescriptionError(
            f"--replace {component}=...: no component {component!r}; components are "
            f"{', '.join(system.components)}")
    fmu_path = Path(fmu_path)
    if not fmu_path.exists():
        raise SystemDescriptionError(f"--replace {component}: FMU {fmu_path} not found")
    dest = system.root / "replacements" / f"{component}{fmu_path.suffix}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(fmu_path, dest)
    comps = dict(system.components)
    comps[component] = replace(comps[component], fmu_path=dest)
    new = replace(system, components=comps)
    try:
        check_system(new)
    except SystemDescriptionError as exc:
        raise SystemDescriptionError(
            f"replacement {fmu_path.name} for component {component} does not honour the "
            f"interface: {exc}") from None
    return new
