"""The ``can_io`` driver's configuration, strictly checked into typed settings.

Every key of the mapping and of its nested mappings (``inputs[i]``, ``outputs[i]``,
``reconnect``, ``downloads``, ``downloads.ranges``, ``downloads.image``, ``system``) is
checked with the helpers of ``plc_runtime.config.schema``: an unknown or misspelt key, a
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
    ConfigError,
    check_keys,
    fail,
    get_bool,
    get_dict,
    get_float,
    get_int,
    get_list,
    get_str,
    key_path,
)
from plc_runtime.io.can.bus import check_bus
from plc_runtime.io.can.codec import FrameCodec

CAN_IO_KEYS = {"name", "bus", "dbc", "node_id", "plc_node_id", "inputs",
               "outputs", "sensor_fault", "safe_on_fault", "reconnect", "downloads", "system"}
INPUT_KEYS = {"var", "message", "signal", "timeout", "range"}
OUTPUT_KEYS = {"var", "message", "signal"}
RECONNECT_KEYS = {"initial", "max"}
DOWNLOAD_KEYS = {"allowed_nodes", "allow_mode", "ranges", "image"}
DOWNLOAD_IMAGE_KEYS = {"K", "Ti", "Td", "b", "MODE", "new"}
SYSTEM_KEYS = {"io_node", "server_url", "speedup", "logs"}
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


def parse_can_io(params: Any, where: str = "can_io") -> CanIOSettings:
    """Check ``params`` (the driver entry) and return the settings; raises ConfigError."""
    check_keys(params, CAN_IO_KEYS, where)
    codec = _codec(params, where)
    return CanIOSettings(
        name=str(get_str(params, "name", where, "can_io")),
        codec=codec,
        node_id=int(get_int(params, "node_id", where, 1, min=0, max=15) or 0),
        plc_node_id=int(get_int(params, "plc_node_id", where, 0, min=0, max=15) or 0),
        inputs=[_input(item, codec, key_path(key_path(where, "inputs"), i))
                for i, item in enumerate(get_list(params, "inputs", where, []))],
        outputs=[_output(item, codec, key_path(key_path(where, "outputs"), i))
                 for i, item in enumerate(get_list(params, "outputs", where, []))],
        sensor_fault=str(get_str(params, "sensor_fault", where, "sensor_fault")),
        safe_on_fault=get_bool(params, "safe_on_fault", where, False),
        backoff=_reconnect(params, where),
        downloads=_downloads(params, key_path(where, "downloads")),
        bus=_bus(params, where),
        system=parse_system(params, where),
    )


def _codec(params: dict[str, Any], where: str) -> FrameCodec:
    path = get_str(params, "dbc", where, None, allow_none=True)
    try:
        return FrameCodec(path)
    except (ValueError, OSError) as exc:
        raise fail(key_path(where, "dbc"), str(exc)) from exc


def _signal(item: dict[str, Any], codec: FrameCodec, where: str, default_msg: str,
            default_sig: str) -> tuple[str, str, Any]:
    message = str(get_str(item, "message", where, default_msg))
    signal = str(get_str(item, "signal", where, default_sig))
    try:
        msg = codec.message(message)
    except KeyError as exc:
        raise fail(key_path(where, "message"), str(exc).strip('"')) from None
    sig = next((s for s in msg.signals if s.name == signal), None)
    if sig is None:
        raise fail(key_path(where, "signal"), f"message {message} has no signal {signal!r}")
    return message, signal, sig


def _input(item: Any, codec: FrameCodec, where: str) -> InputSpec:
    check_keys(item, INPUT_KEYS, where, required=("var",))
    message, signal, sig = _signal(item, codec, where, "IO_AI1", "PV")
    timeout = float(get_float(item, "timeout", where, 0.5, gt=0.0) or 0.5)
    plausible = _range(item.get("range"), key_path(where, "range")) if "range" in item else (
        _bound(sig.minimum, -math.inf), _bound(sig.maximum, math.inf))
    return InputSpec(str(get_str(item, "var", where)), message, signal, timeout, plausible)


def _bound(value: Any, default: float) -> float:
    return default if value is None else float(value)


def _output(item: Any, codec: FrameCodec, where: str) -> OutputSpec:
    check_keys(item, OUTPUT_KEYS, where, required=("var",))
    message, signal, _ = _signal(item, codec, where, "PLC_AO1", "CV")
    return OutputSpec(str(get_str(item, "var", where)), message, signal)


def _range(value: Any, where: str) -> tuple[float, float]:
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))
    if not ok or not value[0] <= value[1] or not all(math.isfinite(v) for v in value):
        raise fail(where, f"expected [low, high] with finite numbers low <= high, not {value!r}")
    return float(value[0]), float(value[1])


def _reconnect(params: dict[str, Any], where: str) -> tuple[float, float]:
    rc = get_dict(params, "reconnect", where, {}) or {}
    w = key_path(where, "reconnect")
    check_keys(rc, RECONNECT_KEYS, w)
    initial = get_float(rc, "initial", w, 0.1, gt=0.0)
    high = get_float(rc, "max", w, 5.0, gt=0.0)
    return float(initial or 0.1), float(high or 5.0)


def _downloads(params: dict[str, Any], where: str) -> DownloadSpec:
    dl = params.get("downloads") or {}
    check_keys(dl, DOWNLOAD_KEYS, where)
    nodes = get_list(dl, "allowed_nodes", where, [])
    for i, node in enumerate(nodes):
        if isinstance(node, bool) or not isinstance(node, int) or not 0 <= node <= 15:
            raise fail(key_path(key_path(where, "allowed_nodes"), i),
                       f"must be a node id 0..15, got {node!r}")
    spec = DownloadSpec(set(nodes), get_bool(dl, "allow_mode", where, False))
    ranges = get_dict(dl, "ranges", where, {}) or {}
    check_keys(ranges, set(DEFAULT_RANGES), key_path(where, "ranges"))
    for key, rng in ranges.items():
        spec.ranges[key] = _range(rng, key_path(key_path(where, "ranges"), key))
    image = get_dict(dl, "image", where, {}) or {}
    check_keys(image, DOWNLOAD_IMAGE_KEYS, key_path(where, "image"))
    spec.image = {k: str(get_str(image, k, key_path(where, "image"))) for k in image}
    return spec


def _bus(params: dict[str, Any], where: str) -> dict[str, Any] | None:
    # with system, the system's bus is used
    return check_bus(get_dict(params, "bus", where, None), key_path(where, "bus"))


def parse_system(params: dict[str, Any], where: str) -> dict[str, Any] | None:
    """The ``system:`` mapping of a CAN driver (the loopback server and the I/O node it
    starts; shared by can_io and canopen_io), checked; None when absent."""
    system = get_dict(params, "system", where, None)
    if system is None:
        return None
    w = key_path(where, "system")
    check_keys(system, SYSTEM_KEYS, w, required=("io_node",))
    get_str(system, "io_node", w)
    get_str(system, "server_url", w, None, allow_none=True)
    get_str(system, "logs", w, None, allow_none=True)
    get_float(system, "speedup", w, None, gt=0.0, allow_none=True)
    return dict(system)


__all__ = ["CanIOSettings", "ConfigError", "DownloadSpec", "InputSpec", "OutputSpec",
           "SYSTEM_KEYS", "parse_can_io", "parse_system"]
