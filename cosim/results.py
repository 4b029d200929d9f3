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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from components.metrics import tracking_metrics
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
        else:
            row.update(rms_error_m=None, peak_error_m=None)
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


def write_summary(path: Path, results: list[dict], extra: dict | None = None) -> Path:
    """Write ``summary.json``: ``{"runs": [...], **extra}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"runs": results}
    if extra:
        doc.update(extra)
    path.write_text(json.dumps(doc, indent=2, allow_nan=False, default=_jsonable) + "\n")
    return path


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {o!r}")
