"""Recorded time series of one run, its metrics, and writing them as CSV and JSON.

One row per 1 ms controller sample. Columns (SI units):

========== ==================================================== =======
column     meaning                                              unit
========== ==================================================== =======
t          time                                                 s
x_ref      dipper reference stroke                              m
v_ref      dipper reference velocity                            m/s
a_ref      dipper reference acceleration                        m/s^2
x_<cyl>    stroke of boom, dipper, extender, bucket             m
v_<cyl>    stroke velocity                                      m/s
u_<cyl>    valve command sent by the controller                 %
error      dipper tracking error ``x_dipper - x_ref``           m
p_a, p_b   dipper chamber pressures                             Pa
p_s        supply pressure                                      Pa
x_v        dipper spool position                                %
f_dipper   dipper cylinder force on the mechanism               N
q_supply   flow drawn by the four drives                        m^3/s
swash      pump swash angle                                     -
tool_x/y   tool point in the base frame                         m
f_tool_x/y external load force on the tool point                N
========== ==================================================== =======
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from components.metrics import EXTREMES, tracking_metrics
from components.parameters.names import CYLINDERS

SCALARS = ("t", "x_ref", "v_ref", "a_ref", "p_a", "p_b", "p_s", "x_v", "f_dipper", "q_supply",
           "swash")
VECTORS = {"x": CYLINDERS, "v": CYLINDERS, "u": CYLINDERS, "tool": ("x", "y"),
           "f_tool": ("x", "y")}


def column_names() -> list[str]:
    """All CSV columns in order."""
    cols = list(SCALARS[:4])
    for key in ("x", "v", "u"):
        cols += [f"{key}_{c}" for c in VECTORS[key]]
    cols.append("error")
    cols += list(SCALARS[4:])
    cols += ["tool_x", "tool_y", "f_tool_x", "f_tool_y"]
    return cols


def row_format() -> str:
    """One CSV row as :class:`StreamingResult` writes it: ``%``-format of the
    :func:`column_names` values, 10 significant digits each."""
    return ",".join(["%.10g"] * len(column_names())) + "\n"


@dataclass
class RunResult:
    """Time series and metadata of one scenario x controller run."""

    scenario: str
    controller: str
    engine: str
    data: dict[str, np.ndarray]
    n: int = 0
    wall_time: float = math.nan
    error: str | None = None
    info: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, scenario: str, controller: str, engine: str, n_rows: int) -> RunResult:
        data = {k: np.full(n_rows, np.nan) for k in SCALARS}
        for key, names in VECTORS.items():
            data[key] = np.full((n_rows, len(names)), np.nan)
        return cls(scenario, controller, engine, data)

    def put(self, k: int, **values) -> None:
        """Store the values of sample ``k`` (names of :data:`SCALARS` and :data:`VECTORS`)."""
        for key, value in values.items():
            self.data[key][k] = value
        self.n = max(self.n, k + 1)

    def put_rows(self, k: int, rows) -> None:
        """Store samples ``k, k+1, ...`` given as CSV rows (an array, one row per sample)."""
        rows = np.asarray(rows, dtype=float).reshape(-1, len(column_names()))
        d, j = self.data, k + len(rows)
        for i, name in enumerate(SCALARS[:4]):
            d[name][k:j] = rows[:, i]
        d["x"][k:j], d["v"][k:j], d["u"][k:j] = rows[:, 4:8], rows[:, 8:12], rows[:, 12:16]
        for i, name in enumerate(SCALARS[4:]):
            d[name][k:j] = rows[:, 17 + i]
        d["tool"][k:j], d["f_tool"][k:j] = rows[:, 24:26], rows[:, 26:28]
        self.n = max(self.n, j)

    def truncate(self, n: int) -> None:
        """Keep the first ``n`` samples (after a failure)."""
        self.n = min(self.n, n)

    def finish(self, *, wall_time: float, error: str | None = None) -> None:
        self.wall_time = float(wall_time)
        self.error = error
        for key in self.data:
            self.data[key] = self.data[key][: self.n]

    # ------------------------------------------------------------------ derived
    @property
    def t(self) -> np.ndarray:
        return self.data["t"]

    @property
    def x_dipper(self) -> np.ndarray:
        return self.data["x"][:, 1]

    @property
    def tracking_error(self) -> np.ndarray:
        """Dipper tracking error ``x - x_ref`` (m)."""
        return self.x_dipper - self.data["x_ref"]

    @property
    def sim_time(self) -> float:
        return float(self.t[-1]) if self.n else 0.0

    def metrics(self):
        """RMS and peak tracking error over the run (Table 8.1)."""
        return tracking_metrics(self.data["x_ref"], self.x_dipper)

    def summary(self) -> dict:
        """One row of ``summary.json``."""
        row = {"scenario": self.scenario, "controller": self.controller, "engine": self.engine}
        if self.n:
            m = self.metrics().as_dict()
            row.update(rms_error_m=m["rms_error_m"], peak_error_m=m["peak_error_m"])
            signals = (self.tracking_error, self.data["u"][:, 1], self.data["p_a"],
                       self.data["p_b"])
            row["extremes"] = {name: [float(np.min(a)), float(np.max(a))]
                               for name, a in zip(EXTREMES, signals, strict=True)}
        else:
            row.update(rms_error_m=None, peak_error_m=None, extremes=None)
        row.update(sim_time_s=self.sim_time, wall_time_s=self.wall_time, error=self.error)
        row.update(self.info)
        return row

    def has_nan(self) -> bool:
        return any(bool(np.isnan(v).any()) for v in self.data.values())

    # ------------------------------------------------------------------ files
    def rows(self):
        d = self.data
        err = self.tracking_error
        for k in range(self.n):
            row = [d["t"][k], d["x_ref"][k], d["v_ref"][k], d["a_ref"][k]]
            row += d["x"][k].tolist() + d["v"][k].tolist() + d["u"][k].tolist()
            row.append(err[k])
            row += [d[s][k] for s in SCALARS[4:]]
            row += d["tool"][k].tolist() + d["f_tool"][k].tolist()
            yield row

    def write_csv(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(column_names())
            for row in self.rows():
                w.writerow([f"{v:.10g}" for v in row])
        return path

    @classmethod
    def read_csv(cls, path: Path, scenario: str = "", controller: str = "",
                 engine: str = "") -> RunResult:
        """Read a CSV written by :meth:`write_csv` back into a result."""
        arr = np.genfromtxt(path, delimiter=",", names=True)
        n = arr.shape[0]
        res = cls.empty(scenario, controller, engine, n)
        for s in SCALARS:
            res.data[s][:] = arr[s]
        for key, names in VECTORS.items():
            for j, c in enumerate(names):
                res.data[key][:, j] = arr[f"{key}_{c}"]
        res.n = n
        return res


#: fields of a :class:`Probe` (float64 each)
PROBE_FIELDS = ("instance", "rows", "last_t", "sum_e2", "max_e", "max_p", "energy",
                "pending_from", "pending", "pending_width")


class Probe:
    """A few numbers of a running simulation in a memory-mapped file that another process reads.

    A run in a worker process keeps them current: the index of the instance being called (the
    master sets it around every FMU call), the rows recorded, the last time and the running
    metrics. When the worker dies (a crash, a kill after a hang), its parent reads them to say
    where it died and what it had computed.
    """

    def __init__(self, path: Path, create: bool = True):
        self.path = Path(path)
        n = len(PROBE_FIELDS)
        if create:
            self.mem = np.memmap(self.path, dtype=np.float64, mode="w+", shape=(n,))
            self.mem[:] = 0.0
            self.mem[0] = -1.0
        else:
            self.mem = np.memmap(self.path, dtype=np.float64, mode="r", shape=(n,))

    @property
    def rows_path(self) -> Path:
        """The file the master's compiled loop maps its rows buffer to while a probe is set:
        the rows of the steps made since the last chunk was delivered (``pending`` of them,
        ``pending_width`` values each, the first being step ``pending_from``), which a
        worker's parent recovers after a crash (:func:`cosim.core.engine.recover_rows`)."""
        return self.path.with_name(self.path.name + ".rows")

    def __getitem__(self, name: str) -> float:
        return float(self.mem[PROBE_FIELDS.index(name)])

    def values(self) -> dict[str, float]:
        return {name: float(v) for name, v in zip(PROBE_FIELDS, self.mem, strict=True)}


