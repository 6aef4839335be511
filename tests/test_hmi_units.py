"""HMI parts without servers: the seqlock, the write checks, the driver's write queue,
passwords, and configuration errors that name the key."""

from __future__ import annotations

import json
import os

import pytest
import yaml
from hmi_runtime import CONFIG

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.io.hmi.driver import HmiDriver
from plc_runtime.io.hmi.faceplate import COMMAND, FieldSpec, check_value
from plc_runtime.io.hmi.security import UserDirectory, UserEntry, hash_password, verify_password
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
        value, reason = check_value(k, bad)
        assert value is None and "outside its range [0.5, 200]" in reason
    assert "not a finite" in check_value(k, float("nan"))[1]
    assert "not a REAL" in check_value(k, "ten")[1]
    assert "not a REAL" in check_value(k, True)[1]
    assert "read-only" in check_value(FieldSpec("PV"), 1.0)[1]
    mode = FieldSpec("mode", "STRING", writable=True, choices=("AUTO", "MANUAL"))
    assert "not one of AUTO, MANUAL" in check_value(mode, "CASCADE")[1]
    assert check_value(FieldSpec("c", "BOOL", writable=True), "true") == (True, None)
    assert check_value(FieldSpec("start", COMMAND), None) == (True, None)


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
            {"id": 5, "loop": "tank", "name": "start", "value": True}]
    os.write(w, b"".join(json.dumps(c).encode() + b"\n" for c in cmds) + b"not json\n")
    drv.latch_inputs(image, 0.0, 0.1)
    acks = {a[0]: (a[1], a[2]) for a in drv.acks}
    assert acks[1] == (True, "") and image["confirm"] is True
    assert acks[2] == (False, "level is not on the write whitelist") and image["level"] == 0.1
    assert not acks[3][0] and "outside its range" in acks[3][1]
    assert acks[4] == (True, "")
    assert acks[5] == (False, "not waiting for a start (step SETTLE)")
    assert loop.calls == [("K", 20.0), ("start", True)]  # the K = 1e9 never reached it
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
])
def test_configuration_errors_name_the_key(change, message):
    with pytest.raises(ConfigError, match=None) as err:
        _config_with(change)
    assert message in str(err.value)
