"""Drive FMUs: one proportional valve + asymmetric cylinder drive each (components.drive).

One wrapper, four FMU types (:data:`fmus.DRIVE_TYPES`): ``BoomDrive``, ``DipperDrive``,
``ExtenderDrive`` and ``BucketDrive`` are :class:`ValveCylinder` with the thesis parameter set
of their drive fixed (Tables 3.1-3.4, A.1, Appendix B), so the drive is part of the FMU and no
host can run one drive's valve and cylinder in another's place. The settings of
:data:`components.parameters.settings.DRIVE_SETTINGS` (command delay, flow-gain, air-content
and leakage factors, oil bulk modulus) are parameters of the same names.

Step: ``doStep(t, H)`` advances the drive with the inputs held, in ``ceil(H / h_max)`` equal
internal sub-steps (default ``h_max`` = 0.25 ms: four per 1 ms step); any ``H > 0`` works.
Initialisation: the chamber pressures start at the null pressures that hold the input
``f_hold`` (the static cylinder force the mechanics needs at its initial posture) at the
initial supply pressure, with the spool settled at the initial command. The start values of
the inputs are the default experiment's equilibrium (:func:`components.experiments.equilibrium`).

Input ranges: ``u`` in [-100, 100] % (up to 200 % is clamped: a command past saturation),
``p_s`` in [0, ceiling] (down to -1 bar clamped), ``x`` in [0, stroke of the drive] (up to
:data:`STROKE_TOLERANCE` outside clamped); further out, the step fails.
"""

from __future__ import annotations

from typing import ClassVar

from pythonfmu import Fmi2Causality as C

from components.drive import ValveCylinder as Drive
from components.experiments import equilibrium
from components.parameters.hydraulics import drive_params
from components.parameters.names import CYLINDERS
from components.parameters.settings import DRIVE_SETTINGS, drive_from_settings

from .backhoe_fmu_base import BackhoeSlave, on_grid

#: strokes up to this far past an end stop are clamped (the compliant end stops of the arm
#: model let a stroke pass them by a few millimetres under the largest forces)
STROKE_TOLERANCE = 0.01


class ValveCylinder(BackhoeSlave):
    """The common wrapper of the drive FMUs; a subclass fixes :attr:`drive`."""

    #: the thesis drive of this FMU type: boom, dipper, extender or bucket
    drive: ClassVar[str] = ""

    output_dependencies = {"f": (), "f_mean": (), "p_a": (), "p_b": (), "q_s": (), "x_v": ()}
    initial_dependencies = {
        "f": ("f_hold", "p_s"), "f_mean": ("f_hold", "p_s"), "p_a": ("f_hold", "p_s"),
        "p_b": ("f_hold", "p_s"),
        "q_s": ("f_hold", "p_s", "u"), "x_v": ("u",),
    }
    rollback_on_bad_output = False  # the drive takes a step only when its new state is finite

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        p = drive_params(cls.drive)
        cyl = p.cylinder
        cls.description = (
            f"{cls.drive.capitalize()} drive of the CASE 580 backhoe: {p.valve.name} "
            f"proportional valve and asymmetric cylinder {cyl.piston_diameter * 1e3:.0f}/"
            f"{cyl.rod_diameter * 1e3:.0f} mm, stroke {cyl.stroke:g} m (thesis Tables 3.1-3.4, "
            "A.1, Appendix B)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        params = drive_params(self.drive)
        eq, i = equilibrium(), CYLINDERS.index(self.drive)
        self.h_max = 0.25e-3
        self.u = 0.0
        self.p_s = eq.p_s
        self.x = eq.strokes[i]
        self.v = 0.0
        self.f_hold = eq.holding_forces[i]
        self.f = 0.0
        self.f_mean = 0.0
        self.p_a = 0.0
        self.p_b = 0.0
        self.q_s = 0.0
        self.x_v = 0.0
        self.model: Drive | None = None
        self.add_settings(DRIVE_SETTINGS)
        self.add_real("h_max", C.parameter, "s", "longest internal sub-step",
                      limits=(1e-7, 1.0))
        self.add_real("u", C.input, "%", "valve command, +100 % = full P->A, B->T (extend)",
                      limits=(-100.0, 100.0), clamp=100.0)
        self.add_real("p_s", C.input, "Pa", "supply pressure at the valve P port",
                      limits=(0.0, params.p_ceiling), clamp=1e5, nominal=200e5)
        self.add_real("x", C.input, "m", "piston stroke from fully retracted",
                      limits=(0.0, params.cylinder.stroke), clamp=STROKE_TOLERANCE)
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
                      limits=(params.p_floor, params.p_ceiling), nominal=100e5)
        self.add_real("p_b", C.output, "Pa", "rod-side chamber pressure",
                      limits=(params.p_floor, params.p_ceiling), nominal=100e5)
        self.add_real("q_s", C.output, "m3/s", "mean flow drawn from supply over the step",
                      nominal=1e-3)
        self.add_real("x_v", C.output, "%", "spool position", limits=(-100.0, 100.0))

    def initialize(self) -> None:
        params = drive_from_settings(self.drive, **self.settings(DRIVE_SETTINGS))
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

    def compiled_step(self):
        """The drive's step on the binary's array
        (:class:`components.kernels.hydraulics.DriveStepper`): the inputs ``u, p_s, x, v``
        (``f_hold`` does not enter a step), the six outputs."""
        where = self.stepper_indices(("u", "p_s", "x", "v"),
                                     ("f", "f_mean", "p_a", "p_b", "q_s", "x_v"))
        m = self.model
        return m.kernel.DriveStepper(m.constants, m.state_record, self._fmi_values, *where,
                                     on_grid)

    def model_state(self):
        return None if self.model is None else self.model.get_state()

    def set_model_state(self, state) -> None:
        self.model.set_state(state)


class BoomDrive(ValveCylinder):
    drive = "boom"


class DipperDrive(ValveCylinder):
    drive = "dipper"


class ExtenderDrive(ValveCylinder):
    drive = "extender"


class BucketDrive(ValveCylinder):
    drive = "bucket"
