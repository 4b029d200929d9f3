"""One valve + asymmetric cylinder drive: spool dynamics, orifices and chamber continuity.

Physics (thesis readings of ``docs/model-notes.md``):

- spool: :mod:`components.valve` (Appendix B), command delayed by the valve's pure delay plus the
  optional command delay of section 3.2;
- chambers (eqs. 2.40, 2.41)::

      P_A' = beta(P_A)/V_A (Q_A + Q_Le - A_A x_p' + Q_rA)
      P_B' = beta(P_B)/V_B (Q_B - Q_Le + A_B x_p' + Q_rB)

  with ``Q_Le = C_Le (P_B - P_A)``, ``V_A = max(V_A0 + A_A x_p, V_min)``,
  ``V_B = max(V_B0 - A_B x_p, V_min)``, ``beta`` of eqs. 2.43-2.45 and ``Q_r`` the flows of a port
  relief valve (above ``p_relief``) and an anti-cavitation check valve (below
  ``p_anticavitation``), both to/from tank with ``relief_conductance``;
- output force on the mechanism ``f = P_A A_A - P_B A_B`` and the flow drawn from supply.

Fixed-step integration (:meth:`ValveCylinder.step`)
----------------------------------------------------
The chamber equations are stiff: near zero pressure drop a fully open valve and a small chamber
give time constants ``V / (beta dQ/dP)`` down to about 0.1 ms, ten times shorter than the 1 ms
exchange step. Each step of length ``H`` is split into ``n = ceil(H / h_max)`` equal sub-steps
(default ``h_max`` = 0.25 ms, so four per 1 ms step; any ``H > 0`` is accepted; measured
   against a tight Radau solution of the same equations the error is first order in ``h_max``:
   about 0.8 bar RMS in the chamber pressures for +-40 % command reversals every 0.2 s at
   0.25 ms, 1.6 bar at 0.5 ms). In each sub-step

1. the spool advances with its exact zero-order-hold discretisation (command held);
2. the opening uses the mid-sub-step spool position; the volumes use the piston position
   extrapolated to mid-sub-step with the (held) input velocity;
3. each chamber pressure takes one *linearly implicit* (Rosenbrock-Euler) step,
   ``dP = h f(P) / (1 - h df/dP)``, where ``df/dP`` holds the orifice and relief slopes. It is
   L-stable, so the stiff orifice modes are damped however large ``h`` is, it is exact in the
   steady state (``f = 0`` gives ``dP = 0``: a locked drive does not drift), and it costs one
   function evaluation - a fixed, bounded cost per step;
4. the flows reported for the sub-step are the linearised end-of-sub-step flows
   ``Q(P) + Q'(P) dP``, exactly those that moved the pressure. The volume drawn from supply, the
   volume returned to tank and the compressed volume therefore balance to round-off.

Leakage across the piston is treated explicitly (its time constant is tens of seconds).
Pressures are finally limited to ``[p_floor, p_ceiling]``; any volume removed by that hard limit
is booked as relief flow, so the balance still closes.

The step - the delayed commands and the sub-step loop - is
:func:`components.kernels.hydraulics.drive_advance` (the sub-steps:
:func:`~components.kernels.hydraulics.drive_step`), on the drive's state kept in the kernel's
``DriveState``; compiled from the same
file (:mod:`components.native`) when available: the same results to the last bit, about a
twelfth of the time per step.

The continuous right-hand side :meth:`ValveCylinder.derivatives`
(:func:`components.kernels.hydraulics.drive_rates`) describes the same physics for the
monolithic reference simulation, which integrates it with a tight implicit solver and applies
the delays to its zero-order-hold command record.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from . import native as _native
from .errors import InputRangeError, finite
from .fluid import BulkModulus, fluid_constants
from .kernels import state_field
from .parameters.hydraulics import DriveParams, drive_params
from .valve import OrificeModel, discretise, opening, spool_state_space

#: the exceptions the interpreted kernels raise where the compiled ones produce a non-finite
#: number (a division by zero, an overflow)
KERNEL_FAILURES = (ValueError, ZeroDivisionError, OverflowError)

_FMAX = sys.float_info.max
_FMIN = -_FMAX

DEFAULT_H_MAX = 0.25e-3
"""Default longest internal sub-step of the drive (s)."""


def _finite(name: str, what: str, value: float) -> float:
    return finite(value, f"drive {name}: {what}")


class ValveCylinder:
    """A valve-cylinder drive with its state, a checked fixed-step ``step`` and a continuous RHS.

    Parameters
    ----------
    params : DriveParams or str
        Parameter set, or the name of a thesis drive (boom, dipper, extender, bucket).
    h_max : float
        Longest internal sub-step (s); see the module docstring.
    native : bool, optional
        Step with the compiled kernel (:mod:`components.native`, the same numbers to the last
        bit) or the Python one; ``None`` (default) takes the compiled one when it is available
        and ``BACKHOE_NATIVE`` is not 0, ``True`` requires it.

    Attributes (outputs after the last step)
    ----------------------------------------
    p_a, p_b : chamber pressures (Pa, gauge)
    force : ``p_a A_A - p_b A_B`` (N), positive pushes the piston out
    force_mean : mean force over the last step (N; trapezoidal over the sub-steps): the impulse
        the mechanism received, divided by the step
    q_s : mean flow drawn from the supply port over the last step (m^3/s)
    q_t : mean flow returned to tank (valve return port and relief) over the last step (m^3/s)
    x_v : spool position (%), clipped to +-100
    """

    def __init__(self, params: DriveParams | str = "dipper", *, h_max: float = DEFAULT_H_MAX,
                 native: bool | None = None):
        if isinstance(params, str):
            params = drive_params(params)
        if not isinstance(params, DriveParams):
            raise TypeError(f"params must be DriveParams or a drive name, got {params!r}")
        if not (math.isfinite(h_max) and h_max > 0.0):
            raise InputRangeError(f"drive {params.name}: h_max must be > 0, got {h_max!r}")
        self.params = params
        self.name = params.name
        self.h_max = float(h_max)
        cyl = params.cylinder
        self.area_a = cyl.area_a
        self.area_b = cyl.area_b
        self.stroke = cyl.stroke
        self._va0, self._vb0, self._vmin = cyl.v_a0, cyl.v_b0, cyl.v_min
        self._cl = cyl.c_leak
        self._beta = BulkModulus(params.fluid)
        self.orifice = OrificeModel(params.valve)
        self._ka, self._kb = self.orifice.k_a, self.orifice.k_b
        self._ptr, self._db = self.orifice.p_tr, self.orifice.dead_band
        self._g = params.relief_conductance
        self._prel, self._pac = params.p_relief, params.p_anticavitation
        self._pmin, self._pmax = params.p_floor, params.p_ceiling
        self.delay = params.valve.spool.delay + params.valve.command_delay
        self._a, self._b, self._c = spool_state_space(params.valve.spool)
        self.n_spool = self._a.shape[0]
        self._a_rows = tuple(tuple(float(a) for a in row) for row in self._a)
        self._b_vec = tuple(float(b) for b in self._b)
        self._ix = int(np.flatnonzero(self._c)[0])  # index of x_v in the spool state
        self._disc: dict[float, tuple[tuple[float, ...], tuple[float, ...]]] = {}
        self._kernel = _native.kernels("hydraulics", native)
        self._const = self.constants_for(self._kernel)
        # the state and the outputs of the last step, in the kernel's record (DriveState)
        self._st = self._kernel.DriveState(self.delay)

    # the state and outputs live in the kernel's DriveState, which a DriveStepper (the drive
    # FMU's step without Python) steps as well
    p_a = state_field("p_a", "piston-side chamber pressure (Pa)", settable=True)
    p_b = state_field("p_b", "rod-side chamber pressure (Pa)", settable=True)
    time = state_field("time", "the drive's clock (s)")
    force = state_field("force", "``p_a A_A - p_b A_B`` (N)")
    force_mean = state_field("force_mean", "mean force over the last step (N)")
    q_s = state_field("q_s", "mean supply flow of the last step (m^3/s)")
    q_t = state_field("q_t", "mean tank flow of the last step (m^3/s)")
    x_v = state_field("x_v", "spool position (%), clipped to +-100")
    compressed_volume_change = state_field("vol_c", "volume compressed in the last step (m^3)")

    @property
    def spool(self) -> list[float]:
        """The spool's state (``n_spool`` values)."""
        st = self._st
        return [st.s0, st.s1, st.s2] if self.n_spool == 3 else [st.s0, st.s1]

    @spool.setter
    def spool(self, values) -> None:
        if len(values) != self.n_spool:
            raise InputRangeError(f"drive {self.name}: the spool has {self.n_spool} states, "
                                  f"got {len(values)} values")
        self._set_spool([float(v) for v in values])

    @property
    def state_record(self):
        """The kernel's record of the drive's state (:class:`~components.kernels.hydraulics.
        DriveState`), shared with a :class:`~components.kernels.hydraulics.DriveStepper`."""
        return self._st

    @property
    def native(self) -> bool:
        """Whether this drive steps with the compiled kernel."""
        return _native.is_compiled(self._kernel)

    @property
    def kernel(self):
        """The kernel module this drive computes with (:mod:`components.kernels.hydraulics`,
        in the Python or the compiled form)."""
        return self._kernel

    @property
    def constants(self):
        """The drive's :class:`~components.kernels.hydraulics.DriveConstants` for
        :attr:`kernel`."""
        return self._const

    def constants_for(self, kernel):
        """The drive's :class:`~components.kernels.hydraulics.DriveConstants`, a record of the
        kernel module ``kernel``: the only place they are made. The spool's matrices are laid
        out 3x3 (:func:`_square`)."""
        return kernel.DriveConstants(
            self._ka, self._kb, self._ptr, self._db, self.area_a, self.area_b, self._cl,
            self._g, self._prel, self._pac, self._pmin, self._pmax, self._va0, self._vb0,
            self._vmin, fluid_constants(self.params.fluid, kernel), self.n_spool == 3,
            self._ix, *_square(self._a_rows, self._b_vec))

    @property
    def bulk_modulus(self) -> BulkModulus:
        """The effective bulk modulus of the drive's oil, ``beta(p)`` (eqs. 2.43-2.45)."""
        return self._beta

    def settled_spool(self, x_v: float) -> list[float]:
        """The spool state at rest with the spool at ``x_v`` (%): every state of the spool
        dynamics at its steady value."""
        spool = [0.0] * self.n_spool
        if self.n_spool == 3:
            spool[0] = x_v
        spool[self._ix] = x_v
        return spool

    # ------------------------------------------------------------------ initialisation
    def null_pressures(self, force: float, p_s: float) -> tuple[float, float]:
        """Chamber pressures that hold ``force`` with the spool centred.

        For a matched, critically centred four-land valve the null pressures satisfy
        ``P_A + P_B = P_S``; with ``P_A A_A - P_B A_B = force`` this gives
        ``P_A = (force + A_B P_S) / (A_A + A_B)``. Raises :class:`InputRangeError` when the
        force cannot be held at this supply pressure (it would need ``P_A`` outside ``[0, P_S]``).
        """
        force = _finite(self.name, "holding force", force)
        p_s = _finite(self.name, "supply pressure p_s", p_s)
        p_a = (force + self.area_b * p_s) / (self.area_a + self.area_b)
        p_b = p_s - p_a
        lo, hi = -self.area_b * p_s, self.area_a * p_s
        if not (lo <= force <= hi) or p_s < 0.0:
            raise InputRangeError(
                f"drive {self.name}: holding force {force:.6g} N cannot be held at p_s = "
                f"{p_s:.6g} Pa (needs a force in [{lo:.6g}, {hi:.6g}] N)"
            )
        return p_a, p_b

    def initialize(self, *, p_s: float, x: float, force: float = 0.0, u: float = 0.0,
                   t: float = 0.0) -> None:
        """Start at rest: spool settled at command ``u``, pressures holding ``force`` at ``x``.

        The command history seen by the delays is ``u`` for all earlier times.
        """
        u = _finite(self.name, "command u", u)
        self.check_stroke(x)
        p_a, p_b = self.null_pressures(force, p_s)
        uc = min(max(u, -100.0), 100.0)
        st = self._st
        self._set_spool(self.settled_spool(uc))
        st.p_a, st.p_b = p_a, p_b
        st.time = float(t)
        del st.hist_t[:], st.hist_u[:]
        st.head = 0
        st.u0 = uc
        st.x_v = min(max(uc, -100.0), 100.0)
        st.force = p_a * self.area_a - p_b * self.area_b
        st.force_mean = st.force
        o = opening(st.x_v, self._db)
        st.q_s = self.orifice.supply_flow(o, p_s, p_a, p_b)
        st.q_t = 0.0
        st.vol_c = 0.0

    def _set_spool(self, spool) -> None:
        st = self._st
        st.s0, st.s1 = spool[0], spool[1]
        st.s2 = spool[2] if self.n_spool == 3 else 0.0

    def check_stroke(self, x: float) -> float:
        """Raise :class:`InputRangeError` unless ``0 <= x <= stroke``."""
        x = _finite(self.name, "piston position x", x)
        if not (-1e-9 <= x <= self.stroke + 1e-9):
            raise InputRangeError(
                f"drive {self.name}: piston position x = {x:.6g} m outside [0, {self.stroke}] m"
            )
        return x

    # ------------------------------------------------------------------ state
    def get_state(self) -> tuple:
        """Complete state as plain data (for FMU get/set state and rollback)."""
        st = self._st
        k = st.head
        return (tuple(self.spool), st.p_a, st.p_b, st.time, tuple(st.hist_t[k:]),
                tuple(st.hist_u[k:]), st.u0, st.force, st.force_mean, st.q_s, st.q_t, st.x_v,
                st.vol_c)

    def set_state(self, state: tuple) -> None:
        """Restore a state returned by :meth:`get_state`."""
        st = self._st
        (spool, st.p_a, st.p_b, st.time, hist_t, hist_u, st.u0, st.force, st.force_mean,
         st.q_s, st.q_t, st.x_v, st.vol_c) = state
        self._set_spool(spool)
        st.hist_t[:] = hist_t
        st.hist_u[:] = hist_u
        st.head = 0

    # ------------------------------------------------------------------ stepping
    def step(self, u: float, p_s: float, x: float, v: float, h: float,
             t: float | None = None) -> None:
        """Advance one exchange step of length ``h`` (s) with all inputs held constant.

        ``u`` valve command (%), clipped to +-100; ``p_s`` supply pressure (Pa); ``x`` piston
        position (m) and ``v`` velocity (m/s) at the start of the step; ``t`` the time at the
        start of the step (default: the drive's own clock). Raises :class:`InputRangeError`
        (naming the drive and variable) for non-finite inputs, ``h <= 0``, ``x`` outside the
        stroke or a negative supply pressure; the state is then unchanged.
        """
        try:  # fast path: every input a finite number in range (NaN fails every comparison)
            ok = (_FMIN <= u <= _FMAX and 0.0 <= p_s <= self._pmax
                  and -1e-9 <= x <= self.stroke + 1e-9 and _FMIN <= v <= _FMAX
                  and 0.0 < h <= _FMAX and (t is None or _FMIN <= t <= _FMAX))
        except TypeError:
            ok = False
        if ok:
            if t is not None:
                self._st.time = float(t)
            self._step(100.0 if u > 100.0 else (-100.0 if u < -100.0 else u), p_s, x, v, h)
            return
        name = self.name
        u = _finite(name, "command u", u)
        p_s = _finite(name, "supply pressure p_s", p_s)
        x = self.check_stroke(x)
        v = _finite(name, "piston velocity v", v)
        h = _finite(name, "step size h", h)
        if h <= 0.0:
            raise InputRangeError(f"drive {name}: step size h must be > 0, got {h!r}")
        if p_s < 0.0 or p_s > self._pmax:
            raise InputRangeError(
                f"drive {name}: supply pressure p_s = {p_s:.6g} Pa outside [0, {self._pmax:.6g}]"
            )
        if t is not None:
            self._st.time = _finite(name, "time t", t)
        self._step(min(max(u, -100.0), 100.0), p_s, x, v, h)

    def _disc_for(self, hs: float):
        """The spool's zero-order hold over ``hs``: ``(Ad, Bd)`` in the 3x3 layout."""
        key = round(hs, 15)
        d = self._disc.get(key)
        if d is None:
            ad, bd = discretise(self._a, self._b, hs)
            d = _square(ad.tolist(), bd.tolist())
            self._disc[key] = d
        return d

    def plan_for(self, h: float):
        """The state's sub-step plan made for the step size ``h`` (s): ``n = ceil(h / h_max)``
        sub-steps and the spool's zero-order hold over each."""
        st = self._st
        if h != st.plan_h:
            n = max(1, math.ceil(h / self.h_max - 1e-9))
            hs = h / n
            st.plan = self._kernel.SpoolStep(n, hs, *self._disc_for(hs))
            st.plan_h = h
        return st.plan

    def _step(self, u: float, p_s: float, x: float, v: float, h: float) -> None:
        """One step of :func:`components.kernels.hydraulics.drive_advance` (the sub-steps of
        :func:`~components.kernels.hydraulics.drive_step` on the delayed commands)."""
        self.plan_for(h)
        st = self._st
        try:
            bad = self._kernel.drive_advance(self._const, st, u, p_s, x, v, h, st.time)
        except KERNEL_FAILURES as exc:
            raise FloatingPointError(f"drive {self.name}: step failed ({exc}); not taken") \
                from None
        if bad:
            raise FloatingPointError(
                f"drive {self.name}: step produced a non-finite "
                f"{'state' if bad == 1 else 'output'} (p_a {st.p_a_bad!r}, p_b "
                f"{st.p_b_bad!r}); not taken")

    # ------------------------------------------------------------------ continuous form
    @property
    def n_states(self) -> int:
        """Number of continuous states: spool states then ``p_a``, ``p_b``."""
        return self.n_spool + 2

    def state_vector(self) -> np.ndarray:
        """Continuous state ``[spool..., p_a, p_b]``."""
        return np.array([*self.spool, self.p_a, self.p_b])

    def derivatives(self, y, u_delayed: float, p_s: float, x: float, v: float) -> list[float]:
        """Time derivative of ``y = [spool..., p_a, p_b]`` (no checks, no side effects).

        ``u_delayed`` is the command after the valve's total :attr:`delay`. The same physics as
        :meth:`step`, without the hard pressure limits.
        """
        return self.derivatives_and_outputs(y, u_delayed, p_s, x, v)[0]

    def derivatives_and_outputs(self, y, u_delayed: float, p_s: float, x: float, v: float):
        """``(dy, force, q_s)``: :meth:`derivatives` plus the force and the supply flow
        (:func:`components.kernels.hydraulics.drive_rates`)."""
        n = self.n_states
        if self.native:   # typed buffers
            y = np.ascontiguousarray(y, dtype=float)
            dy = np.empty(n)
        else:
            y = [float(a) for a in y]
            dy = [0.0] * n
        if len(y) != n:
            raise InputRangeError(f"drive {self.name}: state must have {n} values, "
                                  f"got {len(y)}")
        force, q_s = self._kernel.drive_rates(self._const, y, 0, u_delayed, p_s, x, v, dy)
        return list(dy) if self.native else dy, force, q_s

    def outputs_from_state(self, y, p_s: float) -> tuple[float, float, float]:
        """``(force, q_s, x_v)`` for a continuous state ``y`` at supply pressure ``p_s``."""
        ns = self.n_spool
        p_a, p_b = y[ns], y[ns + 1]
        x_v = min(max(y[self._ix], -100.0), 100.0)
        o = opening(x_v, self._db)
        return (p_a * self.area_a - p_b * self.area_b,
                self.orifice.supply_flow(o, p_s, p_a, p_b), x_v)


def _square(a_rows, b_vec) -> tuple[list[float], list[float]]:
    """A spool's ``A`` (2x2 or 3x3 rows) and ``B`` in the kernels' 3x3 layout (row major,
    zero padded): ``(a[9], b[3])``."""
    a = [0.0] * 9
    for i, row in enumerate(a_rows):
        for j, value in enumerate(row):
            a[3 * i + j] = float(value)
    b = [0.0] * 3
    for i, value in enumerate(b_vec):
        b[i] = float(value)
    return a, b
