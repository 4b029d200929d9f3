"""Build every FMU of the backhoe system and its SSP file into one folder.

Usage::

    python build.py                 # into build/
    python build.py --out DIR       # elsewhere
    python build.py --force         # rebuild everything

For each FMU type of :data:`cosim.system.FMU_TYPES` it runs pythonfmu's builder on the thin
wrapper in ``fmus/``, bundling ``components/``, the wrappers' common base and a
``requirements.txt`` (so that a host can install what the FMU needs, e.g. with
``pythonfmu deploy -f X.fmu``), declaring only the capabilities the FMUs implement, and checks
the result with fmpy's validation. It then writes ``BackhoeSystem.ssp``: ``SystemStructure.ssd``
with all instances, parameter values and connections, plus the FMUs in ``resources/``.

Only what changed is rebuilt: a manifest (``.build-manifest.json``) keeps a hash of every input
of each FMU (wrapper, base, components, requirements, pythonfmu version).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring

ROOT = Path(__file__).resolve().parent
FMUS = ROOT / "fmus"
COMPONENTS = ROOT / "components"
BASE = FMUS / "backhoe_fmu_base.py"
SSP_NAME = "BackhoeSystem.ssp"

CAPABILITIES = {
    # what the FMUs really do: they need a Python interpreter (the execution tool), accept any
    # step size, can get/set their state for rollback; no input interpolation, no state
    # serialisation (not implemented/tested), any number of instances per process
    "needsExecutionTool": True,
    "canHandleVariableCommunicationStepSize": True,
    "canInterpolateInputs": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": False,
}

# the same as pythonfmu's command-line flags (its defaults are the other four values above)
CAPABILITY_FLAGS = ("--handle-state",)

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}


class BuildError(RuntimeError):
    """A build step failed; the message says which FMU and why."""


def _require():
    from importlib.util import find_spec

    missing = [m for m in ("pythonfmu", "fmpy", "numpy", "scipy") if find_spec(m) is None]
    if missing:
        raise BuildError(
            f"missing Python package(s): {', '.join(missing)}; install the project first: "
            "pip install -e .")


def requirements_text() -> str:
    """The runtime requirements an FMU host needs (pinned to this environment's versions)."""
    from importlib.metadata import version

    pkgs = ("numpy", "scipy")
    return "".join(f"{p}>={version(p)}\n" for p in pkgs)


def _inputs_hash(script: Path, requirements: str) -> str:
    from importlib.metadata import version

    h = hashlib.sha256()
    files = [script, BASE, Path(__file__)] + sorted(COMPONENTS.rglob("*.py"))
    for f in files:
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    h.update(requirements.encode())
    h.update(version("pythonfmu").encode())
    h.update(json.dumps(CAPABILITIES, sort_keys=True).encode())
    return h.hexdigest()


def build_fmu(fmu_type: str, script_name: str, out: Path, manifest: dict,
              force: bool = False) -> tuple[Path, bool]:
    """Build one FMU unless it is up to date; returns (path, rebuilt).

    pythonfmu's builder runs in a child process (its command line): the host process that
    builds, e.g. a test session or a campaign, may also run the FMUs, and pythonfmu's Python
    package imported beside its FMU binaries was seen to corrupt the heap at exit.
    """
    script = FMUS / script_name
    if not script.exists():
        raise BuildError(f"{fmu_type}: wrapper script {script} not found")
    req = requirements_text()
    digest = _inputs_hash(script, req)
    target = out / f"{fmu_type}.fmu"
    if not force and target.exists() and manifest.get(fmu_type) == digest:
        return target, False
    with tempfile.TemporaryDirectory(prefix="backhoe_build_") as tmp:
        tmp = Path(tmp)
        (tmp / "requirements.txt").write_text(req)
        # copy components/ without caches
        shutil.copytree(COMPONENTS, tmp / "components",
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out),
               *CAPABILITY_FLAGS, str(tmp / "components"), str(BASE),
               str(tmp / "requirements.txt")]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=str(tmp))
        if proc.returncode != 0:
            raise BuildError(f"{fmu_type}: pythonfmu build failed:\n{proc.stderr.strip()}")
    path = target
    if not path.exists():
        raise BuildError(f"{fmu_type}: pythonfmu did not write {target}")
    problems = validate(path)
    if problems:
        raise BuildError(f"{fmu_type}: fmpy validation failed:\n  " + "\n  ".join(problems))
    manifest[fmu_type] = digest
    return path, True


