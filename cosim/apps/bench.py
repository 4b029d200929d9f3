"""``python -m cosim bench``: real-time factors, measured against the call floor, in one process.

Runs one scenario (default: 20 s of progressive load with VFF-PI-HP) in this process,
alternating, ``repeats`` times each:

- **cosim**: the system of FMUs through our master, the drives and the arm on their compiled
  kernels (:mod:`components.native`);
- **python**: the same FMUs with the Python kernels (``BACKHOE_NATIVE=0`` while they are
  initialised): the same numbers, the speed before the compiled kernels;
- **floor**: the same system of FMUs with the same variables, connections, initialisation and
  transfers, whose ``doStep`` does no model work (:func:`cosim.core.build.build_floor`): what the
  FMI calls into nine pythonfmu slaves and the master cost by themselves;
- **stock**: nine FMUs built by pythonfmu's own builder and binary with the model's variables
  and an empty ``do_step`` (:func:`cosim.core.build.build_stock_floor`): the floor of the same
  system on pythonfmu's FMI layer (``stock_floor_rtf``);
- **cosim_unpacking** and **stock_unpacking**: the co-simulation and the stock floor with
  ``cache=False``, unpacking the system and its FMUs again for every run (the others unpack
  them once per process, :func:`cosim.core.engine.prepared_system`, as every run of a study
  worker does);
- **loop** and **stock_loop**: the co-simulation and the stock floor through the master's
  Python loop (``BACKHOE_NATIVE_MASTER=0``: one ctypes call per FMI function, as before the
  compiled loop of :mod:`cosim.core.native_loop`);
- **baseline** (``--baseline DIR``): the system file of another build, e.g. of an older
  version of this project, for before/after figures measured in one run;

and once each, when available:

- **libcosim**: DNV's libcosim running the same SSD variant of the system file (a peer master;
  its worker threads share one Python interpreter with the FMUs);
- **reference**: the monolithic reference simulation (SUNDIALS' CVODE over the compiled
  right-hand side, :mod:`cosim.reference`; with ``reference_scipy`` also scipy's Radau, over the
  compiled kernels and over the Python ones).

Reports the best real-time factor (wall time / simulated time) of each, ``cosim_rtf /
floor_rtf``, ``cosim_rtf / stock_floor_rtf`` and the same ratio run by run (the co-simulation
and the stock floor run back to back in each repeat: on a shared machine whose speed drifts,
the best of each can come from different minutes), the same ratio unpacking every run, the
start of each system's best run (before its first step), the microseconds per 1 ms step spent
in each instance by each system, whether the compiled and the Python kernels gave identical
results, and the agreement of the co-simulation with the reference. Writes ``DIR/bench.json``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np


@contextmanager
def _environment(values: dict[str, str]):
    """The environment variables ``values`` set for the duration."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _resolve_ssp(path: Path) -> Path:
    path = Path(path)
    if path.is_dir():
        from cosim.core.build import SSP_NAME

        path = path / SSP_NAME
    if not path.is_file():
        raise FileNotFoundError(f"bench baseline: no system file {path}")
    return path


