"""The co-simulation master: runs a system of FMI 2.0 co-simulation FMUs at a fixed step.

It knows FMUs only through their modelDescription (:class:`cosim.core.ssp.FmuSpec`) and the system
description (:class:`cosim.core.ssp.SystemSpec`); the calls go through
:mod:`cosim.core.fmu_adapter`.

Algorithm (after libcosim's ``fixed_step_algorithm``)
-----------------------------------------------------
``setup``: unpack every FMU file once into the execution's work folder (checked like any
archive from outside, :func:`cosim.core.ssp.safe_extract`; a folder the execution makes itself is
removed by ``terminate``) and instantiate every component (instances of one FMU share its
folder); cache the value references of every transfer.

``initialize``: every instance enters Initialization Mode and gets its parameters. Then the
connected values are propagated as FMI 2.0 defines Initialization Mode (an output read there
is the initial value for the inputs set so far): pass after pass, each instance in the
coupling order gets its connected inputs from the latest outputs and has its outputs read,
until a pass changes no output (an algebraic loop through direct feedthrough is so solved by
fixed-point iteration; :attr:`Execution.init_passes` says how many passes it took). Then every
instance leaves Initialization Mode and all connections are transferred once more.

``do_step`` (one communication step ``h``, the macro step, integer time ``t = t0 + n h``):

1. manipulators are called (scenario events: parameter changes, input overrides);
2. the macro step is made of ticks: each instance has its own step ``h / m`` (``m`` a whole
   number, 1 by default: ``steps``, else the system's step annotation), the ticks are
   ``h / M`` apart with ``M`` the least common multiple of the ``m``, and an instance steps at
   the ticks its own step falls on (after libcosim's per-simulator step decimation). At each
   tick, with ``coupling="gauss-seidel"`` each instance that steps there, in the coupling
   order, gets its inputs from the latest outputs (one ``fmi2SetReal``), steps and has its
   outputs read (one ``fmi2GetReal``): it sees the outputs of the instances before it at the
   tick's end. With ``"jacobi"`` those instances get their inputs first, then all step, then
   their outputs are read: each sees the outputs at the tick's start. An instance that steps
   only at the first tick (the 1 kHz controller among faster physics) so samples its inputs at
   ``t`` and holds its outputs over the macro step; instances stepping at the same faster rate
   exchange at that rate. Tick observers (``tick_observers``) are called after every tick;
3. observers are called (recording).

Coupling order: given to :class:`Execution`, else the system's coupling annotation, else
derived from the connections (sources first, a loop broken where fewest inputs are missing).

Sampling: a :class:`Sampler` names cells (read outputs, connected inputs, the time) the
master copies into rows every step - before the step's ticks and after them - and after every
tick, and hands the rows to its consumer; recording and the coupling's energy balance are
samplers, so they need no Python per step.

Many steps at once: :meth:`Execution.advance` runs steps through the compiled loop
(:mod:`cosim.core.native_loop`, the same algorithm in C) when no Python observer, tick observer
or manipulator is registered, else through :meth:`Execution.do_step`; both give the same
numbers.

Failures: a call that returns a status above fmi2Warning, or raises, stops the run with
:class:`CosimError` naming the instance, the simulation time and the FMU's own log messages;
the rows of the steps completed before it are delivered to the samplers first.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import threading
import time as _time
from collections.abc import Callable, Sequence
from ctypes import addressof, byref, c_double
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import native_loop
from .fmu_adapter import FmuCallError, FmuInstance, Transfer
from .results import PROBE_FIELDS
from .ssp import FmuSpec, SystemDescriptionError, SystemSpec, check_value, safe_extract

#: held while an execution unpacks an FMU into its table of unpacked files
_UNPACKING = threading.Lock()


def _unlock_after_fork() -> None:
    global _UNPACKING
    _UNPACKING = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_unlock_after_fork)


class CosimError(RuntimeError):
    """A co-simulation failed; the message names the instance, the time and the FMU's log."""

    def __init__(self, message: str, instance: str | None = None, time: float | None = None):
        super().__init__(message)
        self.instance = instance
        self.time = time


