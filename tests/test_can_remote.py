"""Multi-process CAN on loopback through python-can-remote: reconnect, can_logger, closed loop.

Every test starts and stops its own server on 127.0.0.1 (free port), bounded in time.
"""

import signal
import subprocess
import sys
import time

import can
import pytest

from plc_runtime.io.can.system import (
    have_remote,
    run_can_system,
    start_remote_server,
    stop_process,
    wait_port,
)

pytestmark = pytest.mark.skipif(not have_remote(), reason="python-can-remote not installed")

from identification.readers.can_log import read_can_log  # noqa: E402
from plc_runtime.core.image import ImageVar, ProcessImage  # noqa: E402
from plc_runtime.io.can.bus import ManagedBus, shutdown_quietly  # noqa: E402
from plc_runtime.io.can.driver import CanIO  # noqa: E402
from plc_runtime.io.can.recorder import ExperimentRecorder  # noqa: E402


def wait_for(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_reconnect_with_backoff_after_the_server_dies(tmp_path):
    server, url = start_remote_server("reconnect", log_path=tmp_path / "server.log")
    port = int(url.rsplit(":", 1)[1].strip("/"))
    drv = CanIO({"bus": {"interface": "remote", "channel": url},
                 "reconnect": {"initial": 0.05, "max": 0.2},
                 "inputs": [{"var": "y", "timeout": 1.0}], "outputs": [{"var": "u"}]}, "t")
    image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=0.0)])
    node = None
    try:
        drv.open()
        assert wait_for(lambda: drv.bus.connected)
        node = can.Bus(interface="remote", channel=url)
        alive = iter(range(1000))

        def send_pv(value):
            node.send(drv.codec.encode("IO_AI1", {"PV": value, "NodeId": 1,
                                                  "AliveCounter": next(alive) % 16}))

        send_pv(0.5)
        assert wait_for(lambda: drv.rx.counts["valid"] >= 1)
        drv.latch_inputs(image, 0.0, 0.1)
        assert image["y"] == pytest.approx(0.5) and image["sensor_fault"] is False

        server.kill()                      # the bus server goes away
        server.wait(5)
        assert wait_for(lambda: not drv.bus.connected)
        drv.latch_inputs(image, 0.1, 0.1)
        assert image["sensor_fault"] is True and image["y"] == pytest.approx(0.5)  # held
        image["u"] = 1.0
        drv.publish_outputs(image, 0.1)     # must not raise
        assert drv.diagnostics()["tx"]["send_failed"] >= 1
        time.sleep(0.5)                     # several failed attempts, back-off grows to 0.2 s
        assert drv.bus.stats["connect_failures"] >= 2

        shutdown_quietly(node, 1.0)         # the test's own client lost the server too
        server, _ = start_remote_server("reconnect", port=port, log_path=tmp_path / "server.log")
        assert wait_for(lambda: drv.bus.connected)
        assert drv.bus.stats["connects"] == 2 and drv.bus.stats["disconnects"] == 1
        node = can.Bus(interface="remote", channel=url)
        send_pv(0.7)
        assert wait_for(lambda: drv.rx.latest["IO_AI1"].values["PV"] == pytest.approx(0.7))
        drv.latch_inputs(image, 0.2, 0.1)
        assert image["sensor_fault"] is False and image["y"] == pytest.approx(0.7)
    finally:
        drv.close()
        if node is not None:
            node.shutdown()
        stop_process(server)
    assert server.poll() is not None


