"""The identification pipeline: experiment -> models, metrics, tunings -> result dict.

Paper II-B, II-C, as a sequence of stages, each a function with a small frozen dataclass
out (:func:`run_pipeline` strings them together; :class:`Stages` holds what they produced):

1. :func:`take_record` - isolated bad samples repaired, the record validated (``Record``);
2. :func:`prepare` - resampled to a uniform grid, smoothing spline with GCV
   (:mod:`.spline`) on the copy the search runs on, noise level and operating point
   (``Prepared``);
3. :func:`initial_values` - delay-grid least squares of the spline's derivatives for
   starting values (:mod:`.initial`; ``InitialValues``);
4. :func:`fit_models` - bounded Levenberg-Marquardt refinement of the simulation error with
   variable projection (:mod:`.fit`), nested starts (:mod:`.forms`), the nuisance
   regressors and the offset rule (:mod:`.nuisance`; ``Fits``);
5. :func:`choose_model` - the structure rules (:mod:`.structure`: the SOTD's damping, the
   TOZTD's form, the BIC choice; ``Choice``);
6. :func:`bound_uncertainty` - per model the parameters' spread and a 95 % bound on the
   chordal nu-gap to the truth (:mod:`.uncertainty`), the answer's certainty
   (:mod:`.certainty`), the reported FOTD as the chordal reduction of the chosen model
   (:mod:`.reduce`; ``Uncertainties``);
7. :func:`tune_models` - AMIGO/MIGO PI/PID per model and the suggested one (:mod:`.tuning`;
   ``Tunings``);
8. :func:`assess_tuning` - how certain the suggested tuning is: its worst M_s, margins and
   load-IAE spread over the chosen model's uncertainty set, certain when the worst M_s is
   at most ``threshold_ms``, else the robust PI (:mod:`.tuning_certainty`; the result's
   ``certainty.tuning``, what RelAuto stops on);
9. :func:`report` - the result dict (``Identification``).

Options are one frozen :class:`IdentifyOptions`.  A stage reads only the stages before it,
so one more stage is a function, a field of :class:`Stages` and a line in
:func:`run_pipeline`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .bode_view import bode_view
from .certainty import certainty, rival_of
from .errors import LogError
from .experiment import Experiment, repair_isolated, uniform, validate
from .fileio import write_json
from .fit import FIT_SAMPLES, FitResult, Projection, decimate, refine
from .forms import CHAIN, FIT_CHAIN, ZERO_FREE_KIND, nested_from
from .initial import ORDER, Candidate, SplineTable, initial_candidates
from .metrics import chordal_nugap, vinnicombe_nugap
from .models import KINDS, Model, as_model
from .nuisance import (
    fixed_offset_refits,
    noise_sigma,
    nuisance_decision,
    nuisance_refits,
    offset_rule,
    operating_point,
)
from .reduce import reduce_to_fotd
from .spline import smooth_pair
from .structure import NESTING_RTOL, choose_best, prefer_overdamped, richest, third_order_form
from .tuning import fotd_equivalent, top_tuning, tune
from .tuning_certainty import THRESHOLD_MS, tuning_certainty
from .uncertainty import LEVEL, METHOD, bound_parts, covariance, long_run_factor, parts_inputs

__all__ = ["IdentifyOptions", "Identification", "Stages", "as_model", "identify",
           "identify_full", "run_pipeline", "write_result"]


@dataclass(frozen=True)
class IdentifyOptions:
    """What to identify and report.

    ``models``: the kinds to fit (of ``models.KINDS``); ``true_model``: the true process
    (a Model, (num, den, delay) or a dict; it adds the nu-gaps); ``with_bode``: Bode data
    per model; ``drift`` / ``initial_state``: force the nuisance regressors on or off
    (None: the record decides, :func:`.nuisance.nuisance_decision`); ``threshold_ms``: the
    tuning is certain when its worst M_s over the model set is at most this."""

    models: tuple[str, ...] = KINDS
    true_model: Model | None = None
    with_bode: bool = True
    drift: bool | None = None
    initial_state: bool | None = None
    threshold_ms: float = THRESHOLD_MS

    def __post_init__(self) -> None:
        models = tuple(self.models)
        unknown = [m for m in models if m not in KINDS]
        if unknown or not models:
            raise ValueError(f"unknown model kinds {unknown} (known: {', '.join(KINDS)})")
        object.__setattr__(self, "models", models)
        object.__setattr__(self, "true_model", as_model(self.true_model))

    @property
    def fit_kinds(self) -> tuple[str, ...]:
        """The kinds fitted: the requested ones and, for a TOZTD, its zero-free form."""
        return self.models + ((ZERO_FREE_KIND,) if "toztd" in self.models else ())


@dataclass
class Identification:
    """Everything :func:`identify` computed, for plots and reports (the dict is ``result``)."""

    result: dict[str, Any]
    experiment: Experiment
    fits: dict[str, FitResult] = field(default_factory=dict)
    true_model: Model | None = None


# --- 1. the record ---------------------------------------------------------------------
@dataclass(frozen=True)
class Record:
    """The experiment with isolated bad samples repaired (``repaired``: their indices) and
    validated."""

    experiment: Experiment
    repaired: list[int]


def take_record(exp: Experiment | dict) -> Record:
    """Stage 1: repair isolated bad samples and validate (raises LogError)."""
    if isinstance(exp, dict):
        exp = Experiment.from_dict(exp)
    exp, repaired = repair_isolated(exp)
    return Record(validate(exp), repaired)


# --- 2. prepared -----------------------------------------------------------------------
@dataclass(frozen=True)
class Prepared:
    """The record on a uniform grid and what every later stage reads of it.

    ``table``: the smoothing spline's derivatives on the search copy (decimated by
    ``q_init`` for a long record, sample time ``h_init``); ``y_op``: the operating point
    the noise phase measured (None without one)."""

    record: Record
    ex: Experiment
    resampled: bool
    sigma: float | None
    y_op: float | None
    table: SplineTable
    q_init: int
    h_init: float
    lam: Any
    timing: dict[str, float]

    @property
    def h(self) -> float:
        return self.ex.h


def prepare(record: Record) -> Prepared:
    """Stage 2: uniform grid, noise level, operating point, smoothing spline.  A long record:
    the spline and the delay-grid least squares (starting values only) on the decimated
    copy the refinement searches on (:func:`.fit.decimate`)."""
    ex, resampled = uniform(record.experiment)
    t0 = time.perf_counter()
    q_init = -(-ex.samples // FIT_SAMPLES)
    if q_init > 1:
        _, u_init, y_init = decimate(ex.t, ex.u, ex.y, q_init)
    else:
        u_init, y_init = ex.u, ex.y
    spl, lam = smooth_pair(y_init, u_init)
    table = SplineTable(spl, y_init.size)
    timing = {"spline": time.perf_counter() - t0}
    return Prepared(record, ex, resampled, noise_sigma(record.experiment), operating_point(ex),
                    table, q_init, q_init * ex.h, lam, timing)


# --- 3. initial values -------------------------------------------------------------------
@dataclass(frozen=True)
class InitialValues:
    """Per fitted kind the least-squares starting candidates, best first (a third order
    may have none: it starts from the nested ones)."""

    starts: dict[str, list[Candidate]]
    timing: dict[str, float]

    def first(self, kind: str) -> Candidate | None:
        return self.starts[kind][0] if self.starts.get(kind) else None


def initial_values(prep: Prepared, options: IdentifyOptions) -> InitialValues:
    """Stage 3: delay-grid least squares of the spline's derivatives, per kind."""
    starts: dict[str, list[Candidate]] = {}
    timing: dict[str, float] = {}
    for kind in FIT_CHAIN:
        if kind not in options.fit_kinds:
            continue
        t0 = time.perf_counter()
        starts[kind] = initial_candidates(prep.table, prep.h_init, kind)
        timing[f"{kind}_initial"] = time.perf_counter() - t0
        if not starts[kind] and ORDER[kind] <= 2:
            raise LogError(prep.record.experiment.source or "<memory>",
                           f"no initial values for {kind}")
    return InitialValues(starts, timing)


