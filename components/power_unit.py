"""Hydraulic power unit: pressure-compensated variable pump feeding a control volume.

Equations and the parameter reading: :class:`components.parameters.hydraulics.PowerUnitParams`
(section 2.4, eqs. 2.46-2.50, Table 3.5).

Fixed-step integration (:meth:`PowerUnit.step`)
-----------------------------------------------
Each exchange step ``H`` is split into ``n = ceil(H / h_max)`` sub-steps (default 0.25 ms). Per
sub-step the compensator output ``U`` is evaluated at the start and held; the linear swash-plate
dynamics advance with their exact zero-order-hold discretisation; the supply pressure takes a
linearly implicit Euler step with the leakage and relief slopes (L-stable for the stiff relief
valve, exact in the steady state); the integrator of the compensator advances by ``K_I e h``
with conditional-integration anti-windup (it holds while the command is saturated in the
direction of the error, and stays in [0, 1]). The pressure loop
crosses over at about 39 rad/s and the swash plate sits at 126 rad/s (20 Hz), both far below
the 25 000 rad/s of the sub-steps, so the explicit coupling between sub-steps costs no
stability.
The load flow drawn by the drives is an input held over the step.

The sub-step loop is :func:`components.kernels.hydraulics.pump_step`, compiled from the same
file when available (:mod:`components.native`: the same results to the last bit); the
continuous right-hand side :meth:`PowerUnit.derivatives`
(:func:`components.kernels.hydraulics.pump_rates`) is the same model for the monolithic
reference simulation.
"""

from __future__ import annotations

import math

import numpy as np

from . import native as _native
from .errors import InputRangeError
from .fluid import BulkModulus, fluid_constants
from .kernels import state_field
from .parameters.hydraulics import PowerUnitParams
from .valve import discretise

DEFAULT_H_MAX = 0.25e-3
"""Default longest internal sub-step of the power unit (s)."""


def loop_margins(params: PowerUnitParams, p_op: float | None = None) -> tuple[float, float, float]:
    """Crossover (rad/s), phase margin (deg) and gain margin (dB) of the linearised pressure loop.

    Linearised at ``p_op`` (default ``p_cmd``) with the swash plate unsaturated:
    ``L(s) = (K_P + K_I/s) w^2/(s^2 + 2 zeta w s + w^2) (beta Q_max/V_C) / (s + beta C_LE/V_C)``.
    """
    p_op = params.p_cmd if p_op is None else p_op
    beta = BulkModulus(params.fluid)(p_op)
    g0 = beta * params.q_max / params.v_control
    a = beta * params.c_leak / params.v_control
    wp = 2.0 * math.pi * params.f_swash
    w = np.logspace(-2, 5, 400001)
    s = 1j * w
    loop = ((params.k_p + params.k_i / s) * wp**2 / (s**2 + 2 * params.zeta_swash * wp * s + wp**2)
            * g0 / (s + a))
    mag = np.abs(loop)
    phase = np.unwrap(np.angle(loop))
    i = int(np.argmin(np.abs(np.log(mag))))
    pm = 180.0 + math.degrees(phase[i])
    cross = np.flatnonzero(np.diff(np.sign(phase + math.pi)))
    gm = -20.0 * math.log10(mag[cross[0]]) if cross.size else math.inf
    return float(w[i]), pm, gm


