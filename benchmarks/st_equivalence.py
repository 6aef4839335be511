"""Equivalence of the ST Autotuner (autotuner.st, compiled) and the Python Autotuner.

    python benchmarks/st_equivalence.py [--designs Rel2Ch2,Rel3Ch0] [--seed 0]
                                        [--noise 0.01] [--indices 1-134] [--json OUT]

Both tuners run the batch protocol of ``softplc batch`` (relay Δu = 1, γ = 2, hysteresis
3σ_η, 100 noise samples, timeout 200·T_u, u0 = 0, the entry's h) against their own copy of
the same simulated process with the same seeded noise, scan by scan. Per case: identical
switch times, phases and end (DONE/ABORT) and the largest relative difference of u and y
over the record (target: <= 1e-12). Prints one line per mismatch and the summary figure.

    python benchmarks/st_equivalence.py --demo [OUT_DIR]

runs the demo session twice, configs/double_tank.yaml (Python blocks) and
configs/double_tank_st.yaml (the compiled ST PID and Autotuner), and compares the
results (result.json without its timings, and the experiment record).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from function_blocks.sequencer import Autotuner  # noqa: E402
from function_blocks.st.blocks import st_autotuner_class  # noqa: E402
from plant_sim import amigo_batch  # noqa: E402
from plant_sim.factory import make_plant  # noqa: E402

TOL = 1e-12


def run_experiment(tuner: Any, index: int, h: float, seed: int, noise: float,
                   max_time: float) -> dict[str, Any]:
    """Drive one tuner against batch process ``index`` until DONE/ABORT (or max_time)."""
    plant = make_plant({"type": "batch", "index": index, "noise_sigma": noise}, h, seed)
    y = plant.reset(0.0)["y"]
    for _ in range(int(max_time / h) + 1):
        tuner(h, start=True, y=y, u0=0.0)
        if not tuner.active:
            break
        y = plant.step(tuner.u)["y"]
    return tuner.experiment()


def rel_diff(a: list[float], b: list[float]) -> float:
    worst = 0.0
    for x, z in zip(a, b, strict=True):
        if x == z or (x != x and z != z):
            continue
        worst = max(worst, abs(x - z) / max(abs(x), abs(z), 1e-300))
    return worst


def compare_case(index: int, design: str, seed: int, noise: float) -> dict[str, Any]:
    """One process, one design: the two experiments and how they differ."""
    entry = amigo_batch()[index - 1]
    _, wu = entry.process().ultimate()
    tu = 2 * math.pi / wu
    params = {"design": design, "relay_amplitude": 1.0, "gamma": 2.0,
              "noise_samples": 100, "hysteresis_factor": 3.0, "timeout": 200 * tu}
    py = run_experiment(Autotuner(**params), index, entry.h, seed, noise, 220 * tu)
    st = run_experiment(st_autotuner_class()(**params), index, entry.h, seed, noise, 220 * tu)
    mp, ms = py["meta"], st["meta"]
    same_len = len(py["t"]) == len(st["t"])
    out = {
        "index": index, "design": design, "samples": len(py["t"]),
        "same_length": same_len,
        "same_switch_times": mp["switch_times"] == ms["switch_times"]
        and (mp["t_end_crossing"] == ms["t_end_crossing"]
             or mp["t_end_crossing"] != mp["t_end_crossing"]
             and ms["t_end_crossing"] != ms["t_end_crossing"]),
        "same_phases": py["phase"] == st["phase"],
        "same_end": (mp["done"], mp["aborted"]) == (ms["done"], ms["aborted"]),
        "aborted": bool(mp["aborted"]), "abort_reason": mp["abort_reason"],
        "rel_u": rel_diff(py["u"], st["u"]) if same_len else math.inf,
        "rel_y": rel_diff(py["y"], st["y"]) if same_len else math.inf,
        "rel_t": rel_diff(py["t"], st["t"]) if same_len else math.inf,
    }
    out["equivalent"] = (out["same_length"] and out["same_switch_times"]
                         and out["same_phases"] and out["same_end"]
                         and max(out["rel_u"], out["rel_y"], out["rel_t"]) <= TOL)
    return out


def parse_indices(text: str, n: int) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return [i for i in out if 1 <= i <= n]


def _differences(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k == "timing":
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in one")
            else:
                out += _differences(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, z) in enumerate(zip(a, b, strict=True)) for d in
                _differences(x, z, f"{path}[{i}]")]
    same = a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
    return [] if same else [f"{path}: {a!r} != {b!r}"]


def demo(out: Path) -> int:
    """The demo session with the Python blocks and with the ST blocks: same tuning?"""
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import load_config

    root = Path(__file__).resolve().parents[1] / "configs"
    results = {}
    for name in ("double_tank", "double_tank_st"):
        cfg = load_config(root / f"{name}.yaml")
        cfg.runtime.out = str(out / name)
        t0 = time.perf_counter()
        build_executor(cfg).run()
        print(f"{name}: {time.perf_counter() - t0:.1f} s")
        results[name] = json.loads((out / name / "result.json").read_text())
    diffs = _differences(results["double_tank"], results["double_tank_st"])
    same_log = ((out / "double_tank" / "experiment.csv").read_bytes()
                == (out / "double_tank_st" / "experiment.csv").read_bytes())
    applied = results["double_tank_st"].get("applied")
    print(f"demo session, Python blocks vs ST blocks: {len(diffs)} differences in "
          f"result.json (timings excluded), experiment.csv {'identical' if same_log else 'DIFFERS'}"
          f"; applied {applied}")
    for d in diffs[:20]:
        print("  ", d)
    return 0 if not diffs and same_log else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", nargs="?", const="out/st_demo", metavar="OUT_DIR",
                    help="compare the demo session with Python and with ST blocks")
    ap.add_argument("--designs", default="Rel2Ch2,Rel3Ch0")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.01)
    ap.add_argument("--indices", default=None, help="e.g. 1-134 (default: all)")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)
    if args.demo:
        return demo(Path(args.demo))
    n = len(amigo_batch())
    indices = parse_indices(args.indices, n) if args.indices else list(range(1, n + 1))
    designs = [d for d in args.designs.split(",") if d]
    t0 = time.perf_counter()
    results = []
    for design in designs:
        for i in indices:
            r = compare_case(i, design, args.seed, args.noise)
            results.append(r)
            if not r["equivalent"]:
                print(f"MISMATCH {design} process {i}: {r}")
    wall = time.perf_counter() - t0
    ok = sum(r["equivalent"] for r in results)
    worst = max((max(r["rel_u"], r["rel_y"]) for r in results), default=0.0)
    aborted = sum(r["aborted"] for r in results)
    print(f"ST vs Python Autotuner, designs {', '.join(designs)}, seed {args.seed}, "
          f"noise {args.noise}: {ok}/{len(results)} experiments equivalent "
          f"(identical switch times, phases, end; max relative |du|, |dy| = {worst:.3g}, "
          f"target <= {TOL:g}); {aborted} aborted in both; "
          f"{sum(r['samples'] for r in results)} samples; {wall:.1f} s")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"results": results, "equivalent": ok,
                                               "cases": len(results), "max_rel": worst,
                                               "wall_s": wall}, indent=1))
    return 0 if ok == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
