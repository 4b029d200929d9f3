"""Effective bulk modulus, eqs. 2.43-2.45 and Figure 2.14."""

import math

import numpy as np
import pytest

from components.errors import InputRangeError
from components.fluid import effective_bulk_modulus
from components.parameters.hydraulics import FluidParams


def hand_beta(p_gauge, eps0):
    """Eqs. 2.43-2.45 written out independently (absolute pressure)."""
    p = p_gauge + 1e5
    eps = 1.0 / ((1 - eps0) / eps0 * (p / 1e5) ** (1 / 1.4) + 1)
    return 1.0 / (1 / 1e9 + eps / (1.4 * p))


@pytest.mark.parametrize("eps0", [0.005, 0.01, 0.02, 0.05, 0.1])
@pytest.mark.parametrize("p", [1e5, 2e6, 1e7, 2e7])
def test_matches_equations(eps0, p):
    assert effective_bulk_modulus(p, FluidParams(eps_air=eps0)) == pytest.approx(
        hand_beta(p, eps0), rel=1e-12)


def test_figure_2_14_readings():
    # Figure 2.14 (beta_F = 1 GPa): curves rise steeply below ~50 bar and flatten towards 1e9;
    # eps_A0 = 0.05 is about 8.8e8 Pa at 100 bar, every curve is above 9e8 Pa at 200 bar and
    # eps_A0 = 0.005 is already above 9.5e8 at 50 bar.
    b = effective_bulk_modulus
    assert b(100e5, FluidParams(eps_air=0.05)) == pytest.approx(8.8e8, abs=0.3e8)
    for eps0 in (0.005, 0.01, 0.02, 0.05, 0.1):
        assert 9.0e8 < b(200e5, FluidParams(eps_air=eps0)) < 1e9
    assert b(50e5, FluidParams(eps_air=0.005)) > 9.5e8
    # the worst-case operating point of eq. 6.9 (beta = 7.62e8) lies on the dipper's curve
    assert b(53e5, FluidParams(eps_air=0.04)) == pytest.approx(7.62e8, rel=0.01)


def test_monotone_in_pressure_and_air_content():
    p = np.linspace(0.0, 2e7, 201)
    curves = [effective_bulk_modulus(p, FluidParams(eps_air=e)) for e in (0.005, 0.02, 0.1)]
    for c in curves:
        assert np.all(np.diff(c) > 0)
    assert np.all(curves[0] > curves[1]) and np.all(curves[1] > curves[2])


def test_safe_at_zero_and_negative_pressure():
    for p in (0.0, -0.5e5, -1e5, -1e6):
        beta = effective_bulk_modulus(p)
        assert math.isfinite(beta) and beta > 0.0
    with pytest.raises(InputRangeError, match="finite"):
        effective_bulk_modulus(float("nan"))
