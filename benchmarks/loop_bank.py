"""Many PI loops in one 10 ms task: one ``pid_loop`` program per loop against one
``pid_bank`` program, and the per-loop cost of a compiled PI as the reference.

    python benchmarks/loop_bank.py [--seconds 5] [--json benchmarks/results/loop_bank.json]

Each case is a configuration run by the product's executor on the real-time clock (10 ms
task, normal priority) for ``--seconds``: N PI loops with image I/O only (each loop's pv
is an image input nothing writes, its out an image output), or N loops each with its own
simulated plant (FOTD with delay; ``sim_plant`` drivers beside ``pid_loop`` programs, or
one ``plant_bank`` driver beside one ``pid_bank``). Printed per case: the scan's execution
time (median, p99, max) from the executor's own statistics, the share of grid slots
skipped, and the execution time per loop. The reference: a PI (the PID block's AUTO law:
integrator, P part, limits, anti-windup) over N loops in C, compiled with ``gcc -O2``
when gcc is there, timed over 20,000 scans.

Targets: 2,000 PI loops in one 10 ms task with exec p99 <= 8 ms and <= 1 % of the slots
skipped (aim 10,000); 500 loops each with its simulated plant in one 10 ms task.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import parse_config

PLANT = {"num": [1.0], "den": [20.0, 1.0], "delay": 1.0}


def _image(n: int) -> list[dict[str, Any]]:
    return ([{"name": f"y{j}", "type": "REAL", "direction": "input"} for j in range(n)]
            + [{"name": f"u{j}", "type": "REAL", "direction": "output"} for j in range(n)])


def _config(n: int, banked: bool, plants: bool, seconds: float) -> dict[str, Any]:
    if banked:
        programs = [{"type": "pid_bank", "defaults": {"kp": 0.8, "ti": 15.0, "sp": 1.0},
                     "loops": [{"pv": f"y{j}", "out": f"u{j}"} for j in range(n)]}]
        io = ([{"type": "plant_bank", "defaults": PLANT,
                "plants": [{"y": f"y{j}", "u": f"u{j}"} for j in range(n)]}]
              if plants else [])
    else:
        programs = [{"type": "pid_loop", "pv": f"y{j}", "out": f"u{j}", "sp": 1.0,
                     "kp": 0.8, "ti": 15.0} for j in range(n)]
        io = ([{"type": "sim_plant", "u0": "image", "plant": {"type": "tf", **PLANT},
                "inputs": {f"y{j}": "y"}, "outputs": {f"u{j}": "u"}} for j in range(n)]
              if plants else [])
    return {"runtime": {"clock": "realtime", "duration": seconds, "handoff": "none"},
            "image": _image(n), "io": io,
            "tasks": [{"name": "loops", "interval": 0.01, "programs": programs,
                       "watchdog": {"max_exec_s": 5.0, "max_consecutive_overruns": 1000000}}]}


def run_case(n: int, banked: bool, plants: bool, seconds: float) -> dict[str, Any]:
    executor = build_executor(parse_config(_config(n, banked, plants, seconds)))
    report = executor.run()
    task = report.tasks[0] if isinstance(report.tasks, list) else next(iter(
        report.tasks.values()))
    ex = task["exec_s"]
    slots = task["cycles"] + task["skipped_slots"]
    # the executor's own split: slots skipped in the first STARTUP_SLOTS (the first scans
    # run every loop's block) are reported as start-up, the rest is the steady state
    start_up = sum(e["skipped"] for e in task.get("overload_episodes") or []
                   if e.get("start_up"))
    return {"loops": n, "way": "pid_bank" if banked else "pid_loop", "plants": plants,
            "exec_p50_ms": ex["p50"] * 1e3, "exec_p99_ms": ex["p99"] * 1e3,
            "exec_max_ms": ex["max"] * 1e3, "skipped_pct": 100.0 * task["skipped_slots"]
            / max(slots, 1), "skipped_after_start_pct": 100.0 * (task["skipped_slots"]
                                                                 - start_up) / max(slots, 1),
            "us_per_loop": ex["p50"] * 1e6 / n}


C_SOURCE = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
int main(int argc, char **argv) {
    int n = atoi(argv[1]), scans = atoi(argv[2]);
    double *r = malloc(n * sizeof(double)), *y = malloc(n * sizeof(double)),
           *xi = calloc(n, sizeof(double)), *aw = calloc(n, sizeof(double)),
           *e1 = calloc(n, sizeof(double)), *u = calloc(n, sizeof(double));
    double ks = 0.8, ki = 0.8 / 15.0, h = 0.01, ar = h / (15.0 + h), lo = -1e9, hi = 1e9;
    for (int j = 0; j < n; j++) { r[j] = 1.0; y[j] = 0.5 + 1e-6 * j; }
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < scans; k++) {
        for (int j = 0; j < n; j++) {
            xi[j] += ki * h * e1[j] + ar * aw[j];
            double p = ks * (r[j] - y[j]), v = p + xi[j];
            double uu = v < lo ? lo : (v > hi ? hi : v);
            aw[j] = uu - v; e1[j] = r[j] - y[j]; u[j] = uu;
        }
        y[k % n] += 1e-12 * u[(k + 1) % n];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double s = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
    printf("%.6f\n", 1e9 * s / ((double)n * scans));
    return 0;
}
"""


