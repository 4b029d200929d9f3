"""HydraulicPowerUnit FMU: pressure-compensated variable pump and control volume.

Model and parameter reading: components.power_unit / PowerUnitParams (section 2.4, Table 3.5).
Inputs are the flows the four drives draw; ``p_cmd`` is tunable during the run. Step:
``ceil(H / h_max)`` internal sub-steps (default 0.25 ms). Initialisation: at ``p_cmd``,
delivering the initial load flow plus leakage (steady state).
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C
from pythonfmu import Fmi2Variability as V

from components.errors import ParameterError
from components.experiments import equilibrium
from components.parameters.hydraulics import PowerUnitParams
from components.parameters.settings import POWER_UNIT_SETTINGS, power_unit_from_settings
from components.power_unit import PowerUnit

from .backhoe_fmu_base import BackhoeSlave

_LOADS = ("q_boom", "q_dipper", "q_extender", "q_bucket")


class HydraulicPowerUnit(BackhoeSlave):
    description = ("Hydraulic power unit of the CASE 580 rig: variable pump with a pressure "
                   "compensator (PI) feeding a control volume (thesis section 2.4)")

    output_dependencies = {"p_s": (), "q_pump": (), "swash": ()}
    initial_dependencies = {"p_s": (), "q_pump": _LOADS, "swash": _LOADS}
    rollback_on_bad_output = False  # the unit takes a step only when its new state is finite

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = PowerUnitParams()
        self.h_max = 0.25e-3
        # start values: the flows the drives draw in the default experiment's equilibrium
        self.q_boom, self.q_dipper, self.q_extender, self.q_bucket = equilibrium().q_s
        self.p_s = d.p_cmd
        self.q_pump = 0.0
        self.swash = 0.0
        self.model: PowerUnit | None = None
        cmd = POWER_UNIT_SETTINGS["p_cmd"]
        self.p_cmd = cmd.default
        self.add_real("p_cmd", C.parameter, cmd.unit, cmd.description, variability=V.tunable,
                      limits=(cmd.low, cmd.high), nominal=200e5)
        self.add_settings({n: s for n, s in POWER_UNIT_SETTINGS.items() if n != "p_cmd"})
        self.add_real("h_max", C.parameter, "s", "longest internal sub-step",
                      limits=(1e-7, 1.0))
        for name, what in (("q_boom", "boom"), ("q_dipper", "dipper"),
                           ("q_extender", "extender"), ("q_bucket", "bucket")):
            self.add_real(name, C.input, "m3/s", f"flow drawn from supply by the {what} drive",
                          nominal=1e-3)
        self.add_real("p_s", C.output, "Pa", "supply pressure", limits=(0.0, d.p_ceiling),
                      nominal=200e5)
        self.add_real("q_pump", C.output, "m3/s", "mean pump flow over the step",
                      nominal=1e-3)
        self.add_real("swash", C.output, "1", "relative swash-plate angle, 0..1",
                      limits=(0.0, 1.0))

    def _params(self) -> PowerUnitParams:
        return power_unit_from_settings(**self.settings(POWER_UNIT_SETTINGS))

    def _q_load(self) -> float:
        return self.q_boom + self.q_dipper + self.q_extender + self.q_bucket

    def initialize(self) -> None:
        self.model = PowerUnit(self._params(), h_max=self.h_max)
        self.model.initialize(p_s=self.p_cmd, q_load=self._q_load())
        self._publish()

    def step(self, t: float, h: float) -> None:
        m = self.model
        if self.p_cmd != m.params.p_cmd:  # tunable set point
            try:
                m.params = m.params.replace(p_cmd=self.p_cmd)
            except ParameterError as exc:
                self.p_cmd = m.params.p_cmd
                raise ValueError(f"parameter p_cmd rejected: {exc}") from None
        m.step(self._q_load(), h)
        self._publish()
        if self._stepper is not None:     # the constants of a new set point
            self._stepper.c = m.constants

    def compiled_step(self):
        """The unit's step on the binary's array
        (:class:`components.kernels.hydraulics.PumpStepper`)."""
        where = self.stepper_indices(_LOADS, ("p_s", "q_pump", "swash"))
        m = self.model
        return m.kernel.PumpStepper(m.constants, m.state_record, self._fmi_values, *where,
                                    self._fmi_vr["p_cmd"])

    def _publish(self) -> None:
        m = self.model
        self.p_s, self.q_pump, self.swash = m.p_s, m.q_pump, m.swash

    def model_state(self):
        return None if self.model is None else (self.model.get_state(), self.model.params.p_cmd)

    def set_model_state(self, state) -> None:
        s, p_cmd = state
        self.model.params = self.model.params.replace(p_cmd=p_cmd)
        self.model.set_state(s)
