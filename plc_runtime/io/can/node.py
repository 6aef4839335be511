"""``softplc io-node CONFIG``: a plant_sim plant as a CAN I/O module, in real time.

The node runs its own fixed-rate loop on a ``time.monotonic_ns`` grid (period h/speedup of
wall time, h of plant time per step; a late step is not caught up: the grid skips ahead and
the overrun is counted).  Each step it applies the newest valid actuator frame
(``PLC_AO1.CV``, checked like CanIO's inputs: checksum, length, alive counter, node id,
finite value) and every ``send_period`` it sends ``IO_AI1``/``IO_AI2`` with the plant's
first two measured outputs, its alive counter and checksum.

Command timeout (``command_timeout`` in wall seconds, default 0.5): without a valid actuator
frame for that long the node either holds the last command (``on_timeout: hold``, default,
what most analog output modules do) or applies ``safe_u`` (``on_timeout: safe``).  Before the
first command it applies the plant's operating-point input ``u0``.

Configuration::

    bus: {interface: remote, channel: "ws://127.0.0.1:54701/"}
    node_id: 1            # written into the sensor frames
    plc_node_id: 0        # the only sender whose commands are applied
    plant: {type: batch, index: 1, noise_sigma: 0.01}   # plant_sim.factory.make_plant
    h: 0.05               # plant step [s of plant time]
    send_period: 0.05     # sensor frame period [s of plant time], a multiple of h
    speedup: 1.0          # plant seconds per wall second
    seed: 0
    command_timeout: 0.5
    on_timeout: hold      # or safe
    safe_u: 0.0
    duration: null        # wall seconds, null = until SIGTERM/SIGINT
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import yaml

from plc_runtime.config.schema import ConfigError, Key, Section, declare, key_path
from plc_runtime.io.can.bus import ManagedBus, check_bus
from plc_runtime.io.can.codec import AliveCounter, FrameCodec
from plc_runtime.io.can.driver import RxFilter, config_error
from plc_runtime.io.can.settings import reconnect_section

SENSOR_MESSAGES = ("IO_AI1", "IO_AI2")
#: The one error format of every softplc command (``softplc COMMAND: error: MESSAGE``).
ERROR_PREFIX = "softplc io-node: error: "


NODE_RECONNECT = declare("io-node reconnect", reconnect_section(
    2.0, "The DBC io-node reopening a bus that could not be opened or was lost."))

IO_NODE = declare("io-node (softplc io-node, protocol dbc)", Section("io-node", (
    Key("protocol", "string", "dbc", "dbc: this node (DBC frames); canopen: a CiA 401 module "
        "(plc_runtime.io.canopen.slave)", choices=("dbc", "canopen")),
    Key("bus", "mapping", None, "see bus; a runtime's system gives its own"),
    Key("node_id", "integer", 1, "NodeId written into the sensor frames", min=0, max=15),
    Key("plc_node_id", "integer", 0, "the only sender whose commands are applied", min=0,
        max=15),
    Key("plant", "mapping", None, "the simulated plant (see the plant section below)"),
    Key("h", "number", 0.05, "plant step, in plant time", units="s", gt=0.0, max=10.0),
    Key("send_period", "number", None, "sensor frame period in plant time, a multiple of h "
        "(default h)", units="s", gt=0.0, max=60.0),
    Key("speedup", "number", 1.0, "plant seconds per wall second", gt=0.0, max=1e4),
    Key("seed", "integer", 0, "the plant's noise seed", min=0, max=2**32 - 1),
    Key("command_timeout", "number", 0.5, "wall time without a valid command before "
        "on_timeout applies", units="s", gt=0.0, max=3600.0),
    Key("on_timeout", "string", "hold", "hold: keep the last command; safe: apply safe_u",
        choices=("hold", "safe")),
    Key("safe_u", "number", 0.0, "the plant input on_timeout: safe applies", min=-1e12,
        max=1e12),
    Key("duration", "number", None, "wall time to run; none: until SIGTERM/SIGINT",
        units="s", gt=0.0, max=1e9),
    Key("dbc", "string", None, "the DBC (relative to this file); default the shipped one"),
    Key("reconnect", "mapping", {}, "see io-node reconnect", section=NODE_RECONNECT,
        allow_none=True),
), doc="A simulated plant served as a CAN I/O module (`softplc io-node FILE`)."))
NODE_KEYS = set(IO_NODE.names)


class IONode:
    """The simulated CAN I/O module (see the module docstring)."""

    def __init__(self, cfg: dict[str, Any], where: str = "io-node", *, plant: Any = None,
                 bus: ManagedBus | None = None, base: Path | None = None) -> None:
        p = IO_NODE.check(cfg, where)
        self.where = where
        self.h = p["h"]
        self.speedup = p["speedup"]
        send_period = self.h if p["send_period"] is None else p["send_period"]
        self.send_every = max(1, round(send_period / self.h))
        self.command_timeout = p["command_timeout"]
        self.on_timeout = p["on_timeout"]
        self.safe_u = p["safe_u"]
        self.duration = p["duration"]
        self.node_id = p["node_id"]
        self.plc_node_id = p["plc_node_id"]
        if plant is None:
            from plant_sim.factory import make_plant
            try:
                plant = make_plant(p["plant"] or {}, self.h, p["seed"],
                                   where=key_path(where, "plant"))
            except ValueError as exc:  # plant_sim names the key path it was given
                at = key_path(where, "plant")
                msg = str(exc)
                raise (ConfigError(msg) if msg.startswith(at) else config_error(at, msg)) from exc
        self.plant = plant
        dbc = p["dbc"]
        if dbc is not None and base is not None and not Path(dbc).is_absolute():
            dbc = str(base / dbc)   # relative to the node's configuration file
        try:
            self.codec = FrameCodec(dbc)
        except (ValueError, OSError) as exc:
            raise config_error(key_path(where, "dbc"), str(exc)) from None
        rc = p["reconnect"] or {"initial": 0.1, "max": 2.0}
        bus_cfg = check_bus(p["bus"], key_path(where, "bus"))
        self.bus = bus or ManagedBus(bus_cfg, name="io-node", backoff_initial=rc["initial"],
                                     backoff_max=rc["max"])
        self.rx = RxFilter(self.codec, {"PLC_AO1"}, self.plc_node_id)
        self.bus.add_listener(self.rx.on_message)
        self._alive = {m: AliveCounter() for m in SENSOR_MESSAGES}
        self.counts: Counter[str] = Counter()
        self.u = float(getattr(plant, "u0", 0.0))
        self.outputs: dict[str, float] = {}

    def run(self, stop: threading.Event | None = None,
            on_ready: Any = None) -> dict[str, Any]:
        """Run until ``stop`` is set or ``duration`` wall seconds passed; returns counters.

        ``on_ready()`` is called once the bus is open (connected, or retrying in background).
        """
        stop = stop or threading.Event()
        self.bus.start(wait_connected=2.0)
        if on_ready is not None:
            on_ready()
        self.outputs = self.plant.reset(self.u)
        period = max(1, round(self.h / self.speedup * 1e9))
        t0 = time.monotonic_ns()
        end = None if self.duration is None else t0 + int(self.duration * 1e9)
        k = 0
        try:
            while not stop.is_set():
                self.step(k)
                k += 1
                now = time.monotonic_ns()
                target = t0 + k * period
                if now > target + period:       # late by more than a period: skip ahead
                    missed = (now - target) // period
                    self.counts["overruns"] += 1
                    self.counts["skipped_steps"] += int(missed)
                    t0 += int(missed) * period
                    target = t0 + k * period
                if end is not None and target >= end:
                    break
                stop.wait(max(0, target - time.monotonic_ns()) / 1e9)
        finally:
            self.bus.stop()
        return self.diagnostics()

    def step(self, k: int) -> None:
        """One plant step: apply the command policy, step, send sensor frames when due."""
        sample = self.rx.latest.get("PLC_AO1")
        fresh = sample is not None and time.monotonic() - sample.received <= self.command_timeout
        if fresh and sample is not None:
            self.u = sample.values["CV"]
        elif sample is not None:
            self.counts["command_timeout_steps"] += 1
            if self.on_timeout == "safe":
                self.u = self.safe_u
        try:
            self.outputs = self.plant.step(self.u)
        except ValueError:
            self.counts["plant_rejected_u"] += 1
        self.counts["steps"] += 1
        if k % self.send_every == 0:
            self.send_outputs()

    def send_outputs(self) -> None:
        for name, message in zip(self.plant.outputs, SENSOR_MESSAGES, strict=False):
            value = self.outputs.get(name, math.nan)
            status = 0 if math.isfinite(value) else 1
            frame = self.codec.encode(message, {
                "PV": value if status == 0 else 0.0, "Status": status, "NodeId": self.node_id,
                "AliveCounter": self._alive[message].next()})
            self.counts["sent" if self.bus.send(frame) else "send_failed"] += 1

    def diagnostics(self) -> dict[str, Any]:
        return {"node": dict(self.counts), "rx": dict(self.rx.counts), "u": self.u,
                "bus": self.bus.diagnostics()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``softplc io-node``."""
    parser.add_argument("config", help="io-node YAML (see plc_runtime/io/can/node.py)")
    parser.add_argument("--channel", help="override bus.channel (e.g. ws://127.0.0.1:PORT/)")
    parser.add_argument("--interface", help="override bus.interface")
    parser.add_argument("--speedup", type=float, help="override speedup")
    parser.add_argument("--duration", type=float, help="stop after this many wall seconds")
    parser.add_argument("--seed", type=int, help="override the plant's noise seed")


