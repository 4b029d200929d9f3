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
from components.parameters.hydraulics import PowerUnitParams
from components.power_unit import PowerUnit

try:
    from .backhoe_fmu_base import BackhoeSlave
except ImportError:
    from backhoe_fmu_base import BackhoeSlave

_LOADS = ("q_boom", "q_dipper", "q_extender", "q_bucket")
_PARAMS = ("v_control", "c_leak", "k_p", "k_i", "f_swash", "zeta_swash", "displacement",
           "speed", "p_relief")


class HydraulicPowerUnit(BackhoeSlave):
    description = ("Hydraulic power unit of the CASE 580 rig: variable pump with a pressure "
                   "compensator (PI) feeding a control volume (thesis section 2.4)")

    output_dependencies = {"p_s": (), "q_pump": (), "swash": ()}
    initial_dependencies = {"p_s": (), "q_pump": _LOADS, "swash": _LOADS}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = PowerUnitParams()
        self.p_cmd = d.p_cmd
        for name in _PARAMS:
            setattr(self, name, getattr(d, name))
        self.h_max = 0.25e-3
        for name in _LOADS:
            setattr(self, name, 0.0)
        self.p_s = d.p_cmd
        self.q_pump = 0.0
        self.swash = 0.0
        self.model: PowerUnit | None = None
        self.add_real("p_cmd", C.parameter, "Pa", "pressure command of the compensator (eq. 2.49)",
                      variability=V.tunable)
        units = {"v_control": "m3", "c_leak": "m3/(Pa.s)", "k_p": "1/Pa", "k_i": "1/(Pa.s)",
                 "f_swash": "Hz", "zeta_swash": "1", "displacement": "m3", "speed": "1",
                 "p_relief": "Pa"}
        docs = {
            "v_control": "control volume between pump and valves (Table 3.5)",
            "c_leak": "leakage coefficient of the control volume (reading of Table 3.5)",
            "k_p": "proportional gain of the pressure compensator (eq. 2.49 reading)",
            "k_i": "integral gain of the pressure compensator (stroking-piston integration)",
            "f_swash": "swash-plate eigenfrequency (eq. 2.50, reading of Table 3.5)",
            "zeta_swash": "swash-plate damping ratio (eq. 2.50, reading of Table 3.5)",
            "displacement": "pump displacement per revolution (eq. 2.47), m3/rev",
            "speed": "motor speed in rev/min (eq. 2.47)",
            "p_relief": "main relief valve cracking pressure",
        }
        for name in _PARAMS:
            self.add_real(name, C.parameter, units[name], docs[name])
        self.add_real("h_max", C.parameter, "s", "longest internal sub-step")
        for name in _LOADS:
            self.add_real(name, C.input, "m3/s", f"flow drawn from supply by the {name[2:]} drive")
        self.add_real("p_s", C.output, "Pa", "supply pressure")
        self.add_real("q_pump", C.output, "m3/s", "mean pump flow over the step")
        self.add_real("swash", C.output, "1", "relative swash-plate angle, 0..1")

    def _params(self) -> PowerUnitParams:
        return PowerUnitParams().replace(p_cmd=self.p_cmd,
                                         **{n: getattr(self, n) for n in _PARAMS})

    def _q_load(self) -> float:
        return sum(getattr(self, n) for n in _LOADS)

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

    def _publish(self) -> None:
        m = self.model
        self.p_s, self.q_pump, self.swash = m.p_s, m.q_pump, m.swash

    def model_state(self):
        return None if self.model is None else (self.model.get_state(), self.model.params.p_cmd)

    def set_model_state(self, state) -> None:
        s, p_cmd = state
        self.model.params = self.model.params.replace(p_cmd=p_cmd)
        self.model.set_state(s)
