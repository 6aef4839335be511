"""The FOTD floor of the batch: the best chordal nu-gap any FOTD can reach to each process.

Issue 10 asks for a batch FOTD median nu-gap <= 0.06 on every design.  The reported FOTD
is the minimax chordal reduction of the chosen model (``identification/reduce.py``);
applied to the TRUE process it gives the smallest max chordal distance any FOTD
K e^{-Ls}/(1 + Ts) (T <= 1e6 s) has to it: a floor below which no identified FOTD can
go, whatever the experiment.  Per process: ``reduce_to_fotd`` from a grid of starts (7 lags
x 8 delays from 0.1 of the fastest to 10 times the slowest characteristic time, the
integrating ones from large K = T), then the product's ``chordal_nugap`` of the result to the truth.

A delay common to both cancels in |P1 - P2|, so e^{-s}/(1 + sT)^2 has the same floor for
every T (the P2 family: 0.0608).  Since an identified FOTD's nu-gap is at least its
process's floor, the batch median of the FOTD nu-gap is at least the median of the floors.

    python benchmarks/fotd_floor.py [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET = 0.06


def floor(index: int) -> tuple[str, float]:
    """(family, the smallest chordal nu-gap of an FOTD to batch process ``index``)."""
    from identification.metrics import characteristic_frequencies, chordal_nugap
    from identification.models import Model
    from identification.reduce import reduce_to_fotd
    from plant_sim.batch import batch_entry

    e = batch_entry(index)
    den = np.asarray(e.den, dtype=float)
    num = np.asarray(e.num, dtype=float)
    m = Model(tuple(num / den[0]), tuple(den / den[0]), float(e.delay), "true")
    g = m.static_gain
    lo, hi = characteristic_frequencies(m)
    # 0.1 of the fastest to 10 times the slowest characteristic time (lo, hi span 1e-3 of
    # the slowest to 1e3 of the fastest characteristic frequency; the grid was empty
    # where all of them coincide, e.g. P9 T = 1)
    taus = np.geomspace(0.1 * 1e3 / hi, 10.0 * 1e-3 / lo, 7)
    starts = []
    for T in taus:
        for L in [*taus, max(float(e.delay), 1e-3)]:
            if np.isfinite(g) and g != 0:
                starts.append((g, T, L))
            else:  # integrating: K / (1 + Ts) ~ (K / T) / s over the band
                starts.append((1e4 * T, 1e4 * T, L))
    best, best_d = None, np.inf
    for st in starts:
        red, d = reduce_to_fotd(m, [st], 1e6)
        if d < best_d:
            best, best_d = red, d
    assert best is not None
    return e.family, float(chordal_nugap(best, m)[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    from plant_sim.batch import amigo_batch

    rows: list[dict[str, Any]] = []
    for e in amigo_batch():
        fam, nu = floor(e.index)
        rows.append({"process": e.index, "family": fam, "params": e.params, "floor": nu})
    a = np.array([r["floor"] for r in rows])
    print(f"FOTD floor (minimax chordal FOTD of the true process), {len(rows)} processes")
    print("  family  n   median   min     max")
    for fam in sorted({r["family"] for r in rows}):
        v = np.array([r["floor"] for r in rows if r["family"] == fam])
        print(f"  {fam:6s} {v.size:3d}  {np.median(v):.4f}  {v.min():.4f}  {v.max():.4f}")
    med = float(np.median(a))
    print(f"batch median floor {med:.4f} (p90 {np.percentile(a, 90):.4f}); "
          f"{100 * np.mean(a <= TARGET):.1f} % of processes have a floor <= {TARGET}: "
          f"a batch FOTD median <= {TARGET} is "
          f"{'reachable' if med <= TARGET else 'NOT reachable by any FOTD'}")
    if args.json:
        Path(args.json).write_text(json.dumps({"benchmark": "fotd_floor", "median": med,
                                               "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
