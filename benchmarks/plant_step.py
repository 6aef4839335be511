"""Per-step cost of LTIProcess.step (orders 1..4, fractional delay) and simulate() throughput.

Usage: ``python benchmarks/plant_step.py [--steps N] [--repeats R] [--json OUT]``.
Prints medians over R repeats (the machine is shared: medians, not minima or means).
Target: ≤ 3 µs per step for order ≤ 4.  Also the SimPlant (noise + load bookkeeping) and
the nonlinear double tank per step, for reference.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from plant_sim import DoubleTank, LTIProcess, make_plant  # noqa: E402

TARGET_US = 3.0


def per_call_us(fn, arg, steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn(arg)
        times.append((time.perf_counter() - t0) / steps * 1e6)
    return statistics.median(times)


def loop_overhead_us(steps: int, repeats: int) -> float:
    return per_call_us(lambda u: None, 0.0, steps, repeats)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    args = ap.parse_args(argv)
    rows = []
    overhead = loop_overhead_us(args.steps, args.repeats)
    for order in (1, 2, 3, 4):
        p = LTIProcess([1.0], np.poly([-1.0] * order), delay=0.37, h=0.1)  # 3 steps + 0.07 s
        us = per_call_us(p.step, 1.0, args.steps, args.repeats)
        n_sim = 100_000
        u = np.random.default_rng(0).normal(size=n_sim)
        sim = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            p.simulate(u)
            sim.append(time.perf_counter() - t0)
        rows.append({"what": f"LTIProcess.step order {order} (delay 3h+0.7h)",
                     "us_per_step": us, "us_per_step_net": us - overhead,
                     "simulate_samples_per_s": n_sim / statistics.median(sim)})
    plant = make_plant({"type": "batch", "index": 41, "noise_sigma": 0.01}, 0.5)
    rows.append({"what": "SimPlant.step batch 41 (noise, loads)",
                 "us_per_step": per_call_us(plant.step, 1.0, args.steps // 2, args.repeats)})
    tank = DoubleTank(h=0.2)
    tank.reset(9.0)
    rows.append({"what": f"DoubleTank.step h=0.2 ({tank.substeps} RK4 substeps)",
                 "us_per_step": per_call_us(tank.step, 9.0, args.steps // 10, args.repeats)})
    print(f"loop overhead {overhead:.3f} µs (included in the figures below)")
    print(f"{'what':48s} {'µs/step':>9s} {'simulate samples/s':>20s}")
    for r in rows:
        sim = r.get("simulate_samples_per_s")
        print(f"{r['what']:48s} {r['us_per_step']:9.3f} "
              f"{(f'{sim:,.0f}' if sim else ''):>20s}")
    worst = max(r["us_per_step"] for r in rows[:4])
    verdict = "met" if worst <= TARGET_US else "NOT met"
    print(f"target ≤ {TARGET_US} µs/step for order ≤ 4: {verdict} (worst {worst:.3f} µs)")
    if args.json:
        Path(args.json).write_text(json.dumps({"target_us": TARGET_US, "loop_overhead_us":
                                               overhead, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
