"""Low-order models with time delay and their exact zero-order-hold discretisation.

FOTD  b0/(s + a0) e^{-Ls},  SOTD  b0/(s^2 + a1 s + a0) e^{-Ls},
SOZTD (b1 s + b0)/(s^2 + a1 s + a0) e^{-Ls}   (the paper's three),
TOZTD (b1 s + b0)/(s^3 + a2 s^2 + a1 s + a0) e^{-Ls}   (a third pole: the higher-order
process families, where the paper's three leave a least-squares misfit)
(polynomials in descending powers of s).

:func:`zoh_filters` gives the exact discrete filters of ``B_i(s)/A(s) e^{-Ls}`` for an input
held constant over each sample (the PLC's output), with the delay ``L = d h + tau`` split
into whole samples ``d`` and a fraction ``tau`` handled exactly in the state update
(x_{k+1} = Phi x_k + Gamma0 u_{k-d} + Gamma1 u_{k-d-1}).  No Pade approximation anywhere.

Frequency response, static gain and ultimate point have one implementation, in
:mod:`plant_sim.lti` (the LTI contract shared with the plant); ``Model`` delegates to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from plant_sim import lti

KINDS = ("fotd", "sotd", "soztd", "toztd")


@dataclass(frozen=True)
class Model:
    """A transfer function num(s)/den(s) e^{-delay s} (descending powers, seconds)."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: float = 0.0
    kind: str = ""

    def freqresp(self, w: np.ndarray | float) -> np.ndarray:
        return freqresp(self.num, self.den, self.delay, w)

    @property
    def static_gain(self) -> float:
        """G(0); ``±inf`` for an integrating model (den(0) = 0), signed like the
        low-frequency gain (:func:`plant_sim.lti.static_gain`, the one implementation)."""
        return lti.static_gain(self.num, self.den)

    def ultimate(self) -> tuple[float, float]:
        """(K_u, w_u) as :func:`plant_sim.lti.ultimate` ((inf, inf) if the phase never
        reaches -pi; for a negative gain the point of -P)."""
        return _ultimate_cached(tuple(map(float, self.num)), tuple(map(float, self.den)),
                                float(self.delay))

    def poles(self) -> np.ndarray:
        return np.roots(self.den)

    def as_dict(self) -> dict[str, object]:
        return {"num": [float(c) for c in self.num], "den": [float(c) for c in self.den],
                "delay": float(self.delay)}


@lru_cache(maxsize=256)
def _ultimate_cached(num: tuple[float, ...], den: tuple[float, ...],
                     delay: float) -> tuple[float, float]:
    """The tunings ask for the ultimate point of the same model many times."""
    return lti.ultimate(num, den, delay)


def freqresp(num, den, delay: float, w) -> np.ndarray:
    """Exact frequency response num(jw)/den(jw) e^{-j w delay} (:func:`plant_sim.lti.freqresp`)."""
    return lti.freqresp(num, den, delay, w)


def build(kind: str, a: np.ndarray, b: np.ndarray, delay: float) -> Model:
    """Model from denominator tail ``a`` (a1, a0 or a0) and numerator ``b`` (b1, b0 or b0)."""
    den = (1.0, *map(float, a))
    num = tuple(float(c) for c in b)
    return Model(num, den, float(delay), kind)


def expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with a Taylor series.

    Used instead of scipy.linalg.expm, whose Pade step calls scipy's own bundled BLAS: on a
    loaded machine that BLAS's thread pool made every 3x3 exponential take milliseconds
    (measured 4 ms vs 30 us).  With the norm scaled below 1/4, 12 terms reach double
    precision (0.25^13/13! < 1e-17).
    """
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    j = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    X = M / (2.0**j)
    n = M.shape[0]
    term = np.eye(n)
    E = np.eye(n)
    for k in range(1, 13):
        term = term @ X / k
        E = E + term
    for _ in range(j):
        E = E @ E
    return E


def _canonical(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controllable canonical form of 1/A(s): x1 = s^{n-1}/A u, ..., xn = 1/A u."""
    n = a.size
    A = np.zeros((n, n))
    A[0, :] = -a
    if n > 1:
        A[np.arange(1, n), np.arange(n - 1)] = 1.0
    B = np.zeros(n)
    B[0] = 1.0
    return A, B


