"""One loop's audit: the indices of a record, the verdict with its reason, the suggestion.

:func:`audit_loop` takes the arrays of one closed-loop record (time in s, SP, PV, CV in %)
and returns the ``loops[]`` entry of the audit JSON (without ``file``): ``verdict``,
``reason`` (one line for the engineer), ``indices``, ``model`` (closed-loop identification
where the record has setpoint steps) and ``suggested`` (the action: retune with a PI, or
autotune with the relay experiment, or service the valve, ...), plus ``episodes`` (sample
index ranges of what was detected, for the trend figure).

The setpoint steps' models (:mod:`.closed_loop`) are fitted only on steps whose response
keeps the CV off its limits; a suggested PI that makes the loop faster must also hold on
the load responses' models (:func:`_confirm_faster`), or no PI is suggested and the steps'
models judge nothing.

The decision, in this order (each threshold in :class:`Thresholds`, docs/AUDIT.md):

1. ``insufficient``: shorter than ``min_duration`` or than 10 Ti, sampled more coarsely
   than Ti/``min_samples_per_ti``, CV constant, or no excitation (no setpoint step and the
   low-passed CV moving less than ``min_excitation`` times its noise);
2. ``saturated``: the CV at a limit for more than ``saturated_share`` of the time;
3. an oscillation of at least ``min_cycles`` periods in the record (Thornhill's regularity
   above ``regularity`` and ACF strength above ``strength``, or half cycles shaped like a
   sticky valve's: Hägglund's PV shape with regularity above ``sticky_regularity``, or
   He's CV shape with regularity above ``he_regularity``):
   ``stiction`` when He et al.'s curve fit finds the CV's half cycles triangular (stiction
   index at least ``he_si`` over at least ``he_half_cycles`` of them), or Hägglund's shape
   test finds at least ``nonsine`` of the error's half cycles non-sinusoidal, that share
   plus Horch's oddness at least ``stiction_score``, at least ``stiction_half_cycles``
   of them (twice ``min_cycles``: a limit cycle of that many periods shows each half
   cycle above the noise, a few load responses do not) spanning ``stiction_coverage``
   of the record (a limit cycle); either shape test only with a second, independent
   indication: the CV travelling while the PV stands still (the stickband of 9.) for
   at least ``stiction_stickband`` of the record;
   ``disturbance`` when it is sustained (ACF decay above ``sustained``) and
   sinusoidal, else ``aggressive`` (a damped mode of the loop itself);
4. ``aggressive`` when the error's ACF shows a poorly damped mode of the loop (first peak
   at least ``damped_strength``, period within ``damped_period_ti`` Ti, not sustained),
   or the identified models give the PI in use a median M_s above ``ms_aggressive``;
   an ``aggressive`` of the ACF (3. or 4.) stands only where the identified process
   does not refute it: the setpoint steps' models, or without them the load responses'
   (at least two, their ki ratios agreeing), giving the PI in use a median M_s of at
   most ``ms_refute`` refute it (:func:`_refuted`), and the decision goes on;
5. ``sluggish`` when the identified models' suggested PI has an integral gain K/Ti above
   ``ki_sluggish`` times the one in use (a PI with more integral gain than the one in
   use asks for a loop faster than the record shows, and is kept only where the load
   responses confirm it: :func:`_confirm_faster`), the error's correlation time (ACF
   down to 0.5) exceeds ``half_time_ti`` Ti where the record shows the slow recovery
   (CV and PV both moving at least ``creep_active`` of the time, or the stickband
   share above ``stickband_share``), or - with the delay of the identified
   models, and where the record shows that slow recovery too - the Harris index is
   below ``harris_sluggish`` (the error is predictable far beyond the delay: a faster
   loop would remove it);
6. ``ok``;
7. without setpoint steps, a loop found ``ok`` or sluggish only by its correlation time
   in Ti is judged on the process identified from its load responses
   (:mod:`.routine`), where at least two identify it and their T + L agree:
   ``aggressive`` when the PI's median M_s on those models exceeds ``ms_aggressive``,
   ``sluggish`` when AMIGO's integral gain on them is more than
   ``ki_sluggish_routine`` times the one in use (both where the models agree on it;
   this one only where the record shows the slow recovery of 5.) or
   the error's correlation time exceeds ``half_time_residence`` times T + L, or Ti
   exceeds ``ti_residence`` times T + L where CV and PV move together for at least
   ``ti_active`` of the record (longer than the established PI rules' Ti: the integral
   action too slow), else ``ok`` where the models agree on the integral gain;
8. a loop still ``ok`` is ``sluggish`` when its CV and PV both move (beyond their noise,
   over Ti) for more than ``busy_sluggish`` of the record (the activity counted by
   Hägglund's idle index, :func:`indices.idle_index`): it is still recovering from one
   load when the next comes;
9. a loop still ``ok`` is ``stiction`` when its CV travels (more than four times its
   noise over Ti) while the PV stands still (within twice its noise) for more than
   ``stickband_share`` of the record: the flat stretches of Choudhury's PV-OP plot, a
   sticky valve's cycle too irregular or noisy for 3. (:func:`indices.stickband`), or
   for at least ``stiction_stickband`` of it where CV and PV both move for at least
   ``cycling_active`` of the record (the loop never rests: a stick-slip cycle);
10. a loop found ``sluggish`` is ``stiction`` when both shape tests of 3. find a sticky
   valve's half cycles - the CV's triangular in at least ``slow_he_half_cycles``, the
   error's non-sinusoidal in at least ``slow_shape_half_cycles`` - and the stickband
   share is at least ``stiction_stickband`` (:func:`_slow_cycle`): a stick-slip cycle
   too slow for 3., its slow error read as weak integral action.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..models import Model
from ..tuning import sensitivity_peak
from . import indices as ix
from .closed_loop import MS_TARGET, identify_closed_loop
from .routine import identify_routine


@dataclass(frozen=True)
class Thresholds:
    """The decision's limits (chosen on the tuning seeds of benchmarks/audit_accuracy.py;
    the accuracy is reported on other seeds)."""

    min_duration: float = 1800.0
    min_samples_per_ti: float = 3.0
    min_excitation: float = 2.0
    saturated_share: float = 0.2
    regularity: float = 1.0
    strength: float = 0.2
    min_cycles: float = 8.0
    sticky_regularity: float = 0.65
    nonsine: float = 0.45
    stiction_score: float = 1.2
    stiction_half_cycles: int = 16
    stiction_coverage: float = 0.5
    he_si: float = 0.6
    he_half_cycles: int = 17
    he_regularity: float = 0.7
    stiction_stickband: float = 0.05
    damped_strength: float = 0.15
    damped_period_ti: float = 6.0
    half_time_ti: float = 2.2
    sustained: float = 0.8
    ms_aggressive: float = 2.2
    ms_refute: float = 2.0
    harris_sluggish: float = 0.15
    ki_sluggish: float = 3.0
    ki_sluggish_routine: float = 3.5
    half_time_residence: float = 2.5
    stickband_share: float = 0.08
    busy_sluggish: float = 0.7
    creep_active: float = 0.3
    ti_residence: float = 1.2
    ti_active: float = 0.1
    cycling_active: float = 0.5
    slow_he_half_cycles: int = 11
    slow_shape_half_cycles: int = 12


DEFAULT = Thresholds()

AUTOTUNE = "autotune with the relay experiment (softplc run with an autotune session)"
"""The action where the record cannot vouch for a PI; the reason follows it."""

LoadModels = Callable[[], "dict[str, Any] | None"]
"""The process identified from the load responses (:func:`_load_models`), on demand."""


def _pi_in_use(e: np.ndarray, cv: np.ndarray, h: float, usable: np.ndarray,
               K: float | None, Ti: float | None) -> dict[str, Any]:
    """The PI: given (``source: given``) or regressed from the record (``regressed``)."""
    reg = ix.fit_pi(e, cv, h, usable)
    if K is not None and Ti is not None:
        return {"K": float(K), "Ti": float(Ti), "source": "given", "regression": reg}
    return {"K": reg["K"], "Ti": reg["Ti"], "source": "regressed", "fit": reg["fit"]}


def _insufficient(duration: float, h: float, pi: dict[str, Any], cv: np.ndarray,
                  th: Thresholds) -> str | None:
    """Why the record cannot be judged (None: it can)."""
    if np.ptp(cv) == 0:
        return "the CV is constant (manual mode or a frozen signal)"
    if pi["K"] is None or pi["Ti"] is None or not pi["Ti"] > 0:
        return ("the CV does not follow a PI of the error (manual mode?); give --K and --Ti"
                " if the controller is known")
    if pi["source"] == "regressed" and pi.get("fit", 0) < 0.9:
        return (f"the CV follows a PI of the error only loosely (R² {pi['fit']:.2f}): "
                "manual mode or another controller; give --K and --Ti")
    ti = float(pi["Ti"])
    if h > ti / th.min_samples_per_ti:
        return (f"sampled every {h:g} s, too coarse for a loop with Ti = {ti:.3g} s (need "
                f"at most Ti/{th.min_samples_per_ti:g} = {ti / th.min_samples_per_ti:.3g} s)")
    need = max(th.min_duration, 10 * ti)
    if duration < need:
        return f"record of {duration / 60:.3g} min, need at least {need / 60:.3g} min"
    return None


def audit_loop(t: np.ndarray, sp: np.ndarray, pv: np.ndarray, cv: np.ndarray, *,
               cv_limits: tuple[float, float] = (0.0, 100.0), K: float | None = None,
               Ti: float | None = None, th: Thresholds = DEFAULT) -> dict[str, Any]:
    """The audit of one record (see the module doc)."""
    h = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    duration = float(t[-1] - t[0]) if t.size else 0.0
    lo, hi = cv_limits
    e = sp - pv
    sat = ix.saturation(cv, lo, hi, h or 1.0)
    usable = ~((cv >= hi - 0.005 * (hi - lo)) | (cv <= lo + 0.005 * (hi - lo)))
    pi = _pi_in_use(e, cv, h or 1.0, usable, K, Ti)
    indices: dict[str, Any] = {"samples": int(t.size), "h": h, "duration": duration,
                               "saturation": sat["share"], "controller": pi}
    result: dict[str, Any] = {"indices": indices, "model": None, "suggested": None,
                              "episodes": {"saturation": sat["episodes"]}}
    why = _insufficient(duration, h, pi, cv, th) if t.size >= 50 else "fewer than 50 samples"
    if why:
        return _done(result, "insufficient", why, {"action": "record longer or check the "
                                                   "export, then audit again"})
    ti = float(pi["Ti"])
    kc = float(pi["K"])
    sigma = ix.noise_sigma(pv)
    smooth = max(1.0, ti / (10 * h))
    osc = ix.oscillation(e, h, smooth=smooth)
    tp = (osc["period"] or 4 * ti) / h
    shp = ix.shape(e, sigma, smooth)
    indices.update(noise_sigma=sigma, oscillation={k: v for k, v in osc.items()
                                                   if k != "episodes"},
                   shape=shp, horch=ix.horch(cv, pv, tp),
                   cv_shape=ix.cv_shape(cv, tp, smooth, 4.0 * abs(kc) * sigma))
    result["episodes"]["oscillation"] = osc["episodes"]
    lp = ix.lowpass(cv, max(2.0, ti / (2 * h)))
    cv_noise = abs(kc) * sigma + 1e-12
    excitation = float((np.percentile(lp, 99) - np.percentile(lp, 1)) / cv_noise)
    indices["excitation"] = excitation
    indices["stickband"] = ix.stickband(cv, pv, sigma, kc, ti / (h or 1.0))
    indices["idle"] = ix.idle_index(cv, pv, sigma, ti / (h or 1.0))
    cl = identify_closed_loop(sp, pv, cv, h, kc, ti, sigma, usable)
    load_models = _load_models(pv, cv, e, h, kc, ti, sigma, indices)
    if cl and cl.get("suggested"):
        _confirm_faster(cl, load_models, kc, ti)
    indices["setpoint_steps"] = cl["steps"] if cl else 0
    indices.update(_harris(e, cv, pv, h, ti, kc, cl))
    if cl and cl.get("best"):
        result["model"] = {k: cl[k] for k in ("best", "set", "current_Ms", "current_Ms_median",
                                              "delay_median", "fits", "residuals", "steps")}
        if "confirmation" in cl:
            result["model"]["confirmation"] = cl["confirmation"]
    verdict, reason = _decide(indices, osc, shp, sat, cl, kc, ti, th, load_models)
    verdict, reason = _second_look(verdict, reason, result["model"] is None, load_models,
                                   kc, ti, indices, th)
    result["suggested"] = _suggestion(verdict, cl, osc, sat)
    return _done(result, verdict, reason, result["suggested"])


def _confirm_faster(cl: dict[str, Any], load_models: LoadModels, kc: float, ti: float
                    ) -> None:
    """A suggested PI with more integral gain than the one in use makes the loop faster
    than the record shows it: the setpoint steps' models are fitted through the PI in use
    and are validated only up to the loop's present bandwidth, where the suggestion puts
    its crossover beyond it (a sluggish loop hides the process's lags and delay; loads in
    the step windows distort the fit). Such a suggestion must also hold on the process
    identified from the load responses (:mod:`.routine`: the PV's reaction before the PI
    answers shows the lag and the delay): its median M_s over those models at most
    ``closed_loop.MS_TARGET``. Otherwise (or with no load response to check against)
    the models are not trusted - neither for the suggestion nor for the verdict - and
    ``cl["suggested"]`` becomes None with the reason; ``cl["confirmation"]`` records the
    check."""
    sug = cl["suggested"]
    if not (sug["K"] / sug["Ti"]) / (kc / ti) > 1.0:
        return
    routine = load_models()
    models = [Model(tuple(m["num"]), tuple(m["den"]), m["delay"], m["kind"])
              for m in (routine or {}).get("models", [])]
    ms = float(np.median([sensitivity_peak(m, sug["K"], sug["Ti"]) for m in models])
               ) if models else None
    cl["confirmation"] = {"load_models": len(models), "Ms_median": ms}
    if ms is not None and ms <= MS_TARGET:
        return
    cl["suggested"] = None
    cl["reason"] = ("the setpoint steps' models ask for a faster loop than the record "
                    "shows, and " + ("no load response identifies the process to confirm "
                                     "them" if ms is None else
                                     f"the process identified from {len(models)} load "
                                     f"responses gives that PI M_s {ms:.2f} (median; > "
                                     f"{MS_TARGET:g})"))


def _harris(e: np.ndarray, cv: np.ndarray, pv: np.ndarray, h: float, ti: float, kc: float,
            cl: dict[str, Any] | None) -> dict[str, Any]:
    """The Harris index with the delay it needs: the identified models' (whole samples of
    the median of their dead times, plus the sample of the hold), ``delay_source:
    model``; without a model, the cross-correlation estimate
    (:func:`indices.delay_estimate`), ``delay_source: cross-correlation``: routine data
    rarely pin the delay down (measurement noise fed back through the PI, loads), so that
    index is reported but not judged on."""
    if cl is not None and cl.get("best") is not None:
        d = int(np.floor(float(cl["delay_median"]) / h + 1e-9)) + 1
        return {"delay_samples": d, "delay_source": "model", "harris": ix.harris_index(e, d)}
    d = ix.delay_estimate(cv, pv, int(min(max(20, 2 * ti / h), 600)), float(np.sign(kc)))
    return {"delay_samples": d, "delay_source": "cross-correlation",
            "harris": ix.harris_index(e, d)}


def _he_sticky(osc: dict[str, Any], cvs: dict[str, Any], band: float,
               th: Thresholds) -> bool:
    """He et al.'s test on the CV: its half cycles triangular (stiction index at least
    ``he_si``), at least ``he_half_cycles`` of them, in an oscillation of the error with
    Thornhill's regularity above ``he_regularity`` and at least ``min_cycles`` periods:
    a sticky valve's limit cycle, where the PV's own shape is lost in the noise; and
    corroborated by the PV-OP pattern (:func:`_stick_slips`)."""
    return bool(cvs["si"] >= th.he_si and cvs["half_cycles"] >= th.he_half_cycles
                and osc["regularity"] > th.he_regularity and _stick_slips(band, th))


def _sticky(oddness: float, shp: dict[str, Any], band: float, th: Thresholds) -> bool:
    """A sticky valve's cycle: enough half cycles, triangular or square, and a CV-PV
    cross-correlation leaning odd (Horch): their sum above ``stiction_score``; a limit
    cycle, its half cycles spanning ``stiction_coverage`` of the record; and corroborated
    by the PV-OP pattern (:func:`_stick_slips`)."""
    return bool(shp["half_cycles"] >= th.stiction_half_cycles and shp["nonsine"] >= th.nonsine
                and shp["nonsine"] + oddness >= th.stiction_score
                and shp.get("coverage", 0.0) >= th.stiction_coverage
                and _stick_slips(band, th))


def _stick_slips(band: float, th: Thresholds) -> bool:
    """The second, independent indication a shape test needs: the CV travels while the PV
    stands still (:func:`indices.stickband`) for at least ``stiction_stickband`` of the
    record, the flat stretches of Choudhury's PV-OP plot. The half cycles of a good
    loop's responses to a train of load steps can be triangular or square too (the
    shape tests read the waveform only); through an ideal valve the PV still moves
    with the CV."""
    return band >= th.stiction_stickband


def _oscillating(osc: dict[str, Any], shp: dict[str, Any], cvs: dict[str, Any],
                 oddness: float, band: float, duration: float, th: Thresholds) -> bool:
    """A regular oscillation with at least ``min_cycles`` periods in the record."""
    if osc["period"] is None or osc["period"] * th.min_cycles > duration:
        return False
    regular = osc["regularity"] > th.regularity and osc["strength"] > th.strength
    sticky = _sticky(oddness, shp, band, th) and osc["regularity"] > th.sticky_regularity
    return bool(regular or sticky or _he_sticky(osc, cvs, band, th))


def _decide(ind: dict[str, Any], osc: dict[str, Any], shp: dict[str, Any],
            sat: dict[str, Any], cl: dict[str, Any] | None, kc: float, ti: float,
            th: Thresholds, load_models: LoadModels) -> tuple[str, str]:
    """(verdict, reason) from the indices, in the module doc's order."""
    if sat["share"] > th.saturated_share:
        side = "high" if sat["share_high"] >= sat["share_low"] else "low"
        return "saturated", (f"CV at its {side} limit {100 * sat['share']:.0f} % of the time "
                             f"(> {100 * th.saturated_share:.0f} %)")
    acf = _by_acf(ind, osc, shp, ti, th)
    refuted = _refuted(cl, load_models, th) if acf and acf[0] == "aggressive" else None
    if acf and not refuted:
        return acf
    steps = cl is not None and cl.get("best") is not None
    if steps and cl is not None and cl["current_Ms_median"] > th.ms_aggressive:
        return "aggressive", (f"the PI in use has M_s {cl['current_Ms_median']:.2f} on the "
                              f"identified models (median; > {th.ms_aggressive:g})")
    if ind["excitation"] < th.min_excitation and not ind["setpoint_steps"]:
        return "insufficient", (f"no setpoint change and the CV moves only "
                                f"{ind['excitation']:.1f} times its noise: nothing to judge")
    slow = _sluggish(ind, cl, kc, ti, th)
    if slow:
        return "sluggish", slow
    return "ok", "no oscillation, saturation or sluggishness found" + (
        f"; M_s {cl['current_Ms']:.2f} on the identified model" if steps and cl else "") + (
        f"; {refuted}" if refuted else "")


