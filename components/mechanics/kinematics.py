"""Kinematics of the backhoe arm: DH frames, stroke <-> joint maps, tool point and Jacobians.

Frames follow Table 2.1 with the DH matrix of eq. 2.3 (:func:`dh_transforms`); the joint
coordinates are ``q = (theta1, theta2, d3, theta4)`` (rad, rad, m, rad), anti-clockwise positive
(Figure 2.3). Every joint coordinate depends on one cylinder stroke only (eqs. A.16-A.28):

- boom, eq. A.17: ``theta1 = Psi1 - acos((k1 - d1^2)/c1)``, ``d1 = |AB|min + xp1``,
  ``k1 = |AO0|^2 + |BO0|^2``, ``c1 = 2 |AO0||BO0|``, ``Psi1 = pi - (phi01 + phi03)``. With the
  lengths of :class:`~components.parameters.mechanics.GeometryParams` this gives
  ``k1 = 2.677`` (printed 2.67), ``c1 = 1.343`` (printed 1.32, rounded), ``Psi1 = 1.5716``.
  Extending the boom cylinder *decreases* theta1 (the boom goes down); the boom is singular at
  ``xp1 = |AO0| + |BO0| - |AB|min = 0.835 m``, hence the valid range of ``ArmParams``.
- dipper, eq. A.20: ``theta2 = pi/2 - acos((k2 - d2^2)/c2)``, ``k2 = 1.611`` (printed 1.61),
  ``c2 = 0.854`` (printed 0.85).
- extender, eq. A.23: ``d3 = |O2O3|min + xp3``.
- bucket, eq. A.24: the trig chain E-F-H-O3-I-O4 (:func:`bucket_angle_trig`), with
  ``theta4 = 3 pi/2 - (phi31 + phi32 + phi33)`` and ``phiH3 = pi - (phiH1 - phiH2)`` as printed
  (an angle beyond pi, used only through its cosine). A 5th-order least-squares fit of this
  chain over the stroke has coefficients (-10.9, 85.3, -268, 422, -334, 109) against the printed
  eq. A.25 (-10.9, 85.4, -270.0, 428.1, -342.1, 112.6): the same curve. The printed polynomial
  itself is not usable: its coefficients are rounded to 0.1 in a badly conditioned monomial
  basis (a 0.05 change of the d^5 coefficient moves theta4 by 1.9 rad at d4 = 2 m); it drifts
  from the chain by up to 1.3 rad at full stroke and leaves the axes of Figure A.16. So the trig
  chain is the model, although the polynomial would be the obvious fallback where the two
  disagree (docs/model-notes.md, eq. A.25); the tests check chain vs. printed polynomial near full
  retraction (< 0.06 rad for d4 < 1.30 m) and the chain's theta4 range against Figure A.16.
  The hot loop evaluates the same chain with its first and second derivatives propagated
  analytically through every acos/sqrt/cos (:func:`_bucket_jet`), so value and derivatives are
  exactly consistent and the dynamics stay conservative. (A polynomial fit was tried and
  dropped: the chain's branch point at ``|EF| = |EH| + |FH| = 2.117 m``, 5 cm beyond the valid
  range, limits a degree-14 fit to 6e-5 rad.)

Derivatives ``dq/dx`` are eq. A.30 (with its lost minus signs restored); the torque multipliers
of eq. A.41 are ``M_ii = d d_i / d q_i = 1 / (dq_i/dx_i)`` by virtual work (docs/model-notes.md,
eq. A.41), which matches Figures A.17-A.19.

Planar coordinates: ``e_k = (cos phi_k, sin phi_k)`` with ``phi1 = theta1``,
``phi2 = theta1 + theta2``, ``phi4 = phi2 + theta4``; ``n_k`` is ``e_k`` turned by +90 deg. Then
``O1 = a1 e1``, ``z2 = -n2``, ``O3 = O1 - d3 n2``, ``O4 = O3 - |O3O4| e4`` (Table 2.1); the tool
point is O4.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import InputRangeError
from ..parameters.mechanics import ArmParams
from ..parameters.names import CYLINDERS


def dh_matrix(alpha: float, a: float, d: float, theta: float) -> np.ndarray:
    """Homogeneous DH transform of eq. 2.3 (Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha))."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def dh_transforms(q, params: ArmParams | None = None) -> list[np.ndarray]:
    """Base-frame transforms ``[T01, T02, T03, T04]`` from Table 2.1 and eq. 2.3.

    Parameters
    ----------
    q : sequence of 4 floats
        Joint coordinates ``(theta1 rad, theta2 rad, d3 m, theta4 rad)``.
    params : ArmParams, optional
        Geometry (``a1 = |O0O1|``, ``a4 = -|O3O4|``).
    """
    g = (params or ArmParams()).geometry
    rows = ((0.0, g.O0O1, 0.0, q[0]), (math.pi / 2, 0.0, 0.0, q[1]),
            (-math.pi / 2, 0.0, q[2], 0.0), (0.0, -g.O3O4, 0.0, q[3]))
    out, t = [], np.eye(4)
    for alpha, a, d, theta in rows:
        t = t @ dh_matrix(alpha, a, d, theta)
        out.append(t)
    return out


