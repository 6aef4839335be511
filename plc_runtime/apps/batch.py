"""``softplc batch``: the autotuner on the AMIGO test batch, against the paper's Figure 4.

    softplc batch [--designs Rel2Ch0,Rel2Ch2,Rel3Ch0] [--seeds 3] [--noise 0.01] [--jobs N]
                  [--indices 1-133] [--json OUT] [--plot OUT.png]

Protocol (fixed, so figures are comparable between runs):

- every process of ``plant_sim.amigo_batch()`` at rest at u0 = 0, sampled at the entry's h
  (T_u/100 snapped down to 1-2-5), white measurement noise σ (``--noise``) on y, seeds
  0 … N−1 (the noise sequence depends on the seed only, so designs see the same noise);
- the experiment runs in the soft-PLC (``Executor`` on the simulated clock, the plant as
  a ``sim_plant`` driver, the ``experiment`` program with the ``Autotuner`` block):
  relay Δu = 1, γ = 2 (levels −2/+1), hysteresis 3σ_η, 100 noise samples, timeout
  200·T_u; the design is (switches, relative chirp length);
- the identification worker fits FOTD, SOTD, SOZTD, TOZTD; ν-gaps (chordal = the paper's, and
  Vinnicombe's) against the true process; the "best" model is the worker's choice;
- the classic relay autotuner (symmetric ±1, until stationary) runs on the same process
  and seed; its PI is AMIGO's ultimate-point rule when it estimated K_p, else Z-N;
- load-disturbance IAE: a unit step at the process input, set point 0, the PI in the
  PID block (b irrelevant: r = 0), noise free, horizon max(40·T_u, 10·T_i,true) of the true
  process. ``iae_identified`` / ``iae_true_model``: AMIGO PI from an FOTD read off the step
  response (static gain, steepest-tangent delay, T_63; slope and intercept for integrating
  processes: the AMIGO derivation's own FOTD) of the identified best model / of the true
  process — one path for both, so the comparison measures the model, not the reduction.
  The step-response FOTD has one home, ``identification.tuning.fotd_from_step``, which
  is also the worker's basis for its suggested AMIGO PI/PID; the tunings of the truth and
  the scoring on it are ``identification.truth``'s.
  ``iae_suggested`` / ``iae_true_ms_rule``: the worker's suggested PI (what the product
  applies), and AMIGO PI from the true process reduced as the worker reduces its models:
  the step-response FOTD, or where that does not exist, static gain and ultimate point
  matched or Skogestad's half rule, whichever gives M_s on the truth closest to 1.4.
  ``iae_classic``: the classic relay autotuner's PI.
- ``truth_pi`` / ``truth_pid`` / ``truth_classic_pi``: each suggestion on the true process
  (``identification.truth.judge_on_truth``): M_s, load IAE / ``iae_true_model``, setpoint
  overshoot; the summary's "both" is M_s ≤ 1.6 and IAE ≤ 1.1 × the reference (the target
  of the tuning criteria).
- the experiment-time ratio (ours / classic) is summarised over the cases where neither
  experiment aborted (an aborted run's duration is its abort time, not a time to a
  result); ``aborted`` / ``classic_aborted`` count the aborts per design.

One JSON record per (process, design, seed) with at least ``index, design, seed, nugap``
(per model, chordal), ``vinnicombe`` (per model), ``experiment_s``,
``classic_experiment_s``, ``iae_identified``, ``iae_true_model``, ``iae_classic``,
``tuning_worst_ms`` / ``tuning_certain`` (the suggested PI's worst M_s over the model's
uncertainty set, null when a member is unstable, and whether it is within 2.0); the
summary per design adds ``tuning_coverage`` (the share of cases whose reported worst M_s is
at least the PI's M_s on the true process) beside the time / classic.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from identification.cluster import DaskUnavailable, dask_executor
from identification.models import KINDS
from identification.result import IdentifyResult, Tuning
from identification.truth import amigo_pi_step, judge_on_truth, load_iae, truth_reference

DEFAULT_DESIGNS = "Rel2Ch0,Rel2Ch2,Rel3Ch0"


# --- one experiment in the soft-PLC (simulated time) ------------------------------------
AUTO_LATENCY_SCANS = 5  # RelAuto in the batch: the worker's answer arrives 5 scans later


def run_experiment(index: int, h: float, noise: float, seed: int, autotune: dict[str, Any],
                   classic: bool, max_time: float) -> tuple[dict[str, Any], Any]:
    """Run the ``experiment`` program against batch process ``index``; (experiment, tuner)."""
    program = run_experiment_program(index, h, noise, seed, autotune, classic, max_time)
    return program.experiment, program.tuner


def run_experiment_program(index: int, h: float, noise: float, seed: int,
                           autotune: dict[str, Any], classic: bool, max_time: float,
                           true_model: Any = None) -> Any:
    """The ``experiment`` program after its run against batch process ``index``.

    A RelAuto design gets a thread hand-off whose answers arrive ``AUTO_LATENCY_SCANS``
    scans of simulated time after the checkpoint (the worker runs for real; the virtual
    clock stands still meanwhile, so the outcome does not depend on the machine's speed)."""
    from function_blocks.sequencer import Design
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import parse_config

    auto = not classic and Design.parse(autotune.get("design", "Rel2Ch2")).auto
    runtime = {"clock": "sim", "duration": max_time, "seed": seed,
               "handoff": "thread" if auto else "none"}
    if auto:
        runtime["handoff_latency"] = AUTO_LATENCY_SCANS * h
    program_cfg: dict[str, Any] = {"type": "experiment", "pv": "y", "cv": "u", "u0": 0.0,
                                   "classic": classic, "autotune": autotune}
    if true_model is not None:
        program_cfg["true_model"] = [list(true_model[0]), list(true_model[1]),
                                     float(true_model[2])]
    cfg = parse_config({
        "runtime": runtime,
        "image": [{"name": "y", "type": "REAL", "direction": "input", "initial": 0.0},
                  {"name": "u", "type": "REAL", "direction": "output", "initial": 0.0,
                   "safe": 0.0}],
        "io": [{"type": "sim_plant", "inputs": {"y": "y"}, "outputs": {"u": "u"},
                "u0": "image",
                "plant": {"type": "batch", "index": index, "noise_sigma": noise}}],
        "tasks": [{"name": "tune", "interval": h, "programs": [program_cfg]}],
    }, source=f"batch[{index}]")
    executor = build_executor(cfg)
    executor.run()
    program = executor.tasks[0].programs[0]
    if program.experiment is None:
        raise RuntimeError(f"process {index}: experiment did not end within {max_time:g} s")
    return program


# --- one case: (process, design, seed) -------------------------------------------------------
def run_case(index: int, design: str, seed: int, noise: float,
             autotune: dict[str, Any] | None = None) -> dict[str, Any]:
    """Experiment, identification, classic baseline and IAE figures for one case."""
    from identification.identify import identify
    from plant_sim import amigo_batch

    entry = amigo_batch()[index - 1]
    process = entry.process()
    ku, wu = process.ultimate()
    tu = 2 * math.pi / wu
    rec: dict[str, Any] = {"index": index, "family": entry.family, "name": entry.name,
                           "design": design, "seed": seed, "noise": noise, "h": entry.h,
                           "tu_true": tu}
    base = {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
            "timeout": 200 * tu}
    t0 = time.perf_counter()
    true_model = (list(entry.num), list(entry.den), entry.delay)
    program = run_experiment_program(
        index, entry.h, noise, seed, {**base, "design": design, "gamma": 2.0,
                                      **(autotune or {})},
        classic=False, max_time=220 * tu, true_model=true_model)
    exp = program.experiment
    meta = exp["meta"]
    rec.update(experiment_s=meta["duration_s"], switches=len(meta.get("switch_times", [])),
               t_period=meta.get("t_period"), aborted=bool(meta.get("aborted")),
               abort_reason=meta.get("abort_reason", ""))
    tp = meta.get("t_period")
    rec["experiment_tperiod"] = meta["duration_s"] / tp if tp else None
    rec.update(_prediction_fields(meta))
    t1 = time.perf_counter()
    if program.certain_result is not None:  # RelAuto: the model the worker was certain of
        result = program.certain_result
    else:
        result = identify(exp, true_model=true_model)
    rec["identify_s"] = time.perf_counter() - t1
    answer = IdentifyResult.from_dict(result)
    rec.update(_auto_fields(program, meta, answer))
    rec.update(_identified_fields(answer))
    suggested = answer.tuning
    pi_suggested = _tuning_dict(suggested.pi if suggested is not None else None)

    cexp, ctuner = run_experiment(index, entry.h, noise, seed, base, classic=True,
                                  max_time=220 * tu)
    cres = ctuner.result()
    rec.update(classic_experiment_s=cexp["meta"]["duration_s"],
               classic_aborted=bool(cexp["meta"].get("aborted")),
               classic_abort_reason=cexp["meta"].get("abort_reason", ""),
               classic_switches=ctuner.switches, classic_rule=cres.get("rule"),
               classic_Ku=ctuner.Ku, classic_Tu=ctuner.Tu, ku_true=ku)
    pi_classic = cres.get("pi")

    # the same AMIGO path (step-response FOTD) for the identified best model and the truth
    best = answer.best_model
    pi_identified = amigo_pi_step(best.num, best.den, best.delay) if best else None
    truth = truth_reference(entry, process, tu)
    rec["true_reduction"] = truth.reduction
    horizon = truth.horizon
    rec.update(pi_identified=pi_identified, pi_suggested=pi_suggested, pi_classic=pi_classic,
               pi_true=truth.pi, pi_true_ms_rule=truth.pi_ms_rule,
               iae_identified=load_iae(process, pi_identified, horizon),
               iae_suggested=load_iae(process, pi_suggested, horizon),
               iae_classic=load_iae(process, pi_classic, horizon),
               iae_true_model=load_iae(process, truth.pi, horizon),
               iae_true_ms_rule=load_iae(process, truth.pi_ms_rule, horizon),
               iae_horizon_s=horizon)
    pid_suggested = _tuning_dict(suggested.pid if suggested is not None else None)
    ref = rec["iae_true_model"]
    rec["truth_pi"] = judge_on_truth(entry, process, pi_suggested, ref, horizon)
    rec["truth_pid"] = judge_on_truth(entry, process, pid_suggested, ref, horizon)
    rec["truth_classic_pi"] = judge_on_truth(entry, process, pi_classic, ref, horizon)
    rec["classic_rule_note"] = cres.get("rule_note", "")
    rec["ratio_experiment_time"] = rec["experiment_s"] / rec["classic_experiment_s"]
    rec["case_s"] = time.perf_counter() - t0
    return rec


def _prediction_fields(meta: dict[str, Any]) -> dict[str, Any]:
    """The sequencer's announced experiment end at the relay start and at each switch, and
    actual/predicted for each announcement (NaN where nothing could be announced)."""
    actual = meta.get("duration_s")
    preds = meta.get("predictions") or []
    out: dict[str, Any] = {"predictions": preds}
    for p in preds:
        end = p.get("end_s")
        key = "actual_over_predicted_" + str(p.get("event", "")).replace(" ", "")
        ok = isinstance(end, (int, float)) and math.isfinite(end) and end > 0 and actual
        out[key] = actual / end if ok else math.nan
    return out


def _identified_fields(answer: IdentifyResult) -> dict[str, Any]:
    """The worker's answer in the record: the chosen model, the suggested PI's worst M_s
    over the model set (None: a member unstable) and its certainty, each model's
    ν-gaps to the truth, MSE and transfer function."""
    cert = answer.certainty.tuning if answer.certainty is not None else None
    fitted = answer.models
    return {"best": answer.best,
            "tuning_worst_ms": cert.worst_ms if cert is not None else None,
            "tuning_certain": cert.certain if cert is not None else None,
            "nugap": {k: m.nugap for k, m in fitted.items() if m.nugap is not None},
            "vinnicombe": {k: m.vinnicombe for k, m in fitted.items()
                           if m.vinnicombe is not None},
            "mse": {k: m.mse for k, m in fitted.items()},
            "models": {k: m.as_model_dict() for k, m in fitted.items()}}


def _tuning_dict(tuning: Tuning | None) -> dict[str, Any] | None:
    """A suggested tuning as the record keeps it (its JSON object), None when absent."""
    return tuning.to_dict() if tuning is not None else None


def _auto_fields(program: Any, meta: dict[str, Any], answer: IdentifyResult) -> dict[str, Any]:
    """RelAuto: how it stopped, at which checkpoint, and the certainty of the chosen model."""
    if not meta.get("auto"):
        return {}
    cert = None
    if answer.certainty is not None:  # the model set's details are in the per-record fields
        cert = {k: v for k, v in answer.certainty.to_dict().items() if k != "tuning"}
    return {"auto_stop": meta.get("auto_stop"), "auto_checkpoints": meta.get("checkpoint"),
            "auto_certain": program.certain_result is not None,
            "auto_answers": len(program.auto_results), "certainty": cert}


def safe_case(index: int, design: str, seed: int, noise: float,
              autotune: dict[str, Any] | None = None) -> dict[str, Any]:
    """run_case that returns an error record instead of raising (a batch never dies)."""
    try:
        return run_case(index, design, seed, noise, autotune)
    except Exception as exc:  # recorded, counted, reported
        return {"index": index, "design": design, "seed": seed, "noise": noise,
                "error": f"{type(exc).__name__}: {exc}"}


# --- summary -----------------------------------------------------------------------------------
def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def _within(rs: list[dict[str, Any]], key: str, ref: str, tol: float = 0.10) -> list[bool]:
    """|IAE/IAE_ref − 1| <= tol per record with a usable reference (NaN/inf IAE: False)."""
    out = []
    for r in rs:
        a, b = r.get(key), r.get(ref)
        if isinstance(b, (int, float)) and math.isfinite(b) and b > 0:
            out.append(isinstance(a, (int, float)) and math.isfinite(a)
                       and abs(a / b - 1.0) <= tol)
    return out


def summarise(records: list[dict[str, Any]], designs: list[str]) -> dict[str, Any]:
    """Per design: best-model ν-gap median/p95, time ratios, IAE criterion; errors."""
    out: dict[str, Any] = {"errors": sum(1 for r in records if "error" in r)}
    for d in designs:
        out[d] = _design_summary([r for r in records
                                  if r.get("design") == d and "error" not in r])
    return out


def _design_summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """One design's summary (see ``summarise``)."""
    best = [r["nugap"][r["best"]] for r in rs if r.get("best") in r.get("nugap", {})]
    per_model = {m: [r["nugap"][m] for r in rs if m in r.get("nugap", {})]
                 for m in KINDS}
    # an aborted experiment's duration is its abort time (e.g. the timeout), not the
    # time to a result: such cases say nothing about the time ratio
    ratios = [r["ratio_experiment_time"] for r in rs
              if not r.get("aborted") and not r.get("classic_aborted")]
    iae_ok = _within(rs, "iae_identified", "iae_true_model")
    sugg_ok = _within(rs, "iae_suggested", "iae_true_ms_rule")
    return {
        "cases": len(rs),
        "nugap_best_median": _pct(best, 50), "nugap_best_p95": _pct(best, 95),
        "nugap_median": {m: _pct(v, 50) for m, v in per_model.items()},
        "experiment_time_ratio_median": _pct(ratios, 50),
        "experiment_time_ratio_cases": len(ratios),
        "iae_within_10pct_fraction": (sum(iae_ok) / len(iae_ok)) if iae_ok else math.nan,
        "suggested_iae_within_10pct_fraction": (sum(sugg_ok) / len(sugg_ok)
                                                if sugg_ok else math.nan),
        "aborted": sum(1 for r in rs if r.get("aborted")),
        "classic_aborted": sum(1 for r in rs if r.get("classic_aborted")),
        **_time_summary(rs), **_truth_summary(rs), **_coverage_summary(rs),
    }


def _coverage_summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """The tuning's certainty against the truth: the share of cases whose reported worst
    M_s over the model set (``tuning_worst_ms``; None = a member unstable, i.e. infinite)
    is at least the suggested PI's M_s on the true process; the share reported certain;
    the largest M_s on the truth among the certain ones."""
    raw = [(r.get("tuning_worst_ms"), (r.get("truth_pi") or {}).get("ms")) for r in rs
           if "tuning_certain" in r]
    pairs: list[tuple[float, float]] = [
        (math.inf if w is None else float(w), float(m)) for w, m in raw
        if isinstance(m, (int, float)) and math.isfinite(m)]
    certain = [r for r in rs if r.get("tuning_certain") is True
               and isinstance((r.get("truth_pi") or {}).get("ms"), (int, float))]
    return {"tuning_coverage": _fraction([w >= m for w, m in pairs]),
            "tuning_certain_fraction": _fraction([bool(r.get("tuning_certain"))
                                                  for r in rs if "tuning_certain" in r]),
            "tuning_worst_ms_median": _pct([w for w, _ in pairs if math.isfinite(w)], 50),
            "truth_ms_max_certain": max((float(r["truth_pi"]["ms"]) for r in certain),
                                        default=math.nan),
            "truth_ms_max": max((m for _, m in pairs), default=math.nan)}


def _fraction(flags: list[bool]) -> float:
    return sum(flags) / len(flags) if flags else math.nan


def _iqr(values: list[float]) -> float:
    return _pct(values, 75) - _pct(values, 25) if values else math.nan


def _time_summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """Predictability: actual/predicted within ±15 % per announcement (a case without an
    announcement counts as a miss), and the IQR of the experiment time in units of T_u."""
    ok = [r for r in rs if not r.get("aborted") and "experiment_s" in r and "tu_true" in r]
    out: dict[str, Any] = {}
    for event in ("relaystart", "switch1", "switch2"):
        vals = [r.get(f"actual_over_predicted_{event}", math.nan) for r in ok]
        out[f"predicted_within_15pct_{event}"] = _fraction(
            [isinstance(v, float) and math.isfinite(v) and abs(v - 1.0) <= 0.15 for v in vals])
    out["experiment_tu_iqr"] = _iqr([r["experiment_s"] / r["tu_true"] for r in ok])
    out["classic_experiment_tu_iqr"] = _iqr(
        [r["classic_experiment_s"] / r["tu_true"] for r in rs
         if not r.get("classic_aborted") and "classic_experiment_s" in r and "tu_true" in r])
    out["experiment_tu_median"] = _pct([r["experiment_s"] / r["tu_true"] for r in ok], 50)
    auto = [r for r in rs if "auto_stop" in r]
    if auto:
        out["auto_certain_fraction"] = _fraction([bool(r.get("auto_certain")) for r in auto])
    return out


def _truth_summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """The suggested PI / PID and the classic PI on the true process: fraction with
    M_s <= 1.6 and load IAE <= 1.1 × AMIGO PI from the truth; medians of M_s, overshoot."""
    out: dict[str, Any] = {}
    for key in ("truth_pi", "truth_pid", "truth_classic_pi"):
        js = [r[key] for r in rs if isinstance(r.get(key), dict)]
        ms = [j["ms"] for j in js]
        ratio = [j["iae_ratio"] for j in js]
        out[key] = {
            "ms_le_1.6": _fraction([math.isfinite(m) and m <= 1.6 for m in ms]),
            "iae_le_1.1": _fraction([math.isfinite(x) and x <= 1.1 for x in ratio]),
            "both": _fraction([math.isfinite(j["ms"]) and j["ms"] <= 1.6
                               and math.isfinite(j["iae_ratio"]) and j["iae_ratio"] <= 1.1
                               for j in js]),
            "ms_median": _pct([m for m in ms if math.isfinite(m)], 50),
            "iae_ratio_median": _pct([x for x in ratio if math.isfinite(x)], 50),
            "overshoot_median": _pct([j["overshoot"] for j in js
                                      if math.isfinite(j["overshoot"])], 50),
        }
    return out


def print_summary(summary: dict[str, Any], designs: list[str], wall_s: float) -> None:
    print(f"\n{'design':8s} {'cases':>5s} {'ν best med':>10s} {'ν best p95':>10s} "
          + "".join(f"{m.upper():>6s} " for m in KINDS)
          + f"{'t/t_classic':>11s} {'IAE±10%':>8s} "
          f"{'worker±10%':>10s}")
    for d in designs:
        s = summary[d]
        nm = s["nugap_median"]
        print(f"{d:8s} {s['cases']:5d} {s['nugap_best_median']:10.3f} "
              f"{s['nugap_best_p95']:10.3f} "
              + "".join(f"{nm.get(m, math.nan):6.3f} " for m in KINDS)
              + f"{s['experiment_time_ratio_median']:11.2f} "
              f"{100 * s['iae_within_10pct_fraction']:7.1f}% "
              f"{100 * s['suggested_iae_within_10pct_fraction']:9.1f}%")
    print("IAE±10%: AMIGO PI (step-response FOTD) of the identified best model vs the same of "
          "the true process;\nworker±10%: the worker's suggested PI vs AMIGO on the true "
          "process reduced by the worker's rule (step-response FOTD).")
    aborted = ", ".join(f"{d} {summary[d]['aborted']}/{summary[d]['classic_aborted']}"
                        for d in designs)
    print(f"aborted experiments (ours/classic, left out of t/t_classic): {aborted}")
    _print_time_and_truth(summary, designs)
    _print_certainty(summary, designs)
    print(f"errors: {summary['errors']}; wall time {wall_s:.1f} s")


def _print_certainty(summary: dict[str, Any], designs: list[str]) -> None:
    print(f"\n{'design':8s} {'t/t_classic':>11s} {'certain':>8s} {'coverage':>9s} "
          f"{'worst med':>9s} {'Ms true max':>11s} {'PI both':>8s}")
    for d in designs:
        s = summary[d]
        print(f"{d:8s} {s['experiment_time_ratio_median']:11.2f} "
              f"{100 * s['tuning_certain_fraction']:7.1f}% {100 * s['tuning_coverage']:8.1f}% "
              f"{s['tuning_worst_ms_median']:9.2f} {s['truth_ms_max']:11.2f} "
              f"{100 * s['truth_pi']['both']:7.1f}%")
    print("tuning certainty: certain = the suggested PI's worst M_s over the model's "
          "uncertainty set <= 2.0;\ncoverage = that worst M_s >= the PI's M_s on the true "
          "process; Ms true max: the largest M_s on the true process.")


def _print_time_and_truth(summary: dict[str, Any], designs: list[str]) -> None:
    print(f"\n{'design':8s} {'t/Tu med':>8s} {'IQR/Tu':>7s} {'classic IQR':>11s} "
          f"{'pred±15% start':>14s} {'sw1':>6s} {'sw2':>6s} {'certain':>7s}")
    for d in designs:
        s = summary[d]
        cert = s.get("auto_certain_fraction", math.nan)
        print(f"{d:8s} {s['experiment_tu_median']:8.2f} {s['experiment_tu_iqr']:7.2f} "
              f"{s['classic_experiment_tu_iqr']:11.2f} "
              f"{100 * s['predicted_within_15pct_relaystart']:13.1f}% "
              f"{100 * s['predicted_within_15pct_switch1']:5.1f}% "
              f"{100 * s['predicted_within_15pct_switch2']:5.1f}% "
              f"{100 * cert:6.1f}%")
    print("pred±15%: actual/predicted experiment time within ±15 %, prediction announced at "
          "the relay start / switch 1 / switch 2.")
    print(f"\n{'design':8s} {'tuning':8s} {'Ms<=1.6':>8s} {'IAE<=1.1':>9s} {'both':>6s} "
          f"{'Ms med':>7s} {'IAE/ref':>8s} {'overshoot':>9s}")
    for d in designs:
        for key, label in (("truth_pi", "PI"), ("truth_pid", "PID"),
                           ("truth_classic_pi", "classic")):
            j = summary[d][key]
            print(f"{d:8s} {label:8s} {100 * j['ms_le_1.6']:7.1f}% {100 * j['iae_le_1.1']:8.1f}% "
                  f"{100 * j['both']:5.1f}% {j['ms_median']:7.2f} {j['iae_ratio_median']:8.2f} "
                  f"{100 * j['overshoot_median']:8.1f}%")
    print("on the true process: M_s, load IAE / that of AMIGO PI from the true process, "
          "setpoint-step overshoot.")


def plot_batch(records: list[dict[str, Any]], designs: list[str], path: Path) -> None:
    """Like the paper's Fig. 4: mean ν-gap of the best model per process, per design."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 4.5))
    for k, d in enumerate(designs):
        by_index: dict[int, list[float]] = {}
        for r in records:
            if r.get("design") == d and "error" not in r and r.get("best") in r.get("nugap", {}):
                by_index.setdefault(r["index"], []).append(r["nugap"][r["best"]])
        idx = sorted(by_index)
        ax.plot(idx, [statistics.mean(by_index[i]) for i in idx], "o-", ms=3, lw=0.8,
                color=f"C{k}", label=d)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # process indices are integers
    ax.set_xlabel("process index in the AMIGO batch")
    ax.set_ylabel("mean ν-gap (best model)")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _progress(done: int, total: int, t0: float) -> None:
    frac = done / total
    eta = (time.perf_counter() - t0) / max(frac, 1e-9) * (1 - frac)
    bar = "#" * int(30 * frac)
    sys.stderr.write(f"\r[{bar:30s}] {done}/{total}  ETA {eta:5.0f} s")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def parse_indices(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        lo, hi = int(a), int(b or a)
        if not 1 <= lo <= hi <= 133:
            raise ValueError(f"--indices: {part!r} is outside 1..133")
        out.extend(range(lo, hi + 1))
    return out


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["x=0.1", "noise_min=0"]`` → {"x": 0.1, "noise_min": 0} (int, float or text)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set: {item!r} is not KEY=VALUE")
        value: Any = text
        for conv in (int, float):
            try:
                value = conv(text)
                break
            except ValueError:
                continue
        out[key.strip()] = value
    return out


def run_batch(indices: list[int], designs: list[str], seeds: int, noise: float,
              jobs: int | None, executor: cf.Executor | None = None,
              progress: bool = True,
              autotune: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """All cases through an Executor (a process pool of ``jobs`` workers by default)."""
    cases = [(i, d, s) for i in indices for d in designs for s in range(seeds)]
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=jobs or os.cpu_count() or 1)
    records: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    assert executor is not None
    pool = executor
    try:
        futures = {pool.submit(safe_case, i, d, s, noise, autotune): (i, d, s)
                   for i, d, s in cases}
        for k, fut in enumerate(cf.as_completed(futures), 1):
            try:
                records.append(fut.result())
            except Exception as exc:  # a worker process died (BrokenProcessPool, OOM kill)
                i, d, s = futures[fut]
                records.append({"index": i, "design": d, "seed": s, "noise": noise,
                                "error": f"{type(exc).__name__}: {exc}"})
            if progress:
                _progress(k, len(cases), t0)
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    records.sort(key=lambda r: (r["index"], designs.index(r["design"]), r["seed"]))
    return records


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--designs", default=DEFAULT_DESIGNS,
                   help=f"comma-separated designs RelNChX (default {DEFAULT_DESIGNS})")
    p.add_argument("--seeds", type=int, default=3, help="noise seeds per case (default 3)")
    p.add_argument("--noise", type=float, default=0.01, help="σ of white noise on y (0.01)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--indices", default="1-133", help="processes, e.g. 1-21,41 (default all)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the records and summary")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run the cases on a Dask cluster: the scheduler's address "
                        "(e.g. tcp://10.0.0.5:8786), or 'local' for a LocalCluster of --jobs "
                        "workers on this machine (needs the 'dask' extra)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an autotune parameter of our experiment (repeatable), "
                        "e.g. --set x=0.01 --set noise_min=0")
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="Figure-4-like plot")


def main(args: argparse.Namespace) -> int:
    from function_blocks.sequencer import Design

    try:
        designs = [str(Design.parse(d)) for d in args.designs.split(",") if d.strip()]
        indices = parse_indices(args.indices)
        overrides = parse_overrides(args.set)
        if args.seeds < 1 or not args.noise >= 0 or (args.jobs is not None and args.jobs < 1):
            raise ValueError("--seeds and --jobs must be >= 1, --noise >= 0")
    except ValueError as exc:
        print(f"softplc batch: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        with dask_executor(getattr(args, "dask", None), args.jobs) as executor:
            records = run_batch(indices, designs, args.seeds, args.noise, args.jobs,
                                executor=executor, autotune=overrides)
    except DaskUnavailable as exc:
        print(f"softplc batch: --dask: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    summary = summarise(records, designs)
    summary["wall_s"] = wall
    summary["protocol"] = {"designs": designs, "seeds": args.seeds, "noise": args.noise,
                           "indices": args.indices, "relay": "Δu=1, γ=2 (levels −2/+1)",
                           "autotune_overrides": overrides}
    print_summary(summary, designs, wall)
    for r in records:
        if "error" in r:
            print(f"error: process {r['index']} {r['design']} seed {r['seed']}: {r['error']}",
                  file=sys.stderr)
    if args.json:
        from identification.fileio import atomic_write_text, json_safe

        atomic_write_text(args.json, json.dumps(json_safe({"summary": summary,
                                                           "records": records}), indent=1))
    if args.plot:
        plot_batch(records, designs, args.plot)
    return 0


__all__ = ["DEFAULT_DESIGNS", "AUTO_LATENCY_SCANS", "run_experiment",
           "run_experiment_program", "run_case", "safe_case", "summarise", "print_summary",
           "plot_batch", "parse_indices", "parse_overrides", "DaskUnavailable",
           "dask_executor", "run_batch", "add_arguments", "main"]