def _by_acf(ind: dict[str, Any], osc: dict[str, Any], shp: dict[str, Any], ti: float,
            th: Thresholds) -> tuple[str, str] | None:
    """The verdict of the error's autocorrelation and the oscillation's shape (module
    doc, 3. and the damped mode of 4.), or None."""
    oddness, band = ind["horch"]["oddness"], ind["stickband"]["share"]
    if _oscillating(osc, shp, ind["cv_shape"], oddness, band, ind["duration"], th):
        return _oscillation_verdict(osc, shp, ind["cv_shape"], oddness, band, th)
    if _damped_mode(osc, ti, ind["duration"], th):
        return "aggressive", (f"a poorly damped mode of the loop, period {osc['period']:.0f} s "
                              f"({osc['period'] / ti:.1f} Ti): the error's autocorrelation "
                              f"peaks at {osc['strength']:.2f} after one period (damping "
                              f"ratio about {_damping(osc['strength']):.2f})")
    return None


def _refuted(cl: dict[str, Any] | None, load_models: LoadModels, th: Thresholds
             ) -> str | None:
    """Why the identified process refutes the damped mode the error's autocorrelation
    shows (None: it does not, or nothing identifies the process): the PI in use has a
    median M_s of at most ``ms_refute`` on the setpoint steps' models, or - without
    them - on the load responses' (:mod:`.routine`, where at least two identify the
    process and their ki ratios agree). A train of load steps leaves peaks in the
    error's autocorrelation at their spacing; a poorly damped loop has a high M_s on
    the process its responses show (the model-based assessment of the loop's
    robustness, as the sensitivity peak is the autotuner's own measure)."""
    if cl is not None and cl.get("best") is not None:
        ms, src = float(cl["current_Ms_median"]), "the setpoint steps' models"
    else:
        routine = load_models()
        if not routine or routine.get("confidence") != "high" or not routine["ki_agree"]:
            return None
        ms = float(routine["Ms_median"])
        src = f"the process identified from {routine['counted']} load responses"
    if ms > th.ms_refute:
        return None
    return (f"the error's autocorrelation peaks like a damped mode, but {src} give the PI "
            f"in use M_s {ms:.2f} (median; <= {th.ms_refute:g}): the peaks are the loads'")


