"""Package one pythonfmu slave of ``fmus/`` as an FMI 2.0 co-simulation FMU.

pythonfmu provides the Python side of every FMU here (``Fmi2Slave``, its variables and its
modelDescription); this module puts the archive together so that the FMU works in any FMI host
(docs/fmus-in-other-tools.md):

- **Binaries.** ``binaries/linux64/<model>.so`` is compiled from ``fmus/native/pyfmi2.c`` with
  the system C compiler (``$CC`` or ``cc``) against fmpy's FMI 2 headers; with the ``ziglang``
  package installed, the same file is cross-compiled into ``binaries/win64/<model>.dll``,
  ``binaries/darwin64/<model>.dylib`` (x86_64) and ``binaries/aarch64-darwin/<model>.dylib``
  (:data:`CROSS_PLATFORMS`). The binary loads in a process that knows nothing about Python,
  finds and starts the Python the FMU was built with (or the one named by
  ``$BACKHOE_FMU_PYTHON``/``$BACKHOE_FMU_LIBPYTHON``), and never crashes its host at exit (see
  the C file's header for the reasons it replaces pythonfmu's own library).
- **Sources.** ``sources/`` holds the binary's C sources (``pyfmi2.c`` and the generated
  ``bootstrap_py.h``), listed in the modelDescription's ``<SourceFiles>`` and in
  ``sources/buildDescription.xml``, so that an importing tool can compile the binary for its
  own platform (``fmpy.build.build_platform_binary``).
- **Private code.** The slave, its base, ``components/`` (without the design-analysis tools) and
  pythonfmu's Python package are copied into one package ``backhoe_fmu_<digest>`` in
  ``resources/``, with their imports of ``components``, ``fmus`` and ``pythonfmu`` rewritten to
  that name. The digest covers every input of the FMU, so the name cannot collide with another
  FMU, another build of this project or the host's own packages.
- **Lean run time.** At build time the bundle is imported in a child process exactly as the
  binary imports it; the build fails if that needs anything outside the standard library and
  numpy (scipy in an FMU crashed C hosts at exit: its bundled libgfortran) or reaches a module
  outside the bundle.
- **Stated requirements.** ``resources/requirements.txt`` (the lowest versions the code needs,
  for ``pythonfmu deploy``), ``resources/fmi2-python.cfg`` (read by the binary: the code's
  entry point and the Python recorded at build time), a ``<VendorAnnotations>`` entry in the
  modelDescription and ``documentation/index.html`` say what a host machine needs.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from html import escape
from importlib.metadata import version as dist_version
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, fromstring, tostring

HERE = Path(__file__).resolve().parent
NATIVE = HERE / "native"
BASE = HERE / "backhoe_fmu_base.py"

#: the lowest versions the FMU code needs at run time (the standard library and numpy)
REQUIRES_PYTHON = ">=3.10"
RUNTIME_REQUIREMENTS = ("numpy>=1.23",)

#: modules an FMU may import at run time besides its own bundle and the standard library
ALLOWED_RUNTIME_PACKAGES = frozenset({"numpy"})

#: modules the compiled kernels create in memory (Cython's runtime module; nothing is imported)
CYTHON_RUNTIME_MODULES = frozenset({"cython_runtime"})

#: roots whose absolute imports are redirected into the private bundle
BUNDLED_ROOTS = ("components", "fmus", "pythonfmu")

#: what the FMUs really do: they need a Python interpreter (the execution tool), accept any
#: step size, can get/set their state for rollback; no input interpolation, no state
#: serialisation, any number of instances per process
CAPABILITIES = {
    "needsExecutionTool": True,
    "canHandleVariableCommunicationStepSize": True,
    "canInterpolateInputs": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": False,
}

PLATFORM = "linux64"   # the binary the system compiler builds (this project builds on Linux)

#: platforms cross-compiled with zig (the ``ziglang`` package) when it is installed:
#: FMI 2 platform folder -> (zig target, library suffix, FMI 3 platform tuple)
CROSS_PLATFORMS = {
    "win64": ("x86_64-windows-gnu", ".dll", "x86_64-windows"),
    "darwin64": ("x86_64-macos", ".dylib", "x86_64-darwin"),
    "aarch64-darwin": ("aarch64-macos", ".dylib", "aarch64-darwin"),
}

#: the library suffix of every platform folder
SUFFIXES = {PLATFORM: ".so", **{k: v[1] for k, v in CROSS_PLATFORMS.items()}}

#: C sources of the binary put into ``sources/`` (the header is generated from bootstrap.py)
SOURCE_FILES = ("pyfmi2.c", "bootstrap_py.h")


class PackagingError(RuntimeError):
    """Packaging an FMU failed; the message names the FMU and the step."""


@dataclass(frozen=True)
class PythonRuntime:
    """The interpreter an FMU records for hosts that are not Python processes."""

    executable: str
    libpython: str
    version: str          # major.minor, e.g. "3.11"
    full_version: str     # e.g. "3.11.7"

    @classmethod
    def current(cls) -> PythonRuntime:
        major, minor = sys.version_info[:2]
        libdir = sysconfig.get_config_var("LIBDIR") or ""
        soname = sysconfig.get_config_var("INSTSONAME") or ""
        lib = str(Path(libdir) / soname) if libdir and soname else ""
        if sys.platform == "win32":   # python3XY.dll beside the base interpreter
            lib = str(Path(sys.base_prefix) / f"python{major}{minor}.dll")
        elif sysconfig.get_config_var("PYTHONFRAMEWORK"):   # a macOS framework build
            lib = str(Path(sysconfig.get_config_var("PYTHONFRAMEWORKPREFIX") or "")
                      / (sysconfig.get_config_var("LDLIBRARY") or ""))
        elif not sysconfig.get_config_var("Py_ENABLE_SHARED"):
            lib = ""  # a static interpreter: hosts must name a libpython themselves
        return cls(sys.executable, lib, f"{major}.{minor}", sys.version.split()[0])


# ---------------------------------------------------------------------- sources of a bundle
def _components_dir() -> Path:
    import components

    return Path(components.__file__).resolve().parent


def _pythonfmu_dir() -> Path:
    import pythonfmu

    return Path(pythonfmu.__file__).resolve().parent


def bundle_sources(wrapper: Path, extra: tuple[Path, ...] = ()) -> dict[str, Path]:
    """Files of the private bundle of ``wrapper`` (and of the ``extra`` modules it imports
    from ``fmus/``): {path inside the package: source file}."""
    files: dict[str, Path] = {}
    comp = _components_dir()
    for f in sorted(comp.rglob("*.py")):
        rel = f.relative_to(comp)
        if rel.parts[0] in ("analysis", "__pycache__"):
            continue  # design-analysis tools (scipy, python-control): not needed at run time
        files[str(Path("components") / rel)] = f
    pfmu = _pythonfmu_dir()
    for name in ("__init__", "_version", "builder", "default_experiment", "enums",
                 "fmi2slave", "logmsg", "osutil", "variables"):
        files[f"pythonfmu/{name}.py"] = pfmu / f"{name}.py"
    files["fmus/backhoe_fmu_base.py"] = BASE
    for f in (*extra, wrapper):
        files[f"fmus/{Path(f).name}"] = Path(f)
    return files


def rewrite_imports(source: str, package: str, filename: str = "<source>") -> str:
    """``source`` with absolute imports of :data:`BUNDLED_ROOTS` moved under ``package``.

    ``from components.drive import X`` becomes ``from <package>.components.drive import X`` and
    ``import pythonfmu.enums as e`` becomes ``import <package>.pythonfmu.enums as e``; relative
    imports are left as they are. A plain ``import components`` (which would bind another name
    after the rewrite) is refused.
    """
    lines = source.splitlines(keepends=True)
    edits = []
    for l0, c0, l1, c1, node in _bundled_imports(source, filename):
        if isinstance(node, ast.ImportFrom):
            new = ast.ImportFrom(module=f"{package}.{node.module}", names=node.names, level=0)
        else:
            new = ast.Import(names=[
                ast.alias(name=f"{package}.{a.name}", asname=a.asname)
                if a.name.split(".")[0] in BUNDLED_ROOTS else a for a in node.names])
        edits.append((l0, c0, l1, c1, ast.unparse(new)))
    for l0, c0, l1, c1, text in sorted(edits, reverse=True):
        head = lines[l0 - 1].encode()[:c0].decode()
        tail = lines[l1 - 1].encode()[c1:].decode()
        lines[l0 - 1:l1] = [head + text + tail]
    return "".join(lines)


@functools.lru_cache(maxsize=256)
def _bundled_imports(source: str, filename: str) -> tuple:
    """The imports of :data:`BUNDLED_ROOTS` in ``source``, each ``(line, column, end line,
    end column, node)``: parsed once per source, whichever bundle it goes into (a build
    rewrites the same files for each of its FMUs)."""
    tree = ast.parse(source, filename)
    sites = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            bundled = (node.level == 0 and bool(node.module)
                       and node.module.split(".")[0] in BUNDLED_ROOTS)
        elif isinstance(node, ast.Import):
            names = [a for a in node.names if a.name.split(".")[0] in BUNDLED_ROOTS]
            for a in names:
                if a.asname is None:
                    raise PackagingError(
                        f"{filename}:{node.lineno}: 'import {a.name}' cannot be bundled; "
                        f"write 'from ... import' or 'import {a.name} as name'")
            bundled = bool(names)
        else:
            continue
        if bundled:
            sites.append((node.lineno, node.col_offset, node.end_lineno, node.end_col_offset,
                          node))
    return tuple(sites)


def _package_init(package: str, fmu_type: str, modules: list[str]) -> str:
    return (
        f'"""Private code bundle of the {fmu_type} FMU (backhoe-cosim), see\n'
        f'documentation/index.html. Every module is imported at once, so that a loaded FMU\n'
        f'needs nothing more from its extraction folder."""\n\n'
        f"import importlib as _importlib\n\n"
        f"MODULES = {tuple(modules)!r}\n\n"
        f"for _name in MODULES:\n"
        f"    _importlib.import_module(__name__ + '.' + _name)\n")


