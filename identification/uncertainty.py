"""Uncertainty of a fitted model: parameter standard errors and a 95 % bound on the nu-gap.

Method ("linearised covariance + sampled nu-gap"):

1. The Jacobian J of the simulated output with respect to every estimated parameter (the
   poles a and the delay L by finite differences of the exact ZOH simulation, the linear
   ones - numerator b, offset, drift, initial state - exactly: their regressors) at the
   optimum (:func:`jacobian`).  Cov = s^2 (J^T J)^{-1}, s^2 = RSS / (N - p).  A
   critically damped SOTD (``identify.overdamped_sotd``: a = (2p, p^2), one pole
   parameter estimated, not two) gets the Jacobian of its own parameter p,
   dy/dp = 2 dy/da1 + 2p dy/da0, and Cov(a1, a0) = M Cov_p M^T with M = (2, 2p): rank one
   along the curve the fit moves on (:func:`critically_damped`).  Before (until the fourth
   session) the free pair's covariance was used, which counts a parameter the fit did not
   estimate along the MSE valley a1 <-> a0 of a lag-dominated record: Monte Carlo (below)
   on batch processes 30 and 41 gave predicted standard errors 2.2-2.3x the empirical
   spread of the estimates and q 1.8-2.2x the true nu-gap's 95 % quantile; on the batch
   this SOTD is the chosen model on 408 of 1,197 cases, and on the 249 of them with a white
   residual q was 4.46x the true nu-gap (median per case), 2.98x now (coverage of q
   94.4 -> 90.8 %).
2. The residual is not white when the structure is not exact or the noise is coloured:
   Cov is multiplied by the long-run variance factor 1 + 2 sum_k (1 - k/K) rho_k of the
   residual (Bartlett window, K = 4 sqrt N), i.e. the data are counted as N / factor
   independent samples.  This is what makes the bound honest on short, lag-dominated
   records where the residual is mostly model error.  With white measurement noise and a
   deterministic model error no residual-based inflation is the estimate's variance (the
   plain covariance, ``inflate=False`` of :func:`covariance`, matches the spread over seeds
   on the coloured processes 55, 62, 113, 130: 0.55-2.8x, f 4-24);
   the inflation by f is the bias cover that step 4 completes.
3. ``SAMPLES`` parameter vectors are drawn from N(theta, Cov) (poles and delay clamped to
   their bounds); the chordal distance of each to the nominal model is evaluated on one
   frequency grid (vectorised), and the 95 % quantile of the sup over the grid is the
   bound: the truth, if the linearisation holds, lies at a nu-gap from the estimate
   distributed like these samples.

4. A residual that is not white (f > 1) is mostly unmodelled dynamics, whose effect on
   the nu-gap lies where the record did not excite the process and no covariance sees it.
   The bound adds ``STRUCTURE`` max(0, 1 - (1 + tau)/f) s:

   * (1 - 1/f) is the share of the residual's low-frequency power beyond white noise;
     tau = ``Z_WHITE`` sqrt(16/3) N^(-1/4), ``Z_WHITE`` standard errors of the Bartlett
     estimate of f for a *white* residual (0.50 per standard error at N = 450), so an f
     within its sampling error of 1 adds nothing;
   * s = :func:`chordal_scale` = 2 max_w |P|/(1 + |P|^2) is the chordal size of a 100 %
     relative model error in the model's own units: 1 wherever |P| crosses 1 (every batch
     process with a static gain >= 1), 0.078 for the double tank's 0.039 m/V, where the
     unscaled term would make the bound 0.28 against a true nu-gap of 0.007.

   Calibrated over the batch (``benchmarks/identification_calibration.py``: 133 processes
   x Rel2Ch2 / Rel2Ch0 / Rel3Ch0 x seeds 0, 1, 2, sigma 0.01): the constants are the
   smallest median ratio among the swept (z, c) whose coverage reaches 90 % on seed 1,
   checked on seeds 0 and 2 (``Z_WHITE`` = 1, ``STRUCTURE`` = 1). Pooled over the seeds the
   bound covers 92.9 % with a median bound / median true nu-gap of 3.61; the smallest
   bound that keeps the variance quantile and covers every case has 3.66, and a calibrated
   95 % quantile against one draw of |N(0, 1)| is 1.96 / 0.67 = 2.9 on its own
   (``docs/design/nugap_bound.md``). A seed is one noise realisation shared by all 133
   processes, so one seed's ratio moves every process together (0.69-1.54 of the
   process's own median over 20 seeds). The variance part is calibrated per process where
   the residual is white (Monte Carlo over 20 noise seeds: predicted standard errors
   0.94-1.44x the empirical spread, coverage 89-100 %). What the structure term cannot
   see: structure errors with a white residual (P3, P5 fitted by an SOTD, mostly Rel2Ch0)
   and the model-choice spread where the free and the critically damped SOTD alternate
   over the seeds (P7 86-88).

For a model whose structure the chosen model shows to be too poor (the FOTD of a second
order process) the caller adds, by the triangle inequality of the chordal metric, the
nu-gap to the chosen model plus the chosen model's bound (see ``identify``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.fft import next_fast_len

from .fit import FitResult, Projection
from .initial import NUMERATOR, ORDER
from .metrics import characteristic_frequencies, chordal
from .models import Model

LEVEL = 0.95
SAMPLES = 64
GRID = 300
STRUCTURE = 1.0  # calibrated on the batch, seed 1; checked on seeds 0, 2 (module doc)
Z_WHITE = 1.0  # f counts as white up to 1 + Z_WHITE standard errors of its estimate
METHOD = ("linearised covariance (Jacobian of the exact ZOH simulation, one pole parameter "
          "for a critically damped SOTD, inflated by the residual's long-run variance factor "
          "f), 95 % quantile of the chordal nu-gap of "
          f"64 sampled models to the estimate, plus {STRUCTURE:g} max(0, 1 - (1 + tau)/f) s "
          "for unmodelled dynamics (tau: the standard error of f for a white residual, "
          "s = 2 max_w |P|/(1 + |P|^2): the chordal size of a relative model error)")


@dataclass
class Uncertainty:
    names: list[str]
    theta: np.ndarray
    cov: np.ndarray
    inflation: float
    samples: int = 0  # N, the residual's length (the standard error of ``inflation``)

    def param_std(self) -> dict[str, float]:
        sd = np.sqrt(np.maximum(np.diag(self.cov), 0.0))
        return {n: float(s) for n, s in zip(self.names, sd, strict=True)}


def _names(kind: str, proj: Projection) -> list[str]:
    a = [f"a{i}" for i in reversed(range(proj.n))]
    b = [f"b{i}" for i in reversed(range(NUMERATOR[kind]))]
    lin = [*b] + (["offset"] if proj.fixed_offset is None else [])
    if proj.drift:
        lin.append("drift")
    if proj.initial_state:
        lin += [f"x0_{i}" for i in range(proj.n)]
    return [*a, "L", *lin]


def long_run_factor(r: np.ndarray) -> float:
    """1 + 2 sum_k (1 - k/K) rho_k (Bartlett), >= 1: how many samples count as one."""
    r = r - r.mean()
    N = r.size
    K = bartlett_lags(N)
    # zero padding to N + K + 1 keeps lags 0..K free of circular wrap-around (exactly the
    # linear autocorrelation there); a fast FFT length instead of 2 N (speed)
    nfft = next_fast_len(N + K + 1, real=True)
    f = np.fft.rfft(r, nfft)
    acf = np.fft.irfft(f.real**2 + f.imag**2, nfft)[: K + 1]
    if acf[0] <= 0:
        return 1.0
    rho = acf[1:] / acf[0]
    w = 1.0 - np.arange(1, K + 1) / (K + 1)
    return float(max(1.0, 1.0 + 2.0 * np.sum(w * rho)))


def jacobian(fit: FitResult, t: np.ndarray, u: np.ndarray, y: np.ndarray,
             h: float) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """(names, theta, J, r) at the optimum of ``fit``: J (N x p) the derivative of the
    simulated output with respect to every estimated parameter (module doc, step 1), r the
    residual."""
    proj = Projection(fit.model.kind, t, u, y, h, fit.drift_used, fit.initial_state_used,
                      fit.fixed_offset)
    a, L = np.asarray(fit.a, dtype=float), float(fit.L)
    X0 = proj.design(a, L).copy()
    theta, r = proj._project(X0)  # proj.solve(a, L) without designing X0 twice
    base = theta @ X0
    cols = []
    duration = max(float(t[-1] - t[0]), h)
    # a[j] is the coefficient of s^(n-1-j), in units of s^-(j+1)
    floors = [1e-3 / duration, 1e-6 / duration**2, 1e-9 / duration**3][: a.size]
    for j in range(a.size):
        step = 1e-5 * max(abs(a[j]), floors[j])
        ap = a.copy()
        ap[j] += step
        cols.append((theta @ proj.design(ap, L) - base) / step)
    dl = 1e-3 * h
    lo, hi = max(L - dl, 0.0), L + dl
    cols.append((theta @ proj.design(a, hi) - theta @ proj.design(a, lo)) / (hi - lo))
    J = np.column_stack([*cols, *X0])
    full = np.concatenate((a, [L], theta))
    return _names(fit.model.kind, proj), full, J, np.asarray(r, dtype=float)


def critically_damped(kind: str, a: np.ndarray) -> bool:
    """An SOTD with a double real pole, a1^2 = 4 a0 to rounding: the critically damped
    fit (``identify.overdamped_sotd``, a = (2/T, 1/T^2)), which estimates one pole
    parameter, not two (a free fit lands there with probability zero)."""
    if kind != "sotd" or len(a) != 2:
        return False
    a1, a0 = float(a[0]), float(a[1])
    return bool(a0 > 0 and abs(a1 * a1 - 4.0 * a0) <= 1e-9 * 4.0 * a0)


def _double_pole(J: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J_r, M): the Jacobian in the double pole's own parameter p = a1/2 (a = (2p, p^2):
    dy/dp = 2 dy/da1 + 2p dy/da0) and the map M (p x p_r) from the reduced parameters to
    the full ones, Cov_full = M Cov_r M^T (linearised)."""
    p = 0.5 * float(a[0])
    Jr = np.column_stack((2.0 * J[:, 0] + 2.0 * p * J[:, 1], J[:, 2:]))
    M = np.zeros((J.shape[1], Jr.shape[1]))
    M[0, 0], M[1, 0] = 2.0, 2.0 * p
    M[2:, 1:] = np.eye(J.shape[1] - 2)
    return Jr, M


