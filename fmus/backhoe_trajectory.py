"""Trajectory FMU: the dipper reference of Chapter 5 (components.trajectory).

Parameter ``profile``: ``acceleration`` (Figure 5.2, 12 s), ``progressive`` or ``abrupt``
(Figure 5.3, 20 s); its start value is the default experiment's (progressive). No inputs;
after ``doStep(t, H)`` the outputs are the reference at ``t + H`` (after initialisation: at the
start time), so a controller sampling at ``t`` reads the value for ``t``.
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C

from components.experiments import DEFAULT
from components.parameters.control import PROFILE_DESIGNS
from components.trajectory import Trajectory as Profile

from .backhoe_fmu_base import BackhoeSlave, choice, on_grid


class Trajectory(BackhoeSlave):
    description = ("Dipper reference trajectory of the CASE 580 experiments: 8-stage quintic "
                   "polynomial profiles (thesis Chapter 5)")

    output_dependencies = {"x_ref": (), "v_ref": (), "a_ref": (), "j_ref": ()}
    rollback_on_bad_output = False  # closed-form polynomials of the time: finite by construction

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.profile = DEFAULT.profile
        self.x_ref = DEFAULT.posture[1]
        self.v_ref = 0.0
        self.a_ref = 0.0
        self.j_ref = 0.0
        self.model: Profile | None = None
        self.add_string_parameter("profile", "acceleration, progressive or abrupt")
        self.add_real("x_ref", C.output, "m", "dipper reference stroke")
        self.add_real("v_ref", C.output, "m/s", "dipper reference velocity")
        self.add_real("a_ref", C.output, "m/s2", "dipper reference acceleration")
        self.add_real("j_ref", C.output, "m/s3", "dipper reference jerk")

    def initialize(self) -> None:
        choice("profile", self.profile, tuple(PROFILE_DESIGNS))
        self.model = Profile(self.profile)
        self._publish(self.time)

    def step(self, t: float, h: float) -> None:
        self._publish(t + h)

    def compiled_step(self):
        """The profile at the end of each step on the binary's array
        (:class:`components.kernels.control.ProfileStepper`)."""
        _, outputs = self.stepper_indices((), ("x_ref", "v_ref", "a_ref", "j_ref"))
        return self.model.kernel.ProfileStepper(self.model.table, self._fmi_values, outputs,
                                                on_grid)

    def _publish(self, t: float) -> None:
        self.x_ref, self.v_ref, self.a_ref, self.j_ref = self.model.evaluate(t)
