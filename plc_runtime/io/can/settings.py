"""The ``can_io`` driver's configuration, strictly checked into typed settings.

Every key of the mapping and of its nested mappings (``inputs[i]``, ``outputs[i]``,
``reconnect``, ``downloads``, ``downloads.ranges``, ``downloads.image``, ``system``) is
declared once here as a ``plc_runtime.config.schema`` Section (docs/CONFIGURATION.md is
generated from them) and checked against it: an unknown or misspelt key, a
wrong type (``allow_mode: "false"``, ``var: [u]``) or a value out of range (``timeout: .inf``)
is one ``ConfigError`` naming the key path, e.g.
``plant.yaml:io[0].inputs[0].timeout: must be finite, got inf``.  The meaning of the keys is
in ``plc_runtime.io.can.driver``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from plc_runtime.config.schema import (
    REQUIRED,
    ConfigError,
    Key,
    Section,
    declare,
    fail,
    key_path,
    show,
)
from plc_runtime.io.can.bus import check_bus
from plc_runtime.io.can.codec import FrameCodec

DEFAULT_RANGES = {"K": (0.0, 1e3), "Ti": (1e-3, 1e5), "Td": (0.0, 1e4), "b": (0.0, 1.0)}


@dataclass
class InputSpec:
    """One input: image ``var`` <- ``message.signal``; stale after ``timeout`` s; a value
    outside ``plausible`` (from ``range:`` or the DBC signal's minimum/maximum) is rejected."""

    var: str
    message: str
    signal: str
    timeout: float
    plausible: tuple[float, float] = (-math.inf, math.inf)


@dataclass
class OutputSpec:
    var: str
    message: str
    signal: str


@dataclass
class DownloadSpec:
    nodes: set[int] = field(default_factory=set)
    allow_mode: bool = False
    ranges: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(DEFAULT_RANGES))
    image: dict[str, str] = field(default_factory=dict)


@dataclass
class CanIOSettings:
    name: str
    codec: FrameCodec
    node_id: int
    plc_node_id: int
    inputs: list[InputSpec]
    outputs: list[OutputSpec]
    sensor_fault: str
    safe_on_fault: bool
    backoff: tuple[float, float]
    downloads: DownloadSpec
    bus: dict[str, Any] | None
    system: dict[str, Any] | None


CAN_INPUT = declare("driver can_io.inputs[]", Section("inputs[]", (
    Key("var", "string", REQUIRED, "image variable the signal is latched into (REAL)"),
    Key("message", "string", "IO_AI1", "DBC message"),
    Key("signal", "string", "PV", "signal of that message"),
    Key("timeout", "number", 0.5, "without a valid frame for this long the input is stale "
        "(value held, sensor_fault true)", units="s", gt=0.0, max=1e6),
    Key("range", "any", None, "[low, high] of plausible values (default the DBC signal's "
        "minimum and maximum); a value outside is counted, not applied"),
), doc="One input: an image variable from a DBC signal."))

CAN_OUTPUT = declare("driver can_io.outputs[]", Section("outputs[]", (
    Key("var", "string", REQUIRED, "image variable sent every scan"),
    Key("message", "string", "PLC_AO1", "DBC message"),
    Key("signal", "string", "CV", "signal of that message"),
), doc="One output: an image variable into a DBC signal."))

def reconnect_section(longest: float, doc: str) -> Section:
    """The ``reconnect`` keys of a bus user (the driver, the io-node): the first wait and
    the longest, the wait doubling up to it; ``longest`` is its default."""
    return Section("reconnect", (
        Key("initial", "number", 0.1, "first wait before reopening a lost bus", units="s",
            gt=0.0, max=3600.0),
        Key("max", "number", longest, "longest wait (the wait doubles up to it)", units="s",
            gt=0.0, max=3600.0),
    ), doc=doc)


RECONNECT = declare("driver can_io.reconnect", reconnect_section(
    5.0, "Reopening a bus that could not be opened or was lost."))

