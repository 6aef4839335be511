"""CanIO driver on python-can's virtual bus: inputs, outputs, bad frames, staleness, downloads."""

import itertools
import time

import can
import pytest

from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.io.can.codec import FrameCodec
from plc_runtime.io.can.driver import CanIO, encode_download

_channels = itertools.count()


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


@pytest.fixture
def rig():
    channel = f"test_can_io_{next(_channels)}"
    clock = FakeClock()
    params = {
        "bus": {"interface": "virtual", "channel": channel},
        "node_id": 1,
        "inputs": [{"var": "y", "message": "IO_AI1", "signal": "PV", "timeout": 0.5},
                   {"var": "y2", "message": "IO_AI2", "signal": "PV", "timeout": 0.5}],
        "outputs": [{"var": "u", "message": "PLC_AO1", "signal": "CV"}],
        "downloads": {"allowed_nodes": [2], "allow_mode": False,
                      "ranges": {"K": [0.0, 10.0]},
                      "image": {"K": "dl_K", "Ti": "dl_Ti", "MODE": "dl_mode", "new": "dl_new"}},
    }
    drv = CanIO(params, "test", clock=clock)
    image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=0.0)])
    node = can.Bus(interface="virtual", channel=channel)
    drv.open()
    yield drv, image, node, clock, FrameCodec()
    drv.close()
    node.shutdown()


def wait_for(pred, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.002)
    return False


def send_pv(node, codec, value, alive, message="IO_AI1", node_id=1, status=0):
    node.send(codec.encode(message, {"PV": value, "AliveCounter": alive, "NodeId": node_id,
                                     "Status": status}))


def test_newest_value_latched_and_output_sent(rig):
    drv, image, node, clock, codec = rig
    drv.latch_inputs(image, 0.0, 0.1)
    assert image["sensor_fault"] is True          # nothing received yet
    send_pv(node, codec, 0.10, 0)
    send_pv(node, codec, 0.11, 1)
    send_pv(node, codec, 0.05, 0, message="IO_AI2")
    assert wait_for(lambda: drv.rx.counts["valid"] == 3)
    drv.latch_inputs(image, 0.1, 0.1)
    assert image["y"] == pytest.approx(0.11, abs=1e-7)
    assert image["y2"] == pytest.approx(0.05, abs=1e-7)
    assert image["sensor_fault"] is False
    for k in range(3):
        image["u"] = 0.5 + k
        drv.publish_outputs(image, 0.1)
    got = [codec.decode(node.recv(1.0)).signals for _ in range(3)]
    assert [g["CV"] for g in got] == [0.5, 1.5, 2.5]
    assert [g["AliveCounter"] for g in got] == [0, 1, 2]
    assert all(g["NodeId"] == 0 and g["Status"] == 0 for g in got)


def test_every_bad_frame_kind_counted_and_not_applied(rig):
    drv, image, node, clock, codec = rig
    send_pv(node, codec, 0.2, 0)
    assert wait_for(lambda: drv.rx.counts["valid"] == 1)
    good = codec.encode("IO_AI1", {"PV": 9.0, "AliveCounter": 1, "NodeId": 1})
    corrupt = bytearray(good.data)
    corrupt[0] ^= 0x01
    node.send(can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                          data=corrupt))                                       # bad_checksum
    node.send(can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                          data=good.data[:6]))                                 # bad_dlc
    node.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))
    send_pv(node, codec, 9.0, 0)                                               # repeated alive
    send_pv(node, codec, 9.0, 1, node_id=3)                                    # wrong node
    send_pv(node, codec, 9.0, 1, status=1)                                     # node fault
    nan = bytearray(codec.encode("IO_AI1", {"PV": 0.0, "AliveCounter": 2, "NodeId": 1}).data)
    nan[0:4] = bytes.fromhex("0000c07f")                                       # float32 NaN
    from plc_runtime.io.can.codec import frame_checksum
    nan[7] = frame_checksum(0x101, nan, 7)
    node.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=nan))
    expected = {"bad_checksum": 1, "bad_dlc": 1, "unknown_id": 1, "repeated_alive": 1,
                "wrong_node": 1, "node_fault": 1, "bad_value": 1, "valid": 1}
    assert wait_for(lambda: sum(drv.rx.counts.values()) == sum(expected.values()))
    assert dict(drv.rx.counts) == expected
    drv.latch_inputs(image, 0.0, 0.1)
    assert image["y"] == pytest.approx(0.2, abs=1e-7)   # none of the 9.0s applied
    assert drv.diagnostics()["rx"] == expected


