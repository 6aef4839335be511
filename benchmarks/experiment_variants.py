"""Issue 11: what each shortening of the experiment costs in model quality.

    python benchmarks/experiment_variants.py [--indices 1-133] [--designs Rel2Ch0,Rel3Ch0]
                                             [--set key=value ...] [--classic CLASSIC.json]
                                             [--json OUT] [--jobs 2]

Runs our experiment of the batch protocol (``plc_runtime.apps.batch``, seed 0) and the
identification on each record, without the classic tuner's IAE figures (that is
``softplc batch``), and prints per design the best model's ν-gap median / p95 and, given
``--classic`` (the JSON of ``benchmarks/experiment_time.py``, which has the classic
tuner's durations), the median time ratio and the IQR of the time in T_u.

``--set ramp_factor=F`` sets the ramp time to F × 100 scans (as in
``benchmarks/experiment_time.py``). ``--cut-noise N`` and ``--truncate`` are the exact
diagnostics of issue 11 (the data before
a stop do not depend on the stop, so a truncated record *is* the record of an earlier
stop): the same record identified with its noise phase cut to N samples, and cut where the
filtered signal, after the last switch, re-enters the hysteresis band (``m_eps``), reaches
y0 (``zero``) or is halfway to the far side (``half``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plc_runtime.apps.batch import parse_overrides  # noqa: E402


def _identify(exp: dict[str, Any], n: int, start: int, tm: Any) -> float:
    from identification.identify import identify

    ex = {k: exp[k][start:n] for k in ("t", "u", "y", "yf", "phase")}
    ex["meta"] = dict(exp["meta"])
    ex["meta"]["bad_indices"] = [b - start for b in exp["meta"]["bad_indices"]
                                 if start <= b < n]
    try:
        r = identify(ex, true_model=tm)
        return float(r["models"][r["best"]]["nugap"])
    except Exception:  # counted as NaN in the summary
        return math.nan


def case(args: tuple[int, str, int, dict[str, Any], int, bool]) -> dict[str, Any]:
    index, design, seed, extra, cut_noise, truncate = args
    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import run_experiment

    e = amigo_batch()[index - 1]
    tu = 2 * math.pi / e.process().ultimate()[1]
    tm = (list(e.num), list(e.den), e.delay)
    p = {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
         "timeout": 200 * tu, "design": design, "gamma": 2.0, **extra}
    rf = p.pop("ramp_factor", None)
    if rf is not None:  # ramp time as a multiple of 100 scans (as experiment_time.py)
        p["ramp_time"] = float(rf) * 100 * e.h
    exp, _ = run_experiment(index, e.h, 0.01, seed, p, classic=False, max_time=220 * tu)
    m = exp["meta"]
    n = len(exp["t"])
    row: dict[str, Any] = {"index": index, "design": design, "seed": seed, "tu": tu,
                           "duration": m["duration_s"], "aborted": m["aborted"],
                           "predictions": m["predictions"], "switch_times": m["switch_times"],
                           "t_relay": m["t_relay_start"], "nugap": {}, "end": {}}
    row["nugap"]["full"] = _identify(exp, n, 0, tm)
    row["end"]["full"] = m["duration_s"]
    if cut_noise:
        n0 = exp["phase"].count("NOISE")
        row["nugap"][f"noise{cut_noise}"] = _identify(exp, n, max(n0 - cut_noise, 0), tm)
        row["end"][f"noise{cut_noise}"] = m["duration_s"]
    if truncate and m["switch_times"]:
        t = np.asarray(exp["t"])
        tr, eps = m["t_relay_start"], m["hysteresis"]
        dev = np.asarray(exp["yf"]) - m["y0"] - m["drift"] * (t - tr)
        sw = m["switch_times"]
        sign = 1.0 if len(sw) % 2 == 0 else -1.0  # after an even switch y rises
        after = t > sw[-1]
        for name, thr in (("m_eps", -1.0), ("zero", 0.0), ("half", 0.5)):
            k = np.nonzero(after & (sign * dev > thr * eps))[0]
            if k.size:
                row["nugap"][name] = _identify(exp, int(k[0]) + 1, 0, tm)
                row["end"][name] = float(t[int(k[0])])
    return row


def main() -> int:
    from plc_runtime.apps.batch import parse_indices

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--indices", default="1-133")
    ap.add_argument("--designs", default="Rel2Ch0,Rel3Ch0,Rel2Ch2")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--classic", type=Path, help="experiment_time.py JSON (classic times)")
    ap.add_argument("--cut-noise", type=int, default=0)
    ap.add_argument("--truncate", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    extra = parse_overrides(a.set)
    designs = [d for d in a.designs.split(",") if d]
    jobs = [(i, d, s, extra, a.cut_noise, a.truncate)
            for i in parse_indices(a.indices) for s in range(a.seeds) for d in designs]
    t0 = time.time()
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(case, jobs, chunksize=2))
    classic: dict[tuple[int, int], float] = {}
    if a.classic:
        classic = {(r["index"], r["seed"]): r["duration"]
                   for r in json.loads(a.classic.read_text()) if r["design"] == "classic"}
    print(f"overrides: {extra or 'none'}; {len(rows)} cases, {time.time() - t0:.0f} s wall")
    for d in designs:
        rs = [r for r in rows if r["design"] == d]
        for name in rs[0]["nugap"] if rs else []:
            v = [r["nugap"].get(name, r["nugap"]["full"]) for r in rs]
            line = (f"{d:8s} {name:8s} nu-gap best median {np.nanmedian(v):.4f} "
                    f"p95 {np.nanpercentile(v, 95):.4f} (NaN {sum(1 for x in v if x != x)})")
            ok = [r for r in rs if not r["aborted"] and (r["index"], r["seed"]) in classic]
            if ok:
                ratio = [r["end"].get(name, r["duration"]) / classic[(r["index"], r["seed"])]
                         for r in ok]
                tn = [r["end"].get(name, r["duration"]) / r["tu"] for r in ok]
                q1, q3 = np.percentile(tn, [25, 75])
                line += f"  t/classic {np.median(ratio):.3f}  IQR/T_u {q3 - q1:.2f}"
            print(line)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=0, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
