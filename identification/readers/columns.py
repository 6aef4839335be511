"""Header and column handling of trend exports: which column is t, u, y, and in which units.

Historians and PLC trend tools write the same three signals under many names: ``t``,
``Time``, ``Timestamp``, ``t [s]``, ``TIC101.PV``, ``FIC-7/OP``... This module turns a
header into the three roles:

- a header cell ``name [unit]`` or ``name (unit)`` gives the unit (``t [ms]``, ``y [°C]``);
- ``--t/--u/--y`` pick a column by its name (with or without the unit, any case) or by its
  1-based number;
- otherwise the common names below are recognised, also as the last part of a tag name
  (``TIC101.PV``, ``LIC_100_CV``); a role that two columns could fill is refused as
  ambiguous and names both, so the user picks one.

Time units: ``s`` (default), ``ms``, ``us``/``µs``, ``min``, ``h``. Everything here raises
:class:`~identification.errors.LogError`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import LogError

ROLE_NAMES: dict[str, tuple[str, ...]] = {
    "t": ("t", "time", "timestamp", "time_s", "datetime", "date_time", "date/time", "zeit",
          "sec", "seconds", "elapsed"),
    "u": ("u", "cv", "mv", "op", "co", "out", "output", "controller output",
          "control signal", "manipulated variable"),
    "y": ("y", "pv", "x", "meas", "measurement", "process value", "process variable"),
}
"""Recognised names per role, compared in lower case after the unit is removed."""

TIME_UNITS: dict[str, float] = {
    "s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0,
    "ms": 1e-3, "msec": 1e-3, "millisecond": 1e-3, "milliseconds": 1e-3,
    "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "microseconds": 1e-6,
    "min": 60.0, "minute": 60.0, "minutes": 60.0,
    "h": 3600.0, "hour": 3600.0, "hours": 3600.0,
}
"""Time unit -> seconds."""

_UNIT_RE = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<u1>[^\]]*)\]|\((?P<u2>[^)]*)\))\s*$")
_TAG_SPLIT = re.compile(r"[./:_\-\s]+")


@dataclass(frozen=True)
class Column:
    """One header cell: its position, the text as written, the name without unit, the unit."""

    index: int
    raw: str
    name: str
    unit: str | None


def parse_header(cells: list[str]) -> list[Column]:
    """Split each header cell into name and unit (``"t [s]"`` -> ``("t", "s")``)."""
    out = []
    for i, cell in enumerate(cells):
        raw = cell.strip().strip('"').strip("'").strip()
        m = _UNIT_RE.match(raw)
        if m and m.group("name"):
            unit = (m.group("u1") if m.group("u1") is not None else m.group("u2")).strip()
            out.append(Column(i, raw, m.group("name").strip().lower(), unit or None))
        else:
            out.append(Column(i, raw, raw.lower(), None))
    return out


def _matches(col: Column, role: str) -> bool:
    names = ROLE_NAMES[role]
    if col.name in names:
        return True
    parts = [p for p in _TAG_SPLIT.split(col.name) if p]
    # a tag name: the last part is the signal (TIC101.PV); never a bare one-letter part
    return len(parts) > 1 and parts[-1] in names and len(parts[-1]) > 1


def _pick(cols: list[Column], spec: str, role: str, path: str, line: int) -> Column:
    text = spec.strip()
    if text.isdigit():
        k = int(text)
        if not 1 <= k <= len(cols):
            raise LogError(path, f"--{role} {spec}: no column {k} (the header has "
                                 f"{len(cols)} columns)", line)
        return cols[k - 1]
    low = text.lower()
    hits = [c for c in cols if low in (c.raw.lower(), c.name)]
    if not hits:
        raise LogError(path, f"--{role} {spec!r}: no such column (header: "
                             f"{', '.join(repr(c.raw) for c in cols)})", line)
    return hits[0]


def assign_roles(cols: list[Column], path: str, line: int,
                 mapping: dict[str, str | None] | None = None) -> dict[str, Column]:
    """The t, u and y columns: given ones first, then recognised names (see module doc)."""
    roles = _given_roles(cols, path, line, mapping or {})
    missing = _recognise_roles(cols, roles, path, line)
    if missing:
        header = ", ".join(repr(c.raw) for c in cols)
        hint = ("; map them with " + " ".join(f"--{r} COLUMN" for r in missing)
                if len(cols) >= 3 else "")
        raise LogError(path, f"missing columns: {', '.join(missing)} (header: {header}"
                             f"{hint})", line)
    return roles


def _given_roles(cols: list[Column], path: str, line: int,
                 mapping: dict[str, str | None]) -> dict[str, Column]:
    """The roles the user mapped (``--t/--u/--y``), in t, u, y order; an unknown one raises."""
    roles: dict[str, Column] = {}
    for role in ("t", "u", "y"):
        spec = mapping.get(role)
        if spec:
            roles[role] = _pick(cols, spec, role, path, line)
    return roles


def _recognise_roles(cols: list[Column], roles: dict[str, Column], path: str,
                     line: int) -> list[str]:
    """Fill the roles not given into ``roles`` from the names of the columns not yet taken
    (an exact role name wins over a recognised one); the roles no column fits are returned.
    Two candidates for one role raise, naming both, rather than guessing: a wrong guess
    would identify the wrong signal without a word."""
    taken = {c.index for c in roles.values()}
    missing = []
    for role in ("t", "u", "y"):
        if role in roles:
            continue
        free = [c for c in cols if c.index not in taken]
        hits = [c for c in free if c.name == role] or [c for c in free if _matches(c, role)]
        if len(hits) > 1:
            raise LogError(path, f"ambiguous {role} column: {', '.join(repr(c.raw) for c in hits)}"
                                 f" could each be {role}; choose one with --{role} NAME", line)
        if not hits:
            missing.append(role)
            continue
        roles[role] = hits[0]
        taken.add(hits[0].index)
    return missing


def time_scale(col: Column, option: str | None, path: str, line: int) -> tuple[float, str | None]:
    """Seconds per unit of the time column, and the unit that gave it (None: assumed s)."""
    unit = option or col.unit
    if unit is None:
        return 1.0, None
    key = unit.strip()
    scale = TIME_UNITS.get(key, TIME_UNITS.get(key.lower()))
    if scale is None:
        where = "--time-unit" if option else f"column {col.raw!r}"
        raise LogError(path, f"unknown time unit {unit!r} in {where} (known: s, ms, us, min, h)",
                       line)
    return scale, key


__all__ = ["ROLE_NAMES", "TIME_UNITS", "Column", "parse_header", "assign_roles",
           "time_scale"]
