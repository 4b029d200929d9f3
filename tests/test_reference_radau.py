"""The reference's compiled integrator (``integrator="radau-c"``): the whole right-hand side in C
(bit-identical to :meth:`ReferenceSimulation.rhs`) and scipy's Radau IIA algorithm in C."""

import numpy as np
import pytest

from components import native
from components.experiments import SCENARIOS
from components.parameters.names import LAW_NAMES
from cosim.reference import ReferenceSimulation, SimulationError, Tolerances

pytestmark = pytest.mark.skipif(native.library() is None,
                                reason=f"compiled kernels not available: {native.status()}")

#: scenario -> load: acceleration none, progressive chain, abrupt pallet
LOADS = {name: sc.load for name, sc in SCENARIOS.items()}


def random_states(sim, rng, n):
    """States around the scenario's start over every branch of the model: pressures from
    below the anti-cavitation to above the relief settings, spools beyond their stops, the
    swash plate and the compensator outside [0, 1], the strokes +-5 cm, the pallet on the
    ground, pressed into it or hanging on a slack or taut leash."""
    y0 = sim.initial_state()
    ys = np.repeat(y0[None, :], n, axis=0)
    ys[:, 0] = rng.uniform(-1e5, 3.6e7, n)
    ys[:, 1] = rng.uniform(-0.2, 1.2, n)
    ys[:, 2] = rng.normal(0.0, 50.0, n)
    ys[:, 3] = rng.uniform(-0.2, 1.2, n)
    for d, sl in zip(sim.drives, sim._slices, strict=True):
        ns = d.n_spool
        ys[:, sl.start] = rng.uniform(-130.0, 130.0, n)
        ys[:, sl.start + 1:sl.start + ns] = rng.normal(0.0, 1e4, (n, ns - 1))
        ys[:, sl.start + ns:sl.stop] = rng.uniform(-2e6, 3.6e7, (n, 2))
    ix = sim.arm_index
    ys[:, ix:ix + 4] += rng.uniform(-0.05, 0.05, (n, 4))
    ys[:, ix + 4:ix + 8] = rng.uniform(-0.5, 0.5, (n, 4))
    if sim.load.n_states:
        # half near the ground (contact, its damping ramp, lift-off), half with the leash
        # about taut (at the start the tool is 1.9 m too low for that: the pallet is put down)
        il, pallet = sim._il, sim.load.model
        tool_y = sim._lib.tool_into(sim._arm_block, y0.ctypes.data + 8 * ix)[1]
        half = n // 2
        ys[:half, il] = pallet.y_rest + rng.uniform(-2e-3, 0.05, half)
        ys[half:, il] = tool_y - pallet._L0 + rng.uniform(-0.05, 0.05, n - half)
        ys[:, il + 1] = rng.normal(0.0, 0.5, n)
    return ys


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_compiled_rhs_is_bit_identical_on_random_states(scenario):
    sims = [ReferenceSimulation(scenario, "p", native=nat) for nat in (True, False)]
    rng = np.random.default_rng(7)
    ys = random_states(sims[0], rng, 400)
    forces = []
    for y in ys:
        u = rng.uniform(-110.0, 110.0, 4).tolist()
        for sim in sims:
            sim._u_delayed = u
        c = sims[0].rhs_compiled(y)
        assert np.array_equal(c, sims[0].rhs(0.0, y)), y      # rhs with the kernels
        assert np.array_equal(c, sims[1].rhs(0.0, y)), y      # all Python
        tool = sims[0]._lib.tool_into(sims[0]._arm_block,
                                      y.ctypes.data + 8 * sims[0].arm_index)
        forces.append(sims[1].load.force(tool, y[sims[1]._il:])[1])
    forces = np.array(forces)
    if LOADS[scenario] != "none":      # the load's branches were visited
        assert np.any(forces == 0.0) and np.any(forces < 0.0)


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_compiled_rhs_is_bit_identical_along_a_run(scenario):
    sim = ReferenceSimulation(scenario, "vff-pi-hp", duration=0.1, integrator="scipy")
    python = ReferenceSimulation(scenario, "vff-pi-hp", duration=0.1, native=False)
    calls = []
    rhs = sim.rhs

    def checked(t, y):
        dy = rhs(t, y)
        python._u_delayed = sim._u_delayed
        calls.append(np.array_equal(dy, python.rhs(t, y)))
        return dy

    sim.rhs = checked   # the scipy solver evaluates the model through this
    res = sim.run()
    assert res.error is None
    assert len(calls) > 500 and all(calls)


