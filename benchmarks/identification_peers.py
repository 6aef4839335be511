"""The product's identification beside a naive peer, on the product's own experiments.

The records: ``identification_accuracy.autotuner_experiment`` (the product's
Autotuner driving ``plant_sim``'s batch process, white noise sigma = 0.01 on y, relay +1/-2)
for the processes ``--processes`` (default the 17 of the issue: 1, 7, 13, 21, 28, 34, 41, 48,
55, 62, 70, 80, 90, 100, 110, 120, 130; ``all`` = the whole batch), the designs
``--designs`` and the seeds ``--seeds``.

The naive peer, exactly as the issue describes it: ``scipy.optimize.least_squares`` on the
simulation error of an FOTD (K, T, L) and an SOTD (K, T1, T2, L), one start K = 1, T (T1,
T2) = the relay period, L = 0.05 period, the output offset y0 fixed at the mean of the noise
phase, the response from ``identification.models.simulate``; "naive best" = the lower-MSE
of the two.  The product: ``identify`` with its chosen model (``result["best"]``).

``--peer-gain-start K0`` moves the peer's one gain start from the issue's K = 1 (default) to
K0.  Every batch process has the static gain 1, so the issue's start is the truth's gain;
where a short record cannot identify the gain (a lag far longer than the record, P1 with
T >= 200), a local optimiser started there stays near the truth.  A user's process has no
reason to have gain 1: running the peer from K0 = 0.5 or 2 shows how much of its result is
its start's luck.  The targets are judged against the issue's peer (K = 1).

Printed: the chordal nu-gap (the paper's, max chordal distance) median / p90 / p95 / worst
per design of the product's chosen model, its FOTD, its best-of-three, and the peer's best
of two; the head to head (a difference > 0.005 counts as a win); the share of cases where
the product is within 0.005 of the naive best or better, against the issue's target (>= 97 %
and a lower p90 than the peer), and which cases were lost; the nesting check (SOTD MSE <=
FOTD MSE, SOZTD MSE <= SOTD MSE, relative tolerance 1e-3); the uncertainty calibration
(true nu-gap below the reported 95 % bound) and the times of both.

    python benchmarks/identification_peers.py [--processes 1,7,...|all] [--seeds 0,1]
        [--designs Rel2Ch2,Rel2Ch0] [--cache DIR] [--jobs 1] [--json OUT]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

SUBSET = (1, 7, 13, 21, 28, 34, 41, 48, 55, 62, 70, 80, 90, 100, 110, 120, 130)
WIN = 0.005
TARGET_WITHIN = 97.0  # target: within WIN of the naive best or better on >= 97 % of cases


def record(index: int, design: str, seed: int, cache: str | None) -> dict[str, Any]:
    """The experiment of one case, from the cache directory when it is there."""
    path = Path(cache) / f"p{index}_{design}_s{seed}.pkl" if cache else None
    if path is not None and path.exists():
        with path.open("rb") as fh:
            return pickle.load(fh)
    from identification_accuracy import autotuner_experiment

    exp = autotuner_experiment(index, design, seed)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            pickle.dump(exp, fh)
    return exp


def naive_peer(exp: dict[str, Any], k0: float = 1.0) -> dict[str, Any]:
    """The issue's naive fit: FOTD and SOTD by least_squares from one start (module doc);
    ``k0``: the gain start (the issue's 1.0)."""
    from scipy.optimize import least_squares

    from identification.models import Model, simulate

    t = np.asarray(exp["t"], dtype=float)
    u = np.asarray(exp["u"], dtype=float)
    y = np.asarray(exp["y"], dtype=float)
    h = float(exp["meta"]["h"])
    period = float(exp["meta"]["t_period"])
    phase = np.asarray(exp.get("phase", []), dtype=str)
    noise = phase == "NOISE"
    y0 = float(np.mean(y[noise])) if noise.any() else float(y[0])
    del t

    def model(kind: str, p: np.ndarray) -> Model:
        if kind == "fotd":
            K, T, L = p
            return Model((K / T,), (1.0, 1.0 / T), max(L, 0.0), "fotd")
        K, T1, T2, L = p
        return Model((K / (T1 * T2),), (1.0, (T1 + T2) / (T1 * T2), 1.0 / (T1 * T2)),
                     max(L, 0.0), "sotd")

    out: dict[str, Any] = {}
    for kind, p0 in (("fotd", [k0, period, 0.05 * period]),
                     ("sotd", [k0, period, period, 0.05 * period])):
        lb = [-np.inf] + [1e-6] * (len(p0) - 2) + [0.0]

        def res(p: np.ndarray, kind: str = kind) -> np.ndarray:
            return y0 + simulate(model(kind, p), u, h) - y

        t0 = time.perf_counter()
        sol = least_squares(res, p0, bounds=(lb, np.inf))
        out[kind] = {"model": model(kind, sol.x), "mse": float(np.mean(sol.fun ** 2)),
                     "time": time.perf_counter() - t0}
    out["best"] = min(("fotd", "sotd"), key=lambda k: out[k]["mse"])
    return out


def one_case(args: tuple[int, str, int, str | None] | tuple[int, str, int, str | None, float]
             ) -> dict[str, Any]:
    """Product and peer on one case; nu-gaps to the truth (optional 5th item: the peer's
    gain start, default 1.0)."""
    index, design, seed, cache = args[:4]
    k0 = float(args[4]) if len(args) > 4 else 1.0
    from identification.identify import as_model, identify
    from identification.metrics import chordal_nugap

    exp = record(index, design, seed, cache)
    truth = as_model(exp["true_model"])
    assert truth is not None
    t0 = time.perf_counter()
    res = identify(exp, with_bode=False)
    t_product = time.perf_counter() - t0
    from identification.models import Model

    prod = {}
    for kind, m in res["models"].items():
        mod = Model(tuple(m["num"]), tuple(m["den"]), m["delay"], kind)
        prod[kind] = {"nugap": chordal_nugap(mod, truth)[0], "mse": m["mse"],
                      "bound": m.get("uncertainty", {}).get("nugap_bound")}
    t0 = time.perf_counter()
    peer = naive_peer(exp, k0)
    t_peer = time.perf_counter() - t0
    pn = {k: chordal_nugap(peer[k]["model"], truth)[0] for k in ("fotd", "sotd")}
    best = res["best"]
    return {"process": index, "design": design, "seed": seed, "samples": len(exp["t"]),
            "product": prod, "best": best, "best_reason": res.get("best_reason"),
            "certainty": res.get("certainty"),
            "chosen_nugap": prod[best]["nugap"],
            "best_of_three": min(v["nugap"] for v in prod.values()),
            "peer": {k: {"nugap": pn[k], "mse": peer[k]["mse"]} for k in pn},
            "peer_best": peer["best"], "peer_nugap": pn[peer["best"]],
            "time_product": t_product, "time_peer": t_peer, "peer_gain_start": k0}


def stats(v: list[float]) -> str:
    a = np.asarray(v, dtype=float)
    return (f"{np.median(a):.3f} / {np.percentile(a, 90):.3f} / {np.percentile(a, 95):.3f}"
            f" / {a.max():.3f}")


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for design in sorted({r["design"] for r in rows}):
        rs = [r for r in rows if r["design"] == design]
        ch = [r["chosen_nugap"] for r in rs]
        pe = [r["peer_nugap"] for r in rs]
        wins = sum(c < p - WIN for c, p in zip(ch, pe, strict=True))
        losses = sum(p < c - WIN for c, p in zip(ch, pe, strict=True))
        nest = sum(r["product"]["sotd"]["mse"] <= r["product"]["fotd"]["mse"] * (1 + 1e-3)
                   and r["product"]["soztd"]["mse"] <= r["product"]["sotd"]["mse"] * (1 + 1e-3)
                   for r in rs)
        cal = [r for r in rs if r["product"][r["best"]]["bound"] is not None]
        covered = sum(r["chosen_nugap"] <= r["product"][r["best"]]["bound"] for r in cal)
        d = {"cases": len(rs),
             "chosen": [float(np.median(ch)), float(np.percentile(ch, 90)),
                        float(np.percentile(ch, 95)), float(max(ch))],
             "fotd": [float(np.median([r["product"]["fotd"]["nugap"] for r in rs]))],
             "peer": [float(np.median(pe)), float(np.percentile(pe, 90)),
                      float(np.percentile(pe, 95)), float(max(pe))],
             "wins": wins, "losses": losses, "within": len(rs) - losses,
             "nesting_ok": nest, "bound_covers": covered, "bound_cases": len(cal),
             "median_bound": (float(np.median([r["product"][r["best"]]["bound"]
                                               for r in cal])) if cal else None),
             "time_product_median": float(np.median([r["time_product"] for r in rs])),
             "time_peer_median": float(np.median([r["time_peer"] for r in rs]))}
        out[design] = d
        print(f"{design}: {len(rs)} cases   nu-gap median / p90 / p95 / worst")
        print(f"  product, chosen model    {stats(ch)}")
        print(f"  product, best fitted     {stats([r['best_of_three'] for r in rs])}")
        print(f"  product, FOTD            {stats([r['product']['fotd']['nugap'] for r in rs])}")
        print(f"  naive peer, best of two  {stats(pe)}")
        print(f"  head to head (> {WIN}): product {wins}, naive {losses}, ties "
              f"{len(rs) - wins - losses}; within {WIN} or better "
              f"{100 * (len(rs) - losses) / len(rs):.1f} %")
        share = 100 * (len(rs) - losses) / len(rs)
        lower_p90 = float(np.percentile(ch, 90)) < float(np.percentile(pe, 90))
        d["target_met"] = bool(share >= TARGET_WITHIN and lower_p90)
        lost = [f"{r['process']}/s{r['seed']} {r['chosen_nugap']:.3f} vs {r['peer_nugap']:.3f}"
                for r in rs if r["peer_nugap"] < r["chosen_nugap"] - WIN]
        print(f"  target (>= {TARGET_WITHIN:g} % within {WIN}, lower p90): "
              f"{len(rs) - losses}/{len(rs)} = {share:.2f} %, p90 {np.percentile(ch, 90):.3f} vs "
              f"{np.percentile(pe, 90):.3f}: {'met' if d['target_met'] else 'NOT met'}")
        if lost:
            print(f"  lost to the peer (process/seed chosen vs peer): {'; '.join(lost)}")
        print(f"  nesting SOTD<=FOTD, SOZTD<=SOTD (rtol 1e-3): {nest}/{len(rs)}")
        if cal:
            print(f"  95 % nu-gap bound covers the truth: {covered}/{len(cal)} "
                  f"({100 * covered / len(cal):.1f} %), median bound {d['median_bound']:.3f} "
                  f"vs median true {np.median(ch):.3f}")
        cert = [r for r in rs if isinstance(r.get("certainty"), dict)]
        sure = [r for r in cert if r["certainty"].get("certain") is True]
        wrong = [r for r in sure if r["chosen_nugap"] > r["certainty"]["threshold"]]
        d.update(certain=len(sure), certain_cases=len(cert), certain_but_wrong=len(wrong))
        if cert:
            worst = max((r["chosen_nugap"] for r in sure), default=float("nan"))
            print(f"  certain: {len(sure)}/{len(cert)} ({100 * len(sure) / len(cert):.1f} %);"
                  f" certain with a true nu-gap above the threshold: {len(wrong)}"
                  f" {[(r['process'], r['seed']) for r in wrong]}; worst certain {worst:.3f}")
        print(f"  time per case median: product {d['time_product_median']:.3f} s, "
              f"peer {d['time_peer_median']:.3f} s")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", default=",".join(map(str, SUBSET)))
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--designs", default="Rel2Ch2,Rel2Ch0")
    ap.add_argument("--cache", default=None, help="directory to keep/reuse the records")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", metavar="OUT")
    ap.add_argument("--verbose", action="store_true", help="one line per case")
    ap.add_argument("--peer-gain-start", type=float, default=1.0, metavar="K0",
                    help="the naive peer's gain start (the issue's: 1.0, the batch's true gain)")
    args = ap.parse_args()
    if args.processes == "all":
        from plant_sim.batch import amigo_batch

        procs = list(range(1, len(amigo_batch()) + 1))
    else:
        procs = [int(p) for p in args.processes.split(",")]
    cases = [(p, d, int(s), args.cache, args.peer_gain_start) for d in args.designs.split(",")
             for p in procs for s in args.seeds.split(",")]
    t0 = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one_case, cases))
    else:
        rows = [one_case(c) for c in cases]
    def bound(r: dict[str, Any]) -> float:
        b = r["product"][r["best"]]["bound"]
        return float("nan") if b is None else float(b)

    if args.verbose:
        for r in rows:
            p = r["product"]
            print(f"{r['process']:4d} {r['design']} s{r['seed']} best {r['best']:5s} "
                  f"{r['chosen_nugap']:.3f} (fotd {p['fotd']['nugap']:.3f} sotd "
                  f"{p['sotd']['nugap']:.3f} soztd {p['soztd']['nugap']:.3f}"
                  + (f" toztd {p['toztd']['nugap']:.3f}" if "toztd" in p else "") + "; bound "
                  f"{bound(r):.3f})"
                  f"  peer {r['peer_best']} {r['peer_nugap']:.3f}   mse f/s/z "
                  f"{p['fotd']['mse']:.2e} {p['sotd']['mse']:.2e} {p['soztd']['mse']:.2e}")
    print(f"identification vs naive peer: processes {args.processes}, seeds {args.seeds}, "
          f"sigma 0.01, peer gain start {args.peer_gain_start:g}, {len(rows)} cases, "
          f"{time.perf_counter() - t0:.0f} s")
    out = summary(rows)
    if args.json:
        Path(args.json).write_text(json.dumps({"benchmark": "identification_peers",
                                               "summary": out, "cases": rows}, indent=1,
                                              default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
