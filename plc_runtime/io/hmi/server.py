"""The HMI server process: ``python -m plc_runtime.io.hmi.server`` (started by the driver).

It reads its configuration as JSON on stdin, attaches to the driver's shared memory, starts
the OPC UA server and the web server on one asyncio loop, prints one line ``READY
{urls}`` (or ``ERROR reason``) and runs until the runtime closes the lifetime pipe.

:class:`HmiCore` is what both servers share: the newest snapshot (polled from shared
memory), the trend buffer, and :meth:`HmiCore.submit`, the one path of every operator
write: role check, whitelist, IEC type and range check, the queue to the runtime, the
runtime's acknowledgement, and exactly one audit-log line with who, when and the outcome.
A write is answered only once the runtime has applied or refused it; one that the runtime
has not taken up within :data:`ACK_TIMEOUT_S` is refused (the runtime drops it when it
arrives late, so "refused" always means "nothing changed").
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import os
import sys
import time
from typing import Any

from plc_runtime.io.hmi.faceplate import (
    ACCESS,
    REFUSAL_KINDS,
    STATE,
    TIMEOUT,
    UNKNOWN,
    UNREACHABLE,
    FieldSpec,
    Refusal,
    check_value,
)
from plc_runtime.io.hmi.security import OPERATOR, AuditLog, UserDirectory, UserEntry
from plc_runtime.io.hmi.shm import SeqlockReader

log = logging.getLogger("plc_runtime.hmi")

ACK_TIMEOUT_S = 3.0
"""A queued write the runtime has not taken up within this time is not applied."""
ACK_GRACE_S = 1.0
"""How long past the deadline the server waits for the acknowledgement of a write the
runtime took up just in time (it publishes an acknowledgement in the same scan)."""
STOP_NOTICE_S = 0.5
"""How long the servers stay up after the runtime stopped, to tell their clients."""
TREND_FIELDS = ("t", "PV", "SP", "CV", "band_lo", "band_hi")


class HmiCore:
    """Snapshot, trend, and the operator-write path shared by the OPC UA and web servers."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.cfg = cfg
        self.reader = SeqlockReader(cfg["shm"], {k: tuple(v) for k, v in cfg["layout"].items()})
        self.cmd_fd: int = cfg["cmd_fd"]
        self.users = UserDirectory([UserEntry(**u) for u in cfg["users"]])
        self.audit = AuditLog(cfg.get("audit_log"),
                              max_bytes=int(cfg.get("audit_max_bytes", 10_000_000)),
                              backups=int(cfg.get("audit_backups", 5)))
        self.snap: dict[str, Any] = {}
        self.info: dict[str, dict[str, Any]] = {}
        self.specs: dict[str | None, dict[str, FieldSpec]] = {
            loop: {f["name"]: FieldSpec(**{**f, "range": tuple(f["range"]) if f["range"]
                                          else None,
                                          "choices": tuple(f["choices"]) if f["choices"]
                                          else None})
                   for f in entry["spec"]}
            for loop, entry in cfg["loops"].items()}
        self.specs[None] = {v["name"]: FieldSpec(
            v["name"], v["type"], v["unit"], v["writable"],
            tuple(v["range"]) if v["range"] else None) for v in cfg["image"]}
        maxlen = 20000
        self.trend: dict[str, collections.deque[list[Any]]] = {
            loop: collections.deque(maxlen=maxlen) for loop in cfg["loops"]}
        self._next_id = 1
        self._waiting: dict[int, asyncio.Future[Refusal | None]] = {}
        self._seen_acks: set[int] = set()
        self.listeners: list[asyncio.Queue[dict[str, Any]]] = []
        self.on_snapshot: list[Any] = []

    def unit(self, loop: str | None, spec: FieldSpec) -> str:
        """The field's unit with {pv}/{cv} filled from the units table."""
        if loop is None:
            return spec.unit
        b = self.cfg["loops"][loop]["bindings"]
        units = self.cfg["units"]
        if "{" not in spec.unit:
            return spec.unit
        return spec.unit.format(pv=units.get(b.get("pv", ""), ""),
                                cv=units.get(b.get("cv", ""), ""))

    # --- polling the shared memory -----------------------------------------------------------
    def poll(self) -> bool:
        """Take the newest snapshot if there is one; True if it changed."""
        data = self.reader.read("snap")
        if data is None:
            return False
        snap = json.loads(data)
        self.snap = snap
        for loop, version in snap.get("versions", {}).items():
            if self.info.get(loop, {}).get("version") != version:
                raw = self.reader.read(f"info:{loop}", if_newer=False)
                if raw is not None:
                    self.info[loop] = json.loads(raw)
        horizon = self.cfg["trend_s"]
        for loop, state in snap.get("loops", {}).items():
            trend = self.trend[loop]
            t = state.get("t")
            if t is None or (trend and t <= trend[-1][0]):
                continue
            trend.append([state.get(k) for k in TREND_FIELDS])
            while trend and trend[0][0] < t - horizon:
                trend.popleft()
        for ack in snap.get("acks", []):
            req, ok, reason = ack[0], ack[1], ack[2]
            kind = ack[3] if len(ack) > 3 and ack[3] in REFUSAL_KINDS else STATE
            fut = self._waiting.pop(req, None)
            if fut is not None and not fut.done():
                fut.set_result(None if ok else Refusal(kind, reason))
        if snap.get("stopped"):
            self.fail_waiting(Refusal(UNREACHABLE, "the runtime has stopped: "
                                                   f"{snap['stopped'].get('reason')}"))
        return True

    def fail_waiting(self, refusal: Refusal) -> None:
        """Answer every write still waiting for the runtime with ``refusal``."""
        waiting, self._waiting = self._waiting, {}
        for fut in waiting.values():
            if not fut.done():
                fut.set_result(refusal)

    async def poll_forever(self, stop: asyncio.Event) -> None:
        period = self.cfg["poll_s"]
        while not stop.is_set():
            try:
                if self.poll():
                    for cb in list(self.on_snapshot):
                        await cb()
            except Exception:  # a bad snapshot must not end the servers
                log.exception("hmi: snapshot poll failed")
            try:
                await asyncio.wait_for(stop.wait(), period)
            except TimeoutError:
                pass

    async def announce_stop(self) -> None:
        """The runtime has gone: the last snapshot (it says how and when the run ended, or,
        when the runtime died without one, that it did), to every client, before the
        servers close; writes still waiting are answered as not applied."""
        try:
            self.poll()
        except Exception:
            log.exception("hmi: the last snapshot could not be read")
        if not self.snap.get("stopped"):
            self.snap = {**self.snap, "stopped": {
                "reason": "the runtime ended without saying why (killed or crashed)",
                "t": self.snap.get("t"), "wall": time.time()}}
        self.fail_waiting(Refusal(UNREACHABLE, "the runtime has stopped"))
        for cb in list(self.on_snapshot):
            await cb()
        await asyncio.sleep(STOP_NOTICE_S)

    # --- operator writes -------------------------------------------------------------------
    def field(self, loop: str | None, name: str) -> FieldSpec | None:
        return self.specs.get(loop, {}).get(name)

    def precheck(self, user: str, role: str | None, loop: str | None, name: str,
                 value: Any) -> tuple[Any, Refusal | None]:
        """Role, whitelist, IEC type and range; (value, None) or (None, refusal)."""
        if role != OPERATOR:
            return None, Refusal(ACCESS, f"user {user!r} may not write "
                                         f"(role {role or 'anonymous'})")
        if loop is not None and loop not in self.cfg["loops"]:
            return None, Refusal(UNKNOWN, f"no loop {loop!r}")
        spec = self.field(loop, name)
        if spec is None:
            where = f"loop {loop}" if loop else "the image"
            return None, Refusal(UNKNOWN, f"{name} is not a field of {where}")
        return check_value(spec, value)

    def refuse(self, user: str, via: str, target: str, value: Any,
               refusal: Refusal) -> Refusal:
        """Record a refusal decided before the runtime (one audit line); return it."""
        self.audit.record(user=user, via=via, target=target, value=value, outcome="refused",
                          reason=refusal.reason, kind=refusal.kind)
        return refusal

    def enqueue(self, user: str, via: str, loop: str | None, name: str,
                value: Any) -> asyncio.Future[Refusal | None]:
        """Queue a pre-checked write to the runtime; the future resolves with its outcome
        (None: applied) and then writes the audit line."""
        req = self._next_id
        self._next_id += 1
        expires = time.monotonic() + ACK_TIMEOUT_S  # system-wide clock: the runtime's too
        line = json.dumps({"id": req, "loop": loop, "name": name, "value": value,
                           "user": user, "via": via, "expires": expires}).encode() + b"\n"
        fut: asyncio.Future[Refusal | None] = asyncio.get_running_loop().create_future()
        target = _target(loop, name)

        def _log(f: asyncio.Future[Refusal | None]) -> None:
            refusal = f.result() if not f.cancelled() else Refusal(TIMEOUT, "cancelled")
            self.audit.record(user=user, via=via, target=target, value=value,
                              outcome="applied" if refusal is None else "refused",
                              reason=refusal.reason if refusal else "",
                              kind=refusal.kind if refusal else "", request=req)
        fut.add_done_callback(_log)
        if self.snap.get("stopped"):
            fut.set_result(Refusal(UNREACHABLE, "the runtime has stopped: "
                                                f"{self.snap['stopped'].get('reason')}"))
            return fut
        self._waiting[req] = fut
        try:
            os.write(self.cmd_fd, line)   # < PIPE_BUF: atomic; the runtime drains every scan
        except OSError as exc:
            self._waiting.pop(req, None)
            fut.set_result(Refusal(UNREACHABLE, f"the runtime is not reachable: "
                                                f"{exc.strerror}"))
        return fut

    async def submit(self, user: str, role: str | None, via: str, loop: str | None,
                     name: str, value: Any) -> Refusal | None:
        """The whole write path: None when the runtime applied it, else the refusal.
        Exactly one audit line either way."""
        checked, refusal = self.precheck(user, role, loop, name, value)
        if refusal is not None:
            return self.refuse(user, via, _target(loop, name), value, refusal)
        fut = self.enqueue(user, via, loop, name, checked)
        try:
            return await asyncio.wait_for(asyncio.shield(fut), ACK_TIMEOUT_S + ACK_GRACE_S)
        except TimeoutError:
            # the runtime drops it when it arrives after its deadline: not applied
            for req, waiting in list(self._waiting.items()):
                if waiting is fut:
                    del self._waiting[req]
            if not fut.done():
                fut.set_result(Refusal(TIMEOUT, f"not applied: the runtime has not taken it "
                                                f"up within {ACK_TIMEOUT_S:g} s (is the run "
                                                "paused or overloaded?)"))
            return fut.result()


