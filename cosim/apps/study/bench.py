"""The benchmark of the study runner: Dask against a bare process pool (:func:`bench`)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from cosim.runs.runner import Job, default_timeout

from .tasks import DaskExecutor, run_job


# ---------------------------------------------------------------------- benchmark
def _simulate_bare(job: Job) -> dict:
    """A run in the calling process, no isolation: the bare pool's task in :func:`bench`."""
    from ...runs.simulate import simulate

    return simulate(job.engine, job.scenario, job.controller, job.duration,
                    **job.options).summary()


def bench(out: Path, runs: int = 6, duration: float = 1.0, scenario: str = "progressive",
          controller: str = "vff-pi-hp", ssp: str | None = None) -> dict:
    """Throughput of the study runner with 1 and 2 Dask workers and its overhead per task
    against a bare :class:`~concurrent.futures.ProcessPoolExecutor` running the same runs,
    once through the same isolated interpreter (:func:`~.tasks.run_job`: the Dask overhead
    alone) and once in the pool's process (:func:`_simulate_bare`: Dask plus the isolation)."""
    from concurrent.futures import ProcessPoolExecutor

    if ssp is None:
        from cosim.core.engine import ensure_built

        ssp = ensure_built()
    ssp = str(Path(ssp).resolve())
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
