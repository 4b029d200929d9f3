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
stiffness in the implicit matrix, see :func:`ros2_step`). About 80 us per 1 ms step in Python,
3 us in its compiled transcription (``components/kernels.c``, the same results to the last bit;
``benchmarks/bench_mechanics.py``).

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
from ..parameters.mechanics import ArmParams
from ..parameters.names import CYLINDERS
from .dynamics import DynamicModel, dynamic_model, potential_energy, terms
from .endstops import end_stop_kernel
from .friction import friction_constants, friction_kernel
from .kinematics import check_strokes, joint_maps, tool_kernel

_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


class ArmModel:
    """Everything the kernels need, precomputed from :class:`ArmParams` (use :func:`arm_model`)."""

    def __init__(self, params: ArmParams):
        self.params = params
        self.dm: DynamicModel = dynamic_model(params)
        self.fric = tuple(friction_constants(f) for f in params.friction)
        es = params.end_stops
        self.stops = tuple((es.lower, hi, es.k, 2.0 * es.zeta * math.sqrt(es.k), es.ramp)
                           for hi in params.stop_upper)
        self.valid = params.valid_range
        self.max_substep = params.integration.max_substep
        self._blocks: dict[int, object] = {}

    def block(self, lib):
        """The constants in the layout of ``kernels.c`` (``A_*``), as a block of ``lib``."""
        key = id(lib)
        b = self._blocks.get(key)
        if b is None:
            dm, km = self.dm, self.dm.km
            values = [km.k1, km.c1, km.psi1, km.k2, km.c2, km.psi2, *km.dmin, km.a1, km.a4,
                      km.h2_k, km.h2_c, km.h3_off, km.fo_k, km.fo_c, km.p31_k, km.p31_c,
                      km.p32_k, km.p32_c, km.th4_off,
                      dm.m1, dm.m2, dm.m3, dm.m4, dm.u1, dm.w1, dm.cm2, dm.cm3x, dm.cm3y,
                      *dm.cx, *dm.cy, dm.I1, dm.I23, dm.I4, dm.g]
            for fc in self.fric:
                values.extend(fc)
            for st in self.stops:
                values.extend(st)
            for lo_hi in self.valid:
                values.extend(lo_hi)
            values.append(_GAMMA)
            b = self._blocks[key] = (lib, lib.block([float(a) for a in values]))
        return b[1]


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


def _forces(am: ArmModel, x, v, f, ft, on=(False, False, False, False), pre=None):
    """Mass matrix, net generalised force and the stiff diagonal parts (unchecked kernel).

    ``on[i]`` forces the end-stop stiffness and damping of cylinder ``i`` into the returned
    stiff parts even when the stop is not engaged at ``x`` (used when a sub-step reaches it).
    ``pre`` is ``terms(am.dm, *x, *v)`` when the caller already has it.
    """
    M, hv, G, jt = pre if pre is not None else terms(am.dm, *x, *v)
    fx, fy = ft
    r = [0.0] * 4
    bd = [0.0] * 4
    kd = [0.0] * 4
    fric = am.fric
    stops = am.stops
    for i in range(4):
        xi, vi = x[i], v[i]
        ff, slope = friction_kernel(fric[i], vi)
        lo, hi, k, c, ramp = stops[i]
        if on[i] or not lo <= xi <= hi:
            c *= math.sqrt(M[i][i])
        fes, ke, ce = end_stop_kernel(xi, vi, lo, hi, k, c, ramp)
        if on[i]:
            ke, ce = k, c
        jx, jy = jt[i]
        r[i] = f[i] + jx * fx + jy * fy - hv[i] - G[i] - ff + fes
        bd[i] = slope + ce
        kd[i] = ke
    return M, r, bd, kd


def _chol(A):
    """Cholesky factor (lower, nested lists) of a 4x4 SPD matrix."""
    a00 = math.sqrt(A[0][0])
    l10 = A[1][0] / a00
    l20 = A[2][0] / a00
    l30 = A[3][0] / a00
    a11 = math.sqrt(A[1][1] - l10 * l10)
    l21 = (A[2][1] - l20 * l10) / a11
    l31 = (A[3][1] - l30 * l10) / a11
    a22 = math.sqrt(A[2][2] - l20 * l20 - l21 * l21)
    l32 = (A[3][2] - l30 * l20 - l31 * l21) / a22
    a33 = math.sqrt(A[3][3] - l30 * l30 - l31 * l31 - l32 * l32)
    return (a00, l10, l20, l30, a11, l21, l31, a22, l32, a33)


