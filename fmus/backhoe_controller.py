"""Controller FMU: the rig's 1 kHz PLC (components.controllers).

Parameter ``law``: ``p``, ``vff-pi-hp`` or ``3smc``; ``scenario`` selects the gains the thesis
used (the PI gains +20 % in ``acceleration``, Chapter 8). The dipper tracks ``x_ref``; boom,
extender and bucket are held at their strokes at initialisation.

Timing (a sampled-data controller): the PLC samples at every multiple of ``sample_time``.
``doStep(t, H)`` takes the samples that fall in ``[t, t + H)`` with the inputs as set for
``t``, and its outputs are the command of the last sample, to be held by the valves from then
on. A master that applies the command over the same step (as the PLC does) therefore steps
this FMU first and passes its outputs on within the step (Gauss-Seidel order).
"""

from __future__ import annotations

import math

from pythonfmu import Fmi2Causality as C
from pythonfmu import Fmi2Variability as V

from components.controllers import LAWS
from components.parameters.control import CommonControlParams

try:
    from .backhoe_fmu_base import BackhoeSlave, choice
except ImportError:
    from backhoe_fmu_base import BackhoeSlave, choice

CYL = ("boom", "dipper", "extender", "bucket")
SCENARIOS = ("acceleration", "progressive", "abrupt")
_OUT = tuple(f"u_{c}" for c in CYL)


class Controller(BackhoeSlave):
    description = ("1 kHz PLC of the CASE 580 rig: P, VFF-PI-HP or 3SMC tracking of the dipper "
                   "with holding control of boom, extender and bucket (thesis Chapters 6-8)")

    output_dependencies = {n: () for n in _OUT}
    # the hold targets (and so every later command) come from the strokes at initialisation
    initial_dependencies = {n: tuple(f"x_{c}" for c in CYL) for n in _OUT}
    rollback_on_bad_output = False  # commands are saturated to +-100 %: finite by construction

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.law = "vff-pi-hp"
        self.scenario = "progressive"
        self.sample_time = CommonControlParams().sample_time
        self.x_ref = 0.5
        self.v_ref = 0.0
        for c in CYL:
            setattr(self, f"x_{c}", 0.0)
        self.p_a = 0.0
        self.p_b = 0.0
        self.p_s = 200e5
        for n in _OUT:
            setattr(self, n, 0.0)
        self.model = None
        self._next = 0
        self.add_string_parameter("law", "control law: p, vff-pi-hp or 3smc")
        self.add_string_parameter("scenario", "gain set: acceleration, progressive or abrupt")
        self.add_real("sample_time", C.parameter, "s", "PLC sample time")
        self.add_real("x_ref", C.input, "m", "dipper reference stroke")
        self.add_real("v_ref", C.input, "m/s", "dipper reference velocity")
        for c in CYL:
            self.add_real(f"x_{c}", C.input, "m", f"measured {c} stroke (quantised inside)")
        self.add_real("p_a", C.input, "Pa", "dipper piston-side pressure")
        self.add_real("p_b", C.input, "Pa", "dipper rod-side pressure")
        self.add_real("p_s", C.input, "Pa", "supply pressure")
        for c in CYL:
            self.add_real(f"u_{c}", C.output, "%", f"{c} valve command",
                          variability=V.discrete)

    def initialize(self) -> None:
        # the scenario module lives in cosim/, which the FMU does not carry: build the gains here
        from components.controllers import make_controller
        from components.parameters.control import PParams, SmcParams, VffPiHpParams

        law = choice("law", self.law, LAWS)
        choice("scenario", self.scenario, SCENARIOS)
        if law == "p":
            params = PParams(sample_time=self.sample_time)
        elif law == "vff-pi-hp":
            params = VffPiHpParams.for_scenario(self.scenario, sample_time=self.sample_time)
        else:
            params = SmcParams(sample_time=self.sample_time)
        x0 = [float(getattr(self, f"x_{c}")) for c in CYL]
        self.model = make_controller(law, params, x_hold=x0)
        self.model.reset(x0)
        self._next = math.ceil(self.time / self.sample_time - 1e-9)

    def step(self, t: float, h: float) -> None:
        ts = self.sample_time
        end = t + h
        xs = [self.x_boom, self.x_dipper, self.x_extender, self.x_bucket]
        u = None
        while self._next * ts < end - 1e-9 * ts:
            # inputs checked finite by the base class
            u = self.model.step_unchecked(self.x_ref, self.v_ref, xs, self.p_a, self.p_b)
            self._next += 1
        if u is not None:
            self.u_boom, self.u_dipper, self.u_extender, self.u_bucket = (float(a) for a in u)

    def model_state(self):
        return None if self.model is None else (self.model.get_state(), self._next)

    def set_model_state(self, state) -> None:
        s, self._next = state
        self.model.set_state(s)
