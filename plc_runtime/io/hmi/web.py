"""The web faceplate (aiohttp): a page per loop, live over server-sent events.

Routes: ``/login`` (a token, or a user name and password), ``/`` (the loops),
``/loop/<name>`` (the faceplate), ``/api/state`` (snapshot, trend, models, fields),
``/api/events`` (SSE: one message per new snapshot, at most 5 per second),
``/api/command`` (POST: an operator write or command), ``/logout``; ``/static/...``.

Security: a session cookie (random id, HttpOnly, SameSite=Strict) after the login; every
POST needs the session's CSRF token in the ``X-CSRF-Token`` header and, when the browser
sends an ``Origin``, the same origin as the page.  All writes go through
:meth:`HmiCore.submit` (role, whitelist, range, the runtime's own check, the audit log).
The ``?token=`` in the printed URL is traded for the cookie and dropped from the address.
"""

from __future__ import annotations

import asyncio
import json
import secrets
import time
from importlib import resources
from typing import Any

from aiohttp import web

from plc_runtime.io.hmi.security import OPERATOR, same_secret

COOKIE = "softplc_hmi"
SSE_MIN_PERIOD_S = 0.2
SESSION_TTL_S = 12 * 3600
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
        raise web.HTTPSeeOther("/login")

    def _check_post(self, request: web.Request) -> dict[str, Any]:
        sess = self._session(request)
        if sess is None:
            raise web.HTTPUnauthorized(text="not logged in")
        if not same_secret(request.headers.get("X-CSRF-Token"), sess["csrf"]):
            self.core.audit.record(user=sess["user"], via="web", target="request", value=None,
                                   outcome="refused", reason="missing or wrong CSRF token")
            raise web.HTTPForbidden(text="missing or wrong CSRF token")
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"{request.scheme}://{request.host}":
            raise web.HTTPForbidden(text=f"cross-origin request from {origin} refused")
        return sess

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
                .replace("{{user}}", sess["user"]).replace("{{role}}", sess["role"]))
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
                "t": core.snap.get("t"), "info": core.info.get(loop),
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
        last_t = None
        try:
            while True:
                ev = self._new
                try:
                    await asyncio.wait_for(ev.wait(), 15.0)
                except TimeoutError:
                    await resp.write(b": keep-alive\n\n")
                    continue
                state = self.core.snap.get("loops", {}).get(loop)
                if state is None or state.get("t") == last_t:
                    continue
                last_t = state.get("t")
                info = self.core.info.get(loop, {})
                msg = {"state": state, "info_version": info.get("version")}
                await resp.write(f"data: {json.dumps(msg)}\n\n".encode())
                await asyncio.sleep(SSE_MIN_PERIOD_S)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return resp

    async def command(self, request: web.Request) -> web.Response:
        sess = self._check_post(request)
        try:
            body = await request.json()
            loop, name, value = body.get("loop"), body["name"], body.get("value", True)
            if not isinstance(name, str) or (loop is not None and not isinstance(loop, str)):
                raise TypeError
        except (ValueError, KeyError, TypeError, AttributeError):
            return web.json_response({"ok": False, "reason": "malformed request: expected "
                                      "{loop, name, value}"}, status=400)
        ok, reason = await self.core.submit(sess["user"], sess["role"], "web", loop, name, value)
        status = 200 if ok else (403 if "may not write" in reason else 409)
        return web.json_response({"ok": ok, "reason": reason}, status=status)


__all__ = ["COOKIE", "SSE_MIN_PERIOD_S", "SESSION_TTL_S", "WebFaceplate"]
