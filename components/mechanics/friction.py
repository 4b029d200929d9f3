"""Cylinder friction, eq. 7.39 as read in docs/model-notes.md (Tables C.4-C.7).

``F_f(v) = B v + tanh(v/c2) (F_c + F_s exp(-|v|/c1))`` opposes the stroke velocity ``v`` of each
cylinder; it is part of the mechanics because the mechanics owns the velocity state. The
smoothing velocity ``c2`` (2 mm/s by default) is a documented choice of
:class:`~components.parameters.mechanics.CylinderFriction`. The integrator uses the slope
``dF_f/dv`` (clipped at zero where the Stribeck drop makes it negative) in its implicit stage
matrix.
"""

from __future__ import annotations

import math

from ..parameters.mechanics import CylinderFriction


def friction_constants(fr: CylinderFriction) -> tuple[float, float, float, float, float]:
    """``(B, F_c, F_s, 1/c1, 1/c2)`` for the kernels."""
    return (fr.B, fr.Fc, fr.Fs, 1.0 / fr.c1, 1.0 / fr.c2)


def friction_kernel(fc: tuple, v: float) -> tuple[float, float]:
    """Friction force (N) and its stabilising slope (N s/m) at velocity ``v`` (m/s); unchecked.

    The slope is the exact ``dF_f/dv = B + (F_c + F_s e^{-|v|/c1}) / (c2 cosh^2(v/c2))
    - |tanh(v/c2)| F_s e^{-|v|/c1} / c1``, clipped at 0 so the implicit stage matrix stays
    positive definite (any matrix keeps the order of the W-method used by the integrator, but
    the exact slope is what keeps the error small in the stiff sticking regime: leaving the
    Stribeck term out made the internal-step sensitivity ten times larger).
    """
    B, Fc, Fs, ic1, ic2 = fc
    z = v * ic2
    if z > 20.0:
        th, sech2 = 1.0, 0.0
    elif z < -20.0:
        th, sech2 = -1.0, 0.0
    else:
        th = math.tanh(z)
        sech2 = 1.0 - th * th
    ex = Fs * math.exp(-abs(v) * ic1)
    level = Fc + ex
    slope = B + level * sech2 * ic2 - abs(th) * ex * ic1
    return B * v + th * level, slope if slope > 0.0 else 0.0


def friction_force(fr: CylinderFriction, v: float) -> float:
    """Friction force (N) of one cylinder at stroke velocity ``v`` (m/s), eq. 7.39."""
    return friction_kernel(friction_constants(fr), float(v))[0]