# --- 4. fits -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Fits:
    """The refined fits with their nuisance regressors and offset.

    ``fits``: per requested kind; ``zero_free``: the TOZTD's zero-free form (fitted as its
    start; None without a TOZTD); ``floor``: the MSE below which fits count as equal (the
    rounding level of noise-free data); ``n_eff``: the samples the richest fit's residual
    supports (N over its long-run variance factor)."""

    fits: dict[str, FitResult]
    zero_free: FitResult | None
    initial_state: bool
    drift: bool
    nuisance_reason: str
    offset_reason: str
    floor: float
    n_eff: float
    nesting: dict[str, bool]
    timing: dict[str, float]


def _plain_fits(prep: Prepared, init: InitialValues, options: IdentifyOptions,
                timing: dict[str, float]) -> dict[str, FitResult]:
    """Every kind refined from its own starts and the nested ones, offset free."""
    ex, h = prep.ex, prep.h
    plain: dict[str, FitResult] = {}
    for kind in FIT_CHAIN:
        if kind not in options.fit_kinds:
            continue
        t0 = time.perf_counter()
        starts = init.starts[kind]
        extra = nested_from(kind, plain, h)
        if not starts and not extra:  # a third order asked for without a second order:
            # an SOTD (not reported) for its starts
            helper = refine("sotd", ex.t, ex.u, ex.y, h,
                            initial_candidates(prep.table, prep.h_init, "sotd"),
                            extra_starts=nested_from("sotd", plain, h))
            extra = nested_from(kind, {"sotd": helper}, h)
        plain[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts, extra_starts=extra)
        timing[f"{kind}_refine"] = time.perf_counter() - t0
    return plain


