"""How fast the watchdog stops a runaway ST program (``WHILE TRUE DO ... END_WHILE``).

    python benchmarks/st_watchdog.py [--runs 20] [--json OUT]

Runs a two-task configuration in real time: task ``fast`` (0.1 s) runs an ST program
that enters ``WHILE TRUE`` in its third scan, task ``slow`` counts. For each
``max_exec_s`` (0.01, 0.05, 0.2 s) and each run: the runaway scan's wall time from its
start to the task's fault with the outputs driven safe (the scan's recorded execution
time), as a multiple of ``max_exec_s``; whether the task faulted with "watchdog", the
output is at its safe value and the other task went on. Target: the trip within
10 x max_exec_s. Prints median and worst per limit.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import tempfile
import textwrap
from pathlib import Path

from plc_runtime.config.registry import build_executor  # noqa: E402
from plc_runtime.config.schema import load_config  # noqa: E402

RUNAWAY = """PROGRAM Runaway
VAR_OUTPUT u : LREAL; n : DINT; END_VAR
u := 5.0; n := n + 1;
IF n >= 3 THEN WHILE TRUE DO u := u + 1.0; END_WHILE END_IF
END_PROGRAM
"""
COUNTER = "PROGRAM Counter\nVAR_OUTPUT k : DINT; END_VAR\nk := k + 1;\nEND_PROGRAM\n"


def config(tmp: Path, max_exec_s: float) -> Path:
    (tmp / "runaway.st").write_text(RUNAWAY)
    (tmp / "counter.st").write_text(COUNTER)
    p = tmp / f"c_{max_exec_s}.yaml"
    p.write_text(textwrap.dedent(f"""
        runtime: {{clock: realtime, duration: 1.5, seed: 1, handoff: none}}
        image:
          - {{name: u, type: REAL, direction: output, initial: 0.0, safe: -1.0}}
          - {{name: k, type: DINT, direction: memory, initial: 0}}
        tasks:
          - name: fast
            interval: 0.1
            watchdog: {{max_exec_s: {max_exec_s}}}
            outputs: [u]
            programs:
              - {{type: st, source: runaway.st, block: Runaway, outputs: {{u: u}},
                  library: false}}
          - name: slow
            interval: 0.1
            outputs: []
            programs:
              - {{type: st, source: counter.st, block: Counter, outputs: {{k: k}},
                  library: false}}
        """))
    return p


def one_run(cfg: Path) -> dict:
    ex = build_executor(load_config(cfg))
    report = ex.run()
    fast, slow = report.tasks
    return {"trip_s": fast["exec_s"]["max"], "faulted": fast["state"] == "FAULT",
            "watchdog": "watchdog" in (fast["fault_reason"] or ""),
            "safe": ex.image["u"] == -1.0,
            "others_ran": slow["state"] == "RUN" and slow["cycles"] >= 10}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    logging.disable(logging.ERROR)  # the expected FAULT lines, once per run
    out: dict[str, dict] = {}
    ok = True
    print(f"{'max_exec_s':>10s} {'runs':>5s} {'median':>9s} {'worst':>9s} {'worst/limit':>12s}"
          "  all tripped, safe, others ran")
    with tempfile.TemporaryDirectory() as tmp:
        for limit in (0.01, 0.05, 0.2):
            cfg = config(Path(tmp), limit)
            runs = [one_run(cfg) for _ in range(args.runs)]
            trips = [r["trip_s"] for r in runs]
            good = all(r["faulted"] and r["watchdog"] and r["safe"] and r["others_ran"]
                       for r in runs)
            worst = max(trips)
            ok &= good and worst <= 10 * limit
            out[str(limit)] = {"runs": args.runs, "median_s": statistics.median(trips),
                               "worst_s": worst, "worst_over_limit": worst / limit,
                               "all_tripped_safe_others_ran": good}
            print(f"{limit:10.3f} {args.runs:5d} {statistics.median(trips):9.4f} {worst:9.4f} "
                  f"{worst / limit:11.2f}x  {good}")
    print(f"target (every trip within 10 x max_exec_s, safe, others ran): "
          f"{'met' if ok else 'NOT met'}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
