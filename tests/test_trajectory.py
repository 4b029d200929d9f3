"""Quintic 8-stage dipper trajectories (Chapter 5): end points, bounds, jerk, derivatives."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from components.errors import InputRangeError, ParameterError
from components.parameters.control import PROFILE_DESIGNS, ProfileDesign
from components.trajectory import Stage, Trajectory

PROFILES = ("acceleration", "progressive", "abrupt")
A_A = math.pi / 4 * 0.127**2  # dipper piston area, Table A.1
Q_PUMP_MAX = 2.42e-3  # eq. 2.48


def dense(traj, dt=1e-4):
    t = np.arange(-0.5, traj.duration + 0.5, dt)
    return (t, *traj.evaluate(t))


@pytest.mark.parametrize("name", PROFILES)
def test_eight_stages_rest_to_rest_and_durations(name):
    traj = Trajectory(name)
    assert len(traj.stages) == 8
    assert traj.duration == {"acceleration": 12.0, "progressive": 20.0, "abrupt": 20.0}[name]
    assert traj.stage_table()[0]["x0"] == 0.5
    assert traj.stages[3].x0 == traj.stages[3].x1 == 0.05  # pause at the retracted end
    assert traj.stages[7].x0 == traj.stages[7].x1 == 0.5


@pytest.mark.parametrize("name", PROFILES)
def test_stage_end_points_hit_with_zero_velocity_and_acceleration(name):
    traj = Trajectory(name)
    for i, s in enumerate(traj.stages):
        # left limit: this stage's polynomial at its own end (just inside the stage)
        x, v, a, _ = traj.evaluate(np.nextafter(s.t1, -np.inf))
        assert x == pytest.approx(s.x1, abs=1e-9)
        assert v == pytest.approx(s.v1, abs=1e-9)
        assert a == pytest.approx(0.0, abs=1e-8)
        # right value at the boundary (next stage or the held end point)
        x, v, a, _ = traj.evaluate(s.t1)
        assert x == pytest.approx(s.x1, abs=1e-12)
        assert v == pytest.approx(s.v1, abs=1e-12)
        assert a == pytest.approx(0.0, abs=1e-12)
        if i in (2, 3, 6, 7):  # end of a deceleration or a pause: at rest
            assert s.v1 == 0.0 and s.a1 == 0.0
            assert abs(v) < 1e-12 and abs(a) < 1e-12
    assert traj.evaluate(traj.stages[2].t1)[0] == pytest.approx(0.05, abs=1e-12)
    assert traj.evaluate(traj.stages[6].t1)[0] == pytest.approx(0.5, abs=1e-12)


def test_first_stage_matches_hand_formula():
    # Stage 1 of profile 1: rest at 0.5 m to -V = -0.158 m/s in T = 1 s with a(0) = a(T) = 0:
    # v = -V (3 s^2 - 2 s^3), x = 0.5 - V T (s^3 - s^4 / 2), a = -V/T (6 s - 6 s^2),
    # j = -V/T^2 (6 - 12 s). At s = 0.5:
    x, v, a, j = Trajectory("acceleration").evaluate(0.5)
    assert x == pytest.approx(0.5 - 0.158 * (0.125 - 0.03125), abs=1e-12)  # 0.4851875
    assert v == pytest.approx(-0.079, abs=1e-12)
    assert a == pytest.approx(-0.237, abs=1e-12)
    assert j == pytest.approx(0.0, abs=1e-12)
    assert Trajectory("acceleration").evaluate(0.0)[3] == pytest.approx(-0.948, abs=1e-12)


def test_peak_jerk_close_to_section_7_2():
    _, _, _, _, j = dense(Trajectory("acceleration"))
    peak = np.max(np.abs(j))
    assert peak == pytest.approx(0.9481, rel=2e-3)


@pytest.mark.parametrize("name", PROFILES)
def test_position_stays_within_path(name):
    _, x, _, _, _ = dense(Trajectory(name))
    assert x.min() >= 0.05 - 1e-12
    assert x.max() <= 0.5 + 1e-12


@pytest.mark.parametrize("name", PROFILES)
def test_derivatives_are_consistent(name):
    traj = Trajectory(name)
    h = 1e-6
    for t in np.linspace(0.01, traj.duration - 0.01, 397):
        if any(abs(t - s.t0) < 1e-5 for s in traj.stages):
            continue
        x, v, a, j = traj.evaluate(t)
        xp, vp, ap, _ = traj.evaluate(t + h)
        xm, vm, am, _ = traj.evaluate(t - h)
        assert (xp - xm) / (2 * h) == pytest.approx(v, abs=1e-7)
        assert (vp - vm) / (2 * h) == pytest.approx(a, abs=1e-6)
        assert (ap - am) / (2 * h) == pytest.approx(j, abs=1e-5)


def test_profile_1_matches_figure_5_2_and_qp_limits():
    _, _, v, a, _ = dense(Trajectory("acceleration"))
    assert 0.1 < np.max(np.abs(v)) <= 0.2  # Figure 5.2 velocity axis +-0.2
    assert 0.2 < np.max(np.abs(a)) <= 0.4  # Figure 5.2 acceleration axis +-0.4
    assert np.max(v) * A_A < Q_PUMP_MAX  # section 5.3.1, pump limit when extending


def test_profile_2_matches_figure_5_3_and_qp_limits():
    _, _, v, a, _ = dense(Trajectory("progressive"))
    assert -0.1 <= v.min() < 0.0 and 0.1 < v.max() <= 0.2  # Figure 5.3 velocity axis
    assert -0.2 <= a.min() < 0.0 and 0.4 < a.max() <= 0.6  # Figure 5.3 acceleration axis
    assert np.max(v) * A_A < Q_PUMP_MAX  # section 5.3.2
    assert Trajectory("abrupt").stages == Trajectory("progressive").stages


def test_end_points_held_outside():
    traj = Trajectory("progressive")
    assert traj.evaluate(-3.0) == (0.5, 0.0, 0.0, 0.0)
    assert traj.evaluate(traj.duration) == (0.5, 0.0, 0.0, 0.0)
    assert traj.evaluate(1e6) == (0.5, 0.0, 0.0, 0.0)


def test_vector_evaluation_equals_scalar():
    traj = Trajectory("acceleration")
    t = np.array([-1.0, 0.0, 0.3, 2.0, 3.9, 6.5, 11.99, 12.0, 20.0])
    xs = traj.evaluate(t)
    for k, tk in enumerate(t):
        assert tuple(arr[k] for arr in xs) == pytest.approx(traj.evaluate(float(tk)))


def test_bad_inputs_and_tables():
    with pytest.raises(ParameterError, match="unknown profile"):
        Trajectory("fast")
    with pytest.raises(InputRangeError, match="finite"):
        Trajectory("acceleration").evaluate(float("nan"))
    s1 = Stage(0.0, 1.0, 0.5, 0.0, 0.0, 0.4, 0.0, 0.0)
    with pytest.raises(ParameterError, match="stage 1 ends with x"):
        Trajectory([s1, Stage(1.0, 2.0, 0.3, 0.0, 0.0, 0.3, 0.0, 0.0)])
    with pytest.raises(ParameterError, match="stage 1 ends with t"):
        Trajectory([s1, Stage(1.5, 2.0, 0.4, 0.0, 0.0, 0.4, 0.0, 0.0)])
    with pytest.raises(ParameterError, match="end at rest"):
        Trajectory([Stage(0.0, 1.0, 0.5, 0.0, 0.0, 0.45, -0.1, 0.0)])
    with pytest.raises(ParameterError, match="t1"):
        Stage(1.0, 1.0, 0.5, 0.0, 0.0, 0.5, 0.0, 0.0)
    with pytest.raises(ParameterError, match="v_retract"):
        ProfileDesign(v_retract=0.5)  # ramps longer than the stroke allows
    with pytest.raises(ParameterError, match="t_extend"):
        ProfileDesign(t_extend=3.0)
    with pytest.raises(ParameterError, match="x_low"):
        ProfileDesign(x_low=0.6)


def test_custom_design_and_registry():
    design = PROFILE_DESIGNS["acceleration"].replace(v_retract=0.1, t_extend=7.0)
    traj = Trajectory(design)
    assert traj.name == "custom"
    _, x, v, _, _ = dense(traj)
    assert v.min() == pytest.approx(-0.1, abs=1e-12)
    assert x.min() == pytest.approx(0.05, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.05, 5.0), st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_quintic_meets_boundary_conditions(duration, bc):
    x0, v0, a0, x1, v1, a1 = bc
    c = Stage(0.0, duration, x0, v0, a0, x1, v1, a1).coefficients()
    poly = np.polynomial.Polynomial(c)
    d1, d2 = poly.deriv(1), poly.deriv(2)
    scale = 1.0 + max(abs(b) for b in bc)
    assert poly(0.0) == pytest.approx(x0, abs=1e-12)
    assert d1(0.0) == pytest.approx(v0, abs=1e-12)
    assert d2(0.0) == pytest.approx(a0, abs=1e-12)
    assert poly(duration) == pytest.approx(x1, abs=1e-9 * scale)
    assert d1(duration) == pytest.approx(v1, abs=1e-9 * scale / duration)
    assert d2(duration) == pytest.approx(a1, abs=1e-9 * scale / duration**2)
