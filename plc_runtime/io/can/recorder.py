"""Experiment frames on CAN and their recording with python-can's own log writers.

``ExperimentRecorder`` keeps the scan cheap: ``sample``/``event``/... only put a tuple on a
``queue.SimpleQueue`` (about a microsecond).  Its worker thread encodes the frames through the
DBC (``EXP_Y``, ``EXP_U``, ``EXP_YF`` per sample, ``EXP_EVENT``, ``EXP_TEXT``,
``TUNE_RESULT``; an aborted experiment's END is marked and preceded by its
``abort_reason`` text), sends them on the bus if one is given, and writes them with
``can.Logger(path)`` (the writer is chosen by the file extension: .blf by default, .asc,
.csv, .log, .trc, .db, ...).  It flushes every ``flush_interval`` seconds (0.5 by default):
for BLF this closes the current compressed container (``BLFWriter._flush``) and flushes the
file, so a runtime killed with SIGKILL leaves a log that python-can reads up to the last
flush; at most ``flush_interval`` seconds of frames (those still queued or buffered) are lost.
The recorder is also a ``can.Listener`` (``on_message_received``) so it can record the bus
traffic it is attached to.  ``ExperimentTap`` turns the autotuner's per-scan phase into
START/PHASE/END events and samples.

``ProcessRecorder`` (what ``make_recorder`` returns by default) has the same API but does the
encoding and writing in a child process: a busy second thread in the scan's process costs
the scan GIL waits (one measurement: p99 start latency of a 1 ms loop 175 us without logging,
552 us with the thread recorder, 76 us with the process recorder; but see docs/CAN.md: on this
shared machine the run-to-run noise is as large).  Its child also
closes the log properly when the runtime is killed.

Usable standalone, e.g. by the scan-jitter benchmark::

    rec = make_recorder("out.blf").start()       # or ExperimentRecorder(...) for a thread
    ... every scan: rec.sample(cycle, y, u, yf, phase) ...
    rec.stop()
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import queue
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can

from plc_runtime.config.schema import Key, Section, check_mapping, declare, fail, key_path
from plc_runtime.io.can.bus import ManagedBus, bus_kwargs, registered_bus
from plc_runtime.io.can.codec import (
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
MAX_TEXT = 5 * 255
"""Longest EXP_TEXT string (characters): 255 parts of five."""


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
        self._put(("S", self.clock(), counter, y, u, yf, phase))

    def event(self, name: str, counter: int, value: float = 0.0) -> None:
        """An EXP_EVENT: START (value h), PHASE (phase code), SWITCH, END, META_* (see DBC)."""
        self._put(("E", self.clock(), name, counter, value))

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
        """Publish the meta values (and switch times, if ``start_counter`` is given), then END.

        The END event's value marks an aborted experiment (1) and an EXP_TEXT
        ``abort_reason`` before it says why (meta ``abort_reason``): the log itself records
        whether the experiment completed, so a replay refuses an aborted one."""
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
        if aborted:   # the log says why, so a replay can refuse it with the reason
            self.text("abort_reason", str(meta.get("abort_reason") or "unknown")[:MAX_TEXT],
                      counter)
        self.event("END", counter, 1.0 if aborted else 0.0)

    def text(self, key: str, value: str, counter: int = 0) -> None:
        self._put(("T", self.clock(), key, value))

    def tuning_result(self, params: dict[str, float]) -> None:
        """TUNE_RESULT frames for K, Ti, Td, b (those present)."""
        self._put(("R", self.clock(), dict(params)))

    def on_message_received(self, msg: can.Message) -> None:
        """can.Listener interface: record a received frame as it is."""
        self._put(("M", msg))

    def _put(self, item: tuple[Any, ...]) -> None:
        self._queue.put(item)
        self.stats["enqueued"] += 1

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
        if isinstance(self.bus, _OwnedBus):
            self.bus.stop()


_LEN = struct.Struct("<I")
_PIPE_BUF = getattr(select, "PIPE_BUF", 512)   # POSIX: at least 512
_CHILD_BATCH_S = 0.01
_ROOT = Path(__file__).resolve().parents[3]  # the directory holding plc_runtime/


class ProcessRecorder(ExperimentRecorder):
    """The same scan-side API, with the encoding, bus sending and writing in a child process.

    A second Python thread in the scan's process delays the scan by up to the GIL switch
    interval whenever it is busy (see reference.md §7); here the scan only writes one
    pickled record (< 4 KiB, atomic) to a non-blocking pipe.  If the pipe is full (the child
    is more than ~1 MiB behind) the record is dropped and counted (``dropped``): the scan is
    never blocked.  If the runtime dies (even SIGKILL) the child sees end-of-file, drains,
    and closes the log properly; the child ignores SIGINT so Ctrl-C does not cut the log.
    ``bus_config`` (a ``bus:`` mapping) makes the child publish the frames on its own
    connection (for remote/socketcan; a ``virtual`` bus is per process).
    """

    def __init__(self, path: str | Path | None = "experiment.blf", *,
                 bus_config: dict[str, Any] | None = None, flush_interval: float = 0.5,
                 clock: Any = time.time, node_id: int = 0, dbc: str | None = None,
                 **writer_kwargs: Any) -> None:
        super().__init__(path, flush_interval=flush_interval, clock=clock, node_id=node_id,
                         codec=FrameCodec(dbc), **writer_kwargs)
        self._child_cfg = {"path": str(path) if path is not None else None,
                           "bus": bus_config, "flush_interval": flush_interval,
                           "node_id": node_id, "dbc": dbc, "writer": writer_kwargs}
        self._fd: int | None = None
        self._proc: subprocess.Popen | None = None
        self.stats["dropped"] = 0

    def start(self, timeout: float = 10.0) -> ProcessRecorder:
        """Start the child and wait until it has opened the log (so a kill right after
        ``start`` already leaves a file)."""
        if self._proc is not None:
            return self
        rfd, wfd = os.pipe()
        ready_r, ready_w = os.pipe()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(_ROOT), env.get("PYTHONPATH", "")])
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "plc_runtime.io.can.recorder", "--fd", str(rfd),
             "--ready-fd", str(ready_w), "--config", json.dumps(self._child_cfg)],
            pass_fds=(rfd, ready_w), env=env)
        os.close(rfd)
        os.close(ready_w)
        try:
            if not select.select([ready_r], [], [], timeout)[0] or not os.read(ready_r, 1):
                proc, self._proc = self._proc, None     # a later start() tries again
                os.close(wfd)
                proc.kill()
                proc.wait(timeout)
                raise RuntimeError(f"experiment recorder process did not start "
                                   f"(exit {proc.returncode})")
        finally:
            os.close(ready_r)
        try:
            import fcntl
            fcntl.fcntl(wfd, 1031, 1 << 20)          # F_SETPIPE_SZ: 1 MiB of slack
        except (ImportError, OSError):
            pass
        os.set_blocking(wfd, False)
        self._fd = wfd
        return self

    def _put(self, item: tuple[Any, ...]) -> None:
        fd = self._fd
        if fd is None:
            self.stats["dropped"] += 1
            return
        data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        if _LEN.size + len(data) > _PIPE_BUF:   # only writes up to PIPE_BUF are atomic; a
            self.stats["dropped"] += 1          # partial one would cut the record stream
            return
        try:
            os.write(fd, _LEN.pack(len(data)) + data)
            self.stats["enqueued"] += 1
        except (BlockingIOError, BrokenPipeError):
            self.stats["dropped"] += 1

    def stop(self, timeout: float = 10.0) -> None:
        """Close the pipe; the child drains, closes the log and exits."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._proc is not None:
            try:
                self._proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout)
            self.stats["child_exit"] = self._proc.returncode
            self._proc = None

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def diagnostics(self) -> dict[str, Any]:
        return {**self.stats, "path": self._child_cfg["path"], "pid": self.pid}


