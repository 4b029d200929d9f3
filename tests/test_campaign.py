"""The thesis campaign: 9 full runs on the monolithic reference and through the FMUs.

The conclusion of Chapter 8 must hold on both, each reference RMS within a factor of 3 of
Table 8.1, and the co-simulation must agree with the reference run by run. Slow (about 9
minutes on 2 cores): marked ``slow``; CI runs it.
"""

import math

import pytest

from components.experiments import SCENARIOS
from components.metrics import THESIS_TABLE_8_1
from components.parameters.names import LAW_NAMES
from cosim.apps.agreement import default_integrator, judge, load_spread
from cosim.apps.campaign import format_table
from cosim.core.results import RunResult
from cosim.runs.campaign import run_campaign


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    rows = run_campaign("reference", out=out, progress=False)
    print("\n" + format_table(rows))
    return {(r["scenario"], r["controller"]): r for r in rows}, out


@pytest.fixture(scope="module")
def cosim_campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("cosim_campaign")
    rows = run_campaign("cosim", out=out, progress=False)
    print("\n" + format_table(rows))
    return {(r["scenario"], r["controller"]): r for r in rows}, out


@pytest.mark.slow
def test_all_nine_runs_finish_without_nan(campaign):
    rows, out = campaign
    assert len(rows) == 9
    for (s, c), r in rows.items():
        assert r["status"] == "complete" and r["error"] is None, (s, c, r["error"])
        assert r["sim_time_s"] == pytest.approx(SCENARIOS[s].duration)
        assert (out / f"{s}_{c}.csv").exists() and (out / f"{s}_{c}.png").exists()
        assert not RunResult.read_csv(out / f"{s}_{c}.csv").has_nan()
    assert (out / "summary.json").exists()


def assert_thesis_conclusion(rows):
    for s in SCENARIOS:
        rms = {c: rows[(s, c)]["rms_error_m"] for c in LAW_NAMES}
        # VFF-PI-HP best, 3SMC second, P worst by an order of magnitude
        assert rms["vff-pi-hp"] < rms["3smc"] < rms["p"], (s, rms)
        assert rms["p"] > 10.0 * rms["3smc"], (s, rms)
        # 3SMC is "close behind": nearer to VFF-PI-HP than to P (on a log scale)
        assert math.log(rms["3smc"] / rms["vff-pi-hp"]) < math.log(rms["p"] / rms["3smc"])


@pytest.mark.slow
def test_thesis_conclusion_holds(campaign):
    assert_thesis_conclusion(campaign[0])


@pytest.mark.slow
def test_each_rms_within_factor_3_of_table_8_1(campaign):
    rows, _ = campaign
    for key, r in rows.items():
        ratio = r["rms_error_m"] / THESIS_TABLE_8_1[key].rms
        assert 1 / 3 < ratio < 3, (key, ratio)


RUNS = [(s, c) for s in SCENARIOS for c in LAW_NAMES]
# The reference's own spread per run: its RMS and peak errors and dipper position at default,
# 10x and 100x tighter tolerances (python -m cosim agreement, cosim/apps/agreement.py). The
# quantised
# and, with 3SMC, switching loop moves by up to tenths of a millimetre when only the
# integrator's tolerances change, so each run is held to the larger of the fixed bounds and
# that spread.
SPREAD = load_spread()

# Runs where the co-simulation at its default 1 ms differs from the reference by more than the
# reference's own spread, and the measured differences they are held to instead (python -m cosim
# agreement and python -m cosim convergence; docs/results.md, "Co-simulation against the
# reference"). The convergence study shows what each is: abrupt/P's friction-limited stop after
# 16 s is the coupling's - 0.171 mm at 1 ms, agreeing at 0.5 ms; the 3SMC runs' dipper paths move
# by tenths of a millimetre whatever the physics step (1 to 1/8 ms) while the energy the coupling
# creates falls at first order: the switching law's chattering takes another, equally valid path
# on any perturbation. progressive/3SMC agrees with the CVODE reference (0.327 mm against its
# spread of 0.358 mm).
MEASURED = {   # run: (RMS difference, peak difference, position RMS difference in m) at 1 ms
    ("acceleration", "3smc"): (0.013, 0.063, 0.741e-3),
    ("abrupt", "p"): (0.0, 0.002, 0.171e-3),
    ("abrupt", "3smc"): (0.035, 0.042, 0.608e-3),
}
MARGIN = 1.5
"""How far a held run may move from its measured difference before the test says so (the
switching runs move by tens of percent with a last-bit change of their inputs)."""


