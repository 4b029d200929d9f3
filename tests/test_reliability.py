"""Campaigns under crashes, hangs, interrupts and hostile files: nothing computed is lost.

The faults are real: a C FMU with the Payload interface that segfaults or never returns for
the pallet load from t = 0.345 s on (``tests/c_fmu/chain_payload.c`` with a fault file; inside
one of the master's 100-step chunks, so the rows made before the crash come from the rows
file the parent recovers), SIGINT and SIGTERM sent to a real ``python -m cosim campaign``
process, archives with lying headers. After each: exactly the runs that failed are marked so,
their rows are on disk, no process started by the campaign is left and its temporary folder
holds nothing.
"""

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from c_fmu import build_c_fmu

from cosim.core.results import Probe, RunResult, StreamingResult, column_names, replay_metrics
from cosim.core.ssp import SystemDescriptionError, check_system, read_system, safe_extract
from cosim.runs.campaign import Campaign, CampaignError

pytestmark = pytest.mark.fmu
THREE = ["abrupt", "acceleration", "progressive"]


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    out = tmp_path_factory.mktemp("faulty")
    return {action: build_c_fmu.build(out, f"pallet {action} 0.345", f"Pallet{action.title()}")
            for action in ("crash", "hang", "error")}


@pytest.fixture
def tmpdir_env(tmp_path, monkeypatch):
    """A private TMPDIR, to check that the campaign leaves nothing in it."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setenv("TMPDIR", str(d))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def summary(out: Path) -> dict[str, dict]:
    doc = json.loads((out / "summary.json").read_text())
    return {r["scenario"]: r for r in doc["runs"]}


def campaign(built, out, faulty_fmu=None, **kw) -> tuple[list[dict], Campaign]:
    options = {"ssp": str(built["ssp"])}
    if faulty_fmu is not None:
        options["replace"] = {"load": str(faulty_fmu)}
    c = Campaign("cosim", kw.pop("scenarios", THREE), kw.pop("controllers", ["p"]), out,
                 progress=False, options=options, duration=kw.pop("duration", 1.0), **kw)
    return c.run(), c


# ---------------------------------------------------------------- crash, hang, FMU error
@pytest.mark.parametrize("jobs", [1, 2])
def test_a_crashing_fmu_fails_only_its_own_run(built, faulty, tmp_path, tmpdir_env, jobs):
    out = tmp_path / "out"
    rows, _ = campaign(built, out, faulty["crash"], jobs=jobs)
    by = {r["scenario"]: r for r in rows}
    assert by["acceleration"]["status"] == by["progressive"]["status"] == "complete"
    crashed = by["abrupt"]
    assert crashed["status"] == "crashed" and crashed["instance"] == "load"
    assert "SIGSEGV" in crashed["error"] and "t = 0.344 s" in crashed["error"]
    part = RunResult.read_csv(out / "abrupt_p.partial.csv")
    assert part.n == crashed["rows"] == 345 and part.t[-1] == pytest.approx(0.344)
    # the CSV holds 10 digits of 0.5 m strokes: their difference has about 6 left
    assert crashed["rms_error_m"] == pytest.approx(part.metrics().rms, rel=1e-5)
    assert not (out / "abrupt_p.png").exists() and not (out / "abrupt_p.csv").exists()
    assert (out / "abrupt_p.worker.log").read_text().count("Segmentation fault")
    for s in ("acceleration", "progressive"):
        assert RunResult.read_csv(out / f"{s}_p.csv").n == 1001 and (out / f"{s}_p.png").exists()
    assert summary(out)["abrupt"]["status"] == "crashed"
    assert list(tmpdir_env.iterdir()) == []


def test_a_hanging_fmu_is_stopped_at_its_time_limit(built, faulty, tmp_path, tmpdir_env):
    out = tmp_path / "out"
    t0 = time.monotonic()
    rows, _ = campaign(built, out, faulty["hang"], scenarios=["abrupt", "acceleration"],
                       timeout=8.0, jobs=2)
    assert time.monotonic() - t0 < 8.0 + 2 * 2.0 + 10.0     # limit, grace, start-up
    by = {r["scenario"]: r for r in rows}
    assert by["acceleration"]["status"] == "complete"
    assert by["abrupt"]["status"] == "timeout" and by["abrupt"]["instance"] == "load"
    assert "SIGKILL" in by["abrupt"]["error"]                # stuck inside the FMU
    assert RunResult.read_csv(out / "abrupt_p.partial.csv").n == 345
    assert list(tmpdir_env.iterdir()) == []


def test_an_fmu_error_is_a_failed_run_with_the_fmus_message(built, faulty, tmp_path):
    rows, _ = campaign(built, tmp_path / "out", faulty["error"], scenarios=["abrupt"])
    r = rows[0]
    assert r["status"] == "failed" and "load failed at t = 0.345 s" in r["error"]
    assert "failing on purpose" in r["error"] and r["rows"] == 345


def test_a_single_run_that_crashes_keeps_its_rows(built, faulty, tmp_path, tmpdir_env):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "abrupt",
                        "--controller", "p", "--duration", "1", "--ssp", str(built["ssp"]),
                        "--replace", f"load={faulty['crash']}", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1, p.stderr
    assert "CRASHED abrupt/p" in p.stderr and "SIGSEGV" in p.stderr
    assert RunResult.read_csv(out / "abrupt_p.partial.csv").n == 345
    assert summary(out)["abrupt"]["status"] == "crashed"
    assert list(tmpdir_env.iterdir()) == []


def test_a_failed_run_never_replaces_complete_results(built, faulty, tmp_path):
    out = tmp_path / "out"
    campaign(built, out, scenarios=["abrupt"])
    csv, png = (out / "abrupt_p.csv").read_bytes(), (out / "abrupt_p.png").read_bytes()
    campaign(built, out, faulty["crash"], scenarios=["abrupt"])
    entry = summary(out)["abrupt"]
    assert entry["status"] == "crashed" and entry["previous"]["status"] == "complete"
    assert entry["previous"]["csv"] == "abrupt_p.csv"
    assert (out / "abrupt_p.csv").read_bytes() == csv and (out / "abrupt_p.png").read_bytes() == png


def test_resume_runs_only_what_is_not_complete(built, tmp_path):
    out = tmp_path / "out"
    campaign(built, out, scenarios=["abrupt"], duration=0.5)
    mtime = (out / "abrupt_p.csv").stat().st_mtime_ns
    rows, c = campaign(built, out, scenarios=["abrupt", "acceleration"], duration=0.5,
                       resume=True)
    assert [r["scenario"] for r in c.skipped] == ["abrupt"]
    assert (out / "abrupt_p.csv").stat().st_mtime_ns == mtime          # not run again
    assert {r["scenario"]: r["status"] for r in rows} == {"acceleration": "complete",
                                                          "abrupt": "complete"}
    _, c = campaign(built, out, scenarios=["abrupt"], duration=0.6, resume=True)
    assert c.skipped == []                      # another duration: not the same run


# ---------------------------------------------------------------- interrupts
@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_stops_a_campaign_within_seconds(built, tmp_path, sig, code):
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    # 120 s runs: on a fast machine the thesis' 12-20 s runs can all be over within the wait
    p = subprocess.Popen([sys.executable, "-m", "cosim", "campaign", "--out", str(out),
                          "--ssp", str(built["ssp"]), "--no-progress", "--jobs", "2",
                          "--duration", "120"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while time.monotonic() < deadline and len(workers) < 2:   # two runs in flight
        workers |= _children(p.pid)
        time.sleep(0.1)
    time.sleep(2.0)
    workers |= _children(p.pid)
    t0 = time.monotonic()
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    stopped = time.monotonic() - t0
    assert p.returncode == code, err
    assert stopped < 3.0, stopped
    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert any(r["status"] == "interrupted" for r in runs), runs     # runs were in flight
    for r in runs:
        png = out / f"{r['scenario']}_{r['controller']}.png"
        if r["status"] == "interrupted":
            assert r["csv"].endswith(".partial.csv") and "interrupted at t" in r["error"]
            assert not png.exists()
        else:            # finished before the signal (a fast machine): kept whole
            assert r["status"] == "complete" and png.exists(), r
    assert not list(out.glob("*.part")) and list(tmp.iterdir()) == []
    assert workers and not any(_alive(w) for w in workers)


def test_a_stop_asked_while_the_summary_is_written_ends_the_campaign_after_it(built, tmp_path,
                                                                           monkeypatch):
    """Ctrl-C (a real SIGINT) once the runs are over, while summary.json is written: it is
    written whole (no run was stopped), and the campaign ends as stopped by the signal."""
    import cosim.runs.campaign as campaign_module

    write = campaign_module.write_summary

    def interrupted_write(*args, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)                                   # delivered before the writing
        write(*args, **kw)

    monkeypatch.setattr(campaign_module, "write_summary", interrupted_write)
    out = tmp_path / "out"
    rows, c = campaign(built, out, scenarios=["abrupt"], duration=0.2)
    assert c.stopped_by == signal.SIGINT
    assert [r["status"] for r in rows] == ["complete"]
    doc = json.loads((out / "summary.json").read_text())
    assert doc["stopped_by"] is None and doc["runs"][0]["status"] == "complete"


def _children(pid: int) -> set[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True).stdout
    return {int(x) for x in out.split()}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"


# ---------------------------------------------------------------- validated before running
@pytest.mark.parametrize("args, expect", [
    (["--duration", "inf"], "--duration: duration must be finite"),
    (["--duration", "nan"], "--duration: duration must be finite"),
    (["--duration", "0.0001"], "at least one step"),
    (["--duration", "-1"], "at least one step"),
    (["--timeout", "0"], "--timeout must be a positive number"),
    (["--jobs", "0"], "--jobs must be a whole number >= 1"),
    (["--replace", "lod=x.fmu"], "no component 'lod'"),
])
def test_bad_options_are_refused_before_anything_runs(built, tmp_path, args, expect):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "cosim", "campaign", "--ssp", str(built["ssp"]),
                        "--out", str(out), *args], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and expect in p.stderr, p.stderr
    assert not out.exists() or not any(out.iterdir())


def test_an_unusable_output_folder_is_refused_before_simulating(built, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, expect in ((a_file, "exists and is not a folder"),
                        (a_file / "sub", "not a writable folder"),
                        (Path("/proc/backhoe-results"), "not a writable folder")):
        with pytest.raises(CampaignError, match=expect):
            Campaign("cosim", ["abrupt"], ["p"], out, options={"ssp": str(built["ssp"])})


# ---------------------------------------------------------------- hostile files
def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _declare_size(path: Path, member: str, size: int) -> None:
    """Rewrite the uncompressed size of ``member`` in the local and central headers."""
    data = bytearray(path.read_bytes())
    name = member.encode()
    i = data.find(b"PK\x03\x04")
    while i >= 0:
        if data[i + 30:i + 30 + len(name)] == name:
            data[i + 22:i + 26] = struct.pack("<I", size)
        i = data.find(b"PK\x03\x04", i + 4)
    i = data.find(b"PK\x01\x02")
    while i >= 0:
        if data[i + 46:i + 46 + len(name)] == name:
            data[i + 24:i + 28] = struct.pack("<I", size)
        i = data.find(b"PK\x01\x02", i + 4)
    path.write_bytes(bytes(data))


def test_a_zip_bomb_is_refused_before_anything_is_written(tmp_path):
    bomb = _zip(tmp_path / "bomb.ssp", {"SystemStructure.ssd": b"<x/>",
                                        "resources/huge.bin": b"\0" * (8 << 20)})
    with pytest.raises(SystemDescriptionError, match="huge.bin.*unpacks to 8388608 bytes"):
        safe_extract(bomb, tmp_path / "a", max_member=4 << 20)
    with pytest.raises(SystemDescriptionError, match="unpacks to .* bytes, more than the limit"):
        safe_extract(bomb, tmp_path / "b", max_member=16 << 20, max_total=4 << 20)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    # a header that claims 3 GB (more than the default limits) is refused as declared
    small = _zip(tmp_path / "liar.ssp", {"SystemStructure.ssd": b"<x/>", "big": b"abc"})
    _declare_size(small, "big", 3 << 30)
    with pytest.raises(SystemDescriptionError, match="big.*unpacks to 3221225472 bytes"):
        read_system(small, tmp_path / "c")
    # a header that claims less than the member holds: caught while writing
    under = _zip(tmp_path / "under.ssp", {"SystemStructure.ssd": b"<x/>",
                                          "data": b"x" * 100_000})
    _declare_size(under, "data", 1000)
    with pytest.raises(SystemDescriptionError, match="data|not a valid zip archive"):
        safe_extract(under, tmp_path / "d")


def test_archives_of_one_system_share_only_members_with_the_same_compressed_bytes(
        tmp_path, monkeypatch):
    """The FMUs of a system unpacked with one table: a large member whose compressed bytes an
    earlier archive had is copied, not inflated again; one of the same size and name but other
    bytes, a small one, and a member the first archive lacked are inflated; each file holds
    its own archive's bytes."""
    import random

    rng = random.Random(7)
    shared = bytes(rng.getrandbits(8) for _ in range(40_000))
    other = bytes(rng.getrandbits(8) for _ in range(40_000))
    a = _zip(tmp_path / "a.fmu", {"lib.so": shared, "data.bin": shared[::-1], "x": b"small"})
    b = _zip(tmp_path / "b.fmu", {"lib.so": shared, "data.bin": other, "x": b"small",
                                  "new.bin": other[::-1]})
    inflated = []
    opened = zipfile.ZipFile.open

    def counting(self, name, *args, **kwargs):
        inflated.append((Path(self.filename).name, getattr(name, "filename", name)))
        return opened(self, name, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "open", counting)
    table: dict = {}
    safe_extract(a, tmp_path / "ua", unpacked=table)
    safe_extract(b, tmp_path / "ub", unpacked=table)
    assert sorted(n for f, n in inflated if f == "b.fmu") == ["data.bin", "new.bin", "x"]
    assert (tmp_path / "ub" / "lib.so").read_bytes() == shared
    assert (tmp_path / "ub" / "data.bin").read_bytes() == other
    assert (tmp_path / "ua" / "data.bin").read_bytes() == shared[::-1]
    assert (tmp_path / "ub" / "new.bin").read_bytes() == other[::-1]


