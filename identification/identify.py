"""The identification pipeline: experiment -> models, metrics, tunings -> result dict.

Steps (paper II-B, II-C): smoothing spline with GCV (:mod:`.spline`), delay-grid least
squares for starting values (:mod:`.initial`), bounded Levenberg-Marquardt refinement (the
paper: NLopt; :mod:`.fit` says why not) of the simulation error with
variable projection (:mod:`.fit`), metrics (:mod:`.metrics`), tunings (:mod:`.tuning`).

Issue 10 ("beat a naive fit and the paper"):

* Nested fits.  FOTD, SOTD, SOZTD in that order; each richer model is also started from
  the simpler one's optimum (:func:`.fit.nested_starts`), so it never ends worse; the
  result's ``nesting`` reports SOTD MSE <= FOTD MSE and SOZTD MSE <= SOTD MSE (rtol 1e-3).
* Nuisance regressors only where the record supports them.  The plain fits have an offset
  only.  When the record starts with the sequencer's NOISE phase at constant u, that phase
  shows the start stationary: no initial state, and a drift only if the sequencer's
  3-sigma drift test found one.  Otherwise (a plain CSV, say) initial state and drift are
  tried on the richest model and kept only if BIC with twice the penalty prefers them,
  the richest plain fit is not already at the noise level, and the offset lies inside the
  data's range (widened by its span) and the drift over the record below the span; then
  every model is refitted with them (``nuisance`` in the result says what and why).
* Model choice: the lowest BIC N_eff ln(MSE) + p ln(N_eff) with N_eff = N / (the richest
  fit's residual long-run variance factor): a coloured residual carries fewer independent
  samples, so an extra parameter must buy more.  A richer model must lower the BIC by more
  than ``BIC_TIE``; ``best_reason`` says so in a sentence.
* The SOTD's pole pair must earn its parameter: when the free pair (complex, or two
  distinct real poles) lowers the BIC by no more than ``BIC_TIE`` against the critically
  damped K e^{-Ls}/(1 + Ts)^2 (one parameter fewer), the SOTD is the critically damped one
  (``models.sotd.damping`` says which and why; ``OVERDAMPED`` switches it off).
* The reported FOTD, when the best model is not the FOTD, is the chordal reduction of the
  best model (:mod:`.reduce`), not the time-domain MSE optimum of the FOTD structure (a
  near-integrator on lag-dominated processes); the MSE optimum stays in ``fit_optimum``.
* Uncertainty (:mod:`.uncertainty`): per model ``param_std`` and a 95 % bound on the
  chordal nu-gap to the truth; ``certainty`` = the chosen model's bound against
  ``CERTAIN_THRESHOLD`` = 0.10.  Why 0.10: a controller with generalised stability margin
  b(P, C) keeps arcsin b(P_true, C) >= arcsin b(P, C) - arcsin nu(P, P_true) (Vinnicombe);
  the AMIGO/MIGO tunings (M_s ~ 1.4) have b ~ 0.3, so a nu-gap below 0.1 keeps at least
  about two thirds of that margin.  Non-chosen models get at least, by the triangle
  inequality, their nu-gap to the chosen model plus its bound.

The top-level ``tuning`` is AMIGO PI/PID on the best model, or MIGO where AMIGO's
predicted M_s on that model exceeds 2 (``pi_method``/``pid_method`` say which).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import LogError
from .experiment import Experiment, repair_isolated, uniform, validate
from .fileio import write_json
from .fit import FIT_SAMPLES, FitResult, decimate, nested_starts, refine
from .initial import ORDER, SplineTable, initial_candidates
from .metrics import bode, chordal_nugap, vinnicombe_nugap
from .models import KINDS, Model
from .reduce import reduce_to_fotd
from .spline import smooth_pair
from .tuning import fotd_equivalent, tune
from .uncertainty import LEVEL, METHOD, bound_parts, covariance, long_run_factor

CHAIN = ("fotd", "sotd", "soztd")  # each model contains the one before it
N_PARAMS = {"fotd": 3, "sotd": 4, "soztd": 5}  # poles + numerator + delay
BIC_TIE = 2.0  # a richer model must lower the (effective-N) BIC by more than this
NUISANCE_EVAL = 60  # warm-started refit when initial state / drift are added
NESTING_RTOL = 1e-3
CERTAIN_THRESHOLD = 0.10
MS_LIMIT = 2.0  # PI: MIGO instead of AMIGO above this predicted M_s (see top_tuning)
MS_LIMIT_PID = 1.6  # PID: the same, tighter (AMIGO PID reaches M_s 1.6-1.9 on some)
OVERDAMPED = True  # a complex SOTD pole pair must earn its parameter (_prefer_overdamped)
DAMPING_EVAL = 40  # residual evaluations of the critically damped SOTD's refinement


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


def choose_best(fits: dict[str, FitResult], floor: float = 0.0,
                n_eff: float | None = None) -> tuple[str, str]:
    """The model the evidence supports, and why (module doc): the lowest BIC
    N_eff ln(MSE) + p ln(N_eff) over the fitted models, a richer model only if it lowers
    the BIC by more than ``BIC_TIE``.  ``n_eff`` is the number of independent samples the
    residual supports (N over its long-run variance factor); MSEs below ``floor``
    (the rounding level of noise-free data) count as equal."""
    kinds = [k for k in CHAIN if k in fits]
    n = float(n_eff) if n_eff else 1000.0
    bic = {k: n * np.log(max(fits[k].mse, floor, 1e-300)) + N_PARAMS[k] * np.log(n)
           for k in kinds}
    choice = kinds[0]
    for k in kinds[1:]:
        if bic[k] < bic[choice] - BIC_TIE:
            choice = k
    others = [k for k in kinds if k != choice]
    detail = ", ".join(f"{k} {bic[k] - bic[choice]:+.1f}" for k in others)
    reason = (f"{choice}: lowest BIC on the effective sample size N_eff = {n:.0f}"
              + (f" (BIC relative to it: {detail}; a richer model must gain more than "
                 f"{BIC_TIE:g})" if others else ""))
    return choice, reason


def top_tuning(best: str, tunings: dict[str, Any]) -> dict[str, Any]:
    """AMIGO PI/PID on the best model (from its step-response FOTD, the one the AMIGO rules
    were derived with: ``tuning.fotd_equivalent``); MIGO (M = 1.4) instead where AMIGO's
    predicted M_s on the model exceeds ``MS_LIMIT`` (PI) or ``MS_LIMIT_PID`` (PID) and MIGO
    found a tuning.

    The limits are measured (batch, 133 processes x 4 designs, M_s and load IAE on the true
    process, BENCHMARKS.md issue 11): AMIGO PI from the step FOTD stays at M_s <= 1.6 on the
    truth everywhere, and where its predicted M_s exceeds 1.6 the model is poor and MIGO on
    it is the more cautious one (IAE 1.2x the reference), so PI switches only above 2.0;
    AMIGO PID reaches M_s 1.6-1.9 on 28 of the 133 (the higher-order P3-P5, P8, P9
    families), where MIGO PID holds the 1.4 circle, so PID switches above 1.6.
    """
    out: dict[str, Any] = {"model": best}
    for kind, limit in (("pi", MS_LIMIT), ("pid", MS_LIMIT_PID)):
        amigo, migo = tunings[f"amigo_{kind}"], tunings.get(f"migo_{kind}")
        if amigo["Ms"] > limit and migo is not None:
            out[kind], out[f"{kind}_method"] = migo, "MIGO"
        else:
            out[kind], out[f"{kind}_method"] = amigo, "AMIGO"
    return out


def _nested(kind: str, fits: dict[str, FitResult], h: float) -> list[tuple[np.ndarray, float]]:
    """Nested starts of ``kind`` from the richest fitted model it contains."""
    for simpler in reversed(CHAIN[:CHAIN.index(kind)]):
        if simpler in fits:
            return nested_starts("soztd" if kind == "soztd" and simpler == "sotd" else
                                 ("sotd" if ORDER[simpler] == 1 else "soztd"),
                                 fits[simpler], h)
    return []


MIN_NOISE_SAMPLES = 20
FIX_OFFSET = False  # measured on the 17-process subset: a free offset extrapolates better


def operating_point(ex: Experiment) -> float | None:
    """The output's operating point measured before the relay: the mean of y over the
    leading NOISE phase when it has at least ``MIN_NOISE_SAMPLES`` samples at constant u;
    None otherwise (then the offset is estimated with the model)."""
    if ex.phase is None:
        return None
    ph = np.asarray(ex.phase).astype(str)
    if ph[0] != "NOISE":
        return None
    n = int(np.argmax(ph != "NOISE")) if np.any(ph != "NOISE") else ph.size
    if n < MIN_NOISE_SAMPLES or np.ptp(ex.u[:n]) > 0:
        return None
    return float(np.mean(ex.y[:n]))


def _plausible_nuisance(fit: FitResult, y: np.ndarray, duration: float) -> bool:
    """Offset inside the data's range (widened by its span), drift over the record below
    the data's span: anything else is the regressor absorbing model error."""
    span = float(np.ptp(y)) or 1.0
    lo, hi = float(np.min(y)) - span, float(np.max(y)) + span
    return lo <= fit.offset <= hi and abs(fit.drift) * duration <= span


