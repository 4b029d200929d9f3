"""Mechanics kernels: the arm's joint maps, dynamic terms, friction, end stops and ROS2 step;
the loads on the tool point.

The physics and its readings are documented where the components are:
:mod:`components.mechanics.kinematics` (stroke-to-joint maps, the bucket chain and its jets,
the tool point), :mod:`components.mechanics.dynamics` (``M``, ``h``, ``G`` and the tool
Jacobian of eq. 2.35), :mod:`components.mechanics.friction` (eq. 7.39),
:mod:`components.mechanics.endstops` and :mod:`components.mechanics.integration` (the ROS2
W-method with the stiff parts implicit). This module holds their arithmetic once;
``mechanics.pxd`` declares its types for the compiled form (:mod:`components.kernels`).

Cylinder order: boom, dipper, extender, bucket. The records: :class:`ArmConstants` (every
constant), :class:`Terms` (the dynamic terms of one state) and :class:`ArmWork` (the state,
the held forces, the outputs and the work arrays of a step); for the loads of
:mod:`components.loads` (the chain's weight, the pallet on its leash), :class:`LoadConstants`
and :class:`LoadState`.
"""

import math
from array import array


class ArmConstants:
    """The constants of the arm (:class:`components.mechanics.integration.ArmModel`).

    Kinematics (:class:`~components.mechanics.kinematics.KinematicModel`): ``k1 c1 psi1 k2 c2
    psi2``, ``dmin`` (4), ``a1 a4``, the bucket chain's ``h2k h2c h3off fok foc p31k p31c p32k
    p32c th4off``. Dynamics (:class:`~components.mechanics.dynamics.DynamicModel`): ``m1..m4,
    u1 w1 cm2 cm3x cm3y``, the bucket's centre-of-mass polynomials ``cx`` and ``cy`` (3 each),
    ``I1 I23 I4 g``. Per cylinder (4 each): friction ``fb ffc ffs fic1 fic2`` (B, F_c, F_s,
    1/c1, 1/c2), end stops ``slo shi sk sc sramp``, the valid range ``vlo vhi``. ``gamma`` of
    the ROS2 method.
    """

    def __init__(self, kinematics, dynamics, friction, stops, valid, gamma):
        kin = list(kinematics)
        dyn = list(dynamics)
        if len(kin) != 22 or len(dyn) != 19:
            raise ValueError(f"ArmConstants: kinematics needs 22 and dynamics 19 values, got "
                             f"{len(kin)} and {len(dyn)}")
        if len(friction) != 4 or len(stops) != 4 or len(valid) != 4:
            raise ValueError("ArmConstants: friction, stops and valid need one entry per "
                             "cylinder (4)")
        (self.k1, self.c1, self.psi1, self.k2, self.c2, self.psi2, d0, d1, d2, d3, self.a1,
         self.a4, self.h2k, self.h2c, self.h3off, self.fok, self.foc, self.p31k, self.p31c,
         self.p32k, self.p32c, self.th4off) = kin
        self.dmin = [d0, d1, d2, d3]
        (self.m1, self.m2, self.m3, self.m4, self.u1, self.w1, self.cm2, self.cm3x,
         self.cm3y, cx0, cx1, cx2, cy0, cy1, cy2, self.I1, self.I23, self.I4, self.g) = dyn
        self.cx = [cx0, cx1, cx2]
        self.cy = [cy0, cy1, cy2]
        self.fb = [float(fr[0]) for fr in friction]
        self.ffc = [float(fr[1]) for fr in friction]
        self.ffs = [float(fr[2]) for fr in friction]
        self.fic1 = [float(fr[3]) for fr in friction]
        self.fic2 = [float(fr[4]) for fr in friction]
        self.slo = [float(st[0]) for st in stops]
        self.shi = [float(st[1]) for st in stops]
        self.sk = [float(st[2]) for st in stops]
        self.sc = [float(st[3]) for st in stops]
        self.sramp = [float(st[4]) for st in stops]
        self.vlo = [float(lh[0]) for lh in valid]
        self.vhi = [float(lh[1]) for lh in valid]
        self.gamma = gamma


class Terms:
    """The kinematic and dynamic terms of one state: the joint maps ``jm`` (th1, th1', th1'',
    th2, th2', th2'', d3, th4, th4', th4''), the links' frames ``fr`` (:func:`link_frames`); per
    link b (0..3) the Jacobian columns of its
    centre of mass ``jb[8 b + 2 j + (0 x, 1 y)]`` for the strokes j, its bias acceleration
    ``ab[2 b + (0, 1)]`` and height ``yb[b]``; the angular terms ``ang`` (th1', th2', th4' and
    the bias angular accelerations of links 1, 2-3, 4); the tool Jacobian ``jt[2 j + (0, 1)]``;
    the mass matrix ``M`` (4x4, row major), ``h`` and ``G``."""

    def __init__(self):
        self.jm = [0.0] * 10
        self.fr = [0.0] * 9
        self.jb = [0.0] * 32
        self.ab = [0.0] * 8
        self.yb = [0.0] * 4
        self.ang = [0.0] * 6
        self.jt = [0.0] * 8
        self.M = [0.0] * 16
        self.h = [0.0] * 4
        self.G = [0.0] * 4


class ArmWork:
    """A step's state, inputs, outputs and work arrays (made once per arm).

    ``x``, ``v``: strokes and velocities (in and out of :func:`arm_step`); ``f``: cylinder
    forces, ``fx``, ``fy``: the tool force; ``out``: the 16 outputs (strokes, velocities,
    theta1, theta2, d3, theta4, tool x, y, vx, vy).
    """

    def __init__(self):
        self.x = [0.0] * 4
        self.v = [0.0] * 4
        self.f = [0.0] * 4
        self.fx = 0.0
        self.fy = 0.0
        self.out = [0.0] * 16
        self.acc = [0.0] * 4
        self.xn = [0.0] * 4
        self.vn = [0.0] * 4
        self.x2 = [0.0] * 4
        self.v2 = [0.0] * 4
        self.on = [0] * 4
        self.e2 = [0] * 4
        self.en = [0] * 4
        self.r = [0.0] * 4
        self.bd = [0.0] * 4
        self.kd = [0.0] * 4
        self.r2 = [0.0] * 4
        self.bd2 = [0.0] * 4
        self.kd2 = [0.0] * 4
        self.W = [0.0] * 16
        self.L = [0.0] * 10
        self.L2 = [0.0] * 10
        self.b = [0.0] * 4
        self.kv1 = [0.0] * 4
        self.kx1 = [0.0] * 4
        self.a2 = [0.0] * 4
        self.d = [0.0] * 4
        self.rx2 = [0.0] * 4
        self.kv2 = [0.0] * 4
        self.T = Terms()
        self.T2 = Terms()
        self.out_ok = 0     # 1 while out holds the outputs of (x, v) (set by outputs())


