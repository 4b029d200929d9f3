"""Parameters as data: settings tables, builders, FMU parameters, both engines, files, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description

from components.controllers import make_controller
from components.errors import ParameterError
from components.parameters.hydraulics import drive_params
from components.parameters.settings import (
    ARM_SETTINGS,
    CONTROL_SETTINGS,
    DRIVE_SETTINGS,
    LOAD_SETTINGS,
    POWER_UNIT_SETTINGS,
    arm_from_settings,
    control_from_settings,
    drive_from_settings,
    load_params_from_settings,
    power_unit_from_settings,
)
from cosim.core.parameters import (
    ParameterFileError,
    collect,
    parse_assignment,
    read_parameter_file,
    write_parameter_file,
)
from cosim.core.system import check_overrides, expand_groups, run_parameters
from cosim.reference import ReferenceSimulation

FMU_TABLES = {"DipperDrive": DRIVE_SETTINGS, "BackhoeMechanics": ARM_SETTINGS,
              "Controller": CONTROL_SETTINGS, "Payload": LOAD_SETTINGS,
              "HydraulicPowerUnit": POWER_UNIT_SETTINGS}


@pytest.mark.parametrize("fmu_type", list(FMU_TABLES))
def test_every_setting_is_a_parameter_of_its_fmu(built, fmu_type):
    md = read_model_description(str(built[fmu_type]))
    variables = {v.name: v for v in md.modelVariables}
    for name, s in FMU_TABLES[fmu_type].items():
        v = variables[name]
        assert v.causality == "parameter", name
        assert v.type == s.kind, name
        if s.kind == "Real":
            assert float(v.start) == pytest.approx(s.default, rel=1e-15), name
            assert v.unit == (s.unit or "1"), name
        elif s.kind == "Integer":
            assert int(v.start) == s.default
        else:
            assert v.start == s.default


def test_defaults_build_the_thesis_sets():
    for d in ("boom", "dipper", "extender", "bucket"):
        assert drive_from_settings(d) == drive_params(d)
    from components.parameters.control import law_params
    from components.parameters.hydraulics import PowerUnitParams
    from components.parameters.mechanics import ArmParams

    assert arm_from_settings() == ArmParams()
    assert power_unit_from_settings() == PowerUnitParams()
    for law in ("p", "vff-pi-hp", "3smc"):
        for sc in ("acceleration", "progressive", "abrupt"):
            assert control_from_settings(law, sc) == law_params(law, sc)


def test_each_setting_changes_its_field():
    base = drive_params("dipper")
    d = drive_from_settings("dipper", k_a_scale=0.77, eps_air_scale=2.0, beta_fluid=1.5e9,
                            c_leak_scale=3.0, command_delay=0.034)
    assert d.valve.k_a == pytest.approx(0.77 * base.valve.k_a)
    assert d.fluid.eps_air == pytest.approx(2 * base.fluid.eps_air)
    assert d.fluid.beta_fluid == 1.5e9
    assert d.cylinder.c_leak == pytest.approx(3 * base.cylinder.c_leak)
    assert d.valve.command_delay == 0.034
    a = arm_from_settings(b_dipper=1.0, fc_boom=2.0, fs_bucket=3.0, c1_extender=0.5,
                          mass_bucket=300.0, max_substep=5e-4)
    assert (a.friction[1].B, a.friction[0].Fc, a.friction[3].Fs, a.friction[2].c1) == (
        1.0, 2.0, 3.0, 0.5)
    assert a.mass.m4 == 300.0 and a.integration.max_substep == 5e-4
    v = control_from_settings("vff-pi-hp", "acceleration", gain_scale=0.5, kff_scale=0.8,
                              position_resolution=1e-5)
    ref = control_from_settings("vff-pi-hp", "acceleration")
    assert (v.kp, v.ki) == (0.5 * ref.kp, 0.5 * ref.ki)
    assert (v.kffp, v.kffn) == pytest.approx((0.8 * ref.kffp, 0.8 * ref.kffn))
    assert v.position_resolution == 1e-5
    s = control_from_settings("3smc", smc_lambda=0.3, smc_lambda_on="dde", smc_filter="law",
                              smc_n_filter=5, gain_scale=2.0)
    assert (s.lam, s.lambda_on, s.filter, s.n_filter, s.alpha) == (0.3, "dde", "law", 5, 4e4)
    assert load_params_from_settings("pallet", pallet_mass=300.0).mass == 300.0
    assert load_params_from_settings("chain", chain_density=10.0).density == 10.0
    assert load_params_from_settings("none") is None
    assert power_unit_from_settings(p_cmd=150e5).p_cmd == 150e5


@pytest.mark.parametrize("call, text", [
    (lambda: drive_from_settings("dipper", k_a=1.0), "dipper: no setting 'k_a'"),
    (lambda: drive_from_settings("dipper", k_a_scale=-1.0), "dipper.k_a_scale = -1.0"),
    (lambda: power_unit_from_settings(p_cmd=300e5), "hpu: PowerUnitParams: need p_cmd <"),
    (lambda: arm_from_settings(mass_boom="heavy"), "arm.mass_boom = 'heavy'"),
    (lambda: control_from_settings("3smc", smc_n_filter=2.5), "ctrl.smc_n_filter = 2.5"),
    (lambda: control_from_settings("3smc", smc_filter="all"), "ctrl.smc_filter = 'all'"),
    (lambda: power_unit_from_settings(p_cmd=float("nan")), "hpu.p_cmd = nan"),
])
def test_bad_settings_name_themselves(call, text):
    with pytest.raises(ParameterError, match=text.replace(".", r"\.").replace("(", r"\(")):
        call()


def test_groups_and_run_overrides():
    ov = expand_groups({"drives": {"k_a_scale": 0.8}, "dipper": {"k_a_scale": 0.77}})
    assert ov["boom"] == {"k_a_scale": 0.8} and ov["dipper"] == {"k_a_scale": 0.77}
    p = run_parameters("abrupt", "3smc", {"drives": {"eps_air_scale": 2.0},
                                         "arm": {"x0_boom": 0.01}})
    assert p["bucket"] == {"eps_air_scale": 2.0}
    assert p["arm"]["x0_boom"] == 0.01 and p["ctrl"] == {"law": "3smc", "scenario": "abrupt"}
    with pytest.raises(ParameterError, match="ctrl.law is set by the run"):
        check_overrides({"ctrl": {"law": "p"}}, "abrupt", "3smc")
    with pytest.raises(ParameterError, match="no instance 'pump'"):
        check_overrides({"pump": {"p_cmd": 1e7}}, "abrupt", "3smc")
    with pytest.raises(ParameterError, match="not a setting of the reference engine"):
        check_overrides({"dipper": {"h_max": 1e-4}}, "abrupt", "3smc", "reference")
    assert check_overrides({"dipper": {"h_max": 1e-4}}, "abrupt", "3smc", "cosim")
    with pytest.raises(ParameterError, match=r"arm.x0_dipper = 0.9 m: outside"):
        check_overrides({"arm": {"x0_dipper": 0.9}}, "abrupt", "3smc")


def test_parameter_files_and_assignments(tmp_path):
    f = tmp_path / "p.toml"
    written = {"dipper": {"k_a_scale": 0.77, "command_delay": 0.0},
               "ctrl": {"smc_lambda_on": "dde", "smc_n_filter": 8}}
    write_parameter_file(f, written, header="a reading\nand another line")
    assert read_parameter_file(f) == written
    got = collect([f], ["dipper.k_a_scale=0.9", "drives.eps_air_scale=2",
                        "ctrl.smc_filter=law", "ctrl.smc_lambda_on='e'"])
    assert got["dipper"]["k_a_scale"] == 0.9 and got["drives"] == {"eps_air_scale": 2}
    assert got["ctrl"] == {"smc_lambda_on": "e", "smc_n_filter": 8, "smc_filter": "law"}
    for bad in ("dipper.k_a_scale", "k_a_scale=1", "dipper.=1", ".x=1", "dipper.k a=1"):
        with pytest.raises(ParameterFileError, match="--set expects INSTANCE.NAME=VALUE"):
            parse_assignment(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[dipper\nk_a_scale = 1\n")
    with pytest.raises(ParameterFileError, match="broken.toml: not valid TOML"):
        read_parameter_file(broken)
    flat = tmp_path / "flat.toml"
    flat.write_text("k_a_scale = 1\n")
    with pytest.raises(ParameterFileError, match=r"'k_a_scale' must be a table \[k_a_scale\]"):
        read_parameter_file(flat)
    with pytest.raises(ParameterFileError, match="cannot read it"):
        read_parameter_file(tmp_path / "missing.toml")


def test_smc_readings_change_the_law():
    """lambda on another sign changes the command; the 'law' filter holds it between the
    filter's samples."""
    x_hold = [0.1, 0.5, 0.02, 0.3]
    errs = 1e-3 * np.sin(np.linspace(0, 6, 64)) + 2e-3
    out = {}
    for key, settings in (("e", {}), ("dde", {"smc_lambda_on": "dde"}),
                          ("de", {"smc_lambda_on": "de"}), ("law", {"smc_filter": "law"})):
        c = make_controller("3smc", control_from_settings("3smc", **settings), x_hold=x_hold)
        c.reset(x_hold)
        out[key] = np.array([c.step(0.5, 0.0, [0.1, 0.5 + e, 0.02, 0.3], 0.0, 0.0, 200e5)[1]
                             for e in errs])
    assert not np.allclose(out["e"], out["dde"]) and not np.allclose(out["e"], out["de"])
    law = out["law"]
    changes = np.flatnonzero(np.diff(law) != 0.0) + 1
    assert len(changes) >= 4 and np.all((changes + 1) % 8 == 0)   # the 8th, 16th ... sample


