"""CanIO: an IODriver binding process-image variables to DBC signals on a python-can bus.

Receive side (the bus's receive thread): each frame is decoded and validated (identifier,
length, checksum, sender node id, alive counter, finite value, node status); a valid frame
replaces the newest sample of its message by one reference assignment, an invalid one is only
counted per kind (``unknown_id``, ``bad_dlc``, ``bad_checksum``, ``repeated_alive``,
``wrong_node``, ``bad_value``, ``node_fault``...) and never applied.

Scan side: ``latch_inputs`` copies the newest samples into the image.  An input without a
valid frame within its ``timeout`` (seconds, monotonic wall clock) is stale: its image value
is held and the sensor-fault BOOL (``sensor_fault``, configurable) is True until fresh frames
arrive; a lost bus connection makes every input stale.  Lost I/O is loud: a bus connection
that breaks, or an input message that was fresh and stops, is one WARNING at once naming the
driver, the bus, the node, what was lost and when, and an event in ``io_lost`` (``softplc
run`` exits 4).  ``publish_outputs`` sends each output
frame every scan with the next alive counter.  Parameter downloads (``PARAM_DOWNLOAD``) are
accepted only from configured node ids, inside configured ranges, and a mode request only if
``allow_mode`` is true; accepted ones go to image variables and ``poll_downloads()``.

Configuration (``params`` of a driver of type ``can_io``)::

    bus: {interface: virtual, channel: softplc}   # passed to can.Bus
    dbc: softplc.dbc    # optional, the shipped file by default; relative to the config file
    node_id: 1            # the I/O node whose frames are accepted
    plc_node_id: 0        # NodeId written into our frames
    inputs:  [{var: y, message: IO_AI1, signal: PV, timeout: 0.5}]
    outputs: [{var: u, message: PLC_AO1, signal: CV}]
    sensor_fault: sensor_fault
    safe_on_fault: false  # true: send the outputs' declared safe values while faulted
    reconnect: {initial: 0.1, max: 5.0}
    downloads: {allowed_nodes: [2], allow_mode: false,
                ranges: {K: [0, 100], Ti: [0.001, 10000], Td: [0, 1000], b: [0, 1]},
                image: {K: dl_K, Ti: dl_Ti, Td: dl_Td, b: dl_b, MODE: dl_mode, new: dl_new}}
    system: {io_node: io_node_double_tank.yaml,   # optional: start the bus server and
             server_url: null, speedup: 20,       # the I/O node at open (or connect to a
             logs: can_logs}                      # running server); stopped at close

With ``system`` the driver owns a multi-process set-up on this machine
(``plc_runtime.io.can.system.run_can_system``: python-can-remote on 127.0.0.1 and
``softplc io-node``); ``bus`` is then taken from it.  Paths are relative to the
configuration file; ``logs`` holds the processes' output.
"""

from __future__ import annotations

import datetime
import logging
import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from plc_runtime.config.schema import ConfigError, key_path
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import IODriver
from plc_runtime.io.can.bus import ManagedBus, register_bus, unregister_bus
from plc_runtime.io.can.codec import (
    MODES,
    PARAM_ID,
    PARAMS,
    AliveCounter,
    AliveTracker,
    FrameCodec,
    FrameError,
)
from plc_runtime.io.can.settings import (  # noqa: E402  (re-exported for callers)
    CanIOSettings,
    InputSpec,
    OutputSpec,
    parse_can_io,
)

LOG = logging.getLogger(__name__)


def config_error(where: str, reason: str) -> ConfigError:
    """A configuration error naming the key path ``where`` and the reason."""
    return ConfigError(f"{where.rstrip(':')}: {reason}")


@dataclass(frozen=True)
class Sample:
    """The newest valid value of one received message (replaced whole, never mutated)."""

    values: dict[str, float]
    received: float          # clock() when accepted
    status: int


