"""``python -m cosim analyze``: the design analyses of Chapters 4-6 and Figure 2.6 in one run.

Writes PNG figures and ``analysis.json`` to the output folder:

- linearised model and worst-case operating point (eq. 6.9, Figures 6.1, 6.2), beside the
  thesis values;
- Bode plots and margins of the plant and of the P, PI and PI + high-pass loops (Figures 4.2,
  6.3, 6.5, 6.6), as designed and with the valve's spool dynamics;
- linear against nonlinear step response around the operating point;
- QP plots of the three trajectories from simulated runs (Figures 5.4-5.7);
- the tool-point workspace (Figure 2.6).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from components.analysis.linear import linear_drive, step_comparison, worst_case
from components.analysis.qp import valve_limits
from components.analysis.workspace import tool_workspace
from components.experiments import SCENARIOS
from components.parameters.control import PParams, VffPiHpParams
from components.parameters.hydraulics import BAR, drive_params
from components.parameters.mechanics import ChainParams, PalletParams
from components.parameters.names import CYLINDERS
from cosim.core.results import RunResult
from cosim.runs.campaign import run_campaign

from . import linear as loops
from .qp import plot_qp, qp_path_from_result
from .workspace import plot_workspace

THESIS_OPERATING_POINT = {"x_p": 0.5, "beta": 7.62e8, "p_l": -18e5, "x_v": -1.0,
                          "v_a": 7.5e-3, "v_b": 1.7e-3, "source": "eq. 6.9"}
"""The worst-case operating point printed in the thesis."""
THESIS_K_Q = 14.75 / 8.12e-7
"""``K_Q`` implied by eq. 6.12 (Pa/(s %))."""
DEFAULT_STROKE_RANGE = {"dipper": (0.05, 0.5)}
"""Stroke ranges of the worst-case sweep: the dipper's trajectory bounds (section 6.1); other
drives sweep 5-95 % of their stroke."""


def posture(drive: str, x_p: float | None = None) -> tuple[float, float, float, float]:
    """The scenarios' hold posture (dipper at 0.5 m) with ``drive`` at ``x_p``."""
    x = list(SCENARIOS["acceleration"].initial_strokes(0.5))
    if x_p is not None:
        x[CYLINDERS.index(drive)] = x_p
    return tuple(x)


def stroke_range(drive: str) -> tuple[float, float]:
    """Default sweep range of :func:`components.analysis.linear.worst_case` for ``drive``."""
    if drive in DEFAULT_STROKE_RANGE:
        return DEFAULT_STROKE_RANGE[drive]
    stroke = drive_params(drive).cylinder.stroke
    return 0.05 * stroke, 0.95 * stroke


