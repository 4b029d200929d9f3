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
from .parameters.hydraulics import FluidParams


class BulkModulus:
    """Fast scalar evaluator of the effective bulk modulus for one fluid parameter set.

    Precomputes the constants; :meth:`__call__` takes a gauge pressure in Pa (a float, no
    checks) and returns Pa. Strictly positive for every finite input.
    """

    __slots__ = ("_a", "_inv_bf", "_inv_c", "_c", "_p0", "_pmin")

    def __init__(self, fluid: FluidParams) -> None:
        self._a = (1.0 - fluid.eps_air) / fluid.eps_air
        self._inv_bf = 1.0 / fluid.beta_fluid
        self._inv_c = 1.0 / fluid.c_ad
        self._c = fluid.c_ad
        self._p0 = fluid.p_atm
        self._pmin = fluid.p_abs_min

    def __call__(self, p: float) -> float:
        pa = p + self._p0
        if pa < self._pmin:
            pa = self._pmin
        eps = 1.0 / (self._a * (pa / self._p0) ** self._inv_c + 1.0)
        return 1.0 / (self._inv_bf + eps / (self._c * pa))

    def constants(self) -> tuple[float, float, float, float, float, float]:
        """The precomputed constants in the order of the compiled kernels' blocks
        (``components/kernels.c``: ``(1 - eps0)/eps0, 1/beta_F, 1/c_ad, c_ad, P0, P_abs_min``)."""
        return (self._a, self._inv_bf, self._inv_c, self._c, self._p0, self._pmin)

    def air_fraction(self, p: float) -> float:
        """Volumetric air fraction ``eps_A`` at gauge pressure ``p`` (eq. 2.44)."""
        pa = max(p + self._p0, self._pmin)
        return 1.0 / (self._a * (pa / self._p0) ** self._inv_c + 1.0)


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