def _module_name(rel: str) -> str:
    parts = list(Path(rel).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


# ---------------------------------------------------------------------- binary
def _compiler() -> list[str]:
    from components.native import c_compiler

    cc = c_compiler()
    if cc is None:
        raise PackagingError(
            "no C compiler found: the FMU binary is compiled from fmus/native/pyfmi2.c; "
            "install gcc or clang, or set CC")
    return cc


def _fmi_headers() -> Path:
    import fmpy

    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (headers / "fmi2Functions.h").exists():
        raise PackagingError(f"fmpy's FMI 2 headers not found in {headers}")
    return headers


def _c_string(text: str) -> str:
    """``text`` as a C string literal (one line per source line)."""
    out = []
    for line in text.splitlines(keepends=True):
        esc = line.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        out.append(f'    "{esc}"')
    return "\n".join(out)


def binary_inputs() -> list[Path]:
    return [NATIVE / "pyfmi2.c", NATIVE / "bootstrap.py"]


def bootstrap_header() -> str:
    """``bootstrap_py.h``: ``bootstrap.py`` as the C string ``BOOTSTRAP_PY``."""
    return ("/* generated from fmus/native/bootstrap.py */\n"
            "static const char BOOTSTRAP_PY[] =\n"
            f"{_c_string((NATIVE / 'bootstrap.py').read_text())};\n")


def binary_sources() -> dict[str, bytes]:
    """The binary's sources as they go into an FMU's ``sources/``: {file name: content}."""
    return {"pyfmi2.c": (NATIVE / "pyfmi2.c").read_bytes(),
            "bootstrap_py.h": bootstrap_header().encode()}


def build_description(model_identifier: str) -> bytes:
    """``sources/buildDescription.xml`` (FMI 3.0's format, which fmpy and other importers also
    read for FMI 2 FMUs): one build configuration per platform of :data:`SUFFIXES`."""
    root = Element("fmiBuildDescription", fmiVersion="3.0")
    for platform in ("x86_64-linux", *(v[2] for v in CROSS_PLATFORMS.values())):
        bc = SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier,
                        platform=platform)
        sfs = SubElement(bc, "SourceFileSet", language="C11")
        SubElement(sfs, "SourceFile", name="pyfmi2.c")
        if platform.endswith("linux"):
            for lib in ("dl", "pthread"):
                SubElement(bc, "Library", name=lib, external="true",
                           description="part of the C library from glibc 2.34 on")
    return parseString(tostring(root, "utf-8")).toprettyxml(encoding="UTF-8")


