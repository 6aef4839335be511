"""Per-call cost of the function blocks (the batch runs millions of scans).

    python benchmarks/fb_speed.py [--json OUT]

Prints the median over repeats of µs per call for the PID, standard blocks and the
autotuner sequencer in its relay phase.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from function_blocks.pid import PID  # noqa: E402
from function_blocks.standard import CTU, R_TRIG, TON  # noqa: E402


def median_us(fn, n: int = 20000, reps: int = 7) -> float:
    out = []
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        fn(n)
        out.append((time.perf_counter_ns() - t0) / n / 1e3)
    return statistics.median(out)


def pid_call(n: int) -> None:
    c = PID(K=2.0, Ti=4.0, Td=1.0, u_min=-10, u_max=10, rate_limit=5.0)
    y = 0.0
    for _ in range(n):
        c(0.01, r=1.0, y=y)
        y += 0.001 * (c.u - y)


def ton_call(n: int) -> None:
    t = TON(PT=1.0)
    for _ in range(n):
        t(0.01, IN=True)


def rtrig_call(n: int) -> None:
    t = R_TRIG()
    for k in range(n):
        t(0.01, CLK=k & 1)


def ctu_call(n: int) -> None:
    t = CTU(PV=100)
    for k in range(n):
        t(0.01, CU=k & 1)


def autotuner_call(n: int) -> None:
    from function_blocks.autotuner import Autotuner

    at = Autotuner(design="Rel3Ch2", noise_samples=50)
    y = 0.0
    for k in range(n):
        at(0.01, start=k == 0, y=y, u0=0.0)
        y += 0.02 * (at.u - y)
        if at.done or at.aborted:
            at(0.01, start=False, y=y, u0=0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = {"pid_us": median_us(pid_call), "ton_us": median_us(ton_call),
            "r_trig_us": median_us(rtrig_call), "ctu_us": median_us(ctu_call),
            "autotuner_us": median_us(autotuner_call, n=5000)}
    for name, value in rows.items():
        print(f"{name:16s} {value:6.2f} µs/call")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
