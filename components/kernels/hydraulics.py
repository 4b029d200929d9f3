"""Hydraulic kernels: oil, orifices, the valve-cylinder drive and the power unit.

The physics and its readings are documented where the components are:
:mod:`components.fluid` (bulk modulus, eqs. 2.43-2.45), :mod:`components.valve` (orifice
laws), :mod:`components.drive` (chambers, the linearly implicit sub-step) and
:mod:`components.power_unit` (compensator, swash plate, control volume). This module holds
their arithmetic once; ``hydraulics.pxd`` declares its types for the compiled form
(:mod:`components.kernels`).
"""

import math
from array import array


class FluidConstants:
    """Constants of the effective bulk modulus (:class:`components.fluid.BulkModulus`)."""

    def __init__(self, a, inv_bf, inv_c, c, p0, pmin):
        self.a = a            # (1 - eps0) / eps0
        self.inv_bf = inv_bf  # 1 / beta_F (1/Pa)
        self.inv_c = inv_c    # 1 / c_ad
        self.c = c            # c_ad
        self.p0 = p0          # atmospheric pressure (Pa)
        self.pmin = pmin      # smallest absolute pressure of the formula (Pa)


def bulk_modulus(f, p):
    """Effective bulk modulus (Pa) at gauge pressure ``p`` (Pa), eqs. 2.43-2.45."""
    pa = p + f.p0
    if pa < f.pmin:
        pa = f.pmin
    eps = 1.0 / (f.a * (pa / f.p0) ** f.inv_c + 1.0)
    return 1.0 / (f.inv_bf + eps / (f.c * pa))


def air_fraction(f, p):
    """Volumetric air fraction ``eps_A`` at gauge pressure ``p`` (eq. 2.44)."""
    pa = p + f.p0
    if pa < f.pmin:
        pa = f.pmin
    return 1.0 / (f.a * (pa / f.p0) ** f.inv_c + 1.0)


def signed_sqrt(dp, p_tr):
    """Regularised ``sign(dp) sqrt(|dp|)`` (Pa^0.5): exact for ``|dp| >= p_tr``.

    Inside ``|dp| < p_tr`` it is the odd cubic ``dp (5 - (dp/p_tr)^2) / (4 sqrt(p_tr))`` that
    matches value and slope at ``+-p_tr``: smooth (C1), odd, with the finite slope
    ``5 / (4 sqrt(p_tr))`` at zero pressure drop (docs/model-notes.md: orifice equations).
    """
    if dp >= p_tr:
        return math.sqrt(dp)
    if dp <= -p_tr:
        return -math.sqrt(-dp)
    r = dp / p_tr
    return dp * (5.0 - r * r) / (4.0 * math.sqrt(p_tr))


def signed_sqrt_slope(dp, p_tr):
    """Derivative of :func:`signed_sqrt` with respect to ``dp`` (Pa^-0.5); always > 0."""
    adp = abs(dp)
    if adp >= p_tr:
        return 0.5 / math.sqrt(adp)
    r = dp / p_tr
    return (5.0 - 3.0 * r * r) / (4.0 * math.sqrt(p_tr))


def opening(x_v, dead_band):
    """Effective spool opening (%) after spool saturation and dead band (Figure B.6).

    ``o = sign(x) max(|x| - dead_band, 0)`` with ``x = clip(x_v, -100, 100)``; the flow
    coefficient of a dead-band valve is scaled to the linear range (eq. B.12).
    """
    if x_v > 100.0:
        x_v = 100.0
    elif x_v < -100.0:
        x_v = -100.0
    if dead_band <= 0.0:
        return x_v
    if x_v > dead_band:
        return x_v - dead_band
    if x_v < -dead_band:
        return x_v + dead_band
    return 0.0


def _require(record, field, value, cls):
    """A record's field of the wrong type is an error naming the record, the field and both
    types (the compiled kernels would only name the expected type)."""
    if not isinstance(value, cls):
        raise TypeError(f"{record}: {field} must be {cls.__name__}, got {type(value).__name__}")


