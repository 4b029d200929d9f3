"""One-sided spring-damper end stops at both ends of every stroke (a modelling choice).

Below the lower stop ``lo`` (penetration ``p = lo - x``) the stop pushes with
``max(0, k p + c min(p/ramp, 1) dp/dt)``; above the upper stop ``hi`` it pushes back with the
same law. The force never pulls (no sticking when the cylinder leaves the stop) and is zero
off the stops. Stiffness, damping ratio and positions are
:class:`~components.parameters.mechanics.EndStopParams`; the damping constant is
``c = 2 zeta sqrt(k M_ii)`` with the current diagonal cylinder-space mass ``M_ii`` (set by the
caller). The integrator treats ``k`` and ``c`` implicitly, so the stop is stable at the 1 ms
step.
"""

from __future__ import annotations

from ..kernels.mechanics import end_stop as _end_stop


def end_stop_kernel(x: float, v: float, lo: float, hi: float, k: float, c: float,
                    ramp: float = 5e-4):
    """End-stop force (N, positive extending) and the engaged ``(k, c)`` (zeros when free).

    The damping ramps in over the first ``ramp`` (m) of penetration: the force is continuous in
    ``x`` and ``v`` at contact and at release (:func:`components.kernels.mechanics.end_stop`).
    """
    return _end_stop(x, v, lo, hi, k, c, ramp)
