"""Closed-loop identification through the known PI, and the suggested retuning.

Around each setpoint step the record is a closed-loop experiment with a known controller
C (the PI in use, given or regressed from the record). The process P (FOTD or SOTD with
delay, :class:`identification.models.Model`) is fitted so that the loop *simulated* with
that C from the recorded setpoint reproduces the recorded PV and CV: the indirect
approach (the SP is noise-free, so the measurement noise fed back through C does not bias
P, as it biases a direct fit from CV to PV). The model is discretised exactly
(fractional delay included) with :func:`identification.models.zoh_batch`, every
parameter set of a Levenberg-Marquardt step (the point and its finite-difference
neighbours) at once (:func:`closed_loop_batch`), and fitted with the worker's bounded
Levenberg-Marquardt (:func:`identification.fit.levenberg_marquardt`) from a small grid of
starts on the step window averaged down to at most :data:`MAX_WINDOW` samples. A step
whose window has the CV at a limit is not fitted: the loop is not linear there (a large
step's proportional kick saturates the CV, and a linear model fitted to the clipped
response comes out with too short a delay).

With at least :data:`MIN_WINDOWS` steps that fit, their models describe the loop: the M_s
of the PI in use on each (worst and median), the median of their delays (the Harris
index's), and the suggestion:
AMIGO PI on the best model's FOTD equivalent (:mod:`identification.tuning`), its M_s on
every model of the set (both structures on every step, each also with the set's shortest
and longest delay: the spread of the evidence, :func:`with_delays`), K
lowered until the worst is at most :data:`MS_TARGET`, else the robust PI over the set;
no suggestion when neither reaches it. (A suggestion that makes the loop faster is also
checked against the load responses: :func:`identification.audit.verdict.audit_loop`.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..fit import levenberg_marquardt
from ..lfilter import lfilter
from ..models import Model, zoh_batch, zoh_filters
from ..tuning import amigo, fotd_equivalent, sensitivity_peak

MS_TARGET = 1.5
"""Worst M_s over the model set the suggested PI is detuned to (the product's 1.4 design
plus a margin for what the set does not cover)."""
MIN_FIT = 0.85
"""A step window whose fit (1 - residual/variance of PV and CV) is below this is not used."""
MIN_WINDOWS = 2
"""Setpoint steps that must each fit for a suggestion: one step alone is one experiment,
and a slow loop's one step barely shows the delay (its model looks surer than it is)."""
MAX_WINDOW = 600
"""Samples a step window is fitted on: a longer one is averaged down (the decimated
period stays below Ti/20, so the PI's discretisation barely changes)."""
WINDOW_TI = 4.0
"""A step window spans this many Ti (at least 20 min) or up to the next step: long enough
for the process to show its gain and lags, short enough that few load changes fall in it
(the first part of a slow loop's response is nearly an open-loop step of the process)."""
PLAUSIBLE = 50.0
"""A suggestion more than this factor away from the PI in use (K or Ti) is not trusted."""


@dataclass
class StepWindow:
    """One setpoint step: index range, and the deviations from the values before it."""

    start: int
    stop: int
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray


def step_indices(sp: np.ndarray, pv: np.ndarray, sigma: float) -> np.ndarray:
    """The samples where the setpoint steps: a change above 5 σ of the PV noise and 0.1 %
    of the PV range."""
    scale = max(5 * sigma, 1e-3 * float(np.ptp(pv)) or 1e-9)
    return np.flatnonzero(np.abs(np.diff(sp)) > scale) + 1


