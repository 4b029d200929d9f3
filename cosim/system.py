"""The backhoe system as plain data: FMU types, instances, parameters and connections.

``build.py`` writes it as the SSP file ``BackhoeSystem.ssp`` (``SystemStructure.ssd`` plus the
FMUs in ``resources/``); the co-simulation master reads that file back. The default parameter
values are those of one thesis run (progressive load, VFF-PI-HP); :func:`run_parameters` gives
the values of any scenario x controller.
"""

from __future__ import annotations

from dataclasses import dataclass

from components.parameters.hydraulics import DRIVE_NAMES

from .scenarios import SCENARIOS, get_scenario

FMU_TYPES: dict[str, str] = {
    "HydraulicPowerUnit": "backhoe_hydraulic_power_unit.py",
    "ValveCylinder": "backhoe_valve_cylinder.py",
    "BackhoeMechanics": "backhoe_mechanics.py",
    "Payload": "backhoe_payload.py",
    "Trajectory": "backhoe_trajectory.py",
    "Controller": "backhoe_controller.py",
}
"""FMU type (model identifier) -> wrapper script in ``fmus/`` (unique module names)."""


@dataclass(frozen=True)
class Instance:
    name: str
    fmu_type: str
    parameters: dict


@dataclass(frozen=True)
class Connection:
    start: str  # "instance.variable" (an output)
    end: str    # "instance.variable" (an input)

    @property
    def start_element(self) -> str:
        return self.start.split(".", 1)[0]

    @property
    def start_connector(self) -> str:
        return self.start.split(".", 1)[1]

    @property
    def end_element(self) -> str:
        return self.end.split(".", 1)[0]

    @property
    def end_connector(self) -> str:
        return self.end.split(".", 1)[1]


def run_parameters(scenario: str = "progressive", controller: str = "vff-pi-hp") -> dict:
    """Parameter values per instance for one scenario x controller run."""
    sc = get_scenario(scenario)
    from components.trajectory import Trajectory

    x0 = sc.initial_strokes(Trajectory(sc.profile).evaluate(0.0)[0])
    params: dict[str, dict] = {"hpu": {}}
    for d in DRIVE_NAMES:
        params[d] = {"drive": d}
    params["arm"] = {f"x0_{c}": x for c, x in zip(DRIVE_NAMES, x0, strict=True)}
    params["load"] = {"kind": sc.load}
    params["traj"] = {"profile": sc.profile}
    params["ctrl"] = {"law": controller, "scenario": sc.name}
    return params


def instances(scenario: str = "progressive", controller: str = "vff-pi-hp") -> list[Instance]:
    """The nine instances of the system with the parameters of one run."""
    p = run_parameters(scenario, controller)
    out = [Instance("hpu", "HydraulicPowerUnit", p["hpu"])]
    out += [Instance(d, "ValveCylinder", p[d]) for d in DRIVE_NAMES]
    out += [Instance("arm", "BackhoeMechanics", p["arm"]),
            Instance("load", "Payload", p["load"]),
            Instance("traj", "Trajectory", p["traj"]),
            Instance("ctrl", "Controller", p["ctrl"])]
    return out


def connections() -> list[Connection]:
    """Every connection of the system (output -> input)."""
    c: list[Connection] = []
    for d in DRIVE_NAMES:
        c += [
            Connection(f"ctrl.u_{d}", f"{d}.u"),
            Connection("hpu.p_s", f"{d}.p_s"),
            Connection(f"arm.x_{d}", f"{d}.x"),
            Connection(f"arm.v_{d}", f"{d}.v"),
            Connection(f"arm.f_hold_{d}", f"{d}.f_hold"),
            Connection(f"{d}.f_mean", f"arm.f_{d}"),
            Connection(f"{d}.q_s", f"hpu.q_{d}"),
            Connection(f"arm.x_{d}", f"ctrl.x_{d}"),
        ]
    c += [Connection(f"arm.{v}", f"load.{v}") for v in ("tool_x", "tool_y", "tool_vx", "tool_vy")]
    c += [Connection("load.f_mean_x", "arm.f_tool_x"),
          Connection("load.f_mean_y", "arm.f_tool_y"),
          Connection("traj.x_ref", "ctrl.x_ref"), Connection("traj.v_ref", "ctrl.v_ref"),
          Connection("dipper.p_a", "ctrl.p_a"), Connection("dipper.p_b", "ctrl.p_b"),
          Connection("hpu.p_s", "ctrl.p_s")]
    return c


__all__ = ["FMU_TYPES", "SCENARIOS", "Connection", "Instance", "connections", "instances",
           "run_parameters"]
