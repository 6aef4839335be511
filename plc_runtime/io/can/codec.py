"""DBC-based encoding and decoding of the softplc CAN frames (cantools), with protection.

Every frame of ``configs/softplc.dbc`` carries an 8-bit ``Checksum`` signal (CRC-8 SAE J1850
over the identifier and the other data bytes); frames between nodes also carry a 4-bit
``AliveCounter`` and the sender's ``NodeId``.  ``FrameCodec.encode`` fills the checksum,
``FrameCodec.decode`` checks identifier, length and checksum and raises ``FrameError`` with a
``kind`` (``unknown_id``, ``bad_dlc``, ``bad_checksum``, ``decode_error``) that receivers count
per kind.  ``AliveTracker`` rejects a repeated alive counter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools

DEFAULT_DBC = Path(__file__).resolve().parents[3] / "configs" / "softplc.dbc"

PHASES = ("IDLE", "NOISE", "RELAY", "CHIRP", "DONE", "ABORT")
PHASE_CODE = {name: code for code, name in enumerate(PHASES)}

PARAMS = {1: "K", 2: "Ti", 3: "Td", 4: "b", 5: "MODE"}
PARAM_ID = {name: pid for pid, name in PARAMS.items()}
MODES = ("MANUAL", "AUTO", "TRACKING", "TUNING")

EVENTS = {0: "START", 1: "PHASE", 2: "SWITCH", 3: "END"}
#: Event code -> experiment meta key (the sequencer's ``experiment()["meta"]`` names).
META_EVENTS = {10: "y0", 11: "u0", 12: "noise_sigma", 13: "drift", 14: "hysteresis",
               15: "relay_high", 16: "relay_low", 17: "t_period", 18: "direction"}
EVENT_CODE = {**{v: k for k, v in EVENTS.items()}, **{v: k for k, v in META_EVENTS.items()}}
TEXT_KEYS = {1: "design"}

ALIVE_MODULO = 16


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc8_table()


def crc8_j1850(data: bytes | bytearray) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, final xor 0xFF (check value of b"123456789": 0x4B)."""
    crc = 0xFF
    for byte in data:
        crc = _CRC_TABLE[crc ^ byte]
    return crc ^ 0xFF


class FrameError(ValueError):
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
            self.db = cantools.database.load_file(str(self.path), strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
            raise ValueError(f"{self.path}: cannot load DBC: {exc}") from exc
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


def frame_checksum(frame_id: int, data: bytes | bytearray, pos: int) -> int:
    """CRC-8 over the identifier (2 bytes, little endian) and every data byte but ``pos``."""
    return crc8_j1850(bytes((frame_id & 0xFF, frame_id >> 8)) + bytes(data[:pos])
                      + bytes(data[pos + 1:]))


def _checksum_byte(msg: Any, path: Path) -> int | None:
    for sig in msg.signals:
        if sig.name == "Checksum":
            if sig.length != 8 or sig.start % 8 or sig.byte_order != "little_endian":
                raise ValueError(f"{path}: {msg.name}.Checksum must be one whole byte")
            return sig.start // 8
    return None


class AliveTracker:
    """Per-sender alive-counter check: a repeat is rejected, a jump counted as lost frames."""

    def __init__(self) -> None:
        self._last: dict[Any, int] = {}
        self.gaps = 0

    def accept(self, key: Any, alive: int) -> bool:
        last = self._last.get(key)
        if last is not None and alive == last:
            return False
        if last is not None and alive != (last + 1) % ALIVE_MODULO:
            self.gaps += 1
        self._last[key] = alive
        return True


class AliveCounter:
    """Sender side: 0, 1, ..., 15, 0, ..."""

    def __init__(self) -> None:
        self.value = ALIVE_MODULO - 1

    def next(self) -> int:
        self.value = (self.value + 1) % ALIVE_MODULO
        return self.value