@dataclass(frozen=True)
class Download:
    """An accepted parameter download: ``param`` in K, Ti, Td, b, MODE."""

    param: str
    value: float | str
    node: int
    received: float


_Input = InputSpec
_Output = OutputSpec


class RxFilter:
    """Validation shared by CanIO and the I/O node: frame -> newest Sample per message."""

    def __init__(self, codec: FrameCodec, messages: set[str], node_id: int,
                 clock: Callable[[], float] = time.monotonic,
                 plausible: dict[tuple[str, str], tuple[float, float]] | None = None) -> None:
        self.codec = codec
        self.messages = messages
        #: (message, signal) -> (low, high): a value outside is counted, never applied
        self.plausible = dict(plausible or {})
        self.node_id = int(node_id)
        self.clock = clock
        self.latest: dict[str, Sample | None] = {m: None for m in messages}
        self.counts: Counter[str] = Counter()
        self._alive = AliveTracker()
        self.extra: Callable[[Any], None] | None = None   # handler for other known frames

    def on_message(self, frame: can.Message) -> None:
        try:
            dec = self.codec.decode(frame)
        except FrameError as exc:
            self.counts[exc.kind] += 1
            return
        if dec.name not in self.messages:
            if self.extra is not None:
                self.extra(dec)
            else:
                self.counts["ignored"] += 1
            return
        sig = dec.signals
        if int(sig.get("NodeId", self.node_id)) != self.node_id:
            self.counts["wrong_node"] += 1
            return
        if "AliveCounter" in sig:
            stale = self._alive.check(dec.name, int(sig["AliveCounter"]))
            if stale is not None:
                self.counts[stale] += 1     # repeated_alive / stale_alive
                return
        values = {k: float(v) for k, v in sig.items()
                  if k not in ("NodeId", "AliveCounter", "Checksum", "Status")}
        if not all(math.isfinite(v) for v in values.values()):
            self.counts["bad_value"] += 1
            return
        if not self._plausible(dec.name, values):
            self.counts["implausible"] += 1
            return
        status = int(sig.get("Status", 0))
        if status & 1:
            self.counts["node_fault"] += 1
            return
        self.latest[dec.name] = Sample(values, self.clock(), status)   # one reference store
        self.counts["valid"] += 1

    def _plausible(self, message: str, values: dict[str, float]) -> bool:
        for name, value in values.items():
            low, high = self.plausible.get((message, name), (-math.inf, math.inf))
            if not low <= value <= high:
                return False
        return True

    @property
    def alive_gaps(self) -> int:
        return self._alive.gaps


