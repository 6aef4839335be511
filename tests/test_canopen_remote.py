"""CANopen across processes through python-can-remote (127.0.0.1, servers started and
stopped here): the double-tank session of configs/double_tank_canopen.yaml; the module
process killed (SIGKILL) -> heartbeat lost -> sensor fault, restarted -> operational again;
the module killed mid-experiment -> the run exits 4 naming the node and its heartbeat, the
report marks the experiment aborted with that reason; the CiA 401 module going to its error
value when the runtime is SIGKILLed (its heartbeat consumer), and the DBC I/O node going to
its safe output (its command timeout)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.io.can.system import (
    have_remote,
    start_io_node,
    start_remote_server,
    stop_process,
)
from plc_runtime.io.canopen.driver import CanopenIO
from plc_runtime.io.canopen.slave import CanopenSlave

pytestmark = pytest.mark.skipif(not have_remote(), reason="python-can-remote not installed")
ROOT = Path(__file__).resolve().parents[1]


def wait_for(pred, timeout=20.0, step=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return False


def test_double_tank_canopen_session_runs_through_python_can_remote(tmp_path):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "plc_runtime", "run",
                          str(ROOT / "configs" / "double_tank_canopen.yaml"),
                          "--duration", "100", "--out", str(out)],
                         capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    diag = json.loads((out / "diagnostics.json").read_text())["drivers"]
    co = next(v for k, v in diag.items() if "canopen" in k)
    node = co["nodes"]["5"]
    assert co["io_up"] is True and node["commissioned"] and node["rx_pdo"] > 500
    assert co["sync"] >= node["rx_pdo"]          # one TPDO per SYNC at most
    assert "io-node: stopped" in (out / "can" / "io_node.log").read_text()


def _scan_loop(drv, image, stop, log):
    while not stop.is_set():
        drv.latch_inputs(image, 0.0, 0.02)
        image["pump"] = 8.0
        drv.publish_outputs(image, 0.0)
        log.append((time.monotonic(), bool(image["sensor_fault"])))
        time.sleep(0.02)


def test_killed_module_process_faults_and_restart_resumes(tmp_path):
    server, url = start_remote_server("co_kill", log_path=tmp_path / "server.log")
    node_cfg = ROOT / "configs" / "io_node_double_tank_canopen.yaml"
    node = start_io_node(node_cfg, url, tmp_path / "node.log")
    drv = CanopenIO({"bus": {"interface": "remote", "channel": url}, "sdo_timeout": 0.5,
                     "heartbeat": {"producer_ms": 100, "timeout": 0.35},
                     "nodes": [{"node_id": 5,
                                "inputs": [{"var": "level", "channel": 1, "timeout": 30.0,
                                            "scale": {"raw": [-32767, 32767],
                                                      "eng": [-0.3, 0.3]}}],
                                "outputs": [{"var": "pump", "channel": 1}]}]}, "kill")
    image = ProcessImage([ImageVar("pump", "REAL", 0.0, "output", safe=0.0)])
    stop, log = threading.Event(), []
    scanner = None
    try:
        assert wait_for(lambda: b"io-node: running" in (tmp_path / "node.log").read_bytes()
                        if (tmp_path / "node.log").exists() else False, 30)
        drv.open()
        scanner = threading.Thread(target=_scan_loop, args=(drv, image, stop, log))
        scanner.start()
        assert wait_for(lambda: log and not log[-1][1]), drv.diagnostics()
        node.send_signal(signal.SIGKILL)
        node.wait(5)
        killed = time.monotonic()
        assert wait_for(lambda: log[-1][1])                 # heartbeat lost -> fault
        fault_at = next(t for t, f in log if t >= killed and f)
        assert fault_at - killed < 3.0                       # (the figure: benchmarks)
        node = start_io_node(node_cfg, url, tmp_path / "node2.log")
        assert wait_for(lambda: not log[-1][1], 40), drv.diagnostics()   # operational again
        mod = drv.diagnostics()["nodes"]["5"]
        assert mod["restarts"] >= 1 and mod["commissioned"] and mod["state"] == "OPERATIONAL"
    finally:
        stop.set()
        if scanner is not None:
            scanner.join(5)
        drv.close()
        stop_process(node)
        stop_process(server)


RUNTIME = """
runtime: {{clock: realtime, duration: 120.0}}
image:
  - {{name: y, type: REAL, direction: input, initial: 0.0}}
  - {{name: u, type: REAL, direction: output, initial: 0.0, safe: 0.0}}
io:
  - type: can_io
    bus: {{interface: remote, channel: {url!r}}}
    inputs: [{{var: y, message: IO_AI1, signal: PV, timeout: 0.5}}]
    outputs: [{{var: u, message: PLC_AO1, signal: CV}}]
