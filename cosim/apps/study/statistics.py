"""The statistics of a study's rows: quantiles per scenario and controller
(:func:`summarise`), the paired comparison of the controllers (:func:`paired`), the rank
correlations with the parameters (:func:`correlations`) and the markdown summary
(:func:`format_summary`)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from .tasks import METRICS


# ---------------------------------------------------------------------- summaries
def _groups(rows):
    keys = []
    for r in rows:
        k = (r["scenario"], r["controller"])
        if k not in keys:
            keys.append(k)
    return keys


def summarise(rows: list[dict]) -> list[dict]:
    """Per scenario and controller: runs, complete runs, and median, 5 % and 95 % quantile of
    each metric over the complete runs."""
    out = []
    for sc, c in _groups(rows):
        mine = [r for r in rows if r["scenario"] == sc and r["controller"] == c]
        ok = [r for r in mine if r["status"] == "complete"]
        entry = {"scenario": sc, "controller": c, "runs": len(mine), "complete": len(ok)}
        for m in METRICS:
            v = np.array([abs(r[m]) if m == "final_error_m" else r[m] for r in ok
                          if r[m] is not None], dtype=float)
            entry[m] = ({"median": float(np.median(v)), "q05": float(np.quantile(v, 0.05)),
                         "q95": float(np.quantile(v, 0.95))} if len(v) else None)
        out.append(entry)
    return out


def paired(rows: list[dict]) -> list[dict]:
    """Per scenario and pair of controllers: in how many samples (both complete) the first has
    the smaller RMS error, and the median ratio of their RMS errors."""
    out = []
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        rms = {}
        for r in rows:
            if r["scenario"] == sc and r["status"] == "complete":
                rms.setdefault(r["controller"], {})[r["sample"]] = r["rms_error_m"]
        for a, b in itertools.combinations(list(rms), 2):
            common = sorted(set(rms[a]) & set(rms[b]))
            if not common:
                continue
            ratio = np.array([rms[a][s] / rms[b][s] for s in common])
            out.append({"scenario": sc, "a": a, "b": b, "samples": len(common),
                        "a_better": int(np.sum(ratio < 1.0)),
                        "median_rms_ratio": float(np.median(ratio))})
    return out


def correlations(rows: list[dict], targets: Sequence[str]) -> list[dict]:
    """Per scenario and controller: Spearman's rank correlation of the RMS error with each
    varied parameter over the complete runs (which parameter the error follows, and which
    way), strongest first."""
    from scipy.stats import spearmanr

    out = []
    for sc, c in _groups(rows):
        ok = [r for r in rows if r["scenario"] == sc and r["controller"] == c
              and r["status"] == "complete" and r["rms_error_m"] is not None]
        rho = {}
        for t in targets:
            pts = [(r[t], r["rms_error_m"]) for r in ok if r.get(t) is not None]
            if len(pts) >= 3 and len({x for x, _ in pts}) > 1:
                v = spearmanr(*zip(*pts, strict=True))[0]
                if math.isfinite(v):
                    rho[t] = float(v)
        out.append({"scenario": sc, "controller": c,
                    "spearman": dict(sorted(rho.items(), key=lambda kv: -abs(kv[1])))})
    return out


def _q(e: dict | None, scale: float = 1.0, spec: str = ".3g") -> str:
    if e is None:
        return "-"
    return (f"{e['median'] * scale:{spec}} [{e['q05'] * scale:{spec}}, "
            f"{e['q95'] * scale:{spec}}]")


def _spread(e: dict | None) -> str:
    """The 95 % quantile over the 5 % one: the relative spread, a robustness figure that does
    not depend on the error's size."""
    if e is None or not e["q05"]:
        return "-"
    return f"{e['q95'] / e['q05']:.3g}"


def format_summary(doc: dict) -> str:
    """The summary as a markdown table: median [5 %, 95 %] per scenario and controller."""
    from cosim.core.plots import CONTROLLER_LABELS as LAW_LABELS

    lines = [f"{doc['kind']}: {doc['samples']} samples x {len(doc['controllers'])} "
             f"controllers x {len(doc['scenarios'])} scenario(s), engine {doc['engine']}, "
             + (f"{doc['duration_s']:g} s simulated" if doc["duration_s"] else
                "the scenarios' full length") + "; median [5 %, 95 %]",
             "",
             "| scenario | controller | complete | RMS [mm] | RMS 95 %/5 % | peak [mm] | "
             "final abs. [mm] | max pressure [bar] | energy [kJ] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in doc["summary"]:
        label = LAW_LABELS.get(e["controller"], e["controller"])
        lines.append(f"| {e['scenario']} | {label} | {e['complete']}/{e['runs']} | "
                     f"{_q(e['rms_error_m'], 1e3)} | {_spread(e['rms_error_m'])} | "
                     f"{_q(e['peak_error_m'], 1e3)} | "
                     f"{_q(e['final_error_m'], 1e3)} | {_q(e['max_pressure_pa'], 1e-5)} | "
                     f"{_q(e['hydraulic_energy_j'], 1e-3)} |")
    if doc.get("paired"):
        lines += ["", "| scenario | A | B | A has the smaller RMS | median RMS A / B |",
                  "|---|---|---|---|---|"]
        for p in doc["paired"]:
            lines.append(f"| {p['scenario']} | {LAW_LABELS.get(p['a'], p['a'])} | "
                         f"{LAW_LABELS.get(p['b'], p['b'])} | {p['a_better']}/{p['samples']} "
                         f"| {p['median_rms_ratio']:.3g} |")
    if any(e["spearman"] for e in doc.get("correlations", [])):
        lines += ["", "| scenario | controller | RMS follows (Spearman rank correlation, "
                      "strongest three) |", "|---|---|---|"]
        for e in doc["correlations"]:
            top = ", ".join(f"`{t}` {v:+.2f}" for t, v in list(e["spearman"].items())[:3])
            lines.append(f"| {e['scenario']} | {LAW_LABELS.get(e['controller'], e['controller'])}"
                         f" | {top or '-'} |")
    return "\n".join(lines)
