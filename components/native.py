"""The optional compiled kernels of the drive, power-unit and arm steps (``components/kernels.c``).

The per-step kernels of :class:`~components.drive.ValveCylinder` and
:class:`~components.mechanics.Arm` are scalar Python on 2-4 element states; transcribed to C
they run many times faster, and the Python call around them becomes the cost. The C file is a
line-by-line transcription of the Python kernels that keeps the order of every operation,
so both paths give the same numbers to the last bit (``tests/test_native.py``); the Python code
stays the definition and the fallback.

Where the library comes from, in this order:

1. ``_bhkernels.abi3.so`` beside this module (an extension module for CPython's stable ABI,
   3.10 and later): the FMU build compiles it and puts it in each FMU's private bundle, so an
   FMU needs no compiler where it runs;
2. otherwise, when ``kernels.c`` is beside this module (a source tree or an installed package),
   it is compiled once with ``$CC``/``cc`` and the Python headers into
   ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/kernels/<digest>/`` (``$BACKHOE_COSIM_KERNELS``
   overrides the folder); the digest covers the source, the flags and the machine.

When neither works (no compiler or headers, a module that does not load or is of another
version, not CPython), the Python kernels run: nothing that ran before stops running, it only
runs slower. :func:`status` says which path is in use and why.

``BACKHOE_NATIVE=0`` selects the Python kernels, ``BACKHOE_NATIVE=1`` makes a missing library
an error (the tests use both); the variable is read whenever a drive or an arm is created, so
one process can compare the two (``python -m cosim bench``).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from .cache import cache_folder

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "kernels.c"
MODULE = "_bhkernels"
#: file name of the compiled module: CPython's stable ABI, one file for Python >= 3.10
LIBRARY = f"{MODULE}.abi3.so"
ABI_VERSION = 1
ENV = "BACKHOE_NATIVE"

#: compiler flags: no contraction of multiply-adds and no fast-math keep every operation as
#: Python does it; no sin/cos builtins keep the compiler from merging them into sincos
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math",
          "-fno-builtin-sin", "-fno-builtin-cos", "-fvisibility=hidden", "-Wall", "-Wextra")

_loaded = None
_reason = "not loaded yet"
_tried = False


class NativeUnavailable(RuntimeError):
    """Compiled kernels were required but cannot be used (the message says why)."""


def _mode() -> str:
    value = os.environ.get(ENV, "").strip().lower()
    if value in ("", "auto"):
        return "auto"
    if value in ("0", "no", "off", "false", "python"):
        return "off"
    if value in ("1", "yes", "on", "true", "c"):
        return "on"
    raise NativeUnavailable(f"{ENV}={os.environ[ENV]!r}: expected 0 (Python kernels), "
                            "1 (compiled kernels, required) or auto")


def cache_dir() -> Path:
    """Folder of the kernels compiled on first use (see the module docstring)."""
    return cache_folder("BACKHOE_COSIM_KERNELS", "kernels")


def _compiler() -> list[str] | None:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    return cc.split() if cc else None


def _python_include() -> Path:
    return Path(sysconfig.get_paths()["include"])


def digest() -> str:
    """Hash of what the compiled module depends on: source, flags, machine."""
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(repr((CFLAGS, ABI_VERSION, platform.machine(), platform.system(),
                   sys.implementation.name)).encode())
    return h.hexdigest()[:16]


def compile_library(dest: Path, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile ``kernels.c`` into the extension module ``dest`` (atomically); returns ``dest``.

    Raises :class:`RuntimeError` naming what is missing or the compiler's complaint.
    """
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler (set CC or install cc)")
    include = _python_include()
    if not (include / "Python.h").exists():
        raise RuntimeError(f"no Python headers (Python.h) in {include}: install the Python "
                           "development package")
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".bhkernels-", suffix=".so", dir=dest.parent)
    os.close(fd)
    try:
        cmd = [*cc, *CFLAGS, *extra_flags, "-I", str(include), str(SOURCE), "-o", tmp, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE.name} failed ({' '.join(cmd)}):\n"
                               f"{proc.stderr.strip()}")
        os.replace(tmp, dest)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return dest


def _open(path: Path):
    name = f"{__package__}.{MODULE}" if __package__ else MODULE
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    version = module.abi_version()
    if version != ABI_VERSION:
        raise ImportError(f"{path} is version {version}, this code needs {ABI_VERSION}")
    return module


def _load() -> None:
    global _loaded, _reason, _tried
    _tried = True
    bundled = HERE / LIBRARY
    if bundled.exists():
        try:
            _loaded = _open(bundled)
            _reason = f"compiled kernels from {bundled}"
        except (ImportError, OSError, AttributeError) as exc:
            _reason = f"Python kernels: the bundled {bundled.name} does not load ({exc})"
        return
    if sys.implementation.name != "cpython":
        _reason = f"Python kernels: {sys.implementation.name} is not CPython"
        return
    if not SOURCE.exists():
        _reason = "Python kernels: neither a compiled module nor kernels.c beside the code"
        return
    target = cache_dir() / digest() / LIBRARY
    try:
        if not target.exists():
            compile_library(target)
        _loaded = _open(target)
        _reason = f"compiled kernels from {target}"
    except (ImportError, OSError, RuntimeError, AttributeError) as exc:
        _reason = f"Python kernels: {exc}"


def library():
    """The compiled kernels' module, or ``None`` for the Python ones (``BACKHOE_NATIVE``).

    Raises :class:`NativeUnavailable` when ``BACKHOE_NATIVE=1`` and they cannot be used.
    """
    mode = _mode()
    if mode == "off":
        return None
    if not _tried:
        _load()
    if _loaded is None and mode == "on":
        raise NativeUnavailable(f"{ENV}=1 but {_reason}")
    return _loaded


def select(native: bool | None):
    """The module for a component's ``native`` argument: ``False`` the Python kernels,
    ``None`` :func:`library`, ``True`` the compiled ones or :class:`NativeUnavailable`."""
    if native is False:
        return None
    if native is True and _mode() == "off":
        raise NativeUnavailable(f"compiled kernels requested, but {ENV}=0")
    lib = library()
    if lib is None and native:
        raise NativeUnavailable(f"compiled kernels requested: {status()}")
    return lib


def status() -> str:
    """Which kernels a drive or arm created now would use, and why."""
    mode = _mode()
    if mode == "off":
        return f"Python kernels ({ENV}=0)"
    if not _tried:
        _load()
    return _reason


if (HERE / LIBRARY).exists():
    # inside an FMU: load now, while the extraction folder is certain to exist (an FMU's
    # bundle is imported whole at load time and needs nothing from that folder afterwards)
    _load()
