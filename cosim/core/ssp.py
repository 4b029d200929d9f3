"""SSP system files: write them from plain data, read them back and check them against the FMUs.

Parse, then build: :func:`read_system` reads an ``.ssp`` archive (unpacked safely), an unpacked
system folder or one ``.ssd`` file into a :class:`SystemSpec` of plain dataclasses (components,
their FMU paths and parameter values, connections, the coupling order annotation).
:func:`check_system` then checks every connection (variables exist, output -> input, same type,
same unit) and every parameter binding, raising :class:`SystemDescriptionError` with a message
naming the culprit. Replacing an instance's FMU (:func:`replace_fmu`) re-runs the same checks, so
a replacement that does not honour the interface is rejected with the list of what differs.

Variants and parameter sets: an SSP archive may hold several ``.ssd`` files beside the default
``SystemStructure.ssd`` (SSP 1.0, "variants"); ``read_system(path, variant="abrupt_p")`` reads
``abrupt_p.ssd``. A component may carry several parameter sets (``ParameterBinding`` elements,
inline or ``.ssv`` files): ``read_system(path, parameter_set="abrupt_p")`` applies the sets of
that name, as Ecos's ``--parameterSet`` does, and without a name each component's first set
applies, as in libcosim (which takes a variant as the path of its ``.ssd`` in an unpacked
folder).

Annotations this project writes and reads (other tools ignore them):

- ``org.backhoe-cosim.coupling`` on the system: ``<bc:Coupling order="ctrl traj ..."/>``, the
  order in which a Gauss-Seidel master should step the instances (see ``docs/architecture.md``);
- ``com.opensimulationplatform`` on the default experiment: the fixed step for libcosim;
- ``org.backhoe-cosim.step`` on a component: ``<bc:Step size="0.00025"/>``, its own step, a
  whole fraction of the communication step, for a multi-rate master (:mod:`cosim.core.master`).
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import struct
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from xml.etree.ElementTree import Element, SubElement, indent, register_namespace, tostring

from .cleanup import at_exit

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "bc": "https://backhoe-cosim.example.org/SSP/annotations",
}
COUPLING_ANNOTATION = "org.backhoe-cosim.coupling"
STEP_ANNOTATION = "org.backhoe-cosim.step"
OSP_ANNOTATION = "com.opensimulationplatform"
DEFAULT_SSD = "SystemStructure.ssd"


def _q(prefix: str, tag: str) -> str:
    """The qualified tag ``{namespace}tag`` of ``prefix:tag``."""
    return f"{{{NS[prefix]}}}{tag}"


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
    min: float | None = None
    max: float | None = None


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
class ConnectorSpec:
    """A connector the system file declares on a component: its kind, type and unit."""

    name: str
    kind: str
    type: str | None = None
    unit: str | None = None


@dataclass(frozen=True)
class ComponentSpec:
    name: str
    fmu_path: Path
    #: the parameter values applied: those of the chosen set (:func:`read_system`)
    parameters: dict[str, float | str] = field(default_factory=dict)
    connectors: tuple[ConnectorSpec, ...] = ()
    #: every parameter set of the component: ``{set name: {parameter: value}}``, in order
    parameter_sets: dict[str, dict] = field(default_factory=dict)


@dataclass(frozen=True)
class ConnectionSpec:
    """One connection ``start_element.start_connector -> end_element.end_connector``."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    @classmethod
    def of(cls, start: str, end: str) -> ConnectionSpec:
        """From ``"instance.output"`` and ``"instance.input"``."""
        (a, b), (c, d) = start.split(".", 1), end.split(".", 1)
        return cls(a, b, c, d)

    def __str__(self) -> str:
        return (f"{self.start_element}.{self.start_connector} -> "
                f"{self.end_element}.{self.end_connector}")


@dataclass(frozen=True)
class SystemSpec:
    name: str
    components: dict[str, ComponentSpec]
    connections: list[ConnectionSpec]
    stop_time: float | None
    root: Path  # folder the FMU paths are relative to
    #: coupling order from the system's annotation (instance names), if any
    order: tuple[str, ...] = ()
    #: fixed communication step from the default experiment's annotation (s), if any
    step_size: float | None = None
    #: the parameter set applied by name, or ``None``: each component's first set
    parameter_set: str | None = None
    #: each component's own step (s) from its ``org.backhoe-cosim.step`` annotation, if any
    steps: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------- reading