# ---------------------------------------------------------------------------- kinematics
def acos_map(k, c, psi, d):
    """``(theta, dtheta/dd, d2theta/dd2)`` of ``theta = psi - acos((k - d^2)/c)``, the argument
    clipped inside +-0.999999 (eqs. A.17, A.20)."""
    u = (k - d * d) / c
    if u > 0.999999:
        u = 0.999999
    elif u < -0.999999:
        u = -0.999999
    s = math.sqrt(1.0 - u * u)
    return (psi - math.acos(u), -2.0 * d / (c * s),
            -2.0 / (c * s) + 4.0 * d * d * u / (c * c * s * s * s))


def acos_jet(u0, u1, u2):
    """``acos`` of a jet ``(u, u', u'')``, the value clipped inside +-0.999999."""
    if u0 > 0.999999:
        u0 = 0.999999
    elif u0 < -0.999999:
        u0 = -0.999999
    s = math.sqrt(1.0 - u0 * u0)
    return (math.acos(u0), -u1 / s, -u2 / s - u0 * u1 * u1 / (s * s * s))


def div_jet(a0, a1, a2, b0, b1, b2):
    """The jet of ``a / b`` for the jets ``a`` and ``b``."""
    f = a0 / b0
    f1 = (a1 - f * b1) / b0
    return (f, f1, (a2 - 2.0 * f1 * b1 - f * b2) / b0)


def bucket_jet(c, d):
    """``(theta4, theta4', theta4'')`` of the bucket chain (eq. A.24) at the cylinder length
    ``d``."""
    h20, h21, h22 = acos_jet(c.h2k - c.h2c * d * d, -2.0 * c.h2c * d, -2.0 * c.h2c)
    cs = math.cos(c.h3off + h20)
    sn = math.sin(c.h3off + h20)
    q0 = c.fok - c.foc * cs
    q1 = c.foc * sn * h21
    q2 = c.foc * (cs * h21 * h21 + sn * h22)
    r0 = math.sqrt(q0)
    r1 = q1 / (2.0 * r0)
    r2 = q2 / (2.0 * r0) - q1 * q1 / (4.0 * q0 * r0)
    j0, j1, j2 = div_jet(c.p31k + q0, q1, q2, c.p31c * r0, c.p31c * r1, c.p31c * r2)
    p310, p311, p312 = acos_jet(j0, j1, j2)
    j0, j1, j2 = div_jet(c.p32k + q0, q1, q2, c.p32c * r0, c.p32c * r1, c.p32c * r2)
    p320, p321, p322 = acos_jet(j0, j1, j2)
    return (c.th4off - p310 - p320, -p311 - p321, -p312 - p322)


def joint_maps(c, x0, x1, x2, x3, T):
    """The joint maps of the strokes into ``T.jm`` (see :class:`Terms`)."""
    jm = T.jm
    jm[0], jm[1], jm[2] = acos_map(c.k1, c.c1, c.psi1, c.dmin[0] + x0)
    jm[3], jm[4], jm[5] = acos_map(c.k2, c.c2, c.psi2, c.dmin[1] + x1)
    jm[6] = c.dmin[2] + x2
    jm[7], jm[8], jm[9] = bucket_jet(c, c.dmin[3] + x3)


def link_frames(T, v0, v1, v3):
    """The links' directions and angular rates from the joint maps in ``T.jm`` and the
    stroke velocities, into ``T.fr``: ``cos, sin`` of ``phi1 = th1``, ``phi2 = th1 + th2``,
    ``phi4 = phi2 + th4``, then ``w1 = phi1'``, ``w2 = phi2'``, ``w4 = phi4'``."""
    jm = T.jm
    p2 = jm[0] + jm[3]
    p4 = p2 + jm[7]
    fr = T.fr
    fr[0] = math.cos(jm[0])
    fr[1] = math.sin(jm[0])
    fr[2] = math.cos(p2)
    fr[3] = math.sin(p2)
    fr[4] = math.cos(p4)
    fr[5] = math.sin(p4)
    fr[6] = jm[1] * v0
    fr[7] = fr[6] + jm[4] * v1
    fr[8] = fr[7] + jm[8] * v3


def tool_from_maps(c, T, v0, v1, v2, v3):
    """Tool point ``(x, y, vx, vy)`` from the joint maps in ``T.jm`` and the velocities."""
    link_frames(T, v0, v1, v3)
    fr = T.fr
    c1 = fr[0]
    s1 = fr[1]
    c2 = fr[2]
    s2 = fr[3]
    c4 = fr[4]
    s4 = fr[5]
    w1 = fr[6]
    w2 = fr[7]
    w4 = fr[8]
    d3 = T.jm[6]
    a1 = c.a1
    a4 = c.a4
    return (a1 * c1 + d3 * s2 + a4 * c4, a1 * s1 - d3 * c2 + a4 * s4,
            -a1 * s1 * w1 + v2 * s2 + d3 * c2 * w2 - a4 * s4 * w4,
            a1 * c1 * w1 - v2 * c2 + d3 * s2 * w2 + a4 * c4 * w4)


def tool(c, x0, x1, x2, x3, v0, v1, v2, v3, T):
    """Tool point ``(x, y, vx, vy)`` (m, m/s) at the strokes and velocities (``T`` is used for
    the joint maps)."""
    joint_maps(c, x0, x1, x2, x3, T)
    return tool_from_maps(c, T, v0, v1, v2, v3)


