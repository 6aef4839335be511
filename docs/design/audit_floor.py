"""Oracle visibility of the stiction and sluggish faults in the audit benchmark's records.

For every ``stiction`` and ``sluggish`` record of the tuning seed sets of
benchmarks/audit_accuracy.py, the simulation's ground truth (the case of
:func:`identification.audit.simulate.make_case`) gives measures of how far the fault shows
above the measurement noise, beside the audit's verdict on the record:

- every record: ``vis`` = RMS of the PV difference between the faulty loop and the same
  loop without the fault (same process, loads, setpoint steps and noise realisation; the
  noise-free runs: ``vis_clean``), over the noise σ;
- ``stiction``: the valve's S and J over the CV noise K σ, the slip's PV step kp J over σ,
  the share of samples the valve stands while the CV moves, the slips per hour and the
  spread of the intervals between slips (a regular limit cycle has little spread), and
  the slips per hour of the noise-free loop in its last 2 h after a single 3 % load step
  at 10 min (``cycle_slips_per_h``: a limit cycle of the valve and the PI, or none);
- ``sluggish``: the integral gain ratio AMIGO / in use, the true-process M_s of the PI in
  use, the largest load response of the faulty loop (noise-free) over σ, the share of the
  record where the fault-free loop's error (noise-free) exceeds 2 σ (how much of the record
  shows any load or setpoint response at all).

    PYTHONPATH=. python docs/design/audit_floor.py --sets tune tune2 --jobs 2 --out rows.json

``--verdicts DIR`` reads the verdicts from the benchmark's ``--rows`` files
(``DIR/rows_SET.json``) instead of auditing each record again.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from identification.audit.simulate import good_tuning, make_case, simulate_loop
from identification.audit.verdict import audit_loop
from identification.tuning import sensitivity_peak

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from audit_accuracy import BASES as ALL_BASES  # noqa: E402  (the benchmark's seed sets)

BASES = {name: base for name, base in ALL_BASES.items() if name.startswith("tune")}
"""The tuning sets only: the held-out sets are not looked at."""


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def _pair(case: Any, fixed: Any) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray],
                                          dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The faulty and the fault-free loop, with the record's noise and without."""
    quiet = dataclasses.replace(case, noise=0.0)
    quiet_fixed = dataclasses.replace(fixed, noise=0.0)
    return (simulate_loop(case), simulate_loop(fixed), simulate_loop(quiet),
            simulate_loop(quiet_fixed))


