"""Runs in isolated worker processes: a crash, a hang or an interrupt loses nothing computed.

Every run (:class:`Job`) executes in a worker process, never in the runner's: ``workers``
persistent workers (``python -m cosim.runs.runner --serve CACHE``) take the jobs one after another,
keeping their imports and the unpacked system file between runs
(:func:`cosim.core.engine.prepared_system`). An FMU that segfaults or hangs takes down only its
worker: the run in flight is reported as below, and the next runs get a fresh worker.
``python -m cosim.runs.runner JOB.json`` runs one job alone the same way.

- **Streaming.** The worker writes its rows straight to ``<stem>.csv.part`` in the output
  folder (:class:`~cosim.core.results.StreamingResult`), so memory does not grow with the duration
  and every row computed is on disk; a small memory-mapped :class:`~cosim.core.results.Probe` says
  which instance was being called and holds the running metrics.
- **Outcomes.** ``complete``: the CSV is renamed ``<stem>.csv`` and ``<stem>.png`` is written
  (both through a temporary name, so a reader never sees half a file). Anything else -
  ``failed`` (an FMU error, reported by the run), ``crashed`` (the worker died of a signal),
  ``timeout`` (killed after the run's wall-time limit) or ``interrupted`` - leaves the rows in
  ``<stem>.partial.csv`` and no plot, and the summary row names the signal, the instance being
  called and the simulated time. Exactly the runs that failed are marked failed.
- **Limits.** Each run has a wall-time limit (:func:`default_timeout`, or the job's own); past
  it the worker gets SIGTERM and, if it does not stop within :data:`GRACE` s (stuck inside an
  FMU), SIGKILL.
- **Interrupts.** SIGINT or SIGTERM to the runner: no new run starts, the workers in flight
  are asked to stop (they end at the next step and report ``interrupted``) and killed after
  :data:`GRACE` s; :func:`run_jobs` returns what finished and the signal, so the caller can
  write its summary and exit 128 + signal. No worker outlives the runner.
- **Temporary files.** Each run unpacks the system and its FMUs into a folder of its own under
  one temporary root, removed when the run ends, whatever the outcome.
- **Persistent runners.** ``Runner(persistent=True)`` keeps its idle workers between calls of
  :meth:`Runner.run` (a study's tasks on one Dask worker: no interpreter start-up per run), a
  worker being replaced after a crash, a timeout, an interrupt or :data:`RECYCLE_AFTER` runs;
  :meth:`Runner.close` (or the end of the process: the workers read their jobs from a pipe
  and end when it closes) retires them.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

GRACE = 2.0
"""Seconds a worker has to stop after SIGTERM before it is killed."""

RECYCLE_AFTER = 200
"""Runs a persistent worker takes before it is replaced by a fresh one (what one interpreter
accumulates over thousands of runs - loaded FMU libraries, caches - is let go)."""

STATUSES = ("complete", "failed", "crashed", "timeout", "interrupted")


@dataclass(frozen=True)
class Job:
    """One run: engine, scenario, controller, run length and where its files go."""

    engine: str
    scenario: str
    controller: str
    out: str
    duration: float
    options: dict = field(default_factory=dict)
    timeout: float = 600.0
    tag: str = ""
    """Names one of several runs of the same scenario, controller and engine (a study's sample,
    e.g. ``s0007``); empty for a campaign's runs, whose stem and key stay as they were."""
    plot: bool = True
    """Write ``<stem>.png`` when the run completes (a study's many runs skip it)."""

    @property
    def stem(self) -> str:
        base = f"{self.scenario}_{self.controller}"
        return f"{base}_{self.tag}" if self.tag else base

    @property
    def key(self) -> tuple:
        base = (self.scenario, self.controller, self.engine)
        return (*base, self.tag) if self.tag else base

    def config(self) -> dict:
        """What makes two runs the same (for resuming)."""
        return {"engine": self.engine, "duration": self.duration,
                "options": {k: v for k, v in sorted(self.options.items())}}


def default_timeout(engine: str, duration: float) -> float:
    """Wall-time limit of a run (s): generous against the measured real-time factors (about
    0.2-0.45 for the co-simulation, 0.6-0.8 for the CVODE reference and about 5 for scipy's
    Radau over the compiled kernels, each doubled for a busy machine)."""
    return 60.0 + (15.0 if engine == "reference" else 3.0) * duration


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