def test_a_corrupt_fmu_is_named_by_its_instance(built, tmp_path):
    bad = tmp_path / "Payload.fmu"
    data = bytearray(built["Payload"].read_bytes())
    i = data.find(b"components/loads.py")     # damage the compressed body of one member
    data[i + 200:i + 260] = b"\xff" * 60
    bad.write_bytes(bytes(data))
    rows, _ = campaign(built, tmp_path / "out", bad, scenarios=["abrupt"])
    assert rows[0]["status"] == "failed"
    assert "load" in rows[0]["error"] and "FMU of load" in rows[0]["error"]


def _edit_ssd(folder: Path, xpath: str, **attrs) -> None:
    from lxml import etree

    from cosim.core.ssp import NS

    ssd = folder / "SystemStructure.ssd"
    tree = etree.parse(str(ssd))
    (node,) = tree.getroot().xpath(xpath, namespaces=NS)
    for k, v in attrs.items():
        node.set(k, v)
    tree.write(str(ssd))


@pytest.mark.parametrize("xpath, attrs, expect", [
    ("//ssd:Component[@name='hpu']//ssd:Connector[@name='p_s']/ssc:Real", {"unit": "bar"},
     "component hpu: connector p_s has unit 'bar', the FMU says 'Pa'"),
    ("//ssd:Component[@name='hpu']//ssd:Connector[@name='p_s']", {"kind": "input"},
     "component hpu: connector p_s is declared 'input', the FMU says 'output'"),
    ("(//ssd:Component[@name='load']//ssv:Parameter[@name='kind']/ssv:String)[1]",
     {"value": ""}, None),
    ("(//ssd:Component[@name='arm']//ssv:Parameter[@name='x0_boom']/ssv:Real)[1]",
     {"value": "abc"}, "component arm, parameter set 'progressive_vff-pi-hp': "),
    ("(//ssd:Component[@name='arm']//ssv:Parameter[@name='x0_boom']/ssv:Real)[5]",
     {"value": "7"}, "component arm.x0_boom = 7.0 m: outside the declared range"),
])
def test_a_system_file_that_contradicts_its_fmus_is_named(built, tmp_path, xpath, attrs,
                                                         expect):
    import shutil

    folder = tmp_path / "system"
    shutil.copytree(built.folder, folder)
    _edit_ssd(folder, xpath, **attrs)
    if expect is None:                  # an empty string is a valid value: no complaint
        check_system(read_system(folder))
        return
    with pytest.raises(SystemDescriptionError) as info:
        check_system(read_system(folder))
    assert expect in str(info.value)
    if "abc" in attrs.values():
        assert "'abc'" in str(info.value)


