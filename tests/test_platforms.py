"""The FMUs for other platforms: their C sources, compiled by an importing tool, and the
cross-built Windows and macOS binaries (docs/fmus-in-other-tools.md, "Platforms").

The Windows and macOS binaries cannot be run here; what is checked is what a loader there
reads first: the file format, the architecture, every FMI function exported under its
plain name, and no link-time dependency beyond the system's C library (no Python: the binary
finds the interpreter at run time).
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.model_description import read_build_description
from fmu_util import Fmu

from cosim.core.build import system_files
from cosim.core.engine import run_cosim
from cosim.core.ssp import write_ssp
from fmus import FMU_TYPES
from fmus.packaging import CROSS_PLATFORMS, PLATFORM, SUFFIXES

lief = pytest.importorskip("lief")

#: (FMU platform folder) -> (lief format, architecture check, system libraries allowed)
EXPECTED = {
    "linux64": ("ELF", lambda b: b.header.machine_type == lief.ELF.ARCH.X86_64),
    "win64": ("PE", lambda b: b.header.machine == lief.PE.Header.MACHINE_TYPES.AMD64),
    "darwin64": ("MACHO", lambda b: b.header.cpu_type == lief.MachO.Header.CPU_TYPE.X86_64),
    "aarch64-darwin": ("MACHO", lambda b: b.header.cpu_type == lief.MachO.Header.CPU_TYPE.ARM64),
}


def system_library(platform: str, name: str) -> bool:
    """Whether ``name`` is a library every machine of ``platform`` has."""
    low = name.lower()
    if platform == "win64":
        return low == "kernel32.dll" or low.startswith("api-ms-win-crt-")
    if "darwin" in platform:
        return name == "/usr/lib/libSystem.B.dylib"
    return low.startswith(("libc.so", "libdl.so", "libpthread.so"))


def exports(binary) -> set[str]:
    names = {f.name for f in binary.exported_functions}
    if binary.format == lief.Binary.FORMATS.MACHO:   # Mach-O symbols carry a leading '_'
        names = {n[1:] for n in names if n.startswith("_")}
    return {n for n in names if n.startswith("fmi2")}


@pytest.mark.parametrize("fmu_type", list(FMU_TYPES))
def test_every_fmu_carries_its_sources_and_a_binary_for_each_platform(built, fmu_type):
    fmu = built[fmu_type]
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        binaries = {p: z.read(f"binaries/{p}/{fmu_type}{SUFFIXES[p]}")
                    for p in (PLATFORM, *CROSS_PLATFORMS)}
    assert {"sources/pyfmi2.c", "sources/bootstrap_py.h", "sources/buildDescription.xml"} <= names
    md = read_model_description(fmu)
    assert md.buildConfigurations[0].modelIdentifier == fmu_type
    assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == ["pyfmi2.c"]
    configurations = read_build_description(fmu, validate=True)   # FMI 3.0's schema
    assert {c.modelIdentifier for c in configurations} == {fmu_type}
    linux = lief.parse(list(binaries[PLATFORM]))
    fmi = exports(linux)
    assert len(fmi) >= 34 and "fmi2DoStep" in fmi and "fmi2Instantiate" in fmi
    for platform, data in binaries.items():
        b = lief.parse(list(data))
        fmt, arch = EXPECTED[platform]
        assert b is not None and b.format.name == fmt, platform
        assert arch(b), f"{platform}: wrong architecture"
        assert exports(b) == fmi, f"{platform}: exports differ from linux64's"
        libs = [lib if isinstance(lib, str) else lib.name for lib in b.libraries]
        foreign = [lib for lib in libs if not system_library(platform, lib)
                   and lib != "@rpath/pyfmi2.dylib"]   # a dylib lists its own name
        assert not foreign, f"{platform} binary needs {foreign}"


def strip_binaries(src: Path, dest: Path) -> Path:
    """``src`` without its ``binaries/``, as an FMU for another platform arrives."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zo:
        for item in zi.infolist():
            if not item.filename.startswith("binaries/"):
                zo.writestr(item, zi.read(item))
    return dest


@pytest.fixture(scope="module")
def from_sources(built, tmp_path_factory):
    """Every FMU stripped of its binaries and compiled from its sources by ``fmpy compile``
    (CMake; all warnings, as errors), then the system file of them."""
    out = tmp_path_factory.mktemp("from_sources")
    paths = {}
    for fmu_type in FMU_TYPES:
        fmu = strip_binaries(built[fmu_type], out / f"{fmu_type}.fmu")
        proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "compile", str(fmu),
                               "--all-warnings", "--warning-as-error"],
                              capture_output=True, text=True, cwd=out)
        assert proc.returncode == 0, f"{fmu_type}: {proc.stdout[-3000:]}{proc.stderr[-3000:]}"
        with zipfile.ZipFile(fmu) as z:
            assert [n for n in z.namelist() if n.startswith("binaries/") and n[-1] != "/"] \
                == [f"binaries/{PLATFORM}/{fmu_type}.so"]
        paths[fmu_type] = fmu
    ssp, folder = out / "BackhoeSystem.ssp", out / "BackhoeSystem"
    write_ssp(ssp, system_files(paths), paths, folder)
    return paths, ssp


def test_an_fmu_compiled_from_its_sources_runs(from_sources):
    paths, _ = from_sources
    f = Fmu(paths["DipperDrive"], "dipper")
    f.init(x=0.3, f_hold=-2e4)
    before = f.get("x_v")
    f.set(u=100.0)
    for k in range(50):
        f.step(k * 1e-3, 1e-3)
    assert f.get("x_v") > before   # the spool opens
    f.close()


RUNS = [("progressive", "vff-pi-hp"), ("abrupt", "p"), ("acceleration", "3smc")]


@pytest.mark.parametrize("scenario, controller", RUNS)
def test_the_system_of_fmus_compiled_from_sources_gives_identical_results(
        built, from_sources, tmp_path, scenario, controller):
    """Both systems in this process, one after the other (the FMUs of both loaded at once):
    every recorded value the same to the last bit."""
    _, ssp = from_sources
    results = {}
    for name, system in (("built", built.ssp), ("sources", ssp)):
        r = run_cosim(scenario, controller, duration=5.0, ssp=system,
                      cache=tmp_path / "cache")
        assert r.error is None and r.n == 5001, r.error
        results[name] = r.data
    assert all(np.array_equal(results["sources"][k], results["built"][k])
               for k in results["built"])


def test_an_fmu_compiled_from_its_sources_runs_in_a_plain_c_host(from_sources, c_host, tmp_path):
    """Not a Python process: the CMake-built binary (no ``-z nodelete``; it pins itself) finds
    and starts Python, and gives the numbers of a Python host to the last bit."""
    from test_fmus_in_hosts import fmpy_run, host_args, run_host

    paths, _ = from_sources
    folder = tmp_path / "Trajectory"
    zipfile.ZipFile(paths["Trajectory"]).extractall(folder)
    expected = fmpy_run(paths["Trajectory"], "Trajectory")
    for form in ("triple", "none"):
        args, names = host_args(paths, "Trajectory", folder, form)
        p = run_host(c_host, args)
        assert p.returncode == 0, p.stderr[-2000:]
        got = {names[i]: float(line.split()[1]) for i, line in enumerate(p.stdout.split("\n"))
               if line}
        assert got == expected
