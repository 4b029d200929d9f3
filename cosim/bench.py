"""``python -m cosim bench``: real-time factors, measured against the call floor, in one process.

Runs one scenario (default: 20 s of progressive load with VFF-PI-HP) in this process,
alternating, ``repeats`` times each:

- **cosim**: the system of FMUs through our master;
- **floor**: the same system of FMUs with the same variables, connections, initialisation and
  transfers, whose ``doStep`` does no model work (:func:`cosim.build.build_floor`): what the
  FMI calls into nine pythonfmu slaves and the master cost by themselves;

and once each, when available:

- **libcosim**: DNV's libcosim running the same SSD variant of the system file (a peer master;
  its worker threads share one Python interpreter with the FMUs);
- **reference**: the monolithic reference simulation.

Reports the best real-time factor (wall time / simulated time) of each, ``cosim_rtf /
floor_rtf``, the microseconds per 1 ms step spent in each instance (model and floor), and the
agreement of the co-simulation with the reference. Writes ``DIR/bench.json``.
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from .engine import run_cosim
from .reference import ReferenceSimulation
from .system import variant_name


def run_bench(out: Path, scenario: str = "progressive", controller: str = "vff-pi-hp",
              duration: float | None = None, build_dir: str | Path | None = None,
              repeats: int = 2, libcosim: bool = True, reference: bool = True) -> dict:
    from .build import build_all, build_floor
    from .scenarios import get_scenario

    duration = get_scenario(scenario).duration if duration is None else float(duration)
    model = build_all(build_dir, quiet=True)
    floor = build_floor(model.ssp.parent)
    runs = {"cosim": [], "floor": []}
    for _ in range(repeats):
        for name, built in (("cosim", model), ("floor", floor)):
            r = run_cosim(scenario, controller, duration=duration, ssp=built.ssp)
            if r.error:
                raise RuntimeError(f"bench {name} run failed: {r.error}")
            runs[name].append(r)
    best = {k: min(v, key=lambda r: r.wall_time) for k, v in runs.items()}
    steps = int(round(duration * 1000))
    doc = {
        "scenario": scenario, "controller": controller, "sim_time_s": duration,
        "repeats": repeats,
        "cosim_rtf": best["cosim"].wall_time / duration,
        "floor_rtf": best["floor"].wall_time / duration,
        "cosim_rtf_all": [r.wall_time / duration for r in runs["cosim"]],
        "floor_rtf_all": [r.wall_time / duration for r in runs["floor"]],
        "fmu_call_share": best["cosim"].info["fmu_call_time_s"] / best["cosim"].wall_time,
        "us_per_step": {
            inst: {"cosim": t * 1e6 / steps,
                   "floor": best["floor"].info["fmu_call_time_by_instance_s"][inst] * 1e6
                   / steps}
            for inst, t in best["cosim"].info["fmu_call_time_by_instance_s"].items()},
        "machine": platform.platform(), "python": platform.python_version(),
    }
    doc["ratio_to_floor"] = doc["cosim_rtf"] / doc["floor_rtf"]
    if libcosim:
        doc["libcosim_rtf"] = _libcosim_rtf(model.folder, variant_name(scenario, controller),
                                            duration)
    if reference:
        ref = ReferenceSimulation(scenario, controller, duration=duration).run()
        if ref.error:
            raise RuntimeError(f"bench reference run failed: {ref.error}")
        co = best["cosim"]
        n = min(co.n, ref.n)
        diff = co.x_dipper[:n] - ref.x_dipper[:n]
        doc.update(reference_rtf=ref.wall_time / duration,
                   position_rms_difference_m=math.sqrt(float(np.mean(diff ** 2))),
                   rms_error_cosim_m=co.metrics().rms, rms_error_reference_m=ref.metrics().rms)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc


def _libcosim_rtf(folder: Path, variant: str, duration: float) -> float | None:
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    except ImportError:
        return None
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(ssp_path=str(folder / f"{variant}.ssd"),
                                      step_size=1_000_000)
    t0 = time.perf_counter()
    if not ex.simulate_until(target_time=int(round(duration * 1e9))):
        return None
    return (time.perf_counter() - t0) / duration


def format_bench(doc: dict) -> str:
    lines = [
        f"scenario {doc['scenario']} / {doc['controller']}, {doc['sim_time_s']:.1f} s "
        f"simulated, best of {doc['repeats']} alternating runs",
        f"co-simulation real-time factor  {doc['cosim_rtf']:.3f}  "
        f"({100 * doc['fmu_call_share']:.0f} % in FMU calls)",
        f"call floor real-time factor     {doc['floor_rtf']:.3f}  "
        f"(the same FMUs and master, no model work)",
        f"cosim / floor                   {doc['ratio_to_floor']:.2f}",
    ]
    if doc.get("libcosim_rtf") is not None:
        lines.append(f"libcosim real-time factor       {doc['libcosim_rtf']:.3f}  "
                     "(the same SSD variant)")
    if "reference_rtf" in doc:
        lines += [f"reference real-time factor      {doc['reference_rtf']:.3f}",
                  f"dipper position RMS difference  "
                  f"{doc['position_rms_difference_m'] * 1e3:.4f} mm; RMS tracking error "
                  f"{doc['rms_error_cosim_m']:.4g} m (cosim) vs "
                  f"{doc['rms_error_reference_m']:.4g} m (reference)"]
    lines.append(f"\n{'instance':<10}{'us/step':>10}{'floor':>8}{'model':>8}")
    for inst, v in doc["us_per_step"].items():
        lines.append(f"{inst:<10}{v['cosim']:>10.1f}{v['floor']:>8.1f}"
                     f"{v['cosim'] - v['floor']:>8.1f}")
    return "\n".join(lines)
