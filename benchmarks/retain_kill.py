"""RETAIN under SIGKILL, and what a store costs the scan (plc_runtime/core/retain.py).

    nice -n 10 python benchmarks/retain_kill.py [--kills 100] [--seed 1]
        [--json benchmarks/results/retain_kill.json]

**Kills.** A writer process (forked) warm-restarts from the store, then applies a new
tuning every 0.5 ms (PID K = n, Ti = 2n + 1, Td = n / 4: a mixed store would break the
relation) and runs ``Retainer.after_scan`` with a 2 ms rate limit, appending to a
journal the K of every store once it is on disk.  After a random 5-60 ms it is killed
with SIGKILL, and the store is read back as the next start reads it.  Counted: stores
unreadable (the target: 0 of 100), stores that are not one tuning (mixed), stores older
than the last one the writer had confirmed, warm restarts that did not resume from the
store.  The same store file serves every cycle, like one controller power-cycled 100
times.

**Scan cost.** A PID program's retained values stored through ``after_scan`` with the
rate limit at 0 (a store after every scan): the time ``after_scan`` takes in the scan
thread (snapshot, compare, hand-off to the writer thread), against the time of the store
itself (JSON, checksum, write, fsync, rename, directory fsync: what the scan would wait
for if it stored in line).  Medians and p99 of N scans.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from function_blocks.pid import PID
from plc_runtime.core.retain import Retainer, RetainError, read_store, write_store

KEY = "control/loop"
APPLY_EVERY_S = 0.0005
INTERVAL_S = 0.002


class LoopProgram:
    """A program holding one PID (what a store retains)."""

    name = "loop"

    def __init__(self) -> None:
        self.pid = PID(K=0.0, Ti=1.0)


def _writer(store: Path, journal: Path) -> None:
    """The killed process: warm restart, then new tunings and stores until SIGKILL."""
    program = LoopProgram()
    retainer = Retainer(store, [SimpleNamespace(name="control", programs=[program])],
                        interval=INTERVAL_S)
    retainer.load()
    retainer.apply()
    fd = os.open(journal, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.write(fd, f"restored {program.pid.K!r}\n".encode())

    def stored(seq: int, records: dict[str, Any]) -> None:
        os.write(fd, f"stored {records[KEY]['pid']['K']!r}\n".encode())

    retainer.on_stored = stored
    retainer.start()
    k = int(program.pid.K)
    while True:
        k += 1
        program.pid.K, program.pid.Ti, program.pid.Td = float(k), 2.0 * k + 1.0, k / 4.0
        os.write(fd, f"applied {float(k)!r}\n".encode())
        retainer.after_scan()
        time.sleep(APPLY_EVERY_S)


def _journal(path: Path) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"restored": [], "stored": [], "applied": []}
    if path.exists():
        for line in path.read_text().splitlines():
            kind, _, value = line.partition(" ")
            if kind in out and value:
                out[kind].append(float(value))
    return out


def kill_campaign(kills: int, directory: Path, seed: int = 1, min_s: float = 0.005,
                  max_s: float = 0.06) -> dict[str, Any]:
    """``kills`` SIGKILLed writers on one store; the counts of the module doc."""
    rng = random.Random(seed)
    store = directory / "retain.json"
    counts = {"kills": 0, "unreadable": 0, "mixed": 0, "older_than_confirmed": 0,
              "newer_than_applied": 0, "no_store_yet": 0, "restart_not_from_store": 0}
    errors: list[str] = []
    previous: float | None = None
    for i in range(kills):
        journal = directory / f"journal{i}.txt"
        pid = os.fork()
        if pid == 0:   # the child: never returns
            try:
                _writer(store, journal)
            finally:
                os._exit(1)
        time.sleep(rng.uniform(min_s, max_s))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        counts["kills"] += 1
        log = _journal(journal)
        if previous is not None and log["restored"] and log["restored"][0] != previous:
            counts["restart_not_from_store"] += 1
        if not store.exists():
            counts["no_store_yet"] += 1
            continue
        try:
            data = read_store(store)
        except RetainError as exc:
            counts["unreadable"] += 1
            errors.append(str(exc))
            continue
        pid_vals = data["programs"][KEY]["pid"]
        k = pid_vals["K"]
        if pid_vals["Ti"] != 2.0 * k + 1.0 or pid_vals["Td"] != k / 4.0:
            counts["mixed"] += 1
        if log["stored"] and k < log["stored"][-1]:
            counts["older_than_confirmed"] += 1
        if log["applied"] and k > log["applied"][-1]:
            counts["newer_than_applied"] += 1
        previous = k
        journal.unlink(missing_ok=True)
    counts["last_K"] = previous
    counts["errors"] = errors[:5]
    return counts


def scan_cost(scans: int, directory: Path) -> dict[str, float]:
    """after_scan's time in the scan thread vs the store's own time (module doc)."""
    program = LoopProgram()
    retainer = Retainer(directory / "cost.json",
                        [SimpleNamespace(name="control", programs=[program])], interval=0.0)
    retainer.start()
    scan_us: list[float] = []
    for k in range(scans):
        program.pid(0.01, r=1.0, y=0.5 + 1e-3 * k)   # xi and u change every scan
        t0 = time.perf_counter()
        retainer.after_scan()
        scan_us.append((time.perf_counter() - t0) * 1e6)
        time.sleep(0.002)
    retainer.close()
    store_ms = []
    records = {KEY: {"pid": program.pid.snapshot(retain_only=True)}}
    for k in range(min(scans, 200)):
        t0 = time.perf_counter()
        write_store(directory / "inline.json", records, k)
        store_ms.append((time.perf_counter() - t0) * 1e3)

    def pct(values: list[float], q: float) -> float:
        ordered = sorted(values)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))]

    return {"after_scan_median_us": statistics.median(scan_us),
            "after_scan_p99_us": pct(scan_us, 0.99), "after_scan_max_us": max(scan_us),
            "store_median_ms": statistics.median(store_ms), "store_p99_ms": pct(store_ms, 0.99),
            "stores_written": retainer.stats["stores"], "scans": scans}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kills", type=int, default=100)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--scans", type=int, default=1000)
    p.add_argument("--json", metavar="OUT")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="retain-kill-") as tmp:
        t0 = time.perf_counter()
        kills = kill_campaign(args.kills, Path(tmp), args.seed)
        kills["wall_s"] = round(time.perf_counter() - t0, 2)
        cost = scan_cost(args.scans, Path(tmp))
    print(f"SIGKILL x {kills['kills']}: unreadable {kills['unreadable']}, mixed "
          f"{kills['mixed']}, older than the last confirmed store "
          f"{kills['older_than_confirmed']}, restart not from the store "
          f"{kills['restart_not_from_store']}, no store yet {kills['no_store_yet']}; last "
          f"K {kills['last_K']}; {kills['wall_s']} s")
    print(f"scan cost of a store (after_scan, {cost['scans']} scans): median "
          f"{cost['after_scan_median_us']:.1f} us, p99 {cost['after_scan_p99_us']:.1f} us, "
          f"max {cost['after_scan_max_us']:.1f} us; the store itself (write + fsync + "
          f"rename): median {cost['store_median_ms']:.2f} ms, p99 {cost['store_p99_ms']:.2f} ms")
    if args.json:
        Path(args.json).write_text(json.dumps({"kills": kills, "scan_cost": cost,
                                               "date": time.strftime("%Y-%m-%d")},
                                              indent=1) + "\n")
    return 0 if kills["unreadable"] == 0 and kills["mixed"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["kill_campaign", "scan_cost", "main"]
