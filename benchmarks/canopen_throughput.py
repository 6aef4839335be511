"""CANopen path throughput: frames/s at a 10 ms task with N CiA 401 modules, scan latency p99.

    python benchmarks/canopen_throughput.py [--modules 8] [--interval 0.01] [--seconds 10]
                                            [--json benchmarks/results/canopen.json]

The runtime (``Executor`` built from a configuration with one ``canopen_io`` driver over
N modules, each 4 analog inputs in TPDO1 and 1 analog output in RPDO1, synchronous, SYNC
every scan, heartbeat 100 ms) runs in this process on the real-time clock; the N simulated
modules (``CanopenSlave``, first-order plants) run in one child process; both talk through a
python-can-remote server on 127.0.0.1 (the machine has no SocketCAN).  Frames counted: SYNC,
RPDO and received TPDO and heartbeats; the figure is their sum over the wall time of the run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

SCALE = {"raw": [-32767, 32767], "eng": [-10.0, 10.0]}


def run_slaves(url: str, n: int) -> None:
    """Child: N modules on one canopen Network until stdin closes."""
    import canopen

    from plc_runtime.io.canopen.slave import CanopenSlave

    net = canopen.Network()
    net.connect(interface="remote", channel=url)
    stop = threading.Event()
    slaves = []
    for i in range(n):
        s = CanopenSlave({"node_id": 10 + i, "h": 0.01, "plant": {"type": "tf", "num": [1.0],
                                                                   "den": [5.0, 1.0]},
                          "inputs": [{"channel": c, "output": "y", "scale": SCALE}
                                     for c in range(1, 5)],
                          "outputs": [{"channel": 1, "scale": SCALE}]}, network=net)
        slaves.append(s)
        threading.Thread(target=s.run, args=(stop,), daemon=True).start()
    print("slaves running", flush=True)
    sys.stdin.read()
    stop.set()
    time.sleep(0.2)
    net.disconnect()


def config(url: str, n: int, interval: float, seconds: float) -> dict:
    nodes = [{"node_id": 10 + i,
              "inputs": [{"var": f"y{i}_{c}", "channel": c, "scale": SCALE, "timeout": 0.5}
                         for c in range(1, 5)],
              "outputs": [{"var": f"u{i}", "channel": 1, "scale": SCALE}]} for i in range(n)]
    return {"runtime": {"clock": "realtime", "duration": seconds, "handoff": "none"},
            "image": [{"name": "sensor_fault", "type": "BOOL", "direction": "input",
                       "initial": True}]
            + [{"name": f"u{i}", "type": "REAL", "direction": "output", "initial": 1.0,
                "safe": 0.0} for i in range(n)],
            "io": [{"type": "canopen_io", "bus": {"interface": "remote", "channel": url},
                    "heartbeat": {"producer_ms": 100, "timeout": 0.35}, "nodes": nodes}],
            "tasks": [{"name": "io", "interval": interval, "outputs": [f"u{i}" for i in range(n)],
                       "watchdog": {"max_exec_s": 0.05, "max_consecutive_overruns": 1000},
                       "programs": [{"type": "setpoint", "out": f"u{i}", "steps": [[0.0, 1.0]]}
                                    for i in range(n)]}]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modules", type=int, default=8)
    ap.add_argument("--interval", type=float, default=0.01)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json")
    ap.add_argument("--slaves", help=argparse.SUPPRESS)      # child mode: the server URL
    args = ap.parse_args()
    if args.slaves:
        run_slaves(args.slaves, args.modules)
        return

    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import load_config
    from plc_runtime.io.can.system import start_remote_server, stop_process

    server, url = start_remote_server("canopen_bench")
    child = subprocess.Popen([sys.executable, __file__, "--slaves", url, "--modules",
                              str(args.modules)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and "running" in child.stdout.readline()
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "bench.yaml"
            path.write_text(yaml.safe_dump(config(url, args.modules, args.interval,
                                                  args.seconds)))
            executor = build_executor(load_config(str(path)))
            report = executor.run()
    finally:
        if child.stdin:
            child.stdin.close()
        try:
            child.wait(5)
        except subprocess.TimeoutExpired:
            child.kill()
        stop_process(server)
    drv = next(iter(report.drivers.values()))
    nodes = drv["nodes"].values()
    frames = {"sync": drv.get("sync", 0), "rpdo": sum(n.get("tx_pdo", 0) for n in nodes),
              "tpdo": sum(n.get("rx_pdo", 0) for n in nodes),
              "heartbeat": sum(n.get("heartbeats", 0) for n in nodes)}
    task = report.tasks[0]
    wall = report.wall_time_s
    result = {
        "modules": args.modules, "interval_s": args.interval, "wall_s": round(wall, 3),
        "cycles": task["cycles"], "overruns": task["overruns"], "frames": frames,
        "frames_per_s": round(sum(frames.values()) / wall, 1),
        "tpdo_per_s": round(frames["tpdo"] / wall, 1),
        "missed_pdo": sum(n.get("missed_pdo", 0) for n in nodes),
        "stale_scans": drv.get("stale_scans"),
        "latency_p99_ms": round(task["latency_s"]["p99"] * 1e3, 3),
        "latency_max_ms": round(task["latency_s"]["max"] * 1e3, 3),
        "exec_p99_ms": round(task["exec_s"]["p99"] * 1e3, 3),
        "io_up": drv["io_up"],
    }
    print(f"CANopen, {args.modules} modules, task {args.interval * 1e3:g} ms, {wall:.1f} s: "
          f"{result['frames_per_s']} frames/s ({frames}), scan latency p99 "
          f"{result['latency_p99_ms']} ms (max {result['latency_max_ms']} ms), exec p99 "
          f"{result['exec_p99_ms']} ms, overruns {task['overruns']}/{task['cycles']}, "
          f"missed PDO {result['missed_pdo']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
