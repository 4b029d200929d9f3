"""Control kernels: the dipper's reference profile (:mod:`components.trajectory`) and the
PLC's sample (:mod:`components.controllers`).

The piecewise quintic of eq. 5.1 evaluated at one time and the Trajectory FMU's compiled step;
one 1 kHz sample of the three control laws with the holding control, and the Controller FMU's
compiled step. ``control.pxd`` declares their types for the compiled form
(:mod:`components.kernels`).
"""

import math
from array import array


class ProfileTable:
    """A piecewise quintic profile: ``n`` stages starting at ``t0[i]`` with the coefficients
    ``coef[6 i:6 i + 6]`` of eq. 5.1 (in powers of the time since the stage start), covering
    ``[t_start, duration)``; before it ``x_first``, from its end ``x_last`` are held."""

    def __init__(self, t0, coef, t_start, duration, x_first, x_last):
        if len(t0) < 1 or len(coef) != 6 * len(t0):
            raise ValueError(f"ProfileTable: needs 6 coefficients per stage, got {len(coef)} "
                             f"for {len(t0)} stages")
        self.n = len(t0)
        self.t0 = array("d", t0)
        self.coef = array("d", coef)
        self.t_start = t_start
        self.duration = duration
        self.x_first = x_first
        self.x_last = x_last


def profile_at(p, t):
    """``(x, v, a, j)`` of the profile ``p`` at the finite time ``t`` (s): the stage is the
    last one starting at or before ``t`` (a boundary belongs to the later stage)."""
    if t < p.t_start:
        return (p.x_first, 0.0, 0.0, 0.0)
    if t >= p.duration:
        return (p.x_last, 0.0, 0.0, 0.0)
    t0 = p.t0
    lo = 0
    hi = p.n
    while lo < hi:          # bisect_right(t0, t)
        mid = (lo + hi) // 2
        if t < t0[mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    c = p.coef
    k = 6 * i
    c0 = c[k]
    c1 = c[k + 1]
    c2 = c[k + 2]
    c3 = c[k + 3]
    c4 = c[k + 4]
    c5 = c[k + 5]
    tau = t - t0[i]
    x = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
    v = c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5)))
    a = 2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5))
    j = 6.0 * c3 + tau * (24.0 * c4 + tau * 60.0 * c5)
    return (x, v, a, j)


class ProfileStepper:
    """The Trajectory FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_trajectory`; the contract of
    :class:`components.kernels.hydraulics.DriveStepper`): the outputs ``x_ref, v_ref,
    a_ref, j_ref`` at the indices ``outputs`` take the profile at the end of the step,
    ``grid(t) + h`` (the FMU has no inputs). A time that is not finite is declined."""

    def __init__(self, p, values, outputs, grid):
        if len(outputs) != 4:
            raise ValueError(f"ProfileStepper: needs the indices of 4 outputs, got "
                             f"{len(outputs)}")
        self.p = p
        self.values = values
        self.outputs = array("i", outputs)
        self.grid = grid
        self.step_in = 0.0
        self.h = 0.0
        self.t = 0.0
        self.steps = 0

    def step(self, t, h):
        """Take the step from ``t`` of ``h`` on the values (0), or decline it (1)."""
        if h != self.step_in or self.h <= 0.0:
            return 1
        te = self.grid(t) + self.h
        if not math.isfinite(te):
            return 1
        x, v, a, j = profile_at(self.p, te)
        values = self.values
        outputs = self.outputs
        values[outputs[0]] = x
        values[outputs[1]] = v
        values[outputs[2]] = a
        values[outputs[3]] = j
        self.t = t
        self.steps += 1
        return 0


#: The control laws' codes in :class:`ControlConstants` (``law``): P, VFF-PI-HP, 3SMC.
LAW_P, LAW_VFF_PI_HP, LAW_SMC = 0, 1, 2
#: Where the 3SMC weight lambda sits (``lambda_on``): on sgn e, sgn de, sgn dde.
ON_E, ON_DE, ON_DDE = 0, 1, 2


class ControlConstants:
    """The constants of one controller (:class:`components.controllers.Controller` makes
    them from its parameters): the law's code, the sample time ``T``, the sensor's
    ``resolution``, ``u_max``, the boom's dead band, the holding gain, the dipper's area
    ratio; the gains of VFF-PI-HP (``kp`` is also the P law's) and of 3SMC (``alpha, lam, k``,
    the filter length ``n``, ``lambda_on``, ``filter_law``: the whole law decimated; the sign
    estimates' tolerance ``sign_tol``, :data:`components.controllers.SIGN_TOLERANCE`)."""

    def __init__(self, law, T, resolution, u_max, deadband, kp_hold, area_ratio, kp, ki, khp,
                 tau_hp, kffp, kffn, alpha, lam, k, n, lambda_on, filter_law, sign_tol):
        if n < 1:
            raise ValueError(f"ControlConstants: the filter length n = {n} must be >= 1")
        self.law = law
        self.T = T
        self.resolution = resolution
        self.u_max = u_max
        self.deadband = deadband
        self.kp_hold = kp_hold
        self.area_ratio = area_ratio
        self.kp = kp
        self.ki = ki
        self.khp = khp
        self.tau_hp = tau_hp
        self.kffp = kffp
        self.kffn = kffn
        self.alpha = alpha
        self.lam = lam
        self.k = k
        self.n = n
        self.lambda_on = lambda_on
        self.filter_law = filter_law
        self.sign_tol = sign_tol


