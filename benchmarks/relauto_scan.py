"""RelAuto in a real-time session: the scan never waits for the identification worker.

Runs the autotune session with ``design: RelAuto`` on AMIGO batch process 5 (σ = 0.01,
h = 20 ms) on the wall clock (``--speedup``, default 10: a 2 ms period), twice:

- ``worker``: the real identification worker process (``handoff: process``);
- ``hung``: a worker that takes every job and never answers (a thread pool whose job
  blocks until the run is over), so the experiment can only end on its time limit.

Each scan of the session is timed (``perf_counter`` around the program's ``run``); printed
per case: how the experiment stopped and after how long, the checkpoint jobs handed over,
the scans of the experiment and their execution time (median, p99, max; the scans that
submitted a checkpoint separately), and the task's overruns / skipped slots.

    nice -n 10 python benchmarks/relauto_scan.py [--speedup 10] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _case(name: str, speedup: float) -> dict[str, Any]:
    from test_relauto_session import HUNG, RELAUTO, relauto_config

    import plc_runtime.programs.autotune.handoff as autotune
    from plc_runtime.config.registry import build_executor
    from plc_runtime.core.handoff import JobHandoff

    release = threading.Event()
    handoff = None
    if name == "hung":
        cfg = relauto_config(handoff="none", identify_timeout=20.0, autotune=HUNG)
        handoff = JobHandoff(ThreadPoolExecutor(max_workers=1))
        original = autotune.identify_job
        autotune.identify_job = lambda payload: release.wait() and None  # never answers
    else:
        cfg = relauto_config(autotune=RELAUTO)
    cfg.runtime.clock = "realtime"
    cfg.runtime.speedup = speedup
    executor = build_executor(cfg, handoff=handoff) if handoff else build_executor(cfg)
    session = executor.tasks[0].programs[0]
    scans: list[tuple[str, float, int]] = []
    run = session.run

    def timed(ctx: Any) -> None:
        state = session.plan[0][0]
        before = session.watch.submitted if session.watch is not None else 0
        t0 = time.perf_counter()
        run(ctx)
        dt = time.perf_counter() - t0
        after = session.watch.submitted if session.watch is not None else 0
        scans.append((state, dt, after - before))

    session.run = timed
    try:
        report = executor.run()
    finally:
        release.set()
        if name == "hung":
            autotune.identify_job = original
    exp = [(dt, sub) for state, dt, sub in scans if state == "AUTOTUNE"]
    plain = sorted(dt for dt, sub in exp if not sub)
    submits = [dt for dt, sub in exp if sub]
    meta = session.experiments["new"]["meta"]
    task = report.tasks[0]
    info = session.relauto or {}
    return {
        "case": name, "speedup": speedup, "period_ms": 1e3 * cfg.tasks[0].interval / speedup,
        "stop": info.get("stop"), "experiment_s": meta.get("duration_s"),
        "submitted": info.get("submitted"), "answers": len(info.get("answers") or []),
        "skipped_busy": len(info.get("skipped_busy") or []),
        "experiment_scans": len(exp),
        "exec_ms_p50": 1e3 * statistics.median(plain),
        "exec_ms_p99": 1e3 * plain[int(0.99 * (len(plain) - 1))],
        "exec_ms_max": 1e3 * plain[-1],
        "submit_exec_ms_max": 1e3 * max(submits) if submits else None,
        "overruns": task["overruns"], "skipped_slots": task["skipped_slots"],
        "end": session.report()["end"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    rows = [_case(name, args.speedup) for name in ("worker", "hung")]
    print(f"\ncase    period  {'stop':50} exp [s]  jobs answers skipped  scans"
          "  exec p50/p99/max [ms]  submit max [ms]  overruns skipped-slots  end")
    for r in rows:
        sub = r["submit_exec_ms_max"]
        print(f"{r['case']:7} {r['period_ms']:4.1f} ms  {str(r['stop']):50} "
              f"{r['experiment_s']:7.2f} {r['submitted']:5} {r['answers']:7} "
              f"{r['skipped_busy']:7} {r['experiment_scans']:6}  {r['exec_ms_p50']:.3f}/"
              f"{r['exec_ms_p99']:.3f}/{r['exec_ms_max']:.3f}"
              f"{'':>5}{'-' if sub is None else format(sub, '.3f'):>10}"
              f"  {r['overruns']:8} {r['skipped_slots']:13}  {r['end']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"cases": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
