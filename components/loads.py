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

from . import native as _native
from .errors import InputRangeError
from .kernels.mechanics import LOAD_CHAIN, LOAD_NONE, LOAD_PALLET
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
    """No external load: zero force, no states.

    Every load computes with the mechanics kernel (:mod:`components.kernels.mechanics`:
    :func:`~components.kernels.mechanics.load_force_y`,
    :func:`~components.kernels.mechanics.load_step_mean`) on its state in the kernel's record
    (:class:`~components.kernels.mechanics.LoadState`), which the Payload FMU's compiled step
    advances alike; ``native`` chooses the kernel's form (:mod:`components.native`, the same
    numbers to the last bit).
    """

    kind_code = LOAD_NONE

    def __init__(self, native: bool | None = None):
        self._kernel = _native.kernels("mechanics", native)
        self._c = self._kernel.LoadConstants(self.kind_code, *self._constants())
        self._st = self._kernel.LoadState(*self._start())

    def _constants(self) -> tuple:
        """``LoadConstants`` after the kind: ``g, density, length, ground_y, mass, k, c, L0,
        y_rest, ground_k, cg, ground_ramp, max_substep`` (those of other loads 0)."""
        return (0.0,) * 12 + (1.0,)

    def _start(self) -> tuple[float, float]:
        return (0.0, 0.0)

    @property
    def kernel(self):
        """The kernel module this load computes with (:mod:`components.kernels.mechanics`)."""
        return self._kernel

    @property
    def constants(self):
        """The load's :class:`~components.kernels.mechanics.LoadConstants`."""
        return self._c

    @property
    def state_record(self):
        """The kernel's record of the load's state
        (:class:`~components.kernels.mechanics.LoadState`), shared with a
        :class:`~components.kernels.mechanics.LoadStepper`."""
        return self._st

    def force(self, tool_x, tool_y, tool_vx, tool_vy) -> tuple[float, float]:
        """Tool-point force (N, base frame)."""
        _, ty, _, tvy = _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        return 0.0, self._kernel.load_force_y(self._c, self._st, ty, tvy)

    def step(self, h, tool_x, tool_y, tool_vx, tool_vy) -> None:
        """Nothing to advance."""

    def step_mean(self, h, tool_x, tool_y, tool_vx, tool_vy) -> tuple[float, float]:
        """Advance over ``h`` (s) like :meth:`step`; return the mean force over the step (N).

        The mean is the trapezoid of the forces at the start and at the end of the step with
        the tool moving on at its velocity: the impulse the mechanism receives over the step,
        divided by the step - the force a co-simulation master should hold on the mechanics'
        input (a load force sampled at the step start lags the motion by half a step).
        """
        tx, ty, tvx, tvy = _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        self._check_step(h)
        _check_tool(tx + tvx * h, ty + tvy * h, tvx, tvy)  # where the step ends
        st = self._st
        bad = self._kernel.load_step_mean(self._c, st, h, tx, ty, tvx, tvy)
        if bad == 1:
            raise FloatingPointError(f"pallet step produced a non-finite state "
                                     f"({st.y_bad!r}, {st.v_bad!r})")
        if bad:
            raise FloatingPointError(f"{type(self).__name__}: the mean force over the step "
                                     f"of {h!r} s is not finite")
        return st.f_mean_x, st.f_mean_y

    def _check_step(self, h) -> None:
        """Check a step size (a load with its own states needs a positive one)."""

    def get_state(self) -> tuple:
        return ()

    def set_state(self, state) -> None:
        if len(state) != 0:
            raise InputRangeError(f"{type(self).__name__} has no states, got {len(state)}")