#: Largest unpacked size of one archive member and of a whole archive (an SSP or an FMU):
#: a bigger one is refused before anything is written (a zip bomb cannot fill the disk).
MAX_MEMBER_BYTES = 256 * 2**20
MAX_ARCHIVE_BYTES = 1024 * 2**20


#: Members at least this large (bytes) that an earlier :func:`safe_extract` of the same
#: ``unpacked`` table already wrote are copied from there instead of inflated again.
SHARED_MEMBER_BYTES = 16384


def safe_extract(archive: Path, dest: Path, what: str = "archive",
                 max_member: int | None = None, max_total: int | None = None,
                 unpacked: dict | None = None) -> Path:
    """Unpack ``archive`` into ``dest`` with every check a hostile file needs.

    Refused, naming ``what``, the file and the member, before anything is written: a member
    that escapes ``dest`` (absolute path, ``..``, a symbolic link), a declared size above
    ``max_member`` or a declared total above ``max_total``; while writing: more bytes than
    declared (the CRC check of :mod:`zipfile` catches a lying header) or more than the limit.
    A corrupt archive is a :class:`SystemDescriptionError` too.

    ``unpacked`` (a dict the caller keeps over several archives: the FMUs of one system, which
    share their runtime) records the files written by the digest of their compressed bytes; a
    later member of at least :data:`SHARED_MEMBER_BYTES` whose compressed bytes (and method,
    sizes and CRC-32) are the same is copied from that file instead of inflated again: the same
    compressed bytes inflate to the same file.
    """
    max_member = MAX_MEMBER_BYTES if max_member is None else max_member
    max_total = MAX_ARCHIVE_BYTES if max_total is None else max_total
    archive, dest = Path(archive), Path(dest)
    try:
        with zipfile.ZipFile(archive) as z, open(archive, "rb") as raw:
            infos = z.infolist()
            total = 0
            for info in infos:
                p = PurePosixPath(info.filename)
                if p.is_absolute() or ".." in p.parts or (info.external_attr >> 16) & 0o170000 \
                        == 0o120000:
                    raise SystemDescriptionError(f"{what} {archive}: member {info.filename!r} "
                                                 "escapes the archive folder")
                if info.file_size > max_member:
                    raise SystemDescriptionError(
                        f"{what} {archive}: member {info.filename!r} unpacks to "
                        f"{info.file_size} bytes, more than the limit of {max_member}")
                total += info.file_size
            if total > max_total:
                raise SystemDescriptionError(f"{what} {archive}: unpacks to {total} bytes, more "
                                             f"than the limit of {max_total}")
            dest.mkdir(parents=True, exist_ok=True)
            root = str(dest)
            made = {root}                      # the folders there are (one mkdir each)
            for info in infos:
                target = os.path.join(root, *PurePosixPath(info.filename).parts)
                folder = target if info.is_dir() else os.path.dirname(target)
                if folder not in made:
                    os.makedirs(folder, exist_ok=True)
                    made.add(folder)
                if info.is_dir():
                    continue
                key = None
                if unpacked is not None and info.file_size >= SHARED_MEMBER_BYTES:
                    key = _member_digest(raw, info)
                    if key in unpacked:
                        shutil.copyfile(unpacked[key], target)
                        continue
                written = 0
                with z.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(1 << 20):
                        written += len(chunk)
                        if written > info.file_size:
                            raise SystemDescriptionError(
                                f"{what} {archive}: member {info.filename!r} holds more than "
                                f"its declared {info.file_size} bytes")
                        out.write(chunk)
                if key is not None:
                    unpacked[key] = target
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise SystemDescriptionError(f"{what} {archive} is not a valid zip archive: {exc}") \
            from None
    return dest


def member_data_offset(raw, info: zipfile.ZipInfo) -> int:
    """Where a member's compressed bytes start in the archive file ``raw``: after its local
    header (30 bytes, its name and extra field, whose lengths only that header gives)."""
    raw.seek(info.header_offset + 26)
    name_len, extra_len = struct.unpack("<HH", raw.read(4))
    return info.header_offset + 30 + name_len + extra_len


