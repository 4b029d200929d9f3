"""QP plots in the style of Figures 5.4-5.7 and the QP path of a recorded run.

The analysis itself is :mod:`components.analysis.qp`; this module only draws it and reads the
dipper columns of a :class:`~cosim.core.results.RunResult`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

from components.analysis.qp import QPEnvelope, QPPath, qp_path
from components.errors import ParameterError
from cosim.core.plots import save_figure
from cosim.core.results import RunResult

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

THESIS_XLIM = (-1.5, 1.0)
"""Horizontal axis of Figures 5.4-5.7 (P_L/P_s, -)."""
THESIS_YLIM = (-6e-3, 8e-3)
"""Vertical axis of Figures 5.4-5.7 (Q_p, m^3/s), used for the dipper by default."""


def qp_path_from_result(result: RunResult, drive: str = "dipper") -> QPPath:
    """QP path of a run from its ``p_a, p_b, p_s, v_dipper, x_v`` columns (SI, x_v in %).

    Raises
    ------
    ParameterError
        For a drive other than the dipper: the results record only the dipper's chamber pressures
        and spool position.
    InputRangeError
        For an empty run or non-finite samples (from :func:`components.analysis.qp.qp_path`).
    """
    if drive != "dipper":
        raise ParameterError(f"qp_path_from_result: drive = {drive!r}; runs record the chamber "
                             "pressures and spool of the dipper only")
    d, n = result.data, result.n
    return qp_path(d["p_a"][:n], d["p_b"][:n], d["p_s"][:n], d["v"][:n, 1], d["x_v"][:n],
                   drive=drive)


def _default_ylim(env: QPEnvelope) -> tuple[float, float]:
    """1.25 times the larger of the pump limit and the valve flow at ``P_L = 0``, per side (m^3/s).

    For the dipper at 200 bar this would give -5.2e-3..8.0e-3 (Figure 5.4: -6e-3..8e-3).
    """
    top = max(float(env.valve_flow(0.0, True)), env.q_max)
    bottom = max(-float(env.valve_flow(0.0, False)), env.q_max)
    return -1.25 * bottom, 1.25 * top


def plot_qp(envelope: QPEnvelope, path: QPPath | None = None, *, out_png, title: str | None = None,
            xlim=THESIS_XLIM, ylim=None) -> Path:
    """Draw a QP plot (Figures 5.4-5.7) to ``out_png`` and return its path.

    Valve limits at ``+-x_v`` (solid), pump limits ``+-q_max`` (dashed), vertical bars at the
    load pressure of maximum output power (2/3 of the stall pressure), and the trajectory
    ``path`` if given, with the samples outside the envelope marked.

    Parameters
    ----------
    envelope : QPEnvelope
    path : QPPath, optional
    out_png : str or pathlib.Path
        Output file (PNG); parent folders are created.
    title : str, optional
    xlim, ylim : (float, float), optional
        Axes limits (``P_L/P_s`` in -, ``Q_p`` in m^3/s); ``ylim`` defaults to the thesis axis
        for the dipper and to :func:`_default_ylim` for the other drives.
    """
    fig, ax = plt.subplots(figsize=(7.0, 5.0))
    try:
        _draw_qp(ax, envelope, path)
        ax.set_xlim(*xlim)
        if ylim is None:
            ylim = THESIS_YLIM if envelope.drive == "dipper" else _default_ylim(envelope)
        ax.set_ylim(*ylim)
        ax.set_title(title or f"QP-plot: {envelope.drive} drive, "
                     f"P_s = {envelope.p_s / 1e5:.0f} bar")
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, out_png)


def _draw_qp(ax, env: QPEnvelope, path: QPPath | None) -> None:
    ax.plot(env.pl_pos, env.q_pos, "b", lw=1.5, label=f"valve, x_v = {env.x_v:g} %")
    ax.plot(env.pl_neg, env.q_neg, "r", lw=1.5, label=f"valve, x_v = -{env.x_v:g} %")
    ax.axhline(env.q_max, color="k", ls="--", lw=1.0, label="pump limit")
    ax.axhline(-env.q_max, color="k", ls="--", lw=1.0)
    for positive, pl, w, colour in ((True, env.pl_max_power_pos, env.max_power_pos, "b"),
                                    (False, env.pl_max_power_neg, env.max_power_neg, "r")):
        q = float(env.valve_flow(pl, positive))
        ax.vlines(pl, 0.0, q, colors=colour, lw=3.0, alpha=0.5,
                  label=f"max power {w / 1e3:.1f} kW at P_L/P_s = {pl:.2f}")
    if path is not None:
        ax.plot(path.p_l, path.q_p, "g", lw=0.8, label="trajectory")
        out = ~path.check(env).inside & ~path.counter_flow
        if out.any():
            ax.plot(path.p_l[out], path.q_p[out], "m.", ms=3, label="outside envelope")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.axvline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("P_L / P_s [-]")
    ax.set_ylabel("Q_p [m^3/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=7)
