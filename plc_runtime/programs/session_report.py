"""The autotune session's report: result.json, the experiment logs, figures, a summary.

Written once, after the scan loop has stopped (``AutotuneSession.close``). Files in DIR:

- ``result.json``: the worker's result (models, tuning, experiment) plus ``validation``
  (IAE of each parameter set), ``classic`` (the baseline), ``previous_parameters``, notes;
- ``experiment.blf``: the experiment as CAN frames (``configs/softplc.dbc``), recorded with
  python-can's logger while it ran (``softplc replay experiment.blf`` reads it);
- ``experiment.csv`` (columns t, u, y, phase, yf) and ``experiment.meta.json`` (the
  sequencer's metadata): the log the identification worker reads back with
  ``softplc replay``; ``classic_experiment.csv`` likewise for the baseline;
- ``experiment.png``, ``bode.png``, ``validation.png``: like the paper's Figs 5-12.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from identification.fileio import atomic_write, atomic_write_text, json_safe, write_json
from plc_runtime.programs import figures as report

__all__ = ["atomic_write_text", "json_safe", "relauto_line", "summary_text",
           "write_experiment_csv"]


def write_experiment_csv(path: Path, experiment: dict[str, Any]) -> None:
    """The experiment as CSV (t, u, y, phase, yf) plus a ``.meta.json`` sidecar."""
    with atomic_write(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "u", "y", "phase", "yf"])
        yf = experiment.get("yf") or [float("nan")] * len(experiment["t"])
        for row in zip(experiment["t"], experiment["u"], experiment["y"],
                       experiment["phase"], yf, strict=False):
            w.writerow([repr(float(row[0])), repr(float(row[1])), repr(float(row[2])), row[3],
                        repr(float(row[4]))])
    write_json(path.with_name(path.stem + ".meta.json"), experiment.get("meta", {}), indent=2)


def summary_text(result: dict[str, Any]) -> str:
    """The printed summary: models as K/T/L, suggested tuning, the paper's Table IV."""
    from identification.report import flag_lines, model_table

    units = {"t": "s", "u": "1", "y": "1", **(result.get("units") or {})}
    y_unit = "" if units["y"] == "1" else f" {units['y']}"
    lines = ["", "Autotune session summary", "========================"]
    exp = result.get("experiment", {})
    if exp:
        lines.append(f"experiment: {exp.get('design', '?')}, {exp.get('switches', '?')} "
                     f"switches, {_num(exp.get('duration_s'))} s, "
                     f"{exp.get('samples', '?')} samples, σ_η = {_num(exp.get('noise_sigma'))}"
                     f"{y_unit}")
    auto = result.get("relauto")
    if isinstance(auto, dict):
        lines.append(relauto_line(auto))
    models = result.get("models", {})
    if models:
        lines += model_table(result)
        lines.append(f"best model: {result.get('best')}")
        cert = result.get("certainty")
        if isinstance(cert, dict) and isinstance(cert.get("certain"), bool):
            reason = cert.get("reason") or (f"ν-gap bound {_num(cert.get('nugap_bound'))}, "
                                            f"threshold {_num(cert.get('threshold'))}")
            lines.append(f"model {'certain' if cert['certain'] else 'UNCERTAIN'}: {reason}")
    val = result.get("validation", {})
    rows = [("previous", result.get("previous_parameters"), None, "old")]
    if result.get("applied"):
        rows.append(("proposed", result.get("applied"), exp.get("duration_s"), "new"))
    classic = result.get("classic") or {}
    if classic.get("applied"):
        rows.append(("classic", classic.get("applied"), classic.get("duration_s"), "classic"))
    has_load = any(v.get("load") for v in val.values())
    has_ms = any("ms_true_model" in v for v in val.values())
    head = (f"{'PI tuning':10s} {'K':>9s} {'Ti [s]':>9s} {'exp. [s]':>9s} "
            f"{'IAE step':>10s}" + (f" {'IAE load':>10s}" if has_load else "")
            + f" {'overshoot':>9s}" + (f" {'Ms(true)':>8s}" if has_ms else "") + "  status")
    lines += ["", head]
    for label, params, duration, key in rows:
        v = val.get(key, {})
        params = params or {}
        over = v.get("overshoot")
        row = (f"{label:10s} {_num(params.get('K')):>9s} {_num(params.get('Ti')):>9s} "
               f"{_num(duration):>9s} {_num(v.get('iae_setpoint')):>10s}")
        if has_load:
            row += f" {_num(v.get('iae_load')):>10s}"
        row += f" {(f'{100 * over:.0f} %' if over is not None else '-'):>9s}"
        if has_ms:
            row += f" {_num(v.get('ms_true_model')):>8s}"
        row += f"  {v.get('status', 'not run')}"
        lines.append(row)
    if val:
        lines.append(f"(IAE = ∫|r − y| dt in {'s' if units['y'] == '1' else units['y'] + '·s'}"
                     + ("; Ms(true): predicted maximum sensitivity on the true process, "
                        "AMIGO aims at 1.4)" if has_ms else ")"))
    if classic:
        lines.append(f"classic relay: Ku={_num(classic.get('Ku'))} Tu={_num(classic.get('Tu'))} s,"
                     f" {classic.get('switches')} switches in {_num(classic.get('duration_s'))} s"
                     f" (stationary: {classic.get('stationary')})")
        if exp.get("duration_s") and classic.get("duration_s"):
            lines.append(f"experiment time, proposed / classic: "
                         f"{exp['duration_s'] / classic['duration_s']:.2f}")
    lines += [f"flag: {f}" for f in flag_lines(result)]
    for note in result.get("notes", []):
        lines.append(f"note: {note}")
    if result.get("incomplete"):
        lines.append("INCOMPLETE: the session did not run to its end (see the notes)")
    return "\n".join(lines)


