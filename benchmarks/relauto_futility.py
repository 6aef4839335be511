"""Should RelAuto stop where more switches cannot make the answer certain? (issue 11)

RelAuto keeps switching until an answer is certain and confirmed, or to
``auto_max_switches`` (6).  In the 3-seed batch 125 of 399 cases are never certain and run
to the limit, 1.9x the classic tuner's time.  The bound's structure part
(:func:`identification.uncertainty.structure_term`: the coloured share of the residual) does
not shrink with more data of the same kind, so where it alone exceeds the threshold the
answer cannot become certain.  This scores *futility* stops against the RelAuto batch as it
ran:

* ``futility``: at checkpoint k >= 2 the answer is uncertain, the structure part exceeds
  the threshold at k - 1 and at k, and the two answers agree
  (:func:`identification.certainty.checkpoint_agreement`);
* ``futility, now``: the structure part at k only;
* ``at most 3 switches``: ``auto_max_switches = 3`` for comparison.

The checkpoint-k records are prefixes of the Rel3Ch0 record (``relauto_oracle.checkpoint``;
the data before a stop do not depend on the stop); a stop at checkpoint k happens at its
crossing plus the batch's worker latency (``AUTO_LATENCY_SCANS``); a case the rule does not
stop keeps the RelAuto batch's own time and model.  Printed: time / classic (median) and
the chosen nu-gap median / p95 per rule, how many cases change and get worse or better by
more than 0.005; and, for the structure-limited cases run to the limit, what the extra
switches bought.

    python benchmarks/relauto_futility.py RELAUTO_BATCH.json[.gz] [--cache DIR] [--jobs 2]

RELAUTO_BATCH: ``softplc batch --seeds 3 --designs RelAuto --json OUT``'s file (e.g.
``benchmarks/results/batch_relauto_3seeds_session5.json.gz``); ``--cache DIR``: the
Rel3Ch0 records as ``relauto_oracle.py`` keeps them.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import gzip  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from relauto_oracle import checkpoint, rel3_record  # noqa: E402

Checkpoint = dict[str, Any]
Rule = Callable[[Checkpoint, Checkpoint], bool]


def checkpoints(args: tuple[int, int, str | None]) -> dict[str, Any]:
    """Checkpoints 1-3 of one case identified: the chosen model, its true nu-gap, the
    certainty and the bound's structure part."""
    index, seed, cache = args
    from identification.identify import as_model, identify
    from identification.metrics import chordal_nugap

    exp = rel3_record(index, seed, {}, cache)
    truth = as_model(exp["true_model"])
    out: dict[str, Any] = {"process": index, "seed": seed, "ck": []}
    for k in (1, 2, 3):
        rec = {key: v for key, v in checkpoint(exp, k).items() if key != "true_model"}
        try:
            res = identify(rec, with_bode=False)
        except Exception as err:  # noqa: BLE001 - reported, the case is skipped
            out["ck"].append({"k": k, "error": f"{type(err).__name__}: {err}"})
            continue
        best, cert = res["best"], res["certainty"]
        out["ck"].append({
            "k": k, "t_end": float(rec["t"][-1]), "best": best,
            "nugap": float(chordal_nugap(as_model(res["models"][best]), truth)[0]),
            "certain": bool(cert["certain"]), "threshold": float(cert["threshold"]),
            "structure": res["models"][best]["uncertainty"].get("structure_part"),
            "answer": {"best": best, "models": {best: res["models"][best]},
                       "certainty": cert}})
    return out


def structure_limited(c: Checkpoint) -> bool:
    """The structure part alone exceeds the certainty threshold."""
    s = c.get("structure")
    return isinstance(s, float) and s > c["threshold"]