def test_can_logger_recording_is_readable(tmp_path):
    server, url = start_remote_server("logger", log_path=tmp_path / "server.log")
    out = tmp_path / "bus.asc"
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "remote", "-c", url,
                               "-f", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    bus = ManagedBus({"interface": "remote", "channel": url}, name="publisher")
    try:
        assert "Connected" in logger.stdout.readline()
        bus.start(wait_connected=5.0)
        assert bus.connected
        rec = ExperimentRecorder(None, bus=bus).start()
        rec.start_experiment(10, 0.1, design="Rel1")
        rec.phase(10, "RELAY")
        for k in range(10, 60):
            rec.sample(k, 0.01 * k, 1.0 if k % 10 < 5 else -1.0, 0.0, "RELAY")
        rec.end_experiment(59, {"h": 0.1, "y0": 0.2, "relay_high": 1.0, "relay_low": -1.0})
        rec.stop()
        assert rec.stats["sent"] == 50 * 3 + 1 + 1 + 1 + 3 + 1
        time.sleep(0.5)                       # let the frames pass the server
    finally:
        bus.stop()
        logger.send_signal(signal.SIGINT)     # can_logger stops and closes the file on Ctrl-C
        try:
            logger.wait(10)
        finally:
            stop_process(logger)
            logger.stdout.close()
            stop_process(server)
    exp = read_can_log(str(out))
    assert exp.samples == 50
    assert list(exp.y) == pytest.approx([0.01 * k for k in range(10, 60)], rel=2.0**-23)
    assert exp.meta["h"] == 0.1 and exp.meta["y0"] == 0.2 and exp.meta["design"] == "Rel1"
    assert exp.t[-1] == pytest.approx(4.9)


NODE_CONFIG = """
bus: {interface: virtual, channel: unused}   # replaced by the server URL
node_id: 1
plant: {type: batch, index: 8, noise_sigma: 0.01}   # e^{-s}/(s+1)
h: 0.05
send_period: 0.05
speedup: 10.0
seed: 3
command_timeout: 0.5
on_timeout: safe
safe_u: 0.0
"""


def test_closed_loop_pi_through_the_io_node(tmp_path):
    cfg = tmp_path / "node.yaml"
    cfg.write_text(NODE_CONFIG)
    system = run_can_system(cfg, tmp_path / "run", install_signal_handlers=False)
    drv = None
    try:
        wait_port("127.0.0.1", int(system.url.rsplit(":", 1)[1].strip("/")), 5.0)
        drv = CanIO({"bus": system.bus_config, "inputs": [{"var": "y", "timeout": 0.3}],
                     "outputs": [{"var": "u"}]}, "loop")
        image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=0.0)])
        drv.open()
        assert wait_for(lambda: drv.bus.connected)
        h, speedup, K, Ti, r = 0.1, 10.0, 0.5, 1.2, 1.0      # PI in plant time
        integral, ys = 0.0, []
        period = h / speedup
        t_next = time.monotonic()
        for k in range(int(25.0 / h)):                       # 25 plant s = 2.5 wall s
            drv.latch_inputs(image, k * h, h)
            if not image["sensor_fault"]:
                e = r - image["y"]
                integral += K * h / Ti * e
                image["u"] = K * e + integral
                ys.append(image["y"])
            drv.publish_outputs(image, k * h)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        tail = ys[-int(5.0 / h):]                            # the last 5 plant seconds
        assert len(ys) > 0.8 * 250
        assert sum(tail) / len(tail) == pytest.approx(r, abs=0.05)
        assert drv.diagnostics()["rx"].get("bad_checksum", 0) == 0
    finally:
        if drv is not None:
            drv.close()
        codes = system.stop()
    assert system.alive() == []
    assert all(p.poll() is not None for p in system.processes)
    assert len(codes) == 2
    assert "io-node: stopped" in (tmp_path / "run" / "io_node.log").read_text()


RUN_CONFIG = """
runtime: {{clock: realtime, speedup: 10.0, duration: 25.0, out: {out!r}}}
image:
  - {{name: y, type: REAL, direction: input, initial: 0.0}}
  - {{name: sensor_fault, type: BOOL, direction: input, initial: true}}
  - {{name: u, type: REAL, direction: output, initial: 0.0, safe: 0.0}}
io:
  - type: can_io
    bus: {{interface: remote, channel: {url!r}}}
    inputs: [{{var: y, message: IO_AI1, signal: PV, timeout: 0.3}}]
    outputs: [{{var: u, message: PLC_AO1, signal: CV}}]
tasks:
  - name: main
    interval: 0.1
    programs:
      - {{type: pid_loop, pv: y, out: u, sp: 1.0, kp: 0.5, ti: 1.2}}
      - {{type: trace, vars: [y, u, sensor_fault], file: trace.csv}}
"""