DOWNLOAD_RANGES = declare("driver can_io.downloads.ranges", Section("downloads.ranges", tuple(
    Key(k, "any", None, f"[low, high] accepted for {k} (default {list(DEFAULT_RANGES[k])})")
    for k in DEFAULT_RANGES), doc="The range a downloaded parameter must lie in."))
DOWNLOAD_IMAGE = declare("driver can_io.downloads.image", Section("downloads.image", tuple(
    Key(k, "string", None, f"image variable that receives {what}") for k, what in (
        ("K", "K"), ("Ti", "Ti"), ("Td", "Td"), ("b", "b"), ("MODE", "the mode request"),
        ("new", "true for the scan a download arrived"))),
    doc="Where an accepted download is written in the image (absent: not written)."))

DOWNLOADS = declare("driver can_io.downloads", Section("downloads", (
    Key("allowed_nodes", "list", [], "node ids whose TUNE_DOWNLOAD frames are accepted",
        item="integer", min=0, max=15),
    Key("allow_mode", "bool", False, "a download may also change the PID's mode"),
    Key("ranges", "mapping", {}, "see driver can_io.downloads.ranges",
        section=DOWNLOAD_RANGES, allow_none=True),
    Key("image", "mapping", {}, "see driver can_io.downloads.image",
        section=DOWNLOAD_IMAGE, allow_none=True),
), doc="Parameter downloads from a tool on the bus (TUNE_DOWNLOAD), checked and ranged."))

SYSTEM = declare("driver can_io.system (also canopen_io)", Section("system", (
    Key("io_node", "string", REQUIRED, "the io-node configuration to start (relative to "
        "this file); checked with the configuration"),
    Key("server_url", "string", None, "connect to this running python-can-remote server "
        "instead of starting one"),
    Key("speedup", "number", None, "the io-node's plant seconds per wall second", gt=0.0,
        max=1e4),
    Key("logs", "string", None, "directory for the processes' output (default "
                                "runtime.out/can)"),
), doc="Start the bus server and the io-node at open, stop them at close (one machine)."))

CAN_IO = declare("driver can_io", Section("can_io", (
    Key("name", "string", "can_io", "the driver's name in the diagnostics"),
    Key("bus", "mapping", None, "see bus (with system: the system's bus)"),
    Key("dbc", "string", None, "the DBC (relative to this file); default the shipped one"),
    Key("node_id", "integer", 1, "the I/O node whose frames are accepted", min=0, max=15),
    Key("plc_node_id", "integer", 0, "the NodeId written into our frames", min=0, max=15),
    Key("inputs", "list", [], "see driver can_io.inputs[]", section=CAN_INPUT),
    Key("outputs", "list", [], "see driver can_io.outputs[]", section=CAN_OUTPUT),
    Key("sensor_fault", "string", "sensor_fault", "BOOL image input: true while any input "
        "is stale"),
    Key("safe_on_fault", "bool", False, "send the outputs' declared safe values while "
        "faulted"),
    Key("reconnect", "mapping", {}, "see driver can_io.reconnect", section=RECONNECT,
        allow_none=True),
    Key("downloads", "mapping", {}, "see driver can_io.downloads", section=DOWNLOADS,
        allow_none=True),
    Key("system", "mapping", None, "see driver can_io.system", section=SYSTEM),
), doc="CAN I/O through python-can, frames described by a DBC (docs/CAN.md)."))
CAN_IO_KEYS = set(CAN_IO.names)
SYSTEM_KEYS = set(SYSTEM.names)


