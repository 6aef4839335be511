"""The web faceplate (aiohttp): a page per loop, live over server-sent events.

Routes: ``/login`` (a token, or a user name and password), ``/`` (the loops),
``/loop/<name>`` (the faceplate), ``/api/state`` (snapshot, trend, models, fields),
``/api/events`` (SSE: one message per new snapshot, at most 5 per second),
``/api/command`` (POST: an operator write or command), ``/logout``; ``/static/...``.

Security: a session cookie (random id, HttpOnly, SameSite=Strict) after the login; every
POST needs the session's CSRF token in the ``X-CSRF-Token`` header and, when the browser
sends an ``Origin``, the same origin as the page.  All writes go through
:meth:`HmiCore.submit` (role, whitelist, IEC type, range, the runtime's own check); a
refused one is answered with the HTTP status of its kind (:data:`HTTP_STATUS`) and the
reason, and every attempt, a POST refused before it reached a write included (not logged
in, CSRF, cross-origin, malformed), is one line of the audit log.
The ``?token=`` in the printed URL is traded for the cookie and dropped from the address.
"""

from __future__ import annotations

import asyncio
import json
import secrets
import time
from importlib import resources
from typing import Any, NoReturn

from aiohttp import web

from plc_runtime.io.hmi.faceplate import (
    ACCESS,
    INTERNAL,
    MALFORMED,
    RANGE,
    READ_ONLY,
    STATE,
    TIMEOUT,
    TYPE,
    UNKNOWN,
    UNREACHABLE,
)
from plc_runtime.io.hmi.security import OPERATOR, same_secret

COOKIE = "softplc_hmi"
SSE_MIN_PERIOD_S = 0.2
SESSION_TTL_S = 12 * 3600
STALE_S = 5.0
"""The page calls its data stale after this many seconds without an update (default of
the ``stale_s`` setting)."""
HTTP_STATUS = {ACCESS: 403, READ_ONLY: 403, UNKNOWN: 404, TYPE: 422, RANGE: 422,
               STATE: 409, TIMEOUT: 504, UNREACHABLE: 503, MALFORMED: 400, INTERNAL: 500}
"""The HTTP status of each kind of refused write (faceplate.REFUSAL_KINDS)."""
_STATIC_TYPES = {".js": "text/javascript", ".css": "text/css", ".html": "text/html",
                 ".svg": "image/svg+xml"}


def _static(name: str) -> bytes:
    return resources.files("plc_runtime.io.hmi").joinpath("static", name).read_bytes()


