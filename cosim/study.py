"""Studies at scale on Dask: robustness Monte Carlo and parameter sweeps.

A study is a set of *samples* - one ``{instance: {name: value}}`` override each, drawn from
stated distributions (:func:`monte_carlo_samples`) or laid on a grid or a Latin hypercube
(:func:`sweep_samples`) - and every controller and scenario asked for is run on *the same*
samples (common random numbers: a difference between two controllers is never a difference
of their draws). One run is one :class:`~cosim.runner.Job` with the sample's tag.

**Where the runs execute.** Each run is one ``dask.distributed`` task on a cluster: by default
a :class:`~distributed.LocalCluster` of one single-threaded worker process per core, started
and stopped by the study; with ``scheduler="tcp://HOST:PORT"`` an existing cluster
(``dask scheduler``, ``dask worker``). The task (:func:`run_job`) runs its job through the
campaign's own machinery (:class:`~cosim.runner.Runner`) in a fresh ``python -m cosim.runner``
interpreter of its own, which builds nothing: the system file and its FMUs were built once by
the client (:func:`cosim.engine.ensure_built`) and are read from their path, which on a
remote cluster must be a shared folder mounted at the same path on every host.

**A run that crashes is reported failed once.** An FMU that segfaults kills only the run's
interpreter: the Dask worker survives and returns the ``crashed`` row with the signal, the
instance and the simulated time, as a campaign does. Tasks are submitted with ``retries=0``,
and the embedded cluster's scheduler has ``allowed-failures`` 0, so that even a task that
takes its Dask worker down (which the isolation should make impossible) is not sent to the
next worker again but reported ``crashed`` once (on an external cluster, start the scheduler
with ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0`` for the same).

**Outputs** (``out``): ``results.parquet``, one row per run (sample, scenario, controller,
engine, status, one column per varied parameter named ``INSTANCE.NAME``, RMS, peak and final
tracking error, largest pressure, hydraulic energy, times, error); ``summary.md`` and
``summary.json`` (per scenario and controller: median and 5 %/95 % quantiles of each metric,
and the paired comparison of the controllers over the samples); ``distribution.png`` (the RMS
error per controller) and ``sensitivity.png`` (the RMS error against each parameter).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import tempfile
import time
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .runner import Job, Runner, default_timeout

KINDS = ("uniform", "normal", "lognormal", "fixed")
METRICS = ("rms_error_m", "peak_error_m", "final_error_m", "max_pressure_pa",
           "hydraulic_energy_j")
"""The metrics of a run that a study summarises."""


class StudyError(ValueError):
    """A study cannot start: the message names the option or value."""


# ---------------------------------------------------------------------- distributions
@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution: ``target`` is ``INSTANCE.NAME`` (or ``drives.NAME``).

    ``uniform``: ``a`` to ``b``; ``normal``: mean ``a``, standard deviation ``b``;
    ``lognormal``: median ``a``, standard deviation ``b`` of the natural logarithm; ``fixed``:
    ``a``. Draws outside the setting's admissible range are clipped to it. ``loads``: the
    scenario loads the parameter acts on (empty: all), so that e.g. the pallet mass is varied
    in the abrupt scenario only.
    """

    target: str
    kind: str
    a: float
    b: float = math.nan
    source: str = ""
    loads: tuple[str, ...] = ()

    def __post_init__(self):
        if self.kind not in KINDS:
            raise StudyError(f"{self.target}: unknown distribution {self.kind!r}; expected one "
                             f"of {', '.join(KINDS)}")
        if not all(math.isfinite(v) for v in (self.a, *(() if self.kind == "fixed"
                                                        else (self.b,)))):
            raise StudyError(f"{self.target}: {self.kind} needs finite numbers")
        if self.kind == "uniform" and not self.b > self.a:
            raise StudyError(f"{self.target}: uniform:LOW:HIGH needs HIGH > LOW")
        if self.kind in ("normal", "lognormal") and not self.b >= 0:
            raise StudyError(f"{self.target}: {self.kind} needs a spread >= 0")
        if self.kind == "lognormal" and not self.a > 0:
            raise StudyError(f"{self.target}: lognormal:MEDIAN:SIGMA needs MEDIAN > 0")

    def describe(self) -> str:
        if self.kind == "uniform":
            return f"uniform {self.a:g} to {self.b:g}"
        if self.kind == "normal":
            return f"normal, mean {self.a:g}, sd {self.b:g}"
        if self.kind == "lognormal":
            return f"log-normal, median {self.a:g}, sd of ln {self.b:g}"
        return f"fixed {self.a:g}"

    def quantiles(self, u: np.ndarray) -> np.ndarray:
        """The values at the probabilities ``u`` (inverse distribution function)."""
        from scipy.special import ndtri

        if self.kind == "uniform":
            return self.a + (self.b - self.a) * u
        if self.kind == "normal":
            return self.a + self.b * ndtri(u)
        if self.kind == "lognormal":
            return self.a * np.exp(self.b * ndtri(u))
        return np.full(len(u), float(self.a))

    def sample(self, n: int, seed: int) -> np.ndarray:
        """``n`` draws. Each parameter has a random stream of its own, keyed by ``seed`` and its
        name: adding or removing another parameter does not change this one's draws."""
        stream = np.random.SeedSequence(int(seed), spawn_key=(zlib.crc32(self.target.encode()),))
        u = np.random.default_rng(stream).random(n)
        return clip_to_setting(self.target, self.quantiles(u))


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_distribution(text: str) -> Distribution:
    """``INSTANCE.NAME=KIND:A[:B]`` (e.g. ``drives.eps_air_scale=lognormal:1:0.5``)."""
    target, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or "." not in target or not parts or parts[0] not in KINDS:
        raise StudyError(f"--dist expects INSTANCE.NAME=KIND:A[:B] with KIND one of "
                         f"{', '.join(KINDS)}, got {text!r}")
    want = 2 if parts[0] == "fixed" else 3
    if len(parts) != want or not all(re.fullmatch(_NUM, p.strip()) for p in parts[1:]):
        raise StudyError(f"--dist {text!r}: {parts[0]} takes {want - 1} number(s)")
    nums = [float(p) for p in parts[1:]]
    return Distribution(target.strip(), parts[0], *nums)


