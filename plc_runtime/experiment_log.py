"""Experiment frames on CAN and their recording with python-can's own log writers.

``ExperimentRecorder`` keeps the scan cheap: ``sample``/``event``/... only put a tuple on a
``queue.SimpleQueue`` (about a microsecond).  Its worker thread encodes the frames through the
DBC (``EXP_Y``, ``EXP_U``, ``EXP_YF`` per sample, ``EXP_EVENT``, ``EXP_TEXT``,
``TUNE_RESULT``), sends them on the bus if one is given, and writes them with
``can.Logger(path)`` (the writer is chosen by the file extension: .blf by default, .asc,
.csv, .log, .trc, .db, ...).  It flushes every ``flush_interval`` seconds (0.5 by default):
for BLF this closes the current compressed container (``BLFWriter._flush``) and flushes the
file, so a runtime killed with SIGKILL leaves a log that python-can reads up to the last
flush; at most ``flush_interval`` seconds of frames (those still queued or buffered) are lost.
The recorder is also a ``can.Listener`` (``on_message_received``) so it can record the bus
traffic it is attached to.  ``ExperimentTap`` turns the autotuner's per-scan phase into
START/PHASE/END events and samples.

Usable standalone, e.g. by the scan-jitter benchmark::

    rec = ExperimentRecorder("out.blf"); rec.start()
    ... every scan: rec.sample(cycle, y, u, yf, phase) ...
    rec.stop()
"""

from __future__ import annotations

import math
import queue
import threading
import time
from pathlib import Path
from typing import Any

import can

from plc_runtime.can_bus import ManagedBus
from plc_runtime.can_codec import (
    EVENT_CODE,
    META_EVENTS,
    PARAM_ID,
    PHASE_CODE,
    TEXT_KEYS,
    AliveCounter,
    FrameCodec,
)

ACTIVE_PHASES = ("NOISE", "RELAY", "CHIRP")
DIRECTION_CODE = {"direct": 1.0, "reverse": -1.0, "+": 1.0, "-": -1.0}
_STOP = object()