def test_staleness_raises_sensor_fault_and_holds_value(rig):
    drv, image, node, clock, codec = rig
    send_pv(node, codec, 0.3, 0)
    send_pv(node, codec, 0.1, 0, message="IO_AI2")
    assert wait_for(lambda: drv.rx.counts["valid"] == 2)
    drv.latch_inputs(image, 0.0, 0.1)
    assert image["sensor_fault"] is False
    clock.t += 0.4
    send_pv(node, codec, 0.12, 1, message="IO_AI2")   # y2 stays fresh, y not
    assert wait_for(lambda: drv.rx.counts["valid"] == 3)
    clock.t += 0.2                                     # y now 0.6 s old > 0.5 s timeout
    drv.latch_inputs(image, 0.6, 0.1)
    assert image["sensor_fault"] is True
    assert image["y"] == pytest.approx(0.3, abs=1e-7)  # held
    assert drv.diagnostics()["stale"] == {"y": True, "y2": False}
    send_pv(node, codec, 0.31, 1)
    assert wait_for(lambda: drv.rx.counts["valid"] == 4)
    drv.latch_inputs(image, 0.7, 0.1)
    assert image["sensor_fault"] is False and image["y"] == pytest.approx(0.31, abs=1e-7)


def test_an_input_that_stops_is_one_loud_io_lost_event(rig, caplog):
    import logging

    drv, image, node, clock, codec = rig
    send_pv(node, codec, 0.3, 0)
    send_pv(node, codec, 0.1, 0, message="IO_AI2")
    assert wait_for(lambda: drv.rx.counts["valid"] == 2)
    drv.latch_inputs(image, 10.0, 0.1)
    assert drv.io_health()["io_lost"] == []
    clock.t += 0.6                                     # both silent for > 0.5 s
    with caplog.at_level(logging.WARNING):
        drv.latch_inputs(image, 10.6, 0.1)
        drv.latch_inputs(image, 10.7, 0.1)             # still stale: no second event
    lost = drv.io_health()["io_lost"]
    assert len(lost) == 2 and all("t=10.6 s" in e for e in lost)
    assert "node 1 message IO_AI1 (y) lost: no valid frame for 0.60 s" in lost[0]
    assert lost[0].startswith("bus virtual:test_can_io_")
    assert sum("lost: no valid frame" in r.getMessage() for r in caplog.records) == 2


def test_a_broken_bus_connection_is_one_io_lost_event(caplog):
    import logging

    from plc_runtime.io.can.bus import ManagedBus

    class Dying(can.BusABC):
        def __init__(self, **kw):
            super().__init__(channel="dying")
            self.channel_info = "dying"

        def send(self, msg, timeout=None):
            pass

        def _recv_internal(self, timeout):
            raise OSError("server gone")

    bus = ManagedBus({"interface": "virtual", "channel": "dying"}, name="t",
                     bus_factory=Dying, backoff_initial=5.0)
    drv = CanIO({"inputs": [{"var": "y", "message": "IO_AI1", "signal": "PV"}]}, "t", bus=bus)
    try:
        with caplog.at_level(logging.WARNING):
            drv.open()
            assert wait_for(lambda: drv.io_health()["io_lost"])
        lost = drv.io_health()["io_lost"]
        assert len(lost) == 1 and "connection lost (recv: OSError('server gone'))" in lost[0]
        assert [r.getMessage() for r in caplog.records] == [f"can_io: {lost[0]}"]
    finally:
        drv.close()


def test_safe_on_fault_and_non_finite_output():
    clock = FakeClock()
    channel = f"test_can_io_{next(_channels)}"
    drv = CanIO({"bus": {"interface": "virtual", "channel": channel}, "safe_on_fault": True,
                 "inputs": [{"var": "y"}], "outputs": [{"var": "u"}]}, "t", clock=clock)
    node = can.Bus(interface="virtual", channel=channel)
    image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=-1.0)])
    drv.open()
    try:
        codec = drv.codec
        drv.latch_inputs(image, 0.0, 0.1)              # no input yet -> fault
        image["u"] = 5.0
        drv.publish_outputs(image, 0.0)
        sig = codec.decode(node.recv(1.0)).signals
        assert (sig["CV"], sig["Status"]) == (-1.0, 1)
        send_pv(node, codec, 1.0, 0)
        assert wait_for(lambda: drv.rx.counts["valid"] == 1)
        drv.latch_inputs(image, 0.1, 0.1)
        image["u"] = float("nan")
        drv.publish_outputs(image, 0.1)
        sig = codec.decode(node.recv(1.0)).signals
        assert (sig["CV"], sig["Status"]) == (-1.0, 1)
        assert drv.diagnostics()["tx"]["bad_output"] == 1
    finally:
        drv.close()
        node.shutdown()


