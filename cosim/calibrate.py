"""``python -m cosim calibrate``: fit parameters to measured open-loop step responses.

The scheme of Appendix C: the thesis fits friction and masses of its arm model to measured
valve steps (Table C.1 gives the parameters and their +-15 % search bounds, Tables C.4-C.7 the
fitted values). Here the model is the component-level rig of :mod:`cosim.verify` (power unit,
four drives and arm at the 1 ms step, no controller, no load), driven by the *measured* valve
command of one step test, and the fit is :func:`scipy.optimize.differential_evolution`, whose
population of each generation is evaluated as Dask tasks (its ``workers=`` map, on the same
kind of cluster as the studies, :class:`cosim.study.DaskExecutor`).

Measured data: a CSV with columns ``t`` (s), ``command`` (the valve command ``Uref``, %),
``stroke`` (m), ``p_a`` and ``p_b`` (Pa), of the stepped cylinder of the test named
(``--test``: its posture and command delay are those of section 3.2, :data:`STEP_TESTS`).

Objective: the mean of the squared residuals of stroke, ``p_a`` and ``p_b`` at the measured
times, each divided by its noise (``sigma_x``, ``sigma_p``): the reduced chi-square, about 1 at
the truth when the noise figures are right. A parameter is *identifiable* (to 5 %) when
changing its fitted value by +-5 %, the others kept, raises the chi-square sum by more than 4
(two standard deviations of the noise); otherwise it is named with that reason.

Outputs (``out``): ``calibration.json`` (fitted values, bounds, objective history per
generation, identifiability), ``history.csv``, ``fitted.toml`` (a parameter file the campaign
and the studies accept: ``--params fitted.toml``) and ``fit.png`` (measured against fitted).
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .verify import STEP_TESTS, OpenLoopRig, rig_parameters

COLUMNS = ("t", "command", "stroke", "p_a", "p_b")
PENALTY = 1e12
"""Objective of a parameter set whose simulation fails."""


class CalibrationError(ValueError):
    """A calibration cannot start: the message names the option, file or value."""


# ---------------------------------------------------------------------- data
@dataclass
class Measurement:
    """One measured step response of the stepped cylinder of ``test``."""

    test: str
    t: np.ndarray
    command: np.ndarray
    stroke: np.ndarray
    p_a: np.ndarray
    p_b: np.ndarray

    def write_csv(self, path: Path) -> Path:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for row in zip(self.t, self.command, self.stroke, self.p_a, self.p_b, strict=True):
                w.writerow([repr(float(v)) for v in row])
        return Path(path)


def read_measurement(path: Path, test: str) -> Measurement:
    """The columns of a measured CSV (:data:`COLUMNS`), checked."""
    if test not in STEP_TESTS:
        raise CalibrationError(f"--test {test!r}: expected one of {', '.join(STEP_TESTS)}")
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise CalibrationError(f"--data {path}: cannot read it ({exc.strerror or exc})") \
            from None
    if not rows:
        raise CalibrationError(f"--data {path}: no rows")
    missing = [c for c in COLUMNS if c not in rows[0]]
    if missing:
        raise CalibrationError(f"--data {path}: missing column(s) {', '.join(missing)}; "
                               f"expected {', '.join(COLUMNS)}")
    try:
        cols = {c: np.array([float(r[c]) for r in rows]) for c in COLUMNS}
    except ValueError as exc:
        raise CalibrationError(f"--data {path}: not a number ({exc})") from None
    t = cols["t"]
    if not (np.all(np.isfinite(np.column_stack(list(cols.values()))))
            and np.all(np.diff(t) > 0) and t[0] >= 0):
        raise CalibrationError(f"--data {path}: times must rise from >= 0, all values finite")
    return Measurement(test, t, cols["command"], cols["stroke"], cols["p_a"], cols["p_b"])


# ---------------------------------------------------------------------- the model
def simulate(test: str, t: np.ndarray, command: np.ndarray,
             parameters: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stroke, ``p_a`` and ``p_b`` of the stepped cylinder of ``test`` at the times ``t``,
    the valve getting ``command`` (held from each measured time to the next, through the
    dead-band compensation of eq. B.9 as in :func:`cosim.verify.valve_command`)."""
    from components.controllers import deadband_compensate

    st = STEP_TESTS[test]
    drives, pu, arm = rig_parameters(parameters)
    rig = OpenLoopRig(st.posture.strokes, drives, pu, arm)
    rig.initialize()
    i = st.index
    band = rig.drives[i].params.valve.dead_band
    n = int(math.ceil(t[-1] / rig.h - 1e-9))
    grid = np.arange(n + 1) * rig.h
    held = command[np.clip(np.searchsorted(t, grid + 1e-9, side="right") - 1, 0, len(t) - 1)]
    x, pa, pb = (np.empty(n + 1) for _ in range(3))
    u = [0.0] * 4

    def put(k):
        x[k] = rig.arm.get_state()[i]
        pa[k] = rig.drives[i].p_a
        pb[k] = rig.drives[i].p_b

    put(0)
    for k in range(n):
        u[i] = deadband_compensate(float(held[k]), band)
        rig.step(u)
        put(k + 1)
    return np.interp(t, grid, x), np.interp(t, grid, pa), np.interp(t, grid, pb)


