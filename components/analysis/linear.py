"""Linearised valve-cylinder-load model of Chapter 4 and the worst-case search of section 6.1.

The model (eqs. 4.1-4.29) around an operating point of one drive:

- mechanics in cylinder space, eq. 4.1 linearised:
  ``m_eq x'' + B x' + k_g x = A_A P_L`` with ``m_eq`` the drive's diagonal entry of the arm's
  cylinder-space mass matrix (the other cylinders held by their closed valves), ``B`` the
  viscous friction coefficient (Tables C.4-C.7) and ``k_g = dG/dx_p`` the gravity stiffness;
- valve flows by first-order Taylor expansion (eqs. 4.15, 4.16) with the chamber pressures tied
  to the load pressure ``P_L = P_A - alpha P_B`` by the steady flow ratio (eqs. 4.6-4.14,
  4.17, 4.18);
- load-pressure dynamics ``P_L' = K_Q x_v - K_Qx x_p' + K_QP P_L`` (eqs. 4.19-4.24).

Readings (checked against the physics, see ``docs/model-notes.md``):

- The thesis uses one bulk modulus for both chambers. Here each chamber has its own,
  ``beta_A = beta(P_A)`` and ``beta_B = beta(P_B)`` of eqs. 2.43-2.45, so eqs. 4.21-4.23 become
  ``K_Q = beta_A/V_A K_q,A - alpha beta_B/V_B K_q,B``,
  ``K_Qx = A_A (beta_A/V_A + alpha^2 beta_B/V_B)`` and the matching ``K_QP``; with
  ``beta_A = beta_B`` they are the printed equations. The *equivalent* bulk modulus
  ``K_Qx / (A_A/V_A + alpha^2 A_A/V_B)`` is the single value comparable with eq. 6.9.
- The thesis' ``g_eq Delta x_p`` term of eq. 4.2 has the units of a force times a length; a
  Taylor expansion gives the gravity *stiffness* ``k_g = d g_eq / d x_p`` (N/m), used here.
  The constant term of eq. 4.25 is then ``-k_g K_QP``; the printed s-coefficient counts it
  twice, which we do not copy.
- The valve coefficients include the tuned gains of Tables 3.1-3.4: side A uses
  ``K_A gain_a``, side B ``sigma K_A gain_b``, so the ``sigma`` of eqs. 4.7-4.14 is
  ``sigma gain_b / gain_a``. Spool positions are in percent; inside a dead band the valve is
  closed and the flow gains are zero.

All quantities SI, spool positions in % (so ``K_Q`` is in Pa/(s %), ``K`` in (m/s)/%).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputRangeError, ParameterError
from ..fluid import BulkModulus
from ..mechanics.dynamics import gravity_cylinder_forces, mass_matrix_cylinder
from ..mechanics.kinematics import check_strokes, tool_jacobian
from ..parameters.hydraulics import BAR, DriveParams, drive_params
from ..parameters.mechanics import ArmParams
from ..parameters.names import CYLINDERS
from ..valve import opening
from .qp import chamber_pressures, load_pressure_range, qp_constants

GRAVITY_STIFFNESS_STEP = 1e-4
"""Half-width (m) of the central difference for ``k_g = dG/dx_p``."""


@dataclass(frozen=True)
class OperatingPoint:
    """Where a drive is linearised (all SI; spool in %).

    Attributes
    ----------
    drive : drive name (boom, dipper, extender, bucket)
    strokes : the four cylinder strokes of the arm (m); the drive's own entry is ``x_p``
    x_p : stroke of the drive (m)
    x_v : spool position (%), its sign selects eqs. 4.8/4.9 or 4.13/4.14
    p_s : supply pressure (Pa)
    p_l : load pressure ``P_A - alpha P_B`` (Pa)
    p_a, p_b : chamber pressures of eqs. 4.8/4.9 or 4.13/4.14 (Pa)
    beta_a, beta_b : chamber bulk moduli (Pa)
    v_a, v_b : chamber volumes, eqs. 2.40/2.41 (m^3)
    m_eq : equivalent mass (kg), eq. 4.1
    g_eq : gravity force on the cylinder (N), positive pushes it out; ``P_L0 = g_eq/A_A`` (eq. 6.3)
    k_g : gravity stiffness ``d g_eq/d x_p`` (N/m)
    b : viscous friction (N s/m)
    tool_mass : point mass carried at the tool point (kg)
    """

    drive: str
    strokes: tuple[float, float, float, float]
    x_p: float
    x_v: float
    p_s: float
    p_l: float
    p_a: float
    p_b: float
    beta_a: float
    beta_b: float
    v_a: float
    v_b: float
    m_eq: float
    g_eq: float
    k_g: float
    b: float
    tool_mass: float = 0.0

    def as_dict(self) -> dict:
        """Plain-data view (for JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class LinearDrive:
    """The linear model of Chapter 4 at one :class:`OperatingPoint`.

    Attributes
    ----------
    op : the operating point
    area_a : piston area ``A_A`` (m^2)
    alpha : area ratio ``A_B/A_A`` (-)
    sigma : effective valve ratio ``K_B/K_A`` including the tuned gains (-)
    k_qa, k_qb : flow gains of eqs. 4.15/4.16 (m^3/(s %))
    k_qpa, k_qpb : flow-pressure coefficients of eqs. 4.15/4.16 (m^3/(s Pa))
    k_q : eq. 4.21 (Pa/(s %))
    k_qx : eq. 4.22 (Pa/m)
    k_qp : eq. 4.23 (1/s), negative (damping)
    """

    op: OperatingPoint
    area_a: float
    alpha: float
    sigma: float
    k_qa: float
    k_qb: float
    k_qpa: float
    k_qpb: float
    k_q: float
    k_qx: float
    k_qp: float

    # -------------------------------------------------------------- eqs. 4.26-4.29
    @property
    def stiffness(self) -> float:
        """``-K_QP B + A_A K_Qx``, the constant term of eq. 4.26's denominator (N/m)."""
        return -self.k_qp * self.op.b + self.area_a * self.k_qx

    @property
    def gain(self) -> float:
        """Velocity gain ``K`` of eq. 4.27 ((m/s)/%)."""
        return self.area_a * self.k_q / self.stiffness

    @property
    def omega_n(self) -> float:
        """Hydraulic-mechanical eigenfrequency of eq. 4.28 (rad/s)."""
        return math.sqrt(self.stiffness / self.op.m_eq)

    @property
    def zeta(self) -> float:
        """Damping ratio of eq. 4.29 (-)."""
        m = self.op.m_eq
        return (self.op.b - self.k_qp * m) / (2.0 * math.sqrt(self.stiffness * m))

    @property
    def beta_equivalent(self) -> float:
        """The single bulk modulus giving the same ``K_Qx`` (Pa); compare with eq. 6.9."""
        op = self.op
        return self.k_qx / (self.area_a / op.v_a + self.alpha**2 * self.area_a / op.v_b)

    # -------------------------------------------------------------- transfer functions
    def position_tf(self, gravity: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``x_p / x_v`` of eq. 4.25 as ``(num, den)`` polynomial coefficients (m/%).

        ``gravity=False`` drops the gravity stiffness (Figure 4.2 shows it barely matters).
        """
        op = self.op
        kg = op.k_g if gravity else 0.0
        num = np.array([self.area_a * self.k_q])
        den = np.array([op.m_eq, op.b - op.m_eq * self.k_qp,
                        kg - self.k_qp * op.b + self.area_a * self.k_qx, -kg * self.k_qp])
        return num, den

    def velocity_tf(self) -> tuple[np.ndarray, np.ndarray]:
        """``s x_p / x_v`` of eq. 4.26 (no gravity stiffness) as ``(num, den)`` ((m/s)/%)."""
        op = self.op
        return (np.array([self.area_a * self.k_q]),
                np.array([op.m_eq, op.b - op.m_eq * self.k_qp, self.stiffness]))

    def summary(self) -> dict:
        """The coefficients and the second-order figures as plain data (for JSON)."""
        return {
            "operating_point": self.op.as_dict(),
            "area_a_m2": self.area_a, "alpha": self.alpha, "sigma": self.sigma,
            "K_qA": self.k_qa, "K_qB": self.k_qb, "K_qPA": self.k_qpa, "K_qPB": self.k_qpb,
            "K_Q": self.k_q, "K_Qx": self.k_qx, "K_QP": self.k_qp,
            "K": self.gain, "omega_n": self.omega_n, "zeta": self.zeta,
            "beta_equivalent": self.beta_equivalent,
        }


# ------------------------------------------------------------------ building the model
def _gravity_force(x, index: int, p: ArmParams, tool_mass: float = 0.0) -> float:
    """Gravity force (N) on cylinder ``index`` at strokes ``x``, with a tool-point mass."""
    g = gravity_cylinder_forces(x, p)[index]
    if tool_mass:
        g += tool_mass * p.mass.g * tool_jacobian(x, p)[1, index]
    return float(g)


def arm_load(strokes, index: int, arm: ArmParams | None = None,
             tool_mass: float = 0.0) -> tuple[float, float, float]:
    """``(m_eq, g_eq, k_g)`` of cylinder ``index`` at ``strokes`` (kg, N, N/m).

    ``m_eq`` is the diagonal entry of the cylinder-space mass matrix (eq. 2.35), ``g_eq`` the
    gravity force (eq. 2.35's ``G``; the cylinder force that holds the arm) and ``k_g`` its
    derivative along the stroke. A point ``tool_mass`` at the tool point adds
    ``m J_t^T J_t`` and ``m g dy_t/dx``.
    """
    p = arm or ArmParams()
    x = np.array(check_strokes(strokes, p), dtype=float)
    if not (math.isfinite(tool_mass) and tool_mass >= 0.0):
        raise InputRangeError(f"tool_mass must be >= 0 kg, got {tool_mass!r}")

    m = mass_matrix_cylinder(x, p)[index, index]
    if tool_mass:
        jt = tool_jacobian(x, p)[:, index]
        m += tool_mass * float(jt @ jt)
    lo, hi = p.valid_range[index]
    h = GRAVITY_STIFFNESS_STEP
    xp, xm = x.copy(), x.copy()
    xp[index] = min(x[index] + h, hi)
    xm[index] = max(x[index] - h, lo)
    k_g = ((_gravity_force(xp, index, p, tool_mass) - _gravity_force(xm, index, p, tool_mass))
           / (xp[index] - xm[index]))
    return float(m), _gravity_force(x, index, p, tool_mass), float(k_g)


def _drive(drive: str | DriveParams) -> tuple[DriveParams, int]:
    params = drive_params(drive) if isinstance(drive, str) else drive
    if not isinstance(params, DriveParams):
        raise ParameterError(f"drive must be a drive name or DriveParams, got {drive!r}")
    if params.name not in CYLINDERS:
        raise ParameterError(f"drive {params.name!r} is not one of {', '.join(CYLINDERS)}; "
                             "its arm coordinates are unknown")
    return params, CYLINDERS.index(params.name)


def operating_point(drive: str | DriveParams, strokes, x_v: float, *, p_s: float = 200 * BAR,
                    p_l: float | None = None, beta: float | tuple[float, float] | None = None,
                    arm: ArmParams | None = None, tool_mass: float = 0.0,
                    velocity: float = 0.0) -> OperatingPoint:
    """The operating point of ``drive`` at arm ``strokes`` and spool position ``x_v`` (%).

    Parameters
    ----------
    drive : drive name or parameters
    strokes : four cylinder strokes (m): boom, dipper, extender, bucket
    x_v : spool position (%), nonzero and outside the valve's dead band
    p_s : supply pressure (Pa)
    p_l : load pressure (Pa); default the one that carries gravity and the viscous friction at
        ``velocity``: ``(g_eq + B v)/A_A`` (eq. 6.3)
    beta : bulk modulus (Pa): one value for both chambers (the thesis' reading), a pair
        ``(beta_A, beta_B)``, or None for eqs. 2.43-2.45 at each chamber's pressure
    arm, tool_mass : arm parameters and a point mass at the tool point (kg)
    velocity : piston velocity (m/s) used for the default ``p_l``
    """
    params, index = _drive(drive)
    x = check_strokes(strokes, arm or ArmParams())
    for name, value in (("x_v", x_v), ("p_s", p_s), ("velocity", velocity)):
        if not math.isfinite(value):
            raise InputRangeError(f"operating point of {params.name}: {name} = {value!r} "
                                  "must be finite")
    if not p_s > 0.0:
        raise InputRangeError(f"operating point of {params.name}: p_s = {p_s!r} Pa must be > 0")
    if opening(x_v, params.valve.dead_band) == 0.0:
        raise InputRangeError(
            f"operating point of {params.name}: x_v = {x_v!r} % gives a closed valve (dead band "
            f"{params.valve.dead_band} %); the flow linearisation needs an open spool")
    cyl = params.cylinder
    m_eq, g_eq, k_g = arm_load(x, index, arm, tool_mass)
    b = (arm or ArmParams()).friction[index].B
    if p_l is None:
        p_l = (g_eq + b * velocity) / cyl.area_a
    sigma = qp_constants(params).sigma
    lo, hi = (p_s * r for r in load_pressure_range(cyl.area_ratio, sigma, x_v > 0.0))
    if not lo < p_l < hi:
        raise InputRangeError(
            f"operating point of {params.name}: load pressure p_l = {p_l / BAR:.2f} bar is "
            f"outside ({lo / BAR:.2f}, {hi / BAR:.2f}) bar, where the valve can meter flow "
            f"for x_v {'>' if x_v > 0 else '<'} 0 (eqs. 5.12/5.13)")
    p_a, p_b = (p_s * float(r) for r in chamber_pressures(p_l / p_s, cyl.area_ratio, sigma,
                                                          x_v > 0.0))
    if beta is None:
        bm = BulkModulus(params.fluid)
        beta_a, beta_b = bm(p_a), bm(p_b)
    else:
        beta_a, beta_b = (beta, beta) if np.isscalar(beta) else tuple(beta)
        if not (beta_a > 0.0 and beta_b > 0.0 and math.isfinite(beta_a * beta_b)):
            raise InputRangeError(f"operating point of {params.name}: bulk modulus {beta!r} "
                                  "must be positive and finite (Pa)")
    xp = x[index]
    v_a = max(cyl.v_a0 + cyl.area_a * xp, cyl.v_min)
    v_b = max(cyl.v_b0 - cyl.area_b * xp, cyl.v_min)
    return OperatingPoint(params.name, tuple(x), xp, float(x_v), float(p_s), float(p_l),
                          float(p_a), float(p_b), float(beta_a), float(beta_b), v_a, v_b,
                          m_eq, g_eq, k_g, float(b), float(tool_mass))


def linearise(op: OperatingPoint, drive: DriveParams | None = None) -> LinearDrive:
    """Coefficients of eqs. 4.15-4.23 at ``op`` (see the module docstring for the readings)."""
    params = drive if drive is not None else drive_params(op.drive)
    cyl = params.cylinder
    k = qp_constants(params)
    area, alpha, ka, sigma = cyl.area_a, cyl.area_ratio, k.k_a, k.sigma
    o = opening(op.x_v, k.dead_band)
    dp_a = op.p_s - op.p_a if o > 0.0 else op.p_a          # drop across the A-side land
    dp_b = op.p_b if o > 0.0 else op.p_s - op.p_b          # drop across the B-side land
    if dp_a <= 0.0 or dp_b <= 0.0:
        raise InputRangeError(f"linearise {op.drive}: no pressure drop across a valve land "
                              f"(P_A = {op.p_a!r} Pa, P_B = {op.p_b!r} Pa, P_S = {op.p_s!r} Pa)")
    sa, sb = math.sqrt(dp_a), math.sqrt(dp_b)
    if o > 0.0:                                            # eqs. 4.15, 4.16, x_v > 0
        k_qa, k_qpa = ka * sa, -ka * o / (2.0 * sa)
        k_qb, k_qpb = -sigma * ka * sb, -sigma * ka * o / (2.0 * sb)
    else:                                                  # x_v < 0
        k_qa, k_qpa = ka * sa, ka * o / (2.0 * sa)
        k_qb, k_qpb = -sigma * ka * sb, sigma * ka * o / (2.0 * sb)
    ea, eb = op.beta_a / op.v_a, op.beta_b / op.v_b        # chamber stiffnesses (Pa/m^3)
    r = alpha**3 / sigma**2
    s = 1.0 + alpha**2 / sigma**2
    cl = cyl.c_leak
    k_q = ea * k_qa - alpha * eb * k_qb                                     # eq. 4.21
    k_qx = area * (ea + alpha**2 * eb)                                      # eq. 4.22
    k_qp = (ea * (k_qpa - cl * s) + eb * (k_qpb * r - alpha * cl * s)) / (1.0 + r)  # eq. 4.23
    return LinearDrive(op, area, alpha, sigma, k_qa, k_qb, k_qpa, k_qpb, k_q, k_qx, k_qp)


def linear_drive(drive: str | DriveParams, strokes, x_v: float, **kwargs) -> LinearDrive:
    """:func:`operating_point` then :func:`linearise` in one call."""
    params, _ = _drive(drive)
    return linearise(operating_point(params, strokes, x_v, **kwargs), params)


# ------------------------------------------------------------------ worst case, section 6.1
@dataclass(frozen=True)
class WorstCase:
    """Result of the section 6.1 search for one drive.

    Attributes
    ----------
    strokes : stroke grid of the eigenfrequency sweep (m)
    omega_n : ``{"positive": array, "negative": array}`` eigenfrequency over the strokes for
        ``x_v = +-|x_v0|`` (rad/s), Figure 6.1
    spool : spool grid of the damping sweep (%)
    zeta : damping ratio over the spool positions at the worst stroke and bulk modulus,
        Figure 6.2
    model : the linear model at the worst-case operating point (eq. 6.9)
    """

    strokes: np.ndarray
    omega_n: dict[str, np.ndarray]
    spool: np.ndarray
    zeta: np.ndarray
    model: LinearDrive

    def summary(self) -> dict:
        """Plain data: the sweeps' extremes and the operating point."""
        om = self.omega_n
        return {
            "omega_n_min": float(min(np.min(om["positive"]), np.min(om["negative"]))),
            "omega_n_max": float(max(np.max(om["positive"]), np.max(om["negative"]))),
            "omega_n_at_worst": self.model.omega_n,
            "zeta_min": float(np.min(self.zeta)),
            "zeta_max": float(np.max(self.zeta)),
            "worst_case": self.model.summary(),
        }


def worst_case(drive: str | DriveParams, strokes, *, stroke_range=(0.05, 0.5),
               x_v0: float = 1.0, n_strokes: int = 46, n_spool: int = 201,
               **kwargs) -> WorstCase:
    """Section 6.1: lowest eigenfrequency over the stroke, then lowest damping over the spool.

    The drive's stroke sweeps ``stroke_range`` (the trajectory's bounds, Figure 6.1) with the
    other cylinders at ``strokes``, at ``x_v = +x_v0`` and ``-x_v0`` %, with ``P_L`` carrying
    gravity (eq. 6.3) and each chamber's bulk modulus from its pressure. The worst stroke and
    spool sign are those of the lowest ``omega_n``. Then, with that stroke and bulk modulus
    fixed, the damping ratio is swept over the spool positions ``[-100, 100]`` % (Figure 6.2);
    the worst-case operating point keeps the sign and the small opening ``x_v0`` (eq. 6.9: -1 %).
    ``kwargs`` go to :func:`operating_point` (``p_s``, ``arm``, ``tool_mass``, ``beta``).
    """
    params, index = _drive(drive)
    lo, hi = stroke_range
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputRangeError(f"worst_case {params.name}: stroke_range {stroke_range!r} must "
                              "be two finite strokes, low < high (m)")
    if not (math.isfinite(x_v0) and x_v0 > 0.0):
        raise InputRangeError(f"worst_case {params.name}: x_v0 = {x_v0!r} % must be > 0")
    x = list(check_strokes(strokes, kwargs.get("arm") or ArmParams()))
    grid = np.linspace(lo, hi, n_strokes)
    omega = {}
    best = None
    for sign, key in ((1.0, "positive"), (-1.0, "negative")):
        values = []
        for xp in grid:
            x[index] = xp
            lin = linear_drive(params, x, sign * x_v0, **kwargs)
            values.append(lin.omega_n)
            if best is None or lin.omega_n < best.omega_n:
                best = lin
        omega[key] = np.array(values)
    op = best.op
    spool = np.linspace(-100.0, 100.0, n_spool)
    spool = spool[np.abs(spool) > params.valve.dead_band]
    beta = (op.beta_a, op.beta_b)
    rest = {k: v for k, v in kwargs.items() if k != "beta"}
    zeta = np.array([linear_drive(params, op.strokes, xv, beta=beta, **rest).zeta
                     for xv in spool])
    return WorstCase(grid, omega, spool, zeta, best)


# ------------------------------------------------------------------ linear vs nonlinear
@dataclass(frozen=True)
class StepComparison:
    """A small spool step around an operating point: nonlinear drive against eq. 4.25.

    Attributes
    ----------
    t : time after the step (s)
    dv_nonlinear, dv_linear : piston velocity change (m/s)
    dx_nonlinear, dx_linear : piston position change relative to the steady motion (m)
    model : the linear model at the operating point before the step
    dx_v : spool step (%)
    """

    t: np.ndarray
    dv_nonlinear: np.ndarray
    dv_linear: np.ndarray
    dx_nonlinear: np.ndarray
    dx_linear: np.ndarray
    model: LinearDrive
    dx_v: float

    @property
    def velocity_error(self) -> float:
        """RMS velocity difference over the largest linear velocity change (-)."""
        scale = float(np.max(np.abs(self.dv_linear)))
        return float(np.sqrt(np.mean((self.dv_nonlinear - self.dv_linear) ** 2)) / scale)

    @property
    def position_error(self) -> float:
        """Final position difference over the final linear position change (-)."""
        return float(abs(self.dx_nonlinear[-1] - self.dx_linear[-1]) / abs(self.dx_linear[-1]))

    def summary(self) -> dict:
        """Plain data: the step and the two error figures."""
        return {"dx_v": self.dx_v, "t_end": float(self.t[-1]),
                "velocity_error_rms_rel": self.velocity_error,
                "position_error_final_rel": self.position_error,
                "dv_final_nonlinear": float(self.dv_nonlinear[-1]),
                "dv_final_linear": float(self.dv_linear[-1])}


def step_comparison(drive: str | DriveParams, strokes, x_v0: float, dx_v: float, *,
                    t_end: float = 0.5, n: int = 501, p_s: float = 200 * BAR,
                    arm: ArmParams | None = None) -> StepComparison:
    """Step the spool from ``x_v0`` to ``x_v0 + dx_v`` (%) and compare the responses.

    The nonlinear model is the drive's own continuity equations and orifice laws
    (:meth:`components.drive.ValveCylinder.derivatives`: bulk modulus of eqs. 2.43-2.45, volumes,
    leakage) with the spool set directly (``x_v = u``, as Chapter 4 assumes), on the load of
    eq. 4.1: the constant equivalent mass, the viscous friction and the arm's gravity force
    along the stroke, at constant supply pressure. It starts from its steady motion at ``x_v0``
    (found by a root solve), which is also the linear model's operating point; the response is
    the difference to the same model run without the step, so the slow drift of that motion
    along the stroke cancels.
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import fsolve
    from scipy.signal import lsim

    from ..drive import ValveCylinder

    params, index = _drive(drive)
    p = arm or ArmParams()
    x = list(check_strokes(strokes, p))
    for name, value in (("x_v0", x_v0), ("dx_v", dx_v), ("t_end", t_end)):
        if not math.isfinite(value):
            raise InputRangeError(f"step_comparison {params.name}: {name} = {value!r} must be "
                                  "finite")
    if t_end <= 0.0 or dx_v == 0.0 or (x_v0 > 0.0) != (x_v0 + dx_v > 0.0):
        raise InputRangeError(
            f"step_comparison {params.name}: need t_end > 0 and a nonzero step that keeps the "
            f"spool sign, got x_v0 = {x_v0!r} %, dx_v = {dx_v!r} %, t_end = {t_end!r} s")
    vc = ValveCylinder(params)
    x0 = x[index]
    m_eq, _, _ = arm_load(x, index, p)
    b = p.friction[index].B

    xx = list(x)

    def rhs(y, x_v):
        spool = vc.settled_spool(x_v)
        d, force, _ = vc.derivatives_and_outputs([*spool, y[0], y[1]], x_v, p_s, y[2], y[3])
        xx[index] = y[2]
        return [d[-2], d[-1], y[3], (force - _gravity_force(xx, index, p) - b * y[3]) / m_eq]

    # steady motion at x_v0: zero pressure rates and acceleration, position fixed at x0
    lin0 = linear_drive(params, x, x_v0, p_s=p_s, arm=p)
    v_guess = lin0.gain * x_v0
    guess = [lin0.op.p_a / BAR, lin0.op.p_b / BAR, v_guess * 100.0]

    def residual(z):
        d = rhs([z[0] * BAR, z[1] * BAR, x0, z[2] / 100.0], x_v0)
        return [d[0] / BAR, d[1] / BAR, d[3]]

    z, _, ok, msg = fsolve(residual, guess, full_output=True)
    if ok != 1:
        raise InputRangeError(f"step_comparison {params.name}: no steady motion found at "
                              f"x_v0 = {x_v0} %: {msg}")
    y0 = [z[0] * BAR, z[1] * BAR, x0, z[2] / 100.0]
    v0 = y0[3]
    model = linear_drive(params, x, x_v0, p_s=p_s, arm=p, velocity=v0)
    t = np.linspace(0.0, t_end, n)
    lo, hi = p.valid_range[index]
    if not lo <= x0 + v0 * t_end <= hi:
        raise InputRangeError(
            f"step_comparison {params.name}: the steady motion at x_v0 = {x_v0} % "
            f"({v0:.4g} m/s) leaves the stroke range [{lo}, {hi}] m within t_end = {t_end} s")

    def run(x_v: float) -> np.ndarray:
        sol = solve_ivp(lambda _t, y: rhs(y, x_v), (0.0, t_end), y0, method="Radau",
                        t_eval=t, rtol=1e-9, atol=[1.0, 1.0, 1e-10, 1e-10])
        if not sol.success:
            raise InputRangeError(f"step_comparison {params.name}: integration failed at "
                                  f"x_v = {x_v} %: {sol.message}")
        return sol.y

    # the response to the step is the stepped run minus the unstepped one, so that the slow
    # drift of the operating point along the stroke cancels
    stepped, base = run(x_v0 + dx_v), run(x_v0)
    num, den = model.position_tf()
    u = np.full_like(t, dx_v)
    _, dx_lin, _ = lsim((num, den), u, t)
    _, dv_lin, _ = lsim((np.polymul(num, [1.0, 0.0]), den), u, t)
    return StepComparison(t, stepped[3] - base[3], dv_lin, stepped[2] - base[2], dx_lin,
                          model, float(dx_v))
