"""HMI parts without servers: the seqlock, the write checks, the driver's write queue,
passwords, and configuration errors that name the key."""

from __future__ import annotations

import json
import math
import os
import stat
import time

import pytest
import yaml
from hmi_runtime import CONFIG

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.io.hmi.driver import HmiDriver
from plc_runtime.io.hmi.faceplate import (
    COMMAND,
    RANGE,
    READ_ONLY,
    STATE,
    TIMEOUT,
    TYPE,
    UNKNOWN,
    FieldSpec,
    check_value,
)
from plc_runtime.io.hmi.security import (
    AuditLog,
    UserDirectory,
    UserEntry,
    hash_password,
    verify_password,
)
from plc_runtime.io.hmi.shm import PayloadTooLarge, SeqlockReader, SeqlockWriter


def test_seqlock_gives_whole_snapshots_once():
    w = SeqlockWriter({"snap": 64, "info": 16})
    try:
        r = SeqlockReader(w.name, w.layout)
        assert r.read("snap") is None  # never written
        w.write("snap", b"scan 1")
        assert r.read("snap") == b"scan 1"
        assert r.read("snap") is None  # unchanged since the last read
        w.write("snap", b"scan 2, longer")
        w.write("info", b"x")
        assert r.read("snap") == b"scan 2, longer" and r.read("info") == b"x"
        assert r.read("snap", if_newer=False) == b"scan 2, longer"
        with pytest.raises(PayloadTooLarge):
            w.write("info", b"y" * 17)
        assert r.read("info", if_newer=False) == b"x"  # a refused write changed nothing
        r.close()
    finally:
        w.close()


def test_check_value_whitelist_range_type():
    k = FieldSpec("K", "REAL", writable=True, range=(0.5, 200.0))
    assert check_value(k, 10) == (10.0, None)
    for bad in (-5.0, 1e9):
        value, refusal = check_value(k, bad)
        assert value is None and refusal.kind == RANGE
        assert "outside its range [0.5, 200]" in refusal.reason
    assert check_value(k, float("nan"))[1] == (RANGE, "K: nan is not a finite number")
    assert "read-only" in check_value(FieldSpec("PV"), 1.0)[1].reason
    assert check_value(FieldSpec("PV"), 1.0)[1].kind == READ_ONLY
    mode = FieldSpec("mode", "STRING", writable=True, choices=("AUTO", "MANUAL"))
    assert "not one of AUTO, MANUAL" in check_value(mode, "CASCADE")[1].reason
    assert check_value(FieldSpec("c", "BOOL", writable=True), True) == (True, None)
    assert check_value(FieldSpec("start", COMMAND), None) == (True, None)


@pytest.mark.parametrize("iec, value", [
    ("REAL", "20"), ("REAL", "ten"), ("REAL", True), ("REAL", None), ("REAL", [1.0]),
    ("LREAL", {"v": 1}), ("INT", 2.5), ("INT", "3"), ("INT", True), ("DINT", 1.0e3 + 0.5),
    ("BOOL", "true"), ("BOOL", 1), ("BOOL", 0.0), ("STRING", 5), ("STRING", None)])
def test_a_value_of_another_type_is_refused_never_converted(iec, value):
    spec = FieldSpec("x", iec, writable=True)
    checked, refusal = check_value(spec, value)
    assert checked is None and refusal.kind == TYPE
    assert refusal.reason.startswith("x: ") and f"is not a {iec}" in refusal.reason


def test_iec_integer_widths_and_the_real_range_are_checked():
    assert check_value(FieldSpec("n", "INT", writable=True), 32767) == (32767, None)
    assert check_value(FieldSpec("n", "INT", writable=True), 7.0) == (7, None)  # JSON 7.0
    assert check_value(FieldSpec("n", "INT", writable=True), 32768)[1] == (
        RANGE, "n = 32768 is outside the INT range [-32768, 32767]")
    assert check_value(FieldSpec("n", "DINT", writable=True), 32768) == (32768, None)
    assert check_value(FieldSpec("n", "DINT", writable=True), 1 << 31)[1].kind == RANGE
    assert check_value(FieldSpec("r", "REAL", writable=True), 1e39)[1].kind == RANGE
    assert check_value(FieldSpec("r", "LREAL", writable=True), 1e39) == (1e39, None)
    assert check_value(FieldSpec("r", "REAL", writable=True), 3) == (3.0, None)  # widening