def _sluggish(ind: dict[str, Any], cl: dict[str, Any] | None, kc: float, ti: float,
              th: Thresholds) -> str | None:
    """Why the loop is sluggish (module doc, 5.), or None."""
    sug = (cl or {}).get("suggested")
    if sug and (sug["K"] / sug["Ti"]) / (kc / ti) > th.ki_sluggish:
        return (f"integral gain K/Ti {kc / ti:.3g} is "
                f"{(sug['K'] / sug['Ti']) / (kc / ti):.1f} times below what the "
                "identified model allows")
    half = ind["oscillation"]["half_time"] / ti
    if half > th.half_time_ti and _creeping(ind, th):
        return (f"the error stays correlated for {half:.1f} Ti (its "
                f"autocorrelation falls to 0.5 after "
                f"{ind['oscillation']['half_time']:.0f} s, > {th.half_time_ti:g} "
                "Ti): the integral action is too weak")
    harris = ind["harris"]
    if (ind["delay_source"] == "model" and np.isfinite(harris) and harris < th.harris_sluggish
            and _creeping(ind, th)):
        return (f"Harris index {harris:.2f} (< {th.harris_sluggish:g}): the error "
                f"stays predictable long after the delay "
                f"({ind['delay_samples']} samples)")
    return None


def _creeping(ind: dict[str, Any], th: Thresholds) -> bool:
    """A slow recovery the record shows: CV and PV both moving for at least
    ``creep_active`` of the record (:func:`indices.idle_index`), or the CV creeping
    while the PV barely moves for more than ``stickband_share`` of it
    (:func:`indices.stickband`). A long correlation time of the error in Ti alone is
    no proof: the Ti of a good PI on a lag-dominant process is short against the
    process's lag, over which its load responses last. Nor are the Harris index (an
    error predictable beyond the delay is also a train of load responses, each decaying
    over the process's lag) or the load responses' ki ratio (their delay is often barely
    shown) without it."""
    return bool(ind["idle"]["active_share"] >= th.creep_active
                or ind["stickband"]["share"] > th.stickband_share)


