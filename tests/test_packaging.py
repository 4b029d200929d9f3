"""The FMU packager's pieces that need no build: import rewriting into the private bundle,
the cache of the cross-built binaries."""

import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from cosim.core.build import wrapper_path
from fmus.packaging import PackagingError, bundle_sources, rewrite_imports

SOURCE = '''"""doc"""
from __future__ import annotations

import math  # stays
from components.drive import ValveCylinder as Drive
from components.parameters.control import (
    LAW_NAMES,  # a comment inside
    law_params,
)
import pythonfmu.enums as enums
from pythonfmu import Fmi2Slave
from .backhoe_fmu_base import BackhoeSlave
from componentsx import thing


def f():
    from components.errors import ParameterError
    return ParameterError
'''


def test_absolute_imports_of_the_bundled_packages_move_under_the_private_name():
    out = rewrite_imports(SOURCE, "backhoe_fmu_abc")
    assert "from backhoe_fmu_abc.components.drive import ValveCylinder as Drive" in out
    assert "from backhoe_fmu_abc.components.parameters.control import LAW_NAMES, law_params" \
        in out
    assert "import backhoe_fmu_abc.pythonfmu.enums as enums" in out
    assert "from backhoe_fmu_abc.pythonfmu import Fmi2Slave" in out
    assert "    from backhoe_fmu_abc.components.errors import ParameterError" in out
    # untouched: relative imports, other packages, the standard library, the rest of the text
    assert "from .backhoe_fmu_base import BackhoeSlave" in out
    assert "from componentsx import thing" in out and "import math  # stays" in out
    assert out.startswith('"""doc"""\nfrom __future__ import annotations\n')
    compile(out, "<rewritten>", "exec")


def test_a_plain_import_of_a_bundled_package_is_refused():
    with pytest.raises(PackagingError, match="'import components' cannot be bundled"):
        rewrite_imports("import components\n", "backhoe_fmu_abc", "x.py")


def test_the_bundle_holds_the_run_time_code_only():
    files = bundle_sources(wrapper_path("DipperDrive"))
    assert "components/drive.py" in files and "fmus/backhoe_valve_cylinder.py" in files
    assert "fmus/backhoe_fmu_base.py" in files and "pythonfmu/fmi2slave.py" in files
    assert not any(f.startswith("components/analysis") for f in files)
    assert not any("backhoe_controller" in f for f in files)


def test_the_fmus_clock_is_the_same_in_every_host():
    """Our master's ``n * h``, libcosim's ``ns * 1e-9`` and a running sum ``t += h`` (Ecos, the
    FMU container) differ in the last bit; on the nanosecond grid they are one double."""
    from fmus.backhoe_fmu_base import on_grid

    t = 0.0
    for n in range(1, 100_001):
        t += 1e-3
        assert on_grid(n * 1e-3) == on_grid(n * 1_000_000 * 1e-9) == on_grid(t) == n / 1000
    assert on_grid(1.0 / 3.0) == pytest.approx(1.0 / 3.0, abs=5e-10)
    assert on_grid(1e-3) == 1e-3 and on_grid(0.0) == 0.0
    for odd in (float("nan"), float("inf"), 1e300):
        assert on_grid(odd) is odd   # unchanged


# ---------------------------------------------------------------- cross-built binaries
@pytest.fixture
def fake_cross(tmp_path, monkeypatch):
    """The cross-binary cache in ``tmp_path`` with a compiler that writes its arguments and
    counts its calls (no zig run: the real binaries are checked in test_platforms)."""
    from fmus import packaging

    calls = []

    def compile_(dest, extra_flags, platform):
        calls.append((platform, extra_flags))
        time.sleep(0.2)                  # long enough for a second caller to arrive
        dest.write_bytes(repr((platform, extra_flags, len(calls))).encode())
        return dest

    monkeypatch.setenv("BACKHOE_COSIM_BINARIES", str(tmp_path / "cache"))
    monkeypatch.setattr(packaging, "cross_compiler", lambda: ["zig-here", "-m", "ziglang", "cc"])
    monkeypatch.setattr(packaging, "_zig_version", lambda zig: "0.17.1")
    monkeypatch.setattr(packaging, "_compile_binary", compile_)
    return packaging, calls


