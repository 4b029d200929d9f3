"""``python -m cosim verify``: the open-loop step tests of section 3.2 against the thesis figures.

The thesis verifies its hydraulic model with one valve step per drive (section 3.2, Figures
3.8-3.11: chamber pressures; Figure 3.13: supply pressure): a 20 % step of the boom valve,
40 % of the dipper's, 75 % of the extender's and 50 % of the bucket's, each with a command
delay (35, 34, 40 and 37 ms) and each in its own posture of the arm (Appendix C, Figures
C.2-C.5). This module repeats those tests with the project's models and reads them against
what the thesis prints: the figures' labelled axis ranges and the remarks of the text (the
curves themselves are not in the text, so no measured value can be read off them).

What runs
---------
:class:`OpenLoopRig` couples the component models the FMUs wrap - the power unit
(:class:`~components.power_unit.PowerUnit`), the four drives
(:class:`~components.drive.ValveCylinder` with :func:`verification_drive_params`, i.e. the
section 3.2 command delays) and the arm (:class:`~components.mechanics.Arm`) - at the 1 ms
communication step of the co-simulation, in its Gauss-Seidel order
(:data:`cosim.core.system.COUPLING_ORDER` without controller, trajectory and load): the drives step
with the supply pressure and the arm motion at ``t``, the power unit with the drives' mean
supply flow over the step, the arm last with the drives' mean forces. There is no load and no
controller: the stepped valve gets its open-loop command (zero before the step, the step value
from the step time on, delayed by the drive itself), every other valve gets 0 and holds its
cylinder closed. The start is the static equilibrium of the co-simulation: the arm at rest in
the test posture, each drive at the chamber pressures that hold the arm's static load there
(:meth:`Arm.holding_forces`), the power unit at its set pressure.

The boom command goes through the dead-band compensation of eq. B.9, as the thesis' ``Uref``
is the signal *before* it (its Appendix B valve model is linear in ``Uref``; without the
compensation a 20 % command would open the 4WRKE by only 5 % past its 15 % overlap).

What is measured (:func:`measure`)
----------------------------------
Per test: the stroke and velocity of the stepped cylinder, its chamber pressures and the supply
pressure - the value just before the step, the extremes over the run, the level while the
cylinder moves (mean over the second half of the free motion, i.e. until the end of the run or
until the piston comes within 1 mm of an end stop) and the settling time after the step (the
last time the signal is outside its level +-10 bar, 5 % of the 200 bar supply; for the velocity
+-10 % of its level); the drift of the held cylinders; the lowest tool height above the ground.
:func:`table_rows` puts them beside the thesis' figure for each, with the verdict whether our
run stays inside the range the thesis figure's axis is labelled with.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from components.controllers import deadband_compensate
from components.drive import ValveCylinder
from components.mechanics import Arm
from components.metrics import Axis
from components.parameters.hydraulics import (
    VERIFICATION_COMMAND_DELAYS,
    DriveParams,
    PowerUnitParams,
    verification_drive_params,
)
from components.parameters.mechanics import ArmParams, PalletParams
from components.parameters.names import CYLINDERS
from components.power_unit import PowerUnit
from components.valve import opening
from cosim.core.system import COUPLING_ORDER, STEP_SIZE

BAR = 1e5
T_STEP = 0.5
"""Rest before the step (s): the thesis figures do not show when in their window the step comes."""
SETTLE_BAND_PRESSURE = 10 * BAR
"""Settling band of the pressures (Pa): 5 % of the 200 bar supply."""
SETTLE_BAND_VELOCITY = 0.10
"""Settling band of the velocity, relative to its level."""
END_STOP_CLEARANCE = 1e-3
"""The free motion ends when the stepped piston comes this close to an end stop (m)."""


# ---------------------------------------------------------------------------- the tests as data
@dataclass(frozen=True)
class Posture:
    """Strokes (m) of boom, dipper, extender and bucket at the start of a test, with sources."""

    name: str
    strokes: tuple[float, float, float, float]
    sources: tuple[str, str, str, str]

    def __post_init__(self) -> None:
        if len(self.strokes) != 4 or len(self.sources) != 4:
            raise ValueError(f"posture {self.name}: need 4 strokes and 4 sources")


@dataclass(frozen=True)
class ThesisFigure:
    """What the thesis prints about one step test: its figures' axes and the text's remarks."""

    figure: str                 # pressures of both chambers (A upper panel, B lower)
    supply_figure: str          # the supply pressure panel of Figure 3.13
    time_axis: tuple[float, float]
    p_a: Axis
    p_b: Axis
    p_s: Axis
    command_axis: tuple[float, float]
    remark: str                 # the text of the section, in short and in our words


@dataclass(frozen=True)
class StepTest:
    """One open-loop valve step of section 3.2.

    ``command`` is the thesis' control signal ``Uref`` (%) from ``t_step`` on; before it every
    valve command is 0. ``duration`` is the simulated time (s), by default the length of the
    thesis figure's time axis. The command delay is the drive's own
    (:data:`VERIFICATION_COMMAND_DELAYS`), not a second copy here.
    """

    name: str
    cylinder: str
    command: float
    command_source: str
    posture: Posture
    duration: float
    section: str
    thesis: ThesisFigure
    t_step: float = T_STEP

    @property
    def index(self) -> int:
        return CYLINDERS.index(self.cylinder)

    @property
    def command_delay(self) -> float:
        """The section 3.2 command delay of the stepped valve (s)."""
        return VERIFICATION_COMMAND_DELAYS[self.cylinder]


_RETRACTED = 0.01
_OFF_STOP = ("10 mm off the stop so that the oil, not the end stop, carries the static load, "
             "as the equilibrium start assumes")

POSTURES: dict[str, Posture] = {
    "boom": Posture("boom", (_RETRACTED,) * 4, (
        "boom raised (retracted): the boom data set of Figures 3.5/C.8 starts at the foot of "
        f"its 0-0.18 m stroke axis, and the step lowers it; {_OFF_STOP}",
        "Figure C.3 is a photograph without numbers: the retracted posture that sections 3.2.2 "
        "and 3.2.4 describe for the dipper and bucket tests (chosen)",
        "as the dipper (chosen)",
        "as the dipper (chosen)")),
    "dipper": Posture("dipper", (_RETRACTED,) * 4, (
        "section 3.2.2: every cylinder as far retracted as it goes, the boom at its highest "
        f"(Figure C.4); {_OFF_STOP}",
        f"section 3.2.2 (Figure C.4); {_OFF_STOP}",
        f"section 3.2.2 (Figure C.4); {_OFF_STOP}",
        f"section 3.2.2 (Figure C.4); {_OFF_STOP}")),
    "extender": Posture("extender", (_RETRACTED, 0.237, 1.05, _RETRACTED), (
        "boom raised as in the other tests (chosen)",
        "section 3.2.3 (Figure C.5): the extender acts horizontally; at this dipper stroke the "
        "extender axis, at theta1 + theta2 = 90 deg, points horizontally outwards",
        "18 mm short of its 1.068 m stroke (Table A.1): the test retracts it (see the command)",
        f"retracted (chosen); {_OFF_STOP}")),
    "bucket": Posture("bucket", (_RETRACTED,) * 4, (
        f"section 3.2.4: all other cylinders fully retracted (Figure C.2); {_OFF_STOP}",
        f"section 3.2.4 (Figure C.2); {_OFF_STOP}",
        f"section 3.2.4 (Figure C.2); {_OFF_STOP}",
        f"retracted: the step extends the bucket through its range (chosen); {_OFF_STOP}")),
}
"""Arm postures of the four step tests (Appendix C Figures C.2-C.5, sections 3.2.1-3.2.4)."""

STEP_TESTS: dict[str, StepTest] = {
    "boom": StepTest(
        "boom", "boom", 20.0,
        "20 %, section 3.2.1 and Figure 3.8; extending: it lowers the raised boom, the only "
        "direction in which the model's steady pressures fill both axes of Figure 3.8 "
        "(about 105 and 195 bar against 0-140 and 0-200 bar; retracting gives about 45 and "
        "105 bar)",
        POSTURES["boom"], 6.0, "3.2.1",
        ThesisFigure(
            "Figure 3.8", "Figure 3.13 (first panel)", (3.0, 9.0),
            Axis(0.0, 14e6, 2e6), Axis(0.0, 2e7, 0.5e7), Axis(0.4e7, 2e7, 0.2e7), (-40.0, 40.0),
            "the boom's workspace allows no larger step than 20 %; simulated and measured "
            "pressures agree well; the supply pressure changes markedly in the transient "
            "(the thesis' own simulation uses the measured one)")),
    "dipper": StepTest(
        "dipper", "dipper", 40.0,
        "40 %, section 3.2.2 and Figure 3.9; extending from the retracted posture, the one "
        "direction with workspace",
        POSTURES["dipper"], 3.5, "3.2.2",
        ThesisFigure(
            "Figure 3.9", "Figure 3.13 (second panel)", (4.0, 7.5),
            Axis(0.0, 10e6, 5e6), Axis(4e6, 16e6, 2e6), Axis(1e7, 2e7, 1e7), (-50.0, 50.0),
            "40 % is the largest step that keeps the machine steady; the B side agrees with "
            "the measurement, the A side differs in its steady level but oscillates alike")),
    "extender": StepTest(
        "extender", "extender", -75.0,
        "75 %, section 3.2.3 and Figure 3.10; the sign is not printed. Retracting: Figure "
        "3.10 labels the B-chamber axis up to 150 bar and the A-chamber axis up to 100 bar, "
        "and for the horizontal extender, which carries no weight along its axis, only a "
        "retraction puts the higher pressure on the B side (extending gives A above B)",
        POSTURES["extender"], 4.0, "3.2.3",
        ThesisFigure(
            "Figure 3.10", "Figure 3.13 (third panel)", (1.0, 5.0),
            Axis(0.0, 10e6, 5e6), Axis(0.0, 15e6, 5e6), Axis(1e7, 2e7, 1e7), (-100.0, 100.0),
            "75 % keeps the extender within its stroke; measured and simulated pressures "
            "alike; A-side flow coefficient +5 % (Table 3.3)")),
    "bucket": StepTest(
        "bucket", "bucket", 50.0,
        "50 %, section 3.2.4 and Figure 3.11; extending from the retracted posture",
        POSTURES["bucket"], 3.0, "3.2.4",
        ThesisFigure(
            "Figure 3.11", "Figure 3.13 (fourth panel)", (4.0, 7.0),
            Axis(1e6, 6e6, 0.5e6), Axis(2e6, 14e6, 2e6), Axis(0.6e7, 1.6e7, 0.1e7),
            (-50.0, 50.0),
            "50 % keeps the unloaded bucket within its range; A-side flow coefficient +5 % "
            "(Table 3.4); the caption names chamber B only, the two panels read as A (upper) "
            "and B (lower) as in Figures 3.8-3.10")),
}
"""The four step tests of section 3.2, in the order of the thesis (the cylinder order)."""


def valve_command(test: StepTest, drive: DriveParams) -> float:
    """The command the stepped valve gets after the step: ``Uref`` through eq. B.9 (%)."""
    return deadband_compensate(test.command, drive.valve.dead_band)


# ---------------------------------------------------------------------------- the rig
class OpenLoopRig:
    """Power unit, four drives and arm at the co-simulation's fixed step, without controller.

    The components step in :data:`cosim.core.system.COUPLING_ORDER` (the Gauss-Seidel order of the
    master), each reading the latest outputs of the others, as the master transfers them:
    a drive the supply pressure and its stroke and velocity, the power unit the sum of the
    drives' mean supply flows, the arm the drives' mean forces ``force_mean``. A stroke the arm
    pushes a little into an end stop is passed to the drive clamped to its stroke, as the
    drive FMUs clamp their input.
    """

    COMPONENTS = (*CYLINDERS, "hpu", "arm")

    def __init__(self, x0, drives: list[DriveParams] | None = None,
                 pu_params: PowerUnitParams | None = None, arm_params: ArmParams | None = None,
                 step_size: float = STEP_SIZE):
        drives = [verification_drive_params(n) for n in CYLINDERS] if drives is None else drives
        if [d.name for d in drives] != list(CYLINDERS):
            raise ValueError(f"drives must be {', '.join(CYLINDERS)} in this order")
        self.h = float(step_size)
        self.arm = Arm(arm_params, x0=x0)
        self.drives = [ValveCylinder(p) for p in drives]
        self.hpu = PowerUnit(pu_params)
        self.order = tuple(n for n in COUPLING_ORDER if n in self.COMPONENTS)
        calls = {name: partial(self._step_drive, i) for i, name in enumerate(CYLINDERS)}
        calls.update(hpu=self._step_hpu, arm=self._step_arm)
        self._calls = [calls[n] for n in self.order]
        self.u = [0.0] * 4
        self.k = 0

    @property
    def t(self) -> float:
        """Time (s) of the present state (integer clock)."""
        return self.k * self.h

    def initialize(self) -> None:
        """Static equilibrium at the arm's posture with every valve closed."""
        f_hold = self.arm.holding_forces()
        p_s = self.hpu.params.p_cmd
        for d, x, f in zip(self.drives, self.arm.get_state()[:4], f_hold, strict=True):
            d.initialize(p_s=p_s, x=x, force=f, t=0.0)
        self.hpu.initialize(p_s=p_s, q_load=sum(d.q_s for d in self.drives))
        self.k = 0

    def step(self, u) -> None:
        """One communication step from ``t`` with the valve commands ``u`` (%) held."""
        self.u = [float(a) for a in u]
        t = self.t
        for call in self._calls:
            call(t)
        self.k += 1

    def _step_drive(self, i: int, t: float) -> None:
        d = self.drives[i]
        s = self.arm.get_state()
        x = min(max(s[i], 0.0), d.stroke)
        d.step(self.u[i], self.hpu.p_s, x, s[4 + i], self.h, t)

    def _step_hpu(self, t: float) -> None:
        self.hpu.step(sum(d.q_s for d in self.drives), self.h)

    def _step_arm(self, t: float) -> None:
        self.arm.step([d.force_mean for d in self.drives], (0.0, 0.0), self.h)


