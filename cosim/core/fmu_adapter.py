"""One FMI 2.0 co-simulation instance for the master: fmpy for the life cycle, a lean hot path.

The master knows FMUs only through :class:`FmuInstance`. Everything specific to a vendor or to
fmpy lives here, with the reason written once:

- **Life cycle through fmpy's public API** (``FMU2Slave``: instantiate, setupExperiment,
  enter/exit Initialization Mode, setString, terminate, freeInstance), with our own logger so
  that each instance keeps its messages (FMI loggers receive a printf format without
  arguments, so ``%%`` stands for ``%``).
- **The per-step transfers** (one ``fmi2SetReal``, ``fmi2DoStep``, ``fmi2GetReal`` per instance
  and step) call the FMU library's functions through ctypes bindings of this module, with value
  references and buffers allocated once (:class:`Transfer`): fmpy's checked methods build the
  ctypes arrays and convert lists on every call, which cost more than the FMU call itself for
  our FMUs. The bindings come from a second ``ctypes.CDLL`` handle on the same loaded library,
  so nothing of fmpy's internals is used.
- **Status.** Every call's status is kept (:attr:`FmuInstance.worst_status`); a status above
  fmi2Warning raises :class:`FmuCallError` carrying it. Teardown follows FMI 2.0: after
  fmi2Fatal no function may be called on the instance, after fmi2Error only freeing it.
- **pythonfmu's own export library** (an FMU built by stock pythonfmu 0.7, not by this project):
  it keeps its interpreter guard in a static C++ object that the runtime destroys at process
  exit before the library's destructor uses it again (a use-after-free that crashed 8 exits in
  20), and unloading it while Python holds its objects crashed up to 14 exits in 30. Such a
  library (it exports ``finalizePythonInterpreter``) is therefore never unloaded, and that
  function is called after its instance is freed. This project's FMUs use their own binary
  (``fmus/native/pyfmi2.c``), which has neither problem.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable, Sequence
from ctypes import POINTER, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

from fmpy import platform, sharedLibraryExtension
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")
OK, WARNING, DISCARD, ERROR, FATAL = range(5)

_libc = ctypes.CDLL(ctypes.util.find_library("c"))
_libc.calloc.argtypes, _libc.calloc.restype = [c_size_t, c_size_t], c_void_p
_libc.free.argtypes, _libc.free.restype = [c_void_p], None
_CALLOC = fmi2CallbackAllocateMemoryTYPE(_libc.calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(_libc.free)


class FmuCallError(RuntimeError):
    """An FMI function returned a status above fmi2Warning."""

    def __init__(self, function: str, status: int):
        name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        super().__init__(f"{function} returned fmi2{name.capitalize()}")
        self.function = function
        self.status = status


class Transfer:
    """Preallocated value references and values for one batched get/set of reals."""

    __slots__ = ("n", "vrs", "values")

    def __init__(self, vrs: Sequence[int]):
        self.n = len(vrs)
        self.vrs = (c_uint * self.n)(*vrs)
        self.values = (c_double * self.n)()


class FmuInstance:
    """One instance of an unpacked FMU (see the module docstring).

    Parameters
    ----------
    unzip_dir : folder the FMU was extracted to
    model_identifier, guid : from its modelDescription
    name : instance name (reported in every error)
    """

    def __init__(self, unzip_dir: str, model_identifier: str, guid: str, name: str):
        self.name = name
        self.messages: list[tuple[str, str]] = []
        self.worst_status = OK
        self._fmu = FMU2Slave(guid=guid, unzipDirectory=unzip_dir,
                              modelIdentifier=model_identifier, instanceName=name)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = _CALLOC
        self._callbacks.freeMemory = _FREE
        self._freed = False
        try:
            self._fmu.instantiate(loggingOn=True, callbacks=self._callbacks)
        except Exception as exc:  # fmpy raises a bare Exception for a NULL instance
            self._freed = True
            raise FmuCallError("fmi2Instantiate", FATAL) from exc
        # the same loaded library (dlopen counts references), with our own bindings
        lib = ctypes.CDLL(str(Path(unzip_dir, "binaries", platform,
                                   model_identifier + sharedLibraryExtension)))
        self._lib = lib
        self._component = c_void_p(self._fmu.component)
        self._set_real = lib.fmi2SetReal
        self._get_real = lib.fmi2GetReal
        self._do_step = lib.fmi2DoStep
        for f in (self._set_real, self._get_real):
            f.argtypes, f.restype = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)], c_int
        self._do_step.argtypes = [c_void_p, c_double, c_double, c_int]
        self._do_step.restype = c_int
        self._pythonfmu_export = hasattr(lib, "finalizePythonInterpreter")

    def _log(self, _env, _instance, status, _category, message: bytes) -> None:
        name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        self.messages.append((name, message.decode(errors="replace").replace("%%", "%")))

    def log_tail(self, n: int = 5) -> str:
        """The last ``n`` log messages in one line."""
        return " | ".join(f"[{s}] {m}" for s, m in self.messages[-n:]) or "(no log message)"

    # ------------------------------------------------------------------ checked calls
    def _checked(self, function: str, call: Callable[[], int | None]) -> None:
        from fmpy.fmi1 import FMICallException

        try:
            call()
        except FMICallException as exc:
            self._status(function, exc.status)

    def _status(self, function: str, status: int) -> None:
        if status > self.worst_status:
            self.worst_status = status
        if status > WARNING:
            raise FmuCallError(function, status)

    def setup_experiment(self, start_time: float) -> None:
        self._checked("fmi2SetupExperiment", lambda: self._fmu.setupExperiment(
            startTime=start_time))

    def enter_initialization_mode(self) -> None:
        self._checked("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._checked("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def set_string(self, vrs: Sequence[int], values: Sequence[str]) -> None:
        self._checked("fmi2SetString", lambda: self._fmu.setString(list(vrs), list(values)))

    def set_integers(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        self._checked("fmi2SetInteger", lambda: self._fmu.setInteger(list(vrs), list(values)))

    def set_booleans(self, vrs: Sequence[int], values: Sequence[bool]) -> None:
        self._checked("fmi2SetBoolean", lambda: self._fmu.setBoolean(list(vrs), list(values)))

    # ------------------------------------------------------------------ hot path
    def set_real(self, t: Transfer) -> None:
        """``fmi2SetReal`` of ``t.values`` (filled by the caller)."""
        status = self._set_real(self._component, t.vrs, t.n, t.values)
        if status:
            self._status("fmi2SetReal", status)

    def get_real(self, t: Transfer) -> None:
        """``fmi2GetReal`` into ``t.values``."""
        status = self._get_real(self._component, t.vrs, t.n, t.values)
        if status:
            self._status("fmi2GetReal", status)

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._component, t, h, 1)
        if status:
            self._status("fmi2DoStep", status)

    def functions(self) -> tuple[int, int, int, int]:
        """``(component, fmi2SetReal, fmi2GetReal, fmi2DoStep)`` as addresses, for a loop
        that calls them from C (:mod:`cosim.core.native_loop`)."""
        return (self._component.value,
                *(ctypes.cast(f, c_void_p).value
                  for f in (self._set_real, self._get_real, self._do_step)))

    def set_reals(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        """An unbuffered ``fmi2SetReal`` (parameters, manipulators)."""
        t = Transfer(vrs)
        t.values[:] = [float(v) for v in values]
        self.set_real(t)

    def get_reals(self, vrs: Sequence[int]) -> list[float]:
        t = Transfer(vrs)
        self.get_real(t)
        return t.values[:]

    # ------------------------------------------------------------------ teardown
    def close(self) -> None:
        """Terminate and free as FMI 2.0 allows after the statuses seen; never raises."""
        if self._freed:
            return
        self._freed = True
        if self.worst_status >= FATAL:
            return                  # no call of any kind is allowed any more
        try:
            if self.worst_status < ERROR:
                self._fmu.terminate()
        except Exception:  # noqa: BLE001 - teardown of a failed run must not mask it
            pass
        try:
            if self._pythonfmu_export:
                self._fmu.fmi2FreeInstance(self._fmu.component)
                fin = self._lib.finalizePythonInterpreter
                fin.argtypes, fin.restype = [], None
                fin()               # and the library stays loaded
            else:
                self._fmu.freeInstance()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["FmuCallError", "FmuInstance", "Transfer", "STATUS_NAMES"]
