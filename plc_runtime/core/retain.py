"""RETAIN: the values that survive a restart, stored atomically in one file.

What is retained is what the blocks declare: every variable declared ``retain=True``
(``function_blocks.base``; ``FunctionBlock.snapshot(retain_only=True)``) of every function
block a program holds.  A program names its blocks with ``retained_blocks()`` (a mapping
name -> block, see :func:`program_blocks`); without it, its attributes that are blocks
are (``self.pid`` -> ``pid``).  A block a program does not offer at a store keeps its last
stored record (the autotune session withholds its PID while the classic baseline's
parameters are only on trial).

**The file** (JSON, ``runtime.retain``)::

    {"format": "softplc-retain", "version": 1, "written": "2026-...Z", "sequence": 12,
     "programs": {"control/autotune_session": {"pid": {"K": 2.1, "Ti": 31.0, ...}}},
     "sha256": "<hex>"}

``sha256`` is over the canonical JSON (sorted keys, no spaces) of everything else; a
non-finite REAL is JSON ``Infinity``/``NaN``.  A store is written to a temporary file in
the same directory, flushed, fsynced, renamed over the file, and the directory fsynced:
a reader (a restart after a power loss or SIGKILL) sees the previous store or the new
one, never a mix; the checksum catches a file damaged any other way.

**When** (:class:`Retainer`): after a scan, at most every ``interval`` seconds of wall
time (``runtime.retain_interval``, 1 s by default: the rate limit), the scan thread takes
a snapshot of the retained values (plain copies, microseconds) and, if any value changed,
hands it to a writer thread that serialises, writes, fsyncs and renames; a store still
being written is replaced by the newest snapshot, never queued.  At stop the final
values are stored before the run ends.  So a SIGKILL loses at most the changes of the
last interval, and never the previous store.

**Warm restart** (:meth:`Retainer.load` when the configuration is built, then
:meth:`Retainer.apply` before the first scan): every record is checked against the
configuration's blocks first (the program, the block, each variable declared RETAIN
with a value of its type); any mismatch or damage is a :class:`RetainError` with the
reason and nothing is applied.  Then the retained values replace the initial ones (the
configuration's values are initial values; retained ones win).  A block with no record
starts cold.
"""

from __future__ import annotations

import copy
import datetime
import hashlib
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from function_blocks.base import FunctionBlock
from identification.fileio import atomic_write_text
from plc_runtime.core.errors import PlcRuntimeError

log = logging.getLogger(__name__)

FORMAT = "softplc-retain"
VERSION = 1
DEFAULT_INTERVAL = 1.0
"""Seconds of wall time between two stores at most (the rate limit)."""

Records = dict[str, dict[str, dict[str, Any]]]
"""program key -> block name -> the block's retained values (nested blocks: dicts)."""


