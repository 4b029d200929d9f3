"""Studies on Dask: samples and seeds, real clusters against the serial runs, crashes.

The clusters are real: a ``LocalCluster`` of 2 worker processes, and a ``dask scheduler`` with
a ``dask worker`` of 2 processes started here on free localhost ports (always torn down). The
rows a cluster returns must equal, bit for bit, the rows of the same runs done serially
through the campaign's runner (:class:`cosim.runs.runner.Runner`, one worker). The crash is real:
the C load FMU of ``tests/c_fmu`` that segfaults for the pallet load from t = 0.345 s.
"""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from c_fmu import build_c_fmu

from cosim.apps.study import (
    METRICS,
    DaskExecutor,
    Distribution,
    Study,
    StudyError,
    default_distributions,
    monte_carlo_samples,
    parse_distribution,
    read_parquet,
    split_sweep_assignments,
    sweep_samples,
)
from cosim.apps.study.tasks import _final_error, _task_error
from cosim.runs.runner import Runner

SEED = 3
CONTROLLERS = ["p", "3smc"]
DURATION = 1.0
COMPARED = (*METRICS, "sim_time_s", "rows", "status")


# ---------------------------------------------------------------- samples, seeds, sweeps
def test_the_same_seed_gives_the_same_samples_and_another_seed_others():
    dists = default_distributions()
    a = monte_carlo_samples(dists, 50, seed=7)
    b = monte_carlo_samples(dists, 50, seed=7)
    c = monte_carlo_samples(dists, 50, seed=8)
    assert [s.values for s in a] == [s.values for s in b]
    assert all(a[i].values[t] != c[i].values[t] for i in range(50) for t in a[i].values)


def test_a_parameters_draws_do_not_depend_on_the_other_parameters():
    one = Distribution("dipper.k_a_scale", "uniform", 0.8, 1.0)
    alone = monte_carlo_samples([one], 20, seed=1)
    together = monte_carlo_samples([*default_distributions()[:3], one], 20, seed=1)
    assert [s.values["dipper.k_a_scale"] for s in alone] == \
        [s.values["dipper.k_a_scale"] for s in together]


def test_the_distributions_have_their_stated_location_spread_and_bounds():
    n = 4000
    u = Distribution("dipper.k_a_scale", "uniform", 0.77, 1.0).sample(n, 0)
    assert u.min() >= 0.77 and u.max() <= 1.0 and abs(u.mean() - 0.885) < 0.005
    g = Distribution("hpu.p_cmd", "normal", 200e5, 5e5).sample(n, 0)
    assert abs(g.mean() - 200e5) < 0.5e5 and abs(g.std() - 5e5) < 0.3e5
    ln = Distribution("drives.eps_air_scale", "lognormal", 1.0, 0.5).sample(n, 0)
    assert abs(np.median(ln) - 1.0) < 0.05 and abs(np.log(ln).std() - 0.5) < 0.03
    # draws outside the setting's range are clipped to it (eps_air_scale: > 0, <= 10)
    wide = Distribution("drives.eps_air_scale", "normal", 1.0, 5.0).sample(n, 0)
    assert wide.min() > 0 and wide.max() == 10.0
    assert (Distribution("ctrl.position_resolution", "fixed", 1e-4).sample(3, 0)
            == 1e-4).all()


@pytest.mark.parametrize("text, expect", [
    ("dipper.k_a_scale=uniform:0.8:1", Distribution("dipper.k_a_scale", "uniform", 0.8, 1.0)),
    ("hpu.p_cmd=normal:2e7:5e5", Distribution("hpu.p_cmd", "normal", 2e7, 5e5)),
    ("arm.mass_dipper=fixed:300", Distribution("arm.mass_dipper", "fixed", 300.0)),
])
def test_distributions_are_read_from_the_command_line(text, expect):
    assert parse_distribution(text) == expect


@pytest.mark.parametrize("text", ["dipper.k_a_scale=beta:1:2", "k_a_scale=uniform:0:1",
                                  "dipper.k_a_scale=uniform:1:0.5", "hpu.p_cmd=normal:1",
                                  "drives.eps_air_scale=lognormal:-1:0.5",
                                  "hpu.p_cmd=normal:2e7:x"])
def test_bad_distributions_are_refused(text):
    with pytest.raises(StudyError):
        parse_distribution(text)


