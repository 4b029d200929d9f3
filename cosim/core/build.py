"""Build every FMU of the backhoe system and its SSP file into one folder.

:func:`build_all` packages each FMU type of :data:`fmus.FMU_TYPES` (:mod:`fmus.packaging`:
private code bundle, the C binary, modelDescription, documentation), checks it with fmpy's
validation, and writes the system (:mod:`cosim.core.system`) as

- ``BackhoeSystem.ssp``: ``SystemStructure.ssd`` (progressive load, VFF-PI-HP) and one variant
  ``<scenario>_<controller>.ssd`` per run of Table 8.1, with the FMUs in ``resources/``;
- ``BackhoeSystem/``: the same, unpacked (tools such as libcosim take an ``.ssd`` of it).

Only what changed is rebuilt: ``.build-manifest.json`` keeps a digest of every input of each
FMU (:func:`fmus.packaging.inputs_digest`) and of the system files. A lock file serialises
builds into the same folder.

Where: :func:`default_build_dir`, i.e. ``$BACKHOE_COSIM_BUILD`` or the user cache
``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/build``; every command takes ``--build-dir``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import fmus
from components.cache import folder_lock
from fmus import FMU_TYPES
from fmus.packaging import (
    PackagingError,
    PythonRuntime,
    compile_binaries,
    compile_kernels,
    inputs_digest,
    package_fmu,
)

from . import system as backhoe
from .ssp import ARCHIVE_LAYOUT, DEFAULT_SSD, model_descriptions, write_ssd, write_ssp

SSP_NAME = f"{backhoe.SYSTEM_NAME}.ssp"
MANIFEST = ".build-manifest.json"


class BuildError(RuntimeError):
    """A build step failed; the message says which FMU and why."""


@dataclass(frozen=True)
class Built:
    """What :func:`build_all` produced."""

    fmus: dict[str, Path]   # FMU type -> .fmu
    ssp: Path               # BackhoeSystem.ssp
    folder: Path            # BackhoeSystem/ (unpacked)

    def __getitem__(self, key: str) -> Path:
        return self.ssp if key == "ssp" else self.fmus[key]


def default_build_dir() -> Path:
    """``$BACKHOE_COSIM_BUILD``, else ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/build``."""
    from components.cache import cache_folder

    return cache_folder("BACKHOE_COSIM_BUILD", "build")


def wrapper_path(fmu_type: str) -> Path:
    """The wrapper module of ``fmu_type`` in the installed ``fmus`` package."""
    return Path(fmus.__file__).resolve().parent / f"{FMU_TYPES[fmu_type]}.py"


def validate(path: Path) -> list[str]:
    """fmpy's validation of an FMU (modelDescription against the schema and the rules)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


def system_files(fmu_paths: dict[str, Path], parameters: dict | None = None
                 ) -> dict[str, bytes]:
    """The files of the system at the root of the SSP, with ``parameters`` (``{instance: {name:
    value}}``) over every run's.

    ``SystemStructure.ssd`` holds one parameter set per run of Table 8.1, each named after its
    variant (``abrupt_p``, ...) on every instance, the default run's first; each variant
    ``<scenario>_<controller>.ssd`` holds its own set only. A host that applies sets by name
    (Ecos) runs any variant from the one file, a host that applies each component's first set
    (libcosim) runs the default from it and a variant from its ``.ssd``, and a host that
    applies none runs the default from the FMUs' start values. ``<variant>.json`` describes the
    same run for the FMU container (:mod:`cosim.core.fmucontainer`), which takes no SSP parameters.
    """
    from components.experiments import get_scenario

    from .fmucontainer import container_json

    order = [backhoe.DEFAULT_RUN] + [r for r in backhoe.runs() if r != backhoe.DEFAULT_RUN]
    sets = backhoe.parameter_sets(order, parameters)

    descriptions = model_descriptions(fmu_paths)       # read once for the eleven files

    def ssd(run: tuple[str, str], names) -> bytes:
        return write_ssd(backhoe.SYSTEM_NAME, backhoe.instances(), backhoe.connections(),
                         fmu_paths, {n: sets[n] for n in names}, order=backhoe.COUPLING_ORDER,
                         stop_time=get_scenario(run[0]).duration, step_size=backhoe.STEP_SIZE,
                         descriptions=descriptions)

    files = {DEFAULT_SSD: ssd(backhoe.DEFAULT_RUN, list(sets))}
    for run in backhoe.runs():
        name = backhoe.variant_name(*run)
        files[f"{name}.ssd"] = ssd(run, [name])
        files[f"{name}.json"] = container_json(name, backhoe.instances(), backhoe.connections(),
                                               sets[name], backhoe.RECORDED, backhoe.STEP_SIZE)
    return files