def score(rows: list[dict[str, Any]], batch: dict[tuple[int, int], dict[str, Any]],
          rule: Rule) -> dict[str, Any]:
    """RelAuto's batch with ``rule`` added as a stop (the first of the product's stop and
    the rule's)."""
    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import AUTO_LATENCY_SCANS

    entries = amigo_batch()
    ratio, nus = [], []
    changed = worse = better = 0
    for row in rows:
        r = batch[(row["process"], row["seed"])]
        t, nu = r["experiment_s"], r["nugap"][r["best"]]
        stop = r["auto_checkpoints"] if r["auto_certain"] else 99
        ck = row["ck"]
        for i in (1, 2):  # checkpoints 2 and 3
            if i + 1 >= stop:
                break
            if "error" in ck[i - 1] or "error" in ck[i] or not rule(ck[i - 1], ck[i]):
                continue
            t_new = ck[i]["t_end"] + AUTO_LATENCY_SCANS * entries[row["process"] - 1].h
            nu_new = ck[i]["nugap"]
            changed += 1
            worse += nu_new > nu + 0.005
            better += nu_new < nu - 0.005
            t, nu = t_new, nu_new
            break
        ratio.append(t / r["classic_experiment_s"])
        nus.append(nu)
    return {"ratio": float(np.median(ratio)), "median": float(np.median(nus)),
            "p95": float(np.percentile(nus, 95)), "changed": changed, "worse": worse,
            "better": better}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("relauto_batch", type=Path)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    from identification.certainty import checkpoint_agreement
    from identification.result import IdentifyResult

    opener = gzip.open if a.relauto_batch.suffix == ".gz" else open
    with opener(a.relauto_batch, "rt") as fh:
        records = json.load(fh)["records"]
    batch = {(r["index"], r["seed"]): r for r in records if r["design"] == "RelAuto"}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(a.jobs, 1)) as pool:
        rows = list(pool.map(checkpoints, [(p, s, a.cache) for p, s in sorted(batch)],
                             chunksize=3))
    print(f"{len(rows)} RelAuto cases, checkpoints 1-3 identified in "
          f"{time.perf_counter() - t0:.0f} s")

    def agree(x: Checkpoint, y: Checkpoint) -> bool:
        prev = IdentifyResult.from_dict(x["answer"]).previous_for_next()
        return prev is not None and bool(checkpoint_agreement(prev, y["answer"])["agrees"])

    rules: list[tuple[str, Rule]] = [
        ("RelAuto as it ran", lambda x, y: False),
        ("futility (structure twice, agreeing)",
         lambda x, y: not y["certain"] and structure_limited(x) and structure_limited(y)
         and agree(x, y)),
        ("futility, now (structure at k, agreeing)",
         lambda x, y: not y["certain"] and structure_limited(y) and agree(x, y)),
        ("at most 3 switches", lambda x, y: y["k"] == 3),
    ]
    print(f"{'rule':42s} time/classic  nu-gap median / p95  changed  worse  better")
    for label, rule in rules:
        s = score(rows, batch, rule)
        print(f"{label:42s} {s['ratio']:12.3f}  {s['median']:.4f} / {s['p95']:.3f}"
              f"       {s['changed']:7d}  {s['worse']:5d}  {s['better']:6d}")
    limited = [(row["ck"][2]["nugap"], batch[(row["process"], row["seed"])])
               for row in rows if "error" not in row["ck"][1] and "error" not in row["ck"][2]
               and not batch[(row["process"], row["seed"])]["auto_certain"]
               and structure_limited(row["ck"][1]) and structure_limited(row["ck"][2])]
    if limited:
        at3 = np.array([v for v, _ in limited])
        end = np.array([r["nugap"][r["best"]] for _, r in limited])
        print(f"structure-limited cases run to the switch limit: {len(limited)}; the chosen "
              f"nu-gap at checkpoint 3 median / p95 {np.median(at3):.4f} / "
              f"{np.percentile(at3, 95):.3f}, at the limit {np.median(end):.4f} / "
              f"{np.percentile(end, 95):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
