"""Discrete controllers against hand-computed difference equations.

Expected values are worked out by hand from the thesis equations (comments show the
arithmetic) and written as numbers or explicit formulas, never by calling the code under test.
Positions are given a few hundredths of a count away from the sensor counts so the
quantisation (0.1 mm, nearest count) is unambiguous.
"""

import json
import math

import numpy as np
import pytest

from components.controllers import (
    LAWS,
    deadband_compensate,
    make_controller,
    quantise,
)
from components.errors import InputRangeError, ParameterError
from components.parameters.control import (
    DIPPER_AREA_RATIO,
    PParams,
    SmcParams,
    VffPiHpParams,
)

P_S = 200e5
ALPHA_DIPPER = 12160 / 16129  # 1 - 63^2/127^2 (Table A.1)


def step(ctrl, x_ref, v_ref, x, p_a=50e5, p_b=60e5):
    return ctrl.step(x_ref, v_ref, x, p_a, p_b, P_S)


def test_area_ratio_and_quantiser():
    assert DIPPER_AREA_RATIO == pytest.approx(ALPHA_DIPPER, rel=1e-15)
    assert quantise(0.123449, 1e-4) == pytest.approx(0.1234, abs=1e-15)
    assert quantise(0.12346, 1e-4) == pytest.approx(0.1235, abs=1e-15)
    assert quantise(-0.00004, 1e-4) == pytest.approx(0.0, abs=1e-15)
    assert quantise(-0.00006, 1e-4) == pytest.approx(-0.0001, abs=1e-15)
    assert quantise(0.1237, 1e-3) == pytest.approx(0.124, abs=1e-15)


def test_deadband_compensation_eq_b9():
    assert deadband_compensate(0.0, 15.0) == 0.0
    assert deadband_compensate(0.12, 15.0) == pytest.approx(15.12)
    assert deadband_compensate(-0.12, 15.0) == pytest.approx(-15.12)


def test_p_controller_with_quantisation_holding_and_deadband():
    ctrl = make_controller("p")
    # hold targets: quantised initial strokes 0.3000, 0.2001 (2000.6 counts), 0.4000 (3999.6)
    ctrl.reset([0.30004, 0.5, 0.20006, 0.39996])
    # dipper 0.48763 -> 0.4876; e = 0.0124 m; u = 600 * 0.0124 = 7.44 %
    u = step(ctrl, 0.5, 0.0, [0.30004, 0.48763, 0.20006, 0.39996])
    assert u == pytest.approx([0.0, 7.44, 0.0, 0.0], abs=1e-9)
    # boom 0.29981 -> 0.2998: 600 * 0.0002 = 0.12 -> +15 dead band = 15.12 %
    # dipper 0.52 -> e = -0.02 -> -12 %; extender 0.2003: 600 * (0.2001 - 0.2003) = -0.12 %
    # bucket 0.4002: -0.12 % (no dead-band compensation on the 4WREE valves)
    u = step(ctrl, 0.5, 0.0, [0.29981, 0.52, 0.2003, 0.40021])
    assert u == pytest.approx([15.12, -12.0, -0.12, -0.12], abs=1e-9)
    # saturation: dipper e = 0.2 -> 120 -> 100 %; boom e = -0.01 -> -6 - 15 = -21 %;
    # extender e = 0.2001 -> 120.06 -> 100; bucket e = -0.2 -> -100
    u = step(ctrl, 0.5, 0.0, [0.31, 0.3, 0.0, 0.6])
    assert u == pytest.approx([-21.0, 100.0, 100.0, -100.0], abs=1e-9)
    # boom e = 0.2 -> 120 + 15 -> 100
    assert step(ctrl, 0.5, 0.0, [0.1, 0.5, 0.2001, 0.4])[0] == pytest.approx(100.0)


