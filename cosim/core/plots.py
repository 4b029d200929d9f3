"""Plots of one run in the style of the thesis' Figures 8.2-8.10.

Four stacked panels over time: reference and dipper position; tracking error; dipper valve
command and spool position; dipper chamber and supply pressures (bar). A fifth panel shows the
external load force when the scenario has one.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .results import RunResult  # noqa: E402

CONTROLLER_LABELS = {"p": "P", "vff-pi-hp": "VFF-PI-HP", "3smc": "3SMC"}
#: legends beside the panels: nothing is hidden, and no search for the emptiest corner over
#: every data point (``loc="best"`` took a quarter of the plot's time)
_LEGEND = {"loc": "center left", "bbox_to_anchor": (1.01, 0.5), "fontsize": 8,
           "frameon": False}


def save_figure(fig, path, tight: bool = True) -> Path:
    """Lay out ``fig`` (``tight``: matplotlib's tight layout, else as it is), write it as PNG
    to ``path`` (creating folders), close it."""
    try:
        if tight:
            fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def plot_run(result: RunResult, path: Path, title: str | None = None) -> Path:
    """Write the figure of ``result`` to ``path`` (PNG) and return the path."""
    d = result.data
    t = d["t"]
    has_load = bool(np.any(np.abs(d["f_tool"]) > 0.0))
    n = 5 if has_load else 4
    fig, axes = plt.subplots(n, 1, figsize=(9.0, 2.0 * n + 0.6), sharex=True)
    m = result.metrics() if result.n else None
    label = CONTROLLER_LABELS.get(result.controller, result.controller)
    head = title or f"{result.scenario} - {label} ({result.engine})"
    if m is not None:
        head += f"\nRMS error {m.rms:.3g} m, peak error {m.peak:.3g} m"
    if result.error:
        head += "\n(run stopped early: see summary.json)"
    fig.suptitle(head, fontsize=10)

    ax = axes[0]
    ax.plot(t, d["x_ref"], "k--", lw=1.0, label="reference")
    ax.plot(t, result.x_dipper, "b", lw=1.0, label="position")
    ax.set_ylabel("dipper stroke [m]")
    ax.legend(**_LEGEND)

    ax = axes[1]
    ax.plot(t, result.tracking_error * 1e3, "r", lw=0.8)
    ax.set_ylabel("error [mm]")

    ax = axes[2]
    ax.plot(t, d["u"][:, 1], "b", lw=0.8, label="command u")
    ax.plot(t, d["x_v"], "g", lw=0.8, alpha=0.7, label="spool x_v")
    ax.set_ylabel("valve [%]")
    ax.legend(**_LEGEND)

    ax = axes[3]
    ax.plot(t, d["p_a"] / 1e5, "b", lw=0.8, label="P_A")
    ax.plot(t, d["p_b"] / 1e5, "r", lw=0.8, label="P_B")
    ax.plot(t, d["p_s"] / 1e5, "k", lw=0.8, label="P_S")
    ax.set_ylabel("pressure [bar]")
    ax.legend(**_LEGEND)

    if has_load:
        ax = axes[4]
        ax.plot(t, d["f_tool"][:, 0], "m", lw=0.8, label="F_x")
        ax.plot(t, d["f_tool"][:, 1], "c", lw=0.8, label="F_y")
        ax.set_ylabel("load force [N]")
        ax.legend(**_LEGEND)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    # margins in inches for the stacked panels (tick labels of up to 7 characters on the left,
    # the legends on the right, the title above): what the tight layout finds, without the
    # extra draw of every panel it costs (a third of the figure's time)
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=1.0 / width, right=1.0 - 1.45 / width, top=1.0 - 0.8 / height,
                        bottom=0.5 / height, hspace=1.0 / height)
    return save_figure(fig, path, tight=False)