@dataclass
class Slave:
    """One instance in an execution and its transfer tables."""

    name: str
    spec: FmuSpec
    fmu: FmuInstance
    index: int = 0          # position in the coupling order
    inputs: Transfer = field(default_factory=lambda: Transfer(()))
    outputs: Transfer = field(default_factory=lambda: Transfer(()))
    #: for each connected input: (source slave, index in its outputs)
    sources: list[tuple[Slave, int]] = field(default_factory=list)
    out_index: dict[str, int] = field(default_factory=dict)
    in_index: dict[str, int] = field(default_factory=dict)
    #: input index -> value set by a manipulator instead of the connection
    overrides: dict[int, float] = field(default_factory=dict)
    call_time: float = 0.0
    step: float = 0.0       # the instance's own step (s)


@dataclass
class Sampler:
    """Cells the master copies every step, and the consumer of the rows (see the module
    docstring).

    A cell is ``("out", instance, variable)`` (an output the master reads: connected, or asked
    for with ``outputs``), ``("in", instance, variable)`` (a connected input, as it was last
    set), ``("time",)`` (the step's start time) or ``("tick_time",)`` (the tick's). ``start``
    cells are read at the start of a step, ``end`` cells after its last tick, ``tick`` cells
    after every tick. ``sink(k, rows, tick_rows)`` receives the rows of the steps ``k, k+1, ...``
    of a chunk: ``rows`` an array of shape ``(steps, len(start) + len(end))``, ``tick_rows`` of
    shape ``(steps, ticks, len(tick))``.
    """

    sink: Callable[[int, np.ndarray, np.ndarray], None]
    start: Sequence[tuple] = ()
    end: Sequence[tuple] = ()
    tick: Sequence[tuple] = ()


def step_ratios(steps: dict[str, float], h: float, instances) -> dict[str, int]:
    """``{instance: m}``: each instance's step is ``h / m`` (``steps``, else ``h``); a step that
    is not a whole fraction of ``h``, or an unknown instance, is a ``ValueError`` naming it."""
    instances = list(instances)
    unknown = sorted(set(steps) - set(instances))
    if unknown:
        raise ValueError(f"steps given for unknown instances {unknown}")
    ratios = {}
    for name in instances:
        step = float(steps.get(name, h))
        m = h / step if step > 0 and math.isfinite(step) else math.nan
        if not (math.isfinite(m) and m >= 1.0 - 1e-9 and abs(m - round(m)) <= 1e-9 * max(1.0, m)):
            raise ValueError(f"the step of {name} must be the communication step {h:g} s "
                             f"divided by a whole number, got {step!r} s")
        ratios[name] = int(round(m))
    return ratios


def overrides_of(slaves) -> dict:
    """``{instance: {input index: value}}`` of the manipulators' overrides."""
    return {s.name: dict(s.overrides) for s in slaves if s.overrides}


def coupling_order(system: SystemSpec, fmus: dict[str, FmuSpec]) -> list[str]:
    """The system's coupling annotation, else an order derived from the connections."""
    names = list(system.components)
    if system.order:
        order = [o for o in system.order if o in system.components]
        return order + [n for n in names if n not in order]
    preds = {n: {c.start_element for c in system.connections if c.end_element == n} - {n}
             for n in names}
    order: list[str] = []
    while len(order) < len(names):
        left = [n for n in names if n not in order]
        order.append(min(left, key=lambda n: (len(preds[n] - set(order)), left.index(n))))
    return order