def _member_digest(raw, info: zipfile.ZipInfo) -> tuple:
    """A member's method, sizes, CRC-32 and the SHA-256 of its compressed bytes, read from the
    archive file ``raw``."""
    raw.seek(member_data_offset(raw, info))
    data = hashlib.sha256(raw.read(info.compress_size)).digest()
    return (info.compress_type, info.compress_size, info.file_size, info.CRC, data)


def _validate(root, source: Path) -> None:
    """Schema validation with the SSP 1.0 schemas that fmpy ships; each error names the
    component it is in."""
    import fmpy.ssp.ssd
    from lxml import etree

    xsd = Path(fmpy.ssp.ssd.__file__).parent / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(file=str(xsd))
    if schema.validate(root):
        return
    starts = sorted((e.sourceline or 0, e.get("name"))
                    for e in root.iterfind(".//ssd:Component", NS))
    problems = []
    for entry in schema.error_log:
        inside = [name for line, name in starts if line <= entry.line]
        where = f"component {inside[-1]}: " if inside else ""
        problems.append(f"{where}{entry.message} (line {entry.line})")
    raise SystemDescriptionError(f"{source.name} does not follow the SSP 1.0 schema:\n  "
                                 + "\n  ".join(problems))


def _float(text: str | None, what: str) -> float:
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SystemDescriptionError(f"{what}: {text!r} is not a number") from None


def _parameter_values(pset, what: str) -> dict[str, float | str | int]:
    """The values of one ``ssv:ParameterSet`` element (``what`` names it in errors)."""
    from lxml import etree

    params: dict[str, float | str | int] = {}
    for p in pset.findall("ssv:Parameters/ssv:Parameter", NS):
        pname = p.get("name")
        where = f"{what}: parameter {pname}"
        value = next(iter(p), None)
        if value is None:
            raise SystemDescriptionError(f"{where} has no value")
        kind = etree.QName(value).localname
        raw = value.get("value")
        if kind == "String":
            params[pname] = raw
        elif kind == "Real":
            params[pname] = _float(raw, where)
        elif kind == "Integer":
            x = _float(raw, where)
            if x != int(x):
                raise SystemDescriptionError(f"{where}: Integer value {raw!r}")
            params[pname] = int(x)
        elif kind == "Boolean":
            params[pname] = float(raw in ("true", "1"))
        else:
            raise SystemDescriptionError(f"{where}: values of type {kind} are not supported")
    return params


def _parameter_sets(component, name: str, folder: Path) -> dict[str, dict]:
    """``{set name: {parameter: value}}`` of a component's ``ParameterBinding`` elements, in
    document order: inline ``ssd:ParameterValues`` or an ``.ssv`` file named by ``source``
    (relative to the ``.ssd`` file's folder); a binding's ``prefix`` is put before its names.
    An unnamed set is called ``""``; two sets of one name on a component are an error."""
    from lxml import etree

    sets: dict[str, dict] = {}
    for binding in component.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        source = binding.get("source")
        if source:
            rel = PurePosixPath(source)
            if rel.is_absolute() or ".." in rel.parts or ":" in source:
                raise SystemDescriptionError(f"component {name}: parameter file {source!r} "
                                             "escapes the system folder")
            try:
                pset = etree.parse(str(folder / rel)).getroot()
            except (OSError, etree.XMLSyntaxError) as exc:
                raise SystemDescriptionError(f"component {name}: parameter file {source!r} "
                                             f"cannot be read: {exc}") from None
            if etree.QName(pset).text != _q("ssv", "ParameterSet"):
                raise SystemDescriptionError(f"component {name}: parameter file {source!r} "
                                             "does not hold an ssv:ParameterSet")
        else:
            pset = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if pset is None:
                continue
        set_name = pset.get("name") or ""
        what = f"component {name}, parameter set {set_name!r}"
        if set_name in sets:
            raise SystemDescriptionError(f"{what}: two parameter sets of this name")
        prefix = binding.get("prefix") or ""
        sets[set_name] = {prefix + k: v for k, v in _parameter_values(pset, what).items()}
    return sets


