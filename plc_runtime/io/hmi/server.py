"""The HMI server process: ``python -m plc_runtime.io.hmi.server`` (started by the driver).

It reads its configuration as JSON on stdin, attaches to the driver's shared memory, starts
the OPC UA server and the web server on one asyncio loop, prints one line ``READY
{urls}`` (or ``ERROR reason``) and runs until the runtime closes the lifetime pipe.

:class:`HmiCore` is what both servers share: the newest snapshot (polled from shared
memory), the trend buffer, and :meth:`HmiCore.submit`, the one path of every operator
write: role check, whitelist and range check, the queue to the runtime, the runtime's
acknowledgement, and the audit-log line with who and when.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import os
import sys
from typing import Any

from plc_runtime.io.hmi.faceplate import FieldSpec, check_value
from plc_runtime.io.hmi.security import OPERATOR, AuditLog, UserDirectory, UserEntry
from plc_runtime.io.hmi.shm import SeqlockReader

log = logging.getLogger("plc_runtime.hmi")

ACK_TIMEOUT_S = 3.0
TREND_FIELDS = ("t", "PV", "SP", "CV", "band_lo", "band_hi")


class HmiCore:
    """Snapshot, trend, and the operator-write path shared by the OPC UA and web servers."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.cfg = cfg
        self.reader = SeqlockReader(cfg["shm"], {k: tuple(v) for k, v in cfg["layout"].items()})
        self.cmd_fd: int = cfg["cmd_fd"]
        self.users = UserDirectory([UserEntry(**u) for u in cfg["users"]])
        self.audit = AuditLog(cfg.get("audit_log"))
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
            v["name"], "BOOL" if v["type"] == "BOOL" else
            ("INT" if v["type"] in ("INT", "DINT") else "REAL"), v["unit"], v["writable"],
            tuple(v["range"]) if v["range"] else None) for v in cfg["image"]}
        maxlen = 20000
        self.trend: dict[str, collections.deque[list[Any]]] = {
            loop: collections.deque(maxlen=maxlen) for loop in cfg["loops"]}
        self._next_id = 1
        self._waiting: dict[int, asyncio.Future[tuple[bool, str]]] = {}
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
        for req, ok, reason in snap.get("acks", []):
            fut = self._waiting.pop(req, None)
            if fut is not None and not fut.done():
                fut.set_result((bool(ok), reason))
        return True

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

    # --- operator writes -------------------------------------------------------------------
    def field(self, loop: str | None, name: str) -> FieldSpec | None:
        return self.specs.get(loop, {}).get(name)

    def precheck(self, user: str, role: str | None, loop: str | None, name: str,
                 value: Any) -> tuple[Any, str | None]:
        """Role, whitelist and range; (value, None) or (None, reason)."""
        if role != OPERATOR:
            return None, f"user {user!r} may not write (role {role or 'anonymous'})"
        if loop is not None and loop not in self.cfg["loops"]:
            return None, f"no loop {loop!r}"
        spec = self.field(loop, name)
        if spec is None:
            where = f"loop {loop}" if loop else "the image"
            return None, f"{name} is not a field of {where}"
        return check_value(spec, value)

    def refuse(self, user: str, via: str, loop: str | None, name: str, value: Any,
               reason: str) -> tuple[bool, str]:
        self.audit.record(user=user, via=via, target=_target(loop, name), value=value,
                          outcome="refused", reason=reason)
        return False, reason

    def enqueue(self, user: str, via: str, loop: str | None, name: str,
                value: Any) -> asyncio.Future[tuple[bool, str]]:
        """Queue a pre-checked write to the runtime; the future resolves with its ack."""
        req = self._next_id
        self._next_id += 1
        line = json.dumps({"id": req, "loop": loop, "name": name, "value": value,
                           "user": user, "via": via}).encode() + b"\n"
        fut: asyncio.Future[tuple[bool, str]] = asyncio.get_running_loop().create_future()
        self._waiting[req] = fut
        try:
            os.write(self.cmd_fd, line)   # < PIPE_BUF: atomic; the runtime drains every scan
        except OSError as exc:
            self._waiting.pop(req, None)
            fut.set_result((False, f"the runtime is not reachable: {exc.strerror}"))
        target = _target(loop, name)

        def _log(f: asyncio.Future[tuple[bool, str]]) -> None:
            ok, reason = f.result() if not f.cancelled() else (False, "cancelled")
            self.audit.record(user=user, via=via, target=target, value=value,
                              outcome="applied" if ok else "refused", reason=reason,
                              request=req)
        fut.add_done_callback(_log)
        return fut

    async def submit(self, user: str, role: str | None, via: str, loop: str | None,
                     name: str, value: Any) -> tuple[bool, str]:
        """The whole write path; (True, '') when the runtime applied it, else (False, why)."""
        checked, reason = self.precheck(user, role, loop, name, value)
        if reason is not None:
            return self.refuse(user, via, loop, name, value, reason)
        fut = self.enqueue(user, via, loop, name, checked)
        try:
            return await asyncio.wait_for(asyncio.shield(fut), ACK_TIMEOUT_S)
        except TimeoutError:
            return False, (f"queued, but the runtime has not acknowledged it within "
                           f"{ACK_TIMEOUT_S:g} s (is the run paused or ended?)")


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


__all__ = ["ACK_TIMEOUT_S", "TREND_FIELDS", "HmiCore", "main"]
