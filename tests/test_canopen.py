"""canopen_io (NMT master) against the simulated CiA 401 module (LocalNode), in one process
on python-can's virtual bus: commissioning by SDO (identity, fail-safe objects read back,
DCF / SDO init list, PDO mapping configured or read from the module), SYNC-driven PDOs,
scaling, the runtime's heartbeat from the scan (the module goes safe when it stops),
heartbeat loss -> sensor fault and an I/O-lost event, restart / stop -> commissioned again,
EMCY mapped to its channel, NMT stop at close, a missing module or bus, config."""

import itertools
import logging
import threading
import time

import pytest

from plc_runtime.config.schema import ConfigError
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.io.canopen.driver import CanopenIO
from plc_runtime.io.canopen.settings import Scale
from plc_runtime.io.canopen.slave import CanopenSlave

_channels = itertools.count()
LEVEL = {"raw": [-32767, 32767], "eng": [-0.3, 0.3]}
PUMP = {"raw": [-32767, 32767], "eng": [-25.0, 25.0]}
SAFE_PUMP = 1.5              # V: the image's safe value of the output -> its error value


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


class Rig:
    def __init__(self, pdo="configure", clock=None, input_timeout=10.0, start_slave=True,
                 node=None, **extra):
        self.bus = {"interface": "virtual", "channel": f"canopen_test_{next(_channels)}"}
        self.threads = []
        self.slaves = []
        if start_slave:
            self.start_slave()
        params = {"bus": self.bus, "pdo": pdo, "sdo_timeout": 0.2, "boot_timeout": 0.3,
                  "heartbeat": {"producer_ms": 20, "timeout": 0.1, "master_ms": 20,
                                "consumer_ms": 300},
                  "nodes": [{"node_id": 5,
                             "inputs": [{"var": "level", "channel": 1, "scale": LEVEL,
                                         "timeout": input_timeout, "range": [-0.01, 0.29]}],
                             "outputs": [{"var": "pump", "channel": 1, "scale": PUMP}],
                             **(node or {})}], **extra}
        kw = {"clock": clock} if clock else {}
        self.image = ProcessImage([ImageVar("pump", "REAL", 0.0, "output", safe=SAFE_PUMP)])
        self.drv = CanopenIO(params, "t", image=self.image, **kw)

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
    assert mod["commissioned"] and mod["state"] == "OPERATIONAL" and mod["rx_pdo"] > 10
    assert mod["nmt_state"] == 5 and mod["identity"]["product_code"] == 0x401
    assert slave.node.sdo[0x1017].raw == 20                 # heartbeat set by SDO
    assert slave.node.sdo[0x1800][2].raw == 1               # TPDO1 synchronous
    assert slave.node.sdo[0x1A00][0].raw == 1               # only the configured channel
    assert slave.u == pytest.approx(12.0, abs=25.0 / 32767)  # RPDO applied, scaled
    assert rig.image["level"] == pytest.approx(slave.values["level_lower"], abs=0.01)
    assert rig.image["sensor_fault"] is False
    assert rig.drv.io_health()["io_up"] is True


def test_as_configured_reads_the_mapping_from_the_module():
    r = Rig(pdo="as_configured")
    try:
        r.drv.open()
        r.scan(n=30)
        assert r.drv.diagnostics()["nodes"]["5"]["rx_pdo"] > 10
        assert r.slaves[0][0].node.sdo[0x1A00][0].raw == 4  # the module's mapping, untouched
        assert r.image["sensor_fault"] is False
    finally:
        r.close()


def test_as_configured_refuses_a_module_whose_own_mapping_lacks_the_channel(caplog):
    r = Rig(pdo="as_configured")
    slave = r.slaves[0][0]
    slave.node.sdo[0x1A00][0].raw = 1                # the module maps only channel 2
    slave.node.sdo[0x1A00][1].raw = 0x64010210
    try:
        with caplog.at_level(logging.WARNING):
            r.drv.open()
        health = r.drv.io_health()
        assert health["io_up"] is False
        assert "0x6401:1 is not in the module's PDO mapping" in health["io_summary"]
    finally:
        r.close()