def step_windows(sp: np.ndarray, pv: np.ndarray, cv: np.ndarray, h: float, sigma: float,
                 length: float, max_steps: int = 3, usable: np.ndarray | None = None
                 ) -> list[StepWindow]:
    """Windows from 30 s before each setpoint step (a change above 5 σ of the PV noise and
    0.1 % of the PV range) to the next step or ``length`` s, the ``max_steps`` largest.
    With ``usable`` (True where the CV is off its limits), a step whose window has the CV
    at a limit is left out: there the loop is not the linear one the fit simulates (the
    proportional kick of a large step saturates the CV, and a linear model fitted to it
    shortens the delay to mimic the clipped response)."""
    dsp = np.diff(sp)
    idx = step_indices(sp, pv, sigma)
    if idx.size == 0:
        return []
    pre = max(2, int(30.0 / h))
    spans = {}
    for k in (int(i) for i in idx):
        nxt = idx[idx > k]
        stop = min(int(nxt[0]) if nxt.size else sp.size, k + int(length / h))
        if stop - k >= 20 and (usable is None or bool(np.all(usable[k - 1: stop]))):
            spans[k] = stop
    order = sorted(spans, key=lambda k: -abs(float(dsp[k - 1])))[:max_steps]
    out = []
    for k in sorted(order):
        stop, start = spans[k], max(0, k - pre)
        base = slice(start, k)
        out.append(StepWindow(start, stop, sp[start:stop] - sp[k - 1],
                              pv[start:stop] - float(np.mean(pv[base])),
                              cv[start:stop] - float(np.mean(cv[base]))))
    return out


