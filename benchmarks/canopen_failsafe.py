"""CANopen fail-safe: the runtime SIGKILLed or SIGSTOPped -> the module's output at its error value.

    python benchmarks/canopen_failsafe.py [--kills 20]
        [--json benchmarks/results/canopen_failsafe.json]

A python-can-remote server on 127.0.0.1, the simulated CiA 401 module (``CanopenSlave``, a
first-order plant, its output loop every 5 ms, its heartbeat consumer checked every 5 ms) in
this process, and ``softplc run`` in a child process: a ``canopen_io`` driver commissioning
the module (runtime heartbeat every ``master_ms`` = 100 ms from the scan, module consumer
time ``consumer_ms`` = 350 ms, error value = the output's image safe value -2.5) and a
setpoint program commanding +5 on a 20 ms task.  Per trial, once the module applies the
command: the runtime is sent SIGKILL (a new runtime per trial) or SIGSTOP (then SIGCONT, the
module is commissioned again and the next trial starts), and the time from the signal to
the module applying its error value is taken on this process's monotonic clock.

Target (liveness is the scan): the output at its error value within the consumer time
+ 2 producer periods (350 + 2 x 100 = 550 ms), median and worst over the trials, for both
signals.  Also printed: the consumer's own reaction (error value applied minus the last
heartbeat received), which should be the consumer time plus the 5 ms check period.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MASTER_MS, CONSUMER_MS, SAFE, COMMAND = 100, 350, -2.5, 5.0
TARGET_S = (CONSUMER_MS + 2 * MASTER_MS) / 1000.0
SCALE = {"raw": [-32767, 32767], "eng": [-10.0, 10.0]}
CONFIG = f"""
runtime: {{clock: realtime, handoff: none}}
image:
  - {{name: y, type: REAL, direction: input, initial: 0.0}}
  - {{name: u, type: REAL, direction: output, initial: 0.0, safe: {SAFE}}}
io:
  - type: canopen_io
    bus: {{interface: remote, channel: "URL"}}
    heartbeat: {{producer_ms: 100, timeout: 0.35, master_ms: {MASTER_MS},
                consumer_ms: {CONSUMER_MS}}}
    nodes:
      - node_id: 7
        inputs: [{{var: y, channel: 1, scale: {json.dumps(SCALE)}}}]
        outputs: [{{var: u, channel: 1, scale: {json.dumps(SCALE)}}}]
tasks:
  - name: main
    interval: 0.02
    programs:
      - {{type: setpoint, out: u, steps: [[0.0, {COMMAND}]]}}
"""


def wait(pred, limit: float, step: float = 0.002) -> bool:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20, help="trials per signal")
    ap.add_argument("--json")
    args = ap.parse_args()

    from plc_runtime.io.can.system import start_remote_server, stop_process
    from plc_runtime.io.canopen.slave import CanopenSlave

    tmp = Path(tempfile.mkdtemp(prefix="canopen_failsafe_"))
    server, url = start_remote_server("canopen_failsafe")
    cfg = tmp / "runtime.yaml"
    cfg.write_text(CONFIG.replace("URL", url))
    module = CanopenSlave({"bus": {"interface": "remote", "channel": url}, "node_id": 7,
                           "h": 0.005, "plant": {"type": "tf", "num": [1.0], "den": [1.0, 1.0]},
                           "inputs": [{"channel": 1, "output": "y", "scale": SCALE}],
                           "outputs": [{"channel": 1, "scale": SCALE}]}, "module")
    stop = threading.Event()
    thread = threading.Thread(target=module.run, args=(stop,), daemon=True)
    thread.start()
    commanded = lambda: (abs(module.applied_u() - COMMAND) < 0.01  # noqa: E731
                         and module.error_since is None)
    results: dict[str, list[dict[str, float]]] = {"SIGKILL": [], "SIGSTOP": []}

    def trial(proc: subprocess.Popen, sig: signal.Signals) -> None:
        if not wait(commanded, 60):
            raise RuntimeError(f"the module was not commanded (see {tmp})")
        time.sleep(0.3 + 0.1 * (len(results[sig.name]) % 7) / 7)   # spread the phase
        sent = time.monotonic()
        os.kill(proc.pid, sig)
        if not wait(lambda: module.error_since is not None, 5):
            raise RuntimeError(f"{sig.name}: the module never went to its error value")
        consumer = next(iter(module._consumers.values()))
        assert module.error_since is not None
        results[sig.name].append({
            "signal_to_error_value_s": module.error_since - sent,
            "last_heartbeat_to_error_value_s": module.error_since - (consumer.last or sent),
            "output": module.applied_u()})

    procs = []
    try:
        for i in range(args.kills):
            log = open(tmp / f"kill{i}.log", "wb")  # noqa: SIM115 - closed below
            proc = subprocess.Popen([sys.executable, "-m", "plc_runtime", "run", str(cfg)],
                                    stdout=log, stderr=subprocess.STDOUT)
            procs.append(proc)
            trial(proc, signal.SIGKILL)
            proc.wait(5)
            log.close()
        proc = subprocess.Popen([sys.executable, "-m", "plc_runtime", "run", str(cfg)],
                                stdout=open(tmp / "stop.log", "wb"),  # noqa: SIM115
                                stderr=subprocess.STDOUT)
        procs.append(proc)
        for _ in range(args.kills):
            trial(proc, signal.SIGSTOP)
            os.kill(proc.pid, signal.SIGCONT)   # heartbeat resumes; re-commissioned
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                p.kill()
                p.wait(5)
        stop.set()
        thread.join(5)
        stop_process(server)

    summary: dict[str, object] = {
        "date": datetime.date.today().isoformat(), "trials_per_signal": args.kills,
        "master_ms": MASTER_MS, "consumer_ms": CONSUMER_MS, "target_s": TARGET_S}
    lines = []
    for name, rows in results.items():
        lat = [r["signal_to_error_value_s"] for r in rows]
        own = [r["last_heartbeat_to_error_value_s"] for r in rows]
        ok = max(lat) <= TARGET_S and all(abs(r["output"] - SAFE) < 0.01 for r in rows)
        summary[name] = {"median_s": statistics.median(lat), "worst_s": max(lat),
                         "best_s": min(lat), "consumer_reaction_median_s": statistics.median(own),
                         "consumer_reaction_worst_s": max(own), "met": ok,
                         "signal_to_error_value_s": lat}
        lines.append(f"{name}: output at its error value {statistics.median(lat) * 1e3:.0f} ms "
                     f"median, {max(lat) * 1e3:.0f} ms worst after the signal ({len(lat)} "
                     f"trials; target <= {TARGET_S * 1e3:.0f} ms: {'met' if ok else 'NOT met'});"
                     f" consumer reaction {statistics.median(own) * 1e3:.0f} ms median, "
                     f"{max(own) * 1e3:.0f} ms worst after the last heartbeat")
    print("\n".join(lines))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
