"""Would a richer structure reach issue 10's Rel2Ch2 p95 <= 0.04? The sixth session's probe (the
product has the structure since the seventh: the TOZTD, ``identification.identify``).

The noise-free records ("Fifth session: what the open targets can reach at all") showed the
tail of Rel2Ch2's chosen nu-gap (p95 0.065) is the three structures' least-squares misfit on
the higher-order families, not the noise.  This fits, beside the product, a third-order
model with a zero, K (1 + Tz s) / ((1 + T1 s)(T2² s² + 2ζ T2 s + 1)) e^{-Ls} (ζ >= 1: real poles),
by ``scipy.optimize.least_squares`` on the simulation error (``identification.models.
simulate``; y0 = the noise phase's mean, as the naive peer; starts: the product's SOZTD and
SOTD with a third pole split off or added), and lets the BIC choose between it and the
product's chosen model (one to three parameters more; ``--tie``).  Printed: the chosen
nu-gap median / p95 / worst with and without the fourth structure, the cases above 0.04,
and per family.

    python benchmarks/identification_third_order.py --cache DIR [--design Rel2Ch2]
        [--seeds 0,1,2] [--jobs 2] [--json OUT]        # 399 cases, ~6 min on 2 cores

``--cache DIR``: the records as ``identification_peers.py`` keeps them
(``p{index}_{design}_s{seed}.pkl``; made when missing).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PARAMS = {"fotd": 3, "sotd": 4, "soztd": 5}  # K, the time constants, the zero, L
THIRD = 6  # K, T1, T2, zeta, Tz, L


def third_order(p: np.ndarray) -> Any:
    """K (1 + Tz s) / ((1 + T1 s)(T2² s² + 2ζ T2 s + 1)) e^{-Ls}."""
    from identification.models import Model

    k, t1, t2, zeta, tz, delay = (float(v) for v in p)
    den = np.polymul([t1, 1.0], [t2 * t2, 2.0 * zeta * t2, 1.0])
    return Model((k * tz, k), tuple(float(c) for c in den), delay)


def _pair(ta: float, tb: float) -> tuple[float, float]:
    """(T2, ζ) of (1 + ta s)(1 + tb s)."""
    t2 = float(np.sqrt(ta * tb))
    return t2, (ta + tb) / (2.0 * t2)


def starts(models: dict[str, Any]) -> list[list[float]]:
    """Third-order starts from the product's SOZTD and SOTD: their poles as time
    constants, a third one split off the faster or the slower."""
    out = []
    for kind in ("soztd", "sotd"):
        num, den = np.asarray(models[kind]["num"]), np.asarray(models[kind]["den"])
        k = num[-1] / den[-1] if den[-1] != 0 else 1.0
        ts = sorted(1.0 / max(abs(z), 1e-6) for z in np.roots(den)) or [1.0]
        fast, slow = ts[0], ts[-1]
        tz = max(num[0] / num[-1], 0.0) if num.size == 2 and num[-1] != 0 else 0.0
        delay = float(models[kind]["delay"])
        for f in (0.05, 0.2, 0.5):  # a third pole split off the fast one
            out.append([k, slow, *_pair(fast, f * fast), tz, delay])
        for f in (0.3, 0.6):
            out.append([k, slow, *_pair(f * fast, f * fast), tz, delay * (1 - f / 2)])
            out.append([k, fast, *_pair(f * slow, f * slow), 0.0, 0.5 * delay])
        for zeta in (0.5, 0.7):  # an oscillatory pair beside the slow pole
            out.append([k, slow, fast, zeta, tz, delay])
            out.append([k, fast, slow, zeta, 0.0, delay])
    return out


def one(args: tuple[int, str, int, str | None]) -> dict[str, Any]:
    index, design, seed, cache = args
    from identification_peers import record
    from scipy.optimize import least_squares

    from identification.identify import as_model, identify
    from identification.metrics import chordal_nugap
    from identification.models import simulate

    rec = record(index, design, seed, cache)
    truth = as_model(rec["true_model"])
    res = identify({k: v for k, v in rec.items() if k != "true_model"}, true_model=truth,
                   with_bode=False)
    t, u, y = (np.asarray(rec[k], dtype=float) for k in ("t", "u", "y"))
    phase = np.asarray(rec["phase"])
    ok = np.isfinite(y)
    h = float(np.median(np.diff(t)))
    y0 = float(np.mean(y[(phase == "NOISE") & ok]))
    du = u - u[0]
    dur = float(t[-1] - t[0])
    lo = np.array([-np.inf, 1e-6 * h, 1e-6 * h, 0.1, -10 * dur, 0.0])
    hi = np.array([np.inf, 1e3 * dur, 1e3 * dur, 10.0, 10 * dur, dur])

    def residual(p: np.ndarray) -> np.ndarray:
        return np.where(ok, y0 + simulate(third_order(p), du, h) - y, 0.0)

    best = None
    for s in starts(res["models"]):
        x0 = np.clip(np.asarray(s, dtype=float), lo + 1e-12, hi - 1e-12)
        try:
            r = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", max_nfev=400)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or r.cost < best.cost:
            best = r
    chosen = res["best"]
    out = {"process": index, "design": design, "seed": seed, "n": int(ok.sum()),
           "chosen": chosen, "nu_chosen": float(res["models"][chosen]["nugap"]),
           "mse_chosen": float(res["models"][chosen]["mse"])}
    if best is not None:
        out.update(nu_third=float(chordal_nugap(third_order(best.x), truth)[0]),
                   mse_third=float(2 * best.cost / ok.sum()), third=[float(v) for v in best.x])
    return out


def main() -> int:
    from plant_sim import amigo_batch

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--design", default="Rel2Ch2")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--tie", type=float, default=2.0, help="BIC gain the richer model needs")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    cases = [(p, a.design, int(s), a.cache) for s in a.seeds.split(",") for p in range(1, 134)]
    with ProcessPoolExecutor(max_workers=max(a.jobs, 1)) as pool:
        rows = list(pool.map(one, cases, chunksize=3))
    for r in rows:
        gain = (r["n"] * np.log(r["mse_third"] / r["mse_chosen"])
                + (THIRD - PARAMS[r["chosen"]]) * np.log(r["n"])) if "mse_third" in r else 0.0
        r["third_chosen"] = bool(gain < -a.tie)
        r["nu_with_third"] = r["nu_third"] if r["third_chosen"] else r["nu_chosen"]
    now = np.array([r["nu_chosen"] for r in rows])
    new = np.array([r["nu_with_third"] for r in rows])
    print(f"{a.design}, {len(rows)} cases; the third-order model chosen by the BIC in "
          f"{sum(r['third_chosen'] for r in rows)}")
    for label, v in (("the product (FOTD, SOTD, SOZTD)", now), ("with the third order", new)):
        print(f"  {label:32s} chosen nu-gap median {np.median(v):.4f}  "
              f"p95 {np.percentile(v, 95):.3f}  worst {v.max():.3f}  "
              f"above 0.04: {int(np.sum(v > 0.04))}")
    print(f"  better by > 0.005: {int(np.sum(new < now - 0.005))}, "
          f"worse: {int(np.sum(new > now + 0.005))}")
    batch = amigo_batch()
    fams = sorted({batch[r["process"] - 1].family for r in rows})
    for f in fams:
        i = [k for k, r in enumerate(rows) if batch[r["process"] - 1].family == f]
        print(f"  {f}: {len(i):3d} cases  median / p95 {np.median(now[i]):.4f} / "
              f"{np.percentile(now[i], 95):.3f} -> {np.median(new[i]):.4f} / "
              f"{np.percentile(new[i], 95):.3f}  above 0.04: {int(np.sum(now[i] > 0.04))} -> "
              f"{int(np.sum(new[i] > 0.04))}")
    if a.json:
        a.json.write_text(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