def _load_models(pv: np.ndarray, cv: np.ndarray, e: np.ndarray, h: float, kc: float,
                 ti: float, sigma: float, indices: dict[str, Any]) -> LoadModels:
    """:func:`routine.identify_routine` of the record, fitted once when first asked for;
    ``indices["routine"]`` gets its result (without the models)."""
    memo: list[dict[str, Any] | None] = []

    def models() -> dict[str, Any] | None:
        if not memo:
            memo.append(identify_routine(pv, cv, e, h, kc, ti, sigma))
            indices["routine"] = {k: v for k, v in (memo[0] or {}).items() if k != "models"}
        return memo[0]

    return models


def _routine_verdict(routine: dict[str, Any] | None, half_time: float, creeping: bool,
                     active: float, kc: float, ti: float, th: Thresholds
                     ) -> tuple[str, str] | None:
    """aggressive, sluggish or ok from the models of the load events (:mod:`.routine`)
    of a loop without setpoint steps that nothing but, perhaps, the error's correlation
    time in Ti flagged (T + L is the better yardstick: a sluggish loop's Ti is itself
    long). Only with ``high`` confidence (at least two events identify the process and
    their residence times agree); None otherwise. Aggressive: the PI's median M_s on the
    models above ``ms_aggressive``; sluggish: AMIGO's integral gain on them more than
    ``ki_sluggish_routine`` times the one in use (both only where the models' ki ratios
    agree: the delay is pinned down; this one only where the record is ``creeping``,
    :func:`_creeping`: a ki ratio from a few load responses is often off by a factor of
    several, the short delay of a lag-dominant process barely shown), or the error's
    correlation time longer than
    ``half_time_residence`` times T + L (a well-tuned loop removes a load in about that),
    or Ti longer than ``ti_residence`` times T + L (the established PI rules set Ti at
    most about the process's lag T: the IMC/lambda rule Ti = T, Skogestad's SIMC
    Ti = min(T, 4 (Tc + L)), AMIGO at most 0.65 (T + L) on an FOTD; a Ti beyond its
    T + L leaves the integral action, which removes a load, too slow whatever K is -
    only the residence times' agreement is needed, not the ki ratios' - where CV and PV
    move together for at least ``ti_active`` of the record, :func:`indices.idle_index`:
    a record that barely shows its load responses fits them a T + L too short);
    ok where the ki ratios agree and none of these holds."""
    if not routine or routine.get("confidence") != "high":
        return None
    ms, ratio, tar = routine["Ms_median"], routine["ki_ratio"], routine["residence_median"]
    n = routine["counted"]
    if routine["ki_agree"] and ms > th.ms_aggressive:
        return "aggressive", (f"the PI in use has M_s {ms:.2f} on the process identified "
                              f"from {n} load responses (median; > {th.ms_aggressive:g})")
    if routine["ki_agree"] and ratio > th.ki_sluggish_routine and creeping:
        return "sluggish", (f"integral gain K/Ti {kc / ti:.3g} is {ratio:.1f} times below "
                            f"AMIGO's on the process identified from {n} load responses "
                            f"(> {th.ki_sluggish_routine:g})")
    if half_time > th.half_time_residence * tar:
        return "sluggish", (f"the error stays correlated for {half_time:.0f} s, "
                            f"{half_time / tar:.1f} times the process's residence time T + L "
                            f"{tar:.0f} s identified from {n} load responses "
                            f"(> {th.half_time_residence:g}): the loop removes loads slowly")
    if ti > th.ti_residence * tar and active >= th.ti_active:
        return "sluggish", (f"integral time Ti {ti:.0f} s is {ti / tar:.1f} times the "
                            f"process's residence time T + L {tar:.0f} s identified from "
                            f"{n} load responses (> {th.ti_residence:g}; the tuning rules "
                            "set Ti at most about T): the integral action is too slow")
    if not routine["ki_agree"]:
        return None
    return "ok", (f"the process identified from {n} load responses finds the PI in use "
                  f"fine: M_s {ms:.2f}, AMIGO's integral gain {ratio:.1f} times it, the "
                  f"error correlated for {half_time / tar:.1f} times T + L")


