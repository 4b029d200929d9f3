"""Proportional directional valves: spool dynamics and regularised orifice flows (Appendix B).

The spool transfer functions of eqs. B.6, B.8 and B.13 are realised as a small linear state
space ``s' = A s + B u, x_v = C s`` (unity static gain). Over a step with the command held the
update ``s+ = Ad s + Bd u`` is exact (zero-order-hold discretisation, computed once per step
size with the matrix exponential), so the spool costs a 3x3 product per step whatever its
bandwidth (:func:`expm`: scaling and squaring in Python's arithmetic, so that the FMUs need no
scipy at run time and give the same bits with every BLAS). The pure delays (4WRKE 8 ms, eq.
B.8, and the optional command delay of section 3.2) act on the command and are handled by the
drive (:mod:`components.drive`).

Spool saturation: the spool stroke is limited to +-100 %. The flow uses the clipped position
``clip(C s, -100, 100)``; the linear state itself is not reset, so the fixed-step drive and the
continuous right-hand side used by the reference simulation saturate identically.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels.hydraulics import (
    opening,
    port_flow_slopes,
    port_flows,
    signed_sqrt,
    signed_sqrt_slope,
)
from .parameters.hydraulics import SpoolParams, ValveParams

#: the orifice law and the opening are the kernels' (:mod:`components.kernels.hydraulics`)
__all__ = ["OrificeModel", "discretise", "expm", "opening", "port_flow_slopes", "port_flows",
           "signed_sqrt", "signed_sqrt_slope", "spool_frequency_response", "spool_state_space"]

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

    The arithmetic is Python's, in a fixed order (products summed by :func:`math.fsum`,
    Gaussian elimination with partial pivoting), not numpy's ``@`` and ``linalg.solve``: those
    go to the BLAS and LAPACK numpy was built with, whose kernel is chosen for the processor at
    run time (``OPENBLAS_CORETYPE`` overrides it) and rounds differently from one kernel to
    the next. A drive's zero-order hold then differed in the last bit between two hosts on
    one machine, and so did every step after it. The matrices are at most 5 x 5 and made once
    per step size.
    """
    a = np.asarray(a, dtype=float)
    n = a.shape[0]
    if a.shape != (n, n):
        raise ValueError(f"expm: matrix must be square, got shape {a.shape}")
    rows = a.tolist()
    norm = max((math.fsum(abs(r[j]) for r in rows) for j in range(n)), default=0.0)
    if not math.isfinite(norm):
        raise ValueError("expm: matrix has non-finite entries")
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    x = [[v / 2.0 ** s for v in r] for r in rows]
    eye = [[float(i == j) for j in range(n)] for i in range(n)]
    power = eye
    num = [r[:] for r in eye]
    den = [r[:] for r in eye]
    for k in range(1, 7):
        power = _matmul(power, x)
        c = _PADE6[k]
        sign = -c if k % 2 else c
        for i in range(n):
            for j in range(n):
                num[i][j] += c * power[i][j]
                den[i][j] += sign * power[i][j]
    e = _solve(den, num)
    for _ in range(s):
        e = _matmul(e, e)
    return np.array(e, dtype=float).reshape(n, n)


def _matmul(x: list[list[float]], y: list[list[float]]) -> list[list[float]]:
    cols = list(zip(*y, strict=True))
    return [[math.fsum(p * q for p, q in zip(r, c, strict=True)) for c in cols] for r in x]


def _solve(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    """``a^-1 b`` by Gaussian elimination with partial pivoting (``a`` well conditioned: the
    Pade denominator of a matrix of norm <= 0.5)."""
    n = len(a)
    m = [ra[:] + rb[:] for ra, rb in zip(a, b, strict=True)]
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(m[i][k]))
        if m[p][k] == 0.0:
            raise ValueError("expm: singular Pade denominator")
        m[k], m[p] = m[p], m[k]
        for i in range(k + 1, n):
            f = m[i][k] / m[k][k]
            if f != 0.0:
                m[i] = [v - f * w for v, w in zip(m[i], m[k], strict=True)]
    for k in reversed(range(n)):
        row = m[k]
        for i in range(k):
            f = m[i][k] / row[k]
            if f != 0.0:
                m[i] = [v - f * w for v, w in zip(m[i], row, strict=True)]
    return [[v / m[i][i] for v in m[i][n:]] for i in range(n)]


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
        """``(Q_A, Q_B)`` in m^3/s into chambers A and B for opening ``o`` (%)
        (:func:`components.kernels.hydraulics.port_flows`)."""
        return port_flows(self.k_a, self.k_b, self.p_tr, o, p_s, p_a, p_b)

    def slopes(self, o: float, p_s: float, p_a: float, p_b: float) -> tuple[float, float]:
        """``(dQ_A/dP_A, dQ_B/dP_B)`` (m^3/(s Pa)) of :meth:`flows`."""
        return port_flow_slopes(self.k_a, self.k_b, self.p_tr, o, p_s, p_a, p_b)

    def supply_flow(self, o: float, p_s: float, p_a: float, p_b: float) -> float:
        """Flow drawn from the supply port P (m^3/s); negative if the load pushes back into P."""
        q_a, q_b = self.flows(o, p_s, p_a, p_b)
        return q_a if o >= 0.0 else q_b