def bucket_angle_trig(d4, params: ArmParams | None = None):
    """Joint angle theta4 (rad) from the bucket cylinder length ``d4 = |EF|`` (m), eq. A.24.

    Vectorised over ``d4``; arguments of ``acos`` are clipped to [-1, 1], so it never returns NaN
    (inside the valid range no clipping occurs).
    """
    g = (params or ArmParams()).geometry
    d4 = np.asarray(d4, dtype=float)

    def acos(z):
        return np.arccos(np.clip(z, -1.0, 1.0))

    phiH2 = acos((g.EH ** 2 + g.FH ** 2 - d4 ** 2) / (2 * g.EH * g.FH))
    phiH3 = math.pi - (g.phiH1 - phiH2)
    FO3 = np.sqrt(g.FH ** 2 + g.HO3 ** 2 - 2 * g.FH * g.HO3 * np.cos(phiH3))
    phi31 = acos((g.HO3 ** 2 + FO3 ** 2 - g.FH ** 2) / (2 * g.HO3 * FO3))
    phi32 = acos((FO3 ** 2 + g.IO3 ** 2 - g.FI ** 2) / (2 * FO3 * g.IO3))
    phi33 = acos((g.IO3 ** 2 + g.O3O4 ** 2 - g.IO4 ** 2) / (2 * g.IO3 * g.O3O4))
    return g.theta4_offset - (phi31 + phi32 + phi33)


def bucket_angle_poly_a25(d4):
    """The printed fifth-order polynomial of eq. A.25 (rad), for comparison only."""
    d4 = np.asarray(d4, dtype=float)
    return np.polyval([-10.9, 85.4, -270.0, 428.1, -342.1, 112.6], d4)


class KinematicModel:
    """Constants of the stroke -> joint maps precomputed from :class:`ArmParams`."""

    def __init__(self, params: ArmParams):
        g = params.geometry
        self.params = params
        self.k1 = g.AO0 ** 2 + g.BO0 ** 2
        self.c1 = 2.0 * g.AO0 * g.BO0
        self.psi1 = math.pi - g.phi01_plus_phi03
        self.k2 = g.CO1 ** 2 + g.DO1 ** 2
        self.c2 = 2.0 * g.CO1 * g.DO1
        self.psi2 = math.pi / 2
        self.dmin = (g.AB_min, g.CD_min, g.O2O3_min, g.EF_min)
        self.a1 = g.O0O1
        self.a4 = -g.O3O4
        self.valid = params.valid_range
        # bucket chain constants (eq. A.24)
        self.h2_k = (g.EH ** 2 + g.FH ** 2) / (2 * g.EH * g.FH)
        self.h2_c = 1.0 / (2 * g.EH * g.FH)
        self.h3_off = math.pi - g.phiH1
        self.fo_k = g.FH ** 2 + g.HO3 ** 2
        self.fo_c = 2 * g.FH * g.HO3
        self.p31_k = g.HO3 ** 2 - g.FH ** 2
        self.p31_c = 2 * g.HO3
        self.p32_k = g.IO3 ** 2 - g.FI ** 2
        self.p32_c = 2 * g.IO3
        phi33 = math.acos((g.IO3 ** 2 + g.O3O4 ** 2 - g.IO4 ** 2) / (2 * g.IO3 * g.O3O4))
        self.th4_off = g.theta4_offset - phi33


@lru_cache(maxsize=16)
def kinematic_model(params: ArmParams) -> KinematicModel:
    """Cached :class:`KinematicModel` for a parameter set."""
    return KinematicModel(params)


