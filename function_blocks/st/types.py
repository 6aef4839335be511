"""The ST type model of the compiler: elementary types, arrays, structures, enums, FB types.

Integers keep their IEC width: a value stored into a variable (assignment, input, return
value, conversion) wraps to the variable's range in two's complement, as CODESYS and
TwinCAT store it. TIME is integer milliseconds and LTIME integer nanoseconds (the units of
CODESYS' and TwinCAT's ``TIME_TO_*`` conversions), so time arithmetic is exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field

INT_RANGES: dict[str, tuple[int, int]] = {
    "SINT": (-(2**7), 2**7 - 1), "INT": (-(2**15), 2**15 - 1),
    "DINT": (-(2**31), 2**31 - 1), "LINT": (-(2**63), 2**63 - 1),
    "USINT": (0, 2**8 - 1), "UINT": (0, 2**16 - 1), "UDINT": (0, 2**32 - 1),
    "ULINT": (0, 2**64 - 1), "BYTE": (0, 2**8 - 1), "WORD": (0, 2**16 - 1),
    "DWORD": (0, 2**32 - 1), "LWORD": (0, 2**64 - 1),
}  # fmt: skip
INT_TYPES = frozenset(INT_RANGES)
BIT_STRINGS = frozenset({"BYTE", "WORD", "DWORD", "LWORD"})
REAL_TYPES = frozenset({"REAL", "LREAL"})
TIME_TYPES = frozenset({"TIME", "LTIME"})
TIME_UNIT_NS = {"TIME": 1_000_000, "LTIME": 1}
"""Nanoseconds per unit of the stored integer: TIME in ms, LTIME in ns."""
ELEMENTARY = INT_TYPES | REAL_TYPES | TIME_TYPES | {"BOOL", "STRING", "WSTRING"}


@dataclass(frozen=True)
class Elem:
    """An elementary type; ``ANY_INT``/``ANY_REAL`` for untyped literals; ``TIME_S`` is a
    standard (Python) block's float-seconds time member, converted at its boundary."""

    name: str
    length: int | None = field(default=None, compare=False)  # STRING(n): at most n chars

    @property
    def is_int(self) -> bool:
        return self.name in INT_TYPES or self.name == "ANY_INT"

    @property
    def is_real(self) -> bool:
        return self.name in REAL_TYPES or self.name == "ANY_REAL"

    @property
    def is_time(self) -> bool:
        return self.name in TIME_TYPES

    @property
    def is_num(self) -> bool:
        return self.is_int or self.is_real

    @property
    def is_bool(self) -> bool:
        return self.name == "BOOL"

    @property
    def is_string(self) -> bool:
        return self.name in ("STRING", "WSTRING")

    @property
    def int_range(self) -> tuple[int, int] | None:
        return INT_RANGES.get(self.name)

    def default_code(self) -> str:
        if self.is_bool:
            return "False"
        if self.is_int or self.is_time:
            return "0"
        if self.is_real or self.name == "TIME_S":
            return "0.0"
        return "''"

    def py_type(self) -> str:
        if self.is_bool:
            return "bool"
        if self.is_int or self.is_time:
            return "int"
        if self.is_real:
            return "float"
        return "str"

    def __str__(self) -> str:
        return "TIME" if self.name == "TIME_S" else self.name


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
    inits: dict[str, str] = field(default_factory=dict)  # lower name → initial value code

    def __str__(self) -> str:
        return self.name


@dataclass
class EnumT:
    """An enumeration: named values of an integer base type (INT unless declared)."""

    name: str
    base: Elem
    values: dict[str, tuple[str, int]] = field(default_factory=dict)  # lower → (name, value)
    default: int = 0

    def __str__(self) -> str:
        return self.name


@dataclass
class FBT:
    """A function-block type: one of the source's (``st``) or a standard block (Python)."""

    name: str
    pyname: str
    st: bool
    members: dict[str, tuple[str, STType, str]] = field(default_factory=dict)
    # lower name → (declared name, type, section: VAR_INPUT | VAR_OUTPUT | VAR_IN_OUT | VAR)
    methods: dict[str, Method] = field(default_factory=dict)  # lower name → its signature
    base: FBT | None = None  # EXTENDS

    def __str__(self) -> str:
        return self.name


@dataclass
class Method:
    """A METHOD (or ACTION: no inputs, no result) of an ST function block."""

    name: str
    pyname: str  # the Python method: m_<name>
    owner: str  # the class that defines it (SUPER^ calls it by class)
    returns: STType | None
    params: list[tuple[str, STType]] = field(default_factory=list)


STType = Elem | ArrayT | StructT | FBT | EnumT

BOOL = Elem("BOOL")
LREAL = Elem("LREAL")
ANY_INT = Elem("ANY_INT")
ANY_REAL = Elem("ANY_REAL")
STRING = Elem("STRING")
TIME = Elem("TIME")
LTIME = Elem("LTIME")
TIME_S = Elem("TIME_S")
DINT = Elem("DINT")


def common_numeric(a: STType, b: STType) -> Elem:
    """The result type of an arithmetic operation on numbers a and b: reals win (LREAL if
    either is LREAL), else the wider integer (a typed one over an untyped literal)."""
    if isinstance(a, Elem) and isinstance(b, Elem):
        if a.is_real or b.is_real:
            if "REAL" in (a.name, b.name) and "LREAL" not in (a.name, b.name):
                return Elem("REAL")
            return LREAL
        if a.name == "ANY_INT":
            return b
        if b.name == "ANY_INT":
            return a
        ra, rb = INT_RANGES[a.name], INT_RANGES[b.name]
        return a if ra[1] - ra[0] >= rb[1] - rb[0] else b
    return LREAL  # not reached: callers check for numbers first


def wrap_code(code: str, typ: Elem) -> str:
    """Python code storing integer ``code`` into ``typ``'s range (two's complement)."""
    lo, hi = INT_RANGES[typ.name]
    if lo == 0:
        return f"(({code}) & {hi})"
    return f"((({code}) + {-lo} & {hi - lo}) - {-lo})"


def fits(src: STType, dst: Elem) -> bool:
    """Every value of integer type ``src`` is a value of ``dst`` (no wrap needed)."""
    if not (isinstance(src, Elem) and src.int_range and dst.int_range):
        return False
    (a, b), (c, d) = src.int_range, dst.int_range
    return c <= a and b <= d