def _setting(target: str):
    from .system import GROUPS, SETTINGS

    inst, _, name = target.partition(".")
    inst = GROUPS[inst][0] if inst in GROUPS else inst
    return SETTINGS.get(inst, {}).get(name)


def clip_to_setting(target: str, values: np.ndarray) -> np.ndarray:
    """``values`` clipped to the admissible range of the setting ``target`` (if it is one)."""
    s = _setting(target)
    if s is None or s.kind == "String":
        return values
    lo = s.low if s.low is not None else -np.inf
    if s.positive:
        lo = max(lo, np.finfo(float).tiny)
    hi = s.high if s.high is not None else np.inf
    return np.clip(values, lo, hi)


def default_distributions() -> tuple[Distribution, ...]:
    """The default uncertainty of a robustness study (docs/studies.md gives the arguments)."""
    def pm(target: str, frac: float, source: str, loads=()) -> Distribution:
        v = float(_setting(target).default)
        return Distribution(target, "uniform", v * (1 - frac), v * (1 + frac), source, loads)

    fitted = ("Appendix C fit (Table C.5); Table C.2 searched +-50 % (friction) and +-15 % "
              "(m2): +-15 % is a choice, no confidence interval is printed")
    return (
        Distribution("drives.eps_air_scale", "lognormal", 1.0, 0.5,
                     "air content of Tables 3.1-3.4 (eqs. 2.43-2.45): not measured, a factor "
                     "of about e^(+-1) at 2 sigma"),
        Distribution("drives.beta_fluid", "uniform", 0.8e9, 1.2e9,
                     "pure-oil bulk modulus, 1 GPa (section 2.3.1) +-20 % (oil grade and "
                     "temperature)"),
        pm("arm.b_dipper", 0.15, fitted),
        pm("arm.fs_dipper", 0.15, fitted),
        pm("arm.mass_dipper", 0.15, fitted),
        pm("load.chain_density", 0.10, "chain of section 5.1.2, +-10 %", ("chain",)),
        Distribution("load.pallet_mass", "normal", 250.0, 12.5,
                     "pallet of section 5.1.3, 250 kg, sd 5 %", ("pallet",)),
        Distribution("hpu.p_cmd", "normal", 200e5, 5e5,
                     "supply pressure 200 bar (eq. 2.49), sd 5 bar (compensator setting)"),
        Distribution("dipper.k_a_scale", "uniform", 0.77, 1.0,
                     "dipper valve gain between the data sheet (1) and the gain the thesis' "
                     "feed-forward implies (0.77, eqs. 6.14-6.17)"),
        Distribution("ctrl.position_resolution", "uniform", 0.05e-3, 0.15e-3,
                     "position sensor resolution 0.1 mm (section 7.3.3) +-50 %"),
    )


# ---------------------------------------------------------------------- samples
@dataclass(frozen=True)
class Sample:
    """One sample: its index, its tag (the runs' file stem) and ``{target: value}``."""

    index: int
    values: dict

    @property
    def tag(self) -> str:
        return f"s{self.index:04d}"


def monte_carlo_samples(distributions: Sequence[Distribution], n: int,
                        seed: int) -> list[Sample]:
    """``n`` samples of ``distributions`` (each parameter its own stream, see
    :meth:`Distribution.sample`); the same ``seed`` gives the same samples."""
    if not (isinstance(n, int) and n >= 1):
        raise StudyError(f"--samples must be a whole number >= 1, got {n!r}")
    draws = {d.target: d.sample(n, seed) for d in distributions}
    return [Sample(i, {t: float(v[i]) for t, v in draws.items()}) for i in range(n)]