def _second_look(verdict: str, reason: str, no_model: bool, load_models: LoadModels,
                 kc: float, ti: float, indices: dict[str, Any], th: Thresholds
                 ) -> tuple[str, str]:
    """Steps 7 to 10 of the module doc: a loop without a model found ok or sluggish is
    judged again on its load responses (:func:`_routine_verdict`); a loop then found ok,
    on its activity and its stickband; a loop then found sluggish, on its half cycles'
    shapes (:func:`_slow_cycle`)."""
    if verdict in ("ok", "sluggish") and no_model:
        verdict, reason = _routine_verdict(load_models(), indices["oscillation"]["half_time"],
                                           _creeping(indices, th),
                                           indices["idle"]["active_share"], kc, ti,
                                           th) or (verdict, reason)
    if verdict == "ok":
        verdict, reason = (_busy(indices["idle"], th)
                           or _stuck_valve(indices["stickband"], th)
                           or _cycling_valve(indices["idle"], indices["stickband"], th)
                           or (verdict, reason))
    if verdict == "sluggish":
        verdict, reason = _slow_cycle(indices, th) or (verdict, reason)
    return verdict, reason


def _slow_cycle(indices: dict[str, Any], th: Thresholds) -> tuple[str, str] | None:
    """stiction for a loop found sluggish whose half cycles pass both shape tests of a
    sticky valve - the CV's triangular (He et al.: stiction index at least ``he_si``
    over at least ``slow_he_half_cycles``) and the error's non-sinusoidal (Hägglund: at
    least ``nonsine`` of at least ``slow_shape_half_cycles``) - with the stickband
    (:func:`_stick_slips`) as the third indication: a stick-slip cycle too slow or
    irregular for the oscillation tests of 3., whose slow error the sluggish tests
    read as weak integral action. A sluggish PI's responses to its loads and setpoint
    steps give fewer half cycles than that, and rarely both shapes."""
    cvs, shp = indices["cv_shape"], indices["shape"]
    if not (cvs["si"] >= th.he_si and cvs["half_cycles"] >= th.slow_he_half_cycles
            and shp["nonsine"] >= th.nonsine
            and shp["half_cycles"] >= th.slow_shape_half_cycles
            and _stick_slips(indices["stickband"]["share"], th)):
        return None
    return "stiction", (f"the CV triangular in {cvs['half_cycles']} half cycles (He's "
                        f"stiction index {cvs['si']:.2f}), {100 * shp['nonsine']:.0f} % of "
                        f"the error's {shp['half_cycles']} triangular/square, the CV "
                        f"travelling while the PV stands still "
                        f"{100 * indices['stickband']['share']:.0f} % of the time: a "
                        "sticky valve's slow stick-slip cycle, not a sluggish PI")


