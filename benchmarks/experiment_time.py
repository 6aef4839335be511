"""Experiment duration (no identification): where the time goes, ours vs the classic tuner.

    python benchmarks/experiment_time.py [--indices 1,7,13] [--seeds 1] [--designs Rel2Ch0]
                                         [--set key=value ...] [--json OUT]

Runs only the experiments of the batch protocol (``plc_runtime.apps.batch``) and prints per
design, in units of the true T_u: the noise-phase end, the first switch, the end; the ratio
to the classic tuner's time (median), the spread (IQR) of the time in T_u, the maximum
deviation |y − y0| before the first switch in units of the hysteresis ε (median, p95), the
amplitude the ramp's hit left (Δu_eff/Δu, median), the maximum deviation over the whole
relay phase and chirp in ε (p95: what a sensitive process endures), and actual /
predicted experiment time for each announcement (relay start, switch 1, switch 2).
``--set`` overrides an ``autotune`` parameter of our design (e.g. ``noise_min=30``).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path
from typing import Any

import numpy as np

from plc_runtime.apps.batch import parse_indices, parse_overrides, run_experiment  # noqa: E402


def one(index: int, design: str, seed: int, noise: float, overrides: dict[str, Any],
        classic: bool) -> dict[str, Any]:
    from plant_sim import amigo_batch

    entry = amigo_batch()[index - 1]
    _, wu = entry.process().ultimate()
    tu = 2 * math.pi / wu
    base = {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
            "timeout": 200 * tu}
    params = base if classic else {**base, "design": design, "gamma": 2.0, **overrides}
    rf = overrides.get("ramp_factor")
    if rf is not None and not classic:  # ramp time as a multiple of 100 scans (test only)
        params = {k: v for k, v in params.items() if k != "ramp_factor"}
        params["ramp_time"] = float(rf) * 100 * entry.h
    exp, _ = run_experiment(index, entry.h, noise, seed, params, classic=classic,
                            max_time=220 * tu)
    m = exp["meta"]
    t = np.asarray(exp["t"])
    y = np.asarray(exp["y"])
    sw = m.get("switch_times") or []
    t_rel = m.get("t_relay_start") or 0.0
    t1 = sw[0] if sw else math.nan
    pre = (t >= t_rel) & (t <= t1) if sw else t >= t_rel
    dev = float(np.max(np.abs(y[pre] - m["y0"]))) / m["hysteresis"] if pre.any() else math.nan
    rel = t >= t_rel  # the whole relay phase (and chirp): what a sensitive process endures
    dev_all = float(np.max(np.abs(y[rel] - m["y0"]))) / m["hysteresis"] if rel.any() else math.nan
    return {"index": index, "design": "classic" if classic else design, "seed": seed,
            "tu": tu, "duration": m["duration_s"], "t_noise": t_rel, "t_sw1": t1,
            "aborted": m.get("aborted"), "dev_pre_eps": dev, "dev_all_eps": dev_all,
            "predictions": [p["end_s"] for p in m.get("predictions", [])],
            "amp_eff": m.get("relay_amplitude"),
            "amp_ratio": m.get("relay_amplitude") / m.get("relay_amplitude_requested"),
            "switch_times": [x - t_rel for x in sw], "ramp_time": m.get("ramp_time"),
            "t_ramp_hit": m.get("t_ramp_hit"), "t1_drive": m.get("t1_drive")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--indices", default="1,7,13,21,28,34,41,48,55,62,70,80,90,100,110,120,130")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--designs", default="Rel2Ch0,Rel3Ch0,Rel2Ch2")
    ap.add_argument("--noise", type=float, default=0.01)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    overrides = parse_overrides(a.set)
    idx = parse_indices(a.indices)
    designs = [d for d in a.designs.split(",") if d]
    recs = []
    for i in idx:
        for s in range(a.seeds):
            c = one(i, "", s, a.noise, overrides, classic=True)
            recs.append(c)
            for d in designs:
                r = one(i, d, s, a.noise, overrides, classic=False)
                r["ratio"] = r["duration"] / c["duration"]
                recs.append(r)
    print(f"overrides: {overrides or 'none'}; {len(idx)} processes x {a.seeds} seeds")
    print(f"{'design':8s} {'t/t_cl':>7s} {'noise/Tu':>8s} {'sw1/Tu':>7s} {'end/Tu':>7s} "
          f"{'IQR/Tu':>7s} {'dev/ε med':>9s} {'dev/ε p95':>9s} {'Δu_eff/Δu':>9s} {'all/ε p95':>9s} "
          f"{'pred ±15% (start, sw1, sw2)':>28s} aborted")
    for d in ["classic"] + designs:
        rs = [r for r in recs if r["design"] == d and not r["aborted"]]
        if not rs:
            continue
        tn = [r["duration"] / r["tu"] for r in rs]
        q1, q3 = np.percentile(tn, [25, 75])
        ratio = statistics.median(r["ratio"] for r in rs) if d != "classic" else 1.0
        fr = []
        for k in range(3):
            ok = [abs(r["duration"] / r["predictions"][k] - 1) <= 0.15
                  for r in rs if len(r["predictions"]) > k
                  and isinstance(r["predictions"][k], float)
                  and math.isfinite(r["predictions"][k]) and r["predictions"][k] > 0]
            fr.append(f"{100 * sum(ok) / len(rs):5.1f}%" if ok else "  n/a ")
        devs = [r["dev_pre_eps"] for r in rs if math.isfinite(r["dev_pre_eps"])]
        print(f"{d:8s} {ratio:7.2f} {statistics.median(r['t_noise'] / r['tu'] for r in rs):8.2f} "
              f"{statistics.median(r['t_sw1'] / r['tu'] for r in rs):7.2f} "
              f"{statistics.median(tn):7.2f} {q3 - q1:7.2f} "
              f"{statistics.median(devs) if devs else math.nan:9.2f} "
              f"{np.percentile(devs, 95) if devs else math.nan:9.2f} "
              f"{statistics.median(r['amp_ratio'] for r in rs):9.2f} "
              f"{np.percentile([r['dev_all_eps'] for r in rs], 95):9.2f} {' '.join(fr):>28s} "
              f"{sum(1 for r in recs if r['design'] == d and r['aborted'])}")
    if a.json:
        a.json.write_text(json.dumps(recs, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
