"""The process identified from routine operation: the loop's responses to load changes.

A record without setpoint steps still holds experiments: every load change at the process
input (a step d at an unknown time) moves the PV, and the PI answers with the CV. Over a
window around such an event the PV is ``y = P (u + d·1(t - t_0))`` (measurement noise
added), with the recorded CV u: the direct approach with an explicit load model. Fitted
as an output error (the simulated PV against the recorded one), white measurement noise
fed back through the PI does not bias P: the PV's noise at a sample is independent of the
CV up to one sample earlier, which is all the delayed model sees.

The fit is separable: for the nonlinear parameters (the lags, the delay L, the load's
onset at the output t_1 = t_0 + L) the PV is linear in the process gain, the gain times
the load and an offset, which least squares projects out; the worker's bounded
Levenberg-Marquardt (:func:`identification.fit.levenberg_marquardt`) searches the rest.
A window counts when its residual is near the measurement noise (``MAX_RESIDUAL`` σ) and
the response stands clear of it (``MIN_SNR``). The models (FOTD and SOTD on each window
that counts) then judge the PI in use: AMIGO's integral gain on each model over the one in
use (a sluggish loop's is several times below), and the PI's M_s on each (an aggressive
one's is high). :func:`identify_routine` returns them with a ``confidence``: how many
events identify the process and how well their models agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import lfilter

from ..fit import levenberg_marquardt
from ..models import Model, zoh_filters
from ..tuning import amigo, fotd_equivalent, sensitivity_peak
from .indices import lowpass

MAX_EVENTS = 4
"""The largest load events fitted (by the error's IAE)."""
MAX_SAMPLES = 600
"""Samples a window is fitted on (a longer one is averaged down in blocks)."""
MAX_RESIDUAL = 1.5
"""A window counts when its residual's RMS is at most this many noise σ..."""
MIN_SNR = 1.0
"""...and the fitted response's standard deviation at least this many σ."""
MIN_EVENTS = 2
"""Events that must identify the process for the audit to judge by the models."""


@dataclass
class LoadWindow:
    """One load event: index range of the window, and the onset guess (index)."""

    start: int
    stop: int
    onset: int


def load_windows(e: np.ndarray, h: float, ti: float, sigma: float,
                 max_events: int = MAX_EVENTS) -> list[LoadWindow]:
    """Windows around the largest excursions of the error (low-passed over Ti/10): the
    half cycles between its zero crossings with the largest IAE, each from before its
    start (``pre``: the delay and the lags before the PV moves) to the next excursion's
    start or ``post`` on."""
    smooth = max(1.0, ti / (10 * h))
    x = lowpass(e - np.median(e), smooth)
    s = np.signbit(x)
    cross = np.concatenate(([0], np.flatnonzero(s[1:] != s[:-1]) + 1, [x.size]))
    if cross.size < 2:
        return []
    iae = np.add.reduceat(np.abs(x), cross[:-1])
    peak = np.maximum.reduceat(np.abs(x), cross[:-1])
    big = np.flatnonzero(peak > 6 * sigma * np.sqrt(1.0 / (2 * smooth)) + 1e-12)
    order = big[np.argsort(-iae[big])][:max_events]
    pre = int(max(60.0, min(ti, 300.0)) / h)
    post = int(max(1200.0, 2 * ti) / h)
    starts = np.sort(cross[:-1][big])
    out = []
    for k in sorted(int(i) for i in order):
        a = int(cross[k])
        seg = np.abs(x[a: int(cross[k + 1])])
        onset = a + int(np.flatnonzero(seg >= 0.2 * seg.max())[0])
        later = starts[starts > onset + int(60.0 / h)]
        stop = min(x.size, onset + post, int(later[0]) if later.size else x.size)
        start = max(0, onset - pre)
        if stop - onset > 2 * pre and onset - start >= pre // 2:
            out.append(LoadWindow(start, stop, onset))
    return out


def _unit_filter(a: np.ndarray, delay: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The ZOH-exact filter of 1/A(s)·e^{-delay s} scaled to unit static gain, its whole
    sample delay included (numerator, denominator in z^-1)."""
    nums, den, d = zoh_filters(a, delay, h)
    num = nums[-1] * a[-1]
    return np.concatenate((np.zeros(d), num)), den


def _fotd_filter(T: float, delay: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_unit_filter` of 1/(1 + sT)·e^{-delay s} in closed form (the fit evaluates
    it thousands of times): with delay = d h + τ, y_k = a y_{k-1} + b_1 u_{k-d-1} +
    b_2 u_{k-d-2}, a = e^{-h/T}, b_1 = 1 - e^{-(h-τ)/T}, b_2 = e^{-(h-τ)/T} - a."""
    d = int(np.floor(delay / h + 1e-12))
    tau = delay - d * h
    a = np.exp(-h / T)
    c = np.exp(-(h - tau) / T)
    num = np.zeros(d + 3)
    num[d + 1], num[d + 2] = 1.0 - c, c - a
    return num, np.array([1.0, -a])


def _lags(kind: str, p: np.ndarray) -> np.ndarray:
    """The monic denominator's coefficients (without the leading 1) from log time constants."""
    if kind == "fotd":
        return np.array([1.0 / np.exp(p[0])])
    T1, T2 = float(np.exp(p[0])), float(np.exp(p[1]))
    return np.array([(T1 + T2) / (T1 * T2), 1.0 / (T1 * T2)])


def _time_constants(kind: str, p: np.ndarray) -> list[float]:
    return [float(np.exp(p[0]))] if kind == "fotd" else [float(np.exp(v)) for v in p[:2]]


class _LoadFit:
    """The separable fit of one window: parameters (log lags..., L, t_1[, t_2]) - a
    second load change may fall in the window - the rest by least squares."""

    def __init__(self, u: np.ndarray, y: np.ndarray, h: float, kind: str) -> None:
        self.u, self.y, self.h, self.kind = u, y, h, kind
        self.n = u.size
        self.k = np.arange(self.n, dtype=float)
        self.lags = 1 if kind == "fotd" else 2

    def columns(self, p: np.ndarray) -> np.ndarray:
        L = float(p[self.lags])
        if self.kind == "fotd":
            T = float(np.exp(p[0]))
            (bu, au), (bd, ad) = _fotd_filter(T, L, self.h), _fotd_filter(T, 0.0, self.h)
        else:
            a = _lags(self.kind, p)
            (bu, au), (bd, ad) = _unit_filter(a, L, self.h), _unit_filter(a, 0.0, self.h)
        steps = [lfilter(bd, ad, np.clip(self.k - t / self.h + 1.0, 0.0, 1.0))
                 for t in p[self.lags + 1:]]
        # the free response of the lags from the state the window starts in (the loop
        # may still be settling from an earlier event)
        free = [np.exp(-self.k * self.h / T) for T in _time_constants(self.kind, p)]
        return np.column_stack((lfilter(bu, au, self.u), *steps, np.ones(self.n), *free))

    def solve(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        X = self.columns(p)
        try:  # the normal equations: a handful of columns, well scaled
            coef = np.linalg.solve(X.T @ X, X.T @ self.y)
        except np.linalg.LinAlgError:
            coef, *_ = np.linalg.lstsq(X, self.y, rcond=None)
        return X, coef, self.y - X @ coef

    def residuals(self, P: np.ndarray) -> np.ndarray:
        out = np.empty((P.shape[0], self.n))
        for i, p in enumerate(P):
            out[i] = self.solve(p)[2]
        return np.nan_to_num(out, nan=1e6, posinf=1e6, neginf=-1e6)

    def fit(self, x0: list[float], lb: list[float], ub: list[float]
            ) -> tuple[np.ndarray, float]:
        return levenberg_marquardt(self.residuals, np.array(x0), np.array(lb), np.array(ub),
                                   max_eval=80)


def _second_step(f: _LoadFit, x: np.ndarray, t_lo: float, dur: float
                 ) -> tuple[np.ndarray, float, float] | None:
    """The best time of a second load change in the window for the lags and delay of
    ``x`` (a grid scan of 30 times after ``t_lo``): (start, its lower, upper bound)."""
    grid = np.linspace(t_lo, 0.95 * dur, 30)
    if grid.size < 2:
        return None
    costs = [float(np.sum(f.solve(np.append(x, t))[2] ** 2)) for t in grid]
    i = int(np.argmin(costs))
    step = float(grid[1] - grid[0])
    return np.append(x, grid[i]), max(t_lo, grid[i] - 2 * step), min(dur, grid[i] + 2 * step)


def fit_load_window(u: np.ndarray, y: np.ndarray, h: float, onset: float, kind: str,
                    sigma: float) -> tuple[Model, float, float] | None:
    """The best ``kind`` model of one window (u, y deviations from their first samples'
    mean; ``onset`` the guessed index of the load's onset at the output): (model, the
    residual's RMS over σ, the response's std over σ), or None. One load change, or two
    where the second lowers the residual by more than a tenth."""
    q = max(1, int(np.ceil(u.size / MAX_SAMPLES)))
    if q > 1:
        n = (u.size // q) * q
        u, y = u[:n].reshape(-1, q).mean(axis=1), y[:n].reshape(-1, q).mean(axis=1)
        h, onset = h * q, onset / q
    f = _LoadFit(u, y, h, kind)
    dur = f.n * h
    t_on = onset * h
    lb = [np.log(h)] * f.lags + [0.0, 0.5 * t_on]
    ub = [np.log(5 * dur)] * f.lags + [0.3 * dur, t_on + 0.3 * (dur - t_on)]
    best: tuple[np.ndarray, float] | None = None
    for T0 in (0.03 * dur, 0.15 * dur):
        x0 = [np.log(T0), np.log(0.3 * T0)][: f.lags] + [0.02 * dur, t_on]
        x, cost = f.fit(x0, lb, ub)
        if np.isfinite(cost) and (best is None or cost < best[1]):
            best = (x, cost)
    if best is None:
        return None
    two = _second_step(f, best[0], float(best[0][-1]) + 60.0, dur)
    if two is not None:
        x, cost = f.fit(list(two[0]), lb + [two[1]], ub + [two[2]])
        if np.isfinite(cost) and cost < 0.9 * best[1]:
            best = (x, cost)
    X, coef, _ = f.solve(best[0])
    kp = float(coef[0])
    if not (np.isfinite(kp) and kp != 0.0):
        return None
    a = _lags(kind, best[0])
    # block averages of q samples of white noise: σ/√q
    s = max(sigma / np.sqrt(q), 1e-12)
    rms = float(np.sqrt(best[1] / f.n)) / s
    nsteps = best[0].size - f.lags - 1
    snr = float(np.std(X[:, : 1 + nsteps] @ coef[: 1 + nsteps])) / s
    # the block means of y stand half a block (of the original samples) after the
    # block's start, where the model's sample is: the delay the fit sees is that shorter
    model = Model((kp * float(a[-1]),), (1.0, *(float(v) for v in a)),
                  float(best[0][f.lags]) + 0.5 * (q - 1) * h / q, kind)
    return model, rms, snr


def _agree(values: list[float], factor: float) -> bool:
    """At least half the values within ``factor`` of their median (which is positive)."""
    med = float(np.median(values))
    return bool(med > 0 and np.mean([1 / factor <= v / med <= factor for v in values]) >= 0.5)


def _event_models(pv: np.ndarray, cv: np.ndarray, h: float, K: float, sigma: float,
                  wins: list[LoadWindow]) -> list[tuple[int, Model]]:
    """(window number, FOTD) of each window that counts, its gain's sign the loop's."""
    got: list[tuple[int, Model]] = []
    for i, w in enumerate(wins):
        base = slice(w.start, w.start + max(2, (w.onset - w.start) // 2))
        u = cv[w.start: w.stop] - float(np.mean(cv[base]))
        y = pv[w.start: w.stop] - float(np.mean(pv[base]))
        fit = fit_load_window(u, y, h, w.onset - w.start, "fotd", sigma)
        if fit is None or fit[1] > MAX_RESIDUAL or fit[2] < MIN_SNR:
            continue
        if np.sign(fit[0].num[0]) == np.sign(K):  # the loop's action fixes the gain's sign
            got.append((i, fit[0]))
    return got


def identify_routine(pv: np.ndarray, cv: np.ndarray, e: np.ndarray, h: float, K: float,
                     Ti: float, sigma: float) -> dict[str, Any] | None:
    """Models from the load events of a record and what they say of the PI in use (None:
    no event to fit). FOTD only: a load response rarely tells a second lag from a delay,
    and an SOTD fit trades one for the other (AMIGO on it is then far off); an FOTD's
    apparent delay carries both.

    ``models``: the windows that count; ``ki_ratio``: the median over them of AMIGO's
    K/Ti over the one in use; ``Ms_median``: the median M_s of the PI in use;
    ``delay_median``; ``residence_median``: the median of T + L (the process's average
    residence time, which a load response pins down even where it leaves the split
    between lag and delay open); ``confidence``: ``high`` when at least
    :data:`MIN_EVENTS` events count and half their residence times or more lie within
    a factor 1.5 of the median, else ``low`` (``none``: no model); ``ki_agree``: half the
    ki ratios or more within a factor 2 of the median (the delay is pinned down too: a
    sluggish PI's CV has few sharp moves to show it); ``events``, ``counted``."""
    wins = load_windows(e, h, Ti, sigma)
    if not wins:
        return None
    got = _event_models(pv, cv, h, K, sigma, wins)
    out: dict[str, Any] = {"events": len(wins), "counted": len({i for i, _ in got}),
                           "models": [{"kind": m.kind, **m.as_dict()} for _, m in got],
                           "confidence": "none", "ki_agree": False, "ki_ratio": None,
                           "Ms_median": None, "delay_median": None,
                           "residence_median": None}
    ratios, ms, tar = [], [], []
    for _, m in got:
        try:
            pi = amigo(fotd_equivalent(m))["pi"]
        except (ValueError, ArithmeticError, KeyError):
            continue
        ratios.append((pi["K"] / pi["Ti"]) / (K / Ti))
        ms.append(sensitivity_peak(m, K, Ti))
        tar.append(m.delay + m.den[0] / m.den[1])
    if not ratios:
        return out
    out.update(ki_ratio=float(np.median(ratios)), Ms_median=float(np.median(ms)),
               delay_median=float(np.median([m.delay for _, m in got])),
               residence_median=float(np.median(tar)), ki_agree=_agree(ratios, 2.0),
               confidence="high" if out["counted"] >= MIN_EVENTS and _agree(tar, 1.5)
               else "low")
    return out


__all__ = ["LoadWindow", "load_windows", "fit_load_window", "identify_routine"]
