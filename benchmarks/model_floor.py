"""The model floor of the batch: the best chordal nu-gap any FOTD, SOTD or SOZTD can reach.

``fotd_floor.py`` gives the FOTD floor (median 0.0608).  This does the same for the three
structures the product fits, on the TRUE batch process (no experiment, no noise):

    floor_kind(P) = min over the structure's parameters of  max_w kappa(M(jw), P(jw))

* FOTD   K e^{-Ls} / (1 + Ts)                         (``fotd_floor.floor``)
* SOTD   K e^{-Ls} / (s^2 / w^2 + 2 z s / w + 1)      any stable pair (z > 0; complex too)
* SOZTD  K (1 + b s) e^{-Ls} / (s^2 / w^2 + 2 z s / w + 1)   b of either sign

Each a minimax over a log frequency grid (1e-3 of the slowest to 1e3 of the fastest
characteristic frequency of the process, 400 points) by Nelder-Mead on log parameters,
first the 16-norm then the max, from a grid of starts (the FOTD floor's own plus pole pairs
over the process's characteristic times, damping ratios 0.3-5); the reported floor is the product's
``chordal_nugap`` of the best model to the process.  SOTD contains FOTD (a pole at
infinity) and SOZTD contains SOTD, so floor_soztd <= floor_sotd <= floor_fotd up to the
optimiser; "best of three" is the min.  No identified model of a structure can come nearer
the process than its floor, whatever the record: a target on the chosen model's nu-gap
below the floor's percentile is out of reach of the structures.

With ``--cases RUN.json`` (an ``identification_peers.py`` / ``variant.py`` run) each case's
chosen nu-gap is compared with its process's floor of the chosen structure and of the best
of three: the cases far above their floor are where the fit or the choice loses.

    python benchmarks/model_floor.py [--cases RUN.json] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

GRID = 400
ZETAS = (0.3, 0.5, 0.7, 1.0, 2.0, 5.0)  # damping ratios of the starting pole pairs
POLISH = 8  # the best starts polished by Nelder-Mead
TARGETS = {"Rel2Ch2": 0.04, "Rel2Ch0": 0.08, "Rel3Ch0": 0.08}  # chosen-model p95 targets


def _true_model(index: int):
    from identification.models import Model
    from plant_sim.batch import batch_entry

    e = batch_entry(index)
    den = np.asarray(e.den, dtype=float)
    num = np.asarray(e.num, dtype=float)
    return e, Model(tuple(num / den[0]), tuple(den / den[0]), float(e.delay), "true")


def _model(kind: str, x: np.ndarray):
    """The model of log parameters x: (log K, log w, log z, log L[, b])."""
    from identification.models import Model

    K, w, z, L = math.exp(x[0]), math.exp(x[1]), math.exp(x[2]), math.exp(x[3])
    den = (1.0 / w**2, 2.0 * z / w, 1.0)
    num: tuple[float, ...] = (K,) if kind == "sotd" else (K * float(x[4]), K)
    den_n = tuple(c / den[0] for c in den)
    return Model(tuple(c / den[0] for c in num), den_n, L, kind)


def reduce(kind: str, truth, starts: list[np.ndarray], sign: float) -> tuple[Any, float]:
    """The minimax chordal model of ``kind`` (sotd / soztd) to ``truth`` from ``starts``."""
    from identification.metrics import characteristic_frequencies

    lo, hi = characteristic_frequencies(truth)
    w = np.geomspace(lo, hi, GRID)
    P = truth.freqresp(w)
    nP = 1.0 + np.abs(P) ** 2
    s = 1j * w

    def kappa(x: np.ndarray) -> np.ndarray:
        if np.any(np.abs(x[:4]) > 40):
            return np.full(GRID, 1.0)
        K, wn, z, L = (math.exp(v) for v in x[:4])
        b = float(x[4]) if kind == "soztd" else 0.0
        M = sign * K * (1.0 + b * s) * np.exp(-L * s) / (s * s / wn**2 + 2 * z * s / wn + 1)
        return np.abs(M - P) / np.sqrt((1.0 + np.abs(M) ** 2) * nP)

    def soft(x: np.ndarray) -> float:
        k = kappa(x)
        m = float(k.max())
        return m * float(np.mean((k / m) ** 16)) ** (1 / 16) if m > 0 else 0.0

    def hard(x: np.ndarray) -> float:
        return float(kappa(x).max())

    scored = sorted(((hard(x), i) for i, x in enumerate(starts)))
    best_x, best_v = starts[scored[0][1]], scored[0][0]
    for _, i in scored[:POLISH]:  # polish the best starts
        x = starts[i]
        for f in (soft, hard):
            r = minimize(f, x, method="Nelder-Mead",
                         options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 3000,
                                  "maxfev": 6000})
            x = r.x
        v = hard(x)
        if v < best_v:
            best_x, best_v = x, v
    m = _model(kind, best_x)
    if sign < 0:
        from identification.models import Model
        m = Model(tuple(-c for c in m.num), m.den, m.delay, kind)
    return m, best_v


def floors(index: int) -> dict[str, float]:
    """{fotd, sotd, soztd, best}: the floors of batch process ``index``."""
    from fotd_floor import floor as fotd_floor

    from identification.metrics import characteristic_frequencies, chordal_nugap

    e, truth = _true_model(index)
    _, f_fotd = fotd_floor(index)
    g = truth.static_gain
    integrating = not (np.isfinite(g) and g != 0)
    sign = 1.0
    lo, hi = characteristic_frequencies(truth)
    # 0.1 of the fastest to 10 times the slowest characteristic time (lo, hi span 1e-3 of
    # the slowest to 1e3 of the fastest characteristic frequency)
    taus = np.geomspace(0.1 * 1e3 / hi, 10.0 * 1e-3 / lo, 9)
    Ls = [*taus[::2], max(float(e.delay), 1e-4)]
    out = {"fotd": f_fotd}
    for kind in ("sotd", "soztd"):
        starts = []
        for tw in taus:  # natural period 1/w over the characteristic times
            for z in ZETAS:  # complex (z < 1), critically damped and real pairs
                for L in Ls:
                    K = 1e4 * tw if integrating else abs(g)
                    x = [math.log(K), -math.log(tw), math.log(z), math.log(L)]
                    if kind == "soztd":
                        for b in (0.0, -0.5 * tw, 0.5 * tw, 2.0 * tw):
                            starts.append(np.array([*x, b]))
                    else:
                        starts.append(np.array(x))
        m, _ = reduce(kind, truth, starts, sign)
        out[kind] = float(chordal_nugap(m, truth)[0])
    out["sotd"] = min(out["sotd"], out["fotd"])  # nested: the richer one contains it
    out["soztd"] = min(out["soztd"], out["sotd"])
    out["best"] = out["soztd"]
    return out


def _stats(v: np.ndarray) -> str:
    return (f"median {np.median(v):.4f}  p90 {np.percentile(v, 90):.4f}  "
            f"p95 {np.percentile(v, 95):.4f}  worst {v.max():.4f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", metavar="RUN.json",
                    help="compare each case's chosen nu-gap with its floor")
    ap.add_argument("--json", metavar="OUT")
    ap.add_argument("--floors", metavar="FLOORS.json",
                    help="reuse the floors of an earlier --json instead of computing them")
    args = ap.parse_args()
    from plant_sim.batch import amigo_batch

    if args.floors:
        rows = json.loads(Path(args.floors).read_text())["rows"]
    else:
        rows = []
        for e in amigo_batch():
            rows.append({"process": e.index, "family": e.family, **floors(e.index)})
    print(f"Model floors (minimax chordal model of each structure to the true process), "
          f"{len(rows)} processes")
    for kind in ("fotd", "sotd", "soztd", "best"):
        print(f"  {kind:6s} {_stats(np.array([r[kind] for r in rows]))}")
    print("  by family (best of three): " + ", ".join(
        f"{fam} {max(r['best'] for r in rows if r['family'] == fam):.4f}"
        for fam in sorted({r["family"] for r in rows})) + " (worst)")
    if args.cases:
        by_p = {r["process"]: r for r in rows}
        D = json.loads(Path(args.cases).read_text())
        cases = [c for c in (D["cases"] if isinstance(D, dict) else D) if "error" not in c]
        print(f"\nChosen nu-gap against the floor ({args.cases}):")
        for d in TARGETS:
            C = [c for c in cases if c["design"] == d]
            fl = np.array([by_p[c["process"]]["best"] for c in C])
            ch = np.array([c["chosen_nugap"] for c in C])
            flc = np.array([by_p[c["process"]][c["best"]] for c in C])
            print(f"  {d}: n {len(C)}; chosen {_stats(ch)}")
            print(f"           best-of-three floor of the cases: p95 {np.percentile(fl, 95):.4f}"
                  f" (target p95 <= {TARGETS[d]}); chosen - floor(chosen kind) > 0.02 on "
                  f"{int(np.sum(ch - flc > 0.02))}, > 0.02 above the best floor on "
                  f"{int(np.sum(ch - fl > 0.02))}")
            top = sorted(C, key=lambda c: -(c["chosen_nugap"] - by_p[c["process"]]["best"]))
            print("           farthest above the floor: " + "; ".join(
                f"p{c['process']} s{c['seed']} {c['best']} {c['chosen_nugap']:.3f} "
                f"(floor {by_p[c['process']][c['best']]:.3f}/{by_p[c['process']]['best']:.3f})"
                for c in top[:12]))
    if args.json:
        Path(args.json).write_text(json.dumps({"benchmark": "model_floor", "rows": rows},
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
