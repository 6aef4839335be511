"""Time of ``softplc audit`` over N records of 24 h at 1 s (a plant's worth: 1,000).

Writes N CSV records (86,400 samples each; tag-named columns, epoch seconds) copied from
a pool of 10 simulated loops (:mod:`identification.audit.simulate`; one in five with
setpoint steps), then audits them through the command's own path
(:func:`identification.audit.cli.audit_records`: the local process pool of ``--jobs``
workers, or ``--dask local|ADDRESS``), timing the records read and audited (no figures:
``--figures`` adds the trend PNG per loop). Prints the wall time per N, the linear fit
(seconds per further record, start-up) and its figure for 1,000 records, the load average
while measuring, the CPU seconds the jobs used in their workers (and so the cores they
got on the shared machine), and the mean CPU time of one record in one process (the work
itself: on an idle machine the pool needs about N x that / jobs, plus its start-up).

    python benchmarks/audit_speed.py --n 20 100 1000 --jobs 2 --json \
        benchmarks/results/audit_speed.json
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # as in the audit's workers (identification.audit.run)

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from identification.audit.cli import audit_job, audit_records  # noqa: E402
from identification.audit.simulate import make_case, simulate_loop  # noqa: E402

POOL = 10
LABELS = ("ok", "ok", "ok", "sluggish", "aggressive", "stiction", "saturated",
          "disturbance", "ok", "sluggish")
OPTIONS = {"read": {}, "cv_limits": (0.0, 100.0), "K": None, "Ti": None}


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


def cpu_per_record(pool: list[Path], figures: bool) -> tuple[float, list[str]]:
    """Mean CPU seconds of one record's job in this process over the pool (the mix of the
    N records; after one warm-up pass), and the pool's verdicts."""
    opts = {**OPTIONS, "trend": figures}
    verdicts = [audit_job({"name": str(p), "path": str(p)}, **opts)["loop"]["verdict"]
                for p in pool]
    cpu = []
    for p in pool:
        t0 = time.process_time()
        audit_job({"name": str(p), "path": str(p)}, **opts)
        cpu.append(time.process_time() - t0)
    return float(np.mean(cpu)), verdicts


def measure(paths: list[str], n: int, args: argparse.Namespace,
            expected: list[str]) -> dict[str, float]:
    """One audit of the first n records: wall, the jobs' CPU, the load while it ran."""
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    replies = audit_records(paths[:n], {**OPTIONS, "trend": args.figures},
                            jobs=args.jobs, dask=args.dask)
    wall = time.perf_counter() - t0
    load = (load0 + os.getloadavg()[0]) / 2
    ok = sum(bool(r.get("ok")) for r in replies)
    used = sum(float(r.get("cpu", 0.0)) for r in replies)
    same = sum(bool(r.get("ok")) and r["loop"]["verdict"] == expected[i % POOL]
               for i, r in enumerate(replies))
    print(f"N={n:5d}: {wall:7.1f} s ({wall / n:.3f} s per record, {ok} audited, "
          f"{same} with the pool's verdict); the jobs' CPU {used:.1f} s, "
          f"{used / wall:.2f} cores on average; load average {load:.1f}")
    return {"n": n, "seconds": wall, "per_record": wall / n, "audited": ok,
            "same_verdicts": same, "load_average": load, "job_cpu": used,
            "cores_used": used / wall}


def write_json(path: str, executor: str, entry: dict[str, object]) -> None:
    """The result file: one entry per executor (a run replaces its own, keeps the other)."""
    try:
        doc = json.loads(Path(path).read_text())
        executors = dict(doc.get("executors", {}))
    except (OSError, ValueError, AttributeError):
        executors = {}
    executors[executor] = entry
    Path(path).write_text(json.dumps({"benchmark": "audit_speed", "executors": executors},
                                     indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[20, 100, 1000])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--dask", metavar="ADDRESS", help="'local' or a scheduler's address")
    ap.add_argument("--figures", action="store_true")
    ap.add_argument("--json")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="audit_speed_"))
    try:
        pool = write_pool(tmp)
        cpu, expected = cpu_per_record(pool, args.figures)
        print(f"one record in one process: {cpu:.3f} s CPU (mean of the {POOL} of the pool)")
        paths = []
        for i in range(max(args.n)):
            dst = tmp / f"TIC-{i:04d}.csv"
            shutil.copyfile(pool[i % POOL], dst)
            paths.append(str(dst))
        runs = [measure(paths, n, args, expected) for n in args.n]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    fit = None
    if len(runs) >= 2:
        slope, start = np.polyfit([r["n"] for r in runs], [r["seconds"] for r in runs], 1)
        fit = {"per_record": float(slope), "start": float(start),
               "for_1000": float(start + 1000 * slope)}
        print(f"linear fit: {slope:.3f} s per further record after {start:.1f} s; "
              f"1,000 records: {start + 1000 * slope:.0f} s")
    if args.json:
        write_json(args.json, f"dask {args.dask}" if args.dask else "local pool", {
            "date": time.strftime("%Y-%m-%d"), "jobs": args.jobs, "figures": args.figures,
            "cpu_per_record": cpu, "cpu_1000_per_worker": cpu * 1000 / args.jobs,
            "runs": runs, "fit": fit})


if __name__ == "__main__":
    main()
