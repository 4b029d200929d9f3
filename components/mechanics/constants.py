"""The arm's constants, derived once from :class:`~components.parameters.mechanics.ArmParams`.

:class:`KinematicModel` holds the constants of the stroke-to-joint maps (eqs. A.16-A.24),
:class:`DynamicModel` those of the links' masses and inertias (eqs. 2.10-2.35), and
:func:`arm_constants` puts them with the friction (eq. 7.39), end-stop and valid-range
constants into the typed record the kernels of :mod:`components.kernels.mechanics` read, in
the Python or the compiled form. This is the only place the record is made; its fields are
named (a missing or extra value is an error that names the record).
"""

from __future__ import annotations

import math
from functools import lru_cache

from ..kernels import mechanics as _python_kernel
from ..parameters.mechanics import ArmParams

#: ``gamma = 1 + 1/sqrt(2)`` of the ROS2 W-method (:mod:`components.mechanics.integration`)
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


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

    def values(self) -> tuple[float, ...]:
        """The 22 kinematic values of :class:`~components.kernels.mechanics.ArmConstants`."""
        return (self.k1, self.c1, self.psi1, self.k2, self.c2, self.psi2, *self.dmin, self.a1,
                self.a4, self.h2_k, self.h2_c, self.h3_off, self.fo_k, self.fo_c, self.p31_k,
                self.p31_c, self.p32_k, self.p32_c, self.th4_off)


@lru_cache(maxsize=16)
def kinematic_model(params: ArmParams) -> KinematicModel:
    """Cached :class:`KinematicModel` for a parameter set."""
    return KinematicModel(params)


class DynamicModel:
    """Constants of the dynamics precomputed from :class:`ArmParams` (plain floats)."""

    def __init__(self, params: ArmParams):
        m = params.mass
        self.params = params
        self.km: KinematicModel = kinematic_model(params)
        self.m1, self.m2, self.m3, self.m4 = m.m1, m.m2, m.m3, m.m4
        self.u1 = params.geometry.O0O1 + m.cm1_x
        self.w1 = m.cm1_y
        self.cm2 = m.cm2_z
        self.cm3x, self.cm3y = m.cm3_x, m.cm3_y
        self.cx = (m.cm4_x0, m.cm4_x1, m.cm4_x2)
        self.cy = (m.cm4_y0, m.cm4_y1, m.cm4_y2)
        self.I1, self.I23, self.I4 = m.I1, m.I2 + m.I3, m.I4
        self.g = m.g

    def values(self) -> tuple[float, ...]:
        """The 19 dynamic values of :class:`~components.kernels.mechanics.ArmConstants`."""
        return (self.m1, self.m2, self.m3, self.m4, self.u1, self.w1, self.cm2, self.cm3x,
                self.cm3y, *self.cx, *self.cy, self.I1, self.I23, self.I4, self.g)


@lru_cache(maxsize=16)
def dynamic_model(params: ArmParams) -> DynamicModel:
    """Cached :class:`DynamicModel` for a parameter set."""
    return DynamicModel(params)


def friction_constants(params: ArmParams) -> tuple[tuple[float, ...], ...]:
    """``(B, F_c, F_s, 1/c1, 1/c2)`` of each cylinder's friction (eq. 7.39)."""
    return tuple((fr.B, fr.Fc, fr.Fs, 1.0 / fr.c1, 1.0 / fr.c2) for fr in params.friction)


def end_stop_constants(params: ArmParams) -> tuple[tuple[float, ...], ...]:
    """``(lower, upper, k, 2 zeta sqrt(k), ramp)`` of each cylinder's end stops (the damping
    constant is scaled by ``sqrt(M_ii)`` where the stop engages)."""
    es = params.end_stops
    return tuple((es.lower, hi, es.k, 2.0 * es.zeta * math.sqrt(es.k), es.ramp)
                 for hi in params.stop_upper)


@lru_cache(maxsize=32)
def arm_constants(params: ArmParams, kernel=_python_kernel):
    """The kernels' :class:`~components.kernels.mechanics.ArmConstants` of ``params``, a
    record of the kernel module ``kernel`` (the Python form by default, or the compiled one of
    :func:`components.native.kernels`); cached."""
    return kernel.ArmConstants(kinematic_model(params).values(),
                               dynamic_model(params).values(), friction_constants(params),
                               end_stop_constants(params), params.valid_range, GAMMA)