# ---------------------------------------------------------------------------- the drive
class DriveConstants:
    """The constants of one valve-cylinder drive (:class:`components.drive.ValveCylinder`).

    ``a`` (9) and ``b`` (3) are the spool's continuous state space, row major in a 3x3 layout
    (a two-state spool uses ``a[0], a[1], a[3], a[4]`` and ``b[0], b[1]``); ``three`` says
    whether the spool has three states, ``ix`` which state is the spool position.
    """

    def __init__(self, ka, kb, ptr, db, aa, ab, cl, g, prel, pac, pmin, pmax, va0, vb0, vmin,
                 fluid, three, ix, a, b):
        if len(a) != 9 or len(b) != 3:
            raise ValueError(f"DriveConstants: a needs 9 and b 3 values, got {len(a)} and "
                             f"{len(b)}")
        _require("DriveConstants", "fluid", fluid, FluidConstants)
        self.ka = ka          # side A flow gain (m^3/(s sqrt(Pa) %))
        self.kb = kb          # side B flow gain
        self.ptr = ptr        # transition pressure of the regularised root (Pa)
        self.db = db          # dead band (%)
        self.aa = aa          # piston area (m^2)
        self.ab = ab          # annulus area (m^2)
        self.cl = cl          # leakage across the piston (m^3/(s Pa))
        self.g = g            # conductance of the relief and anti-cavitation valves
        self.prel = prel      # relief cracking pressure (Pa)
        self.pac = pac        # anti-cavitation cracking pressure (Pa)
        self.pmin = pmin      # pressure floor (Pa)
        self.pmax = pmax      # pressure ceiling (Pa)
        self.va0 = va0        # dead volume of chamber A (m^3)
        self.vb0 = vb0        # dead volume of chamber B (m^3)
        self.vmin = vmin      # smallest chamber volume (m^3)
        self.fluid = fluid
        self.three = three
        self.ix = ix
        self.a = list(a)
        self.b = list(b)


class SpoolStep:
    """The zero-order-hold update of the spool over one sub-step: ``n`` sub-steps of ``hs``
    (s), ``ad`` (9) and ``bd`` (3) in the layout of :class:`DriveConstants`."""

    def __init__(self, n, hs, ad, bd):
        if len(ad) != 9 or len(bd) != 3:
            raise ValueError(f"SpoolStep: ad needs 9 and bd 3 values, got {len(ad)} and "
                             f"{len(bd)}")
        if n < 1:
            raise ValueError(f"SpoolStep: n must be >= 1, got {n}")
        self.n = n
        self.hs = hs
        self.ad = list(ad)
        self.bd = list(bd)