def bartlett_lags(samples: int) -> int:
    """K = 4 sqrt N lags (at most N - 1): the Bartlett window of :func:`long_run_factor`."""
    return int(min(samples - 1, max(1, 4 * np.sqrt(samples))))


def covariance(fit: FitResult, t: np.ndarray, u: np.ndarray, y: np.ndarray,
               h: float, inflate: bool = True) -> Uncertainty:
    """Linearised covariance of all parameters of ``fit`` (see module doc, steps 1-2):
    s^2 (J^T J)^-1 times the residual's long-run variance factor f (``inflate``, the
    product's; without it the plain covariance).  A critically damped SOTD is linearised in
    its one pole parameter (step 1).  The reported ``inflation`` is f in either case (the
    structure term's input)."""
    names, full, J, r = jacobian(fit, t, u, y, h)
    M = None
    if critically_damped(fit.model.kind, fit.a):
        J, M = _double_pole(J, np.asarray(fit.a, dtype=float))
    N, p = J.shape
    scale = np.sqrt(np.add.reduce(J * J, axis=0))  # np.linalg.norm(J, axis=0), no copy
    scale[scale == 0] = 1.0
    Js = J / scale
    inv = np.linalg.pinv(Js.T @ Js, rcond=1e-12)
    infl = long_run_factor(r)
    cov = inv * (float(r @ r) / max(N - p, 1)) * (infl if inflate else 1.0)
    cov = 0.5 * (cov + cov.T) / np.outer(scale, scale)
    if M is not None:
        cov = M @ cov @ M.T
    return Uncertainty(names, full, cov, infl, int(N))


