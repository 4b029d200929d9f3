"""One thesis run through the FMUs: build/check the system, run the master, record a RunResult.

The system comes from ``BackhoeSystem.ssp`` (built by ``build.py`` when missing or stale); the
run's parameters (scenario posture, load, profile, controller) override the SSP's defaults;
``replace`` swaps instances' FMUs (checked against the interface). Recording follows the
reference simulation's rows: row ``k`` holds the state at ``t_k`` and the command the
controller computed from it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from components.experiments import get_scenario
from components.parameters.names import CYLINDERS

from .cleanup import at_exit
from .master import CosimError, Execution, Sampler
from .results import RunResult
from .ssp import FmuSpec, SystemDescriptionError, SystemSpec, check_system, read_system, replace_fmu
from .system import RECORDED, check_overrides, run_parameters


def ensure_built(ssp: str | Path | None = None, build_dir: str | Path | None = None) -> Path:
    """The SSP to use; without one, build the FMUs into ``build_dir`` (default: the default
    build folder) first - only what is missing or stale, :func:`cosim.core.build.build_all`."""
    if ssp is not None:
        return Path(ssp)
    from .build import build_all

    return build_all(build_dir, quiet=True).ssp


#: what a run records (:class:`Recorder`): the cells read at the start of each step, the
#: state at ``t_k``, and at its end, the command computed from that state
RECORD_START = ([("time",)] + [("out", "traj", v) for v in ("x_ref", "v_ref", "a_ref")]
                + [("out", "arm", f"x_{c}") for c in CYLINDERS]
                + [("out", "arm", f"v_{c}") for c in CYLINDERS]
                + [("out", "dipper", v) for v in ("p_a", "p_b")] + [("out", "hpu", "p_s")]
                + [("out", "dipper", v) for v in ("x_v", "f")]
                + [("out", c, "q_s") for c in CYLINDERS]
                + [("out", "hpu", "swash"), ("out", "arm", "tool_x"), ("out", "arm", "tool_y"),
                   ("out", "load", "f_x"), ("out", "load", "f_y")])
RECORD_END = [("out", "ctrl", f"u_{c}") for c in CYLINDERS]


def rows_from_samples(raw: np.ndarray) -> np.ndarray:
    """The CSV rows (:func:`cosim.core.results.column_names`) of the sampled
    :data:`RECORD_START` + :data:`RECORD_END` values, one row per step."""
    raw = np.asarray(raw, dtype=float).reshape(-1, len(RECORD_START) + len(RECORD_END))
    head, tail, q = raw[:, 0:12], raw[:, 12:17], raw[:, 17:21]
    rest, u = raw[:, 21:26], raw[:, 26:30]
    flows = 0.0 + q[:, 0] + q[:, 1] + q[:, 2] + q[:, 3]
    error = head[:, 5] - head[:, 1]          # x_dipper - x_ref
    return np.column_stack([head, u, error, tail, flows, rest])


def recover_rows(probe_path: Path, csv_path: Path) -> int:
    """After the death of a worker: append to ``csv_path`` the rows its master had made but
    not yet handed to the recorder (kept in the probe's rows file, see
    :attr:`cosim.core.results.Probe.rows_path`); returns how many. The rows are written as
    :class:`~cosim.core.results.StreamingResult` writes them."""
    from .results import Probe, row_format

    probe = Probe(probe_path, create=False)
    raw_path = probe.rows_path
    width = int(probe["pending_width"])
    if not raw_path.exists() or width != len(RECORD_START) + len(RECORD_END):
        return 0
    first, made, written = int(probe["pending_from"]), int(probe["pending"]), int(probe["rows"])
    skip = written - first               # those of them already in the file
    if made <= skip or skip < 0:
        return 0
    raw = np.fromfile(raw_path, dtype=np.float64)
    raw = raw[:raw.size // width * width].reshape(-1, width)[skip:made]
    fmt = row_format()
    with open(csv_path, "a") as f:
        f.write("".join(fmt % tuple(r) for r in rows_from_samples(raw).tolist()))
    return len(raw)


class Recorder:
    """The sampler of a run's rows, one per controller sample (:class:`Sampler`).

    Row ``k`` holds the state at ``t_k`` (read before the step) and the command the controller
    computed from it (read after the step), in the CSV column order
    (:func:`cosim.core.results.column_names`, :func:`rows_from_samples`).
    """

    def __init__(self, result):
        self.r = result
        self.k = 0
        self.sampler = Sampler(self._sink, start=RECORD_START, end=RECORD_END)

    def _sink(self, k: int, rows: np.ndarray, _ticks) -> None:
        self.r.put_rows(k, rows_from_samples(rows))
        self.k = k + len(rows)

    def final(self, ex: Execution) -> None:
        """The row of the final time: the state there and the command last computed."""
        def value(cell):
            return ex.time if cell[0] == "time" else ex.output(cell[1], cell[2])

        raw = [value(c) for c in RECORD_START + RECORD_END]
        self.r.put_rows(self.k, rows_from_samples(raw))


class CouplingEnergy:
    """The energy each power bond's coupling creates (:class:`cosim.core.system.Bond`),
    ``W_b - W_a`` summed over every tick at which both sides of the bond stepped, in J.

    A sampler (:class:`Sampler`) of the values each side was given and produced after every
    tick, so it measures what the coupling scheme (Gauss-Seidel or Jacobi, any step)
    delivered. A bond whose variables an instance does not have (a replaced FMU) is left out.
    """

    def __init__(self, bonds=None):
        from .system import BONDS

        self.bonds = dict(BONDS if bonds is None else bonds)
        self.energy: dict[str, float] = {}
        self.sampler: Sampler | None = None

    def attach(self, ex: Execution) -> None:
        """Register the sampler with ``ex`` (after its setup: the bonds' ends must exist)."""
        def end(name, kind):
            inst, var = name.split(".", 1)
            s = ex.slaves.get(inst)
            index = None if s is None else (s.out_index if kind == "out" else s.in_index)
            return None if index is None or var not in index else (kind, inst, var)

        cells, plan = [], []
        for key, b in self.bonds.items():
            ends = (end(b.effort_out, "out"), end(b.flow_in, "in"), end(b.effort_in, "in"),
                    end(b.flow_out, "out"))
            if None in ends:
                continue
            ha, hb = ex.step_of(ends[0][1]), ex.step_of(ends[3][1])
            if ha != hb:
                continue            # the sides step at different rates: no common step
            every = int(round(ha / (ex.h / ex.ticks)))
            # the values before the first step: the start of the first effort mean and of the
            # first displacement
            last = [ex.output(ends[0][1], ends[0][2]), ex.output(ends[3][1], ends[3][2])]
            plan.append((key, b, len(cells), ha, every, last))
            cells += list(ends)
            self.energy[key] = 0.0
        self._plan = plan
        self.sampler = ex.add_sampler(Sampler(self._sink, tick=cells))

    def _sink(self, k: int, _rows, ticks: np.ndarray) -> None:
        for key, b, c, ha, every, last in self._plan:
            # the ticks at which this bond's sides stepped, in order
            v = ticks[:, ::every, c:c + 4].reshape(-1, 4)
            if not len(v):
                continue
            e_a, f_a, e_b, f_b = v[:, 0], v[:, 1], v[:, 2], v[:, 3]
            e_prev = np.concatenate([[last[0]], e_a[:-1]])
            f_prev = np.concatenate([[last[1]], f_b[:-1]])
            effort = e_a if b.effort_mean else 0.5 * (e_prev + e_a)
            flow_b = (f_b - f_prev) if b.position else f_b * ha
            terms = e_b * flow_b - effort * f_a * ha
            # summed in order, as one running total
            self.energy[key] = float(np.cumsum(np.concatenate([[self.energy[key]], terms]))[-1])
            last[0], last[1] = float(e_a[-1]), float(f_b[-1])


#: steps per call of the master's loop: how often a run asks ``should_stop`` and hands its
#: rows to the recorder (100 steps are 0.1 s simulated, about 10-20 ms of wall time)
CHUNK = 100


def run_cosim(scenario: str, controller: str, duration: float | None = None,
              ssp: str | Path | None = None, replace: dict[str, str] | None = None,
              coupling: str = "gauss-seidel", step_size: float = 1e-3,
              events=(), order=None, recorder=None, should_stop=None, probe=None,
              workdir: str | Path | None = None, parameters: dict | None = None,
              cache: str | Path | bool | None = None, steps: dict[str, float] | None = None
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
    with the instance being called; ``workdir`` (default: a temporary folder, removed at the
    end) receives the coupling order the probe's index refers to. ``parameters``
    (``{instance or group: {name: value}}``, :mod:`cosim.core.parameters`) change the FMUs'
    parameters over the run's; they are checked before the run
    (:func:`cosim.core.system.check_overrides`, and against the FMUs' declared types and
    ranges). The system is read and checked and its FMUs are unpacked once per process and
    system, in ``cache`` (default: :func:`process_cache`), and reused by the next runs of the
    same bytes (:func:`prepared_system`); with ``cache=False`` they are unpacked into
    ``workdir`` for this run alone. ``steps`` (``{instance: step}``, whole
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
        if cache is not False:
            system, fmus, unpacked, fmu_dir = prepared_system(
                ssp_path, replace, process_cache() if cache in (None, True) else cache)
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
        ex.probe = probe
        Path(workdir).mkdir(parents=True, exist_ok=True)
        (Path(workdir) / "order.json").write_text(json.dumps(ex.order))  # names the probe's index
        rec = Recorder(result)
        ex.add_sampler(rec.sampler)
        ex.manipulators.extend(events)
        error = None
        started = None
        try:
            if should_stop is not None and should_stop():
                raise _Stopped
            ex.setup()
            if should_stop is not None and should_stop():
                raise _Stopped
            ex.initialize()
            started = time.perf_counter()
            energy.attach(ex)
            done = 0
            while done < n:
                if should_stop is not None and should_stop():
                    error = f"cosim {scenario}/{controller}: interrupted at t = {ex.time:.6g} s"
                    break
                done += ex.advance(min(CHUNK, n - done))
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
                           start_time_s=None if started is None else started - wall0,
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


#: systems kept prepared by one process; preparing one more removes the oldest's folder
PREPARED_SYSTEMS = 8


@dataclass
class _Prepared:
    system: SystemSpec
    fmus: dict[str, FmuSpec]
    unpacked: dict          # FMU file -> folder, filled by the executions that use it
    folder: Path            # everything of this entry is in here
    files: dict             # the files it was read from -> their SHA-256 when prepared

    def still_valid(self) -> bool:
        """Nothing of the entry was removed (a cleaner of old temporary files may have) and
        the files it was read from still have the bytes they had."""
        return (self.folder.is_dir()
                and all((Path(d) / "modelDescription.xml").is_file()
                        for d in self.unpacked.values())
                and all(Path(f).is_file() and _sha256(f) == h for f, h in self.files.items()))


_PREPARED: OrderedDict[tuple, _Prepared] = OrderedDict()
_PREPARED_LOCK = threading.Lock()
_PROCESS_CACHE: tuple[int, Path] | None = None


def _forget_after_fork() -> None:
    """A forked child starts with no prepared systems (its parent's stay the parent's: the
    child never removes them) and a lock no thread holds."""
    global _PREPARED_LOCK
    _PREPARED.clear()
    _PREPARED_LOCK = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def process_cache() -> Path:
    """This process's folder for prepared systems: made on first use (in the temporary
    folder), removed when the interpreter exits - also a :mod:`multiprocessing` child, which
    ends without running :mod:`atexit` - and a forked child makes its own."""
    global _PROCESS_CACHE
    with _PREPARED_LOCK:
        if _PROCESS_CACHE is None or _PROCESS_CACHE[0] != os.getpid():
            folder = Path(tempfile.mkdtemp(prefix="backhoe_cosim_"))
            at_exit(shutil.rmtree, folder, True)
            _PROCESS_CACHE = (os.getpid(), folder)
        return _PROCESS_CACHE[1]


def prepared_system(ssp: Path, replace: dict | None, cache: str | Path):
    """The system of ``ssp`` (with ``replace``), checked, and its FMUs unpacked under
    ``cache``: done once per process and system, then reused. Returns ``(system, fmus,
    unpacked, fmu_dir)``.

    It is reused while the files it was read from have the same bytes, checked by their
    SHA-256 at every reuse: the system file (the ``.ssd`` files of a system folder) and every
    FMU file it takes from outside the unpacked archive (a folder's FMUs, the ``replace``
    ones). A file rewritten in place, even at the same size and modification time, makes a new
    preparation, which replaces the old one. The :data:`PREPARED_SYSTEMS` used last are kept;
    preparing another removes the oldest's folder.
    """
    ssp = Path(ssp)
    key = (str(ssp.resolve()),
           tuple(sorted((i, str(Path(p).resolve())) for i, p in (replace or {}).items())),
           str(Path(cache).resolve()))
    with _PREPARED_LOCK:
        hit = _PREPARED.get(key)
        if hit is not None and hit.still_valid():
            _PREPARED.move_to_end(key)
            return hit.system, hit.fmus, hit.unpacked, hit.folder / "fmus"
        if hit is not None:
            _drop(key)
        own = sorted(ssp.glob("*.ssd")) if ssp.is_dir() else [ssp]
        files = {str(f): _sha256(f) for f in [*own, *(replace or {}).values()]
                 if Path(f).is_file()}     # one missing fails the reading, with its name
        Path(cache).mkdir(parents=True, exist_ok=True)
        folder = Path(tempfile.mkdtemp(prefix="system-", dir=cache))
        try:
            system = read_system(ssp, folder / "ssp")
            for inst, path in (replace or {}).items():
                system = replace_fmu(system, inst, path)
            fmus = check_system(system)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        inside = folder.resolve()
        used = [c.fmu_path for c in system.components.values()
                if not Path(c.fmu_path).resolve().is_relative_to(inside)]
        files.update((str(f), _sha256(f)) for f in used)
        _PREPARED[key] = entry = _Prepared(system, fmus, {}, folder, files)
        while len(_PREPARED) > PREPARED_SYSTEMS:
            _drop(next(iter(_PREPARED)))
        return entry.system, entry.fmus, entry.unpacked, folder / "fmus"


def _drop(key) -> None:
    """Forget a prepared system and remove its folder."""
    shutil.rmtree(_PREPARED.pop(key).folder, ignore_errors=True)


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
