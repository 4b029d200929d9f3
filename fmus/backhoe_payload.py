"""Payload FMU: the external load on the tool point (components.loads).

Parameter ``kind``: ``none``, ``chain`` (progressive load, section 5.1.2) or ``pallet`` (abrupt
disturbance, section 5.1.3); its start value is the load of the default experiment
(:data:`components.experiments.DEFAULT`: the chain); ``chain_density`` and ``pallet_mass`` set
their masses. The force depends directly on the tool position (chain) and on the tool position
and velocity (pallet leash), so it is computed whenever it is read; the pallet's own dynamics
advance in ``doStep`` with the tool moving at its input velocity over the step.
``f_mean_*`` is the mean force over the last step (the impulse the mechanism receives over the
step, divided by the step): the quantity a master should hold on the mechanics' input.
"""

from __future__ import annotations

from pythonfmu import Fmi2Causality as C

from components.experiments import DEFAULT, equilibrium
from components.loads import LOAD_KINDS, make_load
from components.parameters.settings import LOAD_SETTINGS, load_params_from_settings

from .backhoe_fmu_base import BackhoeSlave, choice


class Payload(BackhoeSlave):
    description = ("External load on the backhoe tool point: none, a heavy chain lifted "
                   "progressively, or a 250 kg pallet on a leash (thesis section 5.1)")

    computed_on_read = ("f_x", "f_y")
    output_dependencies = {"f_x": (), "f_y": ("tool_y", "tool_vy"), "f_mean_x": (),
                           "f_mean_y": ()}
    initial_dependencies = {"f_x": (), "f_y": ("tool_y", "tool_vy"), "f_mean_x": (),
                            "f_mean_y": ("tool_y", "tool_vy")}
    rollback_on_bad_output = False  # the loads take a step only when their new state is finite

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.kind = DEFAULT.load
        # start values: the tool point at rest in the default experiment's posture
        self.tool_x, self.tool_y = equilibrium().tool
        self.tool_vx = self.tool_vy = 0.0
        self.f_x = 0.0
        self.f_y = 0.0
        self.f_mean_x = 0.0
        self.f_mean_y = 0.0
        self.model = None
        self.add_string_parameter("kind", "load: " + ", ".join(LOAD_KINDS))
        self.add_settings(LOAD_SETTINGS)
        self.add_real("tool_x", C.input, "m", "tool point x in the base frame")
        self.add_real("tool_y", C.input, "m", "tool point y in the base frame")
        self.add_real("tool_vx", C.input, "m/s", "tool point velocity x")
        self.add_real("tool_vy", C.input, "m/s", "tool point velocity y")
        self.add_real("f_x", C.output, "N", "load force on the tool point, x (base frame)")
        self.add_real("f_y", C.output, "N", "load force on the tool point, y (base frame)")
        self.add_real("f_mean_x", C.output, "N",
                      "mean load force over the last step, x (impulse / step size)")
        self.add_real("f_mean_y", C.output, "N",
                      "mean load force over the last step, y (impulse / step size)")
        self._out_vrs = frozenset(v.value_reference for v in self.vars.values()
                                  if v.name in self.computed_on_read)

    def _force(self) -> tuple[float, float]:
        if self.model is None:
            return (0.0, 0.0)
        if not self.usable("tool_x", "tool_y", "tool_vx", "tool_vy"):
            return (self.f_x, self.f_y)  # inputs a step would refuse: doStep reports them
        return self.model.force(self.tool_x, self.tool_y, self.tool_vx, self.tool_vy)

    def on_read(self, vrs) -> None:
        # the force depends directly on the tool inputs: computed when it is read
        if not self._out_vrs.isdisjoint(vrs):
            self.f_x, self.f_y = self._force()

    def initialize(self) -> None:
        choice("kind", self.kind, LOAD_KINDS)
        self.model = make_load(self.kind, load_params_from_settings(
            self.kind, **self.settings(LOAD_SETTINGS)))
        self.f_x, self.f_y = self._force()
        self.f_mean_x, self.f_mean_y = self.f_x, self.f_y

    def step(self, t: float, h: float) -> None:
        """Advance the load; ``f_mean_*`` is its mean force over the step (the impulse the
        mechanism receives, :meth:`components.loads.NoLoad.step_mean`)."""
        self.f_mean_x, self.f_mean_y = self.model.step_mean(
            h, self.tool_x, self.tool_y, self.tool_vx, self.tool_vy)
        self.f_x, self.f_y = self._force()

    def compiled_step(self):
        """The load's step on the binary's array
        (:class:`components.kernels.mechanics.LoadStepper`), and its read of ``f_x, f_y``
        (computed when read)."""
        m = self.model
        where = self.stepper_indices(("tool_x", "tool_y", "tool_vx", "tool_vy"),
                                     ("f_mean_x", "f_mean_y"))
        _, reads = self.stepper_indices((), ("f_x", "f_y"))
        return m.kernel.LoadStepper(m.constants, m.state_record, self._fmi_values, *where, reads)

    def model_state(self):
        return None if self.model is None else self.model.get_state()

    def set_model_state(self, state) -> None:
        self.model.set_state(state)
