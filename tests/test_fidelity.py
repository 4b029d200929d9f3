"""The model against the thesis' other evidence: the axes of Figures 8.2-8.10 and the plant
identified on the P runs (``python -m cosim identify``)."""

import math

import pytest

from components.metrics import (
    EXTREMES,
    THESIS_FIGURE_AXES_8,
    THESIS_TABLE_8_1,
    Axis,
    figure_verdicts,
)
from components.parameters.names import LAW_NAMES, SCENARIO_NAMES
from cosim.apps import identify as ident
from cosim.apps.campaign import format_figure_table


def test_every_run_has_its_figure_and_the_captions_agree():
    assert set(THESIS_FIGURE_AXES_8) == set(THESIS_TABLE_8_1)
    for key, fig in THESIS_FIGURE_AXES_8.items():
        assert fig.figure == THESIS_TABLE_8_1[key].figure
        for axis in (fig.error, fig.command, fig.pressure):
            assert axis.lo < axis.hi and axis.tick > 0
            n = (axis.hi - axis.lo) / axis.tick      # the labels are whole ticks apart
            assert abs(n - round(n)) < 1e-9, (key, axis)
        # the caption's peak error lies inside the error axis (both curves are plotted there)
        peak = THESIS_TABLE_8_1[key].peak
        assert fig.error.lo <= -peak or peak <= fig.error.hi
    pages = [THESIS_FIGURE_AXES_8[(s, c)].page for s in SCENARIO_NAMES for c in LAW_NAMES]
    assert pages == list(range(95, 104))


def test_verdicts_inside_one_tick_outside_and_the_error_both_ways_round():
    a = Axis(-2e-3, 6e-3, 2e-3, "m")
    assert a.verdict(-1e-3, 5e-3) == "inside"
    assert a.verdict(-3e-3, 5e-3) == "within one tick"
    assert a.verdict(-4.3e-3, 5e-3) == "outside"
    ext = {"error_m": [-5e-3, 1e-3], "u_dipper_pct": [-30.0, 30.0], "p_a_pa": [30e5, 150e5],
           "p_b_pa": [60e5, 251e5]}
    v = figure_verdicts("acceleration", "3smc", ext)
    assert v == {"error": "inside", "command": "inside", "pressure": "outside"}  # -e fits
    ext["p_b_pa"][1] = 249e5
    assert figure_verdicts("acceleration", "3smc", ext)["pressure"] == "within one tick"
    assert tuple(ext) == EXTREMES


def test_the_campaign_prints_the_figure_check():
    row = {"scenario": "progressive", "controller": "3smc",
           "extremes": {"error_m": [-6.81e-3, 4.21e-3], "u_dipper_pct": [-18.4, 38.9],
                        "p_a_pa": [38e5, 151e5], "p_b_pa": [64e5, 253e5]}}
    text = format_figure_table([row, {"scenario": "abrupt", "controller": "p"}])
    line = text.splitlines()[-1]
    assert line.split()[:3] == ["progressive", "3smc", "8.7"]
    assert "[-5, 10]" in line and "[-40, 60]" in line and line.rstrip().endswith("OUT")
    assert len(text.splitlines()) == 3      # a row without extremes is left out


def test_identify_finds_the_gain_that_fits_the_p_runs(tmp_path, monkeypatch):
    """With a plant whose P errors scale as 1/k (e = v / (K_P K_v)), the identified factor is
    the geometric mean of the ratios at k = 1; the other laws are run but not fitted."""
    at_one = {"acceleration": 0.77, "progressive": 0.86, "abrupt": 0.87}
    calls = []

    def fake(out, controllers, k, jobs, duration, options, progress=False):
        calls.append((tuple(controllers), k))
        rows = []
        for s in SCENARIO_NAMES:
            for c in controllers:
                scale = at_one[s] / k if c == "p" else 1.3 * k
                rows.append({"scenario": s, "controller": c, "status": "complete",
                             "rms_error_m": THESIS_TABLE_8_1[(s, c)].rms * scale,
                             "max_pressure_pa": 2e7,
                             "extremes": {"error_m": [-1e-3, 1e-3], "u_dipper_pct": [-1, 1],
                                          "p_a_pa": [1e6, 1e7], "p_b_pa": [1e6, 1e7]}})
        return rows

    monkeypatch.setattr(ident, "_campaign", fake)
    doc = ident.identify(tmp_path, xatol=1e-4)
    want = math.prod(at_one.values()) ** (1 / 3)
    assert doc["identified"] == pytest.approx(want, abs=1e-3)
    assert all(c == ("p",) for c, _ in calls[:-2])          # only P runs are fitted
    assert calls[-2:] == [(LAW_NAMES, 1.0), (LAW_NAMES, doc["identified"])]
    text = (tmp_path / "identify.md").read_text()
    assert f"{want:.3f}" in text and "data sheet" in text
    assert (tmp_path / "identify.json").exists()


def test_the_filter_test_of_section_7_3_3():
    """Figures 7.11/7.12: for a sinusoidal error the filter's sign estimates are right most of
    the time, more so with n = 20 than n = 5 (the acceleration sign of n = 5 flickers with the
    0.1 mm sensor), at the price of phase: the text's two statements."""
    from cosim.apps.analysis.smc import filter_on_sinusoid

    five, twenty = filter_on_sinusoid(5), filter_on_sinusoid(20)
    assert five["v_correct"] > 0.8 and twenty["v_correct"] > 0.9
    assert five["a_correct"] < 0.5 < 0.9 < twenty["a_correct"]
    assert twenty["v_lag_s"] > 3 * five["v_lag_s"] > 0.0
    assert set(twenty["s_v"].tolist()) <= {-1.0, 0.0, 1.0}


@pytest.mark.fmu
def test_sign_statistics_of_a_3smc_run(built, tmp_path):
    from cosim.apps.analysis.smc import sign_statistics
    from cosim.core.engine import run_cosim

    res = run_cosim("acceleration", "3smc", duration=3.0, ssp=built["ssp"])
    csv = res.write_csv(tmp_path / "acceleration_3smc.csv")
    st = sign_statistics(csv, "acceleration")
    assert st["rms_error_m"] == pytest.approx(res.metrics().rms, rel=1e-6)
    assert -1.5 <= st["w_in_ramps"] <= 2.5      # lambda - 2 ... lambda + 2
    assert 0.0 <= st["dde_agrees"] <= 1.0 and 0.0 <= st["de_agrees"] <= 1.0
    assert 3.0 < st["ripple_hz"] < 40.0 and st["max_pressure_pa"] > 1e6


def test_the_smc_command_names_a_folder_without_3smc_runs(tmp_path, capsys):
    from cosim.cli import main

    assert main(["smc", "--results", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no <scenario>_3smc.csv" in capsys.readouterr().err
