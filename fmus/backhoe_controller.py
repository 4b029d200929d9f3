"""Controller FMU: the rig's 1 kHz PLC (components.controllers).

Parameter ``law``: ``p``, ``vff-pi-hp`` or ``3smc``; ``scenario`` selects the gains the thesis
used (the PI gains +20 % in ``acceleration``, Chapter 8); their start values are the default
experiment's (VFF-PI-HP, progressive: :mod:`components.experiments`); the settings of
:data:`components.parameters.settings.CONTROL_SETTINGS` (sampling, sensor resolution, gain
factors, the readings of the 3SMC law) are parameters of the same names. The dipper tracks
``x_ref``; boom, extender and bucket are held at their strokes at initialisation.

Timing (a sampled-data controller): the PLC samples at every multiple of ``sample_time``.
``doStep(t, H)`` takes the samples that fall in ``[t, t + H)`` with the inputs as set for
``t``, and its outputs are the command of the last sample, to be held by the valves from then
on. A master that applies the command over the same step (as the PLC does) therefore steps
this FMU first and passes its outputs on within the step (Gauss-Seidel order).

Input ranges: strokes in [0, stroke] of their cylinder (up to 10 mm outside clamped: the
compliant end stops of a mechanics model), pressures from -1 bar (vacuum) to the 350 bar
ceiling of the drives.
"""

from __future__ import annotations

import math

from pythonfmu import Fmi2Causality as C
from pythonfmu import Fmi2Variability as V

from components.controllers import make_controller
from components.experiments import DEFAULT, DEFAULT_LAW, equilibrium
from components.parameters.hydraulics import drive_params
from components.parameters.names import CYLINDERS, LAW_NAMES, SCENARIO_NAMES
from components.parameters.settings import CONTROL_SETTINGS, control_from_settings

from .backhoe_fmu_base import BackhoeSlave, choice, on_grid

_STROKE = {d: drive_params(d).cylinder.stroke for d in CYLINDERS}
_P_RANGE = (-1e5, 350e5)
_TOL = 0.01


class Controller(BackhoeSlave):
    description = ("1 kHz PLC of the CASE 580 rig: P, VFF-PI-HP or 3SMC tracking of the dipper "
                   "with holding control of boom, extender and bucket (thesis Chapters 6-8)")

    output_dependencies = {"u_boom": (), "u_dipper": (), "u_extender": (), "u_bucket": ()}
    # the hold targets (and so every later command) come from the strokes at initialisation
    initial_dependencies = {n: ("x_boom", "x_dipper", "x_extender", "x_bucket")
                            for n in ("u_boom", "u_dipper", "u_extender", "u_bucket")}
    rollback_on_bad_output = False  # commands are saturated to +-100 %: finite by construction

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.law = DEFAULT_LAW
        self.scenario = DEFAULT.name
        eq = equilibrium()  # start values of the inputs: the default experiment's equilibrium
        self.x_ref = eq.strokes[1]
        self.v_ref = 0.0
        self.x_boom, self.x_dipper, self.x_extender, self.x_bucket = eq.strokes
        self.p_a = eq.p_a[1]
        self.p_b = eq.p_b[1]
        self.p_s = eq.p_s
        self.u_boom = self.u_dipper = self.u_extender = self.u_bucket = 0.0
        self.model = None
        self.add_string_parameter("law", "control law: " + ", ".join(LAW_NAMES))
        self.add_string_parameter("scenario", "gain set: " + ", ".join(SCENARIO_NAMES))
        self.add_settings(CONTROL_SETTINGS)
        self.add_real("x_ref", C.input, "m", "dipper reference stroke",
                      limits=(0.0, _STROKE["dipper"]), clamp=_TOL)
        self.add_real("v_ref", C.input, "m/s", "dipper reference velocity")
        self.add_real("x_boom", C.input, "m", "measured boom stroke (quantised inside)",
                      limits=(0.0, _STROKE["boom"]), clamp=_TOL)
        self.add_real("x_dipper", C.input, "m", "measured dipper stroke (quantised inside)",
                      limits=(0.0, _STROKE["dipper"]), clamp=_TOL)
        self.add_real("x_extender", C.input, "m", "measured extender stroke (quantised inside)",
                      limits=(0.0, _STROKE["extender"]), clamp=_TOL)
        self.add_real("x_bucket", C.input, "m", "measured bucket stroke (quantised inside)",
                      limits=(0.0, _STROKE["bucket"]), clamp=_TOL)
        self.add_real("p_a", C.input, "Pa", "dipper piston-side pressure", limits=_P_RANGE,
                      clamp=1e5, nominal=100e5)
        self.add_real("p_b", C.input, "Pa", "dipper rod-side pressure", limits=_P_RANGE,
                      clamp=1e5, nominal=100e5)
        self.add_real("p_s", C.input, "Pa", "supply pressure", limits=(0.0, _P_RANGE[1]),
                      clamp=1e5, nominal=200e5)
        for name, what in (("u_boom", "boom"), ("u_dipper", "dipper"),
                           ("u_extender", "extender"), ("u_bucket", "bucket")):
            self.add_real(name, C.output, "%", f"{what} valve command", variability=V.discrete,
                          limits=(-100.0, 100.0))

    def initialize(self) -> None:
        law = choice("law", self.law, LAW_NAMES)
        scenario = choice("scenario", self.scenario, SCENARIO_NAMES)
        params = control_from_settings(law, scenario, **self.settings(CONTROL_SETTINGS))
        x0 = [float(self.x_boom), float(self.x_dipper), float(self.x_extender),
              float(self.x_bucket)]
        self.model = make_controller(law, params, x_hold=x0)
        self.model.reset(x0)
        # the first sample: the first multiple of the sample time at or after the start
        self.model.state_record.next = math.ceil(self.time / params.sample_time - 1e-9)

    def step(self, t: float, h: float) -> None:
        # the samples in [t, t + h), the inputs checked finite by the base class
        m = self.model
        if m.kernel.control_until(m.constants, m.state_record, t + h, self.x_ref, self.v_ref,
                                  self.x_boom, self.x_dipper, self.x_extender, self.x_bucket,
                                  self.p_a, self.p_b):
            self.u_boom, self.u_dipper, self.u_extender, self.u_bucket = m.commands

    def compiled_step(self):
        """The samples of a step on the binary's array
        (:class:`components.kernels.control.ControllerStepper`; ``p_s`` does not enter a
        sample)."""
        where = self.stepper_indices(
            ("x_ref", "v_ref", "x_boom", "x_dipper", "x_extender", "x_bucket", "p_a", "p_b"),
            ("u_boom", "u_dipper", "u_extender", "u_bucket"))
        m = self.model
        return m.kernel.ControllerStepper(m.constants, m.state_record, self._fmi_values,
                                          *where, on_grid)

    def model_state(self):
        return None if self.model is None else (self.model.get_state(),
                                                self.model.state_record.next)

    def set_model_state(self, state) -> None:
        s, next_sample = state
        self.model.set_state(s)
        self.model.state_record.next = next_sample
