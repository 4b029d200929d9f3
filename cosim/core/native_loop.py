"""The master's step loop compiled: many communication steps per call from Python.

:class:`cosim.core.master.Execution` runs its steps through ``native/master_loop.c`` when it
can: the same algorithm as its Python ``do_step`` (the C file's header says how it is kept
the same), calling each instance's ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal`` through the
function pointers of the library fmpy loaded, with the master's own transfer buffers. Per
step, nothing runs in Python: no argument conversion, no ctypes call per FMU function, no
observer. Python is entered once per chunk of steps (:meth:`Execution.advance`), where the
samplers (:class:`cosim.core.master.Sampler`) receive the rows the loop copied.

The loop is compiled once per machine with the system C compiler (``$CC``, ``cc`` or ``gcc``)
into ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/master/<digest>/`` (``$BACKHOE_COSIM_MASTER``
overrides the folder). Without a compiler, or with ``BACKHOE_NATIVE_MASTER=0``, the Python
loop runs the same steps (slower); :func:`status` says which and why.
``BACKHOE_NATIVE_MASTER=1`` makes a missing compiled loop an error.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import subprocess
import sys
import tempfile
from ctypes import POINTER, Structure, c_double, c_int, c_long, c_size_t, c_void_p
from pathlib import Path

from components.cache import cache_folder, prune, used
from components.native import c_compiler, switch

SOURCE = Path(__file__).resolve().parent / "native" / "master_loop.c"
ENV = "BACKHOE_NATIVE_MASTER"
CFLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=hidden")
SUFFIX = ".dll" if sys.platform == "win32" else ".so"

_lib = None
_reason = "not loaded yet"
_tried = False


class NativeLoopUnavailable(RuntimeError):
    """The compiled loop was required (``BACKHOE_NATIVE_MASTER=1``) but cannot be used."""


class Instance(Structure):
    _fields_ = [("component", c_void_p), ("set_real", c_void_p), ("get_real", c_void_p),
                ("do_step", c_void_p), ("in_vrs", c_void_p), ("n_in", c_size_t),
                ("in_values", c_void_p), ("in_sources", c_void_p), ("out_vrs", c_void_p),
                ("n_out", c_size_t), ("out_values", c_void_p), ("step", c_double),
                ("every", c_int), ("index", c_int), ("worst", c_int), ("call_time", c_double)]


class Plan(Structure):
    _fields_ = [("inst", POINTER(Instance)), ("n_inst", c_int), ("ticks", c_int),
                ("jacobi", c_int), ("timing", c_int), ("t0", c_double), ("h", c_double),
                ("probe", c_void_p), ("probe_pending", c_void_p), ("current", c_int),
                ("start", c_void_p), ("n_start", c_int), ("end", c_void_p), ("n_end", c_int),
                ("rows", c_void_p), ("tick", c_void_p), ("n_tick", c_int),
                ("tick_rows", c_void_p), ("time_cell", c_double), ("tick_time_cell", c_double)]


class Outcome(Structure):
    _fields_ = [("failed", c_int), ("function", c_int), ("status", c_int)]


FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")


def _mode() -> str:
    return switch(ENV, NativeLoopUnavailable, "the Python loop", "the compiled loop, required")


def digest() -> str:
    """Hash of what the compiled loop depends on: its source, the flags, the machine."""
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(repr((CFLAGS, platform.machine(), platform.system())).encode())
    return h.hexdigest()[:16]


def compile_loop(dest: Path) -> Path:
    """Compile ``master_loop.c`` into ``dest`` (replaced atomically); RuntimeError says why
    not."""
    cc = c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler (set CC or install cc)")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    target = dest / f"master_loop{SUFFIX}"
    fd, part = tempfile.mkstemp(prefix=".master_loop-", suffix=SUFFIX, dir=dest)
    os.close(fd)
    try:
        cmd = [*cc, *CFLAGS, str(SOURCE), "-o", part]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE.name} failed ({' '.join(cmd)}):\n"
                               f"{proc.stderr.strip()}")
        os.replace(part, target)
    finally:
        if os.path.exists(part):
            os.unlink(part)
    return target


def _load() -> None:
    global _lib, _reason, _tried
    _tried = True
    try:
        root = cache_folder("BACKHOE_COSIM_MASTER", "master")
        folder = root / digest()
        path = folder / f"master_loop{SUFFIX}"
        if not path.exists():
            compile_loop(folder)
            prune(root)
        used(folder)
        # PyDLL: the loop holds the GIL, so a Python FMU's calls need not take it back each
        lib = ctypes.PyDLL(str(path))
        run = lib.backhoe_master_run
        run.argtypes = [POINTER(Plan), c_long, c_long, POINTER(Outcome)]
        run.restype = c_long
        _lib = lib
        _reason = f"compiled master loop from {folder}"
    except (OSError, RuntimeError, AttributeError) as exc:
        _lib = None
        _reason = f"Python master loop: {exc}"


def library():
    """The loaded loop, or ``None`` for the Python loop (see the module docstring)."""
    mode = _mode()
    if mode == "off":
        return None
    if not _tried:
        _load()
    if _lib is None and mode == "on":
        raise NativeLoopUnavailable(f"{ENV}=1 but {_reason}")
    return _lib


def status() -> str:
    """Which loop an execution would use now, and why."""
    if _mode() == "off":
        return f"Python master loop ({ENV}=0)"
    if not _tried:
        _load()
    return _reason


def pointers(cells) -> ctypes.Array:
    """A C array of ``double *`` for ``cells`` (each ``(ctypes double array, index)`` or an
    address)."""
    arr = (c_void_p * max(1, len(cells)))()
    size = ctypes.sizeof(c_double)
    for i, cell in enumerate(cells):
        arr[i] = cell if isinstance(cell, int) else ctypes.addressof(cell[0]) + cell[1] * size
    return arr


__all__ = ["FUNCTIONS", "Instance", "NativeLoopUnavailable", "Outcome", "Plan", "library",
           "pointers", "status"]