@dataclass(frozen=True)
class Axis:
    """A swept parameter: ``target`` from ``start`` to ``stop`` in ``n`` points."""

    target: str
    start: float
    stop: float
    n: int = 0


_AXIS = re.compile(rf"^\s*({_NUM})\s*:\s*({_NUM})\s*(?::\s*(\d+)\s*)?$")


def split_sweep_assignments(assignments: Iterable[str]) -> tuple[list[Axis], list[str]]:
    """``--set`` items of a sweep: ``NAME=START:STOP:N`` (or ``START:STOP`` with ``--lhs``)
    are axes, the others fixed assignments (:func:`cosim.parameters.parse_assignment`)."""
    axes, fixed = [], []
    for item in assignments:
        target, sep, value = item.partition("=")
        m = _AXIS.match(value) if sep else None
        if m is None:
            fixed.append(item)
            continue
        n = int(m.group(3)) if m.group(3) else 0
        axes.append(Axis(target.strip(), float(m.group(1)), float(m.group(2)), n))
    return axes, fixed


def sweep_samples(axes: Sequence[Axis], lhs: int | None = None, seed: int = 0) -> list[Sample]:
    """Full factorial of ``axes`` (each ``n`` points, ends included), or ``lhs`` points of a
    Latin hypercube over their ranges (scrambled, ``seed``)."""
    if not axes:
        raise StudyError("a sweep needs at least one --set NAME=START:STOP:N")
    names = [a.target for a in axes]
    if len(set(names)) != len(names):
        raise StudyError("a swept parameter is given twice")
    if lhs is not None:
        if not (isinstance(lhs, int) and lhs >= 1):
            raise StudyError(f"--lhs must be a whole number >= 1, got {lhs!r}")
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(axes), seed=int(seed)).random(lhs)
        points = [[a.start + (a.stop - a.start) * u[i, j] for j, a in enumerate(axes)]
                  for i in range(lhs)]
    else:
        for a in axes:
            if a.n < 1:
                raise StudyError(f"--set {a.target}=START:STOP:N needs N >= 1 points "
                                 "(or --lhs)")
        grids = [np.linspace(a.start, a.stop, a.n) for a in axes]
        points = list(itertools.product(*grids))
    return [Sample(i, {t: float(v) for t, v in zip(names, p, strict=True)})
            for i, p in enumerate(points)]


def sample_overrides(sample: Sample, fixed: dict | None = None) -> dict[str, dict]:
    """The ``{instance: {name: value}}`` of a sample on top of the fixed parameters."""
    from .parameters import with_values

    def typed(target, value):
        s = _setting(target)
        return int(round(value)) if s is not None and s.kind == "Integer" else value

    return with_values(fixed, {t: typed(t, v) for t, v in sample.values.items()})


# ---------------------------------------------------------------------- one run (the task)
def run_job(job: Job) -> dict:
    """Run ``job`` in a fresh ``python -m cosim.runner`` interpreter (:class:`Runner`) and
    return its row, with the final tracking error read from the run's time series.

    This is the Dask task. The run's files go to a temporary folder on the executing host,
    removed afterwards; a run that does not complete keeps the tail of its worker log in the
    row (``log_tail``).
    """
    ssp = job.options.get("ssp")
    if job.engine == "cosim" and ssp is not None and not Path(ssp).exists():
        return _failed_row(job, f"system file {ssp} not found on host {os.uname().nodename}: "
                                "the FMUs must be on a path every worker can read")
    with tempfile.TemporaryDirectory(prefix="backhoe_study_") as tmp:
        mine = replace(job, out=tmp, plot=False)
        runner = Runner(1)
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
        self.startup_s = math.nan
        self.interrupted = False

    def __enter__(self) -> DaskExecutor:
        import logging

        import dask
        from distributed import Client, LocalCluster

        t0 = time.perf_counter()
        if self.scheduler:
            self.client = Client(self.scheduler, timeout=30)
        else:
            n = self.workers or os.cpu_count() or 1
            with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.client.wait_for_workers(n, timeout=120)
        self.startup_s = time.perf_counter() - t0
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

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