class RetainError(PlcRuntimeError, ValueError):
    """A retain store that cannot be applied: damaged, foreign, or not this configuration's."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


# --- the file --------------------------------------------------------------------------
def _canonical(body: dict[str, Any]) -> bytes:
    return json.dumps(body, sort_keys=True, separators=(",", ":"),
                      allow_nan=True).encode("utf-8")


def checksum(body: dict[str, Any]) -> str:
    return hashlib.sha256(_canonical(body)).hexdigest()


def write_store(path: str | os.PathLike[str], records: Records, sequence: int) -> None:
    """Write ``records`` to ``path`` atomically (temp file, fsync, rename, fsync dir)."""
    target = Path(path)
    body = {"format": FORMAT, "version": VERSION, "sequence": int(sequence),
            "written": datetime.datetime.now(datetime.UTC)
            .isoformat(timespec="milliseconds").replace("+00:00", "Z"),
            "programs": records}
    data = dict(body, sha256=checksum(body))
    text = json.dumps(data, indent=1, sort_keys=True, allow_nan=True) + "\n"
    atomic_write_text(target, text)  # temp file, flush, fsync, rename
    dir_fd = os.open(target.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read_store(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The store's content, checked (JSON, format, version, checksum, shape); raises
    :class:`RetainError` with the reason."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise RetainError(path, f"cannot read the retain store ({exc.strerror or exc})") \
            from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise RetainError(path, f"damaged retain store: not JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise RetainError(path, f"not a retain store (no \"format\": \"{FORMAT}\")")
    if data.get("version") != VERSION:
        raise RetainError(path, f"retain store version {data.get('version')!r} (this runtime "
                                f"reads version {VERSION})")
    stored = data.pop("sha256", None)
    if not isinstance(stored, str) or stored != checksum(data):
        raise RetainError(path, "damaged retain store: checksum mismatch (the file was "
                                "changed or cut after it was written)")
    programs = data.get("programs")
    if not isinstance(programs, dict) or not all(
            isinstance(blocks, dict) and all(isinstance(v, dict) for v in blocks.values())
            for blocks in programs.values()):
        raise RetainError(path, "damaged retain store: \"programs\" must map program -> "
                                "block -> values")
    return data


# --- what a configuration retains -----------------------------------------------------------
def program_blocks(program: Any) -> dict[str, FunctionBlock]:
    """The blocks whose RETAIN variables a program keeps: its ``retained_blocks()``, or
    its attributes that are function blocks."""
    hook = getattr(program, "retained_blocks", None)
    if callable(hook):
        return dict(hook())
    return {name: value for name, value in vars(program).items()
            if isinstance(value, FunctionBlock) and not name.startswith("_")}


def program_keys(tasks: list[Any]) -> list[tuple[str, Any]]:
    """(``task/program``, program) for every program; a repeated name gets ``#2``, ..."""
    out: list[tuple[str, Any]] = []
    seen: dict[str, int] = {}
    for task in tasks:
        for program in task.programs:
            key = f"{task.name}/{getattr(program, 'name', type(program).__name__)}"
            seen[key] = seen.get(key, 0) + 1
            out.append((key if seen[key] == 1 else f"{key}#{seen[key]}", program))
    return out


def _type_ok(decl_type: Any, value: Any) -> bool:
    if decl_type is bool:
        return isinstance(value, bool)
    if decl_type is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if decl_type is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if decl_type in (list, tuple):
        return isinstance(value, list)
    if isinstance(decl_type, type) and not issubclass(decl_type, FunctionBlock):
        return isinstance(value, decl_type)
    return True


def check_values(fb: FunctionBlock, values: Mapping[str, Any], where: str) -> list[str]:
    """Why ``values`` cannot be restored into ``fb`` (empty: they can)."""
    problems = []
    decls = fb.declarations()
    for name, value in values.items():
        decl = decls.get(name)
        current = getattr(fb, name, None)
        if decl is None:
            problems.append(f"{where}: {type(fb).__name__} has no variable {name!r}")
        elif isinstance(current, FunctionBlock):
            if not isinstance(value, dict):
                problems.append(f"{where}.{name}: a nested block needs a mapping")
            else:
                problems += check_values(current, value, f"{where}.{name}")
        elif not decl.retain:
            problems.append(f"{where}.{name}: not declared RETAIN in {type(fb).__name__}")
        elif not _type_ok(decl.type, value):
            problems.append(f"{where}.{name}: stored {type(value).__name__} {value!r}, "
                            f"declared {getattr(decl.type, '__name__', decl.type)}")
    return problems


def _restorable(value: Any, decl_type: Any) -> Any:
    if decl_type is float and isinstance(value, int):
        return float(value)
    if decl_type is tuple and isinstance(value, list):
        return tuple(value)
    return value


def _restore(fb: FunctionBlock, values: Mapping[str, Any]) -> int:
    """Put checked values into ``fb``; returns how many variables were set."""
    n = 0
    decls = fb.declarations()
    for name, value in values.items():
        current = getattr(fb, name)
        if isinstance(current, FunctionBlock):
            n += _restore(current, value)
        else:
            setattr(fb, name, _restorable(copy.deepcopy(value), decls[name].type))
            n += 1
    return n