def drive_step(c, d, s0, s1, s2, p_a, p_b, u, us, p_s, x, v):
    """The drive's ``d.n`` sub-steps with the inputs held (:meth:`ValveCylinder.step`).

    ``u`` is the command of every sub-step, or ``us`` (not ``None``) the list of the sub-steps'
    delayed commands. Returns ``(bad, vol_s, vol_t, vol_c, impulse, s0, s1, s2, p_a, p_b)``:
    the volumes drawn from supply, returned to tank and compressed (m^3), the impulse (N s),
    the new spool state and pressures; ``bad`` is 1 when the new state is not finite.
    """
    ad = d.ad
    bd = d.bd
    hs = d.hs
    ix = c.ix
    ka = c.ka
    kb = c.kb
    ptr = c.ptr
    aa = c.aa
    ab = c.ab
    g = c.g
    prel = c.prel
    pac = c.pac
    pmin = c.pmin
    pmax = c.pmax
    fl = c.fluid
    vol_s = 0.0
    vol_t = 0.0
    vol_c = 0.0
    impulse = 0.0
    f_old = p_a * aa - p_b * ab
    for k in range(d.n):
        uk = u if us is None else us[k]
        xv_old = s1 if ix == 1 else s0
        if c.three:
            n0 = ad[0] * s0 + ad[1] * s1 + ad[2] * s2 + bd[0] * uk
            n1 = ad[3] * s0 + ad[4] * s1 + ad[5] * s2 + bd[1] * uk
            n2 = ad[6] * s0 + ad[7] * s1 + ad[8] * s2 + bd[2] * uk
            s0 = n0
            s1 = n1
            s2 = n2
        else:
            n0 = ad[0] * s0 + ad[1] * s1 + bd[0] * uk
            n1 = ad[3] * s0 + ad[4] * s1 + bd[1] * uk
            s0 = n0
            s1 = n1
        o = opening(0.5 * (xv_old + (s1 if ix == 1 else s0)), c.db)
        xm = x + v * (k + 0.5) * hs
        va = c.va0 + aa * xm
        vb = c.vb0 - ab * xm
        if va < c.vmin:
            va = c.vmin
        if vb < c.vmin:
            vb = c.vmin
        # port flows and their slopes with respect to the own chamber pressure; the relief
        # (to tank) and anti-cavitation (from tank) valves
        qa, qb = port_flows(ka, kb, ptr, o, p_s, p_a, p_b)
        da, db_ = port_flow_slopes(ka, kb, ptr, o, p_s, p_a, p_b)
        ra, ga = check_valves(p_a, g, prel, pac)
        rb, gb = check_valves(p_b, g, prel, pac)
        leak = c.cl * (p_b - p_a)
        ca = hs * bulk_modulus(fl, p_a) / va
        cb = hs * bulk_modulus(fl, p_b) / vb
        dpa = ca * (qa + ra + leak - aa * v) / (1.0 - ca * (da + ga))
        dpb = cb * (qb + rb - leak + ab * v) / (1.0 - cb * (db_ + gb))
        qa += da * dpa
        qb += db_ * dpb
        ra += ga * dpa
        rb += gb * dpb
        pa_new = p_a + dpa
        pb_new = p_b + dpb
        # hard limits: book the clipped compressed volume as relief flow
        if pa_new > pmax or pa_new < pmin:
            lim = pmax if pa_new > pmax else pmin
            ra += (lim - pa_new) / ca
            pa_new = lim
        if pb_new > pmax or pb_new < pmin:
            lim = pmax if pb_new > pmax else pmin
            rb += (lim - pb_new) / cb
            pb_new = lim
        vol_c += hs * ((pa_new - p_a) / ca + (pb_new - p_b) / cb)
        if o >= 0.0:
            vol_s += hs * qa
            vol_t -= hs * qb
        else:
            vol_s += hs * qb
            vol_t -= hs * qa
        vol_t -= hs * (ra + rb)
        f_new = pa_new * aa - pb_new * ab
        impulse += 0.5 * hs * (f_old + f_new)
        f_old = f_new
        p_a = pa_new
        p_b = pb_new
    bad = 0
    if not (math.isfinite(p_a) and math.isfinite(p_b) and math.isfinite(s0)
            and math.isfinite(s1) and math.isfinite(s2)):
        bad = 1
    return (bad, vol_s, vol_t, vol_c, impulse, s0, s1, s2, p_a, p_b)


class DriveState:
    """What a drive carries from one step to the next (:class:`components.drive.ValveCylinder`
    keeps its state in one, so that its Python methods and a :class:`DriveStepper` step the
    same state): the spool state ``s0..s2`` (``s2`` is 0 for a two-state spool), the chamber
    pressures, the drive's clock, the commands its pure ``delay`` reads, the outputs of the
    last step and the sub-step ``plan`` for the step size ``plan_h``.

    The command history is two lists, ``hist_t`` (the start times of the steps) and
    ``hist_u`` (their commands), of which the entries before ``head`` are spent; ``u0`` is
    the command before the first of them.
    """

    def __init__(self, delay):
        self.delay = delay
        self.s0 = 0.0
        self.s1 = 0.0
        self.s2 = 0.0
        self.p_a = 0.0
        self.p_b = 0.0
        self.time = 0.0
        self.hist_t = []
        self.hist_u = []
        self.head = 0
        self.u0 = 0.0
        self.force = 0.0
        self.force_mean = 0.0
        self.q_s = 0.0
        self.q_t = 0.0
        self.x_v = 0.0
        self.vol_c = 0.0
        self.plan = None
        self.plan_h = 0.0
        self.p_a_bad = 0.0
        self.p_b_bad = 0.0