def _nuisance(fits: dict[str, FitResult], ex: Experiment, h: float, sigma: float | None,
              requested: tuple[bool | None, bool | None],
              y_op: float | None) -> tuple[bool, bool, str]:
    """Decide initial state and drift on the richest plain fit (see module doc)."""
    want_x0, want_drift = requested
    if want_x0 is not None and want_drift is not None:
        return bool(want_x0), bool(want_drift), "as requested"
    kind = [k for k in CHAIN if k in fits][-1]
    plain = fits[kind]
    seq_drift = ex.meta.get("drift")
    if (y_op is not None and want_drift is None and isinstance(seq_drift, (int, float))
            and not (np.isfinite(seq_drift) and seq_drift != 0.0)):
        return bool(want_x0), False, ("the noise phase shows a stationary start and no "
                                      "significant drift (the sequencer's 3-sigma test)")
    N = ex.y.size
    duration = max(float(ex.t[-1] - ex.t[0]), h)
    floor = (1e-9 * float(np.ptp(ex.y))) ** 2
    if sigma is not None and plain.mse <= sigma**2 * (1.0 + 4.0 * np.sqrt(2.0 / N)):
        return bool(want_x0), bool(want_drift), (
            f"{kind} without them fits to the noise level (MSE {plain.mse:.3g} vs "
            f"sigma^2 {sigma**2:.3g}): not supported")
    best = (False, False, plain)
    # a measured operating point (noise phase at constant u) shows the start stationary:
    # no initial state then, a drift only
    options = [(True, False), (True, True)] if y_op is None else [(False, True)]
    if want_x0 is not None:
        options = [(bool(want_x0), True)]
    if want_drift is False:
        options = [(True, False)]
    for x0, dr in options:
        f = refine(kind, ex.t, ex.u, ex.y, h, [], NUISANCE_EVAL, drift=dr, initial_state=x0,
                   warm=(plain.a, plain.L), offset=plain.fixed_offset)
        extra = (x0 * ORDER[kind] + dr) - (best[0] * ORDER[kind] + best[1])
        gain = N * np.log(max(best[2].mse, floor) / max(f.mse, floor))
        if extra > 0 and gain > 2.0 * extra * np.log(N) and _plausible_nuisance(
                f, ex.y, duration):
            best = (x0, dr, f)
    if not (best[0] or best[1]):
        return False, False, "initial state / drift not supported (BIC x2, plausibility)"
    return best[0], best[1], (f"supported by {kind}: MSE {plain.mse:.3g} -> {best[2].mse:.3g}")