def _nesting(fits: dict[str, FitResult]) -> dict[str, bool]:
    """Each richer model of the chain fits no worse than the one it contains (rtol)."""
    nesting = {}
    for simple, rich in zip(CHAIN[:-1], CHAIN[1:], strict=True):
        if simple in fits and rich in fits:
            nesting[f"{rich}<={simple}"] = bool(
                fits[rich].mse <= fits[simple].mse * (1 + NESTING_RTOL))
    return nesting


def fit_models(prep: Prepared, init: InitialValues, options: IdentifyOptions) -> Fits:
    """Stage 4: the plain fits; the nuisance regressors where the record supports them;
    the offset fixed at the operating point where the residual is coloured."""
    ex, h = prep.ex, prep.h
    timing: dict[str, float] = {}
    plain = _plain_fits(prep, init, options, timing)
    t0 = time.perf_counter()
    x0, dr, nuisance_reason = nuisance_decision(
        plain, ex, h, prep.sigma, (options.initial_state, options.drift), prep.y_op)
    fits = (nuisance_refits(options.fit_kinds, plain, ex, h, x0, dr, init.starts)
            if (x0 or dr) else plain)
    timing["nuisance"] = time.perf_counter() - t0
    for kind, fit in fits.items():
        if not np.any(fit.model.num):  # e.g. u moved only in the last samples
            raise LogError(prep.record.experiment.source or "<memory>",
                           f"{kind} fit has zero gain: y shows no response to u")
    rich = richest(fits)
    floor = (1e-5 * float(np.ptp(ex.y))) ** 2  # below: noise-free, numerically equal
    lrf = long_run_factor(ex.y - fits[rich].yhat)
    t0 = time.perf_counter()
    fix_offset, offset_reason = offset_rule(fits, prep.y_op, lrf, ex.y.size)
    if fix_offset and prep.y_op is not None:
        fits = fixed_offset_refits(fits, ex, h, prep.y_op, init.starts)
        lrf = long_run_factor(ex.y - fits[rich].yhat)
    timing["offset"] = time.perf_counter() - t0
    fits = dict(fits)
    zero_free = fits.pop(ZERO_FREE_KIND, None)
    return Fits(fits, zero_free, x0, dr, nuisance_reason, offset_reason, floor,
                ex.y.size / lrf, _nesting(fits), timing)


