"""CAN logs (python-can formats) -> Experiment, through the softplc DBC.

Reads every format python-can reads (``can.LogReader``: .blf, .asc, .csv, .log, .trc, .db,
.mf4 with asammdf), whether written by the runtime's ``ExperimentRecorder`` or recorded
from the bus by python-can's own ``can_logger``.  The experiment frames (``EXP_Y``,
``EXP_U``, ``EXP_YF`` samples keyed by a 16-bit scan counter, ``EXP_EVENT``, ``EXP_TEXT``)
give t = (k - k_start)·h, u, y, the phase per sample, ``extra["yf"]`` and the meta (h from
START, y0, noise_sigma, hysteresis, relay levels... from META events, switch_times from
SWITCH events, design from EXP_TEXT).  Other traffic (I/O frames, unknown ids) is ignored
and counted in ``meta["other_frames"]``.  If a log holds several experiments the last one
is returned.

Errors (``LogError`` naming the file and where): a frame python-can cannot parse, a BLF
object or compressed container cut short (byte offset), an experiment frame with a wrong
checksum or length (frame number and timestamp), no experiment frames, and an experiment
without its END event (the log was cut: pass ``allow_incomplete=True`` to read what is
there, e.g. the log a killed runtime left).  The END event's value marks an aborted
experiment and EXP_TEXT ``abort_reason`` says why: meta ``aborted`` and ``abort_reason``,
which the record check (``readers.record``) refuses.  ``.csv`` is shared with the plain t,u,y CSV
reader: this one claims a file whose header is python-can's
``timestamp,arbitration_id,extended,remote,error,dlc,data``. The formats are registered
by :mod:`identification.readers.can_formats`, which imports this module on first use.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path
from typing import Any, cast

import can
import cantools
import numpy as np

from ..can_protocol import TEXT_KEYS, default_dbc, frame_checksum
from ..errors import LogError
from ..experiment import Experiment
from .can_csv import CAN_CSV_HEADER, EXTENSIONS, sniff_can_csv

_EXP_NAMES = ("EXP_Y", "EXP_U", "EXP_YF", "EXP_EVENT", "EXP_TEXT")
_codecs: dict[str, _Decoder] = {}


class FrameError(ValueError):
    """An experiment frame that fails the DBC's length or checksum."""


