"""The backhoe system as plain data: instances, parameters, connections and coupling order.

The build (:mod:`cosim.core.build`) writes it as the SSP file ``BackhoeSystem.ssp``:
``SystemStructure.ssd`` holds every run of Table 8.1 as a parameter set named after its variant
(:func:`parameter_sets`, :func:`variant_name`), the default run (:data:`DEFAULT_RUN`: progressive
load, VFF-PI-HP) first; one variant ``<scenario>_<controller>.ssd`` per run holds its own set, so
that any SSP tool can run every experiment. The FMUs' start values are the default run, so a
tool that applies no parameter runs it too. The co-simulation master reads the same file.

Coupling order (:data:`COUPLING_ORDER`, written into the SSD as an annotation): the order that
reproduces the sampled-data loop of the monolithic reference with Gauss-Seidel coupling at the
1 ms controller step:

1. the controller: it samples at ``t`` (reference, strokes and pressures as they were at
   ``t``) and its command acts over ``[t, t + h]``, as on the PLC;
2. the trajectory, after the controller, so that the controller read the reference for ``t``;
3. the four drives (command, supply pressure and piston motion at ``t``);
4. the power unit (the drives' mean supply flow over the step);
5. the load (tool motion at ``t``);
6. the arm, last: it integrates the drives' and the load's *mean* forces over the step, i.e.
   the impulse the oil and the load delivered.

Measured (docs/results.md, "Coupling"): plain Jacobi coupling moves abrupt/P by 0.92 mm RMS
against the reference, the trajectory before the controller by 0.049 mm on abrupt/VFF-PI-HP
(0.0025 mm in this order).
"""

from __future__ import annotations

from dataclasses import dataclass

from components.errors import ParameterError
from components.experiments import DEFAULT_LAW, DEFAULT_SCENARIO, get_scenario
from components.parameters.names import CYLINDERS, LAW_NAMES, SCENARIO_NAMES
from components.parameters.settings import (
    ARM_SETTINGS,
    CONTROL_SETTINGS,
    DRIVE_SETTINGS,
    LOAD_SETTINGS,
    POWER_UNIT_SETTINGS,
    Setting,
    arm_from_settings,
    check_settings,
    control_from_settings,
    drive_from_settings,
    load_params_from_settings,
    power_unit_from_settings,
)
from fmus import DRIVE_TYPES

from .ssp import ConnectionSpec, InstanceSpec

SYSTEM_NAME = "BackhoeSystem"
DEFAULT_RUN = (DEFAULT_SCENARIO, DEFAULT_LAW)
"""The run of ``SystemStructure.ssd``, whose parameters are also the FMUs' start values."""
COUPLING_ORDER = ("ctrl", "traj", *CYLINDERS, "hpu", "load", "arm")
STEP_SIZE = 1e-3
"""Communication step of the system (s): the PLC's sample time."""


def variant_name(scenario: str, controller: str) -> str:
    """Name of the SSD variant of one run, e.g. ``abrupt_vff-pi-hp``."""
    return f"{scenario}_{controller}"


FMU_TYPES = {"arm": "BackhoeMechanics", "load": "Payload", "traj": "Trajectory",
             "hpu": "HydraulicPowerUnit", **DRIVE_TYPES, "ctrl": "Controller"}
"""The instances of the system and the FMU type (model identifier) of each."""
INSTANCES = tuple(FMU_TYPES)
"""The instances of the system, in the order of the system file: one in which a host that
initialises in a single pass, and cuts the system's loops before the first instance of each
(the FMU container does), leaves only inputs at their zero values that are zero in the
equilibrium anyway or that the initialisation does not use (the commands, the drives' supply
flows, the forces on the arm; all but the chain's weight on the tool, ``docs/fmus-in-other-
tools.md``)."""
GROUPS = {"drives": CYLINDERS}
"""Names that stand for several instances in settings (``drives.k_a_scale=0.77``)."""
PHYSICS = (*CYLINDERS, "hpu", "load", "arm")
"""The continuous instances: those that may step faster than the 1 kHz controller."""
STEP_GROUPS = {**GROUPS, "physics": PHYSICS}
"""Names that stand for several instances in ``--step`` (``physics=0.00025``)."""
RUN_PARAMETERS = {"load": ("kind",), "traj": ("profile",), "ctrl": ("law", "scenario")}
"""Parameters that the run itself sets (scenario, controller): not settings."""
SETTINGS: dict[str, dict[str, Setting]] = {
    "hpu": POWER_UNIT_SETTINGS, **{d: DRIVE_SETTINGS for d in CYLINDERS},
    "arm": ARM_SETTINGS, "load": LOAD_SETTINGS, "traj": {}, "ctrl": CONTROL_SETTINGS,
}
"""The settings of every instance: the parameters a run may change on both engines (the FMUs
declare them under the same names; the reference builds its components from them). The arm's
initial strokes ``x0_<cylinder>`` may be changed too (the posture)."""
POSTURE = tuple(f"x0_{c}" for c in CYLINDERS)
RECORDED = {
    **{c: ["q_s"] for c in CYLINDERS},
    "traj": ["x_ref", "v_ref", "a_ref"],
    "arm": [f"x_{c}" for c in CYLINDERS] + [f"v_{c}" for c in CYLINDERS]
    + ["tool_x", "tool_y"],
    "dipper": ["p_a", "p_b", "f", "x_v", "q_s"],
    "hpu": ["p_s", "swash"],
    "ctrl": [f"u_{c}" for c in CYLINDERS],
    "load": ["f_x", "f_y"],
}
"""The outputs a run records (``{instance: [names]}``): the columns of its results."""


