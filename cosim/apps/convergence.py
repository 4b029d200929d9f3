"""Does the co-simulation converge to the monolithic reference as its coupling step falls?

The controller and the trajectory keep the PLC's 1 ms; the continuous instances - the drives,
the power unit, the load and the arm (:data:`cosim.core.system.PHYSICS`) - step and exchange at a
physics step ``h`` of 1, 1/2, 1/4 and 1/8 ms (:class:`cosim.core.master.Execution`'s multi-rate
stepping). For each of the nine runs of Table 8.1 and each ``h``, against the reference (one
ODE of the same component models, the controller sampled at 1 ms as in the co-simulation):

- ``position_rms_diff_m``: the RMS difference of the dipper stroke;
- ``rms_error_m``, ``peak_error_m``: the co-simulation's tracking errors;
- ``agrees``: the criterion of :mod:`cosim.apps.agreement` (the reference's own spread);
- ``coupling_energy_error_j``: the energy the couplings create, per power bond
  (:class:`cosim.core.engine.CouplingEnergy`), and its total ``|E|`` summed over the bonds
  (``coupling_energy_abs_j``): the co-simulation's own error estimate, which needs no
  reference.

Each run's order of convergence is the slope of ``log(position difference)`` against
``log(h)`` (least squares over the steps). ``python -m cosim convergence --out DIR`` writes
``DIR/convergence.json`` (``{"runs": [...]}``), ``convergence.md`` and ``convergence.png``
(both quantities against ``h``, log-log, with the fitted orders).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from components.parameters.names import LAW_NAMES, SCENARIO_NAMES

from ..runs.campaign import Campaign, CampaignError

PHYSICS_STEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
"""The physics steps of the study (s): the 1 ms communication step divided by 1, 2, 4, 8."""


def _folder(h: float) -> str:
    return f"h={h * 1e3:g}ms"


def order_of(steps, values) -> float | None:
    """The least-squares slope of ``log(values)`` against ``log(steps)`` (``None`` with fewer
    than two positive values)."""
    pts = [(math.log(h), math.log(v)) for h, v in zip(steps, values, strict=True) if v > 0]
    if len(pts) < 2:
        return None
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def study(out: str | Path, steps=PHYSICS_STEPS, jobs: int | None = None,
          duration: float | None = None, options: dict | None = None,
          spread: dict | None = None, progress: bool = False) -> dict:
    """Run the reference and the co-simulation at every physics step (see the module
    docstring); write and return ``convergence.json``'s document."""
    from cosim.core.results import RunResult
    from cosim.core.system import PHYSICS

    from .agreement import judge, load_spread

    out = Path(out)
    spread = spread or load_spread()
    t0 = time.perf_counter()
    campaigns = {}
    ref = Campaign("reference", None, None, out / "reference", jobs=jobs, duration=duration,
                   progress=progress).run()
    campaigns["reference"] = ref
    for h in steps:
        opts = {**(options or {}), "steps": {n: h for n in PHYSICS}}
        campaigns[_folder(h)] = Campaign("cosim", None, None, out / _folder(h), jobs=jobs,
                                         duration=duration, progress=progress,
                                         options=opts).run()
    bad = [(k, r) for k, rows in campaigns.items() for r in rows
           if r.get("status") != "complete"]
    if bad:
        k, r = bad[0]
        raise CampaignError(f"convergence: {k} {r['scenario']}/{r['controller']} did not "
                            f"complete: {r.get('error')}")
    runs = []
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            reference = RunResult.read_csv(out / "reference" / f"{s}_{c}.csv")
            for h in steps:
                co = RunResult.read_csv(out / _folder(h) / f"{s}_{c}.csv")
                row = next(r for r in campaigns[_folder(h)]
                           if (r["scenario"], r["controller"]) == (s, c))
                j = judge(co, reference, spread["runs"][f"{s}/{c}"])
                energy = row.get("coupling_energy_error_j") or {}
                m = co.metrics()
                runs.append({"scenario": s, "controller": c, "physics_step_s": h,
                             "position_rms_diff_m": j["difference"]["position_m"],
                             "rms_error_m": m.rms, "peak_error_m": m.peak,
                             "agrees": bool(j["ok"]),
                             "coupling_energy_error_j": energy,
                             "coupling_energy_abs_j": float(sum(abs(v)
                                                                for v in energy.values())),
                             "reference_rms_error_m": reference.metrics().rms,
                             "wall_time_s": row.get("wall_time_s")})
    doc = {"physics_steps_s": list(steps), "communication_step_s": 1e-3,
           "wall_time_s": time.perf_counter() - t0, "orders": orders(runs, steps),
           "runs": runs}
    out.mkdir(parents=True, exist_ok=True)
    (out / "convergence.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "convergence.md").write_text(format_convergence(doc) + "\n")
    plot_convergence(doc, out / "convergence.png")
    return doc


def orders(runs: list[dict], steps) -> dict[str, dict[str, float | None]]:
    """Per run: the fitted orders of the position difference and of the coupling energy."""
    out = {}
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            rows = sorted((r for r in runs if (r["scenario"], r["controller"]) == (s, c)),
                          key=lambda r: -r["physics_step_s"])
            if not rows:
                continue
            hs = [r["physics_step_s"] for r in rows]
            out[f"{s}/{c}"] = {
                "position": order_of(hs, [r["position_rms_diff_m"] for r in rows]),
                "energy": order_of(hs, [r["coupling_energy_abs_j"] for r in rows])}
    return out


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def format_convergence(doc: dict) -> str:
    """The Markdown table: per run the position difference and the coupling energy at each
    physics step, the fitted orders and the verdicts."""
    steps = doc["physics_steps_s"]
    head = (["run"] + [f"h = {h * 1e3:g} ms: position diff [mm], energy [J]" for h in steps]
            + ["order: position, energy", "agrees at"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            rows = {r["physics_step_s"]: r for r in doc["runs"]
                    if (r["scenario"], r["controller"]) == (s, c)}
            if not rows:
                continue
            cells = [f"{rows[h]['position_rms_diff_m'] * 1e3:.3f}, "
                     f"{rows[h]['coupling_energy_abs_j']:.3g}" for h in steps]
            o = doc["orders"][f"{s}/{c}"]
            agree = [f"{h * 1e3:g}" for h in steps if rows[h]["agrees"]]
            lines.append(f"| {s} / {c} | " + " | ".join(cells) +
                         f" | {_fmt(o['position'])}, {_fmt(o['energy'])} | "
                         f"{', '.join(agree) + ' ms' if agree else 'none'} |")
    return "\n".join(lines)


def plot_convergence(doc: dict, path: str | Path) -> Path:
    """Log-log: the position difference and the coupling energy against the physics step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.5))
    for s in SCENARIO_NAMES:
        for c in LAW_NAMES:
            rows = sorted((r for r in doc["runs"] if (r["scenario"], r["controller"]) == (s, c)),
                          key=lambda r: r["physics_step_s"])
            if not rows:
                continue
            hs = [r["physics_step_s"] * 1e3 for r in rows]
            o = doc["orders"][f"{s}/{c}"]
            for ax, key, order in ((axes[0], "position_rms_diff_m", o["position"]),
                                   (axes[1], "coupling_energy_abs_j", o["energy"])):
                scale = 1e3 if key == "position_rms_diff_m" else 1.0
                ax.loglog(hs, [r[key] * scale for r in rows], "o-",
                          label=f"{s}/{c} ({'-' if order is None else f'{order:.1f}'})")
    axes[0].set_ylabel("dipper position RMS difference to the reference [mm]")
    axes[1].set_ylabel("energy the couplings create, summed |E| over the bonds [J]")
    ticks = [h * 1e3 for h in doc["physics_steps_s"]]
    for ax in axes:
        ax.set_xlabel("physics step h [ms]")
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize="x-small", title="run (fitted order)", title_fontsize="x-small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def add_arguments(sp) -> None:
    """The command-line arguments of ``python -m cosim convergence``."""
    from .options import campaigns_options

    sp.add_argument("--out", type=Path, default=Path("convergence"),
                    help="output folder: convergence.json, .md, .png and the campaigns "
                         "(default: %(default)s)")
    campaigns_options(sp)
    sp.add_argument("--steps", default=",".join(f"{h:g}" for h in PHYSICS_STEPS),
                    help="physics steps in s, comma-separated (default: %(default)s)")


def command(args) -> int:
    """``python -m cosim convergence``."""
    import sys

    from cosim.core.build import BuildError
    from cosim.core.engine import ensure_built

    try:
        steps = tuple(float(x) for x in args.steps.split(","))
    except ValueError:
        print(f"error: --steps expects seconds separated by commas, got {args.steps!r}",
              file=sys.stderr)
        return 2
    try:
        doc = study(args.out, steps, jobs=args.jobs, duration=args.duration,
                    options={"ssp": str(ensure_built(None, args.build_dir))},
                    progress=not args.no_progress)
    except (BuildError, CampaignError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, CampaignError) else 1
    print(format_convergence(doc))
    print(f"\n{doc['wall_time_s']:.0f} s; written {(Path(args.out) / 'convergence.json').resolve()}"
          ", convergence.md, convergence.png")
    return 0


__all__ = ["PHYSICS_STEPS", "command", "format_convergence", "order_of", "orders",
           "plot_convergence", "study"]