def test_a_full_factorial_sweep_has_every_combination():
    axes, fixed = split_sweep_assignments(["dipper.k_a_scale=0.8:1.0:3", "ctrl.smc_k=1",
                                           "arm.b_dipper=9e4:1e5:2"])
    assert fixed == ["ctrl.smc_k=1"]
    samples = sweep_samples(axes)
    points = {(s.values["dipper.k_a_scale"], s.values["arm.b_dipper"]) for s in samples}
    assert len(samples) == 6 and points == {(a, b) for a in (0.8, 0.9, 1.0)
                                            for b in (9e4, 1e5)}
    assert [s.tag for s in samples] == [f"s{i:04d}" for i in range(6)]


def test_a_latin_hypercube_puts_one_point_in_every_stratum():
    axes, _ = split_sweep_assignments(["dipper.k_a_scale=0.8:1.0", "hpu.p_cmd=1.9e7:2.1e7"])
    samples = sweep_samples(axes, lhs=10, seed=4)
    assert samples == sweep_samples(axes, lhs=10, seed=4)
    for a in axes:
        v = np.array([s.values[a.target] for s in samples])
        bins = np.floor((v - a.start) / (a.stop - a.start) * 10).astype(int)
        assert sorted(bins) == list(range(10))
    with pytest.raises(StudyError, match="N >= 1"):
        sweep_samples(axes)                          # no N and no --lhs


# ---------------------------------------------------------------- the runs
@pytest.fixture(scope="module")
def study(built, tmp_path_factory):
    samples = monte_carlo_samples(default_distributions(), 2, SEED)
    return Study("montecarlo", samples, ["progressive"], CONTROLLERS,
                 tmp_path_factory.mktemp("study"), duration=DURATION,
                 options={"ssp": str(built["ssp"])},
                 loads={d.target: d.loads for d in default_distributions()})


def test_every_controller_runs_on_the_same_samples(study):
    """Common random numbers: for each sample, every controller gets the same parameters."""
    by_sample: dict[int, list] = {}
    for sample, job in study.jobs():
        by_sample.setdefault(sample.index, []).append(job)
    assert sorted(by_sample) == [0, 1]
    for jobs in by_sample.values():
        assert sorted(j.controller for j in jobs) == sorted(CONTROLLERS)
        assert all(j.options == jobs[0].options for j in jobs)
        assert len({j.stem for j in jobs}) == len(jobs)
    # the pallet acts in the abrupt scenario only: not set on the progressive runs
    params = next(iter(by_sample.values()))[0].options["parameters"]
    assert "pallet_mass" not in params.get("load", {}) and "chain_density" in params["load"]
    assert by_sample[0][0].options != by_sample[1][0].options