def _slip_starts(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the samples where the valve stands, the first sample of each of its moves)."""
    still = np.diff(pos) == 0.0
    return still, np.flatnonzero(~still & np.r_[True, still[:-1]])


def _stiction(case: Any, rec: dict[str, np.ndarray]) -> dict[str, float]:
    S, J = case.stiction
    kp = case.num[0] / case.den[-1]
    sigma = case.noise
    still, slips = _slip_starts(rec["valve"])
    cv_moves = np.abs(np.diff(rec["cv"])) > 0.0
    gaps = np.diff(slips) * case.h
    kick = dataclasses.replace(case, noise=0.0, sp_steps=[], duration=3 * 3600.0,
                               load_steps=[(600.0, 3.0)])
    _, kslips = _slip_starts(simulate_loop(kick)["valve"][-2 * 3600:])
    return {"S": S, "J": J, "S_cv_noise": S / (abs(case.K) * sigma),
            "slip_pv_noise": abs(kp) * J / sigma,
            "stuck_share": float(np.mean(still & cv_moves)),
            "slips_per_h": slips.size / (case.duration / 3600.0),
            "slip_gap_cv": float(np.std(gaps) / np.mean(gaps)) if gaps.size > 2 else np.nan,
            "cycle_slips_per_h": kslips.size / 2.0}


def _sluggish(case: Any, quiet: dict[str, np.ndarray], quiet_fixed: dict[str, np.ndarray]
              ) -> dict[str, float]:
    K0, Ti0 = good_tuning(case.process())
    sigma = case.noise
    e_q = quiet["sp"] - quiet["pv"]
    e_f = quiet_fixed["sp"] - quiet_fixed["pv"]
    return {"ki_ratio": (K0 / Ti0) / (case.K / case.Ti), "K_ratio": K0 / case.K,
            "Ti_ratio": case.Ti / Ti0,
            "ms_true": sensitivity_peak(case.process(), case.K, case.Ti),
            "peak_err_noise": float(np.max(np.abs(e_q))) / sigma,
            "good_err_share": float(np.mean(np.abs(e_f) > 2 * sigma)),
            "slow_err_share": float(np.mean(np.abs(e_q) > 2 * sigma))}


def one(job: tuple[str, str, int, str | None]) -> dict[str, Any]:
    set_name, label, seed, verdicts = job
    known: dict[str, Any] | None = None
    case = make_case(label, seed)
    if label == "stiction":
        fixed = dataclasses.replace(case, stiction=(0.0, 0.0))
    else:
        K0, Ti0 = good_tuning(case.process())
        fixed = dataclasses.replace(case, K=K0, Ti=Ti0)
    rec, rec_fixed, quiet, quiet_fixed = _pair(case, fixed)
    if verdicts:
        path = os.path.join(verdicts, f"rows_{set_name}.json")
        if os.path.exists(path):
            with open(path) as fh:
                known = next((r for r in json.load(fh)
                              if (r["label"], r["seed"]) == (label, seed)), None)
    if known is None:
        res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"], cv_limits=case.cv_limits)
        verdict, reason = res["verdict"], res["reason"]
    else:
        verdict, reason = known["verdict"], known["reason"]
    row: dict[str, Any] = {
        "set": set_name, "label": label, "seed": seed, "verdict": verdict, "reason": reason,
        "steps": len(case.sp_steps), "loads": len(case.load_steps), "noise": case.noise,
        "vis": _rms(rec["pv"] - rec_fixed["pv"]) / case.noise,
        "vis_clean": _rms(quiet["pv"] - quiet_fixed["pv"]) / case.noise}
    if label == "stiction":
        row.update(_stiction(case, rec))
    else:
        row.update(_sluggish(case, quiet, quiet_fixed))
    return row


def _jobs(sets: list[str], per_class: int, verdicts: str | None
          ) -> list[tuple[str, str, int, str | None]]:
    return [(s, label, BASES[s] + k, verdicts) for s in sets
            for label in ("stiction", "sluggish") for k in range(per_class)]


MEASURES = {"stiction": ("vis", "vis_clean", "slip_pv_noise", "S_cv_noise", "stuck_share",
                         "slips_per_h", "slip_gap_cv", "cycle_slips_per_h"),
            "sluggish": ("vis", "vis_clean", "ki_ratio", "ms_true", "peak_err_noise",
                         "good_err_share", "slow_err_share", "steps")}


def table(rows: list[dict[str, Any]]) -> None:
    """Medians (and ranges) of the oracle measures, hits against misses, per class."""
    for label, names in MEASURES.items():
        mine = [r for r in rows if r["label"] == label]
        hits = [r for r in mine if r["verdict"] == label]
        misses = [r for r in mine if r["verdict"] != label]
        print(f"{label}: {len(hits)} hits, {len(misses)} misses of {len(mine)}")
        for name in names:
            h = np.array([r[name] for r in hits], float)
            m = np.array([r[name] for r in misses], float)
            print(f"  {name:18} hits median {np.nanmedian(h):8.3g} "
                  f"[{np.nanmin(h):.3g}, {np.nanmax(h):.3g}]   misses median "
                  f"{np.nanmedian(m) if m.size else np.nan:8.3g} "
                  f"[{np.nanmin(m) if m.size else np.nan:.3g}, "
                  f"{np.nanmax(m) if m.size else np.nan:.3g}]")
        for r in misses:
            print(f"    miss {r['set']:6} {r['seed']} -> {r['verdict']:11} "
                  + " ".join(f"{n}={r[n]:.3g}" for n in names))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", nargs="+", choices=tuple(BASES), default=list(BASES))
    ap.add_argument("--per-class", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--verdicts", help="directory of the benchmark's rows_SET.json files")
    ap.add_argument("--out", required=True, help="the rows (JSON) to write, or to read "
                    "with --table")
    ap.add_argument("--table", action="store_true", help="print the table of --out")
    args = ap.parse_args()
    if args.table:
        with open(args.out) as fh:
            table(json.load(fh))
        return
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, _jobs(args.sets, args.per_class, args.verdicts),
                             chunksize=4))
    with open(args.out, "w") as fh:
        json.dump(rows, fh, default=float, indent=0)
    print(f"{len(rows)} rows written to {args.out}")


if __name__ == "__main__":
    main()
