"""``python -m cosim calibrate``: fit model parameters to measured step responses (Appendix C).

The thesis estimates the friction and mass parameters it cannot measure by differential
evolution (Appendix C, eq. C.1): steps of one link's valve on the rig, the same steps on the
model, and the parameters that minimise the squared difference of the strokes, each searched
within ``x_n +- alpha_n %`` of an assumed value (eq. C.2, Tables C.1-C.3). This module is that
scheme as a tool:

- **Data** (:class:`Measured`): a CSV with the time ``t`` (s), the link's valve command
  ``command`` (%, the control signal before the dead-band compensation, as the thesis' Uref),
  the stroke ``x`` (m) and, if measured, the chamber pressures ``p_a``/``p_b`` (Pa). The
  columns of ``python -m cosim verify``'s series (``x_<link>``, ``p_a_<link>``, ...) are read
  too. The samples are brought onto the 1 ms grid of the model: the command held from each
  sample on, stroke and pressures interpolated.
- **Model** (:func:`simulate`): the open-loop rig of the step tests
  (:class:`cosim.apps.verify.OpenLoopRig`: power unit, four drives and arm of ``components/`` at the
  1 ms coupling step, the section 3.2 command delays), started at rest in the link's posture,
  the measured command on the link's valve, every other valve closed. Fast (about 0.25 s per
  simulated 1.5 s) - the full co-simulation is not needed for an open-loop step.
- **Objective** (:class:`Objective`, eq. C.1 with weights): the mean of the squared residuals
  of the stroke over its noise ``noise_x`` and, when the data has pressures, of both chamber
  pressures over ``noise_p`` times ``weight_pressure``. The stroke alone is the thesis'
  choice; the pressures carry the friction forces much more clearly (a flow-controlled drive
  moves at the speed its valve sets, whatever the friction) and are used by default.
- **Search** (:func:`calibrate`): :func:`scipy.optimize.differential_evolution` over the
  parameters to fit (settings of :mod:`components.parameters.settings`, named as on the command
  line, ``arm.b_dipper``), their ranges by default eq. C.2 with Tables C.1-C.3
  (:func:`default_range`). Each generation's population is evaluated through ``workers``: any
  map-like callable, by default a Dask cluster (:func:`dask_map`; a ``LocalCluster`` of one
  worker process per core, or an existing scheduler), so the thesis' "several cpu kernels on
  one computer and even several computers" is an option, not a rewrite.
- **Identifiability** (:func:`identifiability`): at the optimum, each parameter is moved by
  :data:`IDENTIFIABLE` (5 %) of its value; when that raises chi-square by less than the noise
  explains or than the objective's own roughness (the friction's stick-slip makes it
  discontinuous on small scales, as Appendix C warns of laboratory data), or the parameter is
  strongly correlated with another (Gauss-Newton covariance from the same evaluations), it is
  named non-identifiable with that reason: the data do not determine it, whatever value the
  search returned.

Output (:func:`write_outputs`): ``fitted.toml`` (a parameter file the campaign, ``run``,
``verify`` and ``build`` accept), ``history.csv`` (every evaluation: generation, objective,
parameters), ``calibration.json`` (fitted values, ranges, objective, identifiability) and
``fit.png`` (measured against the model with the start and the fitted values) and
``convergence.png``.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from components.controllers import deadband_compensate
from components.errors import ParameterError
from components.parameters.names import CYLINDERS
from components.parameters.settings import ARM_SETTINGS, DRIVE_SETTINGS
from cosim.core.system import STEP_SIZE

BAR = 1e5
NOISE_X = 0.1e-3 / math.sqrt(12.0)
"""Default stroke noise (m): the quantisation of the rig's 0.1 mm position sensors
(section 7.3.3), whose error is uniform within one step."""
NOISE_P = 0.5 * BAR
"""Default pressure noise (Pa): the order of the ripple on the rig's pressure transducers."""
IDENTIFIABLE = 0.05
"""A fitted parameter counts as identified when moving it by this fraction of its value
changes the fit by more than the noise explains."""
ROUGHNESS_PROBE = 0.005
"""Relative size of the random changes that measure the objective's small-scale roughness."""
CORRELATED = 0.98
"""Parameters whose estimates correlate beyond this are named as determined only together."""
PENALTY = 1e12
"""Objective of a parameter set whose simulation fails (non-finite or out of range)."""

