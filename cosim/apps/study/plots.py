"""The plots of a study: ``distribution.png`` and ``sensitivity.png`` (:func:`plot_study`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def plot_study(rows: list[dict], targets: list[str], out: Path) -> None:
    """``distribution.png`` (RMS per controller, one panel per scenario) and
    ``sensitivity.png`` (RMS against each parameter, by controller)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter, MaxNLocator

    from cosim.core.plots import CONTROLLER_LABELS as LAW_LABELS

    ok = [r for r in rows if r["status"] == "complete" and r["rms_error_m"]]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(1, len(scenarios), figsize=(max(6.0, 4.5 * len(scenarios)), 4),
                             squeeze=False)
    for ax, sc in zip(axes[0], scenarios, strict=True):
        data = [[r["rms_error_m"] * 1e3 for r in ok if r["scenario"] == sc
                 and r["controller"] == c] for c in controllers]
        keep = [(d, c) for d, c in zip(data, controllers, strict=True) if d]
        if keep:
            ax.boxplot([d for d, _ in keep], whis=(5, 95))
            ax.set_xticks(range(1, len(keep) + 1), [LAW_LABELS.get(c, c) for _, c in keep])
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.set_title(sc)
        ax.set_ylabel("RMS tracking error [mm]")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("RMS error per controller (box: quartiles, whiskers: 5-95 %)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "distribution.png", dpi=110)
    plt.close(fig)

    targets = [t for t in targets if any(r.get(t) is not None for r in ok)]
    if not targets:
        return
    cols = min(3, len(targets))
    nrow = math.ceil(len(targets) / cols)
    fig, axes = plt.subplots(nrow, cols, figsize=(4.5 * cols, 3.3 * nrow), squeeze=False)
    median = {}
    for r in ok:
        median.setdefault((r["scenario"], r["controller"]), []).append(r["rms_error_m"])
    median = {k: float(np.median(v)) for k, v in median.items()}
    for ax, t in zip(axes.flat, targets, strict=False):
        for sc in scenarios:
            for c in controllers:
                pts = [(r[t], r["rms_error_m"] / median[(sc, c)]) for r in ok
                       if r["controller"] == c and r["scenario"] == sc and r.get(t) is not None]
                if pts:
                    x, y = zip(*pts, strict=True)
                    label = LAW_LABELS.get(c, c) + (f" {sc}" if len(scenarios) > 1 else "")
                    ax.scatter(x, y, s=12, label=label)
        ax.set_xlabel(t)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.set_ylabel("RMS / median")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(targets):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("RMS error against each parameter, relative to the controller's median",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "sensitivity.png", dpi=110)
    plt.close(fig)
