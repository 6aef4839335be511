"""A plant_sim plant as a CANopen CiA 401 I/O module (``softplc io-node`` with
``protocol: canopen``).

The module is a ``canopen.LocalNode`` with the shipped ``cia401_io.eds`` (4 analog inputs
0x6401, 4 analog outputs 0x6411, INTEGER16).  It boots like a real module: boot-up message,
pre-operational, the producer heartbeat from 0x1017 (written by the master by SDO), the PDO
mapping from its object dictionary (written by the master, or the EDS defaults), and in
operational state it answers every SYNC with TPDO1 (the plant's measured outputs, scaled to
INTEGER16) and applies RPDO1 (the actuator command) to the plant.  A ``LocalNode`` does not
copy its dictionary into PDOs by itself: this class does, at each SYNC.

Fail-safe, as CiA 301 / CiA 401 specify it (the master writes the objects at
commissioning; the module has no timeout of its own):

- consumer heartbeat 0x1016 (sub i = producer node id << 16 | time in ms): monitoring of a
  producer starts with its first heartbeat; no heartbeat for the consumer time is a
  heartbeat event: EMCY 0x8130 (life guard / heartbeat error, error register 0x11, byte 0
  of the manufacturer field = the producer's node id) and the reaction of
  0x1029:1 (communication error: 0 pre-operational, 1 no change, 2 stopped).  A heartbeat
  that comes back ends the event (EMCY error reset);
- analog output error mode 0x6443 / error value 0x6444 (sub = channel; INTEGER32, raw
  units): an output whose mode is 1 takes its error value at a communication error and
  whenever the module leaves operational (NMT command or the 0x1029 reaction), because no
  master commands it then.  It keeps it until an RPDO commands it again in operational.

Before the first command the output is the plant's operating-point input ``u0`` (the
module's power-on value).  A non-finite plant output sends EMCY 0x5000 (device hardware,
byte 0 = the input channel) once, keeps the channel's last raw value, and sends the error
reset when every channel is finite again.

The plant runs in its own fixed-rate loop (h of plant time per step, ``speedup`` plant
seconds per wall second); the consumer heartbeat is watched every ``WATCH_S`` wall seconds
in a thread of its own.

Configuration::

    protocol: canopen
    bus: {interface: remote, channel: "ws://127.0.0.1:54701/"}
    node_id: 5
    eds: null                   # default: the shipped cia401_io.eds
    plant: {type: double_tank, operating_level: 0.15, noise_sigma: 0.001}
    inputs:  [{channel: 1, output: level_lower, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]}}]
    outputs: [{channel: 1, scale: {raw: [-32767, 32767], eng: [-25.0, 25.0]}}]   # -> plant u
    h: 0.05
    speedup: 1.0
    seed: 0
    duration: null
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import canopen

from plc_runtime.config.schema import (
    REQUIRED,
    ConfigError,
    Key,
    Section,
    declare,
    fail,
    key_path,
)
from plc_runtime.io.can.bus import ReceiveErrors, bus_kwargs, check_bus
from plc_runtime.io.canopen.eds import DEFAULT_EDS, check_od, load_od, resolve_eds
from plc_runtime.io.canopen.network import disconnect_quietly
from plc_runtime.io.canopen.settings import INT16, MAX_CHANNELS, SCALE, Scale, to_scale

AI, AO = 0x6401, 0x6411
CONSUMER_HB, ERROR_BEHAVIOUR, AO_ERROR_MODE, AO_ERROR_VALUE = 0x1016, 0x1029, 0x6443, 0x6444
EMCY_HEARTBEAT, EMCY_HARDWARE = 0x8130, 0x5000
NMT_PRE_OPERATIONAL, NMT_STOPPED = 0x80, 0x02
WATCH_S = 0.005
SLAVE_INPUT = declare("io-node (protocol canopen) inputs[]", Section("inputs[]", (
    Key("channel", "integer", REQUIRED, "analogue input: sub-index of 0x6401", min=1,
        max=MAX_CHANNELS),
    Key("output", "string", REQUIRED, "the plant output sent on this channel"),
    Key("scale", "mapping", {}, "see driver canopen_io scale", section=SCALE,
        allow_none=True),
), doc="One analogue input channel of the module: a plant output."))
SLAVE_OUTPUT = declare("io-node (protocol canopen) outputs[]", Section("outputs[]", (
    Key("channel", "integer", REQUIRED, "analogue output: sub-index of 0x6411", min=1,
        max=MAX_CHANNELS),
    Key("scale", "mapping", {}, "see driver canopen_io scale", section=SCALE,
        allow_none=True),
), doc="The module's analogue output channel: the plant's input u."))
SLAVE = declare("io-node (protocol canopen)", Section("io-node canopen", (
    Key("protocol", "string", "canopen", "canopen: this CiA 401 module (dbc: see io-node)",
        choices=("canopen",)),
    Key("bus", "mapping", None, "see bus; a runtime's system gives its own"),
    Key("node_id", "integer", REQUIRED, "the module's CANopen node id", min=1, max=127),
    Key("eds", "string", None, f"the module's EDS (relative to this file); default the "
        f"shipped {DEFAULT_EDS}"),
    Key("plant", "mapping", None, "the simulated plant (see the plant section below)"),
    Key("inputs", "list", None, "see io-node (protocol canopen) inputs[]; default the "
        "plant's measured outputs on channels 1, 2, ...", section=SLAVE_INPUT),
    Key("outputs", "list", None, "see io-node (protocol canopen) outputs[]; exactly one; "
        "default [{channel: 1}]", section=SLAVE_OUTPUT),
    Key("h", "number", 0.05, "plant step, in plant time", units="s", gt=0.0, max=10.0),
    Key("speedup", "number", 1.0, "plant seconds per wall second", gt=0.0, max=1e4),
    Key("seed", "integer", 0, "the plant's noise seed", min=0, max=2**32 - 1),
    Key("duration", "number", None, "wall time to run; none: until SIGTERM/SIGINT",
        units="s", gt=0.0, max=1e9),
), doc="A simulated plant served as a CANopen CiA 401 module (`softplc io-node FILE` with "
       "`protocol: canopen`); its fail-safe is configured by the master."))
#: keys of the DBC I/O node that a CANopen module does not take, and why
NOT_CANOPEN = {k: "a CANopen module has no command timeout of its own: the master configures "
                  "its heartbeat consumer (0x1016), error behaviour (0x1029) and output error "
                  "values (0x6443/0x6444)" for k in ("command_timeout", "on_timeout", "safe_u")}


@dataclass
class _Consumer:
    """One entry of 0x1016: the producer watched and its consumer time."""

    producer: int
    time_s: float
    last: float | None = None     # monotonic time of its last heartbeat (None: not started)
    timed_out: bool = False


class CanopenSlave:
    """The simulated CiA 401 module (see the module docstring)."""

    def __init__(self, cfg: Any, where: str = "io-node", *, plant: Any = None,
                 network: canopen.Network | None = None, base: Path | None = None) -> None:
        for key, why in NOT_CANOPEN.items():
            if isinstance(cfg, dict) and key in cfg:
                raise fail(key_path(where, key), why)
        p = SLAVE.check(cfg, where)
        self.where = where
        self.node_id = p["node_id"]
        self.h = p["h"]
        self.speedup = p["speedup"]
        self.duration = p["duration"]
        self.bus = check_bus(p["bus"], key_path(where, "bus"))
        self.eds = resolve_eds(p["eds"], base, key_path(where, "eds"))
        self.plant = plant if plant is not None else self._make_plant(p, where)
        self.inputs = self._inputs(p["inputs"], where)
        self.outputs = self._outputs(p["outputs"], where)
        ew = key_path(where, "eds")
        check_od(load_od(self.eds, self.node_id, ew), self.eds, [c for c, _, _ in self.inputs],
                 [c for c, _ in self.outputs], ew)
        self.network = network
        self._own_network = network is None
        self.counts: Counter[str] = Counter()
        self.u = float(getattr(self.plant, "u0", 0.0))
        self.values: dict[str, float] = {}
        self.out_raw: int | None = None          # the physical output (None: power-on u0)
        self.error_since: float | None = None    # monotonic time the error value was applied
        self.error_reason = ""
        self._consumers: dict[int, _Consumer] = {}
        self._bad_channels: set[int] = set()
        self._operational = False
        self._lock = threading.Lock()
        self._watch_stop = threading.Event()
        self._hb_stop: threading.Event | None = None
        self.node: Any = None

    def _make_plant(self, p: dict[str, Any], where: str) -> Any:
        from plant_sim.factory import make_plant

        try:
            return make_plant(p["plant"] or {}, self.h, p["seed"],
                              where=key_path(where, "plant"))
        except ValueError as exc:  # plant_sim names the key path it was given
            at, msg = key_path(where, "plant"), str(exc)
            raise (ConfigError(msg) if msg.startswith(at) else fail(at, msg)) from exc

    def _inputs(self, given: list[dict[str, Any]] | None,
                where: str) -> list[tuple[int, str, Scale]]:
        names = list(getattr(self.plant, "outputs", []))
        iw = key_path(where, "inputs")
        entries = given if given is not None else [
            SLAVE_INPUT.check({"channel": i + 1, "output": n}, key_path(iw, i))
            for i, n in enumerate(names[:MAX_CHANNELS])]
        out = []
        for i, d in enumerate(entries):
            w = key_path(iw, i)
            if names and d["output"] not in names:
                raise fail(key_path(w, "output"), f"the plant has no output {d['output']!r} "
                                                  f"(it has {', '.join(names)})")
            out.append((d["channel"], d["output"], to_scale(d["scale"], key_path(w, "scale"))))
        return out

    def _outputs(self, given: list[dict[str, Any]] | None,
                 where: str) -> list[tuple[int, Scale]]:
        ow = key_path(where, "outputs")
        entries = given if given is not None else [SLAVE_OUTPUT.check({"channel": 1},
                                                                      key_path(ow, 0))]
        out = [(d["channel"], to_scale(d["scale"], key_path(key_path(ow, i), "scale")))
               for i, d in enumerate(entries)]
        if len(out) != 1:
            raise fail(ow, "exactly one output (the plant's input u)")
        return out

    # --- CANopen side ---------------------------------------------------------------
    def start(self) -> None:
        """Connect, create the LocalNode and boot it (boot-up message, pre-operational)."""
        if self.network is None:
            self.network = canopen.Network()
            self.network.connect(**bus_kwargs(self.bus))
            if self.network.notifier is not None:    # a dead bus is counted, not a traceback
                self.network.notifier.add_listener(ReceiveErrors(self._on_bus_error))
        self.node = canopen.LocalNode(self.node_id, str(self.eds))
        # our own heartbeat producer: canopen's uses bus.send_periodic, which
        # python-can-remote's server does not support with python-can 4.6
        self.node.nmt.start_heartbeat = self._start_heartbeat
        self.node.nmt.stop_heartbeat = self._stop_heartbeat
        self.network.add_node(self.node)
        self.node.add_write_callback(self._on_write)
        self.network.subscribe(0x80, self._on_sync)
        self.network.subscribe(0, self._on_nmt)        # after the node's own NMT handler
        self.node.rpdo[1].add_callback(self._on_rpdo)
        self._watch_stop.clear()
        threading.Thread(target=self._watch, name="canopen-consumer", daemon=True).start()
        self.node.nmt.send_command(0x81)    # reset: state INITIALISING, boot-up message
        self.node.nmt.send_command(0x80)    # pre-operational: heartbeat from 0x1017 starts

    def _on_bus_error(self, exc: Exception) -> None:
        self.counts["bus_errors"] += 1

    def _start_heartbeat(self, period_ms: int) -> None:
        """Producer heartbeat every ``period_ms`` (0 stops it): 0x700 + id, [NMT state]."""
        self._stop_heartbeat()
        if period_ms <= 0:
            return
        stop = threading.Event()
        self._hb_stop = stop

        def beat() -> None:
            while not stop.wait(period_ms / 1000.0):
                try:
                    network = self.network
                    assert network is not None  # connected before the heartbeat starts
                    network.send_message(0x700 + self.node_id, bytes([self.node.nmt._state]))
                    self.counts["heartbeats"] += 1
                except Exception:  # noqa: BLE001 - the bus is gone: counted, retried
                    self.counts["heartbeat_failed"] += 1

        threading.Thread(target=beat, name="canopen-heartbeat", daemon=True).start()

    def _stop_heartbeat(self) -> None:
        stop = self._hb_stop
        if stop is not None:
            stop.set()
            self._hb_stop = None

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """After the node applied an NMT command: entering operational takes the PDO mapping
        from the dictionary; leaving it drives the outputs to their error values."""
        if len(data) < 2 or data[1] not in (0, self.node_id):
            return
        state = self.node.nmt.state
        if state == "OPERATIONAL" and not self._operational:
            self._enter_operational()
        elif state != "OPERATIONAL" and self._operational:
            self._operational = False
            self._go_safe(f"left operational by NMT command 0x{data[0]:02X} ({state})")

    def _enter_operational(self) -> None:
        network = self.network
        assert network is not None  # connected in start()
        for cob in (0x180 + self.node_id, 0x200 + self.node_id):
            try:
                network.unsubscribe(cob)
            except KeyError:
                pass
        self.node.tpdo.read()      # from the local dictionary (written by the master)
        self.node.rpdo.read()
        self._operational = True
        self.counts["operational"] += 1

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        """SDO write by the master: a consumer heartbeat entry (re)starts its monitoring."""
        if index != CONSUMER_HB or subindex == 0:
            return
        value = int.from_bytes(bytes(data), "little")
        producer, ms = (value >> 16) & 0xFF, value & 0xFFFF
        with self._lock:
            self._consumers.pop(subindex, None)
            if producer and ms:        # node id 0 or time 0: the entry is not used
                self._consumers[subindex] = _Consumer(producer, ms / 1000.0)
        network = self.network
        if producer and ms and network is not None:
            try:
                network.unsubscribe(0x700 + producer, self._on_producer_heartbeat)
            except (KeyError, ValueError):
                pass
            network.subscribe(0x700 + producer, self._on_producer_heartbeat)

    def _on_producer_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        producer, now, resumed = can_id - 0x700, time.monotonic(), False
        with self._lock:
            for c in self._consumers.values():
                if c.producer == producer:
                    c.last = now
                    resumed |= c.timed_out
                    c.timed_out = False
        if resumed:
            self.counts["heartbeat_resumed"] += 1
            self._emcy(0, 0x00, bytes([producer]))

    def _watch(self) -> None:
        """The heartbeat consumer: a producer silent for its consumer time is an event."""
        while not self._watch_stop.wait(WATCH_S):
            now = time.monotonic()
            with self._lock:
                expired = [c for c in self._consumers.values() if c.last is not None
                           and not c.timed_out and now - c.last > c.time_s]
                for c in expired:
                    c.timed_out = True
            for c in expired:
                self._heartbeat_event(c)

    def _heartbeat_event(self, c: _Consumer) -> None:
        self.counts["heartbeat_events"] += 1
        self._emcy(EMCY_HEARTBEAT, 0x11, bytes([c.producer]))
        reason = (f"heartbeat of node {c.producer} lost (consumer time "
                  f"{c.time_s * 1000:.0f} ms)")
        self._go_safe(reason)
        behaviour = self._od(ERROR_BEHAVIOUR, 1, 0)
        if behaviour in (0, 2) and self.node.nmt.state == "OPERATIONAL":
            self.node.nmt.send_command(NMT_PRE_OPERATIONAL if behaviour == 0 else NMT_STOPPED)
            self._operational = False

    def _go_safe(self, reason: str) -> None:
        """Outputs with error mode 1 (0x6443) take their error value (0x6444)."""
        for channel, _ in self.outputs:
            if self._od(AO_ERROR_MODE, channel, 1) != 1:
                continue
            value = self._od(AO_ERROR_VALUE, channel, 0)
            self.out_raw = min(max(int(value), INT16[0]), INT16[1])
            if self.error_since is None:
                self.error_since, self.error_reason = time.monotonic(), reason
            self.counts["error_value_applied"] += 1

    def _od(self, index: int, subindex: int, default: int) -> int:
        try:
            return int(self.node.sdo[index][subindex].raw)
        except (KeyError, canopen.SdoAbortedError):
            return default

    def _emcy(self, code: int, register: int, data: bytes) -> None:
        """Send an EMCY (not in STOPPED: CiA 301 allows only NMT there)."""
        if self.node.nmt.state == "STOPPED":
            self.counts["emcy_while_stopped"] += 1
            return
        try:
            self.node.sdo[0x1001].raw = register
            self.node.emcy.send(code, register, data.ljust(5, b"\0"))
            self.counts["emcy_sent"] += 1
        except Exception:  # noqa: BLE001 - the bus is gone: counted
            self.counts["emcy_failed"] += 1

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.counts["sync"] += 1
        if self.node.nmt.state != "OPERATIONAL":
            return
        tpdo = self.node.tpdo[1]
        if not tpdo.enabled:
            return
        with self._lock:
            values = dict(self.values)
        for channel, name, scale in self.inputs:
            value = values.get(name, math.nan)
            if not math.isfinite(value):
                self.counts["bad_value"] += 1
                if channel not in self._bad_channels:
                    self._bad_channels.add(channel)
                    self._emcy(EMCY_HARDWARE, 0x21, bytes([channel]))
                continue
            if channel in self._bad_channels:
                self._bad_channels.discard(channel)
                if not self._bad_channels:
                    self._emcy(0, 0x00, bytes([channel]))
            raw, clipped = scale.to_raw(value)
            self.counts["clipped"] += int(clipped)
            self.node.sdo[AI][channel].raw = raw
        for var in tpdo.map:
            var.raw = self.node.sdo[var.index][var.subindex].raw
        try:
            tpdo.transmit()
            self.counts["tpdo"] += 1
        except Exception:  # noqa: BLE001 - a lost connection: counted, the loop goes on
            self.counts["tpdo_failed"] += 1

    def _on_rpdo(self, pdo: Any) -> None:
        if self.node.nmt.state != "OPERATIONAL":
            self.counts["rpdo_not_operational"] += 1
            return
        channel, _ = self.outputs[0]
        for var in pdo.map:
            if var.index == AO and var.subindex == channel:
                raw = int(var.raw)
                self.node.sdo[AO][channel].raw = raw
                self.out_raw = raw
                self.error_since, self.error_reason = None, ""
                self.counts["rpdo"] += 1

    # --- plant loop -------------------------------------------------------------------
    def applied_u(self) -> float:
        """The plant input the physical output stands for (engineering units)."""
        raw = self.out_raw
        return self.u0 if raw is None else self.outputs[0][1].to_eng(raw)

    @property
    def u0(self) -> float:
        return float(getattr(self.plant, "u0", 0.0))

    def step(self) -> None:
        self.u = self.applied_u()
        try:
            values = self.plant.step(self.u)
        except ValueError:
            self.counts["plant_rejected_u"] += 1
            return
        with self._lock:
            self.values = dict(values)
        self.counts["steps"] += 1

    def run(self, stop: threading.Event | None = None, on_ready: Any = None) -> dict[str, Any]:
        stop = stop or threading.Event()
        self.start()
        with self._lock:
            self.values = dict(self.plant.reset(self.u))
        if on_ready is not None:
            on_ready()
        period = max(1, round(self.h / self.speedup * 1e9))
        t0 = time.monotonic_ns()
        end = None if self.duration is None else t0 + int(self.duration * 1e9)
        k = 0
        try:
            while not stop.is_set():
                self.step()
                k += 1
                target = t0 + k * period
                now = time.monotonic_ns()
                if now > target + period:        # late: skip ahead, count
                    missed = (now - target) // period
                    self.counts["overruns"] += 1
                    t0 += int(missed) * period
                    target = t0 + k * period
                if end is not None and target >= end:
                    break
                stop.wait(max(0, target - time.monotonic_ns()) / 1e9)
        finally:
            self.stop()
        return self.diagnostics()

    def stop(self) -> None:
        self._watch_stop.set()
        self._stop_heartbeat()
        if self.network is not None and self._own_network:
            disconnect_quietly(self.network)

    def diagnostics(self) -> dict[str, Any]:
        state = self.node.nmt.state if self.node is not None else None
        return {"node": dict(self.counts), "state": state, "u": self.u,
                "output_error": self.error_reason or None}


__all__ = ["AI", "AO", "CONSUMER_HB", "ERROR_BEHAVIOUR", "AO_ERROR_MODE", "AO_ERROR_VALUE",
           "EMCY_HEARTBEAT", "EMCY_HARDWARE", "WATCH_S", "SLAVE", "SLAVE_INPUT", "SLAVE_OUTPUT",
           "NOT_CANOPEN",
           "CanopenSlave"]
