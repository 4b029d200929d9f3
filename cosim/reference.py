"""Monolithic reference simulation: the whole rig in one process, integrated together.

This is the yardstick for the co-simulation. All continuous parts - power unit, the four
valve-cylinder drives, the arm and the load - are one ODE system, assembled from the *same*
component code the FMUs call (their ``derivatives`` / ``arm_rhs`` forms), and integrated with
the implicit Radau IIA method at tight tolerances (scipy's algorithm, compiled: see below).
The PLC is discrete: at every 1 ms sample the controller reads the state (quantised positions,
dipper pressures, supply pressure), computes the four valve commands, and these are held
(zero-order hold) over the next millisecond; the valves' pure delays (4WRKE 8 ms, optional
command delays) are applied to that command record, exactly, because they are whole numbers of
samples.

Start: static equilibrium. The arm is at rest at the scenario's posture; each drive's chamber
pressures hold the cylinder force that keeps the arm (and the initial load force) in balance,
with ``P_A + P_B = P_S`` (null pressures of a centred valve, :meth:`ValveCylinder.null_pressures`);
the power unit is at its set pressure delivering its leakage; the controller starts with zero
error. Nothing jolts at ``t = 0``.

Radau is a one-step method, so it is simply continued across each sample boundary: it is made to
end its last step exactly on the boundary, the derivative is re-evaluated with the new held
commands, and step size, Jacobian and LU factors carry over. ``integrator="radau-c"`` (the
default when the compiled kernels are available) runs scipy's algorithm compiled, over the whole
right-hand side in C (``components/kernels.c``: the same numbers as
:meth:`ReferenceSimulation.rhs` to the last bit), one call per sample; it takes the same steps
as scipy up to rounding (the same number of Jacobians and LU factorisations over a second), in
about a sixteenth of the wall time. ``integrator="scipy"`` runs :class:`scipy.integrate.Radau`.

The default ``rtol = 1e-5`` is converged: ten times tighter tolerances change the dipper
position by about 1e-4 um RMS (``tests/test_reference.py``), far below 1 um.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import Radau

from components.controllers import make_controller
from components.drive import ValveCylinder
from components.errors import InputRangeError, ParameterError
from components.experiments import Scenario, get_scenario
from components.loads import ChainLoad, NoLoad, PalletLoad, make_load
from components.mechanics import arm_model, holding_forces
from components.mechanics.integration import accel_kernel
from components.mechanics.kinematics import tool_kernel
from components.native import NativeUnavailable
from components.native import status as _native_status
from components.parameters.names import CYLINDERS
from components.power_unit import PowerUnit
from components.trajectory import Trajectory

from .results import RunResult
from .system import POSTURE, builder_args, check_overrides

SAMPLE_TIME = 1e-3
"""PLC sample time (s)."""

DIPPER = 1

INTEGRATORS = ("scipy", "radau-c")
"""The reference's integrators: scipy's Radau over :meth:`ReferenceSimulation.rhs`, or the
same Radau IIA algorithm in C over the compiled right-hand side (``components/kernels.c``)."""

_RADAU_FAILURES = {1: "step size fell below 10 ulp of t (the error or the Newton iteration "
                      "cannot be controlled)",
                   2: "the state or its derivative became non-finite",
                   3: "more than {max_steps} steps in one sample (the tolerances cannot be met)"}


class SimulationError(RuntimeError):
    """A simulation run failed; the message names the run and the time."""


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
        :data:`cosim.system.INSTANCES`, the settings of :data:`cosim.system.SETTINGS` and the
        arm's initial strokes ``x0_<cylinder>``); the components are built from them by the
        same functions as the FMUs'. Checked here: a bad name or value raises
        :class:`~components.errors.ParameterError` naming it.
    native : bool, optional
        Evaluate the right-hand side with the compiled kernels (:mod:`components.native`: the
        same numbers to the last bit, several times faster) or the Python ones; ``None``
        (default) takes the compiled ones when available and ``BACKHOE_NATIVE`` is not 0.
    integrator : str, optional
        ``"radau-c"``: scipy's Radau IIA algorithm (order 5, its step-size control, Newton
        iteration and Jacobian policy, adaptive finite-difference Jacobian) compiled with the
        whole right-hand side (``components/kernels.c``), which needs the compiled kernels;
        ``"scipy"``: :class:`scipy.integrate.Radau` over :meth:`rhs`. Same tolerances, the same
        decisions up to rounding (``tests/test_reference_radau.py``). ``None`` (default):
        ``"radau-c"`` when the compiled kernels are in use, else ``"scipy"``.
    """

    scenario: Scenario | str
    controller: str
    tolerances: Tolerances = field(default_factory=Tolerances)
    duration: float | None = None
    parameters: dict | None = None
    native: bool | None = None
    integrator: str | None = None
    #: the compiled integrator's limit of steps within one 1 ms sample (it takes about 5): a
    #: run whose tolerances cannot be met fails there instead of running on for hours
    max_steps_per_sample = 100_000

    def __post_init__(self) -> None:
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise ParameterError(f"integrator = {self.integrator!r}: expected one of "
                                 f"{', '.join(INTEGRATORS)}")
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
        self.hpu = PowerUnit(self.pu_params)
        self.drives = [ValveCylinder(built(n), native=self.native) for n in CYLINDERS]
        self.arm_params = built("arm")
        self.arm = arm_model(self.arm_params)
        self._lib = self.drives[0]._lib   # the compiled kernels, or None
        self.load = _LoadODE(sc.load, built("load"))
        x0 = list(sc.initial_strokes(self.trajectory.evaluate(0.0)[0]))
        for i, name in enumerate(POSTURE):
            x0[i] = settings.get("arm", {}).get(name, x0[i])
        self.x0 = tuple(float(a) for a in x0)
        self.ctrl = make_controller(self.controller, built("ctrl"), x_hold=self.x0)
        # state layout: [hpu(4) | drive_0 | ... | drive_3 | x(4) v(4) | load]
        n = PowerUnit.n_states
        self._slices = []
        for d in self.drives:
            self._slices.append(slice(n, n + d.n_states))
            n += d.n_states
        self._ix = n
        n += 8
        self._il = n
        n += self.load.n_states
        self.n_states = n
        self._delays = [int(round(d.delay / SAMPLE_TIME)) for d in self.drives]
        self._u_delayed = [0.0] * 4
        if self._lib is not None:
            self._arm_block = self.arm.block(self._lib)
            self._system = self._lib.system(
                self._lib.block(self.hpu.kernel_block()), tuple(d._cpar for d in self.drives),
                self._arm_block, self._lib.block(self.load.block_values()), self.n_states,
                tuple(sl.start for sl in self._slices), self._ix, self._il, self.load.n_states)
        elif self.integrator == "radau-c":
            raise NativeUnavailable("integrator='radau-c' needs the compiled kernels: "
                                    f"{_native_status()}")
        if self.integrator is None:
            self.integrator = "radau-c" if self._lib is not None else "scipy"
        self.stats = None   # counters of the radau-c solver after a run
        self._solver = None

    @property
    def arm_index(self) -> int:
        """Index of the arm's first stroke in the state vector (strokes, then velocities)."""
        return self._ix

    # ------------------------------------------------------------------ model
    def initial_state(self) -> np.ndarray:
        """Static equilibrium at the scenario's posture (see module docstring)."""
        x0 = self.x0
        km = self.arm.dm.km
        tool = tool_kernel(km, *x0, 0.0, 0.0, 0.0, 0.0)
        self.load.initialize(tool)
        ft = self.load.force(tool, self.load.state_vector())
        f_hold = holding_forces(x0, ft, self.arm)   # rest: f_cyl + J^T f_tool - G = 0
        p_s = self.pu_params.p_cmd
        y = np.zeros(self.n_states)
        for d, sl, x, f in zip(self.drives, self._slices, x0, f_hold, strict=True):
            d.initialize(p_s=p_s, x=x, force=f)
            y[sl] = d.state_vector()
        self.hpu.initialize(p_s=p_s, q_load=0.0)
        y[:PowerUnit.n_states] = self.hpu.state_vector()
        y[self._ix:self._ix + 4] = x0
        y[self._il:] = self.load.state_vector()
        return y

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """Time derivative of the whole state with the held (delayed) valve commands: with the
        compiled kernels :meth:`rhs_compiled` (the same numbers), else the components' Python
        continuous forms below."""
        if self._lib is not None:
            return self.rhs_compiled(y)
        dy = np.empty_like(y)
        ix = self._ix
        xs = y[ix:ix + 4].tolist()
        vs = y[ix + 4:ix + 8].tolist()
        p_s = float(y[0])
        forces = [0.0] * 4
        q_s = 0.0
        yl_all = y.tolist()
        for i, (d, sl) in enumerate(zip(self.drives, self._slices, strict=True)):
            dy[sl], forces[i], q = d.derivatives_and_outputs(
                yl_all[sl], self._u_delayed[i], p_s, xs[i], vs[i])
            q_s += q
        dy[:4] = self.hpu.derivatives(y[:4].tolist(), q_s)
        tool = tool_kernel(self.arm.dm.km, *xs, *vs)
        yl = y[self._il:]
        ft = self.load.force(tool, yl)
        dy[ix:ix + 4] = vs
        dy[ix + 4:ix + 8] = accel_kernel(self.arm, xs, vs, forces, ft)
        if self.load.n_states:
            dy[self._il:] = self.load.derivatives(tool, yl)
        return dy

    def rhs_compiled(self, y: np.ndarray) -> np.ndarray:
        """:meth:`rhs` evaluated wholly in C (``bh_system_rhs``, the right-hand side of the
        ``radau-c`` integrator) with the held commands; the same numbers to the last bit."""
        lib = self._lib
        if lib is None:
            raise NativeUnavailable(f"compiled kernels not in use: {_native_status()}")
        y = np.ascontiguousarray(y, dtype=float)
        if y.shape != (self.n_states,):
            raise InputRangeError(f"state must have {self.n_states} values, got {y.shape}")
        dy = np.empty_like(y)
        lib.system_set_u(self._system, *self._u_delayed)
        lib.system_rhs_into(self._system, y.ctypes.data, dy.ctypes.data)
        return dy

    def _atol(self) -> np.ndarray:
        tol = self.tolerances
        a = np.empty(self.n_states)
        a[0] = tol.atol_pressure
        a[1:4] = tol.atol_swash
        for d, sl in zip(self.drives, self._slices, strict=True):
            a[sl.start:sl.start + d.n_spool] = tol.atol_spool
            a[sl.start + d.n_spool:sl.stop] = tol.atol_pressure
        a[self._ix:self._ix + 4] = tol.atol_position
        a[self._ix + 4:self._ix + 8] = tol.atol_velocity
        a[self._il:] = self.load.atol(tol.atol_position, tol.atol_velocity)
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
        atol = self._atol()
        self._solver = None
        integrate = self._integrate if self.integrator == "scipy" else self._integrate_c
        keep = max(self._delays) + 1
        u_hist: deque[list[float]] = deque(maxlen=keep)   # the commands the delays still need
        h_last = 1e-5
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
                self._u_delayed[i] = u_hist[-1 - dk][i] if k >= dk else 0.0
            try:
                y, h_last = integrate(t, y, atol, h_last)
            except (SimulationError, ValueError, ArithmeticError) as exc:
                error = f"reference {self.scenario.name}/{self.controller} at t = {t:.3f} s: {exc}"
                rec.truncate(k + 1)
                break
            if progress is not None and k % 100 == 0:
                progress(k, n)
        if self.integrator == "radau-c" and self._solver is not None:
            names = ("nfev", "njev", "nlu", "nstep", "nreject")
            vals = self._lib.radau_stats(self._solver)
            self.stats = {k: int(v) for k, v in zip(names, vals, strict=False)}
        rec.finish(wall_time=time.perf_counter() - wall0, error=error)
        return rec

    def _integrate(self, t: float, y: np.ndarray, atol, h_last: float):
        t1 = t + SAMPLE_TIME
        solver = self._solver
        if solver is None:
            solver = Radau(self.rhs, t, y, t1, rtol=self.tolerances.rtol, atol=atol,
                           first_step=min(h_last, SAMPLE_TIME))
            self._solver = solver
        else:
            # continue the one-step method across the sample: the held commands changed, so
            # the derivative at the start is re-evaluated; step size, Jacobian and its LU
            # factors carry over
            solver.t_bound = t1
            solver.status = "running"
            solver.f = solver.fun(solver.t, solver.y)
        while solver.status == "running":
            msg = solver.step()
            if solver.status == "failed":
                raise SimulationError(f"Radau failed: {msg}")
            if solver.step_size is not None and solver.status == "running":
                h_last = solver.step_size
        y = solver.y
        if not np.all(np.isfinite(y)):
            raise SimulationError("state became non-finite")
        return y, max(h_last, 1e-7)

    def _integrate_c(self, t: float, y: np.ndarray, atol, h_last: float):
        """:meth:`_integrate` with the compiled Radau (``integrator="radau-c"``): one call per
        sample continues the solver to the boundary with the new held commands."""
        t1 = t + SAMPLE_TIME
        lib = self._lib
        if self._solver is None:
            rtol = float(self.tolerances.rtol)
            self._atol_c = np.ascontiguousarray(atol, dtype=float)
            if not (math.isfinite(rtol) and rtol > 0.0):
                raise SimulationError(f"rtol must be finite and > 0, got {rtol!r}")
            if not np.all(np.isfinite(self._atol_c) & (self._atol_c >= 0.0)):
                raise SimulationError("atol must be finite and >= 0")
            y0 = np.ascontiguousarray(y, dtype=float)
            self._solver = lib.radau(self._system, t, y0.ctypes.data, rtol,
                                     self._atol_c.ctypes.data, min(h_last, SAMPLE_TIME))
        y_new = np.empty(self.n_states)
        code, t_end, h = lib.radau_advance(self._solver, t1, *self._u_delayed,
                                           y_new.ctypes.data, int(self.max_steps_per_sample))
        if code:
            reason = _RADAU_FAILURES.get(code, "code {code}").format(
                code=code, max_steps=self.max_steps_per_sample)
            raise SimulationError(f"Radau (C) failed at t = {t_end:.9g} s: {reason}")
        if not np.all(np.isfinite(y_new)):
            raise SimulationError("state became non-finite")
        return y_new, max(h, 1e-7)

    def _sample(self, k: int, t: float, y: np.ndarray, rec: RunResult) -> list[float]:
        ix = self._ix
        xs = y[ix:ix + 4]
        vs = y[ix + 4:ix + 8]
        x_ref, v_ref, a_ref, _ = self.trajectory.evaluate(t)
        dip = self.drives[DIPPER]
        yd = y[self._slices[DIPPER]]
        p_a, p_b = float(yd[-2]), float(yd[-1])
        p_s = float(y[0])
        u = self.ctrl.step(x_ref, v_ref, xs.tolist(), p_a, p_b, p_s)
        f, _, x_v = dip.outputs_from_state(yd.tolist(), p_s)
        tool = tool_kernel(self.arm.dm.km, *xs.tolist(), *vs.tolist())
        ft = self.load.force(tool, y[self._il:])
        q_s = sum(d.outputs_from_state(y[sl].tolist(), p_s)[1]
                  for d, sl in zip(self.drives, self._slices, strict=True))
        rec.put(k, t=t, x_ref=x_ref, v_ref=v_ref, a_ref=a_ref, x=xs, v=vs, u=u,
                p_a=p_a, p_b=p_b, p_s=p_s, x_v=x_v, f_dipper=f, q_supply=q_s,
                swash=min(max(float(y[1]), 0.0), 1.0), tool=tool[:2], f_tool=ft)
        return [float(a) for a in u]


