"""PI/PID tuning from the identified models: AMIGO (every model) and MIGO (SOTD/SOZTD/TOZTD).

AMIGO rules (reference section 2) need an FOTD K_p e^{-sL}/(1 + sT).  Which FOTD the AMIGO
numbers come from (``fotd_equivalent``; its ``method`` says which and, for a fallback, why):
- FOTD b0/(s + a0): itself, K_p = b0/a0, T = 1/a0.  Integrating when a0 L < 1e-3 (T > 1000 L,
  where the AMIGO FOTD rules tend to the integrating ones anyway): K_v = b0.  L is floored
  at 1e-6 s (as for the second-order models): a delay-free fit gets a finite, very high gain.
- SOTD/SOZTD/TOZTD: the FOTD read off the model's step response (``fotd_from_step``), the way
  Astrom and Hagglund define it for AMIGO: K_p the static gain, L where the tangent at the
  steepest point crosses zero, T = T_63 - L.  The rules were fitted on exactly that
  construction over the AMIGO batch, so it is the basis that reproduces AMIGO's intended
  M_s ~ 1.4 (measured on the batch, one seed: the suggested PI has M_s <= 1.6 and a load
  IAE <= 1.1x that of AMIGO from the true process in 98.5-99.2 % of cases per design,
  against 71-76 % for the frequency-domain reductions, which gave cautious PIs;
  BENCHMARKS.md, "The AMIGO batch").  The response is computed
  exactly (zero-order hold of the step, scipy's lfilter, about 1 ms), not simulated sample
  by sample.
  Integrating (a0 ~ 0): b0/(s(s + a1)) -> K_v = b0/a1 with the lag 1/a1 (minus a zero's
  time constant b1/b0) counted as extra delay: the step response's asymptote, in closed form.
  Fallback where no step-response FOTD exists (an unstable fit): the static
  gain and ultimate point matched (w_u T = sqrt((K_p K_u)^2 - 1), L = (pi - arctan(w_u
  T))/w_u) or Skogestad's half rule (a complex pair counted as a double lag at w_n),
  whichever gives the AMIGO PI with M_s closest to 1.4 on the model.
Set-point weight b: 0 when the normalised delay tau = L/(L + T) <= 0.5, else 1 (the AMIGO
recommendation; integrating processes have tau = 0).  PID derivative filtered with
Td/N, N = 10, in every sensitivity computed here.

MIGO PI (and PID): maximise k_i = K/T_i subject to the loop's Nyquist curve staying outside
the circle that bounds M_s and M_t by M = 1.4 (centre -1.893, radius 1.607), on a
frequency grid around the model's crossover.  For fixed K (and T_d) the constraint at each
frequency is a quadratic in k_i, so the largest feasible k_i is found in closed form;
K (and T_d, with T_i >= 4 T_d for real controller zeros) are searched on a grid.
Every tuning reports the predicted M_s = max |1/(1 + C P)| on the identified model.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from .metrics import characteristic_frequencies
from .models import Model

CENTRE, RADIUS = -1.893, 1.607
N_FILTER = 10.0


def ultimate_point(m: Model) -> tuple[float, float] | None:
    """(K_u, w_u): first frequency where the phase reaches -pi, or None
    (:func:`plant_sim.lti.ultimate`, the one implementation; for a negative gain the point
    of -P)."""
    ku, wu = m.ultimate()
    return (ku, wu) if np.isfinite(wu) else None


def _integrating(m: Model) -> bool:
    """Second order: the slow pole ~ a0/a1 times the apparent delay L + 1/a1 below 1e-3."""
    _, a1, a0 = m.den
    if a0 <= 0:
        return True
    if a1 <= 0:
        return False
    return (a0 / a1) * (m.delay + 1.0 / a1) < 1e-3 and a0 < 0.1 * a1**2


STEP_SAMPLES = 4000  # samples per exact step-response grid (two or three grids per model)
STEP_METHOD = "step response (static gain, steepest tangent, 63 % point)"
STEP_METHOD_INTEGRATING = "step response (final slope, its asymptote's delay)"


def _strip_integrator(den: np.ndarray) -> tuple[np.ndarray, int]:
    """den(s) = s^k D(s) with D(0) != 0: (D, k)."""
    k = 0
    while den.size > 1 and den[-1] == 0.0:
        den, k = den[:-1], k + 1
    return den, k


def _residence(num: np.ndarray, den: np.ndarray) -> float:
    """Average residence time D'(0)/D(0) - N'(0)/N(0) of num/den (D(0), N(0) != 0)."""
    n1 = num[-2] if num.size > 1 else 0.0
    d1 = den[-2] if den.size > 1 else 0.0
    return float(d1 / den[-1] - n1 / num[-1])


def _unit_step(num: np.ndarray, den: np.ndarray,
               horizon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, y, dy/dt) of the delay-free step response of num/den at STEP_SAMPLES + 1 points
    on [0, horizon], exact at every sample (zero-order hold of a constant input) and with the
    slope from the state equation, not a difference quotient."""
    from .lfilter import lfilter
    from .models import zoh_filters

    a = den[1:] / den[0]
    n = a.size
    b = np.zeros(n)
    b[n - num.size:] = num / den[0]
    h = horizon / STEP_SAMPLES
    nums, dd, _ = zoh_filters(a, 0.0, h)
    u = np.ones(STEP_SAMPLES + 1)  # the filters' output k is the state at t = k h
    x = np.array([lfilter(nums[i], dd, u) for i in range(n)])  # x_1 = s^{n-1}/A ... x_n = 1/A
    y = b @ x
    # s x_1 = 1 - sum a_j x_j, s x_{i+1} = x_i (controllable canonical form)
    xdot = np.vstack([1.0 - a @ x, x[:-1]]) if n > 1 else (1.0 - a @ x)[None, :]
    return h * np.arange(STEP_SAMPLES + 1), y, b @ xdot