class StreamingResult:
    """A run recorded straight to a CSV file, one row per ``put``: memory does not grow with
    the duration, and every row is on disk (in the kernel's cache) as soon as it is put, so a
    crash of the process loses none.

    The interface of :class:`RunResult` for the engines (``put``, ``truncate``, ``finish``,
    ``info``, ``n``). Metrics - RMS and peak tracking error, the largest pressure, the hydraulic
    energy drawn from the supply - are accumulated as the rows come (:class:`Probe`), and every
    ``stride``-th row is kept for the plot (:attr:`decimated`, at most about
    :data:`PLOT_ROWS` rows).
    """

    PLOT_ROWS = 20_000

    def __init__(self, path: Path, scenario: str, controller: str, engine: str,
                 expected_rows: int, probe: Probe | None = None):
        self.path = Path(path)
        self.scenario, self.controller, self.engine = scenario, controller, engine
        self.n = 0
        self.info: dict = {}
        self.error: str | None = None
        self.wall_time = math.nan
        self.probe = probe
        cols = column_names()
        self._fmt = row_format()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.write(self._fd, (",".join(cols) + "\n").encode())
        self.stride = max(1, math.ceil(expected_rows / self.PLOT_ROWS))
        self._plot: list[dict] = []
        ix = {name: i for i, name in enumerate(cols)}
        self._ie, self._ipa, self._ipb = ix["error"], ix["p_a"], ix["p_b"]
        self._ips, self._iq = ix["p_s"], ix["q_supply"]
        self._acc = [0.0, 0.0, 0.0, 0.0]   # sum e^2, max |e|, max pressure, energy
        #: columns of :data:`~components.metrics.EXTREMES` and their running [min, max]
        self._ix_ext = (ix["error"], ix["u_dipper"], ix["p_a"], ix["p_b"])
        self._ext = [[math.inf, -math.inf] for _ in EXTREMES]
        self._last: tuple[float, float] | None = None

    def put(self, k: int, **values) -> None:
        self.put_row(k, _flatten(values))

    def put_row(self, k: int, row) -> None:
        """Record sample ``k`` given as one CSV row (:func:`column_names` order)."""
        os.write(self._fd, (self._fmt % tuple(row)).encode())
        acc = self._acc
        e = row[self._ie]
        acc[0] += e * e
        if abs(e) > acc[1]:
            acc[1] = abs(e)
        acc[2] = max(acc[2], row[self._ipa], row[self._ipb], row[self._ips])
        power = row[self._ips] * row[self._iq]
        if self._last is not None:
            acc[3] += (row[0] - self._last[0]) * self._last[1]
        self._last = (row[0], power)
        for (i, ext) in zip(self._ix_ext, self._ext, strict=True):
            value = row[i]
            if value < ext[0]:
                ext[0] = value
            if value > ext[1]:
                ext[1] = value
        self.n = max(self.n, k + 1)
        if self.probe is not None:
            self.probe.mem[1:7] = (self.n, row[0], *acc)
        if k % self.stride == 0:
            self._plot.append(list(row))

    def put_rows(self, k: int, rows) -> None:
        """Record samples ``k, k+1, ...`` given as CSV rows (an array, one row per sample), in
        one write; the metrics are accumulated as :meth:`put_row` does, in the same order."""
        rows = np.asarray(rows, dtype=float).reshape(-1, len(column_names()))
        if not len(rows):
            return
        listed = rows.tolist()
        fmt = self._fmt
        os.write(self._fd, "".join([fmt % tuple(r) for r in listed]).encode())
        acc = self._acc
        e = rows[:, self._ie]
        # running sums in order (cumsum adds left to right), so that a run recorded in chunks
        # gives the numbers of one recorded row by row
        acc[0] = float(np.cumsum(np.concatenate([[acc[0]], e * e]))[-1])
        # fmax/fmin pass over a NaN as put_row's comparisons do
        acc[1] = max(acc[1], float(np.fmax.reduce(np.abs(e))))
        acc[2] = max(acc[2], float(np.fmax.reduce(
            rows[:, [self._ipa, self._ipb, self._ips]], axis=None)))
        t, power = rows[:, 0], rows[:, self._ips] * rows[:, self._iq]
        if self._last is not None:
            dt = np.diff(np.concatenate([[self._last[0]], t]))
            p_prev = np.concatenate([[self._last[1]], power[:-1]])
        else:
            dt, p_prev = np.diff(t), power[:-1]
        acc[3] = float(np.cumsum(np.concatenate([[acc[3]], dt * p_prev]))[-1])
        self._last = (listed[-1][0], float(power[-1]))
        for (i, ext) in zip(self._ix_ext, self._ext, strict=True):
            ext[0] = min(ext[0], float(np.fmin.reduce(rows[:, i])))
            ext[1] = max(ext[1], float(np.fmax.reduce(rows[:, i])))
        self.n = max(self.n, k + len(rows))
        if self.probe is not None:
            self.probe.mem[1:7] = (self.n, listed[-1][0], *acc)
        first = -k % self.stride           # the rows k + first, k + first + stride, ... kept
        self._plot.extend(listed[first::self.stride])

    def truncate(self, n: int) -> None:
        """Nothing to drop: every row put is on disk."""

    def finish(self, *, wall_time: float, error: str | None = None) -> None:
        os.close(self._fd)
        self.wall_time = float(wall_time)
        self.error = error

    @property
    def decimated(self) -> RunResult:
        """Every ``stride``-th row in memory (for the plot)."""
        res = RunResult.empty(self.scenario, self.controller, self.engine, len(self._plot))
        res.put_rows(0, self._plot)
        res.finish(wall_time=self.wall_time, error=self.error)
        return res

    @property
    def sim_time(self) -> float:
        return self._last[0] if self._last else 0.0

    def metrics(self):
        from components.metrics import TrackingMetrics

        return TrackingMetrics(rms=math.sqrt(self._acc[0] / self.n), peak=self._acc[1])

    def summary(self) -> dict:
        """One row of ``summary.json`` (as :meth:`RunResult.summary`, plus the extra metrics)."""
        s2, me, mp, en = self._acc
        row = summary_row(self.scenario, self.controller, self.engine, self.n, s2, me,
                          self.sim_time, self.wall_time, self.error, mp, en, self.info)
        if self.n:
            row["extremes"] = {name: list(ext) for name, ext in zip(EXTREMES, self._ext,
                                                                     strict=True)}
        return row


