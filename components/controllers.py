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

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import InputRangeError, ParameterError, finite
from .parameters.control import CommonControlParams, PParams, SmcParams, VffPiHpParams
from .parameters.names import CYLINDERS

#: Cylinder indices.
BOOM, DIPPER, EXTENDER, BUCKET = 0, 1, 2, 3

#: Differences of filtered errors smaller than this (m) count as zero in the 3SMC sign
#: estimates: guards against floating-point residue of sums taken in a different order; far
#: below the filter's resolution ``position_resolution / n_filter`` (1.25e-5 m).
SIGN_TOLERANCE = 1e-12


def quantise(x: float, resolution: float) -> float:
    """Position as read by a sensor of ``resolution`` (m): rounded to the nearest count."""
    return resolution * math.floor(x / resolution + 0.5)


def saturate(u: float, u_max: float) -> float:
    """Clamp a command to ``[-u_max, u_max]`` (%)."""
    return -u_max if u < -u_max else (u_max if u > u_max else u)


def deadband_compensate(u: float, band: float) -> float:
    """4WRKE dead-band compensation of eq. B.9: ``u + band sgn(u)``; exactly 0 stays 0 (%)."""
    if u > 0.0:
        return u + band
    if u < 0.0:
        return u - band
    return 0.0


def _sign(x: float, tol: float = 0.0) -> float:
    return 1.0 if x > tol else (-1.0 if x < -tol else 0.0)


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

    Notes
    -----
    Holding law for boom, extender and bucket: ``u_i = kp_hold (x_hold_i - x_q,i)``; the boom
    command is dead-band compensated (eq. B.9); all commands are saturated to ``+-u_max``.
    """

    law = ""
    params_type: type = CommonControlParams

    def __init__(self, params: CommonControlParams | None = None,
                 x_hold: Sequence[float] | None = None) -> None:
        if params is None:
            params = self.params_type()
        if not isinstance(params, self.params_type):
            raise ParameterError(f"{type(self).__name__} needs {self.params_type.__name__}, "
                                 f"got {type(params).__name__}")
        self.params = params
        self._x_hold_given = None if x_hold is None else _four("x_hold", x_hold)
        self._x_hold: list[float] | None = None
        self._k = 0
        self.reset()

    # ------------------------------------------------------------------ public surface
    def reset(self, x_init: Sequence[float] | None = None) -> None:
        """Clear the law's state; set the hold strokes.

        Parameters
        ----------
        x_init : sequence of 4 floats, optional
            Initial strokes (m). Hold targets are the given ``x_hold`` or else these,
            quantised. Without either, the first :meth:`step` latches its measured strokes.
        """
        self._k = 0
        if self._x_hold_given is not None:
            self._x_hold = list(self._x_hold_given)
        elif x_init is not None:
            res = self.params.position_resolution
            self._x_hold = [quantise(x, res) for x in _four("x_init", x_init)]
        else:
            self._x_hold = None
        self._reset_law()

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
        return np.array(self._step(x_ref, v_ref, xs, p_a, p_b))

    def step_unchecked(self, x_ref: float, v_ref: float, xs: list[float], p_a_dipper: float,
                       p_b_dipper: float) -> list[float]:
        """:meth:`step` for callers that have checked the inputs (plain floats; a list back)."""
        return self._step(x_ref, v_ref, xs, p_a_dipper, p_b_dipper)

    def get_state(self) -> dict[str, Any]:
        """The controller's state as plain data (for FMU get/set state and rollback)."""
        state = {"law": self.law, "k": self._k,
                 "x_hold": None if self._x_hold is None else list(self._x_hold)}
        state.update(self._law_state())
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state` (of a controller of the same law)."""
        expected = set(self.get_state())
        got = set(state)
        if got != expected:
            raise ParameterError(f"{type(self).__name__}.set_state: keys {sorted(got)} differ "
                                 f"from {sorted(expected)}")
        if state["law"] != self.law:
            raise ParameterError(f"{type(self).__name__}.set_state: state of law "
                                 f"{state['law']!r}, this is {self.law!r}")
        self._k = int(state["k"])
        self._x_hold = None if state["x_hold"] is None else [float(v) for v in state["x_hold"]]
        self._set_law_state(state)

    # ------------------------------------------------------------------ kernel
    def _step(self, x_ref: float, v_ref: float, xs: list[float], p_a: float,
              p_b: float) -> list[float]:
        par = self.params
        res, u_max = par.position_resolution, par.u_max
        xq = [quantise(x, res) for x in xs]
        if self._x_hold is None:
            self._x_hold = list(xq)
        u = [saturate(par.kp_hold * (self._x_hold[i] - xq[i]), u_max) for i in range(4)]
        u[BOOM] = saturate(deadband_compensate(par.kp_hold * (self._x_hold[BOOM] - xq[BOOM]),
                                               par.deadband_boom), u_max)
        p_l = p_a - par.area_ratio_dipper * p_b
        u[DIPPER] = saturate(self._dipper(x_ref, v_ref, xq[DIPPER], p_l), u_max)
        self._k += 1
        return u

    # ------------------------------------------------------------------ per law
    def _reset_law(self) -> None:
        """Clear the law's own state."""

    def _law_state(self) -> dict[str, Any]:
        return {}

    def _set_law_state(self, state: dict[str, Any]) -> None:
        """Restore the law's own state."""

    def _dipper(self, x_ref: float, v_ref: float, x_q: float, p_l: float) -> float:
        raise NotImplementedError


class PController(Controller):
    """Proportional dipper control ``u = kp (x_ref - x_q)`` (section 6.2, Kp = 600 %/m)."""

    law = "p"
    params_type = PParams

    def _dipper(self, x_ref: float, v_ref: float, x_q: float, p_l: float) -> float:
        return self.params.kp * (x_ref - x_q)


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
    """

    law = "vff-pi-hp"
    params_type = VffPiHpParams

    def _reset_law(self) -> None:
        self._e_prev = 0.0
        self._u_pi = 0.0
        self._u_hp = 0.0
        self._p_l_prev: float | None = None

    def _law_state(self) -> dict[str, Any]:
        return {"e_prev": self._e_prev, "u_pi": self._u_pi, "u_hp": self._u_hp,
                "p_l_prev": self._p_l_prev}

    def _set_law_state(self, state: dict[str, Any]) -> None:
        self._e_prev = float(state["e_prev"])
        self._u_pi = float(state["u_pi"])
        self._u_hp = float(state["u_hp"])
        self._p_l_prev = None if state["p_l_prev"] is None else float(state["p_l_prev"])

    def _dipper(self, x_ref: float, v_ref: float, x_q: float, p_l: float) -> float:
        par = self.params
        half_t = 0.5 * par.sample_time
        e = x_ref - x_q
        u_pi = self._u_pi + par.kp * (e - self._e_prev) + half_t * par.ki * (e + self._e_prev)
        p_l_prev = p_l if self._p_l_prev is None else self._p_l_prev
        u_hp = ((par.khp * (p_l - p_l_prev) + (par.tau_hp - half_t) * self._u_hp)
                / (par.tau_hp + half_t))
        u_ff = (par.kffp if v_ref > 0.0 else par.kffn) * v_ref
        u_pi = saturate(u_pi - u_hp + u_ff, par.u_max) + u_hp - u_ff  # anti-windup clamp
        self._e_prev, self._u_pi, self._u_hp, self._p_l_prev = e, u_pi, u_hp, p_l
        return u_ff + u_pi - u_hp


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
    :data:`SIGN_TOLERANCE` count as 0.

    The readings of :class:`~components.parameters.control.SmcParams` (``lambda_on``,
    ``filter``) move ``lam`` to another sign, or update ``u`` only with the averages, by
    ``n T`` times the rate, holding it in between.
    """

    law = "3smc"
    params_type = SmcParams

    def _reset_law(self) -> None:
        self._u = 0.0
        self._buf: list[float] = []
        self._count = 0
        self._avg: list[float] = []
        self._s_v = 0.0
        self._s_a = 0.0

    def _law_state(self) -> dict[str, Any]:
        return {"u": self._u, "buf": list(self._buf), "count": self._count,
                "avg": list(self._avg), "s_v": self._s_v, "s_a": self._s_a}

    def _set_law_state(self, state: dict[str, Any]) -> None:
        n = int(self.params.n_filter)
        buf = [float(v) for v in state["buf"]]
        avg = [float(v) for v in state["avg"]]
        if len(buf) > n or len(avg) > 3:
            raise ParameterError("SmcController.set_state: filter buffers too long "
                                 f"(buf {len(buf)} > {n} or avg {len(avg)} > 3)")
        self._u = float(state["u"])
        self._buf, self._avg = buf, avg
        self._count = int(state["count"])
        self._s_v, self._s_a = float(state["s_v"]), float(state["s_a"])

    def _dipper(self, x_ref: float, v_ref: float, x_q: float, p_l: float) -> float:
        par = self.params
        n = int(par.n_filter)
        e = x_q - x_ref
        self._buf.append(e)
        if len(self._buf) > n:
            del self._buf[0]
        self._count += 1
        if self._count % n == 0:
            self._avg.append(sum(self._buf) / n)
            if len(self._avg) > 3:
                del self._avg[0]
            a = self._avg
            if len(a) >= 2:
                self._s_v = _sign(a[-1] - a[-2], SIGN_TOLERANCE)
            if len(a) >= 3:
                self._s_a = _sign(a[-1] - 2.0 * a[-2] + a[-3], SIGN_TOLERANCE)
            if par.filter == "law":
                # the whole law every n samples: n samples' worth of du/dt, held in between
                self._u = saturate(self._u + n * par.sample_time * self._rate(e), par.u_max)
        if par.filter != "law":
            self._u = saturate(self._u + par.sample_time * self._rate(e), par.u_max)
        return self._u

    @property
    def derivative_signs(self) -> tuple[float, float]:
        """The estimated signs ``(s_v, s_a)`` of the error's velocity and acceleration that the
        last sample used (-1, 0 or 1)."""
        return self._s_v, self._s_a

    def _rate(self, e: float) -> float:
        """du/dt of eq. 8.1 with lambda on the sign ``params.lambda_on`` names."""
        par = self.params
        s_e, s_v, s_a = _sign(e), self._s_v, self._s_a
        where = par.lambda_on
        if where == "e":
            w = par.lam * s_e + s_v + s_a
        elif where == "de":
            w = s_e + par.lam * s_v + s_a
        else:
            w = s_e + s_v + par.lam * s_a
        return -par.alpha * abs(e) ** par.k * w


_LAWS: dict[str, type[Controller]] = {
    "p": PController,
    "vff-pi-hp": VffPiHpController,
    "3smc": SmcController,
}
#: Names of the control laws.
LAWS = tuple(_LAWS)


def make_controller(law: str, params: CommonControlParams | None = None,
                    x_hold: Sequence[float] | None = None) -> Controller:
    """A controller for ``law`` in ``"p"``, ``"vff-pi-hp"``, ``"3smc"`` (case-insensitive).

    Parameters
    ----------
    law : str
        Control law name.
    params : PParams, VffPiHpParams or SmcParams, optional
        Must match the law; thesis defaults if omitted.
    x_hold : sequence of 4 floats, optional
        Hold strokes of boom, extender, bucket (m); by default the initial strokes.

    Raises
    ------
    ParameterError
        Unknown law, or parameters of another law.
    """
    try:
        cls = _LAWS[str(law).lower()]
    except KeyError:
        raise ParameterError(f"unknown control law {law!r}; known: {', '.join(LAWS)}") from None
    return cls(params, x_hold=x_hold)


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
