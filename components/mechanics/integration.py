"""Equations of motion in cylinder space and their fixed-step integration.

State: strokes ``x`` (m) and stroke velocities ``v`` (m/s) of boom, dipper, extender, bucket.
Dynamics (eq. 2.35 with friction of eq. 7.39 and end stops)::

    xdot = v
    M(x) vdot = f_cyl + J_t(x)^T f_tool - h(x, v) - G(x) - F_f(v) + F_es(x, v)

Integration scheme
------------------
:meth:`Arm.step` advances one communication step ``h`` (inputs held) with ``n = ceil(h /
max_substep)`` sub-steps (one per 1 ms by default) of the two-stage, second-order Rosenbrock
W-method ROS2 (Verwer, Spee, Blom, Hundsdorfer 1999)::

    (I - g h J) k1 = F(y_n)
    (I - g h J) k2 = F(y_n + h k1) - 2 k1,      g = 1 + 1/sqrt(2)
    y_{n+1} = y_n + h (3 k1 + k2) / 2

ROS2 is second order for *any* matrix ``J``, and L-stable when ``J`` is the exact Jacobian. Here
``J`` holds only the stiff, diagonal cylinder-space parts: the friction slope (up to
``(F_c + F_s)/c2 = 1.8e7 N s/m`` on the boom) and the end-stop stiffness and damping
(``1e8 N/m``). Eliminating the position stage, each stage solves one 4x4 SPD system
``(M + g h B + g^2 h^2 K) kv = ...`` (Cholesky, factored once per sub-step); the stage-2 force
needs one more solve with ``M(x2)``. The cost is therefore bounded: two evaluations of
``M, h, G`` and three 4x4 Cholesky solves per sub-step, all in plain floats (no numpy in the hot
loop), and twice that in a sub-step that reaches an end stop (it is recomputed with the stop's
stiffness in the implicit matrix, see :func:`ros2_step`). The arithmetic is
:mod:`components.kernels.mechanics` (``ros2_step``, ``arm_step``): about 65 us per 1 ms step
interpreted, 2 us compiled from the same file (:mod:`components.native`; the same results to
the last bit).

Why not explicit RK4: with ``c2 = 2 mm/s`` the friction time constant of the extender is
``362 kg / 3.7e6 N s/m = 0.1 ms`` and the end-stop period 0.4 ms, which would need 10-20
explicit sub-steps per millisecond. The accuracy target (halving the internal step changes the
positions by < 1 um over a dipper trajectory) is checked in ``tests/test_mechanics_integration.py``.

A last guard keeps every stroke inside ``ArmParams.valid_range`` (clamping position and
velocity); with the stops of :class:`EndStopParams` it only acts for forces of order
``k * margin = 1e6 N``, beyond any hydraulic force of the rig.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .. import native as _native
from ..errors import InputRangeError
from ..kernels import mechanics as _k
from ..parameters.mechanics import ArmParams
from ..parameters.names import CYLINDERS
from .constants import (
    GAMMA,
    DynamicModel,
    arm_constants,
    dynamic_model,
    end_stop_constants,
    friction_constants,
)
from .kinematics import check_strokes

#: the exceptions the interpreted kernels raise where the compiled ones produce a non-finite
#: number (a square root of a negative number, a division by zero)
KERNEL_FAILURES = (ValueError, ZeroDivisionError, OverflowError)


class ArmModel:
    """Everything the kernels need, precomputed from :class:`ArmParams` (use :func:`arm_model`)."""

    def __init__(self, params: ArmParams):
        self.params = params
        self.dm: DynamicModel = dynamic_model(params)
        self.fric = friction_constants(params)
        self.stops = end_stop_constants(params)
        self.valid = params.valid_range
        self.max_substep = params.integration.max_substep
        self.gamma = GAMMA

    def constants(self, kernel=_k):
        """The kernels' :class:`~components.kernels.mechanics.ArmConstants` for the kernel
        module ``kernel`` (the Python form by default)."""
        return arm_constants(self.params, kernel)


@lru_cache(maxsize=16)
def arm_model(params: ArmParams) -> ArmModel:
    """Cached :class:`ArmModel` of a parameter set."""
    return ArmModel(params)


def _as_model(model) -> ArmModel:
    if isinstance(model, ArmModel):
        return model
    if model is None:
        return arm_model(ArmParams())
    if isinstance(model, ArmParams):
        return arm_model(model)
    raise TypeError(f"expected ArmParams or ArmModel, got {type(model).__name__}")


def _work(kernel, x, v, f=(0.0, 0.0, 0.0, 0.0), ft=(0.0, 0.0)):
    w = kernel.ArmWork()
    w.x = list(x)
    w.v = list(v)
    w.f = list(f)
    w.fx = ft[0]
    w.fy = ft[1]
    return w


def accel_kernel(am: ArmModel, x, v, f, ft, kernel=_k):
    """Stroke accelerations (m/s^2) at state ``(x, v)`` under held forces; unchecked
    (:func:`components.kernels.mechanics.accel`)."""
    w = _work(kernel, x, v, f, ft)
    kernel.accel(am.constants(kernel), w)
    return tuple(w.acc)


def _check_vec(vals, n, what, unit):
    try:
        out = tuple(float(a) for a in vals)
    except (TypeError, ValueError) as exc:
        raise InputRangeError(f"{what}: expected {n} numbers ({unit}), got {vals!r}") from exc
    if len(out) != n:
        raise InputRangeError(f"{what}: expected {n} numbers ({unit}), got {len(out)}")
    for i, a in enumerate(out):
        if not math.isfinite(a):
            name = {4: CYLINDERS, 2: ("x", "y")}.get(n, CYLINDERS * 2)[i]
            raise InputRangeError(f"{what} of {name} = {a!r} {unit} is not finite")
    return out


def arm_rhs(x, v, f_cyl, f_tool=(0.0, 0.0), model=None):
    """Right-hand side ``(xdot, vdot)`` of the arm, for a monolithic ODE integrator.

    The same physics as :meth:`Arm.step`: eq. 2.35 with friction (eq. 7.39) and end stops.

    Parameters
    ----------
    x, v : sequence of 4 floats
        Strokes (m) and stroke velocities (m/s).
    f_cyl : sequence of 4 floats
        Cylinder forces on the mechanism (N, positive extending).
    f_tool : (float, float)
        External force on the tool point in the base frame (N).
    model : ArmParams or ArmModel, optional
        Parameters, or their precomputed :class:`ArmModel` (faster).

    Returns
    -------
    xdot, vdot : ndarray (4,)
        m/s and m/s^2. Unchecked (fast); strokes a little outside the valid range give finite
        values (the maps are clipped), never NaN.
    """
    am = _as_model(model)
    xs = tuple(float(a) for a in x)
    vs = tuple(float(a) for a in v)
    a = accel_kernel(am, xs, vs, tuple(float(a) for a in f_cyl),
                     (float(f_tool[0]), float(f_tool[1])))
    return np.array(vs), np.array(a)


def holding_forces(x, f_tool=(0.0, 0.0), model=None) -> tuple[float, float, float, float]:
    """Cylinder forces (N) that hold the arm at rest at strokes ``x`` under the tool force.

    At rest eq. 2.35 reduces to ``f_cyl + J_t(x)^T f_tool - G(x) = 0``, so the holding forces
    are ``G(x) - J_t(x)^T f_tool``: the static load each cylinder carries. Unchecked (fast);
    ``model`` as in :func:`arm_rhs`.
    """
    am = _as_model(model)
    w = _work(_k, x, (0.0, 0.0, 0.0, 0.0), ft=f_tool)
    _k.holding(am.constants(), w)
    return tuple(w.acc)


class Arm:
    """The arm's state in cylinder space with a fixed-cost step.

    Parameters
    ----------
    params : ArmParams, optional
        Defaults to the thesis values.
    x0 : sequence of 4 floats, optional
        Initial strokes (m); default :attr:`DEFAULT_X0`. Checked against the valid range.
    v0 : sequence of 4 floats, optional
        Initial stroke velocities (m/s); default zero.
    native : bool, optional
        Step with the compiled kernel (:mod:`components.native`, the same numbers to the last
        bit) or the Python one; ``None`` (default) takes the compiled one when it is available
        and ``BACKHOE_NATIVE`` is not 0, ``True`` requires it.
    """

    #: default posture: boom 0.3 m, dipper 0.5 m (start of the Chapter 5 dipper trajectories),
    #: extender retracted, bucket 0.3 m
    DEFAULT_X0 = (0.3, 0.5, 0.0, 0.3)

    def __init__(self, params: ArmParams | None = None, x0=None, v0=None,
                 native: bool | None = None):
        self.params = params or ArmParams()
        self._am = arm_model(self.params)
        self._kernel = _native.kernels("mechanics", native)
        self._c = self._am.constants(self._kernel)
        # the state (x, v) lives in the kernel's work record, which an ArmStepper (the
        # mechanics FMU's step without Python) steps as well
        self._w = self._kernel.ArmWork()
        self._put(check_strokes(self.DEFAULT_X0 if x0 is None else x0, self.params,
                                "initial stroke"),
                  (0.0,) * 4 if v0 is None else _check_vec(v0, 4, "initial velocity", "m/s"))

    def _put(self, x, v) -> None:
        w = self._w
        w.x = list(x)
        w.v = list(v)
        w.out_ok = 0

    @property
    def _x(self) -> tuple[float, ...]:
        return tuple(self._w.x)

    @property
    def _v(self) -> tuple[float, ...]:
        return tuple(self._w.v)

    @property
    def work(self):
        """The kernel's work record (:class:`~components.kernels.mechanics.ArmWork`) that
        holds the arm's state ``(x, v)``, shared with an
        :class:`~components.kernels.mechanics.ArmStepper`."""
        return self._w

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> np.ndarray:
        """Strokes (m), boom, dipper, extender, bucket."""
        return np.array(self._x)

    @property
    def v(self) -> np.ndarray:
        """Stroke velocities (m/s)."""
        return np.array(self._v)

    def get_state(self) -> tuple[float, ...]:
        """``(x0..x3, v0..v3)`` as plain floats (for FMU state get/set and rollback)."""
        return self._x + self._v

    def set_state(self, state) -> None:
        """Restore a state from :meth:`get_state` (8 numbers); checked."""
        s = _check_vec(state, 8, "arm state", "m or m/s")
        self._put(check_strokes(s[:4], self.params, "stroke"), s[4:])

    @property
    def native(self) -> bool:
        """Whether this arm steps with the compiled kernel."""
        return _native.is_compiled(self._kernel)

    @property
    def kernel(self):
        """The kernel module this arm computes with (:mod:`components.kernels.mechanics`, in
        the Python or the compiled form)."""
        return self._kernel

    @property
    def constants(self):
        """The arm's :class:`~components.kernels.mechanics.ArmConstants` for :attr:`kernel`."""
        return self._c

    def _load(self, f=(0.0, 0.0, 0.0, 0.0), ft=(0.0, 0.0)):
        """The work record (with the present state) and the forces ``f``, ``ft``."""
        w = self._w
        w.f = list(f)
        w.fx = ft[0]
        w.fy = ft[1]
        return w

    # ------------------------------------------------------------------ outputs
    def joint_coordinates(self) -> np.ndarray:
        """``q = (theta1 rad, theta2 rad, d3 m, theta4 rad)`` (eq. A.28)."""
        return np.array(self.outputs()[8:12])

    @property
    def q(self) -> np.ndarray:
        """Joint coordinates, see :meth:`joint_coordinates`."""
        return self.joint_coordinates()

    def tool(self) -> tuple[float, float, float, float]:
        """Tool point (O4) ``(x, y, vx, vy)`` in the base frame (m, m/s)."""
        return self.outputs()[12:16]

    def outputs(self) -> tuple[float, ...]:
        """All outputs of the BackhoeMechanics FMU in one tuple (for batch transfer).

        ``(x0..x3 [m], v0..v3 [m/s], theta1 [rad], theta2 [rad], d3 [m], theta4 [rad],
        tool_x [m], tool_y [m], tool_vx [m/s], tool_vy [m/s])``.
        """
        w = self._w
        if not w.out_ok:
            self._kernel.outputs(self._c, w)
        return tuple(w.out)

    def holding_forces(self, f_tool=(0.0, 0.0)) -> tuple[float, float, float, float]:
        """Cylinder forces (N) that hold the arm at rest here, see :func:`holding_forces`."""
        w = self._load(ft=(float(f_tool[0]), float(f_tool[1])))
        self._kernel.holding(self._c, w)
        return tuple(w.acc)

    def energy(self) -> tuple[float, float]:
        """``(kinetic, potential)`` energy (J); potential zero at the height of O0."""
        K = self._kernel
        T = K.Terms()
        x, v = self._x, self._v
        K.terms(self._c, *x, *v, T)
        M = T.M
        kin = 0.5 * sum(v[i] * M[4 * i + j] * v[j] for i in range(4) for j in range(4))
        return kin, K.potential(self._c, *x, T)

    # ------------------------------------------------------------------ stepping
    def step(self, f_cyl, f_tool=(0.0, 0.0), h: float = 1e-3) -> None:
        """Advance by ``h`` (s) with cylinder forces ``f_cyl`` (N) and tool force held constant.

        Raises
        ------
        InputRangeError
            Non-finite forces, or ``h`` not a positive finite number.
        """
        f = _check_vec(f_cyl, 4, "cylinder force", "N")
        ft = _check_vec(f_tool, 2, "tool force", "N")
        if not (isinstance(h, (int, float)) and math.isfinite(h) and 0.0 < h <= 1.0):
            raise InputRangeError(f"arm step size h = {h!r} s must be in (0, 1] s")
        self.step_unchecked(f, ft, float(h))

    def step_unchecked(self, f, ft, h: float) -> None:
        """:meth:`step` without argument checks (:func:`components.kernels.mechanics.arm_step`:
        ``n = ceil(h / max_substep)`` ROS2 sub-steps, then the valid-range guard).

        ``f`` (4) and ``ft`` (2) must be plain Python floats: numpy scalars work but make the
        step slower.
        """
        n = max(1, math.ceil(h / self._am.max_substep - 1e-9))
        w = self._load(f, ft)
        before = self._x + self._v
        try:
            bad = self._kernel.arm_step(self._c, w, h / n, n)
        except KERNEL_FAILURES as exc:
            self._put(before[:4], before[4:])   # the interpreted sub-steps stopped midway
            raise FloatingPointError(f"arm step failed ({exc}) from {before} with "
                                     f"forces {f}, {ft}") from None
        if bad:
            raise FloatingPointError(f"arm step produced a non-finite state "
                                     f"{tuple(w.xn) + tuple(w.vn)} from {before} "
                                     f"with forces {f}, {ft}")
