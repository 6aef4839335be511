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