def cross_compiler() -> list[str] | None:
    """The command of zig's C compiler (the ``ziglang`` package), or None when not installed."""
    import importlib.util

    if importlib.util.find_spec("ziglang") is None:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def compile_kernels(dest: Path) -> tuple[list[Path] | None, str]:
    """The compiled kernels of ``components/kernels`` (Cython, :mod:`components.native`),
    copied into the folder ``dest`` for the bundles.

    They are compiled once per machine into the kernels' cache
    (:func:`components.native.cached_kernels`: the same sources, Cython, flags and machine
    give the same modules) and copied from there, so a build compiles them only when one of
    those changed. Returns ``(paths, "")``, or ``(None, reason)`` when they cannot be
    compiled here (no Cython or no Python headers, say): the FMUs then run the same physics
    in Python, only slower.
    """
    from components import native

    try:
        cached = native.cached_kernels()
        paths = [cached / f"{name}{native.SUFFIX}" for name in native.KERNELS]
        dest = Path(dest)
        dest.mkdir(parents=True, exist_ok=True)
        for p in paths:
            shutil.copyfile(p, dest / p.name)
        return [dest / p.name for p in paths], ""
    except (RuntimeError, OSError) as exc:
        return None, str(exc)


def cross_cache_dir() -> Path:
    """Folder of the cross-compiled binaries (``$BACKHOE_COSIM_BINARIES``, else
    ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/binaries``)."""
    from components.cache import cache_folder

    return cache_folder("BACKHOE_COSIM_BINARIES", "binaries")


