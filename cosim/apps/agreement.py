"""When does the co-simulation agree with the reference? A criterion that fits the loop.

The dipper loop is quantised (0.1 mm sensor) and, with 3SMC, switching: a tiny difference in
the state flips a sign a sample earlier and the run takes another, equally valid path. The
reference itself then moves when only its integrator tolerances change, so pointwise agreement
to a fixed 0.05 mm is ill-posed on some runs and too loose on others. The criterion here
measures the reference's own spread per run and holds the co-simulation to it:

- :func:`measure_spread` runs the reference campaign at its default tolerances and at
  tolerances tightened 10x and 100x (:meth:`cosim.reference.Tolerances.tightened`) and records
  per run the RMS and peak tracking errors and the dipper position of every level;
- :func:`spread_of` turns that into the spread of each run: the largest relative difference
  of the RMS and of the peak error between any two levels, and the largest RMS difference of
  the dipper positions;
- :func:`bounds` gives the co-simulation's bounds per run: RMS and peak error within the
  larger of 5 % and the spread of the reference; dipper position RMS difference within the
  larger of 0.05 mm and the reference's own;
- :func:`judge` compares a co-simulation run with the default-tolerance reference run.

``python -m cosim agreement --out DIR`` does all of it and prints the table (docs/results.md,
"Co-simulation against the reference"); ``tests/data/reference_spread.json`` holds the
measured spread the slow tests use.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

from components.parameters.names import LAW_NAMES, SCENARIO_NAMES
from cosim.core.results import RunResult

FACTORS = (1.0, 10.0, 100.0)
"""Tolerance levels of the spread: default, 10x and 100x tighter."""
MIN_RELATIVE = 0.05
"""Smallest bound on the RMS and peak errors (relative)."""
MIN_POSITION = 0.05e-3
"""Smallest bound on the RMS difference of the dipper positions (m)."""
DATA = Path(__file__).resolve().parents[2] / "tests" / "data" / "reference_spread.json"


def _key(s: str, c: str) -> str:
    return f"{s}/{c}"


def default_integrator() -> str:
    """The integrator a reference run uses by default here (see :class:`ReferenceSimulation`)."""
    from cosim.reference import default_integrator as integrator

    return integrator()


def measure_spread(out: str | Path, factors=FACTORS, jobs: int | None = None,
                   duration: float | None = None, progress: bool = True) -> dict:
    """Reference campaigns at every tolerance level into ``out/tol-<factor>``; the spread.

    Returns (and writes to ``out/reference_spread.json``) ``{"factors": [...], "runs":
    {"scenario/controller": {"rms": [...], "peak": [...], **spread_of(...)}}}``.
    """
    from components.experiments import get_scenario
    from cosim.runs.runner import default_timeout

    from ..runs.campaign import Campaign

    out = Path(out)
    folders = {}
    longest = duration or max(get_scenario(s).duration for s in SCENARIO_NAMES)
    for f in factors:
        folder = out / f"tol-{f:g}"
        opts = {} if f == 1.0 else {"tighten": f}
        # tighter tolerances cost up to 2x the default's wall time (measured 1.8x at 100x),
        # more when runs share the cores: the wall-time limit grows with the factor
        limit = default_timeout("reference", longest) * (1.0 + math.log10(f))
        Campaign("reference", list(SCENARIO_NAMES), list(LAW_NAMES), folder, jobs=jobs,
                 duration=duration, progress=progress, options=opts, timeout=limit).run()
        folders[f] = folder
    doc = {"factors": list(factors), "duration": duration,
           "integrator": default_integrator(), "runs": {}}
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            res = [RunResult.read_csv(folders[f] / f"{s}_{c}.csv") for f in factors]
            doc["runs"][_key(s, c)] = spread_of(res)
    (out / "reference_spread.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc


def spread_of(results: list[RunResult]) -> dict:
    """The spread of one run over reference results at several tolerance levels."""
    ms = [r.metrics() for r in results]
    rms = [m.rms for m in ms]
    peak = [m.peak for m in ms]
    pos = 0.0
    for a, b in itertools.combinations(results, 2):
        n = min(a.n, b.n)
        pos = max(pos, float(np.sqrt(np.mean((a.x_dipper[:n] - b.x_dipper[:n]) ** 2))))
    return {"rms": rms, "peak": peak,
            "rms_spread": (max(rms) - min(rms)) / rms[0],
            "peak_spread": (max(peak) - min(peak)) / peak[0],
            "position_spread_m": pos}


def bounds(spread: dict) -> dict:
    """The co-simulation's bounds for one run (see the module docstring)."""
    return {"rms": max(MIN_RELATIVE, spread["rms_spread"]),
            "peak": max(MIN_RELATIVE, spread["peak_spread"]),
            "position_m": max(MIN_POSITION, spread["position_spread_m"])}


