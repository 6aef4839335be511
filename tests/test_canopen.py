"""canopen_io (NMT master) against the simulated CiA 401 module (LocalNode), in one process
on python-can's virtual bus: commissioning by SDO, SYNC-driven PDOs, scaling, heartbeat
loss -> sensor fault, restart -> commissioned again, EMCY, a missing module, config."""

import itertools
import logging
import threading
import time

import pytest

from plc_runtime.config.schema import ConfigError
from plc_runtime.core.image import ProcessImage
from plc_runtime.io.canopen.driver import CanopenIO
from plc_runtime.io.canopen.settings import Scale
from plc_runtime.io.canopen.slave import CanopenSlave

_channels = itertools.count()
LEVEL = {"raw": [-32767, 32767], "eng": [-0.3, 0.3]}
PUMP = {"raw": [-32767, 32767], "eng": [-25.0, 25.0]}


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


class Rig:
    def __init__(self, pdo="configure", clock=None, input_timeout=10.0, start_slave=True):
        self.bus = {"interface": "virtual", "channel": f"canopen_test_{next(_channels)}"}
        self.threads = []
        self.slaves = []
        if start_slave:
            self.start_slave()
        params = {"bus": self.bus, "pdo": pdo, "sdo_timeout": 0.2,
                  "heartbeat": {"producer_ms": 20, "timeout": 0.1},
                  "nodes": [{"node_id": 5,
                             "inputs": [{"var": "level", "channel": 1, "scale": LEVEL,
                                         "timeout": input_timeout, "range": [-0.01, 0.29]}],
                             "outputs": [{"var": "pump", "channel": 1, "scale": PUMP}]}]}
        kw = {"clock": clock} if clock else {}
        self.drv = CanopenIO(params, "t", **kw)
        self.image = ProcessImage([])

    def start_slave(self, plant=None):
        slave = CanopenSlave({"bus": self.bus, "node_id": 5, "speedup": 5.0,
                              "plant": {"type": "double_tank", "operating_level": 0.15},
                              "inputs": [{"channel": 1, "output": "level_lower",
                                          "scale": LEVEL}],
                              "outputs": [{"channel": 1, "scale": PUMP}]}, plant=plant)
        stop = threading.Event()
        th = threading.Thread(target=slave.run, args=(stop,), daemon=True)
        th.start()
        assert wait_for(lambda: slave.node is not None)
        self.slaves.append((slave, stop, th))
        return slave

    def kill_slave(self):
        slave, stop, th = self.slaves.pop()
        stop.set()
        th.join(3)

    def scan(self, pump=12.0, n=1, dt=0.01):
        for _ in range(n):
            self.drv.latch_inputs(self.image, 0.0, dt)
            self.image["pump"] = pump
            self.drv.publish_outputs(self.image, 0.0)
            time.sleep(dt)

    def close(self):
        self.drv.close()
        while self.slaves:
            self.kill_slave()


