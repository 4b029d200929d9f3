"""Identify the dipper valve's effective flow gain on the P runs, then predict the other runs.

A P controller has no model of the plant inside, so the three P runs of Table 8.1 measure the
plant: while the dipper cruises, its tracking error is set almost only by the velocity per
percent of command, ``e = v / (K_P K_v)``. :func:`identify` finds the factor on the dipper
valve's flow gain (``dipper.k_a_scale``) that brings the three P runs' RMS errors closest to
Table 8.1 (least squares of the log ratios, bounded Brent search), then runs every run of
Table 8.1 with it and with the data-sheet gain: VFF-PI-HP and 3SMC, which were not used for
the fit, are predictions. This is identification on data the thesis gives, held out as its
Appendix C holds out its friction fit; nothing is fitted on VFF-PI-HP or 3SMC.

    python -m cosim identify --out identify      # about 4 min on 2 cores

writes ``identify.json`` (every evaluation, the identified value, both campaigns) and
``identify.md`` (the table under both readings), and one campaign folder per evaluation.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from components.metrics import THESIS_TABLE_8_1, figure_verdicts
from components.parameters.names import LAW_NAMES, SCENARIO_NAMES

from ..runs.campaign import Campaign, CampaignError

PARAMETER = ("dipper", "k_a_scale")
"""The identified setting: the factor on the dipper valve's flow coefficients."""
BOUNDS = (0.5, 1.5)


def _campaign(out: Path, controllers, k: float, jobs, duration, options, progress=False):
    opts = dict(options or {})
    params = {inst: dict(v) for inst, v in (opts.pop("parameters", None) or {}).items()}
    params.setdefault(PARAMETER[0], {})[PARAMETER[1]] = k
    rows = Campaign("cosim", None, controllers, out, jobs=jobs, duration=duration,
                    progress=progress, options={**opts, "parameters": params}).run()
    bad = [r for r in rows if r.get("status") != "complete"]
    if bad:
        raise CampaignError(f"identification run {bad[0]['scenario']}/{bad[0]['controller']} "
                            f"with {PARAMETER[0]}.{PARAMETER[1]} = {k:g} did not complete: "
                            f"{bad[0].get('error')}")
    return rows


def _ratios(rows) -> dict[str, float]:
    return {f"{r['scenario']}/{r['controller']}":
            r["rms_error_m"] / THESIS_TABLE_8_1[(r["scenario"], r["controller"])].rms
            for r in rows}


def identify(out: str | Path, jobs: int | None = None, duration: float | None = None,
             options: dict | None = None, xatol: float = 0.005, progress: bool = False) -> dict:
    """Identify ``dipper.k_a_scale`` on the three P runs, then run all nine runs with it and
    with 1 (see the module docstring). ``options`` are the campaign's (``ssp``, other
    ``parameters``). Returns the document written to ``identify.json``."""
    from scipy.optimize import minimize_scalar

    out = Path(out)
    evaluations: list[dict] = []

    def objective(k: float) -> float:
        rows = _campaign(out / "evaluations" / f"k_a_scale={k:.6f}", ["p"], k, jobs, duration,
                         options)
        ratios = _ratios(rows)
        cost = sum(math.log(r) ** 2 for r in ratios.values())
        evaluations.append({"k_a_scale": k, "p_ratios": ratios, "cost": cost})
        return cost

    res = minimize_scalar(objective, bounds=BOUNDS, method="bounded",
                          options={"xatol": xatol})
    k = float(res.x)
    runs = {label: _campaign(out / label, LAW_NAMES, value, jobs, duration, options,
                             progress)
            for label, value in (("data_sheet", 1.0), ("identified", k))}
    doc = {"parameter": ".".join(PARAMETER), "identified": k, "bounds": list(BOUNDS),
           "objective": "sum over the P runs of log(RMS / Table 8.1 RMS)^2",
           "evaluations": evaluations,
           "campaigns": {label: rows for label, rows in runs.items()}}
    (out / "identify.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "identify.md").write_text(format_identify(doc) + "\n")
    return doc


def format_identify(doc: dict) -> str:
    """The Markdown table of both readings: RMS / Table 8.1 of every run, 3SMC / VFF-PI-HP per
    scenario, the largest 3SMC chamber pressure and the Chapter 8 figure checks."""
    k = doc["identified"]
    lines = [f"Identified on the three P runs: {doc['parameter']} = {k:.3f} "
             f"({len(doc['evaluations'])} evaluations).", "",
             "| reading | " + " | ".join(f"{s} P / VFF-PI-HP / 3SMC" for s in SCENARIO_NAMES)
             + " | 3SMC / VFF-PI-HP | 3SMC max pressure [bar] | outside a figure's axes |",
             "|---|" + "---|" * (len(SCENARIO_NAMES) + 3)]
    for label, name in (("data_sheet", "data sheet, k_a_scale = 1"),
                        ("identified", f"identified, k_a_scale = {k:.3f}")):
        rows = {(r["scenario"], r["controller"]): r for r in doc["campaigns"][label]}
        cells, smc, pmax, out = [], [], [], []
        for s in SCENARIO_NAMES:
            cells.append(" / ".join(
                f"{rows[(s, c)]['rms_error_m'] / THESIS_TABLE_8_1[(s, c)].rms:.2f}"
                for c in LAW_NAMES))
            ratio = rows[(s, "3smc")]["rms_error_m"] / rows[(s, "vff-pi-hp")]["rms_error_m"]
            smc.append(f"{ratio:.1f}")
            pmax.append(f"{rows[(s, '3smc')]['max_pressure_pa'] / 1e5:.0f}")
            for c in LAW_NAMES:
                out += [f"{s}/{c} {panel}" for panel, v in
                        figure_verdicts(s, c, rows[(s, c)]["extremes"]).items() if v == "outside"]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {', '.join(smc)} | "
                     f"{', '.join(pmax)} | {', '.join(out) or 'none'} |")
    return "\n".join(lines)


def add_arguments(sp) -> None:
    """The command-line arguments of ``python -m cosim identify``."""
    from pathlib import Path as _Path

    sp.add_argument("--out", type=_Path, default=_Path("identify"),
                    help="output folder: identify.json, identify.md and the campaigns "
                         "(default: %(default)s)")
    sp.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    sp.add_argument("--duration", type=float, default=None,
                    help="simulated time in s (default: each scenario's length)")
    sp.add_argument("--build-dir", type=_Path, default=None,
                    help="build folder of the FMUs (default: the default build folder)")
    sp.add_argument("--xatol", type=float, default=0.005,
                    help="tolerance of the identified factor (default: %(default)s)")


def command(args) -> int:
    """``python -m cosim identify``."""
    import sys

    from cosim.core.build import BuildError
    from cosim.core.engine import ensure_built

    try:
        ssp = str(ensure_built(None, args.build_dir))
        doc = identify(args.out, jobs=args.jobs, duration=args.duration,
                       options={"ssp": ssp}, xatol=args.xatol)
    except (BuildError, CampaignError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, CampaignError) else 1
    print(format_identify(doc))
    print(f"\nwritten {(Path(args.out) / 'identify.md').resolve()}")
    return 0


__all__ = ["PARAMETER", "format_identify", "identify", "command"]
