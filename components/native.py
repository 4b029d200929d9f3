"""The compiled form of the kernels in :mod:`components.kernels`, and the choice between forms.

The kernels (the drive's, the power unit's and the arm's arithmetic) are plain Python modules;
each has a ``.pxd`` file beside it that declares C types for its records, functions and local
variables (Cython's *pure Python mode*: the ``.py`` is the only definition, it runs as it is,
and Cython compiles the same file to C). Compiled, they give the same numbers to the last bit
(``tests/test_native.py``: every comparison is ``==``) many times faster; the Python form is the
definition and the fallback.

Where the compiled modules come from, in this order:

1. ``components/kernels/compiled/<kernel>.abi3.so`` (CPython's stable ABI, 3.11 and later):
   the FMU build compiles them and puts them into each FMU's private bundle, so an FMU needs no
   compiler, no Cython and nothing but the standard library and numpy where it runs;
2. otherwise, in a source tree or an installed package with Cython and a C compiler, each
   kernel is compiled once into ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/kernels/<digest>/``
   (``$BACKHOE_COSIM_KERNELS`` overrides the folder); the digest covers the ``.py`` and ``.pxd``,
   Cython's version, the flags, the Python ABI and the machine. The folder keeps the
   :data:`components.cache.KEEP` digests used last.

When neither works (no Cython, no compiler or headers, Python 3.10 - the generated code needs
the 3.11 stable ABI for its typed buffers -, a module that does not load, not CPython), the
Python kernels run: nothing that ran before stops running, it runs slower. :func:`status` says
which form is in use and why.

``BACKHOE_NATIVE=0`` selects the Python kernels, ``BACKHOE_NATIVE=1`` makes a missing compiled
form an error (the tests use both); the variable is read whenever a component is created, so
one process can compare the two (``python -m cosim bench``).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.machinery
import importlib.util
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import ModuleType

from .cache import cache_folder, folder_lock, prune, used

HERE = Path(__file__).resolve().parent
SOURCES = HERE / "kernels"
BUNDLED = SOURCES / "compiled"
#: the kernel modules of :mod:`components.kernels`, each a ``.py`` with its ``.pxd``
KERNELS = ("hydraulics", "mechanics", "control")
ENV = "BACKHOE_NATIVE"
#: the stable ABI the compiled modules are built for (memoryviews need 3.11's buffer API)
LIMITED_API = (3, 11)
SUFFIX = ".abi3.so"

#: Cython's options: Python 3 semantics, and ``**`` as Python's float power (without
#: ``cpow`` a float power is computed in complex arithmetic and differs in the last bit)
CYTHON_FLAGS = ("-3", "-X", "cpow=True")
#: C flags: no contraction of multiply-adds and no fast-math keep every operation as Python
#: does it; no sin/cos builtins keep the compiler from merging them into sincos
CFLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math",
          "-fno-builtin-sin", "-fno-builtin-cos", "-fvisibility=hidden",
          f"-DPy_LIMITED_API=0x{LIMITED_API[0]:02X}{LIMITED_API[1]:02X}0000",
          "-DCYTHON_LIMITED_API=1")

_loaded: dict[str, ModuleType] = {}
_reason = "not loaded yet"
_tried = False


class NativeUnavailable(RuntimeError):
    """Compiled kernels were required but cannot be used (the message says why)."""


def switch(env: str, error: type[Exception], off: str, on: str) -> str:
    """``"auto"``, ``"off"`` or ``"on"``: the setting of a compiled form's switch ``env``
    (unset or auto; 0; 1); anything else raises ``error`` saying what 0 (``off``) and 1
    (``on``) select."""
    value = os.environ.get(env, "").strip().lower()
    if value in ("", "auto"):
        return "auto"
    if value in ("0", "no", "off", "false", "python"):
        return "off"
    if value in ("1", "yes", "on", "true", "c", "compiled"):
        return "on"
    raise error(f"{env}={os.environ[env]!r}: expected 0 ({off}), 1 ({on}) or auto")


def _mode() -> str:
    return switch(ENV, NativeUnavailable, "Python kernels", "compiled kernels, required")


def cache_dir() -> Path:
    """Folder of the kernels compiled on first use (see the module docstring)."""
    return cache_folder("BACKHOE_COSIM_KERNELS", "kernels")


def c_compiler() -> list[str] | None:
    """The command of the system C compiler (``$CC``, ``cc`` or ``gcc``), or None."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    return cc.split() if cc else None


def _python_include() -> Path:
    return Path(sysconfig.get_paths()["include"])


def _cython_version() -> str | None:
    try:
        import Cython
    except ImportError:
        return None
    return Cython.__version__