# --- 5. choice ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Choice:
    """The fits in their reported forms, the chosen kind and why.

    ``damping``: the SOTD's note (:func:`.structure.prefer_overdamped`), ``form``: the
    TOZTD's (:func:`.structure.third_order_form`); None where there is no such model."""

    fits: dict[str, FitResult]
    best: str
    reason: str
    damping: dict[str, Any] | None
    form: dict[str, Any] | None
    timing: dict[str, float]


def choose_model(prep: Prepared, fitted: Fits) -> Choice:
    """Stage 5: the SOTD's damping, the TOZTD's form, then the BIC choice."""
    fits = dict(fitted.fits)
    t0 = time.perf_counter()
    damping = prefer_overdamped(fits, prep.ex, prep.h, fitted.n_eff)
    timing = {"damping": time.perf_counter() - t0}
    free_sotd = (damping["free_mse"] if damping is not None and damping["critically_damped"]
                 else None)
    form = third_order_form(fits, prep.ex, prep.h, fitted.n_eff, fitted.floor, free_sotd,
                            fitted.zero_free)
    refused = {"toztd": form["refused"]} if form and "refused" in form else None
    best, reason = choose_best(fits, floor=fitted.floor, n_eff=fitted.n_eff,
                               free_sotd_mse=free_sotd, refused=refused)
    return Choice(fits, best, reason, damping, form, timing)


# --- 6. uncertainty ----------------------------------------------------------------------
@dataclass(frozen=True)
class Uncertainties:
    """Per model its uncertainty dict and the model reported (the fit's, or for the FOTD
    the chordal reduction of the chosen model), and the answer's certainty.

    ``reduction``: the reduced FOTD's chordal distance to the chosen model (None when the
    FOTD is the fit's own); ``covariances``: each fit's linearised covariance
    (:func:`.uncertainty.covariance`; the tuning's certainty reads the chosen one's)."""

    models: dict[str, dict[str, Any]]
    reported: dict[str, Model]
    certainty: dict[str, Any]
    reduction: float | None
    covariances: dict[str, Any] = field(default_factory=dict)  # .uncertainty.Uncertainty


def _own_bound(u: Any, fit: FitResult) -> dict[str, Any]:
    """A model's own uncertainty from its linearised covariance ``u``: the parameters'
    spread and the sampled nu-gap bound."""
    bound, q_var, q_struct = bound_parts(fit.model.kind, u, fit.model)
    return {"level": LEVEL, "param_std": u.param_std(), "nugap_bound": bound,
            "method": METHOD, "inflation": u.inflation,
            "variance_part": q_var, "structure_part": q_struct,
            **parts_inputs(u, fit.model)}


def _reduced_fotd(prep: Prepared, fits: dict[str, FitResult], best: str) -> tuple[Model, float]:
    """The FOTD nearest (chordally) to the chosen model, and its distance to it: the
    reported FOTD when the chosen model is not the FOTD (the time-domain MSE optimum of
    the FOTD structure is a near-integrator on lag-dominated processes)."""
    fm = fits["fotd"].model
    duration = max(float(prep.ex.t[-1] - prep.ex.t[0]), prep.h)
    t_max = 1e3 * duration
    a0 = max(fm.den[1], 1.0 / t_max)
    starts_f = [(fm.num[-1] / a0, 1.0 / a0, fm.delay)]
    g0 = fits[best].model.static_gain
    if np.isfinite(g0) and g0 != 0:
        starts_f.append((g0, 1.0 / a0, fm.delay))
    fo = fotd_equivalent(fits[best].model)
    if "Kp" in fo:
        starts_f.append((fo["Kp"], fo["T"], fo["L"]))
    return reduce_to_fotd(fits[best].model, starts_f, t_max)