tasks:
  - name: main
    interval: 0.05
    programs:
      - {{type: setpoint, out: u, steps: [[0.0, 5.0]]}}
"""


def test_io_node_goes_safe_within_its_timeout_when_the_runtime_is_sigkilled(tmp_path):
    from plc_runtime.io.can.node import IONode

    server, url = start_remote_server("sigkill", log_path=tmp_path / "server.log")
    node = IONode({"bus": {"interface": "remote", "channel": url}, "command_timeout": 0.5,
                   "on_timeout": "safe", "safe_u": 0.0, "h": 0.02,
                   "plant": {"type": "tf", "num": [1.0], "den": [1.0, 1.0]}}, "node")
    stop = threading.Event()
    th = threading.Thread(target=node.run, args=(stop,), daemon=True)
    cfg = tmp_path / "rt.yaml"
    cfg.write_text(RUNTIME.format(url=url))
    runtime = None
    try:
        th.start()
        runtime = subprocess.Popen([sys.executable, "-m", "plc_runtime", "run", str(cfg)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        assert wait_for(lambda: node.u == 5.0, 60)           # the runtime's command applied
        runtime.send_signal(signal.SIGKILL)
        runtime.wait(5)
        killed = time.monotonic()
        assert wait_for(lambda: node.u == 0.0, 5, step=0.005)
        elapsed = time.monotonic() - killed
        assert node.counts["command_timeout_steps"] > 0
        assert elapsed <= 0.5 + 0.5          # the timeout, plus scheduling slack on a busy box
    finally:
        stop.set()
        th.join(5)
        if runtime is not None and runtime.poll() is None:
            runtime.kill()
        stop_process(server)


def _session_config(url, out):
    """configs/double_tank_canopen.yaml on an outside bus, with short validation steps."""
    import yaml

    cfg = yaml.safe_load((ROOT / "configs" / "double_tank_canopen.yaml").read_text())
    io = cfg["io"][0]
    del io["system"]
    io["bus"] = {"interface": "remote", "channel": url}
    session = cfg["tasks"][0]["programs"][0]
    session["validation"] = {"step": 0.01, "load": 0.0, "window": 20.0, "settle": 20.0}
    session["classic"] = False
    cfg["runtime"]["out"] = str(out)
    return yaml.safe_dump(cfg)


def test_module_killed_mid_experiment_exits_4_naming_the_node_and_its_heartbeat(tmp_path):
    server, url = start_remote_server("co_midexp", log_path=tmp_path / "server.log")
    node = start_io_node(ROOT / "configs" / "io_node_double_tank_canopen.yaml", url,
                         tmp_path / "node.log", ["--speedup", "20"])
    cfg = tmp_path / "session.yaml"
    out = tmp_path / "out"
    cfg.write_text(_session_config(url, out))
    runtime = None
    try:
        assert wait_for(lambda: (tmp_path / "node.log").exists()
                        and b"io-node: running" in (tmp_path / "node.log").read_bytes(), 30)
        runtime = subprocess.Popen([sys.executable, "-m", "plc_runtime", "run", str(cfg)],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                   cwd=tmp_path)
        assert runtime.stdout is not None
        for line in runtime.stdout:                      # the session's step lines
            if "autotune new" in line:
                break
        else:
            raise AssertionError(f"no experiment started: {runtime.communicate()[1][-2000:]}")
        time.sleep(1.0)                                  # 20 s into the experiment
        node.send_signal(signal.SIGKILL)
        rest, err = runtime.communicate(timeout=120)
    finally:
        if runtime is not None and runtime.poll() is None:
            runtime.kill()
        stop_process(node)
        stop_process(server)
    assert runtime.returncode == 4, err[-3000:]
    lost = [line for line in err.splitlines() if "the I/O was lost" in line]
    assert lost and "node 5 heartbeat lost" in lost[0], err[-3000:]   # the first loss
    warnings = [line for line in err.splitlines() if line.startswith("WARNING")
                and "node 5 heartbeat lost" in line]
    assert len(warnings) == 1 and "remote:" + url in warnings[0]
    result = json.loads((out / "result.json").read_text())
    assert result["end"].startswith("aborted: sensor fault flag set (the I/O was lost: "
                                    "canopen_io: bus remote:")
    assert "node 5 heartbeat lost" in result["end"]
    node5 = json.loads((out / "diagnostics.json").read_text())["drivers"]["canopen_io"][
        "nodes"]["5"]
    assert node5["state"].startswith("HEARTBEAT LOST") and node5["lost"] == 1


RUNTIME_CANOPEN = """
runtime: {{clock: realtime, duration: 120.0}}
image:
  - {{name: y, type: REAL, direction: input, initial: 0.0}}
  - {{name: u, type: REAL, direction: output, initial: 0.0, safe: -2.5}}