def _refits(kinds: tuple[str, ...], plain: dict[str, FitResult], ex: Experiment,
            h: float, x0: bool, dr: bool, starts: dict[str, list]) -> dict[str, FitResult]:
    """Every model refitted with the nuisance regressors: the full search again (a start
    away from stationarity can move the optimum far), with the plain optimum and the
    nested start of the simpler refitted model among the starts."""
    out: dict[str, FitResult] = {}
    for kind in CHAIN:
        if kind not in kinds:
            continue
        extra = [(plain[kind].a, plain[kind].L), *_nested(kind, out, h)]
        out[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts[kind], drift=dr,
                           initial_state=x0, extra_starts=extra,
                           offset=plain[kind].fixed_offset)
    return out


def _fotd_mse(model: Model, ex: Experiment, fit: FitResult) -> float:
    """MSE of a given FOTD on the record, offset (and the fit's nuisance) re-estimated."""
    from .fit import Projection

    proj = Projection("fotd", ex.t, ex.u, ex.y, ex.h, fit.drift_used, fit.initial_state_used,
                      fit.fixed_offset)
    X = proj.design(np.asarray(model.den[1:]), model.delay).copy()
    r = proj.y - model.num[-1] * X[0]
    R = X[1:]
    if R.shape[0]:
        c, *_ = np.linalg.lstsq(R.T, r, rcond=None)
        r = r - c @ R
    return float(r @ r) / r.size


