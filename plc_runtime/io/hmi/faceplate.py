"""The faceplate contract between a program (a PID loop, an autotune session) and the HMI.

A program that wants a faceplate implements :class:`Faceplate`.  The HMI driver calls the
methods in the scan thread at the scan boundary only: ``faceplate_state``/``faceplate_info``
after the scan (the snapshot), ``faceplate_command`` before the next one (operator writes).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

COMMAND = "COMMAND"   # a field that is a method (start, abort, ...), not a value


@dataclass(frozen=True)
class FieldSpec:
    """One faceplate field: a value (REAL, BOOL, INT, STRING) or a COMMAND.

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


def check_value(spec: FieldSpec, value: Any) -> tuple[Any, str | None]:
    """Coerce ``value`` to the field's type and check whitelist and range.

    Returns (value, None) when acceptable, (None, reason) when refused.  Used on both sides:
    the server refuses early (with the reason to the operator), the runtime checks again
    before it applies anything.
    """
    if spec.type == COMMAND:
        return True, None
    if not spec.writable:
        return None, f"{spec.name} is read-only"
    try:
        if spec.type == "BOOL":
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(value)
                value = value.lower() in ("true", "1")
            out: Any = bool(value)
        elif spec.type == "STRING":
            out = str(value)
        elif spec.type == "INT":
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            out = int(value)
        else:
            if isinstance(value, bool):
                raise ValueError(value)
            out = float(value)
    except (TypeError, ValueError):
        return None, f"{spec.name}: {value!r} is not a {spec.type}"
    if spec.type in ("REAL", "INT"):
        if not math.isfinite(out):
            return None, f"{spec.name}: {out!r} is not a finite number"
        if spec.range is not None:
            lo, hi = spec.range
            if not lo <= out <= hi:
                return None, f"{spec.name} = {out:g} is outside its range [{lo:g}, {hi:g}]"
    if spec.choices is not None and out not in spec.choices:
        return None, f"{spec.name}: {out!r} is not one of {', '.join(spec.choices)}"
    return out, None


__all__ = ["COMMAND", "FieldSpec", "Faceplate", "check_value"]
