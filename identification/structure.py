"""The structure rules: which fitted model the record supports, and in which form.

* Model choice (:func:`choose_best`): the lowest BIC N_eff ln(MSE) + p ln(N_eff) with
  N_eff = N / (the richest fit's residual long-run variance factor); a richer model must
  lower it by more than ``BIC_TIE`` (:func:`bic_margin`), parameters counted by
  :func:`n_params`.
* The SOTD's pole pair must earn its parameter (:func:`prefer_overdamped`): against the
  critically damped K e^{-Ls}/(1 + Ts)^2, and a complex pair only where the excited record
  spans ``OSCILLATION_CYCLES`` of its damped periods.
* The TOZTD's form (:func:`third_order_form`): its zero must earn its parameter, an unseen
  or unstable complex pair is replaced by three real lags, and a lag longer than the
  excited record or a static gain of the other sign than the SOTD's makes it not eligible.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .experiment import Experiment
from .fit import FitResult, refine
from .forms import (
    CHAIN,
    PAPER_CHAIN,
    ZERO_FREE_KIND,
    overdamped_sotd,
    real_pole_toztd,
    zero_free_toztd,
)
from .models import Model

__all__ = ["CHAIN", "PAPER_CHAIN", "N_PARAMS", "BIC_TIE", "NESTING_RTOL", "ZERO_WARM_EVAL",
           "OSCILLATION_CYCLES", "LAG_SPAN", "ZERO_FREE_KIND", "choose_best", "bic_margin",
           "n_params", "richest", "prefer_overdamped", "third_order_form",
           "unseen_oscillation", "oscillation_cycles", "excited_duration", "stable_poles"]

N_PARAMS = {"fotd": 3, "sotd": 4, "soztd": 5, "toztd": 6}  # poles + numerator + delay
# (the TOZTD without its zero, ``third_order_form``, counts 5: :func:`n_params`)
BIC_TIE = 2.0  # a richer model must lower the (effective-N) BIC by more than this
NESTING_RTOL = 1e-3
ZERO_WARM_EVAL = 80  # the TOZTD refined from the zero-free optimum (third_order_form)
OSCILLATION_CYCLES = 1.0  # a complex pair needs this many of its damped periods in the record
LAG_SPAN = 1.0  # a TOZTD's slowest lag may be at most this share of the excited record


def choose_best(fits: dict[str, FitResult], floor: float = 0.0,
                n_eff: float | None = None,
                free_sotd_mse: float | None = None,
                refused: dict[str, str] | None = None) -> tuple[str, str]:
    """The model the evidence supports, and why (module doc): the lowest BIC
    N_eff ln(MSE) + p ln(N_eff) over the fitted models, a richer model only if it lowers
    the BIC by more than ``BIC_TIE`` (one with no more parameters than the choice so far
    by any amount: :func:`bic_margin`).  ``n_eff`` is the number of independent samples the
    residual supports (N over its long-run variance factor); MSEs below ``floor``
    (the rounding level of noise-free data) count as equal.

    ``free_sotd_mse``: the MSE of the free-pole SOTD when the reported SOTD is the
    critically damped one (:func:`prefer_overdamped`), which then counts 3 parameters
    (:func:`n_params`).  The SOZTD has the free pole pair
    too, so what it adds is its zero alone: it is chosen only if it also lowers the BIC by
    more than ``BIC_TIE`` against that free SOTD (otherwise the SOZTD would win with the
    very pole pair the SOTD was refused, its zero unused).

    ``refused``: kinds that may not be chosen whatever their BIC, with the reason (the
    TOZTD whose complex pole pair the record cannot show, :func:`unseen_oscillation`)."""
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
        if bic[k] < bic[choice] - bic_margin(n_params(k, fits[k], crit),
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


def bic_margin(p_new: int, p_choice: int) -> float:
    """How much lower a model's BIC must be to replace the current choice: ``BIC_TIE`` for
    a richer model (more parameters), none for one with as many or fewer (the critically
    damped SOTD against the FOTD, 3 each; the zero-free TOZTD against the SOZTD, 5 each):
    the margin guards against an extra parameter fitting noise, and there is none.  On the
    3-seed batch this decides three cases, process 22 (e^-s / (1 + 0.01 s)^2) on each
    design, FOTD 0.20-0.22 -> SOTD 0.004-0.023, and no other."""
    return BIC_TIE if p_new > p_choice else 0.0


def n_params(kind: str, fit: Any, critically_damped: bool = False) -> int:
    """The parameters the BIC counts: ``N_PARAMS``, one fewer for a TOZTD fitted without
    its zero (``third_order_form``) and for the critically damped SOTD K e^{-Ls}/(1 + Ts)^2
    (``critically_damped``: its K, T, L are as many as the FOTD's; :func:`prefer_overdamped`
    already weighs it so against the free pole pair).  Against counting it as the free
    SOTD's 4 (3-seed batch, 1,197 cases): four choices differ, all nearer the truth
    (process 22 seed 1 on every design, FOTD 0.22 -> SOTD 0.002-0.005; process 52 Rel2Ch0
    seed 2, TOZTD 0.017 -> SOTD 0.007), none farther."""
    model = getattr(fit, "model", None)
    if kind == "toztd" and model is not None and len(model.num) == 1:
        return N_PARAMS[kind] - 1
    if kind == "sotd" and critically_damped:
        return N_PARAMS[kind] - 1
    return N_PARAMS[kind]


def richest(fits: dict[str, FitResult]) -> str:
    """The richest fitted model of the paper's chain (``PAPER_CHAIN``), else the TOZTD."""
    return ([k for k in PAPER_CHAIN if k in fits] or [k for k in CHAIN if k in fits])[-1]


