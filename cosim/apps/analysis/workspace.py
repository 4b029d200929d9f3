"""Workspace plot in the style of Figures 2.6 and 5.1.

The reachable set is :func:`components.analysis.workspace.tool_workspace`; this module draws its
boundary, the sampled tool points, a few arm configurations and optionally a tool path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from components.analysis.workspace import Workspace, arm_outline
from components.errors import InputRangeError
from components.experiments import SCENARIOS
from components.parameters.mechanics import ArmParams
from cosim.core.plots import save_figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HOLD_CONFIGURATIONS = tuple(SCENARIOS["acceleration"].initial_strokes(x)
                            for x in (0.05, 0.275, 0.5))
"""The scenario posture (boom 0.1 m, extender 0.02 m, bucket 0.3 m) at dipper strokes 0.05,
0.275 and 0.5 m: the ends and middle of the Chapter 5 trajectories (Figure 5.1)."""


def _tool_path_xy(tool_path) -> tuple[np.ndarray, np.ndarray]:
    try:
        x, y = (np.asarray(a, dtype=float) for a in tool_path)
    except (TypeError, ValueError) as exc:
        raise InputRangeError(f"plot_workspace: tool_path must be (x, y) arrays in m, got "
                              f"{type(tool_path).__name__}") from exc
    if x.shape != y.shape or x.ndim != 1:
        raise InputRangeError(f"plot_workspace: tool_path x and y must be 1-D of equal length, "
                              f"got shapes {x.shape} and {y.shape}")
    return x, y


def plot_workspace(ws: Workspace, out_png, configurations=HOLD_CONFIGURATIONS, tool_path=None,
                   *, params: ArmParams | None = None, title: str | None = None) -> Path:
    """Draw the tool-point workspace to ``out_png`` (PNG) and return its path.

    Parameters
    ----------
    ws : Workspace
    out_png : str or pathlib.Path
    configurations : sequence of 4-stroke tuples (m)
        Arm postures drawn as the polylines O0..O4 (:func:`arm_outline`).
    tool_path : (x, y) arrays (m), optional
        A tool-point path, e.g. ``(result.data["tool"][:, 0], result.data["tool"][:, 1])``.
    params : ArmParams, optional
        Geometry for the configurations (should be the one ``ws`` was made with).
    title : str, optional

    Raises
    ------
    InputRangeError
        For configurations outside the valid stroke range or a malformed ``tool_path``.
    """
    outlines = [arm_outline(x, params) for x in configurations]
    path_xy = None if tool_path is None else _tool_path_xy(tool_path)
    fig, ax = plt.subplots(figsize=(7.0, 7.0))
    try:
        ax.scatter(ws.samples[:, 0], ws.samples[:, 1], s=1, c="0.75", alpha=0.5, lw=0,
                   label="sampled tool points")
        ax.plot(ws.boundary[:, 0], ws.boundary[:, 1], "k", lw=1.2, label="workspace boundary")
        for k, (pts, x) in enumerate(zip(outlines, configurations, strict=True)):
            ax.plot(pts[:, 0], pts[:, 1], "o-", lw=2.0, ms=4, color=f"C{k}",
                    label="x = (" + ", ".join(f"{v:.3g}" for v in x) + ") m")
        if path_xy is not None:
            ax.plot(*path_xy, "r", lw=1.5, label="tool path")
        ax.plot(0.0, 0.0, "k^", ms=8)
        ax.set_aspect("equal")
        ax.set_xlabel("horizontal position of tool point [m]")
        ax.set_ylabel("vertical position of tool point [m]")
        ax.set_title(title or f"Tool-point workspace (area {ws.area:.1f} m^2, "
                     f"reach {ws.reach:.2f} m)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left", fontsize=7)
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, out_png)
