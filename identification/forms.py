"""The constrained forms of the model structures and the starts nested between them.

The fitting order ``FIT_CHAIN``: each structure is started from the optimum of the simpler
one it contains (:func:`nested_from`), so a richer model never fits worse.  The forms the
structure rules (:mod:`.structure`) weigh against the free fits: the critically damped
SOTD K e^{-Ls}/(1 + Ts)^2 (:func:`overdamped_sotd`), the TOZTD as three real lags
(:func:`real_pole_toztd`) and the TOZTD without its zero (:func:`zero_free_toztd`).
"""

from __future__ import annotations

import numpy as np

from .experiment import Experiment
from .fit import FIT_SAMPLES, FitResult, decimate, nested_starts, refine, third_order_starts
from .initial import ORDER

__all__ = ["CHAIN", "PAPER_CHAIN", "FIT_CHAIN", "ZERO_FREE_KIND", "DAMPING_EVAL",
           "REAL_POLE_EVAL", "nested_from", "overdamped_sotd", "real_pole_toztd",
           "zero_free_toztd"]

CHAIN = ("fotd", "sotd", "soztd", "toztd")  # each model contains the one before it
# the paper's structures: the residual's colour (N_eff, the offset rule, the nuisance
# decision) is read on the richest of them, so the TOZTD adds a candidate without moving
# the evidence the others are chosen on (module doc)
PAPER_CHAIN = ("fotd", "sotd", "soztd")
# the fitting order: the TOZTD is started from the zero-free third-order model ("totd",
# internal: the TOZTD's form without its zero, :func:`third_order_form`), which is
# started from the second-order optima
FIT_CHAIN = ("fotd", "sotd", "soztd", "totd", "toztd")
ZERO_FREE_KIND = "totd"  # the TOZTD without its zero (third_order_form), fitted as such
DAMPING_EVAL = 40  # residual evaluations of the critically damped SOTD's refinement
REAL_POLE_EVAL = 80  # ... of the real-pole TOZTD's, per start (:func:`real_pole_toztd`)


def nested_from(kind: str, fits: dict[str, FitResult], h: float) -> list[tuple[np.ndarray, float]]:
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


def overdamped_sotd(fit: FitResult, ex: Experiment, h: float) -> FitResult | None:
    """The critically damped SOTD K e^{-Ls}/(1 + Ts)^2 (a double real pole) fitted on the
    record with ``fit``'s nuisance regressors, for an SOTD ``fit`` with stable poles
    (complex or two distinct real ones); None otherwise.  Two nonlinear parameters
    (log T, L), the linear ones projected out; the refinement's bounded
    Levenberg-Marquardt (:func:`.fit.levenberg_marquardt`, at most ``DAMPING_EVAL``
    residual evaluations; not scipy's ``least_squares``, whose set-up costs more than the
    evaluations) from the better of T = 1/sqrt(a0) and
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
    # prefer_overdamped's guard refuses; numpy floats, because a Python float's T**2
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


def _real_pole_starts(fit: FitResult, sotd: FitResult | None, warm: FitResult | None,
                      h: float, sL: float) -> list[list[float]]:
    """Starts (log p1, log p2, log p3, L / sL) of :func:`real_pole_toztd`: the free fit
    with its pair as a double pole at w_n; the real-pole ``sotd`` with a fast third pole
    and with a third pole split off its delay; the zero-free fit ``warm``'s poles."""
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
    return starts


def real_pole_toztd(fit: FitResult, ex: Experiment, h: float, sotd: FitResult | None,
                    zero: bool = False,
                    warm: FitResult | None = None) -> FitResult | None:
    """The TOZTD as a chain of three real lags, b0 e^{-Ls}/((s + p1)(s + p2)(s + p3)),
    fitted on the record with ``fit``'s nuisance regressors: the alternative when the free
    TOZTD's complex pair is an oscillation the record cannot show (:func:`unseen_oscillation`;
    the SOTD's double pole plays this part in :func:`prefer_overdamped`).  Search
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

    starts = _real_pole_starts(fit, sotd, warm, h, sL)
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
