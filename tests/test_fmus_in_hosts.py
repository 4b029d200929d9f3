"""Our FMUs in hosts other than our master, used the way importers use them.

- A plain C host (``tests/c_host/fmi2_host.c``, compiled here) that knows nothing about Python
  loads each FMU with ``dlopen(RTLD_LOCAL)`` and an empty environment (no preload, no
  PYTHONPATH), runs 100 steps, frees it and exits - 10 times per FMU and URI form; its outputs
  equal those of the same run through fmpy. A missing or unusable Python is a logged error and
  a NULL instance, never a crash.
- Many FMUs in one Python process: the six FMUs simulated one after another with
  ``fmpy.simulate_fmu`` (each unpacked to a temporary folder that is removed after its run),
  twice, give the outputs of runs in fresh processes.
- FMI 2.0 initialisation: outputs read in Initialization Mode are the values the FMU has after
  leaving it, for the parameters and inputs set so far, in any order.
"""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmu_util import Fmu

from fmus import FMU_TYPES

pytestmark = pytest.mark.fmu

#: parameters and inputs set in Initialization Mode for a 100-step run of each FMU type
RUN = {
    "HydraulicPowerUnit": {"q_dipper": 1.2e-3, "p_cmd": 180e5},
    "BoomDrive": {"u": 20.0, "x": 0.1, "f_hold": -5e4},
    "DipperDrive": {"u": -10.0, "x": 0.3, "f_hold": -2e4},
    "ExtenderDrive": {"u": 5.0},
    "BucketDrive": {},
    "BackhoeMechanics": {"x0_boom": 0.1, "x0_extender": 0.02, "f_dipper": -2e4},
    "Payload": {"kind": "pallet", "tool_y": -0.8, "tool_vy": 0.3},
    "Trajectory": {"profile": "acceleration"},
    "Controller": {"law": "3smc", "x_boom": 0.1, "x_dipper": 0.49, "x_extender": 0.02,
                   "x_bucket": 0.3, "x_ref": 0.5},
}
CLEAN_ENV = {"PATH": "/usr/bin:/bin"}   # nothing of this Python's environment leaks in


def variables(path):
    return {v.name: v for v in read_model_description(str(path)).modelVariables}


@pytest.fixture(scope="module")
def unpacked(built, tmp_path_factory):
    """Each FMU unpacked into a folder whose path has a space (percent-encoded in the URI)."""
    root = tmp_path_factory.mktemp("c host") / "fmus here"
    out = {}
    for t in FMU_TYPES:
        d = root / t
        zipfile.ZipFile(built[t]).extractall(d)
        out[t] = d
    return out


def host_args(built, fmu_type, folder, uri_form, steps=100):
    vs = variables(built[fmu_type])
    md = read_model_description(str(built[fmu_type]))
    args = [str(folder), fmu_type, md.guid, uri_form, str(steps), "0.001"]
    for name, value in RUN[fmu_type].items():
        kind = "--string" if isinstance(value, str) else "--real"
        args += [kind, f"{vs[name].valueReference}={value!r}".replace("'", "")]
    outs = [v for v in vs.values() if v.causality == "output"]
    for v in outs:
        args += ["--get", str(v.valueReference)]
    return args, [v.name for v in outs]


def run_host(c_host, args, env=None):
    return subprocess.run([str(c_host), *args], capture_output=True, text=True, timeout=120,
                          env=env or CLEAN_ENV)


def fmpy_run(path, fmu_type, steps=100):
    """The host's call sequence, through fmpy in this process: the expected outputs."""
    f = Fmu(path, f"ref_{fmu_type}")
    f.init(**RUN[fmu_type])
    for k in range(steps):
        f.step(k * 1e-3, 1e-3)
    outs = [v.name for v in f.md.modelVariables if v.causality == "output"]
    values = f.get(*outs)
    f.close()
    return dict(zip(outs, values if isinstance(values, list) else [values], strict=True))


@pytest.mark.parametrize("fmu_type", list(FMU_TYPES))
def test_c_host_runs_every_fmu_ten_times_per_uri_form(built, unpacked, c_host, fmu_type):
    expected = fmpy_run(built[fmu_type], fmu_type)
    jobs = [host_args(built, fmu_type, unpacked[fmu_type], form) for form in ("triple", "single")
            for _ in range(10)]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        procs = list(pool.map(lambda a: run_host(c_host, a[0]), jobs))
    for (_, names), p in zip(jobs, procs, strict=True):
        assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
        assert "ERROR" not in p.stderr, p.stderr
        got = {names[i]: float(line.split()[1]) for i, line in enumerate(p.stdout.split("\n"))
               if line}
        assert got == expected      # the same numbers as in a Python host, to the last bit