def synthesise(test: str, parameters: dict | None, duration: float, sigma_x: float = 5e-5,
               sigma_p: float = 1e5, resolution: float = 1e-4, seed: int = 0) -> Measurement:
    """A measurement made by the model itself with ``parameters``: the test's step at
    ``t_step``, white noise on stroke (``sigma_x``) and pressures (``sigma_p``), the stroke
    quantised to the sensor ``resolution`` (0.1 mm, section 7.3.3)."""
    st = STEP_TESTS[test]
    t = np.arange(int(round(duration * 1000)) + 1) * 1e-3
    cmd = np.where(t >= st.t_step - 1e-12, st.command, 0.0)
    x, pa, pb = simulate(test, t, cmd, parameters)
    rng = np.random.default_rng(seed)
    x = np.round((x + rng.normal(0, sigma_x, len(t))) / resolution) * resolution
    pa = pa + rng.normal(0, sigma_p, len(t))
    pb = pb + rng.normal(0, sigma_p, len(t))
    return Measurement(test, t, cmd, x, pa, pb)


@dataclass(frozen=True)
class Bound:
    """A fitted parameter ``target`` (``INSTANCE.NAME``) between ``low`` and ``high``."""

    target: str
    low: float
    high: float


def parse_bound(text: str) -> Bound:
    """``INSTANCE.NAME=LOW:HIGH``."""
    target, sep, rng = text.partition("=")
    lo, colon, hi = rng.partition(":")
    try:
        b = Bound(target.strip(), float(lo), float(hi))
    except ValueError:
        b = None
    if not sep or not colon or "." not in target or b is None or not b.high > b.low:
        raise CalibrationError(f"--fit expects INSTANCE.NAME=LOW:HIGH with HIGH > LOW, got "
                               f"{text!r}")
    return b


def _parameters(fixed: dict | None, bounds, theta) -> dict:
    out = {inst: dict(v) for inst, v in (fixed or {}).items()}
    for b, v in zip(bounds, theta, strict=True):
        inst, _, name = b.target.partition(".")
        out.setdefault(inst, {})[name] = float(v)
    return out


