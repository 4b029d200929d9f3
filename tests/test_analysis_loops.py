"""Loops of section 6.2 (python-control) and the ``analyze`` linear report."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from components.analysis.linear import worst_case
from components.parameters.hydraulics import drive_params
from cosim.apps.analysis import linear as loops
from cosim.apps.analysis.report import format_linear, linear_analysis, write_json

POSTURE = (0.1, 0.5, 0.02, 0.3)


@pytest.fixture(scope="module")
def lin():
    return worst_case("dipper", POSTURE).model


@pytest.fixture(scope="module")
def designed(lin):
    return {k: loops.margins(v) for k, v in loops.design_loops(lin).items()}


def test_margins_of_a_textbook_loop():
    s = control.tf("s")
    m = loops.margins(1 / (s * (s + 1) ** 2))          # phase -180 at 1 rad/s, |L| = 1/2
    assert m.gm_db == pytest.approx(20 * np.log10(2), abs=1e-6)
    assert m.w_pc == pytest.approx(1.0, rel=1e-6)
    assert m.stable
    assert not loops.margins(4 / (s * (s + 1) ** 2)).stable


def test_pressure_feedback_loop_matches_its_polynomial_form(lin):
    khp, tau = 14.75, 0.25
    g = loops.plant_with_pressure_feedback(lin, khp, tau)
    op = lin.op
    s = 1j * np.logspace(-2, 3, 40)
    d1 = (s - lin.k_qp) * (tau * s + 1) + khp * s
    expected = lin.k_q * lin.area_a * (tau * s + 1) / (
        d1 * (op.m_eq * s**2 + op.b * s) + lin.k_qx * lin.area_a * s * (tau * s + 1))
    np.testing.assert_allclose(np.asarray(g(s)).ravel(), expected, rtol=1e-8)
    g0 = loops.plant_with_pressure_feedback(lin, 0.0, tau)     # no feedback: the plant
    np.testing.assert_allclose(np.asarray(g0(s)).ravel(),
                               np.asarray(loops.plant(lin, False)(s)).ravel(), rtol=1e-8)


def test_pressure_feedback_reproduces_figure_6_5(designed):
    m, th = designed["hp"], loops.THESIS_MARGINS["hp"]
    assert m.gm_db == pytest.approx(th["gm_db"], abs=1.0)        # 83.6 vs 83.2 dB
    assert m.w_pc == pytest.approx(th["w_pc"], rel=0.05)         # 51.7 vs 50.1 rad/s
    assert m.pm_deg == pytest.approx(th["pm_deg"], abs=1.0)
    assert m.w_gc == pytest.approx(th["w_gc"], rel=0.1)


def test_designed_pi_hp_meets_the_section_6_2_criterion(designed):
    """>= 6 dB gain margin and 30-60 deg phase margin; PI alone is unstable."""
    m = designed["pi_hp"]
    assert m.stable and m.gm_db >= 6.0 and 30.0 <= m.pm_deg <= 60.0
    assert m.w_pc == pytest.approx(loops.THESIS_MARGINS["pi_hp"]["w_pc"], rel=0.05)
    impl = designed["pi_hp_implemented"]
    assert impl.stable and impl.gm_db >= 6.0 and 30.0 <= impl.pm_deg <= 60.0
    assert not designed["pi"].stable


def test_p_loop_is_stable_with_a_modest_gain_margin(designed):
    m = designed["p"]
    assert m.stable and 3.0 < m.gm_db < 12.0 and m.pm_deg > 80.0


def test_valve_dynamics_cost_margin(lin, designed):
    spool = drive_params("dipper").valve.spool
    with_valve = {k: loops.margins(v) for k, v in loops.design_loops(lin, spool).items()}
    for key in ("hp", "pi_hp"):
        assert with_valve[key].gm_db < designed[key].gm_db
    sv = loops.spool(spool)
    assert abs(complex(sv(0.0))) == pytest.approx(1.0)        # unity static gain


def test_retune_meets_the_gain_margin_targets(lin):
    r = loops.retune(lin, targets={"p": 8.0})
    assert r["p"]["margins"]["gm_db"] == pytest.approx(8.0, abs=1e-6)
    q = r["pi_hp"]
    assert q["margins"]["gm_db"] == pytest.approx(6.0, abs=1e-6) and q["margins"]["stable"]
    assert q["ki"] / q["kp"] == pytest.approx(16000 / 3200)           # zero kept
    assert q["khp"] == pytest.approx(loops.THESIS_KHP / lin.k_q)      # eq. 6.12
    # the retuned P gain really gives 8 dB on the plant
    m = loops.margins(r["p"]["kp"] * loops.plant(lin, False))
    assert m.gm_db == pytest.approx(8.0, abs=1e-6)


def test_linear_report_writes_figures_and_strict_json(tmp_path):
    doc = linear_analysis(tmp_path)
    for name in doc["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    path = write_json(tmp_path / "analysis.json", doc)
    back = json.loads(path.read_text())
    assert back["worst_case"]["operating_point"]["x_v"] == -1.0
    assert back["thesis"]["operating_point"]["beta"] == 7.62e8
    assert back["loaded"]["pallet"]["omega_n"] < back["worst_case"]["omega_n"]
    text = format_linear(doc)
    assert "PI + HP" in text and "UNSTABLE" in text          # the PI-only loop


def test_linear_report_for_another_drive(tmp_path):
    doc = linear_analysis(tmp_path, "bucket")
    assert doc["drive"] == "bucket" and "thesis" not in doc
    assert doc["worst_case"]["omega_n"] > 0
