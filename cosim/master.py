"""The co-simulation master: runs a system of FMI 2.0 co-simulation FMUs on fmpy at a fixed step.

Algorithm (after libcosim's ``fixed_step_algorithm``, one readable ``do_step``)
-------------------------------------------------------------------------------
``setup``: instantiate every FMU (each FMU file is unpacked once, instances share it).
``initialize``: every instance enters initialisation mode and gets its parameters; then the
instances leave initialisation mode in dependency order. An instance may leave once every input
its initial unknowns depend on (``<InitialUnknowns>``) is known - except inputs it feeds through
directly in step mode (``<Outputs>`` dependencies), which can be resolved afterwards by setting
the input and reading the output again. Before leaving, the instance gets the values of all its
connected inputs that are known. If the remaining instances wait on each other (a genuine
initialisation loop, e.g. supply pressure <-> supply flow) the one missing the fewest inputs
leaves first with the start values of those (logged in :attr:`Execution.init_log`). Finally all
connections are transferred once.

``do_step`` (one communication step ``h``, integer time ``t = t0 + n h``):

1. manipulators are called (scenario events: parameter changes, input overrides);
2. each instance, in the coupling order, gets its inputs from the latest outputs (one
   ``setReal`` per instance), steps from ``t`` to ``t + h`` and has its outputs read (one
   ``getReal`` per instance). With ``coupling="gauss-seidel"`` (default) an instance sees the
   outputs of the instances before it in the order at ``t + h``; with ``"jacobi"`` every
   instance sees the outputs at ``t``;
3. observers are called (recording).

Coupling order (default for the backhoe system, chosen to reproduce the sampled-data loop of the
monolithic reference): controller (it samples at ``t`` - reference, strokes and pressures as
they were at ``t`` - and its command acts over ``[t, t + h]``, as on the PLC), trajectory
(after the controller, so that the controller reads the reference for ``t``), the four drives
(command, supply pressure and piston motion at ``t``), the power unit (mean drive flow over the
step), the load (tool motion at ``t``), the arm (mean cylinder forces over the step, i.e. the
impulse the oil delivered, and the load force). Instances not named in the order follow in
system order.

Failures: a step that fails (``fmi2Discard``/``fmi2Error``/``fmi2Fatal``) or raises stops the run
with :class:`CosimError` naming the instance, the simulation time and the FMU's own log messages.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Sequence
from ctypes import c_double, c_uint
from dataclasses import dataclass, field

from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi2 import calloc as _calloc
from fmpy.fmi2 import free as _free

from .ssp import FmuSpec, SystemSpec

STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}
_WARNING = 1
"""fmi2Warning: any status above it fails the call."""


class CosimError(RuntimeError):
    """A co-simulation failed; the message names the instance, the time and the FMU's log."""

    def __init__(self, message: str, instance: str | None = None, time: float | None = None):
        super().__init__(message)
        self.instance = instance
        self.time = time


def free_instance(fmu: FMU2Slave) -> None:
    """Free an FMU instance and release its library safely (never raises).

    fmpy's ``freeInstance`` also unloads the library, which is wrong for pythonfmu 0.7 FMUs on
    two counts, both measured as crashes at process exit:

    - the interpreter still holds objects from the library (unloading it made up to 14 exits
      in 30 crash);
    - its binary keeps its interpreter guard in a static ``shared_ptr`` that the C++ runtime
      destroys at exit *before* the library's own destructor assigns to it again: a
      use-after-free, seen as "corrupted double-linked list" (up to 8 exits in 20).

    So the instance is freed with the raw ``fmi2FreeInstance``; a library that exports
    pythonfmu's ``finalizePythonInterpreter`` (the function its destructor calls) has it called
    now, while all is alive, which empties the guard, and stays loaded; any other library is
    unloaded as fmpy would.
    """
    try:
        fmu.fmi2FreeInstance(fmu.component)
    except Exception:  # noqa: BLE001 - teardown of a failed run must not mask it
        pass
    release_library(fmu)


def release_library(fmu: FMU2Slave, unload: bool = True) -> None:
    """The library part of :func:`free_instance` (also for an instance that must stay, after
    ``fmi2Fatal``: then ``unload=False``). Never raises."""
    try:
        fin = getattr(fmu.dll, "finalizePythonInterpreter", None)
        if fin is not None:
            fin.argtypes, fin.restype = [], None
            fin()
        elif unload:
            fmu.freeLibrary()
    except Exception:  # noqa: BLE001
        pass