def expand_groups(overrides: dict | None) -> dict[str, dict]:
    """``{instance or group: {name: value}}`` with groups (:data:`GROUPS`) spread over their
    instances; a value given for an instance wins over its group's."""
    out: dict[str, dict] = {}
    for key, values in (overrides or {}).items():
        if key in GROUPS:
            for inst in GROUPS[key]:
                out.setdefault(inst, {})
                for name, value in values.items():
                    out[inst].setdefault(name, value)
        else:
            out.setdefault(key, {}).update(values)
    return out


def check_overrides(overrides: dict | None, scenario: str, controller: str,
                    engine: str = "cosim") -> dict[str, dict]:
    """Settings ``{instance: {name: value}}`` checked for one run on ``engine``.

    Names and values are checked against :data:`SETTINGS` and by building the components'
    parameter sets with them, so that a bad name or value fails before anything runs, with an
    error naming the instance, the setting and the value (:class:`ParameterError`). On the
    ``cosim`` engine, an instance's other FMU parameters (e.g. ``h_max``) are allowed too and
    checked against the FMU when the run starts; the reference has only the settings.
    """
    out = expand_groups(overrides)
    sc = get_scenario(scenario)
    for inst, values in out.items():
        if inst not in SETTINGS:
            raise ParameterError(f"no instance {inst!r} in the system; instances: "
                                 f"{', '.join(INSTANCES)} (group: {', '.join(GROUPS)})")
        if not isinstance(values, dict):
            raise ParameterError(f"{inst}: settings must be name = value pairs, got "
                                 f"{values!r}")
        fixed = sorted(set(values) & set(RUN_PARAMETERS.get(inst, ())))
        if fixed:
            raise ParameterError(f"{inst}.{fixed[0]} is set by the run (scenario "
                                 f"{scenario!r}, controller {controller!r}); choose the run "
                                 "instead")
        table = SETTINGS[inst]
        known = set(table) | (set(POSTURE) if inst == "arm" else set())
        extra = sorted(set(values) - known)
        if extra and engine != "cosim":
            raise ParameterError(
                f"{inst}: {', '.join(map(repr, extra))} not a setting of the {engine} engine; "
                f"settings: {', '.join(sorted(known)) or 'none'}")
        mine = {k: v for k, v in values.items() if k in table}
        check_settings(table, mine, inst)
        builder_args(inst, mine, sc.load, controller, sc.name)
        if inst == "arm":
            from .ssp import VariableSpec, check_value

            for name in set(values) & set(POSTURE):
                i = POSTURE.index(name)
                lo, hi = _valid_strokes()[i]
                why = check_value("arm", VariableSpec(name, 0, "Real", "parameter", "fixed",
                                                      "m", None, lo, hi), values[name])
                if why is not None:
                    raise ParameterError(why)
    return out


def _valid_strokes():
    from components.parameters.mechanics import ArmParams

    return ArmParams().valid_range


def builder_args(inst: str, settings: dict, load: str, controller: str, scenario: str):
    """The component parameter set of ``inst`` built from its settings (the one route from
    settings to parameters, shared by :func:`check_overrides` and the reference)."""
    if inst == "hpu":
        return power_unit_from_settings(**settings)
    if inst in CYLINDERS:
        return drive_from_settings(inst, **settings)
    if inst == "arm":
        return arm_from_settings(**settings)
    if inst == "load":
        return load_params_from_settings(load, **settings)
    if inst == "ctrl":
        return control_from_settings(controller, scenario, **settings)
    return None


def run_parameters(scenario: str = DEFAULT_RUN[0], controller: str = DEFAULT_RUN[1],
                   overrides: dict | None = None) -> dict:
    """Parameter values per instance for one scenario x controller run, with ``overrides``
    (``{instance or group: {name: value}}``, :func:`expand_groups`) on top."""
    sc = get_scenario(scenario)
    params: dict[str, dict] = {inst: {} for inst in INSTANCES}
    params["arm"] = {f"x0_{c}": x for c, x in zip(CYLINDERS, sc.posture, strict=True)}
    params["load"] = {"kind": sc.load}
    params["traj"] = {"profile": sc.profile}
    params["ctrl"] = {"law": controller, "scenario": sc.name}
    for inst, values in expand_groups(overrides).items():
        params.setdefault(inst, {}).update(values)
    return params


