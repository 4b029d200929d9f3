"""The readings of the thesis as data, and their measured effect on Table 8.1.

A *reading* is a value or an equation the thesis does not print verbatim (or prints in a form
that cannot be right), for which the project had to choose. Each :class:`Reading` names the
choice made (the default of a setting, :mod:`components.parameters.settings`), the argument
for it, and the alternatives as parameter overrides, so that anyone can run them::

    python -m cosim campaign --set dipper.k_a_scale=0.77 --out results-ka

``python -m cosim readings --out DIR`` runs every alternative as a campaign (only the runs it
can change) and writes ``DIR/readings.md`` and ``DIR/readings.json``: the RMS tracking error of
each of the 9 runs of Table 8.1 as a ratio to the thesis' figure, per alternative, beside the
defaults, and whether the thesis' ranking (VFF-PI-HP < 3SMC < P in every scenario) holds. The
arguments are in ``docs/model-notes.md`` (section "Readings").
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from components.metrics import THESIS_TABLE_8_1, figure_verdicts
from components.parameters.hydraulics import VERIFICATION_COMMAND_DELAYS
from components.parameters.mechanics import DIPPER_FRICTION
from components.parameters.names import CYLINDERS, LAW_NAMES, SCENARIO_NAMES

IDENTIFIED_K_A = 0.822
"""The dipper valve's flow-gain factor identified on the three P runs of Table 8.1
(``python -m cosim identify``: 0.822 with a tolerance of 0.005)."""


@dataclass(frozen=True)
class Reading:
    """One reading: the choice, why, and the alternatives as parameter overrides.

    ``laws`` are the control laws an alternative can change (the others are not run again).
    """

    key: str
    title: str
    chosen: str
    argument: str
    alternatives: dict[str, dict] = field(default_factory=dict)
    laws: tuple[str, ...] = LAW_NAMES


READINGS: tuple[Reading, ...] = (
    Reading(
        "valve-gain", "Effective flow gain of the dipper valve",
        "K_A of eq. B.7 from the 4WRTE data sheet (k_a_scale = 1)",
        "Tables 3.1-3.4 and eq. B.7 give the valve gain, and section 3.2 verifies the model "
        "with it against the rig; the feed-forward gains of eqs. 6.14-6.17 (248 and 323 "
        "%/(m/s)) are 1.31x and 1.33x what those equations give with that K_A, i.e. they "
        "imply 0.75-0.77 K_A - the dipper's area ratio alpha = 0.754, a factor the two "
        "equations may have lost.",
        {"k_a_scale = 0.77 (the gain the feed-forward gains imply)":
         {"dipper": {"k_a_scale": 0.77}},
         f"k_a_scale = {IDENTIFIED_K_A:g} (identified on the three P runs)":
         {"dipper": {"k_a_scale": IDENTIFIED_K_A}}}),
    Reading(
        "smc-lambda", "Which sign the 3SMC weight lambda multiplies (eqs. 7.5, 7.6, 7.30, 8.1)",
        "sgn(e)",
        "The extracted text lost the overdots. Eq. 7.6 defines lambda = k1/k2 on the first "
        "term (sigma), eq. 7.12's table flips the gamma term with the third sign and the 1 "
        "with the second, and Theorems 7.1.1-7.1.4 need lambda < gamma = 1: only lambda on "
        "sgn(e) satisfies them; on sgn(de) it is the excluded borderline lambda = gamma, on "
        "sgn(dde) the case lambda > gamma of Figure 7.2.",
        {"on sgn(de)": {"ctrl": {"smc_lambda_on": "de"}},
         "on sgn(dde)": {"ctrl": {"smc_lambda_on": "dde"}}},
        laws=("3smc",)),
    Reading(
        "smc-filter", "What the reduced-sampling filter of section 7.3.3 decimates",
        "the signs of de and dde (updated every n = 8 samples); |e|, sgn(e) and u at 1 kHz",
        "The filter is introduced and plotted (Figures 7.10-7.12) for the signs of the "
        "error's derivatives only; the text's wording (the control signal is not updated "
        "every sample) also admits the whole law at 125 Hz.",
        {"the whole law every n samples": {"ctrl": {"smc_filter": "law"}}},
        laws=("3smc",)),
    Reading(
        "posture", "Posture of the held boom",
        "boom stroke 0.1 m (P_L = -10.8 bar at rest)",
        "The thesis gives the dipper path but not the boom's stroke. Eq. 6.9's worst case "
        "has P_L = -18 bar, which a boom stroke of 0.01 m gives; 0.1 m keeps the boom off "
        "its end stop.",
        {"boom stroke 0.01 m (P_L = -18 bar, eq. 6.9)": {"arm": {"x0_boom": 0.01}}}),
    Reading(
        "damping", "Damping of the dipper drive",
        "Table C.5 friction (zeta = 0.047 at the worst case)",
        "The P loop's 10 dB gain margin (section 6.2) implies zeta of about 0.1; the "
        "fitted viscous friction of Table C.5 gives 0.047. Higher damping would have to "
        "come from friction or leakage the thesis does not print.",
        {"dipper viscous friction x 2.35 (zeta 0.10 at the worst case)":
         {"arm": {"b_dipper": 2.35 * DIPPER_FRICTION.B}}}),
    Reading(
        "spool", "Small-signal response of the dipper valve",
        "the data-sheet spool dynamics of Appendix B (eq. B.6: 110 Hz and 75 Hz)",
        "The 3SMC law dithers the command by a few percent; a pilot-operated valve's response "
        "to small commands can differ from the data sheet's, which the thesis does not "
        "measure.",
        {"spool frequencies x 0.5": {"dipper": {"spool_speed_scale": 0.5}},
         "spool frequencies x 2": {"dipper": {"spool_speed_scale": 2.0}}}),
    Reading(
        "hoses", "Compliance of the dipper's hoses",
        "none: the chambers' oil with its air (eqs. 2.43-2.45)",
        "The thesis names hose dilation among what its model leaves out; a hose as stiff as "
        "the oil halves the effective bulk modulus.",
        {"bulk modulus of the oil halved (5e8 Pa)": {"dipper": {"beta_fluid": 5e8}}}),
    Reading(
        "delays", "Command delays in the control runs",
        "none beyond the valves' own dynamics",
        "Section 3.2 adds 34-40 ms delays to match the rig's step responses (valve and PLC "
        "transport); the controller design of Chapter 6 does not include them.",
        {"the section 3.2 delays": {d: {"command_delay": VERIFICATION_COMMAND_DELAYS[d]}
                                    for d in CYLINDERS}}),
    Reading(
        "compensator", "Pressure compensator of the power unit (Table 3.5, eq. 2.49)",
        "PI compensator, 20 Hz swash plate, zeta 0.7 (a stable reading)",
        "As printed (K_P = 1e-6 1/Pa, 1.8 Hz, zeta 10, no integral action) the pressure loop "
        "has a 0.65 deg phase margin at 200 bar with our leakage (and cannot reach 25 bar "
        "with the printed leakage).",
        {"Table 3.5 as printed (leakage 5e-12)":
         {"hpu": {"k_p": 1e-6, "k_i": 0.0, "f_swash": 1.8, "zeta_swash": 10.0}}}),
)
"""Every reading with its alternatives, in the order of the docs' table."""

