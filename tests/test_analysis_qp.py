"""Steady-state QP analysis (section 5.3, eqs. 5.8-5.13, Figure 5.4) and its plot."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from components.analysis.qp import (
    QPConstants,
    chamber_pressures,
    check_path,
    load_pressure_range,
    qp_constants,
    qp_path,
    valve_limits,
)
from components.errors import InputRangeError, ParameterError
from components.parameters.hydraulics import PowerUnitParams, drive_params
from components.parameters.names import CYLINDERS
from components.valve import OrificeModel, opening

P_S = 200e5
DIPPER = drive_params("dipper")
ALPHA = DIPPER.cylinder.area_ratio
AREA_A = DIPPER.cylinder.area_a
K_A = DIPPER.valve.k_a
SIGMA = DIPPER.valve.sigma


def _orifice_steady_state(name, pl_norm, x_v, p_s=P_S):
    """Steady state straight from the orifice law (no section 4.1 algebra).

    Finds ``P_A`` with ``P_B = (P_A - P_L)/alpha`` such that ``Q_B = -alpha Q_A``; returns
    ``(P_A, P_B, Q_p)`` with ``Q_p`` of eq. 5.9.
    """
    dp = drive_params(name)
    orf = OrificeModel(dp.valve)
    alpha = dp.cylinder.area_ratio
    o = opening(x_v, dp.valve.dead_band)
    p_l = pl_norm * p_s

    def residual(p_a):
        q_a, q_b = orf.flows(o, p_s, p_a, (p_a - p_l) / alpha)
        return q_b + alpha * q_a

    # meter-in chamber within [0, P_s], meter-out chamber >= 0 (it may exceed P_s)
    hi = p_s if x_v >= 0 else p_l + alpha * p_s
    p_a = brentq(residual, max(0.0, p_l), hi, xtol=1e-7, rtol=1e-14)
    p_b = (p_a - p_l) / alpha
    q_a, q_b = orf.flows(o, p_s, p_a, p_b)
    return p_a, p_b, (q_a if x_v >= 0 else -q_b)


# --------------------------------------------------------------------------- envelope
def test_dipper_flow_at_zero_load_matches_figure_5_4():
    env = valve_limits("dipper")
    d = ALPHA**3 + SIGMA**2
    q_pos = K_A * 100 * SIGMA * math.sqrt(P_S / d)
    q_neg = -SIGMA * K_A * 100 * ALPHA * math.sqrt(ALPHA * P_S / d)
    assert float(env.valve_flow(0.0, True)) == pytest.approx(q_pos, rel=1e-12)
    assert float(env.valve_flow(0.0, False)) == pytest.approx(q_neg, rel=1e-12)
    assert q_pos == pytest.approx(6.40e-3, abs=0.01e-3)
    assert q_neg == pytest.approx(-4.19e-3, abs=0.01e-3)
    # Figure 5.4 axes: Q_p -6e-3..8e-3 m^3/s; both stall ends inside P_L/P_s -1.5..1
    assert -6e-3 < q_neg < 0 < q_pos < 8e-3
    assert env.pl_pos[-1] == 1.0 and -1.5 < env.pl_neg[0] < 0
    assert env.q_max == pytest.approx(2.42e-3, rel=2e-3)          # eq. 2.48
    assert env.p_s == PowerUnitParams().p_cmd


def test_ranges_are_eqs_5_12_and_5_13():
    env = valve_limits("dipper")
    assert env.pl_pos[0] == pytest.approx(-ALPHA**3 / SIGMA**2)
    assert env.pl_neg[[0, -1]] == pytest.approx([-ALPHA, SIGMA**2 / ALPHA**2])
    assert ALPHA == pytest.approx(0.754, abs=1e-3)
    assert env.pl_pos[0] == pytest.approx(-1.714, abs=1e-3)


@pytest.mark.parametrize("positive", [True, False])
def test_chamber_pressures_span_zero_to_supply_and_define_load_pressure(positive):
    lo, hi = load_pressure_range(ALPHA, SIGMA, positive)
    pl = np.linspace(lo, hi, 101)
    pa, pb = chamber_pressures(pl, ALPHA, SIGMA, positive)
    np.testing.assert_allclose(pa - ALPHA * pb, pl, atol=1e-14)      # eq. 4.6
    meter_in, meter_out = (pa, pb) if positive else (pb, pa)
    assert meter_in.min() >= -1e-15 and meter_in.max() <= 1 + 1e-15
    assert meter_out.min() >= -1e-15
    # the meter-out chamber may exceed P_s: P_B = alpha^2/sigma^2 P_s at P_A = 0 (x_v > 0)
    if positive:
        assert pb[0] == pytest.approx(ALPHA**2 / SIGMA**2)
    if positive:   # eq. 5.12: P_A = 0 at the lower end, P_A = P_s (stall) at the upper
        assert (pa[0], pa[-1]) == pytest.approx((0.0, 1.0), abs=1e-14)
    else:          # eq. 5.13: P_B = P_s (stall) at the lower end, P_B = 0 at the upper
        assert (pb[0], pb[-1]) == pytest.approx((1.0, 0.0), abs=1e-14)


def test_zero_flow_at_stall_and_outside_the_range():
    env = valve_limits("dipper")
    assert env.q_pos[-1] == 0.0 and env.q_neg[0] == 0.0
    assert env.q_pos[0] > 0 and env.q_neg[-1] < 0
    lo_p, hi_p = env.pressure_range(True)
    lo_n, hi_n = env.pressure_range(False)
    outside = env.valve_flow([lo_p - 0.01, hi_p + 0.01], True)
    assert np.all(outside == 0.0)
    assert np.all(env.valve_flow([lo_n - 0.01, hi_n + 0.01], False) == 0.0)
    assert np.all(np.diff(env.q_pos) < 0) and np.all(np.diff(env.q_neg) < 0)


@pytest.mark.parametrize("name", CYLINDERS)
@pytest.mark.parametrize("positive", [True, False])
def test_envelope_agrees_with_orifice_steady_state(name, positive):
    """Eqs. 4.8/4.9, 4.13/4.14 and the effective sigma against a direct orifice solve."""
    env = valve_limits(name)
    k = env.constants
    lo, hi = load_pressure_range(k.alpha, k.sigma, positive)
    x_v = 100.0 if positive else -100.0
    for pl in np.linspace(lo, hi, 9)[1:-1]:
        pa_n, pb_n = chamber_pressures(pl, k.alpha, k.sigma, positive)
        p_a, p_b, q = _orifice_steady_state(name, pl, x_v)
        assert p_a / P_S == pytest.approx(float(pa_n), abs=2e-5)
        assert p_b / P_S == pytest.approx(float(pb_n), abs=2e-5)
        assert float(env.valve_flow(pl, positive)) == pytest.approx(q, rel=1e-4)


def test_effective_coefficients_include_the_table_gains():
    boom = drive_params("boom")   # 4WRKE: gain_a 0.9, gain_b 1.0, dead band 15 %
    k = qp_constants("boom")
    assert k.k_a == pytest.approx(boom.valve.k_a * 0.9)
    assert k.sigma == pytest.approx(0.5 / 0.9)
    assert valve_limits("boom").opening == pytest.approx(85.0)
    assert qp_constants(boom) == k


def test_flows_scale_linearly_with_opening():
    full, half = valve_limits("dipper", x_v=100.0), valve_limits("dipper", x_v=-50.0)
    assert half.x_v == 50.0
    np.testing.assert_allclose(half.q_pos, 0.5 * full.q_pos, rtol=1e-14, atol=0)
    np.testing.assert_allclose(half.q_neg, 0.5 * full.q_neg, rtol=1e-14, atol=0)
    # with the 15 % dead band of the boom valve the flow scales with |x_v| - 15
    b_full, b_half = valve_limits("boom", x_v=100.0), valve_limits("boom", x_v=57.5)
    np.testing.assert_allclose(b_half.q_pos, 0.5 * b_full.q_pos, rtol=1e-14, atol=0)
    # and with the square root of the supply pressure
    low = valve_limits("dipper", p_s=0.25 * P_S)
    np.testing.assert_allclose(low.q_pos, 0.5 * full.q_pos, rtol=1e-14, atol=0)


@pytest.mark.parametrize("name", CYLINDERS)
def test_max_power_against_brute_force(name):
    env = valve_limits(name)
    dense = valve_limits(name, n=400001)
    for positive, pl_w, w in ((True, env.pl_max_power_pos, env.max_power_pos),
                              (False, env.pl_max_power_neg, env.max_power_neg)):
        pl = dense.pl_pos if positive else dense.pl_neg
        power = dense.power(positive)
        i = int(np.argmax(power))
        assert pl_w == pytest.approx(pl[i], abs=2e-4)
        assert w == pytest.approx(power[i], rel=1e-7)
    assert env.pl_max_power_pos == pytest.approx(2 / 3)
    assert env.pl_max_power_neg == pytest.approx(-2 * env.constants.alpha / 3)


def test_dipper_max_power_values():
    env = valve_limits("dipper")
    d = ALPHA**3 + SIGMA**2
    w_pos = 2 / 3 * P_S * K_A * 100 * SIGMA * math.sqrt(P_S / (3 * d))
    w_neg = 2 / 3 * ALPHA * P_S * SIGMA * K_A * 100 * math.sqrt(ALPHA * P_S / (3 * d))
    assert env.max_power_pos == pytest.approx(w_pos, rel=1e-12)
    assert env.max_power_neg == pytest.approx(w_neg, rel=1e-12)
    assert env.max_power_pos == pytest.approx(49.25e3, rel=1e-3)
    assert env.max_power_neg == pytest.approx(32.24e3, rel=1e-3)


@pytest.mark.parametrize("name", CYLINDERS)
def test_envelope_is_finite(name):
    for x_v in (100.0, 10.0):
        env = valve_limits(name, x_v=x_v)
        for arr in (env.pl_pos, env.q_pos, env.pl_neg, env.q_neg, env.power(True),
                    env.power(False)):
            assert np.all(np.isfinite(arr))
        assert np.all(env.q_pos >= 0) and np.all(env.q_neg <= 0)


@pytest.mark.parametrize("kwargs, word", [
    ({"p_s": -1.0}, "p_s"), ({"p_s": math.nan}, "p_s"), ({"x_v": 0.0}, "x_v"),
    ({"x_v": 150.0}, "x_v"), ({"n": 1}, "n ="), ({"n": 2.5}, "n ="),
])
def test_valve_limits_bad_input(kwargs, word):
    with pytest.raises(InputRangeError, match=word):
        valve_limits("dipper", **kwargs)


def test_unknown_drive():
    with pytest.raises(ParameterError, match="stick"):
        valve_limits("stick")
    with pytest.raises(ParameterError, match="drive"):
        qp_constants(3)


# --------------------------------------------------------------------------- path
def _samples(rows):
    """(pl_norm, q_p, x_v, p_s) rows -> arrays p_a, p_b, p_s, v, x_v of the dipper."""
    p_a, p_b, p_s, v, x_v = [], [], [], [], []
    for pl, q, xv, ps in rows:
        pb = 0.3 * ps
        p_b.append(pb)
        p_a.append(pl * ps + ALPHA * pb)
        v.append(q / AREA_A if xv >= 0 else q / (ALPHA * AREA_A))
        p_s.append(ps)
        x_v.append(xv)
    return p_a, p_b, p_s, v, x_v


def _valve(pl, ps=P_S):
    return K_A * 100 * SIGMA * math.sqrt(ps * (1 - pl) / (ALPHA**3 + SIGMA**2))


def test_qp_path_load_pressure_and_flow():
    p_a = np.array([100e5, 50e5, 20e5])
    p_b = np.array([20e5, 80e5, 20e5])
    p_s = np.array([200e5, 190e5, 200e5])
    v = np.array([0.1, -0.1, -0.05])
    x_v = np.array([40.0, -40.0, 0.0])
    path = qp_path(p_a, p_b, p_s, v, x_v)
    np.testing.assert_allclose(path.p_l, (p_a - ALPHA * p_b) / p_s)
    np.testing.assert_allclose(path.q_p, [AREA_A * 0.1, -ALPHA * AREA_A * 0.1,
                                          -AREA_A * 0.05])                     # eq. 5.9
    assert path.positive.tolist() == [True, False, True]
    assert path.counter_flow.tolist() == [False, False, True]


def test_path_classification_on_synthetic_points():
    q_max = PowerUnitParams().q_max
    rows = [
        (0.5, 0.5 * q_max, 100.0, P_S),              # A inside (pump-limited region)
        (0.95, 1.1 * _valve(0.95), 100.0, P_S),      # B outside the valve curve
        (0.0, 1.05 * q_max, 100.0, P_S),             # C above the pump limit
        (-0.3, -0.9 * q_max, -100.0, P_S),           # D inside, retracting
        (-0.8, -ALPHA * AREA_A * 0.01, -100.0, P_S),  # E moving beyond the stall pressure
        (0.2, -0.05 * AREA_A, 50.0, P_S),            # F counter-flow (x_v > 0, v < 0)
        (0.2, 0.0, -100.0, P_S),                     # G standing
        (0.8, 1e-4, 100.0, P_S),                     # H inside, beyond the 2/3 guideline
        (0.95, 1.05 * _valve(0.95, 150e5), 100.0, 150e5),  # I outside at its own 150 bar
    ]
    path = qp_path(*_samples(rows))
    env = valve_limits("dipper")
    res = path.check(env)
    assert res.inside.tolist() == [True, False, False, True, False, False, True, True, False]
    assert res.counter_flow.tolist() == [False] * 5 + [True] + [False] * 3
    assert res.n_samples == 9
    assert res.fraction_inside == pytest.approx(4 / 8)
    assert res.fraction_counter_flow == pytest.approx(1 / 9)
    assert res.fraction_beyond_guideline == pytest.approx(4 / 8)   # B, E, H, I
    assert res.worst_excess == pytest.approx(0.1 * _valve(0.95), rel=1e-9)
    np.testing.assert_allclose(res.excess[[2, 4, 8]],
                               [0.05 * q_max, ALPHA * AREA_A * 0.01,
                                0.05 * _valve(0.95, 150e5)], rtol=1e-9)
    # I would be inside if judged at the nominal supply pressure
    assert 1.05 * _valve(0.95, 150e5) < _valve(0.95)
    tol = check_path(path, env, q_tol=1e-4)
    assert tol.inside.tolist() == [True, False, False, True, True, False, True, True, True]


def test_path_all_inside_and_all_counter_flow():
    env = valve_limits("dipper")
    inside = qp_path(*_samples([(0.1, 1e-3, 100.0, P_S), (-0.1, -1e-3, -100.0, P_S)]))
    res = inside.check(env)
    assert res.fraction_inside == 1.0 and res.worst_excess == 0.0
    counter = qp_path(*_samples([(0.1, -1e-3, 100.0, P_S)]))
    res = counter.check(env)
    assert res.fraction_inside == 1.0 and res.fraction_counter_flow == 1.0
    assert not res.inside.any()


@pytest.mark.parametrize("change, word", [
    ({"p_b": [1.0, math.nan]}, r"p_b\[1\]"), ({"p_s": [200e5, 0.0]}, r"p_s\[1\]"),
    ({"v": [0.0]}, "differ"), ({"x_v": [[0.0, 1.0]]}, "x_v"), ({"p_a": []}, "p_a"),
])
def test_qp_path_bad_input(change, word):
    args = {"p_a": [1e6, 1e6], "p_b": [1e6, 1e6], "p_s": [200e5, 200e5], "v": [0.0, 0.0],
            "x_v": [0.0, 0.0]}
    args.update(change)
    with pytest.raises(InputRangeError, match=word):
        qp_path(**args)


def test_check_path_bad_input():
    path = qp_path(*_samples([(0.1, 1e-3, 100.0, P_S)]))
    with pytest.raises(ParameterError, match="boom"):
        path.check(valve_limits("boom"))
    with pytest.raises(InputRangeError, match="q_tol"):
        path.check(valve_limits("dipper"), q_tol=-1.0)
    assert isinstance(path.constants, QPConstants)


# --------------------------------------------------------------------------- cosim layer
def _run_result(n=50):
    from cosim.core.results import RunResult

    res = RunResult.empty("acceleration", "p", "test", n)
    t = np.arange(n) * 1e-3
    for k in range(n):
        res.put(k, t=t[k], x_ref=0.3, v_ref=0.0, a_ref=0.0, x=[0.1, 0.3, 0.02, 0.3],
                v=[0.0, 0.1 * math.sin(20 * t[k]), 0.0, 0.0], u=[0.0, 10.0, 0.0, 0.0],
                p_a=80e5 + 1e5 * k, p_b=40e5, p_s=199e5, x_v=30.0 * math.cos(20 * t[k]),
                f_dipper=0.0, q_supply=0.0, swash=0.5, tool=[3.0, 0.0], f_tool=[0.0, 0.0])
    res.finish(wall_time=0.0)
    return res


def test_qp_path_from_result_and_csv(tmp_path):
    from cosim.apps.analysis.qp import qp_path_from_result
    from cosim.core.results import RunResult

    res = _run_result()
    d = res.data
    direct = qp_path(d["p_a"], d["p_b"], d["p_s"], d["v"][:, 1], d["x_v"])
    path = qp_path_from_result(res)
    np.testing.assert_allclose(path.p_l, direct.p_l)
    np.testing.assert_allclose(path.q_p, direct.q_p)
    back = RunResult.read_csv(res.write_csv(tmp_path / "run.csv"))
    again = qp_path_from_result(back)
    np.testing.assert_allclose(again.p_l, direct.p_l, rtol=1e-9)
    np.testing.assert_allclose(again.q_p, direct.q_p, rtol=1e-9, atol=1e-15)
    with pytest.raises(ParameterError, match="boom"):
        qp_path_from_result(res, drive="boom")


def test_plot_qp_writes_png(tmp_path):
    from cosim.apps.analysis.qp import plot_qp, qp_path_from_result

    env = valve_limits("dipper")
    out = plot_qp(env, qp_path_from_result(_run_result()), out_png=tmp_path / "a" / "qp.png",
                  title="test")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000
    out2 = plot_qp(valve_limits("bucket"), out_png=tmp_path / "qp_bucket.png")
    assert out2.stat().st_size > 10_000
