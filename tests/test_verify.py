"""``python -m cosim verify``: the open-loop step tests of section 3.2, run for real (shortened).

The checks are physical: the stepped cylinder moves the commanded way at the speed its valve's
flow allows, the held ones stay put, the valve opens only after its command delay, the start
is a static equilibrium, the pressures stay within the drives' and the pump's limits.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from components.mechanics import stroke_to_joint, tool_point
from components.parameters.hydraulics import (
    VERIFICATION_COMMAND_DELAYS,
    PowerUnitParams,
    verification_drive_params,
)
from components.parameters.mechanics import ArmParams, PalletParams
from components.parameters.names import CYLINDERS
from cosim.apps.verify import (
    BAR,
    POSTURES,
    STEP_TESTS,
    Axis,
    OpenLoopRig,
    run_verification,
)
from cosim.cli import main
from cosim.core.system import COUPLING_ORDER

DURATION = 1.6   # s: 1.1 s after the step, past the pressure transients of every test


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    return run_verification(tmp_path_factory.mktemp("verify"), duration=DURATION)


@pytest.fixture(params=list(STEP_TESTS))
def run(request, doc):
    return doc["results"][request.param]


def test_tests_are_the_thesis_steps():
    # section 3.2: 20 % boom, 40 % dipper, 75 % extender, 50 % bucket; delays 35/34/40/37 ms
    assert [(t.cylinder, abs(t.command)) for t in STEP_TESTS.values()] == [
        ("boom", 20.0), ("dipper", 40.0), ("extender", 75.0), ("bucket", 50.0)]
    for t in STEP_TESTS.values():
        assert t.command_delay == VERIFICATION_COMMAND_DELAYS[t.cylinder]
        assert t.thesis.time_axis[1] - t.thesis.time_axis[0] == pytest.approx(t.duration)
        assert all(s for s in t.posture.sources) and t.command_source


def test_postures_are_those_of_the_text():
    lo, hi = zip(*ArmParams().valid_range, strict=True)
    for p in POSTURES.values():
        assert all(a <= x <= b for a, x, b in zip(lo, p.strokes, hi, strict=True))
        assert tool_point(p.strokes)[1] > PalletParams().ground_y   # tool above the ground
    # dipper and bucket tests: every other cylinder retracted (within 10 mm of its stop)
    for name in ("dipper", "bucket"):
        assert max(POSTURES[name].strokes) <= 0.01
    # extender test: the extender axis -n2 = (sin phi2, -cos phi2) is horizontal, outwards
    q = stroke_to_joint(POSTURES["extender"].strokes)
    phi2 = q[0] + q[1]
    assert math.degrees(phi2) == pytest.approx(90.0, abs=0.5)
    assert math.sin(phi2) > 0.99


def test_rig_steps_in_the_coupling_order_of_the_system():
    rig = OpenLoopRig(POSTURES["dipper"].strokes)
    assert rig.order == tuple(n for n in COUPLING_ORDER if n in (*CYLINDERS, "hpu", "arm"))
    assert rig.order.index("arm") > rig.order.index("hpu") > max(
        rig.order.index(c) for c in CYLINDERS)


def test_start_is_static_equilibrium(run):
    rec, _ = run
    i = rec.test.index
    k0 = int(round(rec.test.t_step / 1e-3))
    # at rest up to the step: no motion beyond creep, pressures of a centred valve holding the
    # arm's static load (p_a + p_b = p_s), supply at its set pressure
    assert np.abs(rec.x[:k0] - rec.x[0]).max() < 5e-5
    assert np.abs(rec.v[:k0]).max() < 1e-4
    assert rec.p_a[0] + rec.p_b[0] == pytest.approx(np.full(4, rec.p_s[0]), abs=1.0)
    assert rec.p_s[0] == pytest.approx(PowerUnitParams().p_cmd)
    assert np.all(rec.x_v[:k0] == 0.0)
    assert rec.u[k0 - 1, i] == 0.0 and rec.command[k0 - 1] == 0.0


def test_valve_opens_after_its_command_delay(run):
    rec, _ = run
    test = rec.test
    i = test.index
    drive = verification_drive_params(test.cylinder)
    dead = test.t_step + test.command_delay + drive.valve.spool.delay
    before = rec.t < dead - 1.5e-3
    assert np.all(rec.x_v[before, i] == 0.0)
    after = rec.t > dead + 0.1
    target = rec.u[-1, i]
    assert np.sign(target) == np.sign(test.command)
    assert rec.x_v[after, i] == pytest.approx(target, abs=0.05 * abs(target))
    if test.cylinder == "boom":   # Uref 20 % through the dead-band compensation of eq. B.9
        assert target == pytest.approx(20.0 + drive.valve.dead_band)
    else:
        assert target == test.command


def test_stepped_cylinder_moves_as_its_valve_flow_allows(run):
    rec, m = run
    test = rec.test
    i = test.index
    drive = rec.drives[i]
    v = m["x"].level
    assert np.sign(v) == np.sign(test.command) and abs(v) > 0.05
    assert np.sign(rec.x[-1, i] - rec.x[0, i]) == np.sign(test.command)
    # the piston speed is what the valve lets in on one side and out on the other (quasi-static
    # continuity, the compressed volume small against the displaced one)
    assert m["v_valve_a"] == pytest.approx(v, rel=0.03)
    assert m["v_valve_b"] == pytest.approx(v, rel=0.03)
    # never more than the pump delivers into the inflow chamber
    inflow = drive.area_a if v > 0 else drive.area_b
    assert abs(v) * inflow <= PowerUnitParams().q_max * 1.01


def test_held_cylinders_stay_put(run):
    _, m = run
    assert max(m["held_drift"].values()) < 2e-3


def test_pressures_stay_within_the_limits(run):
    rec, m = run
    dp = rec.drives[0].params
    for arr in (rec.p_a, rec.p_b):
        assert arr.min() >= dp.p_floor - 1.0
        assert arr.max() <= dp.p_relief
    assert rec.p_s.min() > 50 * BAR
    assert rec.p_s.max() < PowerUnitParams().p_relief + 10 * BAR
    # the transient settles within the run into the 10 bar band
    for key in ("p_a", "p_b", "p_s"):
        assert m[key].settling is not None and m[key].settling < DURATION - rec.test.t_step


def test_dipper_step_asks_more_than_the_pump_gives(doc):
    # 40 % of the 100 l/min 4WRTE at ~100 bar over the land needs about 180 l/min: the pump
    # (145 l/min, eq. 2.48) saturates and the supply pressure sags; the 20 % boom step needs
    # about 90 l/min and the supply recovers to its set pressure
    _, dip = doc["results"]["dipper"]
    _, boom = doc["results"]["boom"]
    assert dip["q_pump_max"] == pytest.approx(PowerUnitParams().q_max, rel=1e-3)
    assert dip["p_s"].level < PowerUnitParams().p_cmd - 20 * BAR
    assert boom["q_pump_max"] < 0.9 * PowerUnitParams().q_max
    assert boom["p_s"].level == pytest.approx(PowerUnitParams().p_cmd, abs=3 * BAR)


def test_files_and_table(doc, capsys):
    files = {p.name: p for p in doc["files"]}
    for name in STEP_TESTS:
        assert files[f"verify_{name}.png"].stat().st_size > 20_000
        with open(files[f"verify_{name}.csv"]) as fh:
            r = list(csv.DictReader(fh))
        assert len(r) == int(round(DURATION / 1e-3)) + 1
        assert {"t", "command", f"x_{name}", f"p_a_{name}", "p_s"} <= set(r[0])
    assert files["verify_supply.png"].stat().st_size > 20_000
    with open(files["verification.csv"]) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 * len(STEP_TESTS)
    # the table's "ours" is what the run measured
    _, m = doc["results"]["dipper"]
    row = next(r for r in rows if r["test"].startswith("dipper") and r["signal"] == "P_B")
    assert float(row["level"]) == pytest.approx(m["p_b"].level / BAR)
    assert row["inside_axis"] == Axis(4e6, 16e6, 2e6).verdict(m["p_b"].lo, m["p_b"].hi)
    md = files["verification.md"].read_text()
    assert md.startswith("| test | signal | thesis |") and "Figure 3.13" in md


def test_axis_verdict():
    a = Axis(0.0, 10e6, 5e6)
    assert a.verdict(1e6, 9e6) == "inside"
    assert a.verdict(1e6, 12e6) == "within one tick"
    assert a.verdict(-6e6, 9e6) == "outside"


def test_cli_runs_one_test(tmp_path, capsys):
    assert main(["verify", "--out", str(tmp_path / "v"), "--test", "bucket",
                 "--duration", "0.8"]) == 0
    out = capsys.readouterr().out
    assert "| bucket +50 %" in out and "Figure 3.11" in out and "| dipper" not in out
    assert (tmp_path / "v" / "verification.csv").exists()
    assert (tmp_path / "v" / "verify_bucket.png").exists()


@pytest.mark.parametrize("argv, words", [
    (["--duration", "0.4"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "-1"], "--duration"),
])
def test_cli_rejects_bad_duration(tmp_path, capsys, argv, words):
    assert main(["verify", "--out", str(tmp_path), *argv]) == 2
    assert words in capsys.readouterr().err


def test_cli_rejects_an_out_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["verify", "--out", str(f), "--duration", "0.6"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(f) in err


def test_cli_rejects_an_unknown_test(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["verify", "--out", str(tmp_path), "--test", "stick"])
    assert exc.value.code == 2
    assert "--test" in capsys.readouterr().err


def test_settings_change_the_rig(tmp_path, capsys):
    """--set acts on the step tests: a smaller valve gain makes the dipper step slower."""
    from cosim.apps.verify import run_step_test

    test = STEP_TESTS["dipper"]
    base = run_step_test(test, 1.2)
    slow = run_step_test(test, 1.2, {"dipper": {"k_a_scale": 0.5}})
    i = test.index
    travel = [r.columns()["x_dipper"][-1] - r.columns()["x_dipper"][0] for r in (base, slow)]
    assert 0.3 * travel[0] < travel[1] < 0.7 * travel[0]
    assert main(["verify", "--out", str(tmp_path), "--test", "dipper", "--duration", "0.8",
                 "--set", "ctrl.gain_scale=2"]) == 2
    assert "the step tests have no 'ctrl'" in capsys.readouterr().err
    assert i == CYLINDERS.index("dipper")
