"""Loads of Section 5.1: chain (progressive) and pallet on a leash (abrupt)."""

import math

import numpy as np
import pytest

from components.errors import InputRangeError, ParameterError
from components.loads import ChainLoad, NoLoad, PalletLoad, make_load
from components.parameters.mechanics import ChainParams, PalletParams

G0 = -1.0   # default ground height in the base frame (m)


def test_no_load():
    load = make_load("none")
    assert load.force(1.0, 2.0, 0.1, 0.2) == (0.0, 0.0)
    assert load.get_state() == ()
    with pytest.raises(ValueError, match="unknown load kind"):
        make_load("anvil")


def test_chain_force_grows_monotonically_with_height():
    chain = ChainLoad()
    ys = np.linspace(G0 - 1.0, G0 + 5.0, 601)
    fy = np.array([chain.force(3.0, y, 0.0, 0.0)[1] for y in ys])
    assert np.all(np.diff(fy) <= 0.0)                  # weight (downwards) never decreases
    assert fy[0] == 0.0                                # below ground: nothing lifted
    assert fy[-1] == pytest.approx(-30.0 * 3.5 * 9.81)  # whole chain lifted
    mid = chain.force(3.0, G0 + 1.0, 0.0, 0.0)
    assert mid == (0.0, pytest.approx(-30.0 * 9.81))
    assert np.count_nonzero(np.diff(fy)) > 300          # progressive, not a step


def test_chain_force_is_minus_gradient_of_potential():
    chain = ChainLoad()
    eps = 1e-6
    for y in np.linspace(G0 + 0.01, G0 + 4.5, 37):
        if abs(y - G0 - 3.5) < 1e-3:
            continue
        fd = (chain.potential(y + eps) - chain.potential(y - eps)) / (2 * eps)
        assert chain.force(0.0, y, 0.0, 0.0)[1] == pytest.approx(-fd, rel=1e-6)


def test_chain_conserves_energy_with_a_bouncing_mass():
    """A 50 kg mass thrown up through the whole lift range, under gravity and the chain."""
    chain = ChainLoad()
    m, g = 50.0, 9.81
    y, v, h = G0 + 0.2, 12.0, 1e-4

    def acc(yy):
        return chain.force(0.0, yy, 0.0, 0.0)[1] / m - g

    def energy(yy, vv):
        return 0.5 * m * vv * vv + m * g * yy + chain.potential(yy)

    e0, ymax = energy(y, v), y
    for _ in range(20000):                  # velocity Verlet (symplectic)
        a = acc(y)
        y += h * v + 0.5 * h * h * a
        v += 0.5 * h * (a + acc(y))
        ymax = max(ymax, y)
        if y < G0 + 0.1:
            break
    assert ymax > G0 + 3.5                  # went through full lift
    assert abs(energy(y, v) - e0) / e0 < 1e-5


def _pallet_lift(k=None, c=None, speed=0.05, t_end=60.0):
    p = PalletParams()
    if k is not None:
        p = p.replace(k=k)
    if c is not None:
        p = p.replace(c=c)
    load = PalletLoad(p)
    y_tool = G0 + 1.5
    hist = []
    for n in range(int(t_end * 1000)):
        tension = -load.force(0.0, y_tool, 0.0, speed)[1]
        hist.append((n * 1e-3, y_tool, tension, *load.get_state()))
        load.step(1e-3, 0.0, y_tool, 0.0, speed)
        y_tool += speed * 1e-3
        if y_tool > G0 + 2.6:
            break
    return load, np.array(hist)


