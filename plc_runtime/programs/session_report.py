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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from identification.fileio import atomic_write, atomic_write_text, json_safe, write_json
from identification.result import Certainty, IdentifyResult, ModelFit, ResultError
from plc_runtime.programs import figures as report

__all__ = ["atomic_write_text", "json_safe", "model_curves", "relauto_line", "summary_text",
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
    """The printed summary: models as K/T/L, suggested tuning, the paper's Table IV.

    ``result``: the session's result (result.json's content); the worker's part is read
    typed (:class:`IdentifyResult`), the session's own keys (validation, classic, relauto,
    notes) as the session wrote them."""
    from identification.report import flag_lines, model_table

    answer = IdentifyResult.from_dict(result)
    units = {"t": "s", "u": "1", "y": "1", **answer.units}
    lines = ["", "Autotune session summary", "========================"]
    exp = answer.record
    if answer.experiment:
        y_unit = "" if units["y"] == "1" else f" {units['y']}"
        lines.append(f"experiment: {_or_unknown(exp.design)}, {_or_unknown(exp.switches)} "
                     f"switches, {_num(exp.duration_s)} s, "
                     f"{_or_unknown(exp.samples)} samples, σ_η = {_num(exp.noise_sigma)}"
                     f"{y_unit}")
    auto = result.get("relauto")
    if isinstance(auto, dict):
        lines.append(relauto_line(auto))
    if answer.models:
        lines += model_table(answer)
        lines.append(f"best model: {answer.best}")
        lines += _certainty_lines(answer.certainty)
    lines += _tuning_table(result, exp.duration_s, units)
    lines += _classic_lines(result.get("classic") or {}, exp.duration_s)
    lines += [f"flag: {f}" for f in flag_lines(answer)]
    lines += [f"note: {note}" for note in result.get("notes", [])]
    if result.get("incomplete"):
        lines.append("INCOMPLETE: the session did not run to its end (see the notes)")
    return "\n".join(lines)


def _or_unknown(v: Any) -> Any:
    return "?" if v is None else v


def _tuning_table(result: dict[str, Any], duration_s: float | None,
                  units: dict[str, str]) -> list[str]:
    """The PI table: previous, proposed and classic parameters with their validation
    (``duration_s``: the proposed experiment's)."""
    val = result.get("validation", {})
    classic = result.get("classic") or {}
    rows: list[tuple[str, Any, Any, str]] = [
        ("previous", result.get("previous_parameters"), None, "old")]
    if result.get("applied"):
        rows.append(("proposed", result.get("applied"), duration_s, "new"))
    if classic.get("applied"):
        rows.append(("classic", classic.get("applied"), classic.get("duration_s"), "classic"))
    has_load = any(v.get("load") for v in val.values())
    has_ms = any("ms_true_model" in v for v in val.values())
    head = (f"{'PI tuning':10s} {'K':>9s} {'Ti [s]':>9s} {'exp. [s]':>9s} "
            f"{'IAE step':>10s}" + (f" {'IAE load':>10s}" if has_load else "")
            + f" {'overshoot':>9s}" + (f" {'Ms(true)':>8s}" if has_ms else "") + "  status")
    lines = ["", head]
    for label, params, duration, key in rows:
        lines.append(_tuning_row(label, params or {}, duration, val.get(key, {}), has_load,
                                 has_ms))
    if val:
        lines.append(f"(IAE = ∫|r − y| dt in {'s' if units['y'] == '1' else units['y'] + '·s'}"
                     + ("; Ms(true): predicted maximum sensitivity on the true process, "
                        "AMIGO aims at 1.4)" if has_ms else ")"))
    return lines


def _tuning_row(label: str, params: dict[str, Any], duration: Any, v: dict[str, Any],
                has_load: bool, has_ms: bool) -> str:
    over = v.get("overshoot")
    row = (f"{label:10s} {_num(params.get('K')):>9s} {_num(params.get('Ti')):>9s} "
           f"{_num(duration):>9s} {_num(v.get('iae_setpoint')):>10s}")
    if has_load:
        row += f" {_num(v.get('iae_load')):>10s}"
    row += f" {(f'{100 * over:.0f} %' if over is not None else '-'):>9s}"
    if has_ms:
        row += f" {_num(v.get('ms_true_model')):>8s}"
    return row + f"  {v.get('status', 'not run')}"


def _classic_lines(classic: dict[str, Any], duration_s: float | None) -> list[str]:
    """The classic relay's point and the experiment-time ratio (``duration_s``: the
    proposed experiment's)."""
    if not classic:
        return []
    lines = [f"classic relay: Ku={_num(classic.get('Ku'))} Tu={_num(classic.get('Tu'))} s,"
             f" {classic.get('switches')} switches in {_num(classic.get('duration_s'))} s"
             f" (stationary: {classic.get('stationary')})"]
    if duration_s and classic.get("duration_s"):
        lines.append(f"experiment time, proposed / classic: "
                     f"{duration_s / classic['duration_s']:.2f}")
    return lines


def _certainty_lines(cert: Certainty | None) -> list[str]:
    """The model's ν-gap certainty and, beside it, the tuning's (one line each)."""
    from identification.report import tuning_line

    if cert is None or not cert.has_verdict:
        return []
    reason = cert.reason or (f"ν-gap bound {_num(cert.nugap_bound)}, "
                             f"threshold {_num(cert.threshold)}")
    lines = [f"model {'certain' if cert.certain else 'UNCERTAIN'}: {reason}"]
    tline = tuning_line(cert.tuning)
    return lines + ([tline] if tline else [])


def relauto_line(auto: dict[str, Any]) -> str:
    """RelAuto: how the experiment stopped, at which checkpoint, with which worst M_s of
    the suggested PI over the model set."""
    answers = auto.get("answers") or []
    text = f"RelAuto: stopped on {auto.get('stop') or '?'}"
    if auto.get("certain"):
        text += (f" (tuning certain: worst M_s {_num(auto.get('worst_ms'))} <= "
                 f"{_num(auto.get('threshold_ms'))} over the {auto.get('model')} model's "
                 f"uncertainty set, identified on the first "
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
    answer, worker = _answers(result, new)
    exp = session.experiments.get("new")
    if exp:
        write_experiment_csv(out_dir / "experiment.csv", exp)
        _plot_experiment(exp, answer.models or worker.models, answer.offset_fixed,
                         out_dir / "experiment.png", units)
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
    if worker.models:
        report.plot_bode({k: m.to_dict() for k, m in worker.models.items()},
                         out_dir / "bode.png", true_model=session.true_model,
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


def _answers(result: dict[str, Any], new: dict[str, Any]
             ) -> tuple[IdentifyResult, IdentifyResult]:
    """The reported result and the worker's answer as it came, typed; empty ones where
    either is malformed, so the record's files are still written."""
    try:
        return IdentifyResult.from_dict(result), IdentifyResult.from_dict(new)
    except ResultError:
        return IdentifyResult(), IdentifyResult()


def _plot_experiment(exp: dict[str, Any], models: Mapping[str, ModelFit], offset_fixed: bool,
                     path: Path, units: dict[str, str]) -> None:
    """experiment.png with each reported model's curve (:func:`model_curves`)."""
    curves = model_curves(exp, models, offset_fixed=offset_fixed)
    report.plot_experiment(exp, path, title=f"Autotuner experiment ({exp['meta'].get('design')})",
                           fits={k: c["y"] for k, c in curves.items()}, units=units,
                           labels={k: c["label"] for k, c in curves.items()})


def model_curves(experiment: dict[str, Any], models: Any,
                 offset_fixed: bool = False) -> dict[str, dict[str, Any]]:
    """{kind: {"y": simulated response, "label": legend text, "fit_percent": its fit on
    the record}} of every reported model (``models``: the result's ``models``, by kind, as
    JSON objects or parsed, :class:`ModelFit`), for the overlay of experiment.png.

    The curve is the response of exactly the model the table reports to u - u[0], plus
    its offset and drift: the fit's own for a fitted model; for a reduced one (its
    ``reduction``: the chordal FOTD of the chosen model is not a fit of the record, and is
    labelled so) the operating point where the identification fixed the offset
    (``offset_fixed``: every model's ``offset`` is that point), else re-estimated by least
    squares on the record - as the identification computed its fit %.  The initial-state terms, when
    fitted, are left out: they fade within the record.  A degenerate structure (a lag or a
    zero below a tenth of the sampling interval) is labelled with its simpler form
    ("= SOTD").  Empty when nothing was identified; a model the overlay cannot simulate is
    left out."""
    if not isinstance(models, Mapping) or not experiment.get("t"):
        return {}
    t = np.asarray(experiment["t"], dtype=float)
    u = np.asarray(experiment["u"], dtype=float)
    y = np.asarray(experiment["y"], dtype=float)
    if t.size < 2:
        return {}
    h = float(np.median(np.diff(t)))
    dev = float(np.sqrt(np.mean((y - np.mean(y)) ** 2)))
    curves: dict[str, dict[str, Any]] = {}
    for name, m in models.items():
        try:
            fit = m if isinstance(m, ModelFit) else ModelFit.from_dict(str(name), m)
            yhat, label = _model_curve(fit, t, y, u - u[0], h, offset_fixed)
        except Exception:  # a model the overlay cannot simulate is left out, not fatal
            continue
        if yhat is None or not np.all(np.isfinite(yhat)):
            continue
        n = min(yhat.size, y.size)
        fit_pc = (float(100.0 * (1.0 - np.sqrt(np.mean((y[:n] - yhat[:n]) ** 2)) / dev))
                  if dev > 0 else float("nan"))
        curves[name] = {"y": yhat, "fit_percent": fit_pc,
                        "label": f"{label}, fit {fit_pc:.1f} %"}
    return curves


def _model_curve(fit: ModelFit, t: np.ndarray, y: np.ndarray, du: np.ndarray, h: float,
                 offset_fixed: bool) -> tuple[np.ndarray | None, str]:
    """One model's overlay (:func:`model_curves`): its response to ``du`` plus its offset
    and drift, and its legend text (without the fit); None where it has no offset."""
    from identification.models import Model, simulate
    from identification.report import simpler_form, time_constants

    model = Model(fit.num, fit.den, fit.delay, fit.kind)
    response = simulate(model, du, h)
    drift = fit.drift or 0.0
    reduced = fit.reduction is not None
    if reduced and not (offset_fixed and fit.offset is not None):
        offset, drift = _own_offset(t, y, response, bool(drift))
    elif fit.offset is None:
        return None, ""
    else:
        offset = fit.offset
    yhat = response + float(offset) + float(drift) * (t - t[0])
    simpler, _, why = simpler_form(fit.kind, fit.parameters
                                   or time_constants(fit.as_model_dict()), h)
    label = f"{fit.kind.upper()} model"
    if fit.reduction is not None:
        label += f" (reduced from the {str(fit.reduction.get('from', '?')).upper()})"
    if why:
        label += f" = {simpler.upper()}"
    return yhat, label


def _own_offset(t: np.ndarray, y: np.ndarray, response: np.ndarray,
                drift: bool) -> tuple[float, float]:
    """(offset, drift) of y - response by least squares (a drift only where the fit had
    one): a reduced model's own nuisance on the record."""
    n = min(y.size, response.size)
    cols = [np.ones(n)] + ([t[:n] - t[0]] if drift else [])
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), y[:n] - response[:n], rcond=None)
    return float(coef[0]), float(coef[1]) if drift else 0.0
