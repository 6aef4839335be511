"""Accuracy of the identification on batch model 41, experiments made by the product's blocks.

Targets, model 41 = e^{-s}/(1+200s)^2, white noise sigma = 0.01 on y, relay levels
+1/-2 (amplitude 1, gamma 2), three seeds:
  Rel2Ch2: SOTD and SOZTD nu-gap <= 0.03 (paper 0.04 / 0.03), FOTD <= 0.24;
  Rel2Ch0: better than the paper's 0.71 / 0.44 / 0.32 (FOTD / SOTD / SOZTD).
Plus the noise-free check: SOTD and SOZTD parameters within 1 %.

The experiment: ``function_blocks.autotuner.Autotuner`` (the sequencer) on
``plant_sim``'s process in the simplest loop: each scan ``at(h, start=k==0, y=y, u0=0)``,
``u = at.u``, ``y = plant.step(u) + noise``; h is the batch's suggested period unless --h.
The "nu-gap" is the paper's (max chordal distance); Vinnicombe's is printed beside it.

    python benchmarks/identification_accuracy.py [--seeds 0,1,2] [--h H] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

TARGETS = {"Rel2Ch2": {"fotd": 0.24, "sotd": 0.03, "soztd": 0.03},
           "Rel2Ch0": {"fotd": 0.71, "sotd": 0.44, "soztd": 0.32}}


def autotuner_experiment(index: int, design: str, seed: int, sigma: float = 0.01,
                         h: float | None = None, max_scans: int = 2_000_000) -> dict[str, Any]:
    """Run the product's Autotuner on batch process ``index``; the experiment dict."""
    from function_blocks.autotuner import Autotuner
    from plant_sim.batch import batch_entry

    entry = batch_entry(index)
    h = entry.h if h is None else h
    plant = entry.process(h)
    plant.reset(0.0)
    rng = np.random.default_rng(seed)
    at = Autotuner()
    y = plant.output + sigma * rng.standard_normal()
    for k in range(max_scans):
        at(h, start=(k == 0), y=y, u0=0.0, design=design, relay_amplitude=1.0, gamma=2.0)
        if at.done or at.aborted:
            break
        y = plant.step(at.u) + sigma * rng.standard_normal()
    if at.aborted:
        raise RuntimeError(f"experiment aborted: {at.abort_reason}")
    exp = at.experiment()
    exp["true_model"] = [list(entry.num), list(entry.den), entry.delay]
    return exp


def noise_free_check(h: float | None) -> dict[str, Any]:
    """SOTD and SOZTD processes, no noise: the largest relative parameter error."""
    from identification.identify import identify

    out = {}
    cases = {"sotd": ((0.1,), (1.0, 0.7, 0.1), 1.5), "soztd": ((0.3, 0.1), (1.0, 0.7, 0.1), 0.8)}
    from function_blocks.autotuner import Autotuner
    from plant_sim.lti import LTIProcess as Proc

    for kind, (num, den, delay) in cases.items():
        hh = 0.05 if h is None else h
        plant = Proc(num, den, delay, hh)
        plant.reset(0.0)
        at = Autotuner()
        y = plant.output
        for k in range(1_000_000):
            at(hh, start=(k == 0), y=y, u0=0.0, design="Rel2Ch2")
            if at.done or at.aborted:
                break
            y = plant.step(at.u)
        r = identify(at.experiment(), models=(kind,), with_bode=False)["models"][kind]
        got = np.concatenate((r["num"], r["den"][1:], [r["delay"]]))
        want = np.concatenate((num, den[1:], [delay]))
        out[kind] = {"max_rel_error": float(np.max(np.abs(got - want) / np.abs(want))),
                     "num": r["num"], "den": r["den"], "delay": r["delay"]}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--h", type=float, default=None, help="sample period (default: batch's)")
    ap.add_argument("--designs", default="Rel2Ch2,Rel2Ch0")
    ap.add_argument("--generator", choices=("autotuner", "scripted"), default="autotuner",
                    help="autotuner: the product's blocks (default); scripted: "
                         "identification.synthetic (relay runs to the 3rd crossing, no ramp)")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    from identification.identify import identify
    from identification.synthetic import relay_experiment
    from plant_sim.batch import batch_entry

    seeds = [int(s) for s in args.seeds.split(",")]
    report: dict[str, Any] = {"benchmark": "identification_accuracy", "model": 41,
                              "generator": args.generator,
                              "sigma": 0.01, "seeds": seeds, "designs": {}}
    for design in args.designs.split(","):
        per: dict[str, list[dict[str, float]]] = {}  # per reported model kind
        print(f"model 41, {design}, sigma 0.01, levels +1/-2, seeds {seeds}, "
              f"experiment by {args.generator}")
        for seed in seeds:
            if args.generator == "autotuner":
                exp = autotuner_experiment(41, design, seed, h=args.h)
            else:
                e = batch_entry(41)
                exp = relay_experiment(e.num, e.den, e.delay, args.h or e.h, design=design,
                                       noise_sigma=0.01, seed=seed)
                exp["true_model"] = [list(e.num), list(e.den), e.delay]
            r = identify(exp, true_model=exp["true_model"], with_bode=False)
            line = [f"  seed {seed}: {len(exp['t'])} samples, h = {exp['meta']['h']:g} s"]
            for kind, m in r["models"].items():
                per.setdefault(kind, []).append({"nugap": m["nugap"], "vinnicombe": m["vinnicombe"],
                                  "mse": m["mse"]})
                line.append(f"{kind} {m['nugap']:.3f}/{m['vinnicombe']:.3f}")
            print("  ".join(line))
        rep = {}
        for kind, rows in per.items():
            mean = statistics.fmean(r["nugap"] for r in rows)
            target = TARGETS.get(design, {}).get(kind)
            ok = None if target is None else (mean <= target if design == "Rel2Ch2"
                                               else mean < target)
            rep[kind] = {"runs": rows, "mean_nugap": mean,
                         "max_nugap": max(r["nugap"] for r in rows), "target": target,
                         "met": ok}
            verdict = ("no target" if target is None else
                       f"target {'<=' if design == 'Rel2Ch2' else '<'} {target}: "
                       f"{'met' if ok else 'NOT met'}")
            print(f"  {kind:6s} mean nu-gap {mean:.3f} (max {rep[kind]['max_nugap']:.3f}), "
                  f"{verdict}")
        report["designs"][design] = rep
    nf = noise_free_check(None)
    report["noise_free"] = nf
    for kind, v in nf.items():
        print(f"noise-free {kind}: max relative parameter error {v['max_rel_error']:.2e} "
              f"(target 1e-2: {'met' if v['max_rel_error'] <= 0.01 else 'NOT met'})")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
