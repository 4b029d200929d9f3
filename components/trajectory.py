"""Piecewise quintic reference trajectories of the dipper stroke (thesis Chapter 5).

A trajectory is a table of :class:`Stage` rows; each stage is the quintic of eq. 5.1 whose six
coefficients satisfy the boundary conditions of eqs. 5.2-5.7 (position, velocity and
acceleration at both ends). :func:`eight_stage_table` builds the 8-stage tables of section 5.2
from a :class:`~components.parameters.control.ProfileDesign`; the two designs of Figures 5.2 and
5.3 are named in :data:`~components.parameters.control.PROFILE_DESIGNS`:

- ``"acceleration"``: large acceleration of heavy duty, 12 s, peak jerk 0.948 m/s^3;
- ``"progressive"`` and ``"abrupt"``: the one trajectory of Figure 5.3, 20 s.

Example
-------
>>> traj = Trajectory("acceleration")
>>> traj.duration
12.0
>>> x, v, a, j = traj.evaluate(0.0)
>>> round(x, 6), v, a
(0.5, 0.0, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from . import native as _native
from .errors import InputRangeError, ParameterError
from .parameters.control import PROFILE_DESIGNS, ProfileDesign

#: Tolerance on time and state continuity between consecutive stages (s, m, m/s, m/s^2).
_CONTINUITY_TOL = 1e-9


@dataclass(frozen=True)
class Stage:
    """One quintic stage from ``t0`` to ``t1`` with its boundary states (SI units).

    Attributes
    ----------
    t0, t1 : float
        Start and end time, s.
    x0, v0, a0 : float
        Position (m), velocity (m/s) and acceleration (m/s^2) at ``t0``.
    x1, v1, a1 : float
        The same at ``t1``.
    """

    t0: float
    t1: float
    x0: float
    v0: float
    a0: float
    x1: float
    v1: float
    a1: float

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value):
                raise ParameterError(f"Stage.{name} = {value!r} is invalid: must be finite")
        if not self.t1 > self.t0:
            raise ParameterError(f"Stage.t1 = {self.t1} s is invalid: must be > t0 = {self.t0} s")

    def coefficients(self) -> tuple[float, float, float, float, float, float]:
        """Coefficients ``a0..a5`` of eq. 5.1 in the stage's local time ``t - t0``.

        Closed-form solution of the linear system of eqs. 5.2-5.7.
        """
        big_t = self.t1 - self.t0
        h = self.x1 - self.x0
        c3 = (20.0 * h - (8.0 * self.v1 + 12.0 * self.v0) * big_t
              - (3.0 * self.a0 - self.a1) * big_t**2) / (2.0 * big_t**3)
        c4 = (-30.0 * h + (14.0 * self.v1 + 16.0 * self.v0) * big_t
              + (3.0 * self.a0 - 2.0 * self.a1) * big_t**2) / (2.0 * big_t**4)
        c5 = (12.0 * h - 6.0 * (self.v1 + self.v0) * big_t
              + (self.a1 - self.a0) * big_t**2) / (2.0 * big_t**5)
        return (self.x0, self.v0, 0.5 * self.a0, c3, c4, c5)


def eight_stage_table(design: ProfileDesign) -> tuple[Stage, ...]:
    """The 8 stages of section 5.2 for a profile design (retract, pause, extend, pause).

    Parameters
    ----------
    design : ProfileDesign
        Strokes (m), cruise speeds (m/s), ramp durations and start of the return (s).

    Returns
    -------
    tuple of Stage
        Stages 1-8; all boundary accelerations are zero, stages 3, 4, 7 and 8 end at rest.
    """
    t_cr, t_ce = design.cruise_times()
    hi, lo = design.x_high, design.x_low
    stages = []

    def motion(t_start: float, x_start: float, direction: float, speed: float,
               t_acc: float, t_cruise: float, t_dec: float) -> float:
        v = direction * speed
        x_a = x_start + 0.5 * v * t_acc
        x_c = x_a + v * t_cruise
        x_d = x_c + 0.5 * v * t_dec
        t_a, t_c = t_start + t_acc, t_start + t_acc + t_cruise
        t_d = t_c + t_dec
        stages.append(Stage(t_start, t_a, x_start, 0.0, 0.0, x_a, v, 0.0))
        stages.append(Stage(t_a, t_c, x_a, v, 0.0, x_c, v, 0.0))
        stages.append(Stage(t_c, t_d, x_c, v, 0.0, x_d, 0.0, 0.0))
        return t_d

    t_end_retract = motion(0.0, hi, -1.0, design.v_retract, design.t_acc_retract, t_cr,
                           design.t_dec_retract)
    stages.append(Stage(t_end_retract, design.t_extend, lo, 0.0, 0.0, lo, 0.0, 0.0))
    t_end_extend = motion(design.t_extend, lo, 1.0, design.v_extend, design.t_acc_extend, t_ce,
                          design.t_dec_extend)
    stages.append(Stage(t_end_extend, design.duration, hi, 0.0, 0.0, hi, 0.0, 0.0))
    return _snap(tuple(stages), lo, hi)


def _snap(stages: tuple[Stage, ...], lo: float, hi: float) -> tuple[Stage, ...]:
    """Replace end positions that rounding put within 1e-12 m of ``lo``/``hi`` by them exactly."""
    def fix(x: float) -> float:
        for target in (lo, hi):
            if abs(x - target) < 1e-12:
                return target
        return x

    return tuple(Stage(s.t0, s.t1, fix(s.x0), s.v0, s.a0, fix(s.x1), s.v1, s.a1) for s in stages)


class Trajectory:
    """A piecewise quintic reference ``x_ref(t)`` with its first three derivatives.

    Parameters
    ----------
    profile : str, ProfileDesign or sequence of Stage
        A profile name of :data:`~components.parameters.control.PROFILE_DESIGNS`
        (``"acceleration"``, ``"progressive"``, ``"abrupt"``), a design, or a stage table.
        Stages must be contiguous in time and continuous in position, velocity and
        acceleration, and the trajectory must start and end at rest.

    Attributes
    ----------
    name : str
        Profile name, or ``"custom"``.
    stages : tuple of Stage
        The stage table (plain data).
    t_start, duration : float
        Start and end time of the table, s. Outside it the end points are held.
    """

    def __init__(self, profile: str | ProfileDesign | Sequence[Stage], *,
                 native: bool | None = None) -> None:
        if isinstance(profile, str):
            try:
                design = PROFILE_DESIGNS[profile]
            except KeyError:
                raise ParameterError(
                    f"Trajectory: unknown profile {profile!r}; known: "
                    f"{', '.join(sorted(PROFILE_DESIGNS))}") from None
            self.name = profile
            stages = eight_stage_table(design)
        elif isinstance(profile, ProfileDesign):
            self.name = "custom"
            stages = eight_stage_table(profile)
        else:
            self.name = "custom"
            stages = tuple(profile)
        _check_table(stages)
        self.stages: tuple[Stage, ...] = stages
        self.t_start = stages[0].t0
        self.duration = stages[-1].t1
        self._t0 = np.array([s.t0 for s in stages])
        self._coef = np.array([s.coefficients() for s in stages])  # (n_stages, 6)
        self._t_len = np.array([s.t1 - s.t0 for s in stages])
        self._kernel = _native.kernels("control", native)
        self._table = self._kernel.ProfileTable(
            [s.t0 for s in stages], [c for s in stages for c in s.coefficients()],
            self.t_start, self.duration, stages[0].x0, stages[-1].x1)

    @property
    def kernel(self):
        """The kernel module the scalar evaluation runs (:mod:`components.kernels.control`,
        in the Python or the compiled form)."""
        return self._kernel

    @property
    def table(self):
        """The profile as the kernel's :class:`~components.kernels.control.ProfileTable`."""
        return self._table

    def stage_table(self) -> list[dict[str, float]]:
        """The stage table as a list of plain dicts (t0, t1, x0, v0, a0, x1, v1, a1)."""
        return [asdict(s) for s in self.stages]

    def evaluate(self, t):
        """Position, velocity, acceleration and jerk at time(s) ``t``.

        Parameters
        ----------
        t : float or array_like
            Time, s. Any finite value: before ``t_start`` and from ``duration`` on the start and
            end positions are held (velocity, acceleration and jerk 0). Each stage covers
            ``[t0, t1)``, so at a stage boundary the jerk is that of the later stage.

        Returns
        -------
        (x, v, a, j)
            m, m/s, m/s^2, m/s^3; floats for a scalar ``t``, arrays of ``t``'s shape otherwise.

        Raises
        ------
        InputRangeError
            If ``t`` is not finite.
        """
        if isinstance(t, (float, int)) and not isinstance(t, bool):
            return self._evaluate_scalar(float(t))
        scalar = np.ndim(t) == 0
        tt = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(tt)):
            raise InputRangeError(f"Trajectory.evaluate: t = {t!r} s must be finite")
        idx = np.clip(np.searchsorted(self._t0, tt, side="right") - 1, 0, len(self.stages) - 1)
        tau = np.clip(tt - self._t0[idx], 0.0, self._t_len[idx])
        c = self._coef[idx].T  # (6, ...)
        x = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        v = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        a = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
        j = 6 * c[3] + tau * (24 * c[4] + tau * 60 * c[5])
        outside = (tt < self.t_start) | (tt >= self.duration)
        if np.any(outside):
            x = np.where(tt < self.t_start, self.stages[0].x0, x)
            x = np.where(tt >= self.duration, self.stages[-1].x1, x)
            v, a, j = (np.where(outside, 0.0, arr) for arr in (v, a, j))
        if scalar:
            return float(x), float(v), float(a), float(j)
        return x, v, a, j

    def _evaluate_scalar(self, t: float) -> tuple[float, float, float, float]:
        """:meth:`evaluate` for one time (:func:`components.kernels.control.profile_at`)."""
        if not math.isfinite(t):
            raise InputRangeError(f"Trajectory.evaluate: t = {t!r} s must be finite")
        return self._kernel.profile_at(self._table, t)