def _target(loop: str | None, name: str) -> str:
    return f"{loop}.{name}" if loop else f"image.{name}"


async def _serve(cfg: dict[str, Any]) -> None:
    try:
        os.nice(int(cfg.get("nice", 0)))
    except OSError:
        pass
    core = HmiCore(cfg)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()

    def _life_closed() -> None:
        try:
            if os.read(cfg["life_fd"], 1) == b"":
                stop.set()
        except OSError:
            stop.set()

    loop.add_reader(cfg["life_fd"], _life_closed)
    urls: dict[str, str] = {}
    runners: list[Any] = []
    try:
        core.poll()
        if cfg.get("opcua"):
            from plc_runtime.io.hmi.opcua_server import OpcUaFaceplate

            ua_server = OpcUaFaceplate(core, cfg)
            urls["opcua"] = await ua_server.start()
            runners.append(ua_server)
        if cfg.get("web"):
            from plc_runtime.io.hmi.web import WebFaceplate

            web = WebFaceplate(core, cfg)
            urls["web"] = await web.start()
            runners.append(web)
    except Exception as exc:
        print(f"ERROR {type(exc).__name__}: {exc}", flush=True)
        for r in runners:
            await r.stop()
        return
    print("READY " + json.dumps(urls), flush=True)
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - nobody reads our stdout any more
    try:
        await core.poll_forever(stop)
        await core.announce_stop()
    finally:
        for r in reversed(runners):
            try:
                await r.stop()
            except Exception:
                log.exception("hmi: stopping a server failed")


def main() -> int:
    logging.basicConfig(level=logging.WARNING, format="hmi: %(levelname)s %(message)s")
    logging.getLogger("plc_runtime.hmi.audit").setLevel(logging.INFO)
    cfg = json.loads(sys.stdin.read())
    try:
        asyncio.run(_serve(cfg))
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["ACK_TIMEOUT_S", "ACK_GRACE_S", "STOP_NOTICE_S", "TREND_FIELDS", "HmiCore", "main"]
