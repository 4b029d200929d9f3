"""The kernels of components/kernels compiled by Cython against the same files interpreted.

The claim is strong: the same numbers to the last bit, not "close". Every comparison here is
``==`` on floats, over long runs that visit every branch of the kernels (command reversals and
saturation, dead band, relief and anti-cavitation valves, the hard pressure limits, end stops
on both sides, friction sticking and sliding, the pump's windup guard and relief), and through
the whole chain: FMUs in the master and the reference simulation. Then the fallbacks: an FMU
whose compiled module is missing or broken runs its Python kernels and gives the same outputs;
no compiler, no headers or ``BACKHOE_NATIVE=0`` select the Python kernels, ``BACKHOE_NATIVE=1``
makes their absence an error that says why.
"""

import json
import math
import os
import random
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from components import native
from components.drive import ValveCylinder
from components.errors import InputRangeError
from components.mechanics import Arm
from components.mechanics.integration import accel_kernel, arm_model
from components.mechanics.kinematics import tool_kernel
from components.parameters.mechanics import ArmParams
from components.parameters.names import CYLINDERS
from components.parameters.settings import arm_from_settings, drive_from_settings
from components.power_unit import PowerUnit

ROOT = Path(__file__).resolve().parents[1]

needs_kernels = pytest.mark.skipif(native.compiled("hydraulics") is None,
                                   reason=native.status())

PY = {name: native.kernels(name, False) for name in native.KERNELS}


@needs_kernels
@pytest.mark.parametrize("form", ["python", "compiled"])
def test_records_are_typed_and_checked(form):
    """Constants are records with named fields, made in one place; the wrong record, or a
    block of the wrong size, is an error that names it."""
    h = native.kernels("hydraulics", form == "compiled")
    m = native.kernels("mechanics", form == "compiled")
    d = ValveCylinder("dipper", native=form == "compiled")
    c = d.constants
    assert isinstance(c, h.DriveConstants) and c.aa == d.area_a and c.ka == d.orifice.k_a
    with pytest.raises(ValueError, match="DriveConstants: a needs 9 and b 3 values"):
        h.DriveConstants(*[1.0] * 15, c.fluid, True, 1, [0.0] * 4, [0.0] * 3)
    with pytest.raises(TypeError, match="fluid must be FluidConstants"):
        h.DriveConstants(*[1.0] * 15, 2.0, True, 1, [0.0] * 9, [0.0] * 3)
    with pytest.raises(ValueError, match="ArmConstants: kinematics needs 22"):
        m.ArmConstants([0.0] * 21, [0.0] * 19, [(0.0,) * 5] * 4, [(0.0,) * 5] * 4,
                       [(0.0, 1.0)] * 4, 1.7)
    pump = PowerUnit(native=form == "compiled").constants
    with pytest.raises(ValueError, match="RigHydraulics: 4 drives and 4 offsets, got 3"):
        h.RigHydraulics(pump, [c] * 3, [4, 9, 14], 19)
    with pytest.raises(TypeError, match="drives must be DriveConstants, got PumpConstants"):
        h.RigHydraulics(pump, [c, c, c, pump], [4, 9, 14, 19], 24)
    with pytest.raises(TypeError, match="pump must be PumpConstants, got DriveConstants"):
        h.RigHydraulics(c, [c] * 4, [4, 9, 14, 19], 24)
    arm = Arm(native=form == "compiled")
    spool = h.SpoolStep(1, 1e-3, [0.0] * 9, [0.0] * 3)
    if form == "compiled":   # the compiled kernels check the type of every record
        with pytest.raises(TypeError, match="DriveConstants"):
            h.drive_step(arm.constants, spool, 0.0, 0.0, 0.0, 1e5, 1e5, 0.0, None, 1e7,
                         0.1, 0.0)
        with pytest.raises(TypeError, match="ArmConstants"):
            m.terms(c, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0, m.Terms())
    else:                    # the interpreted ones fail on the missing field, by its name
        with pytest.raises(AttributeError, match="'ArmConstants' object has no attribute"):
            h.drive_step(arm.constants, spool, 0.0, 0.0, 0.0, 1e5, 1e5, 0.0, None, 1e7,
                         0.1, 0.0)


# ---------------------------------------------------------------------- drives
def _drive_outputs(d):
    return (d.get_state(), d.force, d.force_mean, d.q_s, d.q_t, d.x_v,
            d.compressed_volume_change)


