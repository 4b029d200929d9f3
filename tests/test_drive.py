"""Valve-cylinder drive: holding, leakage, volume balance, accuracy, robustness, bad input."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from components.drive import ValveCylinder
from components.errors import InputRangeError
from components.parameters.hydraulics import BAR, DRIVES
from components.parameters.names import CYLINDERS


@pytest.mark.parametrize("name", CYLINDERS)
def test_initial_pressures_hold_the_force(name):
    d = ValveCylinder(name)
    d.initialize(p_s=200 * BAR, x=0.2, force=-3.0e4)
    assert d.force == pytest.approx(-3.0e4, rel=1e-12)
    assert d.p_a + d.p_b == pytest.approx(200 * BAR)
    # at rest with the valve centred nothing moves: pressures stay exactly (no leakage drop
    # without a pressure difference beyond the leakage itself, checked below)
    with pytest.raises(InputRangeError, match=f"drive {name}: holding force"):
        d.initialize(p_s=10 * BAR, x=0.2, force=1e6)


def test_closed_valve_locked_piston_holds_pressure_except_leakage():
    d = ValveCylinder("dipper")
    d.initialize(p_s=200 * BAR, x=0.3, force=0.0)
    d.p_a, d.p_b = 150 * BAR, 50 * BAR
    d0 = ValveCylinder(DRIVES["dipper"].replace(
        cylinder=DRIVES["dipper"].cylinder.replace(c_leak=0.0)))
    d0.initialize(p_s=200 * BAR, x=0.3, force=0.0)
    d0.p_a, d0.p_b = 150 * BAR, 50 * BAR
    T = 10.0
    for _ in range(int(T / 1e-3)):
        d.step(0.0, 200 * BAR, 0.3, 0.0, 1e-3)
        d0.step(0.0, 200 * BAR, 0.3, 0.0, 1e-3)
    # without leakage the pressures do not move at all
    assert d0.p_a == pytest.approx(150 * BAR, rel=1e-12)
    assert d0.p_b == pytest.approx(50 * BAR, rel=1e-12)
    # with leakage Q = C_Le (P_A - P_B) flows from A to B (eqs. 2.40, 2.41): the difference
    # decays as exp(-C_Le (beta_A/V_A + beta_B/V_B) t), shared in proportion to beta/V
    c = DRIVES["dipper"].cylinder
    beta = d.bulk_modulus
    ka = beta(146 * BAR) / (c.v_a0 + c.area_a * 0.3)
    kb = beta(54 * BAR) / (c.v_b0 - c.area_b * 0.3)
    dp_end = 100 * BAR * math.exp(-c.c_leak * (ka + kb) * T)
    assert d.p_a - d.p_b == pytest.approx(dp_end, rel=0.01)
    assert 150 * BAR - d.p_a == pytest.approx(ka / (ka + kb) * (100 * BAR - dp_end), rel=0.02)


@pytest.mark.parametrize("name", CYLINDERS)
def test_volume_balance_closes_to_round_off(name):
    d = ValveCylinder(name)
    stroke = d.stroke
    x0 = 0.5 * stroke
    d.initialize(p_s=180 * BAR, x=x0, force=-1e4)
    c = DRIVES[name].cylinder
    h = 1e-3
    supply = tank = compressed = geometric = gross = 0.0
    rng = np.random.default_rng(1)
    x = x0
    u = 0.0
    for k in range(3000):
        if k % 150 == 0:
            u = rng.uniform(-100, 100)
        v = 0.1 * math.sin(2 * math.pi * 0.7 * k * h)
        d.step(u, 180 * BAR, x, v, h)
        supply += d.q_s * h
        tank += d.q_t * h
        compressed += d.compressed_volume_change
        geometric += (c.area_a - c.area_b) * v * h
        gross += abs(d.q_s) * h + abs(d.q_t) * h
        x += v * h
    assert gross > 1e-3  # the balance is not trivially zero
    assert supply - tank - geometric - compressed == pytest.approx(0.0, abs=1e-13 * gross * 100)


def _reference(drive, u_of_t, x_of_t, v_of_t, p_s, n, h=1e-3):
    """Tight Radau solution of the drive's continuous RHS with the same held inputs."""
    y = drive.state_vector()
    kd = int(round(drive.delay / h))
    out = []
    for k in range(n):
        x, v = x_of_t(k * h), v_of_t(k * h)
        ud = u_of_t((k - kd) * h) if k >= kd else 0.0
        sol = solve_ivp(lambda tau, yy, ud=ud, x=x, v=v: drive.derivatives(
                            yy, ud, p_s, x + v * tau, v), (0, h), y, method="Radau", rtol=1e-9,
                        atol=np.r_[np.full(drive.n_spool, 1e-7), 1e-2, 1e-2])
        y = sol.y[:, -1]
        out.append((y[-2], y[-1]))
    return np.array(out)


