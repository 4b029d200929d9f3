"""The thesis campaign on the monolithic reference: 9 full runs, the conclusion of Chapter 8.

Slow (about 7 minutes on 2 cores): marked ``slow``; CI runs it.
"""

import math

import pytest

from components.metrics import THESIS_TABLE_8_1
from cosim.campaign import format_table, run_campaign
from cosim.scenarios import CONTROLLERS, SCENARIOS


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    rows = run_campaign("reference", out=out, progress=False)
    print("\n" + format_table(rows))
    return {(r["scenario"], r["controller"]): r for r in rows}, out


@pytest.mark.slow
def test_all_nine_runs_finish_without_nan(campaign):
    rows, out = campaign
    assert len(rows) == 9
    for (s, c), r in rows.items():
        assert r["error"] is None, (s, c, r["error"])
        assert r["nan"] is False
        assert r["sim_time_s"] == pytest.approx(SCENARIOS[s].duration)
        assert (out / f"{s}_{c}.csv").exists() and (out / f"{s}_{c}.png").exists()
    assert (out / "summary.json").exists()


@pytest.mark.slow
def test_thesis_conclusion_holds(campaign):
    rows, _ = campaign
    for s in SCENARIOS:
        rms = {c: rows[(s, c)]["rms_error_m"] for c in CONTROLLERS}
        # VFF-PI-HP best, 3SMC second, P worst by an order of magnitude
        assert rms["vff-pi-hp"] < rms["3smc"] < rms["p"], (s, rms)
        assert rms["p"] > 10.0 * rms["3smc"], (s, rms)
        # 3SMC is "close behind": nearer to VFF-PI-HP than to P (on a log scale)
        assert math.log(rms["3smc"] / rms["vff-pi-hp"]) < math.log(rms["p"] / rms["3smc"])


@pytest.mark.slow
def test_each_rms_within_factor_3_of_table_8_1(campaign):
    rows, _ = campaign
    for key, r in rows.items():
        ratio = r["rms_error_m"] / THESIS_TABLE_8_1[key].rms
        assert 1 / 3 < ratio < 3, (key, ratio)