def replay_metrics(csv_path: Path) -> dict[str, float]:
    """The probe's running figures (:data:`PROBE_FIELDS`: rows, last_t, sum_e2, max_e, max_p,
    energy) of a CSV written by :class:`StreamingResult`, accumulated as it accumulates them."""
    rows = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    acc = StreamingResult(Path(os.devnull), "", "", "", max(1, len(rows)))
    try:
        acc.put_rows(0, rows)
    finally:
        acc.finish(wall_time=0.0)
    keys = ("sum_e2", "max_e", "max_p", "energy")
    return {"rows": float(len(rows)), "last_t": float(rows[-1, 0]) if len(rows) else 0.0,
            **dict(zip(keys, acc._acc, strict=True))}


def summary_row(scenario, controller, engine, n, sum_e2, max_e, sim_time, wall_time, error,
                max_p, energy, info=None) -> dict:
    """A ``summary.json`` row from running metrics (also for a run recovered after a crash)."""
    row = {"scenario": scenario, "controller": controller, "engine": engine}
    row.update(rms_error_m=math.sqrt(sum_e2 / n) if n else None,
               peak_error_m=max_e if n else None, sim_time_s=sim_time, wall_time_s=wall_time,
               error=error, rows=n, max_pressure_pa=max_p if n else None,
               hydraulic_energy_j=energy if n else None)
    row.update(info or {})
    return row


def _flatten(values: dict) -> list[float]:
    """The CSV row of one ``put`` (column order of :func:`column_names`)."""
    x, v, u = values["x"], values["v"], values["u"]
    row = [values["t"], values["x_ref"], values["v_ref"], values["a_ref"], *x, *v, *u,
           x[1] - values["x_ref"]]
    row += [values[s] for s in SCALARS[4:]]
    row += [*values["tool"], *values["f_tool"]]
    return [float(a) for a in row]


def write_summary(path: Path, results: list[dict], extra: dict | None = None) -> Path:
    """Write ``summary.json``: ``{"runs": [...], **extra}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"runs": results}
    if extra:
        doc.update(extra)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False, default=_jsonable) + "\n")
    tmp.replace(path)     # atomic: a reader never sees half a summary
    return path


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {o!r}")
