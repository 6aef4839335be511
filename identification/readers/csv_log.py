"""CSV experiment logs and historian / PLC trend exports.

What is accepted (everything else raises :class:`LogError` with the file and line):

- a header naming the t, u and y columns, in any order and case, with units if wanted
  (``t [s]``, ``Time (ms)``, ``TIC101.PV [°C]``); common names and tag names are
  recognised (:mod:`.columns`), ``--t/--u/--y`` map any other;
- separators ``,`` ``;`` tab and ``|``, detected from the header and the first sample line
  (or given with ``sep``); a decimal comma is detected where the separator is not a comma
  (or given with ``decimal``);
- time as numbers (unit from the header or ``time_unit``; seconds by default) or as ISO
  8601 / ``dd.mm.yyyy hh:mm:ss[.fff]`` timestamps; absolute times (timestamps, epoch
  numbers) are taken relative to the first sample, whose value is kept in meta
  ``t_origin``;
- lines starting with ``#`` are comments, blank lines skipped, a UTF-8 BOM (Excel) or a
  Latin-1 file (older historians) read; other columns: ``phase`` kept as strings, numeric
  ones in ``Experiment.extra``, the rest ignored.

Bounds: a file larger than :data:`MAX_LOG_BYTES` or with more than
:data:`~identification.experiment.MAX_SAMPLES` samples is refused before it is parsed
beyond that point, so memory and time stay bounded.

A time column without a unit whose steps are whole numbers of 10 or more is ambiguous
(milliseconds written as numbers look exactly like that): it is refused with the advice
to say ``--time-unit ms`` (or ``s`` to confirm).
"""

from __future__ import annotations

import csv
import math
import os
import re
from datetime import datetime

import numpy as np

from ..errors import LogError
from ..experiment import MAX_SAMPLES, Experiment
from . import register_reader
from .columns import Column, assign_roles, parse_header, time_scale

REQUIRED = ("t", "u", "y")
MAX_LOG_BYTES = 256 * 1024 * 1024
"""Largest log file read (256 MiB); a larger one is refused before reading."""
SEPARATORS = (";", "\t", ",", "|")
AMBIGUOUS_TIME_STEP = 10.0
"""Whole-number time steps of this size or more without a unit are refused as ambiguous."""
EPOCH_THRESHOLD = 1e8
"""A first time stamp beyond this (s, about three years) is an absolute (epoch) time."""
_DATE_FORMATS = ("%d.%m.%Y %H:%M:%S.%f", "%d.%m.%Y %H:%M:%S", "%Y/%m/%d %H:%M:%S.%f",
                 "%Y/%m/%d %H:%M:%S", "%d/%m/%Y %H:%M:%S.%f", "%d/%m/%Y %H:%M:%S",
                 # historian exports: US dates with AM/PM, minute-resolution stamps
                 "%m/%d/%Y %I:%M:%S.%f %p", "%m/%d/%Y %I:%M:%S %p", "%m/%d/%Y %I:%M %p",
                 "%d.%m.%Y %H:%M", "%Y/%m/%d %H:%M", "%d/%m/%Y %H:%M")
Row = tuple[int, list[str]]
"""(line number in the file, cells) of one parsed line."""


def _lines(path: str) -> list[tuple[int, str]]:
    """(line number, text) of the non-comment, non-blank lines; bounded in size."""
    try:
        size = os.path.getsize(path)
        if size > MAX_LOG_BYTES:
            raise LogError(path, f"log too large: {size / 2**20:.0f} MiB (at most "
                                 f"{MAX_LOG_BYTES // 2**20} MiB; cut it to the experiment)")
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise LogError(path, f"cannot read ({exc.strerror or exc})") from None
    if b"\x00" in raw[:4096]:
        raise LogError(path, "not a text file (binary data): is it a CAN log with a .csv name?")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # older historians write Windows-1252 / Latin-1
    out = []
    for i, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if s and not s.startswith("#"):
            out.append((i, line))
            if len(out) > MAX_SAMPLES + 1:
                raise LogError(path, f"too many samples: more than {MAX_SAMPLES} (the "
                                     "documented maximum; cut the log to the experiment)", i)
    return out


def _detect_separator(header: str, first: str | None) -> str:
    best, best_n = ",", 0
    for sep in SEPARATORS:
        n = header.count(sep)
        if n >= 2 and (first is None or first.count(sep) >= n) and n > best_n:
            best, best_n = sep, n
    return best