def build_all(out: str | Path | None = None, force: bool = False, quiet: bool = False,
              compiler_flags: tuple[str, ...] = (), parameters: dict | None = None) -> Built:
    """Build every FMU (if needed) and the system files into ``out`` (default
    :func:`default_build_dir`).

    ``parameters`` (``{instance: {name: value}}``, checked against every run of the system
    first) are written into every variant of the SSP, for use in other tools. The default
    build folder always holds the default system (the commands build into it when needed and
    take their own ``--set``), so a build with parameters needs its own ``out``.
    """
    if parameters:
        if out is None:
            raise BuildError("a build with parameters needs its own --out folder (the default "
                             "build folder holds the default system)")
        from components.errors import ParameterError

        try:
            for scenario, controller in backhoe.runs():
                backhoe.check_overrides(parameters, scenario, controller, "cosim")
        except ParameterError as exc:
            raise BuildError(str(exc)) from None
    wrappers = {t: (wrapper_path(t), ()) for t in FMU_TYPES}
    return _build_set(out, wrappers, force, quiet, compiler_flags, parameters)


FLOOR_WRAPPER = '''"""Call-floor variant of the {fmu_type} FMU, for the benchmark: the same
variables, initialisation and transfers as the model (the inputs read from and the values
written to the binary's array around each step), and a step that does no model work."""

from .{module} import {fmu_type} as _Model


class {fmu_type}(_Model):
    def do_step(self, current_time, step_size):
        if self._fmi_values is not None:
            self._fmi_pull()
            self._fmi_publish(self._read_outputs(self))
        self.time = current_time + step_size
        return True
'''


def build_floor(out: str | Path | None = None, quiet: bool = True) -> Built:
    """The call-floor system (``<out>/floor``): every FMU with the model's variables and
    connections but a ``doStep`` that does no work, so that a run of it measures the cost of the
    FMI calls and the master alone (``python -m cosim bench``)."""
    out = Path(out) if out is not None else default_build_dir()
    src = out / "floor" / "sources"
    src.mkdir(parents=True, exist_ok=True)
    wrappers = {}
    for t, module in FMU_TYPES.items():
        f = src / f"floor_{t.lower()}.py"   # one per type: the four drives share a module
        text = FLOOR_WRAPPER.format(fmu_type=t, module=module)
        if not f.exists() or f.read_text() != text:
            f.write_text(text)
        wrappers[t] = (f, (wrapper_path(t),))
    return _build_set(out / "floor", wrappers, False, quiet, ())


