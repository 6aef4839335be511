"""The HMI driver (type ``hmi``): the runtime's side of the operator servers.

Per scan it does two small things at the scan boundary, never waiting for anything:

* ``latch_inputs`` (start of a scan, before the programs): drain the operator-write queue
  (a non-blocking pipe from the server process), check each write again against the
  whitelist, the declared IEC type and the range, apply it (an image variable, or a loop's
  ``faceplate_command``) and note the outcome (accepted, or refused with its kind and
  reason) for the server to report.  A write that arrives after its deadline (the server
  has already told the operator it was not applied) is refused, never applied late;
* ``housekeeping`` (end of a scan): at most every ``publish_interval`` s of task time, and
  at once when there are new acknowledgements, copy a snapshot of the image and of each
  faceplate into shared memory (:mod:`.shm`, a seqlock: the reader retries, the writer
  never waits);
* ``run_ended`` (the run is over, before ``close``): a last snapshot that says how and when
  the runtime stopped, for the faceplate to show.

The servers (OPC UA, web) run in a child process started in ``open`` (niced, tied to this
process's lifetime); it authenticates, checks, and logs every write with who and when.
If the server process dies, the run goes on without an HMI (counted in the diagnostics).
"""

from __future__ import annotations

import errno
import json
import logging
import math
import os
import select
import subprocess
import time
from pathlib import Path
from typing import Any

from plc_runtime.config.schema import (
    check_keys,
    check_mapping,
    fail,
    get_dict,
    get_float,
    get_int,
    get_str,
    key_path,
)
from plc_runtime.core.image import ProcessImage
from plc_runtime.core.program import IODriver
from plc_runtime.io.hmi.faceplate import (
    INTERNAL,
    STATE,
    TIMEOUT,
    UNKNOWN,
    Faceplate,
    FieldSpec,
    Refusal,
    check_value,
)
from plc_runtime.io.hmi.security import ROLES, UserEntry, new_token
from plc_runtime.io.hmi.shm import PayloadTooLarge, SeqlockWriter

log = logging.getLogger(__name__)

SNAP_BYTES = 1 << 16      # the scalar snapshot (image + faceplate values)
INFO_BYTES = 1 << 20      # per loop: models, Bode data, suggestion, notes
MAX_COMMANDS_PER_SCAN = 16
_INF = math.inf


def finite_or_none(value: Any) -> Any:
    """JSON has no NaN/inf: a non-finite float becomes None (null)."""
    if isinstance(value, float) and (value != value or value in (_INF, -_INF)):
        return None
    return value


