"""The thesis experiments as data: three scenarios (Chapter 5) x three controllers (Chapters 6-8).

A :class:`Scenario` names the dipper trajectory profile, the external load, the run length and the
posture of the cylinders that hold still. :func:`controller_for` builds the controller with the
gains the thesis used in that scenario (the PI gains +20 % in the large-acceleration runs,
Chapter 8).
"""

from __future__ import annotations

from dataclasses import dataclass

from components.controllers import make_controller
from components.errors import ParameterError
from components.parameters.control import law_params
from components.parameters.names import LAW_NAMES

CONTROLLERS = LAW_NAMES
"""Controller laws in the order of Table 8.1."""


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
        """Initial strokes (boom, dipper, extender, bucket) in m."""
        return (self.hold[0], x_dipper, self.hold[1], self.hold[2])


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


def get_scenario(name: str) -> Scenario:
    """The scenario ``name``; a clear error lists the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError(
            f"unknown scenario {name!r}; expected one of {', '.join(SCENARIOS)}") from None


def controller_params(scenario: str, law: str):
    """Controller parameters the thesis used for ``law`` in ``scenario``."""
    return law_params(law, scenario)


def controller_for(scenario: str, law: str, x_hold=None):
    """A fresh controller for ``law`` with the gains of ``scenario``."""
    return make_controller(law, controller_params(scenario, law), x_hold=x_hold)