def bound_uncertainty(prep: Prepared, choice: Choice, options: IdentifyOptions) -> Uncertainties:
    """Stage 6: each model's bound; the certainty of the chosen one (its bound raised to a
    rival's distance where the rival lies beyond the threshold); the other models' bounds
    through the chosen one (triangle inequality)."""
    fits, best, models = choice.fits, choice.best, options.models
    ex = prep.ex
    covs = {kind: covariance(fits[kind], ex.t, ex.u, ex.y, prep.h) for kind in models}
    unc = {kind: _own_bound(covs[kind], fits[kind]) for kind in models}
    reported = {kind: fits[kind].model for kind in models}
    # the models the evidence did not choose, at their chordal distance to the chosen one
    to_best = {kind: float(chordal_nugap(reported[kind], reported[best])[0])
               for kind in models if kind not in ("fotd", best)}
    b_best = unc[best]["nugap_bound"]  # its own: the other models' bounds go through it
    cert = certainty(best, b_best, reported[best], rival_of(best, to_best), unc[best])
    if "rival" in cert and not cert["rival_distance"] <= cert["threshold"]:
        # the rival fits as well and lies beyond the threshold: the truth may be where it
        # is, so the chosen model's bound is at least its distance (certain <=> bound <=
        # threshold still holds for whoever reads only the bound)
        raised = float(min(1.0, max(unc[best]["nugap_bound"], cert["rival_distance"])))
        unc[best].update(nugap_bound=raised, rival_part=cert["rival_distance"])
        cert["nugap_bound"] = raised
    reduction = None
    if "fotd" in models and best != "fotd":
        reported["fotd"], reduction = _reduced_fotd(prep, fits, best)
        unc["fotd"]["nugap_bound"] = float(min(1.0, reduction + b_best))
        for part in ("variance_part", "structure_part", "white_tolerance",
                     "chordal_scale"):  # they were the MSE optimum's
            unc["fotd"].pop(part)
        unc["fotd"]["method"] = (f"chordal reduction of the {best} model: its distance to "
                                 f"it ({reduction:.3g}) plus that model's bound (triangle "
                                 "inequality)")
    for kind, dist in to_best.items():
        # a model the evidence did not choose: its own sampled bound assumes its structure;
        # the triangle inequality through the chosen model bounds its structural error
        unc[kind]["nugap_bound"] = float(min(1.0, max(unc[kind]["nugap_bound"], dist + b_best)))
    return Uncertainties(unc, reported, cert, reduction, covs)


# --- 7. tunings --------------------------------------------------------------------------
@dataclass(frozen=True)
class Tunings:
    """Per reported model its tunings (:func:`.tuning.tune`), and the suggested one
    (:func:`.tuning.top_tuning`: AMIGO, or MIGO where AMIGO's predicted M_s is high)."""

    models: dict[str, dict[str, Any]]
    suggested: dict[str, Any]


def tune_models(choice: Choice, unc: Uncertainties) -> Tunings:
    """Stage 7: AMIGO (and, but for the FOTD, MIGO) PI/PID on every reported model."""
    per_model = {kind: tune(m, with_migo=kind != "fotd") for kind, m in unc.reported.items()}
    return Tunings(per_model, top_tuning(choice.best, per_model[choice.best]))


# --- 8. the tuning's certainty --------------------------------------------------------
def _relay_switches(exp: Experiment) -> int | None:
    """The relay switches in the record (its meta ``switch_times``); None for a record
    without them (a log of another experiment)."""
    sw = exp.meta.get("switch_times") if isinstance(exp.meta, dict) else None
    return len(sw) if isinstance(sw, (list, tuple)) and sw else None


def assess_tuning(prep: Prepared, choice: Choice, tunings: Tunings,
                  options: IdentifyOptions,
                  uncertainties: Uncertainties | None = None) -> dict[str, Any]:
    """Stage 8: the suggested PI/PID over the chosen model's uncertainty set (the bound's
    sampled models, their spread by the record's relay switches: :mod:`.tuning_certainty`);
    the chosen fit's covariance from ``uncertainties`` where stage 6 computed it."""
    fit = choice.fits[choice.best]
    covs = uncertainties.covariances if uncertainties is not None else {}
    unc = covs.get(choice.best) or covariance(fit, prep.ex.t, prep.ex.u, prep.ex.y, prep.h)
    tuning = tunings.suggested
    return tuning_certainty(fit.model, unc, tuning.get("pi"), tuning.get("pid"),
                            options.threshold_ms,
                            switches=_relay_switches(prep.record.experiment))