def json_clean(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None, tuples as lists (deep)."""
    if isinstance(obj, float):
        return finite_or_none(obj)
    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return json_clean(obj.tolist())
    return obj


class HmiDriver(IODriver):
    """See the module doc. ``server_config`` is what the server process needs to start."""

    name = "hmi"

    def __init__(self, server_config: dict[str, Any], loops: dict[str, Faceplate],
                 image_whitelist: dict[str, FieldSpec], publish_interval: float,
                 start_timeout: float = 30.0) -> None:
        self.server_config = server_config
        self.loops = loops
        self.specs = {name: {f.name: f for f in fp.faceplate_spec()} for name, fp in loops.items()}
        self.image_whitelist = image_whitelist
        self.publish_interval = publish_interval
        self.start_timeout = start_timeout
        self.writer: SeqlockWriter | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        self._cmd_fd: int | None = None
        self._life_fd: int | None = None
        self._pending = b""
        self._last_pub = -_INF
        self._info_versions: dict[str, int] = {}
        self.acks: list[list[Any]] = []
        self._new_acks = False
        self._last_image: dict[str, Any] = {}
        self.stopped: dict[str, Any] | None = None
        self.urls: dict[str, str] = {}
        self.counts = {"snapshots": 0, "snapshots_dropped": 0, "commands": 0, "accepted": 0,
                       "refused": 0, "malformed": 0, "errors": 0, "server_lost": 0}

    # --- start and stop ------------------------------------------------------------------
    def open(self) -> None:
        from plc_runtime.io.can.system import _command  # the lifetime-tied child command

        slots = {"snap": SNAP_BYTES, **{f"info:{n}": INFO_BYTES for n in self.loops}}
        self.writer = SeqlockWriter(slots)
        cmd_r, cmd_w = os.pipe()
        life_r, life_w = os.pipe()
        os.set_blocking(cmd_r, False)
        cfg = dict(self.server_config, shm=self.writer.name, layout=self.writer.layout,
                   cmd_fd=cmd_w, life_fd=life_r,
                   loops={n: {**self.server_config["loops"][n],
                              "spec": [f.as_dict() for f in self.specs[n].values()]}
                          for n in self.loops})
        try:
            self.proc = subprocess.Popen(
                _command(["-m", "plc_runtime.io.hmi.server"]), stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, pass_fds=(cmd_w, life_r), env=_env())
        except OSError:
            for fd in (cmd_r, cmd_w, life_r, life_w):
                os.close(fd)
            self.writer.close()
            raise
        os.close(cmd_w)
        os.close(life_r)
        self._cmd_fd, self._life_fd = cmd_r, life_w
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps(cfg).encode())
            self.proc.stdin.close()
            line = _read_line(self.proc.stdout, self.start_timeout)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise RuntimeError(f"hmi: the server process did not start: {exc}") from None
        if not line.startswith("READY "):
            self.close()
            raise RuntimeError(f"hmi: the server process did not start: {line or 'no output'}")
        self.urls = json.loads(line[6:])
        self.proc.stdout.close()
        for what, url in self.urls.items():
            print(f"hmi: {what} {url}", flush=True)

    def close(self) -> None:
        if self._life_fd is not None:
            os.close(self._life_fd)  # EOF: the server stops cleanly
            self._life_fd = None
        if self.proc is not None:
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(3.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            self.proc = None
        if self._cmd_fd is not None:
            os.close(self._cmd_fd)
            self._cmd_fd = None
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    # --- the scan boundary -----------------------------------------------------------------
    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        """Apply the operator writes queued since the last scan (at most 16 per scan)."""
        fd = self._cmd_fd
        if fd is None:
            return
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            chunk = None
        except OSError as exc:
            if exc.errno != errno.EAGAIN:
                self.counts["errors"] += 1
            chunk = None
        if chunk == b"":  # the server process closed its end: it is gone
            self.counts["server_lost"] += 1
            os.close(fd)
            self._cmd_fd = None
            log.warning("hmi: the server process has gone; the run goes on without it")
            return
        if chunk:
            self._pending += chunk
        done = 0
        while b"\n" in self._pending and done < MAX_COMMANDS_PER_SCAN:
            line, self._pending = self._pending.split(b"\n", 1)
            done += 1
            self._apply(image, line)

    def _apply(self, image: ProcessImage, line: bytes) -> None:
        self.counts["commands"] += 1
        try:
            cmd = json.loads(line)
            req, loop, name, value = cmd["id"], cmd.get("loop"), cmd["name"], cmd.get("value")
            expires = cmd.get("expires")
        except (ValueError, KeyError, TypeError):
            self.counts["malformed"] += 1
            return
        refusal: Refusal | None
        if isinstance(expires, (int, float)) and time.monotonic() > expires:
            refusal = Refusal(TIMEOUT, "not applied: it reached the runtime after its "
                                       "deadline (the run was paused or overloaded)")
        else:
            try:
                refusal = self._apply_checked(image, loop, name, value)
            except Exception as exc:  # a faceplate bug must not fault the scan
                log.exception("hmi: applying %s failed", name)
                refusal = Refusal(INTERNAL, f"internal error: {type(exc).__name__}: {exc}")
        self.counts["accepted" if refusal is None else "refused"] += 1
        self.acks.append([req, refusal is None, refusal.reason if refusal else "",
                          refusal.kind if refusal else ""])
        del self.acks[:-64]
        self._new_acks = True

    def _apply_checked(self, image: ProcessImage, loop: str | None, name: str,
                       value: Any) -> Refusal | None:
        if loop is None:
            spec = self.image_whitelist.get(name)
            if spec is None:
                return Refusal(UNKNOWN, f"{name} is not on the write whitelist")
            checked, refusal = check_value(spec, value)
            if refusal is not None:
                return refusal
            image[name] = checked
            return None
        fp = self.loops.get(loop)
        if fp is None:
            return Refusal(UNKNOWN, f"no loop {loop!r}")
        spec = self.specs[loop].get(name)
        if spec is None:
            return Refusal(UNKNOWN, f"{loop} has no field {name!r}")
        checked, refusal = check_value(spec, value)
        if refusal is not None:
            return refusal
        reason = fp.faceplate_command(name, checked)
        return None if reason is None else Refusal(STATE, reason)

    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        """Nothing: the HMI has no process outputs (its snapshot is taken in housekeeping,
        after every driver of the task has published)."""

    def housekeeping(self, image: ProcessImage, now: float) -> None:
        """Copy the snapshot into shared memory (at most every publish_interval s, at once
        when a write was acknowledged: the operator's client waits for the answer)."""
        if self.writer is None or (now - self._last_pub < self.publish_interval
                                   and not self._new_acks):
            return
        self._publish(image, now)

    def run_ended(self, reason: str, now: float) -> None:
        """The run is over: a last snapshot saying how and when (the faceplate shows it)."""
        self.stopped = {"reason": reason, "t": finite_or_none(now), "wall": time.time()}
        self._publish(None, now)

    def _publish(self, image: ProcessImage | None, now: float) -> None:
        writer = self.writer
        if writer is None:
            return
        self._last_pub = now
        self._new_acks = False
        try:
            loops = {}
            for name, fp in self.loops.items():
                loops[name] = {k: finite_or_none(v) for k, v in fp.faceplate_state().items()}
                version, info = fp.faceplate_info()
                if version != self._info_versions.get(name):
                    self._info_versions[name] = version
                    data = json.dumps({"version": version, **json_clean(info)}).encode()
                    writer.write(f"info:{name}", data)
            values = image.snapshot() if image is not None else self._last_image
            self._last_image = values
            snap = {"t": now, "wall": time.time(),
                    "image": {k: finite_or_none(v) for k, v in values.items()},
                    "loops": loops, "acks": self.acks, "versions": self._info_versions,
                    "stopped": self.stopped}
            writer.write("snap", json.dumps(snap).encode())
            self.counts["snapshots"] += 1
        except PayloadTooLarge:
            self.counts["snapshots_dropped"] += 1
        except Exception:
            self.counts["errors"] += 1
            log.exception("hmi: snapshot failed")

    def diagnostics(self) -> dict[str, Any]:
        return dict(self.counts, urls=self.urls)


def _env() -> dict[str, str]:
    """The child's environment: this source tree importable (an editable or plain checkout)."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[3])
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _read_line(stream: Any, timeout: float) -> str:
    """One line from the child's stdout within ``timeout`` s (its READY or ERROR line)."""
    deadline = time.monotonic() + timeout
    buf = b""
    fd = stream.fileno()
    while b"\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError(f"no READY line within {timeout:g} s")
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            data = os.read(fd, 4096)
            if not data:
                break
            buf += data
    return buf.decode(errors="replace").strip()


# --- configuration -----------------------------------------------------------------------
UNIT_KEYS = {"host", "publish_interval", "users", "web", "opcua", "loops", "writable",
             "units", "audit_log", "audit_max_bytes", "audit_backups", "nice", "trend_s",
             "start_timeout", "stale_s"}


def make_hmi(params: dict[str, Any], where: str, build: Any) -> HmiDriver:
    """The ``hmi`` driver from its configuration entry (see docs/HMI.md)."""
    check_keys(params, UNIT_KEYS | {"type", "task"}, where)
    try:
        import aiohttp  # noqa: F401
        import asyncua  # noqa: F401
    except ImportError as exc:
        raise fail(where, f"the hmi driver needs asyncua and aiohttp ({exc}); install "
                          "softplc-autotuner[hmi]") from None
    image: ProcessImage = build.image
    host = get_str(params, "host", where, "127.0.0.1")
    publish = get_float(params, "publish_interval", where, 0.05, gt=0.0)
    units = get_dict(params, "units", where, {})
    for var, unit in units.items():
        if var not in image:
            raise fail(key_path(key_path(where, "units"), var), "not a declared image variable")
        if not isinstance(unit, str):
            raise fail(key_path(key_path(where, "units"), var), "must be a unit string")

    users = _parse_users(params, where)
    web = _parse_server(params, "web", where, 8080)
    opcua = _parse_server(params, "opcua", where, 4840)
    if web is None and opcua is None:
        raise fail(where, "neither web nor opcua is enabled")
    if web is not None:
        _set_web_token(web, key_path(key_path(where, "web"), "token"), bool(users))
    if opcua is not None:
        _check_opcua(opcua, key_path(where, "opcua"), bool(users), build)

    loops = _parse_loops(params, where, build)
    whitelist = _parse_writable(params, where, image)
    out = getattr(build.runtime, "out", None)
    audit = get_str(params, "audit_log", where, "hmi_audit.log", allow_none=True)
    audit_path = None
    if audit:
        p = Path(audit)
        audit_path = str(p if p.is_absolute() else (Path(out) / p if out else build.resolve(audit)))
    image_fields = []
    for name in image.names():
        decl = image.declaration(name)
        wl = whitelist.get(name)
        image_fields.append({"name": name, "type": decl.type, "direction": decl.direction,
                             "unit": units.get(name, ""), "writable": wl is not None,
                             "range": list(wl.range) if wl is not None and wl.range else None})
    server_config = {
        "host": host, "web": web, "opcua": opcua,
        "users": [u.__dict__ for u in users], "image": image_fields, "units": units,
        "loops": {n: {"bindings": b} for n, (_, b) in loops.items()},
        "audit_log": audit_path,
        "audit_max_bytes": get_int(params, "audit_max_bytes", where, 10_000_000, min=4096),
        "audit_backups": get_int(params, "audit_backups", where, 5, min=1),
        "nice": get_int(params, "nice", where, 5, min=0),
        "stale_s": get_float(params, "stale_s", where, 5.0, gt=0.0),
        "trend_s": get_float(params, "trend_s", where, 600.0, gt=0.0),
        "poll_s": min(max(publish, 0.02), 0.1)}
    return HmiDriver(server_config, {n: fp for n, (fp, _) in loops.items()}, whitelist,
                     publish, get_float(params, "start_timeout", where, 30.0, gt=0.0))


def _set_web_token(web: dict[str, Any], tw: str, has_users: bool) -> None:
    """The web server's token from its setting: auto (random), env:NAME or null."""
    token = web.pop("token", "auto")
    if token == "auto":
        web["token"] = new_token()
    elif isinstance(token, str) and token.startswith("env:"):
        value = os.environ.get(token[4:])
        if not value or len(value) < 16:
            raise fail(tw, f"environment variable {token[4:]} is unset or shorter than "
                           "16 characters")
        web["token"] = value
    elif token is None:
        web["token"] = None
        if not has_users:
            raise fail(tw, "no token and no users: nobody could log in")
    else:
        raise fail(tw, "must be 'auto', 'env:NAME' or null (a token is never written "
                       "into the configuration)")


def _check_opcua(opcua: dict[str, Any], ow: str, has_users: bool, build: Any) -> None:
    """The OPC UA server's anonymous access (false or read) and its PKI directory."""
    anon = opcua.get("anonymous", False)
    if anon not in (False, "read"):
        raise fail(key_path(ow, "anonymous"), "must be false or 'read' (anonymous access "
                                              "is never more than read-only)")
    if not has_users and not anon:
        raise fail(ow, "no users: nobody could connect (add users or anonymous: read)")
    pki = opcua.get("pki")
    if pki is None:
        state = os.environ.get("XDG_STATE_HOME") or os.path.expanduser("~/.local/state")
        opcua["pki"] = str(Path(state) / "softplc" / "opcua")
    else:
        opcua["pki"] = str(build.resolve(str(pki)))


def _parse_users(params: dict[str, Any], where: str) -> list[UserEntry]:
    uw = key_path(where, "users")
    raw = get_dict(params, "users", where, {})
    users = []
    for name, entry in raw.items():
        ew = key_path(uw, name)
        check_mapping(entry, ew)
        check_keys(entry, {"role", "password_env", "password_hash"}, ew)
        role = get_str(entry, "role", ew, "operator", choices=ROLES)
        env = get_str(entry, "password_env", ew, None, allow_none=True)
        phash = get_str(entry, "password_hash", ew, None, allow_none=True)
        if (env is None) == (phash is None):
            raise fail(ew, "needs exactly one of password_env (an environment variable) or "
                           "password_hash (python -m plc_runtime.io.hmi.security)")
        if phash is not None and not phash.startswith("pbkdf2_sha256$"):
            raise fail(key_path(ew, "password_hash"), "must be a pbkdf2_sha256$... hash "
                                                      "(python -m plc_runtime.io.hmi.security)")
        users.append(UserEntry(str(name), role, phash, env))
    return users


def _parse_server(params: dict[str, Any], key: str, where: str,
                  default_port: int) -> dict[str, Any] | None:
    if key not in params:
        return {"port": default_port}
    sw = key_path(where, key)
    raw = params[key]
    if raw is None or raw is False:
        return None
    if raw is True:
        raw = {}
    check_mapping(raw, sw)
    allowed = {"port", "token"} if key == "web" else {"port", "anonymous", "pki"}
    check_keys(raw, allowed, sw)
    out = dict(raw)
    out["port"] = get_int(raw, "port", sw, default_port, min=1)
    if out["port"] > 65535:
        raise fail(key_path(sw, "port"), "must be <= 65535")
    if key == "opcua":
        out["anonymous"] = raw.get("anonymous", False)
    return out


def _parse_loops(params: dict[str, Any], where: str,
                 build: Any) -> dict[str, tuple[Faceplate, dict[str, str]]]:
    programs = build.extras.get("programs", {})
    lw = key_path(where, "loops")
    raw = get_dict(params, "loops", where, None)
    if raw is None:  # every program with a faceplate, under its own name
        raw = {name: {"program": name} for name, p in programs.items()
               if isinstance(p, Faceplate)}
    out: dict[str, tuple[Faceplate, dict[str, str]]] = {}
    for loop, entry in raw.items():
        ew = key_path(lw, loop)
        if isinstance(entry, str):
            entry = {"program": entry}
        check_mapping(entry, ew)
        check_keys(entry, {"program", "limits"}, ew, required={"program"})
        prog = programs.get(entry["program"])
        if prog is None:
            raise fail(key_path(ew, "program"), f"no program named {entry['program']!r} "
                                                f"(programs: {', '.join(programs) or 'none'})")
        if not isinstance(prog, Faceplate):
            raise fail(key_path(ew, "program"), f"program {entry['program']!r} has no faceplate")
        limits = get_dict(entry, "limits", ew, {})
        for field_name, rng in limits.items():
            rw = key_path(key_path(ew, "limits"), field_name)
            if not (isinstance(rng, list) and len(rng) == 2
                    and all(isinstance(v, (int, float)) for v in rng) and rng[0] <= rng[1]):
                raise fail(rw, "must be [min, max] with min <= max")
        setter = getattr(prog, "set_faceplate_limits", None)
        if limits:
            if setter is None:
                raise fail(key_path(ew, "limits"), "this program's ranges are fixed")
            reason = setter({k: (float(a), float(b)) for k, (a, b) in limits.items()})
            if reason:
                raise fail(key_path(ew, "limits"), reason)
        bindings: dict[str, str] = getattr(prog, "faceplate_bindings", dict)()
        out[str(loop)] = (prog, bindings)
    return out


def _parse_writable(params: dict[str, Any], where: str,
                    image: ProcessImage) -> dict[str, FieldSpec]:
    ww = key_path(where, "writable")
    raw = get_dict(params, "writable", where, {})
    out = {}
    for var, rng in raw.items():
        vw = key_path(ww, var)
        if var not in image:
            raise fail(vw, "not a declared image variable")
        decl = image.declaration(var)
        if decl.direction == "input":
            raise fail(vw, "an input is overwritten by its driver every scan; not writable")
        if decl.type == "BOOL":
            if rng is not None:
                raise fail(vw, "a BOOL takes no range (null)")
            out[var] = FieldSpec(var, "BOOL", writable=True)
            continue
        if not (isinstance(rng, list) and len(rng) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng)
                and rng[0] <= rng[1]):
            raise fail(vw, "must be [min, max] with min <= max (a numeric variable's range)")
        out[var] = FieldSpec(var, decl.type, writable=True, range=(float(rng[0]), float(rng[1])))
    return out


__all__ = ["SNAP_BYTES", "INFO_BYTES", "MAX_COMMANDS_PER_SCAN", "finite_or_none",
           "json_clean", "HmiDriver", "UNIT_KEYS", "make_hmi"]