@dataclass
class Objective:
    """The reduced chi-square of a parameter vector (picklable: it is the Dask task)."""

    data: Measurement
    bounds: tuple
    fixed: dict = field(default_factory=dict)
    sigma_x: float = 1e-4
    sigma_p: float = 1e5

    def residuals(self, theta) -> np.ndarray:
        d = self.data
        x, pa, pb = simulate(d.test, d.t, d.command, _parameters(self.fixed, self.bounds, theta))
        return np.concatenate([(x - d.stroke) / self.sigma_x, (pa - d.p_a) / self.sigma_p,
                               (pb - d.p_b) / self.sigma_p])

    def __call__(self, theta) -> float:
        try:
            r = self.residuals(theta)
        except Exception:  # a parameter set the models refuse or that blows up
            return PENALTY
        v = float(np.mean(r * r))
        return v if math.isfinite(v) else PENALTY

    @property
    def n(self) -> int:
        return 3 * len(self.data.t)


class DaskMap:
    """The ``workers=`` map of ``differential_evolution``: one Dask task per evaluation, every
    evaluation recorded (each call is one generation, the first the initial population)."""

    def __init__(self, client):
        self.client = client
        self.generations: list[list[tuple[list[float], float]]] = []

    def __call__(self, func, iterable):
        xs = [np.asarray(x, dtype=float) for x in iterable]
        futures = self.client.map(func, xs, pure=False, retries=0)
        ys = self.client.gather(futures)
        self.generations.append([(x.tolist(), float(y)) for x, y in zip(xs, ys, strict=True)])
        return ys