def _chol_solve(L, b):
    a00, l10, l20, l30, a11, l21, l31, a22, l32, a33 = L
    y0 = b[0] / a00
    y1 = (b[1] - l10 * y0) / a11
    y2 = (b[2] - l20 * y0 - l21 * y1) / a22
    y3 = (b[3] - l30 * y0 - l31 * y1 - l32 * y2) / a33
    z3 = y3 / a33
    z2 = (y2 - l32 * z3) / a22
    z1 = (y1 - l21 * z2 - l31 * z3) / a11
    z0 = (y0 - l10 * z1 - l20 * z2 - l30 * z3) / a00
    return (z0, z1, z2, z3)


def accel_kernel(am: ArmModel, x, v, f, ft):
    """Stroke accelerations (m/s^2) at state ``(x, v)`` under held forces; unchecked."""
    M, r, _, _ = _forces(am, x, v, f, ft)
    return _chol_solve(_chol(M), r)


def _engaged(am: ArmModel, x):
    return tuple(not (st[0] <= xi <= st[1]) for xi, st in zip(x, am.stops, strict=True))


def ros2_step(am: ArmModel, x, v, f, ft, h, pre=None):
    """One ROS2 sub-step of length ``h`` (s); returns new ``(x, v)`` tuples. Unchecked kernel.

    The stiff matrix holds the end-stop stiffness of every cylinder that is on its stop at the
    start, at the stage point or at the end of the sub-step; when the stage point or the end
    reaches a stop that the first pass did not include, the sub-step is recomputed with it
    (at most once). Without this the stop would enter only through the explicit stage-2 force
    and a 1e8 N/m spring would be integrated explicitly at 1 ms. ``pre`` is
    ``terms(am.dm, *x, *v)`` if the caller has it (computed here otherwise, once for both
    passes).
    """
    on = _engaged(am, x)
    if pre is None:
        pre = terms(am.dm, *x, *v)
    for _ in range(2):
        xn, vn, x2 = _ros2_pass(am, x, v, f, ft, h, on, pre)
        need = tuple(a or b or c for a, b, c in zip(on, _engaged(am, x2), _engaged(am, xn),
                                                     strict=True))
        if need == on:
            break
        on = need
    return xn, vn