def test_softplc_run_with_can_io_against_the_io_node(tmp_path):
    """The runtime's own executor (softplc run, real time x10) with a can_io driver."""
    import csv
    import json

    cfg = tmp_path / "node.yaml"
    cfg.write_text(NODE_CONFIG)
    system = run_can_system(cfg, tmp_path / "can", install_signal_handlers=False)
    try:
        run_cfg = tmp_path / "run.yaml"
        run_cfg.write_text(RUN_CONFIG.format(out=str(tmp_path / "run"), url=system.url))
        result = subprocess.run([sys.executable, "-m", "plc_runtime", "run", str(run_cfg)],
                                capture_output=True, text=True, timeout=60,
                                cwd=str(tmp_path), env=_env())
    finally:
        system.stop()
    assert system.alive() == []
    assert result.returncode == 0, result.stderr[-2000:]
    diag = json.loads((tmp_path / "run" / "diagnostics.json").read_text())
    drv = next(iter(diag["drivers"].values()))
    assert drv["rx"]["valid"] > 100 and drv["tx"]["sent"] > 200
    rows = list(csv.DictReader(open(tmp_path / "run" / "trace.csv")))
    tail = [float(r["y"]) for r in rows if float(r["t"]) > 20.0]
    assert len(tail) > 30
    assert sum(tail) / len(tail) == pytest.approx(1.0, abs=0.05)


def _env():
    import os
    from pathlib import Path
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")])
    return env


def _processes_mentioning(text):
    """PIDs of live processes whose command line contains ``text`` (Linux /proc)."""
    import os

    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                if text.encode() in fh.read():
                    found.append(int(pid))
        except OSError:
            continue
    return found


def test_softplc_run_starts_and_stops_the_can_system_itself(tmp_path):
    """can_io with ``system:``: `softplc run` starts the server and the I/O node on loopback,
    runs the loop over them, and leaves no process behind."""
    import json

    (tmp_path / "node.yaml").write_text(NODE_CONFIG)
    run_cfg = tmp_path / "run.yaml"
    text = RUN_CONFIG.format(out=str(tmp_path / "run"), url="unused").replace(
        "    bus: {interface: remote, channel: 'unused'}",
        "    system: {io_node: node.yaml, speedup: 10.0}")
    assert "system:" in text
    run_cfg.write_text(text)
    result = subprocess.run([sys.executable, "-m", "plc_runtime", "run", str(run_cfg)],
                            capture_output=True, text=True, timeout=90, cwd=str(tmp_path),
                            env=_env())
    assert result.returncode == 0, result.stderr[-2000:]
    diag = json.loads((tmp_path / "run" / "diagnostics.json").read_text())
    drv = next(iter(diag["drivers"].values()))
    assert drv["rx"]["valid"] > 100 and drv["tx"]["sent"] > 200
    assert (tmp_path / "run" / "can" / "io_node.log").exists()
    assert _processes_mentioning(str(tmp_path / "node.yaml")) == []


def test_children_stop_when_the_process_that_started_them_is_killed(tmp_path):
    """SIGKILL of the starting process (no atexit, no handler): server and node still end."""
    import os
    import textwrap

    (tmp_path / "node.yaml").write_text(NODE_CONFIG)
    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        from plc_runtime.io.can.system import run_can_system
        system = run_can_system({str(tmp_path / 'node.yaml')!r}, {str(tmp_path / 'can')!r})
        print(*[p.pid for p in system.processes], flush=True)
        time.sleep(60)
    """))
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                             env=_env())
    pids = []
    try:
        pids = [int(p) for p in owner.stdout.readline().split()]
        assert len(pids) == 2
        owner.kill()
        owner.wait(10)

        def gone(pid):
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    return fh.read().split(")")[-1].split()[0] == "Z"   # exited, not reaped
            except OSError:
                return True

        assert wait_for(lambda: all(gone(p) for p in pids), timeout=15.0)
    finally:
        if owner.poll() is None:
            owner.kill()
            owner.wait(10)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
