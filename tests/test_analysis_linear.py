"""Linearised model of Chapter 4, worst case of section 6.1 and the loops of section 6.2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from components.analysis.linear import (
    linear_drive,
    linearise,
    operating_point,
    step_comparison,
    worst_case,
)
from components.errors import InputRangeError, ParameterError
from components.parameters.hydraulics import BAR, drive_params
from components.valve import OrificeModel

POSTURE = (0.1, 0.5, 0.02, 0.3)   # scenario hold posture, dipper at the worst-case stroke


@pytest.fixture(scope="module")
def wc():
    return worst_case("dipper", POSTURE)


@pytest.mark.parametrize("x_v", [-30.0, -1.0, 1.0, 30.0])
def test_flow_coefficients_are_the_orifice_derivatives(x_v):
    lin = linear_drive("dipper", POSTURE, x_v)
    op = lin.op
    orifice = OrificeModel(drive_params("dipper").valve)
    dx, dp = 1e-4, 10.0
    qa_x = (orifice.flows(x_v + dx, op.p_s, op.p_a, op.p_b)[0]
            - orifice.flows(x_v - dx, op.p_s, op.p_a, op.p_b)[0]) / (2 * dx)
    qb_x = (orifice.flows(x_v + dx, op.p_s, op.p_a, op.p_b)[1]
            - orifice.flows(x_v - dx, op.p_s, op.p_a, op.p_b)[1]) / (2 * dx)
    qa_p = (orifice.flows(x_v, op.p_s, op.p_a + dp, op.p_b)[0]
            - orifice.flows(x_v, op.p_s, op.p_a - dp, op.p_b)[0]) / (2 * dp)
    qb_p = (orifice.flows(x_v, op.p_s, op.p_a, op.p_b + dp)[1]
            - orifice.flows(x_v, op.p_s, op.p_a, op.p_b - dp)[1]) / (2 * dp)
    assert lin.k_qa == pytest.approx(qa_x, rel=1e-6)
    assert lin.k_qb == pytest.approx(qb_x, rel=1e-6)
    assert lin.k_qpa == pytest.approx(qa_p, rel=1e-5)
    assert lin.k_qpb == pytest.approx(qb_p, rel=1e-5)
    assert lin.k_qpa < 0 and lin.k_qpb < 0 and lin.k_qp < 0   # flow-pressure damping


def test_single_bulk_modulus_gives_the_printed_equations():
    beta = 7.62e8
    lin = linear_drive("dipper", POSTURE, -1.0, beta=beta)
    op, a, s = lin.op, lin.alpha, lin.sigma
    cl = drive_params("dipper").cylinder.c_leak
    r, q = 1 + a**3 / s**2, 1 + a**2 / s**2
    k_q = beta / op.v_a * lin.k_qa - a * beta / op.v_b * lin.k_qb                   # eq. 4.21
    k_qx = beta / op.v_a * lin.area_a + beta / op.v_b * a**2 * lin.area_a           # eq. 4.22
    k_qp = (beta / op.v_a * (lin.k_qpa - cl * q)
            + beta / op.v_b * (lin.k_qpb * a**3 / s**2 - a * cl * q)) / r           # eq. 4.23
    assert (lin.k_q, lin.k_qx, lin.k_qp) == pytest.approx((k_q, k_qx, k_qp), rel=1e-12)
    assert lin.beta_equivalent == pytest.approx(beta, rel=1e-12)
    # eqs. 4.27-4.29
    stiff = -lin.k_qp * op.b + lin.area_a * lin.k_qx
    assert lin.gain == pytest.approx(lin.area_a * lin.k_q / stiff)
    assert lin.omega_n == pytest.approx(math.sqrt(stiff / op.m_eq))
    assert lin.zeta == pytest.approx((op.b - lin.k_qp * op.m_eq) / (2 * math.sqrt(stiff * op.m_eq)))


def test_transfer_functions_are_consistent():
    lin = linear_drive("dipper", POSTURE, -1.0)
    vnum, vden = lin.velocity_tf()
    assert vnum[0] / vden[-1] == pytest.approx(lin.gain)                # DC gain of eq. 4.26
    pnum, pden = lin.position_tf(gravity=False)
    np.testing.assert_allclose(pden, np.polymul(vden, [1.0, 0.0]), rtol=1e-12)
    assert pnum[0] == vnum[0]
    num_g, den_g = lin.position_tf(gravity=True)
    assert den_g[-1] == pytest.approx(-lin.op.k_g * lin.k_qp)           # constant term


def test_worst_case_sweep_matches_figure_6_1_and_eq_6_9(wc):
    om = wc.omega_n
    both = np.concatenate([om["negative"], om["positive"]])
    assert 30.0 <= both.min() and both.max() <= 70.0 + 1.0              # Figure 6.1 axis
    assert np.all(om["negative"] < om["positive"])                       # lower bulk modulus
    assert np.argmin(om["negative"]) == len(wc.strokes) - 1              # largest stroke
    op = wc.model.op
    assert op.x_p == pytest.approx(0.5) and op.x_v == pytest.approx(-1.0)
    assert op.v_a == pytest.approx(7.5e-3, rel=0.01)                    # eq. 6.9
    assert op.v_b == pytest.approx(1.7e-3, rel=0.02)
    assert op.beta_a == pytest.approx(7.62e8, rel=0.03)                 # lower chamber
    assert op.p_l < 0                                                    # eq. 6.9: -18 bar
    assert -25 * BAR < op.p_l < -5 * BAR


def test_damping_is_lowest_at_small_spool_openings(wc):
    z = wc.zeta
    neg, pos = z[wc.spool < 0], z[wc.spool > 0]
    assert np.all(np.diff(neg) < 0) and np.all(np.diff(pos) > 0)        # Figure 6.2 V shape
    assert wc.model.zeta == pytest.approx(z.min(), rel=0.05)
    assert 0.0 < z.min() < 0.2 and z.max() < 1.0


def test_tool_mass_adds_its_reflected_mass_and_weight():
    from components.mechanics import tool_jacobian

    m = 250.0
    free = linear_drive("dipper", POSTURE, -1.0)
    loaded = linear_drive("dipper", POSTURE, -1.0, tool_mass=m)
    jt = tool_jacobian(POSTURE)[:, 1]
    assert loaded.op.m_eq - free.op.m_eq == pytest.approx(m * float(jt @ jt), rel=1e-9)
    assert loaded.op.g_eq - free.op.g_eq == pytest.approx(m * 9.81 * jt[1], rel=1e-9)
    assert loaded.omega_n < free.omega_n


@pytest.mark.parametrize("x_v0, dx_v", [(-1.0, -0.5), (1.0, 0.5), (-20.0, -1.0), (-50.0, -1.0)])
def test_linear_step_matches_the_nonlinear_drive(x_v0, dx_v):
    sc = step_comparison("dipper", POSTURE, x_v0, dx_v, t_end=0.6)
    assert sc.velocity_error < 0.03, sc.summary()      # measured 0.7-1.5 %
    assert sc.position_error < 0.03, sc.summary()
    assert np.all(np.isfinite(sc.dv_nonlinear))


def test_linear_step_departs_for_a_large_step():
    """A step that doubles the flow is outside the small-signal range: the check can fail."""
    small = step_comparison("dipper", POSTURE, -1.0, -0.5, t_end=0.6)
    large = step_comparison("dipper", POSTURE, -1.0, -40.0, t_end=0.6)
    assert large.velocity_error > 3 * small.velocity_error


def test_other_drives_linearise():
    boom = linear_drive("boom", POSTURE, 30.0)       # 4WRKE with its 15 % dead band
    assert boom.k_q > 0 and boom.omega_n > 0
    bucket = linear_drive("bucket", POSTURE, -10.0)
    assert bucket.k_q > 0 and 0 < bucket.zeta < 1


@pytest.mark.parametrize("kwargs, words", [
    ({"x_v": 0.0}, ["x_v", "closed"]),
    ({"x_v": float("nan")}, ["x_v"]),
    ({"x_v": -1.0, "p_l": 250 * BAR}, ["p_l", "250.00 bar"]),
    ({"x_v": -1.0, "p_s": -1.0}, ["p_s"]),
    ({"x_v": -1.0, "beta": -5.0}, ["bulk modulus"]),
])
def test_bad_operating_points_are_named(kwargs, words):
    with pytest.raises(InputRangeError) as exc:
        operating_point("dipper", POSTURE, **kwargs)
    for w in words:
        assert w in str(exc.value)


def test_bad_drive_and_strokes_are_named():
    with pytest.raises(ParameterError, match="unknown drive 'stick'"):
        operating_point("stick", POSTURE, -1.0)
    with pytest.raises(InputRangeError, match="dipper stroke"):
        operating_point("dipper", (0.1, 0.9, 0.02, 0.3), -1.0)
    with pytest.raises(InputRangeError, match="dead band"):
        operating_point("boom", POSTURE, 10.0)
    with pytest.raises(InputRangeError, match="stroke_range"):
        worst_case("dipper", POSTURE, stroke_range=(0.5, 0.1))
    with pytest.raises(InputRangeError, match="spool sign"):
        step_comparison("dipper", POSTURE, -1.0, 2.0)


def test_linearise_rejects_a_point_without_pressure_drop():
    op = operating_point("dipper", POSTURE, -1.0)
    bad = type(op)(**{**op.as_dict(), "p_a": 0.0})
    with pytest.raises(InputRangeError, match="pressure drop"):
        linearise(bad)