# ---------------------------------------------------------------------------- one run
@dataclass
class StepRecord:
    """Time series of one step test, one row per 1 ms step (SI units, commands in %)."""

    test: StepTest
    t: np.ndarray
    command: np.ndarray          # Uref of the stepped valve
    u: np.ndarray                # (n, 4) commands at the valves
    x: np.ndarray                # (n, 4) strokes
    v: np.ndarray                # (n, 4)
    p_a: np.ndarray              # (n, 4)
    p_b: np.ndarray              # (n, 4)
    x_v: np.ndarray              # (n, 4) spool positions
    p_s: np.ndarray
    q_pump: np.ndarray
    q_supply: np.ndarray
    tool_y: np.ndarray
    rig: OpenLoopRig = field(repr=False)

    @property
    def drives(self) -> list[ValveCylinder]:
        """The rig's drives after the run (their parameters, orifice models and areas)."""
        return self.rig.drives

    def columns(self) -> dict[str, np.ndarray]:
        cols = {"t": self.t, "command": self.command}
        for key in ("u", "x", "v", "p_a", "p_b", "x_v"):
            arr = getattr(self, key)
            cols.update({f"{key}_{c}": arr[:, j] for j, c in enumerate(CYLINDERS)})
        cols.update(p_s=self.p_s, q_pump=self.q_pump, q_supply=self.q_supply,
                    tool_y=self.tool_y)
        return cols

    def write_csv(self, path: Path) -> Path:
        return write_columns(path, self.columns())


