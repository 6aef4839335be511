"""How short can any "stop when certain" rule make the experiment? RelAuto's checkpoints.

Issue 11's target for the auto-stop design: experiment time <= 0.60 of the classic tuner's
(median) with the chosen model's nu-gap median <= 0.01 and p95 <= 0.08.  RelAuto's record
at checkpoint K (the relay's crossing K + 1) is a prefix of a longer relay record: the data
before a stop do not depend on the stop.  So the Rel3Ch0 record of the batch protocol
(``plc_runtime.apps.batch.run_experiment``, sigma = 0.01) cut at its switch 2 / switch 3 /
end is RelAuto's checkpoint-1 / 2 / 3 record; each is identified as the worker would
(checked: on the 271 cases of the session-4 RelAuto batch that stopped at checkpoint 2 or 3
the chosen model's nu-gap is the same to 2e-6).

Then any stop rule can be scored without running RelAuto again:

* ``product``: RelAuto's rule - the first checkpoint whose answer is certain and agrees
  with the previous answer (``identification.certainty.checkpoint_agreement``);
* ``certain``: the first certain answer, without the confirmation;
* ``oracle <= q``: the first checkpoint whose chosen model is within q of the TRUE process
  - a rule no real stop can beat, since it knows the answer.

A case that no rule stops by checkpoint 3 is counted at checkpoint 3's time (RelAuto runs
on to ``auto_max_switches`` = 6, so its true time is longer), and the worker's answer
latency is not added: both favour the rules, so the times are lower bounds.

Printed: per checkpoint the time / classic (median), the chosen model's nu-gap median /
p95, the bound's coverage and the share of certain answers; per rule the time / classic
and the nu-gap median / p95; and whether any rule reaches the issue's target.

    python benchmarks/relauto_oracle.py [--processes all] [--seeds 0,1,2] [--set x=0.03 ...]
        [--cache DIR] [--jobs 2] [--json OUT]

``--cache DIR``: Rel3Ch0 records as ``p{index}_Rel3Ch0_s{seed}.pkl`` (the layout of
``identification_peers.py``'s cache; read, and filled when missing - use an empty
directory with ``--set``).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pickle  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plc_runtime.apps.batch import parse_overrides  # noqa: E402

TARGET = {"ratio": 0.60, "median": 0.01, "p95": 0.08}  # issue 11, the auto-stop design
ORACLE_Q = (0.005, 0.01, 0.02, 0.04, 0.08)
SERIES = ("t", "u", "y", "yf", "phase")


def _base(index: int) -> tuple[Any, float, dict[str, Any]]:
    from plant_sim import amigo_batch

    entry = amigo_batch()[index - 1]
    tu = 2 * math.pi / entry.process().ultimate()[1]
    return entry, tu, {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
                       "timeout": 200 * tu, "gamma": 2.0}


def rel3_record(index: int, seed: int, overrides: dict[str, Any],
                cache: str | None) -> dict[str, Any]:
    """The Rel3Ch0 record of the batch protocol (from the cache when it is there)."""
    path = Path(cache) / f"p{index}_Rel3Ch0_s{seed}.pkl" if cache else None
    if path is not None and path.exists():
        with path.open("rb") as fh:
            return pickle.load(fh)
    from plc_runtime.apps.batch import run_experiment

    entry, tu, params = _base(index)
    exp, _ = run_experiment(index, entry.h, 0.01, seed,
                            {**params, "design": "Rel3Ch0", **overrides},
                            classic=False, max_time=220 * tu)
    exp = {k: (list(v) if k in SERIES else v) for k, v in exp.items()}
    exp["true_model"] = [list(entry.num), list(entry.den), entry.delay]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            pickle.dump(exp, fh)
    return exp


def checkpoint(exp: dict[str, Any], k: int) -> dict[str, Any]:
    """RelAuto's checkpoint-k record cut from a Rel3Ch0 record (k = 1, 2; 3 is the whole
    record): samples up to switch k + 1, meta as the sequencer writes it there."""
    sw = list(exp["meta"]["switch_times"])
    if k >= len(sw):
        return exp
    t_end = float(sw[k])
    n = int(np.searchsorted(np.asarray(exp["t"], dtype=float), t_end + 1e-9, side="right"))
    cut = {key: (list(exp[key][:n]) if key in SERIES else copy.deepcopy(exp[key]))
           for key in exp}
    meta = cut["meta"]
    meta.update({"switch_times": sw[:k], "t_end_crossing": t_end, "design": "RelAuto",
                 "checkpoint": k, "auto": True,
                 "t_period": float(max(np.diff(sw[:k + 1]))) if k >= 1 else math.nan})
    return cut


def one_case(args: tuple[int, int, dict[str, Any], str | None]) -> dict[str, Any]:
    """The three checkpoints of one case identified; the classic tuner's time."""
    index, seed, overrides, cache = args
    from identification.identify import as_model, identify
    from identification.metrics import chordal_nugap
    from plc_runtime.apps.batch import run_experiment

    exp = rel3_record(index, seed, overrides, cache)
    truth = as_model(exp["true_model"])
    entry, tu, params = _base(index)
    classic, _ = run_experiment(index, entry.h, 0.01, seed, params, classic=True,
                                max_time=220 * tu)
    t_classic = float(classic["t"][-1] - classic["t"][0])
    out: dict[str, Any] = {"process": index, "seed": seed, "classic_s": t_classic, "ck": []}
    for k in (1, 2, 3):
        rec = checkpoint(exp, k)
        try:
            res = identify(rec, with_bode=False)
        except Exception as err:  # noqa: BLE001 - reported
            out["ck"].append({"k": k, "error": f"{type(err).__name__}: {err}"})
            continue
        best = res["best"]
        cert = res.get("certainty") or {}
        out["ck"].append({
            "k": k, "t_s": float(rec["t"][-1] - rec["t"][0]), "best": best,
            "nugap": float(chordal_nugap(as_model(res["models"][best]), truth)[0]),
            "bound": cert.get("nugap_bound"), "certain": bool(cert.get("certain")),
            "answer": {"best": best, "models": {best: res["models"][best]},
                       "certainty": cert}})
    return out