def run_bench(out: Path, scenario: str = "progressive", controller: str = "vff-pi-hp",
              duration: float | None = None, build_dir: str | Path | None = None,
              repeats: int = 2, libcosim: bool = True, reference: bool = True,
              baseline: str | Path | None = None, reference_scipy: bool = False) -> dict:
    """Measure (see the module docstring); the figures, also written to ``bench.json``."""
    from components import native
    from components.experiments import get_scenario
    from cosim.core import native_loop
    from cosim.core.build import build_all, build_floor, build_stock_floor
    from cosim.core.engine import run_cosim
    from cosim.core.system import variant_name
    from cosim.reference import ReferenceSimulation

    duration = get_scenario(scenario).duration if duration is None else float(duration)
    model = build_all(build_dir, quiet=True)
    floor = build_floor(model.ssp.parent)
    stock = build_stock_floor(model)
    python_kernels, python_loop = {"BACKHOE_NATIVE": "0"}, {"BACKHOE_NATIVE_MASTER": "0"}
    # the co-simulation and the stock floor back to back in every repeat, so that their ratio
    # is also taken run by run, over the same few seconds of a shared machine
    # (system file, environment, cache): None is the process's cache of prepared systems,
    # False unpacks the system and its FMUs again for every run
    systems = {"cosim": (model.ssp, {}, None), "stock": (stock.ssp, {}, None),
               "cosim_unpacking": (model.ssp, {}, False),
               "stock_unpacking": (stock.ssp, {}, False),
               "python": (model.ssp, python_kernels, None),
               "loop": (model.ssp, python_loop, None),
               "floor": (floor.ssp, {}, None), "stock_loop": (stock.ssp, python_loop, None)}
    if baseline is not None:
        systems["baseline"] = (_resolve_ssp(baseline), {}, None)
    runs: dict[str, list] = {k: [] for k in systems}
    for _ in range(repeats):
        for name, (ssp, env, cache) in systems.items():
            with _environment(env):
                r = run_cosim(scenario, controller, duration=duration, ssp=ssp, cache=cache)
            if r.error:
                raise RuntimeError(f"bench {name} run failed: {r.error}")
            runs[name].append(r)
    best = {k: min(v, key=lambda r: r.wall_time) for k, v in runs.items()}
    steps = int(round(duration * 1000))
    rtf = {k: best[k].wall_time / duration for k in systems}
    a, b = best["cosim"].data, best["python"].data
    doc = {
        "scenario": scenario, "controller": controller, "sim_time_s": duration,
        "repeats": repeats, "kernels": native.status(),
        "cosim_rtf": rtf["cosim"], "python_rtf": rtf["python"], "floor_rtf": rtf["floor"],
        "stock_floor_rtf": rtf["stock"], "python_loop_rtf": rtf["loop"],
        "stock_floor_python_loop_rtf": rtf["stock_loop"], "master_loop": native_loop.status(),
        **({"baseline_rtf": rtf["baseline"], "baseline_ssp": str(systems["baseline"][0])}
           if baseline is not None else {}),
        "rtf_all": {k: [r.wall_time / duration for r in v] for k, v in runs.items()},
        "fmu_call_share": best["cosim"].info["fmu_call_time_s"] / best["cosim"].wall_time,
        "compiled_equals_python": all(np.array_equal(a[k], b[k], equal_nan=True) for k in a),
        "loops_equal": all(np.array_equal(a[k], best["loop"].data[k], equal_nan=True)
                           for k in a),
        "us_per_step": {
            inst: {k: best[k].info["fmu_call_time_by_instance_s"].get(inst, math.nan) * 1e6
                   / steps for k in systems}
            for inst in best["cosim"].info["fmu_call_time_by_instance_s"]},
        "machine": platform.platform(), "python": platform.python_version(),
    }
    doc["ratio_to_floor"] = doc["cosim_rtf"] / doc["floor_rtf"]
    doc["ratio_to_stock_floor"] = doc["cosim_rtf"] / doc["stock_floor_rtf"]
    doc["ratio_to_stock_floor_by_repeat"] = [
        c.wall_time / s.wall_time for c, s in zip(runs["cosim"], runs["stock"], strict=True)]
    doc["ratio_to_stock_floor_median"] = statistics.median(doc["ratio_to_stock_floor_by_repeat"])
    doc["python_ratio_to_floor"] = doc["python_rtf"] / doc["floor_rtf"]
    doc["start_s"] = {k: best[k].info["start_time_s"] for k in systems}
    doc["unpacking_rtf"] = {k: rtf[f"{k}_unpacking"] for k in ("cosim", "stock")}
    doc["ratio_to_stock_floor_unpacking"] = (doc["unpacking_rtf"]["cosim"]
                                             / doc["unpacking_rtf"]["stock"])
    if libcosim:
        doc["libcosim_rtf"] = _libcosim_rtf(model.folder, variant_name(scenario, controller),
                                            duration)
    if reference:
        sim = ReferenceSimulation(scenario, controller, duration=duration)
        ref = sim.run()
        if ref.error:
            raise RuntimeError(f"bench reference run failed: {ref.error}")
        co = best["cosim"]
        n = min(co.n, ref.n)
        diff = co.x_dipper[:n] - ref.x_dipper[:n]
        doc.update(reference_rtf=ref.wall_time / duration,
                   position_rms_difference_m=math.sqrt(float(np.mean(diff ** 2))),
                   rms_error_cosim_m=co.metrics().rms, rms_error_reference_m=ref.metrics().rms)
        doc["reference_integrator"] = sim.integrator
        if reference_scipy:
            for key, native_kernels in (("reference_scipy_rtf", True),
                                        ("reference_scipy_python_rtf", False)):
                slow = ReferenceSimulation(scenario, controller, duration=duration,
                                           native=native_kernels, integrator="scipy").run()
                if slow.error:
                    raise RuntimeError(f"bench reference run ({key}) failed: {slow.error}")
                doc[key] = slow.wall_time / duration
                m = min(slow.n, ref.n)
                d = slow.x_dipper[:m] - ref.x_dipper[:m]
                doc[key.replace("_rtf", "_position_rms_difference_m")] = math.sqrt(
                    float(np.mean(d ** 2)))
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
        f"simulated, best of {doc['repeats']} alternating runs; {doc['kernels']}",
        f"co-simulation real-time factor  {doc['cosim_rtf']:.3f}  "
        f"({100 * doc['fmu_call_share']:.0f} % in FMU calls; compiled kernels)",
        f"  with the Python kernels       {doc['python_rtf']:.3f}  (results "
        f"{'identical' if doc['compiled_equals_python'] else 'DIFFERENT'})",
        f"call floor real-time factor     {doc['floor_rtf']:.3f}  "
        f"(the same FMUs and master, no model work)",
        f"cosim / floor                   {doc['ratio_to_floor']:.2f}  "
        f"(Python kernels {doc['python_ratio_to_floor']:.2f})",
        f"stock pythonfmu floor RTF       {doc['stock_floor_rtf']:.3f}  (nine pythonfmu FMUs, "
        f"the same variables, an empty do_step)",
        f"cosim / stock floor             {doc['ratio_to_stock_floor']:.2f}  (run by run, back "
        f"to back: {' '.join(f'{r:.2f}' for r in doc['ratio_to_stock_floor_by_repeat'])}; "
        f"median {doc['ratio_to_stock_floor_median']:.2f})",
        f"start of a run                  {doc['start_s']['cosim'] * 1e3:.0f} ms, stock floor "
        f"{doc['start_s']['stock'] * 1e3:.0f} ms (read, checked and unpacked once per process; "
        f"then instantiated and initialised)",
        f"unpacking every run             cosim {doc['unpacking_rtf']['cosim']:.3f}, stock floor "
        f"{doc['unpacking_rtf']['stock']:.3f}: ratio "
        f"{doc['ratio_to_stock_floor_unpacking']:.2f}, start "
        f"{doc['start_s']['cosim_unpacking'] * 1e3:.0f} and "
        f"{doc['start_s']['stock_unpacking'] * 1e3:.0f} ms (cache=False)",
        f"the master's Python loop        {doc['python_loop_rtf']:.3f}  (the co-simulation; "
        f"results {'identical' if doc['loops_equal'] else 'DIFFERENT'}), stock floor "
        f"{doc['stock_floor_python_loop_rtf']:.3f}; {doc['master_loop']}",
    ]
    if "baseline_rtf" in doc:
        lines.append(f"baseline real-time factor       {doc['baseline_rtf']:.3f}  "
                     f"({doc['baseline_ssp']})")
    if doc.get("libcosim_rtf") is not None:
        lines.append(f"libcosim real-time factor       {doc['libcosim_rtf']:.3f}  "
                     "(the same SSD variant)")
    if "reference_rtf" in doc:
        lines.append(f"reference real-time factor      {doc['reference_rtf']:.3f}  "
                     f"(integrator {doc['reference_integrator']})")
        for key, what in (("reference_scipy", "scipy's Radau, compiled kernels"),
                          ("reference_scipy_python", "scipy's Radau, Python kernels")):
            if f"{key}_rtf" in doc:
                lines.append(f"  {what:<30}{doc[f'{key}_rtf']:.3f}  (dipper position "
                             f"{doc[f'{key}_position_rms_difference_m'] * 1e3:.2g} mm RMS "
                             "from the CVODE reference)")
        lines.append(f"dipper position RMS difference  "
                     f"{doc['position_rms_difference_m'] * 1e3:.4f} mm; RMS tracking error "
                     f"{doc['rms_error_cosim_m']:.4g} m (cosim) vs "
                     f"{doc['rms_error_reference_m']:.4g} m (reference)")
    names = [k for k in ("baseline", "python", "loop", "cosim", "floor", "stock", "stock_loop")
             if k in next(iter(doc["us_per_step"].values()))]
    head = {"baseline": "baseline", "python": "python", "loop": "py loop", "cosim": "compiled",
            "floor": "floor", "stock": "stock", "stock_loop": "stock py"}
    lines.append("\nus per 1 ms step in each instance's FMU calls")
    lines.append(f"{'instance':<10}" + "".join(f"{head[k]:>10}" for k in names)
                 + f"{'model':>8}")
    for inst, v in doc["us_per_step"].items():
        lines.append(f"{inst:<10}" + "".join(f"{v[k]:>10.1f}" for k in names)
                     + f"{v['cosim'] - v['floor']:>8.1f}")
    total = {k: sum(v[k] for v in doc["us_per_step"].values()) for k in names}
    lines.append(f"{'total':<10}" + "".join(f"{total[k]:>10.1f}" for k in names)
                 + f"{total['cosim'] - total['floor']:>8.1f}")
    return "\n".join(lines)