def drive_delayed(st, t):
    """The command in force at ``t - delay`` (a command is held from the start of its step);
    the entries of the history before it are spent."""
    ht = st.hist_t
    td = t - st.delay + 1e-9
    k = st.head
    end = len(ht)
    while end - k > 1 and ht[k + 1] <= td:
        k += 1
    st.head = k
    if end - k > 0 and ht[k] <= td:
        return st.hist_u[k]
    return st.u0


def drive_commands(st, t0, hs, n, first):
    """The delayed command of each of the ``n`` sub-steps of ``hs`` from ``t0``
    (:func:`drive_delayed` of each start; ``first`` is that of ``t0``), or ``None`` when
    they are all ``first`` (the usual case)."""
    ht = st.hist_t
    k = st.head
    td_last = t0 + (n - 1) * hs - st.delay + 1e-9
    if (len(ht) - k < 2 or ht[k + 1] > td_last) and (
            ht[k] <= t0 - st.delay + 1e-9 or ht[k] > td_last):
        return None
    us = [first]
    for j in range(1, n):
        us.append(drive_delayed(st, t0 + j * hs))
    return us


def drive_advance(c, st, u, p_s, x, v, h, t0):
    """One exchange step of ``h`` from ``t0`` of the drive of constants ``c`` and state
    ``st``, inputs held (the command ``u`` already clipped to +-100 %), on the sub-step plan
    ``st.plan`` (made for ``h``). Returns 0 when the step is taken; 1 when its new state, 2
    when its outputs are not finite: the state is then as before the call, the rejected
    pressures in ``st.p_a_bad``, ``st.p_b_bad``."""
    d = st.plan
    us = None
    pushed = 0
    if st.delay > 0.0:
        st.hist_t.append(t0)
        st.hist_u.append(u)
        pushed = 1
        u = drive_delayed(st, t0)
        us = drive_commands(st, t0, d.hs, d.n, u)
        if us is not None:
            u = 0.0
    try:
        (bad, vol_s, vol_t, vol_c, impulse, s0, s1, s2, p_a, p_b) = drive_step(
            c, d, st.s0, st.s1, st.s2, st.p_a, st.p_b, u, us, p_s, x, v)
    except (ValueError, ZeroDivisionError, OverflowError):
        if pushed:   # the interpreted arithmetic failed: the state as before, then raise
            st.hist_t.pop()
            st.hist_u.pop()
        raise
    xv = s1 if c.ix == 1 else s0
    force = p_a * c.aa - p_b * c.ab
    force_mean = impulse / h
    q_s = vol_s / h
    q_t = vol_t / h
    if not bad and not (math.isfinite(force) and math.isfinite(force_mean)
                        and math.isfinite(q_s) and math.isfinite(q_t)):
        bad = 2
    if bad:
        if pushed:
            st.hist_t.pop()
            st.hist_u.pop()
        st.p_a_bad = p_a
        st.p_b_bad = p_b
        return bad
    if st.head > 64:    # drop the spent commands now and then
        del st.hist_t[:st.head]
        del st.hist_u[:st.head]
        st.head = 0
    st.s0 = s0
    st.s1 = s1
    st.s2 = s2
    st.p_a = p_a
    st.p_b = p_b
    st.time = t0 + h
    st.x_v = 100.0 if xv > 100.0 else (-100.0 if xv < -100.0 else xv)
    st.force = force
    st.force_mean = force_mean
    st.q_s = q_s
    st.q_t = q_t
    st.vol_c = vol_c
    return 0