def _parse_ssd(ssd_file: Path, root_dir: Path) -> SystemSpec:
    from lxml import etree

    try:
        tree = etree.parse(str(ssd_file))
    except (OSError, etree.XMLSyntaxError) as exc:
        raise SystemDescriptionError(f"{ssd_file.name} is not valid XML: {exc}") from None
    root = tree.getroot()
    _validate(root, ssd_file)
    system = root.find("ssd:System", NS)
    components: dict[str, ComponentSpec] = {}
    steps: dict[str, float] = {}
    for e in system.findall("ssd:Elements/ssd:Component", NS):
        name, source = e.get("name"), e.get("source")
        src = PurePosixPath(source)
        if src.is_absolute() or ".." in src.parts:
            raise SystemDescriptionError(
                f"component {name}: source {source!r} escapes the archive folder")
        sets = _parameter_sets(e, name, ssd_file.parent)
        connectors = []
        for c in e.findall("ssd:Connectors/ssd:Connector", NS):
            typ = next(iter(c), None)
            connectors.append(ConnectorSpec(
                c.get("name"), c.get("kind"),
                None if typ is None else etree.QName(typ).localname,
                None if typ is None else typ.get("unit")))
        components[name] = ComponentSpec(name, root_dir / src, {}, tuple(connectors), sets)
        for ann in e.findall("ssd:Annotations/ssc:Annotation", NS):
            step = ann.find("bc:Step", NS) if ann.get("type") == STEP_ANNOTATION else None
            if step is not None:
                steps[name] = _float(step.get("size"), f"component {name}: step annotation")
    conns = [ConnectionSpec(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                            c.get("endConnector"))
             for c in system.findall("ssd:Connections/ssd:Connection", NS)]
    order: tuple[str, ...] = ()
    for ann in system.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == COUPLING_ANNOTATION:
            coupling = ann.find("bc:Coupling", NS)
            if coupling is not None:
                order = tuple(coupling.get("order", "").split())
    stop, step = None, None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        if de.get("stopTime") is not None:
            stop = _float(de.get("stopTime"), "DefaultExperiment stopTime")
        for fixed in de.iterfind("ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                                 "osp:FixedStepAlgorithm", NS):
            step = _float(fixed.get("baseStepSize"), "FixedStepAlgorithm baseStepSize")
    return SystemSpec(root.get("name"), components, conns, stop, root_dir, order, step,
                      steps=steps)


def read_system(path: str | Path, workdir: str | Path | None = None,
                variant: str | None = None, parameter_set: str | None = None) -> SystemSpec:
    """Read an ``.ssp`` archive, an unpacked system folder or an ``.ssd`` file.

    An archive is unpacked into ``workdir`` (default: a new temporary folder, removed when the
    interpreter exits, or at once when the archive cannot be read). ``variant`` names another
    ``.ssd`` of the archive or folder than ``SystemStructure.ssd``. The parameter values
    applied are those of the set named ``parameter_set`` on every component that has one (as
    Ecos's ``--parameterSet`` does), else each component's first set (as libcosim does); a
    name no component has is an error that lists the names there are.
    """
    path = Path(path)
    if not path.exists():
        raise SystemDescriptionError(f"system file {path} does not exist")
    ssd_name = f"{variant}.ssd" if variant else DEFAULT_SSD
    if path.is_dir():
        root = path
    elif path.suffix == ".ssd":
        if variant:
            raise SystemDescriptionError(f"{path}: a variant applies to an .ssp or a folder")
        return _apply_set(_parse_ssd(path, path.parent), parameter_set)
    else:
        own = workdir is None
        root = Path(tempfile.mkdtemp(prefix="backhoe_ssp_")) if own else Path(workdir)
        try:
            safe_extract(path, root, "system file")
            system = _read_root(path, root, ssd_name, parameter_set)
        except BaseException:
            if own:                 # a system that cannot be read keeps no folder
                shutil.rmtree(root, ignore_errors=True)
            raise
        if own:
            at_exit(shutil.rmtree, root, True)
        return system
    return _read_root(path, root, ssd_name, parameter_set)


def _read_root(path: Path, root: Path, ssd_name: str, parameter_set: str | None) -> SystemSpec:
    ssd_file = root / ssd_name
    if not ssd_file.exists():
        known = sorted(p.stem for p in root.glob("*.ssd"))
        raise SystemDescriptionError(f"{path} has no {ssd_name} (it has: "
                                     f"{', '.join(known) or 'no .ssd file'})")
    return _apply_set(_parse_ssd(ssd_file, root), parameter_set)


def _apply_set(system: SystemSpec, parameter_set: str | None) -> SystemSpec:
    comps = system.components
    if parameter_set is None:
        chosen = {n: next(iter(c.parameter_sets.values()), {}) for n, c in comps.items()}
    else:
        if not any(parameter_set in c.parameter_sets for c in comps.values()):
            names = sorted({s for c in comps.values() for s in c.parameter_sets})
            raise SystemDescriptionError(
                f"no parameter set {parameter_set!r} in the system; it has "
                f"{', '.join(map(repr, names)) or 'none'}")
        chosen = {n: c.parameter_sets.get(parameter_set, {}) for n, c in comps.items()}
    return replace(system, parameter_set=parameter_set, components={
        n: replace(c, parameters=dict(chosen[n])) for n, c in comps.items()})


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
                                      v.variability, v.unit, v.start, _bound(v.min),
                                      _bound(v.max))
                 for v in md.modelVariables}
    inputs = [v for v in md.modelVariables if v.causality == "input"]

    def depends(unknowns) -> set[str]:
        # FMI 2.0: an Unknown without a dependencies attribute depends on every known
        return {d.name for u in unknowns
                for d in (inputs if u.dependencies is None else u.dependencies)
                if d.causality == "input"}

    init = depends(md.initialUnknowns)
    feedthrough = depends(md.outputs)
    return FmuSpec(path, md.coSimulation.modelIdentifier, md.guid,
                   bool(md.coSimulation.canGetAndSetFMUstate), variables,
                   frozenset(init - feedthrough))