def test_pallet_leaves_ground_only_once_tension_exceeds_weight():
    load, h = _pallet_lift()
    t, ytool, tension, y, v = h.T
    p = load.params
    weight = p.mass * p.g
    on_ground = y <= load.y_rest                           # contact compressed
    first_air = np.argmax(~on_ground)
    assert first_air > 0 and not on_ground[-1]
    # while grounded the tension stays at the weight (the contact only unloads)
    assert np.all(tension[:first_air] <= weight * 1.001)
    assert tension[first_air - 1: first_air + 2].max() >= weight * 0.999
    # lift-off with the tool about 2 m above ground
    assert ytool[first_air] - G0 == pytest.approx(2.0, abs=0.02)
    assert np.all(tension >= 0.0)                          # tension only
    # slack leash below the lift height: no force at all
    assert np.all(tension[ytool - G0 < 1.8] == 0.0)


def test_pallet_abrupt_disturbance_magnitude():
    """Lifting at 0.05 m/s gives a jump to about m g with a leash oscillation on top."""
    load, h = _pallet_lift()
    tension = h[:, 2]
    weight = load.params.mass * load.params.g
    assert weight < tension.max() < 1.6 * weight
    assert tension[-1] == pytest.approx(weight, rel=0.05)


def test_pallet_energy_conserved_without_damping():
    """Tool held still above the lift height, leash damping off: the pallet bounces on the
    leash (taut and slack phases) with constant energy."""
    p = PalletParams(c=0.0)
    load = PalletLoad(p, state=(G0 + 0.3, 0.0))
    y_tool = G0 + p.lift_height + 0.2
    load.set_state((y_tool - p.rest_length - 0.04, 0.0))     # stretched by 4 cm, then released
    e0 = load.energy(y_tool)
    emax_dev, slack = 0.0, False
    for _ in range(5000):
        load.step(1e-3, 0.0, y_tool, 0.0, 0.0)
        emax_dev = max(emax_dev, abs(load.energy(y_tool) - e0))
        slack |= load.force(0.0, y_tool, 0.0, 0.0)[1] == 0.0
    assert slack                              # it went slack (bounced), tension only
    ke_scale = 0.5 * p.k * 0.04 ** 2
    assert emax_dev / ke_scale < 1e-5


def test_pallet_leash_damping_dissipates():
    p = PalletParams()
    load = PalletLoad(p)
    y_tool = G0 + p.lift_height + 0.2
    load.set_state((y_tool - p.rest_length - 0.04, 0.0))
    e0 = load.energy(y_tool)
    for _ in range(3000):
        load.step(1e-3, 0.0, y_tool, 0.0, 0.0)
    assert load.energy(y_tool) < e0 - 10.0


def test_pallet_lands_without_bounce_and_state_roundtrip():
    load = PalletLoad()
    load.set_state((load.y_rest + 0.3, 0.0))
    landed = False
    for _ in range(1000):
        load.step(1e-3, 0.0, G0, 0.0, 0.0)                # slack leash: free fall
        y, v = load.get_state()
        landed |= y <= load.y_rest
        if landed:
            assert y <= load.y_rest + 1e-3    # no bounce: rebound < 1 mm after a 0.3 m drop
    y, v = load.get_state()
    assert y == pytest.approx(load.y_static, abs=1e-6) and abs(v) < 1e-5
    s = (load.y_rest + 0.1, -0.5)
    load.set_state(s)
    assert load.get_state() == s


def test_load_input_errors():
    with pytest.raises(InputRangeError, match="tool_y"):
        ChainLoad().force(0.0, math.nan, 0.0, 0.0)
    with pytest.raises(InputRangeError, match="tool_vy"):
        PalletLoad().force(0.0, 0.0, 0.0, math.inf)
    with pytest.raises(InputRangeError, match="below the"):
        PalletLoad().set_state((G0 - 1.0, 0.0))
    with pytest.raises(InputRangeError):
        NoLoad().set_state((1.0,))
    with pytest.raises(ParameterError):
        PalletParams(k=-1.0)
    with pytest.raises(ParameterError, match="rest length"):
        PalletParams(lift_height=0.1)
    with pytest.raises(ParameterError):
        ChainParams(density=0.0)