def test_partial_results_are_exact_rows_of_the_run(built, faulty, tmp_path):
    """The rows a crashed run kept are the rows the same run writes when it does not crash."""
    out_ok, out_bad = tmp_path / "ok", tmp_path / "bad"
    good = build_c_fmu.build(tmp_path / "good", "pallet crash 100", "PalletFine")  # never
    campaign(built, out_ok, good, scenarios=["abrupt"])
    campaign(built, out_bad, faulty["crash"], scenarios=["abrupt"])
    a = np.genfromtxt(out_ok / "abrupt_p.csv", delimiter=",", skip_header=1)
    b = np.genfromtxt(out_bad / "abrupt_p.partial.csv", delimiter=",", skip_header=1)
    np.testing.assert_array_equal(a[: len(b)], b)


# ---------------------------------------------------------------- streaming: rows or blocks
def test_rows_streamed_one_by_one_or_in_blocks_give_the_same_file_and_figures(tmp_path):
    """The reference puts its rows one at a time (``put_row``), the co-simulation in blocks
    (``put_rows``): the same rows give the same file, probe, summary and plot rows, bit for
    bit, and the figures replayed from the file are those of the probe."""
    rng = np.random.default_rng(7)
    n = 523
    rows = rng.normal(size=(n, len(column_names())))
    rows[:, 0] = np.arange(n) * 1e-3                     # time
    rows[5, column_names().index("p_a")] = np.nan         # passed over by the maxima
    got = {}
    for how in ("rows", "blocks"):
        probe = Probe(tmp_path / f"probe-{how}")
        rec = StreamingResult(tmp_path / f"{how}.csv", "abrupt", "p", "cosim", n, probe)
        rec.stride = 7
        if how == "rows":
            for k, row in enumerate(rows.tolist()):
                rec.put_row(k, row)
        else:
            for k in range(0, n, 100):
                rec.put_rows(k, rows[k:k + 100])
        rec.finish(wall_time=0.0)
        got[how] = ((tmp_path / f"{how}.csv").read_bytes(), probe.values(), rec.summary(),
                    rec._plot)
    a, b = got["rows"], got["blocks"]
    assert a[0] == b[0] and a[1] == b[1] and a[3] == b[3]
    assert json.dumps(a[2], sort_keys=True) == json.dumps(b[2], sort_keys=True)
    replayed = replay_metrics(tmp_path / "blocks.csv")
    assert replayed["rows"] == n and replayed["last_t"] == pytest.approx(rows[-1, 0])
    for key in ("sum_e2", "max_e", "max_p", "energy"):
        assert replayed[key] == pytest.approx(b[1][key], rel=1e-8)   # 10 digits in the file


AT_EXIT_SCRIPT = """
import multiprocessing, os, sys
from cosim.core.cleanup import at_exit

def say(what):
    print(what, flush=True)

def child():
    at_exit(say, "pool child")

if __name__ == "__main__":
    at_exit(say, "parent")
    p = multiprocessing.get_context("fork").Process(target=child)
    p.start(); p.join()
    pid = os.fork()
    if pid == 0:
        sys.exit(0)         # a forked child ending normally runs the atexit it inherited
    os.waitpid(pid, 0)
"""


def test_what_a_process_registers_for_its_end_runs_once_and_in_it_alone(tmp_path):
    """cosim.core.cleanup.at_exit: a multiprocessing child (no atexit there) runs its own, a
    forked child that exits normally does not run its parent's, the parent runs it once."""
    script = tmp_path / "ends.py"
    script.write_text(AT_EXIT_SCRIPT)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1]).stdout
    assert out.splitlines() == ["pool child", "parent"]