def _bound(text) -> float | None:
    try:
        return None if text is None else float(text)
    except (TypeError, ValueError):
        return None


def check_value(component: str, v: VariableSpec, value) -> str | None:
    """Why ``value`` cannot be given to the FMU variable ``v`` (type, declared range), or
    ``None`` when it can."""
    where = f"{component}.{v.name} = {value!r}"
    if v.type == "String":
        return None if isinstance(value, str) else f"{where}: a String parameter, got a number"
    if isinstance(value, str) or isinstance(value, bool) and v.type != "Boolean":
        return f"{where}: a {v.type} parameter, got {type(value).__name__}"
    try:
        x = float(value)
    except (TypeError, ValueError):
        return f"{where}: not a number"
    if not math.isfinite(x):
        return f"{where}: not finite"
    if v.type == "Integer" and x != int(x):
        return f"{where}: an Integer parameter, got a fraction"
    unit = f" {v.unit}" if v.unit else ""
    if (v.min is not None and x < v.min) or (v.max is not None and x > v.max):
        lo = "-inf" if v.min is None else f"{v.min:g}"
        hi = "inf" if v.max is None else f"{v.max:g}"
        return f"{where}{unit}: outside the declared range [{lo}, {hi}]"
    return None


def check_system(system: SystemSpec) -> dict[str, FmuSpec]:
    """Check components, parameters and connections; return the FMU specs by component."""
    fmus = {name: read_fmu(c.fmu_path, name) for name, c in system.components.items()}
    problems: list[str] = []
    for name, comp in system.components.items():
        variables = fmus[name].variables
        values = [("", comp.parameters)] + [(f" (set {k!r})", v)
                                             for k, v in comp.parameter_sets.items()]
        seen: set[tuple] = set()
        for where, params in values:
            for p, value in params.items():
                if (p, repr(value)) in seen:
                    continue
                seen.add((p, repr(value)))
                v = variables.get(p)
                if v is None:
                    problems.append(f"component {name}: parameter {p}{where} not in "
                                    f"{fmus[name].path.name}")
                elif v.causality != "parameter":
                    problems.append(f"component {name}: {p}{where} is a {v.causality}, not a "
                                    "parameter")
                elif (v.type == "String") != isinstance(value, str):
                    problems.append(f"component {name}: parameter {p}{where} is {v.type}, "
                                    f"got {type(value).__name__} {value!r}")
                elif (why := check_value(name, v, value)) is not None:
                    problems.append(f"component {why}{where}")
    for name, comp in system.components.items():
        variables = fmus[name].variables
        for c in comp.connectors:
            v = variables.get(c.name)
            where = f"component {name}: connector {c.name}"
            if v is None:
                problems.append(f"{where} is not a variable of {fmus[name].path.name}")
                continue
            if c.kind != v.causality and not (c.kind == "parameter"
                                              and v.causality == "calculatedParameter"):
                problems.append(f"{where} is declared {c.kind!r}, the FMU says {v.causality!r}")
            if c.type is not None and c.type != v.type:
                problems.append(f"{where} is declared {c.type}, the FMU says {v.type}")
            if c.unit is not None and c.unit != (v.unit or None):
                problems.append(f"{where} has unit {c.unit!r}, the FMU says {v.unit!r}")
    for o in system.order:
        if o not in system.components:
            problems.append(f"coupling order names unknown component {o!r}")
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
    used = {c.start_connector for c in system.connections if c.start_element == component} | {
        c.end_connector for c in system.connections if c.end_element == component}
    # the system file describes the connectors of the FMU it names; of those, the replacement
    # must offer the ones the system uses
    comps[component] = replace(comps[component], fmu_path=dest, connectors=tuple(
        c for c in comps[component].connectors if c.name in used))
    new = replace(system, components=comps)
    try:
        check_system(new)
    except SystemDescriptionError as exc:
        raise SystemDescriptionError(
            f"replacement {fmu_path.name} for component {component} does not honour the "
            f"interface: {exc}") from None
    return new


