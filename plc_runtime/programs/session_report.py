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

__all__ = ["atomic_write_text", "json_safe", "summary_text", "write_experiment_csv"]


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
    """The printed summary: models, suggested tuning, and the paper's Table IV comparison."""
    lines = ["", "Autotune session summary", "========================"]
    exp = result.get("experiment", {})
    if exp:
        lines.append(f"experiment: {exp.get('design', '?')}, {exp.get('switches', '?')} "
                     f"switches, {_num(exp.get('duration_s'))} s, "
                     f"{exp.get('samples', '?')} samples, σ_η = {_num(exp.get('noise_sigma'))}")
    models = result.get("models", {})
    if models:
        lines.append(f"{'model':6s} {'MSE':>10s} {'fit %':>7s} {'ν-gap':>7s}  transfer function")
        for name, m in models.items():
            nug = (result.get("nugap") or {}).get(name, m.get("nugap"))
            lines.append(f"{name:6s} {_num(m.get('mse')):>10s} {_num(m.get('fit_percent')):>7s} "
                         f"{_num(nug):>7s}  {_tf(m)}")
        lines.append(f"best model: {result.get('best')}")
    val = result.get("validation", {})
    rows = [("previous", result.get("previous_parameters"), None, "old")]
    if result.get("applied"):
        rows.append(("proposed", result.get("applied"), exp.get("duration_s"), "new"))
    classic = result.get("classic") or {}
    if classic.get("applied"):
        rows.append(("classic", classic.get("applied"), classic.get("duration_s"), "classic"))
    lines += ["", f"{'PI tuning':10s} {'K':>8s} {'Ti':>8s} {'exp. s':>8s} {'IAE step':>10s} "
                  f"{'IAE load':>10s} {'overshoot':>9s} {'Ms':>6s}"]
    for label, params, duration, key in rows:
        v = val.get(key, {})
        params = params or {}
        over = v.get("overshoot")
        lines.append(f"{label:10s} {_num(params.get('K')):>8s} {_num(params.get('Ti')):>8s} "
                     f"{_num(duration):>8s} {_num(v.get('iae_setpoint')):>10s} "
                     f"{_num(v.get('iae_load')):>10s} "
                     f"{(f'{100 * over:.0f} %' if over is not None else '-'):>9s} "
                     f"{_num(v.get('ms_true_model')):>6s}")
    if any("ms_true_model" in v for v in val.values()):
        lines.append("(Ms: predicted maximum sensitivity on the true process; AMIGO aims at 1.4)")
    if classic:
        lines.append(f"classic relay: Ku={_num(classic.get('Ku'))} Tu={_num(classic.get('Tu'))} s,"
                     f" {classic.get('switches')} switches in {_num(classic.get('duration_s'))} s"
                     f" (stationary: {classic.get('stationary')})")
        if exp.get("duration_s") and classic.get("duration_s"):
            lines.append(f"experiment time, proposed / classic: "
                         f"{exp['duration_s'] / classic['duration_s']:.2f}")
    for note in result.get("notes", []):
        lines.append(f"note: {note}")
    return "\n".join(lines)


def _num(v: Any) -> str:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return f"{v:.4g}"
    return "-"


def _tf(m: dict[str, Any]) -> str:
    def poly(c: list[float]) -> str:
        n = len(c) - 1
        terms = [f"{a:.3g}" + ("" if n - i == 0 else "s" if n - i == 1 else f"s^{n - i}")
                 for i, a in enumerate(c)]
        return " + ".join(terms)

    return f"({poly(m['num'])}) / ({poly(m['den'])}) · e^(-{m['delay']:.3g}s)"


def write_session_report(session: Any, out_dir: Path) -> dict[str, Any]:
    """Write every file of the report into ``out_dir`` and print the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    result = json_safe(session.report())
    new = session.results.get("new", {})
    if new.get("applied"):
        result["applied"] = new["applied"]
    write_json(out_dir / "result.json", result, indent=2)
    files = ["result.json"]
    exp = session.experiments.get("new")
    if exp:
        write_experiment_csv(out_dir / "experiment.csv", exp)
        report.plot_experiment(exp, out_dir / "experiment.png",
                               title=f"Autotuner experiment ({exp['meta'].get('design')})")
        files += ["experiment.csv", "experiment.meta.json", "experiment.png"]
    if session.recorder is not None and (out_dir / session.log_name).exists():
        files.append(session.log_name)
    classic = session.experiments.get("classic")
    if classic:
        write_experiment_csv(out_dir / "classic_experiment.csv", classic)
        report.plot_experiment(classic, out_dir / "classic_experiment.png",
                               title="Classic relay autotuner experiment")
        files += ["classic_experiment.csv", "classic_experiment.png"]
    if new.get("models"):
        report.plot_bode(new["models"], out_dir / "bode.png", true_model=session.true_model)
        files.append("bode.png")
    if session.validations:
        traces = {f"{k} parameters": {key: np.asarray(v) for key, v in val.trace.items()}
                  for k, val in session.validations.items() if val.trace["t"]}
        if traces:
            report.plot_validation(traces, out_dir / "validation.png")
            files.append("validation.png")
    print(summary_text(result))
    print(f"\nreport in {out_dir}: {', '.join(files)}")
    return result
