"""Configuration of the ``canopen_io`` driver and of the CANopen I/O node, strictly checked.

Driver (``io:`` entry of type ``canopen_io``)::

    bus: {interface: socketcan, channel: can0, bitrate: 500000}   # can.Bus(**bus)
    system: {io_node: io_node_double_tank_canopen.yaml, speedup: 20}   # or: start them here
    pdo: configure          # configure: map the PDOs by SDO at start-up; as_configured: read
                            # the module's own mapping by SDO (a module configured by a tool)
    sync: true              # produce SYNC every scan, after the outputs (synchronous PDOs)
    heartbeat:
      producer_ms: 100      # the modules' heartbeat (0x1017, set by SDO)
      timeout: 0.35         # s: the master's consumer time for the modules' heartbeat
      master_id: 127        # the runtime's node id: its heartbeat 0x700 + id, sent by the scan
      master_ms: 100        # period of the runtime's heartbeat (at most one per scan)
      consumer_ms: 350      # written to each module's 0x1016: silence -> outputs safe
    error_behaviour: pre_operational   # 0x1029:1 (pre_operational, no_change, stopped)
    at_stop: stopped        # NMT command to every module at the end of the run
    sdo_timeout: 1.0        # s per SDO transfer at start-up
    boot_timeout: 5.0       # s that open() keeps trying to commission a module not answering
    sensor_fault: sensor_fault
    safe_on_fault: false
    nodes:
      - node_id: 5
        eds: cia401_io.eds  # omitted: the shipped CiA 401 EDS; else relative to the config
        dcf: null           # or a DCF (instead of eds): its values written at commissioning
        sdo_init: [{index: 0x6423, sub: 0, value: 1}]   # more values written the same way
        inputs:             # 0x6401 sub-index = channel, INTEGER16
          - {var: level, channel: 1, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]},
             timeout: 0.35, range: [-0.01, 0.4]}
        outputs:            # 0x6411 sub-index = channel; error value 0x6444 = its safe value
          - {var: pump, channel: 1, scale: {raw: [-32767, 32767], eng: [-25.0, 25.0]}}

The object dictionary file (EDS or DCF) is read at configuration time: a file that is not
an EDS, or one without the objects the configuration needs (identity 0x1000/0x1018,
heartbeat 0x1016/0x1017, error behaviour 0x1029, 0x6401 / 0x6411 / 0x6443 / 0x6444 for
the configured channels, the PDO objects), is a configuration error naming the file.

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

DRIVER_KEYS = {"name", "bus", "system", "pdo", "sync", "heartbeat", "error_behaviour",
               "at_stop", "sdo_timeout", "boot_timeout", "sensor_fault", "safe_on_fault",
               "nodes"}
NODE_KEYS = {"node_id", "eds", "dcf", "sdo_init", "inputs", "outputs"}
SDO_INIT_KEYS = {"index", "sub", "value"}
INPUT_KEYS = {"var", "channel", "scale", "timeout", "range"}
OUTPUT_KEYS = {"var", "channel", "scale"}
SCALE_KEYS = {"raw", "eng"}
HEARTBEAT_KEYS = {"producer_ms", "timeout", "master_id", "master_ms", "consumer_ms"}
#: 0x1029:1 values (CiA 301): the module's reaction to a communication error
ERROR_BEHAVIOURS = {"pre_operational": 0, "no_change": 1, "stopped": 2}
AT_STOP = {"stopped": "STOPPED", "pre_operational": "PRE-OPERATIONAL"}
#: objects every module's dictionary must have (commissioning writes or reads them)
REQUIRED_OBJECTS = {0x1000: "device type", 0x1016: "consumer heartbeat time",
                    0x1017: "producer heartbeat time", 0x1018: "identity",
                    0x1029: "error behaviour", 0x1400: "RPDO1 communication",
                    0x1600: "RPDO1 mapping", 0x1800: "TPDO1 communication",
                    0x1A00: "TPDO1 mapping"}
CHANNEL_OBJECTS = {"inputs": {0x6401: "read analogue input 16-bit"},
                   "outputs": {0x6411: "write analogue output 16-bit",
                               0x6443: "analogue output error mode",
                               0x6444: "analogue output error value"}}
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
    safe: float = 0.0        # outputs: the image variable's safe value (0x6444 from it)


@dataclass
class NodeSpec:
    node_id: int
    eds: Path
    inputs: list[ChannelSpec] = field(default_factory=list)
    outputs: list[ChannelSpec] = field(default_factory=list)
    dcf: bool = False                   # ``eds`` is a DCF: its values are written
    sdo_init: list[tuple[int, int, int | float]] = field(default_factory=list)


@dataclass
class CanopenSettings:
    name: str
    bus: dict[str, Any] | None
    system: dict[str, Any] | None
    configure_pdo: bool
    sync: bool
    producer_ms: int
    heartbeat_timeout: float
    master_id: int
    master_ms: int
    consumer_ms: int
    error_behaviour: int
    at_stop: str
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
    master_id = int(get_int(hb, "master_id", hw, 127, min=1, max=127) or 127)
    if master_id in ids:
        raise fail(key_path(hw, "master_id"), f"{master_id} is also a module's node_id: the "
                                              "runtime's heartbeat needs an id of its own")
    master_ms = int(get_int(hb, "master_ms", hw, producer, min=1, max=65535) or producer)
    consumer_ms = int(get_int(hb, "consumer_ms", hw, round(3.5 * master_ms), min=1,
                              max=65535) or 1)
    if consumer_ms <= master_ms:
        raise fail(key_path(hw, "consumer_ms"), f"{consumer_ms} ms must be longer than the "
                                                f"runtime's heartbeat period master_ms "
                                                f"{master_ms} ms")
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
        master_id=master_id, master_ms=master_ms, consumer_ms=consumer_ms,
        error_behaviour=ERROR_BEHAVIOURS[get_str(params, "error_behaviour", where,
                                                 "pre_operational",
                                                 choices=tuple(ERROR_BEHAVIOURS))],
        at_stop=AT_STOP[get_str(params, "at_stop", where, "stopped", choices=tuple(AT_STOP))],
        sdo_timeout=float(get_float(params, "sdo_timeout", where, 1.0, gt=0.0) or 1.0),
        boot_timeout=float(get_float(params, "boot_timeout", where, 5.0, gt=0.0) or 5.0),
        sensor_fault=str(get_str(params, "sensor_fault", where, "sensor_fault")),
        safe_on_fault=get_bool(params, "safe_on_fault", where, False),
        nodes=nodes,
    )


def parse_node(d: Any, where: str, base: Path | None = None) -> NodeSpec:
    check_keys(d, NODE_KEYS, where, required=("node_id",))
    node_id = int(get_int(d, "node_id", where, min=1, max=127) or 1)
    dcf = get_str(d, "dcf", where, None, allow_none=True)
    if dcf is not None and d.get("eds") is not None:
        raise fail(key_path(where, "dcf"), "give eds or dcf, not both (a DCF is the "
                                           "module's EDS with its configured values)")
    key = "dcf" if dcf is not None else "eds"
    eds = resolve_eds(dcf if dcf is not None else get_str(d, "eds", where, None,
                                                          allow_none=True),
                      base, key_path(where, key))
    ins = [_channel(c, key_path(key_path(where, "inputs"), i), INPUT_KEYS)
           for i, c in enumerate(get_list(d, "inputs", where, []))]
    outs = [_channel(c, key_path(key_path(where, "outputs"), i), OUTPUT_KEYS)
            for i, c in enumerate(get_list(d, "outputs", where, []))]
    for kind, chans in (("inputs", ins), ("outputs", outs)):
        nums = [c.channel for c in chans]
        if len(set(nums)) != len(nums):
            raise fail(key_path(where, kind), f"channels must be unique, got {nums}")
    od = load_od(eds, node_id, key_path(where, key))
    check_od(od, eds, ins, outs, key_path(where, key))
    init = [_sdo_init(e, key_path(key_path(where, "sdo_init"), i), od)
            for i, e in enumerate(get_list(d, "sdo_init", where, []))]
    return NodeSpec(node_id, eds, ins, outs, dcf=dcf is not None, sdo_init=init)


def load_od(path: Path, node_id: int, where: str) -> Any:
    """The object dictionary of an EDS/DCF file (``canopen.import_od``), or a ConfigError."""
    import canopen

    try:
        return canopen.import_od(str(path), node_id)
    except Exception as exc:  # noqa: BLE001 - any parse failure of the file is its error
        raise fail(where, f"{path.name}: not a readable EDS/DCF file "
                          f"({type(exc).__name__}: {str(exc)[:120]})") from None


def check_od(od: Any, path: Path, ins: list[ChannelSpec], outs: list[ChannelSpec],
             where: str) -> None:
    """The objects commissioning needs are in the dictionary (else a ConfigError)."""
    missing = [f"0x{i:04X} ({name})" for i, name in REQUIRED_OBJECTS.items() if i not in od]
    if 0x1016 in od and 1 not in od[0x1016]:
        missing.append("0x1016:1 (consumer heartbeat time 1)")
    if 0x1029 in od and 1 not in od[0x1029]:
        missing.append("0x1029:1 (communication error behaviour)")
    for kind, chans in (("inputs", ins), ("outputs", outs)):
        for index, name in CHANNEL_OBJECTS[kind].items() if chans else ():
            if index not in od:
                missing.append(f"0x{index:04X} ({name})")
                continue
            missing += [f"0x{index:04X}:{c.channel} ({name}, channel {c.channel})"
                        for c in chans if c.channel not in od[index]]
    if missing:
        raise fail(where, f"{path.name} lacks " + ", ".join(missing))


def _sdo_init(e: Any, where: str, od: Any) -> tuple[int, int, int | float]:
    check_keys(e, SDO_INIT_KEYS, where, required=("index", "sub", "value"))
    index = int(get_int(e, "index", where, min=0x1000, max=0xFFFF) or 0)
    sub = int(get_int(e, "sub", where, min=0, max=255) or 0)
    value = get_float(e, "value", where)
    from canopen.objectdictionary import ODVariable

    obj = od.get(index)
    if obj is None:
        raise fail(key_path(where, "index"), f"0x{index:04X} is not in the module's EDS")
    if not isinstance(obj, ODVariable):     # a record or an array
        if sub not in obj:
            raise fail(key_path(where, "sub"), f"0x{index:04X}:{sub} is not in the EDS")
        obj = obj[sub]
    if not obj.writable:
        raise fail(where, f"0x{index:04X}:{sub} ({obj.name}) is read-only")
    return index, sub, int(value) if float(value).is_integer() else float(value)


def resolve_eds(name: str | None, base: Path | None, where: str) -> Path:
    """An EDS path: the shipped one when omitted, else relative to ``base`` (the
    configuration file's directory); a file that is not there is an error."""
    if name is None:
        return data_file(DEFAULT_EDS)
    path = Path(name)
    candidate = (base / path) if base and not path.is_absolute() else path
    if candidate.is_file():
        return candidate
    hint = (f"; omit the key for the shipped {DEFAULT_EDS}" if path.name == DEFAULT_EDS
            else "")
    raise fail(where, f"EDS file {name!r} not found (looked for {candidate}){hint}")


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
           "HEARTBEAT_KEYS", "SDO_INIT_KEYS", "SYSTEM_KEYS", "DEFAULT_EDS", "INT16",
           "MAX_CHANNELS", "ERROR_BEHAVIOURS", "AT_STOP", "REQUIRED_OBJECTS",
           "CHANNEL_OBJECTS", "Scale", "ChannelSpec", "NodeSpec", "CanopenSettings",
           "parse_canopen_io", "parse_node", "resolve_eds", "load_od", "check_od"]
