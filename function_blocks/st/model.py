"""What the compiler and the code generator share: compiled expressions, symbols, POUs and
the tables of the standard functions and blocks (a leaf module: it imports neither)."""

from __future__ import annotations

import keyword
from dataclasses import dataclass, field
from typing import Any

from function_blocks.st import types as T
from function_blocks.st.types import FBT, STType

CYCLE_TIME_INPUT = "dt"
POINTER_REASON = ("pointers and references are not supported by the softplc ST compiler; "
                  "pass the variable as VAR_IN_OUT instead")
STANDARD_FB_NAMES = ("TON", "TOF", "TP", "R_TRIG", "F_TRIG", "CTU", "CTD", "CTUD", "SR", "RS")

MATH1 = {
    "ABS": "abs", "SQRT": "_rt.sqrt", "EXP": "_rt.exp", "LN": "_rt.ln", "LOG": "_rt.log10",
    "SIN": "_rt.sin", "COS": "_rt.cos", "TAN": "_rt.tan", "ASIN": "_rt.asin",
    "ACOS": "_rt.acos", "ATAN": "_rt.atan",
}  # fmt: skip
"""One-argument numeric standard functions → the Python callee."""

FORMAL_NAMES = {
    "LIMIT": ("MN", "IN", "MX"), "SEL": ("G", "IN0", "IN1"), "EXPT": ("IN1", "IN2"),
    "MOVE": ("IN",), "TRUNC": ("IN",), "LEN": ("IN",), "LEFT": ("IN", "L"),
    "RIGHT": ("IN", "L"), "MID": ("IN", "L", "P"), "FIND": ("IN1", "IN2"),
    "SHL": ("IN", "N"), "SHR": ("IN", "N"), "ROL": ("IN", "N"), "ROR": ("IN", "N"),
    "ABS": ("IN",), "SQRT": ("IN",), "EXP": ("IN",), "LN": ("IN",), "LOG": ("IN",),
    "SIN": ("IN",), "COS": ("IN",), "TAN": ("IN",),
}  # fmt: skip
"""The formal parameter names of standard functions that may be called with ``:=``."""

_STANDARD_FBS: dict[str, dict[str, tuple[str, STType, str]]] = {}
_RESERVED: set[str] = set()


def std_fb_members() -> dict[str, dict[str, tuple[str, STType, str]]]:
    """Member tables of our standard blocks (``function_blocks.standard``), read from their
    declarations; their time members are float seconds (``TIME_S``)."""
    if _STANDARD_FBS:
        return _STANDARD_FBS
    from function_blocks import standard

    for name in STANDARD_FB_NAMES:
        cls = getattr(standard, name)
        members: dict[str, tuple[str, STType, str]] = {}
        for section, decls in (("VAR_INPUT", cls.inputs()), ("VAR_OUTPUT", cls.outputs())):
            for var, decl in decls.items():
                typ: STType = {bool: T.BOOL, int: T.Elem("INT"), str: T.STRING}.get(
                    decl.type, T.TIME_S if decl.iec == "TIME" else T.LREAL)
                members[var.lower()] = (var, typ, section)
        _STANDARD_FBS[name] = members
    return _STANDARD_FBS


def py_attr(name: str) -> str:
    """The Python attribute of an ST variable: its own name, unless that is a Python keyword,
    begins with ``_`` or is a name of the FunctionBlock base (then ``_st`` + name)."""
    if not _RESERVED:
        from function_blocks.base import FunctionBlock

        _RESERVED.update(dir(FunctionBlock), {"_scan", "ST_FILE", "ST_KIND", "self"})
    if name.startswith("_") or keyword.iskeyword(name) or name in _RESERVED:
        return f"_st{'' if name.startswith('_') else '_'}{name}"
    return name


@dataclass
class Expr:
    """Compiled expression: Python code, ST type; ``simple``: cheap and side-effect free to
    evaluate twice; ``bounded``: an integer known to lie in its type's range."""

    code: str
    type: STType
    simple: bool = False
    bounded: bool = False


@dataclass
class Symbol:
    name: str  # declared spelling
    type: STType
    code: str  # how to reach it in Python
    section: str  # VAR_INPUT, VAR_OUTPUT, VAR_IN_OUT, VAR, TEMP, CONSTANT, RETURN
    const_value: Any = None


@dataclass
class POU:
    kind: str  # FUNCTION_BLOCK, PROGRAM, FUNCTION
    name: str
    node: Any
    file: str
    fbt: FBT | None = None
    return_type: STType | None = None
    params: list[tuple[str, STType, str]] = field(default_factory=list)  # FUNCTION inputs
    calls: set[str] = field(default_factory=set)  # lower names of the user FUNCTIONs called
    methods: list[Any] = field(default_factory=list)  # METHOD / ACTION nodes (FB only)
    base: str | None = None  # EXTENDS (FB only)
    defaults: dict[str, str] = field(default_factory=dict)  # FUNCTION inputs' initial values
