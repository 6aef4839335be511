"""CanopenIO: the runtime as CANopen NMT master over CiA 401 I/O modules (``canopen``).

Start-up (``open``): the bus (``bus:``, or the bus server and I/O node of ``system:``), a
``canopen.Network`` on it, one ``RemoteNode`` per module from its EDS, then for each module
the commissioning: NMT pre-operational, producer heartbeat 0x1017 by SDO, with ``pdo:
configure`` TPDO1 <- 0x6401 (the configured input channels) and RPDO1 -> 0x6411 (output
channels), both synchronous (transmission type 1) by SDO, then NMT start (operational).  A
module that does not answer is loud (a WARNING at once) and retried in the background; the
run goes on with its inputs stale, and ``io_up`` is false if it never came up (exit 4).

Each scan: ``latch_inputs`` copies the newest TPDO of each module into the image, scaled
from INTEGER16 to engineering units, if it is fresh (received within the input's
``timeout``) and the module's heartbeat is fresh (within ``heartbeat.timeout``) and says
operational; otherwise the value is held and ``sensor_fault`` is True (the documented safe
reaction: the PID holds, a running experiment aborts).  A TPDO whose value is outside the
input's ``range`` is counted ``implausible`` and not applied.  A scan without a new TPDO
from an operational module counts ``missed_pdo`` (a lost PDO is never applied, only
counted).  ``publish_outputs`` writes the outputs into RPDO1 (clipped to INTEGER16, counted)
and sends it, then produces SYNC (``sync: true``): the module applies the RPDO and answers
with its TPDO, which the next scan latches.

Heartbeats: a boot-up (state 0) or pre-operational heartbeat of a commissioned module (it
was restarted) triggers re-commissioning in the background thread: NMT brings it back to
operational and control resumes (bumplessly: the PID held its output while faulted).
Emergency messages are counted per module with the last code and error register.
"""

from __future__ import annotations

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

import canopen

from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import IODriver
from plc_runtime.io.can.bus import bus_kwargs
from plc_runtime.io.canopen.settings import (
    CanopenSettings,
    ChannelSpec,
    NodeSpec,
    parse_canopen_io,
)

LOG = logging.getLogger(__name__)

AI, AO = 0x6401, 0x6411
OPERATIONAL = 5
RETRY_S = 1.0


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
    latched: float | None = None      # receive time of the TPDO the last scan used
    counts: Counter[str] = field(default_factory=Counter)
    last_emcy: str = ""
    last_error: str = ""


