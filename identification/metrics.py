"""Model quality: MSE, fit percent, Bode data, chordal nu-gap and Vinnicombe's nu-gap.

All frequency responses are exact with delays (no Pade).  The paper's "nu-gap" is the
maximum chordal distance sup_w kappa(w); Vinnicombe's nu-gap equals it when the winding
number condition holds and is 1 otherwise (reference section 3).

Sup of kappa: a log grid over the models' characteristic frequencies plus, when the delays
differ, a linear grid of step (2 pi/|L1 - L2|)/32 for the ripple, up to where
|P1| + |P2| (an upper bound of kappa) falls below a quarter of the maximum found; the best
local maxima are then refined together by zooming in on each (:func:`refine_peaks`).

Winding number: g(s) = 1 + P2(-s) P1(s) along the imaginary axis, or along Re s = eps > 0
when either model has imaginary-axis poles (an integrator: the indentation that leaves
them outside the right half-plane).  wno = -Delta arg g / (2 pi) over w from -inf to +inf
(counted as twice the change over [0, inf) by conjugate symmetry); beyond the frequency
where |P1 P2| < 1/2 g stays in the right half-plane and the phase returns to 0 without
winding.  Condition: g != 0 and wno + eta(P1) - eta(P2) - eta0(P2) = 0.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .models import Model

POLE_TOL = 1e-9
MAX_POINTS = 400_000
PEAKS = 8  # the grid's largest local maxima refined
ZOOM_POINTS = 17  # points per bracket and step of the refinement (refine_peaks)
ZOOM_STEPS = 10


def mse(y: np.ndarray, yhat: np.ndarray) -> float:
    return float(np.mean((np.asarray(y) - np.asarray(yhat)) ** 2))


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 (1 - ||y - yhat|| / ||y - mean(y)||) (can be negative)."""
    y = np.asarray(y, dtype=float)
    dev = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(yhat)) / dev)) if dev else 0.0


def _eval(m: Model, s: np.ndarray) -> np.ndarray:
    return np.polyval(m.num, s) / np.polyval(m.den, s) * np.exp(-m.delay * s)


def characteristic_frequencies(*models: Model) -> tuple[float, float]:
    """A frequency range (rad/s) covering every model's poles, zeros and delay.

    Cached per tuple of models (speed: one identification asks for the same
    models' range a dozen times, each a polynomial root finding); models with unhashable
    coefficients (lists, arrays) are computed afresh."""
    try:
        return _characteristic_frequencies_cached(models)
    except TypeError:
        return _characteristic_frequencies(models)


@lru_cache(maxsize=256)
def _characteristic_frequencies_cached(models: tuple[Model, ...]) -> tuple[float, float]:
    return _characteristic_frequencies(models)


def _characteristic_frequencies(models: tuple[Model, ...]) -> tuple[float, float]:
    f = []
    for m in models:
        for r in (*np.roots(m.den), *np.roots(m.num)):
            if abs(r) > POLE_TOL:
                f.append(abs(r))
        if m.delay > 0:
            f.append(1.0 / m.delay)
    if not f:
        f = [1.0]
    return 1e-3 * min(f), 1e3 * max(f)


def bode(m: Model, w: np.ndarray | None = None, points: int = 300) -> dict[str, list[float]]:
    """Magnitude (abs) and continuous phase (degrees, delay included) on a log grid."""
    if w is None:
        lo, hi = characteristic_frequencies(m)
        w = np.geomspace(lo * 10, hi / 10, points)
    P = m.freqresp(w)
    phase = np.unwrap(np.angle(np.polyval(m.num, 1j * w) / np.polyval(m.den, 1j * w)))
    phase = np.degrees(phase - w * m.delay)
    return {"w": [float(v) for v in w], "mag": [float(v) for v in np.abs(P)],
            "phase_deg": [float(v) for v in phase]}


