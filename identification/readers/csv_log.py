"""CSV experiment logs: a header naming at least ``t``, ``u``, ``y`` (any order, any case).

Other columns are kept: ``phase`` as strings, numeric ones in ``Experiment.extra`` (e.g. the
filtered ``yf``), others ignored.  Lines starting with ``#`` are comments.  Every problem
(empty file, missing column, non-numeric or NaN value, wrong field count) raises
:class:`LogError` with the line number.
"""

from __future__ import annotations

import csv
import math

import numpy as np

from ..errors import LogError
from ..experiment import Experiment
from . import register_reader

REQUIRED = ("t", "u", "y")


def read_csv(path: str, **options: object) -> Experiment:
    """Read a ``t,u,y[,...]`` CSV log into an :class:`Experiment` (not yet validated).

    Reader options meant for other formats (``dbc``, ``allow_incomplete``) are ignored."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:  # BOM of Excel
            rows = [(i, r) for i, r in enumerate(csv.reader(fh), start=1)
                    if r and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise LogError(path, f"cannot read ({exc})") from None
    if not rows:
        raise LogError(path, "empty file (no header)")
    hline, header = rows[0]
    names = [h.strip().lower() for h in header]
    missing = [c for c in REQUIRED if c not in names]
    if missing:
        raise LogError(path, f"missing columns: {', '.join(missing)} (header: {header})", hline)
    col = {n: i for i, n in reversed(list(enumerate(names)))}
    data = rows[1:]
    if not data:
        raise LogError(path, "no samples (header only)")
    width = len(names)
    numeric = {n: [] for n in names if n != "phase"}
    phase: list[str] = []
    numeric_ok = {n: True for n in numeric}
    for line, r in data:
        if len(r) != width:
            raise LogError(path, f"expected {width} fields, got {len(r)}", line)
        for n in numeric:
            s = r[col[n]].strip()
            try:
                v = float(s)
            except ValueError:
                if n in REQUIRED:
                    raise LogError(path, f"non-numeric value {s!r} in column {n}", line) from None
                numeric_ok[n] = False
                continue
            if n in REQUIRED and not math.isfinite(v):
                raise LogError(path, f"non-finite value {s!r} in column {n}", line)
            numeric[n].append(v)
        if "phase" in col:
            phase.append(r[col["phase"]].strip())
    arrays = {n: np.asarray(v, dtype=float) for n, v in numeric.items() if numeric_ok[n]}
    extra = {n: a for n, a in arrays.items() if n not in REQUIRED}
    return Experiment(arrays["t"], arrays["u"], arrays["y"],
                      np.asarray(phase) if phase else None, {}, path, extra)


def write_csv(path: str, exp: Experiment) -> None:
    """Write an experiment as a CSV log (t,u,y[,phase][,extra...]), for tests and tools."""
    cols = ["t", "u", "y"] + (["phase"] if exp.phase is not None else []) + list(exp.extra)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(exp.t.size):
            row = [repr(float(exp.t[k])), repr(float(exp.u[k])), repr(float(exp.y[k]))]
            if exp.phase is not None:
                row.append(str(exp.phase[k]))
            row += [repr(float(v[k])) for v in exp.extra.values()]
            w.writerow(row)


register_reader(".csv", read_csv)