# ---------------------------------------------------------------------------- dynamics
def bodies(c, x0, x1, x2, x3, v0, v1, v2, v3, T):
    """The joint maps, the Jacobian columns, bias accelerations and heights of the four
    centres of mass and the tool Jacobian at the state, into ``T`` (see :class:`Terms`)."""
    joint_maps(c, x0, x1, x2, x3, T)
    link_frames(T, v0, v1, v3)
    jm = T.jm
    t1 = jm[1]
    t2 = jm[4]
    d3 = jm[6]
    t4 = jm[8]
    fr = T.fr
    c1 = fr[0]
    s1 = fr[1]
    c2 = fr[2]
    s2 = fr[3]
    c4 = fr[4]
    s4 = fr[5]
    w1 = fr[6]
    w2 = fr[7]
    w4 = fr[8]
    ab1 = jm[2] * v0 * v0
    ab2 = ab1 + jm[5] * v1 * v1
    ab4 = ab2 + jm[9] * v3 * v3
    w1s = w1 * w1
    w2s = w2 * w2
    w4s = w4 * w4
    a1 = c.a1
    a4 = c.a4
    jb = T.jb
    ab = T.ab
    yb = T.yb
    for i in range(32):
        jb[i] = 0.0
    ang = T.ang
    ang[0] = t1
    ang[1] = t2
    ang[2] = t4
    ang[3] = ab1
    ang[4] = ab2
    ang[5] = ab4

    # O1 = a1 e1: d/dphi1 and bias acceleration
    o1x = -a1 * s1
    o1y = a1 * c1
    o1ax = -a1 * w1s * c1 + a1 * ab1 * (-s1)
    o1ay = -a1 * w1s * s1 + a1 * ab1 * c1

    # body 1: u1 e1 + w1 n1
    u = c.u1
    w = c.w1
    P1x = -u * s1 - w * c1
    P1y = u * c1 - w * s1
    ae = -u * w1s - w * ab1
    an = u * ab1 - w * w1s
    jb[0] = P1x * t1
    jb[1] = P1y * t1
    ab[0] = ae * c1 - an * s1
    ab[1] = ae * s1 + an * c1
    yb[0] = u * s1 + w * c1

    # body 2: O1 - cm2 n2
    k = c.cm2
    P2x = k * c2
    P2y = k * s2
    ae = k * ab2
    an = k * w2s
    jb[8] = (o1x + P2x) * t1
    jb[9] = (o1y + P2y) * t1
    jb[10] = P2x * t2
    jb[11] = P2y * t2
    ab[2] = o1ax + ae * c2 - an * s2
    ab[3] = o1ay + ae * s2 + an * c2
    yb[1] = a1 * s1 - k * c2

    # body 3: O1 + cm3x e2 + (cm3y - d3) n2
    u = c.cm3x
    w = c.cm3y - d3
    P2x = -u * s2 - w * c2
    P2y = u * c2 - w * s2
    ae = -u * w2s + 2.0 * v2 * w2 - w * ab2
    an = u * ab2 - w * w2s
    jb[16] = (o1x + P2x) * t1
    jb[17] = (o1y + P2y) * t1
    jb[18] = P2x * t2
    jb[19] = P2y * t2
    jb[20] = s2
    jb[21] = -c2
    ab[4] = o1ax + ae * c2 - an * s2
    ab[5] = o1ay + ae * s2 + an * c2
    yb[2] = a1 * s1 + u * s2 + w * c2

    # O3 = O1 - d3 n2
    q2x = d3 * c2
    q2y = d3 * s2
    ae = 2.0 * v2 * w2 + d3 * ab2
    an = d3 * w2s
    o3ax = o1ax + ae * c2 - an * s2
    o3ay = o1ay + ae * s2 + an * c2
    o3y = a1 * s1 - d3 * c2

    # body 4: O3 + (a4 + cx) e4 + cy n4, cx, cy polynomials in x3 (eq. A.15)
    cx = c.cx[0] + (c.cx[1] + c.cx[2] * x3) * x3
    cy = c.cy[0] + (c.cy[1] + c.cy[2] * x3) * x3
    cxp = c.cx[1] + 2.0 * c.cx[2] * x3
    cyp = c.cy[1] + 2.0 * c.cy[2] * x3
    cxpp = 2.0 * c.cx[2]
    cypp = 2.0 * c.cy[2]
    u = a4 + cx
    w = cy
    P4x = -u * s4 - w * c4
    P4y = u * c4 - w * s4
    L4x = cxp * c4 - cyp * s4
    L4y = cxp * s4 + cyp * c4
    vv = v3 * v3
    ae = cxpp * vv - u * w4s - 2.0 * cyp * v3 * w4 - w * ab4
    an = cypp * vv + 2.0 * cxp * v3 * w4 + u * ab4 - w * w4s
    jb[24] = (o1x + q2x + P4x) * t1
    jb[25] = (o1y + q2y + P4y) * t1
    jb[26] = (q2x + P4x) * t2
    jb[27] = (q2y + P4y) * t2
    jb[28] = s2
    jb[29] = -c2
    jb[30] = P4x * t4 + L4x
    jb[31] = P4y * t4 + L4y
    ab[6] = o3ax + ae * c4 - an * s4
    ab[7] = o3ay + ae * s4 + an * c4
    yb[3] = o3y + u * s4 + w * c4

    # tool point O4 = O3 + a4 e4
    P4x = -a4 * s4
    P4y = a4 * c4
    jt = T.jt
    jt[0] = (o1x + q2x + P4x) * t1
    jt[1] = (o1y + q2y + P4y) * t1
    jt[2] = (q2x + P4x) * t2
    jt[3] = (q2y + P4y) * t2
    jt[4] = s2
    jt[5] = -c2
    jt[6] = P4x * t4
    jt[7] = P4y * t4