@pytest.fixture(scope="module")
def serial(study):
    """The same runs one after another through the campaign's runner, in this process."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for _, job in study.jobs():
            row = Runner(1).run([replace(job, out=tmp)])[0]
            row["final_error_m"] = _final_error(Path(tmp) / row["csv"])
            rows.append(row)
    return rows


def _same(rows, serial):
    assert len(rows) == len(serial) == 4
    for r, s in zip(rows, serial, strict=True):
        assert r["status"] == "complete", r.get("error")
        for k in COMPARED:
            assert r[k] == s[k], (k, r[k], s[k])       # bit for bit
        assert isinstance(r["rms_error_m"], float) and math.isfinite(r["rms_error_m"])


def test_a_local_cluster_gives_the_serial_rows_bit_for_bit(study, serial):
    with DaskExecutor(workers=2) as ex:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        rows = study.run(executor=ex, progress=False)
        hosts = ex.client.run(os.getpid)
    assert len(set(hosts.values())) == 2 and os.getpid() not in hosts.values()
    _same(rows, serial)
    on_disk = read_parquet(study.out / "results.parquet")
    assert [r["rms_error_m"] for r in on_disk] == [r["rms_error_m"] for r in rows]
    assert {"drives.eps_air_scale", "arm.b_dipper", "hpu.p_cmd"} <= set(on_disk[0])
    doc = json.loads((study.out / "summary.json").read_text())
    assert [e["controller"] for e in doc["summary"]] == CONTROLLERS
    p = doc["summary"][0]["rms_error_m"]
    assert p["q05"] <= p["median"] <= p["q95"]
    assert (study.out / "distribution.png").stat().st_size > 0
    assert (study.out / "sensitivity.png").stat().st_size > 0
    assert "| progressive | P | 2/2 |" in (study.out / "summary.md").read_text()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def external_cluster(tmp_path):
    """``dask scheduler`` and ``dask worker`` (2 processes) on localhost; killed after."""
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0",
               DASK_TEMPORARY_DIRECTORY=str(tmp_path))    # their folders, the runners' too
    procs = []
    log = open(tmp_path / "cluster.log", "wb")
    try:
        procs.append(subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], stdout=log, stderr=subprocess.STDOUT, env=env,
            start_new_session=True))
        procs.append(subprocess.Popen(
            [str(dask), "worker", address, "--nworkers", "2", "--nthreads", "1",
             "--no-dashboard", "--host", "127.0.0.1"], stdout=log, stderr=subprocess.STDOUT,
            env=env, start_new_session=True))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=max(1, deadline - time.monotonic()))
                break
            except Exception:  # not up yet (OSError, a timeout of either kind)
                if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                    raise
                time.sleep(0.5)
        yield address
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        log.close()
    assert all(p.poll() is not None for p in procs)


def test_an_external_scheduler_and_workers_give_the_serial_rows(study, serial,
                                                                external_cluster, tmp_path):
    ext = replace(study, out=tmp_path / "ext")
    rows = ext.run(scheduler=external_cluster, progress=False)
    _same(rows, serial)
    assert (ext.out / "results.parquet").exists()


# ---------------------------------------------------------------- crashes
@pytest.fixture(scope="module")
def crash_fmu(tmp_path_factory):
    return build_c_fmu.build(tmp_path_factory.mktemp("faulty"), "pallet crash 0.345",
                             "PalletCrash")


def test_a_run_whose_fmu_segfaults_is_reported_crashed_once(built, crash_fmu, tmp_path):
    samples = monte_carlo_samples([Distribution("dipper.k_a_scale", "uniform", 0.8, 1.0)], 2,
                                  0)
    st = Study("montecarlo", samples, ["abrupt"], ["p"], tmp_path, duration=0.5,
               options={"ssp": str(built["ssp"]), "replace": {"load": str(crash_fmu)}})
    with DaskExecutor(workers=2) as ex:
        rows = st.run(executor=ex, progress=False)
        workers = ex.client.scheduler_info()["workers"]
        assert len(workers) == 2                       # the Dask workers survived
    assert len(rows) == 2
    for r in rows:
        assert r["status"] == "crashed" and r["instance"] == "load"
        assert "SIGSEGV" in r["error"] and "t = 0.344 s" in r["error"]
        assert r["rows"] == 345 and r["rms_error_m"] > 0    # the rows before the crash count
    assert [r["status"] for r in read_parquet(tmp_path / "results.parquet")] == ["crashed"] * 2


def test_a_persistent_runner_keeps_its_worker_and_replaces_it_after_a_crash(built, crash_fmu,
                                                                             tmp_path):
    """A study's runner per Dask worker: the same worker process runs one job after another
    (no start-up per run), a segfaulting FMU fails only its own run, the next run gets a fresh
    worker, and closing the runner ends its worker."""
    from cosim.runs.runner import Job

    ok = Job("cosim", "abrupt", "p", str(tmp_path), 0.2, {"ssp": str(built["ssp"])}, 60.0,
             plot=False)
    bad = replace(ok, duration=0.5, tag="crash",
                  options={**ok.options, "replace": {"load": str(crash_fmu)}})
    with Runner(1, persistent=True) as runner:
        first = runner.run([ok])[0]
        pid = runner._pool[0].proc.pid
        again = runner.run([replace(ok, tag="again")])[0]
        assert [first["status"], again["status"]] == ["complete", "complete"]
        assert runner._pool[0].proc.pid == pid          # the same interpreter ran both
        assert again["rms_error_m"] == first["rms_error_m"]
        crashed = runner.run([bad])[0]
        assert crashed["status"] == "crashed" and "SIGSEGV" in crashed["error"]
        assert runner._pool == []                       # the crashed worker is gone
        after = runner.run([replace(ok, tag="after")])[0]
        assert after["status"] == "complete" and after["rms_error_m"] == first["rms_error_m"]
        worker = runner._pool[0].proc
        assert worker.pid != pid
    assert worker.poll() is not None and runner._pool == []


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_a_process_pool_that_runs_study_tasks_leaves_no_folders(built, tmp_path, method):
    """run_job in the workers of a plain process pool (as the study bench's pools do): their
    runners and what they unpacked are removed when the pool ends, although a pool's worker
    ends without running atexit (the check of every test that nothing is left in the
    temporary folder, tests/conftest.py, fails the test otherwise)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from cosim.apps.study.tasks import run_job
    from cosim.runs.runner import Job

    job = Job("cosim", "abrupt", "p", str(tmp_path), 0.1, {"ssp": str(built["ssp"])}, 60.0,
              plot=False)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context(method)) as pool:
        rows = list(pool.map(run_job, [job, replace(job, tag="again")]))
    assert [r["status"] for r in rows] == ["complete", "complete"]