io:
  - type: canopen_io
    bus: {{interface: remote, channel: {url!r}}}
    heartbeat: {{producer_ms: 100, timeout: 0.35, master_ms: 100, consumer_ms: 350}}
    nodes:
      - node_id: 7
        inputs: [{{var: y, channel: 1, scale: {{raw: [-32767, 32767], eng: [-10, 10]}}}}]
        outputs: [{{var: u, channel: 1, scale: {{raw: [-32767, 32767], eng: [-10, 10]}}}}]
tasks:
  - name: main
    interval: 0.02
    programs:
      - {{type: setpoint, out: u, steps: [[0.0, 5.0]]}}
"""


def test_cia401_module_goes_to_its_error_value_when_the_runtime_is_sigkilled(tmp_path):
    server, url = start_remote_server("co_sigkill", log_path=tmp_path / "server.log")
    scale = {"raw": [-32767, 32767], "eng": [-10.0, 10.0]}
    module = CanopenSlave({"bus": {"interface": "remote", "channel": url}, "node_id": 7,
                           "h": 0.01, "plant": {"type": "tf", "num": [1.0], "den": [1.0, 1.0]},
                           "inputs": [{"channel": 1, "output": "y", "scale": scale}],
                           "outputs": [{"channel": 1, "scale": scale}]}, "module")
    stop = threading.Event()
    th = threading.Thread(target=module.run, args=(stop,), daemon=True)
    cfg = tmp_path / "rt.yaml"
    cfg.write_text(RUNTIME_CANOPEN.format(url=url))
    runtime = None
    try:
        th.start()
        runtime = subprocess.Popen([sys.executable, "-m", "plc_runtime", "run", str(cfg)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        assert wait_for(lambda: abs(module.applied_u() - 5.0) < 0.01, 60)   # commanded
        assert module.node.sdo[0x1016][1].raw == (127 << 16) | 350
        os.kill(runtime.pid, signal.SIGKILL)
        runtime.wait(5)
        killed = time.monotonic()
        assert wait_for(lambda: module.error_since is not None, 5, step=0.005)
        assert module.applied_u() == pytest.approx(-2.5, abs=0.01)   # the image's safe value
        assert module.node.nmt.state == "PRE-OPERATIONAL"
        assert module.error_since - killed < 0.35 + 1.0   # (the figure: benchmarks)
    finally:
        stop.set()
        th.join(5)
        if runtime is not None and runtime.poll() is None:
            runtime.kill()
        stop_process(server)


def test_the_bus_going_away_mid_run_is_one_loud_io_lost_event(tmp_path, caplog):
    import logging

    server, url = start_remote_server("co_buslost", log_path=tmp_path / "server.log")
    scale = {"raw": [-32767, 32767], "eng": [-10.0, 10.0]}
    module = CanopenSlave({"bus": {"interface": "remote", "channel": url}, "node_id": 7,
                           "h": 0.01, "plant": {"type": "tf", "num": [1.0], "den": [1.0, 1.0]},
                           "inputs": [{"channel": 1, "output": "y", "scale": scale}],
                           "outputs": [{"channel": 1, "scale": scale}]}, "module")
    module_stop = threading.Event()
    th = threading.Thread(target=module.run, args=(module_stop,), daemon=True)
    drv = CanopenIO({"bus": {"interface": "remote", "channel": url}, "sdo_timeout": 0.5,
                     "nodes": [{"node_id": 7, "inputs": [{"var": "level", "channel": 1}],
                                "outputs": [{"var": "pump", "channel": 1}]}]}, "lost")
    image = ProcessImage([ImageVar("pump", "REAL", 0.0, "output", safe=0.0)])
    stop, log = threading.Event(), []
    scanner = None
    try:
        th.start()
        assert wait_for(lambda: module.node is not None)
        drv.open()
        scanner = threading.Thread(target=_scan_loop, args=(drv, image, stop, log))
        scanner.start()
        assert wait_for(lambda: log and not log[-1][1]), drv.diagnostics()
        with caplog.at_level(logging.WARNING):
            stop_process(server)                           # the bus goes away
            assert wait_for(lambda: drv.io_lost, 10), drv.diagnostics()
            assert wait_for(lambda: log[-1][1], 5)          # inputs stale: sensor fault
            time.sleep(0.5)
        assert len(drv.io_lost) == 1 and drv.io_lost[0].startswith(f"bus remote:{url} lost")
        assert "node(s) 7 unreachable" in drv.io_lost[0]
        assert sum("lost" in r.getMessage() and "node 7" in r.getMessage()
                   for r in caplog.records) <= 1           # no second line per node
        assert drv.diagnostics()["nodes"]["7"]["state"] == "BUS LOST"
    finally:
        stop.set()
        if scanner is not None:
            scanner.join(5)
        drv.close()
        module_stop.set()
        th.join(5)
        stop_process(server)
