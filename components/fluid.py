"""Effective bulk modulus of oil with entrained air (section 2.3.1, eqs. 2.43-2.45).

``beta_eff(P) = 1 / (1/beta_F + eps_A(P) / (c_ad P))`` with the air fraction
``eps_A(P) = 1 / (((1 - eps0)/eps0) (P/P0)^(1/c_ad) + 1)`` and ``P`` the *absolute* pressure,
floored at ``p_abs_min`` so the formula never divides by zero (docs/model-notes.md, eqs.
2.43-2.45). Pressures passed in
are relative to tank (gauge); ``p_atm`` is added here.
"""

from __future__ import annotations

import numpy as np

from .errors import InputRangeError
from .kernels import hydraulics as _h
from .parameters.hydraulics import FluidParams


def fluid_constants(fluid: FluidParams, kernel=_h):
    """The kernels' :class:`~components.kernels.hydraulics.FluidConstants` of ``fluid``, a
    record of the kernel module ``kernel`` (the Python form by default): the only place they
    are derived from the parameters."""
    return kernel.FluidConstants((1.0 - fluid.eps_air) / fluid.eps_air, 1.0 / fluid.beta_fluid,
                                 1.0 / fluid.c_ad, fluid.c_ad, fluid.p_atm, fluid.p_abs_min)


class BulkModulus:
    """Scalar evaluator of the effective bulk modulus for one fluid parameter set.

    :meth:`__call__` takes a gauge pressure in Pa (a float, no checks) and returns Pa
    (:func:`components.kernels.hydraulics.bulk_modulus`). Strictly positive for every finite
    input.
    """

    __slots__ = ("fluid", "_c")

    def __init__(self, fluid: FluidParams) -> None:
        self.fluid = fluid
        self._c = fluid_constants(fluid)

    def __call__(self, p: float) -> float:
        return _h.bulk_modulus(self._c, p)

    def air_fraction(self, p: float) -> float:
        """Volumetric air fraction ``eps_A`` at gauge pressure ``p`` (eq. 2.44)."""
        return _h.air_fraction(self._c, p)


def effective_bulk_modulus(p, fluid: FluidParams | None = None):
    """Effective bulk modulus (Pa) at gauge pressure ``p`` (Pa, scalar or array), eqs. 2.43-2.45.

    Raises :class:`InputRangeError` for non-finite pressures.
    """
    fluid = fluid if fluid is not None else FluidParams()
    arr = np.asarray(p, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputRangeError(f"effective_bulk_modulus: pressure must be finite, got {p!r}")
    beta = BulkModulus(fluid)
    out = np.vectorize(beta, otypes=[float])(arr)
    return float(out) if out.ndim == 0 else out