@dataclass
class Slave:
    """One FMU instance in an execution."""

    name: str
    spec: FmuSpec
    fmu: FMU2Slave
    messages: list[tuple[str, str]] = field(default_factory=list)
    in_vrs: list[int] = field(default_factory=list)
    in_src: list[tuple[str, int]] = field(default_factory=list)   # (source slave, index)
    out_vrs: list[int] = field(default_factory=list)
    out_index: dict[str, int] = field(default_factory=dict)
    outputs: list[float] = field(default_factory=list)
    call_time: float = 0.0
    # preallocated ctypes buffers for the per-step transfers (one setReal/getReal per step)
    c_in_vrs: object = None
    c_in_vals: object = None
    c_out_vrs: object = None
    c_out_vals: object = None
    # the FMU's raw ctypes functions (fmpy configured their argument types) for the hot path
    raw: dict = field(default_factory=dict)

    def log_tail(self, n: int = 5) -> str:
        return " | ".join(f"[{s}] {m}" for s, m in self.messages[-n:]) or "(no log message)"


class Execution:
    """A running co-simulation of a checked system (see the module docstring).

    Parameters
    ----------
    system : SystemSpec
    fmus : dict of FmuSpec by component (from :func:`cosim.ssp.check_system`)
    step_size : communication step (s)
    coupling : ``"gauss-seidel"`` or ``"jacobi"``
    order : coupling order (instance names); default: the system's coupling annotation, then
        system order
    parameters : extra parameter values ``{instance: {name: value}}`` over the system's
    outputs : extra output variables to read every step ``{instance: [names]}`` (for observers)
    """

    def __init__(self, system: SystemSpec, fmus: dict[str, FmuSpec], step_size: float = 1e-3,
                 coupling: str = "gauss-seidel", order: Sequence[str] | None = None,
                 parameters: dict | None = None, outputs: dict | None = None,
                 start_time: float = 0.0):
        if coupling not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"coupling must be 'gauss-seidel' or 'jacobi', got {coupling!r}")
        if not step_size > 0:
            raise ValueError(f"step size must be > 0 s, got {step_size!r}")
        self.system = system
        self.fmus = fmus
        self.h = float(step_size)
        self.t0 = float(start_time)
        self.n = 0
        self.coupling = coupling
        names = list(system.components)
        order = [o for o in (order or system.order) if o in system.components]
        self.order = order + [n for n in names if n not in order]
        self.parameters = {n: dict(c.parameters) for n, c in system.components.items()}
        for inst, values in (parameters or {}).items():
            if inst not in self.parameters:
                raise ValueError(f"parameter override for unknown instance {inst!r}")
            self.parameters[inst].update(values)
        self.extra_outputs = outputs or {}
        self.slaves: dict[str, Slave] = {}
        self.observers: list[Callable[[Execution], None]] = []
        self.manipulators: list[Callable[[Execution, float], None]] = []
        self.init_log: list[str] = []
        self.master_time = 0.0
        self._callbacks = []

    # ------------------------------------------------------------------ clock
    @property
    def time(self) -> float:
        """Current simulation time ``t0 + n h`` (s)."""
        return self.t0 + self.n * self.h

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        """Instantiate every FMU and cache the value references of every transfer."""
        unpacked: dict[str, str] = {}
        for name in self.order:
            spec = self.fmus[name]
            key = str(spec.path)
            if key not in unpacked:
                unpacked[key] = extract(key)
            slave = Slave(name, spec, None)  # type: ignore[arg-type]
            slave.fmu = FMU2Slave(guid=spec.guid, unzipDirectory=unpacked[key],
                                  modelIdentifier=spec.model_identifier, instanceName=name)
            slave.fmu.instantiate(loggingOn=True, callbacks=self._callbacks_for(slave))
            self.slaves[name] = slave
        used_out: dict[str, list[str]] = {n: [] for n in self.slaves}
        for c in self.system.connections:
            if c.start_connector not in used_out[c.start_element]:
                used_out[c.start_element].append(c.start_connector)
        for inst, names in self.extra_outputs.items():
            for v in names:
                if v not in self.fmus[inst].variables:
                    raise ValueError(f"{inst} has no variable {v!r} to record")
                if v not in used_out[inst]:
                    used_out[inst].append(v)
        for name, slave in self.slaves.items():
            slave.out_vrs = [slave.spec.variables[v].value_reference for v in used_out[name]]
            slave.out_index = {v: i for i, v in enumerate(used_out[name])}
            slave.outputs = [0.0] * len(slave.out_vrs)
        for c in self.system.connections:
            dst = self.slaves[c.end_element]
            dst.in_vrs.append(dst.spec.variables[c.end_connector].value_reference)
            dst.in_src.append((c.start_element,
                               self.slaves[c.start_element].out_index[c.start_connector]))
        for s in self.slaves.values():
            s.c_in_vrs = (c_uint * len(s.in_vrs))(*s.in_vrs)
            s.c_in_vals = (c_double * len(s.in_vrs))()
            s.c_out_vrs = (c_uint * len(s.out_vrs))(*s.out_vrs)
            s.c_out_vals = (c_double * len(s.out_vrs))()
            s.raw = {f: getattr(s.fmu.dll, f) for f in ("fmi2SetReal", "fmi2GetReal",
                                                        "fmi2DoStep")}

    def _callbacks_for(self, slave: Slave):
        def log(_env, _instance, status, _category, message):
            # the message is a printf format without arguments: '%%' stands for '%'
            slave.messages.append((STATUS.get(status, str(status)),
                                   message.decode(errors="replace").replace("%%", "%")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)
        self._callbacks.append(cb)
        return cb

    # ------------------------------------------------------------------ initialisation
    def initialize(self) -> None:
        """Enter, parameterise and leave initialisation mode in dependency order."""
        for name in self.order:
            s = self.slaves[name]
            self._call(s, s.fmu.setupExperiment, startTime=self.t0)
            self._call(s, s.fmu.enterInitializationMode)
            self._set_parameters(s)
        known: set[tuple[str, str]] = set()   # (instance, output) with final values
        exited: set[str] = set()
        deps = {n: self.fmus[n].init_inputs for n in self.slaves}
        sources = {(c.end_element, c.end_connector): (c.start_element, c.start_connector)
                   for c in self.system.connections}
        while len(exited) < len(self.slaves):
            ready = [n for n in self.order if n not in exited
                     and all(sources.get((n, i)) in known or (n, i) not in sources
                             for i in deps[n])]
            forced = False
            if not ready:
                waiting = [n for n in self.order if n not in exited]
                n = min(waiting, key=lambda w: sum(sources.get((w, i)) not in known
                                                   for i in deps[w]))
                missing = [i for i in deps[n] if sources.get((n, i)) not in known]
                self.init_log.append(f"{n} leaves initialisation with the start values of "
                                     f"{', '.join(missing)} (initialisation loop)")
                ready, forced = [n], True
            for n in ready[:1] if forced else ready:
                s = self.slaves[n]
                self._transfer_known(s, known)
                self._call(s, s.fmu.exitInitializationMode)
                exited.add(n)
                self._call(s, self._fetch, s)
                known |= {(n, v) for v in s.out_index}
                # direct feedthrough outputs of instances that left earlier may change now
                self._refresh_feedthrough(known)
        self.transfer_all()

    def _transfer_known(self, s: Slave, known: set) -> None:
        vrs, vals = [], []
        for vr, (src, idx) in zip(s.in_vrs, s.in_src, strict=True):
            src_slave = self.slaves[src]
            out_name = next(k for k, i in src_slave.out_index.items() if i == idx)
            if (src, out_name) in known:
                vrs.append(vr)
                vals.append(src_slave.outputs[idx])
        if vrs:
            self._call(s, s.fmu.setReal, vrs, vals)

    def _refresh_feedthrough(self, known: set) -> None:
        for s in self.slaves.values():
            if any((s.name, v) in known for v in s.out_index):
                self._transfer_known(s, known)
                self._call(s, self._fetch, s)

    def _set_parameters(self, s: Slave) -> None:
        for p, value in self.parameters[s.name].items():
            v = s.spec.variables.get(p)
            if v is None:
                raise CosimError(f"{s.name}: no parameter {p!r}", s.name, self.time)
            if v.type == "String":
                self._call(s, s.fmu.setString, [v.value_reference], [str(value)])
            else:
                self._call(s, s.fmu.setReal, [v.value_reference], [float(value)])

    # ------------------------------------------------------------------ stepping
    def transfer_all(self) -> None:
        """Set every connected input from the latest outputs."""
        for s in self.slaves.values():
            self._call(s, self._put, s)
            self._call(s, self._fetch, s)

    def do_step(self) -> None:
        """One communication step from ``time`` to ``time + h`` (see the module docstring)."""
        t, h = self.time, self.h
        for m in self.manipulators:
            m(self, t)
        slaves = [self.slaves[name] for name in self.order]
        if self.coupling == "jacobi":
            for s in slaves:
                self._call(s, self._put, s)
            for s in slaves:
                self._call(s, self._step, s, t, h)
            for s in slaves:
                self._call(s, self._fetch, s)
        else:
            for s in slaves:
                self._call(s, self._transfer_step_fetch, s, t, h)
        self.n += 1
        for o in self.observers:
            o(self)

    # hot path: preallocated ctypes buffers and the raw FMI functions; a status above
    # fmi2Warning raises like fmpy's checked wrappers do
    def _put(self, s: Slave) -> None:
        n = len(s.in_vrs)
        if n:
            buf, sl = s.c_in_vals, self.slaves
            for i, (src, idx) in enumerate(s.in_src):
                buf[i] = sl[src].outputs[idx]
            status = s.raw["fmi2SetReal"](s.fmu.component, s.c_in_vrs, n, buf)
            if status > _WARNING:
                raise FMICallException(function="fmi2SetReal", status=status)

    def _fetch(self, s: Slave) -> None:
        n = len(s.out_vrs)
        if n:
            status = s.raw["fmi2GetReal"](s.fmu.component, s.c_out_vrs, n, s.c_out_vals)
            if status > _WARNING:
                raise FMICallException(function="fmi2GetReal", status=status)
            s.outputs = s.c_out_vals[:]

    @staticmethod
    def _step(s: Slave, t: float, h: float) -> None:
        status = s.raw["fmi2DoStep"](s.fmu.component, t, h, 1)
        if status > _WARNING:
            raise FMICallException(function="fmi2DoStep", status=status)

    def _transfer_step_fetch(self, s: Slave, t: float, h: float) -> None:
        self._put(s)
        self._step(s, t, h)
        self._fetch(s)

    def _call(self, s: Slave, fn, *args, **kwargs):
        t0 = _time.perf_counter()
        try:
            return fn(*args, **kwargs)
        except FMICallException as exc:
            raise CosimError(f"{s.name} failed at t = {self.time:.6g} s: {exc}; FMU log: "
                             f"{s.log_tail()}", s.name, self.time) from None
        except OSError as exc:  # an access violation inside the FMU surfaces as OSError
            raise CosimError(f"{s.name} crashed at t = {self.time:.6g} s: {exc}; FMU log: "
                             f"{s.log_tail()}", s.name, self.time) from None
        finally:
            s.call_time += _time.perf_counter() - t0

    # ------------------------------------------------------------------ values
    def output(self, instance: str, variable: str) -> float:
        """Latest value of a read output (connected or requested in ``outputs``)."""
        s = self.slaves[instance]
        return s.outputs[s.out_index[variable]]

    def set_real(self, instance: str, variable: str, value: float) -> None:
        """Set a real variable (a manipulator's tool)."""
        s = self.slaves[instance]
        self._call(s, s.fmu.setReal, [s.spec.variables[variable].value_reference], [value])

    # ------------------------------------------------------------------ teardown
    def terminate(self) -> None:
        """Terminate and free every instance that is still usable."""
        for s in self.slaves.values():
            fatal = any(st == "fatal" for st, _ in s.messages)
            if fatal:  # FMI: no call is allowed after fmi2Fatal; the instance stays
                release_library(s.fmu, unload=False)
                continue
            try:
                s.fmu.terminate()
            except Exception:  # noqa: BLE001 - teardown of a failed run must not mask it
                pass
            free_instance(s.fmu)

    def fmu_call_time(self) -> float:
        """Wall time spent inside FMU calls so far (s)."""
        return sum(s.call_time for s in self.slaves.values())