def _detect_decimal(rows: list[list[str]], sep: str) -> str:
    if sep == ",":
        return "."
    for r in rows[:50]:
        for cell in r:
            s = cell.strip()
            if "," in s and "." not in s and s.replace(",", "", 1).lstrip("+-").isdigit():
                return ","
    return "."


def _number(s: str, decimal: str) -> float:
    s = s.strip().strip('"')
    if decimal == ",":
        s = s.replace(",", ".")
    try:
        return float(s)
    except ValueError:
        return _grouped_number(s, decimal)


_last_format: list[str] = []


def _timestamp(s: str) -> datetime | None:
    s = s.strip().strip('"')
    try:
        return datetime.fromisoformat(s)
    except ValueError:
        pass
    for fmt in _last_format + list(_DATE_FORMATS):
        try:
            ts = datetime.strptime(s.replace(",", "."), fmt)
        except ValueError:
            continue
        _last_format[:] = [fmt]  # the same export writes every stamp alike
        return ts
    return None


def _time_column(path: str, col: Column, cells: list[tuple[int, str]], decimal: str,
                 time_unit: str | None, hline: int) -> tuple[np.ndarray, dict[str, object]]:
    """The time axis in seconds and its meta ``import`` entries: timestamps or numbers,
    told apart by the first sample (an export writes every sample alike)."""
    first_line, first = cells[0]
    try:
        _number(first, decimal)
    except ValueError:
        if _timestamp(first) is None:
            raise LogError(path, f"time {first.strip()!r} in column {col.raw!r} is neither a "
                                 "number nor an ISO 8601 timestamp", first_line) from None
        return _stamp_axis(path, col, cells, hline)
    return _number_axis(path, col, cells, decimal, time_unit, hline)


def _stamp_axis(path: str, col: Column, cells: list[tuple[int, str]],
                hline: int) -> tuple[np.ndarray, dict[str, object]]:
    """Seconds from the first timestamp, whose value is kept (meta ``t_origin``) with the
    stamps' resolution (whole minutes or seconds), so a reader of the record can refuse
    samples taken faster than their stamps resolve (:mod:`identification.audit.record`)."""
    stamps = []
    for line, s in cells:
        ts = _timestamp(s)
        if ts is None:
            raise LogError(path, f"unreadable timestamp {s.strip()!r} in column {col.raw!r}",
                           line)
        stamps.append(ts)
    t0 = stamps[0]
    try:
        t = np.array([(ts - t0).total_seconds() for ts in stamps])
    except TypeError:
        raise LogError(path, "timestamps mix time zones and local times", hline) from None
    meta: dict[str, object] = {"t_origin": t0.isoformat(), "time_format": "timestamp",
                               "time_unit": "s"}
    meta.update(_stamp_resolution(stamps))
    return t, meta


def _number_axis(path: str, col: Column, cells: list[tuple[int, str]], decimal: str,
                 time_unit: str | None, hline: int) -> tuple[np.ndarray, dict[str, object]]:
    """Numeric time in seconds (unit from ``time_unit``, else the header, else seconds).
    Without a unit, whole-number steps of :data:`AMBIGUOUS_TIME_STEP` or more are refused
    (milliseconds look just like that); an epoch time is taken relative to its first
    sample, kept as meta ``t_origin``."""
    scale, unit = time_scale(col, time_unit, path, hline)
    vals = np.empty(len(cells))
    for k, (line, s) in enumerate(cells):
        try:
            v = _number(s, decimal)
        except ValueError:
            raise LogError(path, f"non-numeric value {s.strip()!r} in column t", line) from None
        if not math.isfinite(v):
            raise LogError(path, f"non-finite value {s.strip()!r} in column t", line)
        vals[k] = v
    t = vals * scale
    if vals.size > 1 and unit is None:
        h = float(np.median(np.diff(vals)))
        if h >= AMBIGUOUS_TIME_STEP and np.all(vals == np.round(vals)):
            raise LogError(path, f"time column {col.raw!r} has no unit and whole-number steps of"
                                 f" {h:g}: milliseconds? give --time-unit ms (or --time-unit s "
                                 "if they are seconds)", hline)
    meta: dict[str, object] = {"time_unit": unit or "s"}
    if t.size and t[0] > EPOCH_THRESHOLD:
        meta.update(t_origin=float(t[0]), time_format="epoch")
        t = (vals - vals[0]) * scale  # subtract first: 1.7e12 ms * 1e-3 loses the ms
    return t, meta