class ChainLoad(NoLoad):
    """A heavy chain hanging from the tool point, its lower part lying on the ground.

    Lifted length ``l = clip(tool_y - ground_y, 0, length)``; force ``(0, -density g l)``
    (:func:`components.kernels.mechanics.chain_force`). The lifted part hangs vertically below
    the tool and its kinetic energy is neglected (quasi-static), so the force is conservative
    with potential ``U = density g l^2/2`` (plus ``density g length (h - length)`` above full
    lift), the potential energy of the lifted links.
    """

    kind_code = LOAD_CHAIN

    def __init__(self, params: ChainParams | None = None, native: bool | None = None):
        self.params = params or ChainParams()
        super().__init__(native)

    def _constants(self) -> tuple:
        p = self.params
        return (p.g, p.density, p.length, p.ground_y) + (0.0,) * 8 + (1.0,)

    def lifted_length(self, tool_y: float) -> float:
        """Lifted chain length (m) for tool height ``tool_y`` (m, base frame)."""
        p = self.params
        return min(max(tool_y - p.ground_y, 0.0), p.length)

    def vertical_force(self, tool_y: float) -> float:
        """The vertical tool-point force (N, <= 0) at the tool height ``tool_y``; unchecked."""
        return self._kernel.chain_force(self._c, tool_y)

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
    Both forces are continuous in the state (:func:`components.kernels.mechanics.
    pallet_tension`, :func:`~components.kernels.mechanics.pallet_ground`).
    """

    kind_code = LOAD_PALLET

    def __init__(self, params: PalletParams | None = None, state=None,
                 native: bool | None = None):
        self.params = params or PalletParams()
        p = self.params
        self.y_rest = p.ground_y + p.eye_height
        self.y_static = self.y_rest - p.mass * p.g / p.ground_k
        self._state0 = (self.y_static, 0.0) if state is None else self._checked(state)
        super().__init__(native)

    def _constants(self) -> tuple:
        p = self.params
        cg = 2.0 * p.ground_zeta * math.sqrt(p.ground_k * p.mass)
        return (p.g, 0.0, 0.0, p.ground_y, p.mass, p.k, p.c, p.rest_length, self.y_rest,
                p.ground_k, cg, p.ground_ramp, p.max_substep)

    def _start(self) -> tuple[float, float]:
        return self._state0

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
        return self._st.y, self._st.v

    def set_state(self, state) -> None:
        """Restore ``(y, v)``; checked."""
        self._st.y, self._st.v = self._checked(state)

    @property
    def lifted(self) -> bool:
        """True when the pallet is off the ground."""
        return self._st.y > self.y_rest

    # ---------------------------------------------------------------- physics
    def tension(self, tool_y: float, tool_vy: float, y: float, v: float) -> float:
        """Leash tension (N, >= 0) for tool and pallet heights/velocities."""
        return self._kernel.pallet_tension(self._c, tool_y, tool_vy, y, v)

    def ground_force(self, y: float, v: float) -> float:
        """Ground contact force on the pallet (N, >= 0, upwards)."""
        return self._kernel.pallet_ground(self._c, y, v)

    def rhs(self, state, tool_y: float, tool_vy: float) -> tuple[float, float]:
        """``(dy/dt, dv/dt)`` of the pallet (continuous in the state)."""
        y, v = state
        return v, self._kernel.pallet_accel(self._c, tool_y, tool_vy, y, v)

    def energy(self, tool_y: float) -> float:
        """Pallet kinetic + potential (height above O0) + leash and contact elastic energy (J)."""
        p = self.params
        y, v = self.get_state()
        s = max(tool_y - y - p.rest_length, 0.0)
        pen = max(self.y_rest - y, 0.0)
        return (0.5 * p.mass * v ** 2 + p.mass * p.g * y + 0.5 * p.k * s * s
                + 0.5 * p.ground_k * pen * pen)

    def _check_step(self, h) -> None:
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0.0):
            raise InputRangeError(f"pallet step size h = {h!r} s must be positive")

    def step(self, h, tool_x, tool_y, tool_vx, tool_vy) -> None:
        """Advance the pallet by ``h`` (s), the tool moving at constant velocity over the step.

        Fixed RK4 sub-steps of at most ``max_substep`` (the contact mode, 141 rad/s and
        critically damped, is well inside RK4's stability region at 0.5 ms):
        :func:`components.kernels.mechanics.load_advance`.
        """
        _, ty, _, tvy = _check_tool(tool_x, tool_y, tool_vx, tool_vy)
        self._check_step(h)
        st = self._st
        if self._kernel.load_advance(self._c, st, h, ty, tvy):
            raise FloatingPointError(f"pallet step produced a non-finite state "
                                     f"({st.y_bad!r}, {st.v_bad!r})")


_KINDS = {"none": NoLoad, "chain": ChainLoad, "pallet": PalletLoad}
#: Names of the loads (the Payload FMU's parameter ``kind``).
LOAD_KINDS = tuple(_KINDS)


def make_load(kind: str, params=None, native: bool | None = None):
    """Load by name: ``"none"``, ``"chain"`` or ``"pallet"`` (the Payload FMU's parameter);
    ``native`` as in :class:`NoLoad`."""
    if kind not in _KINDS:
        raise ValueError(f"unknown load kind {kind!r}; known: {', '.join(LOAD_KINDS)}")
    if kind == "none":
        return NoLoad(native)
    return _KINDS[kind](params, native=native)