class Execution:
    """A running co-simulation of a checked system (see the module docstring).

    Parameters
    ----------
    system : SystemSpec
    fmus : dict of FmuSpec by component (from :func:`cosim.core.ssp.check_system`)
    step_size : communication step (s)
    coupling : ``"gauss-seidel"`` or ``"jacobi"``
    order : coupling order (instance names), see the module docstring
    parameters : extra parameter values ``{instance: {name: value}}`` over the system's
    outputs : extra output variables to read every step ``{instance: [names]}`` (for observers)
    max_init_passes : passes of the initial propagation before it counts as not converging
    steps : ``{instance: step (s)}``, each a whole fraction ``h / m`` of the communication step
            (default: the system's step annotation, else ``h``; see the module docstring)
    workdir : folder to unpack the FMUs into (default: a temporary folder, removed at the end)
    unpacked : ``{FMU file: folder}`` of FMUs already unpacked (reused, and the mapping is
               completed with the ones unpacked here)
    """

    COUPLINGS = ("gauss-seidel", "jacobi")
    #: the most steps whose rows :meth:`advance` holds before handing them to the samplers
    BLOCK = 1000

    def __init__(self, system: SystemSpec, fmus: dict[str, FmuSpec], step_size: float = 1e-3,
                 coupling: str = "gauss-seidel", order: Sequence[str] | None = None,
                 parameters: dict | None = None, outputs: dict | None = None,
                 start_time: float = 0.0, max_init_passes: int = 200,
                 workdir: str | Path | None = None, unpacked: dict[str, Path] | None = None,
                 steps: dict[str, float] | None = None):
        if coupling not in self.COUPLINGS:
            raise ValueError(f"coupling must be one of {', '.join(self.COUPLINGS)}, "
                             f"got {coupling!r}")
        if not step_size > 0:
            raise ValueError(f"step size must be > 0 s, got {step_size!r}")
        if order is not None:
            unknown = [o for o in order if o not in system.components]
            missing = [n for n in system.components if n not in order]
            if unknown or missing:
                raise ValueError(f"coupling order must name every instance once: unknown "
                                 f"{unknown}, missing {missing}")
        self.system = system
        self.fmus = fmus
        self.h = float(step_size)
        self.t0 = float(start_time)
        self.n = 0
        self.coupling = coupling
        self.order = list(order) if order is not None else coupling_order(system, fmus)
        self.parameters = {n: dict(c.parameters) for n, c in system.components.items()}
        for inst, values in (parameters or {}).items():
            if inst not in self.parameters:
                raise ValueError(f"parameter override for unknown instance {inst!r}")
            self.parameters[inst].update(values)
        self.extra_outputs = outputs or {}
        self.steps, self.ticks = self._schedule({**system.steps, **(steps or {})})
        self.max_init_passes = int(max_init_passes)
        self.slaves: dict[str, Slave] = {}
        self._steps: list[Slave] = []
        self.observers: list[Callable[[Execution], None]] = []
        #: called after every tick of a macro step with the execution, the tick's start time
        #: and its length (see the module docstring)
        self.tick_observers: list[Callable[[Execution, float, float], None]] = []
        self.manipulators: list[Callable[[Execution, float], None]] = []
        #: cells copied every step for their consumers (:class:`Sampler`)
        self.samplers: list[Sampler] = []
        #: whether :meth:`advance` may use the compiled loop (when it is available)
        self.native = True
        self._loop = None           # the compiled loop's plan, made on first use
        self._cells = None          # the samplers' cells, resolved
        self._mapped_rows = None    # the rows buffer mapped to the probe's file
        self._held: list | None = None   # the Python loop's rows until advance delivers them
        self.init_passes = 0
        #: FMU file -> folder it was extracted to; a caller may pass FMUs it has extracted
        #: already (and keeps them), the execution adds the others
        self.unpacked: dict[str, Path] = unpacked if unpacked is not None else {}
        self._workdir = Path(workdir) if workdir is not None else None
        self._own_workdir: Path | None = None
        #: optional :class:`cosim.core.results.Probe`: the index of the instance being called is
        #: written there around every FMU call (a worker's parent reads it after a crash)
        self.probe = None

    @property
    def time(self) -> float:
        """Current simulation time ``t0 + n h`` (s)."""
        return self.t0 + self.n * self.h

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        """Instantiate every FMU and build the transfer tables."""
        if self._workdir is None:
            self._own_workdir = Path(tempfile.mkdtemp(prefix="backhoe_fmus_"))
        root = self._workdir or self._own_workdir
        shared: dict = {}    # the files unpacked so far, which the next FMUs may share
        for index, name in enumerate(self.order):
            spec = self.fmus[name]
            key = str(spec.path)
            with _UNPACKING:         # executions in threads may share one ``unpacked`` table
                if key not in self.unpacked:
                    dest = root / f"{len(self.unpacked)}_{spec.path.stem}"
                    try:
                        self.unpacked[key] = safe_extract(spec.path, dest, f"FMU of {name}",
                                                          unpacked=shared)
                    except (SystemDescriptionError, OSError) as exc:
                        raise CosimError(f"{name}: {exc}", name, self.time) from None
            try:
                fmu = FmuInstance(str(self.unpacked[key]), spec.model_identifier, spec.guid,
                                  name)
            except FmuCallError as exc:
                raise CosimError(f"{name}: {spec.path.name} could not be instantiated ({exc})",
                                 name, self.time) from None
            self.slaves[name] = Slave(name, spec, fmu, index)
        read: dict[str, list[str]] = {n: [] for n in self.slaves}
        for c in self.system.connections:
            if c.start_connector not in read[c.start_element]:
                read[c.start_element].append(c.start_connector)
        for inst, names in self.extra_outputs.items():
            for v in names:
                if v not in self.fmus[inst].variables:
                    raise ValueError(f"{inst} has no variable {v!r} to record")
                if v not in read[inst]:
                    read[inst].append(v)
        for name, s in self.slaves.items():
            s.out_index = {v: i for i, v in enumerate(read[name])}
            s.outputs = Transfer([s.spec.variables[v].value_reference for v in read[name]])
        ins: dict[str, list[str]] = {n: [] for n in self.slaves}
        for c in self.system.connections:
            dst = self.slaves[c.end_element]
            src = self.slaves[c.start_element]
            ins[dst.name].append(c.end_connector)
            dst.sources.append((src, src.out_index[c.start_connector]))
        for name, s in self.slaves.items():
            s.in_index = {v: i for i, v in enumerate(ins[name])}
            s.inputs = Transfer([s.spec.variables[v].value_reference for v in ins[name]])
        self._steps = [self.slaves[n] for n in self.order]
        for s in self._steps:
            s.step = self.step_of(s.name)
        #: the instances stepping at each tick, in the coupling order
        self._at_tick = [[s for s in self._steps if j % (self.ticks // self.steps[s.name]) == 0]
                         for j in range(self.ticks)]

    # ------------------------------------------------------------------ initialisation
    def initialize(self) -> None:
        """Initialization Mode for all, parameters, propagation to a fixed point, then leave."""
        for s in self._steps:
            self._call(s, s.fmu.setup_experiment, self.t0)
            self._call(s, s.fmu.enter_initialization_mode)
            self._set_parameters(s)
        for p in range(1, self.max_init_passes + 1):
            changed = False
            for s in self._steps:
                before = s.outputs.values[:]
                self._call(s, self._put, s)
                self._call(s, s.fmu.get_real, s.outputs)
                changed |= s.outputs.values[:] != before
            self.init_passes = p
            if not changed and p > 1:
                break
        else:
            raise CosimError(f"initial values did not settle in {self.max_init_passes} passes "
                             "(an algebraic loop through direct feedthrough that does not "
                             "converge)", None, self.time)
        for s in self._steps:
            self._call(s, s.fmu.exit_initialization_mode)
        self.transfer_all()

    def _set_parameters(self, s: Slave) -> None:
        for p, value in self.parameters[s.name].items():
            v = s.spec.variables.get(p)
            if v is None:
                raise CosimError(f"{s.name}: no parameter {p!r}", s.name, self.time)
            why = check_value(s.name, v, value)
            if why is not None:
                raise CosimError(f"parameter {why}", s.name, self.time)
            if v.type == "String":
                self._call(s, s.fmu.set_string, [v.value_reference], [str(value)])
            elif v.type == "Integer":
                self._call(s, s.fmu.set_integers, [v.value_reference], [int(value)])
            elif v.type == "Boolean":
                self._call(s, s.fmu.set_booleans, [v.value_reference], [bool(value)])
            else:
                self._call(s, s.fmu.set_reals, [v.value_reference], [value])

    # ------------------------------------------------------------------ stepping
    def transfer_all(self) -> None:
        """Read every output, then set every connected input from them."""
        for s in self._steps:
            self._call(s, s.fmu.get_real, s.outputs)
        for s in self._steps:
            self._call(s, self._put, s)

    def _schedule(self, steps: dict[str, float]) -> tuple[dict[str, int], int]:
        ratios = step_ratios(steps, self.h, self.system.components)
        return ratios, math.lcm(*ratios.values()) if ratios else 1

    def step_of(self, instance: str) -> float:
        """The step of ``instance`` (s)."""
        return self.h / self.steps[instance]

    def do_step(self) -> None:
        """One communication step from ``time`` to ``time + h`` (see the module docstring)."""
        t, h = self.time, self.h
        cells = self._cells if self._cells is not None else self._resolve_cells()
        if cells:
            clock = [t, t]
            start = [read(clock) for read in cells[0]]
            tick_rows = []
        for m in self.manipulators:
            m(self, t)
        ticks = self.ticks
        if ticks == 1:
            self._tick(self._steps, t, h)
            if cells:
                tick_rows.append([read(clock) for read in cells[2]])
            for o in self.tick_observers:
                o(self, t, h)
        else:
            dt = h / ticks
            for j in range(ticks):
                tj = self.t0 + (self.n * ticks + j) * dt
                self._tick(self._at_tick[j], tj, None)
                if cells:
                    clock[1] = tj
                    tick_rows.append([read(clock) for read in cells[2]])
                for o in self.tick_observers:
                    o(self, tj, dt)
        if cells:
            row = start + [read(clock) for read in cells[1]]
            if self._held is not None:          # inside advance: delivered at its end
                self._held.append((row, tick_rows))
            else:
                self._deliver_rows(self.n, [(row, tick_rows)])
        self.n += 1
        for o in self.observers:
            o(self)

    # ------------------------------------------------------------------ many steps
    def add_sampler(self, sampler: Sampler) -> Sampler:
        """Register ``sampler`` (:class:`Sampler`): its rows come from the next step on."""
        self.samplers.append(sampler)
        self._cells = self._loop = None
        return sampler

    def advance(self, n_steps: int) -> int:
        """Run ``n_steps`` communication steps (see the module docstring: the compiled loop
        when it can be used, else :meth:`do_step`); returns the number of steps made. A failure
        raises :class:`CosimError` after the samplers received the rows of the steps made.
        The samplers receive the rows of at most :attr:`BLOCK` steps at a time (memory stays
        bounded however many steps are asked for)."""
        n_steps = int(n_steps)
        done = 0
        while done < n_steps:
            block = min(self.BLOCK, n_steps - done)
            if (self.native and not (self.manipulators or self.observers or self.tick_observers)
                    and native_loop.library() is not None):
                done += self._advance_native(block)
                continue
            k, self._held = self.n, []
            try:
                for _ in range(block):
                    self.do_step()
            finally:
                held, self._held = self._held, None
                if held:
                    self._deliver_rows(k, held)
            done += block
        return done

    def _deliver_rows(self, k: int, held: list) -> None:
        """:meth:`_deliver` of the Python loop's rows ``[(step row, tick rows), ...]``."""
        n_tick = len(self._cells[2])
        rows = np.array([r for r, _ in held], dtype=float).reshape(len(held), -1)
        ticks = np.array([t for _, t in held], dtype=float).reshape(len(held), self.ticks,
                                                                     n_tick)
        self._deliver(k, rows, ticks)

    def _resolve_cells(self) -> tuple[list, list, list]:
        """The samplers' cells as readers ``f(clock)`` (``clock = [step time, tick time]``)."""
        def reader(cell):
            kind = cell[0]
            if kind == "time":
                return lambda clock: clock[0]
            if kind == "tick_time":
                return lambda clock: clock[1]
            buf, i = self._buffer_cell(cell)
            return lambda clock: buf[i]

        self._cells = tuple([reader(c) for sm in self.samplers for c in getattr(sm, part)]
                            for part in ("start", "end", "tick"))
        if not any(self._cells):
            self._cells = ()
        return self._cells

    def _buffer_cell(self, cell) -> tuple:
        """``(ctypes array, index)`` of an ``("out"|"in", instance, variable)`` cell."""
        try:
            kind, instance, variable = cell
            s = self.slaves[instance]
            if kind == "out":
                return s.outputs.values, s.out_index[variable]
            if kind == "in":
                return s.inputs.values, s.in_index[variable]
        except (KeyError, ValueError, TypeError):
            pass
        raise ValueError(f"no cell {cell!r} to sample: expected ('out', instance, output read "
                         "by the master), ('in', instance, connected input), ('time',) or "
                         "('tick_time',)")

    def _deliver(self, k: int, rows: np.ndarray, tick_rows: np.ndarray) -> None:
        """Hand each sampler its columns of the rows of steps ``k, k+1, ...``."""
        a = b = c = 0
        n_start = sum(len(sm.start) for sm in self.samplers)
        for sm in self.samplers:
            ns, ne, nt = len(sm.start), len(sm.end), len(sm.tick)
            cols = list(range(a, a + ns)) + list(range(n_start + b, n_start + b + ne))
            sm.sink(k, rows[:, cols], tick_rows[:, :, c:c + nt])
            a, b, c = a + ns, b + ne, c + nt

    def _native_plan(self):
        """The compiled loop's plan over the current transfer tables and overrides."""
        L = native_loop
        inst = (L.Instance * len(self._steps))()
        keep = [inst]
        for k, s in enumerate(self._steps):
            fn = s.fmu.functions()
            override = (c_double * max(1, s.inputs.n))()
            sources = []
            for i, (src, j) in enumerate(s.sources):
                if i in s.overrides:
                    override[i] = s.overrides[i]
                    sources.append((override, i))
                else:
                    sources.append((src.outputs.values, j))
            src_ptrs = L.pointers(sources)
            keep += [override, src_ptrs]
            x = inst[k]
            x.component, x.set_real, x.get_real, x.do_step = fn
            x.in_vrs, x.n_in = addressof(s.inputs.vrs), s.inputs.n
            x.in_values, x.in_sources = addressof(s.inputs.values), \
                addressof(src_ptrs)
            x.out_vrs, x.n_out = addressof(s.outputs.vrs), s.outputs.n
            x.out_values = addressof(s.outputs.values)
            x.step, x.every, x.index = s.step, self.ticks // self.steps[s.name], s.index
        plan = L.Plan()
        plan.inst, plan.n_inst = inst, len(self._steps)
        plan.ticks, plan.jacobi, plan.timing = self.ticks, self.coupling == "jacobi", 1
        plan.t0, plan.h = self.t0, self.h
        base = addressof(plan)
        clock = (base + L.Plan.time_cell.offset, base + L.Plan.tick_time_cell.offset)

        def address(cell):
            if cell[0] == "time":
                return clock[0]
            if cell[0] == "tick_time":
                return clock[1]
            return self._buffer_cell(cell)

        widths = []
        for part in ("start", "end", "tick"):
            cells = [address(c) for sm in self.samplers for c in getattr(sm, part)]
            ptrs = L.pointers(cells)
            keep.append(ptrs)
            setattr(plan, part, addressof(ptrs))
            widths.append(len(cells))
        plan.n_start, plan.n_end, plan.n_tick = widths
        self._loop = (plan, keep, widths, overrides_of(self._steps))
        return self._loop

    def _rows_buffer(self, n_steps: int, width: int) -> np.ndarray:
        """The compiled loop's rows buffer: in memory, or with a probe a mapping of its
        :attr:`~cosim.core.results.Probe.rows_path` (the rows outlive a crash of the
        process)."""
        if self.probe is None or not width:
            return np.empty((n_steps, width))
        mapped = self._mapped_rows
        if mapped is None or mapped.shape[0] < n_steps or mapped.shape[1] != width:
            mapped = self._mapped_rows = np.memmap(self.probe.rows_path, dtype=np.float64,
                                                   mode="w+", shape=(n_steps, width))
        return mapped[:n_steps]

    def _advance_native(self, n_steps: int) -> int:
        L = native_loop
        if self._loop is None or self._loop[3] != overrides_of(self._steps):
            self._native_plan()
        plan, _keep, (n_start, n_end, n_tick), _ = self._loop
        width = n_start + n_end
        rows = self._rows_buffer(n_steps, width)
        tick_rows = np.empty((n_steps, self.ticks, n_tick))
        plan.rows = rows.ctypes.data if rows.size else None
        plan.tick_rows = tick_rows.ctypes.data if tick_rows.size else None
        plan.probe = plan.probe_pending = None
        if self.probe is not None:
            mem = self.probe.mem
            cell = mem.itemsize
            mem[PROBE_FIELDS.index("pending_from")] = self.n
            mem[PROBE_FIELDS.index("pending_width")] = width
            plan.probe = mem.ctypes.data
            plan.probe_pending = mem.ctypes.data + cell * PROBE_FIELDS.index("pending")
        for x in plan.inst[:plan.n_inst]:
            x.call_time, x.worst = 0.0, 0
        outcome = L.Outcome()
        crash = None
        try:
            done = L.library().backhoe_master_run(byref(plan), self.n, n_steps,
                                                  byref(outcome))
        except OSError as exc:  # an access violation inside an FMU (Windows) surfaces here
            done, crash = 0, exc
        for s, x in zip(self._steps, plan.inst[:plan.n_inst], strict=True):
            s.call_time += x.call_time
            s.fmu.worst_status = max(s.fmu.worst_status, x.worst)
        if self.samplers and done:
            self._deliver(self.n, np.array(rows[:done]), tick_rows[:done])
        self.n += done
        if crash is not None or done < n_steps:
            s = self._steps[plan.current]
            if crash is not None:
                raise CosimError(f"{s.name} crashed at t = {self.time:.6g} s: {crash}; FMU "
                                 f"log: {s.fmu.log_tail()}", s.name, self.time)
            exc = FmuCallError(L.FUNCTIONS[outcome.function], outcome.status)
            raise CosimError(f"{s.name} failed at t = {self.time:.6g} s: {exc}; FMU log: "
                             f"{s.fmu.log_tail()}", s.name, self.time)
        return done

    def _tick(self, slaves: list[Slave], t: float, h: float | None) -> None:
        """Step ``slaves`` from ``t``, each by its own step (``h`` when they all share it)."""
        if self.coupling == "jacobi":
            for s in slaves:
                self._call(s, self._put, s)
            for s in slaves:
                self._call(s, s.fmu.do_step, t, s.step if h is None else h)
            for s in slaves:
                self._call(s, s.fmu.get_real, s.outputs)
        else:
            for s in slaves:
                self._call(s, self._put_step_get, s, t, s.step if h is None else h)

    @staticmethod
    def _put(s: Slave) -> None:
        if s.inputs.n:
            buf = s.inputs.values
            for i, (src, k) in enumerate(s.sources):
                buf[i] = src.outputs.values[k]
            for i, value in s.overrides.items():
                buf[i] = value
            s.fmu.set_real(s.inputs)

    def _put_step_get(self, s: Slave, t: float, h: float) -> None:
        self._put(s)
        s.fmu.do_step(t, h)
        s.fmu.get_real(s.outputs)

    def _call(self, s: Slave, fn, *args):
        if self.probe is not None:
            self.probe.mem[0] = s.index
        t0 = _time.perf_counter()
        try:
            return fn(*args)
        except FmuCallError as exc:
            raise CosimError(f"{s.name} failed at t = {self.time:.6g} s: {exc}; FMU log: "
                             f"{s.fmu.log_tail()}", s.name, self.time) from None
        except OSError as exc:  # an access violation inside the FMU surfaces as OSError
            raise CosimError(f"{s.name} crashed at t = {self.time:.6g} s: {exc}; FMU log: "
                             f"{s.fmu.log_tail()}", s.name, self.time) from None
        finally:
            s.call_time += _time.perf_counter() - t0

    # ------------------------------------------------------------------ values
    def output(self, instance: str, variable: str) -> float:
        """Latest value of a read output (connected or requested in ``outputs``)."""
        s = self.slaves[instance]
        return s.outputs.values[s.out_index[variable]]

    def set_real(self, instance: str, variable: str, value: float) -> None:
        """Set a real parameter or unconnected input (a manipulator's tool).

        A connected input would be overwritten by the next transfer: that is refused, use
        :meth:`override_input`.
        """
        s = self.slaves[instance]
        if variable in s.in_index:
            raise ValueError(f"{instance}.{variable} is a connected input; use override_input "
                             "to drive it instead of its connection")
        v = s.spec.variables.get(variable)
        if v is None:
            raise ValueError(f"{instance} has no variable {variable!r}")
        self._call(s, s.fmu.set_reals, [v.value_reference], [value])

    def override_input(self, instance: str, variable: str, value: float | None) -> None:
        """Drive the connected input ``instance.variable`` with ``value`` instead of its
        connection from the next transfer on; ``None`` gives it back to the connection."""
        s = self.slaves[instance]
        if variable not in s.in_index:
            raise ValueError(f"{instance}.{variable} is not a connected input")
        if value is None:
            s.overrides.pop(s.in_index[variable], None)
        else:
            s.overrides[s.in_index[variable]] = float(value)

    # ------------------------------------------------------------------ teardown
    def terminate(self) -> None:
        """Terminate and free every instance as far as its statuses allow, remove the work
        folder the execution made; never raises."""
        for s in self.slaves.values():
            s.fmu.close()
        if self.probe is not None:
            self.probe.mem[0] = -1
        if self._own_workdir is not None:
            shutil.rmtree(self._own_workdir, ignore_errors=True)
            self._own_workdir = None

    def fmu_call_time(self) -> float:
        """Wall time spent inside FMU calls so far (s)."""
        return sum(s.call_time for s in self.slaves.values())

    def log(self, instance: str) -> list[tuple[str, str]]:
        """Log messages of ``instance`` so far: ``(status, message)``."""
        return list(self.slaves[instance].fmu.messages)
