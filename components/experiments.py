"""The thesis experiments as data: three scenarios (Chapter 5) run with three controllers (Chapters
6-8), and the one that is the system's default.

A :class:`Scenario` names the dipper trajectory profile, the external load, the run length and the
posture of the cylinders that hold still. The posture, the load and the profile of the default
scenario are also the start values of the FMUs (``fmus/``), so that a host that applies none of
the system file's parameters still runs a real experiment: :data:`DEFAULT_SCENARIO` with
:data:`DEFAULT_LAW` (``docs/fmus-in-other-tools.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

from .errors import ParameterError
from .parameters.names import CYLINDERS, LAW_NAMES, SCENARIO_NAMES
from .trajectory import Trajectory


@dataclass(frozen=True)
class Scenario:
    """One experiment of Chapter 5/8.

    Attributes
    ----------
    name : scenario key (acceleration, progressive, abrupt)
    profile : trajectory profile of :class:`components.trajectory.Trajectory`
    load : external load at the tool point (none, chain, pallet)
    duration : simulated time (s)
    hold : strokes (m) of boom, extender and bucket, held by the controller; the dipper starts
        at the trajectory's first point
    title : human-readable description
    """

    name: str
    profile: str
    load: str
    duration: float
    hold: tuple[float, float, float]
    title: str

    def initial_strokes(self, x_dipper: float) -> tuple[float, float, float, float]:
        """Initial strokes (boom, dipper, extender, bucket) in m, the dipper at ``x_dipper``."""
        return (self.hold[0], x_dipper, self.hold[1], self.hold[2])

    @property
    def posture(self) -> tuple[float, float, float, float]:
        """The initial strokes of the run (m): the held cylinders and the dipper at the first
        point of its trajectory."""
        return self.initial_strokes(Trajectory(self.profile).evaluate(0.0)[0])


# Posture: boom raised (stroke 0.1 m; extending the boom cylinder lowers the boom), extender
# retracted to 20 mm off its end stop (so the held cylinder does not chatter on the stop),
# bucket at 0.3 m. The dipper then sweeps the tool point from 0.12 m above the ground
# (y = -0.88 m, ground 1 m below the boom pivot, PalletParams.ground_y) at x_dipper = 0.5 m to
# 3.2 m above it at 0.05 m: the chain is lifted progressively and the pallet leaves the ground
# when the tool passes 2 m above it (x_dipper about 0.19 m), as in section 5.1.
_HOLD = (0.1, 0.02, 0.3)

SCENARIOS: dict[str, Scenario] = {
    "acceleration": Scenario("acceleration", "acceleration", "none", 12.0, _HOLD,
                             "Large acceleration of heavy duty (section 5.1.1, Figure 5.2)"),
    "progressive": Scenario("progressive", "progressive", "chain", 20.0, _HOLD,
                            "Progressive load: a chain lifted from the ground (section 5.1.2)"),
    "abrupt": Scenario("abrupt", "abrupt", "pallet", 20.0, _HOLD,
                       "Abrupt disturbance: a 250 kg pallet lifted at once (section 5.1.3)"),
}
"""The three thesis scenarios, in the order of Table 8.1 (:data:`SCENARIO_NAMES`)."""
assert tuple(SCENARIOS) == SCENARIO_NAMES

DEFAULT_SCENARIO = "progressive"
"""The scenario of the system's default: the progressive load, the chain."""
DEFAULT_LAW = "vff-pi-hp"
"""The controller of the system's default: the thesis' best, VFF-PI-HP."""
assert DEFAULT_LAW in LAW_NAMES


def get_scenario(name: str) -> Scenario:
    """The scenario ``name``; a clear error lists the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError(
            f"unknown scenario {name!r}; expected one of {', '.join(SCENARIOS)}") from None


DEFAULT = SCENARIOS[DEFAULT_SCENARIO]
"""The default scenario (:data:`DEFAULT_SCENARIO`)."""


@dataclass(frozen=True)
class Equilibrium:
    """The static equilibrium a scenario starts from, with the thesis parameters.

    The arm at rest in the scenario's posture, the load hanging from the tool point as it does
    there, each drive's chamber pressures holding the force that keeps the arm at rest, the spools
    closed, the power unit at its set pressure. These are the values that a master propagating
    initial values in FMI Initialization Mode arrives at (``docs/architecture.md``), and the start
    values of the FMUs' inputs, so that a host that propagates nothing around the system's loops
    (the FMU container) starts from them too.

    Attributes (SI units; per drive in the order of :data:`CYLINDERS`)
    ----------
    strokes : cylinder strokes (m)
    tool : tool point x, y in the base frame (m)
    tool_force : load force on the tool point, x, y (N)
    holding_forces : cylinder forces that hold the arm at rest (N)
    p_s : supply pressure (Pa)
    p_a, p_b : piston- and rod-side chamber pressures of each drive (Pa)
    q_s : flow each drive draws from the supply (m^3/s)
    """

    strokes: tuple[float, float, float, float]
    tool: tuple[float, float]
    tool_force: tuple[float, float]
    holding_forces: tuple[float, float, float, float]
    p_s: float
    p_a: tuple[float, float, float, float]
    p_b: tuple[float, float, float, float]
    q_s: tuple[float, float, float, float]


@cache
def equilibrium(scenario: str = DEFAULT_SCENARIO) -> Equilibrium:
    """The :class:`Equilibrium` of ``scenario`` with the components' default parameters."""
    from .drive import ValveCylinder
    from .loads import make_load
    from .mechanics import Arm
    from .parameters.hydraulics import PowerUnitParams, drive_params
    from .parameters.settings import load_params_from_settings

    sc = get_scenario(scenario)
    arm = Arm(x0=sc.posture)
    tool_x, tool_y = arm.outputs()[12:14]
    load = make_load(sc.load, load_params_from_settings(sc.load))
    force = tuple(float(f) for f in load.force(tool_x, tool_y, 0.0, 0.0))
    hold = tuple(float(f) for f in arm.holding_forces(force))
    p_s = PowerUnitParams().p_cmd
    drives = []
    for name, x, f in zip(CYLINDERS, sc.posture, hold, strict=True):
        d = ValveCylinder(drive_params(name))
        d.initialize(p_s=p_s, x=x, force=f)
        drives.append((d.p_a, d.p_b, d.q_s))
    p_a, p_b, q_s = (tuple(float(v) for v in col) for col in zip(*drives, strict=True))
    return Equilibrium(sc.posture, (float(tool_x), float(tool_y)), force, hold, p_s, p_a, p_b,
                       q_s)


__all__ = ["DEFAULT", "DEFAULT_LAW", "DEFAULT_SCENARIO", "SCENARIOS", "Equilibrium", "Scenario",
           "equilibrium", "get_scenario"]
