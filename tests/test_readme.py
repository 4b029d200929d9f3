"""The README and the docs stay true: the FMU interface table of docs/fmu-interface.md is the one
the built FMUs generate, the quick start's test command is the CI's, and every relative link
of README.md and docs/*.md points to a file (and heading) that exists."""

import re
from pathlib import Path

import pytest

from cosim.core.build import interface_table

ROOT = Path(__file__).resolve().parents[1]
INTERFACE_DOC = ROOT / "docs" / "fmu-interface.md"
MARKDOWN = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.fmu
def test_interface_table_is_current(built):
    doc = INTERFACE_DOC.read_text()
    m = re.search(r"<!-- interface-table:start -->\n(.*?)<!-- interface-table:end -->", doc,
                  re.S)
    assert m, f"{INTERFACE_DOC.relative_to(ROOT)} has no interface table markers"
    assert m.group(1) == interface_table(built.fmus), (
        f"{INTERFACE_DOC.relative_to(ROOT)}: the interface table is stale: run "
        "python build.py --interface-table and paste its output between the markers")


def test_quick_start_commands_are_the_ci_commands():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = "pip install -e '.[test]' && python -m pytest"
    assert test_cmd in readme and test_cmd in ci


def _prose(text: str, inline_code: bool = False) -> list[str]:
    """The lines outside fenced code blocks (blank inside them), inline code blanked out
    unless inline_code."""
    lines, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            lines.append("")
            continue
        lines.append("" if fenced else line if inline_code else re.sub(r"`[^`]*`", "", line))
    return lines


def _anchors(path: Path) -> set[str]:
    """The heading anchors of a Markdown file, as GitHub makes them."""
    anchors: set[str] = set()
    count: dict[str, int] = {}
    for line in _prose(path.read_text(), inline_code=True):
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        title = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", m.group(1))
        slug = re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")
        n = count.get(slug, 0)
        count[slug] = n + 1
        anchors.add(f"{slug}-{n}" if n else slug)
    return anchors


def _links(path: Path):
    for number, line in enumerate(_prose(path.read_text()), 1):
        for target in re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", line):
            if not re.match(r"[a-z][a-z0-9+.-]*:", target):
                yield number, target


@pytest.mark.parametrize("md", MARKDOWN, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(md):
    broken = []
    for number, target in _links(md):
        file, _, anchor = target.partition("#")
        dest = (md.parent / file).resolve() if file else md
        where = f"{md.relative_to(ROOT)}:{number}: {target}"
        if not dest.exists():
            broken.append(f"{where} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{where} (no such heading)")
    assert not broken, "broken links:\n" + "\n".join(broken)
