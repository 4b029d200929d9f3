"""Fixtures shared by the test modules: the FMUs built once per session, the C test hosts, and
the check that no test leaves anything in the temporary folder."""

import os
import shutil
import subprocess
import sys
import tempfile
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


# --------------------------------------------------------------- the temporary folder
@pytest.fixture(scope="session", autouse=True)
def private_temporary_folder(tmp_path_factory):
    """A temporary folder for this test process (each xdist worker) alone, which the hosts,
    workers and subprocesses its tests start inherit through TMPDIR, so that what a test
    leaves there is seen by that test alone: an FMU unpacked and never removed is 3 MB, and a
    study of thousands of runs, or this suite run a few hundred times, fills a disk with
    them. pytest's own folders (``tmp_path``) stay where pytest keeps them, for three runs.
    The process's folder of prepared systems (:func:`cosim.core.engine.process_cache`), which
    lives as long as the process, is made here, before any test looks."""
    from cosim.core.engine import process_cache

    tmp_path_factory.getbasetemp()      # made now, in the system's temporary folder
    previous = os.environ.get("TMPDIR")
    tmp = Path(tempfile.mkdtemp(prefix="backhoe-tests-"))
    os.environ["TMPDIR"] = tempfile.tempdir = str(tmp)
    process_cache()
    yield tmp
    tempfile.tempdir = None
    if previous is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = previous
    shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture(autouse=True)
def leaves_no_temporary_files(private_temporary_folder):
    """Fail a test that leaves files or folders in the temporary folder (its own and those of
    the library calls and subprocesses it makes); what it left is removed."""
    tmp = private_temporary_folder
    before = set(os.listdir(tmp))
    yield
    left = sorted(set(os.listdir(tmp)) - before)
    for name in left:
        path = tmp / name
        shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
    assert not left, f"the test left {len(left)} entries in the temporary folder: {left[:10]}"
