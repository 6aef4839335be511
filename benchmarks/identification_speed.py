"""Speed of the identification: FOTD + SOTD + SOZTD from one 10,000-sample experiment.

Targets: issue 5, all three models in <= 0.5 s on one core; issue 10, three models with
metrics and tunings ("total") <= 0.10 s on 10,000 samples and <= 5 s on 1,000,000.
The process is pinned to one
CPU and BLAS limited to one thread before numpy loads.  The experiment is batch model 41
(e^{-s}/(1+200s)^2) run by the product's Autotuner (Rel2Ch2, sigma = 0.01, levels +1/-2) at
the sample period that gives at least --samples samples, cut to exactly --samples.
Reported: the median over --repeats of the fit time ("identification": spline + delay-grid
LS + NLopt for the three models) and of the total (plus metrics and all tunings).

    python benchmarks/identification_speed.py [--repeats 7] [--samples 10000] [--json OUT]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import numpy as np
    from identification_accuracy import autotuner_experiment

    from identification.identify import identify

    h = 0.05
    while True:
        exp = autotuner_experiment(41, "Rel2Ch2", seed=0, h=h)
        if len(exp["t"]) >= args.samples:
            break
        h /= 2
    for k in ("t", "u", "y", "yf", "phase"):
        exp[k] = exp[k][: args.samples]
    exp.pop("true_model", None)
    identify(exp, with_bode=False)  # warm-up (imports, caches)
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        r = identify(exp, with_bode=False)
        wall = time.perf_counter() - t0
        runs.append({**r["timing"], "wall": wall,
                     "evaluations": {k: m["evaluations"] for k, m in r["models"].items()}})
    med = {k: statistics.median(run[k] for run in runs) for k in runs[0] if k != "evaluations"}
    print(f"identification speed: {len(exp['t'])} samples (h = {h:g} s), "
          f"{args.repeats} repeats, one core")
    for k, v in med.items():
        print(f"  {k:16s} median {v * 1e3:8.1f} ms")
    print(f"  NLopt cost evaluations: {runs[0]['evaluations']}")
    target = 0.5
    ok = med["identification"] <= target
    print(f"target (issue 5): three models <= {target} s -> median "
          f"{med['identification']:.3f} s ({'met' if ok else 'NOT met'})")
    target10 = 0.10 if args.samples <= 10_000 else 5.0 * args.samples / 1_000_000
    ok10 = med["total"] <= target10
    print(f"target (issue 10): three models with metrics and tunings <= {target10:g} s -> "
          f"median {med['total']:.3f} s ({'met' if ok10 else 'NOT met'})")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "benchmark": "identification_speed", "samples": len(exp["t"]), "h": h,
            "repeats": args.repeats, "median_s": med, "target_s": target, "met": ok,
            "target_total_s_issue10": target10, "met_issue10": ok10,
            "runs": runs, "min_identification_s": float(np.min([r["identification"]
                                                                for r in runs]))}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