class _Decoder:
    """The decoding half of plc_runtime.io.can.codec (identification does not import the
    runtime): cantools plus the checksum of ``identification.can_protocol``; the phase and
    event codes come from the DBC's value tables."""

    def __init__(self, path: str) -> None:
        try:
            db = cantools.database.load_file(path, strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
            raise LogError(path, f"cannot load DBC ({exc})") from None
        if not isinstance(db, cantools.database.can.Database):
            raise LogError(path, "not a CAN database (DBC/KCD/SYM)")
        self.db = db
        event = self.db.get_message_by_name("EXP_EVENT").get_signal_by_name("Event")
        ev: dict[Any, Any] = event.choices or {}
        self.meta_events = {int(k): str(v)[5:].lower() for k, v in ev.items()
                            if str(v).startswith("META_")}
        phase = self.db.get_message_by_name("EXP_Y").get_signal_by_name("Phase")
        ph: dict[Any, Any] = phase.choices or {}
        self.phases = {int(k): str(v) for k, v in ph.items()}

    def frame_id(self, name: str) -> int:
        return int(self.db.get_message_by_name(name).frame_id)

    def decode(self, frame: can.Message) -> tuple[str, dict[str, Any]]:
        msg = self.db.get_message_by_frame_id(frame.arbitration_id)
        data = bytes(frame.data)
        if len(data) != msg.length or frame.dlc != msg.length:
            raise FrameError(f"{msg.name}: DLC {frame.dlc} ({len(data)} data bytes), "
                             f"expected {msg.length}")
        sig = msg.get_signal_by_name("Checksum")
        pos = sig.start // 8
        if data[pos] != frame_checksum(frame.arbitration_id, data, pos):
            raise FrameError(f"{msg.name}: bad checksum 0x{data[pos]:02X}")
        return msg.name, cast("dict[str, Any]",
                              msg.decode(data, decode_choices=False, scaling=True))


def _get_codec(dbc: str | None) -> _Decoder:
    path = str(dbc or default_dbc())
    if path not in _codecs:
        _codecs[path] = _Decoder(path)
    return _codecs[path]


def check_blf(path: str) -> None:
    """Walk the BLF objects; raise LogError at the byte offset where the file breaks.

    python-can's BLFReader stops silently at a short container; this makes a cut or
    corrupted file an error.
    """
    data = Path(path).read_bytes()
    if len(data) < 144 or data[:4] != b"LOGG":
        raise LogError(path, "not a BLF file (no LOGG header)")
    pos = struct.unpack_from("<L", data, 4)[0]
    while pos < len(data):
        if len(data) - pos < 16:
            raise LogError(path, f"BLF truncated at byte {pos}: partial object header")
        sig, _, _, size, kind = struct.unpack_from("<4sHHLL", data, pos)
        if sig != b"LOBJ" or size < 16:
            raise LogError(path, f"BLF corrupted at byte {pos}: no object signature")
        if pos + size > len(data):
            raise LogError(path, f"BLF truncated at byte {pos}: object of {size} bytes, "
                                 f"{len(data) - pos} left in the file")
        if kind == 10:
            method, raw_size = struct.unpack_from("<H6xL4x", data, pos + 16)
            body = data[pos + 32:pos + size]
            try:
                if method == 2:
                    zobj = zlib.decompressobj()
                    out = zobj.decompress(body)
                    if not zobj.eof or len(out) != raw_size:
                        raise zlib.error("incomplete stream")
                elif method == 0 and len(body) != raw_size:
                    raise zlib.error("size mismatch")
            except zlib.error as exc:
                raise LogError(path, f"BLF container at byte {pos} corrupted ({exc})") from None
        pos += size + size % 4


def _messages(path: str) -> list[can.Message]:
    if path.lower().endswith(".blf"):
        check_blf(path)
    out: list[can.Message] = []
    try:
        for msg in can.LogReader(path):
            out.append(msg)
    except Exception as exc:  # python-can raises many types for malformed input
        last = f", last good t={out[-1].timestamp:.6f}" if out else ""
        line = len(out) + 2 if path.lower().endswith(".csv") else None   # header + frames
        raise LogError(path, f"unreadable at frame #{len(out)} (after {len(out)} good frames"
                             f"{last}): {type(exc).__name__}: {exc}", line) from None
    return out


class _Run:
    """One experiment being assembled."""

    def __init__(self, k0: int | None, h: float | None) -> None:
        self.k0, self.h = k0, h
        self.samples: dict[int, dict[str, Any]] = {}
        self.meta: dict[str, Any] = {}
        self.switches: list[int] = []
        self.text: dict[int, dict[int, bytes]] = {}
        self.end: int | None = None
        self.aborted = False
        self.stamps: dict[int, float] = {}


def read_can_log(path: str, dbc: str | None = None, allow_incomplete: bool = False,
                 u: str | None = None, y: str | None = None, **_: Any) -> Experiment:
    """Reconstruct the (last) experiment of a CAN log; raises LogError (see module doc).

    With ``u`` and ``y`` (``MESSAGE.SIGNAL``, e.g. ``u="PLC_AO1.CV", y="IO_AI1.PV"``) the
    experiment is taken from those I/O signals of any capture instead (see
    ``read_io_signals``)."""
    codec = _get_codec(dbc)
    if u is not None or y is not None:
        return read_io_signals(path, codec, u, y)
    exp_ids = {codec.frame_id(n) for n in _EXP_NAMES}
    runs: list[_Run] = []
    cur: _Run | None = None
    last_k: int | None = None
    other = 0
    for idx, msg in enumerate(_messages(path)):
        if msg.is_extended_id or msg.arbitration_id not in exp_ids or msg.is_error_frame:
            other += 1
            continue
        try:
            name, s = codec.decode(msg)
        except FrameError as exc:
            raise LogError(path, f"corrupted experiment frame #{idx} (t={msg.timestamp:.6f}): "
                                 f"{exc}") from None
        if name == "EXP_TEXT":
            if cur is not None:
                part = bytes(int(s[f"Char{i}"]) for i in range(5))
                cur.text.setdefault(int(s["Key"]), {})[int(s["Part"])] = part
            continue
        c = int(s["ScanCounter"])
        k = c if last_k is None else last_k + ((c - last_k + 32768) % 65536) - 32768
        last_k = k
        if name == "EXP_EVENT":
            cur = _event(codec, runs, cur, k, s)
            continue
        if cur is None:                          # samples without a START: implicit run
            cur = _Run(None, None)
            runs.append(cur)
        slot = cur.samples.setdefault(k, {})
        slot[{"EXP_Y": "y", "EXP_U": "u", "EXP_YF": "yf"}[name]] = float(s["Value"])
        slot["phase"] = codec.phases.get(int(s["Phase"]), str(s["Phase"]))
        cur.stamps.setdefault(k, float(msg.timestamp))
    runs = [r for r in runs if r.samples]
    if not runs:
        raise LogError(path, "no experiment samples (EXP_Y/EXP_U frames) in the log")
    run = runs[-1]
    if run.end is None and not allow_incomplete:
        last = max(run.samples)
        raise LogError(path, f"log ends inside the experiment: no END event (last sample "
                             f"scan {last}, t={run.stamps[last]:.6f}); truncated? "
                             "(--allow-incomplete reads what is there)")
    return _experiment(path, run, other)


def _signal_ref(codec: _Decoder, ref: str | None, what: str, path: str) -> tuple[int, str]:
    name, _, sig = (ref or "").partition(".")
    try:
        msg = codec.db.get_message_by_name(name)
        msg.get_signal_by_name(sig)
    except KeyError:
        raise LogError(path, f"--{what} {ref!r}: expected MESSAGE.SIGNAL of the DBC (e.g. "
                             f"{'PLC_AO1.CV' if what == 'u' else 'IO_AI1.PV'})") from None
    return int(msg.frame_id), sig


def read_io_signals(path: str, codec: _Decoder, u: str | None, y: str | None) -> Experiment:
    """t, u, y from two named I/O signals of any capture (e.g. ``can_logger`` on a CAN run).

    One sample per frame of the ``u`` message (the controller's command, sent every scan),
    with the newest ``y`` received before it (zero-order hold), from the first ``u`` frame
    after a ``y`` frame; t from the frame timestamps.  Frames are checked like experiment
    frames (length, checksum): a corrupted one is an error naming the frame.  The phase is
    unknown (``IO``); ``meta["h"]`` is the median sample interval.
    """
    (u_id, u_sig), (y_id, y_sig) = (_signal_ref(codec, u, "u", path),
                                    _signal_ref(codec, y, "y", path))
    ts: list[float] = []
    us: list[float] = []
    ys: list[float] = []
    last_y: float | None = None
    for idx, msg in enumerate(_messages(path)):
        if msg.is_extended_id or msg.is_error_frame or msg.arbitration_id not in (u_id, y_id):
            continue
        try:
            _, s = codec.decode(msg)
        except FrameError as exc:
            raise LogError(path, f"corrupted frame #{idx} (t={msg.timestamp:.6f}): {exc}") \
                from None
        if msg.arbitration_id == y_id:
            last_y = float(s[y_sig])
        if msg.arbitration_id == u_id and last_y is not None:
            ts.append(float(msg.timestamp))
            us.append(float(s[u_sig]))
            ys.append(last_y)
    if len(ts) < 2:
        raise LogError(path, f"fewer than 2 samples of {u} with {y} before them in the log")
    t = np.asarray(ts) - ts[0]
    h = float(np.median(np.diff(t)))
    meta = {"h": h, "source_signals": {"u": u, "y": y}, "complete": True}
    return Experiment(t, np.asarray(us), np.asarray(ys), np.array(["IO"] * len(ts)), meta,
                      path, {})


def _event(codec: _Decoder, runs: list[_Run], cur: _Run | None, k: int,
           s: dict[str, Any]) -> _Run | None:
    """Apply one EXP_EVENT at (unwrapped) scan ``k``; returns the current run."""
    event = int(s["Event"])
    if event == 0:                               # START
        cur = _Run(k, _f32(s["Value"]))
        runs.append(cur)
    elif cur is None:
        pass                                     # events of an experiment whose start is lost
    elif event == 2:
        cur.switches.append(k)
    elif event == 3:
        cur.end = k
        cur.aborted = float(s["Value"]) != 0.0
    elif event in codec.meta_events:
        cur.meta[codec.meta_events[event]] = _f32(s["Value"])
    return cur


def _f32(value: float) -> float:
    """The shortest decimal that the float32 signal stands for (0.1, not 0.100000001)."""
    return float(str(np.float32(value)))


def _experiment(path: str, run: _Run, other: int) -> Experiment:
    ks = sorted(k for k, v in run.samples.items() if "y" in v and "u" in v
                and (run.end is None or k <= run.end))
    if not ks:
        raise LogError(path, "no complete experiment sample (y and u) in the log")
    k0 = run.k0 if run.k0 is not None else ks[0]
    h = _grid_step(run, ks)
    kk = np.array(ks, dtype=float)
    t = (kk - k0) * h
    samples = [run.samples[k] for k in ks]
    meta: dict[str, Any] = {**run.meta, "h": h, **_texts(run)}
    meta["switch_times"] = [(k - k0) * h for k in sorted(run.switches)]
    if "direction" in meta:
        meta["direction"] = int(meta["direction"])
    meta.update({"complete": run.end is not None, "aborted": run.aborted,
                 "start_counter": int(k0), "other_frames": other,
                 "missing_samples": int(ks[-1] - ks[0] + 1 - len(ks)),
                 "incomplete_samples": len(run.samples) - len(ks)})
    yf = np.array([v.get("yf", math.nan) for v in samples])
    return Experiment(t, np.array([v["u"] for v in samples]), np.array([v["y"] for v in samples]),
                      np.array([v["phase"] for v in samples]), meta, path, {"yf": yf})


def _grid_step(run: _Run, ks: list[int]) -> float:
    """h from the START event, else estimated from the timestamps."""
    h = run.h
    if h and math.isfinite(h) and h > 0:
        return float(h)
    stamps = np.array([run.stamps[k] for k in ks])
    steps = np.diff(stamps) / np.maximum(np.diff(ks), 1)
    return float(np.median(steps)) if steps.size else 1.0


def _texts(run: _Run) -> dict[str, str]:
    """The EXP_TEXT strings (design name...), parts joined in order."""
    return {TEXT_KEYS.get(key, f"text{key}"):
            b"".join(parts[i] for i in sorted(parts)).rstrip(b"\0").decode("ascii", "replace")
            for key, parts in run.text.items()}


__all__ = ["CAN_CSV_HEADER", "EXTENSIONS", "FrameError", "sniff_can_csv", "check_blf",
           "read_can_log", "read_io_signals"]
