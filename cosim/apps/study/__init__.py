"""Studies at scale on Dask: robustness Monte Carlo and parameter sweeps.

A study is a set of *samples* - one ``{instance: {name: value}}`` override each, drawn from
stated distributions (:func:`~.samples.monte_carlo_samples`) or laid on a grid or a Latin
hypercube (:func:`~.samples.sweep_samples`) - and every controller and scenario asked for is
run on *the same* samples (common random numbers: a difference between two controllers is
never a difference of their draws). One run is one :class:`~cosim.runs.runner.Job` with the
sample's tag.

**Where the runs execute.** Each run is one ``dask.distributed`` task on a cluster: by default
a :class:`~distributed.LocalCluster` of one single-threaded worker process per core, started
and stopped by the study; with ``scheduler="tcp://HOST:PORT"`` an existing cluster
(``dask scheduler``, ``dask worker``). The task (:func:`~.tasks.run_job`) runs its job through
the campaign's own machinery (:class:`~cosim.runs.runner.Runner`) in a fresh
``python -m cosim.runs.runner``
interpreter of its own, which builds nothing: the system file and its FMUs were built once by
the client (:func:`cosim.core.engine.ensure_built`) and are read from their path, which on a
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

**Modules.** :mod:`.samples`: the distributions and the samples (Monte Carlo, sweep);
:mod:`.tasks`: one run as a task, the metrics of its row and the Dask executor;
:mod:`.study`: the :class:`~.study.Study` driver and the Parquet storage of its rows;
:mod:`.statistics`: the summaries (quantiles, paired comparison, correlations, markdown);
:mod:`.plots`: the plots; :mod:`.bench`: the benchmark of the runner; :mod:`.command`: the
command ``python -m cosim study``. Their public names are importable from this package.
"""

from __future__ import annotations

from .bench import bench, format_bench
from .command import add_arguments, command, missing_study_packages
from .plots import plot_study
from .samples import (
    KINDS,
    Axis,
    Distribution,
    Sample,
    StudyError,
    clip_to_setting,
    default_distributions,
    monte_carlo_samples,
    parse_distribution,
    sample_overrides,
    split_sweep_assignments,
    sweep_samples,
)
from .statistics import correlations, format_summary, paired, summarise
from .study import Study, read_parquet, resummarise, study_row, write_parquet
from .tasks import METRICS, DaskExecutor, run_job, stop_active_runs

__all__ = ["KINDS", "METRICS", "Axis", "DaskExecutor", "Distribution", "Sample", "Study",
           "StudyError", "add_arguments", "bench", "clip_to_setting", "command", "correlations",
           "default_distributions", "format_bench", "format_summary", "missing_study_packages",
           "monte_carlo_samples", "paired", "parse_distribution", "plot_study", "read_parquet",
           "resummarise", "run_job", "sample_overrides", "split_sweep_assignments",
           "stop_active_runs", "study_row", "summarise", "sweep_samples", "write_parquet"]