def read_csv(path: str, t: str | None = None, u: str | None = None, y: str | None = None,
             time_unit: str | None = None, sep: str | None = None, decimal: str | None = None,
             skip_rows: int | None = None, **options: object) -> Experiment:
    """Read a CSV log or trend export into an :class:`Experiment` (not yet validated).

    ``t``/``u``/``y`` map columns (name or 1-based number), ``time_unit`` overrides the
    header's; ``skip_rows`` skips that many lines before the header (else a preamble is
    detected, see :func:`_historian_layout`); reader options meant for other formats
    (``dbc``, ``allow_incomplete``) are ignored."""
    lines = _lines(path)
    if not lines:
        raise LogError(path, "empty file (no header)")
    try:
        lines, layout = _historian_layout(path, lines, sep, skip_rows)
    except csv.Error as exc:  # e.g. a field beyond the csv module's size limit
        raise LogError(path, f"cannot read ({exc})") from None
    hline = lines[0][0]
    sep, rows = _split_rows(path, lines, sep)
    header = rows[0][1]
    cols = parse_header(header)
    roles = _column_roles(path, cols, header, hline, sep, {"t": t, "u": u, "y": y})
    data = rows[1:]
    if not data:
        raise LogError(path, "no samples (header only)")
    if decimal is None:
        decimal = _detect_decimal([r for _, r in data], sep)
    _check_widths(path, data, len(header), sep)
    tt, meta = _time_column(path, roles["t"], [(ln, r[roles["t"].index]) for ln, r in data],
                            decimal, time_unit, hline)
    uu = _signal_column(path, "u", roles["u"], data, decimal)
    yy = _signal_column(path, "y", roles["y"], data, decimal)
    phase, extra = _other_columns(cols, {c.index for c in roles.values()}, data, decimal)
    meta.update(_import_meta(roles, sep, decimal, layout))
    return Experiment(tt, uu, yy, phase, {"import": meta}, path, extra)


def _split_rows(path: str, lines: list[tuple[int, str]],
                sep: str | None) -> tuple[str, list[Row]]:
    """The separator (``sep``, else detected from the header and the first sample line) and
    every line split into cells by the csv module, so quoted fields may hold the separator."""
    if sep is None:
        sep = _detect_separator(lines[0][1], lines[1][1] if len(lines) > 1 else None)
    try:
        rows = list(zip((n for n, _ in lines), csv.reader((s for _, s in lines), delimiter=sep),
                        strict=True))
    except csv.Error as exc:
        raise LogError(path, f"cannot read ({exc})") from None
    return sep, rows


def _column_roles(path: str, cols: list[Column], header: list[str], hline: int, sep: str,
                  mapping: dict[str, str | None]) -> dict[str, Column]:
    """The t, u and y columns (:func:`.columns.assign_roles`). A header of fewer than three
    cells is most likely split with the wrong separator, so its error names the separator
    taken and the ones tried, and points to ``--sep``."""
    try:
        return assign_roles(cols, path, hline, mapping)
    except LogError as exc:
        if len(header) >= 3:
            raise
        seps = " ".join(repr(s) for s in SEPARATORS)
        raise LogError(path, f"{exc.reason}; the separator was taken as {sep!r} (tried {seps};"
                             " give --sep)", hline) from None


def _check_widths(path: str, data: list[Row], width: int, sep: str) -> None:
    """Every sample row has as many fields as the header: a short or long row is a broken
    line (or a wrong separator, named when it is not the comma), refused with its line."""
    for line, r in data:
        if len(r) != width:
            raise LogError(path, f"expected {width} fields, got {len(r)}"
                                 f"{' (separator ' + repr(sep) + ')' if sep != ',' else ''}", line)


def _signal_column(path: str, role: str, col: Column, data: list[Row],
                   decimal: str) -> np.ndarray:
    """The samples of signal ``role`` (u or y); a non-numeric or non-finite cell is refused
    with its line, naming the column as the header writes it when that is not the role."""
    vals = np.empty(len(data))
    for k, (line, r) in enumerate(data):
        s = r[col.index]
        try:
            v = _number(s, decimal)
        except ValueError:
            raise LogError(path, f"non-numeric value {s.strip()!r} in column {role}"
                                 f"{'' if col.name == role else ' (' + repr(col.raw) + ')'}",
                           line) from None
        if not math.isfinite(v):
            raise LogError(path, f"non-finite value {s.strip()!r} in column {role}", line)
        vals[k] = v
    return vals