class ControlState:
    """A controller's state and last commands ``u[0:4]`` (boom, dipper, extender, bucket):
    the samples taken ``count`` (and the index ``next`` of the Controller FMU's next sample,
    :func:`control_until`), the hold strokes ``x_hold`` (``held`` once latched), the
    VFF-PI-HP state (``e_prev, u_pi, u_hp``, ``p_l_prev`` once ``p_l_seen``) and the 3SMC one
    (``u_smc``; the last ``n_buf`` errors ``buf[0:n_buf]``, oldest first; the last ``n_avg``
    averages ``avg[0:n_avg]``; the signs ``s_v, s_a``)."""

    def __init__(self, n):
        self.next = 0
        self.count = 0
        self.held = 0
        self.x_hold = array("d", [0.0] * 4)
        self.u = array("d", [0.0] * 4)
        self.e_prev = 0.0
        self.u_pi = 0.0
        self.u_hp = 0.0
        self.p_l_prev = 0.0
        self.p_l_seen = 0
        self.u_smc = 0.0
        self.buf = array("d", [0.0] * n)
        self.n_buf = 0
        self.avg = array("d", [0.0] * 3)
        self.n_avg = 0
        self.s_v = 0.0
        self.s_a = 0.0


def quantise(x, resolution):
    """A position as read by a sensor of ``resolution`` (m): rounded to the nearest count."""
    return resolution * math.floor(x / resolution + 0.5)


def saturate(u, u_max):
    """A command clamped to ``[-u_max, u_max]`` (%)."""
    return -u_max if u < -u_max else (u_max if u > u_max else u)


def deadband_compensate(u, band):
    """The 4WRKE dead-band compensation of eq. B.9: ``u + band sgn(u)``; exactly 0 stays 0
    (%)."""
    if u > 0.0:
        return u + band
    if u < 0.0:
        return u - band
    return 0.0


def sign_of(x, tol):
    """-1, 0 or 1: the sign of ``x``, 0 within ``tol`` of zero."""
    return 1.0 if x > tol else (-1.0 if x < -tol else 0.0)


def smc_rate(c, st, e):
    """du/dt of eq. 8.1 at the error ``e`` with the held signs of ``st``, lambda on the sign
    ``c.lambda_on`` names."""
    s_e = sign_of(e, 0.0)
    if c.lambda_on == ON_E:
        w = c.lam * s_e + st.s_v + st.s_a
    elif c.lambda_on == ON_DE:
        w = s_e + c.lam * st.s_v + st.s_a
    else:
        w = s_e + st.s_v + c.lam * st.s_a
    return -c.alpha * abs(e) ** c.k * w


def smc_dipper(c, st, x_ref, x_q):
    """The 3SMC dipper command of one sample (:class:`components.controllers.SmcController`)."""
    n = c.n
    e = x_q - x_ref
    buf = st.buf
    if st.n_buf == n:             # the oldest error leaves
        for i in range(n - 1):
            buf[i] = buf[i + 1]
        buf[n - 1] = e
    else:
        buf[st.n_buf] = e
        st.n_buf += 1
    if (st.count + 1) % n == 0:
        total = 0.0
        for i in range(n):
            total += buf[i]
        avg = st.avg
        if st.n_avg == 3:
            avg[0] = avg[1]
            avg[1] = avg[2]
            avg[2] = total / n
        else:
            avg[st.n_avg] = total / n
            st.n_avg += 1
        m = st.n_avg
        if m >= 2:
            st.s_v = sign_of(avg[m - 1] - avg[m - 2], c.sign_tol)
        if m >= 3:
            st.s_a = sign_of(avg[m - 1] - 2.0 * avg[m - 2] + avg[m - 3], c.sign_tol)
        if c.filter_law:
            # the whole law every n samples: n samples' worth of du/dt, held in between
            st.u_smc = saturate(st.u_smc + n * c.T * smc_rate(c, st, e), c.u_max)
    if not c.filter_law:
        st.u_smc = saturate(st.u_smc + c.T * smc_rate(c, st, e), c.u_max)
    return st.u_smc


