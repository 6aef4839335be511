"""The identification pipeline: experiment -> models, metrics, tunings -> result dict.

Steps (paper II-B, II-C): smoothing spline with GCV (:mod:`.spline`), delay-grid least
squares for starting values (:mod:`.initial`), bounded Levenberg-Marquardt refinement (the
paper: NLopt; :mod:`.fit` says why not) of the simulation error with
variable projection (:mod:`.fit`), metrics (:mod:`.metrics`), tunings (:mod:`.tuning`).

Issue 10 ("beat a naive fit and the paper"):

* Nested fits.  FOTD, SOTD, SOZTD in that order; each richer model is also started from
  the simpler one's optimum (:func:`.fit.nested_starts`), so it never ends worse; the
  result's ``nesting`` reports SOTD MSE <= FOTD MSE, SOZTD MSE <= SOTD MSE and TOZTD MSE
  <= SOZTD MSE (rtol 1e-3).
* A fourth structure beyond the paper's three (seventh session): the TOZTD
  (b1 s + b0)/(s^3 + a2 s^2 + a1 s + a0) e^{-Ls}, for the higher-order processes whose
  record an SOZTD leaves a least-squares misfit on (the batch's P3-P5, P8, P9).  It is
  fitted after the zero-free third order ("totd", internal), which is started from the
  SOTD's and SOZTD's optima with a third pole (:func:`.fit.third_order_starts`), and is
  started from that one's optimum and the SOZTD's; the least squares of the spline's
  derivatives gives it no candidates of its own.  Its zero must earn its parameter and
  an oscillation it claims must have been seen, as the SOTD's (:func:`_third_order_form`:
  ``models.toztd.form`` says which form and why).  The residual's colour (N_eff, the
  offset rule, the nuisance decision) is read on the SOZTD, the richest of the paper's
  structures (``PAPER_CHAIN``), so the choice among those three is what it was without
  it; the TOZTD is one more candidate of the BIC.
* Nuisance regressors only where the record supports them.  The plain fits have an offset
  only.  When the record starts with the sequencer's NOISE phase at constant u, that phase
  shows the start stationary: no initial state, and a drift only if the sequencer's
  3-sigma drift test found one.  Otherwise (a plain CSV, say) initial state and drift are
  tried on the richest model and kept only if BIC with twice the penalty prefers them,
  the richest plain fit is not already at the noise level, and the offset lies inside the
  data's range (widened by its span) and the drift over the record below the span; then
  every model is refitted with them (``nuisance`` in the result says what and why).
* The offset where the structure does not explain the record (``_offset_rule``).  When a
  noise phase at constant u measured the operating point and the richest model's residual
  is coloured, every model is refitted with the offset fixed there: a free offset then
  absorbs structure error and moves the static gain (``nuisance.offset_fixed`` /
  ``offset_reason``).  A white residual keeps the free offset.  "Coloured" is a long-run
  variance factor f above 1 by more than ``OFFSET_COLOUR_Z`` = 1 standard error of its
  Bartlett estimate, sqrt(16/3) N^(-1/4) (:func:`colour_limit`; 0.50 at N = 450, 0.22 at
  N = 12,600): a factor within its sampling error of 1 is no evidence that the structure
  fails.  Measured on the 3-seed batch (1,197 cases, 2026-12-15, against "any f > 1"):
  one chosen model better by more than 0.005 (process 21, Rel2Ch2, seed 2, f = 1.013 at
  N = 12,578: 0.429 -> 0.051), two worse (46 Rel3Ch0 s1, f = 1.006: 0.024 -> 0.042; 48
  Rel2Ch0 s1, f = 1.22 at N = 390: 0.042 -> 0.048); medians and p95 unchanged at 4
  digits.  The same at 0.25 (without 48) and 0.5; at 2 (the bound's white tolerance) four
  worse.  No threshold separates 21 from 46: both residuals are white by any test.
* Model choice: the lowest BIC N_eff ln(MSE) + p ln(N_eff) with N_eff = N / (the richest
  fit's residual long-run variance factor): a coloured residual carries fewer independent
  samples, so an extra parameter must buy more.  A richer model must lower the BIC by more
  than ``BIC_TIE``, one with no more parameters than the choice so far only lower it
  (:func:`_margin`; the critically damped SOTD counts 3, as the FOTD: :func:`n_params`);
  ``best_reason`` says so in a sentence.
* The SOTD's pole pair must earn its parameter (``_prefer_overdamped``): two distinct real
  poles when they lower the BIC by more than ``BIC_TIE`` against the critically damped
  K e^{-Ls}/(1 + Ts)^2 (one parameter fewer, and counted so in the choice: 3, the
  FOTD's number); a complex pair only if, in addition, the
  excited record spans at least ``OSCILLATION_CYCLES`` = 1 of its damped periods (an
  oscillation no record has shown is an overshoot beyond the record, i.e. a wrong static
  gain).  Otherwise the SOTD is the critically damped one (``models.sotd.damping`` says
  which and why; ``OVERDAMPED`` switches it off).  The SOZTD then must also beat the
  free-pole SOTD: what it adds to it is its zero alone.
* The reported FOTD, when the best model is not the FOTD, is the chordal reduction of the
  best model (:mod:`.reduce`), not the time-domain MSE optimum of the FOTD structure (a
  near-integrator on lag-dominated processes); the MSE optimum stays in ``fit_optimum``.
* Uncertainty (:mod:`.uncertainty`): per model ``param_std`` and a 95 % bound on the
  chordal nu-gap to the truth; ``certainty`` = the chosen model's bound against
  ``CERTAIN_THRESHOLD`` = 0.10 times the chordal scale (:func:`certainty`: 1 unless the
  plant's gain is small in its units).  Why 0.10: a controller with generalised stability
  margin b(P, C) keeps arcsin b(P_true, C) >= arcsin b(P, C) - arcsin nu(P, P_true) (Vinnicombe);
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

from .bode_view import bode_view
from .errors import LogError
from .experiment import Experiment, repair_isolated, uniform, validate
from .fileio import write_json
from .fit import FIT_SAMPLES, FitResult, decimate, nested_starts, refine, third_order_starts
from .initial import ORDER, SplineTable, initial_candidates
from .metrics import chordal_nugap, vinnicombe_nugap
from .models import KINDS, Model
from .reduce import reduce_to_fotd
from .spline import smooth_pair
from .tuning import fotd_equivalent, tune
from .uncertainty import (
    LEVEL,
    METHOD,
    bound_parts,
    chordal_scale,
    covariance,
    long_run_factor,
    parts_inputs,
    white_factor_se,
)

CHAIN = ("fotd", "sotd", "soztd", "toztd")  # each model contains the one before it
# the paper's structures: the residual's colour (N_eff, the offset rule, the nuisance
# decision) is read on the richest of them, so the TOZTD adds a candidate without moving
# the evidence the others are chosen on (module doc)
PAPER_CHAIN = ("fotd", "sotd", "soztd")
# the fitting order: the TOZTD is started from the zero-free third-order model ("totd",
# internal: the TOZTD's form without its zero, :func:`_third_order_form`), which is
# started from the second-order optima
FIT_CHAIN = ("fotd", "sotd", "soztd", "totd", "toztd")
N_PARAMS = {"fotd": 3, "sotd": 4, "soztd": 5, "toztd": 6}  # poles + numerator + delay
# (the TOZTD without its zero, ``_third_order_form``, counts 5: :func:`n_params`)
BIC_TIE = 2.0  # a richer model must lower the (effective-N) BIC by more than this
NUISANCE_EVAL = 60  # warm-started refit when initial state / drift are added
NESTING_RTOL = 1e-3
CERTAIN_THRESHOLD = 0.10
MS_LIMIT = 2.0  # PI: MIGO instead of AMIGO above this predicted M_s (see top_tuning)
MS_LIMIT_PID = 1.6  # PID: the same, tighter (AMIGO PID reaches M_s 1.6-1.9 on some)
OVERDAMPED = True  # a complex SOTD pole pair must earn its parameter (_prefer_overdamped)
DAMPING_EVAL = 40  # residual evaluations of the critically damped SOTD's refinement
REAL_POLE_EVAL = 80  # ... of the real-pole TOZTD's, per start (:func:`real_pole_toztd`)
ZERO_WARM_EVAL = 80  # the TOZTD refined from the zero-free optimum (_third_order_form)
ZERO_FREE_KIND = "totd"  # the TOZTD without its zero (_third_order_form), fitted as such
OSCILLATION_CYCLES = 1.0  # a complex pair needs this many of its damped periods in the record
LAG_SPAN = 1.0  # a TOZTD's slowest lag may be at most this share of the excited record
OFFSET_WHEN_COLOURED = True  # fix the offset at the measured operating point (_offset_rule)
OFFSET_COLOUR_Z = 1.0  # _offset_rule: coloured = f above 1 by this many std. errors of f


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
                n_eff: float | None = None,
                free_sotd_mse: float | None = None,
                refused: dict[str, str] | None = None) -> tuple[str, str]:
    """The model the evidence supports, and why (module doc): the lowest BIC
    N_eff ln(MSE) + p ln(N_eff) over the fitted models, a richer model only if it lowers
    the BIC by more than ``BIC_TIE`` (one with no more parameters than the choice so far
    by any amount: :func:`_margin`).  ``n_eff`` is the number of independent samples the
    residual supports (N over its long-run variance factor); MSEs below ``floor``
    (the rounding level of noise-free data) count as equal.

    ``free_sotd_mse``: the MSE of the free-pole SOTD when the reported SOTD is the
    critically damped one (:func:`_prefer_overdamped`), which then counts 3 parameters
    (:func:`n_params`).  The SOZTD has the free pole pair
    too, so what it adds is its zero alone: it is chosen only if it also lowers the BIC by
    more than ``BIC_TIE`` against that free SOTD (otherwise the SOZTD would win with the
    very pole pair the SOTD was refused, its zero unused).

    ``refused``: kinds that may not be chosen whatever their BIC, with the reason (the
    TOZTD whose complex pole pair the record cannot show, :func:`_unseen_oscillation`)."""
    kinds = [k for k in CHAIN if k in fits]
    n = float(n_eff) if n_eff else 1000.0

    def bic_of(mse: float, p: int) -> float:
        return float(n * np.log(max(mse, floor, 1e-300)) + p * np.log(n))

    crit = free_sotd_mse is not None  # the reported SOTD is the critically damped one
    bic = {k: bic_of(fits[k].mse, n_params(k, fits[k], crit)) for k in kinds}
    choice = kinds[0]
    zero_note = ""
    refused = refused or {}
    for k in kinds[1:]:
        if k in refused:
            zero_note += f"; the {k} is not eligible: {refused[k]}"
            continue
        if bic[k] < bic[choice] - _margin(n_params(k, fits[k], crit),
                                          n_params(choice, fits[choice], crit)):
            if k == "soztd" and free_sotd_mse is not None:
                b_free = bic_of(free_sotd_mse, N_PARAMS["sotd"])
                if bic[k] >= b_free - BIC_TIE:
                    zero_note = (f"; the soztd's zero lowers the BIC by only "
                                 f"{b_free - bic[k]:.1f} against the free-pole sotd")
                    continue
            choice = k
    others = [k for k in kinds if k != choice]
    detail = ", ".join(f"{k} {bic[k] - bic[choice]:+.1f}" for k in others)
    reason = (f"{choice}: lowest BIC on the effective sample size N_eff = {n:.0f}"
              + (f" (BIC relative to it: {detail}; a richer model must gain more than "
                 f"{BIC_TIE:g}{zero_note})" if others else ""))
    return choice, reason


def _margin(p_new: int, p_choice: int) -> float:
    """How much lower a model's BIC must be to replace the current choice: ``BIC_TIE`` for
    a richer model (more parameters), none for one with as many or fewer (the critically
    damped SOTD against the FOTD, 3 each; the zero-free TOZTD against the SOZTD, 5 each):
    the margin guards against an extra parameter fitting noise, and there is none.  On the
    3-seed batch (eighth session) this decides three cases, process 22 (e^-s / (1 + 0.01 s)^2)
    on each design, FOTD 0.20-0.22 -> SOTD 0.004-0.023, and no other."""
    return BIC_TIE if p_new > p_choice else 0.0


def n_params(kind: str, fit: Any, critically_damped: bool = False) -> int:
    """The parameters the BIC counts: ``N_PARAMS``, one fewer for a TOZTD fitted without
    its zero (``_third_order_form``) and for the critically damped SOTD K e^{-Ls}/(1 + Ts)^2
    (``critically_damped``: its K, T, L are as many as the FOTD's; :func:`_prefer_overdamped`
    already weighs it so against the free pole pair).  Until the eighth session the
    critically damped SOTD counted the free SOTD's 4 in the choice: one parameter more than
    in the rule that made it.  Counted 3 (3-seed batch, 1,197 cases): four choices change,
    all nearer the truth (process 22 seed 1 on every design, FOTD 0.22 -> SOTD 0.002-0.005;
    process 52 Rel2Ch0 seed 2, TOZTD 0.017 -> SOTD 0.007), none farther."""
    model = getattr(fit, "model", None)
    if kind == "toztd" and model is not None and len(model.num) == 1:
        return N_PARAMS[kind] - 1
    if kind == "sotd" and critically_damped:
        return N_PARAMS[kind] - 1
    return N_PARAMS[kind]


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
    """Nested starts of ``kind`` from the richest fitted model it contains.  The zero-free
    third order ("totd") from both second-order models (SOTD and SOZTD: their pole pairs
    differ where the SOZTD's zero trades against a pole); the TOZTD from the zero-free
    third order's optimum (which it contains) and the SOZTD's."""
    if kind in ("toztd", "totd"):
        zero_free = [(fits["totd"].a, fits["totd"].L)] if kind == "toztd" and "totd" in fits \
            else []
        second = ("soztd",) if zero_free else ("sotd", "soztd")
        return zero_free + [st for k in second if k in fits
                            for st in third_order_starts(
                                np.asarray(fits[k].model.den, dtype=float),
                                float(fits[k].model.delay), h)]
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


def _offset_rule(fits: dict[str, FitResult], y_op: float | None,
                 lrf: float, samples: int | None = None) -> tuple[bool, str]:
    """Whether every model is refitted with its offset fixed at the operating point the
    noise phase measured (``y_op``), and why.

    The noise phase holds u constant with the process at rest, so it measures the output's
    operating point independently of any model.  A free offset is one more regressor of the
    fit.  Where the richest model's residual is white (long-run variance factor ``lrf`` =
    1) the structure explains the record and the free offset is the more precise estimate
    of that same level (it uses every sample).  Where the residual is coloured (``lrf`` >
    1: the structure does not explain the record - a high-order or lag process fitted by an
    SOTD), the free offset absorbs structure error instead, and with it the static gain
    moves, the largest term of the nu-gap on a short record (issue 10: "freedoms that lower
    the MSE but not the model error").  Then the offset is the measured one.  ``samples``:
    the record's length, for the sampling error of ``lrf`` (:func:`colour_limit`); None
    counts any factor above 1 as coloured."""
    if y_op is None:
        return False, "no noise phase at constant u before the relay: the offset is estimated"
    if any(f.fixed_offset is not None for f in fits.values()):
        return False, "the offset is already fixed at the operating point"
    limit = colour_limit(samples) if samples else 1.0
    if lrf <= limit:
        return False, (f"the residual is white (long-run variance factor {lrf:.2f} <= "
                       f"{limit:.2f}): the offset is estimated with the model")
    return True, (f"the residual is coloured (long-run variance factor {lrf:.2f}): the "
                  "structure does not explain the record, so the offset is fixed at the "
                  f"operating point the noise phase measured ({y_op:.6g}) instead of "
                  "absorbing structure error")


def colour_limit(samples: int) -> float:
    """The long-run variance factor above which a residual of ``samples`` samples counts as
    coloured: 1 + ``OFFSET_COLOUR_Z`` standard errors of a white residual's factor
    (:func:`.uncertainty.white_factor_se`; the bound's white tolerance uses ``Z_WHITE`` of
    them)."""
    return 1.0 + OFFSET_COLOUR_Z * white_factor_se(samples)


def _fixed_offset_refits(fits: dict[str, FitResult], ex: Experiment, h: float,
                         y_op: float, starts: dict[str, list]) -> dict[str, FitResult]:
    """Every model refitted with the offset fixed at ``y_op`` (same nuisance regressors):
    the full search, with the free-offset optimum and the nested start of the simpler
    refitted model among the starts (so the nesting holds again)."""
    out: dict[str, FitResult] = {}
    for kind in FIT_CHAIN:
        if kind not in fits:
            continue
        f = fits[kind]
        extra = [(f.a, f.L), *_nested(kind, out, h)]
        out[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts[kind], drift=f.drift_used,
                           initial_state=f.initial_state_used, extra_starts=extra,
                           offset=y_op)
    return out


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
    kind = _richest(fits)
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


def _richest(fits: dict[str, FitResult]) -> str:
    """The richest fitted model of the paper's chain (``PAPER_CHAIN``), else the TOZTD."""
    return ([k for k in PAPER_CHAIN if k in fits] or [k for k in CHAIN if k in fits])[-1]


def _refits(kinds: tuple[str, ...], plain: dict[str, FitResult], ex: Experiment,
            h: float, x0: bool, dr: bool, starts: dict[str, list]) -> dict[str, FitResult]:
    """Every model refitted with the nuisance regressors: the full search again (a start
    away from stationarity can move the optimum far), with the plain optimum and the
    nested start of the simpler refitted model among the starts."""
    out: dict[str, FitResult] = {}
    for kind in FIT_CHAIN:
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
    # T (or T**2) beyond float range is a double integrator (a0 = 0), which
    # _prefer_overdamped's guard refuses; numpy floats, because a Python float's T**2
    # raises OverflowError there (a noise-free record of a lag-dominated process, P1 T=200)
    with np.errstate(over="ignore", under="ignore"):
        T = np.float64(np.exp(x[0]))
        a = np.array([2.0 / T, 1.0 / T**2])
    L = float(x[1] * sL)
    proj = search if q == 1 else Projection("sotd", ex.t, ex.u, ex.y, h, fit.drift_used,
                                            fit.initial_state_used, fit.fixed_offset)
    theta, r = proj.solve(a, L)
    mse = float(r @ r) / proj.N
    dev = float(np.linalg.norm(ex.y - ex.y.mean()))
    model = build("sotd", a, theta[: proj.nforced], L)
    return FitResult(model, mse, float(100.0 * (1.0 - np.linalg.norm(r) / dev)) if dev else 0.0,
                     ex.y - r, proj.offset_of(theta), proj.drift_of(theta) / duration,
                     fit.evaluations + search.evaluations + 1, dict(fit.start), a=a, L=L,
                     theta=theta, drift_used=proj.drift, initial_state_used=proj.initial_state,
                     fixed_offset=proj.fixed_offset)


def excited_duration(ex: Experiment) -> float:
    """The time from the first change of u to the end of the record: how long the process
    was excited (the noise phase before it shows the process at rest only)."""
    moved = np.flatnonzero(np.diff(ex.u) != 0)
    t0 = float(ex.t[moved[0]]) if moved.size else float(ex.t[0])
    return max(float(ex.t[-1]) - t0, ex.h)


def real_pole_toztd(fit: FitResult, ex: Experiment, h: float, sotd: FitResult | None,
                    zero: bool = False,
                    warm: FitResult | None = None) -> FitResult | None:
    """The TOZTD as a chain of three real lags, b0 e^{-Ls}/((s + p1)(s + p2)(s + p3)),
    fitted on the record with ``fit``'s nuisance regressors: the alternative when the free
    TOZTD's complex pair is an oscillation the record cannot show (:func:`_unseen_oscillation`;
    the SOTD's double pole plays this part in :func:`_prefer_overdamped`).  Search
    parameters (log p1, log p2, log p3, L), the linear ones projected out; the refinement's
    Levenberg-Marquardt (``REAL_POLE_EVAL`` evaluations per start) from the free fit with its
    pair as a double pole at w_n, and from ``sotd`` (the reported SOTD, critically damped
    or not) with a fast third pole, so it fits no worse than that SOTD, and with a third
    pole split off its delay.  On the decimated copy for a long record (as
    :func:`overdamped_sotd`).  ``zero``: with the zero free, (b1 s + b0) instead of b0,
    also started from ``warm`` (the zero-free fit: so it fits no worse than that).  None
    where no start is finite."""
    from .fit import Projection, levenberg_marquardt
    from .models import build

    duration = max(float(ex.t[-1] - ex.t[0]), h)
    l_max = 0.5 * duration
    q = -(-ex.samples // FIT_SAMPLES)
    t, u, y = decimate(ex.t, ex.u, ex.y, q) if q > 1 else (ex.t, ex.u, ex.y)
    kind = "toztd" if zero else ZERO_FREE_KIND
    search = Projection(kind, t, u, y, q * h, fit.drift_used,
                        fit.initial_state_used, fit.fixed_offset)
    sL = max(h, 1e-3 * duration)

    def coeffs(x: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore", under="ignore"):
            p = np.exp(x[:, :3])
        return np.column_stack((p.sum(axis=1), p[:, 0] * p[:, 1] + p[:, 0] * p[:, 2]
                                + p[:, 1] * p[:, 2], p.prod(axis=1)))

    def batch(xs: np.ndarray) -> np.ndarray:
        return search.residuals(coeffs(xs), xs[:, 3] * sL)

    starts = []
    poles = np.roots(np.asarray(fit.model.den, dtype=float))
    if np.all(poles.real < 0):
        mags = np.sort(np.abs(poles))
        real = [float(-p.real) for p in poles if abs(p.imag) <= 1e-9 * abs(p)]
        pair = float(np.abs(poles[np.abs(poles.imag) > 1e-9 * np.abs(poles)]).min()) \
            if len(real) < 3 else None
        rates = real + [pair, pair] if pair is not None else list(mags)
        starts.append([*np.log(rates[:3]), fit.L / sL])
    if sotd is not None and np.all(np.asarray(sotd.a) > 0):
        r2 = np.roots([1.0, *map(float, sotd.a)])
        if np.all(np.abs(r2.imag) <= 1e-6 * np.abs(r2)) and np.all(r2.real < 0):
            pr = sorted(-r2.real)
            L2 = float(sotd.L)
            fast = 1.0 / (1e-6 * h)
            starts.append([*np.log([*pr, fast]), max(L2 - 1e-6 * h, 0.0) / sL])
            if L2 > h:
                starts.append([*np.log([*pr, 1.0 / (0.5 * L2)]), 0.5 * L2 / sL])
    if warm is not None and np.all(np.asarray(warm.a) > 0):
        r3 = np.roots([1.0, *map(float, warm.a)])
        starts.append([*np.log(np.maximum(-r3.real, 1e-300)), warm.L / sL])
    if not starts:
        return None
    X0 = np.array(starts)
    X0[:, 3] = np.clip(X0[:, 3], 0.0, l_max / sL)
    # a pole slower than 1e-3 / duration is an integrator to the record (no underflow)
    p_min = np.log(1e-3 / duration)
    X0[:, :3] = np.maximum(X0[:, :3], p_min)
    r0 = batch(X0)
    cost0 = np.sum(r0 * r0, axis=1)
    lb = np.array([p_min, p_min, p_min, 0.0])
    ub = np.array([np.inf, np.inf, np.inf, l_max / sL])
    best = None
    for i in np.argsort(cost0)[:2]:
        if not np.isfinite(cost0[i]):
            continue
        x, c = levenberg_marquardt(batch, X0[i], lb, ub, REAL_POLE_EVAL)
        if best is None or c < best[1]:
            best = (x, c)
    if best is None:
        return None
    x = best[0]
    a = coeffs(x[None, :])[0]
    L = float(x[3] * sL)
    if not np.all(np.isfinite(a)):
        return None
    proj = search if q == 1 else Projection(kind, ex.t, ex.u, ex.y, h,
                                            fit.drift_used, fit.initial_state_used,
                                            fit.fixed_offset)
    theta, r = proj.solve(a, L)
    mse = float(r @ r) / proj.N
    dev = float(np.linalg.norm(ex.y - ex.y.mean()))
    model = build(kind, a, theta[: proj.nforced], L)
    return FitResult(model, mse, float(100.0 * (1.0 - np.linalg.norm(r) / dev)) if dev else 0.0,
                     ex.y - r, proj.offset_of(theta), proj.drift_of(theta) / duration,
                     fit.evaluations + search.evaluations + 1, dict(fit.start), a=a, L=L,
                     theta=theta, drift_used=proj.drift, initial_state_used=proj.initial_state,
                     fixed_offset=proj.fixed_offset)


def _zero_gain(no_zero: FitResult | None, with_zero: FitResult | None,
               n_eff: float) -> float:
    """BIC(without the zero) - BIC(with it) on ``n_eff`` samples (one parameter); NaN
    where either fit is missing or not finite."""
    if no_zero is None or with_zero is None or not (np.isfinite(no_zero.mse)
                                                    and np.isfinite(with_zero.mse)):
        return float("nan")
    return float(n_eff * np.log(max(no_zero.mse, 1e-300) / max(with_zero.mse, 1e-300))
                 - np.log(n_eff))


def zero_free_toztd(fit: FitResult, ex: Experiment, h: float,
                    fits: dict[str, FitResult]) -> FitResult:
    """The third-order model without its zero, b0 e^{-Ls}/(s^3 + a2 s^2 + a1 s + a0), with
    ``fit``'s nuisance regressors, from the TOZTD's optimum and the nested starts of the
    zero-free SOTD (so it fits no worse than that SOTD)."""
    extra = [(fit.a, fit.L)]
    if "sotd" in fits:
        extra += third_order_starts(np.asarray(fits["sotd"].model.den, dtype=float),
                                    float(fits["sotd"].model.delay), h)
    return refine(ZERO_FREE_KIND, ex.t, ex.u, ex.y, h, [], drift=fit.drift_used,
                  initial_state=fit.initial_state_used, extra_starts=extra,
                  offset=fit.fixed_offset)


def _third_order_form(fits: dict[str, FitResult], ex: Experiment, h: float,
                      n_eff: float, floor: float = 0.0,
                      free_sotd: float | None = None,
                      zero_free: FitResult | None = None) -> dict[str, Any] | None:
    """Decide the reported TOZTD's form; the note for the result (``models.toztd.form``),
    or None when there is no TOZTD.

    1. Its zero must earn its parameter: the zero-free fit (``zero_free``, fitted before
       the TOZTD and its start; else :func:`zero_free_toztd`) replaces it unless the zero
       lowers the BIC (on ``n_eff``) by more than ``BIC_TIE``.  Why: with no zero to speak
       of, the zero and the delay trade along one direction (1 + Tz s ~ e^{Tz s}), so the
       linearised covariance - and the nu-gap bound drawn from it - is singular along it
       (batch: the bound's variance part near 1 on 144 of 355 chosen TOZTDs, BENCHMARKS.md
       "Seventh session").
    2. A complex pole pair of which the record spans fewer than ``OSCILLATION_CYCLES``
       damped periods (:func:`_unseen_oscillation`) is replaced by three real lags
       (:func:`real_pole_toztd`; a zero again only where it earns its parameter).  Why:
       such a pair fitted to a lag chain (P3-P5, P8, P9 on Rel2Ch0) is an overshoot beyond
       the record with a static gain 5-15 % low, as the SOTD's (:func:`_prefer_overdamped`).
       The real-lag fits are skipped where even the free fit, at 5 parameters, cannot win
       the BIC (the TOZTD is then not chosen and is reported as fitted).  An unstable
       pair (a2 a1 < a0; seen or not) is always replaced: the bounds a >= 0 keep the FOTD
       and SOTD stable or integrating, not a third order, and the product reports no
       unstable model of a process (the double-tank demo: a free TOZTD with zeta = -0.115
       beside the SOTD it was chosen against).
    3. Its slowest lag must lie within the excited record (``LAG_SPAN`` times its
       duration), else it is not eligible: a lag the record has not seen settle makes the
       static gain an extrapolation.  Found in a real-time faceplate run with missed
       samples (N_eff = 33): a TOZTD with T1 = 758 s on a 133 s record, a negative static
       gain and the lowest BIC, where the SOTD had a nu-gap of 0.001.  On the 3-seed batch
       no chosen TOZTD has a lag beyond 0.73 of its record (231 fitted ones do; none of
       them is chosen): the rule changes no batch case.  Nor may its static gain have the
       other sign than the SOTD's (no batch TOZTD has).
    """
    fit = fits.get("toztd")
    if fit is None:
        return None
    notes = []
    free = fit
    if fit.model.kind == "toztd":
        plain = zero_free if zero_free is not None else zero_free_toztd(fit, ex, h, fits)
        if plain.mse < fit.mse:  # the zero-free optimum is a better start for the TOZTD
            # (it contains it): refined from there, b1 free, it fits at least as well
            warm = refine("toztd", ex.t, ex.u, ex.y, h, [], ZERO_WARM_EVAL,
                          drift=fit.drift_used, initial_state=fit.initial_state_used,
                          warm=(plain.a, plain.L), offset=fit.fixed_offset)
            if warm.mse < fit.mse:
                fit = free = fits["toztd"] = warm
        gain = _zero_gain(plain, fit, n_eff)
        keep = bool(gain > BIC_TIE) or not np.isfinite(plain.mse)
        if not keep:
            fit = fits["toztd"] = plain
        notes.append(f"its zero lowers the BIC by {gain:.1f} (kept)" if keep else
                     f"its zero lowers the BIC by {gain:.1f} only (<= {BIC_TIE:g}): no zero"
                     if gain > 0 else "its zero does not lower the BIC: no zero")
    else:
        gain, keep = float("nan"), False
    out: dict[str, Any] = {"zero": keep, "bic_gain_of_the_zero": gain, "real_poles": False,
                           "examined": True}
    stable = _stable_poles(fit.model)
    why = (_unseen_oscillation(fit, ex) if stable else
           "its pole pair is unstable (a2 a1 < a0: the bounds a >= 0 that keep the lower "
           "orders stable do not keep a third order so)")
    others = {k: f for k, f in fits.items() if k != "toztd"}
    if why is not None and others and stable:
        # the real-pole forms fit no better than the free fit and have at least 5
        # parameters: when even that cannot win the choice, they are not fitted (issue 10:
        # speed); the TOZTD, not chosen, is reported as fitted
        rival, _ = choose_best(others, floor=floor, n_eff=n_eff, free_sotd_mse=free_sotd)
        n = float(n_eff)
        lower = (n * np.log(max(free.mse, floor, 1e-300))
                 + (N_PARAMS["toztd"] - 1) * np.log(n))
        b_rival = (n * np.log(max(others[rival].mse, floor, 1e-300))
                   + n_params(rival, others[rival], free_sotd is not None) * np.log(n))
        if not lower < b_rival - _margin(N_PARAMS["toztd"] - 1,
                                         n_params(rival, others[rival], free_sotd is not None)):
            out["examined"] = False
            notes.append(f"{why}, but no form of it can lower the BIC below the {rival}'s "
                         "(it is not chosen): left as fitted")
            why = None
    if why is not None:
        alt = real_pole_toztd(fit, ex, h, fits.get("sotd"))
        if alt is None or not np.isfinite(alt.mse):
            out["refused"] = why
            notes.append(f"{why}; no real-pole fit found, so the toztd is not eligible")
        else:
            with_zero = real_pole_toztd(fit, ex, h, fits.get("sotd"), zero=True, warm=alt)
            gain = _zero_gain(alt, with_zero, n_eff)
            keep = bool(gain > BIC_TIE) and with_zero is not None
            fits["toztd"] = with_zero if keep and with_zero is not None else alt
            out.update(real_poles=True, free_mse=float(free.mse), zero=keep,
                       bic_gain_of_the_zero=gain)
            notes.append(f"the free fit's {why.removeprefix('its ')}: three real lags, "
                         + (f"the zero lowering the BIC by {gain:.1f}" if keep
                            else "no zero" + (f" (it would lower the BIC by {gain:.1f} only)"
                                              if np.isfinite(gain) else "")))
    slow = _slowest_lag(fits["toztd"])
    span = excited_duration(ex)
    g3 = fits["toztd"].model.static_gain
    g2 = fits["sotd"].model.static_gain if "sotd" in fits else float("nan")
    if slow > LAG_SPAN * span and "refused" not in out:
        out["refused"] = (f"its slowest lag (T = {slow:.4g} s) is longer than the excited "
                          f"record ({span:.4g} s): its static gain is an extrapolation")
    elif np.isfinite(g3) and np.isfinite(g2) and g3 * g2 < 0 and "refused" not in out:
        out["refused"] = (f"its static gain ({g3:.4g}) has the other sign than the sotd's "
                          f"({g2:.4g})")
    if "refused" in out and not any(out["refused"] in n for n in notes):
        notes.append(f"not eligible: {out['refused']}")
    out["reason"] = "; ".join(notes) if notes else "the free fit kept"
    return out


def _slowest_lag(fit: FitResult) -> float:
    """The longest time constant 1/|p| of the model's poles (inf for a pole at 0)."""
    poles = np.abs(np.roots(np.asarray(fit.model.den, dtype=float)))
    return float(1.0 / poles.min()) if poles.size and poles.min() > 0 else float("inf")


def _stable_poles(model: Model) -> bool:
    """Every pole in the closed left half-plane (a pole at 0, an integrator, counts as
    stable here: the bounds a >= 0 reach it)."""
    den = np.asarray(model.den, dtype=float)
    if den.size < 2:
        return True
    poles = np.roots(den)
    return bool(np.all(poles.real <= 1e-12 * max(float(np.abs(poles).max()), 1e-300)))


def _unseen_oscillation(fit: FitResult | None, ex: Experiment) -> str | None:
    """Why a TOZTD may not be chosen, or None: a complex pole pair of which the excited
    record spans fewer than ``OSCILLATION_CYCLES`` damped periods (the SOTD's rule in
    :func:`_prefer_overdamped`: an oscillation no record has shown buys its lower MSE by an
    overshoot beyond the record, i.e. a wrong static gain; measured on the 3-seed batch,
    BENCHMARKS.md "Seventh session")."""
    if fit is None:
        return None
    poles = np.roots(np.asarray(fit.model.den, dtype=float))
    wd = np.abs(poles.imag)
    wd = wd[wd > 1e-9 * np.maximum(np.abs(poles).max(), 1e-300)]
    if wd.size == 0:
        return None
    cycles = excited_duration(ex) * float(wd.min()) / (2.0 * np.pi)
    if cycles >= OSCILLATION_CYCLES:
        return None
    return (f"its complex pole pair spans only {cycles:.3g} of its damped periods in the "
            f"record (< {OSCILLATION_CYCLES:g})")


def oscillation_cycles(a: np.ndarray, duration: float) -> float:
    """How many damped periods 2 pi / w_d of the pole pair s^2 + a1 s + a0 fit into
    ``duration`` (0 for real poles)."""
    a1, a0 = (float(v) for v in a)
    disc = 4.0 * a0 - a1 * a1
    if disc <= 0:
        return 0.0
    return duration * 0.5 * float(np.sqrt(disc)) / (2.0 * np.pi)


def _prefer_overdamped(fits: dict[str, FitResult], ex: Experiment, h: float,
                       n_eff: float) -> dict[str, Any] | None:
    """Replace the SOTD by the critically damped K e^{-Ls}/(1 + Ts)^2 unless the data
    support the free pole pair; the note for the result (``models.sotd.damping``), or None
    when there is no SOTD or its poles are not stable.  The critically damped SOTD must fit
    no worse than the FOTD (nesting); then:

    * two distinct real poles are kept when they lower the BIC by more than ``BIC_TIE``
      against the double pole (one parameter fewer: T instead of (a1, a0)).  Why: on a
      short record of a lag-dominated process the free pair trades a1 against a0 along a
      flat valley of the MSE, and where the data do not pay for the extra parameter the
      double pole extrapolates better (batch: Rel2Ch0 process 42, 0.047 -> 0.001);
    * a complex pair (an oscillation) is kept only when, in addition, the excited part of
      the record spans at least ``OSCILLATION_CYCLES`` = 1 of its damped periods
      2 pi / w_d.  Why: process plants are chains of lags; an oscillatory pair is a claim
      that the output swings back, which a record shorter than one swing cannot show.
      There a complex pair fitted to a high-order lag (P3-P5, P8, P9: relay records of
      one or two switches) buys its lower MSE by an overshoot beyond the record, i.e. by a
      static gain 5-20 % low (batch seed 0, Rel2Ch0, 133 processes: a complex free pair on
      39, the double pole nearer the truth by more than 0.005 on 28 of them - free
      0.01-0.12, double pole 0.001-0.09, as the naive peer's real-pole SOTD - and farther
      on 5), while a pair seen over at least one period (P4 n >= 6, P9 on the longer
      Rel2Ch2 / Rel3Ch0 records) is kept and stays better than the double pole there
      (0.04-0.06 vs 0.08-0.10).  Sensitivity on that batch: 0.75 loses 7-18 cases to the
      peer per design, 1.5-2 raise the p95 (more double poles where the pair was right);
      1 is the natural "one full swing"."""
    if "sotd" not in fits:
        return None
    free = fits["sotd"]
    crit = overdamped_sotd(free, ex, h)
    if crit is None:
        return None
    if not (np.all(np.isfinite(crit.a)) and crit.a[1] > 0 and np.isfinite(crit.mse)):
        # the double pole ran off to T -> infinity (a double integrator): no critically
        # damped alternative to offer
        crit = None
    a1, a0 = (float(v) for v in free.a)
    zeta = a1 / (2.0 * np.sqrt(a0))
    gain = (float(n_eff * np.log(max(crit.mse, 1e-300) / max(free.mse, 1e-300))
                  - np.log(n_eff)) if crit is not None
            else float("nan"))  # BIC(critically damped) - BIC(free)
    cycles = oscillation_cycles(free.a, excited_duration(ex))
    complex_pair = zeta < 1.0
    seen = (not complex_pair) or cycles >= OSCILLATION_CYCLES
    nesting_guard = crit is None or ("fotd" in fits
                                     and crit.mse > fits["fotd"].mse * (1 + NESTING_RTOL))
    kept = bool((gain > BIC_TIE and seen) or nesting_guard)
    if not kept and crit is not None:
        fits["sotd"] = crit
    pair = f"the free pole pair (zeta {zeta:.2f})"
    if crit is None:
        reason = f"{pair} kept: the critically damped fit ran off to T -> infinity"
    elif nesting_guard:
        reason = (f"{pair} kept: the critically damped SOTD would fit worse than the FOTD")
    elif kept:
        reason = (f"{pair} lowers the BIC by {gain:.1f} (> {BIC_TIE:g})"
                  + (f" and the record spans {cycles:.1f} of its damped periods"
                     if complex_pair else "") + ": kept")
    elif gain <= BIC_TIE:
        reason = (f"{pair} lowers the BIC by {gain:.1f} only (<= {BIC_TIE:g}): the SOTD is "
                  "the critically damped K e^(-Ls)/(1 + Ts)^2")
    else:
        reason = (f"{pair} is an oscillation the record cannot show: it spans "
                  f"{cycles:.2f} of its damped periods (< {OSCILLATION_CYCLES:g}; BIC gain "
                  f"{gain:.1f}): the SOTD is the critically damped K e^(-Ls)/(1 + Ts)^2")
    return {"free_zeta": float(zeta), "critically_damped": not kept,
            "bic_gain_of_the_complex_pair": gain, "oscillation_cycles": float(cycles),
            "free_mse": float(free.mse), "reason": reason}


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
    fit_kinds = models + (("totd",) if "toztd" in models else ())
    for kind in FIT_CHAIN:
        if kind not in fit_kinds:
            continue
        t0 = time.perf_counter()
        starts = initial_candidates(table, h_init, kind)
        timing[f"{kind}_initial"] = time.perf_counter() - t0
        if not starts and ORDER[kind] <= 2:  # the TOZTD starts from the nested ones only
            raise LogError(exp.source or "<memory>", f"no initial values for {kind}")
        if starts:
            starts0[kind] = starts[0]
        all_starts[kind] = starts
        t0 = time.perf_counter()
        extra = _nested(kind, plain, h)
        if not starts and not extra:  # a third order asked for without a second order:
            # an SOTD (not reported) for its starts
            helper = refine("sotd", ex.t, ex.u, ex.y, h,
                            initial_candidates(table, h_init, "sotd"),
                            extra_starts=_nested("sotd", plain, h))
            extra = _nested(kind, {"sotd": helper}, h)
        plain[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts, extra_starts=extra,
                             offset=y_op if FIX_OFFSET else None)
        timing[f"{kind}_refine"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    x0, dr, nuisance_reason = _nuisance(plain, ex, h, sigma, (initial_state, drift), y_op)
    fits = _refits(fit_kinds, plain, ex, h, x0, dr, all_starts) if (x0 or dr) else plain
    timing["nuisance"] = time.perf_counter() - t0
    for kind, fit in fits.items():
        if not np.any(fit.model.num):  # e.g. u moved only in the last samples
            raise LogError(exp.source or "<memory>",
                           f"{kind} fit has zero gain: y shows no response to u")
    richest = _richest(fits)
    floor = (1e-5 * float(np.ptp(ex.y))) ** 2  # below: noise-free, numerically equal
    lrf = long_run_factor(ex.y - fits[richest].yhat)
    t0 = time.perf_counter()
    fix_offset, offset_reason = (_offset_rule(fits, y_op, lrf, ex.y.size)
                                 if OFFSET_WHEN_COLOURED
                                 else (False, "offset estimated (rule switched off)"))
    if fix_offset and y_op is not None:
        fits = _fixed_offset_refits(fits, ex, h, y_op, all_starts)
        lrf = long_run_factor(ex.y - fits[richest].yhat)
    timing["offset"] = time.perf_counter() - t0
    zero_free = fits.pop("totd", None)  # internal: the TOZTD's zero-free form
    nesting = {}
    for simple, rich in zip(CHAIN[:-1], CHAIN[1:], strict=True):
        if simple in fits and rich in fits:
            nesting[f"{rich}<={simple}"] = bool(
                fits[rich].mse <= fits[simple].mse * (1 + NESTING_RTOL))
    n_eff = ex.y.size / lrf
    t0 = time.perf_counter()
    damping = _prefer_overdamped(fits, ex, h, n_eff) if OVERDAMPED else None
    timing["damping"] = time.perf_counter() - t0
    free_sotd = (damping["free_mse"] if damping is not None and damping["critically_damped"]
                 else None)
    poles_note = _third_order_form(fits, ex, h, n_eff, floor, free_sotd, zero_free)
    refused = ({"toztd": poles_note["refused"]} if poles_note and "refused" in poles_note
               else None)
    best, best_reason = choose_best(fits, floor=floor, n_eff=n_eff, free_sotd_mse=free_sotd,
                                    refused=refused)
    timing["identification"] = time.perf_counter() - t_start
    t0 = time.perf_counter()
    out_models: dict[str, Any] = {}
    reported: dict[str, Model] = {}
    unc: dict[str, Any] = {}
    for kind in models:
        fit = fits[kind]
        u = covariance(fit, ex.t, ex.u, ex.y, h)
        bound, q_var, q_struct = bound_parts(fit.model.kind, u, fit.model)
        unc[kind] = {"level": LEVEL, "param_std": u.param_std(), "nugap_bound": bound,
                     "method": METHOD, "inflation": u.inflation,
                     "variance_part": q_var, "structure_part": q_struct,
                     **parts_inputs(u, fit.model)}
        reported[kind] = fit.model
    # the models the evidence did not choose, at their chordal distance to the chosen one
    to_best = {kind: float(chordal_nugap(reported[kind], reported[best])[0])
               for kind in models if kind not in ("fotd", best)}
    b_best = unc[best]["nugap_bound"]  # its own: the other models' bounds go through it
    cert = certainty(best, b_best, reported[best], _rival(best, to_best), unc[best])
    if "rival" in cert and not cert["rival_distance"] <= cert["threshold"]:
        # the rival fits as well and lies beyond the threshold: the truth may be where it
        # is, so the chosen model's bound is at least its distance (certain <=> bound <=
        # threshold still holds for whoever reads only the bound)
        raised = float(min(1.0, max(unc[best]["nugap_bound"], cert["rival_distance"])))
        unc[best].update(nugap_bound=raised, rival_part=cert["rival_distance"])
        cert["nugap_bound"] = raised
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
        for part in ("variance_part", "structure_part", "white_tolerance",
                     "chordal_scale"):  # they were the MSE optimum's
            unc["fotd"].pop(part)
        unc["fotd"]["method"] = (f"chordal reduction of the {best} model: its distance to "
                                 f"it ({dist:.3g}) plus that model's bound (triangle "
                                 "inequality)")
    for kind, dist in to_best.items():
        # a model the evidence did not choose: its own sampled bound assumes its structure;
        # the triangle inequality through the chosen model bounds its structural error
        unc[kind]["nugap_bound"] = float(min(1.0, max(unc[kind]["nugap_bound"], dist + b_best)))
    views = _bode_views(best, reported, truth, h, ex) if with_bode else {}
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
        st = starts0.get(kind)
        d["initial"] = ({"a": [float(v) for v in st.a], "b": [float(v) for v in st.b],
                         "delay": st.delay, "ls_residual": st.residual} if st is not None
                        else {"a": list(fit.start.get("a", [])), "b": [],
                              "delay": fit.start.get("delay"), "ls_residual": None,
                              "from": "nested starts of the second-order models"})
        d["offset"] = fit.offset
        d["drift"] = fit.drift
        d["evaluations"] = fit.evaluations
        if kind == "sotd" and damping is not None:
            d["damping"] = damping
        if kind == "toztd" and poles_note is not None:
            d["form"] = poles_note
        d["uncertainty"] = unc[kind]
        if truth is not None:
            d["nugap"] = chordal_nugap(m, truth)[0]
            d["vinnicombe"] = vinnicombe_nugap(m, truth)
        d["tunings"] = tune(m, with_migo=kind != "fotd")
        if with_bode:
            d["bode"] = views[kind]
        out_models[kind] = d
    tuning = top_tuning(best, out_models[best]["tunings"])
    timing["evaluation"] = time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_start
    result: dict[str, Any] = {
        "models": out_models,
        "best": best,
        "best_reason": best_reason,
        "certainty": cert,
        "nesting": {"ok": all(nesting.values()), "checks": nesting, "rtol": NESTING_RTOL},
        "nuisance": {"initial_state": x0, "drift": dr, "reason": nuisance_reason,
                     "operating_point": y_op,
                     "offset_fixed": bool(any(f.fixed_offset is not None
                                              for f in fits.values())),
                     "offset_reason": offset_reason},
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
            result["true_model"]["bode"] = views["true"]
    return Identification(result, ex, fits, truth)


def _bode_views(best: str, reported: dict[str, Model], truth: Model | None, h: float,
                ex: Experiment) -> dict[str, dict[str, Any]]:
    """Each model's Bode data as every plot draws it (:func:`bode_view.bode_view`: the
    excited band, degenerate parts folded, the phase continuous), the band centred by the
    record's relay switches, else by the chosen model."""
    order = {best: reported[best], **reported}
    if truth is not None:
        order["true"] = truth
    view = bode_view(order, h=h, switch_times=ex.meta.get("switch_times"),
                     t_period=ex.meta.get("t_period"), points=120)
    return {k: {**c, "band": view["band"]} for k, c in view["curves"].items()}


def _rival(best: str, to_best: dict[str, float]) -> tuple[str, float] | None:
    """The next richer model of the chain after the chosen one and its chordal distance to
    it (None when there is none or it was not fitted)."""
    i = CHAIN.index(best) if best in CHAIN else len(CHAIN)
    nxt = CHAIN[i + 1] if i + 1 < len(CHAIN) else None
    return (nxt, to_best[nxt]) if nxt in to_best else None


def certainty(best: str, bound: float, model: Model,
              rival: tuple[str, float] | None = None,
              parts: dict[str, Any] | None = None) -> dict[str, Any]:
    """Certain: the chosen model's bound within ``CERTAIN_THRESHOLD`` times its chordal
    scale (:func:`.uncertainty.chordal_scale`, 1 wherever |P| crosses 1) *and* the next
    richer model of the chain (``rival``: kind, chordal distance to the chosen one) within
    that threshold of it.

    Why scaled: the chordal metric is not unit-free; for a plant whose gain is small in its
    units (the double tank, 0.03 m/V) every distance and the controller's stability margin
    b(P, C) shrink together (AMIGO PI there: b 0.011 in m and V, 0.24 for the
    gain-normalised plant), so an unscaled 0.10 would call a model with three times the
    true gain certain.

    Why the rival: the bound is the chosen structure's own (its parameters' spread and the
    misfit its residuals show); a structural error that leaves no trace in the residuals
    is invisible to it.  The next richer model contains the chosen one and lost the choice
    only by parsimony (its BIC gain below ``BIC_TIE``): when it fits as well and still lies
    farther from the chosen model than the threshold, the record leaves two materially
    different models standing, and the answer is not certain.  Measured over the 3-seed
    batch (1,197 cases; ``benchmarks/identification_peers.py``): 10 answers were
    certain with a true nu-gap above the threshold, 9 of them process 22 (e^{-s}/(1 +
    0.01 s)^2, a near pure delay: the FOTD's bound 0.03-0.045, its true nu-gap 0.20-0.23,
    the SOTD 0.22 away at the same MSE and 0.002-0.025 from the truth); the rule makes
    those 9 uncertain and one correct answer (0.004) with them.  ``identify_full`` then
    raises the chosen model's bound to the rival's distance (``uncertainty.rival_part``):
    the truth may be where the rival is, and "certain <=> bound <= threshold" stays true
    for a reader of the bound alone (coverage 92.6 -> 93.1 %, median bound unchanged).
    Only the next model counts: two steps up, the SOZTD on a first-order process is a
    pole-zero pair on a flat valley of the MSE (its own bound near 1), whose point
    estimate says nothing (counting it made 45 more correct answers uncertain)."""
    scale = chordal_scale(model)
    threshold = CERTAIN_THRESHOLD * scale
    within = bool(bound <= threshold)
    out: dict[str, Any] = {"model": best, "nugap_bound": float(bound), "certain": within,
                           "threshold": float(threshold), "chordal_scale": scale,
                           "base_threshold": CERTAIN_THRESHOLD}
    if rival is not None:
        kind, dist = rival
        out.update(rival=kind, rival_distance=float(dist))
        if within and not dist <= threshold:
            out["certain"] = False
            out["reason"] = (f"the {kind}, which contains the {best} and fits at least as "
                             f"well, lies {dist:.3g} from it (> threshold {threshold:.3g}): "
                             "the record does not decide between them")
    if "reason" not in out:
        out["reason"] = (f"nu-gap bound {bound:.3g} "
                         f"{'<=' if within else '>'} threshold {threshold:.3g}"
                         + ("" if within else _bound_why(best, parts)))
    return out


def _bound_why(best: str, parts: dict[str, Any] | None) -> str:
    """Which part of the bound (``parts``: the model's uncertainty dict) makes it large,
    in the engineer's terms: what would narrow it."""
    if not parts:
        return ""
    q = parts.get("variance_part")
    c = parts.get("structure_part")
    if not (isinstance(q, float) and isinstance(c, float)):
        return ""
    if c > q:
        return (f", mostly its structure part: the residual is coloured (long-run variance "
                f"factor {parts.get('inflation', float('nan')):.3g}, 1 = white), so the "
                f"record shows dynamics or a nonlinearity the {best} does not explain")
    return (", mostly the parameters' spread: a longer experiment (more switches, a "
            "chirp) narrows it")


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


__all__ = ["CHAIN", "PAPER_CHAIN", "FIT_CHAIN", "N_PARAMS", "n_params", "real_pole_toztd",
           "zero_free_toztd", "ZERO_FREE_KIND", "ZERO_WARM_EVAL", "REAL_POLE_EVAL", "BIC_TIE",
           "NUISANCE_EVAL", "NESTING_RTOL",
           "CERTAIN_THRESHOLD", "MS_LIMIT", "MS_LIMIT_PID", "OVERDAMPED", "DAMPING_EVAL",
           "OSCILLATION_CYCLES", "LAG_SPAN", "OFFSET_WHEN_COLOURED", "OFFSET_COLOUR_Z",
           "colour_limit",
           "excited_duration",
           "oscillation_cycles", "certainty",
           "Identification",
           "as_model",
           "choose_best",
           "top_tuning", "MIN_NOISE_SAMPLES", "FIX_OFFSET", "operating_point",
           "overdamped_sotd", "identify_full", "identify", "write_result"]
