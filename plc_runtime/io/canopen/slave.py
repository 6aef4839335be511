"""A plant_sim plant as a CANopen CiA 401 I/O module (``softplc io-node`` with
``protocol: canopen``).

The module is a ``canopen.LocalNode`` with the shipped ``cia401_io.eds`` (4 analog inputs
0x6401, 4 analog outputs 0x6411, INTEGER16).  It boots like a real module: boot-up message,
pre-operational, the producer heartbeat from 0x1017 (written by the master by SDO), the PDO
mapping from its object dictionary (written by the master, or the EDS defaults), and in
operational state it answers every SYNC with TPDO1 (the plant's measured outputs, scaled to
INTEGER16) and applies RPDO1 (the actuator command) to the plant.  A ``LocalNode`` does not
copy its dictionary into PDOs by itself: this class does, at each SYNC.

The plant runs in its own fixed-rate loop (h of plant time per step, ``speedup`` plant
seconds per wall second).  Without a valid RPDO for ``command_timeout`` wall seconds the
module applies ``safe_u`` (``on_timeout: safe``) or holds the last command (``hold``).
A non-finite plant output sends an EMCY (0x5000, device hardware) and keeps the last raw
value.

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
    command_timeout: 0.5
    on_timeout: safe
    safe_u: 0.0
    duration: null
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import canopen

from plc_runtime.config.schema import (
    check_keys,
    fail,
    get_dict,
    get_float,
    get_int,
    get_list,
    get_str,
    key_path,
)
from plc_runtime.io.can.bus import bus_kwargs, check_bus
from plc_runtime.io.can.node import ERROR_PREFIX
from plc_runtime.io.canopen.settings import MAX_CHANNELS, Scale, _scale, resolve_eds

AI, AO = 0x6401, 0x6411
SLAVE_KEYS = {"protocol", "bus", "node_id", "eds", "plant", "inputs", "outputs", "h",
              "speedup", "seed", "command_timeout", "on_timeout", "safe_u", "duration"}


class CanopenSlave:
    """The simulated CiA 401 module (see the module docstring)."""

    def __init__(self, cfg: Any, where: str = "io-node", *, plant: Any = None,
                 network: canopen.Network | None = None, base: Path | None = None) -> None:
        check_keys(cfg, SLAVE_KEYS, where, required=("node_id",))
        self.where = where
        self.node_id = int(get_int(cfg, "node_id", where, min=1, max=127) or 1)
        self.h = float(get_float(cfg, "h", where, 0.05, gt=0.0) or 0.05)
        self.speedup = float(get_float(cfg, "speedup", where, 1.0, gt=0.0) or 1.0)
        self.command_timeout = float(get_float(cfg, "command_timeout", where, 0.5, gt=0.0)
                                     or 0.5)
        self.on_timeout = get_str(cfg, "on_timeout", where, "hold", choices=("hold", "safe"))
        self.safe_u = float(get_float(cfg, "safe_u", where, 0.0) or 0.0)
        self.duration = get_float(cfg, "duration", where, None, gt=0.0, allow_none=True)
        self.bus = check_bus(get_dict(cfg, "bus", where, None), key_path(where, "bus"))
        self.eds = resolve_eds(get_str(cfg, "eds", where, None, allow_none=True), base,
                               key_path(where, "eds"))
        self.plant = plant if plant is not None else self._make_plant(cfg, where)
        self.inputs = self._inputs(cfg, where)
        self.outputs = self._outputs(cfg, where)
        self.network = network
        self._own_network = network is None
        self.counts: Counter[str] = Counter()
        self.u = float(getattr(self.plant, "u0", 0.0))
        self.values: dict[str, float] = {}
        self._command: tuple[float, float] | None = None     # (u, monotonic time)
        self._lock = threading.Lock()
        self._last_state = None
        self.node: Any = None

    def _make_plant(self, cfg: dict[str, Any], where: str) -> Any:
        from plant_sim.factory import make_plant

        try:
            return make_plant(cfg.get("plant", {}), self.h, int(cfg.get("seed", 0)),
                              where=key_path(where, "plant"))
        except ValueError as exc:
            raise fail(key_path(where, "plant"), str(exc)) from exc

    def _inputs(self, cfg: dict[str, Any], where: str) -> list[tuple[int, str, Scale]]:
        names = list(getattr(self.plant, "outputs", []))
        default = [{"channel": i + 1, "output": n} for i, n in enumerate(names[:MAX_CHANNELS])]
        out = []
        for i, d in enumerate(get_list(cfg, "inputs", where, default)):
            w = key_path(key_path(where, "inputs"), i)
            check_keys(d, {"channel", "output", "scale"}, w, required=("channel", "output"))
            name = str(get_str(d, "output", w))
            if names and name not in names:
                raise fail(key_path(w, "output"), f"the plant has no output {name!r} "
                                                  f"(it has {', '.join(names)})")
            out.append((int(get_int(d, "channel", w, min=1, max=MAX_CHANNELS) or 1), name,
                        _scale(d, key_path(w, "scale"))))
        return out

    def _outputs(self, cfg: dict[str, Any], where: str) -> list[tuple[int, Scale]]:
        out = []
        for i, d in enumerate(get_list(cfg, "outputs", where, [{"channel": 1}])):
            w = key_path(key_path(where, "outputs"), i)
            check_keys(d, {"channel", "scale"}, w, required=("channel",))
            out.append((int(get_int(d, "channel", w, min=1, max=MAX_CHANNELS) or 1),
                        _scale(d, key_path(w, "scale"))))
        if len(out) != 1:
            raise fail(key_path(where, "outputs"), "exactly one output (the plant's input u)")
        return out

    # --- CANopen side ---------------------------------------------------------------
    def start(self) -> None:
        """Connect, create the LocalNode and boot it (boot-up message, pre-operational)."""
        if self.network is None:
            self.network = canopen.Network()
            self.network.connect(**bus_kwargs(self.bus))
        self.node = canopen.LocalNode(self.node_id, str(self.eds))
        # our own heartbeat producer: canopen's uses bus.send_periodic, which
        # python-can-remote's server does not support with python-can 4.6
        self.node.nmt.start_heartbeat = self._start_heartbeat
        self.node.nmt.stop_heartbeat = self._stop_heartbeat
        self.network.add_node(self.node)
        self.network.subscribe(0x80, self._on_sync)
        self.node.rpdo[1].add_callback(self._on_rpdo)
        self.node.nmt.send_command(0x81)    # reset: state INITIALISING, boot-up message
        self.node.nmt.send_command(0x80)    # pre-operational: heartbeat from 0x1017 starts

    def _start_heartbeat(self, period_ms: int) -> None:
        """Producer heartbeat every ``period_ms`` (0 stops it): 0x700 + id, [NMT state]."""
        self._stop_heartbeat()
        if period_ms <= 0:
            return
        stop = threading.Event()
        self._hb_stop: threading.Event | None = stop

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
        stop = getattr(self, "_hb_stop", None)
        if stop is not None:
            stop.set()
            self._hb_stop = None

    def _check_state(self) -> None:
        """On entering OPERATIONAL take the PDO mapping from the object dictionary."""
        state = self.node.nmt.state
        if state == self._last_state:
            return
        self._last_state = state
        if state == "OPERATIONAL":
            network = self.network
            assert network is not None  # connected in open()
            for cob in (0x180 + self.node_id, 0x200 + self.node_id):
                try:
                    network.unsubscribe(cob)
                except KeyError:
                    pass
            self.node.tpdo.read()      # from the local dictionary (written by the master)
            self.node.rpdo.read()
            self.counts["operational"] += 1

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
                self.node.emcy.send(0x5000, 0x01)
                continue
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
        channel, scale = self.outputs[0]
        for var in pdo.map:
            if var.index == AO and var.subindex == channel:
                raw = int(var.raw)
                self.node.sdo[AO][channel].raw = raw
                self._command = (scale.to_eng(raw), time.monotonic())
                self.counts["rpdo"] += 1

    # --- plant loop -------------------------------------------------------------------
    def step(self) -> None:
        self._check_state()
        cmd = self._command
        if cmd is not None and time.monotonic() - cmd[1] <= self.command_timeout:
            self.u = cmd[0]
        elif cmd is not None:
            self.counts["command_timeout_steps"] += 1
            if self.on_timeout == "safe":
                self.u = self.safe_u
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
        self._stop_heartbeat()
        if self.network is not None and self._own_network:
            try:
                self.network.disconnect()
            except Exception:  # noqa: BLE001
                pass

    def diagnostics(self) -> dict[str, Any]:
        state = self.node.nmt.state if self.node is not None else None
        return {"node": dict(self.counts), "state": state, "u": self.u}


def main(cfg: dict[str, Any], where: str, stop: threading.Event) -> int:
    """``softplc io-node`` for ``protocol: canopen``; 0 after a clean stop, 2 bad config,
    4 the bus could not be opened."""
    from plc_runtime.config.schema import ConfigError

    try:
        slave = CanopenSlave(cfg, where, base=Path(where).resolve().parent)
    except (ConfigError, ValueError) as exc:
        print(f"{ERROR_PREFIX}{exc}", file=sys.stderr)
        return 2

    def ready() -> None:
        print(f"io-node: running {slave.plant.__class__.__name__} as CANopen node "
              f"{slave.node_id} ({slave.eds.name}) h={slave.h} speedup={slave.speedup} on "
              f"{slave.bus}", flush=True)

    try:
        diag = slave.run(stop, on_ready=ready)
    except (OSError, can_errors()) as exc:
        print(f"{ERROR_PREFIX}the bus could not be opened: {type(exc).__name__}: {exc}; "
              "exit 4",
              file=sys.stderr, flush=True)
        return 4
    print(f"io-node: stopped {diag}", flush=True)
    return 0


def can_errors() -> type[BaseException]:
    import can

    return can.CanError


__all__ = ["AI", "AO", "SLAVE_KEYS", "CanopenSlave", "main", "can_errors"]