def white_factor_se(samples: int) -> float:
    """The standard error of the Bartlett long-run variance factor of a white residual of
    ``samples`` samples: var f = (4/3) (K/N) f^2 with K = 4 sqrt N (Andrews 1991;
    Priestley), i.e. sd = sqrt(16/3) N^(-1/4) at f = 1 (0.25 at N = 7,000; inf below 2
    samples).  The one home of this formula: the bound's white tolerance and the offset
    rule's colour limit (``identify.colour_limit``) are multiples of it."""
    if samples <= 1:
        return float("inf")
    return float(np.sqrt(16.0 / 3.0) * samples ** -0.25)


def white_tolerance(samples: int) -> float:
    """``Z_WHITE`` standard errors (:func:`white_factor_se`) of a white residual's long-run
    variance factor: an estimate below 1 + this is not evidence of a coloured residual."""
    return float(Z_WHITE * white_factor_se(samples))


def _grid(nominal: Model) -> np.ndarray:
    lo, hi = characteristic_frequencies(nominal)
    return np.concatenate(([0.0], np.geomspace(lo, hi, GRID)))  # w = 0: the static gains


def chordal_scale(nominal: Model) -> float:
    """2 max_w |P|/(1 + |P|^2) in (0, 1]: the chordal distance of a relative model error
    d is at most about d |P|/(1 + |P|^2), so this is the chordal size of a 100 % relative
    error of the model in its own units (1 wherever |P| crosses 1, e.g. every model with a
    static gain >= 1; 0.078 for the double tank's 0.039 m/V).  Cached per model (the
    bound, its reported inputs and the certainty ask for it; a model with unhashable
    coefficients is computed afresh)."""
    try:
        return _chordal_scale_cached(nominal)
    except TypeError:
        return _chordal_scale(nominal)


