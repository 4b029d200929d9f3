"""The rig's right-hand side for the monolithic reference, composed of the components' public
kernels (no arithmetic of its own): the hydraulic part, :func:`~components.kernels.hydraulics.
rig_rates` (the drives' ``drive_rates`` and the power unit's ``pump_rates``), then the arm's
and the load's, :func:`~components.kernels.mechanics.rig_arm_rates` (``arm_tool``, the load's
force and motion, ``arm_rates``): two calls into the compiled kernels per evaluation."""

from __future__ import annotations

import numpy as np

from components.errors import InputRangeError, ParameterError
from components.loads import ChainLoad, NoLoad, PalletLoad, make_load
from components.mechanics import Arm
from components.native import is_compiled
from components.power_unit import PowerUnit


class LoadForm:
    """A load of :mod:`components.loads` as a part of the monolithic system: its force on the
    tool from the system's state and, for the pallet, its two states' rates."""

    def __init__(self, kind: str, params=None, native: bool | None = None):
        self.model = make_load(kind, params, native=native)
        self.pallet = isinstance(self.model, PalletLoad)
        self.chain = isinstance(self.model, ChainLoad)
        if not (self.pallet or self.chain or type(self.model) is NoLoad):
            raise TypeError(f"the reference has no continuous form of the load "
                            f"{type(self.model).__name__}")
        self.n_states = 2 if self.pallet else 0

    def initialize(self) -> None:
        if self.pallet:
            self.model.set_state((self.model.y_rest, 0.0))

    def state_vector(self) -> list[float]:
        return list(self.model.get_state())

    def force(self, tool, y, il: int) -> tuple[float, float]:
        if self.pallet:
            return 0.0, -self.model.tension(tool[1], tool[3], y[il], y[il + 1])
        if self.chain:
            return 0.0, self.model.vertical_force(tool[1])
        return 0.0, 0.0

    def atol(self, atol_position: float, atol_velocity: float) -> list[float]:
        return [atol_position, atol_velocity] if self.pallet else []


class SystemRates:
    """The rig's right-hand side, composed of the components' public kernels.

    State ``[hpu(4) | drive_0 | ... | drive_3 | x(4) v(4) | load]``. The valve commands (the
    delayed ZOH commands of the running sample) are held by :meth:`hold`. The drives, the power
    unit, the arm and the load must compute with the same form of the kernels (all compiled or
    all interpreted); the compiled forms need the state as a float64 array.
    """

    def __init__(self, hpu: PowerUnit, drives, arm: Arm, load: LoadForm):
        self.hpu, self.drives, self.arm, self.load = hpu, list(drives), arm, load
        self.hydraulics = hpu.kernel
        self.mechanics = arm.kernel
        forms = {is_compiled(self.hydraulics), is_compiled(self.mechanics),
                 is_compiled(load.model.kernel), *(is_compiled(d.kernel) for d in self.drives)}
        if (len(forms) != 1 or any(d.kernel is not self.hydraulics for d in self.drives)
                or load.model.kernel is not self.mechanics):
            raise ParameterError("the reference's components must all use the same kernels "
                                 "(compiled or Python)")
        self.compiled = forms.pop()
        self.offsets = []
        n = PowerUnit.n_states
        for d in self.drives:
            self.offsets.append(n)
            n += d.n_states
        self.ix = n
        self.il = n + 8
        self.n_states = self.il + load.n_states
        self._rig = self.hydraulics.RigHydraulics(hpu.constants,
                                                  [d.constants for d in self.drives],
                                                  self.offsets, self.ix)
        self._arm = arm.constants
        self._work = self.mechanics.ArmWork()
        self._terms = self.mechanics.Terms()
        self._load = load.model.constants
        self._load_state = self.mechanics.LoadState(0.0, 0.0)

    def hold(self, commands) -> None:
        """Hold the four valve commands (%) until the next call."""
        self._rig.u = [float(u) for u in commands]

    def tool(self, y) -> tuple[float, float, float, float]:
        """Tool point ``(x, y, vx, vy)`` of the state ``y``."""
        return tuple(self.mechanics.arm_tool(self._arm, y, self.ix, self._terms))

    def __call__(self, y, dy) -> None:
        """``dy`` (filled) of the state ``y``; with the compiled kernels both float64 arrays,
        with the Python ones any sequences of floats (``dy`` a list)."""
        rig = self._rig
        self.hydraulics.rig_rates(rig, y, dy)
        w = self._work
        w.f = rig.f
        self.mechanics.rig_arm_rates(self._arm, w, self._load, self._load_state, self._terms,
                                     y, self.ix, self.il, dy)

    def evaluate(self, y: np.ndarray) -> np.ndarray:
        """The derivative of the state ``y`` as a new array."""
        y = np.ascontiguousarray(y, dtype=float)
        if y.shape != (self.n_states,):
            raise InputRangeError(f"state must have {self.n_states} values, got {y.shape}")
        if self.compiled:
            dy = np.empty_like(y)
            self(y, dy)
            return dy
        dy = [0.0] * self.n_states
        self(y.tolist(), dy)
        return np.array(dy)
