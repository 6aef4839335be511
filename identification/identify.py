"""The identification pipeline: experiment -> models, metrics, tunings -> result dict.

Steps (paper II-B, II-C): smoothing spline with GCV (:mod:`.spline`), delay-grid least
squares for starting values (:mod:`.initial`), NLopt refinement of the simulation error with
variable projection (:mod:`.fit`), metrics (:mod:`.metrics`), tunings (:mod:`.tuning`).

Choice of the "best" model: the SOTD, as in the paper, unless its MSE exceeds 1.2 times the
lowest MSE of the fitted models; then the first of SOZTD, FOTD within that margin (the
lowest MSE otherwise).  The top-level ``tuning`` is AMIGO PI/PID on the best model, or MIGO
where AMIGO's predicted M_s on that model exceeds 2 (``pi_method``/``pid_method`` say which).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import LogError
from .experiment import Experiment, repair_isolated, uniform, validate
from .fit import FitResult, refine
from .initial import SplineTable, initial_candidates
from .metrics import bode, chordal_nugap, vinnicombe_nugap
from .models import KINDS, Model
from .spline import smooth_pair
from .tuning import tune

BEST_PREFERENCE = ("sotd", "soztd", "fotd")
BEST_MARGIN = 1.2
MS_LIMIT = 2.0


@dataclass
class Identification:
    """Everything :func:`identify` computed, for plots and reports (the dict is ``result``)."""

    result: dict[str, Any]
    experiment: Experiment
    fits: dict[str, FitResult] = field(default_factory=dict)
    true_model: Model | None = None


def as_model(true_model: Any) -> Model | None:
    """Accept a Model, (num, den, delay) or {"num","den","delay"}; None passes through."""
    if true_model is None or isinstance(true_model, Model):
        return true_model
    if isinstance(true_model, dict):
        num, den, delay = true_model["num"], true_model["den"], true_model.get("delay", 0.0)
    else:
        num, den, delay = true_model
    num = tuple(float(c) for c in np.atleast_1d(num))
    den = tuple(float(c) for c in np.atleast_1d(den))
    if not den or den[0] == 0 or not num:
        raise ValueError("true model: den must have a non-zero leading coefficient")
    return Model(num, den, float(delay), "true")


def _noise_sigma(exp: Experiment) -> float | None:
    s = exp.meta.get("noise_sigma")
    if s is not None:
        return float(s)
    if exp.phase is not None:
        y = exp.y[np.asarray(exp.phase).astype(str) == "NOISE"]
        if y.size > 3:
            return float(np.std(np.diff(y)) / np.sqrt(2.0))
    return None


def choose_best(fits: dict[str, FitResult], floor: float = 0.0) -> str:
    """The preference rule of the module doc; MSEs below ``floor`` (rounding level of
    noise-free data) count as equal."""
    mse = {k: max(f.mse, floor) for k, f in fits.items()}
    low = min(mse.values())
    for kind in BEST_PREFERENCE:
        if kind in mse and mse[kind] <= BEST_MARGIN * low:
            return kind
    return min(mse, key=mse.get)


def top_tuning(best: str, tunings: dict[str, Any]) -> dict[str, Any]:
    """AMIGO PI/PID on the best model; MIGO instead where AMIGO's predicted M_s exceeds
    ``MS_LIMIT`` (a poor FOTD equivalent) and MIGO found a tuning."""
    out: dict[str, Any] = {"model": best}
    for kind in ("pi", "pid"):
        amigo, migo = tunings[f"amigo_{kind}"], tunings.get(f"migo_{kind}")
        if amigo["Ms"] > MS_LIMIT and migo is not None:
            out[kind], out[f"{kind}_method"] = migo, "MIGO"
        else:
            out[kind], out[f"{kind}_method"] = amigo, "AMIGO"
    return out


def identify_full(exp: Experiment | dict, models=KINDS, true_model=None,
                  with_bode: bool = True) -> Identification:
    """Run the pipeline and keep the fitted trajectories (see :func:`identify`)."""
    t_start = time.perf_counter()
    if isinstance(exp, dict):
        exp = Experiment.from_dict(exp)
    exp, repaired = repair_isolated(exp)
    exp = validate(exp)
    models = tuple(models)
    unknown = [m for m in models if m not in KINDS]
    if unknown or not models:
        raise ValueError(f"unknown model kinds {unknown} (known: {', '.join(KINDS)})")
    truth = as_model(true_model)
    ex, resampled = uniform(exp)
    h = ex.h
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    spl, lam = smooth_pair(ex.y, ex.u)
    table = SplineTable(spl, ex.samples)
    timing["spline"] = time.perf_counter() - t0
    fits: dict[str, FitResult] = {}
    out_models: dict[str, Any] = {}
    for kind in models:
        t0 = time.perf_counter()
        starts = initial_candidates(table, h, kind)
        timing[f"{kind}_initial"] = time.perf_counter() - t0
        if not starts:
            raise LogError(exp.source or "<memory>", f"no initial values for {kind}")
        t0 = time.perf_counter()
        fit = refine(kind, ex.t, ex.u, ex.y, h, starts)
        timing[f"{kind}_refine"] = time.perf_counter() - t0
        if not np.any(fit.model.num):  # e.g. u moved only in the last samples
            raise LogError(exp.source or "<memory>",
                           f"{kind} fit has zero gain: y shows no response to u")
        fits[kind] = fit
        d = fit.model.as_dict()
        d.update(mse=fit.mse, fit_percent=fit.fit_percent)
        d["initial"] = {"a": [float(v) for v in starts[0].a],
                        "b": [float(v) for v in starts[0].b],
                        "delay": starts[0].delay, "ls_residual": starts[0].residual}
        d["offset"] = fit.offset
        d["drift"] = fit.drift
        d["evaluations"] = fit.evaluations
        out_models[kind] = d
    timing["identification"] = time.perf_counter() - t_start
    t0 = time.perf_counter()
    for kind, fit in fits.items():
        d = out_models[kind]
        if truth is not None:
            d["nugap"] = chordal_nugap(fit.model, truth)[0]
            d["vinnicombe"] = vinnicombe_nugap(fit.model, truth)
        d["tunings"] = tune(fit.model, with_migo=kind != "fotd")
        if with_bode:
            d["bode"] = bode(fit.model, points=120)
    best = choose_best(fits, floor=(1e-9 * float(np.ptp(ex.y))) ** 2)
    tuning = top_tuning(best, out_models[best]["tunings"])
    timing["evaluation"] = time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_start
    result: dict[str, Any] = {
        "models": out_models,
        "best": best,
        "tuning": tuning,
        "experiment": {"samples": exp.samples, "h": h, "duration": exp.duration,
                       "noise_sigma": _noise_sigma(exp), "resampled": resampled,
                       "source": exp.source, "spline_lambda": lam,
                       "repaired_samples": repaired,
                       "design": exp.meta.get("design")},
        "timing": timing,
    }
    if truth is not None:
        result["true_model"] = truth.as_dict()
        if with_bode:
            result["true_model"]["bode"] = bode(truth, points=120)
    return Identification(result, ex, fits, truth)


def identify(exp: Experiment | dict, models=KINDS, true_model=None,
             with_bode: bool = True) -> dict[str, Any]:
    """Identify ``models`` from an experiment; returns the result dict (JSON-serialisable).

    ``true_model`` (a Model, (num, den, delay) or a dict) adds "nugap" (the paper's
    max chordal distance) and "vinnicombe" per model.  Raises LogError for a bad experiment.
    """
    return identify_full(exp, models, true_model, with_bode).result


def write_result(path: str | os.PathLike[str], result: dict[str, Any]) -> None:
    """Write the result as JSON atomically: a temporary file in the same directory, fsync,
    then os.replace, so a reader never sees a half-written file."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".part", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=1, allow_nan=True, default=_jsonable)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
