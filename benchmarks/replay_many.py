"""``softplc replay LOG... --out DIR``: many logs one after the other, on the local pool, on Dask.

Writes ``--logs`` synthetic Rel2Ch0 experiment logs (CSV, σ = 0.002, h = 0.1 s) of
alternating processes (an SOTD and an FOTD with delay) to a temporary directory, then
identifies all of them (models fotd,sotd,soztd, no Bode data) three ways and prints the
wall time of each and its ratio to the first:

- ``sequential``: ``softplc replay LOG --json`` once per log, in this process;
- ``pool``: ``softplc replay LOG... --out DIR --jobs N`` (local process pool);
- ``dask local``: the same with ``--dask local`` (a LocalCluster of N worker processes,
  started and closed inside the command: its start-up is in the figure).

Every way must identify every log (exit 0). On this shared 2-core machine the parallel
figures are bounded by 2 cores; a real cluster is the point of ``--dask ADDRESS``.

    nice -n 10 python benchmarks/replay_many.py [--logs 8] [--jobs 2] [--json OUT]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROCESSES = (([0.1], [1.0, 0.7, 0.1], 1.5), ([1.0], [4.0, 1.0], 0.5))


def _write_logs(folder: Path, n: int) -> list[str]:
    from identification.experiment import Experiment
    from identification.readers.csv_log import write_csv
    from identification.synthetic import relay_experiment

    paths = []
    for k in range(n):
        loop = folder / f"loop{k + 1:02d}"
        loop.mkdir()
        path = loop / "experiment.csv"
        write_csv(str(path), Experiment.from_dict(relay_experiment(
            *PROCESSES[k % 2], h=0.1, design="Rel2Ch0", noise_sigma=0.002, seed=k)))
        paths.append(str(path))
    return paths


def _timed(argv: list[str]) -> tuple[float, int]:
    from plc_runtime.apps.cli import main

    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return time.perf_counter() - t0, rc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    common = ["--no-bode"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        logs = _write_logs(Path(tmp), args.logs)
        t0 = time.perf_counter()
        codes = [_timed(["replay", log, *common, "--json", f"{tmp}/{k}.json"])[1]
                 for k, log in enumerate(logs)]
        rows.append(("sequential", time.perf_counter() - t0, max(codes)))
        wall, rc = _timed(["replay", *logs, *common, "--out", f"{tmp}/pool",
                           "--jobs", str(args.jobs)])
        rows.append((f"pool --jobs {args.jobs}", wall, rc))
        wall, rc = _timed(["replay", *logs, *common, "--out", f"{tmp}/dask", "--dask",
                           "local", "--jobs", str(args.jobs)])
        rows.append((f"dask local --jobs {args.jobs}", wall, rc))
    base = rows[0][1]
    print(f"\n{args.logs} logs (Rel2Ch0, 3 models each)")
    print(f"{'way':24} {'wall [s]':>9} {'ratio':>7}  exit")
    for name, wall, rc in rows:
        print(f"{name:24} {wall:9.2f} {wall / base:7.2f}  {rc}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"logs": args.logs, "jobs": args.jobs,
             "rows": [{"way": n, "wall_s": w, "ratio": w / base, "exit": rc}
                      for n, w, rc in rows]}, indent=1))
    return 0 if all(rc == 0 for _, _, rc in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