def _other_columns(cols: list[Column], used: set[int], data: list[Row],
                   decimal: str) -> tuple[np.ndarray | None, dict[str, np.ndarray]]:
    """The columns beside t, u, y: ``phase`` kept as strings, numeric ones as
    ``Experiment.extra`` (by name), any other (status, text) ignored, since exports carry
    columns the identification does not need and they must not stop the import."""
    phase = None
    extra: dict[str, np.ndarray] = {}
    for c in cols:
        if c.index in used:
            continue
        if c.name == "phase":
            phase = np.asarray([r[c.index].strip() for _, r in data])
            continue
        try:
            extra[c.name] = np.asarray([_number(r[c.index], decimal) for _, r in data])
        except ValueError:
            continue  # a status or text column: ignored
    return phase, extra


def _import_meta(roles: dict[str, Column], sep: str, decimal: str,
                 layout: dict[str, object]) -> dict[str, object]:
    """Meta ``import`` beside the time axis: the columns used (as written), the u and y
    units, a separator or decimal mark other than the default, and the historian layout
    removed, so a result can be traced back to how its log was read."""
    meta: dict[str, object] = {"columns": {role: roles[role].raw for role in REQUIRED}}
    units = {role: roles[role].unit for role in ("u", "y") if roles[role].unit}
    if units:
        meta["units"] = units
    if sep != "," or decimal != ".":
        meta["csv"] = {"separator": sep, "decimal": decimal}
    if layout:
        meta["layout"] = layout
    return meta


# --- historian export shapes -----------------------------------------------------------------
_GROUPED = {".": re.compile(r"^[+-]?\d{1,3}([,' \u202f\u00a0]\d{3})+(\.\d*)?$"),
            ",": re.compile(r"^[+-]?\d{1,3}([.' \u202f\u00a0]\d{3})+(\.\d*)?$")}
"""A number with thousands separators (1,234.5; 1'234.5; 1 234.5; with a decimal comma
1.234,5 arrives here as 1.234.5 and its last dot is the decimal mark)."""


def _grouped_number(s: str, decimal: str) -> float:
    """``s`` with its thousands separators removed; ValueError if it is not such a number."""
    if decimal == ",":  # "1.234,5" became "1.234.5": all dots but the last group the mark
        head, dot, tail = s.rpartition(".")
        if dot and _GROUPED[","].match(head + ("" if len(tail) != 3 else "")) and (
                len(tail) != 3 or head.count(".") >= 1):
            return float(head.replace(".", "").replace("'", "").replace(" ", "") + "." + tail)
    elif _GROUPED["."].match(s):
        return float(re.sub(r"[,' \u202f\u00a0]", "", s))
    raise ValueError(f"not a number: {s!r}")


def _stamp_resolution(stamps: list[datetime]) -> dict[str, object]:
    """meta ``time_resolution`` (s) when every stamp is on a whole minute (or second)."""
    if all(ts.second == 0 and ts.microsecond == 0 for ts in stamps):
        return {"time_resolution": 60.0}
    if all(ts.microsecond == 0 for ts in stamps):
        return {"time_resolution": 1.0}
    return {}


def _cells(line: str, sep: str) -> list[str]:
    return next(csv.reader([line], delimiter=sep), [])


def _is_value(cell: str) -> bool:
    c = cell.strip().strip('"')
    if not c:
        return False
    try:
        float(c.replace(",", "."))
        return True
    except ValueError:
        pass
    try:
        _grouped_number(c, ".")
        return True
    except ValueError:
        return _timestamp(c) is not None


