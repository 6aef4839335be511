"""How certain the suggested tuning is: its robustness over the model's uncertainty set.

An engineer does not ask how far the model is from the plant in the chordal metric; they ask
whether the tuning is safe on the plant.  This module answers that with the models the
nu-gap bound is computed from (:func:`.uncertainty.parameter_draws`: the chosen model's
parameters drawn from their linearised covariance, inflated by the residual's long-run
variance factor), widened by a calibrated ``scale`` (the set's spread as a multiple of
the covariance's; :data:`SET_SCALE`), plus the nominal model itself:

* :func:`model_set` builds the set (samples with unstable poles are left out and counted:
  the identified process is open-loop stable or integrating, a sample with a pole in the
  right half plane is outside what the record can mean);
* :func:`loop_figures` evaluates one PI/PID on every member: M_s = max |1/(1 + C P)|,
  gain margin (the smallest 1/|L| where the loop's Nyquist curve crosses the negative real
  axis), phase margin (180 deg - |arg L| where |L| = 1), closed-loop stability (the
  Nyquist criterion: clockwise crossings of the real axis left of -1; an unstable member
  has M_s = inf);
* :func:`load_iae` gives each member's IAE after a unit load step at the process input
  (r = 0), from the closed loop's frequency response by an inverse FFT (exact up to the
  truncation at the horizon and the grid's aliasing; a test checks it against a time-domain
  simulation);
* :func:`assess` puts it in the engineer's terms: ``worst_ms``, ``ms_p50``, ``gm_min``,
  ``pm_min`` (deg), ``certain`` = worst_ms <= ``threshold_ms`` (default
  :data:`THRESHOLD_MS` = 2.0: the usual upper end of an acceptable M_s, Astrom and
  Hagglund), a one-line ``reason``, the load IAE's spread, the PID's figures beside the PI's,
  and - when not certain - :func:`robust_pi`: the PI with the largest integral gain
  k_i = K/T_i whose Nyquist curve stays outside the circle |1 + L| >= 1/threshold_ms on
  every member (MIGO's construction with the set's worst case as the constraint).

Pure functions of numpy arrays and :class:`.models.Model`: no I/O, no state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .initial import NUMERATOR, ORDER
from .metrics import characteristic_frequencies
from .models import Model
from .tuning import N_FILTER
from .uncertainty import SAMPLES, Uncertainty, parameter_draws

THRESHOLD_MS = 2.0  # certain when the worst M_s over the set is at most this
MS_MARGIN = 1e-6    # the robust PI is aimed this far (relative) inside the threshold
GRID = 800  # frequencies of the loop's figures (log grid around the ultimate point)
IAE_POINTS = 4096  # time samples of the load response (inverse FFT)
BLOCK = 16384  # complex elements (256 KB) per block of rows (:func:`row_blocks`)
# the set's spread as a multiple of the covariance's, by the record's relay switches:
# calibrated on the batch (benchmarks/tuning_certainty_calibration.py)
SET_SCALE: dict[int, float] = {1: 3.0, 2: 1.0}
SET_SCALE_DEFAULT = 1.0
# Why (``benchmarks/tuning_certainty_calibration.py``, 133 processes, sigma 0.01, each
# RelAuto checkpoint of a 6-switch relay record): per checkpoint, the smallest spread whose
# certain answers (worst M_s <= 2.0) hold on the true process - the suggested PI meets
# M_s <= 1.6 and load IAE <= 1.1 x AMIGO-from-truth on >= 97 % of them, M_s <= 2.0 on all,
# and the set's worst M_s covers the truth's on >= 90 %.  Calibrated on seed 1, checked on
# seed 0: a one-switch record needs 3x the covariance's spread (at 1x, 89 % of its certain
# answers meet the IAE bound and one reaches M_s 2.4 on the truth: the stop at the first
# certain answer selects the records whose set came out narrow); from two switches on the
# covariance as estimated covers (93-100 % of the truth's M_s per checkpoint).
METHOD = ("the suggested controller on the nominal model and on the sampled models of its "
          "uncertainty set (the nu-gap bound's samples, their spread scaled by a factor "
          "calibrated on the AMIGO batch): worst and median M_s, smallest gain and phase "
          "margins, load-step IAE by inverse FFT of the closed loop")


def set_scale(switches: int | None) -> float:
    """The calibrated spread factor of the set for a record of ``switches`` relay switches
    (:data:`SET_SCALE`; the largest calibrated count covers longer records).  A record
    without relay switches (a log of another experiment) gets ``SET_SCALE_DEFAULT``: the
    covariance as estimated."""
    keys = sorted(SET_SCALE)
    if not keys or switches is None or switches < keys[0]:
        return SET_SCALE_DEFAULT
    k = min(int(switches), keys[-1])
    while k not in SET_SCALE:
        k -= 1
    return SET_SCALE[k]


@dataclass(frozen=True)
class ModelSet:
    """The nominal model (row 0) and the stable sampled models of its uncertainty set:
    P(s) = (b[0] s^(nb-1) + ...) / (s^n + a[0] s^(n-1) + ...) e^{-L s}."""

    kind: str
    a: np.ndarray  # (M, n) denominator coefficients below the leading 1
    b: np.ndarray  # (M, nb) numerator coefficients
    L: np.ndarray  # (M,) delays, s
    scale: float  # the sampled spread as a multiple of the covariance's
    excluded: int  # samples left out for unstable poles

    @property
    def size(self) -> int:
        return int(self.L.size)

    def response(self, w: np.ndarray, delay: np.ndarray | None = None) -> np.ndarray:
        """P_i(jw) of every member i (rows) at the frequencies w (columns); ``delay``: the
        members' e^{-jwL} on this grid where the caller has it (:func:`harmonic_delays`).
        Computed by :func:`row_blocks` (the rows are independent: the same numbers)."""
        w = np.asarray(w, dtype=float)
        pows = self.powers(w)
        out = np.empty((self.size, w.size), dtype=complex)
        for sl in row_blocks(self.size, w.size):
            out[sl] = self.block_response(sl, w, pows, None if delay is None else delay[sl])
        return out

    def powers(self, w: np.ndarray) -> list[np.ndarray]:
        """(jw)^k, k = 0 .. n, as rows (1, W): what :meth:`block_response` multiplies the
        coefficients by (once per grid, not per block)."""
        s = 1j * np.asarray(w, dtype=float)[None, :]
        return [s**k for k in range(self.a.shape[1] + 1)]

    def block_polynomials(self, sl: slice,
                          pows: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(numerators, denominators) of the members ``sl`` at the frequencies of ``pows``
        (:meth:`powers`).  The coefficients are made complex first (a few numbers):
        multiplying real by complex arrays would cast the real operand element by element
        of the product, through buffers (speed; the same numbers)."""
        a, b = self.a[sl].astype(complex), self.b[sl].astype(complex)
        n, nb = a.shape[1], b.shape[1]
        den = pows[n] + sum(a[:, i, None] * pows[n - 1 - i] for i in range(n))
        num = sum(b[:, i, None] * pows[nb - 1 - i] for i in range(nb))
        return np.asarray(num), np.asarray(den)

    def block_response(self, sl: slice, w: np.ndarray, pows: list[np.ndarray],
                       delay: np.ndarray | None) -> np.ndarray:
        """:meth:`response` of the members ``sl`` (``pows``: :meth:`powers` of ``w``)."""
        num, den = self.block_polynomials(sl, pows)
        if delay is None:
            delay = np.exp(-(1j * w[None, :]) * self.L[sl, None])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return np.asarray(num / den * delay)


