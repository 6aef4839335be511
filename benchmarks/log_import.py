"""Bounded log input: how long the importer takes to read a
large CSV, to refuse one beyond the documented maximum, and to refuse damaged values
before any fit; and the identification time per log length (the reason for the maximum).

    nice -n 10 python benchmarks/log_import.py [--json benchmarks/results/log_import.json]

Prints one line per case: wall seconds (median of --repeat runs) and the outcome.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from identification.errors import LogError
from identification.experiment import MAX_SAMPLES, Experiment
from identification.identify import identify
from identification.readers import read_log
from identification.synthetic import relay_experiment


def _csv(path: Path, t: np.ndarray, u: np.ndarray, y: np.ndarray) -> Path:
    with open(path, "w") as fh:
        fh.write("t,u,y\n")
        for row in zip(t.tolist(), u.tolist(), y.tolist(), strict=True):
            fh.write(",".join(repr(v) for v in row) + "\n")
    return path


def _timed(fn, repeat: int) -> tuple[float, str]:
    times, outcome = [], ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            r = fn()
            outcome = f"ok ({r})"
        except LogError as exc:
            outcome = f"refused: {exc.reason[:90]}"
        times.append(time.perf_counter() - t0)
    return statistics.median(times), outcome


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)
    rows = []
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)

        def synthetic(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            t = 0.01 * np.arange(n)
            u = np.where((np.arange(n) // 500) % 2 == 0, 1.0, -1.0)
            return t, u, np.cumsum(u) * 1e-3 + rng.normal(0, 0.01, n)

        cases = []
        for n in (10_000, 100_000, MAX_SAMPLES):
            cases.append((f"read {n} rows", _csv(d / f"n{n}.csv", *synthetic(n)), {}))
        cases.append((f"refuse {MAX_SAMPLES + 1000} rows (> MAX_SAMPLES)",
                      _csv(d / "big.csv", *synthetic(MAX_SAMPLES + 1000)), {}))
        t, u, y = synthetic(5000)
        t1 = t.copy()
        t1[2500] = 1e8
        cases.append(("refuse one t = 1e8", _csv(d / "t1e8.csv", t1, u, y), {}))
        t2 = t.copy()
        t2[2500:] += 1e6
        cases.append(("refuse a gap of 1e6 s", _csv(d / "gap.csv", t2, u, y), {}))
        cases.append(("refuse y of 1e300", _csv(d / "y1e300.csv", t, u, y * 0 + 1e300), {}))
        cases.append(("refuse t scaled by 1e-300", _csv(d / "tiny.csv", t * 1e-300, u, y), {}))
        for name, path, opts in cases:
            sec, outcome = _timed(lambda p=path, o=opts: read_log(p, **o).t.size, args.repeat)
            size = path.stat().st_size / 2**20
            rows.append({"case": name, "file_MiB": round(size, 1), "seconds": sec,
                         "outcome": outcome})
            print(f"{name:42s} {size:7.1f} MiB {sec:8.3f} s  {outcome}", flush=True)
        for h in (0.1, 0.02):
            e = Experiment.from_dict(relay_experiment([1.0], [100.0, 20.0, 1.0], 2.0, h=h,
                                                      design="Rel2Ch2", noise_sigma=0.01))
            sec, _ = _timed(lambda e=e: identify(e, with_bode=False)["best"], 1)
            rows.append({"case": f"identify {e.t.size} samples", "seconds": sec})
            print(f"{'identify ' + str(e.t.size) + ' samples':42s} {'':11s} {sec:8.3f} s",
                  flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"max_samples": MAX_SAMPLES, "rows": rows},
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