def test_c_host_without_resource_uri_and_with_lazy_binding(built, unpacked, c_host):
    """No resource location (the FMU finds its resources from its own binary), RTLD_LAZY, and
    the library kept loaded at exit."""
    args, _ = host_args(built, "Trajectory", unpacked["Trajectory"], "none")
    assert run_host(c_host, args + ["--lazy", "--keep"]).returncode == 0
    args, _ = host_args(built, "Trajectory", unpacked["Trajectory"], "localhost")
    assert run_host(c_host, args).returncode == 0


def _copy_with_config(src: Path, dst: Path, **changes) -> Path:
    shutil.copytree(src, dst)
    cfg = dst / "resources" / "fmi2-python.cfg"
    lines = cfg.read_text().splitlines()
    for i, line in enumerate(lines):
        key = line.split("=", 1)[0]
        if key in changes:
            lines[i] = f"{key}={changes[key]}"
    cfg.write_text("\n".join(lines) + "\n")
    return dst


def test_missing_python_is_a_logged_error_and_a_null_instance(built, unpacked, c_host,
                                                               tmp_path):
    folder = _copy_with_config(unpacked["BoomDrive"], tmp_path / "nopython",
                               libpython="/nonexistent/libpython3.99.so", python_version="3.99",
                               executable="/nonexistent/python3.99")
    args, _ = host_args(built, "BoomDrive", folder, "triple")
    p = run_host(c_host, args)
    assert p.returncode == 3, p.stderr       # fmi2Instantiate returned NULL; no crash
    assert "no libpython could be loaded" in p.stderr and "BACKHOE_FMU_LIBPYTHON" in p.stderr
    assert "/nonexistent/libpython3.99.so" in p.stderr
    # an explicit choice of the host wins over the recorded one
    env = {**CLEAN_ENV, "BACKHOE_FMU_PYTHON": sys.executable}
    assert run_host(c_host, args, env).returncode == 0
    # a library that is not a Python
    env = {**CLEAN_ENV, "BACKHOE_FMU_LIBPYTHON": "libm.so.6"}
    p = run_host(c_host, args, env)
    assert p.returncode == 3 and "libm.so.6 is not a usable CPython" in p.stderr, p.stderr


def test_python_without_numpy_is_named_with_the_fix(built, unpacked, c_host, tmp_path):
    venv = tmp_path / "bare venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    args, _ = host_args(built, "BoomDrive", unpacked["BoomDrive"], "triple")
    p = run_host(c_host, args, {**CLEAN_ENV, "BACKHOE_FMU_PYTHON": str(venv / "bin" / "python")})
    assert p.returncode == 3, p.stderr
    assert "No module named 'numpy'" in p.stderr
    assert "-m pip install -r" in p.stderr and "requirements.txt" in p.stderr


# ---------------------------------------------------------------- many FMUs, one process
STOP = 0.2
SIM = {t: {"start_values": {k: v for k, v in RUN[t].items()}} for t in FMU_TYPES}


def _simulate(path, fmu_type):
    res = simulate_fmu(str(path), stop_time=STOP, start_values=SIM[fmu_type]["start_values"])
    return {n: res[n].tolist() for n in res.dtype.names}


_FRESH = r"""
import json, sys
from fmpy import simulate_fmu
path, start = sys.argv[1], json.loads(sys.argv[2])
res = simulate_fmu(path, stop_time=float(sys.argv[3]), start_values=start)
print(json.dumps({n: res[n].tolist() for n in res.dtype.names}))
"""


def test_all_fmus_one_after_another_in_one_process_twice(built):
    """simulate_fmu unpacks each FMU to a temporary folder and removes it after the run: every
    FMU's private code bundle must survive that, and not collide with the others'."""
    fresh = {}
    for t in FMU_TYPES:
        p = subprocess.run([sys.executable, "-c", _FRESH, str(built[t]),
                            json.dumps(SIM[t]["start_values"]), str(STOP)],
                           capture_output=True, text=True, check=True)
        fresh[t] = json.loads(p.stdout.strip().splitlines()[-1])
    for _ in range(2):
        for t in FMU_TYPES:
            got = _simulate(built[t], t)
            assert got == fresh[t], t
            assert np.isfinite(np.array([v for k, v in got.items() if k != "time"])).all()


# ---------------------------------------------------------------- FMI 2.0 initialisation
def outputs_of(f):
    return [v.name for v in f.md.modelVariables if v.causality == "output"]