def test_hold_targets_latched_at_first_step_or_given():
    ctrl = make_controller("p")  # no reset(x_init): the first sample is latched
    u = step(ctrl, 0.5, 0.0, [0.33333, 0.5, 0.44444, 0.11111])
    assert u == pytest.approx([0.0, 0.0, 0.0, 0.0], abs=1e-12)
    u = step(ctrl, 0.5, 0.0, [0.33343, 0.5, 0.44444, 0.11111])  # boom +1 count
    assert u == pytest.approx([-(0.06 + 15.0), 0.0, 0.0, 0.0], abs=1e-9)
    ctrl = make_controller("p", x_hold=[0.3, 0.0, 0.2, 0.4])
    ctrl.reset([0.25, 0.5, 0.25, 0.25])  # given x_hold wins
    u = step(ctrl, 0.5, 0.0, [0.3, 0.5, 0.19, 0.41])
    assert u == pytest.approx([0.0, 0.0, 6.0, -6.0], abs=1e-9)


def test_vff_pi_hp_difference_equations():
    ctrl = make_controller("vff-pi-hp")
    ctrl.reset([0.3, 0.4, 0.2, 0.4])
    hold = [0.3, None, 0.2, 0.4]
    T, tau, khp = 1e-3, 0.25, 8.12e-7

    def x(dipper):
        return [hold[0], dipper, hold[2], hold[3]]

    # n = 0: x_q = 0.4012, e0 = -0.0012, retracting v_ref = -0.1 -> u_ff = 323 * -0.1 = -32.3
    # u_pi0 = 3200 * (-0.0012 - 0) + T/2 * 16000 * (-0.0012 + 0) = -3.84 - 0.0096 = -3.8496
    # u_hp0 = 0 (filter primed with P_L(-1) = P_L(0))
    u = step(ctrl, 0.4, -0.1, x(0.40123), 50e5, 60e5)
    assert u[1] == pytest.approx(-32.3 - 3.8496, abs=1e-9)
    assert u[[0, 2, 3]] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    # n = 1: x_q = 0.3999, e1 = 0.39985 - 0.3999 = -0.00005
    # u_pi1 = -3.8496 + 3200 * (-0.00005 + 0.0012) + 8 * (-0.00005 - 0.0012)
    #       = -3.8496 + 3.68 - 0.01 = -0.1796
    # P_L rises by 2e5 Pa (P_A 50 -> 52 bar): u_hp1 = khp * 2e5 / (tau + T/2) = 0.1624 / 0.2505
    u_hp1 = khp * 2e5 / (tau + T / 2)
    u = step(ctrl, 0.39985, -0.1, x(0.39991), 52e5, 60e5)
    assert u_hp1 == pytest.approx(0.648303393, abs=1e-9)
    assert u[1] == pytest.approx(-32.3 - 0.1796 - u_hp1, abs=1e-9)
    # n = 2: x_q = 0.3997, e2 = 0; extending v_ref = 0.05 -> u_ff = 248 * 0.05 = 12.4
    # u_pi2 = -0.1796 + 3200 * (0 + 0.00005) + 8 * (0 - 0.00005) = -0.02
    # P_B falls by 1e5 Pa -> P_L rises by alpha * 1e5;
    # u_hp2 = (khp * alpha * 1e5 + (tau - T/2) * u_hp1) / (tau + T/2)
    u_hp2 = (khp * ALPHA_DIPPER * 1e5 + (tau - T / 2) * u_hp1) / (tau + T / 2)
    u = step(ctrl, 0.3997, 0.05, x(0.39968), 52e5, 59e5)
    assert u[1] == pytest.approx(12.4 - 0.02 - u_hp2, abs=1e-9)
    # n = 3: constant pressure: u_hp3 = (tau - T/2)/(tau + T/2) * u_hp2; v_ref = 0 -> no FF
    # e3 = 0.3997 - 0.3996 = 0.0001: u_pi3 = -0.02 + 0.32 + 8 * 0.0001 = 0.3008
    u_hp3 = (tau - T / 2) / (tau + T / 2) * u_hp2
    u = step(ctrl, 0.3997, 0.0, x(0.39962), 52e5, 59e5)
    assert u[1] == pytest.approx(0.3008 - u_hp3, abs=1e-9)
    st = ctrl.get_state()
    assert st["u_pi"] == pytest.approx(0.3008, abs=1e-12)
    assert st["e_prev"] == pytest.approx(0.0001, abs=1e-15)