def load_config(args: argparse.Namespace) -> dict[str, Any]:
    from plc_runtime.config.schema import load_yaml  # bounded: size, UTF-8, depth, aliases

    cfg = load_yaml(args.config) or {}
    if not isinstance(cfg, dict):
        raise config_error(args.config, "must be a YAML mapping")
    cfg = cfg.get("io_node", cfg) if isinstance(cfg.get("io_node"), dict) else cfg
    bus = dict(cfg.get("bus") or {})
    if args.interface:
        bus["interface"] = args.interface
    if args.channel:
        bus["channel"] = args.channel
    if bus:
        cfg["bus"] = bus
    for key in ("speedup", "duration", "seed"):
        if getattr(args, key) is not None:
            cfg[key] = getattr(args, key)
    return cfg


def main(args: argparse.Namespace) -> int:
    """Run the node; 0 after a clean stop, 2 for a bad configuration, 4 if the bus never
    opened.  ``protocol: canopen`` serves the plant as a CiA 401 CANopen module instead
    (``plc_runtime.io.canopen.slave``)."""
    try:
        cfg = load_config(args)
        if cfg.get("protocol", "dbc") not in ("dbc", "canopen"):
            raise config_error(f"{args.config}:protocol", f"must be dbc or canopen, not "
                                                          f"{cfg.get('protocol')!r}")
        if cfg.get("protocol") == "canopen":
            return _run_canopen(cfg, args.config)
        node = IONode(cfg, where=f"{args.config}:",  # keys as file:key.sub, like softplc run
                      base=Path(args.config).resolve().parent)
    except (OSError, ValueError, yaml.YAMLError) as exc:  # ConfigError is a ValueError
        print(f"{ERROR_PREFIX}{exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    def ready() -> None:
        print(f"io-node: running {node.plant.__class__.__name__} h={node.h} "
              f"speedup={node.speedup} on {node.bus.kwargs} connected={node.bus.connected}",
              flush=True)

    try:
        diag = node.run(stop, on_ready=ready)
    except ValueError as exc:  # python-can cannot open this interface (driver missing)
        print(f"{ERROR_PREFIX}{exc}; exit 4", file=sys.stderr, flush=True)
        return 4
    print(f"io-node: stopped {diag}", flush=True)
    if not node.bus.ever_connected:
        print(f"{ERROR_PREFIX}the bus never opened ({node.bus.last_error}); exit 4",
              file=sys.stderr, flush=True)
        return 4
    return 0


def _run_canopen(cfg: dict[str, Any], where: str) -> int:
    """``protocol: canopen``: the plant as a CiA 401 module; 0 after a clean stop, 2 bad
    configuration, 4 the bus could not be opened."""
    import can

    from plc_runtime.io.canopen.slave import CanopenSlave

    try:
        module = CanopenSlave(cfg, where, base=Path(where).resolve().parent)
    except ValueError as exc:          # ConfigError is a ValueError
        print(f"{ERROR_PREFIX}{exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())

    def ready() -> None:
        print(f"io-node: running {module.plant.__class__.__name__} as CANopen node "
              f"{module.node_id} ({module.eds.name}) h={module.h} speedup={module.speedup} "
              f"on {module.bus}", flush=True)

    try:
        diag = module.run(stop, on_ready=ready)
    except (OSError, can.CanError) as exc:
        print(f"{ERROR_PREFIX}the bus could not be opened: {type(exc).__name__}: {exc}; "
              "exit 4", file=sys.stderr, flush=True)
        return 4
    print(f"io-node: stopped {diag}", flush=True)
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m plc_runtime.io.can.node")
    add_arguments(_parser)
    sys.exit(main(_parser.parse_args()))


__all__ = ["IO_NODE", "NODE_KEYS", "SENSOR_MESSAGES", "IONode", "add_arguments", "load_config",
           "main"]
