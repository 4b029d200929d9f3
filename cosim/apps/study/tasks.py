"""One run of a study as a task (:func:`run_job`) and the Dask executor that runs the tasks
(:class:`DaskExecutor`)."""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from cosim.core.cleanup import at_exit
from cosim.runs.runner import Job, Runner

METRICS = ("rms_error_m", "peak_error_m", "final_error_m", "max_pressure_pa",
           "hydraulic_energy_j")
"""The metrics of a run that a study summarises."""


# ---------------------------------------------------------------------- one run (the task)
def run_job(job: Job) -> dict:
    """Run ``job`` in an isolated ``python -m cosim.runs.runner`` worker and return its row,
    with the final tracking error read from the run's time series.

    This is the Dask task. The worker is this process's persistent one (:func:`_runner`): it
    keeps its imports and the unpacked system from one task to the next, and a run that
    crashes or hangs it fails alone, the next task getting a fresh worker. The run's files go
    to a temporary folder on the executing host, removed afterwards; a run that does not
    complete keeps the tail of its worker log in the row (``log_tail``).
    """
    ssp = job.options.get("ssp")
    if job.engine == "cosim" and ssp is not None and not Path(ssp).exists():
        return _failed_row(job, f"system file {ssp} not found on host {os.uname().nodename}: "
                                "the FMUs must be on a path every worker can read")
    with tempfile.TemporaryDirectory(prefix="backhoe_study_") as tmp:
        mine = replace(job, out=tmp, plot=False)
        runner = _runner()
        _ACTIVE.add(runner)
        try:
            rows = runner.run([mine])
        finally:
            _ACTIVE.discard(runner)
        if not rows:
            return _failed_row(job, "the run returned no result", "interrupted")
        row = rows[0]
        csv = Path(tmp) / str(row.get("csv", ""))
        row["final_error_m"] = _final_error(csv) if row.get("csv") and csv.is_file() else None
        log = Path(tmp) / str(row.get("log", ""))
        if row.get("log") and log.is_file():
            row["log_tail"] = log.read_text(errors="replace")[-2000:]
    row["host"] = os.uname().nodename
    for k in ("csv", "png", "log", "config"):
        row.pop(k, None)
    return row


_ACTIVE: set = set()
"""The runners of the tasks running in this (Dask worker) process."""

_RUNNERS = threading.local()


def _runner() -> Runner:
    """This thread's persistent runner of one worker (a Dask worker runs one task per thread
    at a time), closed at the end of the process (:func:`~cosim.core.cleanup.at_exit`, also
    in a process pool's worker). In a Dask worker its folder is in the
    worker's own, which Dask removes when the worker closes, and when a worker that died left
    it, at the start of the next worker (a Dask worker's process ends without running
    ``atexit``)."""
    runner = getattr(_RUNNERS, "runner", None)
    if runner is None:
        runner = _RUNNERS.runner = Runner(1, persistent=True, tmpdir=_dask_worker_folder())
        at_exit(runner.close)
    return runner


def _dask_worker_folder() -> str | None:
    """The local directory of the Dask worker this runs in, or None outside a worker."""
    try:
        from distributed import get_worker

        return get_worker().local_directory
    except (ImportError, ValueError):
        return None


def stop_active_runs() -> int:
    """Ask every run in flight in this process to stop (run on each Dask worker when a study
    is interrupted): each ends at its next step as ``interrupted``, keeping its rows' metrics,
    and its temporary files are removed, as a campaign's runs on Ctrl-C."""
    import signal

    runners = list(_ACTIVE)
    for r in runners:
        r._stop(signal.SIGTERM, None)
    return len(runners)


def _final_error(csv: Path) -> float | None:
    """The ``error`` column of the last row of a run's CSV."""
    with open(csv, "rb") as f:
        header = f.readline().decode().strip().split(",")
        f.seek(0, os.SEEK_END)
        size = f.tell()
        f.seek(max(0, size - 4096))
        lines = f.read().decode(errors="replace").strip().splitlines()
    if not lines or lines[-1].startswith(header[0] + ","):
        return None
    try:
        return float(lines[-1].split(",")[header.index("error")])
    except (ValueError, IndexError):
        return None