def test_vff_pi_hp_anti_windup_clamps_to_saturation():
    ctrl = make_controller("vff-pi-hp")
    ctrl.reset([0.3, 0.3, 0.2, 0.4])
    x = [0.3, 0.3, 0.2, 0.4]
    # e = 0.2: u_pi = 3200 * 0.2 + 8 * 0.2 = 641.6, u_ff = 248 * 0.2 = 49.6 -> 691.2 -> 100 %;
    # the PI state is clamped to 100 - 49.6 = 50.4
    assert step(ctrl, 0.5, 0.2, x)[1] == pytest.approx(100.0)
    assert ctrl.get_state()["u_pi"] == pytest.approx(50.4, abs=1e-9)
    # same error: 50.4 + 0 + 8 * 0.4 = 53.6 -> again clamped to 50.4
    assert step(ctrl, 0.5, 0.2, x)[1] == pytest.approx(100.0)
    assert ctrl.get_state()["u_pi"] == pytest.approx(50.4, abs=1e-9)
    # error reverses to e = -0.01 (x_q = 0.51):
    # u_pi = 50.4 + 3200 * (-0.01 - 0.2) + 8 * (-0.01 + 0.2) = -620.08, u = 49.6 - 620.08
    # -> -100 %, u_pi clamped to -149.6
    assert step(ctrl, 0.5, 0.2, [0.3, 0.51, 0.2, 0.4])[1] == pytest.approx(-100.0)
    assert ctrl.get_state()["u_pi"] == pytest.approx(-149.6, abs=1e-9)
    # e = -0.01 again: u_pi = -149.6 + 0 + 8 * (-0.02) = -149.76 -> u = -100.16 -> -100
    assert step(ctrl, 0.5, 0.2, [0.3, 0.51, 0.2, 0.4])[1] == pytest.approx(-100.0)
    # e = 0: u_pi = -149.6 + 3200 * 0.01 + 8 * (-0.01) = -117.68 -> u = 49.6 - 117.68 = -68.08
    assert step(ctrl, 0.5, 0.2, [0.3, 0.5, 0.2, 0.4])[1] == pytest.approx(-68.08, abs=1e-9)


def test_vff_pi_hp_scenario_gains_chapter_8():
    p = VffPiHpParams.for_scenario("acceleration")
    assert (p.kp, p.ki) == pytest.approx((3840.0, 19200.0))
    assert VffPiHpParams.for_scenario("abrupt").kp == 3200.0
    with pytest.raises(ParameterError, match="unknown scenario"):
        VffPiHpParams.for_scenario("walk")


def _smc_positions(counts, base, offset=0.2e-5):
    """Strokes that quantise to base + c * 0.1 mm (offset 0.02 counts)."""
    return [base + c * 1e-4 + offset for c in counts]


