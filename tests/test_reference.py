"""Monolithic reference simulation: equilibrium start, convergence, robustness, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from components.experiments import SCENARIOS
from components.parameters.names import LAW_NAMES
from cosim.core.results import RunResult
from cosim.reference import ReferenceSimulation, Tolerances


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_starts_in_static_equilibrium(scenario):
    sim = ReferenceSimulation(scenario, "vff-pi-hp", duration=0.1)
    y0 = sim.initial_state()
    dy = sim.rhs(0.0, y0)
    ix = sim.arm_index
    assert np.max(np.abs(dy[ix + 4:ix + 8])) < 1e-9      # no acceleration at t = 0
    assert np.max(np.abs(dy[ix:ix + 4])) == 0.0          # at rest
    res = sim.run()
    assert res.error is None and not res.has_nan()
    x = res.data["x"]
    held = [0, 2, 3]
    # no start-up jolt: the held cylinders stay within 10 um; before the reference has moved
    # a few micrometres (20 ms) the supply pressure stays within 0.1 bar
    assert np.max(np.abs(x[:, held] - x[0, held])) < 1e-5
    early = res.t <= 0.02
    assert np.max(np.abs(res.data["p_s"][early] - res.data["p_s"][0])) < 0.1e5


@pytest.mark.parametrize("integrator", ["cvode", "scipy"])
def test_reference_is_converged(integrator):
    """Tightening every tolerance 10x changes the dipper position by < 1 um RMS, with the
    CVODE (the default) and with scipy's Radau (the alternative)."""
    runs = []
    for factor in (1.0, 10.0):
        sim = ReferenceSimulation("progressive", "vff-pi-hp", duration=1.0,
                                  tolerances=Tolerances().tightened(factor),
                                  integrator=integrator)
        runs.append(sim.run())
    for r in runs:
        assert r.error is None
    diff = runs[0].x_dipper - runs[1].x_dipper
    assert np.sqrt(np.mean(diff ** 2)) < 1e-6
    # and the run did something: the dipper moved by centimetres
    assert np.ptp(runs[0].x_dipper) > 0.02


@pytest.mark.parametrize("controller", LAW_NAMES)
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_short_runs_are_finite(scenario, controller):
    res = ReferenceSimulation(scenario, controller, duration=0.2).run()
    assert res.error is None
    assert res.n == 201 and not res.has_nan()
    assert np.all(np.abs(res.data["u"]) <= 100.0)


def test_csv_roundtrip(tmp_path):
    res = ReferenceSimulation("acceleration", "p", duration=0.05).run()
    path = res.write_csv(tmp_path / "run.csv")
    back = RunResult.read_csv(path)
    assert back.n == res.n
    np.testing.assert_allclose(back.data["x"], res.data["x"], rtol=1e-9)
    np.testing.assert_allclose(back.data["p_s"], res.data["p_s"], rtol=1e-9)


def test_cli_run_writes_summary_csv_and_plot(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "cosim", "run", "--engine", "reference", "--scenario",
           "abrupt", "--controller", "3smc", "--duration", "0.1", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "summary.json").read_text())
    (row,) = doc["runs"]
    assert {"scenario", "controller", "rms_error_m", "peak_error_m", "sim_time_s",
            "wall_time_s"} <= set(row)
    assert row["scenario"] == "abrupt" and row["controller"] == "3smc"
    assert row["sim_time_s"] == pytest.approx(0.1)
    assert (out / "abrupt_3smc.csv").exists() and (out / "abrupt_3smc.png").exists()
    assert "thesis" in proc.stdout  # the table beside Table 8.1


def test_cli_rejects_bad_arguments(tmp_path):
    for args in (["run", "--scenario", "nope", "--controller", "p"],
                 ["campaign", "--controller", "pid"],
                 ["run", "--scenario", "abrupt", "--controller", "p", "--duration", "-1"]):
        proc = subprocess.run([sys.executable, "-m", "cosim", *args, "--out", str(tmp_path)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2
        assert "nope" in proc.stderr or "pid" in proc.stderr or "duration" in proc.stderr