@pytest.mark.parametrize("fmu_type", list(FMU_TYPES))
def test_outputs_in_initialization_mode_are_the_initial_values(built, fmu_type):
    """Set the values in reverse order, read every output in Initialization Mode, leave it:
    the outputs do not change."""
    f = Fmu(built[fmu_type], "init")
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    names = outputs_of(f)
    f.get(*names)                                  # read before anything is set
    for name, value in reversed(list(RUN[fmu_type].items())):
        f.set(**{name: value})
    during = f.get(*names)
    f.fmu.exitInitializationMode()
    assert f.get(*names) == during
    f.close()


def test_initialization_follows_every_value_set(built):
    """The failure mode an independent master met: outputs read in Initialization Mode were 0
    (the arm's strokes, the holding forces, the drives' pressures)."""
    arm = Fmu(built["BackhoeMechanics"], "arm")
    arm.fmu.setupExperiment(startTime=0.0)
    arm.fmu.enterInitializationMode()
    arm.set(x0_boom=0.1, x0_dipper=0.5)
    x_boom, f_hold = arm.get("x_boom", "f_hold_dipper")
    assert x_boom == 0.1 and f_hold < -1e4       # the dipper carries its weight
    arm.set(f_tool_y=-2452.5)                    # a 250 kg load on the tool
    assert arm.get("f_hold_dipper") < f_hold     # feeds through at once
    drive = Fmu(built["DipperDrive"], "dipper")
    drive.fmu.setupExperiment(startTime=0.0)
    drive.fmu.enterInitializationMode()
    drive.set(x=0.5)
    p_a0 = drive.get("p_a")
    drive.set(f_hold=arm.get("f_hold_dipper"))
    p_a, p_b, force = drive.get("p_a", "p_b", "f")
    assert p_a != p_a0 and force == pytest.approx(arm.get("f_hold_dipper"), rel=1e-9)
    assert 0.0 < p_a < 200e5 and p_a + p_b == pytest.approx(200e5)
    drive.set(k_a_scale=-1.0)                    # not computable: a warning, old values
    assert drive.get("p_a") == p_a
    assert any(s == 1 and "not yet computable" in m for s, m in drive.messages)
    drive.set(k_a_scale=1.0)
    for f in (arm, drive):
        f.fmu.exitInitializationMode()
        f.close()


def lowest_wheel(python: Path, requirement: str, tries: int = 12) -> str:
    """Install into ``python``'s environment the lowest release at or above the stated lowest
    of ``requirement`` ("numpy>=1.23") that has a wheel for that Python - nothing is compiled
    (numpy 1.23.0 and 1.23.1 have no wheel for Python 3.11: 1.23.2 is the lowest there) - and
    return its pin."""
    from packaging.version import Version

    name, _, lowest = requirement.partition(">=")
    index = subprocess.run([str(python), "-m", "pip", "index", "versions", name],
                           capture_output=True, text=True)
    listed = index.stdout.partition("Available versions:")[2].split("\n")[0]
    versions = sorted((Version(v.strip()) for v in listed.split(",") if v.strip()),
                      key=lambda v: v)
    candidates = [v for v in versions if v >= Version(lowest) and not v.is_prerelease]
    if not candidates:
        pytest.skip(f"pip lists no release of {requirement}: {index.stderr[-300:]}")
    for version in candidates[:tries]:
        pin = f"{name}=={version}"
        pip = subprocess.run([str(python), "-m", "pip", "install", "-q",
                              "--only-binary=:all:", pin], capture_output=True, text=True)
        if pip.returncode == 0:
            return pin
    pytest.skip(f"no wheel of {requirement} among its {tries} lowest releases for this Python")


@pytest.mark.slow
def test_the_lowest_stated_requirements_are_enough(built, unpacked, c_host, tmp_path):
    """A fresh environment with exactly the lowest versions of ``requirements.txt`` runs every
    FMU in the C host, with the same results to round-off."""
    from fmus.packaging import RUNTIME_REQUIREMENTS

    venv = tmp_path / "lowest"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    pins = [lowest_wheel(python, r) for r in RUNTIME_REQUIREMENTS]
    print(f"lowest stated requirements with wheels for this Python: {', '.join(pins)}")
    env = {**CLEAN_ENV, "BACKHOE_FMU_PYTHON": str(python)}
    for t in FMU_TYPES:
        args, names = host_args(built, t, unpacked[t], "triple")
        p = run_host(c_host, args, env)
        assert p.returncode == 0, (t, p.stderr[-2000:])
        got = [float(line.split()[1]) for line in p.stdout.splitlines() if line]
        expected = fmpy_run(built[t], t)
        assert got == pytest.approx([expected[n] for n in names], rel=1e-9, abs=1e-12), t
