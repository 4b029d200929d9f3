"""Discrete 1 kHz control laws of the rig's PLC (thesis Chapters 6-8, Appendix B).

Every controller samples the four cylinder strokes through a position sensor of finite
resolution (0.1 mm, section 7.3.3), tracks the dipper reference with one of three laws and
holds the boom, extender and bucket at fixed strokes:

========== ============================================================== =====================
law        dipper command                                                 source
========== ============================================================== =====================
p          ``u = Kp (x_ref - x_q)``                                       section 6.2
vff-pi-hp  ``u = u_ff(v_ref) + u_pi - u_hp``: Tustin PI on the error,     eqs. 6.14-6.21
           high-pass of the load pressure ``P_L = P_A - alpha P_B``
3smc       ``u(n) = u(n-1) - T alpha |e|^k (lam sgn e + s_v + s_a)``,     eqs. 7.47, 7.53,
           ``e = x_q - x_ref``, s_v/s_a signs of the filtered error's     7.54, 8.1,
           first/second differences                                       section 7.3.3
========== ============================================================== =====================

Cylinder order everywhere: boom, dipper, extender, bucket (index 0..3). Commands are valve
inputs in percent, ``u > 0`` extends. The boom command gets the 4WRKE dead-band compensation
of eq. B.9 (``U* = U + 15 sgn U``, 0 stays 0) before the saturation to +-``u_max``.

Usage
-----
>>> ctrl = make_controller("p")
>>> ctrl.reset([0.3, 0.5, 0.2, 0.4])
>>> u = ctrl.step(0.5, 0.0, [0.3, 0.49, 0.2, 0.4], 50e5, 60e5, 200e5)
>>> [round(float(v), 6) for v in u]
[0.0, 6.0, 0.0, 0.0]

State for FMU rollback is plain data (dicts of floats, ints and lists):
``s = ctrl.get_state(); ...; ctrl.set_state(s)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import native as _native
from .errors import InputRangeError, ParameterError, finite
from .kernels.control import (
    LAW_P,
    LAW_SMC,
    LAW_VFF_PI_HP,
    ON_DDE,
    ON_DE,
    ON_E,
    deadband_compensate,
    quantise,
    saturate,
)
from .parameters.control import CommonControlParams, PParams, SmcParams, VffPiHpParams
from .parameters.names import CYLINDERS

#: Cylinder indices.
BOOM, DIPPER, EXTENDER, BUCKET = 0, 1, 2, 3

#: Differences of filtered errors smaller than this (m) count as zero in the 3SMC sign
#: estimates: guards against floating-point residue of sums taken in a different order; far
#: below the filter's resolution ``position_resolution / n_filter`` (1.25e-5 m).
SIGN_TOLERANCE = 1e-12

_LAMBDA_ON = {"e": ON_E, "de": ON_DE, "dde": ON_DDE}


def _finite(name: str, value: Any, unit: str) -> float:
    return finite(value, name, unit)


def _four(name: str, values: Any) -> list[float]:
    try:
        seq = list(values)
    except TypeError:
        raise InputRangeError(f"{name} = {values!r} must hold 4 strokes (m)") from None
    if len(seq) != 4:
        raise InputRangeError(f"{name} has {len(seq)} entries, needs 4 (boom, dipper, "
                              "extender, bucket)")
    return [_finite(f"{name}[{CYLINDERS[i]}]", v, "m") for i, v in enumerate(seq)]


class Controller:
    """Common part of the discrete controllers: sensor, holding control, saturation, state.

    Parameters
    ----------
    params : CommonControlParams subclass
        Gains and sensor data; see :mod:`components.parameters.control`.
    x_hold : sequence of 4 floats, optional
        Strokes (m) at which boom, extender and bucket are held (the dipper entry is ignored).
        By default :meth:`reset` latches the quantised initial strokes, as the PLC would.
    native : bool, optional
        Sample with the compiled kernel (:mod:`components.native`, the same numbers to the
        last bit); by default when it is available.

    Notes
    -----
    Holding law for boom, extender and bucket: ``u_i = kp_hold (x_hold_i - x_q,i)``; the boom
    command is dead-band compensated (eq. B.9); all commands are saturated to ``+-u_max``.
    A sample is :func:`components.kernels.control.control_sample`, on the controller's state
    in the kernel's record (:class:`~components.kernels.control.ControlState`), which the
    Controller FMU's compiled step advances alike.
    """

    law = ""
    law_code = -1
    params_type: type = CommonControlParams

    def __init__(self, params: CommonControlParams | None = None,
                 x_hold: Sequence[float] | None = None, *, native: bool | None = None) -> None:
        if params is None:
            params = self.params_type()
        if not isinstance(params, self.params_type):
            raise ParameterError(f"{type(self).__name__} needs {self.params_type.__name__}, "
                                 f"got {type(params).__name__}")
        self.params = params
        self._x_hold_given = None if x_hold is None else _four("x_hold", x_hold)
        self._kernel = _native.kernels("control", native)
        self._const = self.constants_for(self._kernel)
        self._st = self._kernel.ControlState(self._const.n)
        self.reset()

    # ------------------------------------------------------------------ kernel records
    @property
    def kernel(self):
        """The kernel module this controller samples with
        (:mod:`components.kernels.control`, compiled or not)."""
        return self._kernel

    @property
    def constants(self):
        """The controller's :class:`~components.kernels.control.ControlConstants`."""
        return self._const

    @property
    def state_record(self):
        """The kernel's record of the controller's state
        (:class:`~components.kernels.control.ControlState`), shared with a
        :class:`~components.kernels.control.ControllerStepper`."""
        return self._st

    def constants_for(self, kernel):
        """The controller's :class:`~components.kernels.control.ControlConstants`, a record of
        the kernel module ``kernel``: the only place they are made (a law's gains that another
        law has are 0 there)."""
        par = self.params

        def gain(name, default=0.0):
            return getattr(par, name, default)

        return kernel.ControlConstants(
            self.law_code, par.sample_time, par.position_resolution, par.u_max,
            par.deadband_boom, par.kp_hold, par.area_ratio_dipper, gain("kp"), gain("ki"),
            gain("khp"), gain("tau_hp", 1.0), gain("kffp"), gain("kffn"), gain("alpha"),
            gain("lam"), gain("k", 1.0), int(gain("n_filter", 1)),
            _LAMBDA_ON[gain("lambda_on", "e")], gain("filter", "signs") == "law",
            SIGN_TOLERANCE)

    @property
    def commands(self) -> list[float]:
        """The four commands of the last sample (%; zeros before the first)."""
        u = self._st.u
        return [u[0], u[1], u[2], u[3]]

    # ------------------------------------------------------------------ public surface
    def reset(self, x_init: Sequence[float] | None = None) -> None:
        """Clear the law's state; set the hold strokes.

        Parameters
        ----------
        x_init : sequence of 4 floats, optional
            Initial strokes (m). Hold targets are the given ``x_hold`` or else these,
            quantised. Without either, the first :meth:`step` latches its measured strokes.
        """
        if self._x_hold_given is not None:
            hold = list(self._x_hold_given)
        elif x_init is not None:
            res = self.params.position_resolution
            hold = [quantise(x, res) for x in _four("x_init", x_init)]
        else:
            hold = None
        self.set_state({**self._cleared(), "x_hold": hold})

    def step(self, x_ref: float, v_ref: float, x_meas: Sequence[float], p_a_dipper: float,
             p_b_dipper: float, p_s: float) -> np.ndarray:
        """One 1 ms controller sample.

        Parameters
        ----------
        x_ref : float
            Dipper reference stroke, m.
        v_ref : float
            Dipper reference velocity, m/s (used by the feed-forward of vff-pi-hp).
        x_meas : sequence of 4 floats
            True strokes of boom, dipper, extender, bucket, m; quantised here.
        p_a_dipper, p_b_dipper : float
            Dipper chamber pressures, Pa (used by the pressure feedback of vff-pi-hp).
        p_s : float
            Supply pressure, Pa (checked; none of the thesis laws uses it).

        Returns
        -------
        numpy.ndarray
            Fresh array of the four valve commands, %, within ``+-u_max``.

        Raises
        ------
        InputRangeError
            If an input is not finite or ``x_meas`` does not have 4 entries.
        """
        x_ref = _finite("x_ref", x_ref, "m")
        v_ref = _finite("v_ref", v_ref, "m/s")
        xs = _four("x_meas", x_meas)
        p_a = _finite("p_a_dipper", p_a_dipper, "Pa")
        p_b = _finite("p_b_dipper", p_b_dipper, "Pa")
        _finite("p_s", p_s, "Pa")
        return np.array(self.step_unchecked(x_ref, v_ref, xs, p_a, p_b))

    def step_unchecked(self, x_ref: float, v_ref: float, xs: list[float], p_a_dipper: float,
                       p_b_dipper: float) -> list[float]:
        """:meth:`step` for callers that have checked the inputs (plain floats; a list back)."""
        self._kernel.control_sample(self._const, self._st, x_ref, v_ref, xs[0], xs[1], xs[2],
                                    xs[3], p_a_dipper, p_b_dipper)
        return self.commands

    def get_state(self) -> dict[str, Any]:
        """The controller's state as plain data (for FMU get/set state and rollback)."""
        st = self._st
        state = {"law": self.law, "k": st.count,
                 "x_hold": list(st.x_hold) if st.held else None}
        state.update(self._law_state(st))
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state` (of a controller of the same law)."""
        expected = set(self._cleared())
        got = set(state)
        if got != expected:
            raise ParameterError(f"{type(self).__name__}.set_state: keys {sorted(got)} differ "
                                 f"from {sorted(expected)}")
        if state["law"] != self.law:
            raise ParameterError(f"{type(self).__name__}.set_state: state of law "
                                 f"{state['law']!r}, this is {self.law!r}")
        law = self._checked_law_state(state)
        st = self._st
        st.count = int(state["k"])
        st.held = state["x_hold"] is not None
        for i, x in enumerate(state["x_hold"] or [0.0] * 4):
            st.x_hold[i] = float(x)
        for name, value in law.items():
            if isinstance(value, list):       # the first entries of one of its arrays
                field = getattr(st, name)
                for i, v in enumerate(value):
                    field[i] = v
            else:
                setattr(st, name, value)

    # ------------------------------------------------------------------ per law
    def _cleared(self) -> dict[str, Any]:
        """The state after a reset, without hold strokes."""
        return {"law": self.law, "k": 0, "x_hold": None}

    def _law_state(self, st) -> dict[str, Any]:
        return {}

    def _checked_law_state(self, state: dict[str, Any]) -> dict[str, Any]:
        """The fields of the kernel's record that the law's part of ``state`` sets (a list:
        the first entries of an array field)."""
        return {}


class PController(Controller):
    """Proportional dipper control ``u = kp (x_ref - x_q)`` (section 6.2, Kp = 600 %/m)."""

    law = "p"
    law_code = LAW_P
    params_type = PParams


class VffPiHpController(Controller):
    """Velocity feed-forward, Tustin PI and high-pass pressure feedback (VFF-PI-HP).

    With ``e(n) = x_ref(n) - x_q(n)``, ``T`` the sample time and ``P_L = P_A - alpha P_B``:

    - PI, eq. 6.21: ``u_pi(n) = u_pi(n-1) + Kp (e(n) - e(n-1)) + T/2 Ki (e(n) + e(n-1))``;
    - high pass, eq. 6.19 (Tustin of ``khp s/(tau_hp s + 1)``):
      ``u_hp(n) = (khp (P_L(n) - P_L(n-1)) + (tau_hp - T/2) u_hp(n-1)) / (tau_hp + T/2)``;
    - feed-forward, eqs. 6.16/6.17: ``u_ff = KFFP v_ref`` for ``v_ref > 0``, ``KFFN v_ref``
      otherwise (the direction stands for the sign of the spool position);
    - command ``u = u_ff + u_pi - u_hp`` (docs/model-notes.md, eq. 6.19: the pressure term is
      subtracted), saturated to ``+-u_max``.

    Start: ``e(-1) = 0`` and ``u_pi(-1) = 0`` (so the first sample equals the positional PI),
    ``u_hp(-1) = 0`` and ``P_L(-1) = P_L(0)`` (the filter starts settled, no start-up kick).
    Anti-windup: the PI state is clamped each sample to the range that keeps
    ``u_ff + u_pi - u_hp`` within ``+-u_max``, i.e. the velocity-form PI continues from the
    applied (saturated) command, as a PLC does with ``U(n-1)`` in eq. 6.21.
    (:func:`components.kernels.control.vff_dipper`.)
    """

    law = "vff-pi-hp"
    law_code = LAW_VFF_PI_HP
    params_type = VffPiHpParams

    def _cleared(self) -> dict[str, Any]:
        return {**super()._cleared(), "e_prev": 0.0, "u_pi": 0.0, "u_hp": 0.0,
                "p_l_prev": None}

    def _law_state(self, st) -> dict[str, Any]:
        return {"e_prev": st.e_prev, "u_pi": st.u_pi, "u_hp": st.u_hp,
                "p_l_prev": st.p_l_prev if st.p_l_seen else None}

    def _checked_law_state(self, state: dict[str, Any]) -> dict[str, Any]:
        seen = state["p_l_prev"] is not None
        return {"e_prev": float(state["e_prev"]), "u_pi": float(state["u_pi"]),
                "u_hp": float(state["u_hp"]), "p_l_seen": seen,
                "p_l_prev": float(state["p_l_prev"]) if seen else 0.0}


class SmcController(Controller):
    """Third-order sliding mode control of the command derivative (3SMC, eqs. 7.47, 8.1).

    Per sample, with ``e(n) = x_q(n) - x_ref(n)`` (note the sign: measured minus desired):

    ``u(n) = sat(u(n-1) - T alpha |e(n)|^k (lam sgn e(n) + s_v + s_a))``

    (forward-Euler integration of eq. 8.1 at the sample time ``T``; the clamp to ``+-u_max``
    is the anti-windup). ``s_v`` and ``s_a`` estimate the signs of the error velocity and
    acceleration with the reduced-sampling average filter of section 7.3.3 (Figure 7.10): the
    last ``n`` errors are averaged only at samples whose 1-based count since reset is a multiple
    of ``n``; the average is held ("latched") for the next ``n`` samples. On that decimated
    sequence ``ebar_j`` the homogeneous-sampling signs of eqs. 7.53/7.54 are
    ``s_v = sgn(ebar_j - ebar_{j-1})``, ``s_a = sgn(ebar_j - 2 ebar_{j-1} + ebar_{j-2})``,
    updated with the averages and held in between; each is 0 until enough averages exist.
    ``|e|`` and ``sgn e`` use the current quantised sample. Differences below
    :data:`SIGN_TOLERANCE` count as 0. The average is the errors' sum, oldest first, over
    ``n`` (:func:`components.kernels.control.smc_dipper`).

    The readings of :class:`~components.parameters.control.SmcParams` (``lambda_on``,
    ``filter``) move ``lam`` to another sign, or update ``u`` only with the averages, by
    ``n T`` times the rate, holding it in between.
    """

    law = "3smc"
    law_code = LAW_SMC
    params_type = SmcParams

    def _cleared(self) -> dict[str, Any]:
        return {**super()._cleared(), "u": 0.0, "buf": [], "avg": [], "s_v": 0.0,
                "s_a": 0.0}

    def _law_state(self, st) -> dict[str, Any]:
        return {"u": st.u_smc, "buf": [st.buf[i] for i in range(st.n_buf)],
                "avg": [st.avg[i] for i in range(st.n_avg)], "s_v": st.s_v, "s_a": st.s_a}

    def _checked_law_state(self, state: dict[str, Any]) -> dict[str, Any]:
        n = int(self.params.n_filter)
        buf = [float(v) for v in state["buf"]]
        avg = [float(v) for v in state["avg"]]
        if len(buf) > n or len(avg) > 3:
            raise ParameterError("SmcController.set_state: filter buffers too long "
                                 f"(buf {len(buf)} > {n} or avg {len(avg)} > 3)")
        return {"u_smc": float(state["u"]), "buf": buf, "n_buf": len(buf), "avg": avg,
                "n_avg": len(avg), "s_v": float(state["s_v"]), "s_a": float(state["s_a"])}

    @property
    def derivative_signs(self) -> tuple[float, float]:
        """The estimated signs ``(s_v, s_a)`` of the error's velocity and acceleration that the
        last sample used (-1, 0 or 1)."""
        return self._st.s_v, self._st.s_a


_LAWS: dict[str, type[Controller]] = {
    "p": PController,
    "vff-pi-hp": VffPiHpController,
    "3smc": SmcController,
}
#: Names of the control laws.
LAWS = tuple(_LAWS)


def make_controller(law: str, params: CommonControlParams | None = None,
                    x_hold: Sequence[float] | None = None, *,
                    native: bool | None = None) -> Controller:
    """A controller for ``law`` in ``"p"``, ``"vff-pi-hp"``, ``"3smc"`` (case-insensitive).

    Parameters
    ----------
    law : str
        Control law name.
    params : PParams, VffPiHpParams or SmcParams, optional
        Must match the law; thesis defaults if omitted.
    x_hold : sequence of 4 floats, optional
        Hold strokes of boom, extender, bucket (m); by default the initial strokes.
    native : bool, optional
        The compiled kernel (``True``), the Python one (``False``) or the compiled one when
        available (``None``): the same numbers to the last bit.

    Raises
    ------
    ParameterError
        Unknown law, or parameters of another law.
    """
    try:
        cls = _LAWS[str(law).lower()]
    except KeyError:
        raise ParameterError(f"unknown control law {law!r}; known: {', '.join(LAWS)}") from None
    return cls(params, x_hold=x_hold, native=native)


__all__ = [
    "BOOM",
    "BUCKET",
    "CYLINDERS",
    "DIPPER",
    "EXTENDER",
    "LAWS",
    "SIGN_TOLERANCE",
    "Controller",
    "PController",
    "SmcController",
    "VffPiHpController",
    "deadband_compensate",
    "make_controller",
    "quantise",
    "saturate",
]
