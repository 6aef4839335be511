"""Every refusal of the operator's tools: its status, its audit lines, whether anything
changed, and how many refused writes were answered Good (target: each refusal a Bad
status / 4xx and exactly one audit line; 0 Good).

    python benchmarks/hmi_refusals.py --json benchmarks/results/hmi_refusals.json

The double-tank session of configs/double_tank_hmi.yaml runs on the wall clock (speed-up
20) held in its first VALIDATE step (a 400 s validation window).  An asyncua client
(Basic256Sha256 Sign & Encrypt) as the operator, a viewer and anonymous, and HTTP requests
with the token session, make every kind of refused write or call once: out of range, NaN,
the wrong type (OPC UA variant, JSON type), read-only, an input, the wrong session step,
a call with arguments, no access, a wrong password, cross-origin, a wrong CSRF token, not
logged in, malformed, an unknown field.  Per attempt: the status (OPC UA code or HTTP),
the new audit lines and whether K, SP, mode or the session step changed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
import threading
import time
import urllib.error
import urllib.request
from http.cookiejar import CookieJar
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]

from asyncua import Client, ua  # noqa: E402
from asyncua.crypto.cert_gen import setup_self_signed_certificate  # noqa: E402
from cryptography.x509.oid import ExtendedKeyUsageOID  # noqa: E402

from plc_runtime.config.registry import build_executor  # noqa: E402
from plc_runtime.config.schema import parse_config  # noqa: E402
from plc_runtime.io.can.system import free_port  # noqa: E402

PASSWORD = "benchmark password 123"
VIEWER_PASSWORD = "benchmark viewer password"
NS = "urn:softplc:hmi"
S = ua.StatusCodes


class Run:
    """The runtime in a thread, its HMI on free ports, the audit log in ``tmp``."""

    def __init__(self, tmp: Path) -> None:
        data = yaml.safe_load((ROOT / "configs" / "double_tank_hmi.yaml").read_text())
        data["runtime"].update(speedup=20.0, out=str(tmp / "out"), duration=5000.0)
        hmi = next(d for d in data["io"] if d["type"] == "hmi")
        hmi["web"] = {"port": free_port(), "token": "auto"}
        hmi["opcua"] = {"port": free_port(), "anonymous": "read", "pki": str(tmp / "pki")}
        hmi["users"]["viewer"] = {"password_env": "SOFTPLC_HMI_VIEWER_PASSWORD",
                                  "role": "viewer"}
        hmi["audit_log"] = str(tmp / "audit.log")
        task = data["tasks"][0]
        task["watchdog"] = {"max_exec_s": 1.0}
        session = task["programs"][0]
        session["validation"].update(settle=2.0, window=400.0)
        session["log"] = None
        self.executor = build_executor(parse_config(data, "double_tank_hmi.yaml"))
        self.session = self.executor.tasks[0].programs[0]
        self.driver = next(d for d in self.executor.tasks[0].drivers if d.name == "hmi")
        self.audit_path = tmp / "audit.log"
        self.thread = threading.Thread(target=self.executor.run, daemon=True)

    def __enter__(self) -> Run:
        self.thread.start()
        self.wait(lambda: self.driver.urls, 60, "the HMI")
        self.wait(lambda: self.session.plan[0][0] == "VALIDATE", 60, "VALIDATE")
        return self

    def __exit__(self, *exc: Any) -> None:
        self.executor.request_stop("benchmark finished")
        self.thread.join(60)

    def wait(self, predicate: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise SystemExit(f"hmi_refusals: error: timed out waiting for {what}")
            time.sleep(0.05)

    def audit_lines(self) -> int:
        return len(self.audit_path.read_text().splitlines()) if self.audit_path.exists() else 0

    def state(self) -> tuple[Any, ...]:
        s = self.session
        return (s.pid.K, s.pid.Ti, s.r0, s.pid.mode, s.plan[0][0])


class Tally:
    def __init__(self, run: Run) -> None:
        self.run, self.rows = run, []

    def attempt(self, via: str, what: str, status: Any, n0: int, s0: tuple[Any, ...],
                expected: Any) -> None:
        good = status in (0, 200)
        self.rows.append({"via": via, "what": what, "status": _name(status),
                          "expected": _name(expected), "as_expected": status == expected,
                          "good": good, "audit_lines": self.run.audit_lines() - n0,
                          "changed": self.run.state() != s0})


def _name(code: Any) -> str:
    if isinstance(code, int) and code > 1000:
        return ua.StatusCode(code).name
    return str(code)


async def _status(coro: Any) -> int:
    try:
        await coro
    except ua.UaStatusCodeError as err:
        return err.code
    return 0


async def _client(url: str, tmp: Path, user: str | None, password: str | None) -> Client:
    key, cert = tmp / "client_key.pem", tmp / "client_cert.der"
    if not key.exists():
        await setup_self_signed_certificate(key, cert, "urn:bench:client", "localhost",
                                            [ExtendedKeyUsageOID.CLIENT_AUTH],
                                            {"commonName": "hmi benchmark client"})
    client = Client(url, timeout=10)
    client.application_uri = "urn:bench:client"
    if user is not None:
        client.set_user(user)
        client.set_password(password)
    await client.set_security_string(f"Basic256Sha256,SignAndEncrypt,{cert},{key}")
    await client.connect()
    return client


async def _opcua(run: Run, tally: Tally, tmp: Path) -> None:
    url = run.driver.urls["opcua"]
    D, I32, STR = ua.VariantType.Double, ua.VariantType.Int32, ua.VariantType.String
    client = await _client(url, tmp, "operator", PASSWORD)
    try:
        idx = await client.get_namespace_index(NS)
        loop = await client.nodes.objects.get_child([f"{idx}:SoftPLC", f"{idx}:Loops",
                                                     f"{idx}:lower_tank"])
        image = await client.nodes.objects.get_child([f"{idx}:SoftPLC", f"{idx}:Image"])
        node = {n: await loop.get_child(f"{idx}:{n}")
                for n in ("K", "PV", "mode", "Start", "Accept", "Abort")}
        node["level"] = await image.get_child(f"{idx}:level")
        writes = [("K = 20 during VALIDATE", "K", 20.0, D, S.BadInvalidState),
                  ("K = -5", "K", -5.0, D, S.BadOutOfRange),
                  ("K = 1e9", "K", 1e9, D, S.BadOutOfRange),
                  ("K = NaN", "K", float("nan"), D, S.BadOutOfRange),
                  ("K as a String", "K", "20", STR, S.BadTypeMismatch),
                  ("K as an Int32", "K", 20, I32, S.BadTypeMismatch),
                  ("mode = CASCADE", "mode", "CASCADE", STR, S.BadOutOfRange),
                  ("mode as a Double", "mode", 1.0, D, S.BadTypeMismatch),
                  ("PV (read-only)", "PV", 0.2, D, S.BadNotWritable),
                  ("level (an input)", "level", 0.2, D, S.BadNotWritable)]
        for what, name, value, vt, expected in writes:
            n0, s0 = run.audit_lines(), run.state()
            status = await _status(node[name].write_value(ua.DataValue(ua.Variant(value, vt))))
            tally.attempt("opcua", what, status, n0, s0, expected)
        for what, name, args in (("Start during VALIDATE", "Start", ()),
                                 ("Accept with nothing to accept", "Accept", ()),
                                 ("Abort with no experiment", "Abort", ()),
                                 ("Start(1.0)", "Start", (ua.Variant(1.0, D),))):
            n0, s0 = run.audit_lines(), run.state()
            status = await _status(loop.call_method(node[name], *args))
            tally.attempt("opcua", what, status, n0, s0,
                          S.BadInvalidArgument if args else S.BadInvalidState)
    finally:
        await client.disconnect()
    for user, password in (("viewer", VIEWER_PASSWORD), (None, None)):
        other = await _client(url, tmp, user, password)
        try:
            idx = await other.get_namespace_index(NS)
            loop = await other.nodes.objects.get_child([f"{idx}:SoftPLC", f"{idx}:Loops",
                                                        f"{idx}:lower_tank"])
            n0, s0 = run.audit_lines(), run.state()
            status = await _status((await loop.get_child(f"{idx}:SP")).write_value(
                ua.DataValue(ua.Variant(0.16, D))))
            tally.attempt("opcua", f"SP by {user or 'anonymous'}", status, n0, s0,
                          S.BadUserAccessDenied)
            n0, s0 = run.audit_lines(), run.state()
            status = await _status(loop.call_method(await loop.get_child(f"{idx}:Start")))
            tally.attempt("opcua", f"Start by {user or 'anonymous'}", status, n0, s0,
                          S.BadUserAccessDenied)
        finally:
            await other.disconnect()
    n0, s0 = run.audit_lines(), run.state()
    status = 0
    try:
        bad = await _client(url, tmp, "operator", "not the password")
        await bad.disconnect()
    except ua.UaError as err:
        status = getattr(err, "code", S.BadUserAccessDenied)
    tally.attempt("opcua", "a wrong password", status, n0, s0, S.BadUserAccessDenied)


def _web(run: Run, tally: Tally) -> None:
    base = run.driver.urls["web"].split("?")[0]
    opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(CookieJar()))
    page = opener.open(run.driver.urls["web"], timeout=10).read().decode()
    csrf = page.split('name="hmi-csrf" content="')[1].split('"')[0]

    def post(body: Any, headers: dict[str, str] | None = None, session: bool = True) -> int:
        req = urllib.request.Request(base + "api/command", method="POST",
                                     data=json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json",
                                              "X-CSRF-Token": csrf, **(headers or {})})
        try:
            resp = (opener.open(req, timeout=10) if session
                    else urllib.request.urlopen(req, timeout=10))
            return int(resp.status)
        except urllib.error.HTTPError as err:
            return int(err.code)

    k20 = {"loop": "lower_tank", "name": "K", "value": 20.0}
    cases: list[tuple[str, Any, dict[str, str] | None, bool, int]] = [
        ("K = 20 during VALIDATE", k20, None, True, 409),
        ("K as the string '20'", {**k20, "value": "20"}, None, True, 422),
        ("K = true", {**k20, "value": True}, None, True, 422),
        ("K = 1e9", {**k20, "value": 1e9}, None, True, 422),
        ("SP = 5", {"loop": "lower_tank", "name": "SP", "value": 5}, None, True, 422),
        ("PV (read-only)", {"loop": "lower_tank", "name": "PV", "value": 0.1}, None, True, 403),
        ("no such field", {"loop": "lower_tank", "name": "Kp", "value": 1.0}, None, True, 404),
        ("start during VALIDATE", {"loop": "lower_tank", "name": "start"}, None, True, 409),
        ("cross-origin", k20, {"Origin": "http://evil.example"}, True, 403),
        ("wrong CSRF token", k20, {"X-CSRF-Token": "x"}, True, 403),
        ("not logged in", k20, None, False, 401),
        ("malformed", ["not", "an", "object"], None, True, 400)]
    for what, body, headers, session, expected in cases:
        n0, s0 = run.audit_lines(), run.state()
        tally.attempt("web", what, post(body, headers, session), n0, s0, expected)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args(argv)
    os.environ["SOFTPLC_HMI_PASSWORD"] = PASSWORD
    os.environ["SOFTPLC_HMI_VIEWER_PASSWORD"] = VIEWER_PASSWORD
    with tempfile.TemporaryDirectory() as tmp_dir, Run(Path(tmp_dir)) as run:
        tally = Tally(run)
        asyncio.run(_opcua(run, tally, Path(tmp_dir)))
        _web(run, tally)
        rows = tally.rows
    print(f"{'via':<6} {'attempt':<32} {'status':<22} {'audit':>5} {'changed':>7}")
    for r in rows:
        print(f"{r['via']:<6} {r['what']:<32} {r['status']:<22} {r['audit_lines']:>5} "
              f"{'yes' if r['changed'] else 'no':>7}")
    summary = {"refusals": len(rows), "answered_good": sum(r["good"] for r in rows),
               "status_as_expected": sum(r["as_expected"] for r in rows),
               "exactly_one_audit_line": sum(r["audit_lines"] == 1 for r in rows),
               "changed_something": sum(r["changed"] for r in rows)}
    print(f"\n{summary['refusals']} refusals: {summary['answered_good']} answered Good, "
          f"{summary['status_as_expected']} with the expected Bad status / 4xx, "
          f"{summary['exactly_one_audit_line']} with exactly one audit line, "
          f"{summary['changed_something']} changed something")
    met = (summary["answered_good"] == 0 and summary["changed_something"] == 0
           and summary["status_as_expected"] == summary["exactly_one_audit_line"]
           == summary["refusals"])
    print(f"target (each refusal Bad / 4xx and one audit line, 0 Good): "
          f"{'met' if met else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"benchmark": "hmi_refusals", "date": time.strftime("%Y-%m-%d"),
             "summary": summary, "target_met": met, "attempts": rows}, indent=1) + "\n")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
