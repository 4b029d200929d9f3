"""External loads on the tool point: none, a hanging chain, a pallet on a leash (Section 5.1).

Every load has ``force(tool_x, tool_y, tool_vx, tool_vy) -> (fx, fy)`` (N, base frame, on the
tool point), ``step(h, tool_x, tool_y, tool_vx, tool_vy)`` to advance its own states over a
communication step (a no-op for stateless loads) and ``get_state() / set_state()``. The chain is
quasi-static and conservative (:meth:`ChainLoad.potential`); the pallet has its own dynamics
(:class:`PalletLoad`). Choices (chain mass, leash stiffness, geometry) are documented on
:class:`~components.parameters.mechanics.ChainParams` and
:class:`~components.parameters.mechanics.PalletParams`.
"""

from __future__ import annotations

import math

from .errors import InputRangeError
from .parameters.mechanics import ChainParams, PalletParams

_FMAX = 1.7976931348623157e308


def _check_tool(tool_x, tool_y, tool_vx, tool_vy):
    try:  # fast path: four finite numbers (NaN and infinities fail the comparisons)
        if (-_FMAX <= tool_x <= _FMAX and -_FMAX <= tool_y <= _FMAX
                and -_FMAX <= tool_vx <= _FMAX and -_FMAX <= tool_vy <= _FMAX):
            return (float(tool_x), float(tool_y), float(tool_vx), float(tool_vy))
    except TypeError:
        pass
    vals = (tool_x, tool_y, tool_vx, tool_vy)
    names = ("tool_x", "tool_y", "tool_vx", "tool_vy")
    out = []
    for name, v in zip(names, vals, strict=True):
        try:
            f = float(v)
        except (TypeError, ValueError) as exc:
            raise InputRangeError(f"load input {name} = {v!r} is not a number") from exc
        if not math.isfinite(f):
            raise InputRangeError(f"load input {name} = {f!r} is not finite")
        out.append(f)
    return out


class NoLoad:
    """No external load: zero force, no states."""

    def force(self, tool_x, tool_y, tool_vx, tool_vy) -> tuple[float, float]:
        """Tool-point force (N): always ``(0, 0)``."""
        _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        return 0.0, 0.0

    def step(self, h, tool_x, tool_y, tool_vx, tool_vy) -> None:
        """Nothing to advance."""

    def step_mean(self, h, tool_x, tool_y, tool_vx, tool_vy) -> tuple[float, float]:
        """Advance over ``h`` (s) like :meth:`step`; return the mean force over the step (N).

        The mean is the trapezoid of the forces at the start and at the end of the step with
        the tool moving on at its velocity: the impulse the mechanism receives over the step,
        divided by the step - the force a co-simulation master should hold on the mechanics'
        input (a load force sampled at the step start lags the motion by half a step).
        """
        f0 = self.force(tool_x, tool_y, tool_vx, tool_vy)
        self.step(h, tool_x, tool_y, tool_vx, tool_vy)
        f1 = self.force(tool_x + tool_vx * h, tool_y + tool_vy * h, tool_vx, tool_vy)
        return 0.5 * (f0[0] + f1[0]), 0.5 * (f0[1] + f1[1])

    def get_state(self) -> tuple:
        return ()

    def set_state(self, state) -> None:
        if len(state) != 0:
            raise InputRangeError(f"{type(self).__name__} has no states, got {len(state)}")


class ChainLoad(NoLoad):
    """A heavy chain hanging from the tool point, its lower part lying on the ground.

    Lifted length ``l = clip(tool_y - ground_y, 0, length)``; force ``(0, -density g l)``. The
    lifted part hangs vertically below the tool and its kinetic energy is neglected
    (quasi-static), so the force is conservative with potential
    ``U = density g l^2/2`` (plus ``density g length (h - length)`` above full lift), the
    potential energy of the lifted links.
    """

    def __init__(self, params: ChainParams | None = None):
        self.params = params or ChainParams()

    def lifted_length(self, tool_y: float) -> float:
        """Lifted chain length (m) for tool height ``tool_y`` (m, base frame)."""
        p = self.params
        return min(max(tool_y - p.ground_y, 0.0), p.length)

    def force(self, tool_x, tool_y, tool_vx, tool_vy) -> tuple[float, float]:
        """Tool-point force (N): the weight of the lifted chain, downwards."""
        _, ty, _, _ = _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        return 0.0, self.vertical_force(ty)

    def vertical_force(self, tool_y: float) -> float:
        """The vertical tool-point force (N, <= 0) at the tool height ``tool_y``; unchecked."""
        p = self.params
        return -p.density * p.g * self.lifted_length(tool_y)

    def potential(self, tool_y: float) -> float:
        """Potential energy of the lifted chain (J), zero with the tool at or below ground."""
        p = self.params
        hgt = tool_y - p.ground_y
        if hgt <= 0.0:
            return 0.0
        w = p.density * p.g
        if hgt <= p.length:
            return 0.5 * w * hgt * hgt
        return w * p.length * (hgt - 0.5 * p.length)


