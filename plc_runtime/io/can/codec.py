"""DBC-based encoding and decoding of the softplc CAN frames (cantools), with protection.

Every frame of the shipped DBC (``configs/softplc.dbc``) carries an 8-bit ``Checksum``
signal (CRC-8 SAE J1850 over the identifier and the other data bytes); frames between nodes
also carry a 4-bit ``AliveCounter`` and the sender's ``NodeId``.  The contract itself (DBC
location, CRC, codes) has its one home in ``identification.can_protocol``, shared with the
worker.  ``FrameCodec.encode`` fills the checksum, ``FrameCodec.decode`` checks identifier,
length and checksum and raises ``FrameError`` with a ``kind`` (``unknown_id``, ``bad_dlc``,
``bad_checksum``, ``decode_error``) that receivers count per kind.  ``AliveTracker`` is the
freshness rule: it rejects a repeated counter and a stale or replayed one (behind the last).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools

from identification.can_protocol import (
    ALIVE_MODULO,
    EVENT_CODE,
    EVENTS,
    META_EVENTS,
    MODES,
    PARAM_ID,
    PARAMS,
    PHASE_CODE,
    PHASES,
    TEXT_KEYS,
    crc8_j1850,
    default_dbc,
    frame_checksum,
)
from plc_runtime.core.errors import PlcRuntimeError

DEFAULT_DBC = default_dbc()

__all__ = ["ALIVE_MODULO", "DEFAULT_DBC", "EVENTS", "EVENT_CODE", "META_EVENTS", "MODES",
           "PARAMS", "PARAM_ID", "PHASES", "PHASE_CODE", "TEXT_KEYS", "crc8_j1850",
           "frame_checksum"]


class FrameError(PlcRuntimeError, ValueError):
    """A received frame that must not be applied; ``kind`` is the diagnostics counter name."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


@dataclass(frozen=True)
class Decoded:
    """A valid decoded frame."""

    name: str
    frame_id: int
    signals: dict[str, Any]
    timestamp: float