def _child_main(argv: list[str] | None = None) -> int:
    """The recorder process: pipe records -> ExperimentRecorder (thread mode) -> log file."""
    parser = argparse.ArgumentParser(prog="python -m plc_runtime.io.can.recorder")
    parser.add_argument("--fd", type=int, required=True)
    parser.add_argument("--ready-fd", type=int)
    parser.add_argument("--config", required=True)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cfg = json.loads(args.config)
    bus = None
    if cfg.get("bus"):
        bus = ManagedBus(cfg["bus"], name="experiment-log")
        bus.start(wait_connected=2.0)
    rec = ExperimentRecorder(cfg["path"], bus=bus, codec=FrameCodec(cfg.get("dbc")),
                             flush_interval=cfg["flush_interval"], node_id=cfg["node_id"],
                             **cfg.get("writer", {})).start()
    if args.ready_fd is not None:
        os.write(args.ready_fd, b"1")
        os.close(args.ready_fd)
    buf = b""
    with os.fdopen(args.fd, "rb", buffering=0) as pipe:
        while True:
            chunk = pipe.read(1 << 16)
            if not chunk:
                break
            buf += chunk
            while len(buf) >= 4:
                (n,) = _LEN.unpack_from(buf)
                if len(buf) < 4 + n:
                    break
                rec._put(pickle.loads(buf[4:4 + n]))
                buf = buf[4 + n:]
            # Read in batches: while this process sleeps nobody waits on the pipe, so the
            # scan's write does not wake (and get preempted by) this process every record.
            time.sleep(_CHILD_BATCH_S)
    rec.stop()
    if bus is not None:
        bus.stop()
    return 0


def make_recorder(path: str | Path | None = "experiment.blf", *, process: bool = True,
                  **kwargs: Any) -> ExperimentRecorder:
    """The recorder the runtime should use: in a child process by default (see above)."""
    if process:
        return ProcessRecorder(path, **kwargs)
    return ExperimentRecorder(path, **kwargs)


LOG = declare("log (autotune_session, mapping form)", Section("log", (
    Key("file", "string", "experiment.blf", "the CAN log of the experiment (BLF, in "
        "runtime.out); null: none", allow_none=True),
    Key("bus", "any", False, "false: the file only; true: also publish the experiment frames "
        "on the bus of the run's CAN driver; a mapping (see bus): on that bus"),
), doc="A program's `log:` as a mapping; `log: NAME` is `{file: NAME}`, `log: null` no "
       "CAN log."))