@needs_kernels
@pytest.mark.parametrize("name", CYLINDERS)
@pytest.mark.parametrize("h_max,steps", [(0.25e-3, (1e-3,)), (0.4e-3, (1e-3, 0.3e-3, 2.5e-3))])
def test_drive_steps_are_bit_identical(name, h_max, steps):
    """Reversals, saturated and dead-band commands, supply dips, a piston driven against a
    locked load (relief) and pulled (cavitation), mixed step sizes; with the command delays."""
    params = drive_from_settings(name, command_delay=0.003 if name == "dipper" else 0.0)
    a = ValveCylinder(params, h_max=h_max, native=False)
    b = ValveCylinder(params, h_max=h_max, native=True)
    assert b.native and not a.native
    stroke = a.stroke
    for d in (a, b):
        d.initialize(p_s=180e5, x=0.4 * stroke, force=2e4, u=5.0)
    rnd = random.Random(f"drive {name}")   # a string seed: the same in every process
    t = 0.0
    relief = cavitation = False
    for k in range(2500):
        if k % 40 == 0:
            u = rnd.choice([rnd.uniform(-130.0, 130.0), 0.0, rnd.uniform(-3.0, 3.0), 100.0])
        h = steps[k % len(steps)]
        x = stroke * (0.5 + 0.3 * math.sin(0.7 * t))
        v = stroke * 0.3 * 0.7 * math.cos(0.7 * t)
        if 800 <= k < 1000:
            v = -0.4   # driven in against the command: chamber A is compressed
        if 1200 <= k < 1400:
            v = 0.6    # pulled out: chamber A cavitates
        p_s = 180e5 + rnd.uniform(-30e5, 30e5) if k % 7 else 0.0
        for d in (a, b):
            d.step(u, p_s, x, v, h, t)
        assert _drive_outputs(a) == _drive_outputs(b), f"step {k}"
        relief = relief or max(a.p_a, a.p_b) > params.p_relief
        cavitation = cavitation or min(a.p_a, a.p_b) < params.p_anticavitation
        t += h
    assert relief and cavitation   # both valves were exercised


@needs_kernels
def test_drive_state_round_trips_between_the_kernels():
    a = ValveCylinder("boom", native=False)
    b = ValveCylinder("boom", native=True)
    for d in (a, b):
        d.initialize(p_s=180e5, x=0.2, force=-4e4)
    for k in range(30):
        a.step(40.0 if k < 15 else -20.0, 180e5, 0.2, 0.0, 1e-3)
    b.set_state(a.get_state())
    for k in range(200):
        for d in (a, b):
            d.step(-30.0 if k % 50 < 25 else 60.0, 175e5, 0.2 + 1e-4 * k, 0.1, 1e-3)
        assert _drive_outputs(a) == _drive_outputs(b)


@needs_kernels
def test_drive_and_power_unit_derivatives_are_bit_identical():
    rnd = random.Random(5)
    for name in CYLINDERS:
        a, b = ValveCylinder(name, native=False), ValveCylinder(name, native=True)
        for _ in range(2000):
            y = [rnd.uniform(-120.0, 120.0) for _ in range(a.n_spool)]
            y[0] = rnd.choice([y[0], 0.0, 0.5])
            y += [rnd.uniform(-5e5, 300e5), rnd.uniform(-5e5, 300e5)]
            args = (rnd.uniform(-100, 100), rnd.uniform(0, 210e5),
                    rnd.uniform(-0.01, a.stroke + 0.01), rnd.uniform(-1, 1))
            assert a.derivatives_and_outputs(y, *args) == b.derivatives_and_outputs(y, *args)
    a, b = PowerUnit(native=False), PowerUnit(native=True)
    for _ in range(2000):
        y = [rnd.uniform(-1e5, 300e5), rnd.uniform(-0.2, 1.2), rnd.uniform(-50, 50),
             rnd.choice([rnd.uniform(-0.1, 1.1), 0.0, 1.0])]
        q = rnd.uniform(-2e-3, 5e-3)
        assert a.derivatives(y, q) == b.derivatives(y, q)


# ---------------------------------------------------------------------- arm
def _arm_outputs(arm, ft):
    return arm.get_state(), arm.outputs(), arm.holding_forces(ft)


