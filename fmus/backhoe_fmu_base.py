"""Common base of the project's pythonfmu slaves: units, ranges, dependencies, checked stepping.

Every FMU type of ``fmus/`` subclasses :class:`BackhoeSlave`. The wrappers stay thin: they declare
variables (with unit, description and physical range) and call ``components/``. This base adds
what pythonfmu 0.7 lacks:

- **Units and ranges.** :class:`UnitReal` writes ``unit``, ``min``, ``max`` and ``nominal``;
  :meth:`BackhoeSlave.to_xml` adds the matching ``<UnitDefinitions>`` (SI base-unit exponents
  and factors, e.g. rev/min).
- **ModelStructure.** Each wrapper declares the true direct dependencies of its outputs
  (:attr:`BackhoeSlave.output_dependencies`; an empty tuple means "depends on no input") and
  those of the unknowns of initialisation (:attr:`BackhoeSlave.initial_dependencies`), and
  :meth:`to_xml` writes ``<Outputs>`` and ``<InitialUnknowns>`` with them.
- **FMI 2.0 initialisation.** In Initialization Mode every output read returns the value the
  FMU would have after ``fmi2ExitInitializationMode`` for the parameters and inputs set so far:
  the component is (re)built lazily when an output is read after a value was set. So any master
  order works: all instances in Initialization Mode at once, inputs set in any order, outputs
  read, transferred and read again (libcosim iterates exactly so). A read whose parameters or
  inputs cannot be initialised yet returns the previous values with a warning; leaving
  Initialization Mode with them fails with the reason.
- **Input ranges.** An input declared with ``limits=(lo, hi)`` and ``clamp=tol`` that lies up to
  ``tol`` outside ``[lo, hi]`` (a stroke a few micrometres past an end stop of a compliant
  mechanics model, a command a little past saturation) is clamped into the range, with a
  warning the first time and a count at ``fmi2Terminate``. Non-finite inputs and inputs beyond
  the tolerance fail the step with an error naming the instance, variable, value, range and
  time.
- **Errors.** :meth:`do_step` checks the step size and the inputs, calls the wrapper's
  :meth:`step`, and turns an :class:`InputRangeError` (or any ``ValueError``) into an
  error-level FMI log message and a failed step (``fmi2Discard``): the state and the outputs are
  then as before the call, and the instance steps again as soon as good inputs are set. A step
  that would produce a non-finite output fails the same way. Bad parameters fail
  :meth:`exit_initialization_mode` (``fmi2Error``) with a message naming them.
- **FMU state.** ``canGetAndSetFMUstate`` is implemented: :meth:`_get_fmu_state` stores the
  variable values and the component's own state, :meth:`_set_fmu_state` restores both.
"""

from __future__ import annotations

import math
import sys
from array import array
from operator import attrgetter
from operator import le as _le
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from components.errors import InputRangeError, ParameterError

#: SI base-unit exponents (kg, m, s, rad) and factor of every unit the FMUs use.
UNITS: dict[str, dict[str, float]] = {
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m3/s": {"m": 3, "s": -1},
    "m3": {"m": 3},
    "m3/rev": {"m": 3, "rad": -1, "factor": 1.0 / (2.0 * math.pi)},
    "rev/min": {"rad": 1, "s": -1, "factor": 2.0 * math.pi / 60.0},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m/s3": {"m": 1, "s": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "%": {"factor": 0.01},
    "1": {},
    "Hz": {"s": -1},
    "1/Pa": {"kg": -1, "m": 1, "s": 2},
    "1/(Pa.s)": {"kg": -1, "m": 1, "s": 1},
    "m3/(Pa.s)": {"kg": -1, "m": 4, "s": 1},
    "kg": {"kg": 1},
    "kg/m": {"kg": 1, "m": -1},
    "N.s/m": {"kg": 1, "s": -1},
}


_MAX = sys.float_info.max
"""The largest finite float: ``-_MAX <= v <= _MAX`` is False exactly for NaN and +-inf."""

TICKS_PER_SECOND = 1e9
"""Resolution of the FMUs' clock: times and step sizes are whole nanoseconds (:func:`on_grid`)."""