# ---------------------------------------------------------------------- the worker
def _worker(job_file: Path, stop: stop_signals_held | None = None,
            cache: Path | None = None) -> int:
    """Run one job (in a worker process); writes ``result.json`` beside ``job_file``.

    ``stop.signum`` is checked between steps (set by the signal handlers); ``cache`` is the
    worker's folder for the unpacked system (:func:`cosim.core.engine.prepared_system`).
    """
    import faulthandler

    spec = json.loads(job_file.read_text())
    job = Job(**spec["job"])
    run_dir = job_file.parent
    if stop is None:
        stop = _stop_on_signals()
    faulthandler.enable()                # a crash prints its Python stack to the log

    from cosim.core.plots import plot_run
    from cosim.core.results import Probe, StreamingResult

    from .simulate import simulate

    out = Path(job.out)
    part = out / f"{job.stem}.csv.part"
    probe = Probe(run_dir / "probe")
    n_rows = int(round(job.duration * 1000)) + 1
    rec = StreamingResult(part, job.scenario, job.controller, job.engine, n_rows, probe)
    options = dict(job.options)
    if job.engine == "cosim":
        # a one-job worker unpacks into the run's folder, which the runner removes
        options.update(probe=probe, workdir=run_dir / "work",
                       cache=cache if cache is not None else False)
    try:
        if stop.signum is not None:   # asked to stop while starting up
            rec.finish(wall_time=0.0, error=f"{job.engine} {job.scenario}/{job.controller}: "
                                            "interrupted at t = 0 s, before the start")
            row, status = rec.summary(), "interrupted"
        else:
            result = simulate(job.engine, job.scenario, job.controller, job.duration,
                              recorder=rec, should_stop=lambda: stop.signum is not None,
                              **options)
            row = result.summary()
            status = ("complete" if result.error is None
                      else "interrupted" if stop.signum is not None else "failed")
    except Exception as exc:  # a run must report, not die: bad system, bad option
        rec.finish(wall_time=0.0, error=f"{type(exc).__name__}: {exc}")
        row = rec.summary()
        status = "failed"
    row["status"] = status
    if status == "complete":
        final = out / f"{job.stem}.csv"
        part.replace(final)
        row["csv"] = final.name
        if job.plot:
            png = out / f"{job.stem}.png"
            tmp_png = out / f"{job.stem}.png.part.png"
            plot_run(rec.decimated, tmp_png)
            tmp_png.replace(png)
            row["png"] = png.name
    else:
        partial = out / f"{job.stem}.partial.csv"
        part.replace(partial)
        row["csv"] = partial.name
    row["config"] = job.config()
    tmp = run_dir / "result.json.part"
    tmp.write_text(json.dumps(row, default=_jsonable))
    tmp.replace(run_dir / "result.json")
    return 0


def _stop_on_signals() -> stop_signals_held:
    """SIGINT and SIGTERM held for the rest of the worker's life: checked between steps, never
    raised inside an FMU."""
    stop = stop_signals_held()
    stop.hold()
    return stop