def wait_for(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def rig():
    r = Rig()
    r.drv.open()
    yield r
    r.close()


def test_commissioned_by_sdo_and_pdos_flow_in_engineering_units(rig):
    rig.scan(n=30)
    slave = rig.slaves[0][0]
    mod = rig.drv.diagnostics()["nodes"]["5"]
    assert mod["commissioned"] and mod["state"] == 5 and mod["rx_pdo"] > 10
    assert slave.node.sdo[0x1017].raw == 20                 # heartbeat set by SDO
    assert slave.node.sdo[0x1800][2].raw == 1               # TPDO1 synchronous
    assert slave.node.sdo[0x1A00][0].raw == 1               # only the configured channel
    assert slave.u == pytest.approx(12.0, abs=25.0 / 32767)  # RPDO applied, scaled
    assert rig.image["level"] == pytest.approx(slave.values["level_lower"], abs=0.01)
    assert rig.image["sensor_fault"] is False
    assert rig.drv.io_health()["io_up"] is True


def test_as_configured_takes_the_eds_mapping_without_sdo():
    r = Rig(pdo="as_configured")
    try:
        r.drv.open()
        r.scan(n=30)
        assert r.drv.diagnostics()["nodes"]["5"]["rx_pdo"] > 10
        assert r.slaves[0][0].node.sdo[0x1A00][0].raw == 4  # the EDS default, untouched
        assert r.image["sensor_fault"] is False
    finally:
        r.close()


def test_heartbeat_lost_is_a_sensor_fault_within_1_5x_the_consumer_time():
    clock = FakeClock()
    r = Rig(clock=clock, input_timeout=100.0)   # only the heartbeat can make it stale
    try:
        r.drv.open()
        for _ in range(20):
            clock.t += 0.01
            r.scan()
        assert r.image["sensor_fault"] is False
        r.kill_slave()
        time.sleep(0.1)                          # nothing in flight any more
        clock.t += 0.5 * 0.1
        r.scan(pump=3.0)
        assert r.image["sensor_fault"] is False  # within the consumer time: still fresh
        held = r.image["level"]
        clock.t += 1.0 * 0.1                     # now 1.5 x the consumer time after the kill
        r.scan(pump=3.0)
        assert r.image["sensor_fault"] is True
        assert r.image["level"] == held          # the value is held
    finally:
        r.close()


def test_restarted_module_is_commissioned_again_and_control_resumes(rig):
    rig.scan(n=20)
    rig.kill_slave()
    time.sleep(0.2)
    rig.scan(n=5)
    assert rig.image["sensor_fault"] is True
    slave = rig.start_slave()                    # boot-up -> re-commissioning by the master
    assert wait_for(lambda: (rig.scan() or True) and rig.image["sensor_fault"] is False)
    mod = rig.drv.diagnostics()["nodes"]["5"]
    assert mod["restarts"] >= 1 and mod["commissioned"] and mod["state"] == 5
    rig.scan(pump=7.0, n=10)
    assert slave.u == pytest.approx(7.0, abs=0.01)
    assert slave.node.sdo[0x1017].raw == 20      # configured again by SDO


def test_emergency_messages_are_counted_and_reported(rig):
    rig.scan(n=5)
    rig.slaves[0][0].node.emcy.send(0x5000, 0x01)
    assert wait_for(lambda: rig.drv.diagnostics()["nodes"]["5"].get("emcy") == 1)
    diag = rig.drv.diagnostics()
    assert diag["nodes"]["5"]["last_emcy"] == "0x5000 register 0x01"
    assert "node 5 emcy=1" in diag["io_summary"]


def test_implausible_value_is_counted_and_not_applied():
    class HighPlant:
        outputs = ["level_lower"]
        u0 = 0.0

        def reset(self, u):
            return {"level_lower": 0.295}

        def step(self, u):
            return {"level_lower": 0.295}        # above range [-0.01, 0.29]

    r = Rig(start_slave=False)
    r.start_slave(plant=HighPlant())
    try:
        r.drv.open()
        r.scan(n=20)
        assert r.drv.diagnostics()["nodes"]["5"]["implausible"] > 0
        assert r.image["level"] == 0.0 and r.image["sensor_fault"] is True
    finally:
        r.close()


def test_a_missing_module_is_loud_and_io_never_up(caplog):
    r = Rig(start_slave=False)
    try:
        with caplog.at_level(logging.WARNING):
            r.drv.open()                         # does not raise: retried in background
            r.scan(n=3)
        assert any("CANopen node 5 does not answer" in m.getMessage() for m in caplog.records)
        health = r.drv.io_health()
        assert health["io_up"] is False and "node 5 never commissioned" in health["io_summary"]
        assert r.image["sensor_fault"] is True
    finally:
        r.close()


def test_scale_round_trip_and_clipping():
    s = Scale((-32767.0, 32767.0), (-25.0, 25.0))
    assert s.to_eng(s.to_raw(12.0)[0]) == pytest.approx(12.0, abs=25 / 32767)
    assert s.to_raw(40.0) == (32767, True) or s.to_raw(40.0)[1] is True


@pytest.mark.parametrize("change, where", [
    ({"pdo": "auto"}, r"t.pdo: must be one of configure, as_configured"),
    ({"sync": "yes"}, r"t.sync: must be true or false"),
    ({"heartbeat": {"producer_ms": 0}}, r"t.heartbeat.producer_ms: must be >= 1"),
    ({"heartbeat": {"timout": 1}}, r"t.heartbeat.timout: unknown key"),
    ({"nodes": [{"node_id": 200}]}, r"t.nodes\[0\].node_id: must be <= 127"),
    ({"nodes": [{"node_id": 5, "inputs": [{"var": "x", "channel": 9}]}]},
     r"t.nodes\[0\].inputs\[0\].channel: must be <= 4"),
    ({"nodes": [{"node_id": 5, "inputs": [{"var": "x", "channel": 1,
                                           "scale": {"raw": [0, 99999]}}]}]},
     r"t.nodes\[0\].inputs\[0\].scale.raw: must lie in the INTEGER16 range"),
    ({"nodes": [{"node_id": 5, "eds": "nope.eds"}]}, r"t.nodes\[0\].eds: EDS file"),
    ({"nodes": [{"node_id": 5}, {"node_id": 5}]}, r"t.nodes: node ids must be unique"),
    ({"nodes": [{"node_id": 5, "outputs": [{"var": ["u"], "channel": 1}]}]},
     r"t.nodes\[0\].outputs\[0\].var: must be a string"),
])
def test_configuration_errors_name_the_key(change, where):
    base = {"bus": {"interface": "virtual", "channel": "x"}, "nodes": [{"node_id": 5}]}
    with pytest.raises(ConfigError, match=where):
        CanopenIO({**base, **change}, "t")