@pytest.mark.parametrize("name", ["dipper", "boom"])
def test_fixed_step_converges_to_continuous_model(name):
    n = 250

    def u_of_t(t):
        return 30 * math.sin(2 * math.pi * 1.5 * t) + (40 if (t % 0.2) < 0.1 else -40)

    def v_of_t(t):
        return 0.05 * math.sin(2 * math.pi * 2 * t)

    def x_of_t(t):
        return 0.3 + 0.05 / (4 * math.pi) * (1 - math.cos(4 * math.pi * t))

    errors = []
    ref = None
    for h_max in (0.5e-3, 0.25e-3):
        d = ValveCylinder(name, h_max=h_max)
        d.initialize(p_s=200 * BAR, x=0.3, force=-2e4)
        if ref is None:
            ref = _reference(d, u_of_t, x_of_t, v_of_t, 200 * BAR, n)
        got = []
        for k in range(n):
            d.step(u_of_t(k * 1e-3), 200 * BAR, x_of_t(k * 1e-3), v_of_t(k * 1e-3), 1e-3)
            got.append((d.p_a, d.p_b))
        errors.append(np.sqrt(np.mean((np.array(got) - ref) ** 2)))
    assert errors[1] < 2.0 * BAR  # default sub-step: within 2 bar RMS in harsh reversals
    assert errors[1] < 0.6 * errors[0]  # and it converges (first order)


def test_any_step_size_is_accepted():
    outs = []
    for h, n in ((1e-3, 100), (0.1e-3, 1000), (5e-3, 20)):
        d = ValveCylinder("dipper")
        d.initialize(p_s=200 * BAR, x=0.3, force=-2e4)
        for _ in range(n):
            d.step(20.0, 200 * BAR, 0.3, 0.0, h)
        outs.append(d.p_a)
    assert np.all(np.isfinite(outs))
    assert max(outs) - min(outs) < 2 * BAR


@pytest.mark.parametrize(
    "kwargs, what",
    [
        ({"u": float("nan")}, "command u"),
        ({"p_s": float("inf")}, "supply pressure p_s"),
        ({"p_s": -1e5}, "supply pressure p_s"),
        ({"x": 0.7}, "piston position x"),
        ({"x": -0.01}, "piston position x"),
        ({"v": float("nan")}, "piston velocity v"),
        ({"h": 0.0}, "step size h"),
        ({"h": -1e-3}, "step size h"),
    ],
)
def test_bad_inputs_raise_naming_drive_and_variable(kwargs, what):
    d = ValveCylinder("dipper")
    d.initialize(p_s=200 * BAR, x=0.3, force=-2e4)
    before = d.get_state()
    args = {"u": 10.0, "p_s": 200 * BAR, "x": 0.3, "v": 0.0, "h": 1e-3}
    args.update(kwargs)
    with pytest.raises(InputRangeError, match=f"drive dipper: {what}"):
        d.step(**args)
    assert d.get_state() == before


def test_state_roundtrip_reproduces_the_future():
    d = ValveCylinder("boom")
    d.initialize(p_s=200 * BAR, x=0.3, force=-5e4)
    for k in range(30):
        d.step(30.0 if k > 5 else 0.0, 200 * BAR, 0.3, 0.0, 1e-3)
    saved = d.get_state()
    first = []
    for _ in range(20):
        d.step(-20.0, 200 * BAR, 0.3, 0.01, 1e-3)
        first.append((d.p_a, d.p_b, d.x_v))
    d.set_state(saved)
    again = []
    for _ in range(20):
        d.step(-20.0, 200 * BAR, 0.3, 0.01, 1e-3)
        again.append((d.p_a, d.p_b, d.x_v))
    assert first == again


@st.composite
def schedules(draw):
    name = draw(st.sampled_from(CYLINDERS))
    n_seg = draw(st.integers(1, 12))
    commands = draw(st.lists(st.floats(-100, 100), min_size=n_seg, max_size=n_seg))
    pressures = draw(st.lists(st.floats(0.0, 300 * BAR), min_size=n_seg, max_size=n_seg))
    amplitude = draw(st.floats(0.0, 0.4))
    freq = draw(st.floats(0.05, 5.0))
    return name, commands, pressures, amplitude, freq


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(schedules())
def test_random_operation_keeps_pressures_finite_and_bounded(case):
    name, commands, pressures, amplitude, freq = case
    d = ValveCylinder(name)
    par = DRIVES[name]
    stroke = d.stroke
    mid = 0.5 * stroke
    amp = amplitude * stroke  # stays inside [0.1, 0.9] of the stroke
    d.initialize(p_s=pressures[0], x=mid, force=0.0)
    h = 1e-3
    n = 5000
    seg = n // len(commands) + 1
    w = 2 * math.pi * freq
    for k in range(n):
        i = k // seg
        t = k * h
        x = mid + amp * math.sin(w * t)
        v = amp * w * math.cos(w * t)
        d.step(commands[i], pressures[i], x, v, h)
        assert par.p_floor <= d.p_a <= par.p_ceiling
        assert par.p_floor <= d.p_b <= par.p_ceiling
        assert math.isfinite(d.q_s) and math.isfinite(d.force)
