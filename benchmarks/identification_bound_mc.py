"""Monte Carlo check of the nu-gap bound's variance part, per process (issue 10, item 4).

For each of a few batch processes from different families the product's Autotuner runs
the experiment with many noise seeds (``identification_accuracy.autotuner_experiment``,
sigma 0.01; records kept in ``--cache``).  For every record the product identifies the
process; for the chosen model this script computes, for each covariance estimator of
``identification.uncertainty.covariance`` (``plain`` s^2 (J^T J)^-1, ``scalar`` times the
residual's long-run variance factor f - the product's), the predicted
parameter standard errors and the variance part q of the bound (the 95 % quantile of the
chordal nu-gap of sampled models to the estimate), and the true chordal nu-gap.

Per process (the seeds on which the process's most frequent model was chosen) it prints:

* sd ratio: the median predicted standard error / the empirical spread of the estimates
  over the seeds, per parameter (1 = calibrated; the spread is 1.4826 MAD, robust to a
  stray local optimum), summarised as the median over the model's dynamic parameters;
* the true nu-gap's median and 95 % quantile over the seeds;
* per estimator: the median q, the coverage (share of seeds with true nu-gap <= q; 95 %
  if q is calibrated), q's median against the true nu-gap's empirical 95 % quantile
  (1 = calibrated) and the median q / median true nu-gap (the batch target's statistic).

If q is calibrated per process but too wide across the processes of one seed, the excess
is the noise realisation that the seed shares over all processes (read the per-seed
table at the end: median q / median true per seed over the processes).

    python benchmarks/identification_bound_mc.py [--processes 13,30,...] [--seeds 0:20]
        [--designs Rel3Ch0] [--cache DIR] [--jobs 1] [--json OUT] [--rows IN]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

PROCESSES = "13,30,41,44,55,62,86,90,113,130"
METHODS = ("plain", "scalar")


def one_case(args: tuple[int, str, int, str | None]) -> dict[str, Any]:
    """The chosen model's estimate, its predicted standard errors and q per estimator."""
    index, design, seed, cache = args
    from identification_peers import record

    from identification.identify import identify_full
    from identification.uncertainty import covariance, sampled_nugap

    exp = record(index, design, seed, cache)
    ident = identify_full(exp, true_model=exp["true_model"], with_bode=False)
    res, ex = ident.result, ident.experiment
    best = res["best"]
    row: dict[str, Any] = {"process": index, "design": design, "seed": seed, "best": best,
                           "nugap": res["models"][best]["nugap"],
                           "bound": res["models"][best]["uncertainty"]["nugap_bound"],
                           "critically_damped": bool(
                               res["models"].get("sotd", {}).get("damping", {})
                               .get("critically_damped", False)) and best == "sotd"}
    fit = ident.fits[best]
    for method in METHODS:
        u = covariance(fit, ex.t, ex.u, ex.y, ex.h, inflate=method == "scalar")
        row["names"] = u.names
        row["theta"] = [float(v) for v in u.theta]
        row[f"std_{method}"] = [float(v) for v in np.sqrt(np.maximum(np.diag(u.cov), 0))]
        row[f"q_{method}"] = sampled_nugap(best, u, fit.model)
        row["inflation"] = u.inflation
    return row