def _pi_filter(K: float, Ti: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """u_k = K e_k + K h/Ti Σ_{j<k} e_j as a filter in z^-1 (numerator, denominator)."""
    return K * np.array([1.0, h / Ti - 1.0]), np.array([1.0, -1.0])


def _pi_output(e: np.ndarray, K: float, Ti: float, h: float) -> np.ndarray:
    """The PI's output u_k = K e_k + K h/Ti Σ_{j<k} e_j for errors e (..., N)."""
    ie = np.cumsum(e, axis=-1)
    u = K * e
    u[..., 1:] += (K * h / Ti) * ie[..., :-1]
    return u


def _loop_filter(bp: np.ndarray, ap: np.ndarray, K: float, Ti: float, h: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the loop's PC/(1 + PC) for P = bp/ap and the PI."""
    bc, ac = _pi_filter(K, Ti, h)
    num_l = np.convolve(bp, bc)
    den_l = np.convolve(ap, ac)
    den_cl = np.zeros(max(num_l.size, den_l.size))
    den_cl[: den_l.size] = den_l
    den_cl[: num_l.size] += num_l
    if num_l.size < den_cl.size:
        num_l = np.concatenate((num_l, np.zeros(den_cl.size - num_l.size)))
    return num_l, den_cl


def _process_filter(m: Model, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The ZOH-exact P(z^-1) including its whole-sample delay (numerator, denominator)."""
    den = np.asarray(m.den, dtype=float)
    a = den[1:] / den[0]
    nums, dd, d = zoh_filters(a, m.delay, h)
    n = a.size
    b = np.zeros(n)
    num = np.asarray(m.num, dtype=float) / den[0]
    b[n - num.size:] = num
    bz = sum(b[i] * nums[i] for i in range(n))
    return np.concatenate((np.zeros(d), bz)), dd


def closed_loop_response(m: Model, K: float, Ti: float, h: float, r: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(y, u) of the loop P with the PI from the reference deviation r (zero start)."""
    num_l, den_cl = _loop_filter(*_process_filter(m, h), K, Ti, h)
    y = np.asarray(lfilter(num_l, den_cl, np.asarray(r, dtype=float)))
    return y, _pi_output(r - y, K, Ti, h)


def _tails(kind: str, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Denominator tails (B, n), numerators (B,) and delays (B,) of :func:`_model`'s
    parameter sets P (B, 3 or 4), for :func:`identification.models.zoh_batch`."""
    kp = np.exp(P[:, 0])
    if kind == "fotd":
        T = np.exp(P[:, 1])
        return (1.0 / T)[:, None], kp / T, P[:, 2]
    T1, T2 = np.exp(P[:, 1]), np.exp(P[:, 2])
    return (np.column_stack(((T1 + T2) / (T1 * T2), 1.0 / (T1 * T2))), kp / (T1 * T2),
            P[:, 3])


def closed_loop_batch(kind: str, P: np.ndarray, K: float, Ti: float, h: float,
                      r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`closed_loop_response` of the models of B parameter sets P at once
    (:func:`_model`'s parametrisation): y and u, each (B, N). The ZOH of every set from
    :func:`identification.models.zoh_batch` (plain floats for a few sets), the PI's
    output from the simulated error (the same loop, one filter fewer)."""
    a, b0, L = _tails(kind, P)
    with np.errstate(over="ignore", invalid="ignore"):
        nums, den, d = zoh_batch(a, L, h)
    n = a.shape[1]
    y = np.empty((P.shape[0], r.size))
    for i in range(P.shape[0]):
        bp = np.zeros(int(d[i]) + n + 2)
        bp[int(d[i]) + 1:] = b0[i] * nums[i, n - 1]
        num_l, den_cl = _loop_filter(bp, den[i], K, Ti, h)
        y[i] = lfilter(num_l, den_cl, r)
    return y, _pi_output(r - y, K, Ti, h)


def _model(kind: str, p: np.ndarray) -> Model:
    """FOTD (log Kp, log T, L) or SOTD (log Kp, log T1, log T2, L) in the worker's form."""
    kp = float(np.exp(p[0]))
    if kind == "fotd":
        T = float(np.exp(p[1]))
        return Model((kp / T,), (1.0, 1.0 / T), float(p[2]), "fotd")
    T1, T2 = float(np.exp(p[1])), float(np.exp(p[2]))
    return Model((kp / (T1 * T2),), (1.0, (T1 + T2) / (T1 * T2), 1.0 / (T1 * T2)),
                 float(p[3]), "sotd")


def _decimated(w: StepWindow, q: int) -> StepWindow:
    """The window averaged over blocks of q samples (the reference: its block start)."""
    n = (w.r.size // q) * q
    return StepWindow(w.start, w.stop, w.r[:n:q].copy(),
                      w.y[:n].reshape(-1, q).mean(axis=1), w.u[:n].reshape(-1, q).mean(axis=1))


def fit_window(w: StepWindow, K: float, Ti: float, h: float, kind: str, sigma: float = 0.0
               ) -> tuple[Model, float, float] | None:
    """The best model of ``kind`` for one window: (model, fit, the RMS of its PV residual
    over the measurement noise σ of the window's samples, inf where σ is 0); None if no
    start converges."""
    q = max(1, min(int(np.ceil(w.r.size / MAX_WINDOW)), int(0.05 * Ti / h)))
    if q > 1:
        w, h = _decimated(w, q), h * q
    sy = float(np.std(w.y)) or 1.0
    su = float(np.std(w.u)) or 1.0
    dur = w.r.size * h
    sign = float(np.sign(K)) or 1.0

    def residuals(P: np.ndarray) -> np.ndarray:
        y, u = closed_loop_batch(kind, P, abs(K), Ti, h, w.r)
        out = np.concatenate(((w.y - y) / sy, (w.u - sign * u) / su), axis=1)
        return np.nan_to_num(out, nan=1e6, posinf=1e6, neginf=-1e6)

    gain0 = abs(float(np.ptp(w.y)) / max(float(np.ptp(w.u)), 1e-9)) or 1.0
    lb = [np.log(gain0 / 100), np.log(h), 0.0]
    ub = [np.log(gain0 * 100), np.log(10 * dur), 0.5 * dur]
    if kind == "sotd":
        lb.insert(2, np.log(h))
        ub.insert(2, np.log(10 * dur))
    best: tuple[np.ndarray, float] | None = None
    for T0 in (0.02 * dur, 0.1 * dur):
        for L0 in (0.04 * dur,):
            x0 = [np.log(gain0), np.log(T0), L0]
            if kind == "sotd":
                x0 = [np.log(gain0), np.log(T0), np.log(0.3 * T0), L0]
            x, cost = levenberg_marquardt(residuals, np.array(x0), np.array(lb),
                                          np.array(ub), max_eval=80)
            if np.isfinite(cost) and (best is None or cost < best[1]):
                best = (x, cost)
    if best is None:
        return None
    fit = 1.0 - best[1] / (2 * w.r.size)
    y_fit = closed_loop_batch(kind, best[0][None, :], abs(K), Ti, h, w.r)[0][0]
    # block means of q samples of white noise: σ/√q
    noise = sigma / np.sqrt(q)
    rms = float(np.sqrt(np.mean((w.y - y_fit) ** 2)) / noise) if noise > 0 else np.inf
    m = _model(kind, best[0])
    if sign < 0:  # a reverse-acting loop: the process gain is negative
        m = Model(tuple(-c for c in m.num), m.den, m.delay, m.kind)
    return m, float(fit), rms


def suggest_pi(models: list[Model], best: Model, current: tuple[float, float]
               ) -> dict[str, Any] | None:
    """AMIGO PI on ``best``, K lowered (to 0.2 of AMIGO's at most) until its worst M_s over
    ``models`` is at most :data:`MS_TARGET`; where that does not get there, the robust PI
    over the set (:func:`identification.tuning_certainty.robust_pi`: the largest integral
    gain with M_s <= :data:`MS_TARGET` on every member). None when neither exists, or the
    result lies more than :data:`PLAUSIBLE` times away from the ``current`` (K, Ti): the
    audit then says "autotune with the relay experiment", never a PI it cannot vouch
    for."""
    try:
        pi = amigo(fotd_equivalent(best))["pi"]
    except (ValueError, ArithmeticError, KeyError):
        return None
    K, Ti = float(pi["K"]), float(pi["Ti"])
    worst = max(sensitivity_peak(m, K, Ti) for m in models)
    detuned = 1.0
    while worst > MS_TARGET and detuned > 0.2:
        detuned *= 0.9
        worst = max(sensitivity_peak(m, K * detuned, Ti) for m in models)
    method = "AMIGO PI" + (f", K x {detuned:.2f} for M_s <= {MS_TARGET}" if detuned < 1
                           else "")
    K *= detuned
    if worst > MS_TARGET:
        robust = _robust_over_set(models, best)
        if robust is None:
            return None
        K, Ti = robust
        worst = max(sensitivity_peak(m, K, Ti) for m in models)
        method = f"robust PI over the model set (M_s <= {MS_TARGET} on every member)"
        if worst > MS_TARGET * (1 + 1e-6):
            return None
    ratios = (abs(K / current[0]), Ti / current[1])
    if not all(np.isfinite(x) and 1 / PLAUSIBLE <= x <= PLAUSIBLE for x in ratios):
        return None
    return {"K": K, "Ti": Ti, "Ms_worst": float(worst), "Ms_best":
            float(sensitivity_peak(best, K, Ti)), "method": method, "models": len(models)}


def _robust_over_set(models: list[Model], best: Model) -> tuple[float, float] | None:
    """(K, Ti) of the robust PI over ``models`` with M_s <= :data:`MS_TARGET`, or None."""
    from ..tuning_certainty import frequency_grid, robust_pi

    try:
        w = frequency_grid(best)
        P = np.array([m.freqresp(w) for m in models])
        got = robust_pi(P, w, threshold_ms=MS_TARGET)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None
    if got is None or not (got["K"] != 0 and got["Ti"] > 0):
        return None
    return float(got["K"]), float(got["Ti"])


def with_delays(models: list[Model]) -> list[Model]:
    """The set the suggestion must hold on: every model with its own delay and with the
    shortest and the longest delay of the set. Steps that disagree on the delay (a slow
    loop's step barely shows it; a fit may sit on the bound at 0) leave the delay
    uncertain over that range, and the PI must be safe over all of it."""
    delays = sorted({min(m.delay for m in models), max(m.delay for m in models)})
    out = list(models)
    for m in models:
        out += [Model(m.num, m.den, d, m.kind) for d in delays if d != m.delay]
    return out


def identify_closed_loop(sp: np.ndarray, pv: np.ndarray, cv: np.ndarray, h: float,
                         K: float, Ti: float, sigma: float,
                         usable: np.ndarray | None = None) -> dict[str, Any] | None:
    """Models from the setpoint steps of a record and the suggested PI (None: no step).
    ``usable``: True where the CV is off its limits (the steps whose response reaches
    a limit are not fitted).

    ``{"steps", "windows", "fits", "residuals" (each fit's PV residual RMS over the
    noise σ, reported), "best": {kind, num, den, delay, fit}, "set": [...],
    "current_Ms", "suggested"}``; ``suggested`` is None when fewer than
    :data:`MIN_WINDOWS` windows fit (with ``reason``)."""
    steps = int(step_indices(sp, pv, sigma).size)
    if steps == 0:
        return None
    wins = step_windows(sp, pv, cv, h, sigma, length=max(WINDOW_TI * Ti, 1200.0),
                        max_steps=3, usable=usable)
    per_window: list[list[tuple[Model, float, float]]] = []
    for w in wins:
        got = [fit_window(w, K, Ti, h, kind, sigma) for kind in ("fotd", "sotd")]
        per_window.append([g for g in got if g is not None])
    fitted = [mf for window in per_window for mf in window]
    good = [(m, f) for m, f, _ in fitted if f >= MIN_FIT]
    windows = sum(any(f >= MIN_FIT for _, f, _ in window) for window in per_window)
    out: dict[str, Any] = {"steps": steps, "windows": windows,
                           "fits": [round(f, 3) for _, f, _ in fitted],
                           "residuals": [round(r, 2) for _, _, r in fitted]}
    if windows < MIN_WINDOWS:
        return _unidentified(out, fitted, len(wins))
    best, fit = max(good, key=lambda mf: mf[1])
    models = [m for m, _ in good]
    out["best"] = {"kind": best.kind, **best.as_dict(), "fit": fit}
    out["set"] = [{"kind": m.kind, **m.as_dict(), "fit": f} for m, f in good]
    ms_now = [sensitivity_peak(m, K, Ti) for m in models]
    out["current_Ms"] = float(max(ms_now))
    out["current_Ms_median"] = float(np.median(ms_now))
    out["delay_median"] = float(np.median([m.delay for m in models]))
    out["suggested"] = suggest_pi(with_delays(models), best, (K, Ti))
    if out["suggested"] is None:
        out["reason"] = (f"no PI keeps M_s <= {MS_TARGET} on every identified model "
                         "(or none plausible next to the PI in use)")
    return out


def _unidentified(out: dict[str, Any], fitted: list[tuple[Model, float, float]],
                  fitted_windows: int) -> dict[str, Any]:
    """``out`` without models, and why (too few windows count)."""
    steps, windows = out["steps"], out["windows"]
    if fitted_windows == 0:
        why = (f"the CV reaches a limit in the response to each of the {steps} setpoint "
               "step(s): the loop is not linear there")
    else:
        best_fit = max((f for _, f, _ in fitted), default=0.0)
        why = (f"{windows} of {fitted_windows} setpoint step(s) identify the process (fit "
               f">= {MIN_FIT}, best {best_fit:.2f}; need {MIN_WINDOWS})")
    out.update(best=None, suggested=None, reason=why)
    return out


__all__ = ["MS_TARGET", "MIN_FIT", "StepWindow", "step_indices",
           "step_windows", "closed_loop_response", "closed_loop_batch", "fit_window",
           "suggest_pi", "with_delays", "identify_closed_loop"]
