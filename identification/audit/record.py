"""A closed-loop historian record: time, setpoint, measurement and controller output.

:func:`read_record` reads a CSV export with :func:`identification.readers.csv_log.read_csv`
(every historian shape it knows: a preamble or ``skip_rows``, a units row, trailer lines,
US dates with AM/PM, minute stamps, thousands separators, separators and decimal commas,
epoch seconds) with the CV as its ``u`` and the PV as its ``y``; the setpoint is the
column named like one (``sp``, ``setpoint``, ``sv``, or a tag ending so: ``TIC-204.SP``)
or given. Time must increase; minute stamps under samples taken faster are refused with
the reason.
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
    meta = {"columns": {"t": columns.get("t"), "sp": key, "pv": columns.get("y"),
                        "cv": columns.get("u")}}
    for k in ("layout", "time_resolution", "t_origin", "time_format", "units"):
        if k in imported:
            meta[k] = imported[k]
    return LoopRecord(tt, arrays["sp"], arrays["pv"], arrays["cv"], path, meta)


__all__ = ["SP_NAMES", "LoopRecord", "read_record"]