# ---------------------------------------------------------------------- a study
@dataclass
class Study:
    """Samples x scenarios x controllers on one engine, run on a Dask cluster."""

    kind: str                              # montecarlo or sweep
    samples: list[Sample]
    scenarios: list[str]
    controllers: list[str]
    out: Path
    engine: str = "cosim"
    duration: float | None = None
    fixed: dict | None = None              # --params/--set, on every run
    options: dict | None = None            # engine options (ssp, replace, coupling)
    timeout: float | None = None
    loads: dict | None = None              # target -> loads it acts on (Monte Carlo)
    meta: dict | None = None
    interrupted: bool = False              # stopped by Ctrl-C or SIGTERM (rows kept)
    kept: dict = field(default_factory=dict, repr=False)   # rows kept by --resume

    def __post_init__(self):
        from .campaign import CampaignError, check_options, prepare_output

        self.options = dict(self.options or {})
        if self.engine == "cosim":
            from .engine import ensure_built

            self.options["ssp"] = str(Path(ensure_built(self.options.get("ssp"))).resolve())
        if not self.samples:
            raise StudyError("no samples")
        try:
            # every sample checked against every run before anything runs (names, ranges);
            # the FMUs' own declarations once, on the first sample
            for k, s in enumerate(self.samples):
                for sc in self.scenarios:
                    opts = {**self.options, "parameters": self.overrides(s, sc)}
                    if k or sc != self.scenarios[0]:
                        from .system import check_overrides

                        for c in self.controllers:
                            check_overrides(opts["parameters"], sc, c, self.engine)
                    else:
                        check_options(self.engine, [sc], self.controllers, self.duration,
                                      self.timeout, None, opts)
        except CampaignError as exc:
            raise StudyError(str(exc)) from None
        except ValueError as exc:          # ParameterError
            raise StudyError(f"parameters: {exc}") from None
        self.out = prepare_output(self.out)

    def _acts(self, target: str, scenario: str) -> bool:
        """Whether ``target`` acts in ``scenario`` (a load's parameter only with that load)."""
        from components.experiments import get_scenario

        loads = (self.loads or {}).get(target)
        return not loads or get_scenario(scenario).load in loads

    def overrides(self, sample: Sample, scenario: str) -> dict[str, dict]:
        keep = Sample(sample.index, {t: v for t, v in sample.values.items()
                                     if self._acts(t, scenario)})
        return sample_overrides(keep, self.fixed)

    def jobs(self) -> list[tuple[Sample, Job]]:
        from components.experiments import get_scenario

        out = []
        for sc in self.scenarios:
            d = float(self.duration if self.duration is not None
                      else get_scenario(sc).duration)
            for s in self.samples:
                opts = {**self.options, "parameters": self.overrides(s, sc)}
                applied = Sample(s.index, {t: (v if self._acts(t, sc) else None)
                                           for t, v in s.values.items()})
                for c in self.controllers:
                    out.append((applied, Job(self.engine, sc, c, str(self.out), d, opts,
                                       self.timeout or default_timeout(self.engine, d),
                                       tag=s.tag, plot=False)))
        return out

    def _options_key(self) -> dict:
        return json.loads(json.dumps({k: v for k, v in sorted(self.options.items())},
                                     default=str))

    def reusable(self, pairs) -> dict[int, dict]:
        """The complete rows of an earlier study in ``out`` that are runs of ``pairs``: same
        engine, options, fixed parameters, scenario, controller, duration and sample values."""
        try:
            old = read_parquet(self.out / "results.parquet")
            doc = json.loads((self.out / "summary.json").read_text())
        except (OSError, ValueError):
            return {}
        fixed = json.loads(json.dumps(self.fixed or {}))
        if (doc.get("engine") != self.engine or doc.get("fixed", {}) != fixed
                or doc.get("options") != self._options_key()):
            return {}
        by = {(r["scenario"], r["controller"], r["tag"]): r for r in old
              if r.get("status") == "complete"}
        out = {}
        for i, (s, j) in enumerate(pairs):
            r = by.get((j.scenario, j.controller, s.tag))
            varied = {t for t, v in s.values.items() if v is not None}
            if (r is not None and r.get("duration_s") == float(j.duration)
                    and {k for k, v in r.items() if "." in k and v is not None} == varied
                    and all(r.get(t) == v for t, v in s.values.items())):
                out[i] = r
        return out

    def run(self, scheduler: str | None = None, workers: int | None = None,
            progress: bool = True, executor: DaskExecutor | None = None,
            resume: bool = False) -> list[dict]:
        """Run every job on the cluster; write and return the rows (order of :meth:`jobs`).
        With ``resume``, the complete rows of the same runs already in ``out`` are kept and
        those runs not repeated (:meth:`reusable`)."""
        pairs = self.jobs()
        self.kept = self.reusable(pairs) if resume else {}
        todo = [i for i in range(len(pairs)) if i not in self.kept]
        jobs = [pairs[i][1] for i in todo]
        bar = _progress(len(jobs), progress)
        t0 = time.perf_counter()
        try:
            if not jobs:
                raw = []
            elif executor is not None:
                raw = executor.map(run_job, jobs, bar.update_one, _task_error)
                self.interrupted = executor.interrupted
            else:
                with DaskExecutor(scheduler, workers) as ex:
                    raw = ex.map(run_job, jobs, bar.update_one, _task_error)
                    self.interrupted = ex.interrupted
        finally:
            bar.close()
        wall = time.perf_counter() - t0
        fresh = dict(zip(todo, raw, strict=True))
        rows = [self.kept[i] if i in self.kept else study_row(s, j, fresh[i])
                for i, (s, j) in enumerate(pairs)]
        self.write(rows, wall)
        return rows

    def write(self, rows: list[dict], wall: float) -> None:
        write_parquet(self.out / "results.parquet", rows)
        targets = sorted({t for s in self.samples for t in s.values})
        doc = {"kind": self.kind, "engine": self.engine, "samples": len(self.samples),
               "scenarios": self.scenarios, "controllers": self.controllers,
               "duration_s": self.duration, "wall_time_s": wall, "parameters": targets,
               "fixed": self.fixed or {}, "options": self._options_key(),
               "resumed_runs": len(self.kept), **(self.meta or {}),
               "summary": summarise(rows), "paired": paired(rows),
               "correlations": correlations(rows, targets)}
        (self.out / "summary.json").write_text(json.dumps(doc, indent=2, default=_jsonable)
                                               + "\n")
        (self.out / "summary.md").write_text(format_summary(doc) + "\n")
        plot_study(rows, targets, self.out)


