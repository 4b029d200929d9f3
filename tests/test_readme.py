"""The README stays true: its FMU interface table is the one the built FMUs generate."""

import re
from pathlib import Path

import pytest

from cosim.build import interface_table

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.fmu
def test_interface_table_is_current(built):
    readme = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- interface-table:start -->\n(.*?)<!-- interface-table:end -->", readme,
                  re.S)
    assert m, "README has no interface table markers"
    assert m.group(1) == interface_table(built.fmus), (
        "README interface table is stale: run python build.py --interface-table")


def test_quick_start_commands_are_the_ci_commands():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = "pip install -e '.[test]' && python -m pytest"
    assert test_cmd in readme and test_cmd in ci
