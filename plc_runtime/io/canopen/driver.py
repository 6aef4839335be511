"""CanopenIO: the runtime as CANopen NMT master over CiA 401 I/O modules (``canopen``).

Start-up (``open``): the bus (``bus:``, or the bus server and I/O node of ``system:``), a
``canopen.Network`` on it, one ``RemoteNode`` per module from its EDS (or DCF), then for
each module the commissioning, all by SDO with read-back:

1. NMT pre-operational;
2. identity: device type 0x1000, vendor-id and product code 0x1018:1/2 read from the module
   and compared with its EDS (revision and serial number go to the diagnostics); another
   module at that node id is not commissioned (loud, ``io_up`` false);
3. a DCF's values and the ``sdo_init`` list, written by ``RemoteNode.load_configuration``
   (the library's own configuration loading) and read back;
4. fail-safe: producer heartbeat 0x1017, consumer heartbeat 0x1016 (a free or the
   runtime's entry: ``master_id << 16 | consumer_ms``), error behaviour 0x1029:1, and per
   output channel error mode 0x6443 = 1 and error value 0x6444 = the output's safe value
   (the image variable's ``safe``, scaled to raw units); each read back and compared;
5. PDOs: ``pdo: configure`` maps TPDO1 <- 0x6401 (the input channels) and RPDO1 -> 0x6411
   (the output channels), synchronous (transmission type 1); ``as_configured`` reads the
   module's own mapping by SDO and checks the configured channels are in it;
6. NMT start (operational).

A module that does not answer within ``boot_timeout`` is loud (a WARNING at once) and
retried in the background; the run goes on with its inputs stale, and ``io_up`` is false if
it never came up (exit 4).  A bus that cannot be opened (no adapter, no server) is the same:
one WARNING naming the driver and the bus, retried every ``RETRY_S``, exit 4.

Liveness is the scan: ``publish_outputs`` (called by the scan, after the programs) sends the
outputs (RPDO1), SYNC, and every ``master_ms`` the runtime's own heartbeat (0x700 +
``master_id``, state operational).  No thread produces it, so a scan that stops (a hang, a
crash, SIGKILL, SIGSTOP) stops the heartbeat, and every module drives its outputs to their
error values after ``consumer_ms``.

Each scan: ``latch_inputs`` copies the newest TPDO of each module into the image, scaled
from INTEGER16 to engineering units, if it is fresh (received within the input's
``timeout``), the module's heartbeat is fresh (within ``heartbeat.timeout``) and says
operational, and the channel has no active EMCY; otherwise the value is held and
``sensor_fault`` is True (the documented safe reaction: the PID holds, a running experiment
aborts).  A TPDO outside the input's ``range`` is counted ``implausible`` and not applied.
A scan without a new TPDO from an operational module counts ``missed_pdo``.

Lost I/O is loud: a module that was up and whose heartbeat stops, that reports boot-up,
pre-operational or stopped, that signals it lost the runtime's heartbeat (EMCY 0x8130), or a
bus that goes away: one WARNING at once naming the driver, the bus, the node, what was lost
and when (task time and UTC), the event in ``diagnostics()["io_lost"]`` (``softplc run``
exits 4), and the module's real state in ``diagnostics()["nodes"]``.  A module that reports
boot-up, pre-operational or stopped is commissioned again in the background (control
resumes bumplessly: the PID held its output while faulted); a lost bus is reopened every
``RETRY_S`` and its modules commissioned again.

EMCY: every emergency is logged at once (code, its meaning, error register).  Byte 0 of the
manufacturer field names the channel and bytes 1-2 the object (0x6401 input, 0x6411
output; 0: input): an input channel with an active EMCY is faulted (held, sensor fault)
until the module's error reset (code 0x0000).

Shutdown: the executor's last ``publish_outputs`` (the safe outputs, after the last scan:
a publish with no ``latch_inputs`` before it) sends the safe RPDOs and SYNC and then the
NMT command of ``at_stop`` (stopped or pre-operational) to every commissioned module, so
the modules apply their error values at once, before the programs close (their reports may
take longer than the modules' consumer time); ``close`` sends it if that publish did not
happen, then closes the bus.
"""

from __future__ import annotations

import datetime
import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import can
import canopen

from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import IODriver
from plc_runtime.io.can.bus import ReceiveErrors, bus_kwargs
from plc_runtime.io.canopen.network import disconnect_quietly
from plc_runtime.io.canopen.settings import (
    CanopenSettings,
    ChannelSpec,
    NodeSpec,
    parse_canopen_io,
)