def resummarise(out: Path) -> dict:
    """Summaries and plots of a finished study again, from its ``results.parquet`` and
    ``summary.json`` (e.g. after a change of the summary's format)."""
    out = Path(out)
    rows = read_parquet(out / "results.parquet")
    doc = json.loads((out / "summary.json").read_text())
    doc.update(summary=summarise(rows), paired=paired(rows),
               correlations=correlations(rows, doc.get("parameters", [])))
    (out / "summary.json").write_text(json.dumps(doc, indent=2, default=_jsonable) + "\n")
    (out / "summary.md").write_text(format_summary(doc) + "\n")
    plot_study(rows, doc.get("parameters", []), out)
    return doc


def study_row(sample: Sample, job: Job, row: dict) -> dict:
    """One row of ``results.parquet``: the sample, the run and its metrics."""
    out = {"sample": sample.index, "tag": sample.tag, "scenario": job.scenario,
           "controller": job.controller, "engine": job.engine,
           "duration_s": float(job.duration), "status": row.get("status")}
    for target, value in sorted(sample.values.items()):
        out[target] = None if value is None else float(value)   # None: not acting here
    for m in METRICS:
        v = row.get(m)
        out[m] = None if v is None else float(v)
    for k in ("sim_time_s", "wall_time_s"):
        out[k] = float(row.get(k) or 0.0)
    out["rows"] = int(row.get("rows") or 0)
    out["error"] = row.get("error")
    out["instance"] = row.get("instance")
    out["host"] = row.get("host")
    return out