def on_grid(t: float) -> float:
    """``t`` (s) rounded to the nearest whole number of nanoseconds.

    Hosts represent the same communication point differently: ``n * h`` (our master),
    ``ns * 1e-9`` (libcosim's integer nanoseconds), a running sum ``t += h`` (Ecos, the FMU
    container). They differ in the last bit for many steps, and a switching law (3SMC)
    amplifies a last-bit change of the reference into another limit cycle: the same system
    gave RMS errors 2-4 % apart in three hosts. On the grid, every host gives the models the
    same double (``k / 1e9``, correctly rounded) until a running sum has drifted by half a
    nanosecond (after some 10^5 steps of 1 ms). A time off the grid moves by at most 0.5 ns; a
    time too large for the grid, or not finite, is returned as it is.
    """
    ticks = t * TICKS_PER_SECOND
    return round(ticks) / TICKS_PER_SECOND if -2.0**53 < ticks < 2.0**53 else t


def _single(name: str):
    """A reader of one attribute that returns a 1-tuple (as attrgetter does for several)."""
    get = attrgetter(name)
    return lambda obj: (get(obj),)


def _reader(names):
    """A reader of the attributes ``names`` that always returns a tuple."""
    names = tuple(names)
    if not names:
        return lambda obj: ()
    return _single(names[0]) if len(names) == 1 else attrgetter(*names)


def _setter(names):
    """``set(d, values)``: ``d[name] = value`` for ``names`` and ``values`` pairwise, as one
    unpacking assignment (a third of the time of ``d.update(zip(names, values))``)."""
    names = tuple(names)
    if not all(n.isidentifier() for n in names):
        raise ValueError(f"not attribute names: {names}")
    if not names:
        return lambda d, values: None
    namespace: dict = {}
    targets = ", ".join(f"d[{n!r}]" for n in names)
    exec(f"def set(d, values):\n    {targets}, = values\n", namespace)  # noqa: S102
    return namespace["set"]


def _runs(table: dict[int, str], vrs) -> tuple:
    """The sorted value references ``vrs`` as runs of consecutive ones: ``(first, end,
    reader)``, ``reader`` reading the attributes of the run."""
    runs: list[list[int]] = []
    for vr in vrs:
        if runs and runs[-1][-1] == vr - 1:
            runs[-1].append(vr)
        else:
            runs.append([vr])
    return tuple((r[0], r[-1] + 1, _reader(table[v] for v in r)) for r in runs)


class UnitReal(Real):
    """A pythonfmu ``Real`` that also writes its unit, ``min``/``max`` and ``nominal``."""

    def __init__(self, name: str, unit: str, limits: tuple[float | None, float | None] = (None,
                 None), nominal: float | None = None, **kwargs):
        if unit not in UNITS:
            raise ValueError(f"variable {name}: unit {unit!r} not in UNITS")
        super().__init__(name, **kwargs)
        self.unit = unit
        self.limits = limits
        self.nominal = nominal

    def to_xml(self) -> Element:
        node = super().to_xml()
        real = node.find("Real")
        real.set("unit", self.unit)
        for key, value in (("min", self.limits[0]), ("max", self.limits[1]),
                           ("nominal", self.nominal)):
            if value is not None:
                real.set(key, f"{value:.16g}")
        return node


