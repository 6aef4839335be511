"""``softplc replay`` of a 10,000-sample log: CPU time end to end, and where it goes.

    python benchmarks/replay_speed.py [--repeats 5] [--cache DIR] [--json OUT]

The log: batch process 41 (e^{-s}/(1 + 200 s)^2) under the product's Rel2Ch2 experiment
(σ = 0.01; ``identification_speed.experiment``), 10,000 samples, written as a ``t,u,y``
CSV with its ``.meta.json``. Each repeat runs a fresh ``python -m plc_runtime.apps.cli
replay LOG --json OUT --no-bode`` (the four models, metrics, uncertainty, tunings) and
takes its user + system CPU time (``RUSAGE_CHILDREN``). The same child with ``-X
importtime`` says which imports are on the path; printed: the import time of the
heaviest top-level packages.

Target: <= 0.6 s CPU end to end.
"""

from __future__ import annotations

import argparse
import json
import re
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

TARGET_S = 0.6


def write_log(directory: Path, cache: str | None) -> Path:
    from identification_speed import experiment

    exp, _h = experiment(10_000, cache)
    path = directory / "p41_10k.csv"
    with path.open("w", encoding="utf-8") as f:
        f.write("t,u,y\n")
        for t, u, y in zip(exp["t"], exp["u"], exp["y"], strict=True):
            f.write(f"{t!r},{u!r},{y!r}\n")
    meta = {k: v for k, v in exp.get("meta", {}).items()
            if isinstance(v, (int, float, str, bool, list))}
    (directory / "p41_10k.meta.json").write_text(json.dumps(meta))
    return path


def cpu_of(cmd: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def heaviest_imports(cmd: list[str], top: int = 8) -> list[tuple[str, float]]:
    err = subprocess.run([cmd[0], "-X", "importtime", *cmd[1:]], capture_output=True,
                         text=True).stderr
    cumulative: dict[str, float] = {}
    for line in err.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \|( *)(\S+)", line)
        if m and not m.group(2).strip(" ") and len(m.group(2)) == 1:
            cumulative[m.group(3)] = int(m.group(1)) * 1e-6
    return sorted(cumulative.items(), key=lambda kv: -kv[1])[:top]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cache", help="directory for the experiment record (reused)")
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = write_log(Path(tmp), args.cache)
        cmd = [sys.executable, "-m", "plc_runtime.apps.cli", "replay", str(log), "--json",
               str(Path(tmp) / "out.json"), "--no-bode"]
        cpu = [cpu_of(cmd) for _ in range(args.repeats)]
        imports = heaviest_imports(cmd)
        result = json.loads((Path(tmp) / "out.json").read_text())
    med = statistics.median(cpu)
    print(f"softplc replay, 10,000 samples: CPU median {med:.3f} s (min {min(cpu):.3f}, "
          f"max {max(cpu):.3f}; {args.repeats} runs); target <= {TARGET_S} s: "
          f"{'met' if med <= TARGET_S else 'NOT met'}")
    print("heaviest top-level imports (wall, s): "
          + ", ".join(f"{name} {s:.3f}" for name, s in imports))
    print(f"best model: {result.get('best')}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "benchmark": "replay_speed", "samples": 10_000, "cpu_s": cpu, "median_s": med,
            "target_s": TARGET_S, "imports_s": dict(imports)}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