def test_3smc_n8_filter_and_integrated_switching_law():
    # x_ref = 0.3 fixed, e_k = x_q - x_ref in counts of 0.1 mm:
    # block 1 (samples 1-8):   1 1 1 1 2 2 2 2 -> mean 1.5
    # block 2 (samples 9-16):  2 2 3 3 3 3 3 3 -> mean 2.75  -> s_v = sgn(2.75 - 1.5) = +1
    # block 3 (samples 17-24): 3 3 3 3 3 3 3 4 -> mean 3.125 -> s_v = +1,
    #                          s_a = sgn(3.125 - 2 * 2.75 + 1.5) = sgn(-0.875) = -1
    # block 4 (samples 25-32): 4 x 8          -> mean 4     -> s_v = +1,
    #                          s_a = sgn(4 - 6.25 + 2.75) = +1
    # Per sample du * T = -T alpha |e| (lam sgn e + s_v + s_a) = -0.002 c (0.5 + s_v + s_a) %.
    counts = [1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3, 3,
              3, 3, 3, 3, 3, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 4]
    s_v = [0] * 15 + [1] * 17
    s_a = [0] * 23 + [-1] * 8 + [1]
    expected, u = [], 0.0
    for c, sv, sa in zip(counts, s_v, s_a, strict=True):
        u += -1e-3 * 20000 * c * 1e-4 * (0.5 + sv + sa)
        expected.append(u)
    # spot values by hand: after 8 samples -0.012, sample 16 -0.040, 24 -0.107, 32 -0.155
    assert expected[7] == pytest.approx(-0.012)
    assert expected[15] == pytest.approx(-0.040)
    assert expected[23] == pytest.approx(-0.107)
    assert expected[31] == pytest.approx(-0.155)
    ctrl = make_controller("3smc")
    assert ctrl.params.n_filter == 8
    ctrl.reset([0.3, 0.3, 0.2, 0.4])
    got = [step(ctrl, 0.3, 0.0, [0.3, x, 0.2, 0.4])[1]
           for x in _smc_positions(counts, 0.3)]
    assert got == pytest.approx(expected, abs=1e-12)
    st = ctrl.get_state()
    assert (st["s_v"], st["s_a"], st["k"]) == (1.0, 1.0, 32)
    assert st["avg"] == pytest.approx([2.75e-4, 3.125e-4, 4e-4], abs=1e-15)


def test_3smc_moving_reference_exponent_and_n3():
    # n = 3, k = 0.5, x_ref(n) = 0.2 + 0.5e-4 n; counts of x_q above 0.2 m:
    counts = [2, 3, 3, 2, 1, 1, 0, -1, -1]
    # e (in 1e-4 m) = c - 0.5 n:   2, 2.5, 2, 0.5, -1, -1.5, -3, -4.5, -5
    # blocks: (2 + 2.5 + 2)/3 = 2.1667; (0.5 - 1 - 1.5)/3 = -0.6667; (-3 - 4.5 - 5)/3 = -4.1667
    # sample 6: s_v = sgn(-0.6667 - 2.1667) = -1; sample 9: s_v = -1,
    # s_a = sgn(-4.1667 + 1.3333 + 2.1667) = -1
    # du * T = -T alpha sqrt|e| (0.5 sgn e + s_v + s_a) = -20 sqrt|e| (...)
    e = [2e-4, 2.5e-4, 2e-4, 0.5e-4, -1e-4, -1.5e-4, -3e-4, -4.5e-4, -5e-4]
    factor = [0.5, 0.5, 0.5, 0.5, -0.5, -1.5, -1.5, -1.5, -2.5]
    incr = [-20 * math.sqrt(abs(ek)) * f for ek, f in zip(e, factor, strict=True)]
    assert incr[0] == pytest.approx(-0.141421356, abs=1e-9)
    assert incr[5] == pytest.approx(0.367423461, abs=1e-9)
    assert incr[8] == pytest.approx(1.118033989, abs=1e-9)
    expected = np.cumsum(incr)
    ctrl = make_controller("3smc", SmcParams(n_filter=3, k=0.5))
    ctrl.reset([0.3, 0.2, 0.2, 0.4])
    got = []
    for n, x in enumerate(_smc_positions(counts, 0.2)):
        got.append(step(ctrl, 0.2 + 0.5e-4 * n, 0.0, [0.3, x, 0.2, 0.4])[1])
    assert got == pytest.approx(list(expected), abs=1e-9)


def test_3smc_saturation_is_the_anti_windup():
    ctrl = make_controller("3smc")
    ctrl.reset([0.3, 0.5, 0.2, 0.4])
    # e = 0.5 - 0.3 = +0.2 m constant: signs of differences stay 0,
    # du * T = -20 * 0.2 * 0.5 = -2 % per sample -> -100 % after 50 samples, then held
    u = [step(ctrl, 0.3, 0.0, [0.3, 0.5, 0.2, 0.4])[1] for _ in range(60)]
    assert u[0] == pytest.approx(-2.0)
    assert u[48] == pytest.approx(-98.0)
    assert u[49:] == pytest.approx([-100.0] * 11)
    # error reverses to -0.01 m: -20 * 0.01 * (0.5 * -1) = +0.1 -> leaves the limit at once
    assert step(ctrl, 0.31, 0.0, [0.3, 0.3, 0.2, 0.4])[1] == pytest.approx(-99.9)


