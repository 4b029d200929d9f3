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


def rewrite_ssd(src: Path, dst: Path, old: str, new: str, extra: dict | None = None,
                stored: bool = False) -> Path:
    """Copy an SSP with a text substitution in its SystemStructure.ssd (and extra members);
    ``stored``: the .ssd not deflated, so that a substitution of the same length gives a file
    of the same size."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                text = data.decode()
                assert old in text, old
                data = text.replace(old, new, 1).encode()
                if stored:
                    item.compress_type = zipfile.ZIP_STORED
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


# ---------------------------------------------------------------- prepared once per process
def _count_unpacking(monkeypatch) -> list:
    """Every archive unpacked from now on: ``(what, archive)``."""
    from cosim.core import master, ssp

    seen, unpack = [], ssp.safe_extract

    def counting(archive, dest, what="archive", *args, **kwargs):
        seen.append((what, Path(archive).name))
        return unpack(archive, dest, what, *args, **kwargs)

    monkeypatch.setattr(master, "safe_extract", counting)
    monkeypatch.setattr(ssp, "safe_extract", counting)
    return seen


def test_the_runs_of_one_process_unpack_the_system_once(built, tmp_path, monkeypatch):
    """The second run of a system file reads, checks and unpacks nothing again and gives the
    same numbers to the last bit as a run that unpacks everything for itself."""
    ssp = tmp_path / "system.ssp"
    ssp.write_bytes(Path(built["ssp"]).read_bytes())
    seen = _count_unpacking(monkeypatch)
    first = run_cosim("progressive", "3smc", duration=0.3, ssp=ssp)
    assert len(seen) == 10 and seen[0] == ("system file", "system.ssp")   # and its nine FMUs
    again = run_cosim("progressive", "3smc", duration=0.3, ssp=ssp)
    assert len(seen) == 10
    alone = run_cosim("progressive", "3smc", duration=0.3, ssp=ssp, cache=False)
    assert len(seen) == 20
    assert first.error is None and again.error is None and alone.error is None
    for other in (again, alone):
        assert all(np.array_equal(first.data[k], other.data[k]) for k in first.data)
    assert 0 < again.info["start_time_s"] < again.wall_time


def test_a_system_file_rewritten_in_place_is_prepared_anew(built, tmp_path):
    """Same path, same size, same modification time, other bytes: a new preparation with the
    new values, never the old system."""
    from cosim.core.engine import prepared_system

    line = '<ssv:Parameter name="x0_dipper">\n                    <ssv:Real value="0.5" />'
    a = rewrite_ssd(built["ssp"], tmp_path / "a.ssp", line, line, stored=True)
    b = rewrite_ssd(built["ssp"], tmp_path / "b.ssp", line, line.replace("0.5", "0.4"),
                    stored=True)
    assert a.stat().st_size == b.stat().st_size and a.read_bytes() != b.read_bytes()
    path, cache = tmp_path / "system.ssp", tmp_path / "cache"
    path.write_bytes(a.read_bytes())
    stamp = path.stat()
    system, _, _, fmu_dir = prepared_system(path, None, cache)
    name = next(n for n, c in system.components.items() if "x0_dipper" in c.parameters)
    assert system.components[name].parameters["x0_dipper"] == 0.5
    assert prepared_system(path, None, cache)[0] is system             # reused as it is
    path.write_bytes(b.read_bytes())
    os.utime(path, ns=(stamp.st_atime_ns, stamp.st_mtime_ns))
    assert (path.stat().st_size, path.stat().st_mtime_ns) == (stamp.st_size, stamp.st_mtime_ns)
    again, _, _, again_dir = prepared_system(path, None, cache)
    assert again.components[name].parameters["x0_dipper"] == 0.4
    assert again_dir != fmu_dir and not fmu_dir.parent.exists()      # the old one is removed


def test_a_replacement_fmu_rewritten_in_place_is_read_again(built, tmp_path):
    """An FMU the system takes from outside its archive, changed in one byte of a member with
    its size and time kept: prepared anew, and the run names the broken FMU instead of
    running the copy unpacked before."""
    load = tmp_path / "load.fmu"
    load.write_bytes(Path(built["Payload"]).read_bytes())
    ok = run_cosim("progressive", "p", duration=0.05, ssp=built["ssp"], replace={"load": load})
    assert ok.error is None
    from cosim.core.ssp import member_data_offset

    with zipfile.ZipFile(load) as z, open(load, "rb") as raw:
        start = member_data_offset(raw, z.getinfo("documentation/index.html"))
    stamp = load.stat()
    data = bytearray(load.read_bytes())
    data[start + 10] ^= 0xFF
    load.write_bytes(bytes(data))
    os.utime(load, ns=(stamp.st_atime_ns, stamp.st_mtime_ns))
    bad = run_cosim("progressive", "p", duration=0.05, ssp=built["ssp"], replace={"load": load})
    assert bad.error is not None and "FMU of load" in bad.error and "load.fmu" in bad.error


def test_a_prepared_system_partly_removed_is_prepared_again(built, tmp_path, monkeypatch):
    """The files of an unpacked FMU removed, its folders left (as a cleaner of old temporary
    files does): the next run prepares the system again instead of failing on them."""
    from cosim.core.engine import prepared_system, process_cache

    ssp = tmp_path / "system.ssp"
    ssp.write_bytes(Path(built["ssp"]).read_bytes())
    assert run_cosim("abrupt", "p", duration=0.05, ssp=ssp).error is None
    unpacked = prepared_system(ssp, None, process_cache())[2]
    for f in Path(unpacked[next(iter(unpacked))]).rglob("*"):
        if f.is_file():
            f.unlink()
    seen = _count_unpacking(monkeypatch)
    assert run_cosim("abrupt", "p", duration=0.05, ssp=ssp).error is None and len(seen) == 10


def test_a_missing_file_of_a_run_is_named(built, tmp_path):
    with pytest.raises(SystemDescriptionError, match="system file .*nope.ssp does not exist"):
        run_cosim("abrupt", "p", duration=0.01, ssp=tmp_path / "nope.ssp")
    with pytest.raises(SystemDescriptionError, match="--replace load: FMU .*nope.fmu not found"):
        run_cosim("abrupt", "p", duration=0.01, ssp=built["ssp"],
                  replace={"load": tmp_path / "nope.fmu"})


def test_the_oldest_prepared_system_makes_room(built, tmp_path, monkeypatch):
    from cosim.core import engine

    monkeypatch.setattr(engine, "PREPARED_SYSTEMS", 1)
    a, b = tmp_path / "a.ssp", tmp_path / "b.ssp"
    a.write_bytes(Path(built["ssp"]).read_bytes())
    b.write_bytes(a.read_bytes())
    first = engine.prepared_system(a, None, tmp_path / "cache")[3].parent
    assert first.is_dir()
    engine.prepared_system(b, None, tmp_path / "cache")
    assert not first.exists() and len(engine._PREPARED) == 1
    assert engine.prepared_system(a, None, tmp_path / "cache")[0].components


def test_runs_in_threads_share_the_prepared_system(built, tmp_path, monkeypatch):
    """Two runs started together in two threads: one unpacking, the same numbers."""
    from concurrent.futures import ThreadPoolExecutor

    ssp = tmp_path / "system.ssp"
    ssp.write_bytes(Path(built["ssp"]).read_bytes())
    seen = _count_unpacking(monkeypatch)
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda _: run_cosim("abrupt", "p", duration=0.5, ssp=ssp), range(2)))
    assert len(seen) == 10 and all(r.error is None for r in runs)
    assert all(np.array_equal(runs[0].data[k], runs[1].data[k]) for k in runs[0].data)


def _run_in_child(ssp, queue):
    r = run_cosim("abrupt", "p", duration=0.1, ssp=ssp)
    from cosim.core.engine import process_cache

    queue.put((r.error, float(r.x_dipper[-1]), str(process_cache())))


def test_a_forked_child_prepares_its_own_and_removes_it(built, tmp_path, monkeypatch):
    """A child forked after the parent prepared a system makes its own folder, removes it
    when it ends (multiprocessing runs no atexit), and leaves the parent's alone."""
    import multiprocessing

    from cosim.core.engine import process_cache

    ssp = tmp_path / "system.ssp"
    ssp.write_bytes(Path(built["ssp"]).read_bytes())
    mine = run_cosim("abrupt", "p", duration=0.1, ssp=ssp)
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_run_in_child, args=(ssp, queue))
    child.start()
    error, last, folder = queue.get(timeout=120)
    child.join(60)
    assert child.exitcode == 0 and error is None and last == float(mine.x_dipper[-1])
    assert folder != str(process_cache()) and not Path(folder).exists()
    seen = _count_unpacking(monkeypatch)
    assert run_cosim("abrupt", "p", duration=0.1, ssp=ssp).error is None and seen == []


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