def test_same_settings_same_effect_on_both_engines(built):
    """A reading set on the command line acts the same on the FMUs and on the reference."""
    from cosim.core.engine import run_cosim

    ov = {"dipper": {"k_a_scale": 0.77}, "arm": {"b_dipper": 150000.0}}
    res = {}
    for key, params in (("default", None), ("set", ov)):
        res["cosim", key] = run_cosim("progressive", "p", duration=2.0, ssp=built.ssp,
                                      parameters=params)
        res["reference", key] = ReferenceSimulation("progressive", "p", duration=2.0,
                                                    parameters=params).run()
    for r in res.values():
        assert r.error is None
    rms = {k: r.metrics().rms for k, r in res.items()}
    # the setting took effect (a slower dipper lags more) ...
    assert rms["cosim", "set"] > 1.05 * rms["cosim", "default"]
    # ... the same way on both engines
    assert rms["cosim", "set"] == pytest.approx(rms["reference", "set"], rel=0.01)
    diff = res["cosim", "set"].x_dipper - res["reference", "set"].x_dipper
    assert np.sqrt(np.mean(diff ** 2)) < 5e-5


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_cli_set_and_params(built, tmp_path):
    f = tmp_path / "reading.toml"
    f.write_text("[dipper]\nk_a_scale = 0.77\n")
    out = tmp_path / "out"
    r = _cli("run", "--scenario", "progressive", "--controller", "p", "--duration", "0.3",
             "--ssp", str(built.ssp), "--params", str(f), "--set", "arm.b_dipper=1.2e5",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    row = json.loads((out / "summary.json").read_text())["runs"][0]
    assert row["config"]["options"]["parameters"] == {"dipper": {"k_a_scale": 0.77},
                                                      "arm": {"b_dipper": 1.2e5}}
    for args, text in ((["--set", "dipper.k_a=1"], "dipper.k_a: not a parameter of"),
                       (["--set", "dipper.h_max=-1"], "dipper.h_max = -1 s: outside"),
                       (["--set", "ctrl.smc_lambda_on=x"], "ctrl.smc_lambda_on = 'x'"),
                       (["--set", "dipper"], "--set expects INSTANCE.NAME=VALUE"),
                       (["--params", str(tmp_path / "nope.toml")], "nope.toml: cannot read")):
        r = _cli("run", "--scenario", "progressive", "--controller", "p", "--duration", "0.1",
                 "--ssp", str(built.ssp), "--out", str(tmp_path / "bad"), *args)
        assert r.returncode == 2 and text in r.stderr, (args, r.stderr)
    r = _cli("run", "--engine", "reference", "--scenario", "progressive", "--controller", "p",
             "--duration", "0.1", "--set", "dipper.h_max=1e-4", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "not a setting of the reference engine" in r.stderr


def test_build_writes_parameters_into_the_system_file(built, tmp_path):
    import shutil

    from cosim.core.build import MANIFEST, BuildError, build_all
    from cosim.core.ssp import read_system

    with pytest.raises(BuildError, match="needs its own --out"):
        build_all(None, parameters={"dipper": {"k_a_scale": 0.77}})
    with pytest.raises(BuildError, match="dipper.k_a_scale = -1"):
        build_all(tmp_path / "b0", parameters={"dipper": {"k_a_scale": -1}})
    # the parameters go into the system files only: the session's FMUs, up to date, are kept
    (tmp_path / "b").mkdir()
    for f in [*built.ssp.parent.glob("*.fmu"), built.ssp.parent / MANIFEST]:
        shutil.copy2(f, tmp_path / "b" / f.name)
    b = build_all(tmp_path / "b", quiet=True,
                  parameters={"drives": {"k_a_scale": 0.77}, "ctrl": {"smc_n_filter": 5}})
    assert all(b[t].read_bytes() == built[t].read_bytes() for t in ("Controller", "DipperDrive"))
    for variant in (None, "acceleration_3smc"):
        system = read_system(b.ssp, tmp_path / f"x{variant}", variant=variant)
        assert system.components["bucket"].parameters["k_a_scale"] == 0.77
        assert system.components["ctrl"].parameters["smc_n_filter"] == 5


def test_the_spool_speed_setting_scales_the_valve_dynamics():
    from components.parameters.settings import drive_from_settings

    base = drive_params("dipper").valve.spool
    fast = drive_from_settings("dipper", spool_speed_scale=2.0).valve.spool
    assert (fast.f1, fast.f2) == (2 * base.f1, 2 * base.f2)
    assert (fast.zeta, fast.delay) == (base.zeta, base.delay)
    assert drive_from_settings("dipper") == drive_params("dipper")
    with pytest.raises(ParameterError, match="spool_speed_scale"):
        drive_from_settings("dipper", spool_speed_scale=0.0)
