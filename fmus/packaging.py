"""Package one pythonfmu slave of ``fmus/`` as an FMI 2.0 co-simulation FMU.

pythonfmu provides the Python side of every FMU here (``Fmi2Slave``, its variables and its
modelDescription); this module puts the archive together so that the FMU works in any FMI host
(docs/fmus-in-other-tools.md):

- **Binary.** ``binaries/linux64/<model>.so`` is compiled from ``fmus/native/pyfmi2.c`` with
  the system C compiler (``$CC`` or ``cc``) against fmpy's FMI 2 headers. It loads in a process
  that knows nothing about Python, finds and starts the Python the FMU was built with (or the
  one named by ``$BACKHOE_FMU_PYTHON``/``$BACKHOE_FMU_LIBPYTHON``), and never crashes its host
  at exit (see the C file's header for the reasons it replaces pythonfmu's own library).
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
import hashlib
import json
import os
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

PLATFORM = "linux64"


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
        libdir = sysconfig.get_config_var("LIBDIR") or ""
        soname = sysconfig.get_config_var("INSTSONAME") or ""
        lib = str(Path(libdir) / soname) if libdir and soname else ""
        if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
            lib = ""  # a static interpreter: hosts must name a libpython themselves
        return cls(sys.executable, lib, f"{sys.version_info[0]}.{sys.version_info[1]}",
                   sys.version.split()[0])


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
    tree = ast.parse(source, filename)
    lines = source.splitlines(keepends=True)
    edits: list[tuple[int, int, int, int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] in BUNDLED_ROOTS:
            new = ast.ImportFrom(module=f"{package}.{node.module}", names=node.names, level=0)
        elif isinstance(node, ast.Import) and any(
                a.name.split(".")[0] in BUNDLED_ROOTS for a in node.names):
            names = []
            for a in node.names:
                if a.name.split(".")[0] in BUNDLED_ROOTS:
                    if a.asname is None:
                        raise PackagingError(
                            f"{filename}:{node.lineno}: 'import {a.name}' cannot be bundled; "
                            f"write 'from ... import' or 'import {a.name} as name'")
                    a = ast.alias(name=f"{package}.{a.name}", asname=a.asname)
                names.append(a)
            new = ast.Import(names=names)
        else:
            continue
        edits.append((node.lineno, node.col_offset, node.end_lineno, node.end_col_offset,
                      ast.unparse(new)))
    for l0, c0, l1, c1, text in sorted(edits, reverse=True):
        head = lines[l0 - 1].encode()[:c0].decode()
        tail = lines[l1 - 1].encode()[c1:].decode()
        lines[l0 - 1:l1] = [head + text + tail]
    return "".join(lines)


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
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise PackagingError(
            "no C compiler found: the FMU binary is compiled from fmus/native/pyfmi2.c; "
            "install gcc or clang, or set CC")
    return cc.split()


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


def compile_kernels(dest: Path) -> tuple[list[Path] | None, str]:
    """Compile the kernels of ``components/kernels`` (Cython, :mod:`components.native`) into
    the folder ``dest`` for the bundles.

    Returns ``(paths, "")``, or ``(None, reason)`` when they cannot be compiled here (no Cython
    or no Python headers, say): the FMUs then run the same physics in Python, only slower.
    """
    from components import native

    try:
        return native.compile_kernels(Path(dest)), ""
    except RuntimeError as exc:
        return None, str(exc)


def compile_binary(dest: Path, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile ``pyfmi2.c`` (with ``bootstrap.py`` built in) into the shared library ``dest``.

    ``extra_flags`` go to the compiler (the tests add ``-Werror``)."""
    dest = Path(dest)
    with tempfile.TemporaryDirectory(prefix="backhoe_cc_") as tmp:
        header = Path(tmp) / "bootstrap_py.h"
        header.write_text("/* generated from fmus/native/bootstrap.py */\n"
                          "static const char BOOTSTRAP_PY[] =\n"
                          f"{_c_string((NATIVE / 'bootstrap.py').read_text())};\n")
        cmd = [*_compiler(), "-shared", "-fPIC", "-O2", "-std=c11", "-Wall", "-Wextra",
               *extra_flags, "-fvisibility=hidden", "-I", str(_fmi_headers()), "-I", tmp,
               str(NATIVE / "pyfmi2.c"), "-o", str(dest),
               "-Wl,-z,nodelete", "-Wl,--no-undefined", "-ldl", "-lpthread"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise PackagingError(f"compiling the FMU binary failed ({' '.join(cmd)}):\n"
                                 f"{proc.stderr.strip()}")
    return dest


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
    # FMI 2.0 schema order: ... LogCategories, DefaultExperiment, VendorAnnotations,
    # ModelVariables, ModelStructure
    pos = list(root).index(root.find("ModelVariables"))
    root.insert(pos, _vendor_annotation(runtime))
    return parseString(tostring(root, "utf-8")).toprettyxml(encoding="UTF-8")


def _documentation(fmu_type: str, md: bytes, runtime: PythonRuntime) -> str:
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
<p>This FMI 2.0 co-simulation FMU (linux64) runs Python code. The host machine needs
CPython {escape(REQUIRES_PYTHON)}, built as a shared library (<code>libpython3.X.so</code>), with
{escape(req)} installed (<code>python -m pip install -r resources/requirements.txt</code>, or
<code>pythonfmu deploy -f {escape(fmu_type)}.fmu</code>).</p>
<ul>
<li>In a Python host (fmpy, PyFMI, ...) the FMU runs in that host's interpreter.</li>
<li>In any other host it loads <code>$BACKHOE_FMU_LIBPYTHON</code>, else the libpython it was
built with (<code>{escape(runtime.libpython or "none recorded")}</code>), else
<code>libpython{escape(runtime.version)}.so.1.0</code> from the system library path, and starts
it as the executable <code>$BACKHOE_FMU_PYTHON</code>, else
<code>{escape(runtime.executable)}</code> (so that a virtual environment's packages are
found).</li>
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


def package_fmu(fmu_type: str, wrapper: Path, cls: str, dest: Path, binary: Path,
                runtime: PythonRuntime | None = None, digest: str | None = None,
                extra: tuple[Path, ...] = (), kernels: list[Path] | None = None) -> Path:
    """Write the FMU ``dest`` for the slave class ``cls`` of the wrapper file ``wrapper``.

    ``binary`` is the compiled :func:`compile_binary` library (the same for every FMU type);
    ``extra`` are further wrapper modules of ``fmus/`` that ``wrapper`` imports; ``kernels`` the
    compiled :func:`compile_kernels` modules, put into the bundle's
    ``components/kernels/compiled`` (without them the FMU runs its Python kernels).
    """
    runtime = runtime or PythonRuntime.current()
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
            "# read by binaries/linux64/*.so: the FMU's Python entry point and the Python it\n"
            "# was built with (BACKHOE_FMU_PYTHON / BACKHOE_FMU_LIBPYTHON override them)\n"
            f"package={package}\nmodule={module}\nclass={cls}\nguid={guid}\n"
            f"libpython={runtime.libpython}\nexecutable={runtime.executable}\n"
            f"python_version={runtime.version}\n")
        doc = _describe(res, package, module, cls, fmu_type)
        if doc["model"] != fmu_type:
            raise PackagingError(f"{fmu_type}: the slave's model name is {doc['model']!r}")
        md = _finish_model_description(doc["xml"], guid, runtime)
        dest = Path(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp_fmu = dest.with_name(dest.name + ".part")
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(binary, f"binaries/{PLATFORM}/{fmu_type}.so")
            z.writestr("documentation/index.html", _documentation(fmu_type, md, runtime))
            for f in sorted(res.rglob("*")):
                if f.is_file() and "__pycache__" not in f.parts:
                    z.write(f, str(Path("resources") / f.relative_to(res)))
        tmp_fmu.replace(dest)
    return dest
