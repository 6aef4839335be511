"""The loop-performance indices of the audit, each from an established method.

All take numpy arrays sampled at ``h`` seconds (error ``e = SP - PV``, ``pv``, ``cv``) and
return plain floats or small dicts, JSON-ready. See docs/AUDIT.md for the engineer's view.

- :func:`noise_sigma`: the measurement noise from the one-step difference of the PV.
- :func:`saturation`: the share of time the CV sits at a limit, and the episodes.
- :func:`oscillation`: the regularity test of Thornhill, Huang & Zhang (2003) on the error's
  autocorrelation (period, strength, decay) and Hägglund's (1995) load-disturbance
  detector (IAE between zero crossings above ``2 a / ω``), with the episodes it found.
- :func:`horch`: Horch's (1999) cross-correlation test: the CV-PV cross-correlation of an
  oscillating loop is odd (stiction) or even (tuning, external disturbance).
- :func:`distortion`: the power at the second and third harmonic relative to the
  fundamental of the PV's oscillation: a linear loop (tuning, a sinusoidal load) has none,
  a sticky valve's limit cycle does (the same non-linearity that Choudhury's bicoherence
  test looks for, measured on the oscillation's own harmonics).
- :func:`cv_shape`: He et al.'s (2007) stiction test: the CV's half cycles fitted by a
  triangle and by a sine.
- :func:`idle_index`: Hägglund's (1999) idle index from the signs of the filtered CV and
  PV increments where they move.
- :func:`stickband`: the share of the record where the CV travels while the PV stands
  still, the flat stretches of Choudhury et al.'s PV-OP plot (the valve's stickband).
- :func:`harris_index`: the Harris (1989) minimum-variance index from an AR model of the
  error and the loop's delay in samples.
- :func:`fit_pi`: the PI ``u = K (e + (1/Ti) ∫e dt) + u0`` regressed on the record (the
  controller in use, when it is not given).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..lfilter import lfilter


def noise_sigma(pv: np.ndarray) -> float:
    """σ of white measurement noise: std of the one-step difference over √2 (a slow
    process barely moves in one sample; the product's variance estimator does the same)."""
    d = np.diff(pv)
    return float(np.std(d) / np.sqrt(2.0)) if d.size else 0.0


def runs(mask: np.ndarray, min_len: int = 1) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in ``mask`` at least ``min_len`` long."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    pairs = edges.reshape(-1, 2)
    return [(int(a), int(b)) for a, b in pairs if b - a >= min_len]


def saturation(cv: np.ndarray, lo: float, hi: float, h: float) -> dict[str, Any]:
    """The share of samples with the CV within 0.5 % of its span of a limit; the episodes
    of at least 30 s at a limit (sample index ranges) and at which limit most of the time."""
    tol = 0.005 * (hi - lo)
    at_hi = cv >= hi - tol
    at_lo = cv <= lo + tol
    share = float(np.mean(at_hi | at_lo)) if cv.size else 0.0
    episodes = runs(at_hi | at_lo, max(1, int(30.0 / h)))
    return {"share": share, "share_high": float(np.mean(at_hi)) if cv.size else 0.0,
            "share_low": float(np.mean(at_lo)) if cv.size else 0.0, "episodes": episodes}


def fft_size(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= n: a length the FFT is fast at (a correlation over lags
    up to m of n samples needs n + m to be free of wrap-around)."""
    best = 1 << max(0, n - 1).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def autocorrelation(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Biased sample autocorrelation r(0..max_lag) of x (mean removed), via the FFT."""
    x = x - x.mean()
    n = x.size
    size = fft_size(n + max_lag)
    f = np.fft.rfft(x, size)
    acf = np.fft.irfft(f * np.conj(f), size)[: max_lag + 1]
    return acf / acf[0] if acf[0] > 0 else np.zeros(max_lag + 1)


def crosscorrelation(x: np.ndarray, y: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised cross-correlation r_xy(k) = E[x(t) y(t+k)] for k = -max_lag..max_lag."""
    x = x - x.mean()
    y = y - y.mean()
    n = x.size
    size = fft_size(n + max_lag)
    c = np.fft.irfft(np.conj(np.fft.rfft(x, size)) * np.fft.rfft(y, size), size)
    scale = np.sqrt(float(x @ x) * float(y @ y)) or 1.0
    return np.concatenate((c[-max_lag:], c[: max_lag + 1])) / scale


def _acf_crossings(r: np.ndarray) -> np.ndarray:
    """Fractional lags where the ACF crosses zero (linear interpolation)."""
    s = np.signbit(r)
    k = np.flatnonzero(s[1:] != s[:-1])
    return k + r[k] / (r[k] - r[k + 1])


def oscillation(e: np.ndarray, h: float, omega: float | None = None,
                amplitude: float | None = None, smooth: float = 1.0) -> dict[str, Any]:
    """Is the error oscillating, at which period, how regularly, how strongly, decaying?

    Thornhill et al. (2003): the zero crossings of the error's autocorrelation give the
    period T_p (twice the spacing of crossings) and the regularity r = mean T_p / (3 σ T_p)
    over up to 10 crossings (r > 1: a regular oscillation), on the error low-passed with the
    time constant ``smooth`` (samples; about Ti/10) so that measurement noise does not make
    crossings of its own. ``strength``: the ACF at its first peak
    after the first crossing (1: a pure sinusoid); ``decay``: the ratio of its second peak
    to the first (1: sustained; a damped mode of the loop decays). ``half_time``: the lag
    (s) where the ACF first falls below 0.5, the error's correlation time (a loop that
    leaves its error alone for long compared with Ti is sluggish).

    Hägglund (1995): every half cycle of the error with IAE above ``2 a / ω`` is a load
    event; ``a`` (acceptable amplitude) defaults to 3 noise σ and ω to 2π/T_p. ``events``:
    their count per hour; ``episodes``: the index ranges of runs of events.
    """
    n = e.size
    out: dict[str, Any] = {"period": None, "regularity": 0.0, "strength": 0.0,
                           "decay": 0.0, "half_time": 0.0, "events_per_hour": 0.0,
                           "episodes": []}
    if n < 50:
        return out
    max_lag = min(n // 3, 20000)
    r = autocorrelation(lowpass(e, smooth) if smooth > 1 else e, max_lag)
    below = np.flatnonzero(r < 0.5)
    out["half_time"] = float((below[0] if below.size else r.size) * h)
    if r.size < 3 or r[1] <= 0:
        return out
    z = _acf_crossings(r[1:]) + 1
    if z.size >= 3:
        half = np.diff(z[:11])
        periods = half[:-1] + half[1:]
        tp = float(np.mean(periods))
        sd = float(np.std(periods))
        out["regularity"] = float(tp / (3 * sd)) if sd > 0 else 10.0
        out["regularity"] = min(out["regularity"], 10.0)
        out["period"] = tp * h
        seg1 = r[int(np.ceil(z[1])): int(z[2]) + 1]
        out["strength"] = float(seg1.max()) if seg1.size else 0.0
        if z.size >= 5:
            seg2 = r[int(np.ceil(z[3])): int(z[4]) + 1]
            if seg2.size and out["strength"] > 0:
                out["decay"] = float(max(seg2.max(), 0.0) / out["strength"])
    w = omega or (2 * np.pi / out["period"] if out["period"] else None)
    a = amplitude if amplitude is not None else 3.0 * noise_sigma(e)
    if w and a > 0:
        out.update(_haegglund(e, h, 2.0 * a / w))
    return out


def _haegglund(e: np.ndarray, h: float, iae_limit: float) -> dict[str, Any]:
    """Hägglund's detector: half cycles (between zero crossings of e) with IAE > limit."""
    s = np.signbit(e)
    cross = np.concatenate(([0], np.flatnonzero(s[1:] != s[:-1]) + 1, [e.size]))
    iae = np.add.reduceat(np.abs(e), cross[:-1]) * h
    big = iae > iae_limit
    hours = e.size * h / 3600.0
    episodes: list[tuple[int, int]] = []
    # an episode: at least 4 consecutive big half cycles (two periods of oscillation)
    for a, b in runs(big, 4):
        episodes.append((int(cross[a]), int(cross[b])))
    return {"events_per_hour": float(big.sum() / hours) if hours > 0 else 0.0,
            "iae_limit": float(iae_limit), "episodes": episodes}


def bandpass(x: np.ndarray, period_samples: float) -> np.ndarray:
    """x with the slow trend (a moving mean over 2 periods) removed: the oscillation."""
    w = max(3, int(round(2 * period_samples)))
    if x.size <= w:
        return x - x.mean()
    c = np.cumsum(np.concatenate(([0.0], x)))
    trend = (c[w:] - c[:-w]) / w
    pad_l = w // 2
    trend = np.concatenate((np.full(pad_l, trend[0]), trend,
                            np.full(x.size - trend.size - pad_l, trend[-1])))
    return x - trend


def horch(cv: np.ndarray, pv: np.ndarray, period_samples: float) -> dict[str, float]:
    """Horch's test: zero crossings τ_l < 0 < τ_r of the CV-PV cross-correlation nearest
    lag 0; ``oddness`` = |τ_r + τ_l| / (τ_r - τ_l): 0 for an even function, 1 for odd.
    ``r0``: the cross-correlation at lag 0 (negative for a loop in feedback)."""
    max_lag = max(3, int(period_samples))
    u = bandpass(cv, period_samples)
    y = bandpass(pv, period_samples)
    c = crosscorrelation(u, y, max_lag)
    mid = max_lag
    s = np.signbit(c)
    k = np.flatnonzero(s[1:] != s[:-1])
    if k.size == 0:
        return {"oddness": 0.0, "r0": float(c[mid])}
    lags = k + c[k] / (c[k] - c[k + 1]) - mid
    left = lags[lags < 0]
    right = lags[lags >= 0]
    if left.size == 0 or right.size == 0:
        return {"oddness": 1.0, "r0": float(c[mid])}
    tl, tr = float(left.max()), float(right.min())
    return {"oddness": float(abs(tr + tl) / (tr - tl)) if tr > tl else 0.0,
            "r0": float(c[mid])}


def distortion(pv: np.ndarray, period_samples: float) -> float:
    """(P₂ + P₃) / P₁: the power at the 2nd and 3rd harmonic of the oscillation over the
    fundamental's, each above the spectrum's background (Welch, 8 periods a segment)."""
    from scipy.signal import welch

    x = bandpass(pv, period_samples)
    nper = int(min(x.size, max(64, 8 * period_samples)))
    if x.size < 3 * period_samples or nper < 16:
        return 0.0
    f, p = welch(x, nperseg=nper, detrend="linear")
    f0 = 1.0 / period_samples
    df = f[1] - f[0]

    def band(fc: float) -> float:
        sel = np.abs(f - fc) <= max(1.5 * df, 0.08 * fc)
        return float(p[sel].sum()) if sel.any() else 0.0

    def background(fc: float) -> float:
        sel = (np.abs(f - fc) > max(1.5 * df, 0.08 * fc)) & (np.abs(f - fc) <= 0.45 * f0)
        width = np.sum(np.abs(f - fc) <= max(1.5 * df, 0.08 * fc))
        return float(np.median(p[sel]) * width) if sel.any() else 0.0

    # the fundamental: the spectral peak within ±30 % of 1/T_p
    near = (f > 0.7 * f0) & (f < 1.3 * f0)
    if not near.any():
        return 0.0
    f1 = float(f[near][np.argmax(p[near])])
    p1 = band(f1) - background(f1)
    if p1 <= 0:
        return 0.0
    harm = sum(max(band(k * f1) - background(k * f1), 0.0) for k in (2, 3)
               if k * f1 < f[-1])
    return float(harm / p1)


def shape(e: np.ndarray, sigma: float, smooth: float, min_samples: int = 8
          ) -> dict[str, Any]:
    """Hägglund's (2011) shape analysis: each half cycle of the (low-passed) error between
    zero crossings whose peak exceeds 4 σ of the filtered noise and half the error's
    standard deviation is fitted by a half sine, a triangle (its
    peak where the samples peak) and a square (a constant), by least squares. A sticky
    valve makes triangles (slow loops) or squares (fast ones), a linear loop sines.
    ``nonsine``: the share of those half cycles a triangle or a square fits better than
    the sine by 10 % of its residual; ``half_cycles``: how many were judged;
    ``coverage``: the share of the record they span (a limit cycle spans all of it, the
    responses to sporadic loads only parts)."""
    x = lowpass(e, smooth) if smooth > 1 else e
    x = x - np.mean(x)
    a = float(np.exp(-1.0 / smooth)) if smooth > 1 else 0.0
    floor = max(4 * sigma * np.sqrt((1 - a) / (1 + a)), 0.5 * float(np.std(x)))
    s = np.signbit(x)
    cross = np.flatnonzero(s[1:] != s[:-1]) + 1
    judged = better = covered = 0
    ax = np.abs(x[: cross[-1]]) if cross.size > 1 else x[:0]
    peak = np.maximum.reduceat(ax, cross[:-1]) if cross.size > 1 else ax
    big = np.flatnonzero((np.diff(cross) >= min_samples) & (peak >= floor))
    for a, b in zip(cross[big], cross[big + 1], strict=True):
        n = b - a
        seg = np.abs(x[a:b])
        tt = (np.arange(n) + 0.5) / n
        k = int(np.argmax(seg))
        tp = (k + 0.5) / n
        tri = np.where(tt <= tp, tt / tp, (1 - tt) / max(1 - tp, 1e-9))
        best_other = min(_ls_residual(seg, tri), _ls_residual(seg, np.ones(n)))
        judged += 1
        covered += n
        better += best_other < 0.9 * _ls_residual(seg, np.sin(np.pi * tt))
    return {"nonsine": float(better / judged) if judged else 0.0, "half_cycles": judged,
            "coverage": float(covered / x.size) if x.size else 0.0}


def cv_shape(cv: np.ndarray, period_samples: float, smooth: float, floor: float,
             min_samples: int = 8) -> dict[str, Any]:
    """He et al.'s (2007) curve-fitting stiction test on the controller output: each half
    cycle of the CV's oscillation (the CV with its trend over 2 periods removed, low-passed
    with ``smooth`` samples, between zero crossings) whose peak exceeds ``floor`` (the CV's
    noise) is fitted by a half sine and by a triangle (its peak where the samples peak).
    A sticky valve's cycle makes the CV a triangle (the integral of a square-ish error),
    a linear loop's oscillation (tuning, an external sinusoid) a sine. ``si``: the median
    over the half cycles of MSE_sine / (MSE_sine + MSE_triangle) (He et al.: above 0.6
    stiction, below 0.4 none); ``half_cycles``: how many were judged; ``coverage``: the
    share of the record they span."""
    x = bandpass(cv, period_samples)
    x = lowpass(x, smooth) if smooth > 1 else x
    s = np.signbit(x)
    cross = np.flatnonzero(s[1:] != s[:-1]) + 1
    sis: list[float] = []
    covered = 0
    for a, b in zip(cross[:-1], cross[1:], strict=False):
        n = b - a
        seg = np.abs(x[a:b])
        if n < min_samples or seg.max() < floor:
            continue
        tt = (np.arange(n) + 0.5) / n
        tp = (int(np.argmax(seg)) + 0.5) / n
        tri = np.where(tt <= tp, tt / tp, (1 - tt) / max(1 - tp, 1e-9))
        r_sin = _ls_residual(seg, np.sin(np.pi * tt))
        r_tri = _ls_residual(seg, tri)
        sis.append(r_sin / (r_sin + r_tri) if r_sin + r_tri > 0 else 0.5)
        covered += n
    return {"si": float(np.median(sis)) if sis else 0.5, "half_cycles": len(sis),
            "coverage": float(covered / x.size) if x.size else 0.0}


def _ls_residual(x: np.ndarray, basis: np.ndarray) -> float:
    """Residual sum of squares of x against c · basis (c by least squares)."""
    c = float(x @ basis) / float(basis @ basis)
    r = x - c * basis
    return float(r @ r)


def lowpass(x: np.ndarray, tf_samples: float) -> np.ndarray:
    """First-order low-pass with time constant ``tf_samples`` (exact for a held input)."""
    a = float(np.exp(-1.0 / max(tf_samples, 1e-9)))
    b, den, zi = np.array([1 - a]), np.array([1, -a]), np.array([a * x[0]])
    return np.asarray(lfilter(b, den, x, zi=zi)[0])


def increment_noise(sigma: float, m: int) -> float:
    """The standard deviation white measurement noise of ``sigma`` gives an increment over
    ``m`` samples of its :func:`lowpass` (time constant ``m``): σ sqrt(2 (1-a)/(1+a)),
    a = exp(-1/m) (the yardstick a PV's move must exceed)."""
    a = np.exp(-1.0 / m)
    return float(sigma * np.sqrt(2 * (1 - a) / (1 + a)))


def idle_index(cv: np.ndarray, pv: np.ndarray, sigma: float, scale_samples: float,
               active: np.ndarray | None = None) -> dict[str, float]:
    """Hägglund's idle index I = (t_pos - t_neg)/(t_pos + t_neg) of the filtered
    increments of CV and PV (filter and increment over ``scale_samples``, about Ti/4),
    counted where both move by more than their noise (``active``: also required True).
    ``active_share``: the share of the record that counted."""
    m = max(1, int(round(scale_samples)))
    yf = lowpass(pv, m)
    uf = lowpass(cv, m)
    dy = yf[m:] - yf[:-m]
    du = uf[m:] - uf[:-m]
    if dy.size == 0:
        return {"idle": 0.0, "active_share": 0.0}
    y_noise = increment_noise(sigma, m)
    u_noise = float(np.std(np.diff(uf))) * np.sqrt(m) + 1e-12
    move = (np.abs(dy) > 4 * y_noise) & (np.abs(du) > 2 * u_noise)
    if active is not None:
        move &= active[m:]
    prod = dy * du
    pos = float(np.sum(move & (prod > 0)))
    neg = float(np.sum(move & (prod < 0)))
    if pos + neg == 0:
        return {"idle": 0.0, "active_share": 0.0}
    return {"idle": (pos - neg) / (pos + neg), "active_share": (pos + neg) / dy.size}


def stickband(cv: np.ndarray, pv: np.ndarray, sigma: float, K: float,
              scale_samples: float, cv_factor: float = 4.0, pv_factor: float = 2.0
              ) -> dict[str, float]:
    """The share of the record where the CV travels and the PV stands still: the flat
    stretches of the PV-OP plot (Choudhury, Shah & Thornhill 2008: a sticky valve's
    cycle in that plot has horizontal segments, the controller output crossing the
    stickband while the valve, and so the PV, does not move). CV and PV are low-passed
    and differenced over ``scale_samples`` (about Ti); a stretch counts where the CV's
    increment exceeds ``cv_factor`` times and the PV's stays within ``pv_factor`` times
    what the measurement noise alone gives them (the CV's noise is K times the PV's,
    the P action's). Through an ideal valve the CV moves the PV within about Ti, or
    answers a load that moves it: both move together; a stuck valve's integral ramp is
    the CV moving alone."""
    m = max(2, int(round(scale_samples)))
    if pv.size <= m:
        return {"share": 0.0}
    dy = lowpass(pv, m)
    du = lowpass(cv, m)
    dy = dy[m:] - dy[:-m]
    du = du[m:] - du[:-m]
    y_noise = increment_noise(sigma, m)
    u_noise = abs(K) * y_noise
    flat = (np.abs(du) > cv_factor * u_noise) & (np.abs(dy) < pv_factor * y_noise)
    return {"share": float(np.mean(flat))}


def harris_index(e: np.ndarray, delay_samples: int, order: int = 25,
                 max_samples: int = 20000) -> float:
    """η = σ²_mv / σ²_e from an AR(``order``) model of the error (Yule-Walker, Levinson:
    no large matrix): the minimum variance is the innovation variance times the sum of
    the first d squared impulse response coefficients of 1/A (d = the delay in samples).
    1: nothing better possible."""
    from scipy.linalg import solve_toeplitz

    x = e[-max_samples:] - np.mean(e[-max_samples:])
    n = x.size
    var = float(x @ x) / n if n else 0.0
    if n < 4 * order or var == 0.0:
        return float("nan")
    r = autocorrelation(x, order) * var
    try:
        coef = solve_toeplitz(r[:order], r[1: order + 1])
    except np.linalg.LinAlgError:
        return float("nan")
    s2 = float(r[0] - coef @ r[1: order + 1])
    d = max(1, int(delay_samples))
    impulse = np.zeros(d)
    impulse[0] = 1.0
    psi = lfilter(np.ones(1), np.concatenate(([1.0], -coef)), impulse)
    return float(min(1.0, max(s2, 0.0) * float(psi @ psi) / var))


def delay_estimate(cv: np.ndarray, pv: np.ndarray, max_lag: int, sign: float = 1.0) -> int:
    """The loop's delay in samples: the first lag from 2 on where the cross-correlation of
    the CV's and PV's increments, signed like the process gain (``sign``), reaches 30 % of
    its peak over 2..max_lag (lags 0 and 1 carry the controller's own reaction to the
    measurement noise). 1 when nothing stands out."""
    du, dy = np.diff(cv), np.diff(pv)
    if du.size < 2 * max_lag or not np.any(du):
        return 1
    c = sign * crosscorrelation(du, dy, max_lag)[max_lag:]
    c[:2] = 0.0
    k = int(np.argmax(c))
    if c[k] <= 3.0 / np.sqrt(du.size):
        return 1
    hit = np.flatnonzero(c[: k + 1] >= 0.3 * c[k])
    return int(hit[0]) if hit.size else 1


def fit_pi(e: np.ndarray, cv: np.ndarray, h: float, usable: np.ndarray) -> dict[str, Any]:
    """Least squares of cv on [e, h Σe, 1] where ``usable`` (CV off its limits): the PI
    ``u = K e + (K/Ti) ∫e dt + u0``. ``fit``: R² of the regression (near 1: a PI in auto;
    low: manual mode, another structure, or a CV that is not this loop's output)."""
    if np.count_nonzero(usable) < 50:
        return {"K": None, "Ti": None, "fit": 0.0}
    ie = h * np.concatenate(([0.0], np.cumsum(e[:-1])))
    # the integral restarts after a saturated stretch (conditional integration): use the
    # longest usable run, where the sum is continuous
    spans = runs(usable, 50)
    a, b = max(spans, key=lambda ab: ab[1] - ab[0]) if spans else (0, e.size)
    A = np.column_stack([e[a:b], ie[a:b], np.ones(b - a)])
    coef, *_ = np.linalg.lstsq(A, cv[a:b], rcond=None)
    resid = cv[a:b] - A @ coef
    var = float(np.var(cv[a:b]))
    fit = float(1 - np.var(resid) / var) if var > 0 else 0.0
    K, ki = float(coef[0]), float(coef[1])
    Ti = K / ki if ki != 0 and K != 0 and np.sign(ki) == np.sign(K) else None
    return {"K": K, "Ti": Ti, "fit": fit}


__all__ = ["noise_sigma", "runs", "saturation", "autocorrelation", "crosscorrelation",
           "oscillation", "bandpass", "horch", "distortion", "shape", "cv_shape", "lowpass",
           "increment_noise", "idle_index", "stickband", "harris_index", "delay_estimate",
           "fit_pi"]