@needs_kernels
@pytest.mark.parametrize("substep", [1e-3, 0.4e-3])
def test_arm_steps_are_bit_identical(substep):
    """Random force steps around the holding forces, large enough to drive every cylinder
    into both end stops, with tool forces; 1 ms and sub-stepped."""
    params = arm_from_settings(substep)
    a = Arm(params, native=False)
    b = Arm(params, native=True)
    rnd = random.Random(11)
    hold = a.holding_forces((0.0, -3000.0))
    lo_hit = [False] * 4
    hi_hit = [False] * 4
    stops = arm_model(params).stops
    for k in range(3000):
        if k % 700 == 0:   # alternately in and out, hard enough to reach the stops
            sign = 1.0 if (k // 700) % 2 else -1.0
            f = tuple(hv + sign * rnd.uniform(8e4, 1.5e5) for hv in hold)
        ft = (rnd.uniform(-500.0, 500.0), rnd.uniform(-6000.0, 0.0))
        for arm in (a, b):
            arm.step_unchecked(f, ft, 1e-3)
        assert _arm_outputs(a, ft) == _arm_outputs(b, ft), f"step {k}"
        for i, xi in enumerate(a.get_state()[:4]):
            lo_hit[i] |= xi < stops[i][0]
            hi_hit[i] |= xi > stops[i][1]
    assert all(lo_hit) and sum(hi_hit) >= 2   # every lower stop and upper stops reached


@needs_kernels
def test_a_non_finite_arm_step_is_refused_alike():
    a, b = Arm(native=False), Arm(native=True)
    errors = []
    for arm in (a, b):
        with pytest.raises(FloatingPointError) as exc:
            arm.step_unchecked((1e308, -1e308, 1e308, 1e308), (0.0, 0.0), 1e-3)
        errors.append(str(exc.value))
        assert arm.get_state() == Arm().get_state()   # not taken
    assert errors[0] == errors[1]


@needs_kernels
def test_arm_terms_accelerations_and_tool_point_are_bit_identical():
    am = arm_model(ArmParams())
    forms = (PY["mechanics"], native.compiled("mechanics"))
    consts = [am.constants(k) for k in forms]
    rnd = random.Random(7)
    for _ in range(3000):
        x = [rnd.uniform(lo - 0.002, hi + 0.002) for lo, hi in am.valid]
        v = [rnd.uniform(-0.5, 0.5) for _ in range(4)]
        f = [rnd.uniform(-2e5, 2e5) for _ in range(4)]
        ft = (rnd.uniform(-1e4, 1e4), rnd.uniform(-1e4, 1e4))
        acc = [accel_kernel(am, x, v, f, ft, kernel=k) for k in forms]
        assert acc[0] == acc[1]
        terms = []
        for k, c in zip(forms, consts, strict=True):
            T = k.Terms()
            k.terms(c, *x, *v, T)
            terms.append([list(getattr(T, n)) for n in ("jm", "jb", "ab", "yb", "ang", "jt",
                                                         "M", "h", "G")]
                         + [k.tool(c, *x, *v, T), k.potential(c, *x, T)])
        assert terms[0] == terms[1]
        assert terms[0][-2] == tool_kernel(am.dm.km, *x, *v)


# ---------------------------------------------------------------------- power unit
@needs_kernels
def test_power_unit_steps_are_bit_identical():
    """Load steps that saturate the swash plate both ways (windup guard), a flow pushed back
    into the supply (relief), a set-point change (the block follows p_cmd), mixed steps."""
    a, b = PowerUnit(native=False), PowerUnit(native=True)
    for u in (a, b):
        u.initialize(q_load=1e-4)
    rnd = random.Random(3)
    relief = False
    saturated = set()
    for k in range(4000):
        if k % 50 == 0:
            q = rnd.choice([rnd.uniform(0.0, 3e-3), 5e-3, -2e-3, 0.0])
        if k == 2000:
            for u in (a, b):
                u.params = u.params.replace(p_cmd=150e5)
        h = (1e-3, 0.3e-3, 1.7e-3)[k % 3]
        for u in (a, b):
            u.step(q, h)
        assert a.get_state() == b.get_state(), f"step {k}"
        relief = relief or a.p_s > a.params.p_relief
        if a.swash in (0.0, 1.0):
            saturated.add(a.swash)
    assert relief and saturated == {0.0, 1.0}


@needs_kernels
@pytest.mark.parametrize("law, reading", [("p", {}), ("vff-pi-hp", {}), ("3smc", {}),
                                          ("3smc", {"filter": "law", "lambda_on": "dde"}),
                                          ("3smc", {"k": 0.5, "n_filter": 3,
                                                    "lambda_on": "de"})],
                         ids=["p", "vff-pi-hp", "3smc", "3smc_law_dde", "3smc_k_n_de"])
def test_controller_samples_are_bit_identical(law, reading):
    """Every law and the 3SMC readings, sampled by the compiled and the interpreted kernel:
    a reference that reverses and jumps, strokes that cross sensor counts, pressures that
    step; commands saturate both ways; states saved and restored between the forms."""
    from components.controllers import make_controller
    from components.parameters.control import law_params

    params = law_params(law, "progressive")
    if reading:
        params = params.replace(**reading)
    a = make_controller(law, params, native=False)
    b = make_controller(law, params, native=True)
    assert native.is_compiled(b.kernel) and not native.is_compiled(a.kernel)
    x0 = [0.4, 0.3, 0.2, 0.1]
    for c in (a, b):
        c.reset(x0)
    rnd = random.Random(f"controller {law} {reading}")
    saturated = set()
    for k in range(6000):
        x_ref = 0.3 + 0.2 * math.sin(0.002 * k) + (0.05 if k % 1500 > 1400 else 0.0)
        xs = [x + rnd.gauss(0.0, 3e-4) for x in x0]
        xs[1] = (x_ref + rnd.gauss(0.0, 2e-3) + (0.25 if k % 700 > 650 else 0.0)
                 - (0.25 if 300 < k % 700 < 350 else 0.0))
        args = (x_ref, rnd.uniform(-0.2, 0.2), xs, rnd.uniform(0, 200e5), rnd.uniform(0, 200e5))
        assert a.step_unchecked(*args) == b.step_unchecked(*args), k
        assert a.get_state() == b.get_state(), k
        saturated.update(u for u in a.commands if abs(u) == 100.0)
        if k == 3000:              # a state of one form into the other
            b.set_state(a.get_state())
    assert saturated == {100.0, -100.0}


# ---------------------------------------------------------------------- whole runs
@needs_kernels
@pytest.mark.parametrize("profile", ["acceleration", "progressive"])
def test_reference_profiles_are_bit_identical(profile):
    """The profile kernel, compiled and interpreted, against the stage table's own
    quintics (eq. 5.1, evaluated with numpy over the stages) at 50 001 times before, across
    (every stage boundary among them) and after the profile."""
    from components.trajectory import Trajectory

    a = Trajectory(profile, native=False)
    b = Trajectory(profile, native=True)
    assert native.is_compiled(b.kernel) and not native.is_compiled(a.kernel)
    ts = np.concatenate([np.linspace(-1.0, a.duration + 1.0, 50001),
                         [s.t0 for s in a.stages] + [a.duration]])
    vectorised = np.array(a.evaluate(ts)).T
    for t, expect in zip(ts.tolist(), vectorised, strict=True):
        assert a.evaluate(t) == b.evaluate(t)
        assert np.allclose(a.evaluate(t), expect, rtol=1e-12, atol=1e-12), t


@needs_kernels
def test_reference_runs_are_bit_identical():
    from cosim.reference import ReferenceSimulation

    runs = [ReferenceSimulation("abrupt", "3smc", duration=0.15, native=n).run()
            for n in (False, True)]
    assert not runs[0].error and not runs[1].error
    for key, col in runs[0].data.items():
        assert np.array_equal(col, runs[1].data[key], equal_nan=True), key


@needs_kernels
@pytest.mark.fmu
def test_cosimulations_are_bit_identical(built, monkeypatch):
    from cosim.core.engine import run_cosim

    runs = {}
    for mode in ("0", "1"):
        monkeypatch.setenv("BACKHOE_NATIVE", mode)
        runs[mode] = run_cosim("progressive", "vff-pi-hp", duration=0.4, ssp=built.ssp)
        assert runs[mode].error is None
    for key, col in runs["0"].data.items():
        assert np.array_equal(col, runs["1"].data[key], equal_nan=True), key


# ---------------------------------------------------------------------- fallbacks
def _rezip(src: Path, dest: Path, replace=None) -> Path:
    """``src`` rewritten with the compiled kernels dropped (``replace=None``) or replaced."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            if item.filename.endswith(native.SUFFIX):
                if replace is not None:
                    zout.writestr(item, replace)
                continue
            zout.writestr(item, zin.read(item))
    return dest


_RUN_FMU = r"""
import json, sys
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1], start_values={"u": 30.0, "x": 0.3,
                 "f_hold": 1e4, "p_s": 180e5}, stop_time=0.2, step_size=1e-3,
                 output=["p_a", "p_b", "f_mean", "q_s", "x_v"])