def fotd_from_step(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray,
                   delay: float) -> dict[str, Any]:
    """The FOTD the AMIGO rules were derived with, read off the exact step response.

    Finite gain: K_p = N(0)/D(0); L where the tangent at the steepest point of the step
    response crosses zero; T = T_63 - L (T_63: the time to 63.2 % of K_p).  Integrating
    (den = s D(s)): K_v = N(0)/D(0) the final slope, and L where the asymptote
    K_v (t - L) crosses zero: L = delay + D'(0)/D(0) - N'(0)/N(0) (the lags counted as
    delay), in closed form.  A first-order lag gives itself back exactly.  Any order, any
    zeros (an inverse response only moves the tangent), so a high-order true process and an
    identified SOTD/SOZTD go through one construction.

    Cost: the response of the delay-free part (the delay only shifts it) on an exact
    zero-order-hold grid of STEP_SAMPLES samples (scipy's lfilter), on the slow time scale
    and, where the steepest point or the 63 % point falls within the first 1 % of that grid
    (a fast lag beside a slow pole, e.g. a near-integrating SOTD, or a zero nearly
    cancelling a slow pole), on a finer grid around it.
    Raises ValueError where no FOTD exists (unstable poles, zero static gain, more than one
    integrator).
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    delay = float(delay)
    d, k = _strip_integrator(den)
    if num.size == 0 or num[-1] == 0.0:
        raise ValueError("step FOTD: zero static gain (a zero at s = 0)")
    if k > 1:
        raise ValueError(f"step FOTD: {k} integrators")
    if num.size >= den.size:
        raise ValueError("step FOTD: the model is not strictly proper")
    poles = np.roots(d) if d.size > 1 else np.array([])
    if np.any(poles.real >= 0):
        raise ValueError("step FOTD: unstable or marginally stable poles")
    if k == 1:
        kv = float(num[-1] / d[-1])
        return {"Kv": kv, "L": max(delay + _residence(num, d), 1e-6),
                "method": STEP_METHOD_INTEGRATING}
    kp = float(num[-1] / d[-1])
    if d.size == 2 and num.size == 1:  # b0/(a1 s + a0): itself
        return {"Kp": kp, "T": float(d[0] / d[1]), "L": max(delay, 1e-6), "method": STEP_METHOD}
    # slow time scale: sum of the pole and zero time constants (>= the residence time)
    zeros = np.roots(num) if num.size > 1 else np.array([])
    horizon = 8.0 * (np.sum(1.0 / np.abs(poles)) + np.sum(1.0 / np.abs(zeros)))
    for _ in range(8):  # a slow, inverse or oscillating start: widen until 63 % is reached
        t, y, dy = _unit_step(num, d, horizon)
        g, dg = y / kp, dy / kp
        if np.any(g >= 1.0 - np.exp(-1.0)):
            break
        horizon *= 4.0
    else:
        raise ValueError("step FOTD: the step response does not reach 63 % of its gain")
    i63 = int(np.argmax(g >= 1.0 - np.exp(-1.0)))
    t_coarse, g_coarse, dg_coarse = t, g, dg
    if i63 < STEP_SAMPLES // 100:  # reached fast beside a slow pole or zero: zoom in on it
        t, y, _ = _unit_step(num, d, 25.0 * t[i63 + 1])
        g = y / kp
        i63 = int(np.argmax(g >= 1.0 - np.exp(-1.0)))
    frac = (1.0 - np.exp(-1.0) - g[i63 - 1]) / (g[i63] - g[i63 - 1]) if i63 > 0 else 0.0
    t63 = float(t[i63 - 1] + frac * (t[i63] - t[i63 - 1])) if i63 > 0 else 0.0
    t, g, dg = t_coarse, g_coarse, dg_coarse
    j = int(np.argmax(dg))
    for _ in range(3):  # the steepest point poorly resolved: zoom in on it
        if j >= STEP_SAMPLES // 100:
            break
        t, y, dy = _unit_step(num, d, 25.0 * t[max(j, 1) + 1])
        g, dg = y / kp, dy / kp
        j = int(np.argmax(dg))
    # tangent at the steepest point g(t) = g_j + dg_j (t - t_j) crosses zero at t_j - g_j/dg_j
    # (stationary in t_j at the inflection, so the grid's argmax is accurate to second order)
    L = delay + float(t[j] - g[j] / dg[j])
    L = max(L, 1e-6)
    return {"Kp": kp, "T": max(delay + t63 - L, 1e-6), "L": L, "method": STEP_METHOD}


def _alternatives(m: Model) -> list[dict[str, Any]]:
    """The frequency-domain FOTDs of a second-order model: (i) static gain and ultimate
    point matched, (ii) Skogestad's half rule (a complex pair as a double lag at w_n)."""
    _, a1, a0 = m.den
    b0 = m.num[-1]
    b1 = m.num[0] if len(m.num) == 2 else 0.0
    kp = b0 / a0
    cands = []
    up = ultimate_point(m)
    if up is not None and kp * up[0] > 1.0:
        ku, wu = up
        T = np.sqrt((kp * ku) ** 2 - 1.0) / wu
        L = (np.pi - np.arctan(wu * T)) / wu
        cands.append({"Kp": kp, "T": float(T), "L": float(L), "method": "ultimate point"})
    poles = np.roots(m.den)
    zero = b1 / b0 if b0 != 0 else 0.0
    if np.all(poles.real < 0):
        if np.all(np.abs(poles.imag) <= 1e-6 * np.abs(poles)):
            tcs = np.sort(-1.0 / poles.real)[::-1]  # time constants, largest first
        else:  # complex pair: as a double lag 1/(1 + s/wn)^2 (exact for zeta = 1)
            tcs = np.full(2, 1.0 / np.sqrt(a0))
        cands.append({"Kp": kp, "T": float(tcs[0] + tcs[1] / 2),
                      "L": float(max(m.delay + tcs[1] / 2 - zero, 1e-6)),
                      "method": "half rule"})
    return cands


