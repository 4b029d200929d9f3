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

import numpy as np

from ..kernels import mechanics as _k
from ..parameters.mechanics import ArmParams
from .constants import DynamicModel, arm_constants, dynamic_model
from .kinematics import check_strokes, joint_maps


def _points(dm: DynamicModel, x0, x1, x2, x3, v0, v1, v2, v3):
    """Jacobian columns, bias accelerations and heights of the four centres of mass and the
    tool Jacobian (:func:`components.kernels.mechanics.bodies`).

    Returns ``(bodies, ang, tool)`` where ``bodies`` is a list of ``(m, cols, ax, ay, y)`` with
    ``cols`` four ``(jx, jy)`` pairs, ``ang`` is ``(t1, t2, t4, ab1, ab2, ab4)`` (angular
    Jacobian entries and bias angular accelerations) and ``tool`` is ``(cols,)``.
    """
    T = _k.Terms()
    _k.bodies(arm_constants(dm.params), x0, x1, x2, x3, v0, v1, v2, v3, T)
    jb, ab, yb, jt = T.jb, T.ab, T.yb, T.jt
    masses = (dm.m1, dm.m2, dm.m3, dm.m4)
    out = tuple((masses[b], tuple((jb[8 * b + 2 * j], jb[8 * b + 2 * j + 1]) for j in range(4)),
                 ab[2 * b], ab[2 * b + 1], yb[b]) for b in range(4))
    return out, tuple(T.ang), (tuple((jt[2 * j], jt[2 * j + 1]) for j in range(4)),)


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

    Unchecked kernel (:func:`components.kernels.mechanics.terms`). Returns ``(M, h, G, jt)``
    with ``jt`` the tool-point Jacobian columns ``((dx/dx_j, dy/dx_j) for j in 0..3)``: the sums
    over links of :func:`terms_reference` written out with the sparsity of the Jacobians (link
    k moves with strokes 0..k only).
    """
    T = _k.Terms()
    _k.terms(arm_constants(dm.params), x0, x1, x2, x3, v0, v1, v2, v3, T)
    M, jt = T.M, T.jt
    return ([M[4 * i:4 * i + 4] for i in range(4)], list(T.h), list(T.G),
            tuple((jt[2 * j], jt[2 * j + 1]) for j in range(4)))


def potential_energy(dm: DynamicModel, x0, x1, x2, x3) -> float:
    """Gravitational potential ``P = g sum m_b y_cb`` (J), eq. 2.18, zero at the height of O0."""
    return _k.potential(arm_constants(dm.params), x0, x1, x2, x3, _k.Terms())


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
