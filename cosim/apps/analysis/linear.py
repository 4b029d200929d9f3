"""Loops of the linear controller design (section 6.2) and their Bode plots (Figures 4.2-6.6).

The plant is the linear model of :mod:`components.analysis.linear` at the worst-case operating
point. The loops, built with python-control:

- plant ``G = x_p/x_v`` of eq. 4.25 (Figure 6.3) and the P controller ``K_P G`` (section 6.2,
  ``K_P = 600 %/m``, about 10 dB gain margin);
- the high-pass pressure feedback of Figure 6.4: ``K_hp s/(tau_hp s + 1) P_L`` subtracted at the
  flow summation, i.e. ``P_L = (K_Q x_v - K_Qx x_p' - K_hp s/(tau s+1) P_L) / (s - K_QP)``
  (eq. 6.10), closed around the mechanics (eq. 6.11; the printed equations lost the ``s`` of
  the filter and the integrator ``1/s``, which Figure 6.4 shows). ``K_hp`` here is the
  dimensionless in-loop gain; the controller implements ``K_hp/K_Q`` in % s/Pa (eq. 6.12);
- PI ``C = (K_P s + K_I)/s`` (eq. 6.13) on the plant and on the plant with pressure feedback
  (Figure 6.6).

Margins are ``control.stability_margins`` of the open loops (unity negative feedback). Each
loop is evaluated as designed (valve dynamics neglected, ``x_v = u`` as in the thesis) and with
the valve's spool transfer function of Appendix B in series, which the thesis leaves out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import control
import matplotlib
import numpy as np

from components.analysis.linear import LinearDrive, StepComparison, WorstCase
from components.parameters.control import PParams, VffPiHpParams
from components.parameters.hydraulics import SpoolParams
from cosim.core.plots import save_figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

THESIS_MARGINS = {
    "p": {"gm_db": 10.0, "source": "section 6.2 (K_P = 600 gives about 10 dB)"},
    "hp": {"gm_db": 83.2, "w_pc": 50.1, "pm_deg": 90.0, "w_gc": 0.00402,
           "source": "Figure 6.5"},
    "pi_hp": {"gm_db": 6.88, "w_pc": 48.4, "pm_deg": 55.4, "w_gc": 21.7,
              "source": "Figure 6.6"},
}
"""Margins printed in the thesis for the designed loops."""
THESIS_KHP = 14.75
"""In-loop high-pass gain chosen in section 6.2 (eq. 6.12)."""
KHP_SWEEP = (5.0, 15.0, 25.0)
"""In-loop high-pass gains of Figure 6.5."""
DESIGN_TARGETS = {"p": 10.0, "pi_hp": 6.0}
"""Gain-margin targets of section 6.2 (dB): about 10 dB for P, at least 6 dB for PI + HP."""

_S = control.tf("s")


@dataclass(frozen=True)
class Margins:
    """Stability margins of an open loop.

    ``gm_db`` gain margin (dB) at the phase crossover ``w_pc`` (rad/s), ``pm_deg`` phase margin
    (deg) at the gain crossover ``w_gc`` (rad/s); None where there is no crossover. ``stable``
    says whether the unity-feedback closed loop is stable (all poles in the left half plane).
    """

    gm_db: float | None
    w_pc: float | None
    pm_deg: float | None
    w_gc: float | None
    stable: bool

    def as_dict(self) -> dict:
        """Plain data (for JSON)."""
        return dict(self.__dict__)


def margins(loop: control.TransferFunction) -> Margins:
    """Gain and phase margins of ``loop`` and the closed-loop stability."""
    gm, pm, _, w_pc, w_gc, _ = control.stability_margins(loop)

    def finite(v):
        return float(v) if v is not None and np.isfinite(v) else None

    gm_db = 20.0 * math.log10(gm) if gm is not None and np.isfinite(gm) and gm > 0 else None
    closed = control.feedback(loop, 1)
    stable = bool(np.all(np.real(closed.poles()) < 0.0))
    return Margins(gm_db, finite(w_pc), finite(pm), finite(w_gc), stable)


def gain_for_margin(loop: control.TransferFunction, gm_db: float) -> float | None:
    """Scalar factor ``k`` for which ``k * loop`` has the gain margin ``gm_db`` (dB).

    A scalar gain does not move the phase crossover, so ``k = 10^((GM - gm_db)/20)``; None when
    the loop has no phase crossover.
    """
    m = margins(loop)
    return None if m.gm_db is None else 10.0 ** ((m.gm_db - gm_db) / 20.0)


def retune(lin: LinearDrive, p_params: PParams | None = None,
           vff: VffPiHpParams | None = None, targets: dict | None = None) -> dict:
    """Gains that meet the section 6.2 gain-margin targets on the model ``lin``.

    - P: ``K_P`` for ``targets["p"]`` dB (thesis: about 10 dB);
    - PI + HP: the in-loop high-pass gain of the thesis (14.75) implemented as
      ``K_hp/K_Q`` of *this* model (eq. 6.12), and ``K_P``, ``K_I`` scaled together (their
      ratio kept) for ``targets["pi_hp"]`` dB (thesis: at least 6 dB).

    Returns plain data with the gains and the margins they give, so the phase margin can be
    checked against the 30-60 deg of section 6.2. This is how the design transfers to another
    valve, cylinder, load or operating point.
    """
    pp = p_params or PParams()
    vp = vff or VffPiHpParams()
    t = {**DESIGN_TARGETS, **(targets or {})}
    loops = design_loops(lin, p_params=pp, vff=vp)
    out = {"targets_db": t}
    k = gain_for_margin(loops["p"], t["p"])
    if k is not None:
        out["p"] = {"kp": k * pp.kp, "margins": margins(k * loops["p"]).as_dict()}
    k = gain_for_margin(loops["pi_hp"], t["pi_hp"])
    if k is not None:
        out["pi_hp"] = {"kp": k * vp.kp, "ki": k * vp.ki, "khp": THESIS_KHP / lin.k_q,
                        "tau_hp": vp.tau_hp,
                        "margins": margins(k * loops["pi_hp"]).as_dict()}
    return out


def plant(lin: LinearDrive, gravity: bool = True) -> control.TransferFunction:
    """``x_p/x_v`` of eq. 4.25 (m/%)."""
    return control.tf(*lin.position_tf(gravity))


def plant_with_pressure_feedback(lin: LinearDrive, khp: float, tau: float,
                                 gravity: bool = False) -> control.TransferFunction:
    """``x_p/x_v`` with the high-pass load-pressure feedback (Figure 6.4, eqs. 6.10/6.11).

    ``khp`` is the in-loop gain (-), ``tau`` the filter time constant (s); ``gravity`` keeps
    the gravity stiffness in the mechanics.
    """
    op = lin.op
    kg = op.k_g if gravity else 0.0
    hyd = control.feedback(1 / (_S - lin.k_qp), khp * _S / (tau * _S + 1))     # eq. 6.10
    mech = lin.area_a / (op.m_eq * _S**2 + op.b * _S + kg)                     # P_L -> x_p
    return control.minreal(lin.k_q * control.feedback(hyd * mech, lin.k_qx * _S), verbose=False)


def pi(kp: float, ki: float) -> control.TransferFunction:
    """PI controller of eq. 6.13 (%/m)."""
    return (kp * _S + ki) / _S


def spool(params: SpoolParams) -> control.TransferFunction:
    """Spool transfer function of Appendix B (eqs. B.6, B.8, B.13) with a Pade delay."""
    w = 2.0 * math.pi * params.f2
    g = w**2 / (_S**2 + 2.0 * params.zeta * w * _S + w**2)
    if params.f1 > 0.0:
        g = g / (_S / (2.0 * math.pi * params.f1) + 1)
    if params.delay > 0.0:
        g = g * control.tf(*control.pade(params.delay, 3))
    return g


def design_loops(lin: LinearDrive, valve: SpoolParams | None = None,
                 p_params: PParams | None = None, vff: VffPiHpParams | None = None,
                 gravity: bool = False) -> dict[str, control.TransferFunction]:
    """The open loops of section 6.2 at the model ``lin``.

    As in the thesis the plant drops the gravity stiffness (eq. 4.26 and Figure 4.2: it only
    moves the integrator's pole to about 1e-3 rad/s); ``gravity=True`` keeps it.

    Keys: ``p`` (K_P G), ``pi`` (C_PI G, no pressure feedback), ``hp`` (the plant with the
    thesis' in-loop ``K_hp = 14.75``), ``pi_hp`` (C_PI with that feedback, Figure 6.6) and
    ``pi_hp_implemented`` (C_PI with the feedback the controller implements, ``khp K_Q`` of
    *this* model). With ``valve`` the spool dynamics are in series with every loop.
    """
    pp = p_params or PParams()
    vp = vff or VffPiHpParams()
    g = plant(lin, gravity)
    hp = plant_with_pressure_feedback(lin, THESIS_KHP, vp.tau_hp, gravity)
    hp_impl = plant_with_pressure_feedback(lin, vp.khp * lin.k_q, vp.tau_hp, gravity)
    c = pi(vp.kp, vp.ki)
    loops = {"p": pp.kp * g, "pi": c * g, "hp": hp, "pi_hp": c * hp,
             "pi_hp_implemented": c * hp_impl}
    if valve is not None:
        gv = spool(valve)
        loops = {k: v * gv for k, v in loops.items()}
    return loops


# ------------------------------------------------------------------ plots
def _bode(ax_mag, ax_ph, sys, w, label, **kw):
    resp = np.asarray(sys(1j * w)).ravel()
    ax_mag.semilogx(w, 20.0 * np.log10(np.abs(resp)), label=label, **kw)
    ax_ph.semilogx(w, np.degrees(np.unwrap(np.angle(resp))), **kw)


def _bode_figure(systems: dict[str, control.TransferFunction], w, title: str, out: Path,
                 phase_floor: float | None = None) -> Path:
    fig, (am, ap) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6.5))
    for label, sys in systems.items():
        _bode(am, ap, sys, w, label)
    am.set_ylabel("Magnitude (dB)")
    ap.set_ylabel("Phase (deg)")
    ap.set_xlabel("Frequency (rad/s)")
    for a in (am, ap):
        a.grid(True, which="both", alpha=0.3)
    if phase_floor is not None:
        ap.axhline(phase_floor, color="k", lw=0.8, ls=":")
    if len(systems) > 1:
        am.legend(loc="best", fontsize=8)
    am.set_title(title, fontsize=9)
    return save_figure(fig, out)


def _margin_text(m: Margins) -> str:
    gm = f"{m.gm_db:.2f} dB (at {m.w_pc:.3g} rad/s)" if m.gm_db is not None else "inf"
    pm = f"{m.pm_deg:.1f} deg (at {m.w_gc:.3g} rad/s)" if m.pm_deg is not None else "inf"
    return f"Gm = {gm}, Pm = {pm}"


def plot_worst_case(wc: WorstCase, out_dir: Path) -> list[Path]:
    """Figures 6.1 (omega_n over the stroke) and 6.2 (zeta over the spool position)."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(wc.strokes, wc.omega_n["negative"], label="x_v < 0")
    ax.plot(wc.strokes, wc.omega_n["positive"], "--", label="x_v > 0")
    ax.plot([wc.model.op.x_p], [wc.model.omega_n], "ko", label="worst case")
    ax.set_xlabel(f"x_p of the {wc.model.op.drive} [m]")
    ax.set_ylabel("omega_n [rad/s]")
    ax.set_title("Eigenfrequency over the stroke (cf. Figure 6.1)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    p1 = save_figure(fig, out_dir / "omega_n_stroke.png")
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for side in (wc.spool < 0, wc.spool > 0):
        ax.plot(wc.spool[side], wc.zeta[side], "C0")
    ax.set_xlabel("x_v,0 [%]")
    ax.set_ylabel("zeta [-]")
    ax.set_title(f"Damping over the spool position at x_p = {wc.model.op.x_p:.3g} m "
                 "(cf. Figure 6.2)", fontsize=9)
    ax.grid(alpha=0.3)
    p2 = save_figure(fig, out_dir / "zeta_spool.png")
    return [p1, p2]


def plot_loops(lin: LinearDrive, out_dir: Path, vff: VffPiHpParams | None = None,
               p_params: PParams | None = None) -> list[Path]:
    """Bode plots of Figures 4.2, 6.3, 6.5 and 6.6 at the model ``lin``."""
    vp = vff or VffPiHpParams()
    pp = p_params or PParams()
    loops = design_loops(lin, p_params=pp, vff=vp)
    w = np.logspace(-3, 3, 2000)
    paths = [
        _bode_figure({"with gravity stiffness": plant(lin, True),
                      "without": plant(lin, False)}, np.logspace(0, 2.5, 800),
                     "Plant x_p/x_v with and without gravity (cf. Figure 4.2)",
                     out_dir / "bode_plant_gravity.png"),
        _bode_figure({"G": plant(lin, False), f"K_P G, K_P = {pp.kp:g} %/m": loops["p"]},
                     np.logspace(0, 2.5, 800),
                     "Plant at the worst case (cf. Figure 6.3)\nP loop: "
                     + _margin_text(margins(loops["p"])), out_dir / "bode_plant.png", -180.0),
        _bode_figure({f"K_hp = {k:g}": plant_with_pressure_feedback(lin, k, vp.tau_hp)
                      for k in KHP_SWEEP}, w,
                     f"Plant with high-pass pressure feedback, tau_hp = {vp.tau_hp:g} s "
                     "(cf. Figure 6.5)", out_dir / "bode_pressure_feedback.png", -180.0),
        _bode_figure({"PI + HP": loops["pi_hp"],
                      "PI without HP: " + _margin_text(margins(loops["pi"])): loops["pi"]},
                     np.logspace(-2, 3, 1500),
                     f"PI (K_P = {vp.kp:g}, K_I = {vp.ki:g}) with HP (cf. Figure 6.6)\n"
                     + _margin_text(margins(loops["pi_hp"])), out_dir / "bode_pi_hp.png",
                     -180.0),
    ]
    return paths


def plot_step(sc: StepComparison, out: Path) -> Path:
    """Velocity and position change after a small spool step: nonlinear against linear."""
    fig, (av, ax) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    av.plot(sc.t, sc.dv_nonlinear * 1e3, label="nonlinear drive")
    av.plot(sc.t, sc.dv_linear * 1e3, "--", label="linear, eq. 4.25")
    ax.plot(sc.t, sc.dx_nonlinear * 1e3)
    ax.plot(sc.t, sc.dx_linear * 1e3, "--")
    av.set_ylabel("delta v [mm/s]")
    ax.set_ylabel("delta x_p [mm]")
    ax.set_xlabel("time after the step [s]")
    op = sc.model.op
    av.set_title(f"{op.drive}: spool step {op.x_v:g} -> {op.x_v + sc.dx_v:g} % at "
                 f"x_p = {op.x_p:g} m (RMS difference {100 * sc.velocity_error:.1f} %)",
                 fontsize=9)
    av.legend()
    for a in (av, ax):
        a.grid(alpha=0.3)
    return save_figure(fig, out)