class _LoadODE:
    """A load of :mod:`components.loads` in the form the monolithic integrator needs."""

    def __init__(self, kind: str, params=None):
        self.model = make_load(kind, params)
        self.pallet = isinstance(self.model, PalletLoad)
        self.n_states = 2 if self.pallet else 0

    def initialize(self, tool) -> None:
        if self.pallet:
            self.model.set_state((self.model.y_rest, 0.0))

    def state_vector(self) -> np.ndarray:
        return np.array(self.model.get_state(), dtype=float)

    def force(self, tool, yl) -> tuple[float, float]:
        if self.pallet:
            return 0.0, -self.model.tension(tool[1], tool[3], float(yl[0]), float(yl[1]))
        return self.model.force(*tool)

    def derivatives(self, tool, yl):
        return self.model.rhs((float(yl[0]), float(yl[1])), tool[1], tool[3])

    def atol(self, atol_position: float, atol_velocity: float) -> list[float]:
        return [atol_position, atol_velocity] if self.pallet else []

    def block_values(self) -> list[float]:
        """The load's block of the compiled continuous form (``bh_load_force`` in kernels.c):
        the kind (0 none, 1 chain, 2 pallet), then its constants."""
        m = self.model
        if self.pallet:
            p = m.params
            return [2.0, p.k, p.c, m._L0, m.y_rest, m._cg, p.ground_ramp, p.ground_k, p.mass,
                    p.g]
        if isinstance(m, ChainLoad):
            p = m.params
            return [1.0, p.density, p.g, p.ground_y, p.length]
        if type(m) is not NoLoad:
            raise TypeError(f"no compiled form of the load {type(m).__name__}")
        return [0.0]


def run_reference(scenario: str, controller: str, **kwargs) -> RunResult:
    """Convenience: build and run one reference simulation."""
    return ReferenceSimulation(scenario, controller, **kwargs).run()