def terms(c, x0, x1, x2, x3, v0, v1, v2, v3, T):
    """The dynamic terms of eq. 2.35 at the state into ``T`` (see :class:`Terms`): the sums
    over the links of :func:`bodies` written out with the sparsity of the Jacobians (link k
    moves with the strokes 0..k only)."""
    bodies(c, x0, x1, x2, x3, v0, v1, v2, v3, T)
    jb = T.jb
    ab = T.ab
    t1 = T.ang[0]
    t2 = T.ang[1]
    t4 = T.ang[2]
    ab1 = T.ang[3]
    ab2 = T.ang[4]
    ab4 = T.ang[5]
    a0x = jb[0]
    a0y = jb[1]
    b0x = jb[8]
    b0y = jb[9]
    b1x = jb[10]
    b1y = jb[11]
    c0x = jb[16]
    c0y = jb[17]
    c1x = jb[18]
    c1y = jb[19]
    c2x = jb[20]
    c2y = jb[21]
    d0x = jb[24]
    d0y = jb[25]
    d1x = jb[26]
    d1y = jb[27]
    d2x = jb[28]
    d2y = jb[29]
    d3x = jb[30]
    d3y = jb[31]
    e1x = ab[0]
    e1y = ab[1]
    e2x = ab[2]
    e2y = ab[3]
    e3x = ab[4]
    e3y = ab[5]
    e4x = ab[6]
    e4y = ab[7]
    m1 = c.m1
    m2 = c.m2
    m3 = c.m3
    m4 = c.m4
    I1 = c.I1
    I23 = c.I23
    I4 = c.I4
    I234 = I23 + I4
    g = c.g
    M00 = (m1 * (a0x * a0x + a0y * a0y) + m2 * (b0x * b0x + b0y * b0y)
           + m3 * (c0x * c0x + c0y * c0y) + m4 * (d0x * d0x + d0y * d0y)
           + (I1 + I234) * t1 * t1)
    M01 = (m2 * (b0x * b1x + b0y * b1y) + m3 * (c0x * c1x + c0y * c1y)
           + m4 * (d0x * d1x + d0y * d1y) + I234 * t1 * t2)
    M02 = m3 * (c0x * c2x + c0y * c2y) + m4 * (d0x * d2x + d0y * d2y)
    M03 = m4 * (d0x * d3x + d0y * d3y) + I4 * t1 * t4
    M11 = (m2 * (b1x * b1x + b1y * b1y) + m3 * (c1x * c1x + c1y * c1y)
           + m4 * (d1x * d1x + d1y * d1y) + I234 * t2 * t2)
    M12 = m3 * (c1x * c2x + c1y * c2y) + m4 * (d1x * d2x + d1y * d2y)
    M13 = m4 * (d1x * d3x + d1y * d3y) + I4 * t2 * t4
    M22 = m3 * (c2x * c2x + c2y * c2y) + m4 * (d2x * d2x + d2y * d2y)
    M23 = m4 * (d2x * d3x + d2y * d3y)
    M33 = m4 * (d3x * d3x + d3y * d3y) + I4 * t4 * t4
    i4a = I4 * ab4
    i234a = I23 * ab2 + i4a
    h = T.h
    h[0] = (m1 * (a0x * e1x + a0y * e1y) + m2 * (b0x * e2x + b0y * e2y)
            + m3 * (c0x * e3x + c0y * e3y) + m4 * (d0x * e4x + d0y * e4y)
            + t1 * (I1 * ab1 + i234a))
    h[1] = (m2 * (b1x * e2x + b1y * e2y) + m3 * (c1x * e3x + c1y * e3y)
            + m4 * (d1x * e4x + d1y * e4y) + t2 * i234a)
    h[2] = m3 * (c2x * e3x + c2y * e3y) + m4 * (d2x * e4x + d2y * e4y)
    h[3] = m4 * (d3x * e4x + d3y * e4y) + t4 * i4a
    G = T.G
    G[0] = g * (m1 * a0y + m2 * b0y + m3 * c0y + m4 * d0y)
    G[1] = g * (m2 * b1y + m3 * c1y + m4 * d1y)
    G[2] = g * (m3 * c2y + m4 * d2y)
    G[3] = g * m4 * d3y
    M = T.M
    M[0] = M00
    M[1] = M01
    M[2] = M02
    M[3] = M03
    M[4] = M01
    M[5] = M11
    M[6] = M12
    M[7] = M13
    M[8] = M02
    M[9] = M12
    M[10] = M22
    M[11] = M23
    M[12] = M03
    M[13] = M13
    M[14] = M23
    M[15] = M33


def potential(c, x0, x1, x2, x3, T):
    """Potential energy (J) of the links' weights, zero at the height of O0 (eq. 2.18)."""
    bodies(c, x0, x1, x2, x3, 0.0, 0.0, 0.0, 0.0, T)
    yb = T.yb
    return c.g * (c.m1 * yb[0] + c.m2 * yb[1] + c.m3 * yb[2] + c.m4 * yb[3])


# ---------------------------------------------------------------------------- forces
def friction(B, fc, fs, ic1, ic2, v):
    """Friction force (N) at the stroke velocity ``v`` (m/s) and its slope (N s/m), eq. 7.39:
    ``B v + tanh(v/c2) (F_c + F_s exp(-|v|/c1))`` with ``ic1 = 1/c1``, ``ic2 = 1/c2``.

    The slope is the exact ``dF_f/dv = B + (F_c + F_s e^{-|v|/c1}) / (c2 cosh^2(v/c2))
    - |tanh(v/c2)| F_s e^{-|v|/c1} / c1``, clipped at 0 so the implicit stage matrix stays
    positive definite (any matrix keeps the order of the W-method, but the exact slope is what
    keeps the error small in the stiff sticking regime: leaving the Stribeck term out made the
    internal-step sensitivity ten times larger)."""
    z = v * ic2
    if z > 20.0:
        th = 1.0
        sech2 = 0.0
    elif z < -20.0:
        th = -1.0
        sech2 = 0.0
    else:
        th = math.tanh(z)
        sech2 = 1.0 - th * th
    ex = fs * math.exp(-abs(v) * ic1)
    level = fc + ex
    slope = B + level * sech2 * ic2 - abs(th) * ex * ic1
    return (B * v + th * level, slope if slope > 0.0 else 0.0)


