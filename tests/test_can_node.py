"""The I/O node's command policy (hold / safe after a timeout) on an in-process virtual bus."""

import argparse
import itertools
import time

import can
import pytest

from plc_runtime.io.can.codec import FrameCodec
from plc_runtime.io.can.node import IONode, main

_channels = itertools.count()


class RecordingPlant:
    """Minimal SimPlant stand-in: y = last u, records what the node applied."""

    outputs = ("level_lower", "level_upper")
    u0 = 2.0

    def __init__(self):
        self.applied = []

    def reset(self, u0):
        return {"level_lower": u0, "level_upper": 0.0}

    def step(self, u, load=0.0):
        self.applied.append(u)
        return {"level_lower": u, "level_upper": -u}


def make_node(on_timeout):
    channel = f"test_can_node_{next(_channels)}"
    cfg = {"bus": {"interface": "virtual", "channel": channel}, "h": 0.05,
           "command_timeout": 0.2, "on_timeout": on_timeout, "safe_u": -1.0}
    node = IONode(cfg, "t", plant=RecordingPlant())
    plc = can.Bus(interface="virtual", channel=channel)
    node.bus.start()
    return node, plc


def wait_for(pred, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.002)
    return False


@pytest.mark.parametrize("policy, after_timeout", [("hold", 5.0), ("safe", -1.0)])
def test_command_applied_then_timeout_policy(policy, after_timeout):
    node, plc = make_node(policy)
    codec = FrameCodec()
    try:
        node.step(0)                                   # no command yet: the operating point
        assert node.plant.applied == [2.0]
        plc.send(codec.encode("PLC_AO1", {"CV": 5.0, "AliveCounter": 0, "NodeId": 0}))
        plc.send(codec.encode("PLC_AO1", {"CV": 9.0, "AliveCounter": 0, "NodeId": 0}))  # repeat
        plc.send(codec.encode("PLC_AO1", {"CV": 7.0, "AliveCounter": 1, "NodeId": 3}))  # rogue
        assert wait_for(lambda: sum(node.rx.counts.values()) == 3)
        node.step(1)
        assert node.plant.applied[-1] == 5.0
        sensor = [codec.decode(plc.recv(1.0)).signals for _ in range(2)]
        assert [s["PV"] for s in sensor] == [2.0, -2.0]    # step 0 stepped with u0
        sensor = [codec.decode(plc.recv(1.0)).signals for _ in range(2)]
        assert [s["PV"] for s in sensor] == [5.0, -5.0]
        assert [s["AliveCounter"] for s in sensor] == [1, 1] and sensor[0]["NodeId"] == 1
        time.sleep(0.25)                               # > command_timeout
        node.step(2)
        assert node.plant.applied[-1] == after_timeout
        assert node.counts["command_timeout_steps"] == 1
        assert node.rx.counts["repeated_alive"] == 1 and node.rx.counts["wrong_node"] == 1
    finally:
        node.bus.stop()
        plc.shutdown()


def test_real_time_loop_runs_for_its_duration():
    channel = f"test_can_node_{next(_channels)}"
    node = IONode({"bus": {"interface": "virtual", "channel": channel}, "h": 0.1,
                   "speedup": 10.0, "duration": 0.3}, "t", plant=RecordingPlant())
    diag = node.run()
    n = diag["node"]
    # 0.3 s / 0.01 s per step = 30 grid slots: each is either stepped or, on a loaded
    # machine, skipped and counted (late steps are not caught up)
    assert 1 <= n["steps"] and 29 <= n["steps"] + n.get("skipped_steps", 0) <= 31
    assert n["sent"] == 2 * n["steps"]


def test_bad_config_exits_2(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("plant: {type: batch, index: 1}\non_timeout: explode\n")
    args = argparse.Namespace(config=str(cfg), channel=None, interface="virtual", speedup=None,
                              duration=None, seed=None)
    assert main(args) == 2
    assert "on_timeout" in capsys.readouterr().err
    cfg.write_text("plant: {type: nonsense}\n")
    assert main(args) == 2
    assert "plant" in capsys.readouterr().err


def test_run_can_system_ignores_the_running_line_of_an_earlier_run(tmp_path):
    """io_node.log is appended to: a 'running' line from before must not count as ready."""
    from plc_runtime.io.can.system import run_can_system

    out = tmp_path / "can"
    out.mkdir()
    (out / "io_node.log").write_text("io-node: running DoubleTank h=0.05 (an earlier run)\n")
    bad = tmp_path / "node.yaml"
    bad.write_text("bogus_key: 1\n")          # this node exits at once with exit code 2
    system = None
    try:
        with pytest.raises(RuntimeError, match="io-node exited with 2"):
            # the URL is never contacted: the node fails on its configuration first
            system = run_can_system(bad, out, server_url="ws://127.0.0.1:9/",
                                    install_signal_handlers=False, ready_timeout=20.0)
    finally:
        if system is not None:
            system.stop()


@pytest.mark.parametrize("key", ["node_id", "plc_node_id"])
def test_node_id_outside_the_4_bit_field_is_a_config_error(key):
    """Not a ValueError from the encoder in the node's loop at its first send."""
    with pytest.raises(Exception, match=f"t.{key}"):
        IONode({"bus": {"interface": "virtual", "channel": "unused"}, key: 16}, "t",
               plant=RecordingPlant())


def test_io_node_configuration_error_is_one_line_in_the_common_format(tmp_path, capsys):
    """``softplc io-node`` reports a bad key like every other command: one line
    ``softplc io-node: error: FILE:key: reason``, exit 2, nothing started."""
    import argparse

    from plc_runtime.io.can import node

    cfg = tmp_path / "node.yaml"
    cfg.write_text("plant: {type: tf, num: [1.0], den: [10.0, 1.0]}\non_timeout: later\n")
    parser = argparse.ArgumentParser()
    node.add_arguments(parser)
    rc = node.main(parser.parse_args([str(cfg)]))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == [f"softplc io-node: error: {cfg}:on_timeout: must be one of hold, safe, "
                   "got 'later'"]