def row_blocks(rows: int, cols: int, budget: int = BLOCK) -> list[slice]:
    """Slices of about ``budget`` // ``cols`` rows (an even number, at least two: the FFT
    transforms rows in pairs) covering ``rows``: the set's (members x frequencies) arrays
    are computed block by block so that every temporary stays small.  Speed: an array of
    megabytes comes fresh from the kernel on every call, and its page faults cost more
    than the arithmetic on it (measured: 1,000 faults, 4 ms, for a member-by-harmonic
    product of the load response); the members are independent rows, so the numbers are
    the same."""
    step = max(2, budget // max(cols, 1) // 2 * 2)
    return [slice(i, min(i + step, rows)) for i in range(0, rows, step)]


def harmonic_delays(L: np.ndarray, dw: float, points: int) -> np.ndarray:
    """e^{-j k dw L_i} for k = 0 .. points - 1 (columns) and every delay L_i (rows): the
    delay terms on the harmonic grid w_k = k dw, as the running product of
    z_i = e^{-j dw L_i} (one complex exponential per member instead of one per grid
    point; the powers agree with the exponentials to about k 1e-16)."""
    z = np.exp(-1j * dw * np.asarray(L, dtype=float))
    out = np.empty((z.size, points), dtype=complex)
    out[:, 0] = 1.0
    out[:, 1:] = z[:, None]
    return np.cumprod(out, axis=1, out=out)


def _stable(a: np.ndarray) -> np.ndarray:
    """Rows of monic denominators (below the leading 1) with no pole in the open right half
    plane and no undamped pair (Routh-Hurwitz; a0 = 0, an integrator, counts as stable)."""
    n = a.shape[1]
    if n == 1:
        return np.asarray(a[:, 0] >= 0)
    if n == 2:
        return np.asarray((a[:, 0] > 0) & (a[:, 1] >= 0))
    a2, a1, a0 = a[:, 0], a[:, 1], a[:, 2]
    return np.asarray((a2 > 0) & (a1 > 0) & (a0 >= 0) & (a2 * a1 > a0))


def model_set(nominal: Model, unc: Uncertainty | None, samples: int = SAMPLES,
              seed: int = 0, scale: float = 1.0) -> ModelSet:
    """The nominal model and ``samples`` draws of its structure's parameters
    (:func:`.uncertainty.parameter_draws` with ``scale``); without ``unc`` (no covariance)
    the nominal alone.  ``nominal.kind`` names the structure."""
    kind = nominal.kind
    n, nb = ORDER[kind], NUMERATOR[kind]
    den = np.asarray(nominal.den, dtype=float)
    a0 = (den[1:] / den[0]).reshape(1, n)
    b0 = (np.asarray(nominal.num, dtype=float) / den[0])
    b0 = np.concatenate((np.zeros(nb - b0.size), b0))[-nb:].reshape(1, nb)
    L0 = np.array([float(nominal.delay)])
    if unc is None or samples <= 0:
        return ModelSet(kind, a0, b0, L0, float(scale), 0)
    a, L, b = parameter_draws(kind, unc, samples, seed, scale)
    ok = _stable(a) & np.all(np.isfinite(b), axis=1) & np.isfinite(L)
    return ModelSet(kind, np.vstack((a0, a[ok])), np.vstack((b0, b[ok])),
                    np.concatenate((L0, L[ok])), float(scale), int(np.sum(~ok)))


def controller(w: np.ndarray, K: float, Ti: float, Td: float = 0.0) -> np.ndarray:
    """C(jw) = K (1 + 1/(jw Ti) + jw Td/(1 + jw Td/N)), N = ``tuning.N_FILTER``."""
    s = 1j * np.asarray(w, dtype=float)
    C = K * (1.0 + 1.0 / (s * Ti)) if Ti > 0 and math.isfinite(Ti) else K + 0.0 * s
    if Td > 0:
        C = C + K * Td * s / (1.0 + s * Td / N_FILTER)
    return np.asarray(C)


def frequency_grid(nominal: Model, points: int = GRID) -> np.ndarray:
    """Log grid 1e-3 w_u .. 30 w_u around the nominal's ultimate frequency (its
    characteristic frequencies where it has none), the grid the tunings use."""
    ku, wu = nominal.ultimate()
    if math.isfinite(wu) and wu > 0:
        return np.geomspace(1e-3 * wu, 30.0 * wu, points)
    lo, hi = characteristic_frequencies(nominal)
    return np.geomspace(lo, hi, points)


@dataclass(frozen=True)
class LoopFigures:
    """One controller on every member of a set (arrays over the members, row 0 the
    nominal); ``stable`` False: M_s = inf, margins 0."""

    ms: np.ndarray
    gm: np.ndarray
    pm_deg: np.ndarray
    stable: np.ndarray


def _axis_crossings(Lw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(real part at each crossing of the real axis, +1 for an upward crossing / -1 for a
    downward one) per row, linearly interpolated between grid points; zero where a row
    has no crossing at that grid interval."""
    im = Lw.imag
    s0, s1 = im[:, :-1], im[:, 1:]
    cross = (np.sign(s0) != np.sign(s1)) & np.isfinite(s0) & np.isfinite(s1)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(cross, s0 / (s0 - s1), 0.0)
    re = Lw.real[:, :-1] + f * (Lw.real[:, 1:] - Lw.real[:, :-1])
    up = np.where(cross, np.where(s1 > s0, 1, -1), 0)
    return np.where(cross, re, np.nan), up


def loop_figures(P: np.ndarray, w: np.ndarray, K: float, Ti: float,
                 Td: float = 0.0) -> LoopFigures:
    """M_s, gain and phase margins and closed-loop stability of the PI/PID (K, Ti, Td) on
    every row of P (the members' responses on the grid w).

    Stability by the Nyquist criterion for an open loop without right-half-plane poles:
    the number of clockwise encirclements of -1 is twice the signed number of upward
    crossings of the real axis left of -1 by the branch w > 0, plus two where the branch
    starts (at the grid's lowest frequency) above that ray, i.e. it has already crossed it
    below the grid (an integrating loop with a phase lag beyond 180 deg there); the loop
    must be below |L| = 1 at the grid's top."""
    C = controller(w, K, Ti, Td)
    parts = [_loop_figures(P[sl], C) for sl in row_blocks(P.shape[0], w.size)]
    return LoopFigures(*(np.concatenate(f) for f in zip(*parts, strict=True)))


def _loop_figures(P: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`loop_figures` of the rows of ``P`` with the controller's response ``C``:
    (ms, gm, pm_deg, stable)."""
    Lw = P * C[None, :]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ms = np.max(1.0 / np.abs(1.0 + Lw), axis=1)
    re, up = _axis_crossings(Lw)
    left = re < -1.0  # False where there is no crossing (NaN)
    n_cw = 2 * np.sum(np.where(left, up, 0), axis=1)
    start_above = (Lw[:, 0].real < -1.0) & (Lw[:, 0].imag > 0)
    n_cw = n_cw + 2 * start_above.astype(int)
    mag = np.abs(Lw)
    stable = (n_cw == 0) & (mag[:, -1] < 1.0) & np.all(np.isfinite(Lw), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        gm_all = np.where(np.isfinite(re) & (re < 0), -1.0 / re, np.inf)
    gm = np.min(gm_all, axis=1, initial=np.inf)
    # phase margin: at each crossing of |L| = 1, the angle between L and -1 (computed at
    # the crossings only: a few per row, not the whole grid; speed, the same numbers)
    m0, m1 = mag[:, :-1], mag[:, 1:]
    row, col = np.nonzero((m0 - 1.0) * (m1 - 1.0) <= 0)
    a0, a1 = m0[row, col], m1[row, col]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (1.0 - a0) / (a1 - a0)
    Lc = Lw[row, col] + np.nan_to_num(f) * (Lw[row, col + 1] - Lw[row, col])
    pm = np.full(Lw.shape[0], np.inf)
    np.minimum.at(pm, row, 180.0 - np.degrees(np.abs(np.angle(Lc))))
    ms = np.where(stable, ms, np.inf)
    return ms, np.where(stable, gm, 0.0), np.where(stable, pm, 0.0), stable


def load_iae(mset: ModelSet, K: float, Ti: float, Td: float = 0.0,
             horizon: float | None = None, points: int = IAE_POINTS) -> np.ndarray:
    """IAE of y after a unit load step at the process input (r = 0) for every member:
    y = P/(1 + C P) * 1/s, sampled on [0, horizon) by the inverse FFT of its frequency
    response on the harmonics of 1/horizon (inf for a member the loop does not
    stabilise is the caller's to mark: this computes the stable loop's response).

    ``horizon`` defaults to max(40 T_u, 10 T_i) of the nominal (the batch's load-step
    horizon)."""
    if horizon is None:
        ku, wu = Model(tuple(mset.b[0]), (1.0, *mset.a[0]), float(mset.L[0]),
                       mset.kind).ultimate()
        tu = 2 * math.pi / wu if math.isfinite(wu) and wu > 0 else 10.0 * abs(Ti)
        horizon = max(40.0 * tu, 10.0 * abs(Ti))
    T = float(horizon)
    wk = 2.0 * math.pi * np.arange(points // 2 + 1) / T
    wk[0] = 1.0  # replaced below: Y(0) = 1/k_i (integral action)
    C = controller(wk, K, Ti, Td)
    iae = np.empty(mset.size)
    pows = mset.powers(wk)
    jw = 1j * wk[None, :]
    for sl in row_blocks(mset.size, wk.size):  # the members block by block (speed)
        num, den = mset.block_polynomials(sl, pows)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # P / (1 + C P) / (jw) with P = N e^{-jwL} / D, as G / ((D + C G) jw),
            # G = N e^{-jwL}: one complex division instead of three (speed; equal to
            # rounding)
            G = num * harmonic_delays(mset.L[sl], 2.0 * math.pi / T, wk.size)
            Z = C[None, :] * G
            Z += den
            Z *= jw
            Y = G / Z
        Y[:, 0] = Ti / K if K != 0 else np.inf
        y = np.fft.irfft(Y, n=points, axis=1) * (points / T)
        iae[sl] = np.sum(np.abs(y), axis=1) * (T / points)
    return iae


def _ki_bound(alpha: np.ndarray, beta: np.ndarray, radius: float) -> np.ndarray:
    """Largest k_i >= 0 with |alpha + k_i beta| >= radius at every column (and row of the
    trailing axes): -1 where k_i = 0 already violates it."""
    b2 = np.abs(beta) ** 2
    p = (alpha * np.conj(beta)).real
    c = np.abs(alpha) ** 2 - radius**2
    ok0 = np.all(c >= 0, axis=(-2, -1))
    disc = p * p - b2 * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = (-p - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(b2, 1e-300)
    root = np.where((disc > 0) & (root > 0), root, np.inf)
    return np.where(ok0, np.min(root, axis=(-2, -1)), -1.0)


def robust_pi(P: np.ndarray, w: np.ndarray, threshold_ms: float = THRESHOLD_MS,
              k_max: float | None = None, b: float = 1.0) -> dict[str, float] | None:
    """The PI with the largest k_i = K/T_i that keeps |1 + C P_i(jw)| >= 1/threshold_ms
    (M_s <= threshold_ms) on every member i and frequency w and stabilises every member;
    None when no gain of the grid does.  K on a log grid up to ``k_max`` (default: the
    nominal's ultimate gain from row 0), refined around the best.  Aimed ``MS_MARGIN``
    inside the threshold, so that the PI returned is certain when :func:`assess` judges it
    again with its strict test (on the bound itself, rounding decides)."""
    sgn = 1.0 if np.real(P[0, 0]) >= 0 else -1.0
    Q = sgn * P
    if k_max is None:
        re, _ = _axis_crossings(Q[:1])
        neg = re[np.isfinite(re) & (re < 0)]
        k_max = float(-1.0 / neg[0]) if neg.size else 10.0 / float(np.min(np.abs(Q[0])))
    if not (math.isfinite(k_max) and k_max > 0):
        return None
    beta = Q / (1j * w)[None, :]
    radius = 1.0 / (threshold_ms * (1.0 - MS_MARGIN))

    def best_of(Ks: np.ndarray, stride: int) -> list[tuple[float, float]]:
        q, bt = Q[:, ::stride], beta[:, ::stride]
        kis = np.array([_ki_bound(1.0 + K * q, bt, radius) for K in Ks])
        order = np.argsort(-kis, kind="stable")
        return [(float(Ks[j]), float(kis[j])) for j in order if np.isfinite(kis[j])
                and kis[j] > 0]

    # the gain grid on every 4th frequency (an upper bound of k_i: fewer constraints),
    # then a finer gain grid around the best on every frequency
    coarse = best_of(np.geomspace(1e-3 * k_max, k_max, 61), 4)
    if not coarse:
        return None
    K0 = coarse[0][0]
    ratio = (1e3) ** (1.0 / 60.0)
    for K, ki in best_of(np.geomspace(K0 / ratio, K0 * ratio, 21), 1) + coarse:
        fig = loop_figures(P, w, sgn * K, K / ki)
        if bool(np.all(fig.stable)) and float(np.max(fig.ms)) <= threshold_ms:
            return {"K": sgn * K, "Ti": K / ki, "Td": 0.0, "b": float(b)}
    return None


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _figures(P: np.ndarray, w: np.ndarray, params: dict[str, Any]) -> LoopFigures | None:
    try:
        K, Ti = float(params["K"]), float(params["Ti"])
        Td = float(params.get("Td") or 0.0)
    except (KeyError, TypeError, ValueError):
        return None
    if not (math.isfinite(K) and math.isfinite(Ti) and Ti > 0 and K != 0):
        return None
    return loop_figures(P, w, K, Ti, Td)


def _summary(fig: LoopFigures) -> dict[str, Any]:
    return {"worst_ms": _finite(float(np.max(fig.ms))),
            "ms_p50": _finite(float(np.median(fig.ms))),
            "nominal_ms": _finite(float(fig.ms[0])),
            "gm_min": _finite(float(np.min(fig.gm))),
            "pm_min": _finite(float(np.min(fig.pm_deg))),
            "unstable": int(np.sum(~fig.stable))}


def assess(mset: ModelSet, pi: dict[str, Any] | None, pid: dict[str, Any] | None = None,
           threshold_ms: float = THRESHOLD_MS, w: np.ndarray | None = None,
           nominal: Model | None = None) -> dict[str, Any]:
    """The tuning's certainty over ``mset`` (module doc): the result's
    ``certainty.tuning`` (JSON-ready; ``worst_ms`` None where a member is unstable)."""
    if nominal is None:
        nominal = Model(tuple(mset.b[0]), (1.0, *mset.a[0]), float(mset.L[0]), mset.kind)
    w = frequency_grid(nominal) if w is None else w
    P = mset.response(w)
    out: dict[str, Any] = {"threshold_ms": float(threshold_ms), "controller": "pi",
                           "models": mset.size, "excluded_unstable_samples": mset.excluded,
                           "set_scale": mset.scale, "method": METHOD}
    fig = _figures(P, w, pi) if pi else None
    if fig is None or pi is None:
        out.update(worst_ms=None, ms_p50=None, gm_min=None, pm_min=None, certain=False,
                   reason="no usable PI to assess (K, Ti missing or not finite)")
        return out
    out.update(_summary(fig))
    worst = float(np.max(fig.ms))
    out["certain"] = bool(worst <= threshold_ms)
    iae = load_iae(mset, float(pi["K"]), float(pi["Ti"]), float(pi.get("Td") or 0.0))
    iae = np.where(fig.stable, iae, np.inf)
    top, nom = float(np.max(iae)), float(iae[0])
    out["iae_load"] = {"nominal": _finite(nom), "p50": _finite(float(np.median(iae))),
                       "max": _finite(top),
                       "spread": _finite(top / nom) if math.isfinite(nom) and nom > 0 else None}
    pid_fig = _figures(P, w, pid) if pid else None
    if pid_fig is not None:
        out["pid"] = _summary(pid_fig)
    n = mset.size
    if out["certain"]:
        out["reason"] = (f"the suggested PI keeps M_s <= {worst:.2f} (threshold "
                         f"{threshold_ms:.2f}) on all {n} models of the uncertainty set; "
                         f"gain margin >= {fig.gm.min():.2f}, phase margin >= "
                         f"{fig.pm_deg.min():.0f} deg")
        return out
    bad = int(np.sum(fig.ms > threshold_ms))
    unstable = int(np.sum(~fig.stable))
    what = (f"destabilises {unstable} of the {n} models of the uncertainty set" if unstable
            else f"reaches M_s {worst:.2f} > {threshold_ms:.2f} on {bad} of the {n} models "
                 "of the uncertainty set")
    rob = robust_pi(P, w, threshold_ms, b=float(pi.get("b", 1.0) or 0.0))
    if rob is not None:
        rfig = loop_figures(P, w, rob["K"], rob["Ti"])
        rworst = float(np.max(rfig.ms))
        out["robust_pi"] = {**rob, "worst_ms": rworst,
                            "method": f"largest k_i with M_s <= {threshold_ms:g} on every "
                                      "model of the set"}
        out["reason"] = (f"the suggested PI {what}; the robust PI K = {rob['K']:.4g}, "
                         f"Ti = {rob['Ti']:.4g} s keeps M_s <= {rworst:.2f} over "
                         "the whole set")
    else:
        out["reason"] = (f"the suggested PI {what}; no PI keeps M_s <= {threshold_ms:.2f} "
                         "over the whole set: a longer experiment narrows it")
    return out


def tuning_certainty(nominal: Model, unc: Uncertainty | None, pi: dict[str, Any] | None,
                     pid: dict[str, Any] | None = None, threshold_ms: float = THRESHOLD_MS,
                     switches: int | None = None, scale: float | None = None,
                     seed: int = 0) -> dict[str, Any]:
    """:func:`assess` of the suggested PI (and PID) over the set of ``nominal`` with the
    covariance ``unc``, its spread :func:`set_scale` (``switches``) unless ``scale``."""
    sc = set_scale(switches) if scale is None else float(scale)
    return assess(model_set(nominal, unc, seed=seed, scale=sc), pi, pid, threshold_ms,
                  nominal=nominal)


__all__ = ["THRESHOLD_MS", "MS_MARGIN", "GRID", "IAE_POINTS", "BLOCK", "SET_SCALE",
           "SET_SCALE_DEFAULT", "METHOD", "set_scale", "ModelSet", "model_set", "row_blocks",
           "controller", "frequency_grid", "LoopFigures", "loop_figures", "harmonic_delays",
           "load_iae", "robust_pi", "assess", "tuning_certainty"]