def end_stop(x, v, lo, hi, k, cc, ramp):
    """Compliant end stop: ``(force on the piston, engaged stiffness, engaged damping)``; the
    damping ramps in over the first ``ramp`` of penetration and the stop only pushes."""
    if x < lo:
        p = lo - x
        ce = cc if p >= ramp else cc * p / ramp
        f = k * p - ce * v
        if f > 0.0:
            return (f, k, ce)
        return (0.0, k, 0.0)
    if x > hi:
        p = x - hi
        ce = cc if p >= ramp else cc * p / ramp
        f = k * p + ce * v
        if f > 0.0:
            return (-f, k, ce)
        return (0.0, k, 0.0)
    return (0.0, 0.0, 0.0)


def forces(c, x, v, f, fx, fy, on, T, r, bd, kd):
    """Net generalised forces ``r`` and the stiff diagonal parts ``bd`` (damping) and ``kd``
    (stiffness) at ``(x, v)`` with the dynamic terms ``T``; ``on[i]`` forces the end stop of
    cylinder ``i`` into the stiff parts."""
    for i in range(4):
        xi = x[i]
        vi = v[i]
        ff, slope = friction(c.fb[i], c.ffc[i], c.ffs[i], c.fic1[i], c.fic2[i], vi)
        lo = c.slo[i]
        hi = c.shi[i]
        k = c.sk[i]
        cc = c.sc[i]
        if on[i] or not (lo <= xi and xi <= hi):
            cc *= math.sqrt(T.M[5 * i])
        fes, ke, ce = end_stop(xi, vi, lo, hi, k, cc, c.sramp[i])
        if on[i]:
            ke = k
            ce = cc
        r[i] = f[i] + T.jt[2 * i] * fx + T.jt[2 * i + 1] * fy - T.h[i] - T.G[i] - ff + fes
        bd[i] = slope + ce
        kd[i] = ke


def chol(A, L):
    """Lower Cholesky factor of the 4x4 SPD matrix ``A`` (row major) into ``L``
    (a00, l10, l20, l30, a11, l21, l31, a22, l32, a33)."""
    a00 = math.sqrt(A[0])
    l10 = A[4] / a00
    l20 = A[8] / a00
    l30 = A[12] / a00
    a11 = math.sqrt(A[5] - l10 * l10)
    l21 = (A[9] - l20 * l10) / a11
    l31 = (A[13] - l30 * l10) / a11
    a22 = math.sqrt(A[10] - l20 * l20 - l21 * l21)
    l32 = (A[14] - l30 * l20 - l31 * l21) / a22
    a33 = math.sqrt(A[15] - l30 * l30 - l31 * l31 - l32 * l32)
    L[0] = a00
    L[1] = l10
    L[2] = l20
    L[3] = l30
    L[4] = a11
    L[5] = l21
    L[6] = l31
    L[7] = a22
    L[8] = l32
    L[9] = a33


def chol_solve(L, b, z):
    """``z`` with ``L L^T z = b``."""
    a00 = L[0]
    l10 = L[1]
    l20 = L[2]
    l30 = L[3]
    a11 = L[4]
    l21 = L[5]
    l31 = L[6]
    a22 = L[7]
    l32 = L[8]
    a33 = L[9]
    y0 = b[0] / a00
    y1 = (b[1] - l10 * y0) / a11
    y2 = (b[2] - l20 * y0 - l21 * y1) / a22
    y3 = (b[3] - l30 * y0 - l31 * y1 - l32 * y2) / a33
    z3 = y3 / a33
    z2 = (y2 - l32 * z3) / a22
    z1 = (y1 - l21 * z2 - l31 * z3) / a11
    z[0] = (y0 - l10 * z1 - l20 * z2 - l30 * z3) / a00
    z[1] = z1
    z[2] = z2
    z[3] = z3


def accel(c, w):
    """Stroke accelerations (m/s^2) into ``w.acc`` at ``(w.x, w.v)`` under the held forces
    ``w.f``, ``w.fx``, ``w.fy`` (no stop forced engaged); unchecked."""
    T = w.T
    terms(c, w.x[0], w.x[1], w.x[2], w.x[3], w.v[0], w.v[1], w.v[2], w.v[3], T)
    for i in range(4):
        w.on[i] = 0
    forces(c, w.x, w.v, w.f, w.fx, w.fy, w.on, T, w.r, w.bd, w.kd)
    chol(T.M, w.L)
    chol_solve(w.L, w.r, w.acc)


def arm_tool(c, y, ix, T):
    """Tool point ``(x, y, vx, vy)`` of the arm's state ``y[ix:ix + 8]`` (strokes, then
    velocities) of a system's state vector (``T`` is used for the joint maps)."""
    joint_maps(c, y[ix], y[ix + 1], y[ix + 2], y[ix + 3], T)
    return tool_from_maps(c, T, y[ix + 4], y[ix + 5], y[ix + 6], y[ix + 7])


def arm_rates(c, w, y, ix, dy):
    """The arm's continuous form: ``dy[ix:ix + 8]`` (the velocities, then :func:`accel`) from
    its state ``y[ix:ix + 8]`` under the held forces ``w.f``, ``w.fx``, ``w.fy``."""
    for i in range(4):
        w.x[i] = y[ix + i]
        w.v[i] = y[ix + 4 + i]
    accel(c, w)
    for i in range(4):
        dy[ix + i] = w.v[i]
        dy[ix + 4 + i] = w.acc[i]


def holding(c, w):
    """The cylinder forces (N) that hold the arm at rest at ``w.x`` under the tool force
    ``(w.fx, w.fy)``: ``G - J_t^T f_tool``, into ``w.acc``."""
    T = w.T
    terms(c, w.x[0], w.x[1], w.x[2], w.x[3], w.v[0], w.v[1], w.v[2], w.v[3], T)
    for i in range(4):
        w.acc[i] = T.G[i] - (T.jt[2 * i] * w.fx + T.jt[2 * i + 1] * w.fy)


# ---------------------------------------------------------------------------- the step
def engaged(c, x, on):
    """``on[i]``: whether cylinder ``i`` is on an end stop at the strokes ``x``."""
    for i in range(4):
        on[i] = 0 if (c.slo[i] <= x[i] and x[i] <= c.shi[i]) else 1