def linear_analysis(out: Path, drive: str = "dipper", *, stroke_range_m=None,
                    tool_mass: float = 0.0, p_params: PParams | None = None,
                    vff: VffPiHpParams | None = None) -> dict:
    """Worst case, loops, margins and the step comparison of ``drive``; writes the figures."""
    pp = p_params or PParams()
    vp = vff or VffPiHpParams()
    rng = stroke_range_m or stroke_range(drive)
    wc = worst_case(drive, posture(drive), stroke_range=rng, tool_mass=tool_mass)
    lin = wc.model
    figures = loops.plot_worst_case(wc, out)
    figures += loops.plot_loops(lin, out, vff=vp, p_params=pp)
    valve = drive_params(drive).valve.spool
    designed_loops = loops.design_loops(lin, p_params=pp, vff=vp)
    designed = {k: loops.margins(v) for k, v in designed_loops.items()}
    with_valve = {k: loops.margins(v) for k, v in loops.design_loops(lin, valve, pp,
                                                                     vp).items()}
    sc = step_comparison(drive, lin.op.strokes, lin.op.x_v, 0.5 * lin.op.x_v, t_end=0.6)
    figures.append(loops.plot_step(sc, out / "step_linear_vs_nonlinear.png"))
    loaded = {}
    for name, mass in (("chain", ChainParams().density * ChainParams().length),
                       ("pallet", PalletParams().mass)):
        ld = linear_drive(drive, lin.op.strokes, lin.op.x_v, tool_mass=tool_mass + mass)
        loaded[name] = {"tool_mass_kg": tool_mass + mass, "omega_n": ld.omega_n,
                        "zeta": ld.zeta, "K": ld.gain, "m_eq": ld.op.m_eq,
                        "p_l": ld.op.p_l}
    doc = {
        "drive": drive,
        "posture": posture(drive),
        "stroke_range_m": list(rng),
        "sweep": {"strokes_m": wc.strokes.tolist(),
                  "omega_n_negative": wc.omega_n["negative"].tolist(),
                  "omega_n_positive": wc.omega_n["positive"].tolist(),
                  "spool_pct": wc.spool.tolist(), "zeta": wc.zeta.tolist()},
        **wc.summary(),
        "loaded": loaded,
        "controllers": {"p": {"kp": pp.kp},
                        "vff_pi_hp": {"kp": vp.kp, "ki": vp.ki, "khp": vp.khp,
                                      "tau_hp": vp.tau_hp, "khp_in_loop_thesis":
                                      loops.THESIS_KHP, "khp_in_loop_implemented":
                                      vp.khp * lin.k_q}},
        "margins": {k: m.as_dict() for k, m in designed.items()},
        "margins_with_valve": {k: m.as_dict() for k, m in with_valve.items()},
        "retuned": loops.retune(lin, pp, vp),
        "step_comparison": sc.summary(),
        "figures": [p.name for p in figures],
    }
    if drive == "dipper":
        pi_hp_loop = designed_loops["pi_hp"]
        factor = loops.gain_for_margin(pi_hp_loop, loops.THESIS_MARGINS["pi_hp"]["gm_db"])
        doc["thesis"] = {
            "operating_point": THESIS_OPERATING_POINT, "K_Q": THESIS_K_Q,
            "margins": loops.THESIS_MARGINS,
            # Figure 6.6 is ~6 dB below what eq. 6.13's gains give on Figure 6.5's plant:
            # the PI gain factor that reproduces its gain margin, and the margins it then has
            "pi_gain_factor_for_figure_6_6_gm": factor,
            "pi_hp_scaled_margins": (loops.margins(factor * pi_hp_loop).as_dict()
                                     if factor else None),
        }
    return doc


def format_linear(doc: dict) -> str:
    """A short text report of :func:`linear_analysis` (thesis values beside ours)."""
    wc = doc["worst_case"]
    op = wc["operating_point"]
    lines = [f"Worst-case operating point of the {doc['drive']} (section 6.1, eq. 6.9):",
             f"  x_p = {op['x_p']:.3f} m, x_v = {op['x_v']:+.1f} %, "
             f"P_L = {op['p_l'] / BAR:+.1f} bar, P_A = {op['p_a'] / BAR:.1f} bar, "
             f"P_B = {op['p_b'] / BAR:.1f} bar",
             f"  beta_A = {op['beta_a']:.3g} Pa, beta_B = {op['beta_b']:.3g} Pa, "
             f"equivalent {wc['beta_equivalent']:.3g} Pa; V_A = {op['v_a']:.4f}, "
             f"V_B = {op['v_b']:.4f} m^3",
             f"  m_eq = {op['m_eq']:.4g} kg, K_Q = {wc['K_Q']:.4g} Pa/(s %), "
             f"K = {wc['K']:.4g} (m/s)/%, omega_n = {wc['omega_n']:.1f} rad/s, "
             f"zeta = {wc['zeta']:.3f}",
             f"  omega_n over the sweep {doc['omega_n_min']:.1f}-{doc['omega_n_max']:.1f} rad/s",
             ]
    if "thesis" in doc:
        t = doc["thesis"]["operating_point"]
        lines.append(f"  thesis: x_p = {t['x_p']} m, x_v = {t['x_v']} %, P_L = "
                     f"{t['p_l'] / BAR:+.0f} bar, beta = {t['beta']:.3g} Pa, V_A = {t['v_a']}, "
                     f"V_B = {t['v_b']} m^3, K_Q = {doc['thesis']['K_Q']:.4g}")
    lines.append("Loop margins (designed, x_v = u; with the valve spool in brackets):")
    for key, label in (("p", "P"), ("pi", "PI"), ("hp", "plant + HP"),
                       ("pi_hp", "PI + HP"), ("pi_hp_implemented", "PI + HP as implemented")):
        m, mv = doc["margins"][key], doc["margins_with_valve"][key]
        lines.append(f"  {label:24s} {_fmt_margin(m)}   [{_fmt_margin(mv)}]")
    if "thesis" in doc:
        th = doc["thesis"]["margins"]
        lines.append(f"  thesis: P about {th['p']['gm_db']} dB; plant + HP {th['hp']['gm_db']} dB "
                     f"at {th['hp']['w_pc']} rad/s (Figure 6.5); PI + HP {th['pi_hp']['gm_db']} dB "
                     f"at {th['pi_hp']['w_pc']} rad/s, {th['pi_hp']['pm_deg']} deg at "
                     f"{th['pi_hp']['w_gc']} rad/s (Figure 6.6)")
    r = doc["retuned"]
    if "p" in r and "pi_hp" in r:
        q = r["pi_hp"]
        lines.append(
            f"Gains for the section 6.2 targets on this model: P K_P = {r['p']['kp']:.0f} %/m "
            f"({r['targets_db']['p']:g} dB); PI + HP K_P = {q['kp']:.0f}, K_I = {q['ki']:.0f}, "
            f"khp = {q['khp']:.3g} % s/Pa ({r['targets_db']['pi_hp']:g} dB, "
            f"{q['margins']['pm_deg']:.1f} deg)")
    s = doc["step_comparison"]
    lines.append(f"Step {s['dx_v']:+.2f} % around the operating point: linear vs nonlinear "
                 f"velocity RMS difference {100 * s['velocity_error_rms_rel']:.2f} %")
    return "\n".join(lines)