def test_a_cross_built_binary_is_compiled_once_and_then_copied(fake_cross, tmp_path):
    packaging, calls = fake_cross
    first = packaging.compile_binary(tmp_path / "a.dll", (), "win64")
    again = packaging.compile_binary(tmp_path / "b.dll", (), "win64")
    assert calls == [("win64", ())]
    assert first.read_bytes() == again.read_bytes()
    # other flags or another platform are other binaries
    packaging.compile_binary(tmp_path / "c.dll", ("-Werror",), "win64")
    packaging.compile_binary(tmp_path / "d.dylib", (), "darwin64")
    assert calls == [("win64", ()), ("win64", ("-Werror",)), ("darwin64", ())]
    assert not list((tmp_path / "cache").rglob(".pyfmi2*")), "a partial file was left"


def test_the_cross_cache_is_keyed_by_zigs_version_not_its_folder(fake_cross, monkeypatch):
    packaging, _ = fake_cross
    here = packaging.cross_digest("win64", (), ["/venv-a/python", "-m", "ziglang", "cc"])
    assert here == packaging.cross_digest("win64", (), ["/venv-b/python", "-m", "ziglang", "cc"])
    monkeypatch.setattr(packaging, "_zig_version", lambda zig: "0.18.0")
    assert here != packaging.cross_digest("win64", (), ["/venv-a/python", "-m", "ziglang", "cc"])


def test_concurrent_builds_of_a_cross_binary_wait_for_one_compile(fake_cross, tmp_path):
    packaging, calls = fake_cross
    with ThreadPoolExecutor(max_workers=3) as pool:
        outs = list(pool.map(lambda i: packaging.compile_binary(tmp_path / f"{i}.dylib", (),
                                                                "aarch64-darwin"), range(3)))
    assert calls == [("aarch64-darwin", ())]
    assert len({p.read_bytes() for p in outs}) == 1


def test_a_failed_cross_compile_leaves_nothing_in_the_cache(fake_cross, tmp_path, monkeypatch):
    packaging, calls = fake_cross

    def broken(dest, extra_flags, platform):
        dest.write_bytes(b"half")
        raise PackagingError(f"compiling the FMU binary for {platform} failed")

    monkeypatch.setattr(packaging, "_compile_binary", broken)
    with pytest.raises(PackagingError, match="win64"):
        packaging.compile_binary(tmp_path / "a.dll", (), "win64")
    assert not [p for p in (tmp_path / "cache").rglob("*") if p.is_file() and p.name != ".lock"]


def test_the_cross_cache_keeps_the_binaries_used_last(fake_cross, tmp_path, monkeypatch):
    """Beyond KEEP entries the least recently used go, when a new one is compiled; using an
    entry (copying a binary from it) makes it recent; an entry being built (locked) stays."""
    import os

    from components import cache

    packaging, calls = fake_cross
    monkeypatch.setattr(cache, "KEEP", 2)
    root = tmp_path / "cache"

    def entries():
        return {p.name for p in root.iterdir()}

    def age(entry_names, seconds):
        for i, name in enumerate(sorted(entry_names)):
            os.utime(root / name, (seconds + i, seconds + i))

    packaging.compile_binary(tmp_path / "a.dll", (), "win64")
    win = entries()
    packaging.compile_binary(tmp_path / "b.dylib", (), "darwin64")
    mac = entries() - win
    age(win, 1000)
    age(mac, 2000)
    packaging.compile_binary(tmp_path / "a.dll", (), "win64")    # used: the newest now
    assert len(calls) == 2
    packaging.compile_binary(tmp_path / "c.dylib", (), "aarch64-darwin")
    arm = entries() - win - mac
    assert entries() == win | arm, "the least recently used (darwin64) was not the one to go"
    # an entry whose lock is held is not removed
    age(win, 1000)
    with cache.folder_lock(root / next(iter(win))):
        packaging.compile_binary(tmp_path / "d.dll", ("-Werror",), "win64")
    assert win <= entries() and len(entries()) == 3
    assert cache.prune(root) == [root / next(iter(win))]
    assert len(calls) == 4
