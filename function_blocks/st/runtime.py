"""Run-time support of compiled ST: the standard functions and IEEE-754 arithmetic.

The generated Python of a compiled block calls these helpers where Python's own operators
differ from a PLC's: real division and the mathematical functions follow IEEE 754 with
traps masked (x/0 → ±inf, 0/0 → NaN, SQRT(-1) → NaN, EXP overflow → inf), as a PLC's FPU
does, instead of raising; integer division and MOD truncate towards zero (IEC), not
towards −inf (Python).

``WATCHDOG.deadline`` (a ``time.perf_counter()`` value, +inf when none) is checked by the
compiled code at every loop back-edge and recursive call; its caller (the ``st`` program
type) sets it from the task's ``max_exec_s`` before each scan, so a runaway loop raises
``STWatchdogExpired`` instead of hanging the scan.
"""

from __future__ import annotations

import math
import time
from typing import Any

from function_blocks.st.errors import STRuntimeError, STWatchdogExpired
from function_blocks.st.types import INT_RANGES

NAN = math.nan
INF = math.inf
clock = time.perf_counter


class Watchdog:
    """The deadline of the scan in progress (``perf_counter`` seconds; +inf: none)."""

    __slots__ = ("deadline",)

    def __init__(self) -> None:
        self.deadline = INF


WATCHDOG = Watchdog()


def watchdog_expired(file: str, line: int | None, where: str) -> None:
    """Raise the watchdog's stop of a block that ran past ``WATCHDOG.deadline``."""
    raise STWatchdogExpired(f"{file}:{line}: {where} still running at the watchdog's "
                            "deadline (max_exec_s)")


def round_half_away(x: float) -> int:
    """Real → integer as the IEC conversions do: to nearest, halves away from zero."""
    if x != x or x in (INF, -INF):
        raise STRuntimeError(f"conversion of {x} to an integer")
    v = math.floor(abs(x) + 0.5)
    return int(v if x >= 0 else -v)


def s_to_ms(seconds: float) -> int:
    """A standard block's time (float seconds) as a TIME (integer ms)."""
    return round_half_away(seconds * 1000.0)


def to_time(x: Any) -> int:
    """*_TO_TIME: a number of ms (a real rounds); a string like 'T#1s500ms'."""
    if isinstance(x, str):
        raise STRuntimeError(f"STRING_TO_TIME of {x!r}: not supported")
    if isinstance(x, float):
        return round_half_away(x)
    return int(x)


def time_to_string(v: int, type_name: str) -> str:
    """TIME_TO_STRING: ``T#1s500ms`` (LTIME: ``LTIME#...`` down to ns), as CODESYS."""
    unit_ns = 1_000_000 if type_name == "TIME" else 1
    ns = abs(v) * unit_ns
    parts = []
    for suffix, size in (("d", 86_400 * 10**9), ("h", 3_600 * 10**9), ("m", 60 * 10**9),
                         ("s", 10**9), ("ms", 10**6), ("us", 10**3), ("ns", 1)):
        if ns >= size:
            parts.append(f"{ns // size}{suffix}")
            ns %= size
    prefix = "T#" if type_name == "TIME" else "LTIME#"
    return prefix + ("-" if v < 0 else "") + ("".join(parts) or ("0ms" if unit_ns > 1 else "0ns"))


def rotate(x: int, n: int, bits: int, left: bool) -> int:
    """ROL/ROR of a ``bits``-wide bit string."""
    n %= bits
    mask = (1 << bits) - 1
    if not left:
        n = (bits - n) % bits
    return ((x << n) | (x >> (bits - n))) & mask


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
    elif isinstance(x, str):
        try:
            v = int(x.strip().replace("_", ""))
        except ValueError:
            raise STRuntimeError(f"STRING_TO_{type_name} of {x!r}: not a number") from None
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
