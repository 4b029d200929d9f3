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
  analytically through every acos/sqrt/cos
  (:func:`components.kernels.mechanics.bucket_jet`), so value and derivatives are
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

import numpy as np

from ..errors import InputRangeError
from ..kernels import mechanics as _k
from ..parameters.mechanics import ArmParams
from ..parameters.names import CYLINDERS
from .constants import KinematicModel, arm_constants, kinematic_model

__all__ = ["KinematicModel", "kinematic_model", "joint_maps", "tool_kernel",
           "tool_jacobian_kernel", "check_strokes", "stroke_to_joint", "stroke_jacobian",
           "lever_arms", "tool_point", "tool_jacobian", "dh_matrix", "dh_transforms",
           "bucket_angle_trig", "bucket_angle_poly_a25"]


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


def _terms(km: KinematicModel):
    return arm_constants(km.params), _k.Terms()


def joint_maps(km: KinematicModel, x0: float, x1: float, x2: float, x3: float):
    """Joint coordinates and their first/second stroke derivatives (unchecked kernel).

    Returns
    -------
    tuple
        ``(th1, th1', th1'', th2, th2', th2'', d3, th4, th4', th4'')``; angles in rad, d3 in m,
        derivatives per m and per m^2 (:func:`components.kernels.mechanics.joint_maps`).
    """
    c, T = _terms(km)
    _k.joint_maps(c, x0, x1, x2, x3, T)
    return tuple(T.jm)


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
    """Tool point (O4) position and velocity ``(x, y, vx, vy)`` (m, m/s); unchecked
    (:func:`components.kernels.mechanics.tool`)."""
    c, T = _terms(km)
    return tuple(_k.tool(c, x0, x1, x2, x3, v0, v1, v2, v3, T))


def tool_jacobian_kernel(km: KinematicModel, x0, x1, x2, x3):
    """``d(tool x, tool y)/d(stroke)`` as two 4-tuples (rows x and y); unchecked (the tool
    Jacobian of :func:`components.kernels.mechanics.bodies`)."""
    c, T = _terms(km)
    _k.bodies(c, x0, x1, x2, x3, 0.0, 0.0, 0.0, 0.0, T)
    jt = T.jt
    return (jt[0], jt[2], jt[4], jt[6]), (jt[1], jt[3], jt[5], jt[7])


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