LOG = logging.getLogger(__name__)

AI, AO = 0x6401, 0x6411
OPERATIONAL, PRE_OPERATIONAL, STOPPED, BOOT_UP = 5, 0x7F, 4, 0
STATE_NAMES = {0: "BOOT-UP", 4: "STOPPED", 5: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}
EMCY_HEARTBEAT = 0x8130
RETRY_S = 1.0
SEND_FAILURES_LOST = 5
#: Errors that mean the bus configuration itself is wrong (raised at open, not retried).
_CONFIG_ERRORS = (can.CanInterfaceNotImplementedError, ImportError, TypeError)
_COMMISSION_ERRORS = (canopen.SdoCommunicationError, canopen.SdoAbortedError, OSError,
                      can.CanError, ValueError, KeyError)


class IdentityError(ValueError):
    """The module at a node id is not the one its EDS describes."""


@dataclass
class _Module:
    """Run-time state of one I/O module (written by the network's receive thread as
    single reference stores; read by the scan)."""

    spec: NodeSpec
    node: Any = None
    latest: tuple[dict[int, int], float] | None = None
    last_hb: float | None = None
    hb_state: int | None = None
    commissioned: bool = False
    needs: bool = True
    up: bool = False                  # alive in the last scan (a loss is up -> not alive)
    latched: float | None = None      # receive time of the TPDO the last scan used
    counts: Counter[str] = field(default_factory=Counter)
    last_emcy: str = ""
    last_error: str = ""
    lost: str = ""                    # what was lost, while it is
    emcy_faults: dict[int, str] = field(default_factory=dict)   # input channel -> EMCY
    lost_master_hb: bool = False      # EMCY 0x8130 received: it lost our heartbeat
    identity: dict[str, int] = field(default_factory=dict)
    commissioned_at: float = -math.inf