def _fmt_margin(m: dict) -> str:
    gm = "inf" if m["gm_db"] is None else f"{m['gm_db']:6.2f} dB @ {m['w_pc']:5.1f}"
    pm = "inf" if m["pm_deg"] is None else f"{m['pm_deg']:6.1f} deg @ {m['w_gc']:6.3g}"
    return f"{gm}, {pm}{'' if m['stable'] else ' UNSTABLE'}"


# ------------------------------------------------------------------ QP and workspace
QP_CONTROLLER = "vff-pi-hp"
"""The runs whose trajectories are drawn in the QP plots (the thesis' reference controller)."""


def load_runs(results: Path, controller: str = QP_CONTROLLER) -> dict[str, RunResult]:
    """The campaign CSVs ``<scenario>_<controller>.csv`` of every scenario in ``results``.

    Raises :class:`FileNotFoundError` naming the missing files.
    """
    paths = {sc: Path(results) / f"{sc}_{controller}.csv" for sc in SCENARIOS}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"analyze: no campaign results for the QP plots: {', '.join(missing)} "
            f"(run 'python -m cosim campaign --controller {controller} --out {results}')")
    return {sc: RunResult.read_csv(p, sc, controller) for sc, p in paths.items()}


def simulate_runs(out: Path, engine: str = "cosim", jobs: int | None = None,
                  progress: bool = True, options: dict | None = None,
                  duration: float | None = None) -> dict[str, RunResult]:
    """Run the three scenarios with the VFF-PI-HP controller into ``out`` and load them."""
    rows = run_campaign(engine, None, [QP_CONTROLLER], out, jobs=jobs, duration=duration,
                        progress=progress, options=options or {})
    failed = [f"{r['scenario']}: {r['error']}" for r in rows if r.get("error")]
    if failed:
        raise RuntimeError("analyze: QP runs failed: " + "; ".join(failed))
    return load_runs(out)


def qp_analysis(out: Path, runs: dict[str, RunResult]) -> dict:
    """Figure 5.4 (the dipper's limits) and Figures 5.5-5.7 (each trajectory) with a check."""
    env = valve_limits("dipper")
    figures = [plot_qp(env, out_png=out / "qp_limits.png",
                       title="Dipper (4WRTE) valve and pump limits (cf. Figure 5.4)")]
    doc = {"envelope": {
        "p_s": env.p_s, "q_max": env.q_max,
        "q_at_zero_load_pos": float(env.valve_flow(0.0, True)),
        "q_at_zero_load_neg": float(env.valve_flow(0.0, False)),
        "pl_range_pos": list(env.pressure_range(True)),
        "pl_range_neg": list(env.pressure_range(False)),
        "pl_max_power_pos": env.pl_max_power_pos, "pl_max_power_neg": env.pl_max_power_neg,
        "max_power_pos_w": env.max_power_pos, "max_power_neg_w": env.max_power_neg},
        "trajectories": {}}
    for scenario, run in runs.items():
        path = qp_path_from_result(run)
        check = path.check(env)
        steady = ~path.counter_flow
        figures.append(plot_qp(env, path, out_png=out / f"qp_{scenario}.png",
                               title=f"{SCENARIOS[scenario].title} (cf. Figures 5.5-5.7)"))
        doc["trajectories"][scenario] = {
            "controller": run.controller, "samples": check.n_samples,
            "fraction_inside": check.fraction_inside, "worst_excess_m3s": check.worst_excess,
            "fraction_beyond_guideline": check.fraction_beyond_guideline,
            "fraction_counter_flow": check.fraction_counter_flow,
            "q_p_max_m3s": float(path.q_p[steady].max()),
            "q_p_min_m3s": float(path.q_p[steady].min()),
            "pl_ratio_min": float(path.p_l.min()), "pl_ratio_max": float(path.p_l.max()),
        }
    doc["figures"] = [p.name for p in figures]
    return doc


