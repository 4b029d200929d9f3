"""Monolithic reference simulation: the whole rig in one process, integrated together.

This is the yardstick for the co-simulation. All continuous parts - power unit, the four
valve-cylinder drives, the arm and the load - are one ODE system (:class:`SystemRates`),
composed of the components' public kernels (the continuous forms ``drive_rates`` and
``pump_rates`` of :mod:`components.kernels.hydraulics`, gathered by its ``rig_rates``;
``arm_tool``, ``arm_rates`` and the loads' forces of :mod:`components.kernels.mechanics`,
gathered by its ``rig_arm_rates``: the same code the FMUs step with, compiled when the
components are) and integrated at tight tolerances by a well-kept
stiff solver: SUNDIALS' CVODE (variable-order BDF with a dense Newton solve, through
scikit-sundae; the default) or scipy's Radau IIA (``integrator="scipy"``).

The PLC is discrete: at every 1 ms sample the controller reads the state (quantised positions,
dipper pressures, supply pressure), computes the four valve commands, and these are held
(zero-order hold) over the next millisecond; the valves' pure delays (4WRKE 8 ms, optional
command delays) are applied to that command record, exactly, because they are whole numbers of
samples. The held commands make the right-hand side jump at every sample, so CVODE is started
afresh there (its multistep history would straddle the jump); Radau is a one-step method and
simply continues, its derivative re-evaluated with the new commands, its step size, Jacobian
and LU factors carried over.

Start: static equilibrium. The arm is at rest at the scenario's posture; each drive's chamber
pressures hold the cylinder force that keeps the arm (and the initial load force) in balance,
with ``P_A + P_B = P_S`` (null pressures of a centred valve, :meth:`ValveCylinder.null_pressures`);
the power unit is at its set pressure delivering its leakage; the controller starts with zero
error. Nothing jolts at ``t = 0``.

The default ``rtol = 1e-5`` is converged: ten times tighter tolerances change the dipper
position by far less than 1 um RMS (``tests/test_reference.py``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from components.controllers import make_controller
from components.drive import ValveCylinder
from components.errors import InputRangeError, ParameterError
from components.experiments import Scenario, get_scenario
from components.mechanics import Arm
from components.parameters.names import CYLINDERS
from components.power_unit import PowerUnit
from components.trajectory import Trajectory

from ..core.results import RunResult
from ..core.system import POSTURE, builder_args, check_overrides
from .rates import LoadForm, SystemRates
from .solvers import (
    INTEGRATORS,
    Cvode,
    Radau,
    SimulationError,
    cvode_available,
    default_integrator,
)

SAMPLE_TIME = 1e-3
"""PLC sample time (s)."""

DIPPER = 1


@dataclass
class Tolerances:
    """Error tolerances of the reference integrator (relative, and absolute per kind of state)."""

    rtol: float = 1e-5
    atol_pressure: float = 1.0        # Pa
    atol_spool: float = 1e-6          # %
    atol_swash: float = 1e-9          # -
    atol_position: float = 1e-10      # m
    atol_velocity: float = 1e-9       # m/s

    def tightened(self, factor: float) -> Tolerances:
        """All tolerances divided by ``factor``."""
        return Tolerances(*(getattr(self, f) / factor for f in self.__dataclass_fields__))


@dataclass
class ReferenceSimulation:
    """Builds, initialises and runs one scenario x controller monolithically.

    Parameters
    ----------
    scenario : Scenario or str
    controller : str
        ``p``, ``vff-pi-hp`` or ``3smc``.
    tolerances : Tolerances
    duration : float, optional
        Simulated time (s); default the scenario's.
    parameters : dict, optional
        Settings ``{instance: {name: value}}`` as on the co-simulation (the instance names of
        :data:`cosim.core.system.INSTANCES`, the settings of
        :data:`cosim.core.system.SETTINGS` and the
        arm's initial strokes ``x0_<cylinder>``); the components are built from them by the
        same functions as the FMUs'. Checked here: a bad name or value raises
        :class:`~components.errors.ParameterError` naming it.
    native : bool, optional
        Evaluate the right-hand side with the compiled kernels (:mod:`components.native`: the
        same numbers to the last bit, many times faster) or the Python ones; ``None`` (default)
        takes the compiled ones when available and ``BACKHOE_NATIVE`` is not 0.
    integrator : str, optional
        ``"cvode"``: SUNDIALS' CVODE (BDF, orders 1-5, dense Newton solve with a
        difference-quotient Jacobian; scikit-sundae), started afresh at every sample;
        ``"scipy"``: :class:`scipy.integrate.Radau` (order 5), continued across the samples.
        ``None`` (default): :func:`default_integrator`.
    """

    scenario: Scenario | str
    controller: str
    tolerances: Tolerances = field(default_factory=Tolerances)
    duration: float | None = None
    parameters: dict | None = None
    native: bool | None = None
    integrator: str | None = None
    #: the solver's limit of steps within one 1 ms sample (it takes a few): a run whose
    #: tolerances cannot be met fails there instead of running on for hours
    max_steps_per_sample = 100_000

    def __post_init__(self) -> None:
        if self.integrator is None:
            self.integrator = default_integrator()
        if self.integrator not in INTEGRATORS:
            raise ParameterError(f"integrator = {self.integrator!r}: expected one of "
                                 f"{', '.join(INTEGRATORS)}")
        if self.integrator == "cvode" and not cvode_available():
            raise ParameterError("integrator = 'cvode' needs scikit-sundae "
                                 "(pip install scikit-sundae)")
        if isinstance(self.scenario, str):
            self.scenario = get_scenario(self.scenario)
        sc = self.scenario
        self.duration = sc.duration if self.duration is None else float(self.duration)
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise InputRangeError(f"duration must be > 0 s, got {self.duration!r}")
        self.trajectory = Trajectory(sc.profile)
        settings = check_overrides(self.parameters, sc.name, self.controller, "reference")
        self.parameters = settings
        ctrl = settings.get("ctrl", {})
        if ctrl.get("sample_time", SAMPLE_TIME) != SAMPLE_TIME:
            raise ParameterError(f"ctrl.sample_time = {ctrl['sample_time']!r}: the reference "
                                 f"samples the controller every {SAMPLE_TIME:g} s")

        def built(inst):
            values = {k: v for k, v in settings.get(inst, {}).items() if k not in POSTURE}
            return builder_args(inst, values, sc.load, self.controller, sc.name)

        self.pu_params = built("hpu")
        self.hpu = PowerUnit(self.pu_params, native=self.native)
        self.drives = [ValveCylinder(built(n), native=self.native) for n in CYLINDERS]
        self.arm_params = built("arm")
        x0 = list(sc.initial_strokes(self.trajectory.evaluate(0.0)[0]))
        for i, name in enumerate(POSTURE):
            x0[i] = settings.get("arm", {}).get(name, x0[i])
        self.x0 = tuple(float(a) for a in x0)
        self.arm = Arm(self.arm_params, x0=self.x0, native=self.native)
        self.load = LoadForm(sc.load, built("load"), native=self.native)
        self.ctrl = make_controller(self.controller, built("ctrl"), x_hold=self.x0)
        self.rates = SystemRates(self.hpu, self.drives, self.arm, self.load)
        self.n_states = self.rates.n_states
        self._delays = [int(round(d.delay / SAMPLE_TIME)) for d in self.drives]
        self.stats = None   # the solver's counters after a run

    @property
    def arm_index(self) -> int:
        """Index of the arm's first stroke in the state vector (strokes, then velocities)."""
        return self.rates.ix

    # ------------------------------------------------------------------ model
    def initial_state(self) -> np.ndarray:
        """Static equilibrium at the scenario's posture (see module docstring)."""
        r = self.rates
        y = np.zeros(self.n_states)
        y[r.ix:r.ix + 4] = self.x0
        self.load.initialize()
        y[r.il:] = self.load.state_vector()
        tool = r.tool(y)
        ft = self.load.force(tool, y, r.il)
        f_hold = self.arm.holding_forces(ft)   # rest: f_cyl + J^T f_tool - G = 0
        p_s = self.pu_params.p_cmd
        for d, i0, x, f in zip(self.drives, r.offsets, self.x0, f_hold, strict=True):
            d.initialize(p_s=p_s, x=x, force=f)
            y[i0:i0 + d.n_states] = d.state_vector()
        self.hpu.initialize(p_s=p_s, q_load=0.0)
        y[:PowerUnit.n_states] = self.hpu.state_vector()
        return y

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """Time derivative of the whole state with the held (delayed) valve commands."""
        return self.rates.evaluate(y)

    def _atol(self) -> np.ndarray:
        tol = self.tolerances
        r = self.rates
        a = np.empty(self.n_states)
        a[0] = tol.atol_pressure
        a[1:4] = tol.atol_swash
        for d, i0 in zip(self.drives, r.offsets, strict=True):
            a[i0:i0 + d.n_spool] = tol.atol_spool
            a[i0 + d.n_spool:i0 + d.n_states] = tol.atol_pressure
        a[r.ix:r.ix + 4] = tol.atol_position
        a[r.ix + 4:r.ix + 8] = tol.atol_velocity
        a[r.il:] = self.load.atol(tol.atol_position, tol.atol_velocity)
        return a

    # ------------------------------------------------------------------ run
    def run(self, progress=None, recorder=None, should_stop=None) -> RunResult:
        """Simulate; returns the recorded time series (one row per 1 ms sample).

        ``progress(k, n)`` is called every 100 samples if given. On a failure the samples
        recorded so far are returned in the result with ``error`` set; nothing is lost.
        ``recorder`` receives the rows (default: an in-memory :class:`RunResult`);
        ``should_stop()`` is asked before every sample (an interrupt ends the run there).
        """
        wall0 = time.perf_counter()
        n = int(round(self.duration / SAMPLE_TIME))
        y = self.initial_state()
        rec = recorder if recorder is not None else RunResult.empty(
            self.scenario.name, self.controller, "reference", n + 1)
        rtol = float(self.tolerances.rtol)
        atol = self._atol()
        if not (math.isfinite(rtol) and rtol > 0.0):
            raise ParameterError(f"rtol must be finite and > 0, got {rtol!r}")
        if not np.all(np.isfinite(atol) & (atol >= 0.0)):
            raise ParameterError("every atol must be finite and >= 0")
        solver = (Cvode if self.integrator == "cvode" else Radau)(
            self.rates, rtol, atol, self.max_steps_per_sample)
        keep = max(self._delays) + 1
        u_hist: deque[list[float]] = deque(maxlen=keep)   # the commands the delays still need
        held = [0.0] * len(self.drives)
        error = None
        for k in range(n + 1):
            t = k * SAMPLE_TIME
            if should_stop is not None and should_stop():
                error = (f"reference {self.scenario.name}/{self.controller}: interrupted at "
                         f"t = {t:.6g} s")
                break
            u = self._sample(k, t, y, rec)
            if k == n:
                break
            u_hist.append(u)
            for i, dk in enumerate(self._delays):
                held[i] = u_hist[-1 - dk][i] if k >= dk else 0.0
            self.rates.hold(held)
            try:
                y = solver.advance(t, t + SAMPLE_TIME, y)
            except (SimulationError, ValueError, ArithmeticError) as exc:
                error = f"reference {self.scenario.name}/{self.controller} at t = {t:.3f} s: {exc}"
                rec.truncate(k + 1)
                break
            if progress is not None and k % 100 == 0:
                progress(k, n)
        self.stats = solver.stats
        rec.finish(wall_time=time.perf_counter() - wall0, error=error)
        return rec

    def _sample(self, k: int, t: float, y: np.ndarray, rec: RunResult) -> list[float]:
        r = self.rates
        ix = r.ix
        xs = y[ix:ix + 4]
        vs = y[ix + 4:ix + 8]
        x_ref, v_ref, a_ref, _ = self.trajectory.evaluate(t)
        dip = self.drives[DIPPER]
        i0 = r.offsets[DIPPER]
        yd = y[i0:i0 + dip.n_states]
        p_a, p_b = float(yd[-2]), float(yd[-1])
        p_s = float(y[0])
        u = self.ctrl.step(x_ref, v_ref, xs.tolist(), p_a, p_b, p_s)
        f, _, x_v = dip.outputs_from_state(yd.tolist(), p_s)
        tool = r.tool(y)
        ft = self.load.force(tool, y, r.il)
        q_s = sum(d.outputs_from_state(y[i:i + d.n_states].tolist(), p_s)[1]
                  for d, i in zip(self.drives, r.offsets, strict=True))
        rec.put(k, t=t, x_ref=x_ref, v_ref=v_ref, a_ref=a_ref, x=xs, v=vs, u=u,
                p_a=p_a, p_b=p_b, p_s=p_s, x_v=x_v, f_dipper=f, q_supply=q_s,
                swash=min(max(float(y[1]), 0.0), 1.0), tool=tool[:2], f_tool=ft)
        return [float(a) for a in u]


def run_reference(scenario: str, controller: str, **kwargs) -> RunResult:
    """Convenience: build and run one reference simulation."""
    return ReferenceSimulation(scenario, controller, **kwargs).run()