def excited_duration(ex: Experiment) -> float:
    """The time from the first change of u to the end of the record: how long the process
    was excited (the noise phase before it shows the process at rest only)."""
    moved = np.flatnonzero(np.diff(ex.u) != 0)
    t0 = float(ex.t[moved[0]]) if moved.size else float(ex.t[0])
    return max(float(ex.t[-1]) - t0, ex.h)


def zero_gain(no_zero: FitResult | None, with_zero: FitResult | None,
               n_eff: float) -> float:
    """BIC(without the zero) - BIC(with it) on ``n_eff`` samples (one parameter); NaN
    where either fit is missing or not finite."""
    if no_zero is None or with_zero is None or not (np.isfinite(no_zero.mse)
                                                    and np.isfinite(with_zero.mse)):
        return float("nan")
    return float(n_eff * np.log(max(no_zero.mse, 1e-300) / max(with_zero.mse, 1e-300))
                 - np.log(n_eff))


def third_order_form(fits: dict[str, FitResult], ex: Experiment, h: float,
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
       (batch: the bound's variance part near 1 on 144 of 355 chosen TOZTDs, without the
       rule).
    2. A complex pole pair of which the record spans fewer than ``OSCILLATION_CYCLES``
       damped periods (:func:`unseen_oscillation`) is replaced by three real lags
       (:func:`real_pole_toztd`; a zero again only where it earns its parameter).  Why:
       such a pair fitted to a lag chain (P3-P5, P8, P9 on Rel2Ch0) is an overshoot beyond
       the record with a static gain 5-15 % low, as the SOTD's (:func:`prefer_overdamped`).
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
    notes: list[str] = []
    free = fit
    if fit.model.kind == "toztd":
        fit, free, gain, keep = _zero_earns(fits, ex, h, n_eff, zero_free, notes)
    else:
        gain, keep = float("nan"), False
    out: dict[str, Any] = {"zero": keep, "bic_gain_of_the_zero": gain, "real_poles": False,
                           "examined": True}
    stable = stable_poles(fit.model)
    why = (unseen_oscillation(fit, ex) if stable else
           "its pole pair is unstable (a2 a1 < a0: the bounds a >= 0 that keep the lower "
           "orders stable do not keep a third order so)")
    if why is not None and stable and not _can_win(fits, free, n_eff, floor, free_sotd):
        rival, _ = choose_best({k: f for k, f in fits.items() if k != "toztd"}, floor=floor,
                               n_eff=n_eff, free_sotd_mse=free_sotd)
        out["examined"] = False
        notes.append(f"{why}, but no form of it can lower the BIC below the {rival}'s "
                     "(it is not chosen): left as fitted")
        why = None
    if why is not None:
        _real_lags(fits, fit, free, ex, h, n_eff, why, out, notes)
    _eligibility(fits, ex, out, notes)
    out["reason"] = "; ".join(notes) if notes else "the free fit kept"
    return out


def _zero_earns(fits: dict[str, FitResult], ex: Experiment, h: float, n_eff: float,
                zero_free: FitResult | None,
                notes: list[str]) -> tuple[FitResult, FitResult, float, bool]:
    """Rule 1 of :func:`third_order_form`: the TOZTD refined from the zero-free optimum
    where that is better, then replaced by the zero-free fit unless the zero lowers the
    BIC by more than ``BIC_TIE``; (the fit, the free fit, the zero's BIC gain, kept)."""
    fit = free = fits["toztd"]
    plain = zero_free if zero_free is not None else zero_free_toztd(fit, ex, h, fits)
    if plain.mse < fit.mse:  # the zero-free optimum is a better start for the TOZTD
        # (it contains it): refined from there, b1 free, it fits at least as well
        warm = refine("toztd", ex.t, ex.u, ex.y, h, [], ZERO_WARM_EVAL,
                      drift=fit.drift_used, initial_state=fit.initial_state_used,
                      warm=(plain.a, plain.L), offset=fit.fixed_offset)
        if warm.mse < fit.mse:
            fit = free = fits["toztd"] = warm
    gain = zero_gain(plain, fit, n_eff)
    keep = bool(gain > BIC_TIE) or not np.isfinite(plain.mse)
    if not keep:
        fit = fits["toztd"] = plain
    notes.append(f"its zero lowers the BIC by {gain:.1f} (kept)" if keep else
                 f"its zero lowers the BIC by {gain:.1f} only (<= {BIC_TIE:g}): no zero"
                 if gain > 0 else "its zero does not lower the BIC: no zero")
    return fit, free, gain, keep


def _can_win(fits: dict[str, FitResult], free: FitResult, n_eff: float, floor: float,
             free_sotd: float | None) -> bool:
    """Whether a real-pole form of the TOZTD could win the choice: they fit no better than
    the free fit and have at least 5 parameters, so where even that cannot lower the BIC
    below the choice among the other models, they are not fitted (the TOZTD, not chosen,
    is reported as fitted).  True without other models."""
    others = {k: f for k, f in fits.items() if k != "toztd"}
    if not others:
        return True
    rival, _ = choose_best(others, floor=floor, n_eff=n_eff, free_sotd_mse=free_sotd)
    n = float(n_eff)
    lower = (n * np.log(max(free.mse, floor, 1e-300))
             + (N_PARAMS["toztd"] - 1) * np.log(n))
    p_rival = n_params(rival, others[rival], free_sotd is not None)
    b_rival = n * np.log(max(others[rival].mse, floor, 1e-300)) + p_rival * np.log(n)
    return bool(lower < b_rival - bic_margin(N_PARAMS["toztd"] - 1, p_rival))


def _real_lags(fits: dict[str, FitResult], fit: FitResult, free: FitResult, ex: Experiment,
               h: float, n_eff: float, why: str, out: dict[str, Any],
               notes: list[str]) -> None:
    """Rule 2 of :func:`third_order_form`: three real lags in place of the pair ``why``
    names (a zero only where it earns its parameter), or not eligible without a fit."""
    alt = real_pole_toztd(fit, ex, h, fits.get("sotd"))
    if alt is None or not np.isfinite(alt.mse):
        out["refused"] = why
        notes.append(f"{why}; no real-pole fit found, so the toztd is not eligible")
        return
    with_zero = real_pole_toztd(fit, ex, h, fits.get("sotd"), zero=True, warm=alt)
    gain = zero_gain(alt, with_zero, n_eff)
    keep = bool(gain > BIC_TIE) and with_zero is not None
    fits["toztd"] = with_zero if keep and with_zero is not None else alt
    out.update(real_poles=True, free_mse=float(free.mse), zero=keep,
               bic_gain_of_the_zero=gain)
    notes.append(f"the free fit's {why.removeprefix('its ')}: three real lags, "
                 + (f"the zero lowering the BIC by {gain:.1f}" if keep
                    else "no zero" + (f" (it would lower the BIC by {gain:.1f} only)"
                                      if np.isfinite(gain) else "")))


def _eligibility(fits: dict[str, FitResult], ex: Experiment, out: dict[str, Any],
                 notes: list[str]) -> None:
    """Rule 3 of :func:`third_order_form`: a slowest lag beyond the excited record, or a
    static gain of the other sign than the SOTD's, makes the TOZTD not eligible."""
    slow = slowest_lag(fits["toztd"])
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


def slowest_lag(fit: FitResult) -> float:
    """The longest time constant 1/|p| of the model's poles (inf for a pole at 0)."""
    poles = np.abs(np.roots(np.asarray(fit.model.den, dtype=float)))
    return float(1.0 / poles.min()) if poles.size and poles.min() > 0 else float("inf")


def stable_poles(model: Model) -> bool:
    """Every pole in the closed left half-plane (a pole at 0, an integrator, counts as
    stable here: the bounds a >= 0 reach it)."""
    den = np.asarray(model.den, dtype=float)
    if den.size < 2:
        return True
    poles = np.roots(den)
    return bool(np.all(poles.real <= 1e-12 * max(float(np.abs(poles).max()), 1e-300)))


def unseen_oscillation(fit: FitResult | None, ex: Experiment) -> str | None:
    """Why a TOZTD may not be chosen, or None: a complex pole pair of which the excited
    record spans fewer than ``OSCILLATION_CYCLES`` damped periods (the SOTD's rule in
    :func:`prefer_overdamped`: an oscillation no record has shown buys its lower MSE by an
    overshoot beyond the record, i.e. a wrong static gain; measured on the 3-seed
    batch)."""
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


def prefer_overdamped(fits: dict[str, FitResult], ex: Experiment, h: float,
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
