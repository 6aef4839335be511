"""Does the tuning's certainty cover the true process, checkpoint by checkpoint, and what
does each RelAuto stop rule cost in time and give in safety?

For every batch process (sigma = 0.01, the batch protocol of ``softplc batch``) one long
relay record (``RelNCh0``, N = ``--switches``, default 6 = RelAuto's
``auto_max_switches``) is cut into RelAuto's checkpoint records (``relauto_oracle.
checkpoint``: the data before a stop do not depend on the stop).  Each checkpoint record is
identified as the worker does; then, for the worker's suggested PI (and PID):

* ``truth_ms``: its M_s on the true process, ``truth_iae_ratio``: its load-step IAE on the
  true process over that of AMIGO PI from the true process (the batch's reference);
* ``worst_ms[scale]``: the worst M_s over the uncertainty set
  (:mod:`identification.tuning_certainty`) with the set's spread ``scale`` times the
  covariance's, for each scale of ``SCALES``: the set covers the truth when
  worst_ms >= truth_ms;
* the time to the answer (the record's length plus the worker's latency of the batch,
  ``AUTO_LATENCY_SCANS`` scans) over the classic relay tuner's experiment time.

Then every stop rule is scored on the same cases: ``first`` (the first checkpoint whose
worst M_s <= 2.0), ``confirmed`` (... and the previous checkpoint's too), ``nu-gap``
(today's model certainty, without its confirmation), each at each scale, and with the
per-checkpoint scale table the calibration picks (the smallest scale per checkpoint
whose coverage reaches ``COVERAGE``).  A case no rule stops is counted at the last
checkpoint (the product then ends at ``auto_max_switches``).

    python benchmarks/tuning_certainty_calibration.py [--indices 1-133] [--seed 0]
        [--seeds 1,0] [--jobs 1] [--json OUT[.gz]] [--analyse IN ...] [--table 1=3,2=1]

``--analyse IN ...`` re-scores written results without running anything; the scale table
is calibrated on the first seed (``calibrate``) and checked on the others.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCALES = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
SERIES = ("t", "u", "y", "yf", "phase")
THRESHOLD = 2.0
COVERAGE = 0.90
TARGET = {"ratio": 0.75, "both": 0.97, "worst_truth_ms": 2.0, "coverage": 0.90}


def _base(index: int) -> tuple[Any, float, dict[str, Any]]:
    """(batch entry, its T_u, the batch protocol's experiment parameters)."""
    from plant_sim import amigo_batch

    entry = amigo_batch()[index - 1]
    tu = 2 * math.pi / entry.process().ultimate()[1]
    return entry, tu, {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
                       "timeout": 200 * tu, "gamma": 2.0}


def checkpoint(exp: dict[str, Any], k: int) -> dict[str, Any]:
    """RelAuto's checkpoint-k record cut from a longer relay record: samples up to switch
    k + 1, meta as the sequencer writes it there (the whole record for the last k)."""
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


def _record(index: int, seed: int, switches: int) -> tuple[dict[str, Any], float, float]:
    """(the RelNCh0 record, the classic tuner's experiment time, h)."""
    from plc_runtime.apps.batch import run_experiment

    entry, tu, params = _base(index)
    exp, _ = run_experiment(index, entry.h, 0.01, seed,
                            {**params, "design": f"Rel{switches}Ch0"}, classic=False,
                            max_time=220 * tu)
    exp = {k: (list(v) if k in SERIES else v) for k, v in exp.items()}
    classic, _ = run_experiment(index, entry.h, 0.01, seed, params, classic=True,
                                max_time=220 * tu)
    return exp, float(classic["meta"]["duration_s"]), float(entry.h)


def _truth_set(entry: Any) -> Any:
    from identification.tuning_certainty import ModelSet

    den = np.asarray(entry.den, dtype=float)
    num = np.asarray(entry.num, dtype=float) / den[0]
    return ModelSet("truth", (den[1:] / den[0])[None, :], num[None, :],
                    np.array([float(entry.delay)]), 1.0, 0)


def _iae(mset: Any, pi: dict[str, Any] | None, horizon: float) -> float:
    from identification.tuning_certainty import load_iae

    if not pi or not all(isinstance(pi.get(k), (int, float)) and math.isfinite(pi[k])
                         for k in ("K", "Ti")):
        return math.nan
    return float(load_iae(mset, pi["K"], pi["Ti"], float(pi.get("Td") or 0.0), horizon)[0])


def one_checkpoint(rec: dict[str, Any], entry: Any, truth: Any, horizon: float,
                   iae_ref: float) -> dict[str, Any]:
    """One checkpoint record identified and its suggested PI judged (module doc)."""
    from identification.identify import identify_full
    from identification.metrics import chordal_nugap
    from identification.tuning import sensitivity_peak
    from identification.tuning_certainty import assess, model_set
    from identification.uncertainty import covariance

    idn = identify_full(rec, with_bode=False)
    res = idn.result
    best = res["best"]
    fit = idn.fits[best]
    ex = idn.experiment
    unc = covariance(fit, ex.t, ex.u, ex.y, ex.h)
    pi, pid = res["tuning"].get("pi"), res["tuning"].get("pid")
    out: dict[str, Any] = {"best": best, "nugap_true": float(chordal_nugap(fit.model,
                                                                           truth)[0]),
                           "nugap_certain": bool(res["certainty"].get("certain")),
                           "nugap_bound": res["certainty"].get("nugap_bound"),
                           "inflation": unc.inflation, "pi": pi,
                           "pi_method": res["tuning"].get("pi_method")}
    out["truth_ms"] = float(sensitivity_peak(truth, pi["K"], pi["Ti"]))
    out["truth_pid_ms"] = (float(sensitivity_peak(truth, pid["K"], pid["Ti"], pid["Td"]))
                           if pid else math.nan)
    iae = _iae(_truth_set(entry), pi, horizon)
    out["truth_iae_ratio"] = iae / iae_ref if iae_ref > 0 else math.nan
    worst, p50, wpid, iae_spread = {}, {}, {}, {}
    for s in SCALES:
        a = assess(model_set(fit.model, unc, scale=s), pi, pid, THRESHOLD, nominal=fit.model)
        worst[str(s)] = a["worst_ms"] if a["worst_ms"] is not None else math.inf
        p50[str(s)] = a["ms_p50"]
        wpid[str(s)] = (a.get("pid") or {}).get("worst_ms") or math.inf
        iae_spread[str(s)] = (a.get("iae_load") or {}).get("spread")
    out.update(worst_ms=worst, ms_p50=p50, worst_pid_ms=wpid, iae_spread=iae_spread,
               nominal_ms=float(sensitivity_peak(fit.model, pi["K"], pi["Ti"])))
    rivals = [float(sensitivity_peak(f.model, pi["K"], pi["Ti"]))
              for k, f in idn.fits.items() if k != best and k in res["models"]]
    out["rival_worst_ms"] = max(rivals) if rivals else math.nan
    return out


def one_case(args: tuple[int, int, int]) -> dict[str, Any]:
    """Every checkpoint of one (process, seed) case (module doc)."""
    index, seed, switches = args
    from identification.identify import as_model
    from identification.tuning import amigo, fotd_from_step
    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import AUTO_LATENCY_SCANS

    entry = amigo_batch()[index - 1]
    truth = as_model((list(entry.num), list(entry.den), entry.delay))
    t0 = time.perf_counter()
    exp, t_classic, h = _record(index, seed, switches)
    pi_true = amigo(fotd_from_step(list(entry.num), list(entry.den), entry.delay))["pi"]
    wu = entry.process().ultimate()[1]
    horizon = max(40 * 2 * math.pi / wu, 10 * pi_true["Ti"])
    iae_ref = _iae(_truth_set(entry), pi_true, horizon)
    out: dict[str, Any] = {"index": index, "seed": seed, "classic_s": t_classic, "ck": []}
    n_sw = len(exp["meta"]["switch_times"])
    for k in range(1, n_sw + 1):
        rec = checkpoint(exp, k)
        t_s = float(rec["t"][-1] - rec["t"][0]) + AUTO_LATENCY_SCANS * h
        row: dict[str, Any] = {"k": k, "t_s": t_s, "ratio": t_s / t_classic}
        try:
            row.update(one_checkpoint(rec, entry, truth, horizon, iae_ref))
        except Exception as err:  # noqa: BLE001 - reported
            row["error"] = f"{type(err).__name__}: {err}"
        out["ck"].append(row)
    out["case_s"] = time.perf_counter() - t0
    return out


# --- scoring ------------------------------------------------------------------------------
def _ok(c: dict[str, Any]) -> bool:
    return (math.isfinite(c["truth_ms"]) and c["truth_ms"] <= 1.6
            and math.isfinite(c["truth_iae_ratio"]) and c["truth_iae_ratio"] <= 1.1)


def _worst(c: dict[str, Any], scale: float) -> float:
    v = c["worst_ms"].get(str(scale))
    return math.inf if v is None else float(v)


def stop_at(case: dict[str, Any], rule: str, scales: dict[int, float]) -> dict[str, Any]:
    """The checkpoint ``rule`` stops ``case`` at (the last one when none)."""
    ck = [c for c in case["ck"] if "error" not in c]
    for i, c in enumerate(ck):
        s = scales.get(c["k"], scales.get(max(scales)))
        if rule == "nu-gap" and c["nugap_certain"]:
            return c
        certain = _worst(c, s) <= THRESHOLD
        if rule == "first" and certain:
            return c
        if rule == "confirmed" and certain and i >= 1:
            sp = scales.get(ck[i - 1]["k"], s)
            if _worst(ck[i - 1], sp) <= THRESHOLD:
                return c
    return ck[-1]


def score(cases: list[dict[str, Any]], rule: str, scales: dict[int, float]) -> dict[str, Any]:
    stops = [(stop_at(c, rule, scales), c) for c in cases]
    ratio = [s["ratio"] for s, _ in stops]
    cov = [_worst(s, scales.get(s["k"], scales.get(max(scales)))) >= s["truth_ms"]
           for s, _ in stops]
    ks = [s["k"] for s, _ in stops]
    return {"rule": rule, "scales": {str(k): v for k, v in scales.items()},
            "ratio_median": float(np.median(ratio)),
            "both": float(np.mean([_ok(s) for s, _ in stops])),
            "truth_ms_max": float(np.max([s["truth_ms"] for s, _ in stops])),
            "truth_ms_median": float(np.median([s["truth_ms"] for s, _ in stops])),
            "coverage": float(np.mean(cov)),
            "stopped_at": {str(k): int(ks.count(k)) for k in sorted(set(ks))}}


def calibrate(cases: list[dict[str, Any]]) -> dict[int, float]:
    """Per checkpoint, the smallest scale of ``SCALES`` whose certain answers (worst M_s
    <= THRESHOLD) are safe on the truth: the suggested PI meets M_s <= 1.6 and load IAE
    <= 1.1 x the reference on ``TARGET["both"]`` of them, its M_s on the truth stays <=
    THRESHOLD on all of them, and the set's worst M_s covers the truth's on ``COVERAGE``
    of them (the largest scale when none does).  Conditioned on being certain, because a
    stop at the first certain answer selects the records whose set came out narrow."""
    out: dict[int, float] = {}
    ks = sorted({c["k"] for case in cases for c in case["ck"] if "error" not in c})
    for k in ks:
        rows = [c for case in cases for c in case["ck"] if c["k"] == k and "error" not in c]
        out[k] = SCALES[-1]
        for s in SCALES:
            cert = [c for c in rows if _worst(c, s) <= THRESHOLD]
            if not cert:
                continue
            if (np.mean([_ok(c) for c in cert]) >= TARGET["both"]
                    and max(c["truth_ms"] for c in cert) <= THRESHOLD
                    and np.mean([_worst(c, s) >= c["truth_ms"] for c in cert]) >= COVERAGE):
                out[k] = s
                break
    return out


def analyse(cases: list[dict[str, Any]],
            table: dict[int, float] | None = None) -> dict[str, Any]:
    ks = sorted({c["k"] for case in cases for c in case["ck"] if "error" not in c})
    print(f"{len(cases)} cases; per checkpoint: time/classic median, PI on the truth "
          "(M_s<=1.6 and IAE<=1.1 ref), coverage of the truth's M_s by the set's worst "
          "per scale")
    print("  k  t/classic  both   ν-certain  " + "  ".join(f"cov@{s:g}" for s in SCALES)
          + "  rivals")
    per_ck = []
    for k in ks:
        rows = [c for case in cases for c in case["ck"] if c["k"] == k and "error" not in c]
        cov = {str(s): float(np.mean([_worst(c, s) >= c["truth_ms"] for c in rows]))
               for s in SCALES}
        cert = {str(s): float(np.mean([_worst(c, s) <= THRESHOLD for c in rows]))
                for s in SCALES}
        riv = float(np.mean([max(_worst(c, 1.0), c["rival_worst_ms"]) >= c["truth_ms"]
                             for c in rows]))
        row = {"k": k, "cases": len(rows),
               "ratio_median": float(np.median([c["ratio"] for c in rows])),
               "both": float(np.mean([_ok(c) for c in rows])),
               "nugap_certain": float(np.mean([c["nugap_certain"] for c in rows])),
               "coverage": cov, "certain": cert, "coverage_with_rivals": riv}
        per_ck.append(row)
        print(f"{k:3d} {row['ratio_median']:9.2f} {100 * row['both']:5.1f}% "
              f"{100 * row['nugap_certain']:8.1f}%  "
              + "  ".join(f"{100 * cov[str(s)]:5.1f}%" for s in SCALES)
              + f"  {100 * riv:5.1f}%")
    own = calibrate(cases)
    print(f"scale per checkpoint calibrated on these cases: {own}")
    if table is None:
        table = own
    else:
        print(f"scored with the given table: {table}")
    rules = []
    print("rule        scales                      t/classic  both    max M_s  cover  stops")
    variants: list[tuple[str, dict[int, float]]] = [("nu-gap", {1: 1.0})]
    for rule in ("first", "confirmed"):
        variants += [(rule, {1: s}) for s in SCALES] + [(rule, table)]
    for rule, sc in variants:
        r = score(cases, rule, sc)
        rules.append(r)
        print(f"{rule:10s} {json.dumps(r['scales']):28s} {r['ratio_median']:8.2f} "
              f"{100 * r['both']:6.1f}% {r['truth_ms_max']:7.2f} {100 * r['coverage']:6.1f}% "
              f"{r['stopped_at']}")
    return {"checkpoints": per_ck, "calibrated_scales": {str(k): v for k, v in own.items()},
            "scored_scales": {str(k): v for k, v in table.items()},
            "rules": rules, "target": TARGET}


KEEP = ("k", "ratio", "best", "truth_ms", "truth_iae_ratio", "worst_ms", "nugap_certain",
        "nominal_ms", "rival_worst_ms")


def _compact(cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The fields the scoring reads, rounded (the result file stays small)."""
    def rnd(x: Any) -> Any:
        if isinstance(x, float):
            return round(x, 6) if math.isfinite(x) else None
        if isinstance(x, dict):
            return {k: rnd(v) for k, v in x.items()}
        return x

    return [{"index": c["index"], "seed": c["seed"], "classic_s": rnd(c["classic_s"]),
             "ck": [rnd({k: x.get(k) for k in KEEP}) if "error" not in x else x
                    for x in c["ck"]]} for c in cases]


def _table(text: str | None) -> dict[int, float] | None:
    """``"1=3,2=1"`` -> {1: 3.0, 2: 1.0}; None without text."""
    if not text:
        return None
    return {int(k): float(v) for k, v in (p.split("=") for p in text.split(","))}


def report(per_seed: dict[int, list[dict[str, Any]]], table: dict[int, float] | None,
           out: Path | None, protocol: dict[str, Any]) -> None:
    """Calibrate on the first seed (unless ``table``), score every seed with that table,
    write the result file."""
    seeds = list(per_seed)
    if table is None:
        table = calibrate(per_seed[seeds[0]])
        print(f"table calibrated on seed {seeds[0]}: {table}")
    result: dict[str, Any] = {"protocol": protocol, "table": {str(k): v for k, v in
                                                               table.items()}, "seeds": {}}
    for seed in seeds:
        print(f"\n--- seed {seed} ---")
        result["seeds"][str(seed)] = {"summary": analyse(per_seed[seed], table),
                                      "cases": _compact(per_seed[seed])}
    if out:
        import gzip

        from identification.fileio import json_safe

        text = json.dumps(json_safe(result), separators=(",", ":"))
        if out.suffix == ".gz":
            out.write_bytes(gzip.compress(text.encode("utf-8"), 9))
        else:
            out.write_text(text, encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--indices", default="1-133")
    ap.add_argument("--seeds", default="1,0",
                    help="noise seeds; the table is calibrated on the first (default 1,0)")
    ap.add_argument("--switches", type=int, default=6)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--analyse", type=Path, nargs="+", metavar="IN",
                    help="re-score written results (one file per seed, or one result file)")
    ap.add_argument("--table", metavar="K=S,...",
                    help="score with this scale per checkpoint instead of calibrating")
    a = ap.parse_args()
    table = _table(a.table)
    protocol = {"indices": a.indices, "switches": a.switches, "noise": 0.01,
                "threshold_ms": THRESHOLD, "scales": SCALES, "date": time.strftime("%Y-%m-%d")}
    if a.analyse:
        per_seed: dict[int, list[dict[str, Any]]] = {}
        for path in a.analyse:
            import gzip

            raw = path.read_bytes()
            data = json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
            if "seeds" in data:
                per_seed.update({int(k): v["cases"] for k, v in data["seeds"].items()})
                protocol = data.get("protocol", protocol)
            else:
                per_seed[int(data["cases"][0]["seed"])] = data["cases"]
                protocol = {**protocol, **data.get("protocol", {})}
        report(per_seed, table, a.json, protocol)
        return 0
    from plc_runtime.apps.batch import parse_indices

    t0 = time.perf_counter()
    per_seed = {}
    for seed in (int(v) for v in a.seeds.split(",")):
        jobs = [(i, seed, a.switches) for i in parse_indices(a.indices)]
        with ProcessPoolExecutor(max_workers=max(a.jobs, 1)) as pool:
            per_seed[seed] = list(pool.map(one_case, jobs))
    wall = time.perf_counter() - t0
    errors = [(c["index"], c["seed"], x["k"], x["error"]) for cs in per_seed.values()
              for c in cs for x in c["ck"] if "error" in x]
    print(f"wall {wall:.0f} s; identification errors {len(errors)} {errors[:3]}")
    report(per_seed, table, a.json, {**protocol, "wall_s": wall})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
