"""Configuration of the ``canopen_io`` driver and of the CANopen I/O node, strictly checked.

Driver (``io:`` entry of type ``canopen_io``)::

    bus: {interface: socketcan, channel: can0, bitrate: 500000}   # can.Bus(**bus)
    system: {io_node: io_node_double_tank_canopen.yaml, speedup: 20}   # or: start them here
    pdo: configure          # configure: map the PDOs by SDO at start-up; as_configured: read
                            # nothing, trust the EDS defaults (a module configured by a tool)
    sync: true              # produce SYNC every scan, after the outputs (synchronous PDOs)
    heartbeat: {producer_ms: 100, timeout: 0.35}   # set 0x1017 by SDO; consumer timeout (s)
    sdo_timeout: 1.0        # s per SDO transfer at start-up
    boot_timeout: 5.0       # s to wait for each module's first heartbeat at open
    sensor_fault: sensor_fault
    safe_on_fault: false
    nodes:
      - node_id: 5
        eds: cia401_io.eds  # default: the shipped CiA 401 EDS (else relative to the config)
        inputs:             # 0x6401 sub-index = channel, INTEGER16
          - {var: level, channel: 1, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]},
             timeout: 0.35, range: [-0.01, 0.4]}
        outputs:            # 0x6411 sub-index = channel
          - {var: pump, channel: 1, scale: {raw: [-32767, 32767], eng: [-25.0, 25.0]}}

Every nested key is checked (``plc_runtime.config.schema`` helpers): one ConfigError line
naming the key path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from identification.can_protocol import data_file
from plc_runtime.config.schema import (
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
from plc_runtime.io.can.settings import SYSTEM_KEYS, parse_system

DRIVER_KEYS = {"name", "bus", "system", "pdo", "sync", "heartbeat", "sdo_timeout",
               "boot_timeout", "sensor_fault", "safe_on_fault", "nodes"}
NODE_KEYS = {"node_id", "eds", "inputs", "outputs"}
INPUT_KEYS = {"var", "channel", "scale", "timeout", "range"}
OUTPUT_KEYS = {"var", "channel", "scale"}
SCALE_KEYS = {"raw", "eng"}
HEARTBEAT_KEYS = {"producer_ms", "timeout"}
DEFAULT_EDS = "cia401_io.eds"
INT16 = (-32768, 32767)
MAX_CHANNELS = 4          # one PDO: 4 x INTEGER16


@dataclass(frozen=True)
class Scale:
    """Linear map between the profile's raw integers and engineering units."""

    raw: tuple[float, float] = (-32767.0, 32767.0)
    eng: tuple[float, float] = (-10.0, 10.0)

    def to_eng(self, raw: int) -> float:
        r0, r1 = self.raw
        e0, e1 = self.eng
        return e0 + (raw - r0) * (e1 - e0) / (r1 - r0)

    def to_raw(self, value: float) -> tuple[int, bool]:
        """The INTEGER16 for ``value`` and whether it had to be clipped."""
        r0, r1 = self.raw
        e0, e1 = self.eng
        raw = round(r0 + (value - e0) * (r1 - r0) / (e1 - e0))
        clipped = min(max(raw, INT16[0]), INT16[1])
        return clipped, clipped != raw


@dataclass
class ChannelSpec:
    var: str
    channel: int
    scale: Scale
    timeout: float = 0.5
    plausible: tuple[float, float] = (-math.inf, math.inf)


@dataclass
class NodeSpec:
    node_id: int
    eds: Path
    inputs: list[ChannelSpec] = field(default_factory=list)
    outputs: list[ChannelSpec] = field(default_factory=list)


@dataclass
class CanopenSettings:
    name: str
    bus: dict[str, Any] | None
    system: dict[str, Any] | None
    configure_pdo: bool
    sync: bool
    producer_ms: int
    heartbeat_timeout: float
    sdo_timeout: float
    boot_timeout: float
    sensor_fault: str
    safe_on_fault: bool
    nodes: list[NodeSpec]