class CanIO(IODriver):
    """Process-image driver over CAN (see the module docstring for the configuration)."""

    def __init__(self, params: dict[str, Any], where: str = "can_io", *,
                 clock: Callable[[], float] = time.monotonic,
                 bus: ManagedBus | None = None) -> None:
        self.where = where
        self.clock = clock
        self._configure(parse_can_io(params, where))
        self.system: Any = None
        self.bus = bus
        if self.bus is None and self.system_params is None:
            self.bus = self._make_bus(self._bus_config)
        self._init_state()
        if self.bus is not None:
            self.bus.add_listener(self.rx.on_message)
            if self.bus.on_lost is None:
                self.bus.on_lost = self._bus_lost

    def _configure(self, cfg: CanIOSettings) -> None:
        """Take over the checked settings (``plc_runtime.io.can.settings``)."""
        self.settings = cfg
        self.name = cfg.name
        self.codec = cfg.codec
        self.node_id, self.plc_node_id = cfg.node_id, cfg.plc_node_id
        self.inputs, self.outputs = cfg.inputs, cfg.outputs
        self.sensor_fault, self.safe_on_fault = cfg.sensor_fault, cfg.safe_on_fault
        self._backoff = cfg.backoff
        self._bus_config = cfg.bus
        self.system_params = cfg.system
        self.dl_nodes, self.dl_allow_mode = cfg.downloads.nodes, cfg.downloads.allow_mode
        self.dl_ranges, self.dl_image = cfg.downloads.ranges, cfg.downloads.image

    def _init_state(self) -> None:
        """Receive filter, alive counters, download queue and staleness bookkeeping."""
        plausible = {(i.message, i.signal): i.plausible for i in self.inputs}
        self.rx = RxFilter(self.codec, {i.message for i in self.inputs}, self.node_id,
                           self.clock, plausible)
        self.rx.extra = self._on_other
        self._alive = {m: AliveCounter() for m in {o.message for o in self.outputs}}
        self._tx_counts: Counter[str] = Counter()
        self._dl_queue: queue.SimpleQueue[Download] = queue.SimpleQueue()
        self._dl_pending: list[Download] = []
        self._dl_alive = AliveTracker()
        self._stale: dict[str, bool] = {i.var: True for i in self.inputs}
        self._stale_scans = 0
        self.io_lost: list[str] = []
        self._lost_lock = threading.Lock()
        self._now = 0.0
        self._declared = False

    def _make_bus(self, bus_config: Any) -> ManagedBus:
        return ManagedBus(bus_config, name=self.name, backoff_initial=self._backoff[0],
                          backoff_max=self._backoff[1], on_lost=self._bus_lost)

    def _bus_text(self) -> str:
        kw = self.bus.kwargs if self.bus is not None else {}
        return f"{kw.get('interface')}:{kw.get('channel')}"

    def _lost(self, what: str) -> None:
        """One I/O-lost event: a WARNING at once and an entry of ``io_lost``."""
        wall = datetime.datetime.now(datetime.UTC).strftime("%H:%M:%S UTC")
        text = f"bus {self._bus_text()}: {what} at t={self._now:.1f} s ({wall})"
        LOG.warning("%s: %s", self.name, text)
        with self._lost_lock:
            self.io_lost.append(text)

    def _bus_lost(self, reason: str) -> None:
        """The bus connection broke (the bus's receive thread): every input stale."""
        self._lost(f"connection lost ({reason}); node {self.node_id}'s inputs held (sensor "
                   "fault), reconnecting")

    # --- IODriver -------------------------------------------------------------------
    def open(self) -> None:
        """Start the processes of ``system`` (if configured) and the bus; if this fails,
        whatever it started is stopped again (the executor closes only opened drivers)."""
        if self.system_params is not None and self.bus is None:
            from plc_runtime.io.can.system import run_can_system

            sp = self.system_params
            args = ["--speedup", str(float(sp["speedup"]))] if sp.get("speedup") else []
            self.system = run_can_system(sp["io_node"], sp.get("logs", "can_logs"),
                                         server_url=sp.get("server_url"), node_args=args,
                                         install_signal_handlers=False)
            try:
                self.bus = self._make_bus(self.system.bus_config)
            except BaseException:
                self.close()
                raise
            self.bus.add_listener(self.rx.on_message)
        bus = self.bus
        assert bus is not None  # given, made in __init__, or made above for the system
        try:
            bus.start()
        except BaseException:
            self.close()
            raise
        register_bus(bus.kwargs)

    def required_variables(self) -> list[ImageVar]:
        """Image variables this driver reads/writes (declared on first latch if missing)."""
        out = [ImageVar(i.var, "REAL", 0.0, "input") for i in self.inputs]
        out.append(ImageVar(self.sensor_fault, "BOOL", True, "input"))
        out += [ImageVar(o.var, "REAL", 0.0, "output", safe=0.0) for o in self.outputs]
        for key, var in self.dl_image.items():
            kind = "BOOL" if key == "new" else ("INT" if key == "MODE" else "REAL")
            out.append(ImageVar(var, kind, False if kind == "BOOL" else 0, "input"))
        return out

    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        if not self._declared:
            for var in self.required_variables():
                if var.name not in image:
                    image.declare(var)
            self._declared = True
        t = self.clock()
        self._now = now
        assert self.bus is not None  # opened
        connected = self.bus.connected
        fault = False
        for inp in self.inputs:
            sample = self.rx.latest.get(inp.message)
            fresh = connected and sample is not None and t - sample.received <= inp.timeout
            if fresh and sample is not None:
                image[inp.var] = sample.values[inp.signal]
            else:
                fault = True   # the image keeps the last value (held)
                if connected and not self._stale[inp.var] and sample is not None:
                    self._lost(f"node {self.node_id} message {inp.message} ({inp.var}) "
                               f"lost: no valid frame for {t - sample.received:.2f} s "
                               f"(timeout {inp.timeout:g} s); input held (sensor fault)")
            self._stale[inp.var] = not fresh
        if fault:
            self._stale_scans += 1
        image[self.sensor_fault] = fault
        self._latch_downloads(image)

    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        faulted = bool(image.get(self.sensor_fault, False))
        frames: dict[str, dict[str, Any]] = {}
        for out in self.outputs:
            value = float(image[out.var])
            status = 0
            decl = image.declaration(out.var)
            if (self.safe_on_fault and faulted) or not math.isfinite(value):
                if not math.isfinite(value):
                    self._tx_counts["bad_output"] += 1
                value = float(decl.safe) if decl.safe is not None else 0.0
                status = 1
            sig = frames.setdefault(out.message, {"Status": 0})
            sig[out.signal] = value
            sig["Status"] |= status
        for message, sig in frames.items():
            sig["NodeId"] = self.plc_node_id
            sig["AliveCounter"] = self._alive[message].next()
            try:
                frame = self.codec.encode(message, sig)
            except ValueError:
                self._tx_counts["encode_error"] += 1
                continue
            if self.bus is not None and self.bus.send(frame):
                self._tx_counts["sent"] += 1
            else:
                self._tx_counts["send_failed"] += 1

    def close(self) -> None:
        if self.bus is not None:
            unregister_bus(self.bus.kwargs)
            self.bus.stop()
        if self.system is not None:
            self.system.stop()  # every process the driver started
            self.system = None

    def diagnostics(self) -> dict[str, Any]:
        return {"rx": dict(self.rx.counts), "alive_gaps": self.rx.alive_gaps,
                "tx": dict(self._tx_counts), "stale": dict(self._stale),
                "stale_scans": self._stale_scans,
                "bus": self.bus.diagnostics() if self.bus is not None else {},
                **self.io_health()}

    def describe(self) -> str:
        """One line for ``softplc check``: what a run opens and binds."""
        where = (f"starts the bus server and io-node {self.system_params['io_node']}"
                 if self.system_params else f"bus {self._bus_config or 'virtual:softplc'}")
        ins = ", ".join(f"{i.var}<-{i.message}.{i.signal}" for i in self.inputs) or "none"
        outs = ", ".join(f"{o.var}->{o.message}.{o.signal}" for o in self.outputs) or "none"
        return (f"can_io {self.name}: {where}, DBC {self.codec.path}, node {self.node_id}; "
                f"inputs {ins}; outputs {outs}")

    def io_health(self) -> dict[str, Any]:
        """``io_up``: the bus opened and (with inputs) a valid input frame arrived;
        ``io_summary``: what went wrong, empty if nothing did (read by ``softplc run``)."""
        bus = self.bus.diagnostics() if self.bus is not None else {}
        valid = self.rx.counts.get("valid", 0)
        up = bool(bus.get("ever_connected")) and (valid > 0 or not self.inputs)
        problems = []
        if not bus.get("ever_connected"):
            problems.append(f"bus {bus.get('interface')}:{bus.get('channel')} never opened "
                            f"({bus.get('last_error') or 'no connection'})")
        elif self.inputs and not valid:
            problems.append("no valid input frame received")
        if bus.get("disconnects"):
            problems.append(f"bus lost {bus['disconnects']} time(s)")
        if self._stale_scans:
            problems.append(f"inputs stale in {self._stale_scans} scan(s)")
        rejected = {k: v for k, v in self.rx.counts.items() if k not in ("valid", "ignored")}
        if rejected:
            problems.append("rejected frames " + ", ".join(f"{k}={v}" for k, v in
                                                           sorted(rejected.items())))
        return {"io_up": up, "io_lost": list(self.io_lost), "io_summary": "; ".join(problems)}

    # --- downloads --------------------------------------------------------------------
    def poll_downloads(self) -> list[Download]:
        """Downloads accepted since the last call (latched at scan start)."""
        out, self._dl_pending = self._dl_pending, []
        return out

    def _latch_downloads(self, image: ProcessImage) -> None:
        new = False
        while True:
            try:
                dl = self._dl_queue.get_nowait()
            except queue.Empty:
                break
            new = True
            self._dl_pending.append(dl)
            var = self.dl_image.get(dl.param)
            if var is not None:
                image[var] = MODES.index(dl.value) if dl.param == "MODE" else dl.value
        if "new" in self.dl_image:
            image[self.dl_image["new"]] = new

    def _on_other(self, dec: Any) -> None:
        if dec.name != "PARAM_DOWNLOAD":
            self.rx.counts["ignored"] += 1
            return
        counts = self.rx.counts
        sig = dec.signals
        node = int(sig["NodeId"])
        if node not in self.dl_nodes:
            counts["download_wrong_node"] += 1
            return
        stale = self._dl_alive.check(("dl", node), int(sig["AliveCounter"]))
        if stale is not None:
            counts[stale] += 1
            return
        param = PARAMS.get(int(sig["ParamId"]))
        value = float(sig["Value"])
        if param is None:
            counts["download_bad_param"] += 1
            return
        if param == "MODE":
            if not self.dl_allow_mode:
                counts["download_mode_denied"] += 1
                return
            if not (value.is_integer() and 0 <= value < len(MODES)):
                counts["download_out_of_range"] += 1
                return
            self._dl_queue.put(Download(param, MODES[int(value)], node, self.clock()))
        else:
            low, high = self.dl_ranges[param]
            if not (math.isfinite(value) and low <= value <= high):
                counts["download_out_of_range"] += 1
                return
            self._dl_queue.put(Download(param, value, node, self.clock()))
        counts["download_accepted"] += 1