def fotd_equivalent(m: Model) -> dict[str, Any]:
    """FOTD (K_p, T, L) or integrating (K_v, L) used by the AMIGO rules (see module doc):
    the step-response FOTD (:func:`fotd_from_step`); the ultimate-point match or the half rule
    (M_s closest to 1.4) only where the step response gives none.  ``method`` names the
    construction used and, for a fallback, why.  Cached per model (speed: the
    identification asks for the chosen model's twice, for the FOTD reduction's start and
    for its tunings; each call returns its own dict); a model with unhashable
    coefficients is computed afresh."""
    try:
        return dict(_fotd_equivalent_cached(m))
    except TypeError:
        return _fotd_equivalent(m)


@lru_cache(maxsize=32)
def _fotd_equivalent_cached(m: Model) -> dict[str, Any]:
    return _fotd_equivalent(m)


def _fotd_equivalent(m: Model) -> dict[str, Any]:
    if len(m.den) == 2:
        a0, b0 = m.den[1], m.num[-1]
        L = max(m.delay, 1e-6)  # a fitted L = 0 (delay-free lag) would divide by zero
        if a0 * L < 1e-3:
            return {"Kv": b0, "L": L, "method": "fotd integrating"}
        return {"Kp": b0 / a0, "T": 1.0 / a0, "L": L, "method": "fotd"}
    if len(m.den) > 3:  # the TOZTD: the step response (any order, integrating too)
        return _third_order_equivalent(m)
    return _second_order_equivalent(m)


