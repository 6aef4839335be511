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

The object dictionary file (EDS or DCF) is read and checked at configuration time by
``plc_runtime.io.canopen.eds``: a file that is not an EDS, or one without the objects the
configuration needs, is a configuration error naming the file.

Every key, nested ones too, is declared once here as a ``plc_runtime.config.schema``
Section (docs/CONFIGURATION.md is generated from them; the simulated module's are in
``plc_runtime.io.canopen.slave``) and checked against it; the relations between keys
(unique node ids and channels, eds or dcf, the heartbeat periods, a scale's span) are
checked after.  Every problem is one ConfigError line naming the key path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plc_runtime.config.schema import REQUIRED, Key, Section, declare, fail, key_path
from plc_runtime.io.can.bus import check_bus
from plc_runtime.io.can.settings import SYSTEM, parse_system
from plc_runtime.io.canopen.eds import DEFAULT_EDS, check_od, load_od, resolve_eds

#: 0x1029:1 values (CiA 301): the module's reaction to a communication error
ERROR_BEHAVIOURS = {"pre_operational": 0, "no_change": 1, "stopped": 2}
AT_STOP = {"stopped": "STOPPED", "pre_operational": "PRE-OPERATIONAL"}
INT16 = (-32768, 32767)
MAX_CHANNELS = 4          # one PDO: 4 x INTEGER16


SCALE = declare("driver canopen_io scale (also the canopen io-node)", Section("scale", (
    Key("raw", "pair", [-32767, 32767], "[low, high] of the channel's INTEGER16 values, "
        "within -32768 ... 32767"),
    Key("eng", "pair", [-10.0, 10.0], "the engineering values [low, high] that raw maps to "
        "(linearly, in the image variable's units)"),
), doc="A channel's linear map between the CiA 401 raw INTEGER16 and engineering units."))

CANOPEN_INPUT = declare("driver canopen_io.nodes[].inputs[]", Section("inputs[]", (
    Key("var", "string", REQUIRED, "image variable (REAL input) the channel is latched into"),
    Key("channel", "integer", REQUIRED, "analogue input: sub-index of 0x6401", min=1,
        max=MAX_CHANNELS),
    Key("scale", "mapping", {}, "see driver canopen_io scale", section=SCALE,
        allow_none=True),
    Key("timeout", "number", 0.5, "without a TPDO for this long the input is stale (value "
        "held, sensor_fault true)", units="s", gt=0.0, max=3600.0),
    Key("range", "pair", None, "[low, high] of plausible values in engineering units; a "
        "value outside is counted implausible, not applied; default: any"),
), doc="One analogue input channel of a module (TPDO1), into an image variable."))

CANOPEN_OUTPUT = declare("driver canopen_io.nodes[].outputs[]", Section("outputs[]", (
    Key("var", "string", REQUIRED, "image variable (REAL output) sent every scan; its safe "
        "value becomes the channel's error value 0x6444"),
    Key("channel", "integer", REQUIRED, "analogue output: sub-index of 0x6411", min=1,
        max=MAX_CHANNELS),
    Key("scale", "mapping", {}, "see driver canopen_io scale", section=SCALE,
        allow_none=True),
), doc="One analogue output channel of a module (RPDO1), from an image variable."))

SDO_INIT = declare("driver canopen_io.nodes[].sdo_init[]", Section("sdo_init[]", (
    Key("index", "integer", REQUIRED, "object index (0x1000 ... 0xFFFF), in the module's EDS",
        min=0x1000, max=0xFFFF),
    Key("sub", "integer", REQUIRED, "sub-index", min=0, max=255),
    Key("value", "number", REQUIRED, "the value written (an integral number as an integer)"),
), doc="A value written by SDO at commissioning, after a DCF's, read back."))

NODE = declare("driver canopen_io.nodes[]", Section("nodes[]", (
    Key("node_id", "integer", REQUIRED, "the module's CANopen node id", min=1, max=127),
    Key("eds", "string", None, f"the module's EDS (relative to this file); default the "
        f"shipped {DEFAULT_EDS}"),
    Key("dcf", "string", None, "instead of eds: a DCF (the module's EDS with its configured "
        "values), whose values are written at commissioning"),
    Key("sdo_init", "list", [], "see driver canopen_io.nodes[].sdo_init[]",
        section=SDO_INIT),
    Key("inputs", "list", [], "see driver canopen_io.nodes[].inputs[]",
        section=CANOPEN_INPUT),
    Key("outputs", "list", [], "see driver canopen_io.nodes[].outputs[]",
        section=CANOPEN_OUTPUT),
), doc="One CiA 401 module: its node id, object dictionary and channels."))

HEARTBEAT = declare("driver canopen_io.heartbeat", Section("heartbeat", (
    Key("producer_ms", "integer", 100, "the modules' heartbeat period (0x1017, written by "
        "SDO)", units="ms", min=1, max=65535),
    Key("timeout", "number", None, "the master's consumer time for a module's heartbeat; "
        "default 3.5 x producer_ms", units="s", gt=0.0, max=3600.0),
    Key("master_id", "integer", 127, "the runtime's node id: its heartbeat is 0x700 + id, "
        "sent by the scan; no module may have it", min=1, max=127),
    Key("master_ms", "integer", None, "period of the runtime's heartbeat (at most one per "
        "scan); default producer_ms", units="ms", min=1, max=65535),
    Key("consumer_ms", "integer", None, "written to each module's 0x1016: the runtime's "
        "heartbeat silent this long drives the outputs to their error values; longer than "
        "master_ms and the scan period; default 3.5 x master_ms", units="ms", min=1,
        max=65535),
), doc="Heartbeats both ways: the modules' (watched by the master) and the runtime's "
       "(watched by the modules)."))

CANOPEN_IO = declare("driver canopen_io", Section("canopen_io", (
    Key("name", "string", "canopen_io", "the driver's name in the diagnostics"),
    Key("bus", "mapping", None, "see bus (with system: the system's bus)"),
    Key("system", "mapping", None, "see driver can_io.system (also canopen_io)",
        section=SYSTEM),
    Key("pdo", "string", "configure", "configure: map the PDOs by SDO at start-up; "
        "as_configured: read the module's own mapping by SDO (a module configured by a "
        "tool)", choices=("configure", "as_configured")),
    Key("sync", "bool", True, "produce SYNC every scan, after the outputs (synchronous "
        "PDOs)"),
    Key("heartbeat", "mapping", {}, "see driver canopen_io.heartbeat", section=HEARTBEAT,
        allow_none=True),
    Key("error_behaviour", "string", "pre_operational", "0x1029:1 written to each module: "
        "its reaction to a communication error (the runtime's heartbeat lost)",
        choices=tuple(ERROR_BEHAVIOURS)),
    Key("at_stop", "string", "stopped", "NMT command to every module at the end of the run "
        "(the modules apply their error values)", choices=tuple(AT_STOP)),
    Key("sdo_timeout", "number", 1.0, "per SDO transfer at start-up", units="s", gt=0.0,
        max=3600.0),
    Key("boot_timeout", "number", 5.0, "how long open() keeps trying to commission a module "
        "that does not answer (then it is retried in the background)", units="s", gt=0.0,
        max=3600.0),
    Key("sensor_fault", "string", "sensor_fault", "BOOL image input: true while any input "
        "is stale or its module lost"),
    Key("safe_on_fault", "bool", False, "send the outputs' declared safe values while "
        "faulted"),
    Key("nodes", "list", REQUIRED, "see driver canopen_io.nodes[] (at least one)",
        section=NODE),
), doc="CANopen CiA 401 I/O modules, the runtime as NMT master (module docstring of "
       "plc_runtime.io.canopen.driver)."))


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
    p = CANOPEN_IO.check(params, where)
    hw = key_path(where, "heartbeat")
    hb = p["heartbeat"] or HEARTBEAT.check({}, hw)
    nodes_where = key_path(where, "nodes")
    nodes = [parse_node(n, key_path(nodes_where, i), base, checked=True)
             for i, n in enumerate(p["nodes"])]
    if not nodes:
        raise fail(nodes_where, "at least one node is needed")
    ids = [n.node_id for n in nodes]
    if len(set(ids)) != len(ids):
        raise fail(nodes_where, f"node ids must be unique, got {ids}")
    producer, master_id = hb["producer_ms"], hb["master_id"]
    if master_id in ids:
        raise fail(key_path(hw, "master_id"), f"{master_id} is also a module's node_id: the "
                                              "runtime's heartbeat needs an id of its own")
    master_ms = producer if hb["master_ms"] is None else hb["master_ms"]
    consumer_ms = round(3.5 * master_ms) if hb["consumer_ms"] is None else hb["consumer_ms"]
    if consumer_ms <= master_ms:
        raise fail(key_path(hw, "consumer_ms"), f"{consumer_ms} ms must be longer than the "
                                                f"runtime's heartbeat period master_ms "
                                                f"{master_ms} ms")
    timeout = 3.5 * producer / 1000.0 if hb["timeout"] is None else hb["timeout"]
    return CanopenSettings(
        name=p["name"],
        bus=check_bus(p["bus"], key_path(where, "bus")),
        system=parse_system(params, where),
        configure_pdo=p["pdo"] == "configure",
        sync=p["sync"],
        producer_ms=producer,
        heartbeat_timeout=float(timeout),
        master_id=master_id, master_ms=master_ms, consumer_ms=consumer_ms,
        error_behaviour=ERROR_BEHAVIOURS[p["error_behaviour"]],
        at_stop=AT_STOP[p["at_stop"]],
        sdo_timeout=p["sdo_timeout"],
        boot_timeout=p["boot_timeout"],
        sensor_fault=p["sensor_fault"],
        safe_on_fault=p["safe_on_fault"],
        nodes=nodes,
    )


def parse_node(d: Any, where: str, base: Path | None = None, *,
               checked: bool = False) -> NodeSpec:
    """One ``nodes[]`` entry (``checked``: already validated against :data:`NODE`)."""
    n = d if checked else NODE.check(d, where)
    if n["dcf"] is not None and n["eds"] is not None:
        raise fail(key_path(where, "dcf"), "give eds or dcf, not both (a DCF is the "
                                           "module's EDS with its configured values)")
    key = "dcf" if n["dcf"] is not None else "eds"
    eds = resolve_eds(n[key], base, key_path(where, key))
    ins = [_channel(c, key_path(key_path(where, "inputs"), i))
           for i, c in enumerate(n["inputs"])]
    outs = [_channel(c, key_path(key_path(where, "outputs"), i))
            for i, c in enumerate(n["outputs"])]
    for kind, chans in (("inputs", ins), ("outputs", outs)):
        nums = [c.channel for c in chans]
        if len(set(nums)) != len(nums):
            raise fail(key_path(where, kind), f"channels must be unique, got {nums}")
    od = load_od(eds, n["node_id"], key_path(where, key))
    check_od(od, eds, [c.channel for c in ins], [c.channel for c in outs], key_path(where, key))
    init = [_sdo_init(e, key_path(key_path(where, "sdo_init"), i), od)
            for i, e in enumerate(n["sdo_init"])]
    return NodeSpec(n["node_id"], eds, ins, outs, dcf=n["dcf"] is not None, sdo_init=init)


def _sdo_init(e: dict[str, Any], where: str, od: Any) -> tuple[int, int, int | float]:
    index, sub, value = e["index"], e["sub"], e["value"]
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


def _channel(d: dict[str, Any], where: str) -> ChannelSpec:
    """An ``inputs[]`` / ``outputs[]`` entry, checked against its Section."""
    spec = ChannelSpec(d["var"], d["channel"], to_scale(d["scale"], key_path(where, "scale")))
    if "timeout" in d:
        spec.timeout = d["timeout"]
    if d.get("range") is not None:
        low, high = d["range"]
        if low > high:
            raise fail(key_path(where, "range"), f"low must be <= high, got [{low:g}, "
                                                 f"{high:g}]")
        spec.plausible = (low, high)
    return spec


def to_scale(s: dict[str, Any] | None, where: str) -> Scale:
    """The Scale of a ``scale:`` mapping checked against :data:`SCALE` (None: the
    defaults)."""
    s = s if s is not None else SCALE.check({}, where)
    raw, eng = s["raw"], s["eng"]
    if raw[0] == raw[1] or eng[0] == eng[1]:
        raise fail(where, "raw and eng must each span a non-empty interval")
    if not all(INT16[0] <= r <= INT16[1] for r in raw):
        raise fail(key_path(where, "raw"), f"must lie in the INTEGER16 range {list(INT16)}")
    return Scale((float(raw[0]), float(raw[1])), (float(eng[0]), float(eng[1])))


__all__ = ["SCALE", "CANOPEN_INPUT", "CANOPEN_OUTPUT", "SDO_INIT", "NODE", "HEARTBEAT",
           "CANOPEN_IO", "INT16", "MAX_CHANNELS", "ERROR_BEHAVIOURS", "AT_STOP", "Scale",
           "ChannelSpec", "NodeSpec", "CanopenSettings", "parse_canopen_io", "parse_node",
           "to_scale"]
