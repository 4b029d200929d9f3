"""Arm.step / arm_rhs: energy, static holding, friction at rest, end stops, accuracy, rollback."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from components.errors import InputRangeError
from components.mechanics import (
    Arm,
    arm_model,
    arm_rhs,
    gravity_cylinder_forces,
    mass_matrix_cylinder,
    tool_jacobian,
)
from components.parameters.mechanics import ArmParams, IntegrationParams

P = ArmParams()
FREE = P.without_friction()
FREE_NO_G = FREE.replace(mass=FREE.mass.replace(g=0.0))
STOPS = np.array(P.stop_upper)


def _run_energy(params, x0, v0, steps, f=(0.0, 0.0, 0.0, 0.0)):
    arm = Arm(params, x0=x0, v0=v0)
    f = np.asarray(f, dtype=float)

    def total():
        k, u = arm.energy()
        return k + u - f @ arm.x, k

    e0, k0 = total()
    dev, kmax = 0.0, k0
    xmin, xmax = arm.x, arm.x
    for _ in range(steps):
        arm.step(f)
        e, k = total()
        dev = max(dev, abs(e - e0))
        kmax = max(kmax, k)
        xmin, xmax = np.minimum(xmin, arm.x), np.maximum(xmax, arm.x)
    return dev, kmax, xmin, xmax


@pytest.mark.parametrize("x0,v0", [
    ((0.3, 0.5, 0.2, 0.3), (0.02, -0.02, 0.03, 0.04)),
    ((0.1, 0.2, 0.5, 0.6), (0.01, 0.015, -0.02, -0.02)),
    ((0.6, 0.3, 0.8, 0.1), (-0.02, 0.01, -0.02, 0.03)),
    ((0.45, 0.05, 0.1, 0.45), (0.015, 0.02, 0.03, -0.03)),
])
def test_energy_conserved_free_swinging_10s(x0, v0):
    """No friction, no actuation, no gravity: 10 s of free motion conserve kinetic energy.

    With gravity and no actuation the arm falls onto an end stop within a second from every
    posture (its hanging equilibrium is outside the stroke range), so the 10 s runs are
    weightless; gravity is covered by the next test and by G = dP/dx.
    """
    dev, kmax, xmin, xmax = _run_energy(FREE_NO_G, x0, v0, 10_000)
    assert np.all(xmin > 0.002) and np.all(xmax < STOPS - 0.002)   # stops never reached
    assert dev / kmax < 1e-6


def _fall(x0, max_substep):
    arm = Arm(FREE.replace(integration=IntegrationParams(max_substep=max_substep)), x0=x0)
    e0 = sum(arm.energy())
    dev, kmax, n = 0.0, 0.0, 0
    while n < 10_000:
        before = arm.get_state()
        arm.step((0.0, 0.0, 0.0, 0.0))
        if np.any(arm.x < 0.003) or np.any(arm.x > STOPS - 0.003):
            arm.set_state(before)
            break
        k, u = arm.energy()
        dev, kmax, n = max(dev, abs(k + u - e0)), max(kmax, k), n + 1
    return dev / kmax, n, kmax


@pytest.mark.parametrize("x0", [(0.3, 0.5, 0.2, 0.3), (0.2, 0.25, 0.5, 0.5),
                                (0.5, 0.3, 0.6, 0.4)])
def test_energy_conserved_falling_under_gravity(x0):
    """Gravity on, friction and actuation off, until just before the first end stop.

    The free fall reaches ~1 m/s in a few hundred ms, far beyond the rig's speeds; ROS2 is not
    symplectic and its drift there is O(h^2): < 1e-4 of the kinetic energy at 1 ms, < 1e-6 at
    0.1 ms (shows that the model itself, including G, is conservative).
    """
    rel, n, kmax = _fall(x0, 1e-3)
    assert n > 100 and kmax > 100.0             # it really swung (n ms, J)
    assert rel < 1e-4
    rel_fine, _, _ = _fall(x0, 1e-4)
    assert rel_fine < 1e-6
    assert rel_fine < rel / 30.0                # second-order convergence


@pytest.mark.parametrize("params", [P, FREE])
@pytest.mark.parametrize("x0", [(0.05, 0.05, 0.05, 0.05), (0.3, 0.5, 0.2, 0.3),
                                (0.7, 0.55, 1.0, 0.8)])
def test_static_holding_with_gravity_forces(params, x0):
    arm = Arm(params, x0=x0)
    f = gravity_cylinder_forces(x0, params)
    for _ in range(1000):
        arm.step(f)
    assert np.abs(arm.x - np.array(x0)).max() < 1e-9
    assert np.abs(arm.v).max() < 1e-9


def test_without_holding_force_the_arm_moves():
    """Counter-check that the holding test can fail: 1 % less boom force lets the arm move."""
    x0 = (0.3, 0.5, 0.2, 0.3)
    f = gravity_cylinder_forces(x0, FREE) * np.array([0.99, 1, 1, 1])
    arm = Arm(FREE, x0=x0)
    for _ in range(100):
        arm.step(f)
    assert abs(arm.x[0] - 0.3) > 1e-4


def test_friction_at_rest_stable_with_1ms_step():
    """A force below break-away (F_s + F_c) leaves the arm creeping, smoothly, not chattering."""
    x0 = (0.3, 0.3, 0.3, 0.3)
    f = gravity_cylinder_forces(x0) + np.array([5000.0, -5000.0, 3000.0, -2000.0])
    arm = Arm(P, x0=x0)
    vs = []
    for _ in range(2000):
        arm.step(f)
        vs.append(arm.v)
    vs = np.array(vs)
    assert np.all(np.isfinite(vs))
    tail = vs[1000:]
    assert np.abs(tail).max() < 5e-3                     # creeping only (m/s)
    assert np.all(np.sign(tail) == np.sign(tail[0]))      # no chatter at the 1 ms step
    assert np.abs(np.diff(tail, axis=0)).max() < 1e-6


def test_friction_opposes_motion():
    am = arm_model(P)
    x = (0.3, 0.3, 0.3, 0.3)
    f = tuple(gravity_cylinder_forces(x))
    for s in (0.05, -0.05):
        _, a_fric = arm_rhs(x, (s,) * 4, f, (0.0, 0.0), am)
        _, a_free = arm_rhs(x, (s,) * 4, f, (0.0, 0.0), arm_model(FREE))
        M = mass_matrix_cylinder(x)
        df = M @ (a_fric - a_free)                         # friction force in cylinder space
        assert np.all(np.sign(df) == -np.sign(s))


@pytest.mark.parametrize("i", range(4))
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_end_stops_hold_and_release(i, sign):
    """A drive-like push (1e5 N at rest, falling to zero at 0.3 m/s) takes one cylinder onto a
    stop while the others are held by a PD law around their start.

    It stays in range and finite, rests on the stop with a penetration of about F/k, and
    leaves it again when the push reverses (the stop never pulls).
    """
    x0 = np.array([0.4, 0.3, 0.5, 0.4])
    arm = Arm(P, x0=x0)

    def force(x, v, direction):
        acc = 100.0 * (x0 - x) - 20.0 * v
        acc[i] = 0.0
        f = gravity_cylinder_forces(x) + mass_matrix_cylinder(x) @ acc
        push = 1e5 * min(max(1.0 - direction * v[i] / 0.3, 0.0), 2.0)
        f[i] = gravity_cylinder_forces(x)[i] + direction * push
        return f

    for _ in range(3000):
        arm.step(force(arm.x, arm.v, sign))
        assert np.all(np.isfinite(arm.get_state()))
    lo, hi = P.valid_range[i]
    stop = STOPS[i] if sign > 0 else 0.0
    assert lo <= arm.x[i] <= hi
    assert 0.0005 < abs(arm.x[i] - stop) < 0.0015        # penetration F/k = 1 mm
    assert abs(arm.v[i]) < 1e-4
    for _ in range(300):
        arm.step(force(arm.x, arm.v, -sign))
    assert abs(arm.x[i] - stop) > 0.003


def test_end_stop_impact_bounded_penetration():
    """The extender (the lightest cylinder, 362 kg) hits its stop at 0.3 m/s."""
    x0 = (0.3, 0.3, 1.06, 0.3)
    arm = Arm(P.without_friction(), x0=x0, v0=(0.0, 0.0, 0.3, 0.0))
    f = gravity_cylinder_forces(x0)
    xmax = 0.0
    for _ in range(100):
        arm.step(f)
        xmax = max(xmax, arm.x[2])
    assert 0.00005 < xmax - STOPS[2] < 0.002    # v sqrt(m/k) = 0.57 mm if undamped
    assert arm.v[2] < 0.0                               # it bounced back


def _quintic(t, t0, t1, a, b):
    s = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    T = t1 - t0
    return (a + (b - a) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5),
            (b - a) * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T,
            (b - a) * (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2)


def _dipper_run(max_substep, T=12.0):
    """Dipper 0.5 -> 0.05 -> 0.5 m (Chapter 5 shape) under a computed-force law, ZOH 1 ms."""
    p = P.replace(integration=IntegrationParams(max_substep=max_substep))
    x0 = np.array([0.3, 0.5, 0.2, 0.3])
    arm = Arm(p, x0=x0)
    out = []
    for n in range(int(round(T * 1000))):
        t = n * 1e-3
        r, dr, ddr = _quintic(t, 1.0, 5.5, 0.5, 0.05) if t < 6 else _quintic(t, 7, 11.5, 0.05, 0.5)
        xr, vr, ar = x0.copy(), np.zeros(4), np.zeros(4)
        xr[1], vr[1], ar[1] = r, dr, ddr
        x, v = arm.x, arm.v
        f = gravity_cylinder_forces(x, p) + mass_matrix_cylinder(x, p) @ (
            ar + 400.0 * (xr - x) + 40.0 * (vr - v))
        arm.step(f)
        out.append(arm.x)
    return np.array(out)


@pytest.mark.slow
def test_halving_internal_step_changes_positions_less_than_1um():
    a = _dipper_run(1e-3)
    b = _dipper_run(0.5e-3)
    assert np.ptp(a[:, 1]) > 0.4                          # the dipper did travel
    assert np.abs(a - b).max() < 1e-6


@pytest.mark.parametrize("df,tol_1ms", [((3e3, -2e3, 1e3, 5e2), 1e-7),
                                         ((3e4, -2.5e4, 4e3, 3e3), 2e-4)])
def test_arm_step_matches_scipy_on_arm_rhs(df, tol_1ms):
    """The monolithic reference (scipy Radau on arm_rhs) and Arm.step integrate the same physics.

    From rest, a force step beyond break-away; the large one accelerates boom and dipper to
    0.35 m/s in 0.3 s. Arm.step converges to the scipy solution at second order.
    """
    x0 = np.array([0.3, 0.5, 0.2, 0.3])
    f = gravity_cylinder_forces(x0) + np.array(df)
    ft = (200.0, -500.0)
    am = arm_model(P)

    def rhs(_t, y):
        xd, vd = arm_rhs(y[:4], y[4:], f, ft, am)
        return np.concatenate([xd, vd])

    sol = solve_ivp(rhs, (0.0, 0.3), np.concatenate([x0, np.zeros(4)]), method="Radau",
                    rtol=1e-10, atol=1e-12)
    errs = []
    for dt in (1e-3, 2.5e-4):
        arm = Arm(P.replace(integration=IntegrationParams(max_substep=dt)), x0=x0)
        for _ in range(300):
            arm.step(f, ft)
        errs.append(np.abs(arm.x - sol.y[:4, -1]).max())
    assert np.abs(sol.y[:4, -1] - x0).max() > 5e-5        # it moved
    assert errs[0] < tol_1ms
    assert errs[1] < errs[0] / 8.0


def test_tool_force_enters_by_virtual_work():
    x = (0.3, 0.4, 0.5, 0.4)
    ft = np.array([300.0, -800.0])
    am = arm_model(FREE)
    f0 = gravity_cylinder_forces(x, FREE)
    _, a = arm_rhs(x, np.zeros(4), f0, tuple(ft), am)
    gen = mass_matrix_cylinder(x, FREE) @ a
    assert gen == pytest.approx(tool_jacobian(x, FREE).T @ ft, rel=1e-8, abs=1e-6)


def test_state_rollback_reproduces_steps():
    arm = Arm(P)
    f = gravity_cylinder_forces(arm.x) + 1e4
    for _ in range(10):
        arm.step(f)
    s = arm.get_state()
    assert isinstance(s, tuple) and len(s) == 8
    for _ in range(5):
        arm.step(f)
    after = arm.get_state()
    arm.set_state(s)
    for _ in range(5):
        arm.step(f)
    assert arm.get_state() == after


def test_substeps_of_a_long_communication_step():
    a, b = Arm(P), Arm(P)
    f = gravity_cylinder_forces(a.x) + 2e4
    a.step(f, h=4e-3)
    for _ in range(4):
        b.step(f)
    assert a.get_state() == pytest.approx(b.get_state(), abs=1e-15)


def test_outputs():
    arm = Arm(P, x0=(0.3, 0.5, 0.2, 0.3), v0=(0.0, 0.1, 0.0, 0.0))
    q = arm.q
    assert q.shape == (4,) and q[2] == pytest.approx(2.2)
    tx, ty, vx, vy = arm.tool()
    assert math.isfinite(tx) and math.hypot(vx, vy) > 0.05
    out = arm.outputs()
    assert len(out) == 16 and all(isinstance(o, float) for o in out)
    assert out[:8] == arm.get_state()
    assert out[8:12] == pytest.approx(tuple(q))
    assert out[12:] == pytest.approx((tx, ty, vx, vy))


@pytest.mark.parametrize("bad,match", [
    (((float("nan"), 0, 0, 0), (0.0, 0.0)), "boom"),
    (((0, 0, float("inf"), 0), (0.0, 0.0)), "extender"),
    (((0, 0, 0, 0), (0.0, float("nan"))), "tool force"),
    (((0, 0, 0), (0.0, 0.0)), "4"),
])
def test_step_input_errors(bad, match):
    arm = Arm(P)
    with pytest.raises(InputRangeError, match=match):
        arm.step(*bad)


def test_init_and_set_state_range_errors():
    with pytest.raises(InputRangeError, match="dipper.*0.9"):
        Arm(P, x0=(0.3, 0.9, 0.2, 0.3))
    arm = Arm(P)
    with pytest.raises(InputRangeError, match="bucket"):
        arm.set_state((0.3, 0.3, 0.3, -0.5, 0, 0, 0, 0))
    with pytest.raises(InputRangeError):
        arm.step((0, 0, 0, 0), h=0.0)


@settings(max_examples=40, deadline=None)
@given(st.tuples(*(st.floats(0.0, float(h)) for h in STOPS)),
       st.tuples(*(st.floats(-1.0, 1.0) for _ in range(4))),
       st.tuples(*(st.floats(-1e7, 1e7) for _ in range(4))))
def test_never_nan_never_out_of_range(x0, v0, f):
    """Any state in range, any force up to 1e7 N (30x the largest hydraulic force)."""
    arm = Arm(P, x0=x0, v0=v0)
    for _ in range(20):
        arm.step(f, (1e4, -1e4))
        s = arm.get_state()
        assert all(math.isfinite(a) for a in s)
        for i, (lo, hi) in enumerate(P.valid_range):
            assert lo <= s[i] <= hi