class _Loop:
    """A faceplate that records commands; refuses 'start' like a session not in WAIT."""

    def __init__(self):
        self.calls = []

    def faceplate_spec(self):
        return [FieldSpec("K", "REAL", writable=True, range=(0.5, 200.0)),
                FieldSpec("start", COMMAND)]

    def faceplate_state(self):
        return {"K": 10.0, "remaining_s": float("nan")}

    def faceplate_info(self):
        return 1, {"models": {}}

    def faceplate_command(self, name, value):
        self.calls.append((name, value))
        return "not waiting for a start (step SETTLE)" if name == "start" else None


def test_driver_applies_queued_writes_at_the_scan_start_and_refuses_with_reasons():
    image = ProcessImage([ImageVar("level", "REAL", 0.1, "input"),
                          ImageVar("confirm", "BOOL", False, "memory")])
    loop = _Loop()
    drv = HmiDriver({"loops": {"tank": {}}}, {"tank": loop},
                    {"confirm": FieldSpec("confirm", "BOOL", writable=True)}, 0.05)
    r, w = os.pipe()
    os.set_blocking(r, False)
    drv._cmd_fd = r
    cmds = [{"id": 1, "loop": None, "name": "confirm", "value": True},
            {"id": 2, "loop": None, "name": "level", "value": 0.2},
            {"id": 3, "loop": "tank", "name": "K", "value": 1e9},
            {"id": 4, "loop": "tank", "name": "K", "value": 20.0},
            {"id": 5, "loop": "tank", "name": "start", "value": True},
            {"id": 6, "loop": "tank", "name": "K", "value": "20"},
            {"id": 7, "loop": "tank", "name": "K", "value": 30.0,
             "expires": time.monotonic() - 0.1}]
    os.write(w, b"".join(json.dumps(c).encode() + b"\n" for c in cmds) + b"not json\n")
    drv.latch_inputs(image, 0.0, 0.1)
    acks = {a[0]: (a[1], a[2], a[3]) for a in drv.acks}
    assert acks[1] == (True, "", "") and image["confirm"] is True
    assert acks[2] == (False, "level is not on the write whitelist", UNKNOWN)
    assert image["level"] == 0.1
    assert not acks[3][0] and "outside its range" in acks[3][1] and acks[3][2] == RANGE
    assert acks[4] == (True, "", "")
    assert acks[5] == (False, "not waiting for a start (step SETTLE)", STATE)
    assert acks[6][0] is False and acks[6][2] == TYPE  # a string is not a REAL
    assert acks[7][0] is False and acks[7][2] == TIMEOUT  # too late: never applied
    # only the two acceptable ones reached the faceplate
    assert loop.calls == [("K", 20.0), ("start", True)]
    assert drv.counts["malformed"] == 1
    os.close(w)
    drv.latch_inputs(image, 0.1, 0.1)  # EOF: the server has gone; the scan goes on
    assert drv.counts["server_lost"] == 1 and drv._cmd_fd is None
    drv.latch_inputs(image, 0.2, 0.1)


def test_passwords_are_hashed_and_checked():
    h = hash_password("s3cret", iterations=1000)
    assert h.startswith("pbkdf2_sha256$1000$") and "s3cret" not in h
    assert verify_password("s3cret", h) and not verify_password("S3cret", h)
    assert not verify_password("s3cret", "plain")
    users = UserDirectory([UserEntry("op", "operator", password_hash=h),
                           UserEntry("env", "viewer", password_env="HMI_TEST_UNSET_VAR")])
    assert users.authenticate("op", "s3cret") == "operator"
    assert users.authenticate("op", "wrong") is None
    assert users.authenticate("nobody", "s3cret") is None
    assert users.authenticate("env", "") is None and users.missing_secrets() == ["env"]


def _config_with(change):
    data = yaml.safe_load(CONFIG.read_text())
    hmi = next(d for d in data["io"] if d["type"] == "hmi")
    change(hmi)
    return build_executor(parse_config(data, "hmi.yaml"))