def relauto_line(auto: dict[str, Any]) -> str:
    """RelAuto: how the experiment stopped, at which checkpoint, with which ν-gap bound."""
    answers = auto.get("answers") or []
    text = f"RelAuto: stopped on {auto.get('stop') or '?'}"
    if auto.get("certain"):
        text += (f" (model {auto.get('model')}, ν-gap bound {_num(auto.get('nugap_bound'))}"
                 f" <= {_num(auto.get('threshold'))}, identified on the first "
                 f"{_num(auto.get('identified_record_s'))} s of the record)")
    text += f"; {len(answers)} answer(s) from {auto.get('submitted', 0)} checkpoint job(s)"
    if auto.get("skipped_busy"):
        text += f", {len(auto['skipped_busy'])} checkpoint(s) skipped (worker busy)"
    if auto.get("unanswered"):
        text += f", {len(auto['unanswered'])} unanswered"
    return text


def _num(v: Any) -> str:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return f"{v:.4g}"
    return "-"


def write_session_report(session: Any, out_dir: Path) -> dict[str, Any]:
    """Write every file of the report into ``out_dir`` and print the summary."""
    from identification.report import annotate

    out_dir.mkdir(parents=True, exist_ok=True)
    result = session.report()
    annotate(result, units=result.get("units"))
    result = json_safe(result)
    new = session.results.get("new", {})
    if new.get("applied"):
        result["applied"] = new["applied"]
    write_json(out_dir / "result.json", result, indent=2)
    files = ["result.json"]
    units = result["units"]
    exp = session.experiments.get("new")
    if exp:
        write_experiment_csv(out_dir / "experiment.csv", exp)
        report.plot_experiment(exp, out_dir / "experiment.png",
                               title=f"Autotuner experiment ({exp['meta'].get('design')})",
                               fits=_model_fits(exp, new.get("models")), units=units)
        files += ["experiment.csv", "experiment.meta.json", "experiment.png"]
    if session.recorder is not None and (out_dir / session.log_name).exists():
        files.append(session.log_name)
    classic = session.experiments.get("classic")
    if classic:
        write_experiment_csv(out_dir / "classic_experiment.csv", classic)
        report.plot_experiment(classic, out_dir / "classic_experiment.png",
                               title="Classic relay autotuner experiment", units=units)
        files += ["classic_experiment.csv", "classic_experiment.meta.json",
                  "classic_experiment.png"]
    if new.get("models"):
        report.plot_bode(new["models"], out_dir / "bode.png", true_model=session.true_model,
                         units=units, meta=(exp or {}).get("meta"))
        files.append("bode.png")
    if session.validations:
        traces = {f"{k} parameters": {key: np.asarray(v) for key, v in val.trace.items()}
                  for k, val in session.validations.items() if val.trace["t"]}
        if traces:
            loads = any(val.load for val in session.validations.values())
            report.plot_validation(traces, out_dir / "validation.png", units=units,
                                   with_load=loads)
            files.append("validation.png")
    files += sorted(p.name for p in out_dir.iterdir()
                    if p.is_file() and p.name not in files and not p.name.startswith("."))
    print(summary_text(result))
    print(f"\nreport in {out_dir}: {', '.join(files)}")
    return result


def _model_fits(experiment: dict[str, Any], models: Any) -> dict[str, np.ndarray]:
    """Each identified model's simulated response to the experiment's u (the overlay of
    experiment.png), offset to the first measured y; empty when nothing was identified."""
    if not isinstance(models, dict) or not experiment.get("t"):
        return {}
    from identification.models import Model, simulate

    t = np.asarray(experiment["t"], dtype=float)
    u = np.asarray(experiment["u"], dtype=float)
    if t.size < 2:
        return {}
    h = float(np.median(np.diff(t)))
    fits = {}
    for name, m in models.items():
        try:
            model = Model(tuple(m["num"]), tuple(m["den"]), float(m["delay"]), name)
            offset = m.get("offset")
            drift = m.get("drift") or 0.0
            if not isinstance(offset, (int, float)):
                continue
            # the fit's output: the response to u - u[0] plus offset and drift (the
            # initial-state terms, when fitted, are left out: they fade within the record)
            yhat = simulate(model, u - u[0], h) + float(offset) + float(drift) * (t - t[0])
        except Exception:  # a model the overlay cannot simulate is left out, not fatal
            continue
        if np.all(np.isfinite(yhat)):
            fits[name] = yhat
    return fits
