"""PI/PID tuning from the identified models: AMIGO (every model) and MIGO (SOTD/SOZTD).

AMIGO rules (reference section 2) need an FOTD K_p e^{-sL}/(1 + sT):
- FOTD b0/(s + a0): K_p = b0/a0, T = 1/a0.  Integrating when a0 L < 1e-3 (T > 1000 L,
  where the AMIGO FOTD rules tend to the integrating ones anyway): K_v = b0.  L is floored
  at 1e-6 s (as for the second-order models): a delay-free fit gets a finite, very high gain.
- SOTD/SOZTD: two candidate FOTDs, (i) the static gain and the ultimate point (w_u where
  the phase is -pi, K_u = 1/|P(j w_u)|): w_u T = sqrt((K_p K_u)^2 - 1),
  L = (pi - arctan(w_u T))/w_u, and (ii) Skogestad's half rule (a complex pair counted as
  a double lag at w_n).  AMIGO is
  designed for M_s ~ 1.4, so the candidate whose AMIGO PI gives the M_s closest to 1.4 on the
  second-order model itself is used (the ultimate-point match is poor for lag-dominated
  double lags: for e^{-s}/(1 + 200 s)^2 it gives T = 4000 s, L = 16 s and M_s = 26).
  Integrating (a0 ~ 0): b0/(s(s + a1)) -> K_v = b0/a1 with the lag 1/a1 (minus a zero's
  time constant b1/b0) counted as extra delay.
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


def fotd_equivalent(m: Model) -> dict[str, Any]:
    """FOTD (K_p, T, L) or integrating (K_v, L) used by the AMIGO rules (see module doc)."""
    if len(m.den) == 2:
        a0, b0 = m.den[1], m.num[-1]
        L = max(m.delay, 1e-6)  # a fitted L = 0 (delay-free lag) would divide by zero
        if a0 * L < 1e-3:
            return {"Kv": b0, "L": L, "method": "fotd integrating"}
        return {"Kp": b0 / a0, "T": 1.0 / a0, "L": L, "method": "fotd"}
    _, a1, a0 = m.den
    b0 = m.num[-1]
    b1 = m.num[0] if len(m.num) == 2 else 0.0
    if _integrating(m):
        lag = 1.0 / a1 if a1 > 0 else 0.0
        zero = b1 / b0 if b0 != 0 else 0.0
        return {"Kv": b0 / a1 if a1 > 0 else b0, "L": max(m.delay + lag - zero, 1e-6),
                "method": "integrating, lag as delay"}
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
    if not cands:
        return {"Kp": kp, "T": 1.0 / a1 if a1 > 0 else 1.0, "L": max(m.delay, 1e-6),
                "method": "dominant lag (fallback)"}
    if len(cands) == 1:
        return cands[0]
    # AMIGO aims at Ms ~ 1.4: keep the approximation whose PI gives Ms closest to it on m
    def score(fo: dict) -> float:
        pi = amigo(fo)["pi"]
        return abs(sensitivity_peak(m, pi["K"], pi["Ti"]) - 1.4)

    return min(cands, key=score)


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


def sensitivity_peak(m: Model, K: float, Ti: float, Td: float = 0.0) -> float:
    """M_s = max |1/(1 + C P)| on a grid (PID derivative filtered, N = 10)."""
    w = _wgrid(m)
    loop = _controller(w, K, Ti, Td) * m.freqresp(w)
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


def _best_ki(P, w, beta, Ks, Td):
    """(ki, K, Ti) maximising k_i over the gains Ks at derivative time Td (Ti >= 4 Td)."""
    deriv = Td * 1j * w / (1 + 1j * w * Td / N_FILTER) if Td > 0 else 0.0
    alpha = (Ks[:, None] * (1 + deriv)) * P[None, :] - CENTRE
    ki = _ki_max(alpha, np.broadcast_to(beta, alpha.shape))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # masked just below
        ti_ok = Ks / np.maximum(ki, 1e-300) >= 4 * Td
    ki = np.where(np.isfinite(ki) & (ki > 0) & ti_ok, ki, -1.0)
    j = int(np.argmax(ki))
    return (float(ki[j]), float(Ks[j]), float(Ks[j] / ki[j])) if ki[j] > 0 else None


def migo(m: Model, pid: bool = False) -> dict[str, float] | None:
    """MIGO PI (or PID with T_i >= 4 T_d) for M = 1.4; None when nothing is feasible.

    Coarse log grid of K (and a linear grid of T_d), then a finer K grid around the best.
    """
    w = _wgrid(m)
    P = m.freqresp(w)
    up = ultimate_point(m)
    kmax_gain = up[0] if up is not None else 10.0 / max(abs(P).min(), 1e-12)
    Ks = np.geomspace(1e-4 * kmax_gain, kmax_gain, 81)
    tds = [0.0]
    if pid:
        tmax = 2.0 / up[1] if up is not None else 1.0 / w[0]
        tds = list(np.linspace(0.0, tmax, 17))
    beta = P / (1j * w)
    best = None
    for Td in tds:
        r = _best_ki(P, w, beta, Ks, Td)
        if r is not None and (best is None or r[0] > best[0][0]):
            best = (r, Td)
    if best is None:
        return None
    (_, K, _), Td = best
    ratio = Ks[1] / Ks[0]
    fine = np.geomspace(K / ratio, K * ratio, 41)
    r = _best_ki(P, w, beta, fine, Td) or best[0]
    return {"K": r[1], "Ti": r[2], "Td": float(Td), "b": 1.0}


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


__all__ = ["CENTRE", "RADIUS", "N_FILTER", "ultimate_point", "fotd_equivalent", "amigo",
           "sensitivity_peak", "migo", "tune"]
