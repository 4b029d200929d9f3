"""``python -m cosim analyze``: figures, strict JSON, error messages."""

from __future__ import annotations

import json

import pytest

from cosim.cli import main


def test_analyze_limits_only(tmp_path, capsys):
    assert main(["analyze", "--out", str(tmp_path), "--no-simulate"]) == 0
    doc = json.loads((tmp_path / "analysis.json").read_text())
    assert doc["qp"]["trajectories"] == {}
    for section in ("linear", "qp", "workspace"):
        for name in doc[section]["figures"]:
            assert (tmp_path / name).stat().st_size > 10_000, name
    assert "omega_n" in capsys.readouterr().out


def test_analyze_with_short_reference_runs(tmp_path):
    rc = main(["analyze", "--out", str(tmp_path), "--engine", "reference", "--duration", "0.3",
               "--no-progress"])
    assert rc == 0
    doc = json.loads((tmp_path / "analysis.json").read_text())
    traj = doc["qp"]["trajectories"]
    assert set(traj) == {"acceleration", "progressive", "abrupt"}
    for t in traj.values():
        assert 0.0 <= t["fraction_inside"] <= 1.0 and t["samples"] == 301  # 0..0.3 s
    assert (tmp_path / "qp_abrupt.png").exists()
    assert (tmp_path / "runs" / "summary.json").exists()


def test_analyze_names_missing_results(tmp_path, capsys):
    assert main(["analyze", "--out", str(tmp_path / "a"), "--results",
                 str(tmp_path / "nowhere")]) == 1
    err = capsys.readouterr().err
    assert "acceleration_vff-pi-hp.csv" in err and "python -m cosim campaign" in err


def test_analyze_uses_the_given_gains(tmp_path):
    assert main(["analyze", "--out", str(tmp_path), "--no-simulate", "--kp-p", "300"]) == 0
    doc = json.loads((tmp_path / "analysis.json").read_text())["linear"]
    assert doc["controllers"]["p"]["kp"] == 300.0
    # a lower P gain than the retuned one (10 dB) leaves more margin
    assert doc["retuned"]["p"]["kp"] > 300.0 and doc["margins"]["p"]["gm_db"] > 10.0


@pytest.mark.parametrize("argv, words", [
    (["--tool-mass", "-1"], "--tool-mass"),
    (["--duration", "0"], "--duration"),
    (["--ki", "-3"], "VffPiHpParams.ki"),
])
def test_analyze_rejects_bad_options(tmp_path, capsys, argv, words):
    assert main(["analyze", "--out", str(tmp_path), *argv]) == 2
    assert words in capsys.readouterr().err
