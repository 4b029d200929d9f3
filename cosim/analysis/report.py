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
from components.parameters.control import PParams, VffPiHpParams
from components.parameters.hydraulics import BAR, DRIVE_NAMES, drive_params
from components.parameters.mechanics import ChainParams, PalletParams

from ..scenarios import SCENARIOS
from . import linear as loops

THESIS_OPERATING_POINT = {"x_p": 0.5, "beta": 7.62e8, "p_l": -18e5, "x_v": -1.0,
                          "v_a": 7.5e-3, "v_b": 1.7e-3, "source": "eq. 6.9"}
"""The worst-case operating point printed in the thesis."""
THESIS_K_Q = 14.75 / 8.12e-7
"""``K_Q`` implied by eq. 6.12 (Pa/(s %))."""
DEFAULT_STROKE_RANGE = {"dipper": (0.05, 0.5)}
"""Stroke ranges of the worst-case sweep: the dipper's trajectory bounds (section 6.1); other
drives sweep 5-95 % of their stroke."""


def posture(drive: str, x_p: float | None = None) -> tuple[float, float, float, float]:
    """The scenarios' hold posture (boom, extender, bucket) with ``drive`` at ``x_p``."""
    boom, extender, bucket = SCENARIOS["acceleration"].hold
    x = [boom, 0.5, extender, bucket]
    if x_p is not None:
        x[DRIVE_NAMES.index(drive)] = x_p
    return tuple(x)


def stroke_range(drive: str) -> tuple[float, float]:
    """Default sweep range of :func:`components.analysis.linear.worst_case` for ``drive``."""
    if drive in DEFAULT_STROKE_RANGE:
        return DEFAULT_STROKE_RANGE[drive]
    stroke = drive_params(drive).cylinder.stroke
    return 0.05 * stroke, 0.95 * stroke


def _gain_to_reach(m: loops.Margins, gm_db: float) -> float | None:
    """Loop-gain factor that moves the gain margin ``m.gm_db`` to ``gm_db``."""
    return None if m.gm_db is None else 10.0 ** ((m.gm_db - gm_db) / 20.0)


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
    designed = {k: loops.margins(v) for k, v in loops.design_loops(lin, p_params=pp,
                                                                   vff=vp).items()}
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
    pi_hp = designed["pi_hp"]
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
        "step_comparison": sc.summary(),
        "figures": [p.name for p in figures],
    }
    if drive == "dipper":
        factor = _gain_to_reach(pi_hp, loops.THESIS_MARGINS["pi_hp"]["gm_db"])
        pi_hp_loop = loops.design_loops(lin, p_params=pp, vff=vp)["pi_hp"]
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
    s = doc["step_comparison"]
    lines.append(f"Step {s['dx_v']:+.2f} % around the operating point: linear vs nonlinear "
                 f"velocity RMS difference {100 * s['velocity_error_rms_rel']:.2f} %")
    return "\n".join(lines)


def _fmt_margin(m: dict) -> str:
    gm = "inf" if m["gm_db"] is None else f"{m['gm_db']:6.2f} dB @ {m['w_pc']:5.1f}"
    pm = "inf" if m["pm_deg"] is None else f"{m['pm_deg']:6.1f} deg @ {m['w_gc']:6.3g}"
    return f"{gm}, {pm}{'' if m['stable'] else ' UNSTABLE'}"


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