@pytest.mark.parametrize("change, message", [
    (lambda h: h["opcua"].update(anonymous="write"),
     "hmi.yaml:io[1].opcua.anonymous: must be false or 'read'"),
    (lambda h: h["writable"].update(level=[0, 1]), "io[1].writable.level: an input"),
    (lambda h: h["users"]["operator"].update(password="x"), "io[1].users.operator"),
    (lambda h: h["web"].update(token="literal-token-in-the-file"), "io[1].web.token"),
    (lambda h: h["loops"]["lower_tank"].update(program="nope"),
     "io[1].loops.lower_tank.program: no program named 'nope'"),
    (lambda h: h["loops"]["lower_tank"]["limits"].update(Kp=[1, 2]),
     "io[1].loops.lower_tank.limits: no limit for Kp"),
    (lambda h: h.update(units={"nope": "m"}), "io[1].units.nope: not a declared"),
    (lambda h: h["web"].update(prot=8081), "io[1].web.prot: unknown key (allowed: port, token)"),
    (lambda h: h["opcua"].update(port=70000), "io[1].opcua.port: must be <= 65535"),
    (lambda h: h["users"]["operator"].update(role="admin"),
     "io[1].users.operator.role: must be one of operator, viewer"),
    (lambda h: h.update(writable={"pump": [1, 0]}), "io[1].writable.pump: must be [min, max]"),
    (lambda h: h["loops"]["lower_tank"]["limits"].update(K=[5, 1]),
     "io[1].loops.lower_tank.limits.K: must be [min, max] with min <= max"),
    (lambda h: h.update(loops={"x": {"limits": {}}}), "io[1].loops.x.program: missing required"),
    (lambda h: h.update(nice=40), "io[1].nice: must be <= 19"),
    (lambda h: h.update(web=False, opcua=None), "io[1]: neither web nor opcua is enabled"),
])
def test_configuration_errors_name_the_key(change, message):
    with pytest.raises(ConfigError, match=None) as err:
        _config_with(change)
    assert message in str(err.value)


def test_shorthands_web_true_opcua_false_and_a_loop_by_program_name():
    def change(h):
        h.update(web=True, opcua=False, loops={"tank": "autotune_session"})

    hmi = next(d for t in _config_with(change).tasks for d in t.drivers
               if isinstance(d, HmiDriver))
    assert hmi.server_config["opcua"] is None
    assert hmi.server_config["web"]["port"] == 8080 and hmi.server_config["web"]["token"]
    assert list(hmi.loops) == ["tank"]


def _no_constant(name):
    pytest.fail(f"{name} in the audit log: not strict JSON")


def test_audit_log_is_strict_json_mode_0600_and_rotated_by_size(tmp_path):
    path = tmp_path / "audit.log"
    path.write_text("")
    path.chmod(0o644)  # a file left with a wider mode is narrowed on the first line
    audit = AuditLog(path, max_bytes=4096, backups=2)
    odd = [math.nan, math.inf, -math.inf, b"\x00\xff", "x" * 5000, {"deep": [[[1]]]}, None]
    for value in odd:
        audit.record(user="op", via="opcua", target="lower_tank.K", value=value,
                     outcome="refused", reason="test", kind=TYPE)
    for k in range(60):
        audit.record(user="op", via="web", target="lower_tank.SP", value=0.1 * k,
                     outcome="applied")
    files = [path, path.with_name("audit.log.1"), path.with_name("audit.log.2")]
    assert all(f.exists() for f in files) and not path.with_name("audit.log.3").exists()
    for f in files:
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
        assert f.stat().st_size <= 4096
        for line in f.read_text().splitlines():
            entry = json.loads(line, parse_constant=_no_constant)
            assert set(entry) == {"time", "user", "via", "target", "value", "outcome",
                                  "reason", "kind", "request"}
    # the newest lines are in the current file, the oldest kept one in .2
    assert json.loads(path.read_text().splitlines()[-1])["value"] == pytest.approx(5.9)
    first = AuditLog(tmp_path / "other.log")
    entry = first.record(user="op", via="opcua", target="t", value=math.nan,
                         outcome="refused")
    assert entry["value"] == "nan"
