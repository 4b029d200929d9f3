"""python -m cosim calibrate: data reading, ranges, objective, and a fit of synthetic step
responses on a real Dask LocalCluster (Appendix C scheme)."""

import json
import math

import numpy as np
import pytest

from cosim.apps.calibrate import (
    NOISE_P,
    CalibrationError,
    Measured,
    Objective,
    default_range,
    parse_fit,
    synthetic,
)
from cosim.apps.verify import rig_parameters
from cosim.cli import main
from cosim.core.parameters import read_parameter_file

pytest.importorskip("dask.distributed")

B_DIPPER, M_DIPPER = 95889.0, 312.5            # the present settings (Table C.5)
TRUTH = {"arm": {"b_dipper": B_DIPPER * 1.15, "mass_dipper": M_DIPPER * 0.95}}
# four short steps (fractions of the section 3.2 dipper step of 40 %), 1.1 s in all
STEPS = [(0.05, 1.0), (0.45, 0.0), (0.65, -0.6), (0.95, 0.0)]


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows)
                    + "\n")
    return path


def test_read_csv_resamples_onto_the_1_ms_grid(tmp_path):
    # 2 ms samples: the command is held from each sample on, the stroke interpolated
    f = _write(tmp_path / "d.csv", ["t", "command", "x"],
               [(0.0, 0.0, 0.10), (0.002, 40.0, 0.12), (0.004, 40.0, 0.16)])
    d = Measured.read_csv(f, "dipper")
    assert d.t == pytest.approx([0.0, 0.001, 0.002, 0.003, 0.004])
    assert d.command.tolist() == [0.0, 0.0, 40.0, 40.0, 40.0]
    assert d.x == pytest.approx([0.10, 0.11, 0.12, 0.14, 0.16])
    assert not d.has_pressures


def test_read_csv_takes_the_verify_columns(tmp_path):
    f = _write(tmp_path / "v.csv", ["t", "command", "x_boom", "x_dipper", "p_a_dipper",
                                    "p_b_dipper"],
               [(0.0, 0.0, 0.01, 0.2, 1e6, 2e6), (0.001, 5.0, 0.01, 0.21, 1.1e6, 2.1e6)])
    d = Measured.read_csv(f, "dipper")
    assert d.x.tolist() == [0.2, 0.21] and d.has_pressures and d.p_b[1] == 2.1e6


@pytest.mark.parametrize("header,rows,match", [
    (["t", "command"], [(0, 0), (0.001, 1)], "no column 'x_dipper' or 'x'"),
    (["t", "command", "x"], [(0, 0, 0.1), (0.001, "abc", 0.1)], "row 3, column 'command'"),
    (["t", "command", "x"], [(0, 0, 0.1), (0.001, 0, "nan")], "row 3, column 'x'.*not finite"),
    (["t", "command", "x"], [(0, 0, 0.1), (0.002, 0, 0.1), (0.001, 0, 0.1)],
     "time must increase; row 4"),
    (["t", "command", "x", "p_a"], [(0, 0, 0.1, 1e6), (0.001, 0, 0.1, 1e6)], "both chamber"),
])
def test_bad_data_names_file_row_and_column(tmp_path, header, rows, match):
    f = _write(tmp_path / "bad.csv", header, rows)
    with pytest.raises(CalibrationError, match=match):
        Measured.read_csv(f, "dipper")


def test_default_ranges_are_eq_c2_of_tables_c1_c3():
    assert default_range("b_dipper", B_DIPPER) == pytest.approx((40000.0, 120000.0))
    assert default_range("mass_bucket", 213.0) == pytest.approx((172.8, 259.2))
    # the thesis' own boom B (Table C.6, 19722) lies outside 2000 +- 50 %: widened to hold it
    assert default_range("b_boom", 19722.0) == pytest.approx((1000.0, 19722.0))
    fit = parse_fit([], "dipper")
    assert list(fit) == ["arm.b_dipper", "arm.fc_dipper", "arm.fs_dipper", "arm.c1_dipper",
                         "arm.mass_dipper"]
    assert parse_fit(["dipper.k_a_scale=0.5:1.5"], "dipper") == {"dipper.k_a_scale": (0.5, 1.5)}


@pytest.mark.parametrize("item,match", [
    ("b_dipper", "INSTANCE.NAME"),
    ("arm.b_diper", "arm has no setting 'b_diper'"),
    ("ctrl.gain_scale", "settings of arm and the drives"),
    ("arm.b_dipper=5:1", "LO < HI"),
    ("dipper.command_delay=x:1", "LO < HI"),
])
def test_bad_fit_names_itself(item, match):
    with pytest.raises(CalibrationError, match=match):
        parse_fit([item], "dipper")


def test_objective_is_the_noise_level_at_the_truth_and_rises_away_from_it():
    data = synthetic("dipper", TRUTH, steps=STEPS, duration=1.1, seed=3)
    obj = Objective(data, ("arm.b_dipper", "arm.mass_dipper"))
    truth = [TRUTH["arm"]["b_dipper"], TRUTH["arm"]["mass_dipper"]]
    # residuals normalised by their noise: quantisation and pressure noise give J ~ 1
    assert obj(truth) == pytest.approx(1.0, abs=0.15)
    assert obj([truth[0] * 1.05, truth[1]]) > 2 * obj(truth)
    assert obj([truth[0], truth[1] * 0.95]) > 2 * obj(truth)
    # the stroke alone (eq. C.1 as the thesis): still minimal at the truth
    stroke = Objective(data, obj.names, weight_pressure=0.0)
    assert stroke(truth) < stroke([B_DIPPER, M_DIPPER])


