"""Hydraulic power unit (section 2.4, Table 3.5 reading)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from components.errors import InputRangeError
from components.parameters.hydraulics import BAR, PowerUnitParams
from components.power_unit import PowerUnit, loop_margins


def test_maximum_pump_flow_eq_2_48():
    assert PowerUnitParams().q_max == pytest.approx(2.42e-3, abs=0.005e-3)


def run(unit, q_of_t, t_end, h=1e-3):
    ps = []
    for k in range(int(round(t_end / h))):
        unit.step(q_of_t(k * h), h)
        ps.append(unit.p_s)
    return np.array(ps)


def test_reaches_and_holds_200_bar_within_2_s_without_load():
    unit = PowerUnit()
    unit.p_s = 0.0
    ps = run(unit, lambda t: 0.0, 6.0)
    t = np.arange(1, ps.size + 1) * 1e-3
    assert np.all(np.abs(ps[t >= 2.0] - 200 * BAR) <= 0.01 * 200 * BAR)
    assert abs(ps[-1] - 200 * BAR) < 0.01 * BAR  # no droop: integral action
    assert np.all(ps <= PowerUnitParams().p_relief + 5 * BAR)


def test_recovers_after_a_load_step():
    unit = PowerUnit()
    unit.initialize()
    q = 1.5e-3  # 90 l/min, 62 % of the pump
    ps = run(unit, lambda t: q if t >= 0.5 else 0.0, 3.0)
    t = np.arange(1, ps.size + 1) * 1e-3
    assert ps.min() < 195 * BAR  # the step is felt
    assert np.all(np.abs(ps[t >= 1.5] - 200 * BAR) <= 0.01 * 200 * BAR)
    assert unit.swash == pytest.approx((q + unit.params.c_leak * unit.p_s) / unit.q_max, rel=1e-3)
    # and back again when the load stops
    ps = run(unit, lambda t: 0.0, 2.0)
    assert abs(ps[-1] - 200 * BAR) < 0.01 * 200 * BAR


def test_demand_above_pump_capacity_saturates_swash_and_pressure_falls():
    unit = PowerUnit()
    unit.initialize()
    ps = run(unit, lambda t: 3.0e-3, 1.0)
    # the swash plate settles on its full stroke (its linear state approaches 1 to round-off)
    assert unit.swash == pytest.approx(1.0, abs=1e-12)
    assert ps[-1] < 50 * BAR
    assert np.all(np.isfinite(ps)) and ps.min() >= 0.0


def test_table_3_5_as_printed_is_a_marginal_loop_and_the_reading_is_robust():
    # with a leakage small enough to reach 200 bar, the printed loop is nearly unstable
    _, pm, gm = loop_margins(PowerUnitParams.thesis_table_3_5().replace(c_leak=5e-12))
    assert pm < 5.0 and gm < 3.0
    wc, pm, gm = loop_margins(PowerUnitParams())
    assert pm > 45.0 and gm > 10.0 and 20.0 < wc < 80.0
    # the printed leakage cannot hold pressure: Q_P,max / C_LE is ~24 bar
    p = PowerUnitParams.thesis_table_3_5()
    assert p.q_max / p.c_leak < 30 * BAR


def test_fixed_step_matches_continuous_model():
    unit = PowerUnit()
    unit.initialize()
    ref = PowerUnit()
    ref.initialize()
    y = ref.state_vector()

    def q_of_t(t):
        return 1.0e-3 if 0.2 <= t < 0.6 else (2.0e-3 if 0.8 <= t < 0.9 else 0.0)

    err = []
    h = 1e-3
    for k in range(1200):
        q = q_of_t(k * h)
        sol = solve_ivp(lambda _t, yy, q=q: ref.derivatives(yy, q), (0, h), y, method="Radau",
                        rtol=1e-9, atol=[1e-2, 1e-10, 1e-8, 1e-10])
        y = sol.y[:, -1]
        unit.step(q, h)
        err.append(unit.p_s - y[0])
    assert np.sqrt(np.mean(np.square(err))) < 0.5 * BAR


def test_state_roundtrip_and_bad_input():
    unit = PowerUnit()
    unit.initialize()
    unit.step(1e-3, 1e-3)
    s = unit.get_state()
    unit.step(2e-3, 1e-3)
    a = unit.get_state()
    unit.set_state(s)
    unit.step(2e-3, 1e-3)
    assert unit.get_state() == a
    for q, h, what in ((math.nan, 1e-3, "q_load"), (0.0, 0.0, "step size"),
                       (0.0, -1.0, "step size")):
        with pytest.raises(InputRangeError, match=what):
            unit.step(q, h)
    with pytest.raises(InputRangeError, match="cannot be delivered"):
        unit.initialize(q_load=5e-3)