def parse_canopen_io(params: Any, where: str = "canopen_io",
                     base: Path | None = None) -> CanopenSettings:
    """Check the driver's ``params``; ``base``: the configuration file's directory."""
    check_keys(params, DRIVER_KEYS, where, required=("nodes",))
    hb = get_dict(params, "heartbeat", where, {}) or {}
    hw = key_path(where, "heartbeat")
    check_keys(hb, HEARTBEAT_KEYS, hw)
    producer = int(get_int(hb, "producer_ms", hw, 100, min=1, max=65535) or 100)
    nodes_where = key_path(where, "nodes")
    nodes = [parse_node(n, key_path(nodes_where, i), base)
             for i, n in enumerate(get_list(params, "nodes", where))]
    if not nodes:
        raise fail(nodes_where, "at least one node is needed")
    ids = [n.node_id for n in nodes]
    if len(set(ids)) != len(ids):
        raise fail(nodes_where, f"node ids must be unique, got {ids}")
    return CanopenSettings(
        name=str(get_str(params, "name", where, "canopen_io")),
        bus=check_bus(get_dict(params, "bus", where, None), key_path(where, "bus")),
        system=parse_system(params, where),
        configure_pdo=get_str(params, "pdo", where, "configure",
                              choices=("configure", "as_configured")) == "configure",
        sync=get_bool(params, "sync", where, True),
        producer_ms=producer,
        heartbeat_timeout=float(get_float(hb, "timeout", hw, 3.5 * producer / 1000.0,
                                          gt=0.0) or 0.35),
        sdo_timeout=float(get_float(params, "sdo_timeout", where, 1.0, gt=0.0) or 1.0),
        boot_timeout=float(get_float(params, "boot_timeout", where, 5.0, gt=0.0) or 5.0),
        sensor_fault=str(get_str(params, "sensor_fault", where, "sensor_fault")),
        safe_on_fault=get_bool(params, "safe_on_fault", where, False),
        nodes=nodes,
    )


def parse_node(d: Any, where: str, base: Path | None = None) -> NodeSpec:
    check_keys(d, NODE_KEYS, where, required=("node_id",))
    node_id = int(get_int(d, "node_id", where, min=1, max=127) or 1)
    eds = resolve_eds(get_str(d, "eds", where, None, allow_none=True), base,
                      key_path(where, "eds"))
    ins = [_channel(c, key_path(key_path(where, "inputs"), i), INPUT_KEYS)
           for i, c in enumerate(get_list(d, "inputs", where, []))]
    outs = [_channel(c, key_path(key_path(where, "outputs"), i), OUTPUT_KEYS)
            for i, c in enumerate(get_list(d, "outputs", where, []))]
    for kind, chans in (("inputs", ins), ("outputs", outs)):
        nums = [c.channel for c in chans]
        if len(set(nums)) != len(nums):
            raise fail(key_path(where, kind), f"channels must be unique, got {nums}")
    return NodeSpec(node_id, eds, ins, outs)


def resolve_eds(name: str | None, base: Path | None, where: str) -> Path:
    """An EDS path: the shipped one by default or by bare name, else relative to ``base``."""
    if name is None:
        return data_file(DEFAULT_EDS)
    path = Path(name)
    for candidate in ((base / path) if base and not path.is_absolute() else path,
                      data_file(path.name)):
        if candidate.is_file():
            return candidate
    raise fail(where, f"EDS file {name!r} not found (relative to {base or '.'}, or shipped)")


def _channel(d: Any, where: str, keys: set[str]) -> ChannelSpec:
    check_keys(d, keys, where, required=("var", "channel"))
    spec = ChannelSpec(str(get_str(d, "var", where)),
                       int(get_int(d, "channel", where, min=1, max=MAX_CHANNELS) or 1),
                       _scale(d, key_path(where, "scale")))
    if "timeout" in keys:
        spec.timeout = float(get_float(d, "timeout", where, 0.5, gt=0.0) or 0.5)
    if "range" in d:
        spec.plausible = _pair(d["range"], key_path(where, "range"))
    return spec


def _scale(d: dict[str, Any], where: str) -> Scale:
    s = d.get("scale")
    if s is None:
        return Scale()
    check_keys(s, SCALE_KEYS, where)
    raw = _pair(s.get("raw", [-32767, 32767]), key_path(where, "raw"))
    eng = _pair(s.get("eng", [-10.0, 10.0]), key_path(where, "eng"))
    if raw[0] == raw[1] or eng[0] == eng[1]:
        raise fail(where, "raw and eng must each span a non-empty interval")
    if not all(INT16[0] <= r <= INT16[1] for r in raw):
        raise fail(key_path(where, "raw"), f"must lie in the INTEGER16 range {list(INT16)}")
    return Scale(raw, eng)


def _pair(v: Any, where: str) -> tuple[float, float]:
    ok = (isinstance(v, list) and len(v) == 2
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v))
    if not ok or not all(math.isfinite(x) for x in v):
        raise fail(where, f"expected [low, high] (two finite numbers), not {v!r}")
    return float(v[0]), float(v[1])


__all__ = ["DRIVER_KEYS", "NODE_KEYS", "INPUT_KEYS", "OUTPUT_KEYS", "SCALE_KEYS",
           "HEARTBEAT_KEYS", "SYSTEM_KEYS", "DEFAULT_EDS", "INT16", "MAX_CHANNELS",
           "Scale", "ChannelSpec", "NodeSpec", "CanopenSettings", "parse_canopen_io",
           "parse_node", "resolve_eds"]
