"""Held-sample check of the record (identification/readers/record.py): false alarms on live
records, detection of frozen tails.

    nice -n 10 python benchmarks/record_check.py [--seeds 2] [--designs Rel2Ch0,Rel2Ch2,Rel3Ch0]
        [--json benchmarks/results/record_check.json]

Records: every process of the AMIGO batch, each design and seed, run in the soft-PLC
(``plc_runtime.apps.batch.run_experiment``, simulated time) with measurement noise σ = 0.01
and without noise; the shipped logs (``tests/data/*.csv``).  Variants of each batch record:

- ``live``: as recorded (floats);
- ``quantised q=kσ``: y rounded to a step q of k = 0.5, 1, 2, 5 noise sigmas (an ADC or a
  fixed-point signal coarser than its noise); noise-free records quantised to q = 0.01;
- ``frozen tail``: the live or quantised record with its last 65 samples held at the 66th
  last value (a module killed mid-experiment: the record the runtime logged).

A false alarm is a live or quantised record that :func:`check_record` flags as held; a
detection a frozen-tail record that it flags.  Prints one line per variant and the totals.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from identification.experiment import Experiment
from identification.readers import read_log
from identification.readers.record import HELD_CODE, check_record, longest_run

FROZEN = 65
NOISE = 0.01
Q_FACTORS = (0.5, 1.0, 2.0, 5.0)
ROOT = Path(__file__).resolve().parents[1]


def _batch_record(index: int, design: str, seed: int, noise: float) -> Experiment | None:
    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import run_experiment

    entry = amigo_batch()[index - 1]
    _, wu = entry.process().ultimate()
    tu = 2 * math.pi / wu
    at = {"design": design, "relay_amplitude": 1.0, "noise_samples": 100,
          "hysteresis_factor": 3.0, "timeout": 200 * tu, "gamma": 2.0}
    try:
        exp, _ = run_experiment(index, entry.h, noise, seed, at, False, 220 * tu)
    except RuntimeError:
        return None
    return Experiment(np.asarray(exp["t"]), np.asarray(exp["u"]), np.asarray(exp["y"]))


def _held(exp: Experiment) -> tuple[bool, int]:
    flags = check_record(exp)
    run = exp.meta.get("held_run") or {}
    return any(f.code == HELD_CODE for f in flags), int(run.get("threshold") or 0)


def _frozen(exp: Experiment) -> Experiment:
    y = exp.y.copy()
    y[-FROZEN:] = y[-FROZEN - 1]
    return Experiment(exp.t, exp.u, y)


def _variants(exp: Experiment, noise: float) -> dict[str, Experiment]:
    out = {"live": exp}
    steps = [(f"quantised q={k:g}σ", k * noise) for k in Q_FACTORS] if noise else \
        [("quantised q=0.01", 0.01)]
    for name, q in steps:
        out[name] = Experiment(exp.t, exp.u, np.round(exp.y / q) * q)
    return out


def run(designs: list[str], seeds: int, indices: list[int]) -> dict[str, Any]:
    stats: dict[str, dict[str, Any]] = {}

    def add(key: str, alarm: bool, threshold: int) -> None:
        s = stats.setdefault(key, {"records": 0, "flagged": 0, "thresholds": []})
        s["records"] += 1
        s["flagged"] += int(alarm)
        if threshold:
            s["thresholds"].append(threshold)

    skipped = 0
    for noise in (NOISE, 0.0):
        label = f"σ={noise:g}"
        for design in designs:
            for seed in range(seeds):
                for index in indices:
                    exp = _batch_record(index, design, seed, noise)
                    if exp is None or exp.samples < FROZEN + 10:
                        skipped += 1
                        continue
                    for name, var in _variants(exp, noise).items():
                        add(f"{label} {name}", *_held(var))
                        add(f"{label} {name} + frozen tail", *_held(_frozen(var)))
    for path in sorted(glob.glob(str(ROOT / "tests" / "data" / "*.csv"))):
        exp = read_log(path, accept=("*",), longest_segment=True)
        add("shipped logs (tests/data)", *_held(exp))
        add("shipped logs (tests/data) + frozen tail", *_held(_frozen(exp)))
    for s in stats.values():
        th = s.pop("thresholds")
        s["rate"] = s["flagged"] / s["records"] if s["records"] else math.nan
        s["threshold_median"] = statistics.median(th) if th else None
    return {"variants": stats, "skipped": skipped, "frozen_samples": FROZEN,
            "designs": designs, "seeds": seeds, "processes": len(indices)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--designs", default="Rel2Ch0,Rel2Ch2,Rel3Ch0")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--indices", help="comma-separated batch indices (default: all)")
    p.add_argument("--json", metavar="OUT")
    args = p.parse_args(argv)
    from plant_sim import amigo_batch

    indices = ([int(i) for i in args.indices.split(",")] if args.indices
               else list(range(1, len(amigo_batch()) + 1)))
    t0 = time.perf_counter()
    res = run(args.designs.split(","), args.seeds, indices)
    res["wall_s"] = time.perf_counter() - t0
    res["date"] = time.strftime("%Y-%m-%d")
    print(f"{'records':44s} {'n':>6s} {'flagged':>8s} {'rate':>8s} {'median L*':>10s}")
    for key, s in res["variants"].items():
        th = s["threshold_median"]
        print(f"{key:44s} {s['records']:6d} {s['flagged']:8d} {s['rate']:8.2%} "
              f"{'-' if th is None else format(th, 'g'):>10s}")
    live = [s for k, s in res["variants"].items() if "frozen" not in k]
    frozen = [s for k, s in res["variants"].items() if "frozen" in k]
    fa = sum(s["flagged"] for s in live)
    n_live = sum(s["records"] for s in live)
    det = sum(s["flagged"] for s in frozen)
    n_frozen = sum(s["records"] for s in frozen)
    res["false_alarms"] = {"flagged": fa, "records": n_live}
    res["detections"] = {"flagged": det, "records": n_frozen}
    print(f"false alarms: {fa} of {n_live} live records; frozen tails ({FROZEN} samples) "
          f"detected: {det} of {n_frozen}; {res['skipped']} experiment(s) skipped; "
          f"{res['wall_s']:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["run", "main", "longest_run"]