def _acos_map(k, c, psi, d):
    """``theta = psi - acos((k - d^2)/c)`` with its first and second derivative in d."""
    u = (k - d * d) / c
    if u > 0.999999:
        u = 0.999999
    elif u < -0.999999:
        u = -0.999999
    s = math.sqrt(1.0 - u * u)
    th = psi - math.acos(u)
    t1 = -2.0 * d / (c * s)
    t2 = -2.0 / (c * s) + 4.0 * d * d * u / (c * c * s * s * s)
    return th, t1, t2


def joint_maps(km: KinematicModel, x0: float, x1: float, x2: float, x3: float):
    """Joint coordinates and their first/second stroke derivatives (unchecked kernel).

    Returns
    -------
    tuple
        ``(th1, th1', th1'', th2, th2', th2'', d3, th4, th4', th4'')``; angles in rad, d3 in m,
        derivatives per m and per m^2.
    """
    a, a1, a2 = _acos_map(km.k1, km.c1, km.psi1, km.dmin[0] + x0)
    b, b1, b2 = _acos_map(km.k2, km.c2, km.psi2, km.dmin[1] + x1)
    d3 = km.dmin[2] + x2
    p, dp, ddp = _bucket_jet(km, km.dmin[3] + x3)
    return a, a1, a2, b, b1, b2, d3, p, dp, ddp


def _acos_jet(u0, u1, u2):
    if u0 > 0.999999:
        u0 = 0.999999
    elif u0 < -0.999999:
        u0 = -0.999999
    s = math.sqrt(1.0 - u0 * u0)
    return math.acos(u0), -u1 / s, -u2 / s - u0 * u1 * u1 / (s * s * s)


def _div_jet(a0, a1, a2, b0, b1, b2):
    f = a0 / b0
    f1 = (a1 - f * b1) / b0
    return f, f1, (a2 - 2.0 * f1 * b1 - f * b2) / b0


def _bucket_jet(km: KinematicModel, d: float):
    """theta4 of the eq. A.24 chain and its first/second derivative in ``d = |EF|`` (m)."""
    # phiH2 = acos((EH^2 + FH^2 - d^2) / (2 EH FH))
    h2, h21, h22 = _acos_jet(km.h2_k - km.h2_c * d * d, -2.0 * km.h2_c * d, -2.0 * km.h2_c)
    # phiH3 = pi - (phiH1 - phiH2); FO3^2 = FH^2 + HO3^2 - 2 FH HO3 cos(phiH3)
    c, sn = math.cos(km.h3_off + h2), math.sin(km.h3_off + h2)
    q0 = km.fo_k - km.fo_c * c
    q1 = km.fo_c * sn * h21
    q2 = km.fo_c * (c * h21 * h21 + sn * h22)
    r0 = math.sqrt(q0)                         # |FO3|
    r1 = q1 / (2.0 * r0)
    r2 = q2 / (2.0 * r0) - q1 * q1 / (4.0 * q0 * r0)
    # phi31 = acos((HO3^2 + FO3^2 - FH^2) / (2 HO3 FO3))
    p31 = _acos_jet(*_div_jet(km.p31_k + q0, q1, q2, km.p31_c * r0, km.p31_c * r1,
                              km.p31_c * r2))
    # phi32 = acos((FO3^2 + IO3^2 - FI^2) / (2 FO3 IO3))
    p32 = _acos_jet(*_div_jet(km.p32_k + q0, q1, q2, km.p32_c * r0, km.p32_c * r1,
                              km.p32_c * r2))
    return (km.th4_off - p31[0] - p32[0], -p31[1] - p32[1], -p31[2] - p32[2])


def check_strokes(x, params: ArmParams | None = None, what: str = "stroke") -> tuple:
    """Validate four strokes (m) against the valid range; return them as floats.

    Raises
    ------
    InputRangeError
        Naming the cylinder and the value, for a non-finite stroke or one outside
        ``ArmParams.valid_range``.
    """
    p = params or ArmParams()
    try:
        vals = tuple(float(xi) for xi in x)
    except (TypeError, ValueError) as exc:
        raise InputRangeError(f"{what}: expected 4 numbers (m), got {x!r}") from exc
    if len(vals) != 4:
        raise InputRangeError(f"{what}: expected 4 strokes (boom, dipper, extender, bucket), "
                              f"got {len(vals)}")
    for name, xi, (lo, hi) in zip(CYLINDERS, vals, p.valid_range, strict=True):
        if not math.isfinite(xi) or not lo <= xi <= hi:
            raise InputRangeError(f"{name} {what} x = {xi!r} m is outside the valid range "
                                  f"[{lo:.4f}, {hi:.4f}] m")
    return vals


