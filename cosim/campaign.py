"""Runs of scenario x controller, alone or as a campaign in parallel processes.

Each run writes ``DIR/<scenario>_<controller>.csv`` (time series, see :mod:`cosim.results`) and
``DIR/<scenario>_<controller>.png`` (Figures 8.2-8.10 style); the campaign writes
``DIR/summary.json``. A run that fails keeps what it recorded up to the failure, says why in its
summary row, and the other runs go on - also when a worker process dies.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from components.metrics import THESIS_TABLE_8_1

from .results import RunResult, write_summary
from .scenarios import CONTROLLERS, SCENARIOS

ENGINES = ("cosim", "reference")
"""Simulation engines: the FMU co-simulation (default) and the monolithic reference."""


def simulate(engine: str, scenario: str, controller: str, duration: float | None = None,
             **options) -> RunResult:
    """Run one scenario x controller on ``engine`` and return its result.

    ``options`` go to the engine: for ``cosim`` ``ssp``, ``replace``, ``coupling``.
    """
    if engine == "reference":
        from .reference import ReferenceSimulation

        return ReferenceSimulation(scenario, controller, duration=duration, **options).run()
    if engine == "cosim":
        from .engine import run_cosim

        return run_cosim(scenario, controller, duration=duration, **options)
    raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")


def run_and_write(engine: str, scenario: str, controller: str, out: str,
                  duration: float | None = None, options: dict | None = None) -> dict:
    """Worker: simulate, write CSV and PNG, return the summary row (never raises)."""
    stem = f"{scenario}_{controller}"
    out_dir = Path(out)
    try:
        result = simulate(engine, scenario, controller, duration, **(options or {}))
    except Exception as exc:  # a run must not take the campaign down
        return {"scenario": scenario, "controller": controller, "engine": engine,
                "rms_error_m": None, "peak_error_m": None, "sim_time_s": 0.0,
                "wall_time_s": None, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=5)}
    from .plots import plot_run

    row = result.summary()
    row["csv"] = str(result.write_csv(out_dir / f"{stem}.csv").name)
    row["png"] = str(plot_run(result, out_dir / f"{stem}.png").name)
    row["nan"] = result.has_nan()
    return row


def run_campaign(engine: str, scenarios=None, controllers=None, out: str | Path = "results",
                 jobs: int | None = None, duration: float | None = None,
                 progress: bool = True, options: dict | None = None) -> list[dict]:
    """Run every scenario x controller in parallel processes; write ``summary.json``.

    Returns the summary rows in the order of Table 8.1. For the co-simulation the FMUs are
    built first (once, here) when they are missing or stale.
    """
    options = dict(options or {})
    if engine == "cosim":
        from .engine import ensure_built

        options["ssp"] = str(ensure_built(options.get("ssp")))
    scenarios = list(scenarios or SCENARIOS)
    controllers = list(controllers or CONTROLLERS)
    for s in scenarios:
        if s not in SCENARIOS:
            raise ValueError(f"unknown scenario {s!r}; expected one of {', '.join(SCENARIOS)}")
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(
                f"unknown controller {c!r}; expected one of {', '.join(CONTROLLERS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    todo = [(s, c) for s in scenarios for c in controllers]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    rows: dict[tuple[str, str], dict] = {}
    bar = _progress(len(todo), progress)
    while todo:
        pending = list(todo)
        todo = []
        try:
            # fresh interpreters (spawn): no state of this process - loaded FMU libraries,
            # BLAS threads - is inherited by the workers
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futures = {pool.submit(run_and_write, engine, s, c, str(out), duration,
                                       options): (s, c)
                           for s, c in pending}
                for fut in as_completed(futures):
                    key = futures[fut]
                    try:
                        rows[key] = fut.result()
                    except BrokenProcessPool:
                        raise
                    except Exception as exc:
                        rows[key] = _failed_row(engine, key, f"{type(exc).__name__}: {exc}")
                    bar.update(1)
        except BrokenProcessPool:
            # a worker died (e.g. a crashing FMU): blame the runs that did not report, retry
            # the others alone so one crash cannot take their results
            missing = [k for k in pending if k not in rows]
            if len(missing) == 1 or jobs == 1:
                for k in missing:
                    rows[k] = _failed_row(engine, k, "worker process died")
                    bar.update(1)
            else:
                todo = missing
                jobs = 1
    bar.close()
    ordered = [rows[(s, c)] for s in scenarios for c in controllers]
    write_summary(out / "summary.json", ordered, {"engine": engine})
    return ordered


def _failed_row(engine, key, msg):
    s, c = key
    return {"scenario": s, "controller": c, "engine": engine, "rms_error_m": None,
            "peak_error_m": None, "sim_time_s": 0.0, "wall_time_s": None, "error": msg}


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc="runs", unit="run")


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None else format(v, spec)


def format_table(rows: list[dict]) -> str:
    """Our RMS and peak errors beside Table 8.1 (corrected headers: RMS first, then peak)."""
    head = (f"{'scenario':<13}{'controller':<11}{'RMS [m]':>10}{'thesis':>10}{'ratio':>7}"
            f"{'peak [m]':>10}{'thesis':>10}{'ratio':>7}  note")
    lines = [head, "-" * len(head)]
    for r in rows:
        th = THESIS_TABLE_8_1.get((r["scenario"], r["controller"]))
        rms, peak = r.get("rms_error_m"), r.get("peak_error_m")
        ratio_rms = rms / th.rms if (th and rms is not None) else None
        ratio_peak = peak / th.peak if (th and peak is not None) else None
        note = r.get("error") or ""
        lines.append(
            f"{r['scenario']:<13}{r['controller']:<11}{_fmt(rms):>10}"
            f"{_fmt(th.rms if th else None):>10}{_fmt(ratio_rms, '.2f'):>7}"
            f"{_fmt(peak):>10}{_fmt(th.peak if th else None):>10}"
            f"{_fmt(ratio_peak, '.2f'):>7}  {note[:60]}")
    return "\n".join(lines)
