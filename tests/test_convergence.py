"""The convergence study's pieces (``cosim/apps/convergence.py``); the study itself is
``python -m cosim convergence`` (docs/results.md, docs/architecture.md)."""

import math

import pytest

from components.parameters.names import LAW_NAMES, SCENARIO_NAMES
from cosim.apps.convergence import (
    PHYSICS_STEPS,
    format_convergence,
    order_of,
    orders,
    plot_convergence,
)


def test_the_fitted_order_is_the_log_log_slope():
    hs = [1e-3, 5e-4, 2.5e-4, 1.25e-4]
    assert order_of(hs, [3.0 * h for h in hs]) == pytest.approx(1.0)
    assert order_of(hs, [7.0 * h * h for h in hs]) == pytest.approx(2.0)
    assert order_of(hs, [0.0, 0.0, 1e-6, 0.0]) is None        # one positive value: no slope
    assert PHYSICS_STEPS == (1e-3, 5e-4, 2.5e-4, 1.25e-4)


def test_the_table_and_the_plot(tmp_path):
    runs = []
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            for h in PHYSICS_STEPS:
                runs.append({"scenario": s, "controller": c, "physics_step_s": h,
                             "position_rms_diff_m": 0.2 * h, "coupling_energy_abs_j": 3e3 * h,
                             "agrees": h < 4e-4, "rms_error_m": 1e-3, "peak_error_m": 2e-3,
                             "coupling_energy_error_j": {"dipper.mechanical": 3e3 * h}})
    doc = {"physics_steps_s": list(PHYSICS_STEPS), "runs": runs,
           "orders": orders(runs, PHYSICS_STEPS)}
    assert all(math.isclose(o["position"], 1.0) and math.isclose(o["energy"], 1.0)
               for o in doc["orders"].values())
    text = format_convergence(doc)
    line = next(x for x in text.splitlines() if x.startswith("| abrupt / 3smc"))
    assert "0.200, 3" in line and "1.00, 1.00" in line and line.endswith("0.25, 0.125 ms |")
    assert plot_convergence(doc, tmp_path / "c.png").stat().st_size > 10_000