def encode_download(codec: FrameCodec, param: str, value: float, node: int,
                    alive: int) -> can.Message:
    """A PARAM_DOWNLOAD frame (for tools and tests); MODE takes a mode name or its index."""
    if param == "MODE" and isinstance(value, str):
        value = MODES.index(value)
    return codec.encode("PARAM_DOWNLOAD", {"ParamId": PARAM_ID[param], "Value": float(value),
                                           "NodeId": node, "AliveCounter": alive})


def make_can_io(params: dict[str, Any], where: str, build: Any = None) -> CanIO:
    """Registry factory for driver type ``can_io`` (``dbc`` and the ``system`` paths
    resolved from the configuration file's directory)."""
    if build is not None and isinstance(params.get("dbc"), str):
        params = {**params, "dbc": str(build.resolve(params["dbc"]))}
    system = params.get("system")
    if build is not None and isinstance(system, dict):
        system = dict(system)
        for key in ("io_node", "logs"):
            if isinstance(system.get(key), str):
                system[key] = str(build.resolve(system[key]))
        if "logs" not in system and getattr(build.runtime, "out", None):
            system["logs"] = str(Path(build.runtime.out) / "can")
        params = {**params, "system": system}
    return CanIO(params, where)


def _int(params: dict[str, Any], key: str, default: int, where: str) -> int:
    """A 4-bit node id (used by the I/O node's configuration)."""
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 15:
        raise config_error(key_path(where, key), f"must be an integer 0..15, not {value!r}")
    return value


__all__ = ["config_error", "Sample", "Download", "RxFilter", "CanIO", "encode_download",
           "make_can_io"]