def write_columns(path: str | Path, cols: dict[str, np.ndarray]) -> Path:
    """Write equal-length columns ``{name: array}`` as a CSV with a header row."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows(zip(*(c.tolist() for c in cols.values()), strict=True))
    return Path(path)


def rig_parameters(parameters: dict | None = None):
    """The drives, power unit and arm parameter sets of the rig with settings ``parameters``
    (``{instance or group: {name: value}}`` as on the command line, for ``hpu``, the drives
    and ``arm``; :mod:`components.parameters.settings`); the drives keep their section 3.2
    command delays unless a setting changes them."""
    from components.errors import ParameterError
    from components.parameters.settings import (
        arm_from_settings,
        drive_from_settings,
        power_unit_from_settings,
    )
    from cosim.core.system import expand_groups

    p = expand_groups(parameters)
    extra = sorted(set(p) - {"hpu", "arm", *CYLINDERS})
    if extra:
        raise ParameterError(f"the step tests have no {', '.join(map(repr, extra))}; "
                             f"instances: hpu, {', '.join(CYLINDERS)}, arm")
    drives = [drive_from_settings(n, **{"command_delay": VERIFICATION_COMMAND_DELAYS[n],
                                        **p.get(n, {})}) for n in CYLINDERS]
    return drives, power_unit_from_settings(**p.get("hpu", {})), arm_from_settings(
        **p.get("arm", {}))


def run_step_test(test: StepTest, duration: float | None = None,
                  parameters: dict | None = None) -> StepRecord:
    """Simulate ``test`` for ``duration`` s (default ``test.duration``), with settings
    ``parameters`` (:func:`rig_parameters`)."""
    duration = test.duration if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > test.t_step):
        raise ValueError(f"duration must be longer than the {test.t_step:g} s before the step, "
                         f"got {duration!r}")
    drives, pu, arm = rig_parameters(parameters)
    rig = OpenLoopRig(test.posture.strokes, drives, pu, arm)
    rig.initialize()
    i = test.index
    u_on = valve_command(test, rig.drives[i].params)
    n = int(round(duration / rig.h))
    k_step = int(round(test.t_step / rig.h))
    states = np.empty((n + 1, 4 + 5 * 4))
    u = np.zeros((n + 1, 4))             # row k: the commands applied from t_k on
    u[k_step:, i] = u_on
    cmd = np.where(np.arange(n + 1) >= k_step, test.command, 0.0)

    def put(k: int) -> None:
        ds = rig.drives
        states[k] = (rig.hpu.p_s, rig.hpu.q_pump, sum(d.q_s for d in ds), rig.arm.tool()[1],
                     *rig.arm.get_state(), *(d.p_a for d in ds), *(d.p_b for d in ds),
                     *(d.x_v for d in ds))

    put(0)
    for k in range(n):
        rig.step(u[k])
        put(k + 1)
    blk = [states[:, 4 + 4 * j: 8 + 4 * j] for j in range(5)]
    return StepRecord(test, np.arange(n + 1) * rig.h, cmd, u, *blk, states[:, 0], states[:, 1],
                      states[:, 2], states[:, 3], rig)


# ---------------------------------------------------------------------------- measuring
@dataclass(frozen=True)
class Signal:
    """Measured figures of one signal of a step test (SI units; ``settling`` s after the step)."""

    before: float
    lo: float
    hi: float
    level: float
    settling: float | None


def _settling(t, y, level, band, t0, t1) -> float | None:
    m = (t >= t0) & (t <= t1)
    out = np.flatnonzero(np.abs(y[m] - level) > band)
    if out.size == 0:
        return 0.0
    last = out[-1]
    tm = t[m]
    if last + 1 >= tm.size:
        return None
    return float(tm[last + 1] - t0)


def measure(rec: StepRecord) -> dict:
    """The figures of a step test that the table and the tests use (see module docstring)."""
    test = rec.test
    i = test.index
    t = rec.t
    k0 = int(round(test.t_step / (t[1] - t[0])))
    t0 = t[k0]
    x = rec.x[:, i]
    # the end stop the piston moves towards
    if test.command > 0:
        near = x > rec.rig.arm.params.stop_upper[i] - END_STOP_CLEARANCE
    else:
        near = x < rec.rig.arm.params.end_stops.lower + END_STOP_CLEARANCE
    hits = np.flatnonzero(near & (t > t0))
    t_stop = float(t[hits[0]]) if hits.size else None
    t1 = t_stop if t_stop is not None else float(t[-1])
    win = (t >= t0 + 0.5 * (t1 - t0)) & (t <= t1)
    free = t <= t1

    def signal(y, band) -> Signal:
        level = float(np.mean(y[win]))
        return Signal(float(y[k0]), float(np.min(y[free])), float(np.max(y[free])), level,
                      _settling(t, y, level, band, t0, t1))

    v = rec.v[:, i]
    v_level = float(np.mean(v[win]))
    drive = rec.drives[i]
    db = drive.params.valve.dead_band
    q_a = q_b = 0.0             # the valve's port flows at the recorded spool and pressures
    for k in np.flatnonzero(win):
        qa, qb = drive.orifice.flows(opening(float(rec.x_v[k, i]), db), float(rec.p_s[k]),
                                     float(rec.p_a[k, i]), float(rec.p_b[k, i]))
        q_a += qa
        q_b += qb
    nw = int(np.count_nonzero(win))
    ground = PalletParams().ground_y
    below = np.flatnonzero(rec.tool_y < ground)
    held = [j for j in range(4) if j != i]
    drift = np.abs(rec.x[:, held] - rec.x[0, held]).max(axis=0)
    return {
        "p_a": signal(rec.p_a[:, i], SETTLE_BAND_PRESSURE),
        "p_b": signal(rec.p_b[:, i], SETTLE_BAND_PRESSURE),
        "p_s": signal(rec.p_s, SETTLE_BAND_PRESSURE),
        "x": Signal(float(x[k0]), float(np.min(x[free])), float(np.max(x[free])), v_level,
                    _settling(t, v, v_level, SETTLE_BAND_VELOCITY * abs(v_level), t0, t1)),
        "v_valve_a": q_a / nw / drive.area_a,       # piston speed the valve's A flow allows
        "v_valve_b": -q_b / nw / drive.area_b,      # ... and its B flow
        "t_end_stop": t_stop,
        "held_drift": {CYLINDERS[j]: float(d) for j, d in zip(held, drift, strict=True)},
        "tool_clearance": float(np.min(rec.tool_y) - ground),
        "t_ground": float(t[below[0]]) if below.size else None,
        "x_ground": float(x[below[0]]) if below.size else None,
        "q_pump_max": float(np.max(rec.q_pump)),
        "q_pump_limit": rec.rig.hpu.q_max,
    }


# ---------------------------------------------------------------------------- the table
TABLE_COLUMNS = ("test", "signal", "thesis_figure", "thesis_shows", "axis_lo", "axis_hi",
                 "unit", "before", "min", "max", "level", "level_unit", "settling_s",
                 "inside_axis", "note")


def _f(v: float | None, decimals: int = 1) -> str:
    if v is None:
        return ""
    r = round(v, decimals)
    return f"{r if r != 0 else 0.0:.{decimals}f}"


def table_rows(results: dict[str, tuple[StepRecord, dict]]) -> list[dict]:
    """Rows of the comparison table (pressures in bar, strokes in m, velocity in m/s)."""
    rows = []
    for name, (rec, m) in results.items():
        test = rec.test
        th = test.thesis
        dur = rec.t[-1] - rec.t[0]
        delay = (f"{test.command_delay * 1e3:.0f} ms"
                 + (f" + {rec.drives[test.index].params.valve.spool.delay * 1e3:.0f} ms valve"
                    if rec.drives[test.index].params.valve.spool.delay else ""))
        head = f"{name} {test.command:+g} %, {delay}"
        win = f"time axis {th.time_axis[0]:g}-{th.time_axis[1]:g} s ({dur:g} s simulated)"
        stop = m["t_end_stop"]
        for key, axis, fig, side in (("p_a", th.p_a, th.figure, "chamber A, upper panel"),
                                     ("p_b", th.p_b, th.figure, "chamber B, lower panel"),
                                     ("p_s", th.p_s, th.supply_figure, "supply pressure")):
            s = m[key]
            rows.append({
                "test": head, "signal": f"P_{key[2].upper()}" if key != "p_s" else "P_S",
                "thesis_figure": fig,
                "thesis_shows": f"{side}: axis labelled {axis.text()}, curves not printed; {win}",
                "axis_lo": axis.lo / BAR, "axis_hi": axis.hi / BAR, "unit": "bar",
                "before": s.before / BAR, "min": s.lo / BAR, "max": s.hi / BAR,
                "level": s.level / BAR, "level_unit": "bar", "settling_s": s.settling,
                "inside_axis": axis.verdict(s.lo, s.hi),
                "note": "; ".join(n for n in (
                    f"until the end stop at {stop:.2f} s" if stop is not None else "",
                    f"pump at its maximum flow ({m['q_pump_limit'] * 6e4:.0f} l/min)"
                    if key == "p_s" and m["q_pump_max"] > 0.999 * m["q_pump_limit"] else "")
                    if n),
            })
        s = m["x"]
        rows.append({
            "test": head, "signal": f"x_{test.cylinder}",
            "thesis_figure": f"section {test.section}",
            "thesis_shows": th.remark, "axis_lo": None, "axis_hi": None, "unit": "m",
            "before": s.before, "min": s.lo, "max": s.hi, "level": s.level,
            "level_unit": "m/s", "settling_s": s.settling,
            "inside_axis": ("end stop not reached" if stop is None
                            else f"end stop at {stop:.2f} s"),
            "note": (f"valve flow allows {m['v_valve_a']:+.3g} m/s (A), "
                     f"{m['v_valve_b']:+.3g} m/s (B); "
                     + (f"tool at least {m['tool_clearance']:.2f} m above the ground"
                        if m["t_ground"] is None else
                        f"tool passes the ground level at {m['t_ground']:.2f} s "
                        f"(x_{test.cylinder} {m['x_ground']:.3f} m)")),
        })
        drift = m["held_drift"]
        rows.append({
            "test": head, "signal": "held cylinders", "thesis_figure": "",
            "thesis_shows": "not printed", "axis_lo": None, "axis_hi": None, "unit": "m",
            "before": None, "min": None, "max": max(drift.values()), "level": None,
            "level_unit": "", "settling_s": None, "inside_axis": "",
            "note": "closed valves; largest drift " + ", ".join(
                f"{c} {d * 1e3:.1f} mm" for c, d in drift.items()),
        })
    return rows


def write_table_csv(rows: list[dict], path: Path) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r[k] is None else r[k]) for k in TABLE_COLUMNS})
    return path


def format_markdown(rows: list[dict]) -> str:
    """The table as Markdown: thesis beside ours, one row per signal and test."""
    out = ["| test | signal | thesis | ours: before step | ours: min - max | ours: level "
           "while moving | ours: settling | ours against the thesis axis |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        u = r["unit"]
        if r["signal"] == "held cylinders":
            cells = ["", "", f"max {r['max'] * 1e3:.1f} mm", "", r["note"]]
        else:
            d = 3 if u == "m" else 1
            sign = "+" if r["level_unit"] == "m/s" else ""
            settle = "not settled" if r["settling_s"] is None else f"{r['settling_s']:.2f} s"
            verdict = r["inside_axis"] + (f"; {r['note']}" if r["note"] else "")
            cells = [f"{_f(r['before'], d)} {u}", f"{_f(r['min'], d)} - {_f(r['max'], d)} {u}",
                     f"{r['level']:{sign}.3g} {r['level_unit']}", settle, verdict]
        thesis = (f"{r['thesis_figure']}: {r['thesis_shows']}" if r["thesis_figure"]
                  else r["thesis_shows"])
        out.append("| " + " | ".join([r["test"], r["signal"], thesis, *cells]) + " |")
    return "\n".join(out)


# ---------------------------------------------------------------------------- figures
def _command_limits(th: ThesisFigure) -> tuple[float, float]:
    top = 1.1 * max(abs(a) for a in th.command_axis)
    return -top, top


def plot_step_test(rec: StepRecord, m: dict, path: Path) -> Path:
    """Stroke, chamber pressures and supply pressure over time, the thesis' axis ranges shaded."""
    from cosim.core.plots import plt, save_figure

    test = rec.test
    th = test.thesis
    i = test.index
    t = rec.t
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 9.0), sharex=True)
    fig.suptitle(f"{test.cylinder} valve step {test.command:+g} % (delay "
                 f"{test.command_delay * 1e3:.0f} ms), posture of section {test.section}\n"
                 f"ours against the axis ranges of {th.figure} and {th.supply_figure}",
                 fontsize=10)
    ax = axes[0]
    ax.plot(t, rec.x[:, i], "b", lw=1.0, label=f"x_{test.cylinder}")
    for j, c in enumerate(CYLINDERS):
        if j != i:
            ax.plot(t, rec.x[:, j], lw=0.8, alpha=0.6, label=f"x_{c} (held)")
    ax.set_ylabel("stroke [m]")
    ax.legend(loc="best", fontsize=7)
    cmd = ax.twinx()
    cmd.plot(t, rec.command, "k--", lw=0.8)
    cmd.set_ylim(*_command_limits(th))
    cmd.set_ylabel("Uref [%]")
    for ax, key, axis, label in ((axes[1], "p_a", th.p_a, "P_A"), (axes[2], "p_b", th.p_b, "P_B"),
                                 (axes[3], "p_s", th.p_s, "P_S")):
        y = rec.p_s if key == "p_s" else getattr(rec, key)[:, i]
        ax.axhspan(axis.lo / BAR, axis.hi / BAR, color="0.85", zorder=0,
                   label=f"{th.supply_figure if key == 'p_s' else th.figure} axis range")
        ax.plot(t, y / BAR, "g", lw=1.0, label=f"{label} simulated")
        ax.set_ylabel(f"{label} [bar]")
        ax.legend(loc="best", fontsize=7)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return save_figure(fig, path)


