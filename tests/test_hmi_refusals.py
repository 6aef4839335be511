"""Every refusal of the operator's tools, through asyncua's client and over HTTP, during a
real-time run held in its first VALIDATE step (speed-up 20, a 400 s validation window).

Each refused write or call: the Bad status (or HTTP status) of its kind, exactly one audit
line, and nothing changed in the runtime; no refused write is answered Good.
"""

from __future__ import annotations

import asyncio
import json
import urllib.error
import urllib.request
from http.cookiejar import CookieJar

import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import ua  # noqa: E402
from hmi_runtime import PASSWORD, VIEWER_PASSWORD, HmiRun  # noqa: E402
from test_hmi_opcua import _client_cert, _connect, _node  # noqa: E402

S = ua.StatusCodes


@pytest.fixture
def run(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTPLC_HMI_PASSWORD", PASSWORD)
    monkeypatch.setenv("SOFTPLC_HMI_VIEWER_PASSWORD", VIEWER_PASSWORD)
    with HmiRun(tmp_path, anonymous="read", settle=2.0, window=400.0) as r:
        r.wait(lambda: r.session.plan[0][0] == "VALIDATE", 30, "the first VALIDATE step")
        yield r


def _audit_since(run, n0):
    return [json.loads(line) for line in run.audit()[n0:]]


def _unchanged(run):
    s = run.session
    return (s.pid.K, s.pid.Ti, s.pid.Td, s.pid.b, s.r0, s.pid.mode, s.plan[0][0])


def test_every_refusal_is_a_bad_status_one_audit_line_and_no_change(run, tmp_path):
    before = _unchanged(run)
    assert before[0] == 10.0 and before[-1] == "VALIDATE"
    results = asyncio.run(_opcua_refusals(run, tmp_path))
    results += _web_refusals(run)
    assert _unchanged(run) == before  # nothing changed
    assert run.driver.counts["accepted"] == 0
    goods = [what for what, (status, _) in results if status in (0, 200)]
    assert goods == [], f"refused writes answered Good: {goods}"
    print(f"\n{len(results)} refusals, {len(goods)} answered Good")


def _check(results, run, what, status, expected, n0, target, kind, user="operator"):
    """One refusal: its status, then exactly one new audit line for it."""
    lines = _audit_since(run, n0)
    results.append((what, (status, lines)))
    assert status == expected, f"{what}: status {status}, expected {expected}"
    assert len(lines) == 1, f"{what}: {len(lines)} audit lines: {lines}"
    (line,) = lines
    assert (line["outcome"], line["target"], line["kind"], line["user"]) == (
        "refused", target, kind, user), f"{what}: {line}"
    assert line["reason"], f"{what}: no reason in {line}"


async def _status_of(coro):
    try:
        await coro
    except ua.UaStatusCodeError as err:
        return err.code
    return 0


async def _opcua_refusals(run, tmp):
    key, cert = await _client_cert(tmp)
    url = run.opcua_url
    results: list = []
    client = await _connect(url, key, cert, "operator", PASSWORD)
    try:
        loop = await _node(client, "Loops", "lower_tank")
        idx = loop.nodeid.NamespaceIndex
        node = {n: await loop.get_child(f"{idx}:{n}")
                for n in ("K", "SP", "PV", "mode", "Start", "Accept", "Abort")}
        level = await (await _node(client, "Image")).get_child(f"{idx}:level")

        def dv(value, vt):
            return ua.DataValue(ua.Variant(value, vt))

        D, I32, STR = ua.VariantType.Double, ua.VariantType.Int32, ua.VariantType.String
        writes = [
            ("K = 20 during VALIDATE", node["K"], dv(20.0, D), S.BadInvalidState,
             "lower_tank.K", "state"),
            ("K = -5", node["K"], dv(-5.0, D), S.BadOutOfRange, "lower_tank.K", "range"),
            ("K = 1e9", node["K"], dv(1e9, D), S.BadOutOfRange, "lower_tank.K", "range"),
            ("K = NaN", node["K"], dv(float("nan"), D), S.BadOutOfRange, "lower_tank.K",
             "range"),
            ("K as the String '20'", node["K"], dv("20", STR), S.BadTypeMismatch,
             "lower_tank.K", "type"),
            ("K as an Int32", node["K"], dv(20, I32), S.BadTypeMismatch, "lower_tank.K",
             "type"),
            ("mode = CASCADE", node["mode"], dv("CASCADE", STR), S.BadOutOfRange,
             "lower_tank.mode", "range"),
            ("mode as a Double", node["mode"], dv(1.0, D), S.BadTypeMismatch,
             "lower_tank.mode", "type"),
            ("PV (read-only)", node["PV"], dv(0.2, D), S.BadNotWritable, "lower_tank.PV",
             "read_only"),
            ("level (an input)", level, dv(0.2, D), S.BadNotWritable, "image.level",
             "read_only"),
        ]
        for what, target_node, value, expected, target, kind in writes:
            n0 = len(run.audit())
            status = await _status_of(target_node.write_value(value))
            _check(results, run, what, status, expected, n0, target, kind)

        calls = [("Start during VALIDATE", "Start", S.BadInvalidState, "lower_tank.start"),
                 ("Accept with nothing to accept", "Accept", S.BadInvalidState,
                  "lower_tank.accept"),
                 ("Abort with no experiment", "Abort", S.BadInvalidState, "lower_tank.abort")]
        for what, name, expected, target in calls:
            n0 = len(run.audit())
            status = await _status_of(loop.call_method(node[name]))
            _check(results, run, what, status, expected, n0, target, "state")
        # the reason travels with the Bad status as the method's output
        res = await loop.session.call([ua.CallMethodRequest(
            ObjectId=loop.nodeid, MethodId=node["Start"].nodeid, InputArguments=[])])
        assert res[0].StatusCode.value == S.BadInvalidState
        assert "not waiting for a start" in res[0].OutputArguments[0].Value
        n0 = len(run.audit())
        status = await _status_of(loop.call_method(node["Start"], ua.Variant(1.0, D)))
        _check(results, run, "Start(1.0)", status, S.BadInvalidArgument, n0,
               "lower_tank.start", "malformed")
    finally:
        await client.disconnect()

    for who, password in (("viewer", VIEWER_PASSWORD), (None, None)):
        other = await _connect(url, key, cert, who, password)
        user = who or "anonymous"
        try:
            loop = await _node(other, "Loops", "lower_tank")
            idx = loop.nodeid.NamespaceIndex
            sp = await loop.get_child(f"{idx}:SP")
            n0 = len(run.audit())
            status = await _status_of(sp.write_value(ua.DataValue(ua.Variant(
                0.16, ua.VariantType.Double))))
            _check(results, run, f"SP by {user}", status, S.BadUserAccessDenied, n0,
                   "lower_tank.SP", "access", user)
            n0 = len(run.audit())
            status = await _status_of(loop.call_method(await loop.get_child(f"{idx}:Start")))
            _check(results, run, f"Start by {user}", status, S.BadUserAccessDenied, n0,
                   "lower_tank.start", "access", user)
        finally:
            await other.disconnect()

    n0 = len(run.audit())
    status = 0
    try:
        bad = await _connect(url, key, cert, "operator", "not the password")
        await bad.disconnect()
    except ua.UaError as err:
        status = getattr(err, "code", -1)
    _check(results, run, "a wrong password", status, S.BadUserAccessDenied, n0, "login",
           "access")
    return results


def _web_refusals(run):
    """The same refusals over HTTP with a session (the token login), and the requests
    refused before any write (no session, CSRF, cross-origin)."""
    base = run.web_url.split("?")[0]
    jar = CookieJar()
    opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(jar))
    page = opener.open(run.web_url, timeout=10).read().decode()  # token -> cookie
    csrf = page.split('name="hmi-csrf" content="')[1].split('"')[0]
    results: list = []

    def post(body, headers=None, use_opener=True):
        req = urllib.request.Request(base + "api/command", method="POST",
                                     data=json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json",
                                              "X-CSRF-Token": csrf, **(headers or {})})
        try:
            resp = (opener.open(req, timeout=10) if use_opener
                    else urllib.request.urlopen(req, timeout=10))
            return resp.status, resp.read()
        except urllib.error.HTTPError as err:
            return err.code, err.read()

    cases = [
        ("web K = 20 during VALIDATE", {"name": "K", "value": 20.0}, 409, "lower_tank.K",
         "state"),
        ("web K as the string '20'", {"name": "K", "value": "20"}, 422, "lower_tank.K", "type"),
        ("web K = true", {"name": "K", "value": True}, 422, "lower_tank.K", "type"),
        ("web K = 1e9", {"name": "K", "value": 1e9}, 422, "lower_tank.K", "range"),
        ("web SP = 5", {"name": "SP", "value": 5}, 422, "lower_tank.SP", "range"),
        ("web PV", {"name": "PV", "value": 0.1}, 403, "lower_tank.PV", "read_only"),
        ("web no such field", {"name": "Kp", "value": 1.0}, 404, "lower_tank.Kp", "unknown"),
        ("web start during VALIDATE", {"name": "start"}, 409, "lower_tank.start", "state"),
    ]
    for what, body, expected, target, kind in cases:
        n0 = len(run.audit())
        status, raw = post({"loop": "lower_tank", **body})
        _check(results, run, what, status, expected, n0, target, kind, "token")
        reply = json.loads(raw)
        assert reply["ok"] is False and reply["kind"] == kind and reply["reason"]
    n0 = len(run.audit())
    status, _ = post({"loop": "lower_tank", "name": "K", "value": 20.0},
                     {"Origin": "http://evil.example"})
    _check(results, run, "web cross-origin", status, 403, n0, "command", "access", "token")
    n0 = len(run.audit())
    status, _ = post({"loop": "lower_tank", "name": "K", "value": 20.0}, {"X-CSRF-Token": "x"})
    _check(results, run, "web wrong CSRF token", status, 403, n0, "command", "access", "token")
    n0 = len(run.audit())
    status, _ = post({"loop": "lower_tank", "name": "K", "value": 20.0}, use_opener=False)
    _check(results, run, "web not logged in", status, 401, n0, "command", "access",
           "anonymous")
    n0 = len(run.audit())
    status, _ = post(["not", "an", "object"])
    _check(results, run, "web malformed", status, 400, n0, "command", "malformed", "token")
    return results