class CanopenIO(IODriver):
    """Process-image driver over CANopen CiA 401 modules (see the module docstring)."""

    def __init__(self, params: dict[str, Any], where: str = "canopen_io", *,
                 base: Path | None = None, clock: Callable[[], float] = time.monotonic,
                 network: canopen.Network | None = None,
                 image: ProcessImage | None = None) -> None:
        self.where = where
        self.cfg: CanopenSettings = parse_canopen_io(params, where, base)
        self.name = self.cfg.name
        self.clock = clock
        self.network = network
        self._own_network = network is None
        self._image = image
        self.system: Any = None
        self.modules = [_Module(spec) for spec in self.cfg.nodes]
        self.counts: Counter[str] = Counter()
        self.io_lost: list[str] = []
        self._lock = threading.Lock()
        self._bus_text = ""
        self._bus_up = False
        self._bus_error = ""
        self._ever_connected = network is not None
        self._now = 0.0                    # task time of the last scan
        self._next_hb = 0.0
        self._send_failures = 0           # consecutive failed sends (5: the bus is lost)
        self._latched = False             # latch_inputs since the last publish_outputs
        self._stopped_modules = False     # at_stop sent: the run is over
        self._settle_s = 2.0 * self.cfg.producer_ms / 1000.0
        self._stale_scans = 0
        self._declared = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._warned: set[int] = set()

    # --- start-up -----------------------------------------------------------------------
    def open(self) -> None:
        try:
            self._start_system()
            if self.network is None:
                self._connect()
            else:
                self._attach(self.network)
            if self.network is not None:
                self._commission_all(time.monotonic() + self.cfg.boot_timeout)
        except BaseException:
            self.close()
            raise
        self._thread = threading.Thread(target=self._supervise, name=f"{self.name}-nmt",
                                        daemon=True)
        self._thread.start()

    def _start_system(self) -> None:
        bus = self.cfg.bus
        if self.cfg.system is not None:
            from plc_runtime.io.can.system import run_can_system

            sp = self.cfg.system
            args = ["--speedup", str(float(sp["speedup"]))] if sp.get("speedup") else []
            self.system = run_can_system(sp["io_node"], sp.get("logs", "can_logs"),
                                         server_url=sp.get("server_url"), node_args=args,
                                         install_signal_handlers=False)
            bus = self.system.bus_config
        self._bus_kwargs = bus_kwargs(bus)
        self._bus_text = f"{self._bus_kwargs['interface']}:{self._bus_kwargs['channel']}"

    def _connect(self) -> bool:
        """Open the bus; a wrong interface raises, an absent adapter or server is loud and
        retried (False)."""
        network = canopen.Network()
        try:
            network.connect(**self._bus_kwargs)
        except _CONFIG_ERRORS as exc:
            raise ValueError(f"{self.name}: bus {self._bus_text}: {exc}") from exc
        except Exception as exc:  # noqa: BLE001 - no adapter, no server: retried
            if not self._bus_error:
                LOG.warning("%s: cannot open bus %s: %r; retrying every %g s, inputs stale "
                            "until it opens", self.name, self._bus_text, exc, RETRY_S)
            self._bus_error = f"{type(exc).__name__}: {exc}"
            self.counts["connect_failed"] += 1
            return False
        if self._ever_connected:
            LOG.warning("%s: bus %s open again; commissioning its modules", self.name,
                        self._bus_text)
        self._attach(network)
        return True

    def _attach(self, network: canopen.Network) -> None:
        if network.notifier is not None:      # a dead bus: an event, not a thread traceback
            network.notifier.add_listener(ReceiveErrors(
                lambda exc: self._bus_lost(f"receive: {type(exc).__name__}: {exc}")))
        for mod in self.modules:
            self._add_node(network, mod)
        self.network = network
        self._bus_up, self._bus_error, self._ever_connected = True, "", True
        self.counts["connects"] += 1

    def _add_node(self, network: canopen.Network, mod: _Module) -> None:
        node = canopen.RemoteNode(mod.spec.node_id, str(mod.spec.eds))
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = self.cfg.sdo_timeout
        node.nmt.add_heartbeat_callback(partial(self._on_heartbeat, mod))
        node.emcy.add_callback(partial(self._on_emcy, mod))
        node.tpdo[1].add_callback(lambda pdo, m=mod: self._on_tpdo(m, pdo))
        mod.node, mod.commissioned, mod.needs = node, False, True

    def _commission_all(self, deadline: float) -> None:
        """Commission every module, retrying one that does not answer until ``deadline``."""
        for mod in self.modules:
            while not self._commission(mod) and time.monotonic() < deadline:
                if mod.last_error.startswith("identity"):
                    break
                time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))

    def _commission(self, mod: _Module) -> bool:
        """Commission one module (see the module docstring); False (loud) on failure."""
        node, nid = mod.node, mod.spec.node_id
        try:
            node.nmt.state = "PRE-OPERATIONAL"
            self._check_identity(mod)
            if mod.spec.dcf or mod.spec.sdo_init:
                self._load_configuration(mod)
            self._write_failsafe(mod)
            if self.cfg.configure_pdo:
                self._map_pdos(mod)
            else:
                node.tpdo.read(from_od=False)       # the module's own mapping, by SDO
                node.rpdo.read(from_od=False)
                self._check_mapping(mod)
            mod.emcy_faults.clear()
            mod.lost_master_hb = False
            node.nmt.state = "OPERATIONAL"
        except _COMMISSION_ERRORS as exc:
            mod.counts["commission_failed"] += 1
            identity = isinstance(exc, IdentityError)
            mod.last_error = (f"identity: {exc}" if identity
                              else f"{type(exc).__name__}: {exc}")
            if nid not in self._warned:
                self._warned.add(nid)
                what = ("is not the module of its EDS" if identity else "does not answer")
                LOG.warning("%s: bus %s: CANopen node %d %s (%s); not commissioned, retrying "
                            "every %g s, its inputs stale", self.name, self._bus_text, nid,
                            what, mod.last_error, RETRY_S)
            return False
        mod.counts["commissionings"] += 1
        mod.commissioned_at = time.monotonic()
        mod.commissioned, mod.needs, mod.last_error = True, False, ""
        if nid in self._warned:
            LOG.warning("%s: bus %s: CANopen node %d commissioned again", self.name,
                        self._bus_text, nid)
            self._warned.discard(nid)
        return True

    def _check_identity(self, mod: _Module) -> None:
        """0x1000 and 0x1018:1/2 of the module against its EDS; all of 0x1018 recorded."""
        node, od = mod.node, mod.node.object_dictionary
        found = {"device_type": int(node.sdo[0x1000].raw)}
        for sub, key in ((1, "vendor_id"), (2, "product_code"), (3, "revision"),
                         (4, "serial")):
            if sub in od[0x1018]:
                found[key] = int(node.sdo[0x1018][sub].raw)
        mod.identity = found
        expected: dict[str, Any] = {"device_type": od[0x1000].default,
                    "vendor_id": od[0x1018][1].default if 1 in od[0x1018] else None,
                    "product_code": od[0x1018][2].default if 2 in od[0x1018] else None}
        wrong = [f"{key} 0x{found.get(key, 0):08X} (EDS 0x{int(want):08X})"
                 for key, want in expected.items()
                 if want is not None and found.get(key) != int(want)]
        if wrong:
            raise IdentityError(f"node {mod.spec.node_id} ({mod.spec.eds.name}): "
                                + ", ".join(wrong))

    def _load_configuration(self, mod: _Module) -> None:
        """A DCF's values and the ``sdo_init`` list through canopen's configuration
        loading, then read back."""
        node, od = mod.node, mod.node.object_dictionary
        for index, sub, value in mod.spec.sdo_init:
            obj = od[index]
            (obj if isinstance(obj, canopen.objectdictionary.ODVariable)
             else obj[sub]).value = value
        node.load_configuration()
        for obj in _configured(od):
            whole = isinstance(od[obj.index], canopen.objectdictionary.ODVariable)
            var = node.sdo[obj.index] if whole else node.sdo[obj.index][obj.subindex]
            got = var.raw
            if got != obj.value:
                raise ValueError(f"node {mod.spec.node_id}: 0x{obj.index:04X}:{obj.subindex} "
                                 f"reads back {got!r}, configured {obj.value!r}")
        mod.counts["configuration_loaded"] += 1

    def _write_failsafe(self, mod: _Module) -> None:
        """Heartbeats, error behaviour and output error values, each read back."""
        node = mod.node
        writes = [(0x1017, None, self.cfg.producer_ms),
                  (0x1016, self._consumer_entry(mod),
                   (self.cfg.master_id << 16) | self.cfg.consumer_ms),
                  (0x1029, 1, self.cfg.error_behaviour)]
        for ch in mod.spec.outputs:
            raw, _ = ch.scale.to_raw(self._safe_value(ch))
            writes += [(0x6443, ch.channel, 1), (0x6444, ch.channel, raw)]
        for index, sub, value in writes:
            var = node.sdo[index] if sub is None else node.sdo[index][sub]
            var.raw = value
            got = var.raw
            if got != value:
                where = f"0x{index:04X}" + ("" if sub is None else f":{sub}")
                raise ValueError(f"node {mod.spec.node_id}: {where} reads back {got}, "
                                 f"wrote {value}")

    def _consumer_entry(self, mod: _Module) -> int:
        """The 0x1016 sub-index for the runtime: the one already watching ``master_id``,
        else the first unused one."""
        node = mod.node
        count = int(node.sdo[0x1016][0].raw)
        free = None
        for sub in range(1, count + 1):
            value = int(node.sdo[0x1016][sub].raw)
            producer = (value >> 16) & 0xFF
            if producer == self.cfg.master_id:
                return sub
            if free is None and (producer == 0 or value & 0xFFFF == 0):
                free = sub
        if free is None:
            raise ValueError(f"node {mod.spec.node_id}: every consumer heartbeat entry "
                             f"0x1016:1..{count} watches another node")
        return free

    def _safe_value(self, ch: ChannelSpec) -> float:
        image = self._image
        if image is not None and ch.var in image:
            safe = image.declaration(ch.var).safe
            if safe is not None:
                return float(safe)
        return ch.safe

    def _map_pdos(self, mod: _Module) -> None:
        node, nid = mod.node, mod.spec.node_id
        network = node.network
        for pdo, index, chans, cob in ((node.tpdo[1], AI, mod.spec.inputs, 0x180),
                                       (node.rpdo[1], AO, mod.spec.outputs, 0x200)):
            try:
                network.unsubscribe(cob + nid)
            except KeyError:
                pass
            pdo.clear()
            for ch in chans:
                pdo.add_variable(index, ch.channel)
            pdo.cob_id = cob + nid
            pdo.trans_type = 1          # synchronous: every SYNC
            pdo.enabled = bool(chans)
            pdo.save()

    def _check_mapping(self, mod: _Module) -> None:
        for pdo, index, chans in ((mod.node.tpdo[1], AI, mod.spec.inputs),
                                  (mod.node.rpdo[1], AO, mod.spec.outputs)):
            mapped = {(v.index, v.subindex) for v in pdo.map}
            for ch in chans:
                if (index, ch.channel) not in mapped:
                    raise ValueError(f"node {mod.spec.node_id}: 0x{index:04X}:{ch.channel} is "
                                     f"not in the module's PDO mapping (pdo: as_configured, "
                                     f"read from the module)")

    # --- supervision (background thread) ---------------------------------------------
    def _supervise(self) -> None:
        """(Re)open a lost bus and (re)commission modules that are down or restarted."""
        while not self._stop.wait(0.05):
            network = self.network
            failure = _bus_failure(network)
            if failure:
                self._bus_lost(failure)
            if network is None or not self._bus_up:
                self._reopen(network)
                continue
            for mod in self.modules:
                if mod.needs and not self._stop.is_set():
                    if not self._commission(mod):
                        self._stop.wait(RETRY_S)

    def _reopen(self, network: canopen.Network | None) -> None:
        if network is not None:
            self.network = None
            threading.Thread(target=disconnect_quietly, args=(network,),
                             daemon=True).start()
        if self._stop.wait(RETRY_S):
            return
        if self._connect():
            self._commission_all(time.monotonic())

    def _bus_lost(self, reason: str) -> None:
        """The bus went away: every module's inputs stale; one WARNING, one event."""
        with self._lock:
            if not self._bus_up:
                return
            self._bus_up = False
            self._bus_error = reason
            self.counts["bus_lost"] += 1
            for mod in self.modules:
                mod.commissioned = False
                mod.needs = True
            nodes = ", ".join(str(m.spec.node_id) for m in self.modules)
            self._lost(f"bus {self._bus_text} lost ({reason}): node(s) {nodes} unreachable; "
                       "inputs held (sensor fault), the modules drive their outputs to their "
                       "error values after their consumer time")

    def _lost(self, what: str) -> None:
        wall = datetime.datetime.now(datetime.UTC).strftime("%H:%M:%S UTC")
        text = f"{what} at t={self._now:.1f} s ({wall})"
        LOG.warning("%s: %s", self.name, text)
        self.io_lost.append(text)

    # --- receive thread ---------------------------------------------------------------
    def _on_heartbeat(self, mod: _Module, state: int) -> None:
        mod.last_hb, mod.hb_state = self.clock(), state
        mod.counts["heartbeats"] += 1
        if self._stop.is_set() or not mod.commissioned:
            return
        if state == PRE_OPERATIONAL and time.monotonic() - mod.commissioned_at < self._settle_s:
            return                   # a heartbeat sent before the module took the NMT start
        if state in (BOOT_UP, PRE_OPERATIONAL, STOPPED):
            mod.counts[{BOOT_UP: "restarts", PRE_OPERATIONAL: "pre_operational",
                        STOPPED: "stopped"}[state]] += 1
            mod.commissioned = False
            mod.needs = True

    def _on_emcy(self, mod: _Module, err: Any) -> None:
        if self._stopped_modules:            # the run is over: the modules went safe
            LOG.info("%s: node %d EMCY 0x%04X after the end of the run", self.name,
                     mod.spec.node_id, err.code)
            return
        mod.counts["emcy"] += 1
        data = bytes(err.data or b"")
        channel = data[0] if data else 0
        obj = int.from_bytes(data[1:3], "little") if len(data) >= 3 else 0
        mod.last_emcy = f"0x{err.code:04X} register 0x{err.register:02X}"
        nid = mod.spec.node_id
        if err.code & 0xFF00 == 0:              # error reset
            mod.emcy_faults.clear()
            LOG.info("%s: bus %s: node %d EMCY error reset", self.name, self._bus_text, nid)
            return
        var = next((c.var for c in mod.spec.inputs if c.channel == channel), None)
        where = ""
        if err.code == EMCY_HEARTBEAT:
            mod.lost_master_hb = True
            whose = ("the runtime's heartbeat" if channel == self.cfg.master_id
                     else f"the heartbeat of node {channel}")
            where = f": it lost {whose} and drove its outputs to their error values"
        elif var is not None and obj in (0, AI):
            mod.emcy_faults[channel] = f"0x{err.code:04X}"
            where = f": input channel {channel} ({var}) faulted, held until the error reset"
        elif channel:
            where = f": channel {channel} of 0x{obj or AI:04X}"
        LOG.warning("%s: bus %s: node %d EMCY 0x%04X (%s), error register 0x%02X%s",
                    self.name, self._bus_text, nid, err.code, err.get_desc() or "unknown",
                    err.register, where)

    def _on_tpdo(self, mod: _Module, pdo: Any) -> None:
        try:
            raw = {v.subindex: int(v.raw) for v in pdo.map if v.index == AI}
        except Exception:  # noqa: BLE001 - a short or malformed PDO is counted, not applied
            mod.counts["bad_pdo"] += 1
            return
        mod.latest = (raw, self.clock())
        mod.counts["rx_pdo"] += 1

    # --- scan side -------------------------------------------------------------------
    def required_variables(self) -> list[ImageVar]:
        out = [ImageVar(c.var, "REAL", 0.0, "input") for m in self.modules
               for c in m.spec.inputs]
        out.append(ImageVar(self.cfg.sensor_fault, "BOOL", True, "input"))
        out += [ImageVar(c.var, "REAL", 0.0, "output", safe=c.safe) for m in self.modules
                for c in m.spec.outputs]
        return out

    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        self._latched = True
        if not self._declared:
            for var in self.required_variables():
                if var.name not in image:
                    image.declare(var)
            self._image = self._image or image
            self._declared = True
        self._now = now
        t = self.clock()
        if self._bus_up:
            failure = _bus_failure(self.network)
            if failure:
                self._bus_lost(failure)
        fault = False
        for mod in self.modules:
            alive = self._module_alive(mod, t)
            if mod.up and not alive:
                self._module_lost(mod, t)
            mod.up = alive
            if alive:
                mod.lost = ""
            fault |= not self._latch_module(mod, image, t, alive)
        if fault:
            self._stale_scans += 1
        image[self.cfg.sensor_fault] = fault

    def _module_alive(self, mod: _Module, t: float) -> bool:
        return (self._bus_up and mod.commissioned and mod.last_hb is not None
                and mod.hb_state == OPERATIONAL and t - mod.last_hb <= self.cfg.heartbeat_timeout)

    def _module_lost(self, mod: _Module, t: float) -> None:
        """A module that was up is not: say what was lost (once per outage)."""
        nid = mod.spec.node_id
        if not self._bus_up:
            mod.lost = "bus lost"
            return                           # the bus loss was reported, naming it
        age = None if mod.last_hb is None else t - mod.last_hb
        if mod.lost_master_hb:
            what = ("lost the runtime's heartbeat (EMCY 0x8130) and drove its outputs to "
                    "their error values")
        elif mod.hb_state in (BOOT_UP, PRE_OPERATIONAL, STOPPED) and not mod.commissioned:
            what = (f"reports {STATE_NAMES[mod.hb_state]} (restarted or stopped); "
                    "commissioning it again")
        else:
            what = (f"heartbeat lost: none for {age:.2f} s (timeout "
                    f"{self.cfg.heartbeat_timeout:g} s)" if age is not None
                    else "heartbeat lost")
        mod.lost = what
        mod.counts["lost"] += 1
        self._lost(f"bus {self._bus_text}: node {nid} {what}; its inputs are held "
                   "(sensor fault)")

    def _latch_module(self, mod: _Module, image: ProcessImage, t: float, alive: bool) -> bool:
        """Copy a module's fresh inputs; False if any is stale (value held)."""
        if not mod.spec.inputs:
            return True
        sample = mod.latest
        if sample is not None and sample[1] == mod.latched:
            if alive:
                mod.counts["missed_pdo"] += 1
        elif sample is not None and not alive:
            mod.counts["not_operational"] += 1
        if not alive or sample is None:
            return False
        mod.latched = sample[1]
        ok = True
        for ch in mod.spec.inputs:
            ok &= self._latch_channel(mod, ch, sample, image, t)
        return ok

    def _latch_channel(self, mod: _Module, ch: ChannelSpec, sample: tuple[dict[int, int], float],
                       image: ProcessImage, t: float) -> bool:
        raw = sample[0].get(ch.channel)
        if raw is None or t - sample[1] > ch.timeout or ch.channel in mod.emcy_faults:
            return False
        value = ch.scale.to_eng(raw)
        low, high = ch.plausible
        if not low <= value <= high:
            mod.counts["implausible"] += 1
            return False
        image[ch.var] = value
        return True

    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        """RPDO1 of each commissioned module, SYNC, and the runtime's heartbeat: the scan's
        own liveness (no thread sends it).  Without a latch before it, the executor's
        end-of-run publish: the modules are stopped (``at_stop``) after it."""
        final, self._latched = not self._latched, False
        faulted = bool(image.get(self.cfg.sensor_fault, False))
        network = self.network
        if network is None or not self._bus_up or self._stopped_modules:
            self.counts["tx_bus_down"] += 1
            return
        for mod in self.modules:
            if mod.spec.outputs and mod.commissioned:
                self._send_outputs(mod, image, faulted)
        if self.cfg.sync:
            self._send(network.sync.transmit, "sync")
        t = time.monotonic()                 # wall time: the modules' consumers are
        if t >= self._next_hb:
            self._next_hb = t + self.cfg.master_ms / 1000.0
            self._send(partial(network.send_message, 0x700 + self.cfg.master_id,
                               bytes([OPERATIONAL])), "heartbeat")
        if final:
            self._stop_modules()

    def _send(self, fn: Callable[[], Any], what: str) -> None:
        try:
            fn()
            self.counts[what] += 1
            self._send_failures = 0
        except Exception as exc:  # noqa: BLE001 - never raise into the scan; the bus is gone
            self.counts[f"{what}_failed"] += 1
            self._send_failures += 1
            if self._send_failures >= SEND_FAILURES_LOST:
                self._bus_lost(f"{self._send_failures} sends failed, the last: "
                               f"{type(exc).__name__}: {exc}")

    def _send_outputs(self, mod: _Module, image: ProcessImage, faulted: bool) -> None:
        pdo = mod.node.rpdo[1]
        by_sub = {v.subindex: v for v in pdo.map if v.index == AO}
        for ch in mod.spec.outputs:
            value = float(image[ch.var])
            if (self.cfg.safe_on_fault and faulted) or not math.isfinite(value):
                if not math.isfinite(value):
                    mod.counts["bad_output"] += 1
                decl = image.declaration(ch.var)
                value = float(decl.safe) if decl.safe is not None else 0.0
            raw, clipped = ch.scale.to_raw(value)
            mod.counts["clipped"] += int(clipped)
            var = by_sub.get(ch.channel)
            if var is not None:
                var.raw = raw
        try:
            pdo.transmit()
            mod.counts["tx_pdo"] += 1
        except Exception:  # noqa: BLE001 - never raise into the scan
            mod.counts["tx_failed"] += 1

    # --- end ---------------------------------------------------------------------------
    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        network = self.network
        self._stop_modules()
        if network is not None and self._own_network:
            disconnect_quietly(network)
            self.network = None
        if self.system is not None:
            self.system.stop()
            self.system = None

    def _stop_modules(self) -> None:
        """The end of the run: NMT ``at_stop`` to every commissioned module (once)."""
        if self._stopped_modules or self.network is None or not self._bus_up:
            return
        self._stopped_modules = True
        self._stop.set()                     # no re-commissioning from here on
        for mod in self.modules:
            if mod.commissioned:
                try:
                    mod.node.nmt.state = self.cfg.at_stop
                    mod.counts["nmt_" + self.cfg.at_stop.lower().replace("-", "_")] += 1
                except Exception:  # noqa: BLE001 - the bus may be gone already
                    mod.counts["nmt_stop_failed"] += 1

    def module_state(self, mod: _Module, t: float) -> str:
        """The module's real state as the master knows it."""
        if mod.counts["commissionings"] == 0:
            return "NOT COMMISSIONED" + (f" ({mod.last_error})" if mod.last_error else "")
        if self._stopped_modules and mod.commissioned and not mod.lost:
            return f"{self.cfg.at_stop} (by the runtime at the end of the run)"
        silent = math.inf if mod.last_hb is None else t - mod.last_hb
        hb_lost = mod.last_hb is not None and silent > self.cfg.heartbeat_timeout
        if not self._bus_up:
            if hb_lost and mod.lost and mod.lost != "bus lost":  # the module went first
                return f"HEARTBEAT LOST ({silent:.1f} s ago; then the bus was lost)"
            return "BUS LOST"
        if hb_lost:
            return f"HEARTBEAT LOST ({silent:.1f} s ago)"
        name = STATE_NAMES.get(mod.hb_state if mod.hb_state is not None else -1, "UNKNOWN")
        return name if mod.commissioned or name != "OPERATIONAL" else "RECOMMISSIONING"

    def diagnostics(self) -> dict[str, Any]:
        t = self.clock()
        nodes = {}
        for mod in self.modules:
            nodes[str(mod.spec.node_id)] = {
                **dict(mod.counts), "state": self.module_state(mod, t),
                "nmt_state": mod.hb_state, "commissioned": mod.commissioned,
                "heartbeat_age_s": None if mod.last_hb is None else round(t - mod.last_hb, 3),
                "identity": dict(mod.identity), "emcy_faults": dict(mod.emcy_faults),
                "last_emcy": mod.last_emcy, "last_error": mod.last_error}
        return {"nodes": nodes, **dict(self.counts), "bus": self._bus_text,
                "bus_up": self._bus_up, "stale_scans": self._stale_scans,
                **self.io_health()}

    def io_health(self) -> dict[str, Any]:
        """``io_up``: the bus opened, every module was commissioned and sent a TPDO at least
        once; ``io_lost``: what was lost during the run (``softplc run`` exits 4)."""
        problems = []
        up = self._ever_connected
        if not up:
            problems.append(f"bus {self._bus_text} never opened ({self._bus_error})")
        for mod in self.modules:
            c = mod.counts
            if not c["commissionings"]:
                up = False
                if self._ever_connected:
                    problems.append(f"node {mod.spec.node_id} never commissioned "
                                    f"({mod.last_error or 'no answer'})")
            elif mod.spec.inputs and not c["rx_pdo"]:
                up = False
                problems.append(f"node {mod.spec.node_id}: no TPDO received")
            for key in ("restarts", "stopped", "missed_pdo", "not_operational", "implausible",
                        "emcy", "bad_pdo", "clipped"):
                if c[key]:
                    problems.append(f"node {mod.spec.node_id} {key}={c[key]}")
        if self._stale_scans:
            problems.append(f"inputs stale in {self._stale_scans} scan(s)")
        return {"io_up": up, "io_lost": list(self.io_lost), "io_summary": "; ".join(problems)}

    def describe(self) -> str:
        where = (f"starts the bus server and io-node {self.cfg.system['io_node']}"
                 if self.cfg.system else f"bus {self.cfg.bus or 'virtual:softplc'}")
        mods = "; ".join(
            f"node {m.spec.node_id} ({m.spec.eds.name}): "
            + ", ".join([f"{c.var}<-0x6401:{c.channel}" for c in m.spec.inputs]
                        + [f"{c.var}->0x6411:{c.channel}" for c in m.spec.outputs])
            for m in self.modules)
        hb = self.cfg
        return (f"canopen_io {self.name}: {where}, pdo "
                f"{'configure' if hb.configure_pdo else 'as_configured'}, module heartbeat "
                f"{hb.producer_ms} ms (timeout {hb.heartbeat_timeout:g} s), runtime heartbeat "
                f"node {hb.master_id} every {hb.master_ms} ms (module consumer time "
                f"{hb.consumer_ms} ms); {mods}")