def parse_can_io(params: Any, where: str = "can_io") -> CanIOSettings:
    """Check ``params`` (the driver entry) and return the settings; raises ConfigError."""
    p = CAN_IO.check(params, where)
    codec = _codec(p["dbc"], where)
    return CanIOSettings(
        name=p["name"],
        codec=codec,
        node_id=p["node_id"],
        plc_node_id=p["plc_node_id"],
        inputs=[_input(item, codec, key_path(key_path(where, "inputs"), i))
                for i, item in enumerate(p["inputs"])],
        outputs=[_output(item, codec, key_path(key_path(where, "outputs"), i))
                 for i, item in enumerate(p["outputs"])],
        sensor_fault=p["sensor_fault"],
        safe_on_fault=p["safe_on_fault"],
        backoff=_reconnect(p["reconnect"]),
        downloads=_downloads(p["downloads"], key_path(where, "downloads")),
        bus=check_bus(p["bus"], key_path(where, "bus")),
        system=parse_system(params, where),
    )


def _codec(path: str | None, where: str) -> FrameCodec:
    try:
        return FrameCodec(path)
    except (ValueError, OSError) as exc:
        raise fail(key_path(where, "dbc"), str(exc)) from exc


def _signal(item: dict[str, Any], codec: FrameCodec, where: str) -> Any:
    message, signal = item["message"], item["signal"]
    try:
        msg = codec.message(message)
    except KeyError as exc:
        raise fail(key_path(where, "message"), str(exc).strip('"')) from None
    sig = next((s for s in msg.signals if s.name == signal), None)
    if sig is None:
        raise fail(key_path(where, "signal"), f"message {message} has no signal {signal!r}")
    return sig


def _input(item: dict[str, Any], codec: FrameCodec, where: str) -> InputSpec:
    sig = _signal(item, codec, where)
    plausible = (_range(item["range"], key_path(where, "range")) if item["range"] is not None
                 else (_bound(sig.minimum, -math.inf), _bound(sig.maximum, math.inf)))
    return InputSpec(item["var"], item["message"], item["signal"], item["timeout"], plausible)


def _bound(value: Any, default: float) -> float:
    return default if value is None else float(value)


def _output(item: dict[str, Any], codec: FrameCodec, where: str) -> OutputSpec:
    _signal(item, codec, where)
    return OutputSpec(item["var"], item["message"], item["signal"])


def _range(value: Any, where: str) -> tuple[float, float]:
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))
    if not ok or not value[0] <= value[1] or not all(math.isfinite(v) for v in value):
        raise fail(where, f"expected [low, high] with finite numbers low <= high, not "
                          f"{show(value)}")
    return float(value[0]), float(value[1])


def _reconnect(rc: dict[str, Any] | None) -> tuple[float, float]:
    rc = rc or RECONNECT.check({}, "reconnect")
    return float(rc["initial"]), float(rc["max"])


def _downloads(dl: dict[str, Any] | None, where: str) -> DownloadSpec:
    dl = dl or DOWNLOADS.check({}, where)
    spec = DownloadSpec(set(dl["allowed_nodes"]), dl["allow_mode"])
    for key, rng in (dl["ranges"] or {}).items():
        if rng is not None:
            spec.ranges[key] = _range(rng, key_path(key_path(where, "ranges"), key))
    spec.image = {k: v for k, v in (dl["image"] or {}).items() if v is not None}
    return spec


def parse_system(params: dict[str, Any], where: str) -> dict[str, Any] | None:
    """The ``system:`` mapping of a CAN driver (the loopback server and the I/O node it
    starts; shared by can_io and canopen_io), checked against :data:`SYSTEM`; None when
    absent.  Returns the keys as given (absent ones stay absent)."""
    system = params.get("system") if isinstance(params, dict) else None
    if system is None:
        return None
    SYSTEM.check(system, key_path(where, "system"))
    return dict(system)


__all__ = ["CanIOSettings", "ConfigError", "DownloadSpec", "InputSpec", "OutputSpec",
           "CAN_IO", "CAN_INPUT", "CAN_OUTPUT", "RECONNECT", "reconnect_section", "DOWNLOADS",
           "SYSTEM",
           "CAN_IO_KEYS", "SYSTEM_KEYS", "parse_can_io", "parse_system"]