def _third_order_equivalent(m: Model) -> dict[str, Any]:
    """:func:`fotd_equivalent` of a third-order model."""
    den = np.asarray(m.den, dtype=float) / m.den[0]
    a2, a1, a0 = (float(v) for v in den[-3:])
    b0 = float(m.num[-1])
    b1 = float(m.num[0]) if len(m.num) == 2 else 0.0
    if a0 <= 0 or (a1 > 0 and (a0 / a1) * (m.delay + a2 / a1) < 1e-3
                   and a0 < 0.1 * a1 * a2):
        # the slow pole far below the rest (as :func:`_integrating`): K_v and the lags
        # and the zero counted as delay (the step response's asymptote)
        if a1 > 0:
            return {"Kv": b0 / a1,
                    "L": max(m.delay + a2 / a1 - (b1 / b0 if b0 else 0.0), 1e-6),
                    "method": "integrating, lags as delay (the step response's "
                              "asymptote)"}
    try:
        return fotd_from_step(m.num, m.den, m.delay)
    except ValueError as exc:
        return {"Kp": b0 / a0 if a0 else b0, "T": a1 / a0 if a0 > 0 else 1.0,
                "L": max(m.delay, 1e-6),
                "method": "sum of time constants (fallback: no step-response FOTD, "
                          f"{str(exc).removeprefix('step FOTD: ')})"}


def _second_order_equivalent(m: Model) -> dict[str, Any]:
    """:func:`fotd_equivalent` of a second-order model."""
    _, a1, a0 = m.den
    b0 = m.num[-1]
    b1 = m.num[0] if len(m.num) == 2 else 0.0
    if _integrating(m):
        lag = 1.0 / a1 if a1 > 0 else 0.0
        zero = b1 / b0 if b0 != 0 else 0.0
        return {"Kv": b0 / a1 if a1 > 0 else b0, "L": max(m.delay + lag - zero, 1e-6),
                "method": "integrating, lag as delay (the step response's asymptote)"}
    try:
        return fotd_from_step(m.num, m.den, m.delay)
    except ValueError as exc:
        why = str(exc).removeprefix("step FOTD: ")
    cands = _alternatives(m)
    if not cands:
        return {"Kp": b0 / a0, "T": 1.0 / a1 if a1 > 0 else 1.0, "L": max(m.delay, 1e-6),
                "method": f"dominant lag (fallback: no step-response FOTD, {why})"}

    # AMIGO aims at Ms ~ 1.4: keep the approximation whose PI gives Ms closest to it on m
    def score(fo: dict) -> float:
        pi = amigo(fo)["pi"]
        return abs(sensitivity_peak(m, pi["K"], pi["Ti"]) - 1.4)

    best = min(cands, key=score)
    return {**best, "method": f"{best['method']} (fallback: no step-response FOTD, {why}; "
                              "M_s closest to 1.4)"}