@lru_cache(maxsize=64)
def _chordal_scale_cached(nominal: Model) -> float:
    return _chordal_scale(nominal)


def _chordal_scale(nominal: Model) -> float:
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        m = np.abs(nominal.freqresp(_grid(nominal)))
        k = np.where(np.isfinite(m), m / (1.0 + m * m), 0.0)
    return float(min(1.0, max(2.0 * float(np.max(k)), 1e-12)))


def _model(kind: str, n: int, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    a = np.maximum(v[:n], 0.0)
    L = max(float(v[n]), 0.0)
    nb = NUMERATOR[kind]
    return a, v[n + 1:n + 1 + nb], L


def parameter_draws(kind: str, unc: Uncertainty, samples: int = SAMPLES, seed: int = 0,
                    scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, L, b): ``samples`` parameter vectors of the ``kind`` structure drawn from
    N(theta, scale^2 Cov) (step 3; poles and delay clamped at 0), as arrays of shape
    (samples, n), (samples,), (samples, nb).  The one source of the sampled models: the
    nu-gap bound (:func:`sampled_nugap`, scale 1) and the tuning's certainty
    (:mod:`.tuning_certainty`) draw the same models for the same seed."""
    n = ORDER[kind]
    k = n + 1 + NUMERATOR[kind]
    mean = unc.theta[:k]
    C = unc.cov[:k, :k]
    C = 0.5 * (C + C.T)
    ev, V = np.linalg.eigh(C)
    root = V * np.sqrt(np.maximum(ev, 0.0))
    rng = np.random.default_rng(seed)
    draws = mean + float(scale) * (rng.standard_normal((samples, k)) @ root.T)
    return (np.maximum(draws[:, :n], 0.0), np.maximum(draws[:, n], 0.0),
            np.asarray(draws[:, n + 1:]))


def sampled_nugap(kind: str, unc: Uncertainty, nominal: Model, seed: int = 0,
                  samples: int = SAMPLES, level: float = LEVEL) -> float:
    """The ``level`` quantile of the chordal nu-gap of sampled models to ``nominal``."""
    n = ORDER[kind]
    nb = NUMERATOR[kind]
    a, L, b = parameter_draws(kind, unc, samples, seed)
    w = _grid(nominal)
    P0 = nominal.freqresp(w)
    # w = 0 (the static gains, where an integrator is infinite) in the plain form, the
    # rest in real arithmetic
    sup0 = _sup_chordal_complex(n, nb, a, L, b, w[:1], P0[:1])
    sup = np.maximum(sup0, _sup_chordal_real(n, nb, a, L, b, w[1:], P0[1:]))
    return float(np.quantile(sup, level))


def _sup_chordal_complex(n: int, nb: int, a: np.ndarray, L: np.ndarray, b: np.ndarray,
                         w: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """min(1, max_w kappa(P_i(jw), P0(jw))) of the sampled models i (rows of a, L, b) in
    complex arithmetic with :func:`.metrics.chordal` (inf- and NaN-safe): the plain form,
    and the fallback of :func:`_sup_chordal_real` for rows it cannot do."""
    s = 1j * w
    den = s[None, :] ** n + sum(a[:, i, None] * s[None, :] ** (n - 1 - i) for i in range(n))
    num = sum(b[:, i, None] * s[None, :] ** (nb - 1 - i) for i in range(nb))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        P = num / den * np.exp(-s[None, :] * L[:, None])
    kap = chordal(P, np.broadcast_to(P0, P.shape))
    return np.asarray(np.minimum(kap.max(axis=1), 1.0))


def _sup_chordal_real(n: int, nb: int, a: np.ndarray, L: np.ndarray, b: np.ndarray,
                      w: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """:func:`_sup_chordal_complex` in real arithmetic (speed; equal to rounding):
    with P = N e^{-jwL} / D, kappa^2 = |N e^{-jwL} - P0 D|^2 / ((|D|^2 + |N|^2)
    (1 + |P0|^2)), one cos and one sin of w L per point, no complex division, so a pole at
    w = 0 (D = 0) needs no special case.  Rows with a non-finite intermediate (an
    integrating nominal at w = 0, overflowing draws) go through the complex form."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        w2 = w * w
        if n == 1:  # D = a0 + jw
            Dr = np.broadcast_to(a[:, 0, None], (a.shape[0], w.size))
            Di = np.broadcast_to(w, Dr.shape)
        elif n == 2:  # D = a0 - w^2 + j a1 w
            Dr = a[:, 1, None] - w2
            Di = a[:, 0, None] * w
        else:  # n = 3: D = a0 - a2 w^2 + j (a1 w - w^3)
            Dr = a[:, 2, None] - a[:, 0, None] * w2
            Di = (a[:, 1, None] - w2) * w
        Nr = np.broadcast_to(b[:, -1, None], Dr.shape)  # N = b0 (+ j b1 w)
        Ni = b[:, 0, None] * w if nb == 2 else None
        wL = L[:, None] * w
        c, sn = np.cos(wL), np.sin(wL)
        # E = N e^{-jwL} = (Nr c + Ni s) + j (Ni c - Nr s)
        Er = Nr * c
        Ei = -(Nr * sn)
        if Ni is not None:
            Er += Ni * sn
            Ei += Ni * c
        P0r, P0i = P0.real, P0.imag
        er = Er - (P0r * Dr - P0i * Di)
        ei = Ei - (P0r * Di + P0i * Dr)
        mag = Dr * Dr + Di * Di + Nr * Nr
        if Ni is not None:
            mag += Ni * Ni
        k2 = (er * er + ei * ei) / (mag * (1.0 + P0r * P0r + P0i * P0i))
        sup = np.minimum(np.sqrt(k2.max(axis=1)), 1.0)
    bad = ~np.isfinite(sup) | ~np.all(np.isfinite(k2), axis=1)
    if np.any(bad):
        sup[bad] = _sup_chordal_complex(n, nb, a[bad], L[bad], b[bad], w, P0)
    return np.asarray(sup)


def structure_term(unc: Uncertainty, nominal: Model, c: float = STRUCTURE) -> float:
    """``c`` max(0, 1 - (1 + tau)/f) s: the unmodelled-dynamics part of the bound (step 4;
    tau = :func:`white_tolerance`, s = :func:`chordal_scale`)."""
    share = max(0.0, 1.0 - (1.0 + white_tolerance(unc.samples)) / unc.inflation)
    return float(c * share * chordal_scale(nominal))


def bound_parts(kind: str, unc: Uncertainty, nominal: Model,
                seed: int = 0) -> tuple[float, float, float]:
    """(bound, variance part, structure part): the reported 95 % bound is
    min(1, the sampled quantile (step 3) + the structure term (step 4)).  Both parts are
    reported so that the calibration over the batch can be checked and redone from a
    result file (``benchmarks/identification_calibration.py``)."""
    q = sampled_nugap(kind, unc, nominal, seed)
    st = structure_term(unc, nominal)
    return float(min(1.0, q + st)), q, st


def parts_inputs(unc: Uncertainty, nominal: Model) -> dict[str, float]:
    """The inputs of the structure part besides ``inflation`` (for the result, so that the
    calibration can redo the bound from a result file): ``white_tolerance`` and
    ``chordal_scale``."""
    return {"white_tolerance": white_tolerance(unc.samples),
            "chordal_scale": chordal_scale(nominal)}


def nugap_bound(kind: str, unc: Uncertainty, nominal: Model, seed: int = 0) -> float:
    """The reported 95 % bound: the sampled quantile (variance) plus the structure term
    (:func:`structure_term`, module doc step 4)."""
    return bound_parts(kind, unc, nominal, seed)[0]


__all__ = ["LEVEL", "SAMPLES", "GRID", "STRUCTURE", "Z_WHITE", "METHOD",
           "Uncertainty", "long_run_factor", "jacobian", "critically_damped", "bartlett_lags",
           "covariance", "white_factor_se", "white_tolerance",
           "chordal_scale", "parts_inputs", "parameter_draws", "sampled_nugap",
           "structure_term", "bound_parts", "nugap_bound"]
