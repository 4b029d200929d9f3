"""What the 3SMC law sees in a run: the coherence of its three signs, and the dipper's ripple.

The switching law of eq. 8.1 sets the command's rate, ``du/dt = -alpha |e| w`` with the weight
``w = lambda sgn(e) + sgn(de) + sgn(dde)``; where the trajectory needs the command to ramp, the
error settles where ``|e| w`` delivers that rate, so the less coherent the three signs, the
larger the error. :func:`sign_statistics` replays a recorded run's controller (the same
:class:`~components.controllers.SmcController`, fed the recorded reference and dipper stroke,
quantised as the PLC does) and measures, over the reference's acceleration phases (the speed
ramps): the mean of ``w sgn(e)`` (``lambda`` = 0.5 alone, 2.5 with all three signs agreeing),
how often the estimated signs of ``de`` and ``dde`` agree with ``sgn(e)`` at the filter's
updates, and the dipper's ripple - the dominant frequency and amplitude of the error less its
50 ms moving average.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from components.controllers import make_controller
from components.parameters.settings import control_from_settings

#: a sample belongs to a speed ramp where the reference's acceleration exceeds this (m/s^2)
RAMP_ACCELERATION = 0.02


def sign_statistics(csv: str | Path, scenario: str, settings: dict | None = None) -> dict:
    """The statistics of the module docstring for the 3SMC run recorded in ``csv`` (a run's CSV
    of :mod:`cosim.core.results`), with the controller settings ``settings`` of that run."""
    d = np.genfromtxt(csv, delimiter=",", names=True)
    par = control_from_settings("3smc", scenario, **(settings or {}))
    ctrl = make_controller("3smc", par, x_hold=[0.0] * 4)
    n = int(par.n_filter)
    signs = np.empty((len(d), 3))
    for k, (x_ref, x) in enumerate(zip(d["x_ref"], d["x_dipper"], strict=True)):
        ctrl.step_unchecked(float(x_ref), 0.0, [0.0, float(x), 0.0, 0.0], 0.0, 0.0)
        e = round(x / par.position_resolution) * par.position_resolution - x_ref
        signs[k] = (np.sign(e), *ctrl.derivative_signs)
    ramp = np.abs(d["a_ref"]) > RAMP_ACCELERATION
    updates = np.zeros(len(d), dtype=bool)
    updates[n - 1::n] = True
    at = ramp & updates
    w = par.lam * signs[:, 0] + signs[:, 1] + signs[:, 2]
    err = d["x_dipper"] - d["x_ref"]
    k = 50
    ripple = (err - np.convolve(err, np.ones(k) / k, mode="same"))[k:-k]
    f = np.fft.rfftfreq(len(ripple), float(d["t"][1] - d["t"][0]))
    spectrum = np.abs(np.fft.rfft(ripple))
    band = (f > 3.0) & (f < 40.0)
    return {
        "rms_error_m": float(np.sqrt(np.mean(err ** 2))),
        "w_in_ramps": float(np.mean((w * signs[:, 0])[ramp])),
        "de_agrees": float(np.mean(signs[at, 1] == signs[at, 0])),
        "dde_agrees": float(np.mean(signs[at, 2] == signs[at, 0])),
        "ripple_hz": float(f[band][np.argmax(spectrum[band])]),
        "ripple_amplitude_m": float(np.sqrt(2.0) * np.std(ripple)),
        "max_pressure_pa": float(max(d["p_a"].max(), d["p_b"].max())),
    }


def filter_on_sinusoid(n: int, sample_rate: float = 1000.0, amplitude: float = 0.01,
                       frequency: float = 0.5, duration: float = 2.0,
                       resolution: float = 1e-4) -> dict:
    """Section 7.3.3's test of the reduced-sampling average filter (Figures 7.11, 7.12): the
    controller's sign estimates for a sinusoidal error ``amplitude sin(2 pi f t)`` measured with
    the sensor's ``resolution`` at ``sample_rate``, with filter length ``n``.

    Returns the time, the error and the estimated signs, and how often each estimate equals the
    sign of the true derivative, with the delay that maximises that agreement (the filter's
    phase). The two readings of the filter (``smc_filter``: the signs latched, or the whole law)
    estimate the same signs, so this test cannot tell them apart.
    """
    par = control_from_settings("3smc", "progressive", smc_n_filter=int(n),
                                sample_time=1.0 / sample_rate, position_resolution=resolution)
    ctrl = make_controller("3smc", par, x_hold=[0.0] * 4)
    t = np.arange(int(round(duration * sample_rate)) + 1) / sample_rate
    w = 2.0 * np.pi * frequency
    e = amplitude * np.sin(w * t)
    est = np.empty((len(t), 2))
    for k, ek in enumerate(e):
        ctrl.step_unchecked(0.0, 0.0, [0.0, float(ek), 0.0, 0.0], 0.0, 0.0)
        est[k] = ctrl.derivative_signs
    true = (np.sign(np.cos(w * t)), -np.sign(np.sin(w * t)))
    out = {"t": t, "e": e, "s_v": est[:, 0], "s_a": est[:, 1]}
    for key, col, ref in (("v", 0, true[0]), ("a", 1, true[1])):
        best = max(range(0, int(0.25 * sample_rate / frequency)),
                   key=lambda lag, c=col, r=ref: np.mean(est[lag:, c] == r[:len(t) - lag]))
        out[f"{key}_correct"] = float(np.mean(est[:, col] == ref))
        out[f"{key}_lag_s"] = best / sample_rate
        out[f"{key}_correct_after_lag"] = float(np.mean(est[best:, col] == ref[:len(t) - best]))
    return out


def plot_filter_test(results: dict[str, dict], path: str | Path) -> Path:
    """Figures 7.11/7.12 style: each test's error with its two sign estimates, scaled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(8.0, 3.0 * len(results)), squeeze=False)
    for ax, (title, r) in zip(axes[:, 0], results.items(), strict=True):
        scale = 0.8 * float(np.max(np.abs(r["e"])))
        ax.plot(r["t"], r["e"], label="e")
        ax.plot(r["t"], scale * r["s_v"], label="sgn(de) (scaled)")
        ax.plot(r["t"], 0.6 * scale * r["s_a"], label="sgn(dde) (scaled)")
        ax.set_title(title)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("error [m]")
        ax.legend(loc="upper right", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def add_arguments(sp) -> None:
    """The command-line arguments of ``python -m cosim smc``."""
    sp.add_argument("--results", type=Path, default=Path("results"),
                    help="a campaign's folder with <scenario>_3smc.csv (default: %(default)s)")
    sp.add_argument("--out", type=Path, default=Path("smc"),
                    help="output folder: smc.json and filter_test.png (default: %(default)s)")


def command(args) -> int:
    """``python -m cosim smc``: the sign statistics of every 3SMC run of a campaign (run with
    the default controller settings) and section 7.3.3's filter test."""
    import json
    import sys

    from components.parameters.names import SCENARIO_NAMES

    runs = {s: args.results / f"{s}_3smc.csv" for s in SCENARIO_NAMES
            if (args.results / f"{s}_3smc.csv").exists()}
    if not runs:
        print(f"error: --results {args.results}: no <scenario>_3smc.csv (run python -m cosim "
              "campaign --controller 3smc first)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    stats = {s: sign_statistics(path, s) for s, path in runs.items()}
    tests = {f"n = {n}, 1 kHz": filter_on_sinusoid(n) for n in (5, 20)}
    plot_filter_test(tests, args.out / "filter_test.png")
    doc = {"runs": stats, "filter_test": {k: {q: v for q, v in r.items() if not hasattr(v, "shape")}
                                          for k, r in tests.items()}}
    (args.out / "smc.json").write_text(json.dumps(doc, indent=2) + "\n")
    print("| run | RMS [mm] | w in the ramps | sgn(de) agrees | sgn(dde) agrees | ripple | "
          "max pressure [bar] |")
    print("|---|---|---|---|---|---|---|")
    for s, r in stats.items():
        print(f"| {s} / 3SMC | {r['rms_error_m'] * 1e3:.2f} | {r['w_in_ramps']:.2f} | "
              f"{100 * r['de_agrees']:.0f} % | {100 * r['dde_agrees']:.0f} % | "
              f"{r['ripple_hz']:.1f} Hz, {r['ripple_amplitude_m'] * 1e3:.3f} mm | "
              f"{r['max_pressure_pa'] / 1e5:.0f} |")
    for k, r in doc["filter_test"].items():
        print(f"filter test {k}: sgn(de) right {100 * r['v_correct']:.0f} % (lag "
              f"{r['v_lag_s'] * 1e3:.0f} ms), sgn(dde) right {100 * r['a_correct']:.0f} % (lag "
              f"{r['a_lag_s'] * 1e3:.0f} ms)")
    print(f"\nwritten {(args.out / 'smc.json').resolve()} and filter_test.png")
    return 0


__all__ = ["RAMP_ACCELERATION", "add_arguments", "filter_on_sinusoid", "plot_filter_test",
           "sign_statistics", "command"]
