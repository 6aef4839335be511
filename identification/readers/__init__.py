"""Log readers: one small module per format, dispatched by file extension.

``register_reader(".csv", fn)`` adds a format; ``fn(path, **options) -> Experiment`` raises
:class:`~identification.errors.LogError` for bad input.  Several readers may share an
extension (python-can also writes ``.csv``): give ``sniff(path) -> bool`` and the first
registered-later reader whose sniff accepts the file wins; a reader without ``sniff`` is the
fallback for its extension.  Optional format modules (``can_formats``) register themselves
when importable.

After reading, :func:`read_log` merges the sidecar ``<log>.meta.json`` or
``<stem>.meta.json`` (the sequencer's meta: h, y0, noise_sigma, switch_times, ...) into
``Experiment.meta`` (values already in the log take precedence) and validates the result:
:func:`~identification.experiment.validate`, then the gap rule
(:func:`~identification.experiment.check_gaps`: a gap of more than
``MAX_GAP_STEPS`` sampling intervals is refused with its position, or with
``longest_segment=True`` the longest clean segment is used and reported in meta ``segment``),
then the record check (:mod:`.record`: an aborted or incomplete experiment, held samples)
refuses a flagged record with :class:`~.record.FlaggedRecord` unless its flags are accepted.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..errors import LogError, check_log_path
from ..experiment import Experiment, check_gaps, validate

Reader = Callable[..., Experiment]
Sniffer = Callable[[str], bool]

_READERS: dict[str, list[tuple[Reader, Sniffer | None]]] = {}
_OPTIONAL_MODULES = ("can_formats",)
_loaded_optional = False


def register_reader(ext: str, fn: Reader, sniff: Sniffer | None = None) -> None:
    """Register ``fn`` for files ending in ``ext`` (e.g. ``".csv"``, case-insensitive)."""
    ext = ext.lower() if ext.startswith(".") else "." + ext.lower()
    _READERS.setdefault(ext, []).append((fn, sniff))


def registered_extensions() -> list[str]:
    _load_optional()
    return sorted(_READERS)


def _load_optional() -> None:
    global _loaded_optional
    if _loaded_optional:
        return
    _loaded_optional = True
    for name in _OPTIONAL_MODULES:
        try:
            importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:  # the module (or its optional dependency) absent
            if exc.name not in (f"{__name__}.{name}",) and not str(exc.name).startswith("can"):
                raise


def _pick(path: str) -> Reader:
    ext = Path(path).suffix.lower()
    entries = _READERS.get(ext)
    if not entries:
        known = ", ".join(sorted(_READERS)) or "none"
        raise LogError(path, f"unknown log format {ext or '(no extension)'!r} (known: {known})")
    fallback = None
    for fn, sniff in reversed(entries):
        if sniff is None:
            fallback = fallback or fn
            continue
        try:
            if sniff(path):
                return fn
        except OSError:
            continue
    if fallback is None:
        raise LogError(path, f"no {ext} reader recognises this file")
    return fallback


def sidecar_paths(path: str) -> list[Path]:
    """Candidate meta files: ``<log>.meta.json`` then ``<stem>.meta.json``."""
    p = Path(path)
    return [p.with_name(p.name + ".meta.json"), p.with_name(p.stem + ".meta.json")]


def read_sidecar(path: str) -> dict[str, Any]:
    for cand in sidecar_paths(path):
        if cand.is_file():
            try:
                data = json.loads(cand.read_text())
            except (OSError, ValueError) as exc:
                raise LogError(str(cand), f"unreadable meta sidecar ({exc})") from None
            if not isinstance(data, dict):
                raise LogError(str(cand), "meta sidecar must hold a JSON object")
            data = data.get("meta", data) if isinstance(data.get("meta"), dict) else data
            return data
    return {}


def read_log(path: str | os.PathLike[str], longest_segment: bool = False,
             accept: Iterable[str] = (), **options: Any) -> Experiment:
    """Read and validate a log; raises :class:`LogError` naming the file and the problem.

    ``options`` go to the format's reader (CSV: ``t``, ``u``, ``y``, ``time_unit``, ``sep``,
    ``decimal``; CAN: ``dbc``, ``allow_incomplete``); ``longest_segment`` see the module doc.
    ``accept``: record-flag codes identified anyway (``"*"``: all; see :mod:`.record`);
    ``allow_incomplete=True`` accepts ``record_incomplete`` (a log cut short is read up
    to where it ends), and accepting that flag lets the CAN reader read such a log.
    """
    from .record import apply_record_check

    _load_optional()
    path = os.fspath(path)
    check_log_path(path)
    accepted = set(accept)
    if options.get("allow_incomplete"):
        accepted.add("record_incomplete")
    if accepted & {"record_incomplete", "*"}:
        options["allow_incomplete"] = True
    exp = _pick(path)(path, **options)
    exp.source = exp.source or path
    side = read_sidecar(path)
    exp.meta = {**side, **exp.meta}
    exp = check_gaps(validate(exp), longest_segment=longest_segment)
    return apply_record_check(exp, frozenset(accepted))


from . import csv_log  # noqa: E402,F401  (registers ".csv")

__all__ = ["register_reader", "registered_extensions", "sidecar_paths", "read_sidecar",
           "read_log"]