def _ros2_pass(am: ArmModel, x, v, f, ft, h, on, pre):
    gh = _GAMMA * h
    M, r, bd, kd = _forces(am, x, v, f, ft, on, pre)
    W = [row[:] for row in M]
    for i in range(4):
        W[i][i] += gh * bd[i] + gh * gh * kd[i]
    L = _chol(W)
    kv1 = _chol_solve(L, [r[i] - gh * kd[i] * v[i] for i in range(4)])
    kx1 = [v[i] + gh * kv1[i] for i in range(4)]
    x2 = [x[i] + h * kx1[i] for i in range(4)]
    v2 = [v[i] + h * kv1[i] for i in range(4)]
    M2, r2, _, _ = _forces(am, x2, v2, f, ft)
    a2 = _chol_solve(_chol(M2), r2)
    d = [a2[i] - 2.0 * kv1[i] for i in range(4)]
    rx2 = [v2[i] - 2.0 * kx1[i] for i in range(4)]
    rhs = [M[i][0] * d[0] + M[i][1] * d[1] + M[i][2] * d[2] + M[i][3] * d[3]
           - gh * kd[i] * rx2[i] for i in range(4)]
    kv2 = _chol_solve(L, rhs)
    xn = tuple(x[i] + h * (1.5 * kx1[i] + 0.5 * (rx2[i] + gh * kv2[i])) for i in range(4))
    vn = tuple(v[i] + h * (1.5 * kv1[i] + 0.5 * kv2[i]) for i in range(4))
    return xn, vn, x2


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
    _, _, g, jt = terms(am.dm, *x, 0.0, 0.0, 0.0, 0.0)
    fx, fy = f_tool
    return tuple(g[i] - (jt[i][0] * fx + jt[i][1] * fy) for i in range(4))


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
        self._lib = _native.select(native)
        self._cam = self._am.block(self._lib) if self._lib is not None else None
        self._out = None     # outputs() of the present state, when the compiled step made them
        self._x = check_strokes(self.DEFAULT_X0 if x0 is None else x0, self.params,
                                "initial stroke")
        self._v = (0.0,) * 4 if v0 is None else _check_vec(v0, 4, "initial velocity", "m/s")
        self._terms = None   # terms(dm, *x, *v) of the present state, when computed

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
        self._x = check_strokes(s[:4], self.params, "stroke")
        self._v = s[4:]
        self._terms = None
        self._out = None

    @property
    def native(self) -> bool:
        """Whether this arm steps with the compiled kernel."""
        return self._lib is not None

    # ------------------------------------------------------------------ outputs
    def joint_coordinates(self) -> np.ndarray:
        """``q = (theta1 rad, theta2 rad, d3 m, theta4 rad)`` (eq. A.28)."""
        r = joint_maps(self._am.dm.km, *self._x)
        return np.array([r[0], r[3], r[6], r[7]])

    @property
    def q(self) -> np.ndarray:
        """Joint coordinates, see :meth:`joint_coordinates`."""
        return self.joint_coordinates()

    def tool(self) -> tuple[float, float, float, float]:
        """Tool point (O4) ``(x, y, vx, vy)`` in the base frame (m, m/s)."""
        return tool_kernel(self._am.dm.km, *self._x, *self._v)

    def outputs(self) -> tuple[float, ...]:
        """All outputs of the BackhoeMechanics FMU in one tuple (for batch transfer).

        ``(x0..x3 [m], v0..v3 [m/s], theta1 [rad], theta2 [rad], d3 [m], theta4 [rad],
        tool_x [m], tool_y [m], tool_vx [m/s], tool_vy [m/s])``.
        """
        if self._out is not None:
            return self._out
        km = self._am.dm.km
        r = joint_maps(km, *self._x)
        return self._x + self._v + (r[0], r[3], r[6], r[7]) + tool_kernel(km, *self._x, *self._v)

    def holding_forces(self, f_tool=(0.0, 0.0)) -> tuple[float, float, float, float]:
        """Cylinder forces (N) that hold the arm at rest here, see :func:`holding_forces`.

        ``G`` and ``J_t`` come from the dynamic terms of the present state, which the next
        :meth:`step` starts from: reading the holding forces every step costs nothing extra.
        """
        if self._lib is not None:
            return self._lib.arm_holding(self._cam, self._x + self._v, float(f_tool[0]),
                                         float(f_tool[1]))
        _, _, g, jt = self._current_terms()
        fx, fy = f_tool
        return tuple(g[i] - (jt[i][0] * fx + jt[i][1] * fy) for i in range(4))

    def _current_terms(self):
        if self._terms is None:
            self._terms = terms(self._am.dm, *self._x, *self._v)
        return self._terms

    def energy(self) -> tuple[float, float]:
        """``(kinetic, potential)`` energy (J); potential zero at the height of O0."""
        M, _, _, _ = terms(self._am.dm, *self._x, *self._v)
        v = self._v
        kin = 0.5 * sum(v[i] * M[i][j] * v[j] for i in range(4) for j in range(4))
        return kin, potential_energy(self._am.dm, *self._x)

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
        """:meth:`step` without argument checks.

        ``f`` (4) and ``ft`` (2) must be plain Python floats: numpy scalars work but make the
        step about 1.7 times slower.
        """
        am = self._am
        n = max(1, math.ceil(h / am.max_substep - 1e-9))
        hs = h / n
        if self._lib is not None:
            self._step_native(f, ft, hs, n)
            return
        x, v = self._x, self._v
        pre = self._terms
        for _ in range(n):
            x, v = ros2_step(am, x, v, f, ft, hs, pre)
            pre = None
        if not all(math.isfinite(a) for a in x + v):
            self._refuse(x + v, f, ft)
        valid = am.valid
        if any(not (valid[i][0] <= x[i] <= valid[i][1]) for i in range(4)):
            x = list(x)
            v = list(v)
            for i in range(4):
                lo, hi = valid[i]
                if x[i] < lo:
                    x[i], v[i] = lo, max(v[i], 0.0)
                elif x[i] > hi:
                    x[i], v[i] = hi, min(v[i], 0.0)
            x, v = tuple(x), tuple(v)
        self._x, self._v = x, v
        self._terms = None

    def _refuse(self, state, f, ft):
        raise FloatingPointError(f"arm step produced a non-finite state {tuple(state)} from "
                                 f"{self._x + self._v} with forces {f}, {ft}")

    def _step_native(self, f, ft, hs: float, n: int) -> None:
        """:meth:`step_unchecked` in ``bh_arm_step`` (kernels.c): the same operations in C."""
        r = self._lib.arm_step(self._cam, self._x + self._v, (*f, *ft), hs, n)
        if r[0]:
            self._refuse(r[1:9], f, ft)
        self._out = out = r[1:]
        self._x = out[0:4]
        self._v = out[4:8]
        self._terms = None