def judge(cosim: RunResult, reference: RunResult, spread: dict) -> dict:
    """Differences of one co-simulation run from the reference, its bounds and the verdict."""
    a, b = cosim.metrics(), reference.metrics()
    n = min(cosim.n, reference.n)
    pos = float(np.sqrt(np.mean((cosim.x_dipper[:n] - reference.x_dipper[:n]) ** 2)))
    d = {"rms": abs(a.rms - b.rms) / b.rms, "peak": abs(a.peak - b.peak) / b.peak,
         "position_m": pos}
    lim = bounds(spread)
    return {"difference": d, "bound": lim,
            "ok": cosim.n == reference.n and all(d[k] <= lim[k] for k in d)}


def load_spread(path: str | Path = DATA) -> dict:
    """The measured spread (``tests/data/reference_spread.json`` by default)."""
    return json.loads(Path(path).read_text())


def agreement_table(cosim_dir: str | Path, reference_dir: str | Path, spread: dict) -> tuple[
        str, bool]:
    """Markdown table of every run's differences and bounds; and whether all agree."""
    lines = ["| run | RMS diff | bound | peak diff | bound | position RMS diff [mm] | bound "
             "[mm] | reference spread: RMS, peak, position [mm] | agrees |",
             "|---|---|---|---|---|---|---|---|---|"]
    all_ok = True
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            sp = spread["runs"][_key(s, c)]
            co = RunResult.read_csv(Path(cosim_dir) / f"{s}_{c}.csv")
            ref = RunResult.read_csv(Path(reference_dir) / f"{s}_{c}.csv")
            j = judge(co, ref, sp)
            d, b = j["difference"], j["bound"]
            all_ok &= j["ok"]
            lines.append(
                f"| {s} / {c} | {d['rms']:.1%} | {b['rms']:.1%} | {d['peak']:.1%} | "
                f"{b['peak']:.1%} | {d['position_m'] * 1e3:.3f} | {b['position_m'] * 1e3:.3f} "
                f"| {sp['rms_spread']:.1%}, {sp['peak_spread']:.1%}, "
                f"{sp['position_spread_m'] * 1e3:.3f} | {'yes' if j['ok'] else 'NO'} |")
    return "\n".join(lines), all_ok


# ---------------------------------------------------------------------- the command
def add_arguments(sp) -> None:
    """``python -m cosim agreement``: the co-simulation against the reference, judged by the
    reference's own spread."""
    from .options import campaigns_options

    sp.add_argument("--out", type=Path, default=Path("agreement"),
                    help="output folder: the campaigns and agreement.md "
                         "(default: %(default)s)")
    sp.add_argument("--spread", type=Path, default=None, metavar="JSON",
                    help="use a measured spread (e.g. tests/data/reference_spread.json) "
                         "instead of measuring it (3 reference campaigns)")
    campaigns_options(sp)


def command(args) -> int:
    """``python -m cosim agreement``: 0 when every run agrees, 1 otherwise, 2 for a bad
    option."""
    import sys

    from ..core.build import BuildError
    from ..core.engine import ensure_built
    from ..runs.campaign import Campaign, CampaignError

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


__all__ = ["DATA", "FACTORS", "MIN_POSITION", "MIN_RELATIVE", "agreement_table", "bounds",
           "judge", "load_spread", "measure_spread", "spread_of"]
