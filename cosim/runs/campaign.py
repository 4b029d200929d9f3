"""Campaigns: runs of scenario x controller, each in a worker process of its own.

Each run writes ``DIR/<scenario>_<controller>.csv`` (time series, see :mod:`cosim.core.results`)
and ``.png`` (Figures 8.2-8.10 style) when it completes, ``<stem>.partial.csv`` otherwise; the
campaign keeps ``DIR/summary.json`` consistent with the files: one entry per run and engine,
its status (complete, failed, crashed, timeout, interrupted), its metrics and its files. A run
that does not complete never replaces the files of an earlier complete run of the same
scenario, controller and engine; its entry then keeps that run as ``previous``. Everything is
checked once, before the first run starts (output folder, options, system file); how the runs
are isolated is :mod:`cosim.runs.runner`.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from components.parameters.names import LAW_NAMES, SCENARIO_NAMES

from ..core.results import write_summary
from .runner import Job, Runner, default_timeout, signal_name, stop_signals_held
from .simulate import ENGINES


class CampaignError(ValueError):
    """A campaign cannot start: the message names the option, path or value."""


def prepare_output(out: str | Path) -> Path:
    """The output folder, created and tested writable; :class:`CampaignError` otherwise."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise CampaignError(f"--out {out}: not a writable folder ({exc.strerror or exc})") \
            from None
    return out


def check_options(engine: str, scenarios, controllers, duration, timeout, jobs,
                  options: dict) -> None:
    """Every option of a campaign, checked before anything runs (errors name the option)."""
    if engine not in ENGINES:
        raise CampaignError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    for s in scenarios:
        if s not in SCENARIO_NAMES:
            raise CampaignError(f"unknown scenario {s!r}; expected one of "
                                f"{', '.join(SCENARIO_NAMES)}")
    for c in controllers:
        if c not in LAW_NAMES:
            raise CampaignError(f"unknown controller {c!r}; expected one of "
                                f"{', '.join(LAW_NAMES)}")
    from cosim.core.engine import check_duration

    if duration is not None:
        try:
            check_duration(duration)
        except ValueError as exc:
            raise CampaignError(f"--duration: {exc}") from None
    if timeout is not None and not (isinstance(timeout, (int, float)) and timeout > 0
                                    and timeout < float("inf")):
        raise CampaignError(f"--timeout must be a positive number of seconds, got {timeout!r}")
    if jobs is not None and not (isinstance(jobs, int) and jobs >= 1):
        raise CampaignError(f"--jobs must be a whole number >= 1, got {jobs!r}")
    from components.errors import ParameterError
    from cosim.core.system import check_overrides

    parameters = options.get("parameters") or {}
    try:
        checked = [check_overrides(parameters, s, c, engine)
                   for s in scenarios for c in controllers]
    except ParameterError as exc:
        raise CampaignError(f"parameters: {exc}") from None
    if engine == "cosim":
        from cosim.core.ssp import SystemDescriptionError, check_system, read_system, replace_fmu

        ssp = options.get("ssp")
        if ssp is None:
            raise CampaignError("cosim needs a system file (ssp option)")
        with tempfile.TemporaryDirectory(prefix="backhoe_check_") as tmp:
            try:
                system = read_system(ssp, tmp)
                for inst, path in (options.get("replace") or {}).items():
                    system = replace_fmu(system, inst, path)
                fmus = check_system(system)
            except SystemDescriptionError as exc:
                raise CampaignError(str(exc)) from None
        for overrides in checked[:1]:
            _check_fmu_parameters(overrides, fmus)
        from cosim.core.master import step_ratios
        from cosim.core.system import STEP_SIZE

        try:
            step_ratios(options.get("steps") or {}, STEP_SIZE, system.components)
        except ValueError as exc:
            raise CampaignError(f"--step: {exc}") from None
    elif options.get("replace") or options.get("ssp") or options.get("steps"):
        raise CampaignError("--replace, --ssp and --step apply to --engine cosim only")


def _check_fmu_parameters(overrides: dict, fmus: dict) -> None:
    """Every override names a parameter of its instance's FMU, of its type and range."""
    from cosim.core.ssp import check_value

    for inst, values in overrides.items():
        if inst not in fmus:
            raise CampaignError(f"parameters: no instance {inst!r} in the system")
        variables = fmus[inst].variables
        for name, value in values.items():
            v = variables.get(name)
            if v is None or v.causality != "parameter":
                raise CampaignError(f"parameters: {inst}.{name}: not a parameter of "
                                    f"{fmus[inst].path.name}")
            why = check_value(inst, v, value)
            if why is not None:
                raise CampaignError(f"parameters: {why}")