def stock_floor_source(fmu_type: str, fmu: Path) -> str:
    """A stock pythonfmu slave with the variables of the FMU ``fmu`` (names, types,
    causalities, variabilities, start values) and a ``do_step`` that does nothing."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    convert = {"Real": float, "Integer": int, "String": str}
    lines = [f'"""Stock pythonfmu floor of the {fmu_type} FMU (python -m cosim bench)."""', "",
             "from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, "
             "String", "", "", f"class {fmu_type}(Fmi2Slave):",
             "    def __init__(self, **kwargs):", "        super().__init__(**kwargs)"]
    for v in md.modelVariables:
        if v.type not in convert or not v.name.isidentifier():
            raise BuildError(f"{fmu_type}: variable {v.name!r} ({v.type}) has no stock "
                             "pythonfmu counterpart")
        start = convert[v.type](v.start) if v.start is not None else convert[v.type]()
        lines += [f"        self.{v.name} = {start!r}",
                  f"        self.register_variable({v.type}({v.name!r}, "
                  f"causality=Fmi2Causality.{v.causality}, "
                  f"variability=Fmi2Variability.{v.variability}))"]
    lines += ["", "    def do_step(self, current_time, step_size):", "        return True", ""]
    return "\n".join(lines)


def build_stock_floor(model: Built, out: str | Path | None = None) -> Built:
    """The stock call floor (``<out>/stock``, default beside the model's build): nine FMUs
    built by pythonfmu's own builder and binary, with the model's variables and a ``do_step``
    that does nothing, and the system file of them - what the same system costs with
    pythonfmu's FMI layer instead of this project's (``python -m cosim bench``)."""
    from pythonfmu.builder import FmuBuilder

    folder = Path(out) if out is not None else model.ssp.parent / "stock"
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for fmu_type, fmu in model.fmus.items():
        script = folder / f"{fmu_type}.py"
        script.write_text(stock_floor_source(fmu_type, fmu))
        paths[fmu_type] = Path(FmuBuilder.build_FMU(script, dest=folder / f"{fmu_type}.fmu"))
    ssp = folder / SSP_NAME
    write_ssp(ssp, system_files(paths), paths, folder / backhoe.SYSTEM_NAME)
    return Built(paths, ssp, folder / backhoe.SYSTEM_NAME)


def _build_set(out, wrappers: dict[str, tuple[Path, tuple[Path, ...]]], force: bool,
               quiet: bool, compiler_flags: tuple[str, ...],
               parameters: dict | None = None) -> Built:
    out = Path(out) if out is not None else default_build_dir()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BuildError(f"cannot create the build folder {out}: {exc}") from None
    say = (lambda *a: None) if quiet else print
    runtime = PythonRuntime.current()
    with folder_lock(out, ".build.lock"):
        manifest_file = out / MANIFEST
        try:
            manifest = json.loads(manifest_file.read_text()) if manifest_file.exists() else {}
        except ValueError:
            manifest = {}
        paths: dict[str, Path] = {}
        with tempfile.TemporaryDirectory(prefix="backhoe_build_") as tmp:
            binaries: dict[str, Path] | None = None
            kernels, no_kernels, no_cross = None, "", ""
            for fmu_type, (wrapper, extra) in wrappers.items():
                digest = inputs_digest(fmu_type, wrapper, runtime, extra)
                target = out / f"{fmu_type}.fmu"
                paths[fmu_type] = target
                if not force and target.exists() and manifest.get(fmu_type) == digest:
                    say(f"up to date {target}")
                    continue
                try:
                    if binaries is None:
                        binaries, no_cross = compile_binaries(Path(tmp) / "binaries",
                                                              compiler_flags)
                        say(f"binaries   {', '.join(binaries)} (and the C sources)")
                        if no_cross:
                            print(f"note: {no_cross}", file=sys.stderr)
                        kernels, no_kernels = compile_kernels(Path(tmp) / "kernels")
                        if kernels is None:
                            print(f"note: the FMUs get no compiled kernels and will run their "
                                  f"Python kernels ({no_kernels})", file=sys.stderr)
                    package_fmu(fmu_type, wrapper, fmu_type, target, binaries, runtime, digest,
                                extra, kernels)
                except PackagingError as exc:
                    raise BuildError(f"{fmu_type}: {exc}") from None
                problems = validate(target)
                if problems:
                    raise BuildError(f"{fmu_type}: fmpy validation failed:\n  "
                                     + "\n  ".join(problems))
                # an FMU built without compiled kernels or without the cross-compiled binaries
                # is rebuilt when they can be built
                manifest[fmu_type] = (digest + ("" if kernels is not None else "-python")
                                      + ("-linux-only" if no_cross else ""))
                manifest_file.write_text(json.dumps(manifest, indent=2))
                say(f"built      {target}")
        ssds = system_files(paths, parameters)
        h = hashlib.sha256(f"archive layout {ARCHIVE_LAYOUT}".encode())
        for name in sorted(ssds):
            h.update(name.encode())
            h.update(ssds[name])
        for fmu_type in wrappers:
            h.update(manifest[fmu_type].encode())
        ssp, folder = out / SSP_NAME, out / backhoe.SYSTEM_NAME
        if force or manifest.get("system") != h.hexdigest() or not ssp.exists() \
                or not folder.is_dir():
            write_ssp(ssp, ssds, paths, folder)
            manifest["system"] = h.hexdigest()
            manifest_file.write_text(json.dumps(manifest, indent=2))
            variants = sum(name.endswith(".ssd") for name in ssds)
            say(f"built      {ssp} ({variants} system descriptions) and {folder}/")
        else:
            say(f"up to date {ssp}")
    return Built(paths, ssp, folder)


def interface_table(fmu_paths: dict[str, Path]) -> str:
    """Markdown table of every FMU's variables, generated from the modelDescription files.

    The four drive FMUs share their variables: they are one group of rows, and where their
    values differ (stroke ranges, start values) the cell gives each drive's, in the order of the
    FMU column."""
    from fmpy import read_model_description

    from fmus import DRIVE_TYPES

    groups: list[list[str]] = []
    for fmu_type in FMU_TYPES:
        if fmu_type in DRIVE_TYPES.values():
            if fmu_type == next(iter(DRIVE_TYPES.values())):
                groups.append(list(DRIVE_TYPES.values()))
        else:
            groups.append([fmu_type])
    lines = ["| FMU | variable | causality | unit | min | max | start | description |",
             "|---|---|---|---|---|---|---|---|"]
    for group in groups:
        mds = [read_model_description(str(fmu_paths[t])).modelVariables for t in group]
        for rows in zip(*mds, strict=True):
            v = rows[0]
            cells = []
            for attr in ("min", "max", "start"):
                values = ["" if getattr(r, attr) is None else str(getattr(r, attr)) for r in rows]
                cells.append(values[0] if len(set(values)) == 1 else " / ".join(values))
            lines.append(f"| {', '.join(group)} | `{v.name}` | {v.causality} | {v.unit or ''} | "
                         f"{cells[0]} | {cells[1]} | {cells[2]} | {v.description or ''} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python build.py",
        description="Build the backhoe FMUs and BackhoeSystem.ssp (only what changed).")
    ap.add_argument("--out", type=Path, default=None,
                    help=f"output folder (default: {default_build_dir()})")
    ap.add_argument("--force", action="store_true", help="rebuild everything")
    ap.add_argument("--interface-table", action="store_true",
                    help="print the Markdown interface table of the FMUs "
                         "(for docs/fmu-interface.md)")
    args = ap.parse_args(argv)
    try:
        built = build_all(args.out, force=args.force, quiet=args.interface_table)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.interface_table:
        print(interface_table(built.fmus), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