def amigo(fo: dict[str, float]) -> dict[str, dict[str, float]]:
    """AMIGO PI and PID from an FOTD or integrating equivalent."""
    L = fo["L"]
    if "Kv" in fo:
        kv = fo["Kv"]
        pi = {"K": 0.35 / (kv * L), "Ti": 13.4 * L, "Td": 0.0, "b": 0.0}
        pid = {"K": 0.45 / (kv * L), "Ti": 8.0 * L, "Td": 0.5 * L, "b": 0.0}
        return {"pi": pi, "pid": pid}
    kp, T = fo["Kp"], fo["T"]
    tau = L / (L + T)
    b = 0.0 if tau <= 0.5 else 1.0
    pi = {"K": 0.15 / kp + (0.35 - L * T / (L + T) ** 2) * T / (kp * L),
          "Ti": 0.35 * L + 13 * L * T**2 / (T**2 + 12 * L * T + 7 * L**2), "Td": 0.0, "b": b}
    pid = {"K": (0.2 + 0.45 * T / L) / kp, "Ti": L * (0.4 * L + 0.8 * T) / (L + 0.1 * T),
           "Td": 0.5 * L * T / (0.3 * L + T), "b": b}
    return {"pi": pi, "pid": pid}


def _controller(w: np.ndarray, K: float, Ti: float, Td: float) -> np.ndarray:
    s = 1j * w
    C = K + (K / Ti) / s if Ti > 0 and np.isfinite(Ti) else K + 0 * s
    if Td > 0:
        C = C + K * Td * s / (1 + s * Td / N_FILTER)
    return C


def _wgrid(m: Model) -> np.ndarray:
    up = ultimate_point(m)
    lo, hi = characteristic_frequencies(m)
    if up is not None:
        lo, hi = up[1] * 1e-3, up[1] * 30
    return np.geomspace(lo, hi, 800)


def _grid_response(m: Model) -> tuple[np.ndarray, np.ndarray]:
    """(w, P(jw)) on :func:`_wgrid`, once per model: every tuning of a model (AMIGO and
    MIGO, PI and PID, each with its M_s) uses the same grid (speed).  Read-only.
    A model with unhashable coefficients (lists) is not cached."""
    try:
        return _grid_response_cached(m)
    except TypeError:
        return _wgrid(m), m.freqresp(_wgrid(m))


@lru_cache(maxsize=32)
def _grid_response_cached(m: Model) -> tuple[np.ndarray, np.ndarray]:
    w = _wgrid(m)
    P = m.freqresp(w)
    w.setflags(write=False)
    P.setflags(write=False)
    return w, P


def sensitivity_peak(m: Model, K: float, Ti: float, Td: float = 0.0) -> float:
    """M_s = max |1/(1 + C P)| on a grid (PID derivative filtered, N = 10)."""
    w, P = _grid_response(m)
    loop = _controller(w, K, Ti, Td) * P
    return float(np.max(1.0 / np.abs(1.0 + loop)))