print(json.dumps([list(map(float, row)) for row in r]))
"""


@pytest.mark.fmu
def test_an_fmu_without_or_with_a_broken_compiled_module_runs_its_python_kernels(built,
                                                                                  tmp_path):
    fmu = built.fmus["DipperDrive"]
    with zipfile.ZipFile(fmu) as z:
        bundled = [n for n in z.namelist() if n.endswith(native.SUFFIX)]
        assert sorted(Path(n).name for n in bundled) == sorted(
            f"{k}{native.SUFFIX}" for k in native.KERNELS)
        assert all("/components/kernels/compiled/" in n for n in bundled)
    variants = {"bundled": fmu,
                "missing": _rezip(fmu, tmp_path / "missing.fmu"),
                "broken": _rezip(fmu, tmp_path / "broken.fmu", b"\x7fELF not a library")}
    env = {k: v for k, v in os.environ.items() if k != "BACKHOE_NATIVE"}
    out = {}
    for name, path in variants.items():
        proc = subprocess.run([sys.executable, "-c", _RUN_FMU, str(path)], env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        out[name] = json.loads(proc.stdout)
    assert out["missing"] == out["bundled"] == out["broken"]


_STATUS = r"""
import json
from components import native
from components.drive import ValveCylinder
d = ValveCylinder("dipper")
print(json.dumps({"status": native.status(), "native": d.native}))
"""


def _status_process(tmp_path, **env) -> subprocess.Popen:
    """A process that makes a drive and prints the kernels' status, with the kernels' cache in
    ``tmp_path`` and ``env`` added to its environment."""
    base = {k: v for k, v in os.environ.items() if k not in ("BACKHOE_NATIVE", "CC")}
    base.update(BACKHOE_COSIM_KERNELS=str(tmp_path / "kernels"), **env)
    return subprocess.Popen([sys.executable, "-c", _STATUS], env=base, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _finished(proc: subprocess.Popen) -> subprocess.CompletedProcess:
    out, err = proc.communicate(timeout=240)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _status(tmp_path, **env):
    return _finished(_status_process(tmp_path, **env))


def test_without_a_compiler_the_python_kernels_run(tmp_path):
    proc = _status(tmp_path, CC="false")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["native"] is False
    # named by the probe, before any Cython run
    assert "the C compiler cannot build an extension module: false " in doc["status"]
    assert "(status 1)" in doc["status"]


def test_without_cython_the_python_kernels_run(tmp_path):
    """Cython is a build-time tool: where it cannot be imported, the Python kernels run."""
    fake = tmp_path / "no-cython"
    (fake / "Cython").mkdir(parents=True)
    (fake / "Cython" / "__init__.py").write_text("raise ImportError('no Cython here')\n")
    proc = _status(tmp_path, PYTHONPATH=os.pathsep.join([str(fake), str(ROOT)]))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc == {"native": False,
                   "status": "Python kernels: Cython is not installed (pip install cython)"}


def test_a_python_older_than_the_stable_abi_gets_the_python_kernels(monkeypatch):
    monkeypatch.setattr(native, "LIMITED_API", (9, 99))
    with pytest.raises(RuntimeError, match="need CPython 9.99 or later"):
        native.compile_kernels(Path("unused"))


def test_required_kernels_that_cannot_be_built_are_an_error_that_says_why(tmp_path):
    # a compiler that builds the probe and fails on the kernels' C (after the Cython runs)
    cc = tmp_path / "cc-that-fails-on-kernels"
    cc.write_text(f'#!/bin/sh\ncase "$*" in *kernels/*) echo "no room" >&2; exit 3;; esac\n'
                  f'exec {native.c_compiler()[0]} "$@"\n')
    cc.chmod(0o755)
    proc = _status(tmp_path, CC=str(cc), BACKHOE_NATIVE="1")
    assert proc.returncode != 0
    assert "NativeUnavailable" in proc.stderr
    assert "compiling kernels/hydraulics.py's C failed" in proc.stderr
    assert "no room" in proc.stderr


def test_native_0_selects_the_python_kernels_and_a_bad_value_is_named(tmp_path):
    proc = _status(tmp_path, BACKHOE_NATIVE="0")
    assert json.loads(proc.stdout) == {"status": "Python kernels (BACKHOE_NATIVE=0)",
                                       "native": False}
    proc = _status(tmp_path, BACKHOE_NATIVE="fast")
    assert proc.returncode != 0 and "BACKHOE_NATIVE='fast'" in proc.stderr


@needs_kernels
def test_compiled_on_first_use_into_the_cache_without_warnings(tmp_path):
    """Two processes started together that find no compiled kernels: one compiles them into
    the cache (here with ``-Werror``, so that a warning fails the compile), the other waits
    for it, and both use them."""
    log = tmp_path / "compiles.log"
    cc = tmp_path / "cc-logged"
    cc.write_text(f'#!/bin/sh\necho "$*" >> {log}\n'
                  f'exec {" ".join(native.c_compiler())} -Werror "$@"\n')
    cc.chmod(0o755)
    procs = [_status_process(tmp_path, CC=str(cc)) for _ in range(2)]
    folder = tmp_path / "kernels" / native.digest()
    for proc in map(_finished, procs):
        assert proc.returncode == 0, proc.stderr
        doc = json.loads(proc.stdout)
        assert doc["native"] is True, doc
        assert str(folder) in doc["status"]
    compiles = log.read_text().splitlines()
    for name in native.KERNELS:     # each kernel once, by one of the two
        assert sum(f"/kernels/{name}.c " in line for line in compiles) == 1, compiles
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [".lock", *(f"{k}{native.SUFFIX}" for k in native.KERNELS)])
    for name in native.KERNELS:
        module = native.open_module(name, folder / f"{name}{native.SUFFIX}")
        assert native.is_compiled(module) and not native.is_compiled(PY[name])
        # the Python form keeps its name: the compiled module does not take its place
        assert sys.modules[f"components.kernels.{name}"] is PY[name]
        # the compiled module's public names are the Python form's (the C-only helpers are not
        # public), with the same kinds
        public = {n for n in dir(module) if not n.startswith("_") and n != "math"}
        assert len(public) >= 3 and public <= set(dir(PY[name]))
        for n in public:
            assert isinstance(getattr(module, n), type) == isinstance(getattr(PY[name], n), type)


def test_explicit_native_true_without_kernels_is_refused(monkeypatch):
    monkeypatch.setenv("BACKHOE_NATIVE", "0")
    with pytest.raises(native.NativeUnavailable, match="BACKHOE_NATIVE=0"):
        ValveCylinder("dipper", native=True)
    assert ValveCylinder("dipper").native is False
    with pytest.raises(InputRangeError):   # the checks do not depend on the kernels
        ValveCylinder("dipper").step(math.nan, 1e7, 0.1, 0.0, 1e-3)


@pytest.mark.fmu
def test_a_build_without_python_headers_makes_python_fmus_and_rebuilds_them_later(
        tmp_path, monkeypatch, capsys):
    from cosim.core.build import build_all
    from fmus.packaging import compile_kernels

    monkeypatch.setenv("BACKHOE_COSIM_KERNELS", str(tmp_path / "kernels"))  # nothing cached
    include = native._python_include
    monkeypatch.setattr(native, "_python_include", lambda: tmp_path / "no-headers")
    build_all(tmp_path / "b", quiet=True)
    assert "no Python headers" in capsys.readouterr().err
    with zipfile.ZipFile(tmp_path / "b" / "DipperDrive.fmu") as z:
        assert not any(n.endswith(native.SUFFIX) for n in z.namelist())
    # now with headers, and the kernels in the cache (compiling them is
    # test_compiled_on_first_use_into_the_cache_without_warnings): rebuilt with the kernels
    monkeypatch.setattr(native, "_python_include", include)
    monkeypatch.delenv("BACKHOE_COSIM_KERNELS")
    kernels, why = compile_kernels(tmp_path / "k")      # from the user's cache
    assert kernels, why
    monkeypatch.setenv("BACKHOE_COSIM_KERNELS", str(tmp_path / "kernels"))
    shutil.copytree(tmp_path / "k", tmp_path / "kernels" / native.digest(), dirs_exist_ok=True)
    build_all(tmp_path / "b", quiet=True)
    with zipfile.ZipFile(tmp_path / "b" / "DipperDrive.fmu") as z:
        bundled = [n for n in z.namelist() if n.endswith(native.SUFFIX)]
        assert sorted(Path(n).name for n in bundled) == sorted(
            f"{k}{native.SUFFIX}" for k in native.KERNELS)
        assert all("/components/kernels/compiled/" in n for n in bundled)