def zoh_filters(a: np.ndarray, delay: float,
                h: float) -> tuple[list[np.ndarray], np.ndarray, int]:
    """Exact ZOH discretisation of s^{n-1-i}/A(s) e^{-delay s}, i = 0..n-1.

    Returns (numerators, denominator, d) in powers of z^{-1} for :func:`scipy.signal.lfilter`:
    the filters include the fractional delay; the whole-sample delay ``d`` is returned
    apart (shift the input by d samples: a long zero-padded FIR part would be slow).  Zero
    initial state and zero input before the start; numerators[i] is the filter of the state
    x_{i+1} (so ``numerators[-1]`` is 1/A(s), ``numerators[-2]`` is s/A(s)).
    """
    a = np.asarray(a, dtype=float)
    n = a.size
    d = int(np.floor(delay / h + 1e-12))
    tau = delay - d * h
    if tau < 1e-12 * h:
        tau = 0.0
    A, B = _canonical(a)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    E1 = expm_small(M * (h - tau))
    Phi1, gamma0 = E1[:n, :n], E1[:n, n]
    if tau > 0.0:
        E2 = expm_small(M * tau)
        Phi = Phi1 @ E2[:n, :n]
        gamma1 = Phi1 @ E2[:n, n]
    else:
        Phi, gamma1 = Phi1, np.zeros(n)
    # Faddeev-LeVerrier: adj(zI - Phi) = sum_k z^{n-1-k} Bk, det = z^n + c1 z^{n-1} + ...
    Bk = np.eye(n)
    c = np.zeros(n)
    mats = [Bk]
    for k in range(1, n + 1):
        PB = Phi @ Bk
        c[k - 1] = -np.trace(PB) / k
        Bk = PB + c[k - 1] * np.eye(n)
        if k < n:
            mats.append(Bk)
    den = np.concatenate(([1.0], c))
    g0 = np.array([m @ gamma0 for m in mats])  # (n, n): row k = Bk gamma0
    g1 = np.array([m @ gamma1 for m in mats])
    nums = []
    for i in range(n):
        # numerator polynomial in z (degree n): sum_k z^{n-k} (Bk g0)_i + z^{n-1-k} (Bk g1)_i
        coef = np.zeros(n + 1)
        coef[:n] += g0[:, i]
        coef[1:] += g1[:, i]
        nums.append(np.concatenate(([0.0], coef)))
    return nums, den, d


def expm_batch(M: np.ndarray) -> np.ndarray:
    """:func:`expm_small` of a stack of small matrices (B, m, m) at once (one scaling for
    the whole stack, by its largest norm; the same series and squarings)."""
    norm = float(np.max(np.sum(np.abs(M), axis=-1))) if M.size else 0.0
    j = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    X = M / (2.0**j)
    m = M.shape[-1]
    eye = np.eye(m)
    E = eye + X / 12.0
    for k in range(11, 0, -1):  # Horner: I + X (I + X/2 (I + ... (I + X/12)))
        E = eye + (X @ E) / k
    for _ in range(j):
        E = E @ E
    return E