class PowerUnit:
    """The power unit with its state, a checked fixed-step ``step`` and a continuous RHS.

    State: supply pressure ``p_s`` (Pa), swash angle ``alpha`` (-) and its rate, compensator
    integrator ``z`` (-). Outputs after each step: ``p_s``, ``q_pump`` (m^3/s, mean over the
    step), ``swash`` (clipped to [0, 1]).
    """

    def __init__(self, params: PowerUnitParams | None = None, *, h_max: float = DEFAULT_H_MAX,
                 native: bool | None = None):
        params = PowerUnitParams() if params is None else params
        if not isinstance(params, PowerUnitParams):
            raise TypeError(f"params must be PowerUnitParams, got {params!r}")
        if not (math.isfinite(h_max) and h_max > 0.0):
            raise InputRangeError(f"power unit: h_max must be > 0, got {h_max!r}")
        self.params = params
        self.h_max = float(h_max)
        self.q_max = params.q_max
        self._beta = BulkModulus(params.fluid)
        w = 2.0 * math.pi * params.f_swash
        self._a = np.array([[0.0, 1.0], [-w * w, -2.0 * params.zeta_swash * w]])
        self._b = np.array([0.0, w * w])
        self._disc: dict[float, tuple[float, ...]] = {}
        self._kernel = _native.kernels("hydraulics", native)
        # the state and the outputs of the last step, in the kernel's record (PumpState)
        self._st = self._kernel.PumpState()
        self._const = None
        self._const_of = None    # the parameters the constants were made from

    # the state and outputs live in the kernel's PumpState, which a PumpStepper (the power
    # unit FMU's step without Python) steps as well
    p_s = state_field("p_s", "supply pressure (Pa)", settable=True)
    alpha = state_field("alpha", "swash-plate angle, relative (the state, not clipped)",
                        settable=True)
    alpha_dot = state_field("alpha_dot", "its rate (1/s)", settable=True)
    z = state_field("z", "the compensator's integral", settable=True)
    q_pump = state_field("q_pump", "mean pump flow over the last step (m^3/s)")
    swash = state_field("swash", "swash-plate angle clipped to 0..1")

    @property
    def state_record(self):
        """The kernel's record of the unit's state (:class:`~components.kernels.hydraulics.
        PumpState`), shared with a :class:`~components.kernels.hydraulics.PumpStepper`."""
        return self._st

    @property
    def native(self) -> bool:
        """Whether this unit steps with the compiled kernel (:mod:`components.native`)."""
        return _native.is_compiled(self._kernel)

    @property
    def kernel(self):
        """The kernel module this unit computes with (:mod:`components.kernels.hydraulics`)."""
        return self._kernel

    @property
    def constants(self):
        """The unit's :class:`~components.kernels.hydraulics.PumpConstants` for
        :attr:`kernel`; they follow :attr:`params` (``p_cmd`` is tunable)."""
        if self.params is not self._const_of:
            self._const = self.constants_for(self._kernel)
            self._const_of = self.params
        return self._const

    def constants_for(self, kernel):
        """The :class:`~components.kernels.hydraulics.PumpConstants` of :attr:`params`, a
        record of the kernel module ``kernel``: the only place they are made."""
        p = self.params
        return kernel.PumpConstants(p.k_p, p.k_i, p.p_cmd, p.c_leak, p.relief_conductance,
                                    p.p_relief, p.p_ceiling, self.q_max, p.v_control,
                                    fluid_constants(p.fluid, kernel),
                                    2.0 * math.pi * p.f_swash, p.zeta_swash)

    def initialize(self, *, p_s: float | None = None, q_load: float = 0.0) -> None:
        """Start in equilibrium at ``p_s`` (default ``p_cmd``), delivering ``q_load`` + leakage."""
        p = self.params
        p_s = p.p_cmd if p_s is None else float(p_s)
        q_load = float(q_load)
        if not (math.isfinite(p_s) and math.isfinite(q_load)) or p_s < 0.0:
            raise InputRangeError(f"power unit: bad initial p_s={p_s!r} or q_load={q_load!r}")
        alpha = (q_load + p.c_leak * p_s) / self.q_max
        if not 0.0 <= alpha <= 1.0:
            raise InputRangeError(
                f"power unit: load flow q_load = {q_load:.6g} m^3/s plus leakage cannot be "
                f"delivered at p_s = {p_s:.6g} Pa (pump maximum {self.q_max:.6g} m^3/s)"
            )
        st = self._st
        st.p_s = p_s
        st.alpha = alpha
        st.alpha_dot = 0.0
        st.z = min(max(alpha - p.k_p * (p.p_cmd - p_s), 0.0), 1.0)
        st.q_pump = self.q_max * alpha
        st.swash = alpha

    def get_state(self) -> tuple[float, ...]:
        """Complete state as plain data (for FMU get/set state)."""
        return (self.p_s, self.alpha, self.alpha_dot, self.z, self.q_pump, self.swash)

    def set_state(self, state) -> None:
        """Restore a state returned by :meth:`get_state`."""
        st = self._st
        st.p_s, st.alpha, st.alpha_dot, st.z, st.q_pump, st.swash = state

    def step(self, q_load: float, h: float) -> None:
        """Advance one exchange step ``h`` (s) with the total load flow ``q_load`` (m^3/s) held.

        Raises :class:`InputRangeError` for non-finite inputs or ``h <= 0`` (state unchanged).
        """
        try:
            q_load = float(q_load)
            h = float(h)
        except (TypeError, ValueError):
            raise InputRangeError(
                f"power unit: q_load and h must be numbers, got {q_load!r}, {h!r}") from None
        if not math.isfinite(q_load):
            raise InputRangeError(f"power unit: load flow q_load must be finite, got {q_load!r}")
        if not (math.isfinite(h) and h > 0.0):
            raise InputRangeError(f"power unit: step size h must be > 0, got {h!r}")
        self._step(q_load, h)

    def _disc_for(self, hs: float) -> tuple[float, ...]:
        """``(a00, a01, a10, a11, b0, b1)`` of the swash plate's ZOH over ``hs``."""
        key = round(hs, 15)
        d = self._disc.get(key)
        if d is None:
            ad, bd = discretise(self._a, self._b, hs)
            d = (*ad.ravel().tolist(), *bd.tolist())
            self._disc[key] = d
        return d

    def plan_for(self, h: float):
        """The state's sub-step plan made for the step size ``h`` (s): ``n = ceil(h / h_max)``
        sub-steps and the swash plate's zero-order hold over each."""
        st = self._st
        if h != st.plan_h:
            n = max(1, math.ceil(h / self.h_max - 1e-9))
            hs = h / n
            st.plan = self._kernel.SwashStep(n, hs, *self._disc_for(hs))
            st.plan_h = h
        return st.plan

    def _step(self, q_load: float, h: float) -> None:
        """One step of :func:`components.kernels.hydraulics.pump_advance` (the sub-steps of
        :func:`~components.kernels.hydraulics.pump_step`)."""
        self.plan_for(h)
        st = self._st
        try:
            bad = self._kernel.pump_advance(self.constants, st, q_load, h)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise FloatingPointError(f"power unit: step failed ({exc}); not taken") from None
        if bad:
            raise FloatingPointError(
                f"power unit: step produced a non-finite {'state' if bad == 1 else 'output'} "
                f"(p_s {st.p_s_bad!r}, swash {st.alpha_bad!r}); not taken")

    # ------------------------------------------------------------------ continuous form
    n_states = 4

    def state_vector(self) -> np.ndarray:
        """Continuous state ``[p_s, alpha, alpha_dot, z]``."""
        return np.array([self.p_s, self.alpha, self.alpha_dot, self.z])

    def derivatives(self, y, q_load: float) -> list[float]:
        """Time derivative of ``y = [p_s, alpha, alpha_dot, z]`` (no checks, no side effects;
        :func:`components.kernels.hydraulics.pump_rates`)."""
        if self.native:   # typed buffers
            y = np.ascontiguousarray(y, dtype=float)
            dy = np.empty(4)
        else:
            y = [float(a) for a in y]
            dy = [0.0] * 4
        if len(y) != 4:
            raise InputRangeError(f"power unit: state must have 4 values, got {len(y)}")
        self._kernel.pump_rates(self.constants, y, 0, float(q_load), dy)
        return list(dy) if self.native else dy
