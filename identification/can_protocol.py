"""The softplc CAN protocol contract: one home for what the runtime and the worker share.

* the DBC (``softplc.dbc``) and the other shipped data (EDS files, example configurations),
  found with ``importlib.resources`` in the package ``softplc_configs`` (the top-level
  ``configs/`` folder of a checkout, installed as package data by a wheel);
* the frame checksum: CRC-8 SAE J1850 over the identifier and the other data bytes;
* the codes carried in the frames: experiment phases, events, meta events, text keys,
  parameter ids and controller modes, and the alive-counter modulo.

``identification`` never imports ``plc_runtime`` (the worker runs without the runtime's
I/O), so the runtime's codec (``plc_runtime.io.can.codec``) imports this module, not the
other way round.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

DATA_PACKAGE = "softplc_configs"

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
TEXT_KEYS = {1: "design", 2: "abort_reason"}

ALIVE_MODULO = 16


def data_dir() -> Path:
    """The directory of the shipped data (``configs/`` of a checkout or of the wheel)."""
    return Path(str(importlib.resources.files(DATA_PACKAGE)))


def data_file(name: str) -> Path:
    """A shipped data file by name (``softplc.dbc``, ``cia401_io.eds``, ``double_tank.yaml``)."""
    return data_dir() / name


def default_dbc() -> Path:
    """The shipped DBC."""
    return data_file("softplc.dbc")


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


def frame_checksum(frame_id: int, data: bytes | bytearray, pos: int) -> int:
    """CRC-8 over the identifier (2 bytes, little endian) and every data byte but ``pos``."""
    return crc8_j1850(bytes((frame_id & 0xFF, frame_id >> 8)) + bytes(data[:pos])
                      + bytes(data[pos + 1:]))


__all__ = ["DATA_PACKAGE", "PHASES", "PHASE_CODE", "PARAMS", "PARAM_ID", "MODES", "EVENTS",
           "META_EVENTS", "EVENT_CODE", "TEXT_KEYS", "ALIVE_MODULO", "data_dir",
           "data_file", "default_dbc", "crc8_j1850", "frame_checksum"]
