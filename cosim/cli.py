"""Command-line interface of the scenario runner.

Examples
--------
Run the 9 thesis runs (3 scenarios x 3 controllers) through the FMUs on all cores (building
the FMUs first when missing or stale), write time series, plots and ``summary.json`` to
``results/`` and print the table beside Table 8.1::

    python -m cosim campaign --out results
    python -m cosim campaign --engine reference --out results   # the monolithic yardstick

One run, or a subset::

    python -m cosim run --scenario progressive --controller vff-pi-hp --out results
    python -m cosim campaign --scenario abrupt --controller p --controller 3smc
    python -m cosim run --scenario progressive --controller p --replace load=my_chain.fmu
    python -m cosim campaign --set dipper.k_a_scale=0.77 --out results-ka   # a reading
    python -m cosim campaign --params my_machine.toml --out results-mine
    python -m cosim bench --out results                          # real-time factors

Robustness Monte Carlo and parameter sweeps on a Dask cluster (docs/studies.md)::

    python -m cosim study montecarlo --scenario progressive --samples 20 --seed 1
    python -m cosim study sweep --set dipper.k_a_scale=0.7:1.0:4 --controller 3smc
    python -m cosim study montecarlo --scheduler tcp://HOST:8786 --samples 200
    python -m cosim calibrate --link dipper --data steps.csv --fit arm.b_dipper=4e4:1.6e5

Design analyses of Chapters 4-6 (linear model, worst case, Bode/margins, QP plots, workspace),
with the QP trajectories from an existing campaign folder or from fresh runs::

    python -m cosim analyze --out analysis --results results
    python -m cosim analyze --out analysis --drive bucket --no-simulate
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from components.errors import ParameterError
from components.experiments import SCENARIOS
from components.parameters.control import PParams, VffPiHpParams
from components.parameters.names import CYLINDERS, LAW_NAMES

from .calibrate import NOISE_P, NOISE_X
from .campaign import ENGINES, Campaign, CampaignError, format_figure_table, format_table


def parameter_options(sp) -> None:
    """``--params FILE`` and ``--set INSTANCE.NAME=VALUE`` (:mod:`cosim.parameters`)."""
    sp.add_argument("--params", action="append", default=[], type=Path, metavar="FILE.toml",
                    help="parameter file: [instance] tables of name = value (repeatable; "
                         "docs/model-notes.md lists the settings)")
    sp.add_argument("--set", action="append", default=[], dest="assignments",
                    metavar="INSTANCE.NAME=VALUE",
                    help="change one parameter, e.g. dipper.k_a_scale=0.77 or "
                         "drives.eps_air_scale=2 (repeatable, after --params)")


def _parameters(args) -> dict | None:
    """The parameters of ``--params``/``--set``; ``None`` (message printed) when unreadable."""
    from .parameters import ParameterFileError, collect

    try:
        return collect(args.params, args.assignments)
    except ParameterFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m cosim",
                                description="Backhoe servo rig: thesis scenarios and campaigns.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("--engine", choices=ENGINES, default="cosim",
                        help="simulation engine (default: %(default)s)")
        sp.add_argument("--integrator", choices=("cvode", "scipy"), default=None,
                        help="reference: SUNDIALS' CVODE (default when scikit-sundae is "
                             "installed) or scipy's Radau")
        sp.add_argument("--ssp", type=Path, default=None,
                        help="system file for cosim (default: BackhoeSystem.ssp of the build "
                             "folder, built when missing or stale)")
        sp.add_argument("--build-dir", type=Path, default=None,
                        help="build folder of the FMUs (default: $BACKHOE_COSIM_BUILD or "
                             "~/.cache/backhoe-cosim/build)")
        sp.add_argument("--replace", action="append", default=[], metavar="INSTANCE=FMU",
                        help="cosim: run INSTANCE with another FMU (repeatable)")
        sp.add_argument("--coupling", choices=("gauss-seidel", "jacobi"),
                        default="gauss-seidel", help="cosim coupling scheme")
        sp.add_argument("--step", action="append", default=[], metavar="INSTANCE=SECONDS",
                        help="cosim: the own step of INSTANCE, a whole fraction of the 1 ms "
                             "communication step (a group: drives, physics = the drives, power "
                             "unit, load and arm; repeatable)")
        sp.add_argument("--out", type=Path, default=Path("results"),
                        help="output folder (default: %(default)s)")
        sp.add_argument("--duration", type=float, default=None,
                        help="simulated time in s (default: the scenario's length)")
        sp.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                        help="wall-time limit of each run (default: from the run's length, "
                             "60 s + 3 s per simulated s for cosim, 15 s for the reference)")
        sp.add_argument("--resume", action="store_true",
                        help="keep the complete results of earlier runs with the same "
                             "settings in --out and run only the others")
        parameter_options(sp)

    c = sub.add_parser("campaign", help="run scenarios x controllers in parallel")
    common(c)
    c.add_argument("--scenario", action="append", choices=list(SCENARIOS),
                   help="scenario (repeat for several; default: all three)")
    c.add_argument("--controller", action="append", choices=LAW_NAMES,
                   help="controller (repeat for several; default: all three)")
    c.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")

    r = sub.add_parser("run", help="run one scenario with one controller")
    common(r)
    r.add_argument("--scenario", required=True, choices=list(SCENARIOS))
    r.add_argument("--controller", required=True, choices=LAW_NAMES)

    a = sub.add_parser("analyze", help="linear design analysis, QP plots and workspace")
    a.add_argument("--out", type=Path, default=Path("analysis"),
                   help="output folder for the PNG figures and analysis.json "
                        "(default: %(default)s)")
    a.add_argument("--drive", choices=CYLINDERS, default="dipper",
                   help="drive of the linear analysis (default: %(default)s)")
    a.add_argument("--tool-mass", type=float, default=0.0, metavar="KG",
                   help="point mass at the tool point in the linear analysis (default: 0)")
    gains = a.add_argument_group("controller gains of the loops (default: the thesis')")
    gains.add_argument("--kp-p", type=float, metavar="%/m", help="P controller gain")
    gains.add_argument("--kp", type=float, metavar="%/m", help="PI proportional gain")
    gains.add_argument("--ki", type=float, metavar="%/(m s)", help="PI integral gain")
    gains.add_argument("--khp", type=float, metavar="%s/Pa",
                       help="high-pass pressure feedback gain as implemented (eq. 6.12)")
    gains.add_argument("--tau-hp", type=float, metavar="s", help="high-pass time constant")
    src = a.add_mutually_exclusive_group()
    src.add_argument("--results", type=Path, default=None,
                     help="campaign folder with <scenario>_vff-pi-hp.csv for the QP plots "
                          "(default: run the three scenarios into OUT/runs)")
    src.add_argument("--no-simulate", action="store_true",
                     help="QP limits only, no trajectories")
    a.add_argument("--engine", choices=ENGINES, default="cosim",
                   help="engine of the QP runs (default: %(default)s)")
    a.add_argument("--ssp", type=Path, default=None, help="system file for the cosim runs")
    a.add_argument("--duration", type=float, default=None,
                   help="simulated time of each QP run in s (default: the scenario's length)")
    a.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    a.add_argument("--no-progress", action="store_true", help="no progress bar")

    rd = sub.add_parser("readings", help="the effect of every reading of the thesis on "
                                         "Table 8.1 (each alternative as a campaign)")
    rd.add_argument("--engine", choices=ENGINES, default="cosim",
                    help="simulation engine (default: %(default)s)")
    rd.add_argument("--out", type=Path, default=Path("readings"),
                    help="output folder: readings.md, readings.json and one campaign folder "
                         "per alternative (default: %(default)s)")
    rd.add_argument("--duration", type=float, default=None,
                    help="simulated time in s (default: each scenario's length)")
    rd.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    rd.add_argument("--build-dir", type=Path, default=None,
                    help="build folder of the FMUs (default: the default build folder)")
    rd.add_argument("--no-progress", action="store_true", help="no progress bar")

    from .analysis.smc import add_arguments as smc_arguments
    from .convergence import add_arguments as convergence_arguments
    from .identify import add_arguments as identify_arguments

    convergence_arguments(sub.add_parser(
        "convergence", help="the co-simulation against the reference as the physics step "
                            "falls from 1 to 1/8 ms: differences, coupling energy, orders"))
    smc_arguments(sub.add_parser(
        "smc", help="what the 3SMC law sees in a campaign's runs: the coherence of its signs, "
                    "the dipper's ripple; section 7.3.3's filter test"))

    identify_arguments(sub.add_parser(
        "identify", help="identify the dipper valve's flow gain on the three P runs, then "
                         "predict VFF-PI-HP and 3SMC with it"))

    ag = sub.add_parser("agreement", help="co-simulation vs reference, judged by the "
                                          "reference's own spread under tighter tolerances")
    ag.add_argument("--out", type=Path, default=Path("agreement"),
                    help="output folder: the campaigns and agreement.md "
                         "(default: %(default)s)")
    ag.add_argument("--spread", type=Path, default=None, metavar="JSON",
                    help="use a measured spread (e.g. tests/data/reference_spread.json) "
                         "instead of measuring it (3 reference campaigns)")
    ag.add_argument("--duration", type=float, default=None,
                    help="simulated time in s (default: each scenario's length)")
    ag.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    ag.add_argument("--build-dir", type=Path, default=None,
                    help="build folder of the FMUs (default: the default build folder)")
    ag.add_argument("--no-progress", action="store_true", help="no progress bar")

    bd = sub.add_parser("build", help="build the FMUs and BackhoeSystem.ssp (what changed)")
    bd.add_argument("--out", type=Path, default=None,
                    help="output folder (default: $BACKHOE_COSIM_BUILD or "
                         "~/.cache/backhoe-cosim/build)")
    bd.add_argument("--force", action="store_true", help="rebuild everything")
    parameter_options(bd)

    b = sub.add_parser("bench", help="real-time factors: co-simulation, call floor, libcosim, "
                                     "reference")
    b.add_argument("--out", type=Path, default=Path("results"), help="folder for bench.json")
    b.add_argument("--duration", type=float, default=None,
                   help="simulated time in s (default: the 20 s scenario)")
    b.add_argument("--build-dir", type=Path, default=None,
                   help="build folder of the FMUs (default: the default build folder)")
    b.add_argument("--repeats", type=int, default=2,
                   help="alternating runs of the co-simulation and the floor (best counts)")
    b.add_argument("--no-libcosim", action="store_true", help="skip the libcosim run")
    b.add_argument("--no-reference", action="store_true", help="skip the reference run")
    b.add_argument("--reference-scipy", action="store_true",
                   help="also run the reference with scipy's Radau, over the compiled and "
                        "over the Python kernels (slow)")
    b.add_argument("--baseline", type=Path, default=None, metavar="DIR_OR_SSP",
                   help="also alternate the system file of another build (before/after)")

    v = sub.add_parser("verify", help="open-loop valve step tests of section 3.2 beside the "
                                      "thesis' Figures 3.8-3.13")
    v.add_argument("--out", type=Path, default=Path("verification"),
                   help="folder for the table (verification.csv, .md), the time series and "
                        "the figures (default: %(default)s)")
    v.add_argument("--test", action="append", choices=CYLINDERS,
                   help="step test by the stepped cylinder (repeat for several; default: all)")
    v.add_argument("--duration", type=float, default=None,
                   help="simulated time of each test in s, the step at 0.5 s (default: the "
                        "length of the thesis figure's time axis)")
    parameter_options(v)

    st = sub.add_parser("study", help="Monte Carlo robustness studies and parameter sweeps on "
                                      "a Dask cluster (docs/studies.md)")
    ssub = st.add_subparsers(dest="study", required=True)

    def study_common(sp):
        sp.add_argument("--engine", choices=ENGINES, default="cosim",
                        help="simulation engine (default: %(default)s)")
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


    cb = sub.add_parser("calibrate", help="fit friction and mass parameters to measured step "
                                          "responses of one link (Appendix C, differential "
                                          "evolution on a Dask cluster)")
    cb.add_argument("--link", choices=CYLINDERS, required=True,
                    help="the link whose valve was stepped")
    cb.add_argument("--data", type=Path, default=None, metavar="CSV",
                    help="measured responses: columns t [s], command [%%], x [m] and optionally "
                         "p_a, p_b [Pa] (or x_<link>, p_a_<link>, ... as verify writes them)")
    cb.add_argument("--fit", action="append", default=[], metavar="INSTANCE.NAME[=LO:HI]",
                    help="a parameter to fit, with its range (default range: eq. C.2 with "
                         "Tables C.1-C.3); repeatable; default: the link's friction b, fc, fs, "
                         "c1 and mass")
    cb.add_argument("--x0", default=None, metavar="XB,XD,XE,XK",
                    help="strokes of boom, dipper, extender, bucket at the start in m "
                         "(default: the link's section 3.2 test posture)")
    cb.add_argument("--out", type=Path, default=Path("calibration"),
                    help="folder for fitted.toml, history.csv, calibration.json and the "
                         "figures (default: %(default)s)")
    cb.add_argument("--noise-x", type=float, default=NOISE_X, metavar="M",
                    help="stroke noise the residuals are divided by (default: 0.1 mm "
                         "quantisation, %(default).3g m)")
    cb.add_argument("--noise-p", type=float, default=NOISE_P, metavar="PA",
                    help="pressure noise the residuals are divided by (default: %(default)g Pa)")
    cb.add_argument("--weight-pressure", type=float, default=1.0, metavar="W",
                    help="weight of the pressures against the stroke; 0: the stroke alone, "
                         "as eq. C.1 (default: %(default)g)")
    cb.add_argument("--popsize", type=int, default=10,
                    help="population per parameter (default: %(default)s)")
    cb.add_argument("--maxiter", type=int, default=30,
                    help="most generations (default: %(default)s)")
    cb.add_argument("--tol", type=float, default=1e-3,
                    help="relative convergence tolerance (default: %(default)g)")
    cb.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    cb.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="evaluate on this Dask scheduler's workers")
    cb.add_argument("--workers", type=int, default=None,
                    help="processes of the local Dask cluster (default: one per core; 0: "
                         "evaluate in this process, no Dask)")
    cb.add_argument("--synthetic", type=Path, default=None, metavar="CSV",
                    help="instead of fitting: write step responses made by the model with the "
                         "--set/--params values (quantised strokes, noisy pressures) to CSV")
    cb.add_argument("--no-progress", action="store_true", help="no per-generation lines")
    parameter_options(cb)
    return p


def _analyze(args) -> int:
    from .analysis.report import format_report, run_analysis

    if not (args.tool_mass >= 0.0 and args.tool_mass < float("inf")):
        print(f"error: --tool-mass must be >= 0 kg, got {args.tool_mass}", file=sys.stderr)
        return 2
    options = {"ssp": str(args.ssp)} if args.ssp is not None and args.engine == "cosim" else {}
    try:
        p_params = PParams(**({"kp": args.kp_p} if args.kp_p is not None else {}))
        vff = VffPiHpParams(**{k: v for k, v in (("kp", args.kp), ("ki", args.ki),
                                                 ("khp", args.khp), ("tau_hp", args.tau_hp))
                               if v is not None})
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        doc = run_analysis(args.out, args.drive, results=args.results,
                           simulate=not args.no_simulate, engine=args.engine, jobs=args.jobs,
                           progress=not args.no_progress, options=options,
                           tool_mass=args.tool_mass, duration=args.duration,
                           p_params=p_params, vff=vff)
    except (FileNotFoundError, RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(format_report(doc))
    print(f"\nfigures and analysis.json in {args.out.resolve()}")
    return 0


def _agreement(args) -> int:
    from .agreement import agreement_table, load_spread, measure_spread
    from .build import BuildError
    from .engine import ensure_built

    progress = not args.no_progress
    try:
        ssp = str(ensure_built(None, args.build_dir))
        if args.spread is not None:
            spread = load_spread(args.spread)
            Campaign("reference", None, None, args.out / "tol-1", jobs=args.jobs,
                     duration=args.duration, progress=progress).run()
        else:
            spread = measure_spread(args.out, jobs=args.jobs, duration=args.duration,
                                    progress=progress)
        Campaign("cosim", None, None, args.out / "cosim", jobs=args.jobs, progress=progress,
                 duration=args.duration, options={"ssp": ssp}).run()
    except (BuildError, CampaignError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table, ok = agreement_table(args.out / "cosim", args.out / "tol-1", spread)
    (args.out / "agreement.md").write_text(table + "\n")
    print(table)
    print(f"\nwritten {(args.out / 'agreement.md').resolve()}")
    return 0 if ok else 1


def _steps(items: list[str]) -> dict[str, float] | None:
    """``--step INSTANCE=SECONDS`` (groups spread over their instances); ``None`` after naming
    a malformed one."""
    from .system import STEP_GROUPS

    out: dict[str, float] = {}
    for item in items:
        inst, sep, value = item.partition("=")
        try:
            step = float(value)
        except ValueError:
            sep = ""
        if not sep or not inst:
            print(f"error: --step expects INSTANCE=SECONDS, got {item!r}", file=sys.stderr)
            return None
        for name in STEP_GROUPS.get(inst, (inst,)):
            out[name] = step
    return out


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if getattr(args, "duration", None) is not None:
        from .engine import check_duration

        try:
            check_duration(args.duration)
        except ValueError as exc:
            print(f"error: --duration: {exc}", file=sys.stderr)
            return 2
    if args.command == "analyze":
        return _analyze(args)
    if args.command == "build":
        from .build import BuildError, build_all

        parameters = _parameters(args)
        if parameters is None:
            return 2
        try:
            built = build_all(args.out, force=args.force, parameters=parameters)
        except BuildError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"FMUs and {built.ssp.name} in {built.ssp.parent}")
        return 0
    if args.command == "agreement":
        return _agreement(args)
    if args.command == "convergence":
        from .convergence import convergence_command

        return convergence_command(args)
    if args.command == "smc":
        from .analysis.smc import smc_command

        return smc_command(args)
    if args.command == "identify":
        from .identify import identify_command

        return identify_command(args)
    if args.command == "readings":
        from .build import BuildError
        from .engine import ensure_built
        from .readings import format_readings, measure

        options = {}
        try:
            if args.engine == "cosim":
                options["ssp"] = str(ensure_built(None, args.build_dir))
            doc = measure(args.out, args.engine, jobs=args.jobs, duration=args.duration,
                          progress=not args.no_progress, options=options)
        except (BuildError, CampaignError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2 if isinstance(exc, CampaignError) else 1
        print(format_readings(doc))
        print(f"\nwritten {(args.out / 'readings.md').resolve()}")
        return 0
    if args.command == "bench":
        from .bench import format_bench, run_bench

        doc = run_bench(args.out, duration=args.duration, build_dir=args.build_dir,
                        repeats=max(1, args.repeats), libcosim=not args.no_libcosim,
                        reference=not args.no_reference, baseline=args.baseline,
                        reference_scipy=args.reference_scipy)
        print(format_bench(doc))
        print(f"\nwritten {(args.out / 'bench.json').resolve()}")
        return 0
    if args.command == "calibrate":
        from .calibrate import calibrate_command

        return calibrate_command(args)
    if args.command == "verify":
        from .verify import verify_command

        return verify_command(args)
    if args.command == "study":
        from .study import study_command

        return study_command(args)
    parameters = _parameters(args)
    if parameters is None:
        return 2
    options = {"parameters": parameters} if parameters else {}
    if args.integrator is not None:
        if args.engine != "reference":
            print("error: --integrator applies to --engine reference only", file=sys.stderr)
            return 2
        options["integrator"] = args.integrator
    if args.engine == "cosim":
        replace = {}
        for item in args.replace:
            inst, sep, path = item.partition("=")
            if not sep or not inst or not path:
                print(f"error: --replace expects INSTANCE=path/to.fmu, got {item!r}",
                      file=sys.stderr)
                return 2
            replace[inst] = path
        options.update(replace=replace, coupling=args.coupling)
        steps = _steps(args.step)
        if steps is None:
            return 2
        if steps:
            options["steps"] = steps
        from .build import BuildError
        from .engine import ensure_built

        try:
            options["ssp"] = str(ensure_built(args.ssp, args.build_dir))
        except BuildError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    elif args.replace or args.ssp or args.build_dir or args.step:
        print("error: --replace, --ssp, --build-dir and --step apply to --engine cosim only",
              file=sys.stderr)
        return 2
    single = args.command == "run"
    try:
        campaign = Campaign(args.engine, [args.scenario] if single else args.scenario,
                            [args.controller] if single else args.controller, args.out,
                            jobs=1 if single else args.jobs, duration=args.duration,
                            progress=not (single or args.no_progress), options=options,
                            timeout=args.timeout, resume=args.resume)
    except CampaignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = campaign.run()
    print(format_table(rows))
    figures = format_figure_table(rows)
    if figures.count("\n") > 1:
        print("\nranges beside the axes of Figures 8.2-8.10 (in: inside, 1 tick: within one "
              "tick, OUT: outside)")
        print(figures)
    print(f"\nresults in {args.out.resolve()} (summary.json, CSV time series, PNG plots)")
    for r in rows:
        if r.get("status") not in ("complete", None):
            print(f"{r['status'].upper()} {r['scenario']}/{r['controller']}: {r['error']}",
                  file=sys.stderr)
    if campaign.skipped:
        print(f"{len(campaign.skipped)} complete run(s) kept from before (--resume)")
    if campaign.stopped_by is not None:
        print(f"stopped by {_signal_name(campaign.stopped_by)}: finished runs are in "
              "summary.json", file=sys.stderr)
        return 128 + campaign.stopped_by
    return 1 if any(r.get("status") != "complete" for r in rows) else 0


def _signal_name(signum: int) -> str:
    from .runner import signal_name

    return signal_name(signum)
