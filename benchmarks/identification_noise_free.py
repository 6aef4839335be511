"""What the least-squares criterion can reach on the product's records: the noise taken out.

Issue 10.  Each record of ``identification_peers.py`` (the product's Autotuner on a batch
process, sigma = 0.01; from ``--cache`` when it is there) is kept as it is - the same u,
the same meta (sigma_eta, hysteresis, switch times) - except that y is replaced by the true
process's exact response to the recorded u (``identification.models.simulate``, ZOH: the
plant simulator's own discretisation; on the noisy record y minus this response has the
standard deviation of the added noise, 0.0100).  The product's ``identify`` and the naive
peer of ``identification_peers.py`` then fit a record that carries no noise at all.

What is left of the nu-gap is the criterion's, not the noise's: the model that fits the
record best in the least-squares sense is not the model nearest the process in the chordal
metric when the process is not in the model set (P3-P5, P8, P9 are third order and more).
The model floor (``model_floor.py``: the minimax-chordal model of each structure fitted to
the true process, no record at all) is printed beside it: the distance between the two is
what no better optimiser, start or model choice can recover - only a different criterion.

Printed per design: the chordal nu-gap median / p95 / worst of the product's chosen model
and of its best of three, the FOTD median, the peer's best of two, all on the noise-free
records; the same figures of the noisy records (the product's, for comparison); the floor;
and the count of cases above the issue's p95 limit.

    python benchmarks/identification_noise_free.py [--processes all] [--seeds 0,1,2]
        [--designs Rel2Ch2,Rel2Ch0,Rel3Ch0] [--cache DIR] [--floor FLOOR.json] [--jobs 2]
        [--json OUT]

``--floor``: the JSON of ``model_floor.py`` (default: the stored
``benchmarks/results/model_floor_session4.json``; computing it takes minutes).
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from identification_peers import SUBSET, naive_peer, record  # noqa: E402

HERE = Path(__file__).resolve().parent
FLOOR_DEFAULT = HERE / "results" / "model_floor_session4.json"
P95_LIMIT = {"Rel2Ch2": 0.04, "Rel2Ch0": 0.08, "Rel3Ch0": 0.08}  # issue 10's targets


def one_case(args: tuple[int, str, int, str | None]) -> dict[str, Any]:
    """Product and peer on one record, noisy and noise-free; nu-gaps to the truth."""
    index, design, seed, cache = args
    from identification.identify import as_model, identify
    from identification.metrics import chordal_nugap
    from identification.models import simulate

    exp = record(index, design, seed, cache)
    truth = as_model(exp["true_model"])
    assert truth is not None
    u = np.asarray(exp["u"], dtype=float)
    clean = simulate(truth, u, float(exp["meta"]["h"]))
    row: dict[str, Any] = {"process": index, "design": design, "seed": seed,
                           "added_noise_std": float(np.std(np.asarray(exp["y"]) - clean))}
    for name, y in (("noisy", exp["y"]), ("noise_free", list(clean))):
        ex = dict(exp, y=list(y))
        try:
            res = identify(ex, with_bode=False)
        except Exception as err:  # noqa: BLE001 - reported, counted
            row[name] = {"error": f"{type(err).__name__}: {err}"}
            continue
        nu = {k: float(chordal_nugap(as_model(m), truth)[0]) for k, m in res["models"].items()}
        peer = naive_peer(ex)
        row[name] = {"best": res["best"], "nugap": nu, "chosen": nu[res["best"]],
                     "best_of_three": min(nu.values()),
                     "peer": float(chordal_nugap(peer[peer["best"]]["model"], truth)[0])}
    return row


def _q(v: list[float]) -> str:
    a = np.asarray(v, dtype=float)
    return f"{np.median(a):.4f} / {np.percentile(a, 95):.3f} / {a.max():.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--processes", default="all", help="comma list or 'all' (default)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--designs", default="Rel2Ch2,Rel2Ch0,Rel3Ch0")
    ap.add_argument("--cache", default=None, help="record cache directory (read, filled)")
    ap.add_argument("--floor", type=Path, default=FLOOR_DEFAULT)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    procs = (list(range(1, 134)) if a.processes == "all" else
             list(SUBSET) if a.processes == "subset" else
             [int(v) for v in a.processes.split(",")])
    seeds = [int(v) for v in a.seeds.split(",")]
    designs = a.designs.split(",")
    jobs = [(p, d, s, a.cache) for d in designs for p in procs for s in seeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(a.jobs, 1)) as pool:
        rows = list(pool.map(one_case, jobs, chunksize=4))
    wall = time.perf_counter() - t0
    floor = {int(r["process"]): r for r in json.loads(a.floor.read_text())["rows"]}

    print(f"{len(rows)} records ({len(procs)} processes x {len(designs)} designs x "
          f"{len(seeds)} seeds), {wall:.0f} s wall; noise removed: y = the truth's exact "
          f"response to the recorded u (added noise's std on the records: median "
          f"{np.median([r['added_noise_std'] for r in rows]):.4f})")
    errors = [(r["process"], r["design"], r["seed"], r[k]["error"]) for r in rows
              for k in ("noisy", "noise_free") if "error" in r[k]]
    print(f"identification errors: {len(errors)} {errors[:5]}")
    print("chordal nu-gap to the truth, median / p95 / worst")
    summary: dict[str, Any] = {}
    for d in designs:
        rs = [r for r in rows if r["design"] == d and "error" not in r["noisy"]
              and "error" not in r["noise_free"]]
        fl_best = [floor[r["process"]]["best"] for r in rs]
        s = {k: {f: [r[k][f] for r in rs] for f in ("chosen", "best_of_three", "peer")}
             for k in ("noisy", "noise_free")}
        fotd = [r["noise_free"]["nugap"]["fotd"] for r in rs]
        lim = P95_LIMIT.get(d)
        above = sum(v > lim for v in s["noise_free"]["chosen"]) if lim else 0
        print(f"{d} ({len(rs)} records)")
        for k in ("noisy", "noise_free"):
            print(f"  {k:<10} product chosen {_q(s[k]['chosen'])}   best of three "
                  f"{_q(s[k]['best_of_three'])}   naive peer {_q(s[k]['peer'])}")
        print(f"  noise_free FOTD median {np.median(fotd):.4f} (floor "
              f"{np.median([floor[r['process']]['fotd'] for r in rs]):.4f});  model floor, "
              f"best of three {_q(fl_best)}")
        if lim:
            p95 = float(np.percentile(s["noise_free"]["chosen"], 95))
            reach = "within" if p95 <= lim else "BEYOND"
            print(f"  issue 10's p95 limit {lim}: noise-free chosen p95 {p95:.3f}, {above} "
                  f"records above it -> the limit is {reach} the least-squares criterion's "
                  "reach on these records")
        summary[d] = {k: {f: [float(np.median(v)), float(np.percentile(v, 95)), float(max(v))]
                          for f, v in s[k].items()} for k in s}
        summary[d]["floor_best"] = [float(np.median(fl_best)), float(np.percentile(fl_best, 95)),
                                    float(max(fl_best))]
    if a.json:
        a.json.write_text(json.dumps({"benchmark": "identification_noise_free",
                                      "summary": summary, "rows": rows}, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