class FrameCodec:
    """Encode/decode softplc frames through a DBC, filling and checking the checksum."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        self.path = Path(dbc_path) if dbc_path is not None else DEFAULT_DBC
        try:
            db = cantools.database.load_file(str(self.path), strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
            raise ValueError(f"{self.path}: cannot load DBC: {exc}") from exc
        if not isinstance(db, cantools.database.can.Database):
            raise ValueError(f"{self.path}: not a CAN database (DBC/KCD/SYM)")
        self.db = db
        self._by_id: dict[int, Any] = {}
        self._checksum_byte: dict[int, int | None] = {}
        for msg in self.db.messages:
            if msg.is_extended_frame:
                raise ValueError(f"{self.path}: {msg.name}: softplc frames use 11-bit identifiers")
            self._by_id[msg.frame_id] = msg
            self._checksum_byte[msg.frame_id] = _checksum_byte(msg, self.path)

    def message(self, name: str) -> Any:
        """The cantools message called ``name`` (KeyError naming it if absent)."""
        try:
            return self.db.get_message_by_name(name)
        except KeyError:
            raise KeyError(f"{self.path}: no message {name!r}") from None

    def frame_id(self, name: str) -> int:
        return int(self.message(name).frame_id)

    def encode(self, name: str, signals: dict[str, Any], timestamp: float = 0.0,
               allow_non_finite: bool = False) -> can.Message:
        """A ready-to-send 11-bit can.Message; the checksum is computed here.

        Raises ValueError for a non-finite float (unless ``allow_non_finite``: experiment
        samples keep a NaN reading so the log shows it) or a value outside a signal's range.
        """
        msg = self.message(name)
        values = dict(signals)
        for sig in msg.signals:
            if sig.name == "Checksum":
                values["Checksum"] = 0
            elif sig.name not in values:
                values[sig.name] = 0
            if (sig.is_float and not allow_non_finite
                    and not math.isfinite(float(values[sig.name]))):
                raise ValueError(f"{name}.{sig.name}: non-finite value {values[sig.name]!r}")
        try:
            data = bytearray(msg.encode(values, scaling=True, padding=False, strict=True))
        except (cantools.database.EncodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{name}: cannot encode {signals!r}: {exc}") from exc
        pos = self._checksum_byte[msg.frame_id]
        if pos is not None:
            data[pos] = frame_checksum(msg.frame_id, data, pos)
        return can.Message(arbitration_id=msg.frame_id, is_extended_id=False, data=data,
                           timestamp=timestamp)

    def decode(self, frame: can.Message) -> Decoded:
        """Decode and validate one frame; raises FrameError (with its kind) if invalid."""
        if frame.is_error_frame or frame.is_remote_frame:
            raise FrameError("error_frame", f"id 0x{frame.arbitration_id:X}: error/remote frame")
        msg = self._by_id.get(frame.arbitration_id) if not frame.is_extended_id else None
        if msg is None:
            kind = "extended" if frame.is_extended_id else "11-bit"
            raise FrameError("unknown_id", f"{kind} id 0x{frame.arbitration_id:X}")
        data = bytes(frame.data)
        if len(data) != msg.length or frame.dlc != msg.length:
            raise FrameError("bad_dlc", f"{msg.name}: DLC {frame.dlc} (data {len(data)} bytes), "
                                        f"expected {msg.length}")
        pos = self._checksum_byte[msg.frame_id]
        if pos is not None and data[pos] != frame_checksum(msg.frame_id, data, pos):
            raise FrameError("bad_checksum", f"{msg.name}: checksum 0x{data[pos]:02X}, expected "
                                             f"0x{frame_checksum(msg.frame_id, data, pos):02X}")
        try:
            signals = msg.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:  # cantools raises several types for malformed data
            raise FrameError("decode_error", f"{msg.name}: {exc}") from exc
        return Decoded(msg.name, msg.frame_id, signals, float(frame.timestamp))


def _checksum_byte(msg: Any, path: Path) -> int | None:
    for sig in msg.signals:
        if sig.name == "Checksum":
            if sig.length != 8 or sig.start % 8 or sig.byte_order != "little_endian":
                raise ValueError(f"{path}: {msg.name}.Checksum must be one whole byte")
            return sig.start // 8
    return None


class AliveTracker:
    """Per-sender freshness rule on the 4-bit alive counter.

    With ``d = (alive - last) mod 16``: ``d == 0`` is a repeat (``repeated_alive``), ``d`` in
    1..7 is fresh (``d > 1``: frames were lost, counted in ``gaps``), ``d`` in 8..15 lies
    behind the last accepted counter: a stale or replayed frame (``stale_alive``).  Neither
    is applied.  A sender that restarts its counter is re-synchronised after ``RESYNC``
    consecutive rejected frames that count up by one (a consistent new sequence).
    """

    WINDOW = ALIVE_MODULO // 2 - 1
    RESYNC = 3

    def __init__(self) -> None:
        self._last: dict[Any, int] = {}
        self._rejected: dict[Any, tuple[int, int]] = {}   # key -> (last rejected, run length)
        self.gaps = 0

    def check(self, key: Any, alive: int) -> str | None:
        """None if the frame is fresh (and remember it), else the rejection kind."""
        last = self._last.get(key)
        delta = None if last is None else (alive - last) % ALIVE_MODULO
        if delta is not None and not 1 <= delta <= self.WINDOW:
            if self._resynchronised(key, alive):
                delta = None
            else:
                return "repeated_alive" if delta == 0 else "stale_alive"
        if delta is not None and delta > 1:
            self.gaps += 1
        self._last[key] = alive
        self._rejected.pop(key, None)
        return None

    def accept(self, key: Any, alive: int) -> bool:
        """True if the frame is fresh (``check`` is None)."""
        return self.check(key, alive) is None

    def _resynchronised(self, key: Any, alive: int) -> bool:
        prev = self._rejected.get(key)
        run = prev[1] + 1 if prev and (alive - prev[0]) % ALIVE_MODULO == 1 else 1
        self._rejected[key] = (alive, run)
        return run >= self.RESYNC


class AliveCounter:
    """Sender side: 0, 1, ..., 15, 0, ..."""

    def __init__(self) -> None:
        self.value = ALIVE_MODULO - 1

    def next(self) -> int:
        self.value = (self.value + 1) % ALIVE_MODULO
        return self.value
