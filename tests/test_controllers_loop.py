"""Closed loop of each law with the trajectory on an ideal valve-cylinder (signs and scale).

Plant: first-order valve (10 ms) and a cylinder whose speed is the valve opening divided by
the feed-forward gains of eqs. 6.16/6.17 (248 %/(m/s) extending, 323 retracting); no load,
constant pressures. A sign error in any law makes the loop diverge; the P law must show the
analytic velocity error ``v KFF / Kp`` of a type-1 loop during the cruise stages.
"""

import numpy as np
import pytest

from components.controllers import make_controller
from components.trajectory import Trajectory


def closed_loop(law, profile="acceleration", tau_v=0.01, sub=2):
    traj = Trajectory(profile)
    ctrl = make_controller(law)
    x, xv = 0.5, 0.0
    hold = (0.3, 0.2, 0.4)
    ctrl.reset([hold[0], x, hold[1], hold[2]])
    n = int(round(traj.duration / 1e-3))
    e = np.empty(n)
    u_other = np.empty((n, 3))
    h = 1e-3 / sub
    for k in range(n):
        x_ref, v_ref, _, _ = traj.evaluate(k * 1e-3)
        u = ctrl.step(x_ref, v_ref, [hold[0], x, hold[1], hold[2]], 50e5, 60e5, 200e5)
        u_other[k] = u[[0, 2, 3]]
        for _ in range(sub):
            xv += h * (u[1] - xv) / tau_v
            x += h * xv / (248.0 if xv > 0 else 323.0)
        e[k] = x - traj.evaluate((k + 1) * 1e-3)[0]
    return e, u_other


@pytest.fixture(scope="module")
def runs():
    return {law: closed_loop(law) for law in ("p", "vff-pi-hp", "3smc")}


def test_p_law_velocity_error(runs):
    e, _ = runs["p"]
    # end of the retracting cruise (t = 2.8 s): e = 0.158 * 323 / 600 = 0.0851 m (x lags)
    assert e[2799] == pytest.approx(0.158 * 323 / 600, rel=0.03)
    # end of the extending cruise (t = 8.8 s): e = -0.158 * 248 / 600 = -0.0653 m
    assert e[8799] == pytest.approx(-0.158 * 248 / 600, rel=0.03)


def test_all_laws_track_and_hold(runs):
    rms = {law: float(np.sqrt(np.mean(e * e))) for law, (e, _) in runs.items()}
    assert all(np.all(np.isfinite(e)) for e, _ in runs.values())
    assert rms["vff-pi-hp"] < 2e-4  # feed-forward equals this plant's inverse
    assert 5e-4 < rms["3smc"] < 5e-3
    assert 0.03 < rms["p"] < 0.07
    assert rms["vff-pi-hp"] < rms["3smc"] < rms["p"]
    assert abs(runs["3smc"][0][-1]) < 1e-3  # settles after the return
    for _, u_other in runs.values():  # idle cylinders at their hold strokes: no command
        assert np.all(u_other == 0.0)