def digest() -> str:
    """Hash of what the compiled modules depend on: sources, Cython, flags, ABI, machine."""
    h = hashlib.sha256()
    for name in KERNELS:
        for ext in (".py", ".pxd"):
            h.update((SOURCES / f"{name}{ext}").read_bytes())
    h.update(repr((_cython_version(), CYTHON_FLAGS, CFLAGS, platform.machine(),
                   platform.system(), sys.implementation.name)).encode())
    return h.hexdigest()[:16]


def _check_toolchain() -> list[str]:
    if sys.implementation.name != "cpython":
        raise RuntimeError(f"{sys.implementation.name} is not CPython")
    if sys.version_info[:2] < LIMITED_API:
        raise RuntimeError(f"Python {sys.version_info[0]}.{sys.version_info[1]}: the compiled "
                           f"kernels need CPython {LIMITED_API[0]}.{LIMITED_API[1]} or later "
                           "(its stable ABI)")
    if _cython_version() is None:
        raise RuntimeError("Cython is not installed (pip install cython)")
    cc = c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler (set CC or install cc)")
    include = _python_include()
    if not (include / "Python.h").exists():
        raise RuntimeError(f"no Python headers (Python.h) in {include}: install the Python "
                           "development package")
    return [*cc, "-I", str(include)]


#: a stable-ABI extension module of one line, compiled before Cython runs (below)
_PROBE = "#include <Python.h>\nPyMODINIT_FUNC PyInit_probe(void) { return NULL; }\n"


def _probe_compiler(cc: list[str], tmp: Path) -> None:
    """Compile :data:`_PROBE` with the kernels' command and flags: a compiler that cannot build
    an extension module is named in a fraction of a second, not after the Cython runs."""
    src = tmp / "probe.c"
    src.write_text(_PROBE)
    cmd = [*cc, *CFLAGS, str(src), "-o", str(tmp / "probe.so")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"the C compiler cannot build an extension module: "
                           f"{' '.join(cmd)} failed (status {proc.returncode})"
                           + (f":\n{proc.stderr.strip()}" if proc.stderr.strip() else ""))


def compile_kernels(dest: Path) -> list[Path]:
    """Generate C from every kernel with Cython and compile it into ``dest/<kernel>.abi3.so``
    (each file replaced atomically); returns the paths. The kernels compile side by side, one
    per core (each is a Cython run and a C compile of its own).

    Raises :class:`RuntimeError` naming what is missing, a compiler that cannot build an
    extension module (a one-line probe, compiled first), or Cython's or the compiler's
    complaint (of the first kernel in :data:`KERNELS` that failed; the kernels not started by
    then are not compiled).
    """
    cc = _check_toolchain()
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="backhoe_kernels_") as tmp:
        _probe_compiler(cc, Path(tmp))
        # the package layout, so that Cython names the modules components.kernels.<kernel>
        pkg = Path(tmp) / "components" / "kernels"
        pkg.mkdir(parents=True)
        (pkg.parent / "__init__.py").write_text("")
        (pkg / "__init__.py").write_text("")
        for name in KERNELS:
            for ext in (".py", ".pxd"):
                shutil.copyfile(SOURCES / f"{name}{ext}", pkg / f"{name}{ext}")
        workers = min(len(KERNELS), os.cpu_count() or 1)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            jobs = [pool.submit(_compile_one, name, Path(tmp), dest, cc) for name in KERNELS]
            try:
                return [job.result() for job in jobs]
            except BaseException:
                pool.shutdown(cancel_futures=True)   # the kernels not started are not compiled
                raise


