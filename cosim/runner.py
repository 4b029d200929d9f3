"""Runs in isolated worker processes: a crash, a hang or an interrupt loses nothing computed.

Every run (:class:`Job`) executes in a worker process of its own (``python -m cosim.runner
JOB.json``), so an FMU that segfaults or hangs takes down only its own run:

- **Streaming.** The worker writes its rows straight to ``<stem>.csv.part`` in the output
  folder (:class:`~cosim.results.StreamingResult`), so memory does not grow with the duration
  and every row computed is on disk; a small memory-mapped :class:`~cosim.results.Probe` says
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

    @property
    def stem(self) -> str:
        return f"{self.scenario}_{self.controller}"

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.scenario, self.controller, self.engine)

    def config(self) -> dict:
        """What makes two runs the same (for resuming)."""
        return {"engine": self.engine, "duration": self.duration,
                "options": {k: v for k, v in sorted(self.options.items())}}


def default_timeout(engine: str, duration: float) -> float:
    """Wall-time limit of a run (s): generous against the measured real-time factors (about
    0.45 for the co-simulation, 5 for the reference, each doubled for a busy machine)."""
    return 60.0 + (15.0 if engine == "reference" else 3.0) * duration


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


# ---------------------------------------------------------------------- the worker
def _worker(job_file: Path) -> int:
    """Run one job (in the worker process); writes ``result.json`` beside ``job_file``."""
    import faulthandler

    spec = json.loads(job_file.read_text())
    job = Job(**spec["job"])
    run_dir = job_file.parent
    stop = {"signal": None}

    def ask_to_stop(signum, _frame):
        stop["signal"] = signum          # checked between steps: never inside an FMU

    signal.signal(signal.SIGINT, ask_to_stop)
    signal.signal(signal.SIGTERM, ask_to_stop)
    faulthandler.enable()                # a crash prints its Python stack to the log

    from .campaign import simulate
    from .plots import plot_run
    from .results import Probe, StreamingResult

    out = Path(job.out)
    part = out / f"{job.stem}.csv.part"
    probe = Probe(run_dir / "probe")
    n_rows = int(round(job.duration * 1000)) + 1
    rec = StreamingResult(part, job.scenario, job.controller, job.engine, n_rows, probe)
    options = dict(job.options)
    if job.engine == "cosim":
        options.update(probe=probe, workdir=run_dir / "work")
    try:
        result = simulate(job.engine, job.scenario, job.controller, job.duration,
                          recorder=rec, should_stop=lambda: stop["signal"] is not None,
                          **options)
        row = result.summary()
        status = ("complete" if result.error is None
                  else "interrupted" if stop["signal"] is not None else "failed")
    except Exception as exc:  # a run must report, not die: bad system, bad option
        rec.finish(wall_time=0.0, error=f"{type(exc).__name__}: {exc}")
        row = rec.summary()
        status = "failed"
    row["status"] = status
    if status == "complete":
        final = out / f"{job.stem}.csv"
        part.replace(final)
        row["csv"] = final.name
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


def _jsonable(o):
    import numpy as np

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


# ---------------------------------------------------------------------- the runner
@dataclass
class _Running:
    job: Job
    proc: subprocess.Popen
    dir: Path
    started: float
    log: object
    verdict: str | None = None        # timeout / interrupted, decided by the runner
    kill_at: float | None = None


class Runner:
    """Runs jobs in worker processes, ``workers`` at a time (see the module docstring)."""

    def __init__(self, workers: int = 1, on_result: Callable[[dict], None] | None = None):
        self.workers = max(1, int(workers))
        self.on_result = on_result
        self.stopped_by: int | None = None

    def run(self, jobs: Sequence[Job]) -> list[dict]:
        """Run ``jobs``; the rows of the finished and stopped runs in the order of ``jobs``."""
        pending = list(jobs)
        running: list[_Running] = []
        rows: dict[tuple, dict] = {}
        root = Path(tempfile.mkdtemp(prefix="backhoe_runs_"))
        previous = {}
        if _main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, self._stop)
        try:
            while pending or running:
                while pending and len(running) < self.workers and self.stopped_by is None:
                    running.append(self._start(pending.pop(0), root))
                time.sleep(0.02)
                now = time.monotonic()
                for r in list(running):
                    if r.proc.poll() is not None:
                        running.remove(r)
                        row = self._collect(r)
                        rows[r.job.key] = row
                        if self.on_result is not None:
                            self.on_result(row)
                        continue
                    if self.stopped_by is not None and r.verdict is None:
                        self._terminate(r, "interrupted", now)
                    elif r.verdict is None and now - r.started > r.job.timeout:
                        self._terminate(r, "timeout", now)
                    elif r.kill_at is not None and now > r.kill_at:
                        r.proc.kill()
                if self.stopped_by is not None:
                    pending.clear()
        finally:
            for r in running:           # only after an exception of the runner itself
                r.proc.kill()
                r.proc.wait()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            shutil.rmtree(root, ignore_errors=True)
        return [rows[j.key] for j in jobs if j.key in rows]

    def _stop(self, signum, _frame) -> None:
        if self.stopped_by is None:
            self.stopped_by = signum

    def _start(self, job: Job, root: Path) -> _Running:
        run_dir = Path(tempfile.mkdtemp(prefix=f"{job.stem}_", dir=root))
        job_file = run_dir / "job.json"
        job_file.write_text(json.dumps({"job": asdict(job)}))
        log = open(run_dir / "worker.log", "wb")
        env = dict(os.environ, TMPDIR=str(run_dir))
        proc = subprocess.Popen([sys.executable, "-m", "cosim.runner", str(job_file)],
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env, start_new_session=True)
        return _Running(job, proc, run_dir, time.monotonic(), log)

    @staticmethod
    def _terminate(r: _Running, verdict: str, now: float) -> None:
        r.verdict = verdict
        r.kill_at = now + GRACE
        try:
            r.proc.send_signal(signal.SIGTERM)
        except ProcessLookupError:
            pass

    def _collect(self, r: _Running) -> dict:
        r.log.close()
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
        from .results import Probe, summary_row

        job = r.job
        code = r.proc.returncode
        how = signal_name(-code) if code < 0 else f"exit status {code}"
        probe = {}
        if (r.dir / "probe").exists():
            probe = Probe(r.dir / "probe", create=False).values()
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
        n = int(probe.get("rows", 0))
        row = summary_row(job.scenario, job.controller, job.engine, n, probe.get("sum_e2", 0.0),
                          probe.get("max_e", 0.0), t, time.monotonic() - r.started, error,
                          probe.get("max_p", 0.0), probe.get("energy", 0.0))
        row["status"] = status
        row["instance"] = instance
        part = Path(job.out) / f"{job.stem}.csv.part"
        if part.exists():
            partial = Path(job.out) / f"{job.stem}.partial.csv"
            part.replace(partial)
            row["csv"] = partial.name
        row["config"] = job.config()
        return row


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    raise SystemExit(_worker(Path(sys.argv[1])))