def compiled_pi_ns(n: int = 2000, scans: int = 20000) -> float | None:
    """ns per loop of the compiled PI (None without gcc)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        src, exe = Path(tmp) / "pi.c", Path(tmp) / "pi"
        src.write_text(C_SOURCE)
        subprocess.run([gcc, "-O2", "-o", str(exe), str(src)], check=True)
        runs = [float(subprocess.run([str(exe), str(n), str(scans)], check=True,
                                     capture_output=True, text=True).stdout)
                for _ in range(5)]
    return sorted(runs)[len(runs) // 2]


CASES = [(1000, False, False), (2000, False, False), (2000, True, False),
         (10000, True, False), (500, False, True), (500, True, True), (2000, True, True)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="real time per case")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()
    rows = []
    print(f"{'loops':>6} {'way':<9} {'plants':<6} {'exec p50':>9} {'p99':>9} {'max':>9} "
          f"{'skipped':>8} {'after start-up':>14} {'µs/loop':>8}")
    for n, banked, plants in CASES:
        row = run_case(n, banked, plants, args.seconds)
        rows.append(row)
        print(f"{n:>6} {row['way']:<9} {str(plants):<6} {row['exec_p50_ms']:>7.2f}ms "
              f"{row['exec_p99_ms']:>7.2f}ms {row['exec_max_ms']:>7.2f}ms "
              f"{row['skipped_pct']:>7.2f}% {row['skipped_after_start_pct']:>13.2f}% "
              f"{row['us_per_loop']:>8.3f}")
    ref = compiled_pi_ns()
    print(f"compiled PI (gcc -O2, 2,000 loops): "
          f"{'no gcc' if ref is None else f'{ref:.2f} ns per loop'}")
    target = next(r for r in rows if r["loops"] == 2000 and r["way"] == "pid_bank"
                  and not r["plants"])
    met = target["exec_p99_ms"] <= 8.0 and target["skipped_pct"] <= 1.0
    steady = target["exec_p99_ms"] <= 8.0 and target["skipped_after_start_pct"] <= 1.0
    print(f"target 2,000 PI loops: exec p99 {target['exec_p99_ms']:.2f} ms (<= 8), skipped "
          f"{target['skipped_pct']:.2f} % of all slots, "
          f"{target['skipped_after_start_pct']:.2f} % after the start-up (<= 1): "
          f"{'met' if met else 'met after the start-up' if steady else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"benchmark": "loop_bank", "date": time.strftime("%Y-%m-%d"), "seconds": args.seconds,
             "cases": rows, "compiled_pi_ns_per_loop": ref}, indent=1) + "\n")


if __name__ == "__main__":
    main()
