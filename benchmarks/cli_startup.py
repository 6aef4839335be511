"""Start-up cost of ``softplc replay MISSING.csv``: CPU time until the missing file is reported.

Target: ``softplc replay`` start-up (a missing file reported) <= 0.3 s CPU.
Each repeat runs a fresh child ``python -m plc_runtime.apps.cli replay <missing>.csv`` and
takes its user + system CPU time from ``resource.getrusage(RUSAGE_CHILDREN)`` (the
difference before/after the child; CPU, not wall time, so a loaded machine matters less).
The child must exit with code 2 and name the file.  Also listed: which heavy modules
(numpy, scipy, matplotlib, cantools, can) the child had imported when it reported the error.
For comparison the same is measured for a bare ``python -c pass`` (the interpreter's floor).

    python benchmarks/cli_startup.py [--repeats 7] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "matplotlib", "cantools", "can")
TARGET_S = 0.3
PROBE = ("import sys; from plc_runtime.apps.cli import main; rc = main(['replay', sys.argv[1]]);"
         "heavy = sorted({m.split('.')[0] for m in sys.modules} & set(sys.argv[2].split(',')));"
         "print('HEAVY=' + ','.join(heavy)); raise SystemExit(rc)")


def child_cpu(cmd: list[str]) -> tuple[float, subprocess.CompletedProcess[str]]:
    """CPU seconds (user + system) of one child process running ``cmd``, and its result."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, proc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    missing = str(Path(tempfile.gettempdir()) / "softplc-no-such-log.csv")
    if Path(missing).exists():
        print(f"{missing} exists; remove it first", file=sys.stderr)
        return 2
    cli = [sys.executable, "-m", "plc_runtime.apps.cli", "replay", missing]
    floor_cpu, cli_cpu = [], []
    child_cpu(cli)  # warm-up: the .pyc files and the page cache
    for _ in range(args.repeats):
        floor_cpu.append(child_cpu([sys.executable, "-c", "pass"])[0])
        cpu, proc = child_cpu(cli)
        if proc.returncode != 2 or missing not in proc.stderr:
            print(f"unexpected: exit {proc.returncode}, stderr {proc.stderr!r}", file=sys.stderr)
            return 1
        cli_cpu.append(cpu)
    _, probe = child_cpu([sys.executable, "-c", PROBE, missing, ",".join(HEAVY)])
    heavy = next((line[6:] for line in probe.stdout.splitlines() if line.startswith("HEAVY=")),
                 "?")
    med, floor = statistics.median(cli_cpu), statistics.median(floor_cpu)
    ok = med <= TARGET_S
    print(f"softplc replay start-up (missing file reported), {args.repeats} repeats, CPU time")
    print(f"  softplc replay MISSING.csv  median {med * 1e3:7.1f} ms  "
          f"(min {min(cli_cpu) * 1e3:.1f}, max {max(cli_cpu) * 1e3:.1f})")
    print(f"  python -c pass (floor)      median {floor * 1e3:7.1f} ms")
    print(f"  heavy modules imported before the error: {heavy or 'none'}")
    print(f"target: <= {TARGET_S} s CPU -> median {med:.3f} s "
          f"({'met' if ok else 'NOT met'})")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "benchmark": "cli_startup", "repeats": args.repeats, "median_cpu_s": med,
            "floor_cpu_s": floor, "runs_cpu_s": cli_cpu, "heavy_modules": heavy,
            "target_s": TARGET_S, "met": ok}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
