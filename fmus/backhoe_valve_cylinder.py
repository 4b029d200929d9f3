"""ValveCylinder FMU: one proportional valve + asymmetric cylinder drive (components.drive).

One FMU type for the four drives: the parameter ``drive`` (boom, dipper, extender, bucket)
selects the thesis parameter set (Tables 3.1-3.4, A.1, Appendix B); the settings of
:data:`components.parameters.settings.DRIVE_SETTINGS` (command delay, flow-gain, air-content
and leakage factors, oil bulk modulus) are parameters of the same names.

Step: ``doStep(t, H)`` advances the drive with the inputs held, in ``ceil(H / h_max)`` equal
internal sub-steps (default ``h_max`` = 0.25 ms: four per 1 ms step); any ``H > 0`` works.
Initialisation: the chamber pressures start at the null pressures that hold the input
``f_hold`` (the static cylinder force the mechanics needs at its initial posture) at the
initial supply pressure, with the spool settled at the initial command.

Input ranges: ``u`` in [-100, 100] % (up to 200 % is clamped: a command past saturation),
``p_s`` in [0, ceiling] (down to -1 bar clamped), ``x`` in [0, stroke of the selected drive]
(up to :data:`STROKE_TOLERANCE` outside clamped); further out, the step fails.
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C

from components.drive import ValveCylinder as Drive
from components.parameters.hydraulics import drive_params
from components.parameters.names import CYLINDERS
from components.parameters.settings import DRIVE_SETTINGS, drive_from_settings

from .backhoe_fmu_base import BackhoeSlave, choice

_PARAMS = {d: drive_params(d) for d in CYLINDERS}
#: declared range of the stroke input: 0 to the longest stroke of the four drives (the run-time
#: check uses the selected drive's own stroke)
_MAX_STROKE = max(p.cylinder.stroke for p in _PARAMS.values())
_P_MIN = min(p.p_floor for p in _PARAMS.values())
_P_MAX = max(p.p_ceiling for p in _PARAMS.values())
#: strokes up to this far past an end stop are clamped (the compliant end stops of the arm
#: model let a stroke pass them by a few millimetres under the largest forces)
STROKE_TOLERANCE = 0.01


class ValveCylinder(BackhoeSlave):
    description = ("Proportional valve (4WRKE/4WRTE/4WREE) and asymmetric cylinder of the "
                   "CASE 580 backhoe; parameter 'drive' selects boom, dipper, extender, bucket")

    output_dependencies = {"f": (), "f_mean": (), "p_a": (), "p_b": (), "q_s": (), "x_v": ()}
    initial_dependencies = {
        "f": ("f_hold", "p_s"), "f_mean": ("f_hold", "p_s"), "p_a": ("f_hold", "p_s"),
        "p_b": ("f_hold", "p_s"),
        "q_s": ("f_hold", "p_s", "u"), "x_v": ("u",),
    }
    rollback_on_bad_output = False  # the drive takes a step only when its new state is finite

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.drive = "dipper"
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
        self.add_settings(DRIVE_SETTINGS)
        self.add_real("h_max", C.parameter, "s", "longest internal sub-step",
                      limits=(1e-7, 1.0))
        self.add_real("u", C.input, "%", "valve command, +100 % = full P->A, B->T (extend)",
                      limits=(-100.0, 100.0), clamp=100.0)
        self.add_real("p_s", C.input, "Pa", "supply pressure at the valve P port",
                      limits=(0.0, _P_MAX), clamp=1e5, nominal=200e5)
        self.add_real("x", C.input, "m", "piston stroke from fully retracted (0 to the stroke "
                      "of the selected drive)", limits=(0.0, _MAX_STROKE),
                      clamp=STROKE_TOLERANCE)
        self.add_real("v", C.input, "m/s", "piston velocity, positive extending")
        self.add_real("f_hold", C.input, "N",
                      "force to hold at initialisation (static load of the mechanics)",
                      nominal=1e5)
        self.add_real("f", C.output, "N", "cylinder force on the mechanism, p_a*A_a - p_b*A_b",
                      nominal=1e5)
        self.add_real("f_mean", C.output, "N",
                      "mean cylinder force over the last step (impulse / step size)",
                      nominal=1e5)
        self.add_real("p_a", C.output, "Pa", "piston-side chamber pressure",
                      limits=(_P_MIN, _P_MAX), nominal=100e5)
        self.add_real("p_b", C.output, "Pa", "rod-side chamber pressure",
                      limits=(_P_MIN, _P_MAX), nominal=100e5)
        self.add_real("q_s", C.output, "m3/s", "mean flow drawn from supply over the step",
                      nominal=1e-3)
        self.add_real("x_v", C.output, "%", "spool position", limits=(-100.0, 100.0))

    def initialize(self) -> None:
        choice("drive", self.drive, CYLINDERS)
        params = drive_from_settings(self.drive, **self.settings(DRIVE_SETTINGS))
        self.set_input_range("x", 0.0, params.cylinder.stroke)
        self.check_inputs(self.time)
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