# ---------------------------------------------------------------------- writing
@dataclass(frozen=True)
class InstanceSpec:
    """One instance to write: its name and FMU type (model identifier)."""

    name: str
    fmu_type: str


def _parameter(params: Element, pname: str, value) -> None:
    p = SubElement(params, _q("ssv", "Parameter"), {"name": pname})
    if isinstance(value, str):
        SubElement(p, _q("ssv", "String"), {"value": value})
    elif isinstance(value, int) and not isinstance(value, bool):
        SubElement(p, _q("ssv", "Integer"), {"value": str(value)})
    else:
        SubElement(p, _q("ssv", "Real"), {"value": repr(float(value))})


def model_descriptions(fmu_paths: dict[str, Path]) -> dict:
    """``{FMU type: fmpy ModelDescription}`` of ``fmu_paths``, each read from its FMU."""
    from fmpy import read_model_description

    return {t: read_model_description(str(p)) for t, p in fmu_paths.items()}


def write_ssd(name: str, instances: list[InstanceSpec], connections: list[ConnectionSpec],
              fmu_paths: dict[str, Path], parameter_sets: dict[str, dict[str, dict]] | None = None,
              order: tuple[str, ...] = (), stop_time: float | None = None,
              step_size: float | None = None, steps: dict[str, float] | None = None,
              descriptions: dict | None = None) -> bytes:
    """``SystemStructure.ssd`` text: instances (FMU ``resources/<type>.fmu``), their connectors,
    the connections, the units, the annotations of this module and the parameter sets.
    ``descriptions`` (``{FMU type: fmpy ModelDescription}``) are those of ``fmu_paths`` when
    the caller has read them already (:func:`model_descriptions`).

    ``parameter_sets`` is ``{set name: {instance: {parameter: value}}}``: every instance gets one
    ``ParameterBinding`` per set that has values for it, in the order of the mapping, each
    holding an inline ``ssv:ParameterSet`` of that name. One name stands for the same run on
    every instance, so a host that applies sets by name (Ecos: ``--parameterSet NAME``) applies
    a whole run with it, and a host that applies each component's first binding (libcosim)
    runs the first set.
    """
    for k, v in NS.items():
        register_namespace(k, v)
    if descriptions is None:
        descriptions = model_descriptions(fmu_paths)
    root = Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = SubElement(root, _q("ssd", "System"), {"name": name})
    elements = SubElement(system, _q("ssd", "Elements"))
    units: dict[str, object] = {}
    for inst in instances:
        md = descriptions[inst.fmu_type]
        comp = SubElement(elements, _q("ssd", "Component"), {
            "name": inst.name, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{inst.fmu_type}.fmu"})
        conns = SubElement(comp, _q("ssd", "Connectors"))
        for v in md.modelVariables:
            if v.causality not in ("input", "output", "parameter"):
                continue
            c = SubElement(conns, _q("ssd", "Connector"), {"name": v.name, "kind": v.causality})
            if v.type == "Real":
                SubElement(c, _q("ssc", "Real"), {"unit": v.unit} if v.unit else {})
                if v.unit:
                    units[v.unit] = next(u for u in md.unitDefinitions if u.name == v.unit)
            elif v.type in ("String", "Integer", "Boolean"):
                SubElement(c, _q("ssc", v.type))
        sets = [(set_name, values[inst.name]) for set_name, values in (parameter_sets or {}).items()
                if values.get(inst.name)]
        if sets:
            binds = SubElement(comp, _q("ssd", "ParameterBindings"))
            for set_name, values in sets:
                bind = SubElement(binds, _q("ssd", "ParameterBinding"))
                pvalues = SubElement(bind, _q("ssd", "ParameterValues"))
                pset = SubElement(pvalues, _q("ssv", "ParameterSet"),
                                  {"version": "1.0", "name": set_name})
                params = SubElement(pset, _q("ssv", "Parameters"))
                for pname, value in values.items():
                    _parameter(params, pname, value)
        if inst.name in (steps or {}):     # after the bindings, as the schema orders them
            anns = SubElement(comp, _q("ssd", "Annotations"))
            ann = SubElement(anns, _q("ssc", "Annotation"), {"type": STEP_ANNOTATION})
            SubElement(ann, _q("bc", "Step"), {"size": repr(float(steps[inst.name]))})
    cons = SubElement(system, _q("ssd", "Connections"))
    for c in connections:
        SubElement(cons, _q("ssd", "Connection"), {
            "startElement": c.start_element, "startConnector": c.start_connector,
            "endElement": c.end_element, "endConnector": c.end_connector})
    if order:
        anns = SubElement(system, _q("ssd", "Annotations"))
        ann = SubElement(anns, _q("ssc", "Annotation"), {"type": COUPLING_ANNOTATION})
        SubElement(ann, _q("bc", "Coupling"), {"order": " ".join(order)})
    # the schema wants at least one Unit in a Units element: none for FMUs that declare none
    udefs = SubElement(root, _q("ssd", "Units")) if units else None
    for uname in sorted(units):
        ue = SubElement(udefs, _q("ssc", "Unit"), {"name": uname})
        bu = units[uname].baseUnit
        attrs = {}
        for exp in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            val = getattr(bu, exp, 0) if bu is not None else 0
            if val:
                attrs[exp] = str(val)
        if bu is not None and getattr(bu, "factor", 1.0) != 1.0:
            attrs["factor"] = repr(bu.factor)
        SubElement(ue, _q("ssc", "BaseUnit"), attrs)
    de_attrs = {"startTime": "0.0"}
    if stop_time is not None:
        de_attrs["stopTime"] = repr(float(stop_time))
    de = SubElement(root, _q("ssd", "DefaultExperiment"), de_attrs)
    if step_size is not None:
        anns = SubElement(de, _q("ssd", "Annotations"))
        ann = SubElement(anns, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION})
        alg = SubElement(ann, _q("osp", "Algorithm"))
        SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(step_size)})
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8")


