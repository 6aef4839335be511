"""How well could the experiment's end be predicted at the relay start, knowing T_u exactly?

Issue 11 asks for the actual / predicted experiment time within +-15 % for >= 90 % of cases,
predicted at the start of the relay phase.  There the sequencer has measured sigma_eta,
the drift and the scan time - nothing of the process's time scale - and announces NaN.
This bounds what any announcement made there could reach even if it knew more: given
each case's TRUE ultimate period T_u (which no relay start knows), the best predictor of
the form c * T_u (c chosen on the very cases it is scored on, per design) hits +-15 % in
the share printed.  The spread of the experiment's length in units of T_u (the asymmetric
relay's levels follow the process's own L/T) is what limits it.

    python benchmarks/prediction_floor.py BATCH.json[.gz]   # a ``softplc batch --json`` file
"""

from __future__ import annotations

import argparse
import gzip
import json
from pathlib import Path

import numpy as np

TOLERANCE = 0.15


def best_constant(v: np.ndarray) -> tuple[float, float]:
    """(share within +-TOLERANCE, c) of the best c for predictions c (v in units of T_u)."""
    grid = np.linspace(v.min(), v.max(), 4000)
    share = [(float(np.mean(np.abs(v / c - 1.0) <= TOLERANCE)), float(c)) for c in grid]
    return max(share)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("batch", type=Path)
    a = ap.parse_args()
    opener = gzip.open if a.batch.suffix == ".gz" else open
    with opener(a.batch, "rt") as fh:
        records = json.load(fh)["records"]
    print(f"{len(records)} records; prediction at the relay start from the true T_u: "
          f"the best c * T_u per design, share of cases within +-{TOLERANCE:.0%}")
    for design in sorted({r["design"] for r in records}):
        rs = [r for r in records if r["design"] == design and not r.get("aborted")]
        v = np.array([r["experiment_s"] / r["tu_true"] for r in rs])
        share, c = best_constant(v)
        q1, q3 = np.percentile(v, [25, 75])
        print(f"{design:<8} {len(rs)} cases: time/T_u median {np.median(v):.2f} "
              f"(IQR {q3 - q1:.2f}); best c = {c:.2f}: {100 * share:.1f} % within "
              f"+-{TOLERANCE:.0%} (target 90 %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
