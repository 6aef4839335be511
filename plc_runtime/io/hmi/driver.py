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
    REQUIRED,
    Key,
    Section,
    check_mapping,
    check_pair,
    declare,
    fail,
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
HMI_USER = declare("driver hmi.users", Section("users.NAME", (
    Key("role", "string", "operator", "operator: read, write, call; viewer: read only",
        choices=tuple(ROLES)),
    Key("password_env", "string", None, "environment variable holding the password, read by "
        "the server process (give this or password_hash)"),
    Key("password_hash", "string", None, "a pbkdf2_sha256$... hash made with `python -m "
        "plc_runtime.io.hmi.security` (give this or password_env)"),
), doc="One user of both servers, under the user name; a password is never written into "
       "the configuration."))

HMI_WEB = declare("driver hmi.web", Section("web", (
    Key("port", "integer", 8080, "TCP port of the web faceplate (on host)", min=1,
        max=65535),
    Key("token", "string", "auto", "the login token: auto (random, 192 bits, printed in the "
        "URL at start), env:NAME (an environment variable, at least 16 characters) or null "
        "(users only)", allow_none=True),
), doc="The web faceplate; `web: true` = these defaults, `web: null` or `false` = off."))

HMI_OPCUA = declare("driver hmi.opcua", Section("opcua", (
    Key("port", "integer", 4840, "TCP port of the OPC UA server (on host)", min=1,
        max=65535),
    Key("anonymous", "any", False, "anonymous access: false (none) or read (browse, read, "
        "subscribe; never write)"),
    Key("pki", "string", None, "directory of the server's certificate and key (relative to "
        "this file); default ~/.local/state/softplc/opcua"),
), doc="The OPC UA server (Basic256Sha256 Sign & Encrypt); `opcua: true` = these defaults, "
       "`opcua: null` or `false` = off."))

HMI_LOOP = declare("driver hmi.loops", Section("loops.NAME", (
    Key("program", "string", REQUIRED, "the program (by name) whose faceplate this loop is; "
        "the entry may be just this name"),
    Key("limits", "dict", {}, "faceplate field (K, Ti, Td, SP, ...) -> [min, max] an "
        "operator may write, within the program's own ranges", item="pair"),
), doc="One loop of the faceplate, under its name; default: every program with a "
       "faceplate, under its own name."))

HMI = declare("driver hmi", Section("hmi", (
    Key("host", "string", "127.0.0.1", "address both servers bind to; anything wider: put "
        "TLS in front (docs/HMI.md)"),
    Key("publish_interval", "number", 0.05, "task time between snapshots to the servers",
        units="s", gt=0.0, max=3600.0),
    Key("web", "mapping", {}, "see driver hmi.web", section=HMI_WEB, allow_none=True),
    Key("opcua", "mapping", {}, "see driver hmi.opcua", section=HMI_OPCUA, allow_none=True),
    Key("users", "dict", {}, "user name -> see driver hmi.users", section=HMI_USER),
    Key("units", "dict", {}, "image variable -> its engineering unit (OPC UA EUInformation, "
        "UNECE codes: m, V, m3/s, ...)", item="string"),
    Key("writable", "dict", {}, "the image whitelist: variable -> [min, max] an operator may "
        "write (null for a BOOL); inputs are never writable", item="any"),
    Key("loops", "dict", None, "loop name -> see driver hmi.loops; default every program "
        "with a faceplate", section=HMI_LOOP),
    Key("audit_log", "string", "hmi_audit.log", "every write attempt, one JSON line, mode "
        "0600 (relative to runtime.out, else to this file); null: none", allow_none=True),
    Key("audit_max_bytes", "integer", 10_000_000, "the audit log is rotated past this size",
        units="bytes", min=4096),
    Key("audit_backups", "integer", 5, "rotated audit logs kept (.1 the newest)", min=1,
        max=1000),
    Key("nice", "integer", 5, "niceness of the server process", min=0, max=19),
    Key("stale_s", "number", 5.0, "without an update for this long the page says stale",
        units="s", gt=0.0, max=86_400.0),
    Key("trend_s", "number", 600.0, "task time kept for the page's trend", units="s",
        gt=0.0, max=86_400.0),
    Key("start_timeout", "number", 30.0, "wall time the server process has to report ready",
        units="s", gt=0.0, max=3600.0),
), doc="The operator servers, OPC UA and web faceplate, in a child process (docs/HMI.md)."))
#: the declared keys of a ``type: hmi`` entry
UNIT_KEYS = set(HMI.names)


def _shorthands(params: Any, where: str) -> dict[str, Any]:
    """``web``/``opcua``: true = the defaults, false = off (null); ``loops.NAME: program``
    = ``{program: program}``."""
    out = {k: v for k, v in check_mapping(params, where).items() if k not in ("type", "task")}
    for key in ("web", "opcua"):
        if out.get(key) is True:
            out[key] = {}
        elif out.get(key) is False:
            out[key] = None
    loops = out.get("loops")
    if isinstance(loops, dict):
        out["loops"] = {name: {"program": e} if isinstance(e, str) else e
                        for name, e in loops.items()}
    return out