# Appendix C: the assumed value x_n and the search range alpha_n (%) of eq. C.2 for each
# parameter the thesis fitted (Tables C.1 bucket, C.2 dipper and boom, C.3 extender). The
# extender's mass m3 follows from the weighed total (eq. C.3) in the thesis; here it gets the
# dipper's 15 % around its present value.
TABLE_C: dict[str, tuple[float | None, float, str]] = {
    "mass_bucket": (216.0, 20.0, "Table C.1 (m4)"),
    "b_bucket": (25000.0, 50.0, "Table C.1"),
    "fc_bucket": (100.0, 50.0, "Table C.1"),
    "fs_bucket": (3000.0, 50.0, "Table C.1"),
    "c1_bucket": (0.01, 95.0, "Table C.1"),
    "mass_boom": (474.0, 10.0, "Table C.2 (m1)"),
    "mass_dipper": (278.0, 15.0, "Table C.2 (m2)"),
    "mass_extender": (None, 15.0, "eq. C.3 (m3 from the weighed total; 15 % as m2)"),
    "b_boom": (2000.0, 50.0, "Table C.2"),
    "fc_boom": (1500.0, 50.0, "Table C.2"),
    "fs_boom": (20000.0, 50.0, "Table C.2"),
    "c1_boom": (0.01, 95.0, "Table C.2"),
    "b_dipper": (80000.0, 50.0, "Table C.2"),
    "fc_dipper": (141.0, 50.0, "Table C.2"),
    "fs_dipper": (14000.0, 50.0, "Table C.2"),
    "c1_dipper": (0.01, 95.0, "Table C.2"),
    "b_extender": (20000.0, 50.0, "Table C.3"),
    "fc_extender": (4000.0, 50.0, "Table C.3"),
    "fs_extender": (1500.0, 50.0, "Table C.3"),
    "c1_extender": (0.05, 95.0, "Table C.3"),
}


class CalibrationError(ValueError):
    """Bad data or options for a calibration; the message names the file, column or option."""


