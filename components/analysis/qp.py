"""Steady-state QP analysis of a valve-cylinder drive (section 5.3, eqs. 5.8-5.13, Figure 5.4).

The analysis neglects compression flows and cavitation, as the simplified model of section 4.1
does. With the piston moving at a constant speed the two orifice flows are tied together,
``Q_B = -alpha Q_A``, which fixes both chamber pressures as functions of the supply pressure and
the load pressure ``P_L = P_A - alpha P_B`` (eq. 4.6):

- ``x_v >= 0`` (P->A, B->T), eqs. 4.8/4.9, with ``D = alpha^3 + sigma^2``::

      P_A = (alpha^3 P_s + sigma^2 P_L) / D,     P_B = alpha^2 (P_s - P_L) / D

- ``x_v < 0`` (P->B, A->T), eqs. 4.13/4.14::

      P_A = sigma^2 (alpha P_s + P_L) / D,       P_B = (sigma^2 P_s - alpha^2 P_L) / D

  (eq. 4.12 lost a sign in the text: the steady flow ratio gives
  ``P_B = P_s - alpha^2/sigma^2 P_A``, from which the printed eqs. 4.13/4.14 follow).

Keeping the meter-in chamber (A for ``x_v > 0``, B for ``x_v < 0``) between 0 and ``P_s`` gives
the admissible load pressures of eq. 5.12 (``P_L/P_s`` in ``[-alpha^3/sigma^2, 1]`` for
``x_v > 0``) and eq. 5.13 (``[-alpha, sigma^2/alpha^2]`` for ``x_v < 0``). At one end the flow
stalls (``P_L = P_s`` resp. ``-alpha P_s``), at the other the meter-in chamber reaches tank
pressure (cavitation limit). The meter-out chamber stays >= 0 but may exceed ``P_s``: for the
dipper at 200 bar ``P_B`` reaches ``alpha^2/sigma^2 P_s`` = 455 bar at the lower end of eq. 5.12,
and passes the 330 bar port relief (:class:`DriveParams`) below ``P_L/P_s`` = -0.97. Like the
thesis, this steady-state analysis leaves the relief valves out.

The flow delivered by the pump is ``Q_p = Q_A`` for ``x_v >= 0`` and ``Q_p = -Q_B`` (negative)
for ``x_v < 0`` (eq. 5.9); the output power is ``W = P_L Q_A`` and ``W = P_L Q_p / alpha``
respectively (eq. 5.11).

Maximum output power (eq. 5.11 with the orifice law, derived here; the thesis only draws it):

- ``x_v > 0``: ``P_s - P_A = sigma^2 (P_s - P_L)/D``, so ``W`` is proportional to
  ``P_L sqrt(P_s - P_L)``, whose derivative vanishes at ``P_L = 2 P_s / 3``;
- ``x_v < 0``: ``P_s - P_B = alpha^2 (alpha P_s + P_L)/D``, so ``W`` is proportional to
  ``-P_L sqrt(alpha P_s + P_L)``, maximal at ``P_L = -2 alpha P_s / 3``.

Both lie at two thirds of the stall load pressure ``P_L,max`` (``P_s`` and ``-alpha P_s``, where
the flow is zero), which is the "2/3 P_L,max" rule of thumb of section 5.3: the guideline and the
maximum-power bars of Figure 5.4 coincide.

Valve coefficients. The valve model (:class:`components.valve.OrificeModel`) uses
``k_A = K_A gain_a`` on side A and ``k_B = sigma K_A gain_b`` on side B of the opening
``o = |x_v| - dead_band`` (%). The formulas above therefore use the effective
``sigma = sigma gain_b / gain_a`` and ``K_A gain_a``; for the dipper (4WRTE, gains 1) these are
the thesis values. The square-root regularisation near zero pressure drop
(:func:`components.valve.signed_sqrt`) is ignored: it changes flows only within 1 bar of the
range ends.

Check against Figure 5.4 (4WRTE valve, dipper cylinder, 200 bar): at ``P_L = 0`` and full spool
the valve passes 6.40e-3 m^3/s extending and -4.19e-3 m^3/s retracting, inside the plot's
-6e-3..8e-3 m^3/s axis and well above the 2.42e-3 m^3/s pump limit (eq. 2.48), so the pump limits
the drive except near the stall pressures. The maximum output power is 49.3 kW at
``P_L/P_s = 2/3`` extending (valve flow 3.69e-3 m^3/s, beyond the pump) and 32.2 kW at
``P_L/P_s = -0.503`` retracting, where the valve flow (2.418e-3 m^3/s) meets the pump limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputRangeError, ParameterError, finite
from ..parameters.hydraulics import DriveParams, PowerUnitParams, drive_params
from ..valve import opening as spool_opening

GUIDELINE_FRACTION = 2.0 / 3.0
"""Fraction of the stall load pressure kept as a power reserve (section 5.3)."""


# --------------------------------------------------------------------------- drive constants
@dataclass(frozen=True)
class QPConstants:
    """Drive constants used by the steady-state QP formulas.

    Attributes
    ----------
    drive : drive name
    k_a : effective A-side flow coefficient ``K_A gain_a`` (m^3/(s sqrt(Pa) %))
    sigma : effective coefficient ratio ``sigma gain_b / gain_a`` (-)
    alpha : area ratio ``A_B / A_A`` (-), Table A.1
    area_a : piston area ``A_A`` (m^2)
    dead_band : spool overlap (%), Figure B.6
    """

    drive: str
    k_a: float
    sigma: float
    alpha: float
    area_a: float
    dead_band: float


def qp_constants(drive: str | DriveParams = "dipper") -> QPConstants:
    """The :class:`QPConstants` of a drive given by name or by its :class:`DriveParams`."""
    if isinstance(drive, str):
        drive = drive_params(drive)
    elif not isinstance(drive, DriveParams):
        raise ParameterError(f"drive = {drive!r} must be a drive name or a DriveParams")
    v, c = drive.valve, drive.cylinder
    return QPConstants(drive=drive.name, k_a=v.k_a * v.gain_a, sigma=v.sigma * v.gain_b / v.gain_a,
                       alpha=c.area_ratio, area_a=c.area_a, dead_band=v.dead_band)


# --------------------------------------------------------------------------- pure formulas
def load_pressure_range(alpha: float, sigma: float, positive: bool) -> tuple[float, float]:
    """Admissible normalised load pressures ``P_L/P_s`` (-): eq. 5.12 or eq. 5.13.

    Parameters
    ----------
    alpha, sigma : float
        Area ratio and effective valve-coefficient ratio (-).
    positive : bool
        True for ``x_v > 0`` (eq. 5.12), False for ``x_v < 0`` (eq. 5.13).
    """
    if positive:
        return -alpha**3 / sigma**2, 1.0
    return -alpha, sigma**2 / alpha**2


def chamber_pressures(p_l, alpha: float, sigma: float, positive: bool):
    """Steady chamber pressures ``(P_A/P_s, P_B/P_s)`` at load pressure ``P_l/P_s`` (-).

    Eqs. 4.8/4.9 for ``x_v > 0`` and eqs. 4.13/4.14 for ``x_v < 0``; vectorised over ``p_l``.
    """
    p_l = np.asarray(p_l, dtype=float)
    d = alpha**3 + sigma**2
    if positive:
        return (alpha**3 + sigma**2 * p_l) / d, alpha**2 * (1.0 - p_l) / d
    return sigma**2 * (alpha + p_l) / d, (sigma**2 - alpha**2 * p_l) / d


def steady_flow(p_l, p_s, opening: float, k: QPConstants, positive: bool) -> np.ndarray:
    """Valve-limited pump flow ``Q_p`` (m^3/s) of eq. 5.9 in steady state.

    Parameters
    ----------
    p_l : array_like
        Normalised load pressure ``P_L/P_s`` (-).
    p_s : float or array_like
        Supply pressure (Pa), > 0.
    opening : float
        Spool opening after the dead band (%), >= 0.
    k : QPConstants
        Drive constants.
    positive : bool
        Branch ``x_v > 0`` (``Q_p = Q_A > 0``, eq. 4.4) or ``x_v < 0`` (``Q_p = -Q_B < 0``,
        eq. 4.11).

    Returns
    -------
    numpy.ndarray
        ``Q_p``; zero outside the admissible range of eqs. 5.12/5.13.
    """
    p_l = np.asarray(p_l, dtype=float)
    lo, hi = load_pressure_range(k.alpha, k.sigma, positive)
    p_a, p_b = chamber_pressures(p_l, k.alpha, k.sigma, positive)
    if positive:
        drop, coeff = 1.0 - p_a, k.k_a                 # P_s - P_A over the P->A land
    else:
        drop, coeff = 1.0 - p_b, -k.sigma * k.k_a      # P_s - P_B over the P->B land
    q = coeff * opening * np.sqrt(np.asarray(p_s, dtype=float) * np.clip(drop, 0.0, None))
    return np.where((p_l >= lo) & (p_l <= hi), q + 0.0, 0.0)   # + 0.0: no -0.0 at stall


def output_power(p_l, q_p, p_s, alpha: float, positive: bool) -> np.ndarray:
    """Cylinder output power ``W`` (W) of eq. 5.11 from ``P_L/P_s`` (-) and ``Q_p`` (m^3/s)."""
    w = np.asarray(p_l, dtype=float) * np.asarray(p_s, dtype=float) * np.asarray(q_p, dtype=float)
    return w if positive else w / alpha


def max_power_load_pressure(alpha: float, positive: bool) -> float:
    """``P_L/P_s`` (-) of maximum output power: 2/3 for ``x_v > 0``, ``-2 alpha/3`` for < 0."""
    return GUIDELINE_FRACTION * (1.0 if positive else -alpha)


# --------------------------------------------------------------------------- envelope
@dataclass(frozen=True)
class QPEnvelope:
    """Steady-state flow capability of one drive at spool ``+-x_v`` (Figure 5.4).

    Attributes
    ----------
    constants : QPConstants
    p_s : supply pressure (Pa)
    x_v : spool position magnitude (%) of the envelope
    opening : spool opening after the dead band (%)
    q_max : pump flow limit (m^3/s), eq. 2.48
    pl_pos, q_pos : ``P_L/P_s`` (-) over eq. 5.12 and the valve flow ``Q_p`` (m^3/s) at ``+x_v``
    pl_neg, q_neg : the same over eq. 5.13 at ``-x_v`` (``Q_p <= 0``)
    pl_max_power_pos, pl_max_power_neg : ``P_L/P_s`` of maximum output power (-); they are also
        the 2/3-of-stall-pressure guidelines of section 5.3
    max_power_pos, max_power_neg : that maximum output power (W), pump limit disregarded as in
        Figure 5.4
    """

    constants: QPConstants
    p_s: float
    x_v: float
    opening: float
    q_max: float
    pl_pos: np.ndarray
    q_pos: np.ndarray
    pl_neg: np.ndarray
    q_neg: np.ndarray
    pl_max_power_pos: float
    pl_max_power_neg: float
    max_power_pos: float
    max_power_neg: float

    @property
    def drive(self) -> str:
        return self.constants.drive

    def pressure_range(self, positive: bool) -> tuple[float, float]:
        """Admissible ``P_L/P_s`` (-) of eq. 5.12 (``positive``) or eq. 5.13."""
        return load_pressure_range(self.constants.alpha, self.constants.sigma, positive)

    def valve_flow(self, p_l, positive: bool, p_s=None) -> np.ndarray:
        """Valve-limited ``Q_p`` (m^3/s) at ``P_L/P_s`` ``p_l`` and supply ``p_s`` (Pa)."""
        p_s = self.p_s if p_s is None else p_s
        return steady_flow(p_l, p_s, self.opening, self.constants, positive)

    def flow_limit(self, p_l, positive: bool, p_s=None) -> np.ndarray:
        """``min(|valve flow|, q_max)`` (m^3/s) at ``P_L/P_s`` ``p_l``: the realisable ``|Q_p|``."""
        return np.minimum(np.abs(self.valve_flow(p_l, positive, p_s)), self.q_max)

    def power(self, positive: bool) -> np.ndarray:
        """Output power (W) along the valve curve of one branch (eq. 5.11)."""
        pl, q = (self.pl_pos, self.q_pos) if positive else (self.pl_neg, self.q_neg)
        return output_power(pl, q, self.p_s, self.constants.alpha, positive)


def _positive(value, what: str, unit: str) -> float:
    v = finite(value, what, unit)
    if v <= 0.0:
        raise InputRangeError(f"{what} = {v!r} {unit} must be > 0")
    return v


def valve_limits(drive: str | DriveParams = "dipper", p_s: float | None = None,
                 x_v: float = 100.0, n: int = 201,
                 power_unit: PowerUnitParams | None = None) -> QPEnvelope:
    """Steady-state QP envelope of a drive at spool ``+-|x_v|`` (section 5.3, Figure 5.4).

    Parameters
    ----------
    drive : str or DriveParams
        Drive name (boom, dipper, extender, bucket) or its parameters.
    p_s : float, optional
        Supply pressure (Pa); default the pump's pressure command ``PowerUnitParams.p_cmd``.
    x_v : float
        Spool position (%); its magnitude in (0, 100] is used for both branches.
    n : int
        Number of points on each branch (>= 2), end points included.
    power_unit : PowerUnitParams, optional
        Source of ``q_max`` (eq. 2.48) and the default ``p_s``.

    Raises
    ------
    InputRangeError
        For ``p_s <= 0``, ``|x_v|`` outside (0, 100] or ``n < 2``, naming the argument.
    ParameterError
        For an unknown drive.
    """
    k = qp_constants(drive)
    pu = power_unit or PowerUnitParams()
    p_s = _positive(pu.p_cmd if p_s is None else p_s, "valve_limits: p_s", "Pa")
    xv = abs(finite(x_v, "valve_limits: x_v", "%"))
    if not 0.0 < xv <= 100.0:
        raise InputRangeError(f"valve_limits: x_v = {x_v!r} % must have 0 < |x_v| <= 100")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise InputRangeError(f"valve_limits: n = {n!r} must be an integer >= 2")
    o = spool_opening(xv, k.dead_band)
    branches = {}
    for positive in (True, False):
        pl = np.linspace(*load_pressure_range(k.alpha, k.sigma, positive), int(n))
        branches[positive] = (pl, steady_flow(pl, p_s, o, k, positive))
    powers = {}
    for positive in (True, False):
        pl_w = max_power_load_pressure(k.alpha, positive)
        q_w = steady_flow(pl_w, p_s, o, k, positive)
        powers[positive] = (pl_w, float(output_power(pl_w, q_w, p_s, k.alpha, positive)))
    return QPEnvelope(
        constants=k, p_s=p_s, x_v=xv, opening=o, q_max=pu.q_max,
        pl_pos=branches[True][0], q_pos=branches[True][1],
        pl_neg=branches[False][0], q_neg=branches[False][1],
        pl_max_power_pos=powers[True][0], pl_max_power_neg=powers[False][0],
        max_power_pos=powers[True][1], max_power_neg=powers[False][1],
    )


# --------------------------------------------------------------------------- trajectory path
@dataclass(frozen=True)
class QPCheck:
    """Where a trajectory's samples lie relative to a :class:`QPEnvelope`.

    Attributes
    ----------
    inside : bool per sample; ``|Q_p| <= flow limit (+ q_tol)`` for steady-state samples, False
        for counter-flow samples
    excess : ``|Q_p| - flow limit`` per sample (m^3/s); 0 for counter-flow samples
    counter_flow : bool per sample, see :class:`QPPath`
    n_samples : number of samples
    fraction_inside : inside fraction of the steady-state (not counter-flow) samples; 1 if none
    worst_excess : largest ``excess`` over the steady-state samples, >= 0 (m^3/s)
    fraction_beyond_guideline : fraction of the steady-state samples beyond 2/3 of the stall
        load pressure (``P_L/P_s > 2/3`` for ``x_v >= 0``, ``< -2 alpha/3`` for ``x_v < 0``)
    fraction_counter_flow : fraction of all samples that are counter-flow
    """

    inside: np.ndarray
    excess: np.ndarray
    counter_flow: np.ndarray
    n_samples: int
    fraction_inside: float
    worst_excess: float
    fraction_beyond_guideline: float
    fraction_counter_flow: float


@dataclass(frozen=True)
class QPPath:
    """A trajectory in the QP plane (Figures 5.5-5.7).

    Attributes
    ----------
    constants : QPConstants of the drive
    p_l : normalised load pressure ``(P_A - alpha P_B) / P_s`` per sample (-), eq. 4.6
    q_p : pump flow of eq. 5.9 from the piston velocity (m^3/s): ``A_A v`` for ``x_v >= 0``,
        ``alpha A_A v`` for ``x_v < 0``
    p_s : supply pressure per sample (Pa)
    positive : ``x_v >= 0`` per sample (the branch of eq. 5.9)
    counter_flow : the piston moves against the spool (``x_v >= 0`` with ``v < 0``, or
        ``x_v < 0`` with ``v > 0``). In steady state the valve flow has the sign of ``x_v``; such
        samples are transients fed by the compressibility of the chambers (and by leakage),
        not by the pump through the valve, so the steady-state envelope says nothing about
        them. :meth:`check` reports them separately and leaves them out of its fractions.
    """

    constants: QPConstants
    p_l: np.ndarray
    q_p: np.ndarray
    p_s: np.ndarray
    positive: np.ndarray
    counter_flow: np.ndarray

    def check(self, envelope: QPEnvelope, q_tol: float = 0.0) -> QPCheck:
        """Classify the samples against ``envelope`` (see :func:`check_path`)."""
        return check_path(self, envelope, q_tol)


def _series(value, what: str, unit: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise InputRangeError(f"qp_path: {what} must be a non-empty 1-D array, got shape "
                              f"{arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InputRangeError(f"qp_path: {what}[{bad[0]}] = {arr[bad[0]]!r} {unit} is not finite")
    return arr


def qp_path(p_a, p_b, p_s, v, x_v, drive: str | DriveParams = "dipper") -> QPPath:
    """QP trajectory of a drive from simulated samples (section 5.3, Figures 5.5-5.7).

    Parameters
    ----------
    p_a, p_b : array_like
        Chamber pressures (Pa) relative to tank.
    p_s : array_like
        Supply pressure (Pa), > 0.
    v : array_like
        Piston velocity (m/s), positive extending.
    x_v : array_like
        Spool position (%).
    drive : str or DriveParams
        The drive whose area ratio and piston area are used.

    Raises
    ------
    InputRangeError
        For arrays of different lengths, non-finite samples or ``p_s <= 0``, naming the array.
    """
    k = qp_constants(drive)
    names = ("p_a", "p_b", "p_s", "v", "x_v")
    units = ("Pa", "Pa", "Pa", "m/s", "%")
    arrs = [_series(a, nm, u) for a, nm, u in zip((p_a, p_b, p_s, v, x_v), names, units,
                                                     strict=True)]
    sizes = {nm: a.size for nm, a in zip(names, arrs, strict=True)}
    if len(set(sizes.values())) != 1:
        raise InputRangeError(f"qp_path: arrays differ in length: {sizes}")
    pa, pb, ps, vel, xv = arrs
    low = np.flatnonzero(ps <= 0.0)
    if low.size:
        raise InputRangeError(f"qp_path: p_s[{low[0]}] = {ps[low[0]]!r} Pa must be > 0")
    positive = xv >= 0.0
    q_p = np.where(positive, k.area_a, k.alpha * k.area_a) * vel
    counter = np.where(positive, vel < 0.0, vel > 0.0)
    return QPPath(constants=k, p_l=(pa - k.alpha * pb) / ps, q_p=q_p, p_s=ps,
                  positive=positive, counter_flow=counter)


def check_path(path: QPPath, envelope: QPEnvelope, q_tol: float = 0.0) -> QPCheck:
    """Classify each sample of ``path`` as inside or outside the envelope.

    A steady-state sample is inside when ``|Q_p| <= min(valve flow at its P_L/P_s, q_max) +
    q_tol``, with the valve flow of the envelope's spool position (normally full spool), the
    sample's branch (sign of ``x_v``) and the sample's own supply pressure; the valve flow is zero
    outside the range of eqs. 5.12/5.13, so only a standing piston is inside there. Counter-flow
    samples (:class:`QPPath`) are flagged, not classified.

    Raises
    ------
    ParameterError
        If path and envelope belong to different drives.
    InputRangeError
        For a negative or non-finite ``q_tol`` (m^3/s).
    """
    if path.constants != envelope.constants:
        raise ParameterError(f"check_path: path of drive {path.constants.drive!r} against an "
                             f"envelope of drive {envelope.drive!r} (or other parameters)")
    q_tol = finite(q_tol, "check_path: q_tol", "m^3/s")
    if q_tol < 0.0:
        raise InputRangeError(f"check_path: q_tol = {q_tol!r} m^3/s must be >= 0")
    limit = np.where(path.positive, envelope.flow_limit(path.p_l, True, path.p_s),
                     envelope.flow_limit(path.p_l, False, path.p_s))
    steady = ~path.counter_flow
    excess = np.where(steady, np.abs(path.q_p) - limit, 0.0)
    inside = steady & (excess <= q_tol)
    guide = np.where(path.positive, path.p_l > envelope.pl_max_power_pos,
                     path.p_l < envelope.pl_max_power_neg)
    n_steady = int(steady.sum())
    n = path.q_p.size
    return QPCheck(
        inside=inside, excess=excess, counter_flow=path.counter_flow.copy(), n_samples=n,
        fraction_inside=float(inside.sum()) / n_steady if n_steady else 1.0,
        worst_excess=max(float(excess[steady].max()), 0.0) if n_steady else 0.0,
        fraction_beyond_guideline=float((guide & steady).sum()) / n_steady if n_steady else 0.0,
        fraction_counter_flow=float(path.counter_flow.sum()) / n,
    )