def test_commissioning_writes_the_fail_safe_objects_and_reads_them_back(rig):
    node = rig.slaves[0][0].node
    assert node.sdo[0x1016][1].raw == (127 << 16) | 300     # runtime = node 127, 300 ms
    assert node.sdo[0x1029][1].raw == 0                     # comm. error -> pre-operational
    assert node.sdo[0x6443][1].raw == 1                     # output 1: go to error value
    raw = Scale((-32767.0, 32767.0), (-25.0, 25.0)).to_raw(SAFE_PUMP)[0]
    assert node.sdo[0x6444][1].raw == raw                   # = the image's safe value


def test_the_module_goes_safe_when_the_scans_heartbeat_stops_and_resumes_after(rig, caplog):
    rig.scan(pump=12.0, n=30)
    slave = rig.slaves[0][0]
    assert slave.applied_u() == pytest.approx(12.0, abs=0.01)
    with caplog.at_level(logging.WARNING):
        stopped = time.monotonic()
        assert wait_for(lambda: slave.error_since is not None, 3.0)   # no scan: no heartbeat
        assert slave.error_since - stopped <= 0.3 + 2 * 0.02 + 0.05   # consumer + 2 periods
        assert slave.applied_u() == pytest.approx(SAFE_PUMP, abs=0.01)
        assert slave.node.nmt.state == "PRE-OPERATIONAL"               # 0x1029:1 = 0
        assert "heartbeat of node 127 lost" in slave.error_reason
        # the scan resumes: the module reports pre-operational, is commissioned again
        assert wait_for(lambda: (rig.scan(pump=7.0) or True)
                        and slave.applied_u() == pytest.approx(7.0, abs=0.01), 5.0)
    mod = rig.drv.diagnostics()["nodes"]["5"]
    assert mod["pre_operational"] >= 1 and mod["commissionings"] >= 2
    assert mod["emcy"] >= 2                  # 0x8130, then the error reset on resuming
    assert any("EMCY 0x8130" in r.getMessage() for r in caplog.records)
    assert any("lost the runtime's heartbeat" in e for e in rig.drv.io_lost)


def test_close_stops_the_modules_and_they_go_to_their_error_values():
    r = Rig()
    r.drv.open()
    try:
        r.scan(pump=12.0, n=20)
        slave = r.slaves[0][0]
        r.drv.close()
        assert wait_for(lambda: slave.node.nmt.state == "STOPPED", 2.0)
        assert slave.applied_u() == pytest.approx(SAFE_PUMP, abs=0.01)
        assert "left operational" in slave.error_reason
    finally:
        r.close()


def test_a_module_reporting_stopped_is_loud_and_commissioned_again(rig, caplog):
    rig.scan(n=20)
    slave = rig.slaves[0][0]
    with caplog.at_level(logging.WARNING):
        slave.node.nmt.send_command(0x02)          # stopped by someone else (a tool)
        assert wait_for(lambda: (rig.scan() or True)
                        and rig.drv.diagnostics()["nodes"]["5"].get("stopped", 0) >= 1)
        assert wait_for(lambda: (rig.scan() or True) and slave.node.nmt.state == "OPERATIONAL")
    assert any("node 5 reports STOPPED" in e for e in rig.drv.io_lost)
    assert any("reports STOPPED" in r.getMessage() for r in caplog.records)


def test_identity_is_checked_against_the_eds(caplog):
    r = Rig()
    slave = r.slaves[0][0]
    slave.node.data_store.setdefault(0x1018, {})[2] = (0x402).to_bytes(4, "little")
    try:
        with caplog.at_level(logging.WARNING):
            r.drv.open()
        health = r.drv.io_health()
        assert health["io_up"] is False
        assert "product_code 0x00000402 (EDS 0x00000401)" in health["io_summary"]
        assert any("is not the module of its EDS" in m.getMessage() for m in caplog.records)
        assert slave.node.nmt.state != "OPERATIONAL"
    finally:
        r.close()


