"""Uncertainty of a fitted model: parameter standard errors and a 95 % bound on the nu-gap.

Method ("linearised covariance + sampled nu-gap"):

1. The Jacobian J of the simulated output with respect to every estimated parameter (the
   poles a and the delay L by finite differences of the exact ZOH simulation, the linear
   ones - numerator b, offset, drift, initial state - exactly: their regressors) at the
   optimum.  Cov = s^2 (J^T J)^{-1}, s^2 = RSS / (N - p).
2. The residual is not white when the structure is not exact or the noise is coloured:
   Cov is multiplied by the long-run variance factor 1 + 2 sum_k (1 - k/K) rho_k of the
   residual (Bartlett window, K = 4 sqrt N), i.e. the data are counted as N / factor
   independent samples.  This is what makes the bound honest on short, lag-dominated
   records where the residual is mostly model error.
3. ``SAMPLES`` parameter vectors are drawn from N(theta, Cov) (poles and delay clamped to
   their bounds); the chordal distance of each to the nominal model is evaluated on one
   frequency grid (vectorised), and the 95 % quantile of the sup over the grid is the
   bound: the truth, if the linearisation holds, lies at a nu-gap from the estimate
   distributed like these samples.

4. A residual that is not white (f > 1) is mostly unmodelled dynamics, whose effect on
   the nu-gap lies where the record did not excite the process and no covariance sees it.
   The bound adds ``STRUCTURE`` max(0, 1 - (1 + tau)/f) s:

   * (1 - 1/f) is the share of the residual's low-frequency power beyond white noise;
     tau = ``Z_WHITE`` sqrt(16/3) N^(-1/4) is the standard error of the Bartlett estimate
     of f for a *white* residual (0.50 at N = 450), so an f within its sampling error of
     1 adds nothing (before: every f > 1 added, 0.02 at f = 1.07, twice the median
     variance part);
   * s = :func:`chordal_scale` = 2 max_w |P|/(1 + |P|^2) is the chordal size of a 100 %
     relative model error in the model's own units: 1 wherever |P| crosses 1 (every batch
     process with a static gain >= 1), 0.078 for the double tank's 0.039 m/V, where the
     unscaled term made the bound 0.28 against a true nu-gap of 0.007 (issue 11).

   Calibrated over the batch (``benchmarks/identification_calibration.py``: 133 processes
   x Rel2Ch2 / Rel2Ch0 / Rel3Ch0 x seeds 0, 1, 2, sigma 0.01, 1,197 cases; 2026-12-15 on
   main at 3acc491): on seed 1, among the swept (z, c) whose coverage reaches the 90 %
   target, the smallest median ratio: ``Z_WHITE`` = 2, ``STRUCTURE`` = 0.5 (coverage
   91.2 %, median bound / median true nu-gap 2.66); checked on seeds 0 and 2: 94.0 % /
   4.61 and 93.2 % / 3.86, pooled 92.8 % / 3.56 (the earlier 0.30 (1 - 1/f) on the same
   fits: 96.7 / 5.32, 92.5 / 3.00, 94.5 / 4.03, pooled 94.6 / 3.89).  Coverage is met on
   every seed; the ratio <= 3 is not on seeds 0 and 2 and pooled, and no bound that keeps
   the 95 % variance quantile can meet it there: the oracle max(q, true nu-gap), which
   covers every case, has 4.83 / 4.03, pooled 3.75.  A seed is one noise realisation
   shared by all 133 processes; on seeds 0 and 2 the estimates are simply better than
   their quantile (median true nu-gap 0.0028 / 0.0032 against 0.0047), which no
   statistic of the record can know.  What the structure term cannot see: structure
   errors with a white residual (P3, P5 fitted by an SOTD, mostly Rel2Ch0).  Measured
   (on main at 570b872) and not used: the spread to the competing fits
   that explain the record about as well (SOZTD, the critically damped SOTD): within a BIC
   of 2 it adds < 1 point of coverage, within 10 it adds 2.5-3.5 points at a ratio of
   3.6-6.0; the relative size of the residual's coloured part (sqrt(var r - var(diff r)/2)
   / std yhat, times s) as the structure term: a median 2.4x below the error it should
   cover on the coloured misses, and worse than the f term in coverage and ratio.

   Checked by Monte Carlo (batch process 90, Rel3Ch0, 30 noise seeds): the predicted
   parameter standard errors are within 10 % of the empirical spread and the bound covers
   in 90 % with a median bound 2.0x the median true nu-gap, so the variance part is
   calibrated; its median ratio (a 95 % quantile against a median) is inherently ~2-3.

For a model whose structure the chosen model shows to be too poor (the FOTD of a second
order process) the caller adds, by the triangle inequality of the chordal metric, the
nu-gap to the chosen model plus the chosen model's bound (see ``identify``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.fft import next_fast_len

from .fit import FitResult, Projection
from .metrics import characteristic_frequencies, chordal
from .models import Model

LEVEL = 0.95
SAMPLES = 64
GRID = 300
STRUCTURE = 0.50  # calibrated on the batch, seed 1; checked on seeds 0, 2 (module doc)
Z_WHITE = 2.0  # f counts as white up to 1 + Z_WHITE standard errors of its estimate
METHOD = ("linearised covariance (Jacobian of the exact ZOH simulation, inflated by the "
          "residual's long-run variance factor f), 95 % quantile of the chordal nu-gap of "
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
    a = ["a0"] if proj.n == 1 else ["a1", "a0"]
    b = ["b1", "b0"] if kind == "soztd" else ["b0"]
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
    K = int(min(N - 1, max(1, 4 * np.sqrt(N))))
    # zero padding to N + K + 1 keeps lags 0..K free of circular wrap-around (exactly the
    # linear autocorrelation there); a fast FFT length instead of 2 N (issue 10: speed)
    nfft = next_fast_len(N + K + 1, real=True)
    f = np.fft.rfft(r, nfft)
    acf = np.fft.irfft(f.real**2 + f.imag**2, nfft)[: K + 1]
    if acf[0] <= 0:
        return 1.0
    rho = acf[1:] / acf[0]
    w = 1.0 - np.arange(1, K + 1) / (K + 1)
    return float(max(1.0, 1.0 + 2.0 * np.sum(w * rho)))


def covariance(fit: FitResult, t: np.ndarray, u: np.ndarray, y: np.ndarray,
               h: float) -> Uncertainty:
    """Linearised covariance of all parameters of ``fit`` (see module doc, steps 1-2)."""
    proj = Projection(fit.model.kind, t, u, y, h, fit.drift_used, fit.initial_state_used,
                      fit.fixed_offset)
    a, L = np.asarray(fit.a, dtype=float), float(fit.L)
    theta, r = proj.solve(a, L)
    X0 = proj.design(a, L).copy()
    base = theta @ X0
    cols = []
    duration = max(float(t[-1] - t[0]), h)
    floors = [1e-3 / duration] if a.size == 1 else [1e-3 / duration, 1e-6 / duration**2]
    for j in range(a.size):
        step = 1e-5 * max(abs(a[j]), floors[j])
        ap = a.copy()
        ap[j] += step
        cols.append((theta @ proj.design(ap, L) - base) / step)
    dl = 1e-3 * h
    lo, hi = max(L - dl, 0.0), L + dl
    cols.append((theta @ proj.design(a, hi) - theta @ proj.design(a, lo)) / (hi - lo))
    J = np.column_stack([*cols, *X0])
    N, p = J.shape
    s2 = float(r @ r) / max(N - p, 1)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    cov = np.linalg.pinv(Js.T @ Js, rcond=1e-12) / np.outer(scale, scale)
    infl = long_run_factor(r)
    full = np.concatenate((a, [L], theta))
    return Uncertainty(_names(fit.model.kind, proj), full, cov * s2 * infl, infl, int(N))


def white_tolerance(samples: int) -> float:
    """``Z_WHITE`` standard errors of the Bartlett long-run variance factor of a white
    residual of ``samples`` samples: var f = (4/3) (K/N) f^2 with K = 4 sqrt N (Andrews
    1991; Priestley), i.e. sd = sqrt(16/3) N^(-1/4) at f = 1 (0.50 at N = 450).  An
    estimate below 1 + this is not evidence of a coloured residual."""
    if samples <= 1:
        return float("inf")
    return float(Z_WHITE * np.sqrt(16.0 / 3.0) * samples ** -0.25)


def _grid(nominal: Model) -> np.ndarray:
    lo, hi = characteristic_frequencies(nominal)
    return np.concatenate(([0.0], np.geomspace(lo, hi, GRID)))  # w = 0: the static gains


def chordal_scale(nominal: Model) -> float:
    """2 max_w |P|/(1 + |P|^2) in (0, 1]: the chordal distance of a relative model error
    d is at most about d |P|/(1 + |P|^2), so this is the chordal size of a 100 % relative
    error of the model in its own units (1 wherever |P| crosses 1, e.g. every model with a
    static gain >= 1; 0.078 for the double tank's 0.039 m/V)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        m = np.abs(nominal.freqresp(_grid(nominal)))
        k = np.where(np.isfinite(m), m / (1.0 + m * m), 0.0)
    return float(min(1.0, max(2.0 * float(np.max(k)), 1e-12)))


def _model(kind: str, n: int, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    a = np.maximum(v[:n], 0.0)
    L = max(float(v[n]), 0.0)
    nb = 2 if kind == "soztd" else 1
    return a, v[n + 1:n + 1 + nb], L


def sampled_nugap(kind: str, unc: Uncertainty, nominal: Model, seed: int = 0,
                  samples: int = SAMPLES, level: float = LEVEL) -> float:
    """The ``level`` quantile of the chordal nu-gap of sampled models to ``nominal``."""
    n = 1 if kind == "fotd" else 2
    nb = 2 if kind == "soztd" else 1
    k = n + 1 + nb
    mean = unc.theta[:k]
    C = unc.cov[:k, :k]
    C = 0.5 * (C + C.T)
    ev, V = np.linalg.eigh(C)
    root = V * np.sqrt(np.maximum(ev, 0.0))
    rng = np.random.default_rng(seed)
    draws = mean + rng.standard_normal((samples, k)) @ root.T
    w = _grid(nominal)
    s = 1j * w
    P0 = nominal.freqresp(w)
    a = np.maximum(draws[:, :n], 0.0)
    L = np.maximum(draws[:, n], 0.0)
    b = draws[:, n + 1:]
    den = s[None, :] ** n + sum(a[:, i, None] * s[None, :] ** (n - 1 - i) for i in range(n))
    num = sum(b[:, i, None] * s[None, :] ** (nb - 1 - i) for i in range(nb))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        P = num / den * np.exp(-s[None, :] * L[:, None])
    kap = chordal(P, np.broadcast_to(P0, P.shape))
    sup = np.minimum(kap.max(axis=1), 1.0)
    return float(np.quantile(sup, level))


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


__all__ = ["LEVEL", "SAMPLES", "GRID", "STRUCTURE", "Z_WHITE", "METHOD", "Uncertainty",
           "long_run_factor", "covariance", "white_tolerance", "chordal_scale",
           "parts_inputs", "sampled_nugap", "structure_term", "bound_parts", "nugap_bound"]