def _check_table(stages: tuple[Stage, ...]) -> None:
    """Raise ParameterError unless the stages form a continuous rest-to-rest trajectory."""
    if not stages:
        raise ParameterError("Trajectory: the stage table is empty")
    for s in stages:
        if not isinstance(s, Stage):
            raise ParameterError(f"Trajectory: stage {s!r} is not a Stage")
    for i, (s, nxt) in enumerate(zip(stages[:-1], stages[1:], strict=True)):
        for name, end, start in (("t", s.t1, nxt.t0), ("x", s.x1, nxt.x0),
                                 ("v", s.v1, nxt.v0), ("a", s.a1, nxt.a0)):
            if abs(end - start) > _CONTINUITY_TOL:
                raise ParameterError(
                    f"Trajectory: stage {i + 1} ends with {name} = {end!r} but stage {i + 2} "
                    f"starts with {name} = {start!r}")
    first, last = stages[0], stages[-1]
    for name, value in (("v0", first.v0), ("a0", first.a0)):
        if value != 0.0:
            raise ParameterError(f"Trajectory: stage 1 {name} = {value!r} must be 0 (start at "
                                 "rest, the start point is held before t0)")
    for name, value in (("v1", last.v1), ("a1", last.a1)):
        if value != 0.0:
            raise ParameterError(f"Trajectory: last stage {name} = {value!r} must be 0 (end at "
                                 "rest, the end point is held after t1)")


__all__ = ["Stage", "Trajectory", "eight_stage_table"]