def _busy(idle: dict[str, float], th: Thresholds) -> tuple[str, str] | None:
    """sluggish for a loop otherwise ok whose CV and PV both move (beyond their noise,
    over Ti: the activity Hägglund's idle index counts, :func:`indices.idle_index`)
    for more than ``busy_sluggish`` of the record: the loop is still recovering from
    one load when the next comes. A well-tuned loop removes a load within a few
    residence times and then rests; a sluggish one takes many of them, whatever the
    load responses' models (fitted on the first part of the response) say."""
    share = idle["active_share"]
    if share <= th.busy_sluggish:
        return None
    return "sluggish", (f"CV and PV both still moving {100 * share:.0f} % of the time "
                        f"(> {100 * th.busy_sluggish:.0f} %): the loop recovers from its "
                        "loads slowly")


def _stuck_valve(band: dict[str, float], th: Thresholds) -> tuple[str, str] | None:
    """stiction for a loop otherwise ok whose CV travels while the PV stands still
    (:func:`indices.stickband`) for more than ``stickband_share`` of the record: the
    flat stretches of a sticky valve's PV-OP plot, which remain where its cycle is too
    irregular or too noisy for the oscillation tests. A loop with an ideal valve
    moves its PV with its CV, or moves its CV to answer a load that moves the PV."""
    share = band["share"]
    if share <= th.stickband_share:
        return None
    return "stiction", (f"the CV travels while the PV stands still {100 * share:.0f} % of "
                        f"the time (> {100 * th.stickband_share:.0f} %): the valve sticks "
                        "and slips (the flat stretches of the PV-OP plot)")