def _count(values: Mapping[str, Any]) -> int:
    return sum(_count(v) if isinstance(v, dict) else 1 for v in values.values())


# --- the runtime side -------------------------------------------------------------------------
class Retainer:
    """The retain store of one run: load/check at build, apply before the first scan,
    rate-limited stores after scans (in a writer thread), the final store at stop."""

    def __init__(self, path: str | os.PathLike[str], tasks: list[Any], *,
                 interval: float = DEFAULT_INTERVAL,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.tasks = tasks
        self.interval = float(interval)
        self.clock = clock
        self.loaded: dict[str, Any] | None = None
        self.warm = False
        self.records: Records = {}
        self.sequence = 0
        self.stats = {"stores": 0, "snapshots": 0, "unchanged": 0, "store_errors": 0,
                      "superseded": 0}
        self.last_error = ""
        self.last_store_s: float | None = None
        self._next = 0.0
        self._last_values: Records | None = None
        self._pending: tuple[Records, int] | None = None
        self._cond = threading.Condition()
        self._writing = False
        self._thread: threading.Thread | None = None
        self._closing = False
        self.on_stored: Callable[[int, Records], None] | None = None
        """Called by the writer after a store is on disk (sequence, records)."""

    # --- start ---------------------------------------------------------------------------
    def layout(self) -> dict[str, dict[str, FunctionBlock]]:
        return {key: program_blocks(p) for key, p in program_keys(self.tasks)}

    def load(self, cold: bool = False) -> None:
        """Read and check the store against this configuration (nothing is applied yet);
        an absent file or ``cold`` is a cold start.  Raises :class:`RetainError`."""
        if cold or not self.path.exists():
            return
        data = read_store(self.path)
        layout = self.layout()
        problems = []
        for key, blocks in data["programs"].items():
            if key not in layout:
                problems.append(f"program {key!r} is not in this configuration")
                continue
            for name, values in blocks.items():
                fb = layout[key].get(name)
                if fb is None:
                    problems.append(f"{key}: no retained block {name!r}")
                else:
                    problems += check_values(fb, values, f"{key}.{name}")
        if problems:
            shown = "; ".join(problems[:3]) + (f"; and {len(problems) - 3} more"
                                                if len(problems) > 3 else "")
            raise RetainError(self.path, f"the retain store does not match this "
                                         f"configuration: {shown} (--cold starts from the "
                                         "configuration's initial values)")
        self.loaded = data
        self.sequence = int(data.get("sequence") or 0)
        self.records = copy.deepcopy(data["programs"])

    def apply(self) -> str:
        """Restore the loaded values (already checked) into the blocks; the one line that
        says what the run starts from."""
        if self.loaded is None:
            return (f"cold start: retain store {self.path} "
                    f"{'ignored (--cold)' if self.path.exists() else 'not found'}; "
                    "RETAIN variables from the configuration")
        layout = self.layout()
        n = 0
        names = []
        for key, blocks in self.loaded["programs"].items():
            for name, values in blocks.items():
                n += _restore(layout[key][name], values)
                names.append(f"{key}.{name}")
        self.warm = True
        self._last_values = self._snapshot()
        return (f"warm restart from {self.path} (written {self.loaded.get('written')}, "
                f"store {self.sequence}): {n} RETAIN value(s) of {', '.join(names) or 'no block'}"
                " restored over the configuration's initial values")

    def start(self) -> None:
        if self._thread is None:
            self._closing = False
            self._thread = threading.Thread(target=self._writer, name="retain-store",
                                            daemon=True)
            self._thread.start()

    # --- every scan ------------------------------------------------------------------------
    def _snapshot(self) -> Records:
        out: Records = {}
        for key, blocks in self.layout().items():
            if blocks:
                out[key] = {name: fb.snapshot(retain_only=True) for name, fb in blocks.items()}
        return out

    def after_scan(self) -> None:
        """Between scans: at most every ``interval`` s, snapshot; if changed, hand the
        store to the writer thread.  Never raises (a failure is counted and logged)."""
        now = self.clock()
        if now < self._next:
            return
        self._next = now + self.interval
        try:
            self._offer(self._snapshot())
        except Exception as exc:  # noqa: BLE001 - a bad value must never stop the scan
            self.stats["store_errors"] += 1
            self.last_error = f"snapshot: {type(exc).__name__}: {exc}"
            log.warning("retain: %s", self.last_error)

    def _offer(self, values: Records) -> None:
        self.stats["snapshots"] += 1
        if values == self._last_values:
            self.stats["unchanged"] += 1
            return
        self._last_values = values
        for key, blocks in values.items():
            self.records.setdefault(key, {}).update(blocks)
        self.sequence += 1
        with self._cond:
            if self._pending is not None:
                self.stats["superseded"] += 1
            # the snapshots are fresh copies never changed again: copy the two dict levels
            self._pending = ({key: dict(blocks) for key, blocks in self.records.items()},
                             self.sequence)
            self._cond.notify()

    def _writer(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closing:
                    self._cond.wait()
                if self._pending is None:
                    return
                records, seq = self._pending
                self._pending = None
                self._writing = True
            self._store(records, seq)
            with self._cond:
                self._writing = False
                self._cond.notify_all()

    def _store(self, records: Records, seq: int) -> None:
        t0 = time.perf_counter()
        try:
            write_store(self.path, records, seq)
        except Exception as exc:  # noqa: BLE001 - a full disk: counted, the run goes on
            self.stats["store_errors"] += 1
            self.last_error = f"store: {type(exc).__name__}: {exc}"
            log.warning("retain: cannot store %s: %s", self.path, self.last_error)
            return
        self.last_store_s = time.perf_counter() - t0
        self.stats["stores"] += 1
        if self.on_stored is not None:
            self.on_stored(seq, records)

    # --- stop --------------------------------------------------------------------------
    def close(self) -> None:
        """The final store (if anything changed) and the writer stopped; waits for it."""
        try:
            self._offer(self._snapshot())
        except Exception as exc:  # noqa: BLE001
            self.stats["store_errors"] += 1
            self.last_error = f"final snapshot: {type(exc).__name__}: {exc}"
            log.warning("retain: %s", self.last_error)
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        elif self._pending is not None:   # never started: store in this thread
            records, seq = self._pending
            self._pending = None
            self._store(records, seq)

    def diagnostics(self) -> dict[str, Any]:
        return {**self.stats, "path": str(self.path), "warm": self.warm,
                "sequence": self.sequence, "last_error": self.last_error,
                "last_store_ms": None if self.last_store_s is None
                else round(self.last_store_s * 1e3, 3)}


def format_store(data: dict[str, Any]) -> str:
    """The store as an engineer reads it: header, then one line per retained value."""
    lines = [f"retain store: format {data.get('format')} version {data.get('version')}, "
             f"store {data.get('sequence')}, written {data.get('written')}, checksum ok"]
    for key, blocks in sorted(data["programs"].items()):
        for name, values in sorted(blocks.items()):
            lines.append(f"{key}.{name}: {_count(values)} value(s)")
            lines += _value_lines(values, "  ")
    return "\n".join(lines)


def _value_lines(values: Mapping[str, Any], indent: str) -> list[str]:
    out = []
    for name, value in values.items():
        if isinstance(value, dict):
            out.append(f"{indent}{name}:")
            out += _value_lines(value, indent + "  ")
        elif isinstance(value, float) and math.isfinite(value):
            out.append(f"{indent}{name} = {value:.10g}")
        else:
            out.append(f"{indent}{name} = {value!r}")
    return out


__all__ = ["FORMAT", "VERSION", "DEFAULT_INTERVAL", "RetainError", "checksum", "write_store",
           "read_store", "program_blocks", "program_keys", "check_values", "Retainer",
           "format_store"]