#: bound on the RMS dipper-position difference between radau-c and scipy over 0.3 s: the
#: effect of the tolerances (1e-4 um RMS, cosim/reference.py). Measured: at most 4.1e-16 m on
#: the nine runs, i.e. rounding (scipy 1x against 10x tighter: 6e-16 to 4e-13 m).
AGREEMENT = 1e-10


@pytest.mark.parametrize("controller", LAW_NAMES)
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_radau_c_agrees_with_scipy(scenario, controller):
    res = {}
    sims = {}
    for integrator in ("scipy", "radau-c"):
        sims[integrator] = ReferenceSimulation(scenario, controller, duration=0.3,
                                               integrator=integrator)
        res[integrator] = sims[integrator].run()
        assert res[integrator].error is None and not res[integrator].has_nan()
    diff = res["scipy"].x_dipper - res["radau-c"].x_dipper
    assert np.sqrt(np.mean(diff ** 2)) < AGREEMENT
    for name in ("p_s", "p_a", "p_b"):
        assert np.max(np.abs(res["scipy"].data[name] - res["radau-c"].data[name])) < 1.0  # Pa
    # the same algorithm takes the same decisions: Jacobians and LU factorisations
    sol, stats = sims["scipy"]._solver, sims["radau-c"].stats
    assert abs(stats["njev"] - sol.njev) <= 0.02 * sol.njev + 1
    assert abs(stats["nlu"] - sol.nlu) <= 0.02 * sol.nlu + 2


def test_radau_c_reports_a_non_finite_start():
    sim = ReferenceSimulation("acceleration", "p", duration=0.05, integrator="radau-c")
    y0 = sim.initial_state()
    y0[sim._slices[0].stop - 1] = np.nan
    sim._u_delayed = [0.0] * 4
    with pytest.raises(SimulationError, match=r"at t = 0 s: .*non-finite"):
        sim._integrate_c(0.0, y0, sim._atol(), 1e-5)


def test_radau_c_step_size_underflow_names_the_time():
    """A model undefined beyond a boundary (NaN relief flow above 12.5 MPa in the dipper's B
    chamber, reached at about 0.2 s): the run stops there with the time and the reason, and
    nothing non-finite is recorded."""
    sim = ReferenceSimulation("acceleration", "p", duration=0.3, integrator="radau-c")
    lib, dip = sim._lib, sim.drives[1]
    values = dip._block()
    values[7], values[8] = float("nan"), 12.5e6      # relief conductance, relief pressure
    blocks = tuple(lib.block(values) if d is dip else d._cpar for d in sim.drives)
    sim._system = lib.system(lib.block(sim.hpu.kernel_block()), blocks, sim._arm_block,
                             lib.block(sim.load.block_values()), sim.n_states,
                             tuple(sl.start for sl in sim._slices), sim._ix, sim._il,
                             sim.load.n_states)
    res = sim.run()
    assert res.error is not None and "Radau (C) failed at t = 0.2" in res.error
    assert "step size fell below" in res.error
    assert 150 < res.n < 300 and not res.has_nan()
    assert np.all(res.data["p_b"] <= 12.5e6)


def test_radau_c_stops_on_tolerances_that_cannot_be_met():
    """rtol 1e-20 (raised to 100 eps, as scipy does) with atol 1e-300: the steps fall to
    1e-28 s; the run fails at the step limit of its sample instead of running on for ever."""
    tol = Tolerances(1e-20, 1e-300, 1e-300, 1e-300, 1e-300, 1e-300)
    sim = ReferenceSimulation("acceleration", "p", duration=0.01, integrator="radau-c",
                              tolerances=tol)
    sim.max_steps_per_sample = 2000
    res = sim.run()
    assert res.error is not None and "more than 2000 steps in one sample" in res.error
    assert "Radau (C) failed at t = " in res.error and res.n == 1 and not res.has_nan()
    assert sim.stats["nstep"] == 2000


def test_radau_c_rejects_bad_tolerances_and_unknown_integrators():
    sim = ReferenceSimulation("acceleration", "p", duration=0.01, integrator="radau-c",
                              tolerances=Tolerances(atol_pressure=-1.0))
    res = sim.run()
    assert res.error is not None and "atol" in res.error and "t = 0.000 s" in res.error
    with pytest.raises(ValueError, match="integrator"):
        ReferenceSimulation("acceleration", "p", integrator="rk4")