class CanopenIO(IODriver):
    """Process-image driver over CANopen CiA 401 modules (see the module docstring)."""

    def __init__(self, params: dict[str, Any], where: str = "canopen_io", *,
                 base: Path | None = None, clock: Callable[[], float] = time.monotonic,
                 network: canopen.Network | None = None) -> None:
        self.where = where
        self.cfg: CanopenSettings = parse_canopen_io(params, where, base)
        self.name = self.cfg.name
        self.clock = clock
        self.network = network
        self._own_network = network is None
        self.system: Any = None
        self.modules = [_Module(spec) for spec in self.cfg.nodes]
        self.counts: Counter[str] = Counter()
        self._stale_scans = 0
        self._declared = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._warned: set[int] = set()

    # --- start-up -----------------------------------------------------------------------
    def open(self) -> None:
        try:
            self._open_network()
            for mod in self.modules:
                self._add_node(mod)
            for mod in self.modules:
                self._commission(mod)
        except BaseException:
            self.close()
            raise
        self._thread = threading.Thread(target=self._supervise, name=f"{self.name}-nmt",
                                        daemon=True)
        self._thread.start()

    def _open_network(self) -> None:
        if self.network is not None:
            return
        bus = self.cfg.bus
        if self.cfg.system is not None:
            from plc_runtime.io.can.system import run_can_system

            sp = self.cfg.system
            args = ["--speedup", str(float(sp["speedup"]))] if sp.get("speedup") else []
            self.system = run_can_system(sp["io_node"], sp.get("logs", "can_logs"),
                                         server_url=sp.get("server_url"), node_args=args,
                                         install_signal_handlers=False)
            bus = self.system.bus_config
        self.network = canopen.Network()
        self.network.connect(**bus_kwargs(bus))

    def _add_node(self, mod: _Module) -> None:
        node = canopen.RemoteNode(mod.spec.node_id, str(mod.spec.eds))
        network = self.network
        assert network is not None  # connected in open() before any node is added
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = self.cfg.sdo_timeout
        node.nmt.add_heartbeat_callback(partial(self._on_heartbeat, mod))
        node.emcy.add_callback(partial(self._on_emcy, mod))
        node.tpdo[1].add_callback(lambda pdo, m=mod: self._on_tpdo(m, pdo))
        mod.node = node

    def _commission(self, mod: _Module) -> bool:
        """NMT pre-op, heartbeat and PDO mapping by SDO, NMT start; False (loud) on failure."""
        node = mod.node
        try:
            node.nmt.state = "PRE-OPERATIONAL"
            node.sdo[0x1017].raw = self.cfg.producer_ms
            if self.cfg.configure_pdo:
                self._map_pdos(mod)
            else:
                node.tpdo.read(from_od=True)
                node.rpdo.read(from_od=True)
                self._check_mapping(mod)
            node.nmt.state = "OPERATIONAL"
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError, OSError,
                ValueError, KeyError) as exc:
            mod.counts["commission_failed"] += 1
            mod.last_error = f"{type(exc).__name__}: {exc}"
            if mod.spec.node_id not in self._warned:
                self._warned.add(mod.spec.node_id)
                LOG.warning("%s: CANopen node %d does not answer (%s); retrying every %g s, "
                            "its inputs stale", self.name, mod.spec.node_id, mod.last_error,
                            RETRY_S)
            return False
        mod.counts["commissioned"] += 1
        mod.commissioned, mod.needs = True, False
        if mod.spec.node_id in self._warned:
            LOG.warning("%s: CANopen node %d commissioned again", self.name, mod.spec.node_id)
            self._warned.discard(mod.spec.node_id)
        return True

    def _map_pdos(self, mod: _Module) -> None:
        node, nid = mod.node, mod.spec.node_id
        network = self.network
        assert network is not None  # connected in open()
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
                                     f"not in the module's PDO mapping (pdo: as_configured)")

    def _supervise(self) -> None:
        """Background: (re)commission modules that are down or were restarted."""
        while not self._stop.wait(0.05):
            for mod in self.modules:
                if mod.needs and not self._stop.is_set():
                    if not self._commission(mod):
                        self._stop.wait(RETRY_S)

    # --- receive thread ---------------------------------------------------------------
    def _on_heartbeat(self, mod: _Module, state: int) -> None:
        mod.last_hb, mod.hb_state = self.clock(), state
        mod.counts["heartbeats"] += 1
        if state == 0 or (state == 0x7F and mod.commissioned):
            mod.counts["restarts" if state == 0 else "pre_operational"] += 1
            mod.commissioned = False
            mod.needs = True

    def _on_emcy(self, mod: _Module, err: Any) -> None:
        mod.counts["emcy"] += 1
        mod.last_emcy = f"0x{err.code:04X} register 0x{err.register:02X}"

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
        out += [ImageVar(c.var, "REAL", 0.0, "output", safe=0.0) for m in self.modules
                for c in m.spec.outputs]
        return out

    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        if not self._declared:
            for var in self.required_variables():
                if var.name not in image:
                    image.declare(var)
            self._declared = True
        t = self.clock()
        fault = False
        for mod in self.modules:
            fault |= not self._latch_module(mod, image, t)
        if fault:
            self._stale_scans += 1
        image[self.cfg.sensor_fault] = fault

    def _module_alive(self, mod: _Module, t: float) -> bool:
        return (mod.commissioned and mod.last_hb is not None and mod.hb_state == OPERATIONAL
                and t - mod.last_hb <= self.cfg.heartbeat_timeout)

    def _latch_module(self, mod: _Module, image: ProcessImage, t: float) -> bool:
        """Copy a module's fresh inputs; False if any is stale (value held)."""
        if not mod.spec.inputs:
            return True
        alive = self._module_alive(mod, t)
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
        if raw is None or t - sample[1] > ch.timeout:
            return False
        value = ch.scale.to_eng(raw)
        low, high = ch.plausible
        if not low <= value <= high:
            mod.counts["implausible"] += 1
            return False
        image[ch.var] = value
        return True

    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        faulted = bool(image.get(self.cfg.sensor_fault, False))
        for mod in self.modules:
            if mod.spec.outputs and mod.commissioned:
                self._send_outputs(mod, image, faulted)
        if self.cfg.sync and self.network is not None:
            try:
                self.network.sync.transmit()
                self.counts["sync"] += 1
            except Exception:  # noqa: BLE001 - never raise into the scan
                self.counts["sync_failed"] += 1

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
        if self.network is not None and self._own_network:
            try:
                self.network.disconnect()
            except Exception:  # noqa: BLE001 - the bus may already be gone
                pass
            self.network = None
        if self.system is not None:
            self.system.stop()
            self.system = None

    def diagnostics(self) -> dict[str, Any]:
        t = self.clock()
        nodes = {}
        for mod in self.modules:
            nodes[str(mod.spec.node_id)] = {
                **dict(mod.counts), "state": mod.hb_state, "commissioned": mod.commissioned,
                "heartbeat_age_s": None if mod.last_hb is None else round(t - mod.last_hb, 3),
                "last_emcy": mod.last_emcy, "last_error": mod.last_error}
        return {"nodes": nodes, **dict(self.counts), "stale_scans": self._stale_scans,
                **self.io_health()}

    def io_health(self) -> dict[str, Any]:
        """``io_up``: every module was commissioned and sent a TPDO at least once."""
        problems = []
        up = True
        for mod in self.modules:
            c = mod.counts
            if not c["commissioned"]:
                up = False
                problems.append(f"node {mod.spec.node_id} never commissioned "
                                f"({mod.last_error or 'no answer'})")
            elif mod.spec.inputs and not c["rx_pdo"]:
                up = False
                problems.append(f"node {mod.spec.node_id}: no TPDO received")
            for key in ("restarts", "missed_pdo", "not_operational", "implausible", "emcy",
                        "bad_pdo", "clipped"):
                if c[key]:
                    problems.append(f"node {mod.spec.node_id} {key}={c[key]}")
        if self._stale_scans:
            problems.append(f"inputs stale in {self._stale_scans} scan(s)")
        return {"io_up": up, "io_summary": "; ".join(problems)}

    def describe(self) -> str:
        where = (f"starts the bus server and io-node {self.cfg.system['io_node']}"
                 if self.cfg.system else f"bus {self.cfg.bus or 'virtual:softplc'}")
        mods = "; ".join(
            f"node {m.spec.node_id} ({m.spec.eds.name}): "
            + ", ".join([f"{c.var}<-0x6401:{c.channel}" for c in m.spec.inputs]
                        + [f"{c.var}->0x6411:{c.channel}" for c in m.spec.outputs])
            for m in self.modules)
        return (f"canopen_io {self.name}: {where}, pdo "
                f"{'configure' if self.cfg.configure_pdo else 'as_configured'}, heartbeat "
                f"{self.cfg.producer_ms} ms (timeout {self.cfg.heartbeat_timeout:g} s); {mods}")


def make_canopen_io(params: dict[str, Any], where: str, build: Any = None) -> CanopenIO:
    """Registry factory for driver type ``canopen_io`` (paths relative to the config file)."""
    base = None
    if build is not None:
        base = getattr(build, "base_dir", None)
        system = params.get("system")
        if isinstance(system, dict):
            system = dict(system)
            for key in ("io_node", "logs"):
                if isinstance(system.get(key), str):
                    system[key] = str(build.resolve(system[key]))
            if "logs" not in system and getattr(build.runtime, "out", None):
                system["logs"] = str(Path(build.runtime.out) / "can")
            params = {**params, "system": system}
    return CanopenIO(params, where, base=base)


__all__ = ["LOG", "AI", "AO", "OPERATIONAL", "RETRY_S", "CanopenIO", "make_canopen_io"]
