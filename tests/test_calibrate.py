"""Calibration (Appendix C scheme) on synthetic data of known friction and mass.

The data are made by the component-level rig itself (the dipper step test of section 3.2)
with known viscous friction, Stribeck (static) friction and mass, then noise and the 0.1 mm
quantisation of the position sensor; the fit runs ``differential_evolution`` with its
population evaluated on a real LocalCluster of 2 worker processes. It must find the viscous
friction and the mass within 5 % and name the static friction, which an open-loop step at
speed does not excite, as not identifiable.
"""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from cosim.calibrate import (
    Bound,
    CalibrationError,
    calibrate,
    parse_bound,
    read_measurement,
    synthesise,
)
from cosim.parameters import read_parameter_file
from cosim.system import check_overrides

B, M, FS = 95889.0, 312.5, 17700.0          # Table C.5 values (the settings' defaults)
TRUTH = {"arm": {"b_dipper": 1.1 * B, "mass_dipper": 0.9 * M, "fs_dipper": 1.1 * FS}}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = synthesise("dipper", TRUTH, 0.9, sigma_x=5e-5, sigma_p=1e5, resolution=1e-4, seed=1)
    path = d.write_csv(tmp_path_factory.mktemp("data") / "dipper_step.csv")
    return path


def test_the_synthetic_stroke_is_quantised_to_the_sensor_resolution(data):
    m = read_measurement(data, "dipper")
    q = m.stroke / 1e-4
    assert np.allclose(q, np.round(q), atol=1e-6)
    assert m.stroke[-1] - m.stroke[0] > 0.05       # the dipper moved after the step at 0.5 s
    assert set(np.unique(m.command)) == {0.0, 40.0}


@pytest.mark.slow          # about 40-70 s on 2 shared cores: some 100 rig runs of 0.9 s
def test_friction_and_mass_are_fitted_within_5_percent(data, tmp_path):
    bounds = [Bound("arm.b_dipper", 0.75 * B, 1.25 * B),
              Bound("arm.mass_dipper", 0.75 * M, 1.25 * M),
              Bound("arm.fs_dipper", 0.75 * FS, 1.25 * FS)]
    doc = calibrate(read_measurement(data, "dipper"), bounds, tmp_path, sigma_x=1e-4,
                    sigma_p=1e5, maxiter=7, popsize=4, seed=0, workers=2)
    fit = doc["fitted"]
    for name in ("b_dipper", "mass_dipper"):
        e = fit[f"arm.{name}"]
        assert e["identifiable"], e
        assert e["value"] == pytest.approx(TRUTH["arm"][name], rel=0.05)
    fs = fit["arm.fs_dipper"]
    assert not fs["identifiable"] and "does not determine it" in fs["reason"]
    assert 0.5 < doc["best"] < 1.5                  # the noise level: reduced chi-square ~ 1
    best = [h["best"] for h in doc["history"]]
    assert len(best) == doc["generations"] and best == sorted(best, reverse=True)
    assert best[-1] < best[0]
    # the parameter file goes straight into a campaign
    params = read_parameter_file(tmp_path / "fitted.toml")
    assert params["arm"]["b_dipper"] == pytest.approx(fit["arm.b_dipper"]["value"])
    check_overrides(params, "progressive", "3smc")
    with open(tmp_path / "history.csv") as f:
        assert len(list(csv.reader(f))) == doc["generations"] + 1
    assert json.loads((tmp_path / "calibration.json").read_text())["test"] == "dipper"
    assert (tmp_path / "fit.png").stat().st_size > 0


@pytest.mark.parametrize("text", ["arm.b_dipper=1:0", "b_dipper=1:2", "arm.b_dipper=1",
                                  "arm.b_dipper=a:b"])
def test_bad_bounds_are_refused(text):
    with pytest.raises(CalibrationError):
        parse_bound(text)


def test_bad_data_and_parameters_are_refused_before_anything_runs(data, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,command,stroke\n0,0,0.01\n")
    with pytest.raises(CalibrationError, match="missing column"):
        read_measurement(bad, "dipper")
    with pytest.raises(CalibrationError, match="--test"):
        read_measurement(data, "shovel")
    proc = subprocess.run([sys.executable, "-m", "cosim", "calibrate", "--data", str(data),
                           "--fit", "arm.nope=1:2", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "nope" in proc.stderr, proc.stderr
    assert not (tmp_path / "x" / "calibration.json").exists()