# ---------------------------------------------------------------------------- data
@dataclass
class Measured:
    """Measured step responses of one link on the model's 1 ms grid (SI units, command %)."""

    link: str
    t: np.ndarray
    command: np.ndarray
    x: np.ndarray
    p_a: np.ndarray | None = None
    p_b: np.ndarray | None = None
    source: str = ""

    @property
    def has_pressures(self) -> bool:
        return self.p_a is not None and self.p_b is not None

    @classmethod
    def read_csv(cls, path: str | Path, link: str) -> Measured:
        """Read ``path`` (columns ``t, command, x[, p_a, p_b]`` or ``x_<link>`` etc.)."""
        _check_link(link)
        path = Path(path)
        try:
            with open(path, newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise CalibrationError(f"--data {path}: cannot read it ({exc.strerror or exc})") \
                from None
        if len(rows) < 3:
            raise CalibrationError(f"--data {path}: needs a header and at least two rows")
        header = [h.strip() for h in rows[0]]

        def column(*names, required=True):
            for n in names:
                if n in header:
                    j = header.index(n)
                    out = np.empty(len(rows) - 1)
                    for i, row in enumerate(rows[1:]):
                        try:
                            out[i] = float(row[j])
                        except (ValueError, IndexError):
                            raise CalibrationError(
                                f"--data {path}: row {i + 2}, column {n!r}: not a number "
                                f"({row[j] if j < len(row) else 'missing'!r})") from None
                        if not math.isfinite(out[i]):
                            raise CalibrationError(
                                f"--data {path}: row {i + 2}, column {n!r}: {out[i]!r} is not "
                                "finite")
                    return out
            if required:
                raise CalibrationError(f"--data {path}: no column {' or '.join(map(repr, names))}"
                                       f" (columns: {', '.join(header)})")
            return None

        t = column("t")
        cmd = column(f"command_{link}", "command")
        x = column(f"x_{link}", "x")
        p_a = column(f"p_a_{link}", "p_a", required=False)
        p_b = column(f"p_b_{link}", "p_b", required=False)
        if (p_a is None) != (p_b is None):
            raise CalibrationError(f"--data {path}: give both chamber pressures or neither")
        if not np.all(np.diff(t) > 0):
            i = int(np.argmin(np.diff(t) > 0))
            raise CalibrationError(f"--data {path}: time must increase; row {i + 3} has "
                                   f"t = {t[i + 1]!r} after {t[i]!r}")
        return cls.on_grid(link, t, cmd, x, p_a, p_b, source=str(path))

    @classmethod
    def on_grid(cls, link, t, command, x, p_a=None, p_b=None, source="") -> Measured:
        """Resample onto the 1 ms grid from ``t[0]``: the command held, the rest linear."""
        _check_link(link)
        t = np.asarray(t, float)
        n = int(math.floor((t[-1] - t[0]) / STEP_SIZE + 1e-9)) + 1
        grid = t[0] + np.arange(n) * STEP_SIZE
        held = np.asarray(command, float)[np.searchsorted(t, grid + 1e-12, side="right") - 1]

        def lin(y):
            return None if y is None else np.interp(grid, t, np.asarray(y, float))

        return cls(link, grid - grid[0], held, lin(x), lin(p_a), lin(p_b), source)

    def write_csv(self, path: str | Path) -> Path:
        from .verify import write_columns

        cols = {"t": self.t, "command": self.command, "x": self.x}
        if self.has_pressures:
            cols.update(p_a=self.p_a, p_b=self.p_b)
        return write_columns(path, cols)


def _check_link(link: str) -> None:
    if link not in CYLINDERS:
        raise CalibrationError(f"--link must be one of {', '.join(CYLINDERS)}, got {link!r}")


def default_posture(link: str) -> tuple[float, float, float, float]:
    """The arm posture of the link's section 3.2 step test (:data:`cosim.apps.verify.POSTURES`)."""
    from .verify import POSTURES

    _check_link(link)
    return tuple(POSTURES[link].strokes)


# ---------------------------------------------------------------------------- model
def simulate(link: str, command: np.ndarray, parameters: dict | None = None,
             x0: Sequence[float] | None = None) -> dict[str, np.ndarray]:
    """The open-loop rig with ``command`` (%, one value per 1 ms from t = 0) on the link's valve.

    Returns the link's ``x``, ``p_a``, ``p_b`` at the grid times (row 0: the rest state).
    Raises :class:`FloatingPointError` or :class:`ValueError` when the model fails.
    """
    from .verify import OpenLoopRig, rig_parameters

    i = CYLINDERS.index(link)
    drives, pu, arm = rig_parameters(parameters)
    rig = OpenLoopRig(default_posture(link) if x0 is None else tuple(x0), drives, pu, arm)
    rig.initialize()
    band = rig.drives[i].params.valve.dead_band
    n = len(command)
    out = np.empty((n, 3))
    d = rig.drives[i]
    u = [0.0] * 4
    out[0] = (rig.arm.get_state()[i], d.p_a, d.p_b)
    for k in range(n - 1):
        u[i] = deadband_compensate(float(command[k]), band)
        rig.step(u)
        out[k + 1] = (rig.arm.get_state()[i], d.p_a, d.p_b)
    if not np.all(np.isfinite(out)):
        raise FloatingPointError("the simulation became non-finite")
    return {"x": out[:, 0], "p_a": out[:, 1], "p_b": out[:, 2]}


def synthetic(link: str, parameters: dict | None = None, duration: float | None = None,
              noise_p: float = NOISE_P, resolution: float = 0.1e-3, seed: int = 0,
              x0=None, steps: Sequence[tuple[float, float]] | None = None) -> Measured:
    """Step responses made by the model (known ``parameters``) with the rig's imperfections:
    strokes quantised to ``resolution``, pressures with Gaussian noise ``noise_p``.

    The command is four steps, as the thesis used per link: the link's section 3.2 step
    (:data:`cosim.apps.verify.STEP_TESTS`) for 0.5 s, rest, 60 % of it the other way for 0.4 s,
    rest - so the stroke stays inside the cylinder from the test posture. ``steps``: other
    ``(time, fraction of that step)`` pairs, each held until the next.
    """
    from .verify import STEP_TESTS

    c = STEP_TESTS[link].command
    steps = [(0.1, 1.0), (0.6, 0.0), (0.9, -0.6), (1.3, 0.0)] if steps is None else steps
    steps = [(float(t0), c * float(f)) for t0, f in steps]
    duration = 1.6 if duration is None else float(duration)
    n = int(round(duration / STEP_SIZE)) + 1
    t = np.arange(n) * STEP_SIZE
    cmd = np.zeros(n)
    for t0, value in steps:
        cmd[t >= t0 - 1e-12] = value
    y = simulate(link, cmd, parameters, x0)
    rng = np.random.default_rng(seed)
    x = np.round(y["x"] / resolution) * resolution if resolution > 0 else y["x"]
    return Measured(link, t, cmd, x, y["p_a"] + rng.normal(0.0, noise_p, n),
                    y["p_b"] + rng.normal(0.0, noise_p, n), source="synthetic")


# ---------------------------------------------------------------------------- objective
def parse_fit(items: Sequence[str], link: str, fixed: dict | None = None) -> dict:
    """``INSTANCE.NAME`` or ``INSTANCE.NAME=LO:HI`` -> ``{"arm.b_dipper": (lo, hi)}``;
    no items: the link's Appendix C parameters (friction and mass) with their ranges."""
    _check_link(link)
    if not items:
        items = [f"arm.{k}_{link}" for k in ("b", "fc", "fs", "c1", "mass")]
    out = {}
    for item in items:
        target, sep, rng = item.partition("=")
        inst, dot, name = target.strip().partition(".")
        if not dot:
            raise CalibrationError(f"--fit expects INSTANCE.NAME or INSTANCE.NAME=LO:HI, got "
                                   f"{item!r}")
        current = _current_value(inst, name, fixed)
        if sep:
            lo_text, colon, hi_text = rng.partition(":")
            try:
                lo, hi = float(lo_text), float(hi_text)
            except ValueError:
                lo = hi = math.nan
            if not colon or not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise CalibrationError(f"--fit {item}: the range must be LO:HI with LO < HI")
        else:
            lo, hi = default_range(name, current)
        out[f"{inst}.{name}"] = (lo, hi)
    return out


def _current_value(inst: str, name: str, fixed: dict | None) -> float:
    from cosim.core.system import expand_groups

    table = ARM_SETTINGS if inst == "arm" else DRIVE_SETTINGS if inst in CYLINDERS else None
    if table is None:
        raise CalibrationError(f"--fit {inst}.{name}: the open-loop rig fits settings of "
                               f"arm and the drives ({', '.join(CYLINDERS)})")
    if name not in table:
        raise CalibrationError(f"--fit {inst}.{name}: {inst} has no setting {name!r}; "
                               f"settings: {', '.join(table)}")
    setting = table[name]
    if not isinstance(setting.default, float):
        raise CalibrationError(f"--fit {inst}.{name}: only real settings can be fitted")
    value = expand_groups(fixed or {}).get(inst, {}).get(name, setting.default)
    return float(value)


def default_range(name: str, value: float) -> tuple[float, float]:
    """Eq. C.2 with Tables C.1-C.3: ``x_n (1 +- alpha_n/100)``, widened to hold ``value``
    (the thesis' own fitted values lie outside some of its ranges: boom B 19722 against
    2000 +- 50 %, bucket c1 0.05 against 0.01 +- 95 %); other settings: +-50 % of ``value``."""
    assumed, alpha, _ = TABLE_C.get(name, (None, 50.0, ""))
    base = value if assumed is None else assumed
    lo, hi = base * (1 - alpha / 100), base * (1 + alpha / 100)
    lo, hi = min(lo, value), max(hi, value)
    if hi <= lo:
        raise CalibrationError(f"--fit {name}: no default range around {value!r}; give "
                               f"{name}=LO:HI")
    return lo, hi


def _nest(names: Sequence[str], values, fixed: dict | None) -> dict:
    from cosim.core.parameters import with_values
    from cosim.core.system import expand_groups

    return with_values(expand_groups(fixed or {}),
                       [(n, float(v)) for n, v in zip(names, values, strict=True)])


@dataclass
class Objective:
    """Eq. C.1 with weights: mean squared residual of stroke and (optionally) pressures.

    Callable on a parameter vector (the order of ``names``); picklable, so the evaluations of a
    generation can run on other processes and machines.
    """

    data: Measured
    names: tuple[str, ...]
    fixed: dict = field(default_factory=dict)
    x0: tuple | None = None
    noise_x: float = NOISE_X
    noise_p: float = NOISE_P
    weight_pressure: float = 1.0

    def residuals(self, values) -> np.ndarray:
        y = simulate(self.data.link, self.data.command, _nest(self.names, values, self.fixed),
                     self.x0)
        parts = [(y["x"] - self.data.x) / self.noise_x]
        if self.data.has_pressures and self.weight_pressure > 0:
            w = math.sqrt(self.weight_pressure) / self.noise_p
            parts += [(y["p_a"] - self.data.p_a) * w, (y["p_b"] - self.data.p_b) * w]
        return np.concatenate(parts)

    def __call__(self, values) -> float:
        try:
            r = self.residuals(values)
        except (FloatingPointError, ValueError, ArithmeticError, ParameterError):
            return PENALTY
        j = float(np.mean(r * r))
        return j if math.isfinite(j) else PENALTY


# ---------------------------------------------------------------------------- workers
def _require_dask() -> None:
    if importlib.util.find_spec("distributed") is None:
        raise CalibrationError("the Dask cluster needs dask.distributed: pip install "
                               "'backhoe-cosim[study]' (or --workers 0 to evaluate here)")


@contextmanager
def dask_map(scheduler: str | None = None, workers: int | None = None):
    """A map-like callable that evaluates on a Dask cluster: the scheduler at ``scheduler``
    (``tcp://HOST:PORT``), or a ``LocalCluster`` of ``workers`` processes (default: one per
    core), shut down on exit - the executor of the studies
    (:class:`cosim.apps.study.DaskExecutor`). Each task is one objective evaluation; none is
    retried."""
    _require_dask()
    from .study import DaskExecutor

    with DaskExecutor(scheduler, workers) as ex:
        yield lambda func, iterable: ex.map(func, list(iterable))


class _Recorder:
    """Wraps the map: keeps every evaluation (generation, values, objective) in the client."""

    def __init__(self, mapper: Callable, progress: Callable | None = None):
        self.mapper = mapper
        self.progress = progress
        self.evaluations: list[tuple[int, list[float], float]] = []
        self.generation = 0

    def __call__(self, func, iterable):
        xs = [np.asarray(x, float) for x in iterable]
        fs = list(self.mapper(func, xs))
        for x, f in zip(xs, fs, strict=True):
            self.evaluations.append((self.generation, x.tolist(), float(f)))
        if self.progress is not None:
            self.progress(self.generation, min(fs) if fs else math.nan)
        self.generation += 1
        return fs


# ---------------------------------------------------------------------------- search
@dataclass
class Calibration:
    """The outcome of :func:`calibrate`."""

    link: str
    names: tuple[str, ...]
    ranges: dict[str, tuple[float, float]]
    start: dict[str, float]
    fitted: dict[str, float]
    objective: float
    objective_start: float
    evaluations: list = field(repr=False)
    identifiability: dict = field(default_factory=dict)
    message: str = ""
    settings: dict = field(default_factory=dict)

    def parameters(self, fixed: dict | None = None) -> dict:
        """Fixed parameters plus the fitted ones, as ``{instance: {name: value}}``."""
        return _nest(self.names, [self.fitted[n] for n in self.names], fixed)


def calibrate(data: Measured, fit: dict[str, tuple[float, float]], fixed: dict | None = None,
              x0=None, noise_x: float = NOISE_X, noise_p: float = NOISE_P,
              weight_pressure: float = 1.0, popsize: int = 10, maxiter: int = 30,
              tol: float = 1e-3, seed: int | None = 0, workers: Callable | None = None,
              progress: Callable | None = None, check_identifiability: bool = True
              ) -> Calibration:
    """Differential evolution of ``fit`` (``{"arm.b_dipper": (lo, hi)}``) against ``data``.

    ``workers`` is the map-like callable that evaluates each generation (default: the
    built-in ``map``, here); :func:`dask_map` gives a Dask cluster's. ``fixed`` holds the
    parameters that are not fitted (``--set``/``--params``).
    """
    from scipy.optimize import differential_evolution

    if not fit:
        raise CalibrationError("nothing to fit")
    names = tuple(fit)
    bounds = [fit[n] for n in names]
    obj = Objective(data, names, fixed or {}, None if x0 is None else tuple(x0), noise_x,
                    noise_p, weight_pressure)
    start = {n: _current_value(*n.split(".", 1), fixed) for n in names}
    j_start = obj([start[n] for n in names])
    rec = _Recorder(workers or map, progress)
    # the start values join the first population when they lie in the ranges, so the fit is
    # never worse than where it started
    x_start = [start[n] for n in names]
    inside = all(lo <= v <= hi for v, (lo, hi) in zip(x_start, bounds, strict=True))
    res = differential_evolution(obj, bounds, workers=rec, updating="deferred", popsize=popsize,
                                 maxiter=maxiter, tol=tol, seed=seed, polish=False, init="sobol",
                                 x0=x_start if inside else None)
    fitted = {n: float(v) for n, v in zip(names, res.x, strict=True)}
    cal = Calibration(data.link, names, dict(fit), start, fitted, float(res.fun), j_start,
                      rec.evaluations, message=str(res.message),
                      settings={"noise_x": noise_x, "noise_p": noise_p,
                                "weight_pressure": weight_pressure, "popsize": popsize,
                                "maxiter": maxiter, "tol": tol, "seed": seed,
                                "generations": rec.generation, "evaluations": len(rec.evaluations)})
    if check_identifiability:
        cal.identifiability = identifiability(obj, res.x, bounds, workers or map)
    return cal


def identifiability(obj: Objective, x, bounds, workers: Callable = map,
                    step: float = IDENTIFIABLE, jitter: float = ROUGHNESS_PROBE,
                    seed: int = 0) -> dict:
    """Whether the data determine each fitted parameter (see the module docstring).

    Each parameter is moved by ``step`` of its value (of its range when the value is 0), the
    others held: the residuals being normalised by their noise, the change of ``sum(r^2)``
    is the rise of chi-square. The objective is rough on small scales - the friction model's
    stick-slip traps the rest pressures at an instant of the 1 ms grid that a tiny change
    moves - so a rise counts only when it stands out of that roughness: the threshold is the
    larger of the 95 % quantile of chi-square with one degree of freedom (3.84, scaled by
    ``J*`` when the fit is worse than the noise) and three times the RMS change of chi-square
    under random changes of all parameters by ``jitter`` of their values. A parameter is
    identified when both of its rises exceed the threshold. From the same evaluations the
    Gauss-Newton covariance gives the correlations: two parameters correlated beyond
    :data:`CORRELATED` are named as determined only together.
    """
    x = np.asarray(x, float)
    names = obj.names
    n = len(names)
    scale = np.array([abs(v) if v != 0 else hi - lo for v, (lo, hi) in zip(x, bounds,
                                                                            strict=True)])
    lows = np.array([lo for lo, _ in bounds])
    highs = np.array([hi for _, hi in bounds])
    points = []
    for i in range(n):
        for s in (+1.0, -1.0):
            p = x.copy()
            p[i] = min(max(p[i] + s * step * scale[i], lows[i]), highs[i])
            points.append(p)
    rng = np.random.default_rng(seed)
    probes = [np.clip(x + jitter * scale * rng.uniform(-1.0, 1.0, n), lows, highs)
              for _ in range(max(4, n + 2))]
    res = []
    for r in workers(_ResidualsAt(obj), [x, *points, *probes]):
        res.append(None if r is None else np.asarray(r, float))
    r0 = res[0]
    if r0 is None:
        raise CalibrationError("the model fails at the fitted parameters")
    m = r0.size
    chi0 = float(r0 @ r0)
    j0 = chi0 / m
    wobble = [float(r @ r) - chi0 for r in res[1 + 2 * n:] if r is not None]
    roughness = math.sqrt(float(np.mean(np.square(wobble)))) if wobble else 0.0
    threshold = max(3.84 * max(1.0, j0), 3.0 * roughness)
    jac = np.zeros((m, n))
    out = {}
    for i, name in enumerate(names):
        rp, rm = res[1 + 2 * i], res[2 + 2 * i]
        rises = [math.inf if r is None else float(r @ r) - chi0 for r in (rp, rm)]
        dx = points[2 * i][i] - points[2 * i + 1][i]
        if rp is not None and rm is not None and dx != 0:
            jac[:, i] = (rp - rm) / dx
        out[name] = {"value": float(x[i]), "chi2_rise": rises, "threshold": threshold,
                     "roughness": roughness, "step": step}
    info = jac.T @ jac
    try:
        cov = np.linalg.inv(info)
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
        if not np.all(np.isfinite(corr)):
            raise np.linalg.LinAlgError
    except (np.linalg.LinAlgError, FloatingPointError):
        corr = None
    for i, name in enumerate(names):
        e = out[name]
        low = min(e["chi2_rise"])
        if corr is not None and n > 1:
            c = corr[i].copy()
            c[i] = 0.0
            k = int(np.argmax(np.abs(c)))
            e.update(most_correlated=names[k], correlation=float(c[k]))
        if low <= threshold:
            e.update(identified=False, reason=(
                f"moving it by {step:.0%} changes chi-square by only {low:+.3g}, within the "
                f"noise and the objective's roughness ({threshold:.3g}): the responses hardly "
                "depend on it"))
        elif corr is not None and n > 1 and abs(e["correlation"]) > CORRELATED:
            e.update(identified=False, reason=(
                f"determined only together with {e['most_correlated']} (correlation "
                f"{e['correlation']:+.3f}): the data fix a combination of the two"))
        else:
            e.update(identified=True, reason=(
                f"moving it by {step:.0%} raises chi-square by {low:.3g} or more, beyond the "
                f"noise and the objective's roughness ({threshold:.3g})"))
    return out


@dataclass
class _ResidualsAt:
    obj: Objective

    def __call__(self, values):
        try:
            return self.obj.residuals(values)
        except (FloatingPointError, ValueError, ArithmeticError, ParameterError):
            return None


# ---------------------------------------------------------------------------- outputs
def write_outputs(cal: Calibration, data: Measured, out: Path, fixed: dict | None = None,
                  x0=None) -> list[Path]:
    """``fitted.toml``, ``history.csv``, ``calibration.json``, ``fit.png``, ``convergence.png``."""
    from cosim.core.parameters import write_parameter_file

    out = Path(out)
    files = []
    params = cal.parameters(fixed)
    files.append(write_parameter_file(
        out / "fitted.toml", params,
        header=(f"python -m cosim calibrate, link {cal.link}, data {data.source}\n"
                f"objective {cal.objective:.6g} (start {cal.objective_start:.6g})")))
    with open(out / "history.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["evaluation", "generation", "objective", *cal.names])
        for k, (g, xs, f) in enumerate(cal.evaluations):
            w.writerow([k, g, f, *xs])
    files.append(out / "history.csv")
    doc = {"link": cal.link, "data": data.source, "fitted": cal.fitted, "start": cal.start,
           "ranges": {k: list(v) for k, v in cal.ranges.items()}, "objective": cal.objective,
           "objective_start": cal.objective_start, "message": cal.message,
           "identifiability": cal.identifiability, "settings": cal.settings,
           "fixed": fixed or {}}
    (out / "calibration.json").write_text(json.dumps(doc, indent=2) + "\n")
    files.append(out / "calibration.json")
    files += plot_fit(cal, data, out, fixed, x0)
    return files


def plot_fit(cal: Calibration, data: Measured, out: Path, fixed=None, x0=None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = simulate(cal.link, data.command, _nest(cal.names, [cal.start[n] for n in cal.names],
                                                   fixed), x0)
    fitted = simulate(cal.link, data.command, cal.parameters(fixed), x0)
    panels = [("x", 1e3, "stroke [mm]")]
    if data.has_pressures:
        panels += [("p_a", 1 / BAR, "p_A [bar]"), ("p_b", 1 / BAR, "p_B [bar]")]
    fig, axes = plt.subplots(len(panels) + 1, 1, figsize=(9, 2.2 * (len(panels) + 1)),
                             sharex=True)
    axes[0].plot(data.t, data.command, "k", lw=1)
    axes[0].set_ylabel("command [%]")
    axes[0].set_title(f"calibration of the {cal.link} link: measured, start and fitted")
    for ax, (key, scale, label) in zip(axes[1:], panels, strict=True):
        ax.plot(data.t, getattr(data, key) * scale, color="0.6", lw=1, label="measured")
        ax.plot(data.t, start[key] * scale, "b--", lw=1, label="start values")
        ax.plot(data.t, fitted[key] * scale, "r", lw=1, label="fitted")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "fit.png", dpi=110)
    plt.close(fig)
    gens = {}
    for g, _, f in cal.evaluations:
        gens[g] = min(gens.get(g, math.inf), f)
    best = np.minimum.accumulate([gens[g] for g in sorted(gens)])
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.semilogy(sorted(gens), best, "k.-")
    ax.set_xlabel("generation")
    ax.set_ylabel("best objective")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "convergence.png", dpi=110)
    plt.close(fig)
    return [out / "fit.png", out / "convergence.png"]


def format_table(cal: Calibration) -> str:
    lines = ["| parameter | start | fitted | range | identified | why |",
             "|---|---|---|---|---|---|"]
    for n in cal.names:
        lo, hi = cal.ranges[n]
        ident = cal.identifiability.get(n, {})
        ok = {True: "yes", False: "no"}.get(ident.get("identified"), "-")
        lines.append(f"| {n} | {cal.start[n]:.5g} | {cal.fitted[n]:.5g} | [{lo:.4g}, {hi:.4g}] "
                     f"| {ok} | {ident.get('reason', '')} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- command

def add_arguments(sp) -> None:
    """``python -m cosim calibrate``: fit friction and mass parameters of one link to measured
    step responses (Appendix C)."""
    from pathlib import Path

    from components.parameters.names import CYLINDERS

    from .options import parameter_options

    sp.add_argument("--link", choices=CYLINDERS, required=True,
                    help="the link whose valve was stepped")
    sp.add_argument("--data", type=Path, default=None, metavar="CSV",
                    help="measured responses: columns t [s], command [%%], x [m] and optionally "
                         "p_a, p_b [Pa] (or x_<link>, p_a_<link>, ... as verify writes them)")
    sp.add_argument("--fit", action="append", default=[], metavar="INSTANCE.NAME[=LO:HI]",
                    help="a parameter to fit, with its range (default range: eq. C.2 with "
                         "Tables C.1-C.3); repeatable; default: the link's friction b, fc, fs, "
                         "c1 and mass")
    sp.add_argument("--x0", default=None, metavar="XB,XD,XE,XK",
                    help="strokes of boom, dipper, extender, bucket at the start in m "
                         "(default: the link's section 3.2 test posture)")
    sp.add_argument("--out", type=Path, default=Path("calibration"),
                    help="folder for fitted.toml, history.csv, calibration.json and the "
                         "figures (default: %(default)s)")
    sp.add_argument("--noise-x", type=float, default=NOISE_X, metavar="M",
                    help="stroke noise the residuals are divided by (default: 0.1 mm "
                         "quantisation, %(default).3g m)")
    sp.add_argument("--noise-p", type=float, default=NOISE_P, metavar="PA",
                    help="pressure noise the residuals are divided by (default: %(default)g Pa)")
    sp.add_argument("--weight-pressure", type=float, default=1.0, metavar="W",
                    help="weight of the pressures against the stroke; 0: the stroke alone, "
                         "as eq. C.1 (default: %(default)g)")
    sp.add_argument("--popsize", type=int, default=10,
                    help="population per parameter (default: %(default)s)")
    sp.add_argument("--maxiter", type=int, default=30,
                    help="most generations (default: %(default)s)")
    sp.add_argument("--tol", type=float, default=1e-3,
                    help="relative convergence tolerance (default: %(default)g)")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    sp.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="evaluate on this Dask scheduler's workers")
    sp.add_argument("--workers", type=int, default=None,
                    help="processes of the local Dask cluster (default: one per core; 0: "
                         "evaluate in this process, no Dask)")
    sp.add_argument("--synthetic", type=Path, default=None, metavar="CSV",
                    help="instead of fitting: write step responses made by the model with the "
                         "--set/--params values (quantised strokes, noisy pressures) to CSV")
    sp.add_argument("--no-progress", action="store_true", help="no per-generation lines")
    parameter_options(sp)


def command(args) -> int:
    """The ``calibrate`` subcommand: exit 0, or 2 for bad data or options (named)."""
    from cosim.core.parameters import ParameterFileError, collect

    from .verify import check_out_dir, rig_parameters

    try:
        workers = 0 if args.workers is None else args.workers
        for name, value, ok, need in (
                ("--noise-x", args.noise_x, args.noise_x > 0, "> 0 m"),
                ("--noise-p", args.noise_p, args.noise_p > 0, "> 0 Pa"),
                ("--weight-pressure", args.weight_pressure, args.weight_pressure >= 0, ">= 0"),
                ("--popsize", args.popsize, args.popsize >= 1, ">= 1"),
                ("--maxiter", args.maxiter, args.maxiter >= 1, ">= 1"),
                ("--tol", args.tol, args.tol > 0, "> 0"),
                ("--workers", args.workers, workers >= 0, ">= 0")):
            if not (ok and math.isfinite(value if value is not None else 0.0)):
                raise CalibrationError(f"{name} must be {need}, got {value!r}")
        fixed = collect(args.params, args.assignments)
        rig_parameters(fixed)
        x0 = None
        if args.x0 is not None:
            try:
                x0 = tuple(float(v) for v in args.x0.split(","))
            except ValueError:
                x0 = ()
            if len(x0) != 4:
                raise CalibrationError(f"--x0 expects four strokes boom,dipper,extender,bucket "
                                       f"in m, got {args.x0!r}")
        if args.synthetic is not None:
            data = synthetic(args.link, fixed, noise_p=args.noise_p, seed=args.seed, x0=x0)
            data.write_csv(args.synthetic)
            print(f"written synthetic step responses of the {args.link} link "
                  f"(parameters: {fixed or 'defaults'}) to {args.synthetic}")
            return 0
        if args.data is None:
            raise CalibrationError("give --data CSV (or --synthetic CSV to make one)")
        out = check_out_dir(args.out)
        data = Measured.read_csv(args.data, args.link)
        fit = parse_fit(args.fit, args.link, fixed)
        if args.workers != 0 or args.scheduler:
            _require_dask()
    except (CalibrationError, ParameterError, ParameterFileError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    def progress(g, best):
        if not args.no_progress:
            print(f"generation {g:3d}: best objective so far in it {best:.6g}", flush=True)

    kwargs = dict(x0=x0, noise_x=args.noise_x, noise_p=args.noise_p,
                  weight_pressure=args.weight_pressure, popsize=args.popsize,
                  maxiter=args.maxiter, tol=args.tol, seed=args.seed, progress=progress)
    if args.workers == 0 and not args.scheduler:
        cal = calibrate(data, fit, fixed, **kwargs)
    else:
        with dask_map(args.scheduler, args.workers) as mapper:
            cal = calibrate(data, fit, fixed, workers=mapper, **kwargs)
    files = write_outputs(cal, data, out, fixed, x0)
    print(format_table(cal))
    print(f"\nobjective {cal.objective:.6g} (start {cal.objective_start:.6g}); {cal.message}")
    print(f"written to {out.resolve()}: " + ", ".join(p.name for p in files))
    return 0


__all__ = ["NOISE_P", "NOISE_X", "TABLE_C", "Calibration", "CalibrationError", "Measured",
           "Objective", "calibrate", "command", "dask_map", "default_posture",
           "default_range", "format_table", "identifiability", "parse_fit", "simulate",
           "synthetic", "write_outputs"]