def _bus_failure(network: canopen.Network | None) -> str:
    """Why the network's receive thread died ('' while it runs): python-can's Notifier
    keeps the exception that ended it."""
    notifier = getattr(network, "notifier", None)
    exc = getattr(notifier, "exception", None)
    return "" if exc is None else f"receive: {type(exc).__name__}: {exc}"


def _configured(od: Any) -> list[Any]:
    """The variables of ``od`` that carry a configured value (DCF ParameterValue, or set
    from ``sdo_init``) and are written by ``load_configuration`` (not the PDO objects)."""
    out = []
    for obj in od.values():
        if 0x1400 <= obj.index < 0x1C00:
            continue
        subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else obj.values()
        out += [v for v in subs if isinstance(v, canopen.objectdictionary.ODVariable)
                and v.writable and v.value is not None]
    return out


def make_canopen_io(params: dict[str, Any], where: str, build: Any = None) -> CanopenIO:
    """Registry factory for driver type ``canopen_io`` (paths relative to the config file;
    the outputs' error values from the image's safe values)."""
    base = None
    image = None
    if build is not None:
        base = getattr(build, "base_dir", None)
        image = getattr(build, "image", None)
        system = params.get("system")
        if isinstance(system, dict):
            system = dict(system)
            for key in ("io_node", "logs"):
                if isinstance(system.get(key), str):
                    system[key] = str(build.resolve(system[key]))
            if "logs" not in system and getattr(build.runtime, "out", None):
                system["logs"] = str(Path(build.runtime.out) / "can")
            params = {**params, "system": system}
    drv = CanopenIO(params, where, base=base, image=image)
    if build is not None and getattr(build.runtime, "clock", "sim") == "realtime":
        scan_ms = 1000.0 * build.interval / float(getattr(build.runtime, "speedup", 1.0) or 1.0)
        if scan_ms >= drv.cfg.consumer_ms:
            from plc_runtime.config.schema import fail, key_path

            raise fail(key_path(key_path(where, "heartbeat"), "consumer_ms"),
                       f"{drv.cfg.consumer_ms} ms is not longer than the task's scan period "
                       f"({scan_ms:g} ms of wall time): the modules would go safe between "
                       "scans (the runtime's heartbeat is sent by the scan)")
    return drv


__all__ = ["LOG", "AI", "AO", "OPERATIONAL", "STATE_NAMES", "EMCY_HEARTBEAT", "RETRY_S",
           "IdentityError", "CanopenIO", "make_canopen_io"]