DEFAULT = "default"


def _runs(laws) -> list[tuple[str, str]]:
    return [(s, c) for s in SCENARIO_NAMES for c in LAW_NAMES if c in laws]


def measure(out: str | Path, engine: str = "cosim", jobs: int | None = None,
            readings=READINGS, duration: float | None = None, progress: bool = True,
            options: dict | None = None) -> dict:
    """Run the defaults and every alternative; write and return ``readings.json``."""
    from ..runs.campaign import Campaign

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    def campaign(folder: str, parameters: dict | None, laws) -> dict:
        opts = dict(options or {})
        if parameters:
            opts["parameters"] = parameters
        t0 = time.perf_counter()
        rows = Campaign(engine, list(SCENARIO_NAMES), list(laws), out / folder, jobs=jobs,
                        duration=duration, progress=False, options=opts).run()
        return {"folder": folder, "parameters": parameters or {},
                "wall_time_s": time.perf_counter() - t0,
                "runs": {f"{r['scenario']}/{r['controller']}":
                         {"status": r.get("status"), "rms_error_m": r.get("rms_error_m"),
                          "peak_error_m": r.get("peak_error_m"), "error": r.get("error"),
                          "max_pressure_pa": r.get("max_pressure_pa"),
                          "extremes": r.get("extremes")}
                         for r in rows}}

    todo = [(None, None, LAW_NAMES)]
    for r in readings:
        for i, (label, params) in enumerate(r.alternatives.items()):
            todo.append((r, (i, label, params), r.laws))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(len(_runs(laws)) for *_, laws in todo), desc="runs", unit="run")
    doc: dict = {"engine": engine, "duration": duration, "readings": []}
    for r, alt, laws in todo:
        if r is None:
            doc["default"] = campaign(DEFAULT, None, laws)
        else:
            i, label, params = alt
            res = campaign(f"{r.key}-{i + 1}", params, laws)
            entry = next((e for e in doc["readings"] if e["key"] == r.key), None)
            if entry is None:
                entry = {"key": r.key, "title": r.title, "chosen": r.chosen,
                         "argument": r.argument, "alternatives": []}
                doc["readings"].append(entry)
            entry["alternatives"].append({"label": label, **res})
        if bar is not None:
            bar.update(len(_runs(laws)))
    if bar is not None:
        bar.close()
    (out / "readings.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "readings.md").write_text(format_readings(doc) + "\n")
    return doc


def _ratio(runs: dict, key: str) -> float | None:
    r = runs.get(key)
    if r is None or r.get("rms_error_m") is None or r.get("status") != "complete":
        return None
    s, c = key.split("/")
    return r["rms_error_m"] / THESIS_TABLE_8_1[(s, c)].rms


def ranking_holds(runs: dict) -> bool | None:
    """VFF-PI-HP < 3SMC < P in every scenario (``None`` if a run is missing)."""
    for s in SCENARIO_NAMES:
        rms = [runs.get(f"{s}/{c}", {}).get("rms_error_m") for c in ("vff-pi-hp", "3smc", "p")]
        if any(v is None for v in rms):
            return None
        if not rms[0] < rms[1] < rms[2]:
            return False
    return True


def _chapter_8(runs: dict) -> list[str]:
    """The cells of the Chapter 8 evidence beyond Table 8.1 for one alternative's runs."""
    vff, smc = runs.get("acceleration/vff-pi-hp", {}), runs.get("acceleration/3smc", {})
    ratio = ("-" if not vff.get("rms_error_m") or smc.get("rms_error_m") is None
             else f"{smc['rms_error_m'] / vff['rms_error_m']:.1f}")
    pressures = [runs.get(f"{s}/3smc", {}).get("max_pressure_pa") for s in SCENARIO_NAMES]
    pmax = "-" if None in pressures else f"{max(pressures) / 1e5:.0f}"
    out = []
    for key, r in runs.items():
        if not r.get("extremes"):
            continue
        s, c = key.split("/")
        short = {"p": "P", "vff-pi-hp": "VFF", "3smc": "3SMC"}[c]
        out += [f"{s[:3]} {short} {panel}" for panel, v in
                figure_verdicts(s, c, r["extremes"]).items() if v == "outside"]
    return [ratio, pmax, ", ".join(out) or "none"]


def format_readings(doc: dict) -> str:
    """The Markdown table: RMS / Table 8.1 per run, per alternative, beside the defaults."""
    keys = [f"{s}/{c}" for s in SCENARIO_NAMES for c in LAW_NAMES]
    short = {"acceleration": "acc", "progressive": "prog", "abrupt": "abr",
             "p": "P", "vff-pi-hp": "VFF", "3smc": "3SMC"}
    head = ["reading", "alternative"] + [
        f"{short[k.split('/')[0]]} {short[k.split('/')[1]]}" for k in keys] + [
        "in x1.5", "ranking", "3SMC / VFF acc", "3SMC max p [bar]", "outside figure axes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    base = doc["default"]["runs"]

    def row(name, label, runs):
        merged = {**base, **runs}
        cells = []
        for k in keys:
            ratio = _ratio(merged, k)
            if k in runs and runs[k].get("status") != "complete":
                cells.append(runs[k].get("status") or "-")
            elif ratio is None:
                cells.append("-")
            else:
                cells.append(f"{ratio:.2f}" if k in runs else f"({ratio:.2f})")
        inside = sum(1 for k in keys if (x := _ratio(merged, k)) is not None
                     and 1 / 1.5 <= x <= 1.5)
        rank = ranking_holds(merged)
        return ("| " + " | ".join([name, label, *cells, f"{inside}/9",
                                   {True: "yes", False: "no", None: "-"}[rank],
                                   *_chapter_8(merged)]) + " |")

    lines.append(row("defaults", "the chosen readings", base))
    for e in doc["readings"]:
        for alt in e["alternatives"]:
            lines.append(row(e["title"], alt["label"], alt["runs"]))
    lines.append("")
    lines.append("RMS tracking error / Table 8.1 RMS per run (engine "
                 f"{doc['engine']}); in parentheses: a run the alternative does not change "
                 "(the default's figure). 'in x1.5': runs within a factor 1.5 of Table 8.1; "
                 "'ranking': VFF-PI-HP < 3SMC < P in every scenario; '3SMC / VFF acc': the "
                 "two laws' RMS errors on the acceleration run (rig 1.64); '3SMC max p': the "
                 "largest chamber pressure of the three 3SMC runs (Figures 8.4, 8.7, 8.10: "
                 "0-200 bar axes); 'outside figure axes': the panels of Figures 8.2-8.10 that "
                 "a run's error, command or pressures leave by more than a tick.")
    return "\n".join(lines)


__all__ = ["READINGS", "Reading", "format_readings", "measure", "ranking_holds"]


# ---------------------------------------------------------------------- the command
def add_arguments(sp) -> None:
    """``python -m cosim readings``: every reading of the thesis as a campaign."""
    from .options import campaigns_options, engine_option

    engine_option(sp)
    sp.add_argument("--out", type=Path, default=Path("readings"),
                    help="output folder: readings.md, readings.json and one campaign folder "
                         "per alternative (default: %(default)s)")
    campaigns_options(sp)


def command(args) -> int:
    """``python -m cosim readings``: the table printed and written; 2 for a bad option, 1 when
    the build fails."""
    import sys

    from ..core.build import BuildError
    from ..core.engine import ensure_built
    from ..runs.campaign import CampaignError

    options = {}
    try:
        if args.engine == "cosim":
            options["ssp"] = str(ensure_built(None, args.build_dir))
        doc = measure(args.out, args.engine, jobs=args.jobs, duration=args.duration,
                      progress=not args.no_progress, options=options)
    except (BuildError, CampaignError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, CampaignError) else 1
    print(format_readings(doc))
    print(f"\nwritten {(args.out / 'readings.md').resolve()}")
    return 0