def write_parquet(path: Path, rows: list[dict]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = Path(path).with_name(Path(path).name + ".part")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    tmp.replace(path)
    return Path(path)


def read_parquet(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


# ---------------------------------------------------------------------- summaries
def _groups(rows):
    keys = []
    for r in rows:
        k = (r["scenario"], r["controller"])
        if k not in keys:
            keys.append(k)
    return keys


def summarise(rows: list[dict]) -> list[dict]:
    """Per scenario and controller: runs, complete runs, and median, 5 % and 95 % quantile of
    each metric over the complete runs."""
    out = []
    for sc, c in _groups(rows):
        mine = [r for r in rows if r["scenario"] == sc and r["controller"] == c]
        ok = [r for r in mine if r["status"] == "complete"]
        entry = {"scenario": sc, "controller": c, "runs": len(mine), "complete": len(ok)}
        for m in METRICS:
            v = np.array([abs(r[m]) if m == "final_error_m" else r[m] for r in ok
                          if r[m] is not None], dtype=float)
            entry[m] = ({"median": float(np.median(v)), "q05": float(np.quantile(v, 0.05)),
                         "q95": float(np.quantile(v, 0.95))} if len(v) else None)
        out.append(entry)
    return out


def paired(rows: list[dict]) -> list[dict]:
    """Per scenario and pair of controllers: in how many samples (both complete) the first has
    the smaller RMS error, and the median ratio of their RMS errors."""
    out = []
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        rms = {}
        for r in rows:
            if r["scenario"] == sc and r["status"] == "complete":
                rms.setdefault(r["controller"], {})[r["sample"]] = r["rms_error_m"]
        for a, b in itertools.combinations(list(rms), 2):
            common = sorted(set(rms[a]) & set(rms[b]))
            if not common:
                continue
            ratio = np.array([rms[a][s] / rms[b][s] for s in common])
            out.append({"scenario": sc, "a": a, "b": b, "samples": len(common),
                        "a_better": int(np.sum(ratio < 1.0)),
                        "median_rms_ratio": float(np.median(ratio))})
    return out


def correlations(rows: list[dict], targets: Sequence[str]) -> list[dict]:
    """Per scenario and controller: Spearman's rank correlation of the RMS error with each
    varied parameter over the complete runs (which parameter the error follows, and which
    way), strongest first."""
    from scipy.stats import spearmanr

    out = []
    for sc, c in _groups(rows):
        ok = [r for r in rows if r["scenario"] == sc and r["controller"] == c
              and r["status"] == "complete" and r["rms_error_m"] is not None]
        rho = {}
        for t in targets:
            pts = [(r[t], r["rms_error_m"]) for r in ok if r.get(t) is not None]
            if len(pts) >= 3 and len({x for x, _ in pts}) > 1:
                v = spearmanr(*zip(*pts, strict=True))[0]
                if math.isfinite(v):
                    rho[t] = float(v)
        out.append({"scenario": sc, "controller": c,
                    "spearman": dict(sorted(rho.items(), key=lambda kv: -abs(kv[1])))})
    return out


def _q(e: dict | None, scale: float = 1.0, spec: str = ".3g") -> str:
    if e is None:
        return "-"
    return (f"{e['median'] * scale:{spec}} [{e['q05'] * scale:{spec}}, "
            f"{e['q95'] * scale:{spec}}]")


def _spread(e: dict | None) -> str:
    """The 95 % quantile over the 5 % one: the relative spread, a robustness figure that does
    not depend on the error's size."""
    if e is None or not e["q05"]:
        return "-"
    return f"{e['q95'] / e['q05']:.3g}"


def format_summary(doc: dict) -> str:
    """The summary as a markdown table: median [5 %, 95 %] per scenario and controller."""
    from .plots import CONTROLLER_LABELS as LAW_LABELS

    lines = [f"{doc['kind']}: {doc['samples']} samples x {len(doc['controllers'])} "
             f"controllers x {len(doc['scenarios'])} scenario(s), engine {doc['engine']}, "
             + (f"{doc['duration_s']:g} s simulated" if doc["duration_s"] else
                "the scenarios' full length") + "; median [5 %, 95 %]",
             "",
             "| scenario | controller | complete | RMS [mm] | RMS 95 %/5 % | peak [mm] | "
             "final abs. [mm] | max pressure [bar] | energy [kJ] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in doc["summary"]:
        label = LAW_LABELS.get(e["controller"], e["controller"])
        lines.append(f"| {e['scenario']} | {label} | {e['complete']}/{e['runs']} | "
                     f"{_q(e['rms_error_m'], 1e3)} | {_spread(e['rms_error_m'])} | "
                     f"{_q(e['peak_error_m'], 1e3)} | "
                     f"{_q(e['final_error_m'], 1e3)} | {_q(e['max_pressure_pa'], 1e-5)} | "
                     f"{_q(e['hydraulic_energy_j'], 1e-3)} |")
    if doc.get("paired"):
        lines += ["", "| scenario | A | B | A has the smaller RMS | median RMS A / B |",
                  "|---|---|---|---|---|"]
        for p in doc["paired"]:
            lines.append(f"| {p['scenario']} | {LAW_LABELS.get(p['a'], p['a'])} | "
                         f"{LAW_LABELS.get(p['b'], p['b'])} | {p['a_better']}/{p['samples']} "
                         f"| {p['median_rms_ratio']:.3g} |")
    if any(e["spearman"] for e in doc.get("correlations", [])):
        lines += ["", "| scenario | controller | RMS follows (Spearman rank correlation, "
                      "strongest three) |", "|---|---|---|"]
        for e in doc["correlations"]:
            top = ", ".join(f"`{t}` {v:+.2f}" for t, v in list(e["spearman"].items())[:3])
            lines.append(f"| {e['scenario']} | {LAW_LABELS.get(e['controller'], e['controller'])}"
                         f" | {top or '-'} |")
    return "\n".join(lines)


def plot_study(rows: list[dict], targets: list[str], out: Path) -> None:
    """``distribution.png`` (RMS per controller, one panel per scenario) and
    ``sensitivity.png`` (RMS against each parameter, by controller)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter, MaxNLocator

    from .plots import CONTROLLER_LABELS as LAW_LABELS

    ok = [r for r in rows if r["status"] == "complete" and r["rms_error_m"]]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(1, len(scenarios), figsize=(max(6.0, 4.5 * len(scenarios)), 4),
                             squeeze=False)
    for ax, sc in zip(axes[0], scenarios, strict=True):
        data = [[r["rms_error_m"] * 1e3 for r in ok if r["scenario"] == sc
                 and r["controller"] == c] for c in controllers]
        keep = [(d, c) for d, c in zip(data, controllers, strict=True) if d]
        if keep:
            ax.boxplot([d for d, _ in keep], whis=(5, 95))
            ax.set_xticks(range(1, len(keep) + 1), [LAW_LABELS.get(c, c) for _, c in keep])
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.set_title(sc)
        ax.set_ylabel("RMS tracking error [mm]")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("RMS error per controller (box: quartiles, whiskers: 5-95 %)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "distribution.png", dpi=110)
    plt.close(fig)

    targets = [t for t in targets if any(r.get(t) is not None for r in ok)]
    if not targets:
        return
    cols = min(3, len(targets))
    nrow = math.ceil(len(targets) / cols)
    fig, axes = plt.subplots(nrow, cols, figsize=(4.5 * cols, 3.3 * nrow), squeeze=False)
    median = {}
    for r in ok:
        median.setdefault((r["scenario"], r["controller"]), []).append(r["rms_error_m"])
    median = {k: float(np.median(v)) for k, v in median.items()}
    for ax, t in zip(axes.flat, targets, strict=False):
        for sc in scenarios:
            for c in controllers:
                pts = [(r[t], r["rms_error_m"] / median[(sc, c)]) for r in ok
                       if r["controller"] == c and r["scenario"] == sc and r.get(t) is not None]
                if pts:
                    x, y = zip(*pts, strict=True)
                    label = LAW_LABELS.get(c, c) + (f" {sc}" if len(scenarios) > 1 else "")
                    ax.scatter(x, y, s=12, label=label)
        ax.set_xlabel(t)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.set_ylabel("RMS / median")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(targets):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("RMS error against each parameter, relative to the controller's median",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "sensitivity.png", dpi=110)
    plt.close(fig)


class _Bar:
    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc="runs", unit="run")

    def update_one(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _progress(total: int, enabled: bool) -> _Bar:
    return _Bar(total, enabled)


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


# ---------------------------------------------------------------------- benchmark
def _simulate_bare(job: Job) -> dict:
    """A run in the calling process, no isolation: the bare pool's task in :func:`bench`."""
    from .campaign import simulate

    return simulate(job.engine, job.scenario, job.controller, job.duration,
                    **job.options).summary()


def bench(out: Path, runs: int = 6, duration: float = 1.0, scenario: str = "progressive",
          controller: str = "vff-pi-hp", ssp: str | None = None) -> dict:
    """Throughput of the study runner with 1 and 2 Dask workers and its overhead per task
    against a bare :class:`~concurrent.futures.ProcessPoolExecutor` running the same runs,
    once through the same isolated interpreter (:func:`run_job`: the Dask overhead alone) and
    once in the pool's process (:func:`_simulate_bare`: Dask plus the isolation)."""
    from concurrent.futures import ProcessPoolExecutor

    from .engine import ensure_built

    ssp = str(Path(ensure_built(ssp)).resolve())
    jobs = [Job("cosim", scenario, controller, str(out), duration, {"ssp": ssp},
                default_timeout("cosim", duration), tag=f"b{i:03d}", plot=False)
            for i in range(runs)]
    results = {"runs": runs, "duration_s": duration, "scenario": scenario,
               "controller": controller, "cores": os.cpu_count(), "configs": []}

    def record(name, workers, wall, rows, startup=None):
        ok = sum(1 for r in rows if r.get("status", "complete") == "complete")
        results["configs"].append({"runner": name, "workers": workers, "wall_s": wall,
                                   "startup_s": startup, "complete": ok,
                                   "runs_per_min": 60.0 * runs / wall})

    for w in (1, 2):
        with DaskExecutor(workers=w) as ex:
            t0 = time.perf_counter()
            rows = ex.map(run_job, jobs)
            record("dask", w, time.perf_counter() - t0, rows, ex.startup_s)
        for name, fn in (("pool+isolation", run_job), ("bare pool", _simulate_bare)):
            with ProcessPoolExecutor(w) as pool:
                list(pool.map(_noop, range(w)))            # the pool's start-up, not timed
                t0 = time.perf_counter()
                rows = list(pool.map(fn, jobs))
                record(name, w, time.perf_counter() - t0, rows)
    by = {(c["runner"], c["workers"]): c for c in results["configs"]}
    for w in (1, 2):
        d, p, b = by[("dask", w)], by[("pool+isolation", w)], by[("bare pool", w)]
        results.setdefault("overhead_per_task_s", {})[str(w)] = {
            "dask_vs_pool_same_isolation": (d["wall_s"] - p["wall_s"]) * w / runs,
            "dask_vs_bare_pool": (d["wall_s"] - b["wall_s"]) * w / runs}
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "study_bench.json").write_text(json.dumps(results, indent=2) + "\n")
    return results


def _noop(x):
    return x


def format_bench(doc: dict) -> str:
    lines = [f"{doc['runs']} runs of {doc['scenario']}/{doc['controller']}, "
             f"{doc['duration_s']:g} s simulated each, {doc['cores']} cores", "",
             "| runner | workers | wall [s] | runs/min | cluster start-up [s] |",
             "|---|---|---|---|---|"]
    for c in doc["configs"]:
        st = "-" if c["startup_s"] is None else f"{c['startup_s']:.2f}"
        lines.append(f"| {c['runner']} | {c['workers']} | {c['wall_s']:.2f} | "
                     f"{c['runs_per_min']:.1f} | {st} |")
    lines += ["", "| workers | Dask overhead per task vs pool, same isolation [s] | "
                  "vs bare pool (no isolation) [s] |", "|---|---|---|"]
    for w, o in doc["overhead_per_task_s"].items():
        lines.append(f"| {w} | {o['dask_vs_pool_same_isolation']:.2f} | "
                     f"{o['dask_vs_bare_pool']:.2f} |")
    return "\n".join(lines)


__all__ = ["DaskExecutor", "Distribution", "Sample", "Study", "StudyError", "bench",
           "default_distributions", "format_summary", "monte_carlo_samples",
           "parse_distribution", "read_parquet", "run_job", "split_sweep_assignments",
           "summarise", "sweep_samples"]


# ---------------------------------------------------------------------- command line
def missing_study_packages() -> list[str]:
    """The packages of the ``study`` extra that cannot be imported here."""
    import importlib.util

    return [name for name, module in (("dask[distributed]", "distributed"),
                                      ("pyarrow", "pyarrow"))
            if importlib.util.find_spec(module) is None]


def study_command(args) -> int:
    """``python -m cosim study montecarlo|sweep|bench`` (see :mod:`cosim.cli`)."""
    import sys

    from .build import BuildError
    from .engine import ensure_built
    from .parameters import ParameterFileError, collect

    def fail(msg: str, code: int = 2) -> int:
        print(f"error: {msg}", file=sys.stderr)
        return code

    missing = missing_study_packages()
    if missing:
        return fail(f"studies need {' and '.join(missing)}: pip install 'backhoe-cosim[study]'")
    if args.study == "bench":
        try:
            ssp = str(ensure_built(None, args.build_dir))
        except BuildError as exc:
            return fail(str(exc), 1)
        if args.runs < 1:
            return fail("--runs must be >= 1")
        doc = bench(args.out, runs=args.runs, duration=args.duration, ssp=ssp)
        text = format_bench(doc)
        (args.out / "study_bench.md").write_text(text + "\n")
        print(text)
        print(f"\nwritten {(args.out / 'study_bench.json').resolve()}")
        return 0

    if args.workers is not None and args.workers < 1:
        return fail("--workers must be >= 1")
    try:
        if args.study == "sweep":
            axes, fixed_items = split_sweep_assignments(args.assignments)
            fixed = collect(args.params, fixed_items)
            samples = sweep_samples(axes, args.lhs, args.seed)
            loads, meta = None, {"axes": [vars(a) for a in axes], "lhs": args.lhs,
                                 "seed": args.seed}
        else:
            fixed = collect(args.params, args.assignments)
            given = [parse_distribution(d) for d in args.dist]
            names = {d.target for d in given}
            dists = list(given) if args.only else (
                [d for d in default_distributions() if d.target not in names] + given)
            if not dists:
                return fail("no parameter to vary (--only without --dist)")
            samples = monte_carlo_samples(dists, args.samples, args.seed)
            loads = {d.target: d.loads for d in dists}
            meta = {"seed": args.seed, "distributions": [
                {"target": d.target, "kind": d.kind, "a": d.a, "b": d.b,
                 "description": d.describe(), "source": d.source, "loads": list(d.loads)}
                for d in dists]}
    except (StudyError, ParameterFileError) as exc:
        return fail(str(exc))
    options: dict = {}
    if args.engine == "cosim":
        replace_map = {}
        for item in args.replace:
            inst, sep, path = item.partition("=")
            if not sep or not inst or not path:
                return fail(f"--replace expects INSTANCE=path/to.fmu, got {item!r}")
            replace_map[inst] = str(Path(path).resolve())
        if replace_map:
            options["replace"] = replace_map
        try:
            options["ssp"] = str(ensure_built(args.ssp, args.build_dir))
        except BuildError as exc:
            return fail(str(exc), 1)
    elif args.replace or args.ssp or args.build_dir:
        return fail("--replace, --ssp and --build-dir apply to --engine cosim only")
    from components.parameters.names import LAW_NAMES

    try:
        study = Study(args.study, samples, args.scenario or ["progressive"],
                      args.controller or list(LAW_NAMES), args.out, args.engine,
                      args.duration, fixed, options, args.timeout, loads, meta)
    except Exception as exc:  # StudyError, CampaignError, a bad system file
        return fail(str(exc))
    import signal

    def stop(signum, _frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        rows = study.run(args.scheduler, args.workers, progress=not args.no_progress,
                         resume=args.resume)
    finally:
        signal.signal(signal.SIGTERM, previous)
    doc = json.loads((study.out / "summary.json").read_text())
    print(format_summary(doc))
    print(f"\nresults in {study.out.resolve()} (results.parquet, summary.md, summary.json, "
          "distribution.png, sensitivity.png)")
    if study.kept:
        print(f"{len(study.kept)} complete run(s) kept from before (--resume)")
    bad = [r for r in rows if r["status"] != "complete"]
    for r in [r for r in bad if r["status"] != "interrupted"][:10]:
        print(f"{str(r['status']).upper()} {r['scenario']}/{r['controller']} sample "
              f"{r['sample']}: {r['error']}", file=sys.stderr)
    if study.interrupted:
        print(f"interrupted: {len(rows) - len(bad)} complete run(s) kept in results.parquet",
              file=sys.stderr)
        return 130
    return 1 if bad else 0