@pytest.mark.parametrize("law", LAWS)
def test_state_roundtrip_reproduces_outputs(law):
    ctrl = make_controller(law)
    ctrl.reset([0.3, 0.5, 0.2, 0.4])

    def inputs(k):
        t = k * 1e-3
        return (0.5 - 0.1 * t, -0.1, [0.3 + 1e-4 * math.sin(7 * t), 0.5 - 0.1 * t + 1e-3 *
                math.sin(40 * t), 0.2, 0.4], 50e5 + 1e5 * math.sin(30 * t), 60e5, P_S)

    for k in range(37):
        ctrl.step(*inputs(k))
    saved = ctrl.get_state()
    json.dumps(saved)  # plain data
    first = [ctrl.step(*inputs(k)) for k in range(37, 60)]
    ctrl.set_state(saved)
    again = [ctrl.step(*inputs(k)) for k in range(37, 60)]
    assert np.array_equal(np.array(first), np.array(again))
    other = make_controller(law)  # a second instance continues from a copied state
    other.set_state(json.loads(json.dumps(ctrl.get_state())))
    assert np.array_equal(other.step(*inputs(60)), ctrl.step(*inputs(60)))


def test_reset_clears_state():
    for law in LAWS:
        ctrl = make_controller(law)
        ctrl.reset([0.3, 0.5, 0.2, 0.4])
        fresh = ctrl.get_state()
        for _ in range(20):
            step(ctrl, 0.45, 0.1, [0.3, 0.5, 0.2, 0.4])
        ctrl.reset([0.3, 0.5, 0.2, 0.4])
        assert ctrl.get_state() == fresh


def test_errors_name_the_culprit():
    with pytest.raises(ParameterError, match="unknown control law"):
        make_controller("pid")
    with pytest.raises(ParameterError, match="needs SmcParams"):
        make_controller("3smc", PParams())
    assert make_controller("3SMC").law == "3smc"
    ctrl = make_controller("p")
    with pytest.raises(InputRangeError, match="x_ref"):
        step(ctrl, float("nan"), 0.0, [0.3, 0.5, 0.2, 0.4])
    with pytest.raises(InputRangeError, match="needs 4"):
        step(ctrl, 0.5, 0.0, [0.3, 0.5, 0.2])
    with pytest.raises(InputRangeError, match=r"x_meas\[extender\]"):
        step(ctrl, 0.5, 0.0, [0.3, 0.5, float("inf"), 0.4])
    with pytest.raises(InputRangeError, match="p_s"):
        ctrl.step(0.5, 0.0, [0.3, 0.5, 0.2, 0.4], 1e5, 1e5, float("nan"))
    with pytest.raises(ParameterError, match="n_filter"):
        SmcParams(n_filter=2.5)
    with pytest.raises(ParameterError, match="k"):
        SmcParams(k=1.5)
    with pytest.raises(ParameterError, match="set_state"):
        ctrl.set_state({"law": "p"})
    with pytest.raises(ParameterError, match="law"):
        ctrl.set_state(make_controller("3smc").get_state() | {"law": "3smc"})


def test_step_returns_fresh_array():
    ctrl = make_controller("p")
    ctrl.reset([0.3, 0.5, 0.2, 0.4])
    u1 = step(ctrl, 0.49, 0.0, [0.3, 0.5, 0.2, 0.4])
    u1[:] = 7.0
    u2 = step(ctrl, 0.49, 0.0, [0.3, 0.5, 0.2, 0.4])
    assert u2 == pytest.approx([0.0, -6.0, 0.0, 0.0])
