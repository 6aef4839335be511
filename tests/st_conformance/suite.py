"""The ST conformance suite: one small program per construct (``cases/*.st``).

Each case's leading comment says what it must give::

    (* case: what the construct is        (the row of the table in docs/ST.md)
       scans: 3                           (optional, default 1; dt = 0.1 s)
       expect: k = 1.5, ok = TRUE         (the block's variables after the scans)
       refuse: a part of the message *)   (or: compiling must fail with this message)

The block run is ``Main``. ``run_case`` returns what happened; tests/test_st_conformance.py
asserts it, ``python tests/st_conformance/make_table.py`` writes the table in docs/ST.md.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CASES = Path(__file__).parent / "cases"
DT = 0.1


@dataclass
class Case:
    path: Path
    title: str
    scans: int = 1
    expect: dict[str, Any] = field(default_factory=dict)
    refuse: str | None = None


@dataclass
class Outcome:
    ok: bool
    detail: str  # the refusal's message, or what differed
    notes: list[str] = field(default_factory=list)


_TIME = re.compile(r"^(L?TIME|T)#(\d+)(MS|S|US|NS)$", re.IGNORECASE)
_SCALE = {"MS": 1, "S": 1000, "US": 1e-3, "NS": 1e-6}


def _value(text: str) -> Any:
    text = text.strip()
    if text.upper() in ("TRUE", "FALSE"):
        return text.upper() == "TRUE"
    m = _TIME.match(text)
    if m:  # TIME values are integer ms (LTIME ns)
        ms = int(m.group(2)) * _SCALE[m.group(3).upper()]
        return round(ms * 1e6) if m.group(1).upper() == "LTIME" else round(ms)
    return ast.literal_eval(text)


def load(path: Path) -> Case:
    head = re.match(r"\s*\(\*(.*?)\*\)", path.read_text(encoding="utf-8"), re.S)
    if head is None:
        raise ValueError(f"{path.name}: no (* case: ... *) header")
    fields: dict[str, str] = {}
    for line in head.group(1).splitlines():
        key, sep, rest = line.strip().partition(":")
        if sep and key in ("case", "scans", "expect", "refuse"):
            fields[key] = rest.strip()
    case = Case(path, fields["case"], int(fields.get("scans", "1")))
    if "refuse" in fields:
        case.refuse = fields["refuse"]
    for item in filter(None, (s.strip() for s in fields.get("expect", "").split(", "))):
        name, _, value = item.partition("=")
        case.expect[name.strip()] = _value(value)
    return case


def cases() -> list[Case]:
    return [load(p) for p in sorted(CASES.glob("*.st"))]


def run_case(case: Case) -> Outcome:
    from function_blocks.st import STError, compile_files

    try:
        unit = compile_files([case.path])
    except STError as exc:
        if case.refuse is not None and case.refuse in str(exc):
            return Outcome(True, str(exc).split(": ", 1)[1])
        return Outcome(False, f"refused: {exc}")
    if case.refuse is not None:
        return Outcome(False, f"compiled, but should be refused with {case.refuse!r}",
                       unit.notes)
    block = unit["Main"]()
    for _ in range(case.scans):
        block.execute(DT)
    wrong = []
    for name, want in case.expect.items():
        got = getattr(block, name if not name.startswith("_") else f"_st{name}")
        if type(got) is not type(want) and not (isinstance(want, float)
                                                and isinstance(got, float)):
            wrong.append(f"{name} = {got!r} ({type(got).__name__}), expected {want!r}")
        elif got != want:
            wrong.append(f"{name} = {got!r}, expected {want!r}")
    return Outcome(not wrong, "; ".join(wrong), unit.notes)