def test_synthetic_noise_and_quantisation():
    clean = synthetic("dipper", TRUTH, steps=STEPS, duration=1.1, noise_p=1e-9, resolution=0)
    noisy = synthetic("dipper", TRUTH, steps=STEPS, duration=1.1, seed=1)
    q = noisy.x / 0.1e-3
    assert np.allclose(q, np.round(q))                              # 0.1 mm steps
    assert np.std(noisy.p_a - clean.p_a) == pytest.approx(NOISE_P, rel=0.1)
    assert abs(noisy.x - clean.x).max() <= 0.05e-3 + 1e-12


@pytest.mark.slow
def test_calibration_on_a_local_dask_cluster_recovers_the_truth(tmp_path):
    """Synthetic responses with known viscous friction and mass, the rig's quantisation and
    pressure noise; fitted from the Table C.2 ranges by differential evolution on a
    LocalCluster of 2 worker processes through the command line. Each parameter is within 5 %
    of the truth or named non-identifiable with its reason; the extender's friction, which a
    dipper step does not move, must be named."""
    data = synthetic("dipper", TRUTH, steps=STEPS, duration=1.1, seed=7)
    csv = data.write_csv(tmp_path / "measured.csv")
    out = tmp_path / "cal"
    rc = main(["calibrate", "--link", "dipper", "--data", str(csv), "--out", str(out),
               "--fit", "arm.b_dipper", "--fit", "arm.mass_dipper", "--fit", "arm.b_extender",
               "--popsize", "5", "--maxiter", "7", "--seed", "1", "--workers", "2",
               "--no-progress"])
    assert rc == 0
    doc = json.loads((out / "calibration.json").read_text())
    ident = doc["identifiability"]
    truth = {"arm.b_dipper": TRUTH["arm"]["b_dipper"], "arm.mass_dipper":
             TRUTH["arm"]["mass_dipper"], "arm.b_extender": 21740.0}
    for name, value in doc["fitted"].items():
        close = abs(value / truth[name] - 1) <= 0.05
        assert close or (not ident[name]["identified"] and ident[name]["reason"]), (
            name, value, truth[name], ident[name])
    assert ident["arm.b_dipper"]["identified"] and ident["arm.mass_dipper"]["identified"]
    assert not ident["arm.b_extender"]["identified"]
    assert "hardly depend" in ident["arm.b_extender"]["reason"]
    # every evaluation is in the history; the fitted file is a parameter file the rig takes
    history = (out / "history.csv").read_text().splitlines()
    assert len(history) - 1 == doc["settings"]["evaluations"] >= 5 * 3
    params = read_parameter_file(out / "fitted.toml")
    assert params["arm"]["b_dipper"] == pytest.approx(doc["fitted"]["arm.b_dipper"])
    rig_parameters(params)
    assert (out / "fit.png").stat().st_size > 0 and (out / "convergence.png").exists()
    assert math.isfinite(doc["objective"]) and doc["objective"] < doc["objective_start"]


def test_command_errors_name_the_option(tmp_path, capsys):
    assert main(["calibrate", "--link", "dipper", "--out", str(tmp_path)]) == 2
    assert "--data" in capsys.readouterr().err
    assert main(["calibrate", "--link", "dipper", "--popsize", "0",
                 "--data", "x.csv"]) == 2
    assert "--popsize must be >= 1" in capsys.readouterr().err
    assert main(["calibrate", "--link", "dipper", "--data", str(tmp_path / "missing.csv"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "missing.csv: cannot read it" in capsys.readouterr().err
    assert main(["calibrate", "--link", "dipper", "--x0", "0.1,0.2",
                 "--data", "x.csv"]) == 2
    assert "--x0 expects four strokes" in capsys.readouterr().err


def test_synthetic_command_writes_data_the_fit_reads(tmp_path):
    f = tmp_path / "syn.csv"
    assert main(["calibrate", "--link", "bucket", "--synthetic", str(f),
                 "--set", "arm.b_bucket=40000"]) == 0
    d = Measured.read_csv(f, "bucket")
    assert d.has_pressures and d.command.max() == pytest.approx(50.0)


def test_without_dask_the_command_says_what_to_install(tmp_path, capsys, monkeypatch):
    import importlib.util

    import cosim.apps.calibrate as cal
    import cosim.apps.study as study

    f = synthetic("dipper", steps=STEPS, duration=0.3).write_csv(tmp_path / "d.csv")
    real = importlib.util.find_spec
    monkeypatch.setattr(cal.importlib.util, "find_spec",
                        lambda name, *a: None if name == "distributed" else real(name, *a))
    assert main(["calibrate", "--link", "dipper", "--data", str(f), "--out",
                 str(tmp_path / "c")]) == 2
    assert "pip install 'backhoe-cosim[study]'" in capsys.readouterr().err
    monkeypatch.setattr(study, "missing_study_packages", lambda: ["pyarrow"])
    assert main(["study", "montecarlo", "--samples", "1", "--out", str(tmp_path / "s")]) == 2
    assert "studies need pyarrow" in capsys.readouterr().err


def test_the_fit_is_never_worse_than_its_start(tmp_path):
    """One generation of two: the start values (here the truth) are in the population."""
    from cosim.apps.calibrate import calibrate

    data = synthetic("dipper", steps=STEPS, duration=0.6, seed=2)
    cal = calibrate(data, {"arm.b_dipper": (4e4, 1.2e5)}, popsize=2, maxiter=1,
                    check_identifiability=False)
    assert cal.objective <= cal.objective_start