# ---------------------------------------------------------------------- the command
def add_arguments(sp) -> None:
    """``python -m cosim bench``: real-time factors of the co-simulation, its call floor,
    libcosim and the reference."""
    from .options import build_dir_option

    sp.add_argument("--out", type=Path, default=Path("results"), help="folder for bench.json")
    sp.add_argument("--duration", type=float, default=None,
                    help="simulated time in s (default: the 20 s scenario)")
    build_dir_option(sp)
    sp.add_argument("--repeats", type=int, default=2,
                    help="alternating runs of the co-simulation and the floor (best counts)")
    sp.add_argument("--no-libcosim", action="store_true", help="skip the libcosim run")
    sp.add_argument("--no-reference", action="store_true", help="skip the reference run")
    sp.add_argument("--reference-scipy", action="store_true",
                    help="also run the reference with scipy's Radau, over the compiled and "
                         "over the Python kernels (slow)")
    sp.add_argument("--baseline", type=Path, default=None, metavar="DIR_OR_SSP",
                    help="also alternate the system file of another build (before/after)")


def command(args) -> int:
    """``python -m cosim bench``: the figures printed and written to ``bench.json``."""
    doc = run_bench(args.out, duration=args.duration, build_dir=args.build_dir,
                    repeats=max(1, args.repeats), libcosim=not args.no_libcosim,
                    reference=not args.no_reference, baseline=args.baseline,
                    reference_scipy=args.reference_scipy)
    print(format_bench(doc))
    print(f"\nwritten {(args.out / 'bench.json').resolve()}")
    return 0
