"""``python -m cosim bench``: real-time factors of the co-simulation and of the reference.

Runs the 20 s progressive-load scenario with VFF-PI-HP once through the FMUs and once on the
monolithic reference, in this process one after the other, and reports the real-time factor
(wall time / simulated time) of each, the share of the co-simulation's wall time spent inside
FMU calls (the rest is the master: transfers, recording, Python overhead), and the agreement of
the two runs. Writes ``DIR/bench.json``.
"""

from __future__ import annotations

import json
import math
import platform
from pathlib import Path

import numpy as np

from .engine import ensure_built, run_cosim
from .reference import ReferenceSimulation


def run_bench(out: Path, scenario: str = "progressive", controller: str = "vff-pi-hp",
              duration: float | None = None, ssp: str | None = None) -> dict:
    ssp_path = ensure_built(Path(ssp) if ssp else None)
    co = run_cosim(scenario, controller, duration=duration, ssp=ssp_path)
    ref = ReferenceSimulation(scenario, controller, duration=duration).run()
    if co.error or ref.error:
        raise RuntimeError(f"bench run failed: {co.error or ref.error}")
    n = min(co.n, ref.n)
    diff = co.x_dipper[:n] - ref.x_dipper[:n]
    doc = {
        "scenario": scenario, "controller": controller, "sim_time_s": co.sim_time,
        "cosim_wall_s": co.wall_time, "reference_wall_s": ref.wall_time,
        "cosim_rtf": co.wall_time / co.sim_time, "reference_rtf": ref.wall_time / ref.sim_time,
        "fmu_call_share": co.info["fmu_call_time_s"] / co.wall_time,
        "position_rms_difference_m": math.sqrt(float(np.mean(diff ** 2))),
        "rms_error_cosim_m": co.metrics().rms, "rms_error_reference_m": ref.metrics().rms,
        "machine": platform.platform(), "python": platform.python_version(),
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc


def format_bench(doc: dict) -> str:
    return "\n".join([
        f"scenario {doc['scenario']} / {doc['controller']}, {doc['sim_time_s']:.1f} s simulated",
        f"co-simulation real-time factor  {doc['cosim_rtf']:.3f}  "
        f"(wall {doc['cosim_wall_s']:.1f} s; {100 * doc['fmu_call_share']:.0f} % in FMU calls, "
        f"{100 * (1 - doc['fmu_call_share']):.0f} % master)",
        f"reference real-time factor      {doc['reference_rtf']:.3f}  "
        f"(wall {doc['reference_wall_s']:.1f} s)",
        f"dipper position RMS difference  {doc['position_rms_difference_m'] * 1e3:.4f} mm; "
        f"RMS tracking error {doc['rms_error_cosim_m']:.4g} m (cosim) vs "
        f"{doc['rms_error_reference_m']:.4g} m (reference)",
    ])