def zoh_batch(a: np.ndarray, delay: np.ndarray,
              h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`zoh_filters` for B parameter sets at once: a (B, n), delay (B,).

    Returns (nums (B, n, n + 1), den (B, n + 1), d (B,)): nums[b, i] is the filter of the
    state x_{i+1} without the leading zero of :func:`zoh_filters` (that is, its
    coefficients of z^-1 .. z^-(n+1)... see below), den[b] the denominator.  For n = 1 the
    exponentials are closed-form; for n >= 2 one batched series (:func:`expm_batch`).
    Used by the refinement, which evaluates the parameter set and its finite-difference
    neighbours together (speed).
    """
    a = np.asarray(a, dtype=float)
    B, n = a.shape
    delay = np.asarray(delay, dtype=float)
    if B <= SCALAR_BATCH and n in (1, 2):
        return _zoh_scalar(a, delay, h)
    if B <= SCALAR_BATCH_3 and n == 3 and np.all(np.isfinite(a)) and np.all(np.isfinite(delay)):
        return _zoh_scalar3(a, delay, h)
    d = np.floor(delay / h + 1e-12).astype(int)
    tau = delay - d * h
    tau = np.where(tau < 1e-12 * h, 0.0, tau)
    t1 = h - tau
    if n == 1:
        a0 = a[:, 0]
        def phi(t: np.ndarray) -> np.ndarray:  # (1 - e^{-a0 t}) / a0, t at a0 = 0
            x = a0 * t
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(np.abs(x) > 1e-8, -np.expm1(-x) / np.where(a0 == 0, 1, a0),
                                t * (1.0 - 0.5 * x))
        p1 = np.exp(-a0 * t1)
        g0 = phi(t1)
        g1 = p1 * phi(tau)
        den = np.column_stack((np.ones(B), -np.exp(-a0 * h)))
        nums = np.stack((g0, g1), axis=-1)[:, None, :]  # (B, 1, 2): z^-1, z^-2
        return nums, den, d
    M = np.zeros((2 * B, n + 1, n + 1))
    A = np.zeros((B, n, n))
    A[:, 0, :] = -a
    A[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    M[:B, :n, :n] = A * t1[:, None, None]
    M[:B, 0, n] = t1
    M[B:, :n, :n] = A * tau[:, None, None]
    M[B:, 0, n] = tau
    # a search step far outside the stable region overflows to inf/nan: that parameter set
    # then costs inf (the refinement rejects it), no warning for the user
    with np.errstate(over="ignore", invalid="ignore"):
        E = expm_batch(M)
        Phi1, gamma0 = E[:B, :n, :n], E[:B, :n, n]
        E2 = E[B:]
        Phi = Phi1 @ E2[:, :n, :n]
        gamma1 = np.einsum("bij,bj->bi", Phi1, E2[:, :n, n])
    if n == 2:
        # Faddeev-LeVerrier: adj(zI - Phi) = z I + (Phi - tr(Phi) I), det = z^2 + c1 z + c2
        tr = Phi[:, 0, 0] + Phi[:, 1, 1]
        det = Phi[:, 0, 0] * Phi[:, 1, 1] - Phi[:, 0, 1] * Phi[:, 1, 0]
        den = np.column_stack((np.ones(B), -tr, det))
        B1 = Phi - tr[:, None, None] * np.eye(2)
        h0 = gamma0  # B0 gamma0
        h1 = np.einsum("bij,bj->bi", B1, gamma0)
        k0 = gamma1
        k1 = np.einsum("bij,bj->bi", B1, gamma1)
        # numerator of state i in z^-1, z^-2, z^-3: g0_0, g0_1 + g1_0, g1_1
        nums = np.stack((h0, h1 + k0, k1), axis=-1)  # (B, n, 3)
        return nums, den, d
    # n >= 3: Faddeev-LeVerrier as in :func:`zoh_filters`, batched
    eye = np.eye(n)
    Bk = np.broadcast_to(eye, (B, n, n))
    den = np.empty((B, n + 1))
    den[:, 0] = 1.0
    nums = np.zeros((B, n, n + 1))
    with np.errstate(over="ignore", invalid="ignore"):  # overflowing sets: as above
        for k in range(n):
            # B_k gamma0 is the z^-(k+1) tap, B_k gamma1 the z^-(k+2) tap of every state
            nums[:, :, k] += np.einsum("bij,bj->bi", Bk, gamma0)
            nums[:, :, k + 1] += np.einsum("bij,bj->bi", Bk, gamma1)
            PB = Phi @ Bk
            ck = -np.trace(PB, axis1=1, axis2=2) / (k + 1)
            den[:, k + 1] = ck
            Bk = PB + ck[:, None, None] * eye
    return nums, den, d


SCALAR_BATCH = 16  # :func:`zoh_batch` of at most this many parameter sets: in plain floats


def _expm2_aug(a1: float, a0: float, t: float) -> tuple[float, float, float, float, float,
                                                       float]:
    """e^{M t} of the augmented companion system M = [[A, e1], [0, 0]], A = [[-a1, -a0],
    [1, 0]], in plain floats: (Phi11, Phi12, Phi21, Phi22, Gamma1, Gamma2).

    The same series as :func:`expm_batch` (scaled to norm <= 1/4, 12 Taylor terms, then
    squared back), written out for this structure: with c_k = A^k e1 (c_{k+1} =
    (-a1 x - a0 y, x) for c_k = (x, y)), Gamma = sum_{k=1}^{12} t^k/k! c_{k-1}, the first
    column of Phi = sum_{k=0}^{12} t^k/k! c_k, the second e2 - a0 Gamma (A e2 = -a0 e1)."""
    norm = t * max(abs(a1) + abs(a0) + 1.0, 1.0)
    j = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    s = t / 2.0**j
    x, y = 1.0, 0.0  # c_0
    p11, p21 = 1.0, 0.0  # first column of Phi
    g1 = g2 = 0.0
    coef = 1.0  # s^k / k!
    for k in range(1, 13):
        coef *= s / k
        g1 += coef * x  # c_{k-1}
        g2 += coef * y
        x, y = -a1 * x - a0 * y, x  # c_k
        p11 += coef * x
        p21 += coef * y
    p12, p22 = -a0 * g1, 1.0 - a0 * g2
    for _ in range(j):  # E(2s) = E(s)^2: Phi^2, Phi Gamma + Gamma
        g1, g2 = p11 * g1 + p12 * g2 + g1, p21 * g1 + p22 * g2 + g2
        p11, p12, p21, p22 = (p11 * p11 + p12 * p21, p11 * p12 + p12 * p22,
                              p21 * p11 + p22 * p21, p21 * p12 + p22 * p22)
    return p11, p12, p21, p22, g1, g2


SCALAR_BATCH_3 = 2  # ... third order: plain floats for one or two sets.  The Jacobian's
# four stay in numpy (104 us; 42 us in plain floats, but the two forms differ in the last
# bits, and an ill-conditioned real-pole fit - tests/data/realtime_missed_samples - then
# ends at another local optimum: for < 1 ms per fit, the results are kept bit for bit)


def _expm3_aug(a2: float, a1: float, a0: float, t: float) -> tuple[float, ...]:
    """e^{M t} of the augmented third-order companion system M = [[A, e1], [0, 0]],
    A = [[-a2, -a1, -a0], [1, 0, 0], [0, 1, 0]], in plain floats: (Phi row by row, Gamma),
    twelve numbers.

    The series of :func:`expm_batch` (scaled to norm <= 1/4, 13 terms, squared back),
    written out for this structure as :func:`_expm2_aug` is.  With c_k = A^k e1 =
    (x_k, x_{k-1}, x_{k-2}) (x_0 = 1, x_{<0} = 0, x_k = -a2 x_{k-1} - a1 x_{k-2} - a0 x_{k-3})
    and A_m = sum_k s^k/k! x_{k-m}: Phi e1 = (A0, A1, A2), Gamma = (A1, A2, A3) and
    (A e3 = -a0 e1, A e2 = -a1 e1 + e3) Phi e3 = e3 - a0 Gamma, Phi e2 = e2 - a1 Gamma +
    s e3 - a0 (A2, A3, A4).  Five scalar sums instead of three vectors of lists: 4x faster,
    bit for bit the numbers of the list form it replaced (20,000 random
    sets compared).  A non-finite norm (an overflowing search step) gives NaNs (the cost
    is then inf)."""
    norm = t * max(abs(a2) + abs(a1) + abs(a0) + 1.0, 1.0)
    if not math.isfinite(norm):
        return (math.nan,) * 12
    j = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    s = t / 2.0**j
    # x_k of c_k = A^k e1 = (x_k, x_{k-1}, x_{k-2}); A_m = sum_k s^k/k! x_{k-m}
    x0, x1, x2 = 1.0, 0.0, 0.0  # x_{k-1}, x_{k-2}, x_{k-3} before step k
    x3 = 0.0  # x_{k-4}
    A0, A1, A2, A3, A4 = 1.0, 0.0, 0.0, 0.0, 0.0
    coef = 1.0
    for k in range(1, 14):
        coef *= s / k
        xn = -a2 * x0 - a1 * x1 - a0 * x2
        A0 += coef * xn
        A1 += coef * x0
        A2 += coef * x1
        A3 += coef * x2
        A4 += coef * x3
        x0, x1, x2, x3 = xn, x0, x1, x2
    p00, p01, p02 = A0, -a1 * A1 - a0 * A2, -a0 * A1
    p10, p11, p12 = A1, 1.0 - a1 * A2 - a0 * A3, -a0 * A2
    p20, p21, p22 = A2, s - a1 * A3 - a0 * A4, 1.0 - a0 * A3
    g0, g1, g2 = A1, A2, A3
    for _ in range(j):
        g0, g1, g2 = (p00 * g0 + p01 * g1 + p02 * g2 + g0,
                      p10 * g0 + p11 * g1 + p12 * g2 + g1,
                      p20 * g0 + p21 * g1 + p22 * g2 + g2)
        p00, p01, p02, p10, p11, p12, p20, p21, p22 = (
            p00 * p00 + p01 * p10 + p02 * p20, p00 * p01 + p01 * p11 + p02 * p21,
            p00 * p02 + p01 * p12 + p02 * p22,
            p10 * p00 + p11 * p10 + p12 * p20, p10 * p01 + p11 * p11 + p12 * p21,
            p10 * p02 + p11 * p12 + p12 * p22,
            p20 * p00 + p21 * p10 + p22 * p20, p20 * p01 + p21 * p11 + p22 * p21,
            p20 * p02 + p21 * p12 + p22 * p22)
    return p00, p01, p02, p10, p11, p12, p20, p21, p22, g0, g1, g2


def _zoh_scalar3(a: np.ndarray, delay: np.ndarray,
                 h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`zoh_batch` of a few third-order parameter sets in plain floats: per set
    :func:`_expm3_aug` over h - tau and tau, Phi = e^{A(h - tau)} e^{A tau}, then
    Faddeev-LeVerrier as in :func:`zoh_filters`, every product written out (about 11 us a
    set against 100 us for the numpy batch of four)."""
    B = a.shape[0]
    nums = np.empty((B, 3, 4))
    den = np.empty((B, 4))
    d = np.empty(B, dtype=int)
    for b, ((a2, a1, a0), L) in enumerate(zip(a.tolist(), delay.tolist(), strict=True)):
        db = math.floor(L / h + 1e-12)
        tau = L - db * h
        if tau < 1e-12 * h:
            tau = 0.0
        d[b] = db
        (q00, q01, q02, q10, q11, q12, q20, q21, q22,
         u0, u1, u2) = _expm3_aug(a2, a1, a0, h - tau)
        if tau > 0.0:
            r00, r01, r02, r10, r11, r12, r20, r21, r22, r0, r1, r2 = _expm3_aug(
                a2, a1, a0, tau)
            f00 = q00 * r00 + q01 * r10 + q02 * r20
            f01 = q00 * r01 + q01 * r11 + q02 * r21
            f02 = q00 * r02 + q01 * r12 + q02 * r22
            f10 = q10 * r00 + q11 * r10 + q12 * r20
            f11 = q10 * r01 + q11 * r11 + q12 * r21
            f12 = q10 * r02 + q11 * r12 + q12 * r22
            f20 = q20 * r00 + q21 * r10 + q22 * r20
            f21 = q20 * r01 + q21 * r11 + q22 * r21
            f22 = q20 * r02 + q21 * r12 + q22 * r22
            v0 = q00 * r0 + q01 * r1 + q02 * r2
            v1 = q10 * r0 + q11 * r1 + q12 * r2
            v2 = q20 * r0 + q21 * r1 + q22 * r2
        else:
            f00, f01, f02, f10, f11, f12, f20, f21, f22 = (q00, q01, q02, q10, q11, q12,
                                                           q20, q21, q22)
            v0 = v1 = v2 = 0.0
        # Faddeev-LeVerrier: B0 = I, c1 = -tr(Phi), B1 = Phi + c1 I, c2 = -tr(Phi B1)/2,
        # B2 = Phi B1 + c2 I, c3 = -tr(Phi B2)/3; taps: B_k gamma0 at z^-(k+1), B_k gamma1
        # at z^-(k+2)
        c1 = -(f00 + f11 + f22)
        b00, b01, b02 = f00 + c1, f01, f02
        b10, b11, b12 = f10, f11 + c1, f12
        b20, b21, b22 = f20, f21, f22 + c1
        m00 = f00 * b00 + f01 * b10 + f02 * b20
        m01 = f00 * b01 + f01 * b11 + f02 * b21
        m02 = f00 * b02 + f01 * b12 + f02 * b22
        m10 = f10 * b00 + f11 * b10 + f12 * b20
        m11 = f10 * b01 + f11 * b11 + f12 * b21
        m12 = f10 * b02 + f11 * b12 + f12 * b22
        m20 = f20 * b00 + f21 * b10 + f22 * b20
        m21 = f20 * b01 + f21 * b11 + f22 * b21
        m22 = f20 * b02 + f21 * b12 + f22 * b22
        c2 = -(m00 + m11 + m22) / 2
        m00 += c2
        m11 += c2
        m22 += c2
        c3 = -((f00 * m00 + f01 * m10 + f02 * m20) + (f10 * m01 + f11 * m11 + f12 * m21)
               + (f20 * m02 + f21 * m12 + f22 * m22)) / 3
        den[b] = (1.0, c1, c2, c3)
        nums[b] = (
            (u0, v0 + (b00 * u0 + b01 * u1 + b02 * u2),
             (b00 * v0 + b01 * v1 + b02 * v2) + (m00 * u0 + m01 * u1 + m02 * u2),
             m00 * v0 + m01 * v1 + m02 * v2),
            (u1, v1 + (b10 * u0 + b11 * u1 + b12 * u2),
             (b10 * v0 + b11 * v1 + b12 * v2) + (m10 * u0 + m11 * u1 + m12 * u2),
             m10 * v0 + m11 * v1 + m12 * v2),
            (u2, v2 + (b20 * u0 + b21 * u1 + b22 * u2),
             (b20 * v0 + b21 * v1 + b22 * v2) + (m20 * u0 + m21 * u1 + m22 * u2),
             m20 * v0 + m21 * v1 + m22 * v2))
    return nums, den, d


def _phi1(a0: float, t: float) -> float:
    """(1 - e^{-a0 t}) / a0, and t (1 - a0 t / 2) where a0 t is tiny (as in :func:`zoh_batch`)."""
    x = a0 * t
    return -math.expm1(-x) / a0 if abs(x) > 1e-8 else t * (1.0 - 0.5 * x)


def _zoh_scalar(a: np.ndarray, delay: np.ndarray,
                h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`zoh_batch` for a few parameter sets, one at a time in plain floats: the numpy
    form costs about 0.1 ms per call whatever the batch (tens of tiny array operations),
    the refinement's Levenberg-Marquardt calls it with 1-3 sets (speed).  The
    same formulas (closed form for n = 1; for n = 2 the series of :func:`_expm2_aug`)."""
    B, n = a.shape
    nums = np.empty((B, n, n + 1))
    den = np.empty((B, n + 1))
    d = np.empty(B, dtype=int)
    for b in range(B):
        L = float(delay[b])
        db = math.floor(L / h + 1e-12)
        tau = L - db * h
        if tau < 1e-12 * h:
            tau = 0.0
        t1 = h - tau
        d[b] = db
        if n == 1:
            a0 = float(a[b, 0])
            nums[b, 0, 0] = _phi1(a0, t1)
            nums[b, 0, 1] = math.exp(-a0 * t1) * _phi1(a0, tau)
            den[b, 0], den[b, 1] = 1.0, -math.exp(-a0 * h)
            continue
        a1, a0 = float(a[b, 0]), float(a[b, 1])
        p11, p12, p21, p22, g01, g02 = _expm2_aug(a1, a0, t1)
        if tau > 0.0:
            q11, q12, q21, q22, r1, r2 = _expm2_aug(a1, a0, tau)
            f11, f12 = p11 * q11 + p12 * q21, p11 * q12 + p12 * q22
            f21, f22 = p21 * q11 + p22 * q21, p21 * q12 + p22 * q22
            k01, k02 = p11 * r1 + p12 * r2, p21 * r1 + p22 * r2
        else:
            f11, f12, f21, f22 = p11, p12, p21, p22
            k01 = k02 = 0.0
        tr = f11 + f22
        den[b, 0], den[b, 1], den[b, 2] = 1.0, -tr, f11 * f22 - f12 * f21
        # B1 = Phi - tr I (Faddeev-LeVerrier, as in :func:`zoh_batch`)
        b11, b22 = f11 - tr, f22 - tr
        h11, h12 = b11 * g01 + f12 * g02, f21 * g01 + b22 * g02
        k11, k12 = b11 * k01 + f12 * k02, f21 * k01 + b22 * k02
        nums[b, 0, 0], nums[b, 0, 1], nums[b, 0, 2] = g01, h11 + k01, k11
        nums[b, 1, 0], nums[b, 1, 1], nums[b, 1, 2] = g02, h12 + k02, k12
    return nums, den, d


def delayed(u: np.ndarray, d: int) -> np.ndarray:
    """u shifted by d samples, zeros before the start."""
    if d <= 0:
        return u
    out = np.zeros_like(u)
    if d < u.size:
        out[d:] = u[:-d]
    return out


def simulate(model: Model, u: np.ndarray, h: float) -> np.ndarray:
    """Exact response y_k = y(k h) to u held over [k h, (k+1) h), zero initial state."""
    from .lfilter import lfilter

    den = np.asarray(model.den, dtype=float)
    a = den[1:] / den[0]
    nums, dd, d = zoh_filters(a, model.delay, h)
    n = a.size
    b = np.zeros(n)
    num = np.asarray(model.num, dtype=float) / den[0]
    b[n - num.size:] = num
    ud = delayed(np.asarray(u, dtype=float), d)
    y = np.zeros(ud.size)
    for i in range(n):
        if b[i] != 0.0:
            y = y + b[i] * lfilter(nums[i], dd, ud)
    return y


def as_model(true_model: Any) -> Model | None:
    """Accept a Model, (num, den, delay) or {"num","den","delay"}; None passes through."""
    if true_model is None or isinstance(true_model, Model):
        return true_model
    if isinstance(true_model, dict):
        num, den, delay = true_model["num"], true_model["den"], true_model.get("delay", 0.0)
    else:
        num, den, delay = true_model
    num = tuple(float(c) for c in np.atleast_1d(num))
    den = tuple(float(c) for c in np.atleast_1d(den))
    if not den or den[0] == 0 or not num:
        raise ValueError("true model: den must have a non-zero leading coefficient")
    return Model(num, den, float(delay), "true")


__all__ = ["KINDS", "Model", "freqresp", "build", "expm_small", "expm_batch", "zoh_batch",
           "zoh_filters", "delayed",
           "simulate", "as_model"]