def test_rogue_parameter_downloads_rejected(rig):
    drv, image, node, clock, codec = rig
    node.send(encode_download(codec, "K", 2.0, node=3, alive=0))     # node not allowed
    node.send(encode_download(codec, "K", 50.0, node=2, alive=0))    # out of range (K <= 10)
    node.send(encode_download(codec, "Ti", -1.0, node=2, alive=1))   # below default range
    node.send(encode_download(codec, "MODE", "MANUAL", node=2, alive=2))   # mode not allowed
    node.send(encode_download(codec, "K", 2.5, node=2, alive=3))     # accepted
    node.send(encode_download(codec, "K", 3.0, node=2, alive=3))     # repeated alive
    node.send(codec.encode("PARAM_DOWNLOAD", {"ParamId": 9, "Value": 1.0, "NodeId": 2,
                                              "AliveCounter": 4}))   # unknown parameter
    assert wait_for(lambda: sum(drv.rx.counts.values()) == 7)
    assert dict(drv.rx.counts) == {"download_wrong_node": 1, "download_out_of_range": 2,
                                   "download_mode_denied": 1, "download_accepted": 1,
                                   "repeated_alive": 1, "download_bad_param": 1}
    drv.latch_inputs(image, 0.0, 0.1)
    assert image["dl_K"] == 2.5 and image["dl_new"] is True and image["dl_Ti"] == 0.0
    assert image["dl_mode"] == 0
    dls = drv.poll_downloads()
    assert [(d.param, d.value, d.node) for d in dls] == [("K", 2.5, 2)]
    drv.latch_inputs(image, 0.1, 0.1)
    assert image["dl_new"] is False and drv.poll_downloads() == []


def test_mode_download_when_allowed():
    channel = f"test_can_io_{next(_channels)}"
    drv = CanIO({"bus": {"interface": "virtual", "channel": channel},
                 "downloads": {"allowed_nodes": [2], "allow_mode": True,
                               "image": {"MODE": "mode_req"}}}, "t")
    node = can.Bus(interface="virtual", channel=channel)
    image = ProcessImage()
    drv.open()
    try:
        node.send(encode_download(drv.codec, "MODE", "TUNING", node=2, alive=0))
        node.send(encode_download(drv.codec, "MODE", 7, node=2, alive=1))   # no such mode
        assert wait_for(lambda: sum(drv.rx.counts.values()) == 2)
        drv.latch_inputs(image, 0.0, 0.1)
        assert image["mode_req"] == 3
        assert drv.rx.counts["download_out_of_range"] == 1
    finally:
        drv.close()
        node.shutdown()


def test_config_errors_name_the_key():
    with pytest.raises(Exception,
                       match=r"cfg.yaml.inputs\[0\].signal: message IO_AI1 has no signal 'XX'"):
        CanIO({"inputs": [{"var": "y", "message": "IO_AI1", "signal": "XX"}]}, "cfg.yaml")
    with pytest.raises(Exception, match="cfg.node_id"):
        CanIO({"node_id": 99}, "cfg")
    with pytest.raises(Exception, match=r"cfg.input: unknown key \(allowed: bus, dbc"):
        CanIO({"input": []}, "cfg")
    with pytest.raises(Exception, match="no message"):
        CanIO({"outputs": [{"var": "u", "message": "NOPE"}]}, "cfg")


def test_open_that_fails_after_starting_the_system_stops_it(monkeypatch):
    """The executor closes only drivers that opened: a failing open stops its processes."""
    import plc_runtime.io.can.system as can_system

    class FakeSystem:
        bus_config = {"interface": "no_such_interface", "channel": "x"}
        stopped = 0

        def stop(self):
            FakeSystem.stopped += 1

    monkeypatch.setattr(can_system, "run_can_system", lambda *a, **k: FakeSystem())
    drv = CanIO({"system": {"io_node": "node.yaml"},
                 "inputs": [{"var": "y", "message": "IO_AI1", "signal": "PV"}]}, "test")
    with pytest.raises(ValueError):
        drv.open()
    assert FakeSystem.stopped == 1 and drv.system is None


@pytest.mark.parametrize("rng", [5.0, ["a", 1.0], [0.0, 1.0, 2.0], [2.0, 1.0]])
def test_bad_download_range_is_a_config_error_naming_the_key(rng):
    from plc_runtime.config.schema import ConfigError

    with pytest.raises(ConfigError, match=r"cfg.downloads.ranges.K"):
        CanIO({"downloads": {"ranges": {"K": rng}}}, "cfg")


def test_the_shipped_hardware_example_is_a_valid_can_io_configuration():
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parent.parent
    params = yaml.safe_load((root / "configs" / "can_io.yaml").read_text())["io"][0]
    params = {k: v for k, v in params.items() if k not in ("type", "task")}
    assert params["bus"] == {"interface": "socketcan", "channel": "can0", "bitrate": 500000}
    params["bus"] = {"interface": "virtual", "channel": "unused"}   # no can0 here
    params["dbc"] = str(root / "configs" / params["dbc"])   # relative to the config file
    drv = CanIO(params, "can_io.yaml")
    assert drv.dl_nodes == {2} and not drv.dl_allow_mode and drv.dl_ranges["K"] == (0.0, 100.0)
