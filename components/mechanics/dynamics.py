"""Multibody dynamics of the arm in cylinder space (eqs. 2.10-2.35, Appendix A.3/A.6).

The generalised coordinates are the cylinder strokes ``x`` themselves (each joint coordinate is a
function of one stroke, eq. A.28), so the Euler-Lagrange equations of eq. 2.9 directly give the
cylinder-space form of eq. 2.35::

    M(x) xdd + h(x, xd) + G(x) = f_cyl + J_t(x)^T f_tool

with, summed over the four links b (eqs. 2.16-2.18),

- ``M = sum_b m_b J_b^T J_b + I_b Jw_b^T Jw_b``, where ``J_b = d r_cb / dx`` (2x4, planar part of
  eqs. 2.12-2.14 and A.43-A.45, chained with ``dq/dx`` of eq. A.30) and ``Jw_b = d phi_b / dx``;
  this equals ``V^T D(q) V`` of eq. 2.35 (``D`` of eq. 2.17, ``V = diag(dq/dx)``).
- ``h = sum_b m_b J_b^T (Jdot_b xd) + I_b Jw_b^T (Jwdot_b xd)`` (velocity-product terms; it equals
  ``C xd`` of eq. 2.35 including the ``D Vdot`` part). ``Jdot xd`` is the acceleration of the
  centre of mass with ``xdd = 0``, computed in closed form.
- ``G = dP/dx`` with ``P = g sum_b m_b y_cb`` (eqs. 2.18, 2.26, 2.32).
- cylinder forces enter by virtual work (generalised force of ``f_cyl`` on ``x`` is ``f_cyl``),
  i.e. joint torques ``tau_i = f_i dd_i/dq_i`` (eq. A.41 as read in docs/model-notes.md); the
  tool force enters through the tool-point Jacobian ``J_t = d O4 / dx``.

The centre of mass of link 4 moves with the bucket stroke (eq. A.15); it is treated as a point
mass ``m4`` at ``CM4(xp4)`` plus the constant inertia ``I4`` about it, whose kinetic energy the
above formulas describe exactly. The link inertias act about the axis normal to the plane:
link 3 (extender) turns with the dipper (``phi2``).

Sign convention: a positive cylinder force extends the cylinder. Gravity forces ``G`` are the
cylinder forces that hold the arm at rest; the boom's is negative (tension), as in Figure 2.10.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..parameters.mechanics import ArmParams
from .kinematics import KinematicModel, check_strokes, joint_maps, kinematic_model


class DynamicModel:
    """Constants of the dynamics precomputed from :class:`ArmParams` (plain floats)."""

    def __init__(self, params: ArmParams):
        m = params.mass
        self.params = params
        self.km: KinematicModel = kinematic_model(params)
        self.m1, self.m2, self.m3, self.m4 = m.m1, m.m2, m.m3, m.m4
        self.u1 = params.geometry.O0O1 + m.cm1_x
        self.w1 = m.cm1_y
        self.cm2 = m.cm2_z
        self.cm3x, self.cm3y = m.cm3_x, m.cm3_y
        self.cx = (m.cm4_x0, m.cm4_x1, m.cm4_x2)
        self.cy = (m.cm4_y0, m.cm4_y1, m.cm4_y2)
        self.I1, self.I23, self.I4 = m.I1, m.I2 + m.I3, m.I4
        self.g = m.g


@lru_cache(maxsize=16)
def dynamic_model(params: ArmParams) -> DynamicModel:
    """Cached :class:`DynamicModel` for a parameter set."""
    return DynamicModel(params)


def _points(dm: DynamicModel, x0, x1, x2, x3, v0, v1, v2, v3):
    """Jacobian columns, bias accelerations and heights of the four centres of mass and O4.

    Returns ``(bodies, ang, tool)`` where ``bodies`` is a list of ``(m, cols, ax, ay, y)`` with
    ``cols`` four ``(jx, jy)`` pairs, ``ang`` is ``(t1, t2, t4, ab1, ab2, ab4)`` (angular
    Jacobian entries and bias angular accelerations) and ``tool`` is ``(cols, ax, ay, px, py)``.
    """
    km = dm.km
    th1, t1, t1d, th2, t2, t2d, d3, th4, t4, t4d = joint_maps(km, x0, x1, x2, x3)
    p2 = th1 + th2
    p4 = p2 + th4
    c1, s1 = math.cos(th1), math.sin(th1)
    c2, s2 = math.cos(p2), math.sin(p2)
    c4, s4 = math.cos(p4), math.sin(p4)
    w1 = t1 * v0
    w2 = w1 + t2 * v1
    w4 = w2 + t4 * v3
    ab1 = t1d * v0 * v0
    ab2 = ab1 + t2d * v1 * v1
    ab4 = ab2 + t4d * v3 * v3
    w1s, w2s, w4s = w1 * w1, w2 * w2, w4 * w4
    a1 = km.a1
    a4 = km.a4

    # O1 = a1 e1: d/dphi1 and bias acceleration
    o1x, o1y = -a1 * s1, a1 * c1          # a1 n1
    o1ax = -a1 * w1s * c1 + a1 * ab1 * (-s1)
    o1ay = -a1 * w1s * s1 + a1 * ab1 * c1

    # body 1: u1 e1 + w1 n1
    u, w = dm.u1, dm.w1
    P1x, P1y = -u * s1 - w * c1, u * c1 - w * s1
    ae, an = -u * w1s - w * ab1, u * ab1 - w * w1s
    b1 = (dm.m1, ((P1x * t1, P1y * t1), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
          ae * c1 - an * s1, ae * s1 + an * c1, u * s1 + w * c1)

    # body 2: O1 - cm2 n2
    k = dm.cm2
    P2x, P2y = k * c2, k * s2             # cm2 e2
    ae, an = k * ab2, k * w2s
    b2 = (dm.m2, (((o1x + P2x) * t1, (o1y + P2y) * t1), (P2x * t2, P2y * t2),
                  (0.0, 0.0), (0.0, 0.0)),
          o1ax + ae * c2 - an * s2, o1ay + ae * s2 + an * c2, a1 * s1 - k * c2)

    # body 3: O1 + cm3x e2 + (cm3y - d3) n2
    u, w = dm.cm3x, dm.cm3y - d3
    P2x, P2y = -u * s2 - w * c2, u * c2 - w * s2
    ae = -u * w2s + 2.0 * v2 * w2 - w * ab2
    an = u * ab2 - w * w2s
    b3 = (dm.m3, (((o1x + P2x) * t1, (o1y + P2y) * t1), (P2x * t2, P2y * t2), (s2, -c2),
                  (0.0, 0.0)),
          o1ax + ae * c2 - an * s2, o1ay + ae * s2 + an * c2, a1 * s1 + u * s2 + w * c2)

    # O3 = O1 - d3 n2
    q2x, q2y = d3 * c2, d3 * s2           # d/dphi2 = d3 e2
    ae, an = 2.0 * v2 * w2 + d3 * ab2, d3 * w2s
    o3ax = o1ax + ae * c2 - an * s2
    o3ay = o1ay + ae * s2 + an * c2
    o3x, o3y = a1 * c1 + d3 * s2, a1 * s1 - d3 * c2

    # body 4: O3 + (a4 + cx) e4 + cy n4, cx, cy polynomials in x3 (eq. A.15)
    cx0, cx1, cx2 = dm.cx
    cy0, cy1, cy2 = dm.cy
    cx = cx0 + (cx1 + cx2 * x3) * x3
    cy = cy0 + (cy1 + cy2 * x3) * x3
    cxp, cyp = cx1 + 2.0 * cx2 * x3, cy1 + 2.0 * cy2 * x3
    cxpp, cypp = 2.0 * cx2, 2.0 * cy2
    u, w = a4 + cx, cy
    P4x, P4y = -u * s4 - w * c4, u * c4 - w * s4
    L4x, L4y = cxp * c4 - cyp * s4, cxp * s4 + cyp * c4
    vv = v3 * v3
    ae = cxpp * vv - u * w4s - 2.0 * cyp * v3 * w4 - w * ab4
    an = cypp * vv + 2.0 * cxp * v3 * w4 + u * ab4 - w * w4s
    b4 = (dm.m4, (((o1x + q2x + P4x) * t1, (o1y + q2y + P4y) * t1),
                  ((q2x + P4x) * t2, (q2y + P4y) * t2), (s2, -c2),
                  (P4x * t4 + L4x, P4y * t4 + L4y)),
          o3ax + ae * c4 - an * s4, o3ay + ae * s4 + an * c4, o3y + u * s4 + w * c4)

    # tool point O4 = O3 + a4 e4
    P4x, P4y = -a4 * s4, a4 * c4
    ae, an = -a4 * w4s, a4 * ab4
    tool = ((((o1x + q2x + P4x) * t1, (o1y + q2y + P4y) * t1),
             ((q2x + P4x) * t2, (q2y + P4y) * t2), (s2, -c2), (P4x * t4, P4y * t4)),
            o3ax + ae * c4 - an * s4, o3ay + ae * s4 + an * c4, o3x + a4 * c4, o3y + a4 * s4)
    return (b1, b2, b3, b4), (t1, t2, t4, ab1, ab2, ab4), tool


def terms_reference(dm: DynamicModel, x0, x1, x2, x3, v0, v1, v2, v3):
    """:func:`terms` written as the plain sums over links (slower; cross-check in the tests)."""
    bodies, (t1, t2, t4, ab1, ab2, ab4), tool = _points(dm, x0, x1, x2, x3, v0, v1, v2, v3)
    jw = ((t1, 0.0, 0.0, 0.0), (t1, t2, 0.0, 0.0), (t1, t2, 0.0, t4))
    inertia = (dm.I1, dm.I23, dm.I4)
    abias = (ab1, ab2, ab4)
    M = [[0.0] * 4 for _ in range(4)]
    h = [0.0] * 4
    G = [0.0] * 4
    g = dm.g
    for m, cols, ax, ay, _y in bodies:
        for j in range(4):
            jx, jy = cols[j]
            if jx == 0.0 and jy == 0.0:
                continue
            mjx, mjy = m * jx, m * jy
            h[j] += mjx * ax + mjy * ay
            G[j] += g * mjy
            row = M[j]
            for i in range(j + 1):
                kx, ky = cols[i]
                row[i] += mjx * kx + mjy * ky
    for inert, jwb, ab in zip(inertia, jw, abias, strict=True):
        for j in range(4):
            if jwb[j] == 0.0:
                continue
            h[j] += inert * jwb[j] * ab
            row = M[j]
            for i in range(j + 1):
                row[i] += inert * jwb[j] * jwb[i]
    for j in range(4):
        for i in range(j):
            M[i][j] = M[j][i]
    return M, h, G, tool[0]


def terms(dm: DynamicModel, x0, x1, x2, x3, v0, v1, v2, v3):
    """Cylinder-space ``M`` (4x4 nested lists), ``h`` and ``G`` (lists) and the tool Jacobian.

    Unchecked kernel. Returns ``(M, h, G, jt)`` with ``jt`` the tool-point Jacobian columns
    ``((dx/dx_j, dy/dx_j) for j in 0..3)``. The sums over links of :func:`terms_reference`
    written out with the sparsity of the Jacobians (link k moves with strokes 0..k only).
    """
    (b1, b2, b3, b4), (t1, t2, t4, ab1, ab2, ab4), tool = _points(dm, x0, x1, x2, x3,
                                                                  v0, v1, v2, v3)
    m1, ((a0x, a0y), _, _, _), e1x, e1y, _ = b1
    m2, ((b0x, b0y), (b1x, b1y), _, _), e2x, e2y, _ = b2
    m3, ((c0x, c0y), (c1x, c1y), (c2x, c2y), _), e3x, e3y, _ = b3
    m4, ((d0x, d0y), (d1x, d1y), (d2x, d2y), (d3x, d3y)), e4x, e4y, _ = b4
    I1, I23, I4 = dm.I1, dm.I23, dm.I4
    I234 = I23 + I4
    g = dm.g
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
    h0 = (m1 * (a0x * e1x + a0y * e1y) + m2 * (b0x * e2x + b0y * e2y)
          + m3 * (c0x * e3x + c0y * e3y) + m4 * (d0x * e4x + d0y * e4y)
          + t1 * (I1 * ab1 + i234a))
    h1 = (m2 * (b1x * e2x + b1y * e2y) + m3 * (c1x * e3x + c1y * e3y)
          + m4 * (d1x * e4x + d1y * e4y) + t2 * i234a)
    h2 = m3 * (c2x * e3x + c2y * e3y) + m4 * (d2x * e4x + d2y * e4y)
    h3 = m4 * (d3x * e4x + d3y * e4y) + t4 * i4a
    G = [g * (m1 * a0y + m2 * b0y + m3 * c0y + m4 * d0y),
         g * (m2 * b1y + m3 * c1y + m4 * d1y),
         g * (m3 * c2y + m4 * d2y),
         g * m4 * d3y]
    M = [[M00, M01, M02, M03], [M01, M11, M12, M13], [M02, M12, M22, M23],
         [M03, M13, M23, M33]]
    return M, [h0, h1, h2, h3], G, tool[0]


def potential_energy(dm: DynamicModel, x0, x1, x2, x3) -> float:
    """Gravitational potential ``P = g sum m_b y_cb`` (J), eq. 2.18, zero at the height of O0."""
    bodies, _, _ = _points(dm, x0, x1, x2, x3, 0.0, 0.0, 0.0, 0.0)
    return dm.g * sum(b[0] * b[4] for b in bodies)


def kinetic_energy(dm: DynamicModel, x, v) -> float:
    """Kinetic energy ``v^T M v / 2`` (J), eq. 2.17."""
    M, _, _, _ = terms(dm, *x, *v)
    return 0.5 * sum(v[i] * M[i][j] * v[j] for i in range(4) for j in range(4))


def coriolis_matrix_cylinder_kernel(dm: DynamicModel, x, v) -> np.ndarray:
    """Cylinder-space ``C(x, v)`` with ``C v = h`` and ``dM/dt - 2C`` skew-symmetric.

    ``C = sum_b m_b J_b^T Jdot_b + I_b Jw_b^T Jwdot_b``. ``Jdot_b = sum_k H_b[:, :, k] v_k`` is
    built from the bias acceleration ``a_b(v) = v^T H_b v`` (a quadratic form in ``v``) by
    polarisation: ``H_b e_l + ...`` from ``a_b(e_l + e_k) - a_b(e_l) - a_b(e_k)``; exact, no
    finite differences.
    """
    def bias(vv):
        bodies, ang, _ = _points(dm, *x, *vv)
        return ([(b[2], b[3]) for b in bodies], ang[3:])

    eye = np.eye(4)
    single = [bias(eye[i]) for i in range(4)]
    Hlin = np.zeros((4, 4, 4, 2))     # body, l, k, xy
    Hang = np.zeros((3, 4, 4))
    for l_ in range(4):
        for k in range(4):
            if k == l_:
                lin = np.array(single[l_][0])
                ang = np.array(single[l_][1])
            else:
                both = bias(eye[l_] + eye[k])
                lin = (np.array(both[0]) - np.array(single[l_][0]) - np.array(single[k][0])) / 2
                ang = (np.array(both[1]) - np.array(single[l_][1]) - np.array(single[k][1])) / 2
            Hlin[:, l_, k, :] = lin
            Hang[:, l_, k] = ang
    bodies, (t1, t2, t4, *_), _ = _points(dm, *x, *v)
    jw = np.array([(t1, 0, 0, 0), (t1, t2, 0, 0), (t1, t2, 0, t4)], dtype=float)
    C = np.zeros((4, 4))
    vv = np.asarray(v, dtype=float)
    for b, (m, cols, *_rest) in enumerate(bodies):
        J = np.array(cols).T            # 2x4
        Jdot = np.einsum("lkc,k->cl", Hlin[b], vv)
        C += m * J.T @ Jdot
    for a, inert in enumerate((dm.I1, dm.I23, dm.I4)):
        Jwdot = Hang[a] @ vv
        C += inert * np.outer(jw[a], Jwdot)
    return C


# ---------------------------------------------------------------- checked public functions
def _model(params: ArmParams | None) -> DynamicModel:
    return dynamic_model(params or ArmParams())


def mass_matrix_cylinder(x, params: ArmParams | None = None) -> np.ndarray:
    """Cylinder-space mass matrix ``M(x)`` (kg), eq. 2.35; symmetric positive definite, (4, 4)."""
    p = params or ArmParams()
    xs = check_strokes(x, p)
    return np.array(terms(_model(p), *xs, 0.0, 0.0, 0.0, 0.0)[0])


def gravity_cylinder_forces(x, params: ArmParams | None = None) -> np.ndarray:
    """Cylinder forces (N, positive extending) that hold the arm at rest at strokes ``x``.

    This is ``G`` of eq. 2.35 (``V^T G(q)`` by virtual work); without friction, applying these
    forces at rest keeps the arm at rest. Figure 2.10/2.11 plot the boom and dipper entries.
    """
    p = params or ArmParams()
    xs = check_strokes(x, p)
    return np.array(terms(_model(p), *xs, 0.0, 0.0, 0.0, 0.0)[2])


def velocity_forces_cylinder(x, v, params: ArmParams | None = None) -> np.ndarray:
    """Centrifugal and Coriolis forces ``h(x, v) = C(x, v) v`` (N) of eq. 2.35."""
    p = params or ArmParams()
    xs = check_strokes(x, p)
    return np.array(terms(_model(p), *xs, *(float(vi) for vi in v))[1])


def coriolis_matrix_cylinder(x, v, params: ArmParams | None = None) -> np.ndarray:
    """Cylinder-space ``C(x, v)`` (N s/m), see :func:`coriolis_matrix_cylinder_kernel`."""
    p = params or ArmParams()
    xs = check_strokes(x, p)
    return coriolis_matrix_cylinder_kernel(_model(p), xs, tuple(float(vi) for vi in v))


def joint_space_dynamics(x, v, params: ArmParams | None = None):
    """``D(q)``, ``C(q, qd)`` and ``G(q)`` of eq. 2.27 at ``q = q(x)``, ``qd = V(x) v``.

    With ``A = diag(dx/dq)`` (the lever arms of eq. A.41): ``D = A M A``,
    ``C = A (M Adot + C_x A)``, ``G = A G_x``; units kg m^2 / kg (prismatic d3), N m s / N s/m,
    N m / N.

    Returns
    -------
    D, C : ndarray (4, 4)
    G : ndarray (4,)
    qd : ndarray (4,)
        Joint velocities.
    """
    p = params or ArmParams()
    xs = check_strokes(x, p)
    vs = tuple(float(vi) for vi in v)
    dm = _model(p)
    r = joint_maps(dm.km, *xs)
    tp = np.array([r[1], r[4], 1.0, r[8]])          # dq/dx
    tpp = np.array([r[2], r[5], 0.0, r[9]])         # d2q/dx2
    A = np.diag(1.0 / tp)
    # d/dt (1/tp) = -tpp v / tp^2
    Adot = np.diag(-tpp * np.asarray(vs) / tp ** 2)
    M, _, Gx, _ = terms(dm, *xs, *vs)
    M = np.array(M)
    Cx = coriolis_matrix_cylinder_kernel(dm, xs, vs)
    D = A @ M @ A
    C = A @ (M @ Adot + Cx @ A)
    G = A @ np.array(Gx)
    return D, C, G, tp * np.asarray(vs)