def _cycling_valve(idle: dict[str, float], band: dict[str, float], th: Thresholds
                   ) -> tuple[str, str] | None:
    """stiction for a loop otherwise ok that never rests - CV and PV both moving
    (Hägglund's activity, :func:`indices.idle_index`) for at least ``cycling_active`` of
    the record - and whose CV travels while the PV stands still (Choudhury's stickband,
    :func:`indices.stickband`) for at least ``stiction_stickband`` of it, the shape
    tests' second indication: a sticky valve's stick-slip cycle, too irregular for the
    oscillation tests. A well-tuned loop with an ideal valve removes a load and then
    rests; where it moves a lot its PV follows its CV."""
    share, active = band["share"], idle["active_share"]
    if active < th.cycling_active or share < th.stiction_stickband:
        return None
    return "stiction", (f"CV and PV both moving {100 * active:.0f} % of the time (>= "
                        f"{100 * th.cycling_active:.0f} %: the loop never rests), the CV "
                        f"travelling while the PV stands still {100 * share:.0f} % of it "
                        f"(>= {100 * th.stiction_stickband:.0f} %): a sticky valve's "
                        "stick-slip cycle")


def _damping(strength: float) -> float:
    """The damping ratio ζ of a second-order mode whose autocorrelation is ``strength``
    one period after lag 0 (exp(-2πζ/√(1-ζ²)) = strength)."""
    ln = -np.log(min(max(strength, 1e-6), 1.0 - 1e-9))
    return float(ln / np.sqrt(4 * np.pi**2 + ln**2))