def _compile_one(name: str, tmp: Path, dest: Path, cc: list[str]) -> Path:
    """Cython and the C compiler for the kernel ``name`` copied into ``tmp``."""
    pkg = tmp / "components" / "kernels"
    c_file = pkg / f"{name}.c"
    cmd = [sys.executable, "-m", "cython", *CYTHON_FLAGS, str(pkg / f"{name}.py"),
           "-o", str(c_file)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
    if proc.returncode != 0:
        raise RuntimeError(f"Cython failed on kernels/{name}.py ({' '.join(cmd)}):\n"
                           f"{(proc.stderr or proc.stdout).strip()}")
    target = dest / f"{name}{SUFFIX}"
    fd, part = tempfile.mkstemp(prefix=f".{name}-", suffix=".so", dir=dest)
    os.close(fd)
    try:
        cmd = [*cc, *CFLAGS, str(c_file), "-o", part, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling kernels/{name}.py's C failed "
                               f"({' '.join(cmd)}):\n{proc.stderr.strip()}")
        os.replace(part, target)
    finally:
        if os.path.exists(part):
            os.unlink(part)
    return target


def open_module(name: str, path: Path) -> ModuleType:
    """Load the compiled kernel ``name`` from ``path`` (as ``<package>.kernels.compiled.<name>``:
    the Python form keeps its own name)."""
    full = f"{__package__}.kernels.compiled.{name}" if __package__ else name
    loader = importlib.machinery.ExtensionFileLoader(full, str(path))
    spec = importlib.util.spec_from_file_location(full, str(path), loader=loader)
    module = importlib.util.module_from_spec(spec)
    # a Cython module enters itself into sys.modules under the name it was compiled as
    # (components.kernels.<name>, the Python form's) when that is free: keep it the Python's
    compiled_as = f"components.kernels.{name}"
    before = sys.modules.get(compiled_as)
    try:
        loader.exec_module(module)
    finally:
        if sys.modules.get(compiled_as) is module:
            if before is None:
                del sys.modules[compiled_as]
            else:
                sys.modules[compiled_as] = before
    return module


def _open_all(folder: Path) -> dict[str, ModuleType]:
    return {name: open_module(name, folder / f"{name}{SUFFIX}") for name in KERNELS}


def _complete(folder: Path) -> bool:
    return all((folder / f"{n}{SUFFIX}").exists() for n in KERNELS)


def cached_kernels() -> Path:
    """The folder of the cache (:func:`cache_dir` / :func:`digest`) that holds every compiled
    kernel, compiled there first if needed. Processes that start together on a new machine
    (test or study workers) take turns: the first compiles, the others wait for it and find
    the modules there. Raises what :func:`compile_kernels` raises, or :class:`OSError`."""
    folder = cache_dir() / digest()
    if not _complete(folder):
        with folder_lock(folder):
            if not _complete(folder):
                compile_kernels(folder)
        prune(cache_dir())
    used(folder)
    return folder


def _load() -> None:
    global _loaded, _reason, _tried
    _tried = True
    if _complete(BUNDLED):
        try:
            _loaded = _open_all(BUNDLED)
            _reason = f"compiled kernels from {BUNDLED}"
        except (ImportError, OSError) as exc:
            _loaded = {}
            _reason = f"Python kernels: the bundled compiled kernels do not load ({exc})"
        return
    if not all((SOURCES / f"{n}.pxd").exists() for n in KERNELS):
        _reason = "Python kernels: neither compiled kernels nor their .pxd files beside the code"
        return
    try:
        folder = cached_kernels()
        _loaded = _open_all(folder)
        _reason = f"compiled kernels from {folder}"
    except (ImportError, OSError, RuntimeError) as exc:
        _loaded = {}
        _reason = f"Python kernels: {exc}"


def compiled(name: str) -> ModuleType | None:
    """The compiled kernel ``name``, or ``None`` for the Python one (``BACKHOE_NATIVE``).

    Raises :class:`NativeUnavailable` when ``BACKHOE_NATIVE=1`` and it cannot be used."""
    if name not in KERNELS:
        raise KeyError(f"no kernel {name!r}: the kernels are {', '.join(KERNELS)}")
    mode = _mode()
    if mode == "off":
        return None
    if not _tried:
        _load()
    module = _loaded.get(name)
    if module is None and mode == "on":
        raise NativeUnavailable(f"{ENV}=1 but {_reason}")
    return module


def kernels(name: str, native: bool | None = None) -> ModuleType:
    """The kernel module ``name`` for a component's ``native`` argument: ``False`` the Python
    form, ``None`` the compiled one when available (``BACKHOE_NATIVE``), ``True`` the compiled
    one or :class:`NativeUnavailable`. Both forms have the same names and give the same
    numbers."""
    python = importlib.import_module(f"{__package__}.kernels.{name}")
    if native is False:
        return python
    if native is True and _mode() == "off":
        raise NativeUnavailable(f"compiled kernels requested, but {ENV}=0")
    module = compiled(name)
    if module is None:
        if native:
            raise NativeUnavailable(f"compiled kernels requested: {status()}")
        return python
    return module


def is_compiled(module: ModuleType) -> bool:
    """Whether a kernel module of :func:`kernels` is the compiled form."""
    return str(getattr(module, "__file__", "")).endswith(SUFFIX)


def status() -> str:
    """Which kernels a component created now would use, and why."""
    mode = _mode()
    if mode == "off":
        return f"Python kernels ({ENV}=0)"
    if not _tried:
        _load()
    return _reason


if all((BUNDLED / f"{n}{SUFFIX}").exists() for n in KERNELS):
    # inside an FMU: load now, while the extraction folder is certain to exist (an FMU's
    # bundle is imported whole at load time and needs nothing from that folder afterwards)
    _load()