#: The layout of the archives :func:`write_ssp` writes (part of the build's digest of the
#: system: a new layout rebuilds the archive); 2: the FMUs stored, not deflated again.
ARCHIVE_LAYOUT = 2


def write_ssp(dest: Path, ssds: dict[str, bytes], fmu_paths: dict[str, Path],
              folder: Path | None = None) -> Path:
    """Write the archive ``dest`` with the files ``ssds`` at its root (``SystemStructure.ssd``,
    the variants and any other description of the system) and the FMUs in ``resources/``; also
    as an unpacked ``folder`` if given."""
    if DEFAULT_SSD not in ssds:
        raise ValueError(f"an SSP needs {DEFAULT_SSD}")
    dest = Path(dest)
    tmp = dest.with_name(dest.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in ssds.items():
            z.writestr(name, data)
        for fmu_type, path in fmu_paths.items():
            # an FMU is a compressed archive already: stored, it unpacks without inflating
            z.write(path, f"resources/{fmu_type}.fmu", compress_type=zipfile.ZIP_STORED)
    tmp.replace(dest)
    if folder is not None:
        folder = Path(folder)
        staging = folder.with_name(folder.name + ".part")
        shutil.rmtree(staging, ignore_errors=True)
        (staging / "resources").mkdir(parents=True)
        for name, data in ssds.items():
            (staging / name).write_bytes(data)
        for fmu_type, path in fmu_paths.items():
            shutil.copy2(path, staging / "resources" / f"{fmu_type}.fmu")
        shutil.rmtree(folder, ignore_errors=True)
        staging.replace(folder)
    return dest
