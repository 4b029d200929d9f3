"""One-sided spring-damper end stops at both ends of every stroke (a modelling choice).

Below the lower stop ``lo`` (penetration ``p = lo - x``) the stop pushes with
``max(0, k p + c dp/dt)``; above the upper stop ``hi`` it pushes back with the same law. The
force never pulls (no sticking when the cylinder leaves the stop) and is zero off the stops.
Stiffness, damping ratio and positions are
:class:`~components.parameters.mechanics.EndStopParams`; the damping constant is
``c = 2 zeta sqrt(k M_ii)`` with the current diagonal cylinder-space mass ``M_ii`` (set by the
caller). The integrator treats ``k`` and ``c`` implicitly, so the stop is stable at the 1 ms
step.
"""

from __future__ import annotations


def end_stop_kernel(x: float, v: float, lo: float, hi: float, k: float, c: float):
    """End-stop force (N, positive extending) and the engaged ``(k, c)`` (zeros when free)."""
    if x < lo:
        f = k * (lo - x) - c * v
        if f > 0.0:
            return f, k, c
        return 0.0, k, 0.0
    if x > hi:
        f = k * (x - hi) + c * v
        if f > 0.0:
            return -f, k, c
        return 0.0, k, 0.0
    return 0.0, 0.0, 0.0