def ros2_pass(c, w, h):
    """One pass of the ROS2 sub-step from ``(w.x, w.v)`` (with ``w.T`` their terms and
    ``w.on`` the stops held engaged) into ``w.xn``, ``w.vn`` and the stage point ``w.x2``."""
    gh = c.gamma * h
    x = w.x
    v = w.v
    T = w.T
    M = T.M
    W = w.W
    bd = w.bd
    kd = w.kd
    kv1 = w.kv1
    kx1 = w.kx1
    x2 = w.x2
    v2 = w.v2
    rx2 = w.rx2
    kv2 = w.kv2
    b = w.b
    forces(c, x, v, w.f, w.fx, w.fy, w.on, T, w.r, bd, kd)
    for i in range(16):
        W[i] = M[i]
    for i in range(4):
        W[5 * i] += gh * bd[i] + gh * gh * kd[i]
    chol(W, w.L)
    for i in range(4):
        b[i] = w.r[i] - gh * kd[i] * v[i]
    chol_solve(w.L, b, kv1)
    for i in range(4):
        kx1[i] = v[i] + gh * kv1[i]
    for i in range(4):
        x2[i] = x[i] + h * kx1[i]
    for i in range(4):
        v2[i] = v[i] + h * kv1[i]
    T2 = w.T2
    terms(c, x2[0], x2[1], x2[2], x2[3], v2[0], v2[1], v2[2], v2[3], T2)
    for i in range(4):
        w.e2[i] = 0
    forces(c, x2, v2, w.f, w.fx, w.fy, w.e2, T2, w.r2, w.bd2, w.kd2)
    chol(T2.M, w.L2)
    chol_solve(w.L2, w.r2, w.a2)
    for i in range(4):
        w.d[i] = w.a2[i] - 2.0 * kv1[i]
    for i in range(4):
        rx2[i] = v2[i] - 2.0 * kx1[i]
    d = w.d
    for i in range(4):
        b[i] = (M[4 * i] * d[0] + M[4 * i + 1] * d[1] + M[4 * i + 2] * d[2]
                + M[4 * i + 3] * d[3] - gh * kd[i] * rx2[i])
    chol_solve(w.L, b, kv2)
    for i in range(4):
        w.xn[i] = x[i] + h * (1.5 * kx1[i] + 0.5 * (rx2[i] + gh * kv2[i]))
    for i in range(4):
        w.vn[i] = v[i] + h * (1.5 * kv1[i] + 0.5 * kv2[i])


def ros2_step(c, w, h):
    """One ROS2 sub-step of length ``h`` (s) from ``(w.x, w.v)`` into ``(w.xn, w.vn)``: the
    stops engaged at the start, the stage point or the end are held in the stiff part, the pass
    repeated once when the stage point or the end reached a stop the first pass left out."""
    engaged(c, w.x, w.on)
    terms(c, w.x[0], w.x[1], w.x[2], w.x[3], w.v[0], w.v[1], w.v[2], w.v[3], w.T)
    on = w.on
    for _it in range(2):
        ros2_pass(c, w, h)
        engaged(c, w.x2, w.e2)
        engaged(c, w.xn, w.en)
        same = 1
        for i in range(4):
            need = 1 if (on[i] or w.e2[i] or w.en[i]) else 0
            if need != on[i]:
                same = 0
            on[i] = need
        if same:
            break


def outputs(c, w):
    """The 16 outputs of the state ``(w.x, w.v)`` into ``w.out`` (and ``w.out_ok`` = 1)."""
    T = w.T
    w.out_ok = 1
    out = w.out
    for i in range(4):
        out[i] = w.x[i]
        out[4 + i] = w.v[i]
    joint_maps(c, w.x[0], w.x[1], w.x[2], w.x[3], T)
    out[8] = T.jm[0]
    out[9] = T.jm[3]
    out[10] = T.jm[6]
    out[11] = T.jm[7]
    out[12], out[13], out[14], out[15] = tool_from_maps(c, T, w.v[0], w.v[1], w.v[2], w.v[3])


def arm_step(c, w, hs, n):
    """``n`` ROS2 sub-steps of ``hs`` (s) from ``(w.x, w.v)`` with the forces held, then the
    valid-range guard; ``w.x``, ``w.v`` and ``w.out`` take the new state. Returns 1 (and leaves
    ``w.x``, ``w.v`` as they were, the new state in ``w.xn``, ``w.vn``) when it is not finite,
    else 0."""
    x0 = w.x[0]
    x1 = w.x[1]
    x2 = w.x[2]
    x3 = w.x[3]
    v0 = w.v[0]
    v1 = w.v[1]
    v2 = w.v[2]
    v3 = w.v[3]
    for _s in range(n):
        ros2_step(c, w, hs)
        for i in range(4):
            w.x[i] = w.xn[i]
            w.v[i] = w.vn[i]
    finite = 1
    for i in range(4):
        if not (math.isfinite(w.x[i]) and math.isfinite(w.v[i])):
            finite = 0
    if not finite:
        for i in range(4):
            w.xn[i] = w.x[i]
            w.vn[i] = w.v[i]
        w.x[0] = x0
        w.x[1] = x1
        w.x[2] = x2
        w.x[3] = x3
        w.v[0] = v0
        w.v[1] = v1
        w.v[2] = v2
        w.v[3] = v3
        return 1
    for i in range(4):
        if w.x[i] < c.vlo[i]:
            w.x[i] = c.vlo[i]
            w.v[i] = 0.0 if 0.0 > w.v[i] else w.v[i]
        elif w.x[i] > c.vhi[i]:
            w.x[i] = c.vhi[i]
            w.v[i] = 0.0 if 0.0 < w.v[i] else w.v[i]
    outputs(c, w)
    return 0