class ExperimentRecorder:
    """Publish experiment frames and record them (and optionally bus traffic) off the scan."""

    def __init__(self, path: str | Path | None = "experiment.blf", *,
                 bus: ManagedBus | can.BusABC | None = None, codec: FrameCodec | None = None,
                 flush_interval: float = 0.5, clock: Any = time.time,
                 node_id: int = 0, **writer_kwargs: Any) -> None:
        self.path = Path(path) if path is not None else None
        self.bus = bus
        self.codec = codec or FrameCodec()
        self.flush_interval = float(flush_interval)
        self.clock = clock
        self.node_id = node_id
        self._writer_kwargs = writer_kwargs
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self._alive = AliveCounter()
        self.stats = {"enqueued": 0, "written": 0, "sent": 0, "send_failed": 0,
                      "encode_errors": 0, "write_errors": 0, "flushes": 0}
        self.last_error = ""

    # --- lifecycle ----------------------------------------------------------------
    def start(self) -> ExperimentRecorder:
        """Open the log file (its parent directory is created) and start the worker."""
        if self._thread is not None:
            return self
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = can.Logger(str(self.path), **self._writer_kwargs)
        self._thread = threading.Thread(target=self._run, name="experiment-log", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Drain the queue, write the file's trailer (BLF header, ASC footer) and close it."""
        if self._thread is None:
            return
        self._queue.put(_STOP)
        self._thread.join(timeout)
        self._thread = None

    def __enter__(self) -> ExperimentRecorder:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # --- the scan side: enqueue only ----------------------------------------------------
    def sample(self, counter: int, y: float, u: float, yf: float = math.nan,
               phase: str | int = "RELAY") -> None:
        """One experiment sample of scan ``counter`` (three frames)."""
        self._queue.put(("S", self.clock(), counter, y, u, yf, phase))
        self.stats["enqueued"] += 1

    def event(self, name: str, counter: int, value: float = 0.0) -> None:
        """An EXP_EVENT: START (value h), PHASE (phase code), SWITCH, END, META_* (see DBC)."""
        self._queue.put(("E", self.clock(), name, counter, value))
        self.stats["enqueued"] += 1

    def start_experiment(self, counter: int, h: float, design: str | None = None) -> None:
        self.event("START", counter, h)
        if design:
            self.text("design", design, counter)

    def phase(self, counter: int, phase: str) -> None:
        self.event("PHASE", counter, PHASE_CODE[phase])

    def switch(self, counter: int, u_after: float) -> None:
        self.event("SWITCH", counter, u_after)

    def end_experiment(self, counter: int, meta: dict[str, Any] | None = None,
                       aborted: bool = False, start_counter: int | None = None) -> None:
        """Publish the meta values (and switch times, if ``start_counter`` is given), then END."""
        meta = meta or {}
        for name in META_EVENTS.values():
            value = meta.get(name)
            if name == "direction" and isinstance(value, str):
                value = DIRECTION_CODE.get(value.lower())
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                self.event(name, counter, float(value))
        h = meta.get("h")
        if start_counter is not None and h:
            for t_sw in meta.get("switch_times", []) or []:
                self.event("SWITCH", start_counter + round(float(t_sw) / float(h)), math.nan)
        if meta.get("design"):
            self.text("design", str(meta["design"]), counter)
        self.event("END", counter, 1.0 if aborted else 0.0)

    def text(self, key: str, value: str, counter: int = 0) -> None:
        self._queue.put(("T", self.clock(), key, value))
        self.stats["enqueued"] += 1

    def tuning_result(self, params: dict[str, float]) -> None:
        """TUNE_RESULT frames for K, Ti, Td, b (those present)."""
        self._queue.put(("R", self.clock(), dict(params)))
        self.stats["enqueued"] += 1

    def on_message_received(self, msg: can.Message) -> None:
        """can.Listener interface: record a received frame as it is."""
        self._queue.put(("M", msg))

    def diagnostics(self) -> dict[str, Any]:
        return {**self.stats, "queued": self._queue.qsize(), "last_error": self.last_error,
                "path": str(self.path) if self.path else None}

    # --- the worker ---------------------------------------------------------------------
    def _frames(self, item: tuple[Any, ...]) -> list[can.Message]:
        kind, stamp = item[0], item[1]
        enc = self.codec.encode
        if kind == "S":
            _, _, counter, y, u, yf, phase = item
            code = PHASE_CODE[phase] if isinstance(phase, str) else int(phase)
            base = {"ScanCounter": int(counter) & 0xFFFF, "Phase": code}
            return [enc(name, {**base, "Value": float(v)}, stamp, allow_non_finite=True)
                    for name, v in (("EXP_Y", y), ("EXP_U", u), ("EXP_YF", yf))]
        if kind == "E":
            _, _, name, counter, value = item
            return [enc("EXP_EVENT", {"Event": EVENT_CODE[name], "ScanCounter":
                                      int(counter) & 0xFFFF, "Value": float(value)}, stamp,
                        allow_non_finite=True)]
        if kind == "T":
            _, _, key, value = item
            code = {v: k for k, v in TEXT_KEYS.items()}[key]
            raw = value.encode("ascii", "replace")
            parts = [raw[i:i + 5] for i in range(0, max(len(raw), 1), 5)]
            return [enc("EXP_TEXT", {"Key": code, "Part": n,
                                     **{f"Char{i}": (p[i] if i < len(p) else 0)
                                        for i in range(5)}}, stamp)
                    for n, p in enumerate(parts)]
        if kind == "R":
            _, _, params = item
            return [enc("TUNE_RESULT", {"ParamId": PARAM_ID[k], "Value": float(v),
                                        "NodeId": self.node_id,
                                        "AliveCounter": self._alive.next()}, stamp)
                    for k, v in params.items() if k in PARAM_ID and k != "MODE"]
        raise ValueError(f"unknown item {kind!r}")

    def _handle(self, item: tuple[Any, ...]) -> None:
        if item[0] == "M":
            self._write(item[1])
            return
        try:
            frames = self._frames(item)
        except (ValueError, KeyError, TypeError) as exc:
            self.stats["encode_errors"] += 1
            self.last_error = f"encode {item!r}: {exc}"
            return
        for frame in frames:
            if self.bus is not None:
                ok = self.bus.send(frame) if isinstance(self.bus, ManagedBus) else _send(
                    self.bus, frame)
                self.stats["sent" if ok else "send_failed"] += 1
            self._write(frame)

    def _write(self, frame: can.Message) -> None:
        if self._writer is None:
            return
        try:
            self._writer.on_message_received(frame)
            self.stats["written"] += 1
        except Exception as exc:  # noqa: BLE001 - a full disk must not stop the worker
            self.stats["write_errors"] += 1
            self.last_error = f"write: {exc!r}"

    def _flush(self) -> None:
        writer = self._writer
        if writer is None:
            return
        try:
            container_flush = getattr(writer, "_flush", None)   # BLF: close the container
            if callable(container_flush):
                container_flush()
            file = getattr(writer, "file", None)
            if file is not None and not file.closed:
                file.flush()
            self.stats["flushes"] += 1
        except Exception as exc:  # noqa: BLE001
            self.stats["write_errors"] += 1
            self.last_error = f"flush: {exc!r}"

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_interval
        dirty = False
        while True:
            timeout = max(0.0, next_flush - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None:
                self._handle(item)
                dirty = True
            if time.monotonic() >= next_flush:
                if dirty:
                    self._flush()
                    dirty = False
                next_flush = time.monotonic() + self.flush_interval
        while True:   # drain what was queued before stop()
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is not _STOP:
                self._handle(item)
        if self._writer is not None:
            try:
                self._writer.stop()
            except Exception as exc:  # noqa: BLE001
                self.last_error = f"close: {exc!r}"
            self._writer = None


def _send(bus: can.BusABC, frame: can.Message) -> bool:
    try:
        bus.send(frame)
        return True
    except Exception:  # noqa: BLE001
        return False


class ExperimentTap:
    """Per-scan adapter: phase string -> START / PHASE / END events and samples.

    Call ``update`` every scan with the autotuner's phase and the y, u, yf of the scan;
    call ``finish(cycle, meta)`` when the sequencer is done (meta from ``experiment()``).
    """

    def __init__(self, recorder: ExperimentRecorder, h: float, design: str | None = None):
        self.recorder = recorder
        self.h = float(h)
        self.design = design
        self.active = False
        self.start_counter: int | None = None
        self._phase = "IDLE"

    def update(self, cycle: int, phase: str, y: float, u: float, yf: float = math.nan) -> None:
        rec = self.recorder
        if not self.active and phase in ACTIVE_PHASES:
            self.active = True
            self.start_counter = cycle
            rec.start_experiment(cycle, self.h, self.design)
        if not self.active:
            return
        if phase != self._phase:
            rec.phase(cycle, phase)
            self._phase = phase
        rec.sample(cycle, y, u, yf, phase)

    def finish(self, cycle: int, meta: dict[str, Any] | None = None,
               aborted: bool = False) -> None:
        if not self.active:
            return
        self.recorder.end_experiment(cycle, meta, aborted, start_counter=self.start_counter)
        self.active = False
        self._phase = "IDLE"