def test_sdo_init_and_dcf_values_are_written_by_the_librarys_configuration_loading(tmp_path):
    r = Rig(node={"sdo_init": [{"index": 0x6200, "sub": 1, "value": 0x0F}]})
    try:
        r.drv.open()
        assert r.slaves[0][0].node.sdo[0x6200][1].raw == 0x0F
        assert r.drv.diagnostics()["nodes"]["5"]["configuration_loaded"] == 1
    finally:
        r.close()
    from identification.can_protocol import data_file

    eds = data_file("cia401_io.eds").read_text()
    dcf = tmp_path / "module5.dcf"
    dcf.write_text(eds.replace("[6200sub1]\nParameterName=Write output 1h to 8h\n",
                               "[6200sub1]\nParameterName=Write output 1h to 8h\n"
                               "ParameterValue=0x21\n"))
    r = Rig(node={"dcf": str(dcf)})
    try:
        r.drv.open()
        assert r.slaves[0][0].node.sdo[0x6200][1].raw == 0x21
    finally:
        r.close()


def test_an_emcy_faults_its_input_channel_until_the_error_reset(rig, caplog):
    rig.scan(n=20)
    assert rig.image["sensor_fault"] is False
    node = rig.slaves[0][0].node
    with caplog.at_level(logging.WARNING):
        node.emcy.send(0x5000, 0x21, bytes([1, 0x01, 0x64, 0, 0]))    # channel 1 of 0x6401
        assert wait_for(lambda: (rig.scan() or True) and rig.image["sensor_fault"] is True)
    assert rig.drv.diagnostics()["nodes"]["5"]["emcy_faults"] == {1: "0x5000"}
    assert any("input channel 1 (level) faulted" in m.getMessage() for m in caplog.records)
    node.emcy.reset()
    assert wait_for(lambda: (rig.scan() or True) and rig.image["sensor_fault"] is False)


def test_heartbeat_lost_is_a_sensor_fault_within_1_5x_the_consumer_time(caplog):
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
        with caplog.at_level(logging.WARNING):
            r.scan(pump=3.0)
        assert r.image["sensor_fault"] is True
        assert r.image["level"] == held          # the value is held
        lost = [m.getMessage() for m in caplog.records if "heartbeat lost" in m.getMessage()]
        assert len(lost) == 1 and "node 5" in lost[0] and "virtual:canopen_test" in lost[0]
        r.scan(pump=3.0)
        assert len(r.drv.io_lost) == 1           # one event per outage
        assert r.drv.diagnostics()["nodes"]["5"]["state"].startswith("HEARTBEAT LOST")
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
    assert mod["restarts"] >= 1 and mod["commissioned"] and mod["state"] == "OPERATIONAL"
    rig.scan(pump=7.0, n=10)
    assert slave.u == pytest.approx(7.0, abs=0.01)
    assert slave.node.sdo[0x1017].raw == 20      # configured again by SDO


def test_emergency_messages_are_counted_and_reported(rig):
    rig.scan(n=5)
    rig.slaves[0][0].node.emcy.send(0x5000, 0x01)
    assert wait_for(lambda: rig.drv.diagnostics()["nodes"]["5"].get("emcy") == 1)
    diag = rig.drv.diagnostics()
    assert diag["nodes"]["5"]["last_emcy"] == "0x5000 register 0x01"
    assert diag["nodes"]["5"]["emcy_faults"] == {}     # no channel named: no channel fault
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
        assert r.drv.diagnostics()["nodes"]["5"]["state"].startswith("NOT COMMISSIONED")
    finally:
        r.close()