class ArmStepper:
    """The BackhoeMechanics FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_mechanics`; the contract of
    :class:`components.kernels.hydraulics.DriveStepper`).

    The arm's state is ``(w.x, w.v)`` of its work record ``w``
    (:class:`components.mechanics.Arm` keeps it there). The inputs are the four cylinder
    forces and the tool force ``x, y``; the outputs the 16 of :func:`outputs`, which must all
    be finite. A step is ``n = ceil(h / max_substep)`` ROS2 sub-steps (:func:`arm_step`).
    ``read()`` writes the holding forces (:func:`holding`, computed when read: they depend
    directly on the tool force) at ``reads``, counts itself in ``read_count`` and returns 0;
    the binary calls it, with every input in its range, where a host reads them.
    """

    def __init__(self, c, w, values, inputs, outputs, reads, max_substep):
        if len(inputs) != 6 or len(outputs) != 16 or len(reads) != 4:
            raise ValueError(f"ArmStepper: needs the indices of 6 inputs, of 16 outputs and "
                             f"of the 4 read, got {len(inputs)}, {len(outputs)} and "
                             f"{len(reads)}")
        self.c = c
        self.w = w
        self.values = values
        self.inputs = array("i", inputs)
        self.outputs = array("i", outputs)
        self.reads = array("i", reads)
        self.read_count = 0
        self.max_substep = max_substep
        self.plan_h = 0.0
        self.n = 1
        self.hs = 0.0
        self.step_in = 0.0
        self.h = 0.0
        self.t = 0.0
        self.steps = 0

    def step(self, t, h):
        """Take the step from ``t`` of ``h`` on the values (0), or decline it (1)."""
        if h != self.step_in or self.h <= 0.0:
            return 1
        values = self.values
        inputs = self.inputs
        if self.h != self.plan_h:
            n = int(math.ceil(self.h / self.max_substep - 1e-9))
            self.n = n if n > 1 else 1
            self.hs = self.h / self.n
            self.plan_h = self.h
        w = self.w
        x0 = w.x[0]
        x1 = w.x[1]
        x2 = w.x[2]
        x3 = w.x[3]
        v0 = w.v[0]
        v1 = w.v[1]
        v2 = w.v[2]
        v3 = w.v[3]
        for i in range(4):
            w.f[i] = values[inputs[i]]
        w.fx = values[inputs[4]]
        w.fy = values[inputs[5]]
        try:
            bad = arm_step(self.c, w, self.hs, self.n)
        except (ValueError, ZeroDivisionError, OverflowError):
            bad = 1      # the interpreted arithmetic failed: do_step reports it
        if not bad:
            for i in range(16):
                if not math.isfinite(w.out[i]):
                    bad = 1
        if bad:          # the state as before the call
            w.x[0] = x0
            w.x[1] = x1
            w.x[2] = x2
            w.x[3] = x3
            w.v[0] = v0
            w.v[1] = v1
            w.v[2] = v2
            w.v[3] = v3
            w.out_ok = 0
            return 1
        outputs = self.outputs
        for i in range(16):
            values[outputs[i]] = w.out[i]
        self.t = t
        self.steps += 1
        return 0

    def read(self):
        """The holding forces at the present state under the tool force of the values into
        the values at ``reads``; 0."""
        values = self.values
        w = self.w
        w.fx = values[self.inputs[4]]
        w.fy = values[self.inputs[5]]
        holding(self.c, w)
        reads = self.reads
        for i in range(4):
            values[reads[i]] = w.acc[i]
        self.read_count += 1
        return 0


# ---------------------------------------------------------------------------- the loads
#: The loads' codes in :class:`LoadConstants` (``kind``): none, chain, pallet.
LOAD_NONE, LOAD_CHAIN, LOAD_PALLET = 0, 1, 2


class LoadConstants:
    """The constants of a load on the tool point (:mod:`components.loads`): its ``kind``,
    gravity ``g``; the chain's ``density``, ``length``, ``ground_y``; the pallet's ``mass``,
    leash ``k, c`` and rest length ``L0``, the height ``y_rest`` where it stands, the ground
    contact's ``ground_k``, damping ``cg`` and ramp, the longest RK4 sub-step."""

    def __init__(self, kind, g, density, length, ground_y, mass, k, c, L0, y_rest, ground_k,
                 cg, ground_ramp, max_substep):
        self.kind = kind
        self.g = g
        self.density = density
        self.length = length
        self.ground_y = ground_y
        self.mass = mass
        self.k = k
        self.c = c
        self.L0 = L0
        self.y_rest = y_rest
        self.ground_k = ground_k
        self.cg = cg
        self.ground_ramp = ground_ramp
        self.max_substep = max_substep


class LoadState:
    """A load's state: the pallet's eye height ``y`` and velocity ``v`` (a step that would
    make them non-finite keeps them and leaves its result in ``y_bad, v_bad``), and the mean
    force ``f_mean_x, f_mean_y`` of the last step (:func:`load_step_mean`)."""

    def __init__(self, y, v):
        self.y = y
        self.v = v
        self.y_bad = 0.0
        self.v_bad = 0.0
        self.f_mean_x = 0.0
        self.f_mean_y = 0.0


def chain_force(c, tool_y):
    """The chain's vertical force on the tool (N, <= 0) at the tool height ``tool_y``: the
    weight of the lifted length ``clip(tool_y - ground_y, 0, length)``."""
    lifted = tool_y - c.ground_y
    lifted = 0.0 if 0.0 > lifted else lifted        # Python's max(lifted, 0.0)
    lifted = c.length if c.length < lifted else lifted
    return -c.density * c.g * lifted


def pallet_tension(c, tool_y, tool_vy, y, v):
    """The leash tension (N, >= 0) between the tool at ``tool_y, tool_vy`` and the pallet at
    ``y, v``: a spring-damper that only pulls."""
    s = tool_y - y - c.L0
    if s <= 0.0:
        return 0.0
    t = c.k * s + c.c * (tool_vy - v)
    return t if t > 0.0 else 0.0


def pallet_ground(c, y, v):
    """The ground's force on the pallet (N, >= 0, upwards): a spring and a damper that ramps
    in over the first ``ground_ramp`` of the compression."""
    pen = c.y_rest - y
    if pen <= 0.0:
        return 0.0
    cd = c.cg if pen >= c.ground_ramp else c.cg * pen / c.ground_ramp
    n = c.ground_k * pen - cd * v
    return n if n > 0.0 else 0.0


def pallet_accel(c, tool_y, tool_vy, y, v):
    """The pallet's acceleration (m/s^2): leash and ground forces over the mass, less g."""
    return (pallet_tension(c, tool_y, tool_vy, y, v) + pallet_ground(c, y, v)) / c.mass - c.g


