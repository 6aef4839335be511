"""CANopen fault reaction: module process SIGKILLed -> sensor fault; restarted -> operational.

    python benchmarks/canopen_fault.py [--repeats 5] [--json benchmarks/results/canopen_fault.json]

A python-can-remote server on 127.0.0.1, the simulated CiA 401 module as a ``softplc io-node``
process (configs/io_node_double_tank_canopen.yaml), ``CanopenIO`` in this process scanning
every 20 ms (heartbeat 100 ms, consumer timeout 0.35 s, input timeout 30 s so that only
the heartbeat can fault the inputs).  Per repeat: time from the SIGKILL to the first scan
with ``sensor_fault`` (target <= 1.5 x 0.35 s = 0.525 s), and from the restart of the
process to the first fresh scan again (NMT re-commissioning included).
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TIMEOUT = 0.35


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json")
    args = ap.parse_args()

    import tempfile

    from plc_runtime.core.image import ImageVar, ProcessImage
    from plc_runtime.io.can.system import start_io_node, start_remote_server, stop_process
    from plc_runtime.io.canopen.driver import CanopenIO

    tmp = Path(tempfile.mkdtemp(prefix="canopen_fault_"))
    server, url = start_remote_server("canopen_fault")
    cfg = ROOT / "configs" / "io_node_double_tank_canopen.yaml"
    node = start_io_node(cfg, url, tmp / "node0.log")
    drv = CanopenIO({"bus": {"interface": "remote", "channel": url}, "sdo_timeout": 0.5,
                     "heartbeat": {"producer_ms": 100, "timeout": TIMEOUT},
                     "nodes": [{"node_id": 5, "inputs": [{"var": "level", "channel": 1,
                                                          "timeout": 30.0}],
                                "outputs": [{"var": "pump", "channel": 1}]}]}, "bench")
    image = ProcessImage([ImageVar("pump", "REAL", 0.0, "output", safe=0.0)])
    state = {"fault": True, "t": 0.0}
    stop = threading.Event()

    def scan() -> None:
        while not stop.is_set():
            drv.latch_inputs(image, 0.0, 0.02)
            image["pump"] = 8.0
            drv.publish_outputs(image, 0.0)
            state["fault"], state["t"] = bool(image["sensor_fault"]), time.monotonic()
            time.sleep(0.02)

    def wait(fault: bool, limit: float) -> float:
        t0 = time.monotonic()
        while state["fault"] != fault and time.monotonic() - t0 < limit:
            time.sleep(0.002)
        return state["t"] - t0 if state["fault"] == fault else float("nan")

    fault_s, resume_s = [], []
    thread = threading.Thread(target=scan, daemon=True)
    try:
        deadline = time.monotonic() + 30
        while b"io-node: running" not in ((tmp / "node0.log").read_bytes()
                                          if (tmp / "node0.log").exists() else b""):
            if time.monotonic() > deadline:
                raise RuntimeError("io-node did not start")
            time.sleep(0.05)
        drv.open()
        thread.start()
        wait(False, 30)
        for i in range(args.repeats):
            time.sleep(1.0)
            node.send_signal(signal.SIGKILL)
            node.wait(5)
            fault_s.append(wait(True, 10))
            node = start_io_node(cfg, url, tmp / f"node{i + 1}.log")
            resume_s.append(wait(False, 60))
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(5)
        drv.close()
        stop_process(node)
        stop_process(server)
    result = {"consumer_timeout_s": TIMEOUT, "fault_after_kill_s": fault_s,
              "resume_after_restart_s": resume_s,
              "fault_median_s": statistics.median(fault_s),
              "fault_max_s": max(fault_s), "resume_median_s": statistics.median(resume_s),
              "within_1_5x": all(f <= 1.5 * TIMEOUT for f in fault_s)}
    print(f"CANopen fault reaction ({args.repeats} kills, consumer timeout {TIMEOUT} s): sensor "
          f"fault after {result['fault_median_s']:.3f} s median, {result['fault_max_s']:.3f} s "
          f"max (target <= {1.5 * TIMEOUT:.3f} s: "
          f"{'met' if result['within_1_5x'] else 'NOT met'}); operational again "
          f"{result['resume_median_s']:.2f} s median after the restart (process start "
          f"included); {drv.diagnostics()['nodes']['5'].get('restarts', 0)} restarts seen")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
