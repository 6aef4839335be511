"""ManagedBus life cycle with an injected bus factory (no network)."""

import threading

import can

from plc_runtime.io.can.bus import ManagedBus


class FakeBus:
    def __init__(self):
        self.shut = threading.Event()

    def recv(self, timeout=None):
        self.shut.wait(timeout)
        return None

    def send(self, msg, timeout=None):
        pass

    def shutdown(self):
        self.shut.set()


def test_a_connection_opened_while_stopping_is_shut_down_not_leaked():
    entered, release = threading.Event(), threading.Event()
    made = []

    def factory(**kwargs):
        if not made:
            made.append(None)
            raise OSError("server not there yet")     # start(): retried in the thread
        entered.set()
        release.wait(5.0)                              # a slow (re)connect
        made.append(FakeBus())
        return made[-1]

    bus = ManagedBus({"interface": "virtual", "channel": "x"}, bus_factory=factory,
                     backoff_initial=0.001)
    bus.start()
    assert entered.wait(5.0)
    thread = bus._thread
    bus.stop(timeout=0.01)          # gives up waiting for the connecting thread
    release.set()
    thread.join(5.0)
    assert not thread.is_alive()
    assert made[-1].shut.wait(5.0) and not bus.connected


def test_a_stopped_bus_can_be_started_again_and_receives():
    channel = "test_can_bus_restart"
    bus = ManagedBus({"interface": "virtual", "channel": channel})
    got = threading.Event()
    bus.add_listener(lambda msg: got.set())
    bus.start()
    bus.stop()
    bus.start()
    peer = can.Bus(interface="virtual", channel=channel)
    try:
        peer.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"))
        assert got.wait(5.0)
    finally:
        peer.shutdown()
        bus.stop()


def test_bus_configuration_is_checked_strictly():
    """A misspelt bus key, a bitrate that is no positive integer or a channel of the wrong
    type is one configuration error naming the key; interface-specific keys go under
    options: and reach can.Bus unchanged."""
    import math

    import pytest

    from plc_runtime.config.schema import ConfigError
    from plc_runtime.io.can.bus import bus_kwargs, check_bus

    assert check_bus(None, "f:io[0].bus") is None
    ok = check_bus({"interface": "socketcan", "channel": "can0", "bitrate": 500000,
                    "options": {"local_loopback": False}}, "f:io[0].bus")
    assert bus_kwargs(ok) == {"interface": "socketcan", "channel": "can0", "bitrate": 500000,
                              "local_loopback": False}
    bad = [({"interface": "socketcan", "channel": "can0", "bitrat": 500000}, "bitrat"),
           ({"interface": "socketcan", "channel": "can0", "bitrate": math.nan}, "bitrate"),
           ({"interface": "socketcan", "channel": "can0", "bitrate": "500k"}, "bitrate"),
           ({"interface": "socketcan", "channel": ["can0"]}, "channel"),
           ({"interface": "socketcan"}, "channel"),
           ({"interface": "virtual", "fd": "false"}, "fd")]
    for cfg, key in bad:
        with pytest.raises(ConfigError, match=key) as err:
            check_bus(cfg, "f:io[0].bus")
        assert str(err.value).startswith("f:io[0].bus")


def test_io_node_rejects_a_text_seed_and_a_huge_period():
    import pytest

    from plc_runtime.config.schema import ConfigError
    from plc_runtime.io.can.node import IONode

    base = {"bus": {"interface": "virtual", "channel": "t_node_cfg"},
            "plant": {"type": "tf", "num": [1.0], "den": [10.0, 1.0]}}
    for extra, key in [({"seed": "zero"}, "seed"), ({"send_period": 10**20}, "send_period"),
                       ({"command_timeout": 10**20}, "command_timeout"),
                       ({"bus": {"interface": "virtual", "chanel": "x"}}, "chanel")]:
        with pytest.raises(ConfigError, match=key):
            IONode({**base, **extra}, "node.yaml")
