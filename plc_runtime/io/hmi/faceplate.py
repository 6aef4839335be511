"""The faceplate contract between a program (a PID loop, an autotune session) and the HMI.

A program that wants a faceplate implements :class:`Faceplate`.  The HMI driver calls the
methods in the scan thread at the scan boundary only: ``faceplate_state``/``faceplate_info``
after the scan (the snapshot), ``faceplate_command`` before the next one (operator writes).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

COMMAND = "COMMAND"   # a field that is a method (start, abort, ...), not a value


@dataclass(frozen=True)
class FieldSpec:
    """One faceplate field: a value of an IEC type (:data:`IEC_TYPES`) or a COMMAND.

    ``unit``: a unit symbol (``m``, ``V``, ``s``, ...) or ``{pv}``/``{cv}`` placeholders the
    HMI fills from its ``units`` table; ``writable`` fields are on the write whitelist with
    ``range`` (inclusive, REAL/INT) or ``choices`` (STRING).
    """

    name: str
    type: str = "REAL"
    unit: str = ""
    writable: bool = False
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@runtime_checkable
class Faceplate(Protocol):
    """What a program offers to the operator (see module doc)."""

    def faceplate_spec(self) -> list[FieldSpec]:
        """The fields and commands, fixed for the run."""

    def faceplate_state(self) -> dict[str, Any]:
        """The scalar values of the fields (every snapshot; cheap)."""

    def faceplate_info(self) -> tuple[int, dict[str, Any]]:
        """(version, large data: models, suggestion, notes); sent only when version changes."""

    def faceplate_command(self, name: str, value: Any) -> str | None:
        """Apply an operator write or command; None if done, else why it was refused."""


# Why an operator write or command was refused: the OPC UA status and the HTTP status of
# each kind are in opcua_server.STATUS and web.HTTP_STATUS.
ACCESS = "access"            # the user's role may not write (viewer, anonymous)
UNKNOWN = "unknown"          # no such loop, field or variable
READ_ONLY = "read_only"      # the field exists but is not on the write whitelist
TYPE = "type"                # the value is not of the field's declared IEC type
RANGE = "range"              # outside the field's range or choices, or not finite
STATE = "state"              # the program refused it in its present state (VALIDATE, ...)
TIMEOUT = "timeout"          # the runtime did not take it up in time: not applied
UNREACHABLE = "unreachable"  # the runtime is gone (the run ended)
MALFORMED = "malformed"      # the request itself could not be read
INTERNAL = "internal"        # a bug in the program's faceplate: reported, not applied
REFUSAL_KINDS = (ACCESS, UNKNOWN, READ_ONLY, TYPE, RANGE, STATE, TIMEOUT, UNREACHABLE,
                 MALFORMED, INTERNAL)


class Refusal(NamedTuple):
    """A refused write: its kind (one of :data:`REFUSAL_KINDS`) and the reason in words."""

    kind: str
    reason: str


# The IEC elementary types a field may have, with their value limits (INT, DINT wrap in a
# PLC: a write outside the type's range is refused, never wrapped).
IEC_TYPES = ("BOOL", "INT", "DINT", "REAL", "LREAL", "STRING")
INT_LIMITS = {"INT": (-(1 << 15), (1 << 15) - 1), "DINT": (-(1 << 31), (1 << 31) - 1)}
REAL_MAX = 3.4028234663852886e38  # the largest finite IEC REAL (IEEE 754 single)


def _typed(spec: FieldSpec, value: Any) -> Any:
    """``value`` as the field's type, or raise TypeError: no conversion from another type
    (a string is not a number, a number not a BOOL), only the widening JSON implies (an
    integer is a valid REAL, 3.0 a valid INT)."""
    t = spec.type
    if t == "BOOL":
        if isinstance(value, bool):
            return value
    elif t == "STRING":
        if isinstance(value, str):
            return value
    elif t in INT_LIMITS:
        if isinstance(value, int) and not isinstance(value, bool):
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    raise TypeError(value)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_value(spec: FieldSpec, value: Any) -> tuple[Any, Refusal | None]:
    """Check ``value`` against the field: writable, its declared IEC type, its range.

    Returns (value, None) when acceptable (the value in the field's Python type), (None,
    :class:`Refusal`) when refused.  Used on both sides: the server refuses early (with the
    reason to the operator), the runtime checks again before it applies anything.
    """
    if spec.type == COMMAND:
        return True, None
    if not spec.writable:
        return None, Refusal(READ_ONLY, f"{spec.name} is read-only")
    try:
        out = _typed(spec, value)
    except TypeError:
        kind = type(value).__name__ if value is not None else "null"
        return None, Refusal(TYPE, f"{spec.name}: {_shown(value)} ({kind}) is not a "
                                   f"{spec.type}")
    if spec.type in INT_LIMITS:
        lo, hi = INT_LIMITS[spec.type]
        if not lo <= out <= hi:
            return None, Refusal(RANGE, f"{spec.name} = {out} is outside the {spec.type} "
                                        f"range [{lo}, {hi}]")
    if isinstance(out, float):
        if not math.isfinite(out):
            return None, Refusal(RANGE, f"{spec.name}: {out!r} is not a finite number")
        if spec.type == "REAL" and abs(out) > REAL_MAX:
            return None, Refusal(RANGE, f"{spec.name} = {out:g} is outside the REAL range")
    if spec.range is not None and isinstance(out, (int, float)) and not isinstance(out, bool):
        lo_r, hi_r = spec.range
        if not lo_r <= out <= hi_r:
            return None, Refusal(RANGE, f"{spec.name} = {out:g} is outside its range "
                                        f"[{lo_r:g}, {hi_r:g}]")
    if spec.choices is not None and out not in spec.choices:
        return None, Refusal(RANGE, f"{spec.name}: {out!r} is not one of "
                                    f"{', '.join(spec.choices)}")
    return out, None


__all__ = ["COMMAND", "ACCESS", "UNKNOWN", "READ_ONLY", "TYPE", "RANGE", "STATE", "TIMEOUT",
           "UNREACHABLE", "MALFORMED", "INTERNAL", "REFUSAL_KINDS", "Refusal", "IEC_TYPES",
           "INT_LIMITS", "REAL_MAX", "FieldSpec", "Faceplate", "check_value"]
