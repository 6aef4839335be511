"""``softplc replay`` of a 10,000-sample log: CPU time end to end, and where it goes.

    python benchmarks/replay_speed.py [--repeats 5] [--cache DIR] [--json OUT]

The log: batch process 41 (e^{-s}/(1 + 200 s)^2) under the product's Rel2Ch2 experiment
(σ = 0.01; ``identification_speed.experiment``), 10,000 samples, written as a ``t,u,y``
CSV with its ``.meta.json``. Each repeat runs a fresh ``python -m plc_runtime.apps.cli
replay LOG --json OUT --no-bode`` (the four models, metrics, uncertainty, tunings) and
takes its user + system CPU time (``RUSAGE_CHILDREN``).

Byte-code: a first, unmeasured run compiles the modules into a private cache
(``PYTHONPYCACHEPREFIX``, whatever the caller's ``PYTHONDONTWRITEBYTECODE``), which the
measured runs read, as an installed package's are.

Where the time goes (medians, each in fresh children like the replay): the interpreter
(``python -c pass``), numpy, the scipy subpackages the replay calls into (``optimize``,
``interpolate``, ``linalg``, ``fft``), and the replay's own work with every module already
imported (read, identify, annotate, write). The same child with ``-X importtime`` says which
imports are on the path; printed: the import time of the heaviest top-level packages.

Target: <= 0.6 s CPU end to end.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

TARGET_S = 0.6
SCIPY_USED = ("scipy.optimize", "scipy.interpolate", "scipy.linalg", "scipy.fft")
REPLAY_MODULES = ("plc_runtime.apps.cli", "identification.cli", "identification.identify",
                  "identification.worker", "identification.readers", "identification.report")
# the replay in one process after every import: CPU of the work alone
WORK_PROBE = ("import sys, time\nimport " + ", ".join(SCIPY_USED + REPLAY_MODULES) + "\n"
              "from identification.worker import replay_log\n"
              "from identification.identify import write_result\n"
              "t0 = time.process_time()\n"
              "_, result = replay_log(sys.argv[1], with_bode=False)\n"
              "write_result(sys.argv[2], result)\n"
              "print(time.process_time() - t0)\n")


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


def child_env(pycache: Path) -> dict[str, str]:
    env = dict(os.environ, PYTHONPYCACHEPREFIX=str(pycache))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def cpu_of(cmd: list[str], env: dict[str, str]) -> tuple[float, str]:
    """(user + system CPU seconds of a child running ``cmd``, its stdout)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), out


def heaviest_imports(cmd: list[str], env: dict[str, str], top: int = 8
                     ) -> list[tuple[str, float]]:
    err = subprocess.run([cmd[0], "-X", "importtime", *cmd[1:]], capture_output=True,
                         text=True, env=env).stderr
    cumulative: dict[str, float] = {}
    for line in err.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \|( *)(\S+)", line)
        if m and not m.group(2).strip(" ") and len(m.group(2)) == 1:
            cumulative[m.group(3)] = int(m.group(1)) * 1e-6
    return sorted(cumulative.items(), key=lambda kv: -kv[1])[:top]


def breakdown(log: Path, out: Path, env: dict[str, str], repeats: int) -> dict[str, float]:
    """Medians: the interpreter, + numpy, + the scipy the replay uses, the replay's work."""
    py = sys.executable
    probes = {"python_pass": [py, "-c", "pass"], "import_numpy": [py, "-c", "import numpy"],
              "import_numpy_scipy": [py, "-c", "import numpy, " + ", ".join(SCIPY_USED)]}
    cpu: dict[str, list[float]] = {k: [] for k in (*probes, "replay_work")}
    for _ in range(repeats):
        for name, cmd in probes.items():
            cpu[name].append(cpu_of(cmd, env)[0])
        cpu["replay_work"].append(float(cpu_of([py, "-c", WORK_PROBE, str(log), str(out)],
                                               env)[1]))
    return {k: statistics.median(v) for k, v in cpu.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cache", help="directory for the experiment record (reused)")
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = write_log(Path(tmp), args.cache)
        env = child_env(Path(tmp) / "pycache")
        cmd = [sys.executable, "-m", "plc_runtime.apps.cli", "replay", str(log), "--json",
               str(Path(tmp) / "out.json"), "--no-bode"]
        cpu_of(cmd, env)  # compiles every module on the path into the cache
        cpu = [cpu_of(cmd, env)[0] for _ in range(args.repeats)]
        parts = breakdown(log, Path(tmp) / "work.json", env, args.repeats)
        imports = heaviest_imports(cmd, env)
        result = json.loads((Path(tmp) / "out.json").read_text())
    med = statistics.median(cpu)
    print(f"softplc replay, 10,000 samples: CPU median {med:.3f} s (min {min(cpu):.3f}, "
          f"max {max(cpu):.3f}; {args.repeats} runs); "
          f"target <= {TARGET_S} s: {'met' if med <= TARGET_S else 'NOT met'}")
    py, np_, sp = (parts[k] for k in ("python_pass", "import_numpy", "import_numpy_scipy"))
    print(f"where it goes (CPU medians): interpreter {py:.3f} s, numpy {np_ - py:.3f} s, "
          f"scipy ({', '.join(s.split('.')[1] for s in SCIPY_USED)}) {sp - np_:.3f} s, the "
          f"replay's work after its imports {parts['replay_work']:.3f} s; the floor of these "
          f"imports alone {sp:.3f} s")
    print("heaviest top-level imports (wall, s): "
          + ", ".join(f"{name} {s:.3f}" for name, s in imports))
    print(f"best model: {result.get('best')}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "benchmark": "replay_speed", "samples": 10_000, "cpu_s": cpu, "median_s": med,
            "target_s": TARGET_S,
            "breakdown_s": {k: round(v, 4) for k, v in parts.items()},
            "imports_s": dict(imports), "load_average": os.getloadavg()[0]}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