class BackhoeSlave(Fmi2Slave):
    """Base of the project's FMU types (see the module docstring)."""

    author = "backhoe-cosim developers"
    license = "MIT"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, step_size=1e-3)

    #: output name -> names of the inputs it depends on directly (within a step)
    output_dependencies: ClassVar[dict[str, tuple[str, ...]]] = {}
    #: outputs that :meth:`on_read` computes when they are read (besides those with direct
    #: dependencies): the FMU binary never serves them from its value array
    computed_on_read: ClassVar[tuple[str, ...]] = ()
    #: unknowns at the end of initialisation (outputs, calculated parameters) -> inputs they
    #: depend on; defaults to "every output depends on no input"
    initial_dependencies: ClassVar[dict[str, tuple[str, ...]]] = {}
    #: save the component state before each step so a step that would produce a non-finite
    #: output can be undone; a wrapper whose outputs are finite by construction for finite
    #: inputs (saturated laws, closed-form profiles) may switch it off to save time - the step
    #: still fails on a non-finite output
    rollback_on_bad_output: ClassVar[bool] = True

    def __init__(self, **kwargs):
        self._real_attrs: tuple[dict[int, str], dict[int, str]] | None = None
        super().__init__(**kwargs)
        self._inputs: list[str] = []
        self._outputs: list[str] = []
        self._ranges: dict[str, tuple[float, float, float]] = {}
        #: the inputs' checks, made on the first check (an FMU without inputs has none)
        self._checked: tuple[tuple[str, float, float, float], ...] | None = None
        self._clamped: dict[str, list[float]] = {}   # name -> [count, largest excess]
        self._output_vrs: frozenset[int] = frozenset()
        self._get_cache: tuple = (None, None)
        self._set_cache: tuple = (None, None)
        self._read_inputs = _reader(())
        self._reader_outputs = None
        self._in_init = False
        self._init_stale = True   # a value was set since the component was last built
        self._initialized = False
        self._fmi_values = None   # the binary's array of the Real values, once it asks for it
        self._step_in, self._step_on_grid = None, None   # the last step size and its grid value
        self._stepper = None      # the compiled step the binary calls (_fmi_stepper)
        self._stepper_seen = 0    # its count of steps when the attributes last followed it
        self._reader = None       # the stepper whose read() the binary calls (_fmi_reader)
        self._reads_seen = 0      # its count of reads when the attributes last followed it
        self.time = 0.0

    # ------------------------------------------------------------------ declaration
    def add_real(self, name: str, causality: Fmi2Causality, unit: str, description: str,
                 variability: Fmi2Variability | None = None,
                 initial: Fmi2Initial | None = None, *,
                 limits: tuple[float | None, float | None] = (None, None),
                 clamp: float = 0.0, nominal: float | None = None) -> None:
        """Register the attribute ``name`` (already set in ``__init__``) as a Real variable.

        ``limits`` are the declared ``min``/``max``; for an input, values up to ``clamp``
        outside them are clamped with a warning and values further out fail the step.
        """
        if variability is None:
            variability = (Fmi2Variability.fixed if causality == Fmi2Causality.parameter
                           else Fmi2Variability.continuous)
        if causality == Fmi2Causality.output and initial is None:
            initial = Fmi2Initial.calculated
        self.register_variable(UnitReal(name, unit, limits, nominal, causality=causality,
                                        variability=variability, description=description,
                                        initial=initial))
        if causality == Fmi2Causality.input:
            self._inputs.append(name)
            lo, hi = limits
            self._ranges[name] = (-math.inf if lo is None else lo,
                                  math.inf if hi is None else hi, float(clamp))
        elif causality == Fmi2Causality.output:
            self._outputs.append(name)

    def register_variable(self, var, nested: bool = True) -> None:
        super().register_variable(var, nested)
        self._real_attrs = None     # rebuilt on the next get_real/set_real

    # pythonfmu's get_real/set_real test each variable's type through an ABC isinstance and
    # call it through two lambdas; our reals are plain attributes, so a table from value
    # reference to attribute name does the same in a fraction of the time. A host asks for the
    # same references every step (the FMU binary even passes the same tuple object), so the
    # attribute names of the last request are kept and read in one C call (attrgetter).
    # Anything else (an unknown reference, a non-real variable) goes to pythonfmu's own checks
    # and messages.
    def _real_tables(self) -> tuple[dict[int, str], dict[int, str]]:
        tables = self._real_attrs
        if tables is None:
            reals = {vr: v for vr, v in self.vars.items()
                     if isinstance(v, Real) and "." not in v.name}
            tables = ({vr: v.name for vr, v in reals.items()},
                      {vr: v.name for vr, v in reals.items() if v.setter is not None})
            self._real_attrs = tables
            self._output_vrs = frozenset(vr for vr, v in reals.items()
                                         if v.causality == Fmi2Causality.output)
            self._get_cache = self._set_cache = (None, None)
        return tables

    def get_real(self, vrs):
        key, read = self._get_cache
        if vrs != key:
            table = self._real_tables()[0]
            try:
                names = [table[vr] for vr in vrs]
            except KeyError:
                return super().get_real(vrs)
            read = attrgetter(*names) if len(names) != 1 else _single(names[0])
            self._get_cache = (tuple(vrs), read)
        if self._in_init and self._init_stale and not self._output_vrs.isdisjoint(vrs):
            self._initialize_outputs()
        if self._initialized:
            self.on_read(vrs)
        return read(self)

    def set_real(self, vrs, values):
        key, names = self._set_cache
        if vrs != key:
            table = self._real_tables()[1]
            if not all(vr in table for vr in vrs):
                self._init_stale = True
                return super().set_real(vrs, values)
            names = tuple(table[vr] for vr in vrs)
            self._set_cache = (tuple(vrs), names)
        self._init_stale = True
        self.__dict__.update(zip(names, values, strict=True))

    def set_string(self, vrs, values):
        self._init_stale = True
        super().set_string(vrs, values)

    def set_integer(self, vrs, values):
        self._init_stale = True
        super().set_integer(vrs, values)

    def add_string_parameter(self, name: str, description: str) -> None:
        """Register the string attribute ``name`` as a fixed parameter."""
        self.register_variable(String(name, causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.fixed,
                                      description=description))

    def add_settings(self, table) -> None:
        """Declare every setting of ``table`` (``name -> Setting``,
        :mod:`components.parameters.settings`) as a fixed parameter of the same name, type,
        unit and range, its default as start value."""
        for s in table.values():
            setattr(self, s.name, s.default)
            if s.kind == "String":
                self.add_string_parameter(s.name, f"{s.description}; one of "
                                          f"{', '.join(s.choices)}")
            elif s.kind == "Integer":
                self.register_variable(Integer(s.name, causality=Fmi2Causality.parameter,
                                               variability=Fmi2Variability.fixed,
                                               description=s.description))
            else:
                low = 0.0 if s.low is None and s.positive else s.low
                self.add_real(s.name, Fmi2Causality.parameter, s.unit or "1", s.description,
                              limits=(low, s.high))

    def settings(self, table) -> dict[str, Any]:
        """The present values of the settings of ``table``, by name."""
        return {name: getattr(self, name) for name in table}

    # ------------------------------------------------------------------ modelDescription
    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:  # noqa: B006
        root = super().to_xml(model_options)
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        # units (after CoSimulation, before LogCategories, as the FMI 2.0 schema orders them)
        used = sorted({v.unit for v in self.vars.values() if isinstance(v, UnitReal)})
        if used:
            units = Element("UnitDefinitions")
            for u in used:
                unit = SubElement(units, "Unit", name=u)
                attrs = {k: (f"{e:.16g}" if k == "factor" else str(int(e)))
                         for k, e in UNITS[u].items()}
                SubElement(unit, "BaseUnit", attrs)
            pos = list(root).index(root.find("CoSimulation")) + 1
            root.insert(pos, units)
        # ModelStructure with true dependencies
        old = root.find("ModelStructure")
        root.remove(old)
        structure = SubElement(root, "ModelStructure")
        outs = SubElement(structure, "Outputs")
        for name in self._outputs:
            deps = self.output_dependencies.get(name, ())
            self._check_names(name, deps)
            SubElement(outs, "Unknown", index=str(index[name]),
                       dependencies=" ".join(str(index[d]) for d in deps))
        init = SubElement(structure, "InitialUnknowns")
        for name in self._outputs:
            deps = self.initial_dependencies.get(name, ())
            self._check_names(name, deps)
            SubElement(init, "Unknown", index=str(index[name]),
                       dependencies=" ".join(str(index[d]) for d in sorted(deps, key=index.get)))
        return root

    def _check_names(self, name: str, deps) -> None:
        for d in deps:
            if d not in self._inputs and d not in {v.name for v in self.vars.values()}:
                raise ValueError(f"{type(self).__name__}: {name} depends on unknown {d!r}")

    # ------------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time: float, stop_time, tolerance) -> None:
        self.time = on_grid(float(start_time))
        self._init_stale = True

    def enter_initialization_mode(self) -> None:
        self._in_init = True
        self._init_stale = True

    def _build(self) -> None:
        self.check_inputs(self.time)
        self.initialize()
        self._init_stale = False
        self._initialized = True

    def _initialize_outputs(self) -> None:
        """The outputs for the values set so far (a read in Initialization Mode)."""
        try:
            self._build()
        except (ParameterError, InputRangeError, ValueError, TypeError, ArithmeticError) as exc:
            self.log(f"{self.instance_name}: outputs not yet computable for the values set so "
                     f"far ({exc}); returning the previous values", Fmi2Status.warning)

    def exit_initialization_mode(self) -> None:
        """Build the component from the parameters and initial inputs (if not yet done)."""
        try:
            if self._init_stale or not self._initialized:
                self._build()
        except (ParameterError, InputRangeError, ValueError, TypeError, ArithmeticError) as exc:
            self.log(f"{self.instance_name}: initialisation failed: {exc}", Fmi2Status.error)
            raise
        self._in_init = False
        if self._fmi_values is not None:
            self._fmi_push(everything=True)

    def terminate(self) -> None:
        for name, (count, excess) in self._clamped.items():
            lo, hi, _ = self._ranges[name]
            self.log(f"{self.instance_name}: input {name} was clamped into [{lo:.6g}, {hi:.6g}] "
                     f"in {int(count)} step(s), at most {excess:.3g} outside",
                     Fmi2Status.warning)

    def do_step(self, current_time: float, step_size: float) -> bool:
        # with the binary's value array the inputs come from it, and the values go back to it
        # (whatever the outcome: a failed step leaves them as they are)
        buffered = self._fmi_values is not None
        inputs = self._fmi_pull() if buffered else None
        try:
            t = on_grid(float(current_time))
            if step_size == self._step_in:     # the usual case: the step of the last call
                h = self._step_on_grid
            else:
                h = float(step_size)
                if not 0.0 < h <= _MAX:
                    raise InputRangeError(f"step size must be > 0 s, got {step_size!r}")
                h = on_grid(h) or h  # a step below 1 ns stays as it is
                self._step_in, self._step_on_grid = step_size, h
                if self._stepper is not None:    # it takes the following steps of this size
                    self._stepper.step_in, self._stepper.h = step_size, h
            self.check_inputs(t, inputs)
            rollback = self.rollback_on_bad_output
            if rollback:
                saved = self.model_state()
                outputs = self._read_outputs(self)
            self.step(t, h)
            values = self._read_outputs(self)
            # one C-speed sum: a NaN or an infinity makes it non-finite (so does an overflow
            # of finite values, which the check below then clears)
            total = sum(values)
            if not -_MAX <= total <= _MAX and not all(-_MAX <= v <= _MAX for v in values):
                bad = [n for n, v in zip(self._outputs, values, strict=True)
                       if not math.isfinite(v)]
                if rollback:
                    self.set_model_state(saved)
                    self.__dict__.update(zip(self._outputs, outputs, strict=True))
                raise InputRangeError(
                    "non-finite output(s) " + ", ".join(bad) + "; step rejected")
            if buffered:
                self._fmi_publish(values)
        except (InputRangeError, ParameterError, ValueError, ArithmeticError) as exc:
            if buffered:
                self._fmi_push()
            self.log(f"{self.instance_name} at t = {current_time:.6g} s: {exc}",
                     Fmi2Status.error)
            return False
        except BaseException:
            if buffered:
                self._fmi_push()
            raise
        self.time = on_grid(t + h)
        return True

    def check_inputs(self, t: float, values: list | None = None) -> None:
        """Check every real input: finite, and inside its range up to the clamp tolerance.

        Values inside the tolerance band are clamped (attribute updated); anything else raises
        :class:`InputRangeError` naming the variable, value and range. ``values`` are the
        inputs in the order of their declaration, when the caller has them (read from the
        binary's array).
        """
        checked = self._checked
        if checked is None:
            checked = self._checked = tuple(
                (n, max(lo, -_MAX), min(hi, _MAX), tol)
                for n in self._inputs for lo, hi, tol in [self._ranges[n]])
            self._read_inputs = _reader(self._inputs)
            self._lows = tuple(c[1] for c in checked)
            self._highs = tuple(c[2] for c in checked)
        # fast path: lo <= value <= hi for every input, compared in C (NaN and inf fail it:
        # the bounds are finite), the details only when something is off
        if values is None:
            values = self._read_inputs(self)
        if all(map(_le, self._lows, values)) and all(map(_le, values, self._highs)):
            return
        for value, (name, lo, hi, tol) in zip(values, checked, strict=True):
            if not math.isfinite(value):
                raise InputRangeError(f"input {name} = {value!r} is not finite")
            if value < lo or value > hi:
                excess = lo - value if value < lo else value - hi
                if excess > tol:
                    raise InputRangeError(f"input {name} = {value!r} outside [{lo:.6g}, "
                                          f"{hi:.6g}] by more than {tol:.3g}")
                self._clamp(name, value, min(max(value, lo), hi), excess)

    def usable(self, *names: str) -> bool:
        """Whether the inputs ``names`` hold values a step would accept (finite, inside their
        range up to the clamp tolerance): what a direct-feedthrough output may be computed
        from when it is read."""
        for name in names:
            value = getattr(self, name)
            lo, hi, tol = self._ranges[name]
            if not (-_MAX <= value <= _MAX and lo - tol <= value <= hi + tol):
                return False
        return True

    @property
    def _read_outputs(self):
        reader = self._reader_outputs
        if reader is None:
            reader = self._reader_outputs = _reader(self._outputs)
        return reader

    def _clamp(self, name: str, value: float, clamped: float, excess: float) -> None:
        record = self._clamped.get(name)
        if record is None:
            self._clamped[name] = [1, excess]
            lo, hi, tol = self._ranges[name]
            self.log(f"{self.instance_name} at t = {self.time:.6g} s: input {name} = {value!r} "
                     f"clamped to {clamped!r} (range [{lo:.6g}, {hi:.6g}], tolerance {tol:.3g}; "
                     "further clamps are counted and reported at fmi2Terminate)",
                     Fmi2Status.warning)
        else:
            record[0] += 1
            record[1] = max(record[1], excess)
        setattr(self, name, clamped)
        if self._fmi_values is not None:   # the binary's array holds what the slave uses
            self._fmi_values[self._fmi_vr[name]] = clamped

    # ------------------------------------------------------------------ to implement
    def initialize(self) -> None:
        """Build the component from the parameters and initial inputs (raise on bad ones)."""

    def step(self, t: float, h: float) -> None:
        """Advance the component from ``t`` by ``h`` and update the outputs."""
        raise NotImplementedError

    def on_read(self, vrs) -> None:
        """Update outputs that depend directly on inputs before ``vrs`` are read (a wrapper
        with direct feedthrough computes them here; never with non-finite inputs)."""

    def model_state(self) -> Any:
        """The component's own state as plain data (for FMU get/set state)."""
        return None

    def compiled_step(self):
        """A stepper of the component's compiled kernel that takes this FMU's usual step on
        the binary's value array (:meth:`_fmi_stepper`), or ``None`` (the default: every step
        runs :meth:`do_step`). Called after initialisation, with :attr:`_fmi_values` set.

        A stepper has ``step(t, h) -> int``, ``step_in``, ``h``, ``t`` and ``steps``. The
        binary calls ``step`` only when every input lies inside its declared range (NaN and
        infinities are out; otherwise :meth:`do_step` runs, with its clamps and messages).
        ``step`` takes the step exactly as :meth:`do_step` would - the same arithmetic and
        outputs, the state shared with the component - and returns 0, or changes nothing and
        returns 1 for anything but the usual case (a step size other than ``step_in``, a step
        that would fail); it writes the outputs into the array and counts ``steps``; ``t`` is
        the start of its last step (as the host gave it, or on the grid), ``h`` the grid value
        of ``step_in`` (set by :meth:`do_step`)."""
        return None

    def set_model_state(self, state: Any) -> None:
        """Restore :meth:`model_state`."""

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"vars": {v.name: v.getter() for v in self.vars.values()},
                "model": self.model_state(), "time": self.time,
                "flags": (self._initialized, self._in_init, self._init_stale)}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        for v in self.vars.values():
            if v.name in state["vars"] and v.setter is not None:
                v.setter(state["vars"][v.name])
        self.time = state["time"]
        self._initialized, self._in_init, self._init_stale = state["flags"]
        if state["model"] is not None:
            self.set_model_state(state["model"])
        if self._fmi_values is not None:
            self._fmi_push(everything=True)

    # ------------------------------------------------------------------ values in the binary
    # The FMU binary (fmus/native/pyfmi2.c, "Values in the binary") keeps the Real values in
    # an array of this slave, so that in Step Mode fmi2SetReal of in-range inputs and
    # fmi2GetReal do not enter Python: do_step reads the inputs from the array first and
    # writes the values back after; the binary calls _fmi_pull before any other Python call
    # after it set inputs there. Hosts that run the slave without the binary never ask.
    def _fmi_buffer_layout(self):
        """``(array, address, n, kinds, lows, highs)``: a ctypes array of ``n`` doubles
        indexed by value reference; per reference its kind (0 not in the array, 1 input, 2
        output or local, 3 parameter, 4 an output that depends directly on inputs, computed
        when read by :meth:`on_read`: always read through Python) and an input's range (the
        step's fast check)."""
        import ctypes

        table = self._real_tables()[0]
        if not table:
            return None
        n = max(table) + 1
        kinds, lows, highs = [0] * n, [0.0] * n, [0.0] * n
        for vr, name in table.items():
            causality = self.vars[vr].causality
            if causality == Fmi2Causality.input:
                lo, hi, _ = self._ranges[name]
                kinds[vr], lows[vr], highs[vr] = 1, max(lo, -_MAX), min(hi, _MAX)
            elif causality == Fmi2Causality.parameter:
                kinds[vr] = 3
            else:
                computed = self.output_dependencies.get(name) or name in self.computed_on_read
                kinds[vr] = 4 if computed else 2
        array = (ctypes.c_double * n)()
        self._fmi_values = memoryview(array).cast("B").cast("d")
        # runs of consecutive value references: one slice copy each
        vrs = sorted(table)
        inputs = [vr for vr in vrs if kinds[vr] == 1]
        changing = [vr for vr in vrs if kinds[vr] in (2, 4)]
        self._fmi_inputs = _runs(table, inputs)
        self._fmi_changing = _runs(table, changing)
        # after compiled steps the attributes follow the array (the outputs computed when read
        # are computed again then: a compiled step leaves their slots as they were)
        self._fmi_kinds = kinds
        self._fmi_set_stepped = tuple(
            (lo, hi, _setter(table[vr] for vr in range(lo, hi)))
            for lo, hi, _ in _runs(table, [vr for vr in vrs if kinds[vr] == 2]))
        # after compiled reads the attributes of the outputs computed when read follow the
        # array too: "the last value served" (on_read keeps it for inputs it cannot use)
        self._fmi_set_computed = tuple(
            (lo, hi, _setter(table[vr] for vr in range(lo, hi)))
            for lo, hi, _ in _runs(table, [vr for vr in vrs if kinds[vr] == 4]))
        self._fmi_all = _runs(table, vrs)
        self._fmi_vr = {name: vr for vr, name in table.items()}
        self._fmi_set_inputs = _setter(table[vr] for vr in inputs)
        self._fmi_inputs_in_order = [self._fmi_vr[n] for n in self._inputs] == inputs
        self._read_inputs = _reader(self._inputs)
        # the outputs, in the order of their declaration, are all that changes, in one run:
        # a step's checked output values go into the array as they are
        one_run = (len(self._fmi_changing) == 1
                   and [self._fmi_vr[n] for n in self._outputs] == changing)
        self._fmi_outputs_run = self._fmi_changing[0][:2] if one_run else None
        self._fmi_push(everything=True)
        return array, ctypes.addressof(array), n, kinds, lows, highs

    def stepper_indices(self, inputs, outputs):
        """For :meth:`compiled_step`: the indices in the binary's array of the variables
        ``inputs`` and ``outputs`` (two lists, in the stepper's order). The binary checks every
        input against its declared range before it calls the stepper."""
        vr = self._fmi_vr
        return [vr[n] for n in inputs], [vr[n] for n in outputs]

    def _fmi_stepper(self):
        """For the binary, after initialisation: the ``step(t, h)`` it calls in
        ``fmi2DoStep`` before :meth:`do_step` (which runs when it returns 1), or ``None``.
        The attributes follow the array again at the next :meth:`_fmi_pull`."""
        self._stepper = None
        if self._fmi_values is None or self._in_init:
            return None
        stepper = self.compiled_step()
        if stepper is None:
            return None
        if self._step_in is not None:
            stepper.step_in, stepper.h = self._step_in, self._step_on_grid
        self._stepper, self._stepper_seen = stepper, stepper.steps
        return stepper.step

    def _fmi_reader(self):
        """For the binary, after :meth:`_fmi_stepper`: the compiled stepper's ``read()``, which
        writes every output computed when read into the array (the binary calls it for a
        read of one, with every input in its range), or ``None`` (:meth:`on_read` in Python).
        The attributes of those outputs follow the array at the next :meth:`_fmi_pull` (the
        binary pulls after a compiled read)."""
        self._reader = None
        computed = {self._fmi_vr[n] for n in self.computed_on_read}
        if self._stepper is None or not computed or computed != {
                vr for vr, kind in enumerate(self._fmi_kinds) if kind == 4}:
            return None
        read = getattr(self._stepper, "read", None)
        if read is not None:
            self._reader, self._reads_seen = self._stepper, self._stepper.read_count
        return read

    def _fmi_pull(self) -> list:
        """The inputs from the binary's array into the attributes - and, after steps of the
        compiled stepper, the outputs and locals it wrote and the time; returns the inputs in
        the order of their declaration."""
        values = self._fmi_values
        runs = self._fmi_inputs
        if len(runs) == 1:                       # the usual layout: one slice
            got = values[runs[0][0]:runs[0][1]].tolist()
        else:
            got = [x for lo, hi, _ in runs for x in values[lo:hi].tolist()]
        self._fmi_set_inputs(self.__dict__, got)
        stepper = self._stepper
        if stepper is not None and stepper.steps != self._stepper_seen:
            for lo, hi, put in self._fmi_set_stepped:
                put(self.__dict__, values[lo:hi].tolist())
            self.time = on_grid(on_grid(stepper.t) + stepper.h)
            self._stepper_seen = stepper.steps
        if self._reader is not None and self._reader.read_count != self._reads_seen:
            for lo, hi, put in self._fmi_set_computed:
                put(self.__dict__, values[lo:hi].tolist())
            self._reads_seen = self._reader.read_count
        return got if self._fmi_inputs_in_order else list(self._read_inputs(self))

    def _fmi_publish(self, outputs) -> None:
        """After a step: its ``outputs`` (in the order of their declaration) and the locals
        into the binary's array."""
        if self._fmi_outputs_run is not None:
            lo, hi = self._fmi_outputs_run
            self._fmi_values[lo:hi] = array("d", outputs)
        else:
            self._fmi_push()

    def _fmi_push(self, everything: bool = False) -> None:
        """The attributes into the binary's array: the outputs and locals (after a step), or
        every Real."""
        values = self._fmi_values
        for lo, hi, read in (self._fmi_all if everything else self._fmi_changing):
            values[lo:hi] = array("d", read(self))


def choice(name: str, value: str, choices) -> str:
    """Check a string parameter against its allowed values; error names it."""
    if value not in choices:
        raise ParameterError(f"parameter {name} = {value!r}; expected one of "
                             f"{', '.join(choices)}")
    return value
