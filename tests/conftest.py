"""Fixtures shared by the test modules: the FMUs built once per session, the C test hosts."""

import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))          # fmu_util, the C FMU builder


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def compile_c(source: Path, out: Path, shared: bool = False) -> Path:
    """Compile a C file of the tests with the system compiler against fmpy's FMI 2 headers."""
    cmd = ["cc", "-O1", "-std=c11", "-Wall", "-Wextra", "-Werror", "-I", str(fmi_headers()),
           *(["-shared", "-fPIC"] if shared else []), str(source), "-o", str(out), "-ldl",
           "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="session")
def built(tmp_path_factory, worker_id):
    """Every FMU and the SSP, built once (the FMU binary compiled with -Werror) for all the
    test workers: into the folder they share, where the build's lock makes the first worker
    build and the others find it up to date (the tests only read it)."""
    from cosim.core.build import build_all

    root = tmp_path_factory.getbasetemp()
    if worker_id != "master":       # pytest-xdist: each worker has a folder below the shared one
        root = root.parent
    return build_all(root / "build", quiet=True, compiler_flags=("-Werror",))


@pytest.fixture(scope="session")
def c_host(tmp_path_factory):
    """The plain C FMI host of tests/c_host/fmi2_host.c, compiled."""
    return compile_c(HERE / "c_host" / "fmi2_host.c",
                     tmp_path_factory.mktemp("c_host") / "fmi2_host")