@pytest.mark.slow
def test_the_measured_spread_is_of_this_reference(campaign):
    """The spread data was measured with the reference as it is: its default-tolerance runs
    are the campaign's (to round-off where the loop is smooth, within the measured spread
    where it switches: a last-digit difference of another CPU may move a 3SMC run as far as a
    tolerance change does); a stale file fails here."""
    assert SPREAD.get("integrator", "scipy") == default_integrator()
    rows, _ = campaign
    for (s, c), r in rows.items():
        sp = SPREAD["runs"][f"{s}/{c}"]
        assert sp["rms"][0] == pytest.approx(r["rms_error_m"],
                                             rel=max(1e-6, sp["rms_spread"])), (s, c)


@pytest.mark.slow
@pytest.mark.parametrize("key", RUNS, ids=[f"{s}-{c}" for s, c in RUNS])
def test_cosim_agrees_with_the_reference_within_its_own_spread(campaign, cosim_campaign, key):
    """RMS and peak error within max(5 %, the reference's spread); dipper position RMS
    difference within max(0.05 mm, the reference's spread) - or, for the runs of
    :data:`MEASURED`, within ``MARGIN`` times their measured differences, and still outside
    the spread (a run that starts to agree is then noticed)."""
    _, ref_out = campaign
    _, co_out = cosim_campaign
    s, c = key
    ref = RunResult.read_csv(ref_out / f"{s}_{c}.csv")
    co = RunResult.read_csv(co_out / f"{s}_{c}.csv")
    verdict = judge(co, ref, SPREAD["runs"][f"{s}/{c}"])
    if key not in MEASURED:
        assert verdict["ok"], verdict
        return
    d = verdict["difference"]
    rms, peak, pos = MEASURED[key]
    assert d["rms"] <= MARGIN * max(rms, 0.01) and d["peak"] <= MARGIN * max(peak, 0.01), d
    assert d["position_m"] <= MARGIN * pos, d
    assert not verdict["ok"], f"{s}/{c} now agrees with the reference: update MEASURED"


@pytest.mark.slow
def test_a_finer_physics_step_brings_the_friction_stop_into_agreement(campaign, tmp_path):
    """abrupt/P's difference is the 1 ms coupling's: with the drives, power unit, load and arm
    at 0.5 ms under the 1 kHz controller it agrees with the reference."""
    from cosim.core.engine import run_cosim
    from cosim.core.system import PHYSICS

    _, ref_out = campaign
    ref = RunResult.read_csv(ref_out / "abrupt_p.csv")
    co = run_cosim("abrupt", "p", steps={n: 5e-4 for n in PHYSICS})
    verdict = judge(co, ref, SPREAD["runs"]["abrupt/p"])
    assert verdict["ok"], verdict
    assert verdict["difference"]["position_m"] < 0.05e-3


@pytest.mark.slow
def test_thesis_conclusion_holds_in_the_cosimulation(cosim_campaign):
    assert_thesis_conclusion(cosim_campaign[0])


@pytest.mark.slow
def test_reference_trajectories_lie_inside_the_qp_limits(campaign, tmp_path):
    """Section 5.3's conclusion: each VFF-PI-HP trajectory stays within the valve and pump
    limits of the dipper (Figures 5.5-5.7), and the tool path inside the workspace."""
    from cosim.apps.analysis.report import load_runs, qp_analysis, workspace_analysis

    _, out = campaign
    runs = load_runs(out)
    doc = qp_analysis(tmp_path, runs)
    for scenario, t in doc["trajectories"].items():
        assert t["fraction_inside"] >= 0.99, (scenario, t)
        assert t["q_p_max_m3s"] <= doc["envelope"]["q_max"], (scenario, t)
    ws = workspace_analysis(tmp_path, runs)
    assert ws["area_m2"] > 0 and (tmp_path / "workspace.png").exists()
