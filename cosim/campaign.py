"""Runs of scenario x controller, alone or as a campaign, each in a worker process of its own.

Each run writes ``DIR/<scenario>_<controller>.csv`` (time series, see :mod:`cosim.results`) and
``.png`` (Figures 8.2-8.10 style) when it completes, ``<stem>.partial.csv`` otherwise; the
campaign keeps ``DIR/summary.json`` consistent with the files: one entry per run and engine,
its status (complete, failed, crashed, timeout, interrupted), its metrics and its files. A run
that does not complete never replaces the files of an earlier complete run of the same
scenario, controller and engine; its entry then keeps that run as ``previous``. Everything is
checked before the first run starts (output folder, options, system file); how the runs are
isolated is :mod:`cosim.runner`.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from components.metrics import (
    THESIS_FIGURE_AXES_8,
    THESIS_TABLE_8_1,
    figure_verdicts,
)
from components.parameters.names import LAW_NAMES, SCENARIO_NAMES

from .results import write_summary
from .runner import Job, Runner, default_timeout

ENGINES = ("cosim", "reference")
"""Simulation engines: the FMU co-simulation (default) and the monolithic reference."""


class CampaignError(ValueError):
    """A campaign cannot start: the message names the option, path or value."""


def simulate(engine: str, scenario: str, controller: str, duration: float | None = None,
             **options):
    """Run one scenario x controller on ``engine`` in this process and return its result.

    ``options`` go to the engine: for ``cosim`` ``ssp``, ``replace``, ``coupling``, and for
    both ``parameters``, ``recorder`` and ``should_stop`` (see :func:`cosim.engine.run_cosim`,
    :class:`cosim.reference.ReferenceSimulation`); for ``reference`` ``tighten``, a factor
    that divides every integrator tolerance.
    """
    if engine == "reference":
        from .reference import ReferenceSimulation

        run = {k: options.pop(k) for k in ("recorder", "should_stop") if k in options}
        if "tighten" in options:   # tolerances divided by this factor (cosim.agreement)
            from .reference import Tolerances

            options["tolerances"] = Tolerances().tightened(float(options.pop("tighten")))
        return ReferenceSimulation(scenario, controller, duration=duration, **options).run(**run)
    if engine == "cosim":
        from .engine import run_cosim

        return run_cosim(scenario, controller, duration=duration, **options)
    raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")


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
    from .engine import check_duration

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

    from .system import check_overrides

    parameters = options.get("parameters") or {}
    try:
        checked = [check_overrides(parameters, s, c, engine)
                   for s in scenarios for c in controllers]
    except ParameterError as exc:
        raise CampaignError(f"parameters: {exc}") from None
    if engine == "cosim":
        from .ssp import SystemDescriptionError, check_system, read_system, replace_fmu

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
        from .master import step_ratios
        from .system import STEP_SIZE

        try:
            step_ratios(options.get("steps") or {}, STEP_SIZE, system.components)
        except ValueError as exc:
            raise CampaignError(f"--step: {exc}") from None
    elif options.get("replace") or options.get("ssp") or options.get("steps"):
        raise CampaignError("--replace, --ssp and --step apply to --engine cosim only")


def _check_fmu_parameters(overrides: dict, fmus: dict) -> None:
    """Every override names a parameter of its instance's FMU, of its type and range."""
    from .ssp import check_value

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
        if engine == "cosim":
            from .engine import ensure_built

            self.options["ssp"] = str(ensure_built(self.options.get("ssp")))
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
        self.stopped_by = runner.stopped_by
        merged = merge_summary(previous, rows)
        write_summary(self.out / "summary.json", list(merged.values()),
                      {"stopped_by": _signal(self.stopped_by)})
        by_key = {(r["scenario"], r["controller"], r["engine"]): r for r in rows + self.skipped}
        order = [(s, c, self.engine) for s in SCENARIO_NAMES for c in LAW_NAMES]
        return [by_key[k] for k in order if k in by_key]


def _signal(signum):
    from .runner import signal_name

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


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None else format(v, spec)


def format_table(rows: list[dict]) -> str:
    """Our RMS and peak errors beside Table 8.1 (corrected headers: RMS first, then peak)."""
    head = (f"{'scenario':<13}{'controller':<11}{'RMS [m]':>10}{'thesis':>10}{'ratio':>7}"
            f"{'peak [m]':>10}{'thesis':>10}{'ratio':>7}  status")
    lines = [head, "-" * len(head)]
    for r in rows:
        th = THESIS_TABLE_8_1.get((r["scenario"], r["controller"]))
        rms, peak = r.get("rms_error_m"), r.get("peak_error_m")
        ratio_rms = rms / th.rms if (th and rms is not None) else None
        ratio_peak = peak / th.peak if (th and peak is not None) else None
        note = r.get("status", "")
        if r.get("error"):
            note += f": {r['error']}"
        lines.append(
            f"{r['scenario']:<13}{r['controller']:<11}{_fmt(rms):>10}"
            f"{_fmt(th.rms if th else None):>10}{_fmt(ratio_rms, '.2f'):>7}"
            f"{_fmt(peak):>10}{_fmt(th.peak if th else None):>10}"
            f"{_fmt(ratio_peak, '.2f'):>7}  {note[:70]}")
    return "\n".join(lines)


def format_figure_table(rows: list[dict]) -> str:
    """Each run's extremes of the dipper's error, command and chamber pressures beside the axes
    of its Figure 8.2-8.10 (which hold the rig's and the thesis' simulated curves), with the
    verdict: inside the axis, within one tick of it, or outside."""
    head = (f"{'scenario':<13}{'controller':<11}{'fig.':<5}{'error [mm]':>16}{'axis':>12}  "
            f"{'':<6}{'command [%]':>14}{'axis':>11}  {'':<6}{'pressure [bar]':>15}"
            f"{'axis':>9}  ")
    lines = [head, "-" * (len(head) + 6)]
    short = {"inside": "in", "within one tick": "1 tick", "outside": "OUT"}

    def span(axis, scale):
        return f"[{axis.lo / scale:g}, {axis.hi / scale:g}]"

    for r in rows:
        ext = r.get("extremes")
        fig = THESIS_FIGURE_AXES_8.get((r["scenario"], r["controller"]))
        if not ext or fig is None:
            continue
        v = figure_verdicts(r["scenario"], r["controller"], ext)
        e, u = ext["error_m"], ext["u_dipper_pct"]
        p = (min(ext["p_a_pa"][0], ext["p_b_pa"][0]), max(ext["p_a_pa"][1], ext["p_b_pa"][1]))
        lines.append(
            f"{r['scenario']:<13}{r['controller']:<11}{fig.figure:<5}"
            f"{e[0] * 1e3:>8.2f}{e[1] * 1e3:>8.2f}{span(fig.error, 1e-3):>12}  "
            f"{short[v['error']]:<6}{u[0]:>7.1f}{u[1]:>7.1f}{span(fig.command, 1.0):>11}  "
            f"{short[v['command']]:<6}{p[0] / 1e5:>7.0f}{p[1] / 1e5:>8.0f}"
            f"{span(fig.pressure, 1e5):>9}  {short[v['pressure']]}")
    return "\n".join(lines)