def run_campaign(engine: str, scenarios=None, controllers=None, out: str | Path = "results",
                 jobs: int | None = None, duration: float | None = None,
                 progress: bool = True, options: dict | None = None,
                 timeout: float | None = None, resume: bool = False) -> list[dict]:
    """Run every scenario x controller in worker processes; update ``summary.json``.

    Returns the summary rows of this campaign in the order of Table 8.1 (:class:`Campaign`
    also tells which signal stopped it, if one did). With ``resume``, runs whose complete
    results with the same settings are already in ``out`` are not run again.
    """
    return Campaign(engine, scenarios, controllers, out, jobs, duration, progress, options,
                    timeout, resume).run()


class Campaign:
    """A campaign's checked settings and its run (see :func:`run_campaign`)."""

    def __init__(self, engine, scenarios=None, controllers=None, out="results", jobs=None,
                 duration=None, progress=True, options=None, timeout=None, resume=False):
        self.engine = engine
        self.scenarios = list(scenarios or SCENARIO_NAMES)
        self.controllers = list(controllers or LAW_NAMES)
        self.options = dict(options or {})
        if engine == "cosim" and self.options.get("ssp") is None:
            # no system file given (a command has resolved it already): build the FMUs
            from ..core.engine import ensure_built

            self.options["ssp"] = str(ensure_built())
        check_options(engine, self.scenarios, self.controllers, duration, timeout, jobs,
                      self.options)
        self.out = prepare_output(out)
        self.duration = duration
        self.timeout = timeout
        self.jobs = jobs
        self.progress = progress
        self.resume = resume
        self.stopped_by: int | None = None
        self.skipped: list[dict] = []

    def jobs_to_run(self) -> list[Job]:
        from components.experiments import get_scenario

        jobs = []
        for s in self.scenarios:
            d = float(self.duration if self.duration is not None else get_scenario(s).duration)
            for c in self.controllers:
                jobs.append(Job(self.engine, s, c, str(self.out), d, self.options,
                                self.timeout or default_timeout(self.engine, d)))
        # the longest runs first, so that no core idles at the end
        return sorted(jobs, key=lambda j: -j.duration)

    def run(self) -> list[dict]:
        jobs = self.jobs_to_run()
        previous = read_summary(self.out / "summary.json")
        if self.resume:
            done = [j for j in jobs if _complete(previous.get(j.key), j, self.out)]
            self.skipped = [previous[j.key] for j in done]
            jobs = [j for j in jobs if j not in done]
        workers = max(1, min(self.jobs or os.cpu_count() or 1, len(jobs) or 1))
        bar = _progress(len(jobs), self.progress)
        runner = Runner(workers, on_result=lambda row: bar.update(1))
        try:
            rows = runner.run(jobs)
        finally:
            bar.close()
        # a stop asked once the runs are over ends the campaign after its summary is whole
        with stop_signals_held() as held:
            merged = merge_summary(previous, rows)
            write_summary(self.out / "summary.json", list(merged.values()),
                          {"stopped_by": _signal(runner.stopped_by)})   # what stopped runs
        self.stopped_by = runner.stopped_by or held.signum
        by_key = {(r["scenario"], r["controller"], r["engine"]): r for r in rows + self.skipped}
        order = [(s, c, self.engine) for s in SCENARIO_NAMES for c in LAW_NAMES]
        return [by_key[k] for k in order if k in by_key]


def _signal(signum):
    return None if signum is None else signal_name(signum)


def read_summary(path: Path) -> dict[tuple, dict]:
    """The entries of an existing ``summary.json`` by (scenario, controller, engine)."""
    try:
        doc = json.loads(Path(path).read_text())
        return {(r["scenario"], r["controller"], r.get("engine", "cosim")): r
                for r in doc.get("runs", [])}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def merge_summary(previous: dict[tuple, dict], rows: list[dict]) -> dict[tuple, dict]:
    """``previous`` updated with ``rows``; a run that did not complete keeps the complete run it
    would have replaced as ``previous`` (whose files stay)."""
    merged = dict(previous)
    for r in rows:
        key = (r["scenario"], r["controller"], r["engine"])
        old = previous.get(key)
        if r.get("status") != "complete" and old is not None:
            keep = old if old.get("status", "complete") == "complete" else old.get("previous")
            if keep is not None:
                r = {**r, "previous": {k: v for k, v in keep.items() if k != "previous"}}
        merged[key] = r
    order = {(s, c): i for i, (s, c) in enumerate((s, c) for s in SCENARIO_NAMES
                                                  for c in LAW_NAMES)}
    return dict(sorted(merged.items(), key=lambda kv: (kv[0][2], order.get(kv[0][:2], 99))))


def _complete(entry: dict | None, job: Job, out: Path) -> bool:
    return (entry is not None and entry.get("status") == "complete"
            and entry.get("config") == json.loads(json.dumps(job.config()))
            and (out / f"{job.stem}.csv").exists())


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    if not enabled or total == 0:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc="runs", unit="run")