# --- 9. report ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Stages:
    """What every stage produced, for the report."""

    options: IdentifyOptions
    prepared: Prepared
    initial: InitialValues
    fits: Fits
    choice: Choice
    uncertainty: Uncertainties
    tunings: Tunings
    tuning_certainty: dict[str, Any] = field(default_factory=dict)


def _fotd_mse(model: Model, ex: Experiment, fit: FitResult) -> float:
    """MSE of a given FOTD on the record, offset (and the fit's nuisance) re-estimated."""
    proj = Projection("fotd", ex.t, ex.u, ex.y, ex.h, fit.drift_used, fit.initial_state_used,
                      fit.fixed_offset)
    X = proj.design(np.asarray(model.den[1:]), model.delay).copy()
    r = proj.y - model.num[-1] * X[0]
    R = X[1:]
    if R.shape[0]:
        c, *_ = np.linalg.lstsq(R.T, r, rcond=None)
        r = r - c @ R
    return float(r @ r) / r.size


def _initial_dict(st: Candidate | None, fit: FitResult) -> dict[str, Any]:
    if st is not None:
        return {"a": [float(v) for v in st.a], "b": [float(v) for v in st.b],
                "delay": st.delay, "ls_residual": st.residual}
    return {"a": list(fit.start.get("a", [])), "b": [], "delay": fit.start.get("delay"),
            "ls_residual": None, "from": "nested starts of the second-order models"}


