"""Tracking-error metrics of a run and the thesis' results (Table 8.1, Figures 8.2-8.10).

The error is ``e = x - x_ref`` (m) of the dipper stroke, sampled uniformly (1 kHz in our runs);
:func:`tracking_metrics` returns its RMS ``sqrt(mean(e^2))`` and peak ``max |e|``.

Table 8.1 of the thesis prints the columns as "e_peak e_rms" but the first number is the RMS
and the second the peak (docs/model-notes.md, Table 8.1: the captions of Figures 8.2-8.10
print both, e.g.
Figure 8.2 RMS = 4.900835e-02, Peak = 9.298e-02 against the row "49E-3 92.9E-3"); "0.4.E-3"
is read as 0.40e-3. :data:`THESIS_TABLE_8_1` holds the corrected table; the more precise
numbers of the figure captions are in :data:`THESIS_FIGURES_8`.

Example
-------
>>> m = tracking_metrics([0.0, 0.0, 0.0, 0.0], [0.0, 1e-3, -1e-3, 0.0])
>>> round(m.rms, 12), m.peak
(0.000707106781, 0.001)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputRangeError
from .parameters.names import LAW_NAMES, SCENARIO_NAMES


@dataclass(frozen=True)
class TrackingMetrics:
    """RMS and peak of a tracking error, m (Table 8.1 quantities)."""

    rms: float
    peak: float

    def as_dict(self) -> dict[str, float]:
        """``{"rms_error_m": ..., "peak_error_m": ...}`` (the summary.json names)."""
        return {"rms_error_m": self.rms, "peak_error_m": self.peak}


@dataclass(frozen=True)
class ThesisResult:
    """One cell of Table 8.1 (experimental tracking errors, m) with its figure."""

    rms: float
    peak: float
    figure: str


#: Table 8.1 with corrected headers (first number RMS, second peak), m.
THESIS_TABLE_8_1: dict[tuple[str, str], ThesisResult] = {
    ("acceleration", "p"): ThesisResult(49e-3, 92.9e-3, "8.2"),
    ("acceleration", "vff-pi-hp"): ThesisResult(0.59e-3, 2.96e-3, "8.3"),
    ("acceleration", "3smc"): ThesisResult(0.97e-3, 2.98e-3, "8.4"),
    ("progressive", "p"): ThesisResult(26.5e-3, 55.7e-3, "8.5"),
    ("progressive", "vff-pi-hp"): ThesisResult(0.40e-3, 4.15e-3, "8.6"),
    ("progressive", "3smc"): ThesisResult(0.95e-3, 7.46e-3, "8.7"),
    ("abrupt", "p"): ThesisResult(26.2e-3, 56.2e-3, "8.8"),
    ("abrupt", "vff-pi-hp"): ThesisResult(0.46e-3, 4.48e-3, "8.9"),
    ("abrupt", "3smc"): ThesisResult(1.07e-3, 7.64e-3, "8.10"),
}

#: RMS and peak printed in the captions of Figures 8.2-8.10, m (more digits than Table 8.1;
#: Figure 8.8's peak 5.629e-2 appears as 56.2E-3 in the table).
THESIS_FIGURES_8: dict[tuple[str, str], TrackingMetrics] = {
    ("acceleration", "p"): TrackingMetrics(4.900835e-02, 9.298000e-02),
    ("acceleration", "vff-pi-hp"): TrackingMetrics(5.888572e-04, 2.960000e-03),
    ("acceleration", "3smc"): TrackingMetrics(9.699960e-04, 2.980000e-03),
    ("progressive", "p"): TrackingMetrics(2.645889e-02, 5.574000e-02),
    ("progressive", "vff-pi-hp"): TrackingMetrics(4.017875e-04, 4.150000e-03),
    ("progressive", "3smc"): TrackingMetrics(9.515461e-04, 7.460000e-03),
    ("abrupt", "p"): TrackingMetrics(2.617849e-02, 5.629000e-02),
    ("abrupt", "vff-pi-hp"): TrackingMetrics(4.604693e-04, 4.480000e-03),
    ("abrupt", "3smc"): TrackingMetrics(1.077228e-03, 7.640000e-03),
}


@dataclass(frozen=True)
class Axis:
    """The labelled range of one axis of a thesis figure: first and last tick label and their
    spacing, in SI units (MATLAB's automatic limits lie on ticks)."""

    lo: float
    hi: float
    tick: float
    unit: str = "Pa"

    def verdict(self, lo: float, hi: float) -> str:
        """``inside``, ``within one tick`` or ``outside`` for a signal spanning ``[lo, hi]``."""
        if self.lo <= lo and hi <= self.hi:
            return "inside"
        if self.lo - self.tick <= lo and hi <= self.hi + self.tick:
            return "within one tick"
        return "outside"

    def text(self, scale: float = 1e5, unit: str = "bar") -> str:
        return f"{self.lo / scale:g}-{self.hi / scale:g} {unit}"


@dataclass(frozen=True)
class ChapterEightFigure:
    """The axes of one of Figures 8.2-8.10: the tracking error (m), the dipper valve output (%)
    and the chamber pressures A and B (Pa, one panel), each as labelled. Each panel holds the
    experimental and the simulated curve of the thesis, so its range bounds both."""

    figure: str
    page: int
    error: Axis
    command: Axis
    pressure: Axis


_P = Axis(0.0, 200e5, 50e5, "Pa")   # every pressure panel: 0-200 bar, ticks of 50


def _e(lo: float, hi: float, tick: float) -> Axis:
    return Axis(lo, hi, tick, "m")


def _u(lo: float, hi: float, tick: float) -> Axis:
    return Axis(lo, hi, tick, "%")


#: The axes of Figures 8.2-8.10 (thesis pages 95-103), read off their tick labels.
THESIS_FIGURE_AXES_8: dict[tuple[str, str], ChapterEightFigure] = {
    ("acceleration", "p"): ChapterEightFigure("8.2", 95, _e(-0.1, 0.1, 0.05),
                                              _u(-60, 40, 20), _P),
    ("acceleration", "vff-pi-hp"): ChapterEightFigure("8.3", 96, _e(-2e-3, 6e-3, 2e-3),
                                                      _u(-100, 50, 50), _P),
    ("acceleration", "3smc"): ChapterEightFigure("8.4", 97, _e(-2e-3, 6e-3, 2e-3),
                                                 _u(-60, 40, 20), _P),
    ("progressive", "p"): ChapterEightFigure("8.5", 98, _e(-0.1, 0.1, 0.05),
                                             _u(-20, 40, 20), _P),
    ("progressive", "vff-pi-hp"): ChapterEightFigure("8.6", 99, _e(-4e-3, 6e-3, 2e-3),
                                                     _u(-40, 40, 20), _P),
    ("progressive", "3smc"): ChapterEightFigure("8.7", 100, _e(-5e-3, 10e-3, 5e-3),
                                                _u(-40, 60, 20), _P),
    ("abrupt", "p"): ChapterEightFigure("8.8", 101, _e(-0.1, 0.1, 0.05), _u(-20, 40, 20), _P),
    ("abrupt", "vff-pi-hp"): ChapterEightFigure("8.9", 102, _e(-4e-3, 6e-3, 2e-3),
                                                _u(-40, 60, 20), _P),
    ("abrupt", "3smc"): ChapterEightFigure("8.10", 103, _e(-0.01, 0.01, 0.005),
                                           _u(-40, 60, 20), _P),
}

EXTREMES = ("error_m", "u_dipper_pct", "p_a_pa", "p_b_pa")
"""The signals whose ranges a run keeps (``extremes`` in ``summary.json``): the dipper's
tracking error ``x - x_ref``, its valve command and its chamber pressures."""


def figure_verdicts(scenario: str, controller: str, extremes: dict) -> dict[str, str]:
    """How a run's ``extremes`` (``{name: [lo, hi]}`` of :data:`EXTREMES`) sit in the axes of
    its figure of Chapter 8: ``{"error", "command", "pressure"}`` -> ``inside``, ``within one
    tick`` or ``outside``; the error is judged both ways round (the thesis does not say its
    sign), the better verdict counts."""
    fig = THESIS_FIGURE_AXES_8[(scenario, controller)]
    lo, hi = extremes["error_m"]
    order = ("inside", "within one tick", "outside")
    error = min(fig.error.verdict(lo, hi), fig.error.verdict(-hi, -lo), key=order.index)
    p = (min(extremes["p_a_pa"][0], extremes["p_b_pa"][0]),
         max(extremes["p_a_pa"][1], extremes["p_b_pa"][1]))
    return {"error": error, "command": fig.command.verdict(*extremes["u_dipper_pct"]),
            "pressure": fig.pressure.verdict(*p)}


def _as_1d(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise InputRangeError(f"{name} must be a non-empty 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise InputRangeError(f"{name}[{bad}] = {arr[bad]!r} m must be finite")
    return arr


def error_metrics(error) -> TrackingMetrics:
    """RMS and peak of uniformly sampled error samples (m)."""
    e = _as_1d("error", error)
    return TrackingMetrics(rms=float(np.sqrt(np.mean(e * e))), peak=float(np.max(np.abs(e))))


def tracking_metrics(x_ref, x, t=None, t_start: float | None = None,
                     t_end: float | None = None) -> TrackingMetrics:
    """RMS and peak of the tracking error ``x - x_ref`` over a run (Table 8.1).

    Parameters
    ----------
    x_ref, x : array_like
        Reference and measured (or simulated) stroke at uniformly spaced samples, m.
    t : array_like, optional
        Sample times, s; needed only to select a window with ``t_start``/``t_end``
        (inclusive bounds).

    Returns
    -------
    TrackingMetrics
        ``rms = sqrt(mean(e^2))``, ``peak = max |e|``, m.

    Raises
    ------
    InputRangeError
        Mismatched lengths, empty window, or non-finite samples.
    """
    xr, xx = _as_1d("x_ref", x_ref), _as_1d("x", x)
    if xr.shape != xx.shape:
        raise InputRangeError(f"x_ref has {xr.size} samples but x has {xx.size}")
    e = xx - xr
    if t_start is not None or t_end is not None:
        if t is None:
            raise InputRangeError("t_start/t_end need the sample times t")
        tt = _as_1d("t", t)
        if tt.shape != e.shape:
            raise InputRangeError(f"t has {tt.size} samples but x has {xx.size}")
        keep = np.ones(e.shape, dtype=bool)
        if t_start is not None:
            keep &= tt >= t_start
        if t_end is not None:
            keep &= tt <= t_end
        if not np.any(keep):
            raise InputRangeError(f"no samples in the window [{t_start}, {t_end}] s")
        e = e[keep]
    return error_metrics(e)


def thesis_result(scenario: str, controller: str) -> ThesisResult:
    """Table 8.1 entry for a scenario and controller (names of
    :mod:`components.parameters.names`)."""
    try:
        return THESIS_TABLE_8_1[(scenario, controller)]
    except KeyError:
        raise KeyError(f"no Table 8.1 entry for scenario {scenario!r}, controller "
                       f"{controller!r}; scenarios {SCENARIO_NAMES}, controllers {LAW_NAMES}"
                       ) from None


def ratio_to_thesis(scenario: str, controller: str, ours: TrackingMetrics) -> dict[str, float]:
    """Our RMS and peak divided by the thesis' (Table 8.1): ``{"rms": ..., "peak": ...}``."""
    ref = thesis_result(scenario, controller)
    return {"rms": ours.rms / ref.rms, "peak": ours.peak / ref.peak}


__all__ = [
    "THESIS_FIGURES_8",
    "THESIS_TABLE_8_1",
    "ThesisResult",
    "TrackingMetrics",
    "error_metrics",
    "ratio_to_thesis",
    "tracking_metrics",
    "thesis_result",
]