def calibrate(data: Measurement, bounds: list[Bound], out: Path, fixed: dict | None = None,
              sigma_x: float = 1e-4, sigma_p: float = 1e5, maxiter: int = 30,
              popsize: int = 8, seed: int = 0, scheduler: str | None = None,
              workers: int | None = None, tol: float = 1e-3) -> dict:
    """Fit ``bounds`` to ``data`` (see the module docstring); writes and returns the result."""
    from scipy.optimize import differential_evolution

    from .parameters import write_parameter_file
    from .study import DaskExecutor

    if not bounds:
        raise CalibrationError("nothing to fit: give --fit INSTANCE.NAME=LOW:HIGH")
    fixed = dict(fixed or {})
    _parameters(fixed, bounds, [b.low for b in bounds])
    for theta in ([b.low for b in bounds], [b.high for b in bounds]):
        try:                     # names and ranges checked before anything runs
            rig_parameters(_parameters(fixed, bounds, theta))
        except ValueError as exc:
            raise CalibrationError(f"--fit: {exc}") from None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    objective = Objective(data, tuple(bounds), fixed, sigma_x, sigma_p)
    t0 = time.perf_counter()
    with DaskExecutor(scheduler, workers) as ex:
        dmap = DaskMap(ex.client)
        res = differential_evolution(objective, [(b.low, b.high) for b in bounds],
                                     workers=dmap, updating="deferred", maxiter=maxiter,
                                     popsize=popsize, seed=seed, tol=tol, polish=False,
                                     init="sobol")
        best = np.asarray(res.x, dtype=float)
        f_best = float(res.fun)
        # identifiability: +-5 % on each parameter alone, evaluated on the cluster
        probes = []
        for j in range(len(bounds)):
            for s in (0.95, 1.05):
                th = best.copy()
                th[j] *= s
                probes.append(th)
        f_probe = dmap(objective, probes)
        dmap.generations.pop()
    wall = time.perf_counter() - t0
    history, running = [], math.inf
    for g, evals in enumerate(dmap.generations):
        i = int(np.argmin([f for _, f in evals]))
        if evals[i][1] < running:
            running, x_run = evals[i][1], evals[i][0]
        history.append({"generation": g, "evaluations": len(evals), "best": running,
                        "x": x_run})
    fitted = {}
    for j, b in enumerate(bounds):
        d_chi2 = [(f_probe[2 * j + k] - f_best) * objective.n for k in (0, 1)]
        ident = min(d_chi2) > 4.0
        on_bound = min(best[j] - b.low, b.high - best[j]) < 1e-3 * (b.high - b.low)
        entry = {"value": float(best[j]), "low": b.low, "high": b.high,
                 "delta_chi2_minus_5pct": d_chi2[0], "delta_chi2_plus_5pct": d_chi2[1],
                 "identifiable": bool(ident and not on_bound)}
        if not ident:
            entry["reason"] = (f"changing it by -5 % / +5 % changes the chi-square sum by "
                               f"{d_chi2[0]:+.3g} / {d_chi2[1]:+.3g} (not both above 4, the "
                               "noise's 2 sigma): this step response does not determine it "
                               "to 5 %")
        elif on_bound:
            entry["reason"] = "the fit ends on its bound: widen the bounds"
        fitted[b.target] = entry
    doc = {"test": data.test, "samples": len(data.t), "sigma_x_m": sigma_x,
           "sigma_p_pa": sigma_p, "objective": "reduced chi-square of stroke, p_a, p_b",
           "best": f_best, "evaluations": sum(len(g) for g in dmap.generations),
           "generations": len(dmap.generations), "converged": bool(res.success),
           "message": str(res.message), "wall_time_s": wall, "fixed": fixed,
           "fitted": fitted, "history": history}
    (out / "calibration.json").write_text(json.dumps(doc, indent=2) + "\n")
    with open(out / "history.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["generation", "evaluations", "best", *[b.target for b in bounds]])
        for h in history:
            w.writerow([h["generation"], h["evaluations"], repr(h["best"]), *h["x"]])
    write_parameter_file(out / "fitted.toml", _parameters(fixed, bounds, best),
                         f"fitted by python -m cosim calibrate to the {data.test} step test\n"
                         f"reduced chi-square {f_best:.4g}")
    _plot_fit(objective, best, out / "fit.png")
    return doc


def _plot_fit(objective: Objective, best, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = objective.data
    x, pa, pb = simulate(d.test, d.t, d.command, _parameters(objective.fixed,
                                                               objective.bounds, best))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a1.plot(d.t, d.stroke * 1e3, ".", ms=1, label="measured")
    a1.plot(d.t, x * 1e3, label="fitted")
    a1.set_ylabel(f"{d.test} stroke [mm]")
    a1.legend()
    a2.plot(d.t, d.p_a * 1e-5, ".", ms=1, label="p_a measured")
    a2.plot(d.t, pa * 1e-5, label="p_a fitted")
    a2.plot(d.t, d.p_b * 1e-5, ".", ms=1, label="p_b measured")
    a2.plot(d.t, pb * 1e-5, label="p_b fitted")
    a2.set_ylabel("pressure [bar]")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_calibration(doc: dict) -> str:
    lines = [f"{doc['test']} step test, {doc['samples']} samples: reduced chi-square "
             f"{doc['best']:.4g} after {doc['evaluations']} evaluations in "
             f"{doc['generations']} generations ({doc['wall_time_s']:.0f} s)", "",
             "| parameter | fitted | bounds | identifiable |", "|---|---|---|---|"]
    for name, e in doc["fitted"].items():
        ok = "yes" if e["identifiable"] else f"no: {e['reason']}"
        lines.append(f"| {name} | {e['value']:.6g} | {e['low']:.6g} to {e['high']:.6g} | "
                     f"{ok} |")
    return "\n".join(lines)


def calibrate_command(args) -> int:
    """``python -m cosim calibrate`` (see :mod:`cosim.cli`)."""
    import sys

    from .parameters import ParameterFileError, collect

    try:
        data = read_measurement(args.data, args.test)
        bounds = [parse_bound(b) for b in args.fit]
        fixed = collect(args.params, args.assignments)
        if not (args.sigma_x > 0 and args.sigma_p > 0):
            raise CalibrationError("--sigma-x and --sigma-p must be > 0")
        doc = calibrate(data, bounds, args.out, fixed, args.sigma_x, args.sigma_p,
                        args.maxiter, args.popsize, args.seed, args.scheduler, args.workers)
    except (CalibrationError, ParameterFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_calibration(doc))
    print(f"\nwritten {(Path(args.out) / 'calibration.json').resolve()} and fitted.toml "
          "(python -m cosim campaign --params fitted.toml)")
    return 0
