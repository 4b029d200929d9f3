"""Tracking-error metrics on known signals and the corrected Table 8.1 data."""

import math

import numpy as np
import pytest

from components.errors import InputRangeError
from components.metrics import (
    THESIS_FIGURES_8,
    THESIS_TABLE_8_1,
    TrackingMetrics,
    error_metrics,
    ratio_to_thesis,
    thesis_result,
    tracking_metrics,
)
from components.parameters.names import LAW_NAMES as CONTROLLERS
from components.parameters.names import SCENARIO_NAMES as SCENARIOS


def test_constant_offset():
    m = tracking_metrics(np.zeros(5), np.full(5, -2e-3))
    assert m.rms == pytest.approx(2e-3) and m.peak == pytest.approx(2e-3)


def test_hand_computed_samples():
    # e = x - x_ref = (3, -4, 0, 0) mm: rms = sqrt(25/4) = 2.5 mm, peak 4 mm
    m = tracking_metrics([0.1, 0.2, 0.3, 0.4], [0.103, 0.196, 0.3, 0.4])
    assert m.rms == pytest.approx(2.5e-3, rel=1e-12)
    assert m.peak == pytest.approx(4e-3, rel=1e-12)
    assert m.as_dict() == {"rms_error_m": m.rms, "peak_error_m": m.peak}


def test_sine_over_whole_periods():
    # amplitude A over 3 whole periods, 1 kHz: rms = A / sqrt(2), peak = A
    t = np.arange(0, 3.0, 1e-3)
    a = 1.5e-3
    m = tracking_metrics(0.3 + 0 * t, 0.3 + a * np.sin(2 * np.pi * t), t=t)
    assert m.rms == pytest.approx(a / math.sqrt(2), rel=1e-9)
    assert m.peak == pytest.approx(a, rel=1e-6)


def test_time_window():
    t = np.arange(0, 2.0, 0.5)  # 0, 0.5, 1.0, 1.5
    m = tracking_metrics(np.zeros(4), [9.0, 1e-3, -1e-3, 9.0], t=t, t_start=0.5, t_end=1.0)
    assert m == TrackingMetrics(rms=pytest.approx(1e-3), peak=pytest.approx(1e-3))
    with pytest.raises(InputRangeError, match="no samples"):
        tracking_metrics(np.zeros(4), np.zeros(4), t=t, t_start=5.0)
    with pytest.raises(InputRangeError, match="need the sample times"):
        tracking_metrics(np.zeros(4), np.zeros(4), t_start=0.5)


def test_bad_inputs():
    with pytest.raises(InputRangeError, match="samples"):
        tracking_metrics([0.0, 0.0], [0.0])
    with pytest.raises(InputRangeError, match=r"x\[1\]"):
        tracking_metrics([0.0, 0.0], [0.0, float("nan")])
    with pytest.raises(InputRangeError, match="non-empty"):
        error_metrics([])


def test_table_8_1_corrected_headers():
    assert set(THESIS_TABLE_8_1) == {(s, c) for s in SCENARIOS for c in CONTROLLERS}
    # first printed number is the RMS, second the peak; "0.4.E-3" read as 0.40e-3
    assert thesis_result("acceleration", "p").rms == 49e-3
    assert thesis_result("acceleration", "p").peak == 92.9e-3
    assert thesis_result("progressive", "vff-pi-hp").rms == 0.40e-3
    for key, cell in THESIS_TABLE_8_1.items():
        assert cell.rms < cell.peak  # an RMS never exceeds the peak
        fig = THESIS_FIGURES_8[key]  # captions of Figures 8.2-8.10 agree with the table
        assert cell.rms == pytest.approx(fig.rms, rel=0.02)
        assert cell.peak == pytest.approx(fig.peak, rel=0.02)
    # the thesis' conclusion (section 8.4): VFF-PI-HP best, P worst, in every scenario
    for s in SCENARIOS:
        rms = {c: thesis_result(s, c).rms for c in CONTROLLERS}
        assert rms["vff-pi-hp"] < rms["3smc"] < rms["p"]


def test_ratio_to_thesis():
    r = ratio_to_thesis("abrupt", "3smc", TrackingMetrics(2.14e-3, 7.64e-3))
    assert r == {"rms": pytest.approx(2.0), "peak": pytest.approx(1.0)}
    with pytest.raises(KeyError, match="no Table 8.1 entry"):
        thesis_result("abrupt", "pid")
