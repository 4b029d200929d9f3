"""The command line: ``python -m cosim study montecarlo|sweep|bench`` (:func:`add_arguments`,
:func:`command`)."""

from __future__ import annotations

import json
from pathlib import Path

from .bench import bench, format_bench
from .samples import (
    StudyError,
    default_distributions,
    monte_carlo_samples,
    parse_distribution,
    split_sweep_assignments,
    sweep_samples,
)
from .statistics import format_summary
from .study import Study


# ---------------------------------------------------------------------- command line
def missing_study_packages() -> list[str]:
    """The packages of the ``study`` extra that cannot be imported here."""
    import importlib.util

    return [name for name, module in (("dask[distributed]", "distributed"),
                                      ("pyarrow", "pyarrow"))
            if importlib.util.find_spec(module) is None]



def add_arguments(sp) -> None:
    """``python -m cosim study montecarlo|sweep|bench``."""
    from pathlib import Path

    from components.experiments import SCENARIOS
    from components.parameters.names import LAW_NAMES

    from ..options import engine_option, parameter_options

    ssub = sp.add_subparsers(dest="study", required=True)

    def study_common(sp):
        engine_option(sp)
        sp.add_argument("--scenario", action="append", choices=list(SCENARIOS),
                        help="scenario (repeat for several; default: progressive)")
        sp.add_argument("--controller", action="append", choices=LAW_NAMES,
                        help="controller (repeat for several; default: all three)")
        sp.add_argument("--duration", type=float, default=None,
                        help="simulated time of each run in s (default: the scenario's)")
        sp.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
        sp.add_argument("--out", type=Path, default=Path("study"),
                        help="output folder (default: %(default)s)")
        sp.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="an existing Dask cluster (default: a local cluster of worker "
                             "processes)")
        sp.add_argument("--workers", type=int, default=None,
                        help="worker processes of the local cluster (default: cores)")
        sp.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                        help="wall-time limit of each run (default: from the run's length)")
        sp.add_argument("--ssp", type=Path, default=None,
                        help="system file for cosim (default: BackhoeSystem.ssp of the build "
                             "folder, built when missing or stale)")
        sp.add_argument("--build-dir", type=Path, default=None,
                        help="build folder of the FMUs; with --scheduler it must be a shared "
                             "path every worker reads (default: $BACKHOE_COSIM_BUILD or "
                             "~/.cache/backhoe-cosim/build)")
        sp.add_argument("--replace", action="append", default=[], metavar="INSTANCE=FMU",
                        help="cosim: run INSTANCE with another FMU (repeatable)")
        sp.add_argument("--resume", action="store_true",
                        help="keep the complete runs of an earlier study in --out with the "
                             "same settings and samples, run only the others")
        sp.add_argument("--no-progress", action="store_true", help="no progress bar")

    mc = ssub.add_parser("montecarlo", help="N samples of parameter distributions, every "
                                            "controller on the same samples")
    study_common(mc)
    mc.add_argument("--samples", type=int, default=20, help="samples (default: %(default)s)")
    mc.add_argument("--dist", action="append", default=[], metavar="INSTANCE.NAME=KIND:A[:B]",
                    help="distribution of a parameter: uniform:LOW:HIGH, normal:MEAN:SD, "
                         "lognormal:MEDIAN:SIGMA_LN or fixed:VALUE; replaces the default of "
                         "that parameter or adds one (repeatable)")
    mc.add_argument("--only", action="store_true",
                    help="vary only the --dist parameters, not the defaults")
    parameter_options(mc)

    sw = ssub.add_parser("sweep", help="full-factorial or Latin-hypercube variation of named "
                                       "parameters")
    study_common(sw)
    sw.add_argument("--lhs", type=int, default=None, metavar="N",
                    help="N Latin-hypercube points over the ranges instead of the full grid")
    sw.add_argument("--params", action="append", default=[], type=Path, metavar="FILE.toml",
                    help="parameter file of fixed values (repeatable)")
    sw.add_argument("--set", action="append", default=[], dest="assignments",
                    metavar="INSTANCE.NAME=START:STOP:N",
                    help="a swept parameter (N points, ends included; START:STOP with "
                         "--lhs), or INSTANCE.NAME=VALUE for a fixed one (repeatable)")

    bn = ssub.add_parser("bench", help="throughput with 1 and 2 Dask workers, overhead per "
                                       "task against a bare process pool")
    bn.add_argument("--runs", type=int, default=6, help="runs per configuration")
    bn.add_argument("--duration", type=float, default=1.0, help="simulated s per run")
    bn.add_argument("--out", type=Path, default=Path("study-bench"),
                    help="folder for study_bench.json and .md (default: %(default)s)")
    bn.add_argument("--build-dir", type=Path, default=None,
                    help="build folder of the FMUs (default: the default build folder)")


def command(args) -> int:
    """``python -m cosim study montecarlo|sweep|bench`` (see :mod:`cosim.cli`)."""
    import sys

    from cosim.core.build import BuildError
    from cosim.core.engine import ensure_built
    from cosim.core.parameters import ParameterFileError, collect

    from . import missing_study_packages  # the package's name, which a test may replace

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