def _model_dict(kind: str, s: Stages, views: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """One model's entry of ``result["models"]``."""
    ex, choice, unc = s.prepared.ex, s.choice, s.uncertainty
    fit, m = choice.fits[kind], unc.reported[kind]
    d = m.as_dict()
    if m is fit.model:
        d.update(mse=fit.mse, fit_percent=fit.fit_percent)
    else:
        mse_r = _fotd_mse(m, ex, fit)
        dev = float(np.mean((ex.y - ex.y.mean()) ** 2))
        d.update(mse=mse_r, fit_percent=float(100 * (1 - np.sqrt(mse_r / dev)))
                 if dev > 0 else 0.0)
        d["reduction"] = {"from": choice.best, "chordal_distance": unc.reduction,
                          "method": "min over (K, T, L) of max_w chordal distance "
                                    "to the chosen model"}
    d["fit_optimum"] = {**fit.model.as_dict(), "mse": fit.mse}
    d["initial"] = _initial_dict(s.initial.first(kind), fit)
    d["offset"] = fit.offset
    d["drift"] = fit.drift
    d["evaluations"] = fit.evaluations
    if kind == "sotd" and choice.damping is not None:
        d["damping"] = choice.damping
    if kind == "toztd" and choice.form is not None:
        d["form"] = choice.form
    d["uncertainty"] = unc.models[kind]
    truth = s.options.true_model
    if truth is not None:
        nugap = chordal_nugap(m, truth)[0]
        d["nugap"] = nugap
        d["vinnicombe"] = vinnicombe_nugap(m, truth, nugap)
    d["tunings"] = s.tunings.models[kind]
    if s.options.with_bode:
        d["bode"] = views[kind]
    return d


def _bode_views(s: Stages) -> dict[str, dict[str, Any]]:
    """Each model's Bode data as every plot draws it (:func:`bode_view.bode_view`: the
    excited band, degenerate parts folded, the phase continuous), the band centred by the
    record's relay switches, else by the chosen model."""
    if not s.options.with_bode:
        return {}
    reported, best, ex = s.uncertainty.reported, s.choice.best, s.prepared.ex
    order = {best: reported[best], **{k: reported[k] for k in s.options.models}}
    truth = s.options.true_model
    if truth is not None:
        order["true"] = truth
    view = bode_view(order, h=s.prepared.h, switch_times=ex.meta.get("switch_times"),
                     t_period=ex.meta.get("t_period"), points=120)
    return {k: {**c, "band": view["band"]} for k, c in view["curves"].items()}


def report(s: Stages, timing: dict[str, float]) -> Identification:
    """Stage 9: the result dict (JSON-serialisable; ``result.schema.json``)."""
    prep, fitted = s.prepared, s.fits
    exp = prep.record.experiment
    views = _bode_views(s)
    result: dict[str, Any] = {
        "models": {kind: _model_dict(kind, s, views) for kind in s.options.models},
        "best": s.choice.best,
        "best_reason": s.choice.reason,
        "certainty": {**s.uncertainty.certainty, "tuning": s.tuning_certainty},
        "nesting": {"ok": all(fitted.nesting.values()), "checks": fitted.nesting,
                    "rtol": NESTING_RTOL},
        "nuisance": {"initial_state": fitted.initial_state, "drift": fitted.drift,
                     "reason": fitted.nuisance_reason, "operating_point": prep.y_op,
                     "offset_fixed": bool(any(f.fixed_offset is not None
                                              for f in s.choice.fits.values())),
                     "offset_reason": fitted.offset_reason},
        "tuning": s.tunings.suggested,
        "experiment": {"samples": exp.samples, "h": prep.h, "duration": exp.duration,
                       "noise_sigma": prep.sigma, "resampled": prep.resampled,
                       "source": exp.source, "spline_lambda": prep.lam,
                       "repaired_samples": prep.record.repaired,
                       "design": exp.meta.get("design"),
                       "effective_samples": float(fitted.n_eff),
                       "search_decimation": prep.q_init},
        "timing": timing,
    }
    truth = s.options.true_model
    if truth is not None:
        result["true_model"] = truth.as_dict()
        if s.options.with_bode:
            result["true_model"]["bode"] = views["true"]
    return Identification(result, prep.ex, s.choice.fits, truth)


def run_pipeline(exp: Experiment | dict, options: IdentifyOptions) -> Identification:
    """The stages in order (module doc); raises LogError for a bad experiment."""
    t_start = time.perf_counter()
    prep = prepare(take_record(exp))
    init = initial_values(prep, options)
    fitted = fit_models(prep, init, options)
    choice = choose_model(prep, fitted)
    t_ident = time.perf_counter() - t_start
    t0 = time.perf_counter()
    unc = bound_uncertainty(prep, choice, options)
    tunings = tune_models(choice, unc)
    t1 = time.perf_counter()
    assessed = assess_tuning(prep, choice, tunings, options, unc)
    stages = Stages(options, prep, init, fitted, choice, unc, tunings, assessed)
    timing = {**prep.timing, **init.timing, **fitted.timing, **choice.timing,
              "identification": t_ident, "tuning_certainty": time.perf_counter() - t1}
    ident = report(stages, timing)
    timing["evaluation"] = time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_start
    return ident


def identify_full(exp: Experiment | dict, models: Any = KINDS, true_model: Any = None,
                  with_bode: bool = True, drift: bool | None = None,
                  initial_state: bool | None = None,
                  options: IdentifyOptions | None = None,
                  threshold_ms: float = THRESHOLD_MS) -> Identification:
    """Run the pipeline and keep the fitted trajectories (see :func:`identify`);
    ``options`` replaces the keyword arguments."""
    if options is None:
        options = IdentifyOptions(tuple(models), true_model, with_bode, drift, initial_state,
                                  threshold_ms)
    return run_pipeline(exp, options)


def identify(exp: Experiment | dict, models: Any = KINDS, true_model: Any = None,
             with_bode: bool = True, threshold_ms: float = THRESHOLD_MS) -> dict[str, Any]:
    """Identify ``models`` from an experiment; returns the result dict (JSON-serialisable).

    ``true_model`` (a Model, (num, den, delay) or a dict) adds "nugap" (the paper's
    max chordal distance) and "vinnicombe" per model.  ``threshold_ms``: the tuning is
    certain when its worst M_s over the model's uncertainty set is at most this
    (``certainty.tuning``).  Raises LogError for a bad experiment.
    """
    return identify_full(exp, models, true_model, with_bode,
                         threshold_ms=threshold_ms).result


def write_result(path: str | os.PathLike[str], result: dict[str, Any]) -> None:
    """Write the result as standard JSON (NaN/inf as null) atomically: a temporary file
    in the same directory, fsync, then os.replace, so a reader never sees a half-written
    file (``identification.fileio.write_json``)."""
    write_json(path, result, indent=1, default=_jsonable)


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