def test_a_task_that_kills_its_dask_worker_is_not_retried(study, tmp_path):
    """Beyond the isolation: even a task that takes its Dask worker down is run once."""
    marks = tmp_path / "attempts"

    def die(job):                       # pickled by value: a local function
        import os as _os

        with open(job.out, "a") as f:
            f.write("attempt\n")
        _os._exit(3)

    _, job = study.jobs()[0]
    with DaskExecutor(workers=2) as ex:
        rows = ex.map(die, [replace(job, out=str(marks))], on_error=_task_error)
    assert marks.read_text().count("attempt") == 1
    assert rows[0]["status"] == "crashed" and "not retried" in rows[0]["error"]


# ---------------------------------------------------------------- the command line
def test_the_sweep_command_writes_its_outputs(built, tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.run(
        [sys.executable, "-m", "cosim", "study", "sweep", "--ssp", str(built["ssp"]),
         "--set", "dipper.k_a_scale=0.8:1.0:2", "--set", "ctrl.gain_scale=1",
         "--controller", "p", "--duration", "0.5", "--workers", "1", "--no-progress",
         "--out", str(out)], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    rows = read_parquet(out / "results.parquet")
    assert [r["dipper.k_a_scale"] for r in rows] == [0.8, 1.0]
    assert all(r["status"] == "complete" for r in rows)
    assert rows[0]["rms_error_m"] != rows[1]["rms_error_m"]
    assert "| progressive | P | 2/2 |" in proc.stdout


@pytest.mark.parametrize("args, expect", [
    (["montecarlo", "--dist", "dipper.k_a_scale=beta:1:2"], "KIND one of"),
    (["montecarlo", "--dist", "dipper.nope=uniform:0:1", "--only"], "nope"),
    (["montecarlo", "--samples", "0"], "--samples"),
    (["sweep", "--set", "dipper.k_a_scale=0.8:1.0"], "N >= 1"),
])
def test_bad_study_options_are_refused_before_anything_runs(built, tmp_path, args, expect):
    proc = subprocess.run([sys.executable, "-m", "cosim", "study", *args, "--ssp",
                           str(built["ssp"]), "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and expect in proc.stderr, proc.stderr
    assert not (tmp_path / "x" / "results.parquet").exists()


def test_the_summary_has_quantiles_pairs_and_rank_correlations():
    from cosim.apps.study import correlations, paired, summarise

    rows = []
    for i in range(20):
        for c, scale in (("vff-pi-hp", 1.0), ("3smc", 3.0)):
            rows.append({"scenario": "progressive", "controller": c, "sample": i,
                         "status": "complete", "a.x": float(i), "a.y": float(i % 2),
                         "rms_error_m": scale * (1 + i), "peak_error_m": 1.0,
                         "final_error_m": -0.5, "max_pressure_pa": 2e7,
                         "hydraulic_energy_j": 1.0})
    rows.append({**rows[0], "sample": 99, "status": "crashed", "rms_error_m": None})
    s = summarise(rows)
    assert [(e["runs"], e["complete"]) for e in s] == [(21, 20), (20, 20)]
    assert s[0]["rms_error_m"]["median"] == pytest.approx(10.5)
    assert s[0]["rms_error_m"]["q05"] == pytest.approx(np.quantile(np.arange(1, 21), 0.05))
    assert s[0]["final_error_m"]["median"] == 0.5             # absolute value
    (pair,) = paired(rows)
    assert (pair["a_better"], pair["samples"], pair["median_rms_ratio"]) == (20, 20,
                                                                             pytest.approx(1 / 3))
    rho = correlations(rows, ["a.x", "a.y"])
    assert rho[0]["spearman"]["a.x"] == pytest.approx(1.0)
    assert list(rho[0]["spearman"]) == ["a.x", "a.y"]         # strongest first


def test_sigterm_stops_a_study_keeping_its_rows_and_leaving_no_runs(built, tmp_path):
    """SIGTERM (as Ctrl-C) while runs are in flight: they stop, their temporary folders go,
    results.parquet has every run (interrupted ones so marked), the exit status is 130. (The
    runs are long, 120 s, so that on a fast machine they are still in flight a second after
    their first rows.)"""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "out"
    env = dict(os.environ, TMPDIR=str(tmp))
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "study", "montecarlo", "--ssp", str(built["ssp"]),
         "--samples", "2", "--controller", "p", "--duration", "120", "--workers", "2",
         "--no-progress", "--out", str(out)], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while not list(tmp.glob("backhoe_study_*/*.csv.part")):     # runs streaming rows
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.2)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    rows = read_parquet(out / "results.parquet")
    assert [r["status"] for r in rows] == ["interrupted", "interrupted"]
    assert "interrupted" in stderr
    time.sleep(1.0)
    assert not list(tmp.glob("backhoe_study_*")) and not list(tmp.glob("backhoe_runs_*"))
    left = subprocess.run(["pgrep", "-f", f"cosim.runs.runner --serve {tmp}"], capture_output=True,
                          text=True).stdout.split()
    assert not left


def test_resume_keeps_the_complete_runs_and_runs_only_the_new_samples(study, serial):
    """After the local-cluster study: 3 samples of the same seed are the 2 before and one
    more; --resume runs only the new sample's runs and keeps the others' rows as they were."""
    if not (study.out / "results.parquet").exists():      # this test run alone
        with DaskExecutor(workers=2) as ex:
            study.run(executor=ex, progress=False)
    before = read_parquet(study.out / "results.parquet")
    assert len(before) == 4
    more = replace(study, samples=monte_carlo_samples(default_distributions(), 3, SEED))
    assert [s.values for s in more.samples[:2]] == [s.values for s in study.samples]
    calls = []
    with DaskExecutor(workers=2) as ex:
        real = ex.map

        def counting(fn, items, *a, **k):
            calls.append(len(items))
            return real(fn, items, *a, **k)

        ex.map = counting
        rows = more.run(executor=ex, progress=False, resume=True)
    assert calls == [2] and len(more.kept) == 4 and len(rows) == 6
    old = {(r["tag"], r["controller"]): r for r in before}
    for r in rows:
        if r["tag"] in ("s0000", "s0001"):
            assert r == old[(r["tag"], r["controller"])]        # wall time included: not rerun
        else:
            assert r["status"] == "complete"
    # another fixed parameter: nothing can be kept
    other = replace(more, fixed={"ctrl": {"gain_scale": 1.0}})
    assert other.reusable(other.jobs()) == {}


def test_a_stop_asked_while_the_results_are_written_ends_the_study_after_them(study, serial,
                                                                             monkeypatch):
    """Ctrl-C (a real SIGINT) once the runs are over, while the results are written: the files
    are written whole, and the study ends as interrupted (before, the KeyboardInterrupt broke
    off the writing half-way, with a traceback)."""
    if not (study.out / "results.parquet").exists():      # this test run alone
        with DaskExecutor(workers=2) as ex:
            study.run(executor=ex, progress=False)
    write = Study.write

    def interrupted_write(self, rows, wall):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)                                   # delivered before the writing
        write(self, rows, wall)

    monkeypatch.setattr(Study, "write", interrupted_write)
    again = replace(study, interrupted=False)
    rows = again.run(progress=False, resume=True)         # every run kept: only the writing
    assert again.interrupted and len(rows) == 4
    assert all(r["status"] == "complete" for r in rows)
    assert len(read_parquet(study.out / "results.parquet")) == 4
    doc = json.loads((study.out / "summary.json").read_text())
    assert doc["resumed_runs"] == 4
    assert (study.out / "sensitivity.png").stat().st_size > 0