def overdamped_sotd(fit: FitResult, ex: Experiment, h: float) -> FitResult | None:
    """The critically damped SOTD K e^{-Ls}/(1 + Ts)^2 (a double real pole) fitted on the
    record with ``fit``'s nuisance regressors, for an SOTD ``fit`` with stable poles
    (complex or two distinct real ones); None otherwise.  Two nonlinear parameters
    (log T, L), the linear ones projected out; the refinement's bounded
    Levenberg-Marquardt (:func:`.fit.levenberg_marquardt`, at most ``DAMPING_EVAL``
    residual evaluations; until issue 10's speed work scipy's ``least_squares``, whose
    set-up cost more than the evaluations) from the better of T = 1/sqrt(a0) and
    T = a1/(2 a0), on the decimated copy the refinement searches on when the record is
    longer than ``fit.FIT_SAMPLES`` (the MSE is then the full record's at that optimum)."""
    from .fit import Projection, levenberg_marquardt
    from .models import build

    a1, a0 = (float(v) for v in fit.a)
    if not (a0 > 0 and a1 > 0):
        return None
    duration = max(float(ex.t[-1] - ex.t[0]), h)
    l_max = 0.5 * duration
    q = -(-ex.samples // FIT_SAMPLES)
    t, u, y = decimate(ex.t, ex.u, ex.y, q) if q > 1 else (ex.t, ex.u, ex.y)
    search = Projection("sotd", t, u, y, q * h, fit.drift_used, fit.initial_state_used,
                        fit.fixed_offset)
    sL = max(h, 1e-3 * duration)  # L in units of sL: both parameters of order one

    def batch(xs: np.ndarray) -> np.ndarray:
        """Residuals of several (log T, L / sL) at once (one batched discretisation)."""
        with np.errstate(over="ignore", divide="ignore"):  # a non-finite set: inf residual
            T = np.exp(xs[:, 0])
            a = np.column_stack((2.0 / T, 1.0 / T**2))
        return search.residuals(a, xs[:, 1] * sL)

    L0 = min(max(fit.L, 0.0), l_max) / sL
    starts = np.array([[np.log(T), L0] for T in (1.0 / np.sqrt(a0), a1 / (2.0 * a0))])
    r0 = batch(starts)
    x0 = starts[int(np.argmin(np.sum(r0 * r0, axis=1)))]
    x, _ = levenberg_marquardt(batch, x0, np.array([-np.inf, 0.0]),
                               np.array([np.inf, l_max / sL]), DAMPING_EVAL)
    T, L = float(np.exp(x[0])), float(x[1] * sL)
    a = np.array([2.0 / T, 1.0 / T**2])
    proj = Projection("sotd", ex.t, ex.u, ex.y, h, fit.drift_used, fit.initial_state_used,
                      fit.fixed_offset)
    theta, r = proj.solve(a, L)
    mse = float(r @ r) / proj.N
    dev = float(np.linalg.norm(ex.y - ex.y.mean()))
    model = build("sotd", a, theta[: proj.nforced], L)
    return FitResult(model, mse, float(100.0 * (1.0 - np.linalg.norm(r) / dev)) if dev else 0.0,
                     ex.y - r, proj.offset_of(theta), proj.drift_of(theta) / duration,
                     fit.evaluations + search.evaluations + 1, dict(fit.start), a=a, L=L,
                     theta=theta, drift_used=proj.drift, initial_state_used=proj.initial_state,
                     fixed_offset=proj.fixed_offset)


def _prefer_overdamped(fits: dict[str, FitResult], ex: Experiment, h: float,
                       n_eff: float) -> dict[str, Any] | None:
    """Replace the SOTD by the critically damped one when the free pole pair (complex, or
    two distinct real poles) does not lower the BIC by more than ``BIC_TIE`` (the double
    real pole has one parameter fewer: T instead of (a1, a0)) and the latter fits no worse
    than the FOTD; the note for the result (``models.sotd.damping``), or None when there
    is no SOTD or its poles are not stable.  Why: on a short record of a lag-dominated or
    high-order process the free pair trades a1 against a0 along a flat valley of the MSE,
    and where the data do not pay for the extra parameter the double pole extrapolates
    better (batch: Rel2Ch0 process 42, 0.047 -> 0.001; 48, 0.053 -> 0.043)."""
    if "sotd" not in fits:
        return None
    free = fits["sotd"]
    crit = overdamped_sotd(free, ex, h)
    if crit is None:
        return None
    a1, a0 = (float(v) for v in free.a)
    zeta = a1 / (2.0 * np.sqrt(a0))
    gain = float(n_eff * np.log(max(crit.mse, 1e-300) / max(free.mse, 1e-300))
                 - np.log(n_eff))  # BIC(critically damped) - BIC(free)
    kept = bool(gain > BIC_TIE or ("fotd" in fits
                                   and crit.mse > fits["fotd"].mse * (1 + NESTING_RTOL)))
    if not kept:
        fits["sotd"] = crit
    reason = (f"the free pole pair (zeta {zeta:.2f}) lowers the BIC by {gain:.1f} "
              f"(> {BIC_TIE:g}): kept" if kept else
              f"the free pole pair (zeta {zeta:.2f}) lowers the BIC by {gain:.1f} only "
              f"(<= {BIC_TIE:g}): the SOTD is the critically damped K e^(-Ls)/(1 + Ts)^2")
    return {"free_zeta": float(zeta), "critically_damped": not kept,
            "bic_gain_of_the_complex_pair": gain, "reason": reason}


def identify_full(exp: Experiment | dict, models=KINDS, true_model=None,
                  with_bode: bool = True, drift: bool | None = None,
                  initial_state: bool | None = None) -> Identification:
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
    sigma = _noise_sigma(exp)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    # a long record: the spline and the delay-grid least squares (starting values only)
    # on the decimated copy the refinement searches on (:func:`.fit.decimate`)
    q_init = -(-ex.samples // FIT_SAMPLES)
    if q_init > 1:
        _, u_init, y_init = decimate(ex.t, ex.u, ex.y, q_init)
    else:
        u_init, y_init = ex.u, ex.y
    h_init = q_init * h
    spl, lam = smooth_pair(y_init, u_init)
    table = SplineTable(spl, y_init.size)
    timing["spline"] = time.perf_counter() - t0
    y_op = operating_point(ex)
    plain: dict[str, FitResult] = {}
    starts0: dict[str, Any] = {}
    all_starts: dict[str, list] = {}
    for kind in CHAIN:
        if kind not in models:
            continue
        t0 = time.perf_counter()
        starts = initial_candidates(table, h_init, kind)
        timing[f"{kind}_initial"] = time.perf_counter() - t0
        if not starts:
            raise LogError(exp.source or "<memory>", f"no initial values for {kind}")
        starts0[kind] = starts[0]
        all_starts[kind] = starts
        t0 = time.perf_counter()
        plain[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts,
                             extra_starts=_nested(kind, plain, h),
                             offset=y_op if FIX_OFFSET else None)
        timing[f"{kind}_refine"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    x0, dr, nuisance_reason = _nuisance(plain, ex, h, sigma, (initial_state, drift), y_op)
    fits = _refits(models, plain, ex, h, x0, dr, all_starts) if (x0 or dr) else plain
    timing["nuisance"] = time.perf_counter() - t0
    for kind, fit in fits.items():
        if not np.any(fit.model.num):  # e.g. u moved only in the last samples
            raise LogError(exp.source or "<memory>",
                           f"{kind} fit has zero gain: y shows no response to u")
    nesting = {}
    for simple, rich in (("fotd", "sotd"), ("sotd", "soztd")):
        if simple in fits and rich in fits:
            nesting[f"{rich}<={simple}"] = bool(
                fits[rich].mse <= fits[simple].mse * (1 + NESTING_RTOL))
    richest = [k for k in CHAIN if k in fits][-1]
    floor = (1e-5 * float(np.ptp(ex.y))) ** 2  # below: noise-free, numerically equal
    lrf = long_run_factor(ex.y - fits[richest].yhat)
    n_eff = ex.y.size / lrf
    t0 = time.perf_counter()
    damping = _prefer_overdamped(fits, ex, h, n_eff) if OVERDAMPED else None
    timing["damping"] = time.perf_counter() - t0
    best, best_reason = choose_best(fits, floor=floor, n_eff=n_eff)
    timing["identification"] = time.perf_counter() - t_start
    t0 = time.perf_counter()
    out_models: dict[str, Any] = {}
    reported: dict[str, Model] = {}
    unc: dict[str, Any] = {}
    for kind in models:
        fit = fits[kind]
        u = covariance(fit, ex.t, ex.u, ex.y, h)
        bound, q_var, q_struct = bound_parts(kind, u, fit.model)
        unc[kind] = {"level": LEVEL, "param_std": u.param_std(), "nugap_bound": bound,
                     "method": METHOD, "inflation": u.inflation,
                     "variance_part": q_var, "structure_part": q_struct}
        reported[kind] = fit.model
    b_best = unc[best]["nugap_bound"]
    fotd_note = None
    if "fotd" in models and best != "fotd":
        fm = fits["fotd"].model
        duration = max(float(ex.t[-1] - ex.t[0]), h)
        t_max = 1e3 * duration
        a0 = max(fm.den[1], 1.0 / t_max)
        starts_f = [(fm.num[-1] / a0, 1.0 / a0, fm.delay)]
        g0 = fits[best].model.static_gain
        if np.isfinite(g0) and g0 != 0:
            starts_f.append((g0, 1.0 / a0, fm.delay))
        fo = fotd_equivalent(fits[best].model)
        if "Kp" in fo:
            starts_f.append((fo["Kp"], fo["T"], fo["L"]))
        red, dist = reduce_to_fotd(fits[best].model, starts_f, t_max)
        reported["fotd"] = red
        fotd_note = dist
        unc["fotd"]["nugap_bound"] = float(min(1.0, dist + b_best))
        for part in ("variance_part", "structure_part"):  # they were the MSE optimum's
            unc["fotd"].pop(part)
        unc["fotd"]["method"] = (f"chordal reduction of the {best} model: its distance to "
                                 f"it ({dist:.3g}) plus that model's bound (triangle "
                                 "inequality)")
    for kind in models:
        if kind in ("fotd", best):
            continue
        # a model the evidence did not choose: its own sampled bound assumes its structure;
        # the triangle inequality through the chosen model bounds its structural error
        via = chordal_nugap(reported[kind], reported[best])[0] + b_best
        unc[kind]["nugap_bound"] = float(min(1.0, max(unc[kind]["nugap_bound"], via)))
    for kind in models:
        fit, m = fits[kind], reported[kind]
        d = m.as_dict()
        if m is fit.model:
            d.update(mse=fit.mse, fit_percent=fit.fit_percent)
        else:
            mse_r = _fotd_mse(m, ex, fit)
            dev = float(np.mean((ex.y - ex.y.mean()) ** 2))
            d.update(mse=mse_r, fit_percent=float(100 * (1 - np.sqrt(mse_r / dev)))
                     if dev > 0 else 0.0)
            d["reduction"] = {"from": best, "chordal_distance": fotd_note,
                              "method": "min over (K, T, L) of max_w chordal distance "
                                        "to the chosen model"}
        d["fit_optimum"] = {**fit.model.as_dict(), "mse": fit.mse}
        st = starts0[kind]
        d["initial"] = {"a": [float(v) for v in st.a], "b": [float(v) for v in st.b],
                        "delay": st.delay, "ls_residual": st.residual}
        d["offset"] = fit.offset
        d["drift"] = fit.drift
        d["evaluations"] = fit.evaluations
        if kind == "sotd" and damping is not None:
            d["damping"] = damping
        d["uncertainty"] = unc[kind]
        if truth is not None:
            d["nugap"] = chordal_nugap(m, truth)[0]
            d["vinnicombe"] = vinnicombe_nugap(m, truth)
        d["tunings"] = tune(m, with_migo=kind != "fotd")
        if with_bode:
            d["bode"] = bode(m, points=120)
        out_models[kind] = d
    tuning = top_tuning(best, out_models[best]["tunings"])
    timing["evaluation"] = time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_start
    result: dict[str, Any] = {
        "models": out_models,
        "best": best,
        "best_reason": best_reason,
        "certainty": {"model": best, "nugap_bound": float(b_best),
                      "certain": bool(b_best <= CERTAIN_THRESHOLD),
                      "threshold": CERTAIN_THRESHOLD},
        "nesting": {"ok": all(nesting.values()), "checks": nesting, "rtol": NESTING_RTOL},
        "nuisance": {"initial_state": x0, "drift": dr, "reason": nuisance_reason,
                     "operating_point": y_op},
        "tuning": tuning,
        "experiment": {"samples": exp.samples, "h": h, "duration": exp.duration,
                       "noise_sigma": sigma, "resampled": resampled,
                       "source": exp.source, "spline_lambda": lam,
                       "repaired_samples": repaired,
                       "design": exp.meta.get("design"),
                       "effective_samples": float(n_eff),
                       "search_decimation": q_init},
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


__all__ = ["CHAIN", "N_PARAMS", "BIC_TIE", "NUISANCE_EVAL", "NESTING_RTOL",
           "CERTAIN_THRESHOLD", "MS_LIMIT", "MS_LIMIT_PID", "OVERDAMPED", "DAMPING_EVAL",
           "Identification",
           "as_model",
           "choose_best",
           "top_tuning", "MIN_NOISE_SAMPLES", "FIX_OFFSET", "operating_point",
           "overdamped_sotd", "identify_full", "identify", "write_result"]