def _failed_row(job: Job, error: str, status: str = "failed") -> dict:
    return {"scenario": job.scenario, "controller": job.controller, "engine": job.engine,
            "status": status, "error": error, "rms_error_m": None, "peak_error_m": None,
            "final_error_m": None, "max_pressure_pa": None, "hydraulic_energy_j": None,
            "sim_time_s": 0.0, "wall_time_s": 0.0, "rows": 0}


# ---------------------------------------------------------------------- executors
class DaskExecutor:
    """Runs tasks on a Dask cluster: an embedded :class:`~distributed.LocalCluster` of
    ``workers`` single-threaded processes (default: one per core), or the cluster of
    ``scheduler`` (``tcp://HOST:PORT``). Use as a context manager."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        self.scheduler = scheduler
        self.workers = workers
        self.client = None
        self.cluster = None
        self._scratch: Path | None = None   # the embedded cluster's folder, removed on exit
        self.startup_s = math.nan
        self.interrupted = False

    def __enter__(self) -> DaskExecutor:
        import logging

        import dask
        from distributed import Client, LocalCluster

        t0 = time.perf_counter()
        try:
            if self.scheduler:
                self.client = Client(self.scheduler, timeout=30)
            else:
                n = self.workers or os.cpu_count() or 1
                self._scratch = Path(tempfile.mkdtemp(prefix="backhoe_dask_"))
                with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                                      "temporary-directory": str(self._scratch)}):
                    self.cluster = LocalCluster(
                        n_workers=n, threads_per_worker=1, processes=True,
                        dashboard_address=":0", silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
                self.client.wait_for_workers(n, timeout=120)
        except BaseException:       # a cluster that did not start leaves nothing running
            self.__exit__(None, None, None)
            raise
        self.startup_s = time.perf_counter() - t0
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        finally:
            if self._scratch is not None:
                shutil.rmtree(self._scratch, ignore_errors=True)

    def map(self, fn: Callable, items: Sequence, on_done: Callable[[], None] | None = None,
            on_error: Callable | None = None) -> list:
        """``fn(item)`` for every item, each a task of its own (``retries=0``), results in
        the order of ``items``. A task that raises or kills its worker gives
        ``on_error(item, exc)`` (default: re-raise)."""
        from distributed import as_completed

        futures = [self.client.submit(fn, item, pure=False, retries=0) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        out: list = [None] * len(items)
        done = [False] * len(items)
        try:
            for f in as_completed(futures):
                i = index[f.key]
                try:
                    out[i] = f.result()
                except Exception as exc:  # KilledWorker, an exception in the task
                    if on_error is None:
                        raise
                    out[i] = on_error(items[i], exc)
                done[i] = True
                if on_done is not None:
                    on_done()
        except KeyboardInterrupt as exc:  # Ctrl-C: what finished is kept
            self.interrupted = True
            if on_error is None:
                raise
            self._stop_runs(futures, index, out, done)
            for i, ok in enumerate(done):
                if not ok:
                    out[i] = on_error(items[i], exc)
        finally:
            for f in futures:
                f.cancel()
        return out


    def _stop_runs(self, futures, index, out, done, wait_s: float = 10.0) -> None:
        """Cancel every task not finished and stop the runs in flight on every worker
        (:func:`stop_active_runs`, repeated until none is left, at most ``wait_s``), so that
        they end at their next step and remove their temporary files before the cluster
        closes. Their rows are ``interrupted``."""
        pending = [f for f in futures if not done[index[f.key]]]
        deadline = time.monotonic() + wait_s
        try:
            self.client.cancel(pending)
            while time.monotonic() < deadline:
                if not any(self.client.run(stop_active_runs).values()):
                    break
                time.sleep(0.5)
        except Exception:  # a cluster going away: nothing more to stop
            pass


def _task_error(job: Job, exc: BaseException) -> dict:
    """The row of a task whose Dask worker died or raised: crashed or failed, once."""
    from distributed import KilledWorker

    if isinstance(exc, KeyboardInterrupt):
        return _failed_row(job, "interrupted before it finished", "interrupted")
    if isinstance(exc, KilledWorker):
        return _failed_row(job, f"the Dask worker running it died (not retried): {exc}",
                           "crashed")
    return _failed_row(job, f"{type(exc).__name__}: {exc}")