def workspace_analysis(out: Path, runs: dict[str, RunResult] | None = None) -> dict:
    """Figure 2.6: the tool-point workspace with the scenario posture and the tool path."""
    ws = tool_workspace()
    tool_path = None
    if runs:
        run = next(iter(runs.values()))
        tool_path = (run.data["tool"][:run.n, 0], run.data["tool"][:run.n, 1])
    png = plot_workspace(ws, out / "workspace.png", tool_path=tool_path)
    return {"x_min": ws.x_min, "x_max": ws.x_max, "y_min": ws.y_min, "y_max": ws.y_max,
            "reach": ws.reach, "height": ws.height, "depth": ws.depth, "area_m2": ws.area,
            "samples": int(ws.samples.shape[0]), "figures": [png.name]}


def run_analysis(out: Path, drive: str = "dipper", *, results: Path | None = None,
                 simulate: bool = True, engine: str = "cosim", jobs: int | None = None,
                 progress: bool = True, options: dict | None = None,
                 tool_mass: float = 0.0, duration: float | None = None,
                 p_params: PParams | None = None, vff: VffPiHpParams | None = None) -> dict:
    """All analyses into ``out``; returns the document written to ``out/analysis.json``.

    The QP trajectories come from ``results`` (a campaign folder) when given, else from fresh
    VFF-PI-HP runs of the three scenarios (``simulate``, ``duration`` s each, default the
    scenario's length) written to ``out/runs``; with neither, the QP section has the limits
    only.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"linear": linear_analysis(out, drive, tool_mass=tool_mass, p_params=p_params,
                                     vff=vff)}
    runs = None
    if results is not None:
        runs = load_runs(results)
    elif simulate:
        runs = simulate_runs(out / "runs", engine, jobs, progress, options, duration)
    doc["qp"] = qp_analysis(out, runs or {})
    if runs:
        doc["qp"]["source"] = str(results if results is not None else out / "runs")
    doc["workspace"] = workspace_analysis(out, runs)
    write_json(out / "analysis.json", doc)
    return doc


def format_report(doc: dict) -> str:
    """Text summary of :func:`run_analysis` for the terminal."""
    lines = [format_linear(doc["linear"])]
    qp = doc["qp"]
    env = qp["envelope"]
    lines.append(f"QP limits of the dipper (section 5.3): valve flow at P_L = 0 "
                 f"{env['q_at_zero_load_pos']:.3g} / {env['q_at_zero_load_neg']:.3g} m^3/s, "
                 f"pump {env['q_max']:.3g} m^3/s; max power {env['max_power_pos_w'] / 1e3:.1f} kW "
                 f"at P_L/P_s = {env['pl_max_power_pos']:.2f}, "
                 f"{env['max_power_neg_w'] / 1e3:.1f} kW at {env['pl_max_power_neg']:.2f}")
    for sc, t in qp["trajectories"].items():
        lines.append(f"  {sc:12s} inside {100 * t['fraction_inside']:.1f} % of the samples, "
                     f"P_L/P_s {t['pl_ratio_min']:+.2f}..{t['pl_ratio_max']:+.2f}, Q_p "
                     f"{t['q_p_min_m3s']:.3g}..{t['q_p_max_m3s']:.3g} m^3/s, beyond 2/3 "
                     f"{100 * t['fraction_beyond_guideline']:.1f} %")
    w = doc["workspace"]
    lines.append(f"Workspace (Figure 2.6): x {w['x_min']:.2f}..{w['x_max']:.2f} m, "
                 f"y {w['y_min']:.2f}..{w['y_max']:.2f} m, reach {w['reach']:.2f} m, "
                 f"area {w['area_m2']:.1f} m^2")
    return "\n".join(lines)


def write_json(path: Path, doc: dict) -> Path:
    """Write ``doc`` as JSON; non-finite floats become null (strict JSON)."""
    def clean(o):
        if isinstance(o, float):
            return o if math.isfinite(o) else None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return o

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(doc), indent=2, allow_nan=False))
    return path