def _data_like(cells: list[str]) -> bool:
    """A sample row: a time (number or stamp) first and mostly numbers."""
    if len(cells) < 2 or not _is_value(cells[0]):
        return False
    return sum(_is_value(c) for c in cells[1:]) >= max(1, (len(cells) - 1) // 2)


def _units_like(cells: list[str]) -> bool:
    """A units row under the header: short texts such as s, %, °C, degC, m3/h, bar."""
    texts = [c.strip().strip('"') for c in cells]
    return (any(texts) and not any(_is_value(c) for c in texts if c)
            and all(len(c) <= 12 for c in texts))


MAX_PREAMBLE = 50
"""Lines searched for the header of a historian export (its preamble: server, tags, ...)."""


def _historian_layout(path: str, lines: list[tuple[int, str]], sep: str | None,
                      skip_rows: int | None) -> tuple[list[tuple[int, str]], dict[str, object]]:
    """The lines from the header on, without a units row and trailer lines; and what was
    removed (meta ``layout``). ``skip_rows``: lines (of the file) before the header.

    Without ``skip_rows`` the header is the line above the first sample row (a units row
    in between is recognised) when that is not the first line: the lines above it are a
    preamble. Lines after the last sample whose first cell is not a time are a trailer
    (``End of data``, ``Rows: 86400``); a broken sample line stays an error."""
    layout: dict[str, object] = {}
    if skip_rows is not None:
        lines = _skip(path, lines, skip_rows, layout)
    else:
        lines = _preamble(lines, sep, layout)
    lines = _units_row(lines, sep, layout)
    return _trailer(lines, sep, layout), layout


def _skip(path: str, lines: list[tuple[int, str]], skip_rows: int,
          layout: dict[str, object]) -> list[tuple[int, str]]:
    if skip_rows < 0:
        raise LogError(path, f"--skip-rows must be >= 0, got {skip_rows}")
    kept = [(n, s) for n, s in lines if n > skip_rows]
    if not kept:
        raise LogError(path, f"--skip-rows {skip_rows}: nothing left (the file has "
                             f"{lines[-1][0]} lines)")
    if skip_rows:
        layout["skipped_rows"] = skip_rows
    return kept


def _first_data(head: list[tuple[int, str]], sep: str | None) -> int | None:
    """Index of the first sample row (followed by a row of the same width)."""
    for k in range(1, len(head)):
        sep_k = sep or _detect_separator(head[k - 1][1], head[k][1])
        cells = _cells(head[k][1], sep_k)
        nxt = _cells(head[k + 1][1], sep_k) if k + 1 < len(head) else cells
        if _data_like(cells) and len(nxt) == len(cells):
            return k
    return None


def _preamble(lines: list[tuple[int, str]], sep: str | None,
              layout: dict[str, object]) -> list[tuple[int, str]]:
    first = _first_data(lines[: MAX_PREAMBLE + 3], sep)
    if first is None or first <= 1:
        return lines
    sep_k = sep or _detect_separator(lines[first - 1][1], lines[first][1])
    width = len(_cells(lines[first][1], sep_k))
    header = first - 1
    if _units_like(_cells(lines[header][1], sep_k)) and header > 0 and len(
            _cells(lines[header - 1][1], sep_k)) == width:
        header -= 1
    if len(_cells(lines[header][1], sep_k)) != width or header == 0:
        return lines
    layout["preamble_lines"] = header
    layout["preamble"] = [s.strip() for _, s in lines[:header]][:10]
    return lines[header:]


def _units_row(lines: list[tuple[int, str]], sep: str | None,
               layout: dict[str, object]) -> list[tuple[int, str]]:
    """Without a units row directly under the header."""
    if len(lines) <= 2:
        return lines
    sep_k = sep or _detect_separator(lines[0][1], lines[2][1])
    row = _cells(lines[1][1], sep_k)
    if (len(row) == len(_cells(lines[0][1], sep_k)) and _units_like(row)
            and _data_like(_cells(lines[2][1], sep_k))):
        layout["units_row"] = [c.strip() for c in row]
        return [lines[0]] + lines[2:]
    return lines


def _trailer(lines: list[tuple[int, str]], sep: str | None,
             layout: dict[str, object]) -> list[tuple[int, str]]:
    """Without up to 20 trailing lines whose first cell is not a time."""
    trailer = 0
    sep_t = sep or _detect_separator(lines[0][1], lines[1][1] if len(lines) > 1 else None)
    while len(lines) > 2 and trailer < 20:
        cells = _cells(lines[-1][1], sep_t)
        if cells and _is_value(cells[0]):
            break
        trailer += 1
        lines = lines[:-1]
    if trailer:
        layout["trailer_lines"] = trailer
    return lines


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


__all__ = ["REQUIRED", "MAX_LOG_BYTES", "SEPARATORS", "AMBIGUOUS_TIME_STEP",
           "EPOCH_THRESHOLD", "read_csv", "write_csv"]
