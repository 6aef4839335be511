"""docs/ARCHITECTURE.md describes every package of the distribution.

A package is a directory with an ``__init__.py`` under one of the four top packages; each
has a row in the page's "Package index" table (``| `dotted.name` | what it holds |``).  A
package added without its row fails here with the package's name, and so does a row for
a package that no longer exists.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "ARCHITECTURE.md"
TOP_PACKAGES = ("plc_runtime", "function_blocks", "identification", "plant_sim")
INDEX_HEADING = "## Package index"
ROW = re.compile(r"^\|\s*`([A-Za-z_][\w.]*)`\s*\|\s*(.*?)\s*\|\s*$")


def packages(root: Path = ROOT) -> set[str]:
    """Dotted names of every directory with an ``__init__.py`` under the top packages."""
    found = set()
    for top in TOP_PACKAGES:
        for init in (root / top).rglob("__init__.py"):
            rel = init.parent.relative_to(root)
            if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
                continue
            found.add(".".join(rel.parts))
    return found


def documented(text: str) -> dict[str, str]:
    """Package -> description, from the rows of the page's package index table."""
    _, found, rest = text.partition(INDEX_HEADING + "\n")
    assert found, f"{DOC.name} has no '{INDEX_HEADING}' section"
    rows: dict[str, str] = {}
    for line in rest.splitlines():
        if line.startswith("## "):
            break
        match = ROW.match(line)
        if match:
            rows[match.group(1)] = match.group(2)
    return rows


def undocumented(pkgs: set[str], rows: dict[str, str]) -> list[str]:
    return sorted(p for p in pkgs if p not in rows)


def test_the_package_list_is_found() -> None:
    pkgs = packages()
    assert {"plc_runtime.io.hmi", "function_blocks.st", "plc_runtime.core"} <= pkgs
    assert all(p.split(".")[0] in TOP_PACKAGES for p in pkgs)


def test_every_package_has_a_row_in_the_index() -> None:
    rows = documented(DOC.read_text(encoding="utf-8"))
    missing = undocumented(packages(), rows)
    assert not missing, (
        f"docs/ARCHITECTURE.md does not describe package(s) {', '.join(missing)}: add a row "
        f"'| `NAME` | what it holds |' to its '{INDEX_HEADING}' table")


def test_every_row_names_an_existing_package_and_says_something() -> None:
    rows = documented(DOC.read_text(encoding="utf-8"))
    stale = sorted(set(rows) - packages())
    assert not stale, f"docs/ARCHITECTURE.md describes package(s) that do not exist: " \
                      f"{', '.join(stale)}"
    empty = sorted(p for p, text in rows.items() if len(text.split()) < 3)
    assert not empty, f"docs/ARCHITECTURE.md: package row(s) without a description: {empty}"


def test_a_new_package_is_named_in_the_failure(tmp_path: Path) -> None:
    """The check itself: a package added under identification/ is reported by name."""
    for top in TOP_PACKAGES:
        (tmp_path / top).mkdir()
        (tmp_path / top / "__init__.py").write_text("")
    (tmp_path / "identification" / "newpkg").mkdir()
    (tmp_path / "identification" / "newpkg" / "__init__.py").write_text("")
    (tmp_path / "plant_sim" / "data").mkdir()       # no __init__.py: not a package
    rows = documented(DOC.read_text(encoding="utf-8"))
    assert undocumented(packages(tmp_path), rows) == ["identification.newpkg"]


@pytest.mark.parametrize("text", ["# Architecture\n\nno index\n"])
def test_a_page_without_the_index_fails(text: str) -> None:
    with pytest.raises(AssertionError, match="Package index"):
        documented(text)
