"""The study driver (:class:`Study`): its runs on the cluster, its rows
(:func:`study_row`) in ``results.parquet`` (:func:`write_parquet`, :func:`read_parquet`) and its
summaries written again from them (:func:`resummarise`)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.runs.runner import Job, default_timeout, stop_signals_held

from .plots import plot_study
from .samples import Sample, StudyError, sample_overrides
from .statistics import correlations, format_summary, paired, summarise
from .tasks import METRICS, DaskExecutor, _task_error, run_job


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
        from ...runs.campaign import CampaignError, check_options, prepare_output

        self.options = dict(self.options or {})
        if self.engine == "cosim":
            ssp = self.options.get("ssp")
            if ssp is None:   # not resolved by the command: build the FMUs
                from cosim.core.engine import ensure_built

                ssp = ensure_built()
            self.options["ssp"] = str(Path(ssp).resolve())
        if not self.samples:
            raise StudyError("no samples")
        try:
            # every sample checked against every run before anything runs (names, ranges);
            # the FMUs' own declarations once, on the first sample
            for k, s in enumerate(self.samples):
                for sc in self.scenarios:
                    opts = {**self.options, "parameters": self.overrides(s, sc)}
                    if k or sc != self.scenarios[0]:
                        from cosim.core.system import check_overrides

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
        # a stop asked once the runs are over ends the study after its files are whole
        with stop_signals_held() as held:
            fresh = dict(zip(todo, raw, strict=True))
            rows = [self.kept[i] if i in self.kept else study_row(s, j, fresh[i])
                    for i, (s, j) in enumerate(pairs)]
            self.write(rows, wall)
        self.interrupted = self.interrupted or held.signum is not None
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