def _robust_sd(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def per_process(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    keys = sorted({(r["process"], r["design"]) for r in rows})
    for proc, design in keys:
        rs = [r for r in rows if r["process"] == proc and r["design"] == design]
        # the most frequent model with the most frequent parameter set (an offset fixed
        # at the operating point or estimated, drift or initial state or not)
        (kind, _names), _ = Counter((r["best"], tuple(r["names"])) for r in rs).most_common(1)[0]
        rs = [r for r in rs if r["best"] == kind and tuple(r["names"]) == _names]
        nu = np.array([r["nugap"] for r in rs])
        names = rs[0]["names"]
        dyn = [i for i, n in enumerate(names) if n[0] in "abL"]
        theta = np.array([r["theta"] for r in rs])
        emp = np.array([_robust_sd(theta[:, i]) for i in range(theta.shape[1])])
        d: dict[str, Any] = {"process": proc, "design": design, "kind": kind,
                             "seeds": len(rs), "of": len([r for r in rows
                                                          if r["process"] == proc
                                                          and r["design"] == design]),
                             "critically_damped": int(sum(r["critically_damped"] for r in rs)),
                             "median_nugap": float(np.median(nu)),
                             "q95_nugap": float(np.quantile(nu, 0.95)),
                             "median_f": float(np.median([r["inflation"] for r in rs]))}
        for m in METHODS:
            pred = np.median(np.array([r[f"std_{m}"] for r in rs]), axis=0)
            ratio = [float(pred[i] / emp[i]) if emp[i] > 0 else float("nan") for i in dyn]
            q = np.array([r[f"q_{m}"] for r in rs])
            d[m] = {"sd_ratio": dict(zip([names[i] for i in dyn], ratio, strict=True)),
                    "sd_ratio_median": float(np.nanmedian(ratio)),
                    "median_q": float(np.median(q)),
                    "coverage": float(np.mean(nu <= q)),
                    "q_over_true_q95": float(np.median(q) / d["q95_nugap"])
                    if d["q95_nugap"] > 0 else float("nan"),
                    "ratio": float(np.median(q) / np.median(nu))
                    if np.median(nu) > 0 else float("nan")}
        out.append(d)
    return out


def per_seed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Across the processes of one seed (the batch's statistic)."""
    out = []
    for seed in sorted({r["seed"] for r in rows}):
        rs = [r for r in rows if r["seed"] == seed]
        nu = np.median([r["nugap"] for r in rs])
        d = {"seed": seed, "cases": len(rs), "median_nugap": float(nu)}
        for m in METHODS:
            q = np.array([r[f"q_{m}"] for r in rs])
            d[m] = {"coverage": float(np.mean(np.array([r["nugap"] for r in rs]) <= q)),
                    "ratio": float(np.median(q) / nu) if nu > 0 else float("nan")}
        out.append(d)
    return out


def report(rows: list[dict[str, Any]]) -> dict[str, Any]:
    procs = per_process(rows)
    print("per process (seeds where its most frequent model was chosen); sd ratio = median "
          "predicted sd / empirical spread (1.4826 MAD), median over a, L, b")
    print("  proc design  model  seeds crit  f     true nu med / q95    "
          + "   ".join(f"{m:>6s}: sd-ratio  med q  cover  q/q95  q/med" for m in METHODS))
    for d in procs:
        line = (f"  {d['process']:4d} {d['design']:7s} {d['kind']:6s} {d['seeds']:2d}/{d['of']:2d}"
                f" {d['critically_damped']:3d} {d['median_f']:5.2f}  "
                f"{d['median_nugap']:.4f} / {d['q95_nugap']:.4f}")
        for m in METHODS:
            v = d[m]
            line += (f"   {v['sd_ratio_median']:14.2f} {v['median_q']:.4f} "
                     f"{100 * v['coverage']:4.0f} % {v['q_over_true_q95']:5.2f} {v['ratio']:5.2f}")
        print(line)
    for m in METHODS:
        cov = np.median([d[m]["coverage"] for d in procs])
        q95 = np.median([d[m]["q_over_true_q95"] for d in procs])
        sd = np.median([d[m]["sd_ratio_median"] for d in procs])
        print(f"  median over processes, {m:6s}: sd ratio {sd:.2f}, coverage {100 * cov:.0f} %, "
              f"median q / true q95 {q95:.2f}")
    seeds = per_seed(rows)
    print("per seed, over the processes (the batch statistic on these processes):")
    for d in seeds:
        print(f"  seed {d['seed']:3d} ({d['cases']} cases) median true {d['median_nugap']:.4f}  "
              + "  ".join(f"{m}: cover {100 * d[m]['coverage']:3.0f} % ratio "
                          f"{d[m]['ratio']:.2f}" for m in METHODS))
    for m in METHODS:
        r = np.array([d[m]["ratio"] for d in seeds])
        print(f"  {m:6s}: ratio over seeds median {np.median(r):.2f}, "
              f"range {r.min():.2f}-{r.max():.2f}")
    return {"per_process": procs, "per_seed": seeds}


def _seeds(spec: str) -> list[int]:
    if ":" in spec:
        a, b = spec.split(":")
        return list(range(int(a), int(b)))
    return [int(s) for s in spec.split(",")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", default=PROCESSES)
    ap.add_argument("--seeds", default="0:20", help="a,b,c or start:stop")
    ap.add_argument("--designs", default="Rel3Ch0")
    ap.add_argument("--cache", default=None, help="directory to keep/reuse the records")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", metavar="OUT", help="write the rows and figures")
    ap.add_argument("--rows", metavar="IN", help="re-analyse the rows of an earlier --json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.rows:
        rows = json.loads(Path(args.rows).read_text())["rows"]
    else:
        cases = [(int(p), d, s, args.cache) for p in args.processes.split(",")
                 for d in args.designs.split(",") for s in _seeds(args.seeds)]
        if args.jobs > 1:
            with ProcessPoolExecutor(args.jobs) as pool:
                rows = list(pool.map(one_case, cases))
        else:
            rows = [one_case(c) for c in cases]
    print(f"nu-gap bound Monte Carlo: {len(rows)} cases, sigma 0.01, "
          f"{time.perf_counter() - t0:.0f} s")
    if args.json:  # the rows first: a report can be redone from them (--rows)
        Path(args.json).write_text(json.dumps({"benchmark": "identification_bound_mc",
                                               "rows": rows}, indent=1))
    out = report(rows)
    if args.json:
        Path(args.json).write_text(json.dumps({"benchmark": "identification_bound_mc",
                                               "figures": out, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