def load_force_y(c, st, tool_y, tool_vy):
    """The load's vertical force on the tool point (N; the horizontal one is 0)."""
    if c.kind == LOAD_CHAIN:
        return chain_force(c, tool_y)
    if c.kind == LOAD_PALLET:
        return -pallet_tension(c, tool_y, tool_vy, st.y, st.v)
    return 0.0


def load_advance(c, st, h, ty, tvy):
    """Advance the pallet by ``h`` (s), the tool moving from ``ty`` at ``tvy``: fixed RK4
    sub-steps of at most ``max_substep``. Returns 1 (the state kept, the result in ``y_bad,
    v_bad``) when the new state is not finite, else 0; the other loads have no state."""
    if c.kind != LOAD_PALLET:
        return 0
    n = int(math.ceil(h / c.max_substep - 1e-9))
    n = n if n > 1 else 1
    hs = h / n
    y = st.y
    v = st.v
    for i in range(n):
        t = i * hs
        y1 = ty + tvy * t
        y2 = ty + tvy * (t + 0.5 * hs)
        y3 = ty + tvy * (t + hs)
        a1 = v
        b1 = pallet_accel(c, y1, tvy, y, v)
        a2 = v + 0.5 * hs * b1
        b2 = pallet_accel(c, y2, tvy, y + 0.5 * hs * a1, a2)
        a3 = v + 0.5 * hs * b2
        b3 = pallet_accel(c, y2, tvy, y + 0.5 * hs * a2, a3)
        a4 = v + hs * b3
        b4 = pallet_accel(c, y3, tvy, y + hs * a3, a4)
        y += hs * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        v += hs * (b1 + 2.0 * b2 + 2.0 * b3 + b4) / 6.0
    if not (math.isfinite(y) and math.isfinite(v)):
        st.y_bad = y
        st.v_bad = v
        return 1
    st.y = y
    st.v = v
    return 0


def load_step_mean(c, st, h, tx, ty, tvx, tvy):
    """A communication step of the load (:func:`load_advance`) with the mean force over it
    into ``st.f_mean_x, f_mean_y``: the trapezoid of the forces at the start and at the end,
    the tool moving on at its velocity (the impulse over the step, divided by it). Returns 0,
    or changes nothing but ``y_bad, v_bad`` and returns 1 when the new state would not be
    finite, 2 when the tool point at the end is not, 3 when the mean force is not."""
    if not (math.isfinite(tx + tvx * h) and math.isfinite(ty + tvy * h)):
        return 2
    y = st.y
    v = st.v
    f0 = load_force_y(c, st, ty, tvy)
    if load_advance(c, st, h, ty, tvy):
        return 1
    f1 = load_force_y(c, st, ty + tvy * h, tvy)
    f_mean_y = 0.5 * (f0 + f1)
    if not math.isfinite(f_mean_y):
        st.y = y
        st.v = v
        return 3
    st.f_mean_x = 0.5 * (0.0 + 0.0)
    st.f_mean_y = f_mean_y
    return 0


class LoadStepper:
    """The Payload FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_payload`; the contract of
    :class:`components.kernels.hydraulics.DriveStepper`): the inputs ``tool_x, tool_y,
    tool_vx, tool_vy`` at ``inputs``, the outputs ``f_mean_x, f_mean_y`` at ``outputs``
    (:func:`load_step_mean`); a step whose state would not be finite is declined.
    ``read()`` writes the force ``f_x, f_y`` (computed when read: it depends directly on the
    inputs) at ``reads``, counts itself in ``read_count`` and returns 0; the binary calls it,
    with every input in its range, where a host reads them."""

    def __init__(self, c, st, values, inputs, outputs, reads):
        if len(inputs) != 4 or len(outputs) != 2 or len(reads) != 2:
            raise ValueError(f"LoadStepper: needs the indices of 4 inputs, of 2 outputs and "
                             f"of the 2 read, got {len(inputs)}, {len(outputs)} and "
                             f"{len(reads)}")
        self.c = c
        self.st = st
        self.values = values
        self.inputs = array("i", inputs)
        self.outputs = array("i", outputs)
        self.reads = array("i", reads)
        self.read_count = 0
        self.step_in = 0.0
        self.h = 0.0
        self.t = 0.0
        self.steps = 0

    def step(self, t, h):
        """Take the step from ``t`` of ``h`` on the values (0), or decline it (1)."""
        if h != self.step_in or self.h <= 0.0:
            return 1
        values = self.values
        inputs = self.inputs
        st = self.st
        if load_step_mean(self.c, st, self.h, values[inputs[0]], values[inputs[1]],
                          values[inputs[2]], values[inputs[3]]):
            return 1
        values[self.outputs[0]] = st.f_mean_x
        values[self.outputs[1]] = st.f_mean_y
        self.t = t
        self.steps += 1
        return 0

    def read(self):
        """The force on the tool point into the values at ``reads``; 0."""
        values = self.values
        values[self.reads[0]] = 0.0
        values[self.reads[1]] = load_force_y(self.c, self.st, values[self.inputs[1]],
                                             values[self.inputs[3]])
        self.read_count += 1
        return 0


# ---------------------------------------------------------------------------- the rig
def rig_arm_rates(c, w, lc, st, T, y, ix, il, dy):
    """The arm's and the load's part of the rig's continuous form (the monolithic reference,
    :mod:`cosim.reference.rates`): ``dy[ix:ix + 8]`` of the arm (:func:`arm_rates`) under the
    cylinder forces held in ``w.f`` and the load's force (:func:`load_force_y`) at the tool
    point of ``y`` (:func:`arm_tool`, with ``T``); with the pallet, whose height and velocity
    are ``y[il], y[il + 1]`` (copied into ``st``), their rates too."""
    tool = arm_tool(c, y, ix, T)
    pallet = lc.kind == LOAD_PALLET
    if pallet:
        st.y = y[il]
        st.v = y[il + 1]
    w.fx = 0.0
    w.fy = load_force_y(lc, st, tool[1], tool[3])
    arm_rates(c, w, y, ix, dy)
    if pallet:
        dy[il] = st.v
        dy[il + 1] = pallet_accel(lc, tool[1], tool[3], st.y, st.v)
