"""The Structured-Text header in each block's docstring says what the block declares: the
same variables in the same sections, with their IEC types (checked against the
declarations, so a header cannot drift from the code)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import function_blocks
from function_blocks.base import SECTIONS, FunctionBlock, iec_type, var_input, var_output

IEC_TYPES = {"BOOL", "INT", "DINT", "LINT", "UINT", "REAL", "LREAL", "TIME", "STRING"}


def _blocks() -> list[type[FunctionBlock]]:
    found = []
    for info in pkgutil.iter_modules(function_blocks.__path__):
        module = importlib.import_module(f"function_blocks.{info.name}")
        for obj in vars(module).values():
            if (inspect.isclass(obj) and issubclass(obj, FunctionBlock)
                    and obj is not FunctionBlock and obj.__module__ == module.__name__):
                found.append(obj)
    return sorted(found, key=lambda c: c.__name__)


def parse_header(doc: str, name: str) -> dict[str, dict[str, str]]:
    """{section: {variable: IEC type}} of the ``FUNCTION_BLOCK name`` header in ``doc``;
    ``EXTENDS`` holds the base block's name when the header extends one."""
    text = re.sub(r"\(\*.*?\*\)", " ", doc, flags=re.S)  # comments out
    start = re.search(rf"FUNCTION_BLOCK\s+{re.escape(name)}\b(?:\s+EXTENDS\s+(\w+))?", text)
    assert start, f"{name}: no 'FUNCTION_BLOCK {name}' header in the docstring"
    text = text[start.end():]
    sections: dict[str, dict[str, str]] = {s: {} for s in SECTIONS}
    sections["EXTENDS"] = {start.group(1): ""} if start.group(1) else {}
    pattern = r"\b(VAR_INPUT|VAR_OUTPUT|VAR)\b(?:\s+RETAIN\b)?(.*?)\bEND_VAR\b"
    for m in re.finditer(pattern, text, re.S):
        for decl in m.group(2).split(";"):
            if not decl.strip():
                continue
            names, sep, rest = decl.partition(":")
            assert sep, f"{name} {m.group(1)}: {decl.strip()!r} has no ': TYPE'"
            typ = re.sub(r"\s+", " ", rest.split(":=")[0]).strip()
            typ = re.sub(r"\s+R_EDGE$|\s+F_EDGE$", "", typ)
            for var in names.split(","):
                sections[m.group(1)][var.strip()] = typ
    return sections


@pytest.mark.parametrize("block", _blocks(), ids=lambda c: c.__name__)
def test_the_st_header_matches_the_declarations(block: type[FunctionBlock]) -> None:
    """Every variable in its section with its type.  A header ``EXTENDS Base`` (IEC
    61131-3 ed. 3 inheritance) lists the block's own variables and may repeat inherited
    ones; it must extend the block's actual base."""
    header = parse_header(inspect.getdoc(block) or "", block.__name__)
    base = next(iter(header["EXTENDS"]), None)
    for section in SECTIONS:
        declared = {n: iec_type(d) for n, d in block._decl_cache[section].items()}
        if base is None:
            assert header[section] == declared, f"{block.__name__} {section}"
            continue
        parent = block.__mro__[1]
        assert parent.__name__ == base, f"{block.__name__} EXTENDS {base}, not {parent}"
        own = {n: declared[n] for n in block.__dict__.get(section, {})}
        assert own.items() <= header[section].items() <= declared.items(), \
            f"{block.__name__} {section}"


@pytest.mark.parametrize("block", _blocks(), ids=lambda c: c.__name__)
def test_every_declared_type_is_an_iec_type_or_a_block(block: type[FunctionBlock]) -> None:
    blocks = {c.__name__ for c in _blocks()}
    for name, decl in block.declarations().items():
        typ = iec_type(decl)
        item = typ.removeprefix("ARRAY[*] OF ")
        assert typ in IEC_TYPES or typ in blocks or (typ != item and item in IEC_TYPES), \
            f"{block.__name__}.{name}: {typ}"


def test_a_drifted_header_is_caught() -> None:
    class Drifted(FunctionBlock):
        """::

            FUNCTION_BLOCK Drifted
            VAR_INPUT  x : REAL;  END_VAR
            VAR_OUTPUT y : LIST;  END_VAR
        """

        x: float = var_input(0.0)
        y: list[float] = var_output()
        z: bool = var_output(False)

    header = parse_header(inspect.getdoc(Drifted) or "", "Drifted")
    assert header["VAR_INPUT"] == {"x": "REAL"}
    declared = {n: iec_type(d) for n, d in Drifted.outputs().items()}
    assert declared == {"y": "ARRAY[*] OF REAL", "z": "BOOL"}
    assert header["VAR_OUTPUT"] != declared  # a missing variable and a non-IEC type


def test_st_declaration_renders_the_declarations() -> None:
    text = importlib.import_module("function_blocks.standard").TON.st_declaration()
    assert text.splitlines()[0] == "FUNCTION_BLOCK TON"
    assert "    PT : TIME := 0.0;" in text and "    Q : BOOL := FALSE;" in text
    assert parse_header(text, "TON")["VAR"] == {"running": "BOOL", "elapsed_ns": "LINT"}
