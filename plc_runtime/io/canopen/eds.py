"""A CANopen module's object dictionary file (EDS or DCF): found and checked in one place.

The ``canopen_io`` driver's factory (``settings.parse_node``) and the simulated module
(``slave.CanopenSlave``) both check their file here, when the configuration is built, so
``softplc check``, ``softplc run`` and ``softplc io-node`` refuse a bad file alike, with
one line naming the key and exit 2, before anything starts.  The rules:

- a path is relative to the file that names it (``base``); an absent one is the shipped
  CiA 401 EDS; a named one must exist where it is named (no fallback to a shipped file
  of the same name);
- the file must be readable by the canopen library (``canopen.import_od``);
- it must hold what commissioning writes or reads: identity 0x1000 / 0x1018, heartbeat
  0x1016:1 / 0x1017, error behaviour 0x1029:1, TPDO1 and RPDO1 (communication 0x1800 /
  0x1400, mapping 0x1A00 / 0x1600); for input channels 0x6401, for output channels 0x6411,
  the error mode 0x6443 and the error value 0x6444, each with the channel's sub-index;
- each configured channel's sub-index of 0x6401 / 0x6411 is INTEGER16 and PDO-mappable.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from identification.can_protocol import data_file
from plc_runtime.config.schema import fail

DEFAULT_EDS = "cia401_io.eds"
AI, AO = 0x6401, 0x6411
INTEGER16 = 0x0003
#: objects every module's dictionary must have (commissioning writes or reads them)
REQUIRED_OBJECTS = {0x1000: "device type", 0x1016: "consumer heartbeat time",
                    0x1017: "producer heartbeat time", 0x1018: "identity",
                    0x1029: "error behaviour", 0x1400: "RPDO1 communication",
                    0x1600: "RPDO1 mapping", 0x1800: "TPDO1 communication",
                    0x1A00: "TPDO1 mapping"}
CHANNEL_OBJECTS = {"inputs": {AI: "read analogue input 16-bit"},
                   "outputs": {AO: "write analogue output 16-bit",
                               0x6443: "analogue output error mode",
                               0x6444: "analogue output error value"}}


def resolve_eds(name: str | None, base: Path | None, where: str) -> Path:
    """The file a node names: the shipped EDS when ``name`` is None, else ``name``
    relative to ``base`` (the naming file's directory), which must exist."""
    if name is None:
        return data_file(DEFAULT_EDS)
    path = Path(name)
    candidate = (base / path) if base and not path.is_absolute() else path
    if candidate.is_file():
        return candidate
    hint = (f"; omit the key for the shipped {DEFAULT_EDS}" if path.name == DEFAULT_EDS
            else "")
    raise fail(where, f"EDS file {name!r} not found (looked for {candidate}){hint}")


def load_od(path: Path, node_id: int, where: str) -> Any:
    """The object dictionary of an EDS/DCF file (``canopen.import_od``), or a ConfigError."""
    import canopen

    try:
        return canopen.import_od(str(path), node_id)
    except Exception as exc:  # noqa: BLE001 - any parse failure of the file is its error
        raise fail(where, f"{path.name}: not a readable EDS/DCF file "
                          f"({type(exc).__name__}: {str(exc)[:120]})") from None


def check_od(od: Any, path: Path, inputs: list[int], outputs: list[int], where: str) -> None:
    """The dictionary holds what the module's channels and commissioning use (see the
    module docstring); else a ConfigError at ``where`` naming what is missing."""
    missing = [f"0x{i:04X} ({name})" for i, name in REQUIRED_OBJECTS.items() if i not in od]
    if 0x1016 in od and 1 not in od[0x1016]:
        missing.append("0x1016:1 (consumer heartbeat time 1)")
    if 0x1029 in od and 1 not in od[0x1029]:
        missing.append("0x1029:1 (communication error behaviour)")
    for kind, chans in (("inputs", inputs), ("outputs", outputs)):
        for index, name in CHANNEL_OBJECTS[kind].items() if chans else ():
            if index not in od:
                missing.append(f"0x{index:04X} ({name})")
                continue
            missing += [f"0x{index:04X}:{c} ({name}, channel {c})"
                        for c in chans if c not in od[index]]
    if missing:
        raise fail(where, f"{path.name} lacks " + ", ".join(missing))
    for index, chans, kind in ((AI, inputs, "input"), (AO, outputs, "output")):
        for ch in chans:
            _check_channel(od, index, ch, kind, path, where)


def _check_channel(od: Any, index: int, ch: int, kind: str, path: Path, where: str) -> None:
    """Sub-index ``ch`` of array ``index`` exists (within its highest sub-index), is
    INTEGER16 and PDO-mappable."""
    name = "0x6401 (analog inputs)" if index == AI else "0x6411 (analog outputs)"
    array = od[index]
    try:
        highest = int(array[0].default) if 0 in array.subindices else 0
        var = array.subindices[ch] if ch in array.subindices or ch > highest else array[ch]
    except (KeyError, TypeError, ValueError, AttributeError):
        raise fail(where, f"{path.name}: object {name} has no sub-index {ch} ({kind} channel "
                          f"{ch})") from None
    if getattr(var, "data_type", None) != INTEGER16:
        raise fail(where, f"{path.name}: 0x{index:04X}:{ch} is not INTEGER16 (data type "
                          f"0x{int(getattr(var, 'data_type', 0) or 0):04X})")
    if not getattr(var, "pdo_mappable", False):
        raise fail(where, f"{path.name}: 0x{index:04X}:{ch} is not PDO-mappable")


__all__ = ["DEFAULT_EDS", "AI", "AO", "INTEGER16", "REQUIRED_OBJECTS", "CHANNEL_OBJECTS",
           "resolve_eds", "load_od", "check_od"]