def make_hmi(params: dict[str, Any], where: str, build: Any) -> HmiDriver:
    """The ``hmi`` driver from its configuration entry (see docs/HMI.md)."""
    p = HMI.check(_shorthands(params, where), where)
    try:
        import aiohttp  # noqa: F401
        import asyncua  # noqa: F401
    except ImportError as exc:
        raise fail(where, f"the hmi driver needs asyncua and aiohttp ({exc}); install "
                          "softplc-autotuner[hmi]") from None
    image: ProcessImage = build.image
    units = p["units"]
    for var in units:
        if var not in image:
            raise fail(key_path(key_path(where, "units"), var), "not a declared image variable")

    users = _parse_users(p["users"], where)
    web, opcua = p["web"], p["opcua"]
    if web is None and opcua is None:
        raise fail(where, "neither web nor opcua is enabled")
    if web is not None:
        _set_web_token(web, key_path(key_path(where, "web"), "token"), bool(users))
    if opcua is not None:
        _check_opcua(opcua, key_path(where, "opcua"), bool(users), build)

    loops = _parse_loops(p["loops"], where, build)
    whitelist = _parse_writable(p["writable"], where, image)
    publish = p["publish_interval"]
    server_config = {
        "host": p["host"], "web": web, "opcua": opcua,
        "users": [u.__dict__ for u in users], "image": _image_fields(image, whitelist, units),
        "units": units, "loops": {n: {"bindings": b} for n, (_, b) in loops.items()},
        "audit_log": _audit_path(p["audit_log"], build),
        **{k: p[k] for k in ("audit_max_bytes", "audit_backups", "nice", "stale_s",
                             "trend_s")},
        "poll_s": min(max(publish, 0.02), 0.1)}
    return HmiDriver(server_config, {n: fp for n, (fp, _) in loops.items()}, whitelist,
                     publish, p["start_timeout"])


def _audit_path(audit: str | None, build: Any) -> str | None:
    """The audit log: relative to runtime.out, else to the configuration file."""
    if not audit:
        return None
    path = Path(audit)
    out = getattr(build.runtime, "out", None)
    return str(path if path.is_absolute() else
               (Path(out) / path if out else build.resolve(audit)))


def _image_fields(image: ProcessImage, whitelist: dict[str, FieldSpec],
                  units: dict[str, str]) -> list[dict[str, Any]]:
    """Every image variable as the servers show it: type, direction, unit, writable range."""
    fields = []
    for name in image.names():
        decl = image.declaration(name)
        wl = whitelist.get(name)
        fields.append({"name": name, "type": decl.type, "direction": decl.direction,
                       "unit": units.get(name, ""), "writable": wl is not None,
                       "range": list(wl.range) if wl is not None and wl.range else None})
    return fields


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


def _parse_users(raw: dict[str, dict[str, Any]], where: str) -> list[UserEntry]:
    uw = key_path(where, "users")
    users = []
    for name, entry in raw.items():
        ew = key_path(uw, name)
        env, phash = entry["password_env"], entry["password_hash"]
        if (env is None) == (phash is None):
            raise fail(ew, "needs exactly one of password_env (an environment variable) or "
                           "password_hash (python -m plc_runtime.io.hmi.security)")
        if phash is not None and not phash.startswith("pbkdf2_sha256$"):
            raise fail(key_path(ew, "password_hash"), "must be a pbkdf2_sha256$... hash "
                                                      "(python -m plc_runtime.io.hmi.security)")
        users.append(UserEntry(str(name), entry["role"], phash, env))
    return users


def _parse_loops(raw: dict[str, dict[str, Any]] | None, where: str,
                 build: Any) -> dict[str, tuple[Faceplate, dict[str, str]]]:
    programs = build.extras.get("programs", {})
    lw = key_path(where, "loops")
    if raw is None:  # every program with a faceplate, under its own name
        raw = {name: {"program": name, "limits": {}} for name, p in programs.items()
               if isinstance(p, Faceplate)}
    out: dict[str, tuple[Faceplate, dict[str, str]]] = {}
    for loop, entry in raw.items():
        ew = key_path(lw, loop)
        prog = programs.get(entry["program"])
        if prog is None:
            raise fail(key_path(ew, "program"), f"no program named {entry['program']!r} "
                                                f"(programs: {', '.join(programs) or 'none'})")
        if not isinstance(prog, Faceplate):
            raise fail(key_path(ew, "program"), f"program {entry['program']!r} has no faceplate")
        _set_limits(prog, entry["limits"], key_path(ew, "limits"))
        bindings: dict[str, str] = getattr(prog, "faceplate_bindings", dict)()
        out[str(loop)] = (prog, bindings)
    return out


def _set_limits(prog: Faceplate, limits: dict[str, tuple[float, float]], where: str) -> None:
    """An operator's ranges for ``prog``'s faceplate fields (each [min, max])."""
    for field_name, (low, high) in limits.items():
        if low > high:
            raise fail(key_path(where, field_name), "must be [min, max] with min <= max")
    if not limits:
        return
    setter = getattr(prog, "set_faceplate_limits", None)
    if setter is None:
        raise fail(where, "this program's ranges are fixed")
    reason = setter(dict(limits))
    if reason:
        raise fail(where, reason)


def _parse_writable(raw: dict[str, Any], where: str,
                    image: ProcessImage) -> dict[str, FieldSpec]:
    """The image whitelist: each variable declared, not an input, with a range by type."""
    ww = key_path(where, "writable")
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
        low, high = check_pair(rng, vw)
        if low > high:
            raise fail(vw, "must be [min, max] with min <= max (a numeric variable's range)")
        out[var] = FieldSpec(var, decl.type, writable=True, range=(low, high))
    return out


__all__ = ["SNAP_BYTES", "INFO_BYTES", "MAX_COMMANDS_PER_SCAN", "finite_or_none",
           "json_clean", "HmiDriver", "HMI", "HMI_USER", "HMI_WEB", "HMI_OPCUA", "HMI_LOOP",
           "UNIT_KEYS", "make_hmi"]
