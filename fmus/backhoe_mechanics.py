"""BackhoeMechanics FMU: the 4-DOF CASE 580 arm in cylinder space (components.mechanics).

Inputs: the four cylinder forces and the external force on the tool point. Outputs: strokes and
stroke velocities, joint coordinates, tool point position and velocity, and ``f_hold_*``: the
cylinder forces that would hold the arm at rest at its present posture under the present tool
force (``G(x) - J_t(x)^T f_tool``). The drives read ``f_hold_*`` in initialisation to start at
the pressures that hold the static load, so the system starts without a jolt.

Step: ``ceil(H / max_substep)`` ROS2 sub-steps (default one per 1 ms), forces held.
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C

from components.errors import InputRangeError
from components.mechanics import Arm
from components.mechanics.dynamics import terms
from components.parameters.mechanics import ArmParams, IntegrationParams

try:
    from .backhoe_fmu_base import BackhoeSlave
except ImportError:
    from backhoe_fmu_base import BackhoeSlave

CYL = ("boom", "dipper", "extender", "bucket")
_FORCES = tuple(f"f_{c}" for c in CYL)
_TOOL_F = ("f_tool_x", "f_tool_y")
_STATE_OUT = (tuple(f"x_{c}" for c in CYL) + tuple(f"v_{c}" for c in CYL)
              + ("theta1", "theta2", "d3", "theta4", "tool_x", "tool_y", "tool_vx", "tool_vy"))
_HOLD = tuple(f"f_hold_{c}" for c in CYL)


class BackhoeMechanics(BackhoeSlave):
    description = ("4-DOF multibody model of the CASE 580 backhoe arm (boom, dipper, extender, "
                   "bucket) driven by four cylinder forces, in cylinder space (eq. 2.35)")

    output_dependencies = {**{n: () for n in _STATE_OUT}, **{n: _TOOL_F for n in _HOLD}}
    initial_dependencies = {**{n: () for n in _STATE_OUT}, **{n: _TOOL_F for n in _HOLD}}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        x0 = Arm.DEFAULT_X0
        for c, x in zip(CYL, x0, strict=True):
            setattr(self, f"x0_{c}", float(x))
        self.max_substep = IntegrationParams().max_substep
        for n in _FORCES + _TOOL_F + _STATE_OUT + _HOLD:
            setattr(self, n, 0.0)
        self.model: Arm | None = None
        for c in CYL:
            self.add_real(f"x0_{c}", C.parameter, "m", f"initial stroke of the {c} cylinder")
        self.add_real("max_substep", C.parameter, "s", "longest internal sub-step")
        for c in CYL:
            self.add_real(f"f_{c}", C.input, "N", f"{c} cylinder force on the mechanism, "
                          "positive extending")
        self.add_real("f_tool_x", C.input, "N", "external force on the tool point, x (base frame)")
        self.add_real("f_tool_y", C.input, "N", "external force on the tool point, y (base frame)")
        for c in CYL:
            self.add_real(f"x_{c}", C.output, "m", f"{c} stroke from fully retracted")
        for c in CYL:
            self.add_real(f"v_{c}", C.output, "m/s", f"{c} stroke velocity")
        self.add_real("theta1", C.output, "rad", "boom joint angle (Table 2.1)")
        self.add_real("theta2", C.output, "rad", "dipper joint angle (Table 2.1)")
        self.add_real("d3", C.output, "m", "extender prismatic joint (Table 2.1)")
        self.add_real("theta4", C.output, "rad", "bucket joint angle (Table 2.1)")
        self.add_real("tool_x", C.output, "m", "tool point x in the base frame")
        self.add_real("tool_y", C.output, "m", "tool point y in the base frame")
        self.add_real("tool_vx", C.output, "m/s", "tool point velocity x")
        self.add_real("tool_vy", C.output, "m/s", "tool point velocity y")
        for c in CYL:
            self.add_real(f"f_hold_{c}", C.output, "N",
                          f"{c} cylinder force that holds the arm at rest here (static load)")
        self._hold_vrs = {v.value_reference for v in self.vars.values() if v.name in _HOLD}

    def initialize(self) -> None:
        params = ArmParams().replace(integration=IntegrationParams(max_substep=self.max_substep))
        x0 = [getattr(self, f"x0_{c}") for c in CYL]
        self.model = Arm(params, x0=x0)
        self._publish()

    def step(self, t: float, h: float) -> None:
        f = tuple(float(getattr(self, n)) for n in _FORCES)
        ft = (float(self.f_tool_x), float(self.f_tool_y))
        if not h <= 1.0:
            raise InputRangeError(f"step size {h} s is longer than the 1 s the arm accepts")
        self.model.step_unchecked(f, ft, h)
        self._publish()

    def _publish(self) -> None:
        m = self.model
        for name, value in zip(_STATE_OUT, m.outputs(), strict=True):
            setattr(self, name, value)

    def _publish_hold(self) -> None:
        _, _, g, jt = terms(self.model._am.dm, *self.model.get_state()[:4], 0.0, 0.0, 0.0, 0.0)
        fx, fy = float(self.f_tool_x), float(self.f_tool_y)
        for i, name in enumerate(_HOLD):
            setattr(self, name, g[i] - (jt[i][0] * fx + jt[i][1] * fy))

    def get_real(self, vrs):
        # f_hold depends directly on the tool force input: computed when it is read
        if self.model is not None and not self._hold_vrs.isdisjoint(vrs):
            self._publish_hold()
        return super().get_real(vrs)

    def model_state(self):
        return None if self.model is None else self.model.get_state()

    def set_model_state(self, state) -> None:
        self.model.set_state(state)