def plot_supply(results: dict[str, tuple[StepRecord, dict]], path: Path) -> Path:
    """Supply pressure of every test in one figure, as Figure 3.13 shows it."""
    from cosim.core.plots import plt, save_figure

    n = len(results)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.0 * rows), squeeze=False)
    fig.suptitle("Supply pressure in the step tests (Figure 3.13 axis ranges shaded)",
                 fontsize=10)
    for ax, (name, (rec, _)) in zip(axes.flat, results.items(), strict=False):
        th = rec.test.thesis
        ax.axhspan(th.p_s.lo / BAR, th.p_s.hi / BAR, color="0.85", zorder=0,
                   label=f"{th.supply_figure} axis")
        ax.plot(rec.t, rec.p_s / BAR, "g", lw=1.0, label="P_S simulated")
        ax.set_title(f"{name} {rec.test.command:+g} %", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("supply pressure [bar]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=7)
        c = ax.twinx()
        c.plot(rec.t, rec.command, "k--", lw=0.8)
        c.set_ylim(*_command_limits(th))
        c.set_ylabel("Uref [%]")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return save_figure(fig, path)


# ---------------------------------------------------------------------------- command
def check_out_dir(out: Path) -> Path:
    """Create the output folder; ``ValueError`` naming ``--out`` if it cannot be one."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out: cannot create the folder {out}: {exc.strerror or exc}") from None
    return out


def run_verification(out: Path, tests=None, duration: float | None = None,
                     parameters: dict | None = None) -> dict:
    """Run the step tests ``tests`` (names; default all four), write table, series and figures;
    ``parameters`` change the rig (:func:`rig_parameters`).

    Returns ``{"rows", "markdown", "files", "results"}``.
    """
    out = check_out_dir(out)
    names = list(STEP_TESTS) if not tests else list(dict.fromkeys(tests))
    unknown = [n for n in names if n not in STEP_TESTS]
    if unknown:
        raise ValueError(f"unknown step test {unknown[0]!r}; expected one of "
                         f"{', '.join(STEP_TESTS)}")
    rig_parameters(parameters)   # a bad setting fails before the first test
    results = {}
    files = []
    for name in names:
        rec = run_step_test(STEP_TESTS[name], duration, parameters)
        m = measure(rec)
        results[name] = (rec, m)
        files.append(rec.write_csv(out / f"verify_{name}.csv"))
        files.append(plot_step_test(rec, m, out / f"verify_{name}.png"))
    files.append(plot_supply(results, out / "verify_supply.png"))
    rows = table_rows(results)
    md = format_markdown(rows)
    files.append(write_table_csv(rows, out / "verification.csv"))
    (out / "verification.md").write_text(md + "\n")
    files.append(out / "verification.md")
    return {"rows": rows, "markdown": md, "files": files, "results": results}



# ---------------------------------------------------------------------------- command
def add_arguments(sp) -> None:
    """``python -m cosim verify``: the open-loop valve step tests of section 3.2."""
    from components.parameters.names import CYLINDERS

    from .options import parameter_options

    sp.add_argument("--out", type=Path, default=Path("verification"),
                    help="folder for the table (verification.csv, .md), the time series and "
                         "the figures (default: %(default)s)")
    sp.add_argument("--test", action="append", choices=CYLINDERS,
                    help="step test by the stepped cylinder (repeat for several; default: all)")
    sp.add_argument("--duration", type=float, default=None,
                    help="simulated time of each test in s, the step at 0.5 s (default: the "
                         "length of the thesis figure's time axis)")
    parameter_options(sp)


def command(args) -> int:
    """The ``verify`` subcommand: exit 0, or 2 for a bad option (named in the message)."""
    if args.duration is not None and not args.duration > T_STEP:
        print(f"error: --duration must be longer than the {T_STEP:g} s before the step, got "
              f"{args.duration:g}", file=sys.stderr)
        return 2
    from components.errors import ParameterError
    from cosim.core.parameters import ParameterFileError, collect

    try:
        check_out_dir(args.out)
        parameters = collect(args.params, args.assignments)
        rig_parameters(parameters)
    except (ValueError, ParameterFileError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    doc = run_verification(args.out, args.test, duration=args.duration, parameters=parameters)
    print(doc["markdown"])
    print(f"\nwritten to {Path(args.out).resolve()}: "
          + ", ".join(p.name for p in doc["files"]))
    return 0