def vff_dipper(c, st, x_ref, v_ref, x_q, p_l):
    """The VFF-PI-HP dipper command of one sample
    (:class:`components.controllers.VffPiHpController`)."""
    half_t = 0.5 * c.T
    e = x_ref - x_q
    u_pi = st.u_pi + c.kp * (e - st.e_prev) + half_t * c.ki * (e + st.e_prev)
    p_l_prev = st.p_l_prev if st.p_l_seen else p_l
    u_hp = (c.khp * (p_l - p_l_prev) + (c.tau_hp - half_t) * st.u_hp) / (c.tau_hp + half_t)
    u_ff = (c.kffp if v_ref > 0.0 else c.kffn) * v_ref
    u_pi = saturate(u_pi - u_hp + u_ff, c.u_max) + u_hp - u_ff  # anti-windup clamp
    st.e_prev = e
    st.u_pi = u_pi
    st.u_hp = u_hp
    st.p_l_prev = p_l
    st.p_l_seen = 1
    return u_ff + u_pi - u_hp


def control_sample(c, st, x_ref, v_ref, x0, x1, x2, x3, p_a, p_b):
    """One controller sample: the four commands into ``st.u``, from the true strokes
    ``x0..x3`` (quantised here), the dipper reference and chamber pressures."""
    res = c.resolution
    q0 = quantise(x0, res)
    q1 = quantise(x1, res)
    q2 = quantise(x2, res)
    q3 = quantise(x3, res)
    hold = st.x_hold
    if not st.held:
        hold[0] = q0
        hold[1] = q1
        hold[2] = q2
        hold[3] = q3
        st.held = 1
    u_max = c.u_max
    u = st.u
    u[0] = saturate(deadband_compensate(c.kp_hold * (hold[0] - q0), c.deadband), u_max)
    u[2] = saturate(c.kp_hold * (hold[2] - q2), u_max)
    u[3] = saturate(c.kp_hold * (hold[3] - q3), u_max)
    if c.law == LAW_P:
        d = c.kp * (x_ref - q1)
    elif c.law == LAW_VFF_PI_HP:
        d = vff_dipper(c, st, x_ref, v_ref, q1, p_a - c.area_ratio * p_b)
    else:
        d = smc_dipper(c, st, x_ref, q1)
    u[1] = saturate(d, u_max)
    st.count += 1


def control_until(c, st, end, x_ref, v_ref, x0, x1, x2, x3, p_a, p_b):
    """The Controller FMU's samples up to ``end`` (s): the samples ``st.next, st.next + 1,
    ...`` at the multiples of ``c.T`` before ``end`` (less ``1e-9 T``), each a
    :func:`control_sample` with the same inputs; returns how many were taken (the commands
    of the last are ``st.u``)."""
    ts = c.T
    taken = 0
    while st.next * ts < end - 1e-9 * ts:
        control_sample(c, st, x_ref, v_ref, x0, x1, x2, x3, p_a, p_b)
        st.next += 1
        taken += 1
    return taken


class ControllerStepper:
    """The Controller FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_controller`; the contract of
    :class:`components.kernels.hydraulics.DriveStepper`): the samples that fall in
    ``[grid(t), grid(t) + h)`` (:func:`control_until`) with the inputs ``x_ref, v_ref``, the
    four strokes, ``p_a, p_b`` at the indices ``inputs`` (``p_s`` does not enter a sample);
    the commands of the last sample go to the four ``outputs``, a step without a sample leaves
    them as they are."""

    def __init__(self, c, st, values, inputs, outputs, grid):
        if len(inputs) != 8 or len(outputs) != 4:
            raise ValueError(f"ControllerStepper: needs the indices of 8 inputs and of 4 "
                             f"outputs, got {len(inputs)} and {len(outputs)}")
        self.c = c
        self.st = st
        self.values = values
        self.inputs = array("i", inputs)
        self.outputs = array("i", outputs)
        self.grid = grid
        self.step_in = 0.0
        self.h = 0.0
        self.t = 0.0
        self.steps = 0

    def step(self, t, h):
        """Take the step from ``t`` of ``h`` on the values (0), or decline it (1)."""
        if h != self.step_in or self.h <= 0.0:
            return 1
        t = self.grid(t)
        end = t + self.h
        if not math.isfinite(end):
            return 1
        values = self.values
        inputs = self.inputs
        st = self.st
        if control_until(self.c, st, end, values[inputs[0]], values[inputs[1]],
                         values[inputs[2]], values[inputs[3]], values[inputs[4]],
                         values[inputs[5]], values[inputs[6]], values[inputs[7]]):
            outputs = self.outputs
            u = st.u
            values[outputs[0]] = u[0]
            values[outputs[1]] = u[1]
            values[outputs[2]] = u[2]
            values[outputs[3]] = u[3]
        self.t = t
        self.steps += 1
        return 0
