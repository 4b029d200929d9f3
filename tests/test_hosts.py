"""The system in four co-simulation hosts: one system, one answer.

Each host runs the built ``BackhoeSystem`` the way its own documentation says, in a process of
its own (``tests/host_runs.py``): this project's master (Jacobi coupling), DNV's libcosim
(libcosimpy; its SSP parser, initialisation and Jacobi stepping), Ecos (its ``ecos simulate``
program; C++, fmi4c) and Renault's FMU container (``fmucontainer``, simulated with fmpy). The
variants: the default system exactly as ``BackhoeSystem.ssp`` is, with no option that names a
run (what a host that drops or ignores the parameter sets runs), abrupt/P and acceleration/3SMC
(the switching law, the most sensitive run). Every host must exit and terminate cleanly and give
the dipper's RMS tracking error of our Jacobi run within 1 %; and every host runs the same
numbers - to the bit in libcosim and the container, to the 6 decimals Ecos writes - except the
container of the ``.ssp`` itself, which initialises the system's loops from zeros
(``docs/fmus-in-other-tools.md``).

A host that cannot be installed here is skipped, and the skip says which and why.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from components.experiments import get_scenario
from cosim.core.system import DEFAULT_RUN

pytestmark = [pytest.mark.fmu, pytest.mark.slow]

HERE = Path(__file__).resolve().parent
VARIANTS = ("default", "abrupt_p", "acceleration_3smc")
HOSTS = ("ours", "libcosim", "ecos", "container")
REQUIRES = {"libcosim": ("libcosimpy",), "ecos": ("ecospy", "tbb"),
            "container": ("fmu_manipulation_toolbox",), "ours": ()}


def missing(host: str) -> list[str]:
    """The packages of ``host`` that are not installed."""
    out = [m for m in REQUIRES[host] if importlib.util.find_spec(m) is None
           and not (m == "tbb" and _has_tbb())]
    return out


def _has_tbb() -> bool:
    from importlib.metadata import PackageNotFoundError, files

    try:
        return any(f.name == "libtbb.so.12" for f in files("tbb") or [])
    except PackageNotFoundError:
        return False


def stop_time(variant: str) -> float:
    scenario = DEFAULT_RUN[0] if variant == "default" else variant.split("_", 1)[0]
    return get_scenario(scenario).duration


@pytest.fixture(scope="session")
def host_runs(built, tmp_path_factory):
    """Every (variant, host) run, two at a time: ``{(variant, host): CompletedProcess}`` with
    the result file as ``.out``."""
    out = tmp_path_factory.mktemp("hosts")
    jobs = [(v, h) for v in VARIANTS for h in HOSTS if not missing(h)]

    def run(job):
        variant, host = job
        result = out / f"{variant}-{host}.npz"
        proc = subprocess.run([sys.executable, str(HERE / "host_runs.py"), host,
                               str(built.ssp.parent), variant, repr(stop_time(variant)),
                               str(result)], capture_output=True, text=True, timeout=900)
        proc.out = result
        return job, proc

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(pool.map(run, jobs))


def rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("host", HOSTS[1:])
def test_every_host_runs_the_same_system(host_runs, variant, host):
    if missing(host):
        pytest.skip(f"{host} cannot be installed here: {', '.join(missing(host))} missing")
    proc = host_runs[(variant, host)]
    assert proc.returncode == 0, f"{host} on {variant} failed:\n{proc.stderr[-4000:]}"
    ours = host_runs[(variant, "ours")]
    assert ours.returncode == 0, ours.stderr[-4000:]
    got, ref = np.load(proc.out), np.load(ours.out)
    n = len(got["x"])
    assert n >= round(stop_time(variant) * 1000), f"{host} stopped early: {n} samples"
    assert np.isfinite(got["x"]).all()
    e_host = got["x"] - got["x_ref"]
    e_ours = (ref["x"] - ref["x_ref"])[:n]
    host_rms, our_rms = rms(e_host), rms(e_ours)
    print(f"{variant}: {host} RMS {host_rms:.6g} m, ours (Jacobi) {our_rms:.6g} m, "
          f"{100 * (host_rms / our_rms - 1):+.3f} %; {' '.join(got['argv'])}")
    assert host_rms == pytest.approx(our_rms, rel=0.01)
    # the same reference trajectory, sample by sample (Ecos writes 6 decimals)
    assert np.max(np.abs(got["x_ref"] - ref["x_ref"][:n])) < 1e-6
    # and, but where a host cannot initialise the system, the same dipper motion: to the bit,
    # or to Ecos's 6 decimals
    gap = float(np.max(np.abs(got["x"] - ref["x"][:n])))
    if host == "ecos":
        assert gap <= 0.5e-6 + 1e-15
    elif not (host == "container" and variant == "default"):
        assert gap == 0.0


def test_the_hosts_are_installed_or_say_why_not():
    """The test extra installs every host; a missing one is named (and its test skipped)."""
    gone = {h: missing(h) for h in HOSTS if missing(h)}
    if gone:
        pytest.skip("not installed: " + "; ".join(f"{h} ({', '.join(m)})"
                                                  for h, m in gone.items()))
    assert shutil.which("fmucontainer", path=str(Path(sys.executable).parent))
