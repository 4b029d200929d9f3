"""The FMU packager's pieces that need no build: import rewriting into the private bundle."""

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