def stroke_to_joint(x, params: ArmParams | None = None) -> np.ndarray:
    """Joint coordinates ``q = (theta1, theta2, d3, theta4)`` at strokes ``x`` (eq. A.28).

    Parameters
    ----------
    x : sequence of 4 floats
        Cylinder strokes (m), boom, dipper, extender, bucket.
    """
    p = params or ArmParams()
    xs = check_strokes(x, p)
    r = joint_maps(kinematic_model(p), *xs)
    return np.array([r[0], r[3], r[6], r[7]])


def stroke_jacobian(x, params: ArmParams | None = None) -> np.ndarray:
    """Diagonal ``dq_i/dx_i`` (rad/m, 1, rad/m) at strokes ``x``: eq. A.30, shape (4,)."""
    p = params or ArmParams()
    xs = check_strokes(x, p)
    r = joint_maps(kinematic_model(p), *xs)
    return np.array([r[1], r[4], 1.0, r[8]])


def lever_arms(x, params: ArmParams | None = None) -> np.ndarray:
    """Torque multipliers ``M_ii = dd_i/dq_i`` (m, m, 1, m) of eq. A.41 by virtual work."""
    return 1.0 / stroke_jacobian(x, params)


def tool_kernel(km: KinematicModel, x0, x1, x2, x3, v0, v1, v2, v3):
    """Tool point (O4) position and velocity ``(x, y, vx, vy)`` (m, m/s); unchecked."""
    th1, t1, _, th2, t2, _, d3, th4, t4, _ = joint_maps(km, x0, x1, x2, x3)
    p2 = th1 + th2
    p4 = p2 + th4
    c1, s1, c2, s2, c4, s4 = (math.cos(th1), math.sin(th1), math.cos(p2), math.sin(p2),
                              math.cos(p4), math.sin(p4))
    a1, a4 = km.a1, km.a4
    w1 = t1 * v0
    w2 = w1 + t2 * v1
    w4 = w2 + t4 * v3
    px = a1 * c1 + d3 * s2 + a4 * c4
    py = a1 * s1 - d3 * c2 + a4 * s4
    vx = -a1 * s1 * w1 + v2 * s2 + d3 * c2 * w2 - a4 * s4 * w4
    vy = a1 * c1 * w1 - v2 * c2 + d3 * s2 * w2 + a4 * c4 * w4
    return px, py, vx, vy


def tool_jacobian_kernel(km: KinematicModel, x0, x1, x2, x3):
    """``d(tool x, tool y)/d(stroke)`` as two 4-tuples (rows x and y); unchecked."""
    th1, t1, _, th2, t2, _, d3, th4, t4, _ = joint_maps(km, x0, x1, x2, x3)
    p2 = th1 + th2
    p4 = p2 + th4
    c1, s1, c2, s2, c4, s4 = (math.cos(th1), math.sin(th1), math.cos(p2), math.sin(p2),
                              math.cos(p4), math.sin(p4))
    a1, a4 = km.a1, km.a4
    # d/dphi2 and d/dphi4 of the position
    gx2 = d3 * c2 - a4 * s4
    gy2 = d3 * s2 + a4 * c4
    gx4 = -a4 * s4
    gy4 = a4 * c4
    jx = ((-a1 * s1 + gx2) * t1, gx2 * t2, s2, gx4 * t4)
    jy = ((a1 * c1 + gy2) * t1, gy2 * t2, -c2, gy4 * t4)
    return jx, jy


def tool_point(x, v=(0.0, 0.0, 0.0, 0.0), params: ArmParams | None = None):
    """Tool point ``(x, y, vx, vy)`` in the base frame (m, m/s) at strokes ``x``, rates ``v``."""
    p = params or ArmParams()
    xs = check_strokes(x, p)
    vs = tuple(float(vi) for vi in v)
    if len(vs) != 4 or not all(math.isfinite(vi) for vi in vs):
        raise InputRangeError(f"stroke velocities must be 4 finite numbers (m/s), got {v!r}")
    return tool_kernel(kinematic_model(p), *xs, *vs)


def tool_jacobian(x, params: ArmParams | None = None) -> np.ndarray:
    """Tool-point Jacobian ``d(x, y)/d(x_p)``, shape (2, 4), in m/m."""
    p = params or ArmParams()
    xs = check_strokes(x, p)
    return np.array(tool_jacobian_kernel(kinematic_model(p), *xs))
