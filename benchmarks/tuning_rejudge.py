"""Re-tune the identified models of a stored batch run and judge the tunings on the truth.

    python benchmarks/tuning_rejudge.py RECORDS.json [--ms-limit-pi 2.0] [--ms-limit-pid 1.6]
                                        [--jobs 2] [--json OUT]

Takes the best model of every record of a ``softplc batch --json`` file (no experiment, no
identification: the models as stored), tunes it with the current ``identification.tuning``
and ``top_tuning`` (with the given M_s limits for the MIGO fallback), and judges the
suggested PI and PID on the true process exactly as the batch does
(``identification.truth.judge_on_truth``: M_s, load IAE / that of AMIGO PI from the
truth's step-response FOTD). Prints per design the fraction with M_s <= 1.6 and load IAE
<= 1.1x ("both"), and the misses. Used to choose the fallback limits without re-running
the experiments (the batch's tuning criteria).
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import identification.tuning as TUNING  # noqa: E402  (the module, for its limits)
from identification.models import Model  # noqa: E402
from identification.truth import judge_on_truth, load_iae  # noqa: E402
from identification.tuning import amigo, fotd_from_step, tune  # noqa: E402
from plant_sim import amigo_batch  # noqa: E402


def _both(j: dict[str, float]) -> bool:
    return (math.isfinite(j["ms"]) and j["ms"] <= 1.6 and math.isfinite(j["iae_ratio"])
            and j["iae_ratio"] <= 1.1)


def judge_process(job: tuple[int, list[dict[str, Any]], float, float]) -> list[dict[str, Any]]:
    """Every stored record of one process: re-tuned, judged on the truth."""
    index, records, limit_pi, limit_pid = job
    TUNING.MS_LIMIT, TUNING.MS_LIMIT_PID = limit_pi, limit_pid
    entry = amigo_batch()[index - 1]
    process = entry.process()
    _, wu = process.ultimate()
    tu = 2 * math.pi / wu
    pi_true = amigo(fotd_from_step(list(entry.num), list(entry.den), entry.delay))["pi"]
    horizon = max(40 * tu, 10 * pi_true["Ti"])
    reference = load_iae(process, pi_true, horizon)
    out = []
    for r in records:
        b = r["models"][r["best"]]
        m = Model(tuple(b["num"]), tuple(b["den"]), float(b["delay"]), r["best"])
        tunings = tune(m, with_migo=r["best"] != "fotd")
        top = TUNING.top_tuning(r["best"], tunings)
        res: dict[str, Any] = {"index": index, "design": r["design"], "seed": r.get("seed"),
                               "fotd_method": tunings["fotd_equivalent"]["method"],
                               "pi_method": top["pi_method"], "pid_method": top["pid_method"]}
        for kind in ("pi", "pid"):
            j = judge_on_truth(entry, process, top[kind], reference, horizon)
            res[kind] = {"ms": j["ms"], "iae_ratio": j["iae_ratio"]}
        out.append(res)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("records", type=Path, help="a softplc batch --json file")
    p.add_argument("--ms-limit-pi", type=float, default=TUNING.MS_LIMIT)
    p.add_argument("--ms-limit-pid", type=float, default=TUNING.MS_LIMIT_PID)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", type=Path, metavar="OUT")
    args = p.parse_args()
    by_index: dict[int, list[dict[str, Any]]] = {}
    for r in json.loads(args.records.read_text())["records"]:
        if "error" not in r and r.get("best") in r.get("models", {}):
            by_index.setdefault(r["index"], []).append(r)
    jobs = [(i, rs, args.ms_limit_pi, args.ms_limit_pid) for i, rs in sorted(by_index.items())]
    with ProcessPoolExecutor(args.jobs) as ex:
        results = [x for chunk in ex.map(judge_process, jobs) for x in chunk]
    print(f"M_s limits for the MIGO fallback: PI {args.ms_limit_pi}, PID {args.ms_limit_pid}")
    print(f"{'design':8s} {'cases':>5s} {'PI both':>8s} {'PID both':>9s}  misses (index, M_s, "
          "IAE/ref, method)")
    for design in sorted({r["design"] for r in results}):
        rs = [r for r in results if r["design"] == design]
        pi = 100 * sum(_both(r["pi"]) for r in rs) / len(rs)
        pid = 100 * sum(_both(r["pid"]) for r in rs) / len(rs)
        misses = [(r["index"], round(r["pi"]["ms"], 2), round(r["pi"]["iae_ratio"], 2),
                   r["pi_method"]) for r in rs if not _both(r["pi"])]
        print(f"{design:8s} {len(rs):5d} {pi:7.1f}% {pid:8.1f}%  PI {misses}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