LOG_KEYS = set(LOG.names)


def parse_log_option(value: Any, where: str) -> tuple[str | None, bool | dict[str, Any]]:
    """A program's ``log:``: a file name (or null: no CAN log) or a mapping checked
    against :data:`LOG`.  ``bus: true`` publishes the experiment frames on the bus of the
    run's ``can_io`` driver as well as to the file, a mapping on that bus.  Returns
    (file, bus); raises ConfigError."""
    if value is None or isinstance(value, str):
        return value, False
    p = LOG.check(value, where)
    name, bus = p["file"], p["bus"]
    if not isinstance(bus, bool):
        bus = dict(check_mapping(bus, key_path(where, "bus")))
        bus_kwargs(bus)
    if bus is not False and name is None:
        raise fail(key_path(where, "file"), "bus publishing needs the file too (null: no log)")
    return name, bus


def session_recorder(path: str | Path, *, bus: bool | dict[str, Any] = False,
                     clock: Any = time.time) -> ExperimentRecorder:
    """The recorder of an autotune session: ``bus`` True = the run's CAN bus
    (``plc_runtime.io.can.bus.registered_bus``), a mapping = that bus, False = file only.
    A ``virtual`` bus exists only in this process: the recorder then runs as a thread
    with its own connection to it; otherwise in a child process (see ProcessRecorder)."""
    config = registered_bus() if bus is True else (bus or None)
    if bus is True and config is None:
        raise ValueError("log: {bus: true} needs an open can_io driver in the run")
    if config is not None and bus_kwargs(config)["interface"] == "virtual":
        return ExperimentRecorder(path, bus=_OwnedBus(config), clock=clock)
    return make_recorder(path, bus_config=config, clock=clock)


class _OwnedBus(ManagedBus):
    """A ManagedBus started on first send and stopped with the recorder's worker."""

    def send(self, msg: can.Message) -> bool:
        if self._thread is None:
            self.start(wait_connected=1.0)
        return super().send(msg)


def latency_probe(recorder: ExperimentRecorder | None, scans: int = 2000,
                  period: float = 0.001) -> dict[str, float]:
    """Scan start latency of a fixed-rate loop that logs one sample per scan (for benchmarks).

    The loop sleeps to 150 us before each deadline and spins the rest (as a real-time scan
    would); returns latency and enqueue-cost percentiles in microseconds.  Compare
    ``latency_probe(None)`` with ``latency_probe(make_recorder(path).start())``.
    """
    period_ns = int(period * 1e9)
    lat: list[float] = []
    cost: list[float] = []
    t0 = time.monotonic_ns() + period_ns
    for k in range(scans):
        target = t0 + k * period_ns
        while True:
            now = time.monotonic_ns()
            if now >= target:
                break
            if target - now > 200_000:
                time.sleep((target - now - 150_000) / 1e9)
        lat.append((time.monotonic_ns() - target) / 1e3)
        if recorder is not None:
            a = time.perf_counter_ns()
            recorder.sample(k, math.sin(0.01 * k), 1.0, 0.0, "RELAY")
            cost.append((time.perf_counter_ns() - a) / 1e3)

    def pct(values: list[float], q: float) -> float:
        ordered = sorted(values)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else math.nan

    return {"latency_p50_us": pct(lat, 0.5), "latency_p99_us": pct(lat, 0.99),
            "latency_max_us": max(lat), "enqueue_p50_us": pct(cost, 0.5),
            "enqueue_p99_us": pct(cost, 0.99)}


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
        """``phase`` is the autotuner's phase after this scan.  The sample is labelled as the
        sequencer labels it: the scan that ends the noise phase, and the scan that ends the
        experiment (DONE/ABORT), record their sample in the phase they leave; the scan that
        enters the chirp records it as CHIRP."""
        rec = self.recorder
        if not self.active and phase in ACTIVE_PHASES:
            self.active = True
            self.start_counter = cycle
            rec.start_experiment(cycle, self.h, self.design)
        if not self.active:
            return
        previous = self._phase
        if phase not in ACTIVE_PHASES or (previous == "NOISE" and phase == "RELAY"):
            sample_phase = previous
        else:
            sample_phase = phase
        if phase != previous:
            rec.phase(cycle, phase)
            self._phase = phase
        rec.sample(cycle, y, u, yf, sample_phase)

    def finish(self, cycle: int, meta: dict[str, Any] | None = None,
               aborted: bool = False) -> None:
        if not self.active:
            return
        self.recorder.end_experiment(cycle, meta, aborted, start_counter=self.start_counter)
        self.active = False
        self._phase = "IDLE"


if __name__ == "__main__":
    sys.exit(_child_main())


__all__ = ["ACTIVE_PHASES", "DIRECTION_CODE", "ExperimentRecorder", "ProcessRecorder",
           "make_recorder", "LOG", "LOG_KEYS", "parse_log_option", "session_recorder",
           "latency_probe", "ExperimentTap"]
