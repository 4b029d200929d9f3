"""ValveCylinder FMU: one proportional valve + asymmetric cylinder drive (components.drive).

One FMU type for the four drives: the parameter ``drive`` (boom, dipper, extender, bucket)
selects the thesis parameter set (Tables 3.1-3.4, A.1, Appendix B).

Step: ``doStep(t, H)`` advances the drive with the inputs held, in ``ceil(H / h_max)`` equal
internal sub-steps (default ``h_max`` = 0.25 ms: four per 1 ms step); any ``H > 0`` works.
Initialisation: the chamber pressures start at the null pressures that hold the input
``f_hold`` (the static cylinder force the mechanics needs at its initial posture) at the
initial supply pressure, with the spool settled at the initial command.
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C

from components.drive import ValveCylinder as Drive
from components.parameters.hydraulics import DRIVE_NAMES, drive_params

try:
    from .backhoe_fmu_base import BackhoeSlave, choice
except ImportError:  # inside the FMU the wrappers are top-level modules
    from backhoe_fmu_base import BackhoeSlave, choice


class ValveCylinder(BackhoeSlave):
    description = ("Proportional valve (4WRKE/4WRTE/4WREE) and asymmetric cylinder of the "
                   "CASE 580 backhoe; parameter 'drive' selects boom, dipper, extender, bucket")

    output_dependencies = {"f": (), "f_mean": (), "p_a": (), "p_b": (), "q_s": (), "x_v": ()}
    initial_dependencies = {
        "f": ("f_hold", "p_s"), "f_mean": ("f_hold", "p_s"), "p_a": ("f_hold", "p_s"),
        "p_b": ("f_hold", "p_s"),
        "q_s": ("f_hold", "p_s", "u"), "x_v": ("u",),
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.drive = "dipper"
        self.command_delay = 0.0
        self.h_max = 0.25e-3
        self.u = 0.0
        self.p_s = 200e5
        self.x = 0.3
        self.v = 0.0
        self.f_hold = 0.0
        self.f = 0.0
        self.f_mean = 0.0
        self.p_a = 0.0
        self.p_b = 0.0
        self.q_s = 0.0
        self.x_v = 0.0
        self.model: Drive | None = None
        self.add_string_parameter("drive", "thesis drive: boom, dipper, extender or bucket")
        self.add_real("command_delay", C.parameter, "s",
                      "extra command delay (section 3.2 verification: 34-40 ms; 0 in control)")
        self.add_real("h_max", C.parameter, "s", "longest internal sub-step")
        self.add_real("u", C.input, "%", "valve command, +100 % = full P->A, B->T (extend)")
        self.add_real("p_s", C.input, "Pa", "supply pressure at the valve P port")
        self.add_real("x", C.input, "m", "piston stroke from fully retracted")
        self.add_real("v", C.input, "m/s", "piston velocity, positive extending")
        self.add_real("f_hold", C.input, "N",
                      "force to hold at initialisation (static load of the mechanics)")
        self.add_real("f", C.output, "N", "cylinder force on the mechanism, p_a*A_a - p_b*A_b")
        self.add_real("f_mean", C.output, "N",
                      "mean cylinder force over the last step (impulse / step size)")
        self.add_real("p_a", C.output, "Pa", "piston-side chamber pressure")
        self.add_real("p_b", C.output, "Pa", "rod-side chamber pressure")
        self.add_real("q_s", C.output, "m3/s", "mean flow drawn from supply over the step")
        self.add_real("x_v", C.output, "%", "spool position")

    def initialize(self) -> None:
        choice("drive", self.drive, DRIVE_NAMES)
        params = drive_params(self.drive, command_delay=self.command_delay)
        self.model = Drive(params, h_max=self.h_max)
        self.model.initialize(p_s=self.p_s, x=self.x, force=self.f_hold, u=self.u, t=self.time)
        self._publish()

    def step(self, t: float, h: float) -> None:
        self.model.step(self.u, self.p_s, self.x, self.v, h, t)
        self._publish()

    def _publish(self) -> None:
        m = self.model
        self.f, self.f_mean = m.force, m.force_mean
        self.p_a, self.p_b, self.q_s, self.x_v = m.p_a, m.p_b, m.q_s, m.x_v

    def model_state(self):
        return None if self.model is None else self.model.get_state()

    def set_model_state(self, state) -> None:
        self.model.set_state(state)