class DriveStepper:
    """A drive FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_valve_cylinder`, ``docs/architecture.md``: a step without Python).

    The FMU binary calls ``step(t, h)`` only when every input of the FMU lies inside its
    declared range (NaN and infinities are out: ``fmus/native/pyfmi2.c``, the one check of
    the steppers' inputs). It reads the inputs ``u, p_s, x, v`` at the indices ``inputs`` of
    ``values``; when ``h`` is the step size ``step_in`` that the plan of ``st`` was made for
    and the step is taken (:func:`drive_advance`), it writes the outputs ``f, f_mean, p_a, p_b,
    q_s, x_v`` at the indices ``outputs``, counts the step in ``steps`` and returns 0.
    Otherwise it changes nothing and returns 1: the FMU's Python ``do_step`` then takes the
    step, with its messages and new plans. ``grid`` is the FMUs' clock
    (:func:`fmus.backhoe_fmu_base.on_grid`); ``t`` the last step's start on it, ``h`` its step
    size (the grid value of ``step_in``).
    """

    def __init__(self, c, st, values, inputs, outputs, grid):
        if len(inputs) != 4 or len(outputs) != 6:
            raise ValueError(f"DriveStepper: needs the indices of u, p_s, x, v and of 6 "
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
        st = self.st
        if h != self.step_in or st.plan_h != self.h or self.h <= 0.0:
            return 1
        values = self.values
        inputs = self.inputs
        u = values[inputs[0]]
        t = self.grid(t)
        st.time = t
        try:
            bad = drive_advance(self.c, st,
                                100.0 if u > 100.0 else (-100.0 if u < -100.0 else u),
                                values[inputs[1]], values[inputs[2]], values[inputs[3]],
                                self.h, t)
        except (ValueError, ZeroDivisionError, OverflowError):
            return 1     # the interpreted arithmetic failed: do_step reports it
        if bad:
            return 1
        outputs = self.outputs
        values[outputs[0]] = st.force
        values[outputs[1]] = st.force_mean
        values[outputs[2]] = st.p_a
        values[outputs[3]] = st.p_b
        values[outputs[4]] = st.q_s
        values[outputs[5]] = st.x_v
        self.t = t
        self.steps += 1
        return 0


def port_flows(ka, kb, ptr, o, p_s, p_a, p_b):
    """``(Q_A, Q_B)`` into the chambers (m^3/s) through a 4/3 valve of flow gains ``ka``,
    ``kb`` at the opening ``o`` (%), ``p_tr`` the transition pressure of :func:`signed_sqrt`:
    the orifice equations after eq. 2.39 (:class:`components.valve.OrificeModel`)."""
    if o >= 0.0:
        return (ka * o * signed_sqrt(p_s - p_a, ptr), -kb * o * signed_sqrt(p_b, ptr))
    return (ka * o * signed_sqrt(p_a, ptr), -kb * o * signed_sqrt(p_s - p_b, ptr))


def port_flow_slopes(ka, kb, ptr, o, p_s, p_a, p_b):
    """``(dQ_A/dP_A, dQ_B/dP_B)`` of :func:`port_flows` (m^3/(s Pa)), both <= 0."""
    if o >= 0.0:
        return (-ka * o * signed_sqrt_slope(p_s - p_a, ptr),
                -kb * o * signed_sqrt_slope(p_b, ptr))
    return (ka * o * signed_sqrt_slope(p_a, ptr), kb * o * signed_sqrt_slope(p_s - p_b, ptr))


def check_valves(p, g, prel, pac):
    """``(flow into the chamber, its slope)`` through the port's relief valve (to tank, above
    ``prel``) and anti-cavitation valve (from tank, below ``pac``) of conductance ``g``."""
    if p > prel:
        return (-g * (p - prel), -g)
    if p < pac:
        return (g * (pac - p), -g)
    return (0.0, 0.0)


def drive_rates(c, y, i0, u, p_s, x, v, dy):
    """The drive's continuous form: ``dy[i0:i0 + n]`` from its state ``y[i0:i0 + n]`` (the
    spool's states, then ``p_a``, ``p_b``) with the delayed command ``u`` held; returns
    ``(force, q_s)``. The same physics as :func:`drive_step`, without the hard limits."""
    a = c.a
    b = c.b
    s0 = y[i0]
    s1 = y[i0 + 1]
    if c.three:
        s2 = y[i0 + 2]
        dy[i0] = a[0] * s0 + a[1] * s1 + a[2] * s2 + b[0] * u
        dy[i0 + 1] = a[3] * s0 + a[4] * s1 + a[5] * s2 + b[1] * u
        dy[i0 + 2] = a[6] * s0 + a[7] * s1 + a[8] * s2 + b[2] * u
        ip = i0 + 3
    else:
        dy[i0] = a[0] * s0 + a[1] * s1 + b[0] * u
        dy[i0 + 1] = a[3] * s0 + a[4] * s1 + b[1] * u
        ip = i0 + 2
    p_a = y[ip]
    p_b = y[ip + 1]
    o = opening(y[i0 + c.ix], c.db)
    qa, qb = port_flows(c.ka, c.kb, c.ptr, o, p_s, p_a, p_b)
    ra = check_valves(p_a, c.g, c.prel, c.pac)[0]
    rb = check_valves(p_b, c.g, c.prel, c.pac)[0]
    va = c.va0 + c.aa * x
    if va < c.vmin:
        va = c.vmin
    vb = c.vb0 - c.ab * x
    if vb < c.vmin:
        vb = c.vmin
    leak = c.cl * (p_b - p_a)
    dy[ip] = bulk_modulus(c.fluid, p_a) / va * (qa + ra + leak - c.aa * v)
    dy[ip + 1] = bulk_modulus(c.fluid, p_b) / vb * (qb + rb - leak + c.ab * v)
    return (p_a * c.aa - p_b * c.ab, qa if o >= 0.0 else qb)


# ---------------------------------------------------------------------------- the power unit
class PumpConstants:
    """The constants of the power unit (:class:`components.power_unit.PowerUnit`)."""

    def __init__(self, kp, ki, pcmd, cl, g, prel, pmax, qmax, vc, fluid, w, zeta):
        _require("PumpConstants", "fluid", fluid, FluidConstants)
        self.kp = kp          # compensator gain (1/Pa)
        self.ki = ki          # compensator integral gain (1/(Pa s))
        self.pcmd = pcmd      # pressure command (Pa)
        self.cl = cl          # leakage (m^3/(s Pa))
        self.g = g            # relief conductance
        self.prel = prel      # main relief pressure (Pa)
        self.pmax = pmax      # pressure ceiling (Pa)
        self.qmax = qmax      # largest pump flow (m^3/s)
        self.vc = vc          # control volume (m^3)
        self.fluid = fluid
        self.w = w            # swash plate eigenfrequency (rad/s)
        self.zeta = zeta      # swash plate damping ratio


class SwashStep:
    """The zero-order-hold update of the swash plate: ``n`` sub-steps of ``hs`` (s) and its
    2x2 matrix ``(a00, a01, a10, a11)`` and input vector ``(b0, b1)``."""

    def __init__(self, n, hs, a00, a01, a10, a11, b0, b1):
        if n < 1:
            raise ValueError(f"SwashStep: n must be >= 1, got {n}")
        self.n = n
        self.hs = hs
        self.a00 = a00
        self.a01 = a01
        self.a10 = a10
        self.a11 = a11
        self.b0 = b0
        self.b1 = b1


def relief(p, g, prel):
    """``(flow into the volume, its slope)`` through a relief valve of conductance ``g`` to
    tank that opens above ``prel``."""
    if p > prel:
        return (-g * (p - prel), -g)
    return (0.0, 0.0)


def pump_step(c, d, ps, al, ad_, z, q_load):
    """The power unit's ``d.n`` sub-steps with the load flow held (:meth:`PowerUnit.step`).

    Returns ``(bad, p_s, alpha, alpha_dot, z, vol_pump)``; ``bad`` is 1 when the new state is
    not finite."""
    hs = d.hs
    kp = c.kp
    ki = c.ki
    pcmd = c.pcmd
    cl = c.cl
    g = c.g
    prel = c.prel
    pmax = c.pmax
    vol_pump = 0.0
    for _k in range(d.n):
        e = pcmd - ps
        u = kp * e + z
        windup = (u >= 1.0 and e > 0.0) or (u <= 0.0 and e < 0.0)
        if u < 0.0:
            u = 0.0
        elif u > 1.0:
            u = 1.0
        al_old = al
        al_new = d.a00 * al + d.a01 * ad_ + d.b0 * u
        ad_ = d.a10 * al + d.a11 * ad_ + d.b1 * u
        al = al_new
        am = 0.5 * (al_old + al)
        if am < 0.0:
            am = 0.0
        elif am > 1.0:
            am = 1.0
        q_p = c.qmax * am
        rel, grel = relief(ps, g, prel)
        cc = hs * bulk_modulus(c.fluid, ps) / c.vc
        dps = cc * (q_p - q_load - cl * ps + rel) / (1.0 + cc * (cl - grel))
        ps += dps
        if ps < 0.0:
            ps = 0.0
        elif ps > pmax:
            ps = pmax
        if not windup:
            z += ki * e * hs
            if z < 0.0:
                z = 0.0
            elif z > 1.0:
                z = 1.0
        vol_pump += q_p * hs
    bad = 0
    if not (math.isfinite(ps) and math.isfinite(al) and math.isfinite(ad_) and math.isfinite(z)
            and math.isfinite(vol_pump)):
        bad = 1
    return (bad, ps, al, ad_, z, vol_pump)


class PumpState:
    """What the power unit carries from one step to the next
    (:class:`components.power_unit.PowerUnit` keeps its state in one, shared with a
    :class:`PumpStepper`): the supply pressure, the swash plate's angle and rate, the
    compensator's integral, the outputs of the last step and the sub-step ``plan`` for the step
    size ``plan_h``."""

    def __init__(self):
        self.p_s = 0.0
        self.alpha = 0.0
        self.alpha_dot = 0.0
        self.z = 0.0
        self.q_pump = 0.0
        self.swash = 0.0
        self.plan = None
        self.plan_h = 0.0
        self.p_s_bad = 0.0
        self.alpha_bad = 0.0


def pump_advance(c, st, q_load, h):
    """One exchange step of ``h`` of the power unit of constants ``c`` and state ``st`` with
    the load flow ``q_load`` held, on the plan ``st.plan`` (made for ``h``). Returns 0 when the
    step is taken; 1 when its new state, 2 when its pump flow is not finite: the state is then
    as before, the rejected pressure and swash angle in ``st.p_s_bad``, ``st.alpha_bad``."""
    (bad, ps, al, ad_, z, vol_pump) = pump_step(c, st.plan, st.p_s, st.alpha, st.alpha_dot,
                                                st.z, q_load)
    q_pump = vol_pump / h
    if not bad and not math.isfinite(q_pump):
        bad = 2
    if bad:
        st.p_s_bad = ps
        st.alpha_bad = al
        return bad
    st.p_s = ps
    st.alpha = al
    st.alpha_dot = ad_
    st.z = z
    st.q_pump = q_pump
    st.swash = 0.0 if al < 0.0 else (1.0 if al > 1.0 else al)
    return 0


class PumpStepper:
    """The power unit FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_hydraulic_power_unit`; the contract of :class:`DriveStepper`).

    The inputs are the four load flows (their sum, left to right, is ``q_load``; a sum that
    overflows goes to ``do_step``); the outputs ``p_s, q_pump, swash``. The set point at
    ``i_pcmd`` must be the constants' ``pcmd``: a new one (tunable) goes to ``do_step``.
    """

    def __init__(self, c, st, values, inputs, outputs, i_pcmd):
        if len(inputs) != 4 or len(outputs) != 3:
            raise ValueError(f"PumpStepper: needs the indices of 4 inputs and of 3 outputs, "
                             f"got {len(inputs)} and {len(outputs)}")
        self.c = c
        self.st = st
        self.values = values
        self.inputs = array("i", inputs)
        self.outputs = array("i", outputs)
        self.i_pcmd = i_pcmd
        self.step_in = 0.0
        self.h = 0.0
        self.t = 0.0
        self.steps = 0

    def step(self, t, h):
        """Take the step from ``t`` of ``h`` on the values (0), or decline it (1)."""
        st = self.st
        if h != self.step_in or st.plan_h != self.h or self.h <= 0.0:
            return 1
        values = self.values
        inputs = self.inputs
        if values[self.i_pcmd] != self.c.pcmd:
            return 1
        q_load = values[inputs[0]] + values[inputs[1]] + values[inputs[2]] + values[inputs[3]]
        if not math.isfinite(q_load):
            return 1
        try:
            bad = pump_advance(self.c, st, q_load, self.h)
        except (ValueError, ZeroDivisionError, OverflowError):
            return 1     # the interpreted arithmetic failed: do_step reports it
        if bad:
            return 1
        outputs = self.outputs
        values[outputs[0]] = st.p_s
        values[outputs[1]] = st.q_pump
        values[outputs[2]] = st.swash
        self.t = t
        self.steps += 1
        return 0


def pump_rates(c, y, i0, q_load, dy):
    """The power unit's continuous form: ``dy[i0:i0 + 4]`` from ``y[i0:i0 + 4] = [p_s, alpha,
    alpha_dot, z]`` with the load flow ``q_load`` held."""
    ps = y[i0]
    al = y[i0 + 1]
    ad_ = y[i0 + 2]
    z = y[i0 + 3]
    e = c.pcmd - ps
    u_raw = c.kp * e + z
    u = u_raw
    if u < 0.0:
        u = 0.0
    elif u > 1.0:
        u = 1.0
    am = al
    if am < 0.0:
        am = 0.0
    elif am > 1.0:
        am = 1.0
    q_p = c.qmax * am
    rel = relief(ps, c.g, c.prel)[0]
    dy[i0] = bulk_modulus(c.fluid, ps) / c.vc * (q_p - q_load - c.cl * ps + rel)
    dz = c.ki * e
    if ((u_raw >= 1.0 or z >= 1.0) and e > 0.0) or ((u_raw <= 0.0 or z <= 0.0) and e < 0.0):
        dz = 0.0
    w = c.w
    dy[i0 + 1] = ad_
    dy[i0 + 2] = w * w * (u - al) - 2.0 * c.zeta * w * ad_
    dy[i0 + 3] = dz


# ---------------------------------------------------------------------------- the rig
class RigHydraulics:
    """The power unit and the four drives as parts of one state vector (the monolithic
    reference, :mod:`cosim.reference.rates`): their constants, where each drive's states start
    (``offsets``) and where the strokes ``x`` and velocities ``v`` start (``ix``, ``ix + 4``);
    the held valve commands ``u`` and, out of :func:`rig_rates`, the cylinder forces ``f``."""

    def __init__(self, pump, drives, offsets, ix):
        if len(drives) != 4 or len(offsets) != 4:
            raise ValueError(f"RigHydraulics: 4 drives and 4 offsets, got {len(drives)} and "
                             f"{len(offsets)}")
        _require("RigHydraulics", "pump", pump, PumpConstants)
        for d in drives:
            _require("RigHydraulics", "drives", d, DriveConstants)
        self.pump = pump
        self.drives = list(drives)
        self.offsets = [int(i) for i in offsets]
        self.ix = ix
        self.u = [0.0] * 4
        self.f = [0.0] * 4


def rig_rates(r, y, dy):
    """The hydraulic part of the rig's continuous form: ``dy`` of the power unit's states
    (``y[0:4]``, :func:`pump_rates`) and of each drive's (:func:`drive_rates`), the drives'
    supply flows summed in their order into the pump's load; the cylinder forces into
    ``r.f``."""
    p_s = y[0]
    ix = r.ix
    q_s = 0.0
    for i in range(4):
        f, q = drive_rates(r.drives[i], y, r.offsets[i], r.u[i], p_s, y[ix + i], y[ix + 4 + i],
                           dy)
        r.f[i] = f
        q_s += q
    pump_rates(r.pump, y, 0, q_s, dy)