def _serve(cache: Path) -> int:
    """A persistent worker: runs the job files named on stdin, one per line, one after another,
    until stdin closes or a stop signal arrives. Each job's output goes to the ``worker.log``
    beside its job file; the unpacked system is kept in ``cache`` for the next jobs."""
    stop = _stop_on_signals()
    saved = (os.dup(1), os.dup(2))
    for line in sys.stdin:
        job_file = Path(line.strip())
        if not line.strip():
            continue
        log = os.open(job_file.parent / "worker.log", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.environ["TMPDIR"] = str(job_file.parent)
        tempfile.tempdir = None
        try:
            _worker(job_file, stop, cache)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(log)
        if stop.signum is not None:
            break
    return 0


def _jsonable(o):
    import numpy as np

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


# ---------------------------------------------------------------------- the runner
@dataclass
class _Running:
    job: Job
    proc: subprocess.Popen            # the worker running it
    dir: Path
    started: float
    verdict: str | None = None        # timeout / interrupted, decided by the runner
    kill_at: float | None = None


@dataclass
class _Worker:
    proc: subprocess.Popen
    cache: Path
    running: _Running | None = None
    retiring: bool = False            # asked to stop: takes no more jobs
    runs: int = 0                     # jobs sent to it


class Runner:
    """Runs jobs in worker processes, ``workers`` at a time (see the module docstring). The
    workers' folders are made in ``tmpdir`` (default: the system's temporary folder)."""

    def __init__(self, workers: int = 1, on_result: Callable[[dict], None] | None = None,
                 persistent: bool = False, tmpdir: str | Path | None = None):
        self.workers = max(1, int(workers))
        self.on_result = on_result
        self.persistent = persistent
        self.tmpdir = tmpdir
        self.stopped_by: int | None = None
        self._pool: list[_Worker] = []      # the idle workers kept between runs (persistent)
        self._root: Path | None = None

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Retire the workers kept between runs and remove their folders."""
        for w in self._pool:
            self._retire(w)
        self._pool = []
        if self._root is not None:
            shutil.rmtree(self._root, ignore_errors=True)
            self._root = None

    def run(self, jobs: Sequence[Job]) -> list[dict]:
        """Run ``jobs``; the rows of the finished and stopped runs in the order of ``jobs``."""
        pending = list(jobs)
        rows: dict[tuple, dict] = {}
        if self.persistent:
            if self._root is None or not self._root.is_dir():
                self._root = Path(tempfile.mkdtemp(prefix="backhoe_runs_", dir=self.tmpdir))
            root, pool, self._pool = self._root, self._pool, []
        else:
            root, pool = Path(tempfile.mkdtemp(prefix="backhoe_runs_", dir=self.tmpdir)), []
        signals = stop_signals_held(self._stop)   # checked between polls, never raised
        signals.hold()
        try:
            while pending or any(w.running for w in pool):
                while pending and self.stopped_by is None:
                    idle = [w for w in pool if w.running is None and not w.retiring
                            and w.proc.poll() is None]
                    if not idle and len([w for w in pool if not w.retiring]) >= self.workers:
                        break
                    w = idle[0] if idle else self._spawn(root)
                    if not idle:
                        pool.append(w)
                    w.running = self._send(w, pending.pop(0), root)
                    w.runs += 1
                time.sleep(0.02)
                now = time.monotonic()
                for w in pool:
                    r = w.running
                    if r is None:
                        continue
                    dead = w.proc.poll() is not None
                    if dead or (r.dir / "result.json").exists():
                        w.running = None
                        if r.verdict is not None or w.runs >= RECYCLE_AFTER:
                            w.retiring = True
                        row = self._collect(r)
                        rows[r.job.key] = row
                        if self.on_result is not None:
                            self.on_result(row)
                        continue
                    if self.stopped_by is not None and r.verdict is None:
                        self._terminate(w, "interrupted", now)
                    elif r.verdict is None and now - r.started > r.job.timeout:
                        self._terminate(w, "timeout", now)
                    elif r.kill_at is not None and now > r.kill_at:
                        _kill(w.proc)
                pool = [w for w in pool if w.proc.poll() is None or w.running is not None]
                if self.stopped_by is not None:
                    pending.clear()
        finally:
            keep = [] if not self.persistent or self.stopped_by is not None else [
                w for w in pool if w.running is None and not w.retiring and w.proc.poll() is None]
            for w in pool:
                if w not in keep:
                    self._retire(w)
            signals.release()
            if self.persistent:
                # a stop ends the run it was asked during (or, asked before it started, this
                # one); the next run starts afresh
                self._pool, self.stopped_by = keep, None
            else:
                shutil.rmtree(root, ignore_errors=True)
        return [rows[j.key] for j in jobs if j.key in rows]

    def _stop(self, signum, _frame) -> None:
        if self.stopped_by is None:
            self.stopped_by = signum

    @staticmethod
    def _spawn(root: Path) -> _Worker:
        cache = Path(tempfile.mkdtemp(prefix="worker_", dir=root))
        env = dict(os.environ, TMPDIR=str(cache))
        log = open(cache / "serve.log", "wb")
        proc = subprocess.Popen([sys.executable, "-m", "cosim.runs.runner", "--serve", str(cache)],
                                stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)
        log.close()
        return _Worker(proc, cache)

    @staticmethod
    def _send(w: _Worker, job: Job, root: Path) -> _Running:
        run_dir = Path(tempfile.mkdtemp(prefix=f"{job.stem}_", dir=root))
        job_file = run_dir / "job.json"
        job_file.write_text(json.dumps({"job": asdict(job)}))
        r = _Running(job, w.proc, run_dir, time.monotonic())
        try:
            w.proc.stdin.write(f"{job_file}\n".encode())
            w.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass                         # the worker is gone: collected as crashed
        return r

    @staticmethod
    def _retire(w: _Worker) -> None:
        """Let an idle worker end (stdin closed); kill one that does not."""
        try:
            w.proc.stdin.close()
        except OSError:
            pass
        try:
            w.proc.wait(timeout=GRACE if w.running is None else 0.0)
        except subprocess.TimeoutExpired:
            _kill(w.proc)
            w.proc.wait()

    @staticmethod
    def _terminate(w: _Worker, verdict: str, now: float) -> None:
        r = w.running
        r.verdict = verdict
        r.kill_at = now + GRACE
        w.retiring = True
        try:
            os.killpg(w.proc.pid, signal.SIGTERM)
        except (ProcessLookupError, PermissionError):
            pass

    def _collect(self, r: _Running) -> dict:
        try:
            result = r.dir / "result.json"
            if result.exists():
                row = json.loads(result.read_text())
                if r.verdict is not None and row["status"] != "complete":
                    row["status"] = r.verdict
                    if r.verdict == "timeout":
                        row["error"] = (f"stopped after the {r.job.timeout:g} s wall-time "
                                        f"limit: {row.get('error')}")
            else:
                if r.proc.poll() is None:
                    r.proc.wait()
                row = self._died(r)
            log = r.dir / "worker.log"
            if row["status"] != "complete" and log.exists() and log.stat().st_size:
                kept = Path(r.job.out) / f"{r.job.stem}.worker.log"
                shutil.copyfile(log, kept)   # the worker's own messages, e.g. a crash's stack
                row["log"] = kept.name
        finally:
            shutil.rmtree(r.dir, ignore_errors=True)
        return row

    def _died(self, r: _Running) -> dict:
        """The row of a worker that ended without a result: crashed or killed."""
        from cosim.core.engine import recover_rows
        from cosim.core.results import Probe, replay_metrics, summary_row

        job = r.job
        code = r.proc.returncode
        how = signal_name(-code) if code < 0 else f"exit status {code}"
        probe = {}
        if (r.dir / "probe").exists():
            probe = Probe(r.dir / "probe", create=False).values()
            part = Path(job.out) / f"{job.stem}.csv.part"
            if part.exists() and recover_rows(r.dir / "probe", part):
                probe.update(replay_metrics(part))   # the rows the master made before it died
        instance = None
        names_file = r.dir / "work" / "order.json"
        if probe.get("instance", -1) >= 0 and names_file.exists():
            names = json.loads(names_file.read_text())
            k = int(probe["instance"])
            instance = names[k] if k < len(names) else None
        t = probe.get("last_t", 0.0)
        status = r.verdict or "crashed"
        where = f" while calling instance {instance!r}" if instance else ""
        error = f"worker process ended by {how}{where} at t = {t:.6g} s"
        if status == "timeout":
            error = f"no result within {job.timeout:g} s wall; {error}"
        part = Path(job.out) / f"{job.stem}.csv.part"
        n = int(probe.get("rows", 0))
        row = summary_row(job.scenario, job.controller, job.engine, n, probe.get("sum_e2", 0.0),
                          probe.get("max_e", 0.0), t, time.monotonic() - r.started, error,
                          probe.get("max_p", 0.0), probe.get("energy", 0.0))
        row["status"] = status
        row["instance"] = instance
        if part.exists():
            partial = Path(job.out) / f"{job.stem}.partial.csv"
            part.replace(partial)
            row["csv"] = partial.name
        row["config"] = job.config()
        return row


class stop_signals_held:
    """SIGINT and SIGTERM held from :meth:`hold` to :meth:`release` (or over a ``with``
    block): a signal that arrives then is kept in :attr:`signum` (the first one) and passed to
    ``on_signal(signum, frame)`` if given, instead of raising ``KeyboardInterrupt`` or ending
    the process half-way through a run or the writing of results; the handlers before are
    restored on release. Outside the main thread (where handlers cannot be set) it holds
    nothing."""

    def __init__(self, on_signal=None) -> None:
        self.signum: int | None = None
        self._on_signal = on_signal
        self._previous: dict = {}

    def _keep(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        if self._on_signal is not None:
            self._on_signal(signum, frame)

    def hold(self) -> None:
        if _main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._keep)

    def release(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def __enter__(self) -> stop_signals_held:
        self.hold()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


if __name__ == "__main__":
    if sys.argv[1:2] == ["--serve"]:
        raise SystemExit(_serve(Path(sys.argv[2])))
    raise SystemExit(_worker(Path(sys.argv[1])))
