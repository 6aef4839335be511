"""The ST conformance suite (tests/st_conformance/cases): each construct gives its expected
outputs or its documented refusal, and docs/ST.md's table is the suite's current result."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "st_conformance"))

import make_table  # noqa: E402
import suite  # noqa: E402

CASES = suite.cases()


@pytest.mark.parametrize("case", CASES, ids=[c.path.stem for c in CASES])
def test_construct(case):
    outcome = suite.run_case(case)
    assert outcome.ok, f"{case.path.name} ({case.title}): {outcome.detail}"


def test_every_case_says_what_it_must_give():
    for case in CASES:
        assert case.expect or case.refuse, f"{case.path.name}: neither expect nor refuse"


def test_pragmas_are_noted_without_their_text():
    case = next(c for c in CASES if c.path.stem == "pragmas")
    notes = suite.run_case(case).notes
    assert len(notes) == 3 and all("ignored" in n for n in notes)
    assert not any("qualified_only" in n or "OPC.UA" in n for n in notes)


def test_docs_table_is_generated_from_the_suite():
    doc = make_table.DOC.read_text(encoding="utf-8")
    assert make_table.table(CASES) in doc, \
        "docs/ST.md is stale: run python tests/st_conformance/make_table.py"
