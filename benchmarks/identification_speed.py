"""Speed of the identification: FOTD + SOTD + SOZTD from one experiment of 10,000 and of
1,000,000 samples, beside the naive peer on the same log.

Targets: all three models in <= 0.5 s on one core (10,000 samples);
three models with metrics, uncertainty and tunings (``identify(exp, with_bode=False)``,
"total") <= 0.10 s on 10,000 samples and <= 5 s on 1,000,000.  The process is pinned to
one CPU and BLAS limited to one thread before numpy loads.  The experiment is batch model
41 (e^{-s}/(1+200s)^2) run by the product's Autotuner (Rel2Ch2, sigma = 0.01, levels
+1/-2) at the sample period that gives at least that many samples, cut to exactly that
many (simulating the 1,000,000-sample experiment takes one to two minutes; ``--cache DIR``
keeps it).  Reported per size: the median over the repeats of the wall time of the fits
("identification": spline + delay-grid LS + refinement of the three models) and of the
whole call ("total"), the CPU time of the whole call (``time.process_time``: what a loaded
machine inflates least), the stage times, and the naive peer of
``benchmarks/identification_peers.py`` (FOTD + SOTD by ``scipy.optimize.least_squares``, no
metrics, no uncertainty, no tunings) timed on the same log.

    python benchmarks/identification_speed.py [--samples 10000,1000000] [--repeats 7]
        [--repeats-large 3] [--no-peer] [--models fotd,sotd,soztd] [--cache DIR] [--json OUT]
        [--baseline CHECKOUT --rounds 5]

Each repeat first empties the per-model memo caches (``identification.clear_caches``), so
it measures a fresh identification, not one served by the previous repeat's results.

``--baseline CHECKOUT`` (a checkout of the code before a change, e.g. a ``git worktree`` of
the previous commit) times both codes side by side in the same window: ``--rounds`` rounds,
each one run of this script on the baseline's code and one on this tree's (alternately, in
fresh processes, no peer, both with ``--models`` where it is given), and prints the median
over the rounds of each run's median total wall and CPU time and the ratio new / baseline
(the machine's load drifts; alternating keeps it common to both).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

LARGE = 100_000  # from this size on, --repeats-large repeats


def experiment(samples: int, cache: str | None) -> tuple[dict[str, Any], float]:
    """Model 41 Rel2Ch2 with at least ``samples`` samples, cut to exactly that many."""
    path = Path(cache) / f"speed_p41_Rel2Ch2_{samples}.pkl" if cache else None
    if path is not None and path.exists():
        with path.open("rb") as fh:
            exp, h = pickle.load(fh)
        return exp, h
    from identification_accuracy import autotuner_experiment

    h = 0.05
    while True:
        exp = autotuner_experiment(41, "Rel2Ch2", seed=0, h=h)
        if len(exp["t"]) >= samples:
            break
        h /= 2
    for k in ("t", "u", "y", "yf", "phase"):
        exp[k] = exp[k][:samples]
    exp.pop("true_model", None)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            pickle.dump((exp, h), fh)
    return exp, h


def clear_caches() -> None:
    """Empty the identification's per-model memo caches, so that a repeat on the same
    record costs what a fresh record costs: ``identification.clear_caches`` where the code
    has it, else (an older checkout under ``--baseline``) every ``lru_cache`` of its loaded
    modules but the result schema's."""
    import identification

    clear = getattr(identification, "clear_caches", None)
    if clear is not None:
        clear()
        return
    for name, module in list(sys.modules.items()):
        if name.startswith("identification.") and module is not None:
            for attr, value in vars(module).items():
                if hasattr(value, "cache_clear") and attr != "schema":
                    value.cache_clear()


