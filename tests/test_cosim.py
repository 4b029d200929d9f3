"""The co-simulation master: system-file checks, swapping FMUs (also a C FMU), failures, and
agreement with the monolithic reference."""

import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from c_fmu import build_c_fmu

from cosim.core.engine import run_cosim
from cosim.core.ssp import SystemDescriptionError, check_system, read_system, replace_fmu
from cosim.reference import ReferenceSimulation

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def c_fmu(tmp_path_factory):
    return build_c_fmu.build(tmp_path_factory.mktemp("cfmu"))


def rewrite_ssd(src: Path, dst: Path, old: str, new: str, extra: dict | None = None) -> Path:
    """Copy an SSP with a text substitution in its SystemStructure.ssd (and extra members)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                text = data.decode()
                assert old in text, old
                data = text.replace(old, new, 1).encode()
            zout.writestr(item, data)
        for name, data in (extra or {}).items():
            zout.writestr(name, data)
    return dst


# ---------------------------------------------------------------- bad system files
def test_missing_system_file(tmp_path):
    with pytest.raises(SystemDescriptionError, match="does not exist"):
        read_system(tmp_path / "nope.ssp")


def test_not_an_archive(tmp_path):
    bad = tmp_path / "bad.ssp"
    bad.write_text("hello")
    with pytest.raises(SystemDescriptionError, match="system file .*bad.ssp is not a valid zip"):
        read_system(bad)


def test_an_archive_read_without_a_folder_is_unpacked_until_the_interpreter_exits(built,
                                                                                  tmp_path):
    """The folder read_system makes for an archive when it is given none is there as long as
    the interpreter runs and gone after it exits (one that cannot be read keeps none: the
    check of every test that nothing is left in the temporary folder, tests/conftest.py)."""
    script = ("import sys; from cosim.core.ssp import read_system; "
              "s = read_system(sys.argv[1]); print(s.root); "
              "assert (s.root / 'SystemStructure.ssd').exists()")
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script, str(built["ssp"])], env=env,
                         capture_output=True, text=True, check=True).stdout
    root = Path(out.strip())
    assert root.parent == tmp_path and root.name.startswith("backhoe_ssp_")
    assert not root.exists()
    assert list(tmp_path.iterdir()) == []


def test_archive_member_escaping_its_folder(built, tmp_path):
    bad = rewrite_ssd(built["ssp"], tmp_path / "evil.ssp", "Backhoe", "Backhoe",
                      extra={"../evil.txt": b"x"})
    with pytest.raises(SystemDescriptionError, match="escapes the archive folder"):
        read_system(bad, tmp_path / "unpack")
    assert not (tmp_path / "evil.txt").exists()


def test_component_source_escaping_its_folder(built, tmp_path):
    bad = rewrite_ssd(built["ssp"], tmp_path / "src.ssp", 'source="resources/Trajectory.fmu"',
                      'source="../Trajectory.fmu"')
    with pytest.raises(SystemDescriptionError, match="component traj: source"):
        read_system(bad)


def test_unknown_fmu(built, tmp_path):
    bad = rewrite_ssd(built["ssp"], tmp_path / "u.ssp", 'source="resources/Trajectory.fmu"',
                      'source="resources/Nothing.fmu"')
    with pytest.raises(SystemDescriptionError, match="component traj: FMU .*Nothing.fmu"):
        check_system(read_system(bad, tmp_path / "unpack"))


@pytest.mark.parametrize("old, new, expect", [
    ('startConnector="x_ref"', 'startConnector="x_rf"', "traj has no variable 'x_rf'"),
    ('endConnector="x_ref"', 'endConnector="v_ref"', "input already driven"),
    ('startElement="traj" startConnector="x_ref"', 'startElement="ctrl" startConnector="x_ref"',
     "start x_ref is a input, not an output"),
    ('startElement="hpu" startConnector="p_s" endElement="boom" endConnector="p_s"',
     'startElement="arm" startConnector="x_boom" endElement="boom" endConnector="p_s"',
     "unit 'm' -> 'Pa'"),
    ('startElement="traj"', 'startElement="trajectory"', "unknown component 'trajectory'"),
])
def test_bad_connections_are_named(built, tmp_path, old, new, expect):
    bad = rewrite_ssd(built["ssp"], tmp_path / "c.ssp", old, new)
    with pytest.raises(SystemDescriptionError) as info:
        check_system(read_system(bad, tmp_path / "unpack"))
    assert expect in str(info.value)
    assert "->" in str(info.value)  # the connection is named


def test_the_built_system_is_consistent(built, tmp_path):
    fmus = check_system(read_system(built["ssp"], tmp_path))
    assert set(fmus) == {"hpu", "boom", "dipper", "extender", "bucket", "arm", "load", "traj",
                         "ctrl"}


# ---------------------------------------------------------------- swapping
def test_replacement_that_breaks_the_interface_is_rejected(built, tmp_path):
    system = read_system(built["ssp"], tmp_path)
    with pytest.raises(SystemDescriptionError) as info:
        replace_fmu(system, "load", built["Trajectory"])
    msg = str(info.value)
    assert "does not honour the interface" in msg
    assert "parameter kind not in" in msg and "has no variable 'f_mean_y'" in msg
    with pytest.raises(SystemDescriptionError, match="no component 'lod'"):
        replace_fmu(system, "lod", built["Payload"])


def test_swap_payload_for_a_c_fmu(built, c_fmu):
    """A hand-written C FMU (not pythonfmu) replaces the chain load: same results."""
    ours = run_cosim("progressive", "vff-pi-hp", duration=3.0, ssp=built["ssp"])
    swapped = run_cosim("progressive", "vff-pi-hp", duration=3.0, ssp=built["ssp"],
                        replace={"load": str(c_fmu)})
    assert ours.error is None and swapped.error is None
    assert np.max(np.abs(swapped.data["f_tool"][:, 1])) > 100.0  # the chain pulls
    np.testing.assert_allclose(swapped.data["f_tool"], ours.data["f_tool"], rtol=0, atol=1e-9)
    assert np.max(np.abs(swapped.x_dipper - ours.x_dipper)) < 1e-12


# ---------------------------------------------------------------- failures
def test_fmu_failure_mid_run_is_named_and_keeps_the_results(built):
    def bad_set_point(ex, t):  # a scenario event with an invalid value
        if abs(t - 0.5) < 1e-9:
            ex.set_real("hpu", "p_cmd", -1.0)

    res = run_cosim("abrupt", "p", duration=1.0, ssp=built["ssp"], events=[bad_set_point])
    assert res.error is not None
    assert "hpu failed at t = 0.5 s" in res.error
    assert "p_cmd" in res.error and "must be > 0" in res.error  # the FMU's own log message
    assert res.n == 500 and not np.isnan(res.x_dipper).any()  # what was computed is kept


def test_reference_agreement_short(built):
    """Two seconds of the abrupt scenario: co-simulation vs the monolithic reference."""
    co = run_cosim("abrupt", "vff-pi-hp", duration=2.0, ssp=built["ssp"])
    ref = ReferenceSimulation("abrupt", "vff-pi-hp", duration=2.0).run()
    assert co.error is None and co.n == ref.n
    diff = co.x_dipper - ref.x_dipper
    assert math.sqrt(np.mean(diff ** 2)) < 0.05e-3
    assert co.metrics().rms == pytest.approx(ref.metrics().rms, rel=0.05)




def test_multi_rate_physics_and_the_energy_the_couplings_create(built):
    """The drives, power unit, load and arm at 1/4 ms under the 1 kHz controller: the energy
    each power bond's coupling creates is reported per bond, and it falls with the step."""
    from cosim.core.system import BONDS, PHYSICS

    runs = {}
    for h in (1e-3, 2.5e-4):
        res = run_cosim("abrupt", "p", duration=2.0, ssp=built["ssp"],
                        steps={n: h for n in PHYSICS})
        assert res.error is None
        assert res.info["steps"]["ctrl"] == 1e-3 and res.info["steps"]["arm"] == h
        energy = res.info["coupling_energy_error_j"]
        assert set(energy) == set(BONDS) and all(math.isfinite(v) for v in energy.values())
        runs[h] = (res, energy)
    coarse, fine = runs[1e-3][1], runs[2.5e-4][1]
    assert abs(coarse["dipper.mechanical"]) > 0.1
    assert abs(fine["dipper.mechanical"]) < abs(coarse["dipper.mechanical"]) / 2.5
    assert abs(fine["dipper.hydraulic"]) < abs(coarse["dipper.hydraulic"]) / 2.5
    # the controller still samples every 1 ms: one row per ms either way
    assert runs[2.5e-4][0].n == runs[1e-3][0].n == 2001
