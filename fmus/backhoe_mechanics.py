"""BackhoeMechanics FMU: the 4-DOF CASE 580 arm in cylinder space (components.mechanics).

Parameters: the initial strokes ``x0_*`` (start values, like those of the inputs: the
default experiment's equilibrium, :func:`components.experiments.equilibrium`), the sub-step and
the settings of
:data:`components.parameters.settings.ARM_SETTINGS` (friction ``b_/fc_/fs_/c1_<cylinder>`` of
eq. 7.39 and link masses ``mass_<cylinder>``, Tables C.4-C.7).

Inputs: the four cylinder forces and the external force on the tool point. Outputs: strokes and
stroke velocities, joint coordinates, tool point position and velocity, and ``f_hold_*``: the
cylinder forces that would hold the arm at rest at its present posture under the present tool
force (:func:`components.mechanics.holding_forces`). The drives read ``f_hold_*`` in
initialisation to start at the pressures that hold the static load, so the system starts
without a jolt. ``f_hold_*`` depend directly on the tool force and are computed when read;
with a tool force a step would refuse (non-finite, beyond :data:`MAX_FORCE`) they keep their
last values (the next step reports the input).

Strokes: the end stops are compliant (``EndStopParams``), so a stroke may pass a stop by a few
millimetres under large forces; the declared range of ``x_*`` is the valid range of the model,
the stops widened by ``EndStopParams.margin``.

Force inputs beyond :data:`MAX_FORCE` fail the step (a plausibility bound, declared as
``min``/``max``).

Step: ``ceil(H / max_substep)`` ROS2 sub-steps (default one per 1 ms), forces held: any
``H > 0``, at a cost proportional to ``H``.
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C

from components.experiments import equilibrium
from components.mechanics import Arm
from components.parameters.mechanics import ArmParams, IntegrationParams
from components.parameters.settings import ARM_SETTINGS, arm_from_settings

from .backhoe_fmu_base import BackhoeSlave

_VALID = ArmParams().valid_range
#: plausibility bound of the force inputs (N): 30 times the largest hydraulic force of the rig
#: (boom piston at 250 bar, 3.2e5 N); a larger force is an error upstream (units, a blow-up)
MAX_FORCE = 1e7
_STATE_OUT = ("x_boom", "x_dipper", "x_extender", "x_bucket",
              "v_boom", "v_dipper", "v_extender", "v_bucket",
              "theta1", "theta2", "d3", "theta4", "tool_x", "tool_y", "tool_vx", "tool_vy")
_HOLD = ("f_hold_boom", "f_hold_dipper", "f_hold_extender", "f_hold_bucket")
_TOOL_F = ("f_tool_x", "f_tool_y")


class BackhoeMechanics(BackhoeSlave):
    description = ("4-DOF multibody model of the CASE 580 backhoe arm (boom, dipper, extender, "
                   "bucket) driven by four cylinder forces, in cylinder space (eq. 2.35)")

    output_dependencies = {**{n: () for n in _STATE_OUT}, **{n: _TOOL_F for n in _HOLD}}
    computed_on_read = _HOLD
    initial_dependencies = {**{n: () for n in _STATE_OUT}, **{n: _TOOL_F for n in _HOLD}}
    rollback_on_bad_output = False  # the arm takes a step only when its new state is finite

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        eq = equilibrium()  # start values: the default experiment's equilibrium
        self.x0_boom, self.x0_dipper, self.x0_extender, self.x0_bucket = eq.strokes
        self.max_substep = IntegrationParams().max_substep
        self.f_boom, self.f_dipper, self.f_extender, self.f_bucket = eq.holding_forces
        self.f_tool_x, self.f_tool_y = eq.tool_force
        self.x_boom, self.x_dipper, self.x_extender, self.x_bucket = eq.strokes
        self.v_boom = self.v_dipper = self.v_extender = self.v_bucket = 0.0
        self.theta1 = self.theta2 = self.d3 = self.theta4 = 0.0
        self.tool_x = self.tool_y = self.tool_vx = self.tool_vy = 0.0
        self.f_hold_boom = self.f_hold_dipper = self.f_hold_extender = self.f_hold_bucket = 0.0
        self.model: Arm | None = None

        (b, d, e, k) = _VALID
        self.add_real("x0_boom", C.parameter, "m", "initial stroke of the boom cylinder",
                      limits=b)
        self.add_real("x0_dipper", C.parameter, "m", "initial stroke of the dipper cylinder",
                      limits=d)
        self.add_real("x0_extender", C.parameter, "m",
                      "initial stroke of the extender cylinder", limits=e)
        self.add_real("x0_bucket", C.parameter, "m", "initial stroke of the bucket cylinder",
                      limits=k)
        self.add_real("max_substep", C.parameter, "s", "longest internal sub-step",
                      limits=(1e-6, 0.01))
        self.add_settings(ARM_SETTINGS)
        for name, what in (("f_boom", "boom"), ("f_dipper", "dipper"),
                           ("f_extender", "extender"), ("f_bucket", "bucket")):
            self.add_real(name, C.input, "N", f"{what} cylinder force on the mechanism, "
                          "positive extending", limits=(-MAX_FORCE, MAX_FORCE), nominal=1e5)
        self.add_real("f_tool_x", C.input, "N", "external force on the tool point, x (base frame)",
                      limits=(-MAX_FORCE, MAX_FORCE), nominal=1e3)
        self.add_real("f_tool_y", C.input, "N", "external force on the tool point, y (base frame)",
                      limits=(-MAX_FORCE, MAX_FORCE), nominal=1e3)
        self.add_real("x_boom", C.output, "m", "boom stroke from fully retracted", limits=b)
        self.add_real("x_dipper", C.output, "m", "dipper stroke from fully retracted", limits=d)
        self.add_real("x_extender", C.output, "m", "extender stroke from fully retracted",
                      limits=e)
        self.add_real("x_bucket", C.output, "m", "bucket stroke from fully retracted", limits=k)
        self.add_real("v_boom", C.output, "m/s", "boom stroke velocity")
        self.add_real("v_dipper", C.output, "m/s", "dipper stroke velocity")
        self.add_real("v_extender", C.output, "m/s", "extender stroke velocity")
        self.add_real("v_bucket", C.output, "m/s", "bucket stroke velocity")
        self.add_real("theta1", C.output, "rad", "boom joint angle (Table 2.1)")
        self.add_real("theta2", C.output, "rad", "dipper joint angle (Table 2.1)")
        self.add_real("d3", C.output, "m", "extender prismatic joint (Table 2.1)")
        self.add_real("theta4", C.output, "rad", "bucket joint angle (Table 2.1)")
        self.add_real("tool_x", C.output, "m", "tool point x in the base frame")
        self.add_real("tool_y", C.output, "m", "tool point y in the base frame")
        self.add_real("tool_vx", C.output, "m/s", "tool point velocity x")
        self.add_real("tool_vy", C.output, "m/s", "tool point velocity y")
        for name, what in (("f_hold_boom", "boom"), ("f_hold_dipper", "dipper"),
                           ("f_hold_extender", "extender"), ("f_hold_bucket", "bucket")):
            self.add_real(name, C.output, "N", f"{what} cylinder force that holds the arm at "
                          "rest here (static load)", nominal=1e5)
        self._hold_vrs = frozenset(v.value_reference for v in self.vars.values()
                                   if v.name in self.computed_on_read)

    def initialize(self) -> None:
        params = arm_from_settings(self.max_substep, **self.settings(ARM_SETTINGS))
        x0 = (self.x0_boom, self.x0_dipper, self.x0_extender, self.x0_bucket)
        self.model = Arm(params, x0=x0)
        self._publish()
        self._publish_hold()

    def step(self, t: float, h: float) -> None:
        f = (float(self.f_boom), float(self.f_dipper), float(self.f_extender),
             float(self.f_bucket))
        ft = (float(self.f_tool_x), float(self.f_tool_y))
        self.model.step_unchecked(f, ft, h)
        self._publish()

    def compiled_step(self):
        """The arm's step on the binary's array
        (:class:`components.kernels.mechanics.ArmStepper`), and its read of ``f_hold_*``
        (computed when read)."""
        where = self.stepper_indices(("f_boom", "f_dipper", "f_extender", "f_bucket", *_TOOL_F),
                                     _STATE_OUT)
        _, reads = self.stepper_indices((), _HOLD)
        m = self.model
        return m.kernel.ArmStepper(m.constants, m.work, self._fmi_values, *where, reads,
                                   m.params.integration.max_substep)

    def _publish(self) -> None:
        (self.x_boom, self.x_dipper, self.x_extender, self.x_bucket,
         self.v_boom, self.v_dipper, self.v_extender, self.v_bucket,
         self.theta1, self.theta2, self.d3, self.theta4,
         self.tool_x, self.tool_y, self.tool_vx, self.tool_vy) = self.model.outputs()

    def _publish_hold(self) -> None:
        if not self.usable(*_TOOL_F):
            return  # keep the last values; doStep rejects the input
        ft = (float(self.f_tool_x), float(self.f_tool_y))
        (self.f_hold_boom, self.f_hold_dipper, self.f_hold_extender,
         self.f_hold_bucket) = self.model.holding_forces(ft)

    def on_read(self, vrs) -> None:
        # f_hold depends directly on the tool force input: computed when it is read
        if not self._hold_vrs.isdisjoint(vrs):
            self._publish_hold()

    def model_state(self):
        return None if self.model is None else self.model.get_state()

    def set_model_state(self, state) -> None:
        self.model.set_state(state)
