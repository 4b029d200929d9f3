"""Cylinder friction, eq. 7.39 as read in docs/model-notes.md (Tables C.4-C.7).

``F_f(v) = B v + tanh(v/c2) (F_c + F_s exp(-|v|/c1))`` opposes the stroke velocity ``v`` of each
cylinder; it is part of the mechanics because the mechanics owns the velocity state. The
smoothing velocity ``c2`` (2 mm/s by default) is a documented choice of
:class:`~components.parameters.mechanics.CylinderFriction`. The integrator uses the slope
``dF_f/dv`` (clipped at zero where the Stribeck drop makes it negative) in its implicit stage
matrix.
"""

from __future__ import annotations

from ..kernels.mechanics import friction as _friction
from ..parameters.mechanics import CylinderFriction


def friction_kernel(fc: tuple, v: float) -> tuple[float, float]:
    """Friction force (N) and its stabilising slope (N s/m) at velocity ``v`` (m/s) for the
    constants ``fc = (B, F_c, F_s, 1/c1, 1/c2)`` (:func:`~components.mechanics.constants.
    friction_constants`); unchecked. The law and its slope:
    :func:`components.kernels.mechanics.friction`."""
    return _friction(fc[0], fc[1], fc[2], fc[3], fc[4], v)


def friction_force(fr: CylinderFriction, v: float) -> float:
    """Friction force (N) of one cylinder at stroke velocity ``v`` (m/s), eq. 7.39."""
    return _friction(fr.B, fr.Fc, fr.Fs, 1.0 / fr.c1, 1.0 / fr.c2, float(v))[0]
