"""The alive-counter freshness rule, per-signal plausibility, and the strict
checking of every nested can_io key (one error naming the key)."""

import itertools

import can
import pytest

from plc_runtime.config.schema import ConfigError
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.io.can.codec import AliveTracker, FrameCodec
from plc_runtime.io.can.driver import CanIO
from tests.test_can_io import send_pv, wait_for

_channels = itertools.count()


def test_tracker_rejects_repeated_stale_and_replayed_counters():
    t = AliveTracker()
    assert t.check("m", 5) is None
    assert t.check("m", 5) == "repeated_alive"
    assert t.check("m", 4) == "stale_alive"          # one behind: a late or replayed frame
    assert t.check("m", 14) == "stale_alive"         # 7 behind (mod 16)
    assert t.check("m", 6) is None and t.gaps == 0
    assert t.check("m", 9) is None and t.gaps == 1   # 2 lost, accepted, counted


def test_tracker_resynchronises_to_a_restarted_sender():
    t = AliveTracker()
    for a in (10, 11, 12):
        assert t.check("m", a) is None
    # the sender restarts at 5: 7 behind 12 -> rejected, until 3 in a row count up by one
    assert t.check("m", 5) == "stale_alive"
    assert t.check("m", 6) == "stale_alive"
    assert t.check("m", 7) is None
    assert t.check("m", 8) is None


def test_replayed_frame_is_counted_and_not_applied():
    channel = f"fresh_{next(_channels)}"
    drv = CanIO({"bus": {"interface": "virtual", "channel": channel},
                 "inputs": [{"var": "y", "message": "IO_AI1", "signal": "PV"}]}, "t")
    node = can.Bus(interface="virtual", channel=channel)
    codec = FrameCodec()
    image = ProcessImage([])
    drv.open()
    try:
        send_pv(node, codec, 1.0, 7)
        send_pv(node, codec, 2.0, 8)
        send_pv(node, codec, 99.0, 7)          # the frame of counter 7 again: replayed
        assert wait_for(lambda: sum(drv.rx.counts.values()) == 3)
        drv.latch_inputs(image, 0.0, 0.1)
        assert image["y"] == 2.0
        assert drv.rx.counts["stale_alive"] == 1 and drv.rx.counts["valid"] == 2
    finally:
        drv.close()
        node.shutdown()


def test_implausible_value_is_counted_and_never_applied():
    channel = f"fresh_{next(_channels)}"
    drv = CanIO({"bus": {"interface": "virtual", "channel": channel},
                 "inputs": [{"var": "y", "message": "IO_AI1", "signal": "PV",
                             "range": [0.0, 0.5]}]}, "t")
    node = can.Bus(interface="virtual", channel=channel)
    codec = FrameCodec()
    image = ProcessImage([ImageVar("y", "REAL", 0.0, "input")])
    drv.open()
    try:
        send_pv(node, codec, 0.2, 0)
        send_pv(node, codec, 7.5, 1)           # outside [0, 0.5]
        assert wait_for(lambda: sum(drv.rx.counts.values()) == 2)
        drv.latch_inputs(image, 0.0, 0.1)
        assert image["y"] == pytest.approx(0.2)
        assert drv.rx.counts["implausible"] == 1
        assert drv.diagnostics()["rx"]["implausible"] == 1
    finally:
        drv.close()
        node.shutdown()


def test_plausibility_defaults_to_the_dbc_signal_range():
    drv = CanIO({"bus": {"interface": "virtual", "channel": "unused_plaus"},
                 "inputs": [{"var": "y", "message": "IO_AI1", "signal": "PV"}]}, "t")
    low, high = drv.inputs[0].plausible
    sig = drv.codec.message("IO_AI1").get_signal_by_name("PV")
    assert (low, high) == (float(sig.minimum), float(sig.maximum))
    drv.close()


BASE = {"bus": {"interface": "virtual", "channel": "unused_strict"}}


@pytest.mark.parametrize("change, where", [
    ({"downloads": {"allow_mode": "false"}}, r"f.yaml:io\[0\].downloads.allow_mode: must be "
                                              r"true or false"),
    ({"inputs": [{"var": "y", "timeout": float("inf")}]},
     r"f.yaml:io\[0\].inputs\[0\].timeout: must be finite"),
    ({"inputs": [{"var": "y", "timeuot": 0.3}]},
     r"f.yaml:io\[0\].inputs\[0\].timeuot: unknown key"),
    ({"outputs": [{"var": ["u"]}]}, r"f.yaml:io\[0\].outputs\[0\].var: must be a string"),
    ({"reconnect": {"initail": 0.1}}, r"f.yaml:io\[0\].reconnect.initail: unknown key"),
    ({"downloads": {"image": {"k": "x"}}}, r"f.yaml:io\[0\].downloads.image.k: unknown key"),
    ({"downloads": {"allowed_nodes": [2, 44]}},
     r"f.yaml:io\[0\].downloads.allowed_nodes\[1\]: must be <= 15, got 44"),
    ({"inputs": [{"var": "y", "range": [1.0, 0.0]}]}, r"f.yaml:io\[0\].inputs\[0\].range"),
    ({"system": {"io_node": "n.yaml", "spedup": 2}}, r"f.yaml:io\[0\].system.spedup: unknown"),
    ({"safe_on_fault": 1}, r"f.yaml:io\[0\].safe_on_fault: must be true or false"),
])
def test_nested_keys_are_strictly_checked(change, where):
    with pytest.raises(ConfigError, match=where) as info:
        CanIO({**BASE, **change}, "f.yaml:io[0]")
    assert "\n" not in str(info.value)


def test_a_wrong_nested_key_is_one_error_line_and_exit_2(tmp_path, capsys):
    from plc_runtime.apps.cli import main

    cfg = tmp_path / "bad.yaml"
    cfg.write_text("image: [{name: u, type: REAL, direction: output}]\n"
                   "io:\n  - type: can_io\n    bus: {interface: virtual, channel: x}\n"
                   "    outputs: [{var: [u]}]\n"
                   "tasks: [{name: main, interval: 0.1, programs: []}]\n")
    assert main(["run", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "io[0].outputs[0].var: must be a string" in err[0]