def validate(path: Path) -> list[str]:
    """fmpy's validation of an FMU (modelDescription against the schema and the rules)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


# ---------------------------------------------------------------------- SSP
def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def write_ssd(fmu_paths: dict[str, Path], scenario: str = "progressive",
              controller: str = "vff-pi-hp") -> bytes:
    """``SystemStructure.ssd`` of the system with the parameters of one run."""
    from xml.etree.ElementTree import register_namespace

    from fmpy import read_model_description

    sys.path.insert(0, str(ROOT))
    from cosim.scenarios import get_scenario
    from cosim.system import connections, instances

    for k, v in NS.items():
        register_namespace(k, v)
    descriptions = {t: read_model_description(str(p)) for t, p in fmu_paths.items()}
    root = Element(_q("ssd", "SystemStructureDescription"),
                   {"version": "1.0", "name": "BackhoeSystem"})
    system = SubElement(root, _q("ssd", "System"), {"name": "Backhoe"})
    elements = SubElement(system, _q("ssd", "Elements"))
    units: dict[str, dict] = {}
    for inst in instances(scenario, controller):
        md = descriptions[inst.fmu_type]
        comp = SubElement(elements, _q("ssd", "Component"), {
            "name": inst.name, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{inst.fmu_type}.fmu"})
        conns = SubElement(comp, _q("ssd", "Connectors"))
        for v in md.modelVariables:
            if v.causality not in ("input", "output", "parameter"):
                continue
            c = SubElement(conns, _q("ssd", "Connector"), {"name": v.name,
                                                            "kind": v.causality})
            if v.type == "Real":
                attrs = {"unit": v.unit} if v.unit else {}
                SubElement(c, _q("ssc", "Real"), attrs)
                if v.unit:
                    units[v.unit] = md.unitDefinitions
            elif v.type == "String":
                SubElement(c, _q("ssc", "String"))
        if inst.parameters:
            binds = SubElement(comp, _q("ssd", "ParameterBindings"))
            bind = SubElement(binds, _q("ssd", "ParameterBinding"))
            values = SubElement(bind, _q("ssd", "ParameterValues"))
            pset = SubElement(values, _q("ssv", "ParameterSet"),
                              {"version": "1.0", "name": f"{inst.name}_parameters"})
            params = SubElement(pset, _q("ssv", "Parameters"))
            for name, value in inst.parameters.items():
                p = SubElement(params, _q("ssv", "Parameter"), {"name": name})
                if isinstance(value, str):
                    SubElement(p, _q("ssv", "String"), {"value": value})
                else:
                    SubElement(p, _q("ssv", "Real"), {"value": repr(float(value))})
    cons = SubElement(system, _q("ssd", "Connections"))
    for c in connections():
        SubElement(cons, _q("ssd", "Connection"), {
            "startElement": c.start_element, "startConnector": c.start_connector,
            "endElement": c.end_element, "endConnector": c.end_connector})
    # units, from the FMUs' own unit definitions
    udefs = SubElement(root, _q("ssd", "Units"))
    for name in sorted(units):
        unit = next(u for u in units[name] if u.name == name)
        ue = SubElement(udefs, _q("ssc", "Unit"), {"name": name})
        bu = unit.baseUnit
        attrs = {}
        for exp in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            val = getattr(bu, exp, 0) if bu is not None else 0
            if val:
                attrs[exp] = str(val)
        if bu is not None and getattr(bu, "factor", 1.0) != 1.0:
            attrs["factor"] = repr(bu.factor)
        SubElement(ue, _q("ssc", "BaseUnit"), attrs)
    SubElement(root, _q("ssd", "DefaultExperiment"),
               {"startTime": "0.0", "stopTime": repr(get_scenario(scenario).duration)})
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8")


def write_ssp(fmu_paths: dict[str, Path], out: Path) -> Path:
    """Write ``BackhoeSystem.ssp`` (SSD + FMUs) into ``out``."""
    ssp = out / SSP_NAME
    ssd = write_ssd(fmu_paths)
    tmp = ssp.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for fmu_type, path in fmu_paths.items():
            z.write(path, f"resources/{fmu_type}.fmu")
    tmp.replace(ssp)
    return ssp


def build_all(out: Path, force: bool = False, quiet: bool = False) -> dict[str, Path]:
    """Build every FMU (if needed) and the SSP; returns {type: path, 'ssp': path}."""
    _require()
    sys.path.insert(0, str(ROOT))
    from cosim.system import FMU_TYPES

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest_file = out / ".build-manifest.json"
    manifest = json.loads(manifest_file.read_text()) if manifest_file.exists() else {}
    paths: dict[str, Path] = {}
    changed = False
    for fmu_type, script in FMU_TYPES.items():
        path, rebuilt = build_fmu(fmu_type, script, out, manifest, force)
        paths[fmu_type] = path
        changed |= rebuilt
        manifest_file.write_text(json.dumps(manifest, indent=2))
        if not quiet:
            print(f"{'built ' if rebuilt else 'up to date'} {path}")
    ssp = out / SSP_NAME
    if changed or force or not ssp.exists():
        write_ssp(paths, out)
        if not quiet:
            print(f"built  {ssp}")
    elif not quiet:
        print(f"up to date {ssp}")
    return {**paths, "ssp": ssp}


def interface_table(fmu_paths: dict[str, Path]) -> str:
    """Markdown table of every FMU's variables, generated from the modelDescription files."""
    from fmpy import read_model_description

    sys.path.insert(0, str(ROOT))
    from cosim.system import FMU_TYPES

    lines = ["| FMU | variable | causality | variability | unit | start | description |",
             "|---|---|---|---|---|---|---|"]
    for fmu_type in FMU_TYPES:
        md = read_model_description(str(fmu_paths[fmu_type]))
        for v in md.modelVariables:
            start = "" if v.start is None else str(v.start)
            lines.append(f"| {fmu_type} | `{v.name}` | {v.causality} | {v.variability} | "
                         f"{v.unit or ''} | {start} | {v.description or ''} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "build", help="output folder")
    ap.add_argument("--force", action="store_true", help="rebuild everything")
    ap.add_argument("--interface-table", action="store_true",
                    help="print the Markdown interface table of the FMUs (for the README)")
    args = ap.parse_args(argv)
    try:
        paths = build_all(args.out, force=args.force, quiet=args.interface_table)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.interface_table:
        print(interface_table(paths), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