def _damped_mode(osc: dict[str, Any], ti: float, duration: float, th: Thresholds) -> bool:
    """A noise-driven, poorly damped mode of the loop: the error's ACF peaks one period
    on at ``damped_strength`` or more (a damping ratio ζ below about 0.3), at a period
    within ``damped_period_ti`` Ti (the loop's own band, not a slow external swing),
    at least ``min_cycles`` periods in the record. Thornhill's regularity needs a
    sustained oscillation; a damped one shows only its first ACF peaks."""
    period = osc["period"]
    return bool(period is not None and period * th.min_cycles <= duration
                and period <= th.damped_period_ti * ti
                and osc["strength"] >= th.damped_strength and osc["decay"] < th.sustained)


def _oscillation_verdict(osc: dict[str, Any], shp: dict[str, Any], cvs: dict[str, Any],
                         oddness: float, band: float, th: Thresholds) -> tuple[str, str]:
    """stiction, disturbance or aggressive for an oscillating loop (module doc, 3.)."""
    period = osc["period"] or 0.0
    if _he_sticky(osc, cvs, band, th):
        return "stiction", (f"oscillation, period {period:.0f} s, the CV triangular in "
                            f"{cvs['half_cycles']} half cycles (He's stiction index "
                            f"{cvs['si']:.2f} >= {th.he_si:g}): a sticky valve's cycle")
    if _sticky(oddness, shp, band, th):
        return "stiction", (f"oscillation, period {period:.0f} s, "
                            f"{100 * shp['nonsine']:.0f} % of {shp['half_cycles']} half "
                            "cycles triangular/square (sticky valve shape), Horch "
                            f"oddness {oddness:.2f}")
    if osc["decay"] >= th.sustained:
        return "disturbance", (f"sustained sinusoidal oscillation, period {period:.0f} s "
                               f"(ACF strength {osc['strength']:.2f}, decay "
                               f"{osc['decay']:.2f}): it enters from outside the loop")
    return "aggressive", (f"poorly damped oscillation of the loop, period {period:.0f} s "
                          f"(ACF strength {osc['strength']:.2f}, decaying "
                          f"{osc['decay']:.2f} per period)")


def _suggestion(verdict: str, cl: dict[str, Any] | None, osc: dict[str, Any],
                sat: dict[str, Any]) -> dict[str, Any] | None:
    """What to do about the loop (None for ok)."""
    if verdict == "ok":
        return None
    if verdict == "stiction":
        return {"action": "service the valve (stiction); retune only afterwards"}
    if verdict == "saturated":
        return {"action": "check the valve's size and the operating point: the CV sits at "
                          "a limit"}
    if verdict == "disturbance":
        return {"action": f"find the source oscillating with period {osc['period']:.0f} s "
                          "(an upstream loop, a cycling utility); the loop itself is fine"}
    sug = (cl or {}).get("suggested")
    if sug:
        return {"action": f"retune: K {sug['K']:.4g}, Ti {sug['Ti']:.4g} s", **sug}
    why = ("the record has no setpoint step to identify from" if not cl else
           str(cl.get("reason", "the setpoint steps do not identify the process")))
    return {"action": f"{AUTOTUNE}: {why}"}


def _done(result: dict[str, Any], verdict: str, reason: str,
          suggested: dict[str, Any] | None) -> dict[str, Any]:
    result["verdict"], result["reason"], result["suggested"] = verdict, reason, suggested
    return result


def thresholds_dict(th: Thresholds = DEFAULT) -> dict[str, Any]:
    return asdict(th)


__all__ = ["Thresholds", "DEFAULT", "audit_loop", "thresholds_dict"]
