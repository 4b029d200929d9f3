"""Proportional directional valves: spool dynamics and regularised orifice flows (Appendix B).

The spool transfer functions of eqs. B.6, B.8 and B.13 are realised as a small linear state
space ``s' = A s + B u, x_v = C s`` (unity static gain). Over a step with the command held the
update ``s+ = Ad s + Bd u`` is exact (zero-order-hold discretisation, computed once per step
size with the matrix exponential), so the spool costs a 3x3 product per step whatever its
bandwidth (:func:`expm`: scaling and squaring, numpy only, so that the FMUs need no scipy at
run time). The pure delays (4WRKE 8 ms, eq. B.8, and the optional command delay of section 3.2)
act on the command and are handled by the drive (:mod:`components.drive`).

Spool saturation: the spool stroke is limited to +-100 %. The flow uses the clipped position
``clip(C s, -100, 100)``; the linear state itself is not reset, so the fixed-step drive and the
continuous right-hand side used by the reference simulation saturate identically.
"""

from __future__ import annotations

import math

import numpy as np

from .parameters.hydraulics import SpoolParams, ValveParams

TWO_PI = 2.0 * math.pi


def spool_state_space(spool: SpoolParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous state space (A, B, C) of the spool dynamics without the pure delay.

    States: ``[x_v, x_v']`` for a second-order valve, ``[y, x_v, x_v']`` when a first-order
    factor ``1/(s/(2 pi f1) + 1)`` precedes it (``y`` is its output, in %).
    """
    w = TWO_PI * spool.f2
    z = spool.zeta
    if spool.f1 > 0.0:
        w1 = TWO_PI * spool.f1
        a = np.array([[-w1, 0.0, 0.0], [0.0, 0.0, 1.0], [w * w, -w * w, -2.0 * z * w]])
        b = np.array([w1, 0.0, 0.0])
        c = np.array([0.0, 1.0, 0.0])
    else:
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        b = np.array([0.0, w * w])
        c = np.array([1.0, 0.0])
    return a, b, c


#: coefficients of the [6/6] Pade approximant of exp(x): (12-k)! 6! / (12! k! (6-k)!)
_PADE6 = (1.0, 1.0 / 2.0, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0, 1.0 / 665280.0)


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the [6/6] Pade approximant.

    The matrix is scaled by ``2**-s`` until its 1-norm is at most 0.5, inside the range where
    the [6/6] approximant is accurate to double precision (Higham 2005, theta_6 = 0.78), and
    the result squared ``s`` times. Agrees with :func:`scipy.linalg.expm` to round-off on the
    valve and pump matrices (tested); used instead of it so that the FMUs need only numpy.
    """
    a = np.asarray(a, dtype=float)
    norm = float(np.abs(a).sum(axis=0).max()) if a.size else 0.0
    if not math.isfinite(norm):
        raise ValueError("expm: matrix has non-finite entries")
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    x = a / 2.0 ** s
    eye = np.eye(a.shape[0])
    power = eye
    num = _PADE6[0] * eye
    den = _PADE6[0] * eye
    for k in range(1, 7):
        power = power @ x
        num = num + _PADE6[k] * power
        den = den + (-1.0) ** k * _PADE6[k] * power
    e = np.linalg.solve(den, num)
    for _ in range(s):
        e = e @ e
    return e


def discretise(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``(Ad, Bd)`` of ``s' = A s + B u`` over ``h``."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * h
    m[:n, n] = b * h
    e = expm(m)
    return e[:n, :n], e[:n, n]


def spool_frequency_response(spool: SpoolParams, freq_hz) -> np.ndarray:
    """Complex frequency response ``G(j w)`` of eqs. B.6/B.8/B.13, delay included."""
    s = 1j * TWO_PI * np.asarray(freq_hz, dtype=float)
    w = TWO_PI * spool.f2
    g = w * w / (s * s + 2.0 * spool.zeta * w * s + w * w) * np.exp(-spool.delay * s)
    if spool.f1 > 0.0:
        g = g / (s / (TWO_PI * spool.f1) + 1.0)
    return g


def signed_sqrt(dp: float, p_tr: float) -> float:
    """Regularised ``sign(dp) sqrt(|dp|)`` (Pa^0.5): exact for ``|dp| >= p_tr``.

    Inside ``|dp| < p_tr`` it is the odd cubic ``dp (5 - (dp/p_tr)^2) / (4 sqrt(p_tr))`` that
    matches value and slope at ``+-p_tr``: smooth (C1), odd, with the finite slope
    ``5 / (4 sqrt(p_tr))`` at zero pressure drop (model notes: orifice equations).
    """
    if dp >= p_tr:
        return math.sqrt(dp)
    if dp <= -p_tr:
        return -math.sqrt(-dp)
    r = dp / p_tr
    return dp * (5.0 - r * r) / (4.0 * math.sqrt(p_tr))


def signed_sqrt_slope(dp: float, p_tr: float) -> float:
    """Derivative of :func:`signed_sqrt` with respect to ``dp`` (Pa^-0.5); always > 0."""
    adp = abs(dp)
    if adp >= p_tr:
        return 0.5 / math.sqrt(adp)
    r = dp / p_tr
    return (5.0 - 3.0 * r * r) / (4.0 * math.sqrt(p_tr))


def opening(x_v: float, dead_band: float) -> float:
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


class OrificeModel:
    """Port flows of a 4/3 valve (equations after eq. 2.39 as read in docs/model-notes.md).

    For an opening ``o`` (%) and pressures relative to tank::

        o > 0 (P->A, B->T):  Q_A =  kA o r(P_S - P_A),  Q_B = -kB o r(P_B)
        o < 0 (P->B, A->T):  Q_A =  kA o r(P_A),        Q_B = -kB o r(P_S - P_B)

    ``kA = K_A gain_a``, ``kB = sigma K_A gain_b``; ``r`` is :func:`signed_sqrt`. Positive
    ``Q_A``/``Q_B`` flow into the chambers. Flows are odd in ``o`` and continuous through ``o = 0``
    and through zero pressure drop.
    """

    __slots__ = ("k_a", "k_b", "p_tr", "dead_band")

    def __init__(self, valve: ValveParams) -> None:
        self.k_a = valve.k_a * valve.gain_a
        self.k_b = valve.k_a * valve.sigma * valve.gain_b
        self.p_tr = valve.p_transition
        self.dead_band = valve.dead_band

    def flows(self, o: float, p_s: float, p_a: float, p_b: float) -> tuple[float, float]:
        """``(Q_A, Q_B)`` in m^3/s into chambers A and B for opening ``o`` (%)."""
        ptr = self.p_tr
        if o >= 0.0:
            return (self.k_a * o * signed_sqrt(p_s - p_a, ptr),
                    -self.k_b * o * signed_sqrt(p_b, ptr))
        return (self.k_a * o * signed_sqrt(p_a, ptr),
                -self.k_b * o * signed_sqrt(p_s - p_b, ptr))

    def supply_flow(self, o: float, p_s: float, p_a: float, p_b: float) -> float:
        """Flow drawn from the supply port P (m^3/s); negative if the load pushes back into P."""
        q_a, q_b = self.flows(o, p_s, p_a, p_b)
        return q_a if o >= 0.0 else q_b