class WebFaceplate:
    def __init__(self, core: Any, cfg: dict[str, Any]) -> None:
        self.core = core
        self.host, self.port = cfg["host"], int(cfg["web"]["port"])
        self.token: str | None = cfg["web"].get("token")
        self.sessions: dict[str, dict[str, Any]] = {}
        self.stale_s = float(cfg.get("stale_s", STALE_S))
        self.runner: web.AppRunner | None = None
        self._new = asyncio.Event()
        core.on_snapshot.append(self._notify)

    async def _notify(self) -> None:
        self._new.set()
        self._new = asyncio.Event()

    async def start(self) -> str:
        app = web.Application(middlewares=[self._headers], client_max_size=16 * 1024)
        app.add_routes([web.get("/", self.index), web.get("/login", self.login_page),
                        web.post("/login", self.login), web.post("/logout", self.logout),
                        web.get("/loop/{name}", self.loop_page),
                        web.get("/api/state", self.state), web.get("/api/events", self.events),
                        web.post("/api/command", self.command),
                        web.get("/static/{file}", self.static)])
        self.runner = web.AppRunner(app, access_log=None, shutdown_timeout=1.0)
        await self.runner.setup()
        site = web.TCPSite(self.runner, self.host, self.port)
        await site.start()
        url = f"http://{self.host}:{self.port}/"
        return url + (f"?token={self.token}" if self.token else "login")

    async def stop(self) -> None:
        if self.runner is not None:
            await self.runner.cleanup()
            self.runner = None

    # --- sessions --------------------------------------------------------------------------
    @web.middleware
    async def _headers(self, request: web.Request, handler: Any) -> web.StreamResponse:
        resp = await handler(request)
        resp.headers.setdefault("Content-Security-Policy",
                                "default-src 'self'; img-src 'self' data:; "
                                "frame-ancestors 'none'")
        resp.headers.setdefault("X-Content-Type-Options", "nosniff")
        resp.headers.setdefault("Referrer-Policy", "no-referrer")
        resp.headers.setdefault("Cache-Control", "no-store")
        return resp

    def _session(self, request: web.Request) -> dict[str, Any] | None:
        sid = request.cookies.get(COOKIE)
        sess = self.sessions.get(sid) if sid else None
        if sess is None or time.time() - sess["since"] > SESSION_TTL_S:
            return None
        return sess

    def _new_session(self, user: str, role: str) -> tuple[str, dict[str, Any]]:
        sid = secrets.token_urlsafe(32)
        sess = {"user": user, "role": role, "csrf": secrets.token_urlsafe(32),
                "since": time.time()}
        self.sessions[sid] = sess
        return sid, sess

    def _login_response(self, user: str, role: str, location: str) -> web.Response:
        sid, _ = self._new_session(user, role)
        resp = web.HTTPSeeOther(location)
        resp.set_cookie(COOKIE, sid, httponly=True, samesite="Strict", path="/")
        self.core.audit.record(user=user, via="web", target="login", value=None,
                               outcome="accepted")
        return resp

    async def index(self, request: web.Request) -> web.StreamResponse:
        token = request.query.get("token")
        if token is not None:
            if same_secret(token, self.token):
                return self._login_response("token", OPERATOR, "/")
            self.core.audit.record(user="token", via="web", target="login", value=None,
                                   outcome="refused", reason="wrong token")
            raise web.HTTPSeeOther("/login?failed=1")
        if self._session(request) is None:
            raise web.HTTPSeeOther("/login")
        loops = [n for n in self.core.specs if n is not None]
        if len(loops) == 1:
            raise web.HTTPSeeOther(f"/loop/{loops[0]}")
        items = "".join(f'<li><a href="/loop/{n}">{n}</a></li>' for n in loops)
        return web.Response(text=f"<!doctype html><title>softplc</title><h1>Loops</h1>"
                                 f"<ul>{items}</ul>", content_type="text/html")

    async def login_page(self, request: web.Request) -> web.Response:
        failed = "failed" in request.query
        html = _static("login.html").decode().replace(
            "{{message}}", "Wrong token, user name or password." if failed else "")
        return web.Response(text=html, content_type="text/html")

    async def login(self, request: web.Request) -> web.StreamResponse:
        form = await request.post()
        token, user, password = (str(form.get(k, "")) for k in ("token", "user", "password"))
        if token:
            if same_secret(token, self.token):
                return self._login_response("token", OPERATOR, "/")
            reason, who = "wrong token", "token"
        else:
            role = await asyncio.get_running_loop().run_in_executor(
                None, self.core.users.authenticate, user, password)
            if role is not None:
                return self._login_response(user, role, "/")
            reason, who = "wrong user name or password", user or "?"
        self.core.audit.record(user=who, via="web", target="login", value=None,
                               outcome="refused", reason=reason)
        raise web.HTTPSeeOther("/login?failed=1")

    async def logout(self, request: web.Request) -> web.StreamResponse:
        sess = self._check_post(request)
        self.sessions = {k: v for k, v in self.sessions.items() if v is not sess}
        self.core.audit.record(user=sess["user"], via="web", target="logout", value=None,
                               outcome="accepted")
        raise web.HTTPSeeOther("/login")

    def _check_post(self, request: web.Request) -> dict[str, Any]:
        """The session of a POST, or an audit line and 401 (no session) / 403 (a cross-site
        request: another origin, no or a wrong CSRF token)."""
        sess = self._session(request)
        target = request.path.lstrip("/").replace("api/", "") or "request"
        if sess is None:
            self._refused("anonymous", target, "not logged in", 401)
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"{request.scheme}://{request.host}":
            self._refused(sess["user"], target, f"cross-origin request from {origin}", 403)
        if not same_secret(request.headers.get("X-CSRF-Token"), sess["csrf"]):
            self._refused(sess["user"], target, "missing or wrong CSRF token", 403)
        return sess

    def _refused(self, user: str, target: str, reason: str, status: int) -> NoReturn:
        """One audit line for a request refused before any write; raise its HTTP error."""
        self.core.audit.record(user=user, via="web", target=target, value=None,
                               outcome="refused", reason=reason,
                               kind=ACCESS if status in (401, 403) else MALFORMED)
        raise _http_error(status, reason)

    def _require(self, request: web.Request) -> dict[str, Any]:
        sess = self._session(request)
        if sess is None:
            raise web.HTTPUnauthorized(text="not logged in")
        return sess

    # --- pages and data ----------------------------------------------------------------------
    async def loop_page(self, request: web.Request) -> web.Response:
        sess = self._session(request)
        if sess is None:
            raise web.HTTPSeeOther("/login")
        loop = request.match_info["name"]
        if loop not in self.core.specs:
            raise web.HTTPNotFound(text=f"no loop {loop!r}")
        html = _static("faceplate.html").decode()
        html = (html.replace("{{loop}}", loop).replace("{{csrf}}", sess["csrf"])
                .replace("{{user}}", sess["user"]).replace("{{role}}", sess["role"])
                .replace("{{stale_s}}", f"{self.stale_s:g}"))
        return web.Response(text=html, content_type="text/html")

    async def static(self, request: web.Request) -> web.Response:
        name = request.match_info["file"]
        ext = name[name.rfind("."):] if "." in name else ""
        if "/" in name or ".." in name or ext not in _STATIC_TYPES:
            raise web.HTTPNotFound()
        try:
            body = _static(name)
        except (FileNotFoundError, IsADirectoryError):
            raise web.HTTPNotFound() from None
        return web.Response(body=body, content_type=_STATIC_TYPES[ext])

    def _loop_of(self, request: web.Request) -> str:
        loop = request.query.get("loop", "")
        if loop not in self.core.specs or not loop:
            raise web.HTTPNotFound(text=f"no loop {loop!r}")
        return loop

    async def state(self, request: web.Request) -> web.Response:
        self._require(request)
        loop = self._loop_of(request)
        core = self.core
        fields = [{**spec.as_dict(), "unit": core.unit(loop, spec)}
                  for spec in core.specs[loop].values()]
        body = {"loop": loop, "fields": fields, "state": core.snap.get("loops", {}).get(loop),
                "t": core.snap.get("t"), "wall": core.snap.get("wall"), "now": time.time(),
                "stopped": core.snap.get("stopped"), "info": core.info.get(loop),
                "trend": {"fields": ["t", "PV", "SP", "CV", "band_lo", "band_hi"],
                          "rows": list(core.trend[loop])},
                "units": {"pv": core.unit(loop, core.specs[loop]["PV"]),
                          "cv": core.unit(loop, core.specs[loop]["CV"])}}
        return web.json_response(body)

    async def events(self, request: web.Request) -> web.StreamResponse:
        self._require(request)
        loop = self._loop_of(request)
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                           "Cache-Control": "no-store"})
        await resp.prepare(request)
        last_t: Any = None
        try:
            while True:
                ev = self._new
                try:
                    await asyncio.wait_for(ev.wait(), 15.0)
                except TimeoutError:
                    await resp.write(b": keep-alive\n\n")
                    continue
                snap = self.core.snap
                stopped = snap.get("stopped")
                state = snap.get("loops", {}).get(loop)
                if stopped is None and (state is None or state.get("t") == last_t):
                    continue
                last_t = state.get("t") if state else None
                info = self.core.info.get(loop, {})
                msg = {"state": state, "info_version": info.get("version"),
                       "wall": snap.get("wall"), "now": time.time(), "stopped": stopped}
                await resp.write(f"data: {json.dumps(msg)}\n\n".encode())
                if stopped is not None:
                    break
                await asyncio.sleep(SSE_MIN_PERIOD_S)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return resp

    async def command(self, request: web.Request) -> web.Response:
        """A write or command: 200 when the runtime applied it, else the status of the
        refusal's kind with ``{"ok": false, "reason", "kind"}``."""
        sess = self._check_post(request)
        try:
            body = await request.json()
            loop, name, value = body.get("loop"), body["name"], body.get("value", True)
            if not isinstance(name, str) or (loop is not None and not isinstance(loop, str)):
                raise TypeError
        except (ValueError, KeyError, TypeError, AttributeError):
            reason = "malformed request: expected JSON {loop, name, value}"
            self.core.audit.record(user=sess["user"], via="web", target="command", value=None,
                                   outcome="refused", reason=reason, kind=MALFORMED)
            return web.json_response({"ok": False, "reason": reason, "kind": MALFORMED},
                                     status=400)
        refusal = await self.core.submit(sess["user"], sess["role"], "web", loop, name, value)
        if refusal is None:
            return web.json_response({"ok": True, "reason": "", "kind": ""})
        return web.json_response({"ok": False, "reason": refusal.reason, "kind": refusal.kind},
                                 status=HTTP_STATUS.get(refusal.kind, 409))


def _http_error(status: int, reason: str) -> web.HTTPException:
    cls = {400: web.HTTPBadRequest, 401: web.HTTPUnauthorized}.get(status, web.HTTPForbidden)
    return cls(text=reason)


__all__ = ["COOKIE", "SSE_MIN_PERIOD_S", "SESSION_TTL_S", "STALE_S", "HTTP_STATUS", "WebFaceplate"]
