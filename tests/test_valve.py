"""Valves: orifice flows (signs, continuity, nominal flow) and spool dynamics (Appendix B)."""

import math

import numpy as np
import pytest
from scipy import signal

from components.drive import ValveCylinder
from components.parameters.hydraulics import BAR, DRIVES, LPM
from components.valve import (
    OrificeModel,
    opening,
    signed_sqrt,
    signed_sqrt_slope,
    spool_frequency_response,
)

NOMINAL = {"boom": 100 * LPM, "dipper": 100 * LPM, "extender": 50 * LPM, "bucket": 32 * LPM}


def test_signed_sqrt_is_exact_outside_and_smooth_odd_inside():
    ptr = 1e5
    for dp in (ptr, 2 * ptr, 5e5, 2e7):
        assert signed_sqrt(dp, ptr) == pytest.approx(math.sqrt(dp), rel=1e-15)
        assert signed_sqrt(-dp, ptr) == -signed_sqrt(dp, ptr)
    eps = 1e-6 * ptr
    # value and slope continuous at the transition, finite slope at zero
    assert signed_sqrt(ptr - eps, ptr) == pytest.approx(signed_sqrt(ptr + eps, ptr), rel=3e-6)
    assert signed_sqrt_slope(ptr - eps, ptr) == pytest.approx(
        signed_sqrt_slope(ptr + eps, ptr), rel=1e-5)
    assert signed_sqrt_slope(0.0, ptr) == pytest.approx(1.25 / math.sqrt(ptr))
    xs = np.linspace(-3 * ptr, 3 * ptr, 2001)
    ys = np.array([signed_sqrt(x, ptr) for x in xs])
    assert np.all(np.diff(ys) > 0)
    assert np.allclose(ys, -ys[::-1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(DRIVES))
def test_nominal_flow_equals_datasheet(name):
    valve = DRIVES[name].valve.replace(gain_a=1.0, gain_b=1.0)
    orf = OrificeModel(valve)
    # full command, 5 bar across each land (10 bar valve drop): P->A gives the nominal flow
    q_a, q_b = orf.flows(opening(100.0, valve.dead_band), 100 * BAR, 95 * BAR, 5 * BAR)
    assert q_a == pytest.approx(NOMINAL[name], rel=1e-12)
    assert q_b == pytest.approx(-valve.sigma * NOMINAL[name], rel=1e-12)


def test_four_quadrant_signs():
    orf = OrificeModel(DRIVES["dipper"].valve)
    ps, pa, pb = 200 * BAR, 80 * BAR, 60 * BAR
    qa, qb = orf.flows(50.0, ps, pa, pb)
    assert qa > 0  # P -> A
    assert qb < 0  # B -> T
    qa, qb = orf.flows(-50.0, ps, pa, pb)
    assert qa < 0  # A -> T
    assert qb > 0  # P -> B
    assert orf.supply_flow(50.0, ps, pa, pb) > 0 and orf.supply_flow(-50.0, ps, pa, pb) > 0
    # a load pressure above supply pushes flow back into P
    assert orf.flows(50.0, ps, ps + 10 * BAR, pb)[0] < 0


def test_flows_continuous_and_odd_through_zero_pressure_drop():
    orf = OrificeModel(DRIVES["dipper"].valve)
    ps = 150 * BAR
    dps = np.linspace(-2 * BAR, 2 * BAR, 4001)
    qa = np.array([orf.flows(60.0, ps, ps - d, 0.0)[0] for d in dps])
    # no jump: every increment is bounded by the largest slope times the grid spacing
    bound = orf.k_a * 60.0 * 1.25 / math.sqrt(orf.p_tr) * (dps[1] - dps[0])
    assert np.max(np.abs(np.diff(qa))) <= bound * 1.001
    assert np.allclose(qa, -qa[::-1], rtol=0, atol=1e-15)
    # continuous in the opening through zero, and odd in it at equal pressure drops
    assert orf.flows(1e-9, ps, 100 * BAR, 50 * BAR)[0] == pytest.approx(0.0, abs=1e-12)
    assert orf.flows(1e-9, ps, 100 * BAR, 50 * BAR)[0] == pytest.approx(
        -orf.flows(-1e-9, ps, ps - 100 * BAR, 50 * BAR)[0], abs=1e-20)


def test_dead_band_of_4wrke():
    assert opening(15.0, 15.0) == 0.0 and opening(-10.0, 15.0) == 0.0
    assert opening(40.0, 15.0) == 25.0 and opening(-40.0, 15.0) == -25.0
    assert opening(120.0, 15.0) == 85.0  # spool saturation first


def spool_response(name, u, n_steps, h=1e-3):
    """Spool position through the drive (pressures irrelevant) for a command sequence."""
    d = ValveCylinder(name)
    d.initialize(p_s=100 * BAR, x=0.2, force=0.0)
    out = []
    for k in range(n_steps):
        d.step(u(k * h), 100 * BAR, 0.2, 0.0, h)
        out.append(d.x_v)
    return np.array(out)


@pytest.mark.parametrize("name", list(DRIVES))
def test_spool_step_response_matches_transfer_function(name):
    spool = DRIVES[name].valve.spool
    w = 2 * math.pi * spool.f2
    num, den = [w * w], [1.0, 2 * spool.zeta * w, w * w]
    if spool.f1 > 0:
        den = np.polymul(den, [1.0 / (2 * math.pi * spool.f1), 1.0])
    tt = np.arange(0, 1001) * 1e-4
    _, yy = signal.step((num, den), T=tt)
    t = np.arange(1, 101) * 1e-3
    y = np.interp(t - spool.delay, tt, yy, left=0.0) * 20.0
    got = spool_response(name, lambda _t: 20.0, 100)
    assert np.max(np.abs(got - y)) < 1e-6 * 20.0


def test_4wrke_delay_is_visible():
    got = spool_response("boom", lambda t: 50.0 if t >= 0.010 - 1e-12 else 0.0, 40)
    # the command steps at 10 ms; the spool starts moving 8 ms later
    assert np.all(got[:18] == 0.0)
    assert got[19] > 0.0


@pytest.mark.parametrize("name", ["dipper", "extender"])
@pytest.mark.parametrize("f", [5.0, 20.0, 50.0])
def test_spool_frequency_response_matches_bode(name, f):
    spool = DRIVES[name].valve.spool
    h = 1e-4
    n = int(round(6 / f / h))
    got = spool_response(name, lambda t: 10.0 * math.sin(2 * math.pi * f * t), n, h=h)
    t = np.arange(1, n + 1) * h
    tail = t > 3 / f
    g = spool_frequency_response(spool, f)
    # the command is held over each step: compare with the response to the held (delayed by
    # h/2) sine, a 2 pi f h / 2 phase lag
    expect = 10.0 * abs(g) * np.sin(2 * math.pi * f * (t - h / 2) + np.angle(g))
    assert np.max(np.abs(got[tail] - expect[tail])) < 0.02 * 10.0


_HOLDS = r"""
from components.drive import ValveCylinder
from components.parameters.names import CYLINDERS
from components.power_unit import PowerUnit
out = []
for name in CYLINDERS:
    d = ValveCylinder(name)
    d.initialize(p_s=180e5, x=0.5 * d.stroke, force=0.0, u=5.0)
    for k in range(100):
        d.step(5.0, 180e5, 0.5 * d.stroke, 0.0, 1e-3)
    out.append((d.x_v, d.q_s, d.p_a, d.p_b))
pu = PowerUnit()
pu.initialize(q_load=1.2e-3)
for k in range(100):
    pu.step(1.2e-3, 1e-3)
out.append(pu.get_state())
print(repr(out))
"""


def test_the_zero_order_holds_are_the_same_with_every_blas_kernel():
    """numpy's BLAS picks its kernel for the processor at run time (OpenBLAS:
    ``OPENBLAS_CORETYPE``), and kernels round differently; the drives and the pump, made and
    stepped under three kernels, give the same bits (before, two hosts on one machine, one
    with ``OPENBLAS_CORETYPE`` set, gave drives different in the last bit)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    outputs = set()
    for core in (None, "Prescott", "Haswell"):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        if core:
            env["OPENBLAS_CORETYPE"] = core
        proc = subprocess.run([sys.executable, "-c", _HOLDS], env=env, cwd=root,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        outputs.add(proc.stdout)
    assert len(outputs) == 1, outputs


def test_expm_matches_scipy_on_the_valve_and_pump_matrices():
    """The numpy scaling-and-squaring exponential (the FMUs need no scipy) gives the exact
    zero-order hold of scipy.linalg.expm to round-off, on every spool and the swash plate."""
    import numpy as np
    from scipy.linalg import expm as scipy_expm

    from components.parameters.hydraulics import PowerUnitParams, drive_params
    from components.parameters.names import CYLINDERS
    from components.valve import expm, spool_state_space

    systems = [spool_state_space(drive_params(d).valve.spool)[:2] for d in CYLINDERS]
    pu = PowerUnitParams()
    w = 2.0 * math.pi * pu.f_swash            # the swash plate of components.power_unit
    systems.append((np.array([[0.0, 1.0], [-w * w, -2.0 * pu.zeta_swash * w]]),
                    np.array([0.0, w * w])))
    for a, b in systems:
        n = a.shape[0]
        # the sub-steps the drives and the pump use (<= 1 ms): round-off; longer steps need
        # up to 20 squarings, which amplify the round-off of both methods
        for h, tol in ((1e-5, 1e-14), (2.5e-4, 1e-13), (1e-3, 2e-13), (1e-2, 1e-11),
                       (1.0, 1e-9), (10.0, 1e-9)):
            m = np.zeros((n + 1, n + 1))
            m[:n, :n], m[:n, n] = a * h, b * h
            ref = scipy_expm(m)
            assert np.abs(expm(m) - ref).max() <= tol * max(1.0, np.abs(ref).max()), (a, h)
    rng = np.random.default_rng(1)
    for _ in range(200):
        a = rng.normal(size=(4, 4)) * rng.choice([1e-3, 1.0, 10.0])
        ref = scipy_expm(a)
        assert np.abs(expm(a) - ref).max() <= 1e-11 * np.abs(ref).max()
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))