class PalletLoad(NoLoad):
    """A pallet hanging from the tool point on a massless, tension-only leash.

    States: pallet leash-eye height ``y`` (m, base frame) and vertical velocity ``v`` (m/s);
    initially standing on the ground at rest (``y = y_rest - m g / ground_k``, the contact
    compressed by its weight). ``m dv/dt = T + N - m g`` with the leash tension ``T`` and the
    ground contact force ``N = max(0, k_g p - c_g min(p/ramp, 1) v)``, ``p = y_rest - y``: the
    pallet leaves the ground once the tension exceeds its weight and lands without bounce.
    Both forces are continuous in the state.
    """

    def __init__(self, params: PalletParams | None = None, state=None):
        self.params = params or PalletParams()
        p = self.params
        self.y_rest = p.ground_y + p.eye_height
        self.y_static = self.y_rest - p.mass * p.g / p.ground_k
        self._cg = 2.0 * p.ground_zeta * math.sqrt(p.ground_k * p.mass)
        self._L0 = p.rest_length
        self._y, self._v = (self.y_static, 0.0) if state is None else self._checked(state)

    # ---------------------------------------------------------------- states
    def _checked(self, state):
        if len(state) != 2:
            raise InputRangeError(f"pallet state: expected (y, v), got {len(state)} numbers")
        y, v = (float(s) for s in state)
        if not (math.isfinite(y) and math.isfinite(v)):
            raise InputRangeError(f"pallet state (y, v) = ({y!r}, {v!r}) is not finite")
        if y < self.y_rest - 0.05:
            raise InputRangeError(f"pallet height y = {y!r} m is more than 5 cm below the "
                                  f"ground ({self.y_rest} m)")
        return y, v

    def get_state(self) -> tuple[float, float]:
        """``(y, v)`` of the pallet (m, m/s)."""
        return self._y, self._v

    def set_state(self, state) -> None:
        """Restore ``(y, v)``; checked."""
        self._y, self._v = self._checked(state)

    @property
    def lifted(self) -> bool:
        """True when the pallet is off the ground."""
        return self._y > self.y_rest

    # ---------------------------------------------------------------- physics
    def tension(self, tool_y: float, tool_vy: float, y: float, v: float) -> float:
        """Leash tension (N, >= 0) for tool and pallet heights/velocities."""
        s = tool_y - y - self._L0
        if s <= 0.0:
            return 0.0
        t = self.params.k * s + self.params.c * (tool_vy - v)
        return t if t > 0.0 else 0.0

    def ground_force(self, y: float, v: float) -> float:
        """Ground contact force on the pallet (N, >= 0, upwards)."""
        pen = self.y_rest - y
        if pen <= 0.0:
            return 0.0
        p = self.params
        c = self._cg if pen >= p.ground_ramp else self._cg * pen / p.ground_ramp
        n = p.ground_k * pen - c * v
        return n if n > 0.0 else 0.0

    def rhs(self, state, tool_y: float, tool_vy: float) -> tuple[float, float]:
        """``(dy/dt, dv/dt)`` of the pallet (continuous in the state)."""
        y, v = state
        p = self.params
        return v, (self.tension(tool_y, tool_vy, y, v) + self.ground_force(y, v)) / p.mass - p.g

    def force(self, tool_x, tool_y, tool_vx, tool_vy) -> tuple[float, float]:
        """Tool-point force (N): the leash pulls the tool down with the tension."""
        _, ty, _, tvy = _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        return 0.0, -self.tension(ty, tvy, self._y, self._v)

    def energy(self, tool_y: float) -> float:
        """Pallet kinetic + potential (height above O0) + leash and contact elastic energy (J)."""
        p = self.params
        s = max(tool_y - self._y - self._L0, 0.0)
        pen = max(self.y_rest - self._y, 0.0)
        return (0.5 * p.mass * self._v ** 2 + p.mass * p.g * self._y + 0.5 * p.k * s * s
                + 0.5 * p.ground_k * pen * pen)

    def step(self, h, tool_x, tool_y, tool_vx, tool_vy) -> None:
        """Advance the pallet by ``h`` (s), the tool moving at constant velocity over the step.

        Fixed RK4 sub-steps of at most ``max_substep`` (the contact mode, 141 rad/s and
        critically damped, is well inside RK4's stability region at 0.5 ms).
        """
        _, ty, _, tvy = _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0.0):
            raise InputRangeError(f"pallet step size h = {h!r} s must be positive")
        n = max(1, math.ceil(h / self.params.max_substep - 1e-9))
        hs = h / n
        y, v = self._y, self._v
        for k in range(n):
            t = k * hs
            y1 = ty + tvy * t
            y2 = ty + tvy * (t + 0.5 * hs)
            y3 = ty + tvy * (t + hs)
            a1, b1 = self.rhs((y, v), y1, tvy)
            a2, b2 = self.rhs((y + 0.5 * hs * a1, v + 0.5 * hs * b1), y2, tvy)
            a3, b3 = self.rhs((y + 0.5 * hs * a2, v + 0.5 * hs * b2), y2, tvy)
            a4, b4 = self.rhs((y + hs * a3, v + hs * b3), y3, tvy)
            y += hs * (a1 + 2 * a2 + 2 * a3 + a4) / 6.0
            v += hs * (b1 + 2 * b2 + 2 * b3 + b4) / 6.0
        if not (math.isfinite(y) and math.isfinite(v)):
            raise FloatingPointError(f"pallet step produced a non-finite state ({y!r}, {v!r})")
        self._y, self._v = y, v


_KINDS = {"none": NoLoad, "chain": ChainLoad, "pallet": PalletLoad}
#: Names of the loads (the Payload FMU's parameter ``kind``).
LOAD_KINDS = tuple(_KINDS)


def make_load(kind: str, params=None):
    """Load by name: ``"none"``, ``"chain"`` or ``"pallet"`` (the Payload FMU's parameter)."""
    if kind not in _KINDS:
        raise ValueError(f"unknown load kind {kind!r}; known: {', '.join(LOAD_KINDS)}")
    return _KINDS[kind]() if kind == "none" else _KINDS[kind](params)
