"""Calibration of the identification's 95 % nu-gap bound over the batch.

For every case (batch process x design x seed, sigma = 0.01, the experiment made by the
product's Autotuner, ``identification_accuracy.autotuner_experiment``) the product's
``identify`` reports, for its chosen model, the bound and its two parts
(``identification.uncertainty``): the variance part q (the 95 % quantile of the chordal
nu-gap of models sampled from the linearised covariance) and the structure part
c max(0, 1 - (1 + tau)/f) s (f >= 1 the residual's long-run variance factor, tau its
standard error for a white residual times z, s the chordal scale of a relative error).
This script prints, per seed and design and pooled over the seeds, against the true
chordal nu-gap of the chosen model:

* coverage: the share of cases with the true nu-gap <= the bound (target >= 90 %), and
  "informative": median bound / median true nu-gap (target <= 3);
* the same for the variance part alone and for the oracle max(q, true nu-gap) - the
  smallest bound that is at least the variance quantile and always covers: when its ratio
  exceeds 3, no bound that keeps the 95 % variance quantile can meet both targets;
* a sweep of the structure constants (z, c), the pair calibrated on the ``--calibrate``
  seed (among the pairs whose coverage there reaches the 90 % target, the one with the
  smallest ratio; none reaching it: the largest coverage) and checked on the other seeds.
  The truth is used here only, never inside the product.

Every seed shares one noise sequence over all processes (``default_rng(seed)`` per
experiment), so a seed is one noise realisation: the figures move together by seed.

    python benchmarks/identification_calibration.py [--processes all|1,7,...] [--seeds 0,1,2]
        [--designs Rel2Ch2,Rel2Ch0,Rel3Ch0] [--calibrate 1] [--cache DIR] [--jobs 1]
        [--json OUT] [--rows IN]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

SWEEP = (0.0, 0.05, 0.10, 0.15, 0.20, 0.30, 0.50, 1.0)  # c
SWEEP_Z = (0.0, 0.5, 1.0, 1.5, 2.0)  # z: tau in units of the white residual's sd of f
COVERAGE_TARGET = 0.90
RATIO_TARGET = 3.0


def one_case(args: tuple[int, str, int, str | None]) -> dict[str, Any]:
    """The chosen model's true nu-gap and the parts of its bound on one case."""
    index, design, seed, cache = args
    from identification_peers import record

    from identification.identify import identify

    exp = record(index, design, seed, cache)
    res = identify(exp, true_model=exp["true_model"], with_bode=False)
    best = res["best"]
    m = res["models"][best]
    u = m["uncertainty"]
    return {"process": index, "design": design, "seed": seed, "best": best,
            "nugap": m["nugap"], "bound": u["nugap_bound"],
            "variance_part": u["variance_part"], "structure_part": u["structure_part"],
            "inflation": u["inflation"], "white_tolerance": u["white_tolerance"],
            "chordal_scale": u["chordal_scale"],
            "fotd_nugap": res["models"]["fotd"]["nugap"],
            "critically_damped": bool(best == "sotd" and m.get("damping", {})
                                      .get("critically_damped", False))}


def figures(rows: list[dict[str, Any]], c: float | None = None,
            z: float | None = None) -> dict[str, float]:
    """Coverage and median ratio of the bound (with structure constants ``c`` and ``z``,
    or as reported when None), of the variance part alone and of the oracle."""
    from identification.uncertainty import Z_WHITE

    nu = np.array([r["nugap"] for r in rows])
    q = np.array([r["variance_part"] for r in rows])
    if c is None:
        b = np.array([r["bound"] for r in rows])
    else:
        f = np.array([r["inflation"] for r in rows])
        tau = np.array([r["white_tolerance"] for r in rows]) * (
            (Z_WHITE if z is None else z) / Z_WHITE if Z_WHITE else 0.0)
        s = np.array([r["chordal_scale"] for r in rows])
        b = np.minimum(1.0, q + c * np.maximum(0.0, 1.0 - (1.0 + tau) / f) * s)
    med = float(np.median(nu))
    oracle = np.maximum(q, nu)
    return {"cases": len(rows), "median_nugap": med,
            "coverage": float(np.mean(nu <= b)), "median_bound": float(np.median(b)),
            "ratio": float(np.median(b) / med) if med > 0 else float("inf"),
            "variance_coverage": float(np.mean(nu <= q)),
            "variance_ratio": float(np.median(q) / med) if med > 0 else float("inf"),
            "oracle_ratio": float(np.median(oracle) / med) if med > 0 else float("inf")}


