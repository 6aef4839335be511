"""The time / robustness frontier of every design beside the classic relay tuner's, from a
``softplc batch`` result, and the RelAuto targets.

    nice softplc batch --designs Rel2Ch0,Rel2Ch2,Rel3Ch0,RelAuto --seeds 1 --jobs 1 \\
        --json batch.json
    python benchmarks/tuning_frontier.py batch.json [--baseline OLD.json[.gz]] [--json OUT]

Per design: the experiment time over the classic tuner's (median over the cases where
neither aborted), and the suggested PI on the true process - the share with M_s <= 1.6 and
load IAE <= 1.1 x AMIGO-from-truth ("both"), the median and largest M_s - with the tuning's
certainty: the share reported certain, and the coverage (the reported worst M_s over the
model set at least the PI's M_s on the truth); the chosen model's nu-gap median / p95.  The
classic tuner's own PI on the same cases is its row (time 1 by definition).

``--baseline``: an earlier batch result; the chosen model's nu-gap median / p95 per design
on the (process, seed) cases both have, side by side (the fixed designs must not regress).

RelAuto's targets (batch 133 x 1 seed, sigma = 0.01): time / classic <= 0.75, both >= 97 %,
the largest M_s on the truth <= 2.0, coverage >= 90 %.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

TARGET = {"ratio": 0.75, "both": 0.97, "ms_max": 2.0, "coverage": 0.90}


def frontier(data: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per design and one for the classic tuner (its PI on the first design's
    cases: every design runs the same classic experiment)."""
    summary = data["summary"]
    designs = summary["protocol"]["designs"]
    rows = []
    for d in designs:
        s = summary[d]
        pi = s["truth_pi"]
        rows.append({"design": d, "cases": s["cases"],
                     "time_ratio": s["experiment_time_ratio_median"],
                     "both": pi["both"], "ms_median": pi["ms_median"],
                     "ms_max": s.get("truth_ms_max", math.nan),
                     "certain": s.get("tuning_certain_fraction", math.nan),
                     "coverage": s.get("tuning_coverage", math.nan),
                     "nugap_median": s["nugap_best_median"], "nugap_p95": s["nugap_best_p95"]})
    classic = [r for r in data["records"] if r.get("design") == designs[0] and "error" not in r]
    ms = [r["truth_classic_pi"]["ms"] for r in classic
          if isinstance(r.get("truth_classic_pi"), dict)]
    finite = [m for m in ms if isinstance(m, (int, float)) and math.isfinite(m)]
    c = summary[designs[0]]["truth_classic_pi"]
    rows.append({"design": "classic", "cases": len(classic), "time_ratio": 1.0,
                 "both": c["both"], "ms_median": c["ms_median"],
                 "ms_max": max(finite) if finite else math.nan, "certain": math.nan,
                 "coverage": math.nan, "nugap_median": math.nan, "nugap_p95": math.nan})
    return rows


def _nugaps(data: dict[str, Any]) -> dict[tuple[str, int, int], float]:
    return {(r["design"], r["index"], r["seed"]): r["nugap"][r["best"]]
            for r in data["records"] if "error" not in r and r.get("best") in r.get("nugap", {})}


def compare(new: dict[str, Any], old: dict[str, Any]) -> dict[str, Any]:
    """Chosen-model nu-gap median / p95 per design, new vs old, on the common cases."""
    import numpy as np

    a, b = _nugaps(new), _nugaps(old)
    out = {}
    for d in new["summary"]["protocol"]["designs"]:
        keys = [k for k in a if k[0] == d and k in b]
        if keys:
            x, y = [a[k] for k in keys], [b[k] for k in keys]
            out[d] = {"cases": len(keys), "new": [float(np.median(x)), float(np.percentile(x, 95))],
                      "old": [float(np.median(y)), float(np.percentile(y, 95))],
                      "changed": sum(abs(p - q) > 1e-3 for p, q in zip(x, y, strict=True))}
    return out


def _load(path: Path) -> dict[str, Any]:
    import gzip

    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        return json.load(fh)


def _pct(v: float) -> str:
    return f"{100 * v:.1f} %" if isinstance(v, (int, float)) and math.isfinite(v) else "-"


def _num(v: float, fmt: str = ".2f") -> str:
    return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("batch", type=Path, help="the JSON of softplc batch --json")
    ap.add_argument("--json", type=Path, metavar="OUT")
    ap.add_argument("--baseline", type=Path, metavar="OLD")
    a = ap.parse_args()
    data = _load(a.batch)
    rows = frontier(data)
    print("| design | time / classic | PI ok on truth | M_s median | M_s max | tuning certain "
          "| coverage | ν-gap median / p95 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['design']} | {_num(r['time_ratio'])} | {_pct(r['both'])} | "
              f"{_num(r['ms_median'])} | {_num(r['ms_max'])} | {_pct(r['certain'])} | "
              f"{_pct(r['coverage'])} | {_num(r['nugap_median'], '.4f')} / "
              f"{_num(r['nugap_p95'], '.3f')} |")
    auto = next((r for r in rows if r["design"] == "RelAuto"), None)
    met: dict[str, Any] = {}
    if auto is not None:
        met = {"ratio": auto["time_ratio"] <= TARGET["ratio"],
               "both": auto["both"] >= TARGET["both"],
               "ms_max": auto["ms_max"] <= TARGET["ms_max"],
               "coverage": auto["coverage"] >= TARGET["coverage"]}
        print("RelAuto targets: " + ", ".join(
            f"{k} {_num(auto[{'ratio': 'time_ratio'}.get(k, k)], '.3f')} "
            f"({'met' if ok else 'NOT met'})" for k, ok in met.items()))
    base = compare(data, _load(a.baseline)) if a.baseline else {}
    for d, c in base.items():
        print(f"{d}: chosen-model ν-gap median / p95 {c['new'][0]:.4f} / {c['new'][1]:.4f} "
              f"(baseline {c['old'][0]:.4f} / {c['old'][1]:.4f}; {c['changed']} of "
              f"{c['cases']} cases changed by more than 0.001)")
    if a.json:
        out = {"protocol": data["summary"]["protocol"], "rows": rows, "target": TARGET,
               "met": met, "baseline": base}
        a.json.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
