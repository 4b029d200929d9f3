"""One thesis run through the FMUs: build/check the system, run the master, record a RunResult.

The system comes from ``BackhoeSystem.ssp`` (built by ``build.py`` when missing or stale); the
run's parameters (scenario posture, load, profile, controller) override the SSP's defaults;
``replace`` swaps instances' FMUs (checked against the interface). Recording follows the
reference simulation's rows: row ``k`` holds the state at ``t_k`` and the command the
controller computed from it.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from pathlib import Path

from components.experiments import get_scenario
from components.parameters.names import CYLINDERS

from .master import CosimError, Execution
from .results import RunResult
from .ssp import SystemDescriptionError, check_system, read_system, replace_fmu
from .system import RECORDED, check_overrides, run_parameters


def ensure_built(ssp: str | Path | None = None, build_dir: str | Path | None = None) -> Path:
    """The SSP to use; without one, build the FMUs into ``build_dir`` (default: the default
    build folder) first - only what is missing or stale, :func:`cosim.core.build.build_all`."""
    if ssp is not None:
        return Path(ssp)
    from .build import build_all

    return build_all(build_dir, quiet=True).ssp


class Recorder:
    """Observer/manipulator pair recording one row per controller sample.

    Row ``k`` holds the state at ``t_k`` (read before the step) and the command the controller
    computed from it (read after the step). The row is assembled straight from the master's
    output buffers in the CSV column order (:func:`cosim.core.results.column_names`).
    """

    def __init__(self, result):
        self.r = result
        self.k = 0
        self._state: list | None = None
        self._pending: list[float] = []

    def _bind(self, ex: Execution) -> None:
        def src(instance, variable):
            s = ex.slaves[instance]
            return (s.outputs.values, s.out_index[variable])

        before = [src("traj", "x_ref"), src("traj", "v_ref"), src("traj", "a_ref")]
        before += [src("arm", f"x_{c}") for c in CYLINDERS]
        before += [src("arm", f"v_{c}") for c in CYLINDERS]
        self._head = before
        self._tail = [src("dipper", "p_a"), src("dipper", "p_b"), src("hpu", "p_s"),
                      src("dipper", "x_v"), src("dipper", "f")]
        self._flows = [src(c, "q_s") for c in CYLINDERS]
        self._rest = [src("hpu", "swash"), src("arm", "tool_x"), src("arm", "tool_y"),
                      src("load", "f_x"), src("load", "f_y")]
        self._u = [src("ctrl", f"u_{c}") for c in CYLINDERS]
        self._state = before

    def _row_state(self, t: float) -> list[float]:
        row = [t] + [a[i] for a, i in self._head]
        tail = [a[i] for a, i in self._tail]
        flows = sum(a[i] for a, i in self._flows)
        rest = [a[i] for a, i in self._rest]
        return [row, tail, flows, rest]

    def before(self, ex: Execution, t: float) -> None:  # manipulator: state at t_k
        if self._state is None:
            self._bind(ex)
        self._pending = self._row_state(t)

    def after(self, ex: Execution) -> None:  # observer: the command computed at t_k
        self._put(self._pending)
        self.k += 1

    def final(self, ex: Execution) -> None:
        if self._state is None:
            self._bind(ex)
        self._put(self._row_state(ex.time))

    def _put(self, parts) -> None:
        head, tail, flows, rest = parts
        u = [a[i] for a, i in self._u]
        # t, x_ref, v_ref, a_ref, x*4, v*4 | u*4 | error | p_a, p_b, p_s, x_v, f | q | swash,
        # tool_x, tool_y, f_tool_x, f_tool_y
        self.r.put_row(self.k, head + u + [head[5] - head[1]] + tail + [flows] + rest)


class CouplingEnergy:
    """Tick observer: the energy each power bond's coupling creates
    (:class:`cosim.core.system.Bond`),
    ``W_b - W_a`` summed over every tick at which both sides of the bond stepped, in J.

    It reads the values each side was given and produced from the master's transfer buffers, so
    it measures what the coupling scheme (Gauss-Seidel or Jacobi, any step) delivered. A bond
    whose variables an instance does not have (a replaced FMU) is left out.
    """

    def __init__(self, bonds=None):
        from .system import BONDS

        self.bonds = dict(BONDS if bonds is None else bonds)
        self.energy: dict[str, float] = {}
        self._plan = None

    def _bind(self, ex: Execution) -> None:
        def out(name):
            inst, var = name.split(".", 1)
            s = ex.slaves.get(inst)
            return None if s is None or var not in s.out_index else (s, s.out_index[var])

        def inp(name):
            inst, var = name.split(".", 1)
            s = ex.slaves.get(inst)
            return None if s is None or var not in s.in_index else (s, s.in_index[var])

        plan = []
        for key, b in self.bonds.items():
            ends = (out(b.effort_out), inp(b.flow_in), inp(b.effort_in), out(b.flow_out))
            if None in ends:
                continue
            sides = (ends[0][0], ends[3][0])
            plan.append((key, b, ends, sides, [ends[0][0].outputs.values[ends[0][1]],
                                               ends[3][0].outputs.values[ends[3][1]]]))
            self.energy[key] = 0.0
        self._plan = plan
        self._last_tick: dict[str, int] = {}

    def __call__(self, ex: Execution, t: float, dt: float) -> None:
        if self._plan is None:
            self._bind(ex)
        tick = int(round((t - ex.t0) / dt)) if dt > 0 else 0
        for key, b, ends, (sa, sb), last in self._plan:
            ha, hb = sa.step, sb.step
            if ha != hb:
                continue            # the sides step at different rates: no common step
            if tick % int(round(ha / dt)) != 0:
                continue            # neither side stepped at this tick
            (ea, ia), (fa, ja), (eb, ib), (fb, jb) = ends
            e_a = ea.outputs.values[ia]
            f_b = fb.outputs.values[jb]
            effort = e_a if b.effort_mean else 0.5 * (last[0] + e_a)
            flow_b = (f_b - last[1]) if b.position else f_b * ha
            w_a = effort * fa.inputs.values[ja] * ha
            w_b = eb.inputs.values[ib] * flow_b
            self.energy[key] += w_b - w_a
            last[0], last[1] = e_a, f_b


def run_cosim(scenario: str, controller: str, duration: float | None = None,
              ssp: str | Path | None = None, replace: dict[str, str] | None = None,
              coupling: str = "gauss-seidel", step_size: float = 1e-3,
              events=(), order=None, recorder=None, should_stop=None, probe=None,
              workdir: str | Path | None = None, parameters: dict | None = None,
              cache: str | Path | None = None, steps: dict[str, float] | None = None
              ) -> RunResult:
    """Run one scenario x controller through the FMUs.

    A bad system or option raises (:class:`~cosim.core.ssp.SystemDescriptionError`, ``ValueError``)
    before the first step. A failure mid-run (an FMU error) stops the run: the rows recorded so
    far are kept and ``result.error`` names the instance, the time and the FMU's log.

    ``events`` are manipulators ``f(execution, t)`` called before every step (timed scenario
    events: parameter changes, input overrides). ``recorder`` receives the rows (default: an
    in-memory :class:`RunResult`; a :class:`~cosim.core.results.StreamingResult` writes them to
    disk as they come); ``should_stop()`` is asked before every step (an interrupt ends the run
    there, ``result.error`` says so); ``probe`` (:class:`~cosim.core.results.Probe`) is kept current
    with the instance being called. The system and the FMUs are unpacked into ``workdir``
    (default: a temporary folder, removed at the end). ``parameters`` (``{instance or group:
    {name: value}}``, :mod:`cosim.core.parameters`) change the FMUs' parameters over the run's;
    they are checked before the run (:func:`cosim.core.system.check_overrides`, and against the
    FMUs' declared types and ranges). With ``cache`` (a folder that outlives the run), the
    system and its FMUs are unpacked there once per process and reused by the next runs of
    the same system file (:func:`prepared_system`). ``steps`` (``{instance: step}``, whole
    fractions of ``step_size``) make the run multi-rate (:class:`cosim.core.master.Execution`). The
    energy each power bond's coupling creates is in ``result.info["coupling_energy_error_j"]``
    (:class:`CouplingEnergy`).
    """
    wall0 = time.perf_counter()
    sc = get_scenario(scenario)
    duration = check_duration(sc.duration if duration is None else duration, step_size)
    overrides = check_overrides(parameters, scenario, controller, "cosim")
    tmp = None
    if workdir is None:
        workdir = tmp = Path(tempfile.mkdtemp(prefix="backhoe_run_"))
    try:
        ssp_path = ensure_built(Path(ssp) if ssp else None)
        if cache is not None:
            system, fmus, unpacked, fmu_dir = prepared_system(ssp_path, replace, cache)
        else:
            system = read_system(ssp_path, Path(workdir) / "system")
            for inst, path in (replace or {}).items():
                system = replace_fmu(system, inst, path)
            fmus = check_system(system)
            unpacked, fmu_dir = None, Path(workdir) / "fmus"
        missing = [f"{inst}.{v}" for inst, names in RECORDED.items() for v in names
                   if v not in fmus[inst].variables]
        if missing:
            raise SystemDescriptionError(f"the run records {', '.join(missing)}, which the "
                                         "system's FMUs do not offer")
        n = int(round(duration / step_size))
        result = recorder if recorder is not None else RunResult.empty(
            scenario, controller, "cosim", n + 1)
        ex = Execution(system, fmus, step_size=step_size, coupling=coupling, order=order,
                       parameters=run_parameters(scenario, controller, overrides),
                       outputs=RECORDED, workdir=fmu_dir, unpacked=unpacked, steps=steps)
        energy = CouplingEnergy()
        ex.tick_observers.append(energy)
        ex.probe = probe
        Path(workdir).mkdir(parents=True, exist_ok=True)
        (Path(workdir) / "order.json").write_text(json.dumps(ex.order))  # names the probe's index
        rec = Recorder(result)
        ex.manipulators.append(rec.before)
        ex.manipulators.extend(events)
        ex.observers.append(rec.after)
        error = None
        try:
            if should_stop is not None and should_stop():
                raise _Stopped
            ex.setup()
            if should_stop is not None and should_stop():
                raise _Stopped
            ex.initialize()
            for _ in range(n):
                if should_stop is not None and should_stop():
                    error = f"cosim {scenario}/{controller}: interrupted at t = {ex.time:.6g} s"
                    break
                ex.do_step()
            else:
                rec.final(ex)
        except _Stopped:
            error = f"cosim {scenario}/{controller}: interrupted at t = 0 s, before the start"
        except CosimError as exc:
            error = f"cosim {scenario}/{controller}: {exc}"
            result.truncate(rec.k)
        finally:
            ex.terminate()
        result.info.update(coupling=coupling, fmu_call_time_s=ex.fmu_call_time(),
                           fmu_call_time_by_instance_s={n: s.call_time
                                                        for n, s in ex.slaves.items()},
                           init_passes=ex.init_passes,
                           steps={n: ex.step_of(n) for n in ex.slaves},
                           coupling_energy_error_j=dict(energy.energy))
        result.finish(wall_time=time.perf_counter() - wall0, error=error)
        return result
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


class _Stopped(Exception):
    """Asked to stop before the first step."""


_PREPARED: dict[tuple, tuple] = {}


def prepared_system(ssp: Path, replace: dict | None, cache: str | Path):
    """The system of ``ssp`` (with ``replace``), checked, and its FMUs unpacked under
    ``cache``: done once per process and system file (same path, size and modification time,
    same replacements), then reused. Returns ``(system, fmus, unpacked, fmu_dir)``."""
    def stamp(p) -> tuple:
        st = Path(p).stat()
        return (str(Path(p).resolve()), st.st_size, st.st_mtime_ns)

    key = (stamp(ssp), tuple(sorted((i, stamp(p)) for i, p in (replace or {}).items())),
           str(Path(cache).resolve()))
    hit = _PREPARED.get(key)
    if hit is not None and all(Path(d).is_dir() for d in hit[2].values()):
        return hit
    folder = Path(cache) / f"system-{len(_PREPARED)}"
    system = read_system(ssp, folder / "ssp")
    for inst, path in (replace or {}).items():
        system = replace_fmu(system, inst, path)
    fmus = check_system(system)
    entry = (system, fmus, {}, folder / "fmus")
    _PREPARED[key] = entry
    return entry


def check_duration(duration, step_size: float = 1e-3) -> float:
    """A run length in s: finite and at least one communication step; ValueError otherwise."""
    try:
        d = float(duration)
    except (TypeError, ValueError):
        raise ValueError(f"duration must be a number of seconds, got {duration!r}") from None
    if not (math.isfinite(d) and d >= step_size * (1.0 - 1e-9)):
        raise ValueError(f"duration must be finite and at least one step ({step_size:g} s), "
                         f"got {duration!r}")
    return d
