"""Verdict accuracy of ``softplc audit`` on simulated loops with known faults.

Loops are built by :func:`identification.audit.simulate.make_case` (PI on FOTD/SOTD
processes from plant_sim: good, aggressive and sluggish tunings, a Choudhury sticky valve,
saturation, an oscillating load, measurement noise, with and without setpoint steps); the
label is how a loop was built. Disjoint seed sets: ``--seeds tune`` (1000 + k),
``tune2`` (2000 + k), ``tune3`` (3000 + k), ``tune4`` (4000 + k), ``tune5`` (16000 + k),
``tune6`` (17000 + k), ``tune7`` (19000 + k) and ``tune8`` (20000 + k) are the ones the
methods' thresholds (:class:`identification.audit.verdict.Thresholds`) and rules were
chosen on; ``test10`` (21000 + k, 30 per class) and ``test11`` (22000 + k, 100 per
class) are the held-out sets the accuracy is reported on, ``test9`` (18000 + k),
``test8`` (15000 + k), ``test7`` (14000 + k),
``test6`` (13000 + k), ``test5`` (12000 + k), ``test4`` (11000 + k), ``test`` (8000 + k),
``test2`` (9000 + k) and ``test3`` (10000 + k) held-out sets of earlier versions of the
methods, ``test0`` (5000 + k) of the first (see the benchmark section). ``--labels`` and
``--start`` build only some classes from a later k (``--labels ok --start 30`` for more
good loops); ``--rows`` writes every record's row with its indices.

Prints the confusion table, the accuracy overall and per class, the well-tuned loops
flagged, and the true-process M_s of every suggested PI; ``--json`` writes them.

    python benchmarks/audit_accuracy.py --per-class 30 --seeds test10 --jobs 2 \
        --json benchmarks/results/audit_accuracy.json
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from identification.audit.simulate import LABELS, make_case, simulate_loop
from identification.audit.verdict import audit_loop
from identification.tuning import sensitivity_peak

BASES = {"tune": 1000, "tune2": 2000, "tune3": 3000, "tune4": 4000, "test0": 5000, "test": 8000,
         "test2": 9000, "test3": 10000, "test4": 11000, "test5": 12000, "test6": 13000,
         "test7": 14000, "test8": 15000, "tune5": 16000, "tune6": 17000, "test9": 18000,
         "tune7": 19000, "tune8": 20000, "test10": 21000, "test11": 22000}


def one(job: tuple[str, int]) -> dict[str, Any]:
    label, seed = job
    case = make_case(label, seed)
    rec = simulate_loop(case)
    t0 = time.perf_counter()
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"], cv_limits=case.cv_limits)
    took = time.perf_counter() - t0
    sug = res.get("suggested") or {}
    ms_true = (sensitivity_peak(case.process(), sug["K"], sug["Ti"])
               if "K" in sug else None)
    return {"label": label, "seed": seed, "verdict": res["verdict"], "reason": res["reason"],
            "ms_true": ms_true, "ms_worst": sug.get("Ms_worst"), "seconds": took,
            "steps": len(case.sp_steps), "indices": res.get("indices")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-class", type=int, default=30)
    ap.add_argument("--seeds", choices=tuple(BASES), default="test")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json")
    ap.add_argument("--show-wrong", action="store_true")
    ap.add_argument("--labels", nargs="+", choices=LABELS, default=list(LABELS),
                    help="build only these classes")
    ap.add_argument("--start", type=int, default=0, help="first k of the seeds (base + k)")
    ap.add_argument("--rows", help="write every record's row (with its indices) here")
    args = ap.parse_args()
    base = BASES[args.seeds] + args.start
    jobs = [(lab, base + k) for lab in args.labels for k in range(args.per_class)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, jobs, chunksize=4))
    wall = time.perf_counter() - t0
    conf = {a: {b: 0 for b in LABELS} for a in LABELS}
    for r in rows:
        conf[r["label"]][r["verdict"]] += 1
    print(f"confusion (rows: built as, columns: verdict), {args.seeds} seeds, "
          f"{args.per_class} per class")
    print(f"{'':13}" + "".join(f"{b[:11]:>12}" for b in LABELS))
    for a in LABELS:
        print(f"{a:13}" + "".join(f"{conf[a][b]:12d}" for b in LABELS))
    per = {a: conf[a][a] / max(1, sum(conf[a].values())) for a in LABELS}
    overall = sum(conf[a][a] for a in LABELS) / len(rows)
    print("accuracy: overall %.1f %%; " % (100 * overall)
          + ", ".join(f"{a} {100 * v:.0f} %" for a, v in per.items()))
    flagged = sum(conf["ok"][b] for b in LABELS if b != "ok")
    print(f"well-tuned loops flagged: {flagged} of {sum(conf['ok'].values())}")
    ms = [r["ms_true"] for r in rows if r["ms_true"] is not None]
    print(f"suggested PIs: {len(ms)}, M_s on the true process: max "
          f"{max(ms) if ms else float('nan'):.2f}, median "
          f"{float(np.median(ms)) if ms else float('nan'):.2f}, above 1.6: "
          f"{sum(m > 1.6 for m in ms)}")
    secs = [r["seconds"] for r in rows]
    print(f"audit time per 4 h record: median {np.median(secs):.2f} s; wall {wall:.0f} s")
    if args.show_wrong:
        for r in rows:
            if r["verdict"] != r["label"]:
                print(f"  {r['label']:12} seed {r['seed']}: {r['verdict']}: {r['reason']}")
    if args.rows:
        with open(args.rows, "w") as fh:
            json.dump(rows, fh, default=float)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"date": time.strftime("%Y-%m-%d"), "seeds": args.seeds,
                       "per_class": args.per_class, "confusion": conf,
                       "accuracy": overall, "per_class_accuracy": per,
                       "ok_flagged": flagged, "suggested": len(ms),
                       "ms_true_max": max(ms) if ms else None,
                       "ms_true_above_1_6": sum(m > 1.6 for m in ms),
                       "median_seconds": float(np.median(secs))}, fh, indent=1)


if __name__ == "__main__":
    main()