def calibrate(rows: list[dict[str, Any]]) -> tuple[float, float]:
    """(z, c): among the swept pairs whose coverage reaches ``COVERAGE_TARGET``, the one
    with the smallest median ratio (ties: the larger coverage); when none reaches it, the
    pair with the largest coverage."""
    fg = {(z, c): figures(rows, c, z) for z in SWEEP_Z for c in SWEEP}
    ok = [k for k, v in fg.items() if v["coverage"] >= COVERAGE_TARGET]
    if not ok:
        return max(fg, key=lambda k: (fg[k]["coverage"], -fg[k]["ratio"]))
    return min(ok, key=lambda k: (fg[k]["ratio"], -fg[k]["coverage"]))


def report(rows: list[dict[str, Any]], calib_seed: int) -> dict[str, Any]:
    out: dict[str, Any] = {"per_seed": {}, "sweep": {}}
    seeds = sorted({r["seed"] for r in rows})
    designs = sorted({r["design"] for r in rows})
    print("as reported (the product's STRUCTURE constant):")
    print("  seed design     cases  coverage  median bound / true = ratio   "
          "variance part: cov, ratio   oracle ratio")
    for s in [*seeds, -1] if len(seeds) > 1 else seeds:
        for d in [*designs, "all"]:
            rs = [r for r in rows if (s == -1 or r["seed"] == s)
                  and (d == "all" or r["design"] == d)]
            if not rs:
                continue
            fg = figures(rs)
            out["per_seed"][f"{s if s >= 0 else 'pooled'}/{d}"] = fg
            tag = s if s >= 0 else "all"
            print(f"  {tag:>4} {d:9s} {fg['cases']:6d}   {100 * fg['coverage']:5.1f} %   "
                  f"{fg['median_bound']:.4f} / {fg['median_nugap']:.4f} = {fg['ratio']:.2f}"
                  f"        {100 * fg['variance_coverage']:5.1f} %, {fg['variance_ratio']:.2f}"
                  f"            {fg['oracle_ratio']:.2f}")
    print("structure constants (z, c) in q + c max(0, 1 - (1 + z sd_f)/f) s: coverage % / "
          "ratio per seed, pooled")
    groups = [(str(s), [r for r in rows if r["seed"] == s]) for s in seeds]
    if len(seeds) > 1:
        groups.append(("pooled", rows))
    for z in SWEEP_Z:
        for c in SWEEP:
            line = []
            for name, rs in groups:
                fg = figures(rs, c, z)
                out["sweep"][f"{z}/{c}/{name}"] = fg
                line.append(f"{name}: {100 * fg['coverage']:5.1f} / {fg['ratio']:.2f}")
            print(f"  z = {z:3.1f} c = {c:4.2f}   " + "   ".join(line))
    cal = [r for r in rows if r["seed"] == calib_seed]
    if cal:
        z, c = calibrate(cal)
        out["calibrated"] = {"seed": calib_seed, "z": z, "c": c}
        print(f"calibrated on seed {calib_seed}: z = {z:g}, c = {c:g} (the smallest ratio "
              f"with coverage >= {100 * COVERAGE_TARGET:.0f} %); check:")
        for name, rs in groups:
            fg = figures(rs, c, z)
            tag = ("calibration" if name == str(calib_seed) else
                   "all seeds" if name == "pooled" else "check")
            ok = (fg["coverage"] >= COVERAGE_TARGET, fg["ratio"] <= RATIO_TARGET)
            print(f"  {'seed ' + name if name != 'pooled' else name} ({tag}): coverage "
                  f"{100 * fg['coverage']:.1f} % ({'met' if ok[0] else 'NOT met'}), ratio "
                  f"{fg['ratio']:.2f} ({'met' if ok[1] else 'NOT met'})")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", default="all")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--designs", default="Rel2Ch2,Rel2Ch0,Rel3Ch0")
    ap.add_argument("--calibrate", type=int, default=1, help="the calibration seed")
    ap.add_argument("--cache", default=None, help="directory to keep/reuse the records")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", metavar="OUT", help="write the rows and figures")
    ap.add_argument("--rows", metavar="IN", help="re-analyse the rows of an earlier --json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.rows:
        rows = json.loads(Path(args.rows).read_text())["rows"]
    else:
        if args.processes == "all":
            from plant_sim.batch import amigo_batch

            procs = list(range(1, len(amigo_batch()) + 1))
        else:
            procs = [int(p) for p in args.processes.split(",")]
        cases = [(p, d, int(s), args.cache) for s in args.seeds.split(",")
                 for d in args.designs.split(",") for p in procs]
        if args.jobs > 1:
            with ProcessPoolExecutor(args.jobs) as pool:
                rows = list(pool.map(one_case, cases))
        else:
            rows = [one_case(c) for c in cases]
    print(f"nu-gap bound calibration: {len(rows)} cases, sigma 0.01, "
          f"{time.perf_counter() - t0:.0f} s")
    out = report(rows, args.calibrate)
    if args.json:
        Path(args.json).write_text(json.dumps({"benchmark": "identification_calibration",
                                               "figures": out, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
