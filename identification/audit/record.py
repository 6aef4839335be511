"""A closed-loop historian record: time, setpoint, measurement and controller output.

:func:`read_record` reads a CSV export with :func:`identification.readers.csv_log.read_csv`
(every historian shape it knows: a preamble or ``skip_rows``, a units row, trailer lines,
US dates with AM/PM, minute stamps, thousands separators, separators and decimal commas,
epoch seconds) with the CV as its ``u`` and the PV as its ``y``; the setpoint is the
column named like one (``sp``, ``setpoint``, ``sv``, or a tag ending so: ``TIC-204.SP``)
or given. Time must increase; minute stamps under samples taken faster are refused with
the reason. The plain shape (a header, then numbers) is read at C speed first.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import LogError
from ..readers.csv_log import read_csv

SP_NAMES = ("sp", "setpoint", "set point", "sv", "w", "r", "ref", "reference", "spt")
_SPLIT = re.compile(r"[./:_\-\s]+")


@dataclass
class LoopRecord:
    """One loop's record (t in s from the first sample; SP and PV in PV units; CV in %)."""

    t: np.ndarray
    sp: np.ndarray
    pv: np.ndarray
    cv: np.ndarray
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


def _sp_key(extra: dict[str, np.ndarray], spec: str | None, path: str) -> str:
    if spec:
        low = re.sub(r"\s*[\[(].*$", "", spec.strip()).lower()
        if low in extra:
            return low
        raise LogError(path, f"--sp {spec!r}: no such numeric column (numeric columns left: "
                             f"{', '.join(extra) or 'none'})")
    hits = [k for k in extra if k in SP_NAMES
            or (len(p := [x for x in _SPLIT.split(k) if x]) > 1 and p[-1] in SP_NAMES[:4])]
    if len(hits) > 1:
        raise LogError(path, f"ambiguous setpoint column: {', '.join(hits)}; choose one with "
                             "--sp NAME")
    if not hits:
        raise LogError(path, "no setpoint column (sp, setpoint, sv or a tag ending .SP); "
                             f"map it with --sp NAME (numeric columns: {', '.join(extra)})")
    return hits[0]


def read_record(path: str, *, t: str | None = None, sp: str | None = None,
                pv: str | None = None, cv: str | None = None, skip_rows: int | None = None,
                **options: Any) -> LoopRecord:
    """Read one record (see the module doc); raises LogError naming the file and line."""
    if skip_rows is None and not options:
        fast = _fast_table(path, t, sp, pv, cv, None)
        if fast is not None:
            return fast
    exp = read_csv(path, t=t, u=cv, y=pv, skip_rows=skip_rows, **options)
    key = _sp_key(exp.extra, sp, path)
    tt = np.asarray(exp.t, dtype=float)
    imported = exp.meta.get("import", {})
    dt = np.diff(tt)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        res = imported.get("time_resolution")
        if res and dt[bad[0]] == 0:
            raise LogError(path, f"time stamps have a resolution of {res:g} s but samples are "
                                 f"closer (sample {k} repeats the time of the one before): "
                                 "export the time with seconds")
        raise LogError(path, f"time not increasing at sample {k}")
    arrays = {"sp": exp.extra[key], "pv": exp.y, "cv": exp.u}
    for name, arr in arrays.items():
        nonfinite = np.flatnonzero(~np.isfinite(arr))
        if nonfinite.size:
            raise LogError(path, f"non-finite {name} at sample {int(nonfinite[0])}")
    columns = dict(imported.get("columns", {}))
    meta: dict[str, Any] = {"columns": {"t": columns.get("t"), "sp": key,
                                        "pv": columns.get("y"), "cv": columns.get("u")}}
    for name in ("layout", "time_resolution", "t_origin", "time_format", "units"):
        if name in imported:
            meta[name] = imported[name]
    return LoopRecord(tt, arrays["sp"], arrays["pv"], arrays["cv"], path, meta)


__all__ = ["SP_NAMES", "LoopRecord", "read_record"]


def _plain_numbers(path: str, max_bytes: int) -> tuple[list[Any], np.ndarray] | None:
    """(header columns, numbers) of a file that is a header line and numbers only."""
    import io
    import os

    from ..readers.columns import parse_header

    try:
        if os.path.getsize(path) > max_bytes:
            return None
        with open(path, encoding="utf-8-sig") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError):
        return None
    head, _, body = text.partition("\n")
    sep = ";" if head.count(";") >= 3 else ","
    if head.count(sep) < 3 or '"' in head:
        return None
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=sep, ndmin=2, comments="#")
    except ValueError:
        return None
    cols = parse_header(head.split(sep))
    if data.shape[1] != len(cols) or data.shape[0] < 2 or not np.all(np.isfinite(data)):
        return None
    return cols, data


def _fast_table(path: str, t: str | None, sp: str | None, pv: str | None, cv: str | None,
                time_unit: str | None) -> LoopRecord | None:
    """The plain shape read at C speed (``numpy.loadtxt``): a header on the first line, then
    only numbers (time in s or with a unit in the header), ``,`` or ``;`` separated with a
    decimal point. None for anything else, which :func:`read_record` then reads with the
    full reader (and its messages)."""
    from ..readers.columns import assign_roles, time_scale
    from ..readers.csv_log import AMBIGUOUS_TIME_STEP, EPOCH_THRESHOLD, MAX_LOG_BYTES

    table = _plain_numbers(path, MAX_LOG_BYTES)
    if table is None:
        return None
    cols, data = table
    try:
        roles = assign_roles(cols, path, 1, {"t": t, "u": cv, "y": pv})
        scale, unit = time_scale(roles["t"], time_unit, path, 1)
    except LogError:
        return None
    raw_t = data[:, roles["t"].index]
    steps = np.diff(raw_t)
    if unit is None and np.median(steps) >= AMBIGUOUS_TIME_STEP and np.all(
            raw_t == np.round(raw_t)):
        return None  # ambiguous: the full reader says so
    used = {c.index for c in roles.values()}
    extra = {c.name: data[:, c.index] for c in cols if c.index not in used}
    try:
        key = _sp_key(extra, sp, path)
    except LogError:
        return None
    tt = (raw_t - raw_t[0]) * scale
    if np.any(np.diff(tt) <= 0):
        return None
    meta: dict[str, Any] = {"columns": {"t": roles["t"].raw, "sp": key,
                                        "pv": roles["y"].raw, "cv": roles["u"].raw}}
    if raw_t[0] * scale > EPOCH_THRESHOLD:
        meta.update(t_origin=float(raw_t[0]), time_format="epoch")
    units = {r: roles[r].unit for r in ("u", "y") if roles[r].unit}
    if units:
        meta["units"] = units
    return LoopRecord(tt, extra[key], data[:, roles["y"].index], data[:, roles["u"].index],
                      path, meta)
