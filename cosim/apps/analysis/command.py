"""``python -m cosim analyze``: the design analyses of Chapters 4-6 (linear model, worst
case, Bode and margins, QP plots, workspace; :mod:`.report`)."""

from __future__ import annotations


# ---------------------------------------------------------------------- the command
def add_arguments(sp) -> None:
    """``python -m cosim analyze``: the linear design analysis, QP plots and workspace."""
    from pathlib import Path

    from components.parameters.names import CYLINDERS

    from ..options import engine_option, jobs_option, progress_option

    sp.add_argument("--out", type=Path, default=Path("analysis"),
                    help="output folder for the PNG figures and analysis.json "
                         "(default: %(default)s)")
    sp.add_argument("--drive", choices=CYLINDERS, default="dipper",
                    help="drive of the linear analysis (default: %(default)s)")
    sp.add_argument("--tool-mass", type=float, default=0.0, metavar="KG",
                    help="point mass at the tool point in the linear analysis (default: 0)")
    gains = sp.add_argument_group("controller gains of the loops (default: the thesis')")
    gains.add_argument("--kp-p", type=float, metavar="%/m", help="P controller gain")
    gains.add_argument("--kp", type=float, metavar="%/m", help="PI proportional gain")
    gains.add_argument("--ki", type=float, metavar="%/(m s)", help="PI integral gain")
    gains.add_argument("--khp", type=float, metavar="%s/Pa",
                       help="high-pass pressure feedback gain as implemented (eq. 6.12)")
    gains.add_argument("--tau-hp", type=float, metavar="s", help="high-pass time constant")
    src = sp.add_mutually_exclusive_group()
    src.add_argument("--results", type=Path, default=None,
                     help="campaign folder with <scenario>_vff-pi-hp.csv for the QP plots "
                          "(default: run the three scenarios into OUT/runs)")
    src.add_argument("--no-simulate", action="store_true",
                     help="QP limits only, no trajectories")
    engine_option(sp)
    sp.add_argument("--ssp", type=Path, default=None, help="system file for the cosim runs")
    sp.add_argument("--duration", type=float, default=None,
                    help="simulated time of each QP run in s (default: the scenario's length)")
    jobs_option(sp)
    progress_option(sp)


def command(args) -> int:
    """``python -m cosim analyze``: the report printed, the figures written; 2 for a bad
    option, 1 when the analysis fails."""
    import sys

    from components.errors import ParameterError
    from components.parameters.control import PParams, VffPiHpParams

    from . import report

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
        doc = report.run_analysis(args.out, args.drive, results=args.results,
                           simulate=not args.no_simulate, engine=args.engine, jobs=args.jobs,
                           progress=not args.no_progress, options=options,
                           tool_mass=args.tool_mass, duration=args.duration,
                           p_params=p_params, vff=vff)
    except (FileNotFoundError, RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(report.format_report(doc))
    print(f"\nfigures and analysis.json in {args.out.resolve()}")
    return 0
