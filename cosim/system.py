"""The backhoe system as plain data: instances, parameters, connections and coupling order.

The build (:mod:`cosim.build`) writes it as the SSP file ``BackhoeSystem.ssp``: the default
``SystemStructure.ssd`` holds the parameters of one thesis run (progressive load, VFF-PI-HP),
and one variant ``<scenario>_<controller>.ssd`` per run of Table 8.1 (:func:`variant_name`),
so that any SSP tool can run every experiment. The co-simulation master reads the same file.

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

Measured (README): plain Jacobi coupling moves abrupt/P by 0.92 mm RMS against the reference,
the trajectory before the controller by 0.049 mm on abrupt/VFF-PI-HP (0.0025 mm in this order).
"""

from __future__ import annotations

from components.parameters.names import CYLINDERS, LAW_NAMES, SCENARIO_NAMES

from .scenarios import get_scenario
from .ssp import ConnectionSpec, InstanceSpec

SYSTEM_NAME = "BackhoeSystem"
DEFAULT_RUN = ("progressive", "vff-pi-hp")
COUPLING_ORDER = ("ctrl", "traj", *CYLINDERS, "hpu", "load", "arm")
STEP_SIZE = 1e-3
"""Communication step of the system (s): the PLC's sample time."""


def variant_name(scenario: str, controller: str) -> str:
    """Name of the SSD variant of one run, e.g. ``abrupt_vff-pi-hp``."""
    return f"{scenario}_{controller}"


def run_parameters(scenario: str = DEFAULT_RUN[0], controller: str = DEFAULT_RUN[1]) -> dict:
    """Parameter values per instance for one scenario x controller run."""
    sc = get_scenario(scenario)
    from components.trajectory import Trajectory

    x0 = sc.initial_strokes(Trajectory(sc.profile).evaluate(0.0)[0])
    params: dict[str, dict] = {"hpu": {}}
    for d in CYLINDERS:
        params[d] = {"drive": d}
    params["arm"] = {f"x0_{c}": x for c, x in zip(CYLINDERS, x0, strict=True)}
    params["load"] = {"kind": sc.load}
    params["traj"] = {"profile": sc.profile}
    params["ctrl"] = {"law": controller, "scenario": sc.name}
    return params


def instances(scenario: str = DEFAULT_RUN[0], controller: str = DEFAULT_RUN[1]
              ) -> list[InstanceSpec]:
    """The nine instances of the system with the parameters of one run."""
    p = run_parameters(scenario, controller)
    out = [InstanceSpec("hpu", "HydraulicPowerUnit", p["hpu"])]
    out += [InstanceSpec(d, "ValveCylinder", p[d]) for d in CYLINDERS]
    out += [InstanceSpec("arm", "BackhoeMechanics", p["arm"]),
            InstanceSpec("load", "Payload", p["load"]),
            InstanceSpec("traj", "Trajectory", p["traj"]),
            InstanceSpec("ctrl", "Controller", p["ctrl"])]
    return out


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


__all__ = ["COUPLING_ORDER", "DEFAULT_RUN", "STEP_SIZE", "SYSTEM_NAME", "connections",
           "instances", "run_parameters", "runs", "variant_name"]
