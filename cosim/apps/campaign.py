"""The thesis campaign and single runs: ``python -m cosim campaign`` and ``run``.

Runs the scenarios x controllers (:class:`cosim.runs.campaign.Campaign`) and prints our RMS
and peak errors beside Table 8.1 and each run's extremes beside the axes of its Figure
8.2-8.10.
"""

from __future__ import annotations

from components.metrics import (
    THESIS_FIGURE_AXES_8,
    THESIS_TABLE_8_1,
    figure_verdicts,
)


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


# ---------------------------------------------------------------------- the commands
def add_campaign_arguments(sp) -> None:
    """``python -m cosim campaign``: scenarios x controllers in parallel."""
    from components.experiments import SCENARIOS
    from components.parameters.names import LAW_NAMES

    from .options import jobs_option, progress_option, run_options

    run_options(sp)
    sp.add_argument("--scenario", action="append", choices=list(SCENARIOS),
                    help="scenario (repeat for several; default: all three)")
    sp.add_argument("--controller", action="append", choices=LAW_NAMES,
                    help="controller (repeat for several; default: all three)")
    jobs_option(sp)
    progress_option(sp)


def add_run_arguments(sp) -> None:
    """``python -m cosim run``: one scenario with one controller."""
    from components.experiments import SCENARIOS
    from components.parameters.names import LAW_NAMES

    from .options import run_options

    run_options(sp)
    sp.add_argument("--scenario", required=True, choices=list(SCENARIOS))
    sp.add_argument("--controller", required=True, choices=LAW_NAMES)


def command(args) -> int:
    """``run`` and ``campaign``: the runs, the tables, the exit status (0 when every run
    completed, 2 for a bad option, 128 + signal when stopped)."""
    import sys

    from ..runs.campaign import Campaign, CampaignError
    from ..runs.runner import signal_name
    from .options import parse_steps, read_parameters

    parameters = read_parameters(args)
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
        steps = parse_steps(args.step)
        if steps is None:
            return 2
        if steps:
            options["steps"] = steps
        from ..core.build import BuildError
        from ..core.engine import ensure_built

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
        print(f"stopped by {signal_name(campaign.stopped_by)}: finished runs are in "
              "summary.json", file=sys.stderr)
        return 128 + campaign.stopped_by
    return 1 if any(r.get("status") != "complete" for r in rows) else 0