def _ki_max(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Largest k_i with |alpha + k_i beta| >= R at every frequency (last axis); -1 if none."""
    b2 = np.abs(beta) ** 2
    p = (alpha * np.conj(beta)).real
    c = np.abs(alpha) ** 2 - RADIUS**2
    ok0 = np.all(c >= 0, axis=-1)
    disc = p**2 - b2 * c
    root = np.where(disc > 0, (-p - np.sqrt(np.maximum(disc, 0))) / np.maximum(b2, 1e-300),
                    np.inf)
    root = np.where(root > 0, root, np.inf)
    kmax = np.min(root, axis=-1)
    return np.where(ok0, kmax, -1.0)


def _raw_ki(K: np.ndarray, qq: np.ndarray, qr: np.ndarray, q1: np.ndarray, br: np.ndarray,
            b2: np.ndarray) -> np.ndarray:
    """Largest k_i keeping the loop K (1 + D) P + k_i P/(jw) outside the M circle at every
    frequency of the last axis (-1: the P(D)-only loop already enters it; inf: no bound).

    :func:`_ki_max` on alpha = K Q - CENTRE, beta with the K dependence written out
    (alpha is affine in K): Re(alpha conj beta) = K q1 - CENTRE Re beta and
    |alpha|^2 = K^2 |Q|^2 - 2 K CENTRE Re Q + CENTRE^2, Q = (1 + D) P, so the (K, w) grid
    needs only real multiply-adds (speed).  ``K`` broadcasts against the
    per-frequency arrays (shape (..., 1) against (..., W))."""
    c = (K * qq - 2.0 * CENTRE * qr) * K + (CENTRE**2 - RADIUS**2)
    ok0 = np.all(c >= 0, axis=-1)
    p = K * q1 - CENTRE * br
    disc = p * p - b2 * c
    with np.errstate(invalid="ignore"):
        # (-p - sqrt(disc)) / max(b2, tiny) written as (p + sqrt(disc)) / -max(b2, tiny):
        # the same number (rounding is symmetric in sign), one array operation fewer;
        # sqrt of a negative disc is NaN and masked as in the two-step form (speed)
        root = np.sqrt(disc)
        root += p
        root /= -np.maximum(b2, 1e-300)
    keep = disc > 0
    keep &= root > 0
    return np.where(ok0, np.min(root, axis=-1, initial=np.inf, where=keep), -1.0)


COARSE_STRIDE = 32  # the bound pass of :func:`_best_ki` uses every 32nd grid frequency
FINE_STRIDE = 4  # ... on the fine gain grid (close gains: a tighter bound pays)


def _best_ki(P: np.ndarray, w: np.ndarray, beta: np.ndarray, Ks: np.ndarray,
             tds: np.ndarray | list[float], stride: int = COARSE_STRIDE
             ) -> tuple[tuple[float, float, float], float] | None:
    """((ki, K, Ti), Td) maximising k_i over the gains ``Ks`` and derivative times ``tds``
    (T_i >= 4 T_d); the first gain and derivative time in grid order among equals; None if
    nothing is feasible.

    Exactly the maximum over the whole (T_d, K, w) grid, found without evaluating all of it
    (speed): the largest k_i over every ``stride``-th frequency is an
    upper bound of the one over all of them (a minimum over fewer constraints; and a loop
    that enters the circle on the subset enters it on the grid), so the grid points are
    evaluated on every frequency in order of their bound only until the best value found
    exceeds every remaining bound."""
    tds = np.asarray(tds, dtype=float)
    jw = 1j * w
    with np.errstate(invalid="ignore", divide="ignore"):
        deriv = np.where(tds[:, None] > 0,
                         tds[:, None] * jw / (1 + jw * tds[:, None] / N_FILTER), 0.0)
    Q = (1 + deriv) * P  # (T, W)
    qq, qr = np.abs(Q) ** 2, Q.real
    q1 = (Q * np.conj(beta)).real
    br = np.broadcast_to(beta.real, Q.shape)
    b2 = np.broadcast_to(np.abs(beta) ** 2, Q.shape)
    nT, nK = tds.size, Ks.size
    sub = slice(None, None, stride)
    bound = _raw_ki(Ks[None, :, None], qq[:, None, sub], qr[:, None, sub],
                    q1[:, None, sub], br[:, None, sub], b2[:, None, sub]).ravel()
    TD = np.repeat(tds, nK)
    KK = np.tile(Ks, nT)
    with np.errstate(divide="ignore"):  # and a k_i above K / (4 T_d) is infeasible (T_i)
        bound = np.where(bound < 0, bound, np.minimum(bound, KK / (4.0 * TD)))
    value = np.where(bound < 0, -1.0, np.nan)  # -1 is already exact
    todo = np.flatnonzero(np.isnan(value))
    chunk = 8
    best = -1.0
    while todo.size:
        todo = todo[bound[todo] >= best]  # a bound below the best cannot win
        if not todo.size:
            break
        pick = todo[np.argsort(-bound[todo], kind="stable")[:chunk]]
        it = pick // nK
        raw = _raw_ki(KK[pick, None], qq[it], qr[it], q1[it], br[it], b2[it])
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            ti_ok = KK[pick] / np.maximum(raw, 1e-300) >= 4 * TD[pick]
        value[pick] = np.where(np.isfinite(raw) & (raw > 0) & ti_ok, raw, -1.0)
        best = max(best, float(np.max(value[pick])))
        todo = np.setdiff1d(todo, pick, assume_unique=True)
        chunk *= 2
    value = np.where(np.isnan(value), -1.0, value)
    j = int(np.argmax(value))
    if not value[j] > 0:
        return None
    ki, K = float(value[j]), float(KK[j])
    return (ki, K, K / ki), float(TD[j])


def migo(m: Model, pid: bool = False) -> dict[str, float] | None:
    """MIGO PI (or PID with T_i >= 4 T_d) for M = 1.4; None when nothing is feasible.

    Coarse log grid of K (and a linear grid of T_d), then a finer K grid around the best.
    """
    w, P = _grid_response(m)
    up = ultimate_point(m)
    kmax_gain = up[0] if up is not None else 10.0 / max(abs(P).min(), 1e-12)
    if not (np.isfinite(kmax_gain) and kmax_gain > 0):
        return None  # e.g. K_u = 0 (|P| infinite at w_u): no gain grid, no MIGO tuning
    Ks = np.geomspace(1e-4 * kmax_gain, kmax_gain, 81)
    tds = [0.0]
    if pid:
        tmax = 2.0 / up[1] if up is not None else 1.0 / w[0]
        tds = list(np.linspace(0.0, tmax, 17))
    beta = P / (1j * w)
    best = _best_ki(P, w, beta, Ks, tds)
    if best is None:
        return None
    (_, K, _), Td = best
    ratio = Ks[1] / Ks[0]
    fine = np.geomspace(K / ratio, K * ratio, 41)
    r = _best_ki(P, w, beta, fine, [Td], FINE_STRIDE)
    (_, K, Ti), _ = r if r is not None else best
    return {"K": K, "Ti": Ti, "Td": float(Td), "b": 1.0}


def tune(m: Model, with_migo: bool) -> dict[str, object]:
    """Every tuning for one model, each with its predicted M_s."""
    fo = fotd_equivalent(m)
    out: dict[str, object] = {"fotd_equivalent": {k: (float(v) if not isinstance(v, str)
                                                      else v) for k, v in fo.items()}}
    for name, pars in amigo(fo).items():
        pars = {k: float(v) for k, v in pars.items()}
        pars["Ms"] = sensitivity_peak(m, pars["K"], pars["Ti"], pars["Td"])
        out[f"amigo_{name}"] = pars
    if with_migo:
        for name, flag in (("pi", False), ("pid", True)):
            mp = migo(m, pid=flag)
            if mp is not None:
                mp["Ms"] = sensitivity_peak(m, mp["K"], mp["Ti"], mp["Td"])
            out[f"migo_{name}"] = mp
    return out

MS_LIMIT = 2.0  # PI: MIGO instead of AMIGO above this predicted M_s (see top_tuning)
MS_LIMIT_PID = 1.6  # PID: the same, tighter (AMIGO PID reaches M_s 1.6-1.9 on some)


def top_tuning(best: str, tunings: dict[str, Any]) -> dict[str, Any]:
    """AMIGO PI/PID on the best model (from its step-response FOTD, the one the AMIGO rules
    were derived with: ``tuning.fotd_equivalent``); MIGO (M = 1.4) instead where AMIGO's
    predicted M_s on the model exceeds ``MS_LIMIT`` (PI) or ``MS_LIMIT_PID`` (PID) and MIGO
    found a tuning.

    The limits are measured (batch, 133 processes x 4 designs, M_s and load IAE on the true
    process, BENCHMARKS.md): AMIGO PI from the step FOTD stays at M_s <= 1.6 on the
    truth everywhere, and where its predicted M_s exceeds 1.6 the model is poor and MIGO on
    it is the more cautious one (IAE 1.2x the reference), so PI switches only above 2.0;
    AMIGO PID reaches M_s 1.6-1.9 on 28 of the 133 (the higher-order P3-P5, P8, P9
    families), where MIGO PID holds the 1.4 circle, so PID switches above 1.6.
    """
    out: dict[str, Any] = {"model": best}
    for kind, limit in (("pi", MS_LIMIT), ("pid", MS_LIMIT_PID)):
        amigo, migo = tunings[f"amigo_{kind}"], tunings.get(f"migo_{kind}")
        if amigo["Ms"] > limit and migo is not None:
            out[kind], out[f"{kind}_method"] = migo, "MIGO"
        else:
            out[kind], out[f"{kind}_method"] = amigo, "AMIGO"
    return out


__all__ = ["CENTRE", "RADIUS", "N_FILTER", "STEP_SAMPLES", "STEP_METHOD",
           "STEP_METHOD_INTEGRATING", "ultimate_point", "fotd_from_step", "fotd_equivalent",
           "amigo",
           "sensitivity_peak", "migo", "tune", "MS_LIMIT", "MS_LIMIT_PID", "top_tuning"]