@functools.cache
def _zig_version(zig: tuple[str, ...]) -> str:
    proc = subprocess.run([*zig[:-1], "version"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise PackagingError(f"zig does not run ({' '.join(zig[:-1])} version):\n"
                             f"{proc.stderr.strip()}")
    return proc.stdout.strip()


def cross_digest(platform: str, extra_flags: tuple[str, ...], zig: list[str]) -> str:
    """Hash of what the ``platform`` binary is made of: the C file, ``bootstrap.py``, fmpy's
    FMI 2 headers, the flags, the target and zig's version (not where zig is installed)."""
    h = hashlib.sha256()
    for name, content in binary_sources().items():
        h.update(name.encode() + b"\0" + content)
    for header in sorted(_fmi_headers().glob("fmi2*.h")):
        h.update(header.name.encode() + b"\0" + header.read_bytes())
    h.update(repr((CROSS_PLATFORMS[platform], extra_flags, _zig_version(tuple(zig)))).encode())
    return h.hexdigest()[:16]


def compile_binary(dest: Path, extra_flags: tuple[str, ...] = (),
                   platform: str = PLATFORM) -> Path:
    """Compile ``pyfmi2.c`` (with ``bootstrap.py`` built in) into the shared library ``dest``
    for ``platform`` (:data:`PLATFORM` with the system compiler, or one of
    :data:`CROSS_PLATFORMS` with zig).

    ``extra_flags`` go to the compiler (the tests add ``-Werror``).

    A cross-compiled binary is kept in :func:`cross_cache_dir`, under :func:`cross_digest`,
    and copied from there when nothing it is made of changed. zig keys its own cache of the C
    libraries it builds for a target (mingw-w64's for Windows: about 5 minutes of one core)
    by the folder zig is installed in, so every new virtual environment would build them
    again; this cache is keyed by zig's version instead. Concurrent builds of the same binary
    (the test workers) wait for one compile. The cache keeps the
    :data:`components.cache.KEEP` binaries used last."""
    dest = Path(dest)
    if platform != PLATFORM and platform not in CROSS_PLATFORMS:
        raise PackagingError(f"unknown FMU platform {platform!r}; known: "
                             f"{', '.join(SUFFIXES)}")
    if platform == PLATFORM:
        return _compile_binary(dest, extra_flags, platform)
    zig = cross_compiler()
    if zig is None:
        raise PackagingError(f"cross-compiling the {platform} binary needs zig: "
                             f"pip install ziglang")
    cached = (cross_cache_dir() / cross_digest(platform, extra_flags, zig)
              / f"pyfmi2{SUFFIXES[platform]}")
    from components.cache import folder_lock, prune, used

    compiled = False
    with folder_lock(cached.parent):
        if not cached.exists():
            part = cached.with_name(f".{cached.name}.{uuid.uuid4().hex}")
            try:
                _compile_binary(part, extra_flags, platform)
                part.replace(cached)
            finally:
                part.unlink(missing_ok=True)
            compiled = True
        shutil.copyfile(cached, dest)
        used(cached.parent)
    if compiled:
        prune(cross_cache_dir())
    return dest


def _compile_binary(dest: Path, extra_flags: tuple[str, ...], platform: str) -> Path:
    with tempfile.TemporaryDirectory(prefix="backhoe_cc_") as tmp:
        (Path(tmp) / "bootstrap_py.h").write_text(bootstrap_header())
        common = ["-shared", "-O2", "-std=c11", "-Wall", "-Wextra", *extra_flags,
                  "-fvisibility=hidden", "-I", str(_fmi_headers()), "-I", tmp,
                  str(NATIVE / "pyfmi2.c")]
        if platform == PLATFORM:
            out = dest
            cmd = [*_compiler(), "-fPIC", *common, "-o", str(out),
                   "-Wl,-z,nodelete", "-Wl,--no-undefined", "-ldl", "-lpthread"]
        else:
            zig = cross_compiler()
            # the library's own name (the DLL's export name, the dylib's install name) is
            # pyfmi2; the linker's .pdb and .lib stay in tmp
            out = Path(tmp) / f"pyfmi2{SUFFIXES[platform]}"
            target = CROSS_PLATFORMS[platform][0]
            name = ["-Wl,-install_name,@rpath/pyfmi2.dylib"] if "macos" in target else []
            cmd = [*zig, "-target", target, *common, *name, "-o", str(out)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        if proc.returncode != 0:
            raise PackagingError(f"compiling the FMU binary for {platform} failed "
                                 f"({' '.join(cmd)}):\n{proc.stderr.strip()}")
        if out != dest:
            shutil.copyfile(out, dest)
    return dest


def compile_binaries(folder: Path, extra_flags: tuple[str, ...] = ()
                     ) -> tuple[dict[str, Path], str]:
    """The binary for every platform that can be built here, into ``folder``.

    Returns ``({platform: library}, note)``: always :data:`PLATFORM`; the
    :data:`CROSS_PLATFORMS` when zig is installed, else the note says why they are missing.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    built = {PLATFORM: compile_binary(folder / f"pyfmi2-{PLATFORM}.so", extra_flags)}
    if cross_compiler() is None:
        return built, ("no win64/darwin64 binaries: zig is not installed (pip install ziglang); "
                       "the FMUs carry their C sources for other platforms")
    for platform, (_target, suffix, _tuple) in CROSS_PLATFORMS.items():
        built[platform] = compile_binary(folder / f"pyfmi2-{platform}{suffix}", extra_flags,
                                         platform)
    return built, ""


# ---------------------------------------------------------------------- modelDescription
_DESCRIBE = r"""
import importlib.util, json, sys
boot, resources, package, module, cls = sys.argv[1:6]
spec = importlib.util.spec_from_file_location("_backhoe_fmu_bootstrap", boot)
b = importlib.util.module_from_spec(spec); spec.loader.exec_module(b)
before = set(sys.modules)
slave_cls = b.load(resources, package, module, cls)
slave = slave_cls(instance_name="describe", resources=resources)
options = json.loads(sys.argv[6])
from xml.etree.ElementTree import tostring
xml = tostring(slave.to_xml(options), encoding="unicode")
loaded = sorted({m.split(".")[0] for m in set(sys.modules) - before})
print(json.dumps({"xml": xml, "loaded": loaded, "model": slave.modelName}))
"""


def _describe(resources: Path, package: str, module: str, cls: str, fmu_type: str) -> dict:
    options = {k: v for k, v in CAPABILITIES.items()}
    cmd = [sys.executable, "-c", _DESCRIBE, str(NATIVE / "bootstrap.py"), str(resources),
           package, module, cls, json.dumps(options)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=str(resources))
    if proc.returncode != 0:
        raise PackagingError(f"{fmu_type}: importing the FMU's code bundle failed:\n"
                             f"{proc.stderr.strip()}")
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    stdlib = set(sys.stdlib_module_names)
    outside = [m for m in doc["loaded"] if m != package and m not in stdlib
               and m not in ALLOWED_RUNTIME_PACKAGES and m not in CYTHON_RUNTIME_MODULES
               and not m.startswith("_")]
    if outside:
        raise PackagingError(
            f"{fmu_type}: the FMU imports {', '.join(outside)} at run time; allowed are the "
            f"standard library, {', '.join(sorted(ALLOWED_RUNTIME_PACKAGES))} and its own "
            f"bundle (an import of components, fmus or pythonfmu that the bundling missed, or "
            f"a build- or analysis-time dependency)")
    return doc


def _vendor_annotation(runtime: PythonRuntime) -> Element:
    va = Element("VendorAnnotations")
    tool = SubElement(va, "Tool", name="backhoe-cosim")
    SubElement(tool, "PythonRuntime", {
        "requiresPython": REQUIRES_PYTHON,
        "requirements": " ".join(RUNTIME_REQUIREMENTS),
        "builtWith": f"CPython {runtime.full_version}",
        "executable": runtime.executable,
        "libpython": runtime.libpython,
        "environmentVariables": "BACKHOE_FMU_PYTHON BACKHOE_FMU_LIBPYTHON",
        "documentation": "documentation/index.html",
    })
    return va


def _finish_model_description(xml: str, guid: str, runtime: PythonRuntime) -> bytes:
    root = fromstring(xml)
    root.set("guid", guid)
    cs = root.find("CoSimulation")
    files = SubElement(cs, "SourceFiles")   # the C files to compile (the header is included)
    SubElement(files, "File", name="pyfmi2.c")
    # FMI 2.0 schema order: ... LogCategories, DefaultExperiment, VendorAnnotations,
    # ModelVariables, ModelStructure
    pos = list(root).index(root.find("ModelVariables"))
    root.insert(pos, _vendor_annotation(runtime))
    return parseString(tostring(root, "utf-8")).toprettyxml(encoding="UTF-8")


def _documentation(fmu_type: str, md: bytes, runtime: PythonRuntime,
                   platforms: list[str]) -> str:
    root = fromstring(md)
    rows = []
    for v in root.iter("ScalarVariable"):
        typ = next(iter(v))
        rows.append("<tr>" + "".join(f"<td>{escape(str(x))}</td>" for x in (
            v.get("name"), v.get("causality"), typ.get("unit", ""), typ.get("min", ""),
            typ.get("max", ""), typ.get("start", ""), v.get("description", ""))) + "</tr>")
    req = " ".join(RUNTIME_REQUIREMENTS)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(fmu_type)}</title></head>
<body>
<h1>{escape(fmu_type)}</h1>
<p>{escape(root.get("description") or "")}</p>
<h2>What a host needs</h2>
<p>This FMI 2.0 co-simulation FMU ({escape(", ".join(platforms))}; and any other
platform from its C sources in <code>sources/</code>) runs Python code. The host machine needs
CPython {escape(REQUIRES_PYTHON)}, built as a shared library (<code>libpython3.X.so</code>,
<code>libpython3.X.dylib</code> or <code>python3X.dll</code>), with
{escape(req)} installed (<code>python -m pip install -r resources/requirements.txt</code>, or
<code>pythonfmu deploy -f {escape(fmu_type)}.fmu</code>).</p>
<ul>
<li>In a Python host (fmpy, PyFMI, ...) the FMU runs in that host's interpreter.</li>
<li>In any other host it loads <code>$BACKHOE_FMU_LIBPYTHON</code>, else the libpython of
the interpreter <code>$BACKHOE_FMU_PYTHON</code>, else the libpython it was built with
(<code>{escape(runtime.libpython or "none recorded")}</code>), else
<code>libpython{escape(runtime.version)}.so.1.0</code> (macOS:
<code>libpython{escape(runtime.version)}.dylib</code>; Windows:
<code>python{escape(runtime.version.replace(".", ""))}.dll</code> beside the interpreter or in
its virtual environment's home) from the system library path, and starts it as the executable
<code>$BACKHOE_FMU_PYTHON</code>, else <code>{escape(runtime.executable)}</code> (so that a
virtual environment's packages are found).</li>
<li>The compiled kernels in the bundle are built for the machine the FMU was built on
(CPython {escape(runtime.version)}+, stable ABI); elsewhere the FMU runs the same kernels in
Python, with the same results, slower.</li>
<li>A missing Python or package is reported through the FMI logger and
<code>fmi2Instantiate</code> returns NULL.</li>
</ul>
<p>Built with CPython {escape(runtime.full_version)}. Resource URIs <code>file:///path</code>,
<code>file:/path</code> and <code>file://localhost/path</code> are accepted.</p>
<h2>Variables</h2>
<table border="1"><tr><th>name</th><th>causality</th><th>unit</th><th>min</th><th>max</th>
<th>start</th><th>description</th></tr>
{chr(10).join(rows)}
</table>
</body></html>
"""


# ---------------------------------------------------------------------- one FMU
def inputs_digest(fmu_type: str, wrapper: Path, runtime: PythonRuntime,
                  extra: tuple[Path, ...] = ()) -> str:
    """Hash of everything that goes into the FMU (sources, binary, runtime, this packager)."""
    h = hashlib.sha256()
    h.update(fmu_type.encode())
    for rel, f in sorted(bundle_sources(wrapper, extra).items()):
        h.update(rel.encode())
        h.update(f.read_bytes())
    for f in [*binary_inputs(), Path(__file__)]:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    from components import native

    h.update(native.digest().encode())   # the compiled kernels: .pxd files, Cython, flags
    h.update(json.dumps([CAPABILITIES, RUNTIME_REQUIREMENTS, REQUIRES_PYTHON,
                         runtime.__dict__, dist_version("pythonfmu")],
                        sort_keys=True).encode())
    return h.hexdigest()


def _compile_bytecode(package_dir: Path) -> None:
    """The bundle's bytecode for this Python (``__pycache__/*.cpython-3XX.pyc``), checked by
    the hash of its source rather than its time stamp (an unpacked FMU's files carry the time
    of unpacking): an instance imports its bundle without compiling it, even where Python
    writes no bytecode (``PYTHONDONTWRITEBYTECODE``) or the FMU's folder is read-only. Another
    Python ignores them and compiles the sources as before."""
    import compileall
    import py_compile

    for stale in package_dir.rglob("__pycache__"):
        shutil.rmtree(stale)
    if not compileall.compile_dir(str(package_dir), quiet=1, force=True,
                                  invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH):
        raise PackagingError(f"compiling the bundle's bytecode in {package_dir} failed")


def package_fmu(fmu_type: str, wrapper: Path, cls: str, dest: Path,
                binary: Path | dict[str, Path], runtime: PythonRuntime | None = None,
                digest: str | None = None, extra: tuple[Path, ...] = (),
                kernels: list[Path] | None = None) -> Path:
    """Write the FMU ``dest`` for the slave class ``cls`` of the wrapper file ``wrapper``.

    ``binary`` is the compiled :func:`compile_binary` library (the same for every FMU type)
    for :data:`PLATFORM`, or ``{platform: library}`` from :func:`compile_binaries`;
    ``extra`` are further wrapper modules of ``fmus/`` that ``wrapper`` imports; ``kernels`` the
    compiled :func:`compile_kernels` modules, put into the bundle's
    ``components/kernels/compiled`` (without them the FMU runs its Python kernels).
    """
    runtime = runtime or PythonRuntime.current()
    binaries = dict(binary) if isinstance(binary, dict) else {PLATFORM: Path(binary)}
    unknown = set(binaries) - set(SUFFIXES)
    if unknown:
        raise PackagingError(f"{fmu_type}: unknown binary platform(s) {sorted(unknown)}")
    wrapper = Path(wrapper).resolve()
    if not wrapper.is_file():
        raise PackagingError(f"{fmu_type}: wrapper module {wrapper} not found")
    digest = digest or inputs_digest(fmu_type, wrapper, runtime, extra)
    package = f"backhoe_fmu_{digest[:16]}"
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"backhoe-cosim:{fmu_type}:{digest}")) + "}"
    module = f"{package}.fmus.{wrapper.stem}"
    with tempfile.TemporaryDirectory(prefix="backhoe_fmu_") as tmp:
        res = Path(tmp) / "resources"
        pkg = res / package
        modules = []
        for rel, src in bundle_sources(wrapper, extra).items():
            target = pkg / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(rewrite_imports(src.read_text(), package, str(src)))
            modules.append(_module_name(rel))
        if kernels is not None:
            compiled = pkg / "components" / "kernels" / "compiled"
            compiled.mkdir(parents=True, exist_ok=True)
            for path in kernels:
                shutil.copyfile(path, compiled / Path(path).name)
        (pkg / "fmus" / "__init__.py").write_text('"""The FMU\'s slave and its base."""\n')
        modules.append("fmus")
        (pkg / "__init__.py").write_text(_package_init(package, fmu_type, sorted(modules)))
        (res / "requirements.txt").write_text("".join(f"{r}\n" for r in RUNTIME_REQUIREMENTS))
        (res / "fmi2-python.cfg").write_text(
            "# read by the binaries/: the FMU's Python entry point and the Python it\n"
            "# was built with (BACKHOE_FMU_PYTHON / BACKHOE_FMU_LIBPYTHON override them)\n"
            f"package={package}\nmodule={module}\nclass={cls}\nguid={guid}\n"
            f"libpython={runtime.libpython}\nexecutable={runtime.executable}\n"
            f"python_version={runtime.version}\n")
        doc = _describe(res, package, module, cls, fmu_type)
        if doc["model"] != fmu_type:
            raise PackagingError(f"{fmu_type}: the slave's model name is {doc['model']!r}")
        md = _finish_model_description(doc["xml"], guid, runtime)
        _compile_bytecode(pkg)
        dest = Path(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp_fmu = dest.with_name(dest.name + ".part")
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            for platform, path in binaries.items():
                z.write(path, f"binaries/{platform}/{fmu_type}{SUFFIXES[platform]}")
            for name, content in binary_sources().items():
                z.writestr(f"sources/{name}", content)
            z.writestr("sources/buildDescription.xml", build_description(fmu_type))
            z.writestr("documentation/index.html",
                       _documentation(fmu_type, md, runtime, list(binaries)))
            for f in sorted(res.rglob("*")):
                if f.is_file() and ("__pycache__" not in f.parts or f.suffix == ".pyc"):
                    z.write(f, str(Path("resources") / f.relative_to(res)))
        tmp_fmu.replace(dest)
    return dest