def measure(exp: dict[str, Any], repeats: int, peer: bool,
            models: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Median wall/CPU times of ``identify`` over ``repeats`` (each after
    :func:`clear_caches`: a fresh identification) and the peer's time."""
    from identification.identify import identify

    runs = []
    for _ in range(repeats):
        clear_caches()
        c0, t0 = time.process_time(), time.perf_counter()
        r = identify(exp, with_bode=False, **({"models": models} if models else {}))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        runs.append({**r["timing"], "wall": wall, "cpu": cpu,
                     "evaluations": {k: m["evaluations"] for k, m in r["models"].items()},
                     "best": r["best"]})
    med = {k: statistics.median(run[k] for run in runs) for k in runs[0]
           if k not in ("evaluations", "best")}
    out: dict[str, Any] = {"median_s": med, "runs": runs}
    if peer:
        from identification_peers import naive_peer

        times = []
        for _ in range(1 if len(exp["t"]) >= LARGE else max(1, min(repeats, 3))):
            c0, t0 = time.process_time(), time.perf_counter()
            naive_peer(exp)
            times.append((time.perf_counter() - t0, time.process_time() - c0))
        out["peer_wall_s"] = statistics.median(t for t, _ in times)
        out["peer_cpu_s"] = statistics.median(c for _, c in times)
    return out


def side_by_side(baseline: str, samples: int, repeats: int, rounds: int,
                 cache: str | None, models: str | None = None) -> dict[str, Any]:
    """Alternate runs of this script on the baseline checkout's code and on this tree's
    (see module doc), both with ``models`` (default: each code's own default set) and ``repeats``
    repeats per run; returns the per-round medians and their medians."""
    here = Path(__file__).resolve()
    there = Path(baseline).resolve() / "identification"
    if not there.is_dir():
        raise SystemExit(f"--baseline {baseline}: no {there} (a checkout of the product?)")
    runs: dict[str, list[tuple[float, float]]] = {"baseline": [], "new": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for name, root in (("baseline", there.parent), ("new", here.parents[1])):
                out = Path(tmp) / f"{name}_{r}.json"
                cmd = [sys.executable, str(here), "--samples", str(samples), "--repeats",
                       str(repeats), "--repeats-large", str(repeats), "--no-peer", "--json",
                       str(out)]
                if models:
                    cmd += ["--models", models]
                if cache:
                    cmd += ["--cache", cache]
                # this script (one harness) on each checkout's packages (first on the
                # path: an editable install of one of them would otherwise serve both)
                env = {**os.environ, "PYTHONPATH": os.pathsep.join(
                    [str(root), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=root, env=env)
                med = json.loads(out.read_text())["sizes"][0]["median_s"]
                runs[name].append((med["total"], med["cpu"]))
                print(f"  round {r + 1}: {name:8s} total {med['total'] * 1e3:6.1f} ms, "
                      f"CPU {med['cpu'] * 1e3:6.1f} ms", flush=True)
    summary = {name: {"total_s": statistics.median(t for t, _ in v),
                      "cpu_s": statistics.median(c for _, c in v), "rounds": v}
               for name, v in runs.items()}
    ratio = summary["new"]["total_s"] / summary["baseline"]["total_s"]
    ratio_cpu = summary["new"]["cpu_s"] / summary["baseline"]["cpu_s"]
    print(f"side by side, {samples:,} samples, {rounds} rounds x {repeats} repeats: baseline "
          f"{summary['baseline']['total_s']:.4f} s (CPU {summary['baseline']['cpu_s']:.4f}), "
          f"new {summary['new']['total_s']:.4f} s (CPU {summary['new']['cpu_s']:.4f}); "
          f"ratio {ratio:.3f} (CPU {ratio_cpu:.3f})")
    return {"baseline": baseline, "samples": samples, "repeats": repeats,
            "models": models or "each code's default", **summary,
            "ratio_total": ratio, "ratio_cpu": ratio_cpu}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", default="10000,1000000",
                    help="comma-separated record lengths (default 10000,1000000)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--repeats-large", type=int, default=3,
                    help=f"repeats for records of {LARGE:,} samples or more")
    ap.add_argument("--no-peer", action="store_true", help="do not time the naive peer")
    ap.add_argument("--models", default=None,
                    help="comma-separated model kinds (default: identify's default, all four)")
    ap.add_argument("--cache", default=None, help="directory to keep/reuse the records")
    ap.add_argument("--json", metavar="OUT")
    ap.add_argument("--baseline", metavar="CHECKOUT",
                    help="time this checkout's code alternately with this one's (module doc)")
    ap.add_argument("--rounds", type=int, default=5, help="rounds of --baseline (default 5)")
    args = ap.parse_args()
    if args.baseline:
        samples = int(args.samples.split(",")[0])
        repeats = args.repeats if samples < LARGE else args.repeats_large
        res = side_by_side(args.baseline, samples, repeats, args.rounds, args.cache,
                           args.models)
        if args.json:
            Path(args.json).write_text(json.dumps({"benchmark": "identification_speed",
                                                   "side_by_side": res}, indent=1))
        return 0
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from identification.identify import identify

    models = tuple(args.models.split(",")) if args.models else None
    kw = {"models": models} if models else {}
    label = ", ".join(models) if models else "the default set (identification.models.KINDS)"
    report: dict[str, Any] = {"benchmark": "identification_speed", "sizes": [],
                              "models": list(models) if models else None}
    for samples in (int(s) for s in args.samples.split(",")):
        exp, h = experiment(samples, args.cache)
        identify(exp, with_bode=False, **kw)  # warm-up (imports)
        repeats = args.repeats_large if samples >= LARGE else args.repeats
        m = measure(exp, repeats, not args.no_peer, models)
        med = m["median_s"]
        print(f"identification speed: {samples:,} samples (h = {h:g} s), {repeats} repeats, "
              f"one core; models: {label}")
        for k, v in med.items():
            print(f"  {k:16s} median {v * 1e3:9.1f} ms")
        print(f"  cost evaluations: {m['runs'][0]['evaluations']}, chosen "
              f"{m['runs'][0]['best']}")
        if "peer_wall_s" in m:
            print(f"  naive peer (FOTD + SOTD fits only) on the same log: "
                  f"{m['peer_wall_s']:.3f} s wall, {m['peer_cpu_s']:.3f} s CPU")
        target = 0.10 if samples <= 10_000 else 5.0 * samples / 1_000_000
        ok = med["total"] <= target
        print(f"target (stated for the paper's three models; here {label}): "
              "models with metrics, uncertainty and tunings <= "
              f"{target:g} s -> median {med['total']:.3f} s wall, {med['cpu']:.3f} s CPU "
              f"({'met' if ok else 'NOT met'})")
        if samples == 10_000:
            ok5 = med["identification"] <= 0.5
            print(f"target: three models <= 0.5 s -> median "
                  f"{med['identification']:.3f} s ({'met' if ok5 else 'NOT met'})")
        report["sizes"].append({"samples": samples, "h": h, "repeats": repeats,
                                "target_total_s": target, "met": ok, **m})
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
