"""The ST type model of the compiler: elementary types, arrays, structures, FB types."""

from __future__ import annotations

from dataclasses import dataclass, field

INT_TYPES = frozenset({
    "SINT", "INT", "DINT", "LINT", "USINT", "UINT", "UDINT", "ULINT",
    "BYTE", "WORD", "DWORD", "LWORD",
})  # fmt: skip
REAL_TYPES = frozenset({"REAL", "LREAL"})
ELEMENTARY = INT_TYPES | REAL_TYPES | {"BOOL", "STRING", "WSTRING", "TIME", "LTIME"}


@dataclass(frozen=True)
class Elem:
    """An elementary type; ``ANY_INT``/``ANY_REAL`` for untyped literals."""

    name: str

    @property
    def is_int(self) -> bool:
        return self.name in INT_TYPES or self.name == "ANY_INT"

    @property
    def is_real(self) -> bool:
        # TIME is kept as LREAL seconds (see docs/ST.md)
        return self.name in REAL_TYPES or self.name in ("ANY_REAL", "TIME", "LTIME")

    @property
    def is_num(self) -> bool:
        return self.is_int or self.is_real

    @property
    def is_bool(self) -> bool:
        return self.name == "BOOL"

    @property
    def is_string(self) -> bool:
        return self.name in ("STRING", "WSTRING")

    def default_code(self) -> str:
        if self.is_bool:
            return "False"
        if self.is_int:
            return "0"
        if self.is_real:
            return "0.0"
        return "''"

    def py_type(self) -> str:
        if self.is_bool:
            return "bool"
        if self.is_int:
            return "int"
        if self.is_real:
            return "float"
        return "str"

    def __str__(self) -> str:
        return self.name


@dataclass
class ArrayT:
    dims: list[tuple[int, int]]
    elem: STType

    def __str__(self) -> str:
        dims = ", ".join(f"{lo}..{hi}" for lo, hi in self.dims)
        return f"ARRAY[{dims}] OF {self.elem}"


@dataclass
class StructT:
    name: str
    pyname: str
    fields: dict[str, tuple[str, STType]] = field(default_factory=dict)  # lower → (name, type)

    def __str__(self) -> str:
        return self.name


@dataclass
class FBT:
    """A function-block type: one of the source's (``st``) or a standard block (Python)."""

    name: str
    pyname: str
    st: bool
    members: dict[str, tuple[str, STType, str]] = field(default_factory=dict)
    # lower name → (declared name, type, section: VAR_INPUT | VAR_OUTPUT | VAR)

    def __str__(self) -> str:
        return self.name


STType = Elem | ArrayT | StructT | FBT

BOOL = Elem("BOOL")
LREAL = Elem("LREAL")
ANY_INT = Elem("ANY_INT")
ANY_REAL = Elem("ANY_REAL")
STRING = Elem("STRING")
TIME = Elem("TIME")
DINT = Elem("DINT")


def common_numeric(a: STType, b: STType) -> Elem:
    """The result type of an arithmetic operation on a and b (reals win)."""
    if isinstance(a, Elem) and isinstance(b, Elem):
        if a.is_real or b.is_real:
            for t in (a, b):
                if t.name in ("LREAL", "REAL", "TIME"):
                    return t
            return LREAL
        if a.name != "ANY_INT":
            return a
        return b
    return LREAL  # not reached: callers check for numbers first