def instances() -> list[InstanceSpec]:
    """The nine instances of the system and their FMU types."""
    return [InstanceSpec(name, fmu_type) for name, fmu_type in FMU_TYPES.items()]


def parameter_sets(runs_: list[tuple[str, str]], overrides: dict | None = None
                   ) -> dict[str, dict[str, dict]]:
    """The SSP parameter sets of ``runs_``: ``{variant name: {instance: {name: value}}}``, each
    set complete (every parameter its run sets, :func:`run_parameters`, with ``overrides``) and
    named after its run on every instance, so that a host that applies sets by name applies a
    whole run with one name."""
    return {variant_name(s, c): run_parameters(s, c, overrides) for s, c in runs_}


@dataclass(frozen=True)
class Bond:
    """A power bond between two instances: one side's effort output with the flow it is given,
    the other side's effort input with its flow (or position) output.

    Over a step of length ``h`` the first side exchanges ``W_a = E_a F_a h`` with ``E_a`` its
    effort output over the step (``effort_mean``: the mean, else the trapezoid of its values at
    the step's start and end) and ``F_a`` its flow input, held; the second side
    ``W_b = E_b F_b h`` with ``E_b`` its effort input, held, and ``F_b h`` its flow over the
    step (``position``: the change of its position output, else its mean flow output times
    ``h``). With step-sampled coupling the two differ; ``W_b - W_a`` summed over the run is the
    energy the coupling creates (:class:`cosim.core.engine.CouplingEnergy`).
    """

    effort_out: str
    flow_in: str
    effort_in: str
    flow_out: str
    effort_mean: bool
    position: bool


BONDS: dict[str, Bond] = {
    **{f"{d}.mechanical": Bond(f"{d}.f_mean", f"{d}.v", f"arm.f_{d}", f"arm.x_{d}", True, True)
       for d in CYLINDERS},
    **{f"{d}.hydraulic": Bond("hpu.p_s", f"hpu.q_{d}", f"{d}.p_s", f"{d}.q_s", False, False)
       for d in CYLINDERS},
    "load.x": Bond("load.f_mean_x", "load.tool_vx", "arm.f_tool_x", "arm.tool_x", True, True),
    "load.y": Bond("load.f_mean_y", "load.tool_vy", "arm.f_tool_y", "arm.tool_y", True, True),
}
"""The power bonds of the system: each drive with the arm (its mean force, the stroke velocity
and stroke) and with the power unit (the supply pressure, the drive's mean supply flow), and
the load with the arm in x and y (its mean force, the tool velocity and position)."""


def connections() -> list[ConnectionSpec]:
    """Every connection of the system (output -> input)."""
    c = ConnectionSpec.of
    out: list[ConnectionSpec] = []
    for d in CYLINDERS:
        out += [
            c(f"ctrl.u_{d}", f"{d}.u"),
            c("hpu.p_s", f"{d}.p_s"),
            c(f"arm.x_{d}", f"{d}.x"),
            c(f"arm.v_{d}", f"{d}.v"),
            c(f"arm.f_hold_{d}", f"{d}.f_hold"),
            c(f"{d}.f_mean", f"arm.f_{d}"),
            c(f"{d}.q_s", f"hpu.q_{d}"),
            c(f"arm.x_{d}", f"ctrl.x_{d}"),
        ]
    out += [c(f"arm.{v}", f"load.{v}") for v in ("tool_x", "tool_y", "tool_vx", "tool_vy")]
    out += [c("load.f_mean_x", "arm.f_tool_x"), c("load.f_mean_y", "arm.f_tool_y"),
            c("traj.x_ref", "ctrl.x_ref"), c("traj.v_ref", "ctrl.v_ref"),
            c("dipper.p_a", "ctrl.p_a"), c("dipper.p_b", "ctrl.p_b"),
            c("hpu.p_s", "ctrl.p_s")]
    return out


def runs() -> list[tuple[str, str]]:
    """Every scenario x controller of Table 8.1, in its order."""
    return [(s, c) for s in SCENARIO_NAMES for c in LAW_NAMES]


__all__ = ["BONDS", "COUPLING_ORDER", "DEFAULT_RUN", "FMU_TYPES", "GROUPS", "INSTANCES",
           "PHYSICS", "POSTURE", "RECORDED", "SETTINGS", "STEP_GROUPS", "STEP_SIZE",
           "SYSTEM_NAME", "Bond", "builder_args", "check_overrides", "connections",
           "expand_groups", "instances", "parameter_sets", "run_parameters", "runs",
           "variant_name"]
