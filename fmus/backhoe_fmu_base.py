"""Common base of the project's pythonfmu slaves: units, true dependencies, checked stepping.

Every FMU type of ``fmus/`` subclasses :class:`BackhoeSlave`. The wrappers stay thin: they declare
variables (with unit and description) and call ``components/``. This base adds what pythonfmu 0.7
lacks or gets wrong:

- **Units.** pythonfmu's ``Real`` has no unit; :class:`UnitReal` writes ``unit="..."`` and
  :meth:`BackhoeSlave.to_xml` adds the matching ``<UnitDefinitions>`` (SI base-unit exponents).
- **ModelStructure.** pythonfmu lists the outputs without ``dependencies`` and writes no
  ``<InitialUnknowns>``, so fmpy's validation fails and importers must assume every output depends
  on every input. Each wrapper declares its true direct dependencies
  (:attr:`BackhoeSlave.output_dependencies`; an empty tuple means "depends on no input") and the
  unknowns of initialisation (:attr:`BackhoeSlave.initial_dependencies`), and :meth:`to_xml`
  writes them.
- **Errors.** :meth:`do_step` checks the step size and every real input for finiteness, calls the
  wrapper's :meth:`step`, and turns an :class:`InputRangeError` (or any ``ValueError``) into an
  error-level FMI log message naming the instance, the variable, the value and the time, and a
  failed step. pythonfmu 0.7 reports a failed ``do_step`` as ``fmi2Discard``; the FMU state is
  then unchanged, so the master may roll back or stop. Outputs are never NaN: a step that would
  produce a non-finite output fails instead and leaves the outputs as they were.
  Bad parameters fail :meth:`exit_initialization_mode` with a message naming them (pythonfmu
  reports an exception there as ``fmi2Fatal``).
- **FMU state.** ``canGetAndSetFMUstate`` is implemented: :meth:`_get_fmu_state` stores the
  variable values and the component's own state, :meth:`_set_fmu_state` restores both.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from components.errors import InputRangeError, ParameterError

#: SI base-unit exponents of every unit the FMUs use (kg, m, s), for <UnitDefinitions>.
UNITS: dict[str, dict[str, int]] = {
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m3/s": {"m": 3, "s": -1},
    "m3": {"m": 3},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m/s3": {"m": 1, "s": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "s": {"s": 1},
    "rad": {},
    "%": {},
    "1": {},
    "Hz": {"s": -1},
    "1/Pa": {"kg": -1, "m": 1, "s": 2},
    "1/(Pa.s)": {"kg": -1, "m": 1, "s": 1},
    "m3/(Pa.s)": {"kg": -1, "m": 4, "s": 1},
    "%/m": {"m": -1},
    "%/(m.s)": {"m": -1, "s": -1},
    "%.s/Pa": {"kg": -1, "m": 1, "s": 3},
    "%/(m/s)": {"m": -1, "s": 1},
}

_PERCENT_FACTOR = {"%": 0.01}


class UnitReal(Real):
    """A pythonfmu ``Real`` that also writes its unit."""

    def __init__(self, name: str, unit: str, **kwargs):
        if unit not in UNITS:
            raise ValueError(f"variable {name}: unit {unit!r} not in UNITS")
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        node = super().to_xml()
        real = node.find("Real")
        real.set("unit", self.unit)
        return node


class BackhoeSlave(Fmi2Slave):
    """Base of the project's FMU types (see the module docstring)."""

    author = "backhoe-cosim developers"
    license = "MIT"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, step_size=1e-3)

    #: output name -> names of the inputs it depends on directly (within a step)
    output_dependencies: ClassVar[dict[str, tuple[str, ...]]] = {}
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
        self._initialized = False
        self.time = 0.0

    # ------------------------------------------------------------------ declaration
    def add_real(self, name: str, causality: Fmi2Causality, unit: str, description: str,
                 variability: Fmi2Variability | None = None,
                 initial: Fmi2Initial | None = None) -> None:
        """Register the attribute ``name`` (already set in ``__init__``) as a Real variable."""
        if variability is None:
            variability = (Fmi2Variability.fixed if causality == Fmi2Causality.parameter
                           else Fmi2Variability.continuous)
        if causality == Fmi2Causality.output and initial is None:
            initial = Fmi2Initial.calculated
        self.register_variable(UnitReal(name, unit, causality=causality, variability=variability,
                                        description=description, initial=initial))
        if causality == Fmi2Causality.input:
            self._inputs.append(name)
        elif causality == Fmi2Causality.output:
            self._outputs.append(name)

    def register_variable(self, var, nested: bool = True) -> None:
        super().register_variable(var, nested)
        self._real_attrs = None     # rebuilt on the next get_real/set_real

    # pythonfmu's get_real/set_real test each variable's type through an ABC isinstance and
    # call it through two lambdas; our reals are plain attributes, so a table from value
    # reference to attribute name does the same in a third of the time. Anything else (an
    # unknown reference, a non-real variable) goes to pythonfmu's own checks and messages.
    def _real_tables(self) -> tuple[dict[int, str], dict[int, str]]:
        tables = self._real_attrs
        if tables is None:
            reals = {vr: v for vr, v in self.vars.items()
                     if isinstance(v, Real) and "." not in v.name}
            tables = ({vr: v.name for vr, v in reals.items()},
                      {vr: v.name for vr, v in reals.items() if v.setter is not None})
            self._real_attrs = tables
        return tables

    def get_real(self, vrs):
        table = self._real_tables()[0]
        try:
            return [float(getattr(self, table[vr])) for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        table = self._real_tables()[1]
        if all(vr in table for vr in vrs):
            for vr, value in zip(vrs, values, strict=True):
                setattr(self, table[vr], value)
        else:
            super().set_real(vrs, values)

    def add_string_parameter(self, name: str, description: str) -> None:
        """Register the string attribute ``name`` as a fixed parameter."""
        self.register_variable(String(name, causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.fixed,
                                      description=description))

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
                attrs = {k: str(e) for k, e in UNITS[u].items()}
                if u in _PERCENT_FACTOR:
                    attrs["factor"] = str(_PERCENT_FACTOR[u])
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
        self.time = float(start_time)

    def exit_initialization_mode(self) -> None:
        """Build the component from the parameters and start it from the initial inputs."""
        try:
            self.check_inputs(self.time)
            self.initialize()
        except (ParameterError, InputRangeError, ValueError, TypeError) as exc:
            self.log(f"{self.instance_name}: initialisation failed: {exc}", Fmi2Status.error)
            raise
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            t, h = float(current_time), float(step_size)
            if not (math.isfinite(h) and h > 0.0):
                raise InputRangeError(f"step size must be > 0 s, got {step_size!r}")
            self.check_inputs(t)
            rollback = self.rollback_on_bad_output
            if rollback:
                saved = self.model_state()
                outputs = [getattr(self, n) for n in self._outputs]
            self.step(t, h)
            bad = [n for n in self._outputs if not math.isfinite(getattr(self, n))]
            if bad:
                if rollback:
                    self.set_model_state(saved)
                    for n, value in zip(self._outputs, outputs, strict=True):
                        setattr(self, n, value)
                raise InputRangeError(
                    "non-finite output(s) " + ", ".join(bad) + "; step rejected")
        except (InputRangeError, ParameterError, ValueError, ArithmeticError) as exc:
            self.log(f"{self.instance_name} at t = {current_time:.6g} s: {exc}",
                     Fmi2Status.error)
            return False
        self.time = t + h
        return True

    def check_inputs(self, t: float) -> None:
        """Raise :class:`InputRangeError` naming the first non-finite real input."""
        isfinite = math.isfinite
        for name in self._inputs:
            value = getattr(self, name)
            if not isfinite(value):
                raise InputRangeError(f"input {name} = {value!r} is not finite")

    # ------------------------------------------------------------------ to implement
    def initialize(self) -> None:
        """Build the component from the parameters and initial inputs (raise on bad ones)."""

    def step(self, t: float, h: float) -> None:
        """Advance the component from ``t`` by ``h`` and update the outputs."""
        raise NotImplementedError

    def model_state(self) -> Any:
        """The component's own state as plain data (for FMU get/set state)."""
        return None

    def set_model_state(self, state: Any) -> None:
        """Restore :meth:`model_state`."""

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"vars": {v.name: v.getter() for v in self.vars.values()},
                "model": self.model_state(), "time": self.time,
                "initialized": self._initialized}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        for v in self.vars.values():
            if v.name in state["vars"] and v.setter is not None:
                v.setter(state["vars"][v.name])
        self.time = state["time"]
        self._initialized = state["initialized"]
        if state["model"] is not None:
            self.set_model_state(state["model"])


def choice(name: str, value: str, choices) -> str:
    """Check a string parameter against its allowed values; error names it."""
    if value not in choices:
        raise ParameterError(f"parameter {name} = {value!r}; expected one of "
                             f"{', '.join(choices)}")
    return value


