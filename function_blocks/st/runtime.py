"""Run-time support of compiled ST: the standard functions and IEEE-754 arithmetic.

The generated Python of a compiled block calls these helpers where Python's own operators
differ from a PLC's: real division and the mathematical functions follow IEEE 754 with
traps masked (x/0 → ±inf, 0/0 → NaN, SQRT(-1) → NaN, EXP overflow → inf), as a PLC's FPU
does, instead of raising; integer division and MOD truncate towards zero (IEC), not
towards −inf (Python).
"""

from __future__ import annotations

import math
from typing import Any

from function_blocks.st.errors import STRuntimeError

NAN = math.nan
INF = math.inf

INT_RANGES: dict[str, tuple[int, int]] = {
    "SINT": (-(2**7), 2**7 - 1), "INT": (-(2**15), 2**15 - 1),
    "DINT": (-(2**31), 2**31 - 1), "LINT": (-(2**63), 2**63 - 1),
    "USINT": (0, 2**8 - 1), "UINT": (0, 2**16 - 1), "UDINT": (0, 2**32 - 1),
    "ULINT": (0, 2**64 - 1), "BYTE": (0, 2**8 - 1), "WORD": (0, 2**16 - 1),
    "DWORD": (0, 2**32 - 1), "LWORD": (0, 2**64 - 1),
}  # fmt: skip


def rdiv(a: float, b: float) -> float:
    """IEEE real division: a/0 is ±inf (NaN for 0/0 or NaN/0)."""
    if b:
        return a / b
    if a != a or a == 0:
        return NAN
    return math.copysign(INF, a) * math.copysign(1.0, b)


def idiv(a: int, b: int) -> int:
    """IEC integer division (truncates towards zero)."""
    if b == 0:
        raise STRuntimeError("integer division by zero")
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def imod(a: int, b: int) -> int:
    """IEC MOD: the remainder of the truncating division (sign of the dividend)."""
    if b == 0:
        raise STRuntimeError("MOD by zero")
    return a - b * idiv(a, b)


def sqrt(x: float) -> float:
    return math.sqrt(x) if x >= 0.0 else NAN


def ln(x: float) -> float:
    if x > 0.0:
        return math.log(x)
    return -INF if x == 0.0 else NAN


def log10(x: float) -> float:
    if x > 0.0:
        return math.log10(x)
    return -INF if x == 0.0 else NAN


def exp(x: float) -> float:
    try:
        return math.exp(x)
    except OverflowError:
        return INF


def expt(a: float, b: float) -> float:
    """EXPT(a, b) = a^b, NaN for a negative base with a non-integer exponent."""
    try:
        return math.pow(a, b)
    except OverflowError:
        return INF
    except ValueError:
        return NAN


def _trig(fn: Any) -> Any:
    def wrapped(x: float) -> float:
        try:
            return fn(x)
        except ValueError:
            return NAN

    wrapped.__name__ = fn.__name__
    return wrapped


sin, cos, tan = _trig(math.sin), _trig(math.cos), _trig(math.tan)
asin, acos, atan = _trig(math.asin), _trig(math.acos), math.atan


def limit(mn: Any, x: Any, mx: Any) -> Any:
    """LIMIT(MN, IN, MX): MIN(MAX(IN, MN), MX)."""
    return mx if x > mx else mn if x < mn else x


def mux(k: int, *values: Any) -> Any:
    if not 0 <= k < len(values):
        raise STRuntimeError(f"MUX: selector K = {k} outside 0..{len(values) - 1}")
    return values[k]


def to_int(x: Any, type_name: str) -> int:
    """Conversion to an integer type: real → int rounds half away from zero; wraps."""
    if isinstance(x, float):
        if x != x or x in (INF, -INF):
            raise STRuntimeError(f"conversion of {x} to {type_name}")
        v = math.floor(abs(x) + 0.5)
        v = int(v if x >= 0 else -v)
    else:
        v = int(x)
    lo, hi = INT_RANGES[type_name]
    if lo <= v <= hi:
        return v
    span = hi - lo + 1
    return (v - lo) % span + lo


def trunc(x: float) -> int:
    if x != x or x in (INF, -INF):
        raise STRuntimeError(f"TRUNC of {x}")
    return int(x)


def to_string(x: Any) -> str:
    """*_TO_STRING: BOOL → TRUE/FALSE, numbers in their shortest round-trip form."""
    if isinstance(x, bool):
        return "TRUE" if x else "FALSE"
    if isinstance(x, float):
        return repr(x)
    return str(x)


def to_bool(x: Any) -> bool:
    if isinstance(x, str):
        return x.strip().upper() in ("TRUE", "1")
    return bool(x)


def to_real(x: Any) -> float:
    if isinstance(x, str):
        return float(x)
    return float(x)


def concat(*parts: str) -> str:
    return "".join(parts)


def mid(s: str, length: int, pos: int) -> str:
    """MID(IN, L, P): L characters from position P (1-based)."""
    return s[pos - 1:pos - 1 + length]


def find(s: str, sub: str) -> int:
    """FIND(IN1, IN2): 1-based position of IN2 in IN1, 0 if absent."""
    return s.find(sub) + 1


def out_of_range(file: str, line: int, name: str, index: int, lo: int, hi: int) -> int:
    raise STRuntimeError(
        f"{file}:{line}: index {index} of {name} outside its bounds [{lo}..{hi}]"
    )
