"""Time of ``softplc audit`` over N records of 24 h at 1 s (a plant's worth: 1,000).

Writes N CSV records (tag-named columns, epoch seconds) built from a pool of simulated
loops (:mod:`identification.audit.simulate`; a realistic mix: one in five with setpoint
steps), then runs the audit in-process through the same job function and pool as the
command (``--jobs``), timing the records read and audited (no figures: ``--out`` adds a
trend figure per loop, timed apart with ``--figures``). Prints seconds per record and
the extrapolation to 1,000 records, for each N given.

    python benchmarks/audit_speed.py --n 10 20 40 --jobs 2 --json \
        benchmarks/results/audit_speed.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from identification.audit.cli import audit_job
from identification.audit.simulate import make_case, simulate_loop
from identification.worker import map_jobs

POOL = 10
LABELS = ("ok", "ok", "ok", "sluggish", "aggressive", "stiction", "saturated",
          "disturbance", "ok", "sluggish")


def write_pool(folder: Path) -> list[Path]:
    paths = []
    for k in range(POOL):
        case = make_case(LABELS[k], 7000 + k, duration=86400.0, with_sp_steps=(k % 5 == 0))
        rec = simulate_loop(case)
        p = folder / f"pool{k}.csv"
        stamp = 1.7e9 + rec["t"]
        rows = np.column_stack([stamp, rec["pv"], rec["sp"], rec["cv"]])
        with open(p, "w") as fh:
            fh.write(f"Time,TIC-{k}.PV,TIC-{k}.SP,TIC-{k}.OP\n")
            np.savetxt(fh, rows, fmt=("%.0f", "%.4f", "%.4f", "%.3f"), delimiter=",")
        paths.append(p)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--figures", action="store_true")
    ap.add_argument("--json")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="audit_speed_"))
    try:
        pool = write_pool(tmp)
        results = []
        for n in args.n:
            items = []
            for i in range(n):
                dst = tmp / f"TIC-{i:04d}.csv"
                if not dst.exists():
                    shutil.copyfile(pool[i % POOL], dst)
                items.append({"name": str(dst), "path": str(dst)})
            t0 = time.perf_counter()
            replies = map_jobs(audit_job, items, None, max_workers=args.jobs,
                               read={}, cv_limits=(0.0, 100.0), trend=args.figures)
            wall = time.perf_counter() - t0
            ok = sum(bool(r.get("ok")) for r in replies)
            per = wall / n
            results.append({"n": n, "seconds": wall, "per_record": per,
                            "extrapolated_1000": per * 1000, "audited": ok})
            print(f"N={n:4d}: {wall:6.1f} s ({per:.2f} s per record, {ok} audited); "
                  f"1,000 records: {per * 1000:.0f} s at this rate")
        if args.json:
            Path(args.json).write_text(json.dumps({
                "date": time.strftime("%Y-%m-%d"), "jobs": args.jobs,
                "figures": args.figures, "runs": results}, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