def stop_index(case: dict[str, Any], rule: str, q: float = 0.0) -> int:
    """The checkpoint (0-based) at which ``rule`` stops this case (2: no stop before the
    record's end)."""
    from identification.certainty import checkpoint_agreement
    from identification.result import IdentifyResult

    def answers_agree(prev: dict[str, Any], answer: dict[str, Any]) -> bool:
        given = IdentifyResult.from_dict(prev).previous_for_next()
        return given is not None and bool(checkpoint_agreement(given, answer)["agrees"])

    ck = case["ck"]
    for i, c in enumerate(ck):
        if "error" in c:
            continue
        if rule == "oracle" and c["nugap"] <= q:
            return i
        if rule == "certain" and c["certain"]:
            return i
        if (rule == "product" and c["certain"] and i >= 1 and "error" not in ck[i - 1]
                and answers_agree(ck[i - 1]["answer"], c["answer"])):
            return i
    return len(ck) - 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--processes", default="all")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an autotune parameter of the Rel3Ch0 experiment (e.g. x=0.03)")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    procs = (list(range(1, 134)) if a.processes == "all"
             else [int(v) for v in a.processes.split(",")])
    seeds = [int(v) for v in a.seeds.split(",")]
    overrides = parse_overrides(a.set)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(a.jobs, 1)) as pool:
        cases = list(pool.map(one_case, [(p, s, overrides, a.cache) for p in procs
                                         for s in seeds], chunksize=3))
    wall = time.perf_counter() - t0
    errors = [(c["process"], c["seed"], x["k"], x["error"]) for c in cases for x in c["ck"]
              if "error" in x]
    cases = [c for c in cases if not any("error" in x for x in c["ck"])]
    print(f"{len(cases)} cases, overrides {overrides or 'none'}, {wall:.0f} s wall; "
          f"identification errors {len(errors)} {errors[:3]}")
    print("checkpoint  time/classic  nu-gap median / p95  bound covers  certain")
    per_ck = []
    for i in range(3):
        ratio = [c["ck"][i]["t_s"] / c["classic_s"] for c in cases]
        nu = [c["ck"][i]["nugap"] for c in cases]
        cov = [c["ck"][i]["nugap"] <= c["ck"][i]["bound"] for c in cases
               if c["ck"][i]["bound"] is not None]
        cert = [c["ck"][i]["certain"] for c in cases]
        row = {"checkpoint": i + 1, "ratio": float(np.median(ratio)),
               "nugap": [float(np.median(nu)), float(np.percentile(nu, 95))],
               "coverage": float(np.mean(cov)) if cov else math.nan,
               "certain": float(np.mean(cert))}
        per_ck.append(row)
        print(f"{i + 1:>10}  {row['ratio']:12.3f}  {row['nugap'][0]:.4f} / {row['nugap'][1]:.3f}"
              f"       {100 * row['coverage']:6.1f} %  {100 * row['certain']:6.1f} %")
    rules = [("product (certain + confirmed)", "product", 0.0), ("certain alone", "certain", 0.0)]
    rules += [(f"oracle: true nu-gap <= {q}", "oracle", q) for q in ORACLE_Q]
    print("rule                              time/classic  nu-gap median / p95  "
          "stops at checkpoint 1/2/3  meets the target")
    scored = []
    for label, rule, q in rules:
        idx = [stop_index(c, rule, q) for c in cases]
        ratio = [c["ck"][i]["t_s"] / c["classic_s"] for c, i in zip(cases, idx, strict=True)]
        nu = [c["ck"][i]["nugap"] for c, i in zip(cases, idx, strict=True)]
        r = {"rule": label, "ratio": float(np.median(ratio)),
             "nugap": [float(np.median(nu)), float(np.percentile(nu, 95))],
             "stops": [idx.count(i) for i in range(3)]}
        r["meets"] = bool(r["ratio"] <= TARGET["ratio"] and r["nugap"][0] <= TARGET["median"]
                          and r["nugap"][1] <= TARGET["p95"])
        scored.append(r)
        print(f"{label:<33} {r['ratio']:12.3f}  {r['nugap'][0]:.4f} / {r['nugap'][1]:.3f}"
              f"       {'/'.join(str(v) for v in r['stops']):>14}  {'yes' if r['meets'] else 'no'}")
    ok = [r for r in scored if r["nugap"][0] <= TARGET["median"] and r["nugap"][1] <= TARGET["p95"]]
    best = min(ok, key=lambda r: r["ratio"]) if ok else None
    print(f"target (issue 11, auto-stop): time/classic <= {TARGET['ratio']} with nu-gap median "
          f"<= {TARGET['median']} and p95 <= {TARGET['p95']}: "
          + (f"the shortest rule within the quality limits is '{best['rule']}' at "
             f"{best['ratio']:.3f} -> "
             + ("reachable" if best["ratio"] <= TARGET["ratio"] else
                "NOT reachable on these records by any rule scored, the oracle included")
             if best else "no rule is within the quality limits"))
    if a.json:
        compact = [{**c, "ck": [{k: v for k, v in x.items() if k != "answer"} for x in c["ck"]]}
                   for c in cases]
        a.json.write_text(json.dumps({"benchmark": "relauto_oracle", "overrides": overrides,
                                      "checkpoints": per_ck, "rules": scored,
                                      "cases": compact}, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