def test_no_adapter_names_the_driver_and_the_bus(caplog):
    from plc_runtime.io.can.system import free_port

    url = f"ws://127.0.0.1:{free_port()}/"            # nothing listens there
    drv = CanopenIO({"bus": {"interface": "remote", "channel": url},
                     "nodes": [{"node_id": 5}]}, "t")
    try:
        with caplog.at_level(logging.WARNING):
            drv.open()                                 # does not raise: retried
        assert any("canopen_io: cannot open bus remote:" + url in m.getMessage()
                   for m in caplog.records)
        health = drv.io_health()
        assert health["io_up"] is False and f"bus remote:{url} never opened" in \
            health["io_summary"]
    finally:
        drv.close()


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
    ({"nodes": [{"node_id": 5, "eds": "nope.eds"}]}, r"t.nodes\[0\].eds: EDS file 'nope.eds' not"),
    ({"nodes": [{"node_id": 5, "eds": "cia401_io.eds"}]}, r"omit the key for the shipped"),
    ({"heartbeat": {"master_id": 5}}, r"t.heartbeat.master_id: 5 is also a module's node_id"),
    ({"heartbeat": {"master_ms": 100, "consumer_ms": 100}}, r"consumer_ms: 100 ms must be"),
    ({"error_behaviour": "reset"}, r"t.error_behaviour: must be one of pre_operational"),
    ({"at_stop": "run"}, r"t.at_stop: must be one of stopped, pre_operational"),
    ({"nodes": [{"node_id": 5, "sdo_init": [{"index": 0x1000, "sub": 0, "value": 1}]}]},
     r"sdo_init\[0\]: 0x1000:0 \(Device type\) is read-only"),
    ({"nodes": [{"node_id": 5, "sdo_init": [{"index": 0x2000, "sub": 0, "value": 1}]}]},
     r"sdo_init\[0\].index: 0x2000 is not in the module's EDS"),
    ({"nodes": [{"node_id": 5}, {"node_id": 5}]}, r"t.nodes: node ids must be unique"),
    ({"nodes": [{"node_id": 5, "outputs": [{"var": ["u"], "channel": 1}]}]},
     r"t.nodes\[0\].outputs\[0\].var: must be a string"),
])
def test_configuration_errors_name_the_key(change, where, tmp_path):
    base = {"bus": {"interface": "virtual", "channel": "x"}, "nodes": [{"node_id": 5}]}
    with pytest.raises(ConfigError, match=where):
        CanopenIO({**base, **change}, "t", base=tmp_path)


def test_an_eds_that_is_garbage_or_lacks_the_fail_safe_objects_is_a_config_error(tmp_path):
    from identification.can_protocol import data_file

    (tmp_path / "garbage.eds").write_bytes(b"\x00\x01 not an eds [[[")
    eds = data_file("cia401_io.eds").read_text()
    start = eds.index("[6443]")
    (tmp_path / "no_error_value.eds").write_text(eds[:start])
    out = [{"var": "pump", "channel": 1}]
    for name, match in (("garbage.eds", r"garbage.eds: not a readable EDS/DCF file"),
                        ("no_error_value.eds", r"no_error_value.eds lacks 0x6443 "
                                               r"\(analogue output error mode\), 0x6444")):
        with pytest.raises(ConfigError, match=r"t.nodes\[0\].eds: " + match):
            CanopenIO({"nodes": [{"node_id": 5, "eds": name, "outputs": out}]}, "t",
                      base=tmp_path)


def test_a_scan_slower_than_the_modules_consumer_time_is_a_config_error():
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import parse_config

    def cfg(interval, speedup=1.0):
        return parse_config({
            "runtime": {"clock": "realtime", "duration": 1.0, "speedup": speedup},
            "image": [{"name": "u", "type": "REAL", "direction": "output", "safe": 0.0}],
            "io": [{"type": "canopen_io", "bus": {"interface": "virtual", "channel": "x"},
                    "nodes": [{"node_id": 5, "outputs": [{"var": "u", "channel": 1}]}]}],
            "tasks": [{"name": "main", "interval": interval, "programs": [
                {"type": "setpoint", "out": "u", "steps": [[0.0, 1.0]]}]}]}, source="t")

    with pytest.raises(ConfigError, match=r"heartbeat.consumer_ms: 350 ms is not longer than "
                                          r"the task's scan period \(500 ms of wall time\)"):
        build_executor(cfg(0.5))
    build_executor(cfg(0.5, speedup=10.0))        # 50 ms of wall time: fine


def test_the_simulated_module_has_no_private_command_timeout():
    with pytest.raises(ConfigError, match=r"m.command_timeout: a CANopen module has no "
                                          r"command timeout of its own: the master configures"):
        CanopenSlave({"node_id": 5, "command_timeout": 0.5}, "m")