def chordal(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """kappa = |P1 - P2| / (sqrt(1 + |P1|^2) sqrt(1 + |P2|^2)); inf-safe for integrators."""
    P1 = np.asarray(P1, dtype=complex)
    P2 = np.asarray(P2, dtype=complex)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        k = np.abs(P1 - P2) / (np.sqrt(1 + np.abs(P1) ** 2) * np.sqrt(1 + np.abs(P2) ** 2))
        big1, big2 = ~np.isfinite(P1), ~np.isfinite(P2)
        # both infinite: kappa -> |1/P1 - 1/P2| / ... -> 0 ;  one infinite: 1/sqrt(1+|P|^2)
        k = np.where(big1 & big2, 0.0, k)
        k = np.where(big1 & ~big2, 1.0 / np.sqrt(1 + np.abs(P2) ** 2), k)
        k = np.where(big2 & ~big1, 1.0 / np.sqrt(1 + np.abs(P1) ** 2), k)
    return np.nan_to_num(k, nan=0.0)


def _grid(m1: Model, m2: Model, cutoff_level: float | None) -> np.ndarray:
    lo, hi = characteristic_frequencies(m1, m2)
    w = np.geomspace(lo, hi, 3000)
    return _ripple_grid(m1, m2, w, np.abs(m1.freqresp(w)) + np.abs(m2.freqresp(w)),
                        cutoff_level, lo)


def _ripple_grid(m1: Model, m2: Model, w: np.ndarray, mag: np.ndarray,
                 cutoff_level: float | None, lo: float) -> np.ndarray:
    """The log grid ``w`` (where |P1| + |P2| = ``mag``) with, when the delays differ, the
    linear ripple grid up to where ``mag``'s upper envelope falls below the cut."""
    dL = abs(m1.delay - m2.delay)
    if dL > 0:
        env = np.maximum.accumulate(mag[::-1])[::-1]
        level = cutoff_level if cutoff_level is not None else 0.0
        above = np.flatnonzero(env >= level)
        w_cut = w[above[-1]] if above.size else lo
        step = 2 * np.pi / dL / 32
        n = int(min(w_cut / step, MAX_POINTS)) + 1
        w = np.union1d(w, np.linspace(0, w_cut, n)[1:])
    return w


def chordal_nugap(m1: Model, m2: Model) -> tuple[float, float]:
    """sup_w kappa(P1(jw), P2(jw)) and the frequency where it is reached."""
    lo, hi = characteristic_frequencies(m1, m2)
    w_log = np.geomspace(lo, hi, 3000)
    k0 = chordal(m1.freqresp(w_log[:1] * 1e-6), m2.freqresp(w_log[:1] * 1e-6))[0]
    P1, P2 = m1.freqresp(w_log), m2.freqresp(w_log)
    k_log = chordal(P1, P2)
    # the ripple grid cut where kappa cannot exceed a quarter of the max on the log grid
    # (a first estimate; a higher ripple peak only lowers the cut, so the grid covers
    # everything a quarter of the true maximum could reach; the first pass stays on the
    # log grid, since the whole ripple grid can hold up to 400,000 points)
    w = _ripple_grid(m1, m2, w_log, np.abs(P1) + np.abs(P2), 0.25 * max(k_log.max(), k0),
                     lo)
    if w.size == w_log.size:  # no ripple points: the log grid's distances as they are
        k = k_log
    else:  # the log grid's points keep their distances, the ripple points are computed
        # (speed; element by element the same numbers as on the whole grid)
        k = np.empty(w.size)
        fresh = np.ones(w.size, dtype=bool)
        at = np.searchsorted(w, w_log)
        fresh[at] = False
        k[at] = k_log
        k[fresh] = chordal(m1.freqresp(w[fresh]), m2.freqresp(w[fresh]))
    best_k, best_w = float(k0), 0.0
    if k.size >= 3:
        interior = np.flatnonzero((k[1:-1] >= k[:-2]) & (k[1:-1] >= k[2:])) + 1
        top = interior[np.argsort(k[interior])[::-1][:PEAKS]]
        if top.size:
            k_top, w_top = refine_peaks(m1, m2, w[top - 1], w[top + 1])
            i = int(np.argmax(k_top))
            if k_top[i] > best_k:
                best_k, best_w = float(k_top[i]), float(w_top[i])
    i = int(np.argmax(k))
    if k[i] > best_k:
        best_k, best_w = float(k[i]), float(w[i])
    return min(best_k, 1.0), best_w


def refine_peaks(m1: Model, m2: Model, lo: np.ndarray,
                 hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The largest chordal distance found in each bracket [lo_i, hi_i] of a grid's local
    maximum, and its frequency: ``ZOOM_POINTS`` equally spaced points per bracket, the
    bracket narrowed to the two neighbours of its largest, ``ZOOM_STEPS`` times (each
    narrows it 8x: 8^-10 ~ 1e-9 of a grid cell, finer than a scalar search to 1e-10 w).

    All brackets at once, one frequency response per step (speed: a scalar search per
    peak costs a small-array evaluation per step).  Every value is kappa at a frequency
    of its bracket, so a bracket with two maxima yields the larger of those sampled."""
    t = np.linspace(0.0, 1.0, ZOOM_POINTS)
    rows = np.arange(lo.size)
    best_k = np.full(lo.size, -np.inf)
    best_w = np.asarray(lo, dtype=float).copy()
    for _ in range(ZOOM_STEPS):
        x = lo[:, None] + (hi - lo)[:, None] * t
        k = chordal(m1.freqresp(x), m2.freqresp(x))
        j = np.argmax(k, axis=1)
        kj = k[rows, j]
        better = kj > best_k
        best_k = np.where(better, kj, best_k)
        best_w = np.where(better, x[rows, j], best_w)
        lo = x[rows, np.maximum(j - 1, 0)]
        hi = x[rows, np.minimum(j + 1, ZOOM_POINTS - 1)]
    return best_k, best_w


def _count(m: Model) -> tuple[int, int]:
    """(open right-half-plane poles, imaginary-axis poles)."""
    p = np.roots(m.den)
    scale = max(1.0, float(np.max(np.abs(p)))) if p.size else 1.0
    tol = 1e-9 * scale
    return int(np.sum(p.real > tol)), int(np.sum(np.abs(p.real) <= tol))


def winding_number(m1: Model, m2: Model) -> tuple[int, float]:
    """(wno of 1 + P2(-s) P1(s) along the indented imaginary axis, min |g| on the path)."""
    lo, hi = characteristic_frequencies(m1, m2)
    eta0 = _count(m1)[1] + _count(m2)[1]
    eps = 1e-4 * lo if eta0 else 0.0
    w = np.concatenate(([0.0], np.geomspace(1e-3 * (eps or lo), hi, 6000)))
    dL = abs(m1.delay - m2.delay)
    if dL > 0:
        prod = np.abs(_eval(m1, eps + 1j * w) * _eval(m2, -(eps + 1j * w)))
        above = np.flatnonzero(prod >= 0.5)
        if above.size:
            w_cut = w[above[-1]] * 1.01
            n = int(min(w_cut / (2 * np.pi / dL / 64), MAX_POINTS)) + 1
            w = np.union1d(w, np.linspace(0, w_cut, n))
    s = eps + 1j * w
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        g = 1.0 + _eval(m2, -s) * _eval(m1, s)
    good = np.isfinite(g)
    g, w = g[good], w[good]
    mag = np.abs(g)
    ph = np.unwrap(np.angle(g))
    last = ph[-1] - np.angle(g[-1])  # the rest of the way to g(inf) = 1 without winding
    delta_half = last - ph[0]
    wno = int(round(-2.0 * delta_half / (2 * np.pi)))
    return wno, float(mag.min())


def vinnicombe_nugap(m1: Model, m2: Model, sup: float | None = None) -> float:
    """Vinnicombe's nu-gap: sup kappa if the winding-number condition holds, else 1.
    ``sup``: :func:`chordal_nugap`'s value where the caller has it (not computed again)."""
    k = chordal_nugap(m1, m2)[0] if sup is None else float(sup)
    wno, gmin = winding_number(m1, m2)
    eta1, _ = _count(m1)
    eta2, eta02 = _count(m2)
    if gmin < 1e-10 or wno + eta1 - eta2 - eta02 != 0:
        return 1.0
    return k


__all__ = ["POLE_TOL", "MAX_POINTS", "PEAKS", "ZOOM_POINTS", "ZOOM_STEPS", "mse", "fit_percent",
           "characteristic_frequencies", "bode", "chordal", "chordal_nugap", "refine_peaks",
           "winding_number", "vinnicombe_nugap"]
