"""LTI process with input delay, discretised exactly (zero-order hold) at a sample period h.

The process is ``P(s) = num(s)/den(s) · e^{-sL}`` (descending powers of s).  It is realised
in controllable canonical form (balanced by a diagonal similarity for conditioning), and
discretised with the matrix exponential of the augmented matrix ``[[A, B], [0, 0]]``.

Fractional delay, exactly: write ``L = d·h + τ`` with ``0 ≤ τ < h``.  Over one hold interval
``[k·h, (k+1)·h)`` the delayed input is ``u_{k-d-1}`` during the first τ seconds and ``u_{k-d}``
for the remaining ``h − τ``, so::

    x_{k+1} = Φ x_k + Γ1 u_{k-d-1} + Γ0 u_{k-d}
    Φ = e^{Ah},  Γ0 = ∫_0^{h-τ} e^{Aσ} dσ B,  Γ1 = e^{A(h-τ)} ∫_0^τ e^{Aσ} dσ B
    y_{k+1} = C x_{k+1} + D u_{k-d}      (the left limit at t_{k+1}; D ≠ 0 only if biproper)

No rounding of the delay to whole samples, no Padé approximation.

Input policy (the scan loop must not crash, and must not be corrupted): ``step(u)`` with a
NaN or infinite u raises ``ValueError`` *before* touching the state, so the process is
exactly as it was; the caller (the simulated-plant driver) decides what to do (count it and
hold the previous input, for example).

``step`` is a function generated for the realised matrices (unrolled plain-float
arithmetic, constants as literals): numpy's per-call overhead (~1 µs per small matrix
product) would dominate at order ≤ 4.  ``simulate`` is the vectorised equivalent (a lifted,
block-wise state-space recursion in numpy); it agrees with a loop of ``step`` calls to
rounding error (~1e-13 relative).

scipy (the matrix exponential, the balancing, the root finder of ``ultimate``) is imported
where it is used: the frequency-response functions, which the identification imports, need
numpy only.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

_BLOCK = 64  # block length of the lifted recursion in simulate()


def _as_poly(coeffs: Sequence[float] | float, what: str) -> np.ndarray:
    """Validate a polynomial (descending powers); strip exact leading zeros."""
    try:
        p = np.atleast_1d(np.asarray(coeffs, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: coefficients must be real numbers, got {coeffs!r}") from exc
    if p.ndim != 1:
        raise ValueError(f"{what}: must be a flat list of coefficients, got shape {p.shape}")
    if p.size == 0:
        raise ValueError(f"{what}: empty coefficient list")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{what}: coefficients must be finite, got {p.tolist()}")
    nz = np.flatnonzero(p)
    if nz.size == 0:
        raise ValueError(f"{what}: all coefficients are zero")
    return p[nz[0]:].copy()


def _continuous_arg(roots: np.ndarray, w: float) -> float:
    """Σ arg(jw − r) over the roots, continuous in w > 0 (no atan2 branch jumps)."""
    total = 0.0
    for r in roots:
        a, b = r.real, r.imag
        if a < 0.0:
            total += math.atan((w - b) / (-a))
        elif a > 0.0:
            total += math.pi - math.atan((w - b) / a)
        else:  # root on the imaginary axis: a genuine jump at w = b
            total += math.pi / 2 if w > b else (-math.pi / 2 if w < b else 0.0)
    return total


def _continuous_arg_vec(roots: np.ndarray, w: np.ndarray) -> np.ndarray:
    """:func:`_continuous_arg` for an array of frequencies (vectorised)."""
    total = np.zeros_like(w, dtype=float)
    for r in roots:
        a, b = float(r.real), float(r.imag)
        if a < 0.0:
            total += np.arctan((w - b) / (-a))
        elif a > 0.0:
            total += np.pi - np.arctan((w - b) / a)
        else:
            total += np.where(w > b, np.pi / 2, np.where(w < b, -np.pi / 2, 0.0))
    return total


# ---------------------------------------------------------------- the LTI contract
# One implementation of the frequency-domain facts of num(s)/den(s) e^{-s L}, used by the
# plant (LTIProcess) and by the identification (identification.models / .tuning).

def freqresp(num: Sequence[float], den: Sequence[float], delay: float,
             w: float | Sequence[float] | np.ndarray) -> np.ndarray:
    """P(jω) = num(jω)/den(jω)·e^{-jωL} exactly (delay included, no Padé); an array."""
    s = 1j * np.asarray(w, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * delay)


def static_gain(num: Sequence[float], den: Sequence[float]) -> float:
    """P(0); for an integrating process (den(0) = 0) ``±inf`` signed like the
    low-frequency gain: the sign of num(0) over the lowest non-zero coefficient of den."""
    n, d = [float(c) for c in num], [float(c) for c in den]
    if d[-1] != 0.0:
        return n[-1] / d[-1]
    if n[-1] == 0.0:
        return math.nan  # a common factor s: cancel it first (LTIProcess does)
    lowest = next((c for c in reversed(d) if c != 0.0), 1.0)
    return math.copysign(math.inf, n[-1] / lowest)


def phase(num: Sequence[float], den: Sequence[float], delay: float,
          w: float | np.ndarray) -> float | np.ndarray:
    """Unwrapped phase of P(jω) in rad, ω > 0: continuous, starting in (−π, π] (a
    negative leading numerator coefficient adds −π)."""
    return _phase_at(_phase_parts(num, den), delay, w)


def _phase_parts(num: Sequence[float],
                 den: Sequence[float]) -> tuple[np.ndarray, np.ndarray, float]:
    """(zeros, poles, base phase) of num/den: what :func:`phase` needs at any frequency,
    found once per model (a root finding each; :func:`ultimate` asks for the phase at
    every step of its search)."""
    n = np.trim_zeros(np.asarray(num, dtype=float), "f")
    d = np.trim_zeros(np.asarray(den, dtype=float), "f")
    zeros = np.roots(n) if n.size > 1 else np.zeros(0)
    poles = np.roots(d) if d.size > 1 else np.zeros(0)
    return zeros, poles, 0.0 if n[0] / d[0] > 0 else -math.pi


def _phase_at(parts: tuple[np.ndarray, np.ndarray, float], delay: float,
              w: float | np.ndarray) -> float | np.ndarray:
    """:func:`phase` from :func:`_phase_parts`."""
    zeros, poles, base = parts
    wa = np.asarray(w, dtype=float)
    val = base + _continuous_arg_vec(zeros, wa) - _continuous_arg_vec(poles, wa) - wa * delay
    return float(val) if wa.ndim == 0 else val


def ultimate(num: Sequence[float], den: Sequence[float],
             delay: float) -> tuple[float, float]:
    """(K_u, ω_u): the lowest ω > 0 where the phase crosses −π, K_u = 1/|P(jω_u)|.

    ``(inf, inf)`` when the phase never reaches −π.  For a negative-gain process (static
    gain < 0, an integrating one included) the point of −P (a reverse-acting loop)."""
    n = [float(c) for c in num]
    d = [float(c) for c in den]
    if static_gain(n, d) < 0:
        n = [-c for c in n]
    nz = np.trim_zeros(np.asarray(n), "f")
    dz = np.trim_zeros(np.asarray(d), "f")
    roots = np.concatenate([np.roots(nz) if nz.size > 1 else np.zeros(0),
                            np.roots(dz) if dz.size > 1 else np.zeros(0)])
    mags = [abs(r) for r in roots if abs(r) > 0]
    scales = mags + ([1.0 / delay] if delay > 0 else [])
    if not scales:
        return (math.inf, math.inf)
    parts = _phase_parts(n, d)  # once for the grid and every step of the search
    lo, hi = min(scales) * 1e-4, max(scales) * 1e4
    ws = np.geomspace(lo, hi, int(40 * math.log10(hi / lo)) + 2)
    f = np.asarray(_phase_at(parts, delay, ws)) + math.pi
    idx = np.flatnonzero((f[:-1] > 0.0) & (f[1:] <= 0.0))
    if not idx.size:
        return (math.inf, math.inf)
    i = int(idx[0])
    if f[i + 1] == 0.0:
        wu = float(ws[i + 1])
    else:
        from scipy.optimize import brentq

        wu = brentq(lambda x: float(_phase_at(parts, delay, x)) + math.pi, ws[i],
                    ws[i + 1], xtol=1e-14 * ws[i + 1], rtol=1e-15)
    return (1.0 / abs(complex(freqresp(n, d, delay, wu))), float(wu))


def _short_poles(poles: np.ndarray) -> str:
    shown = ", ".join(f"{complex(p):.3g}".strip("()").replace("+0j", "") for p in poles[:4])
    return f"[{shown}{', ...' if poles.size > 4 else ''}]"


def _fmt(c: float) -> str:
    return f"({float(c)!r})"


class LTIProcess:
    """``num(s)/den(s)·e^{-s·delay}``, stepped with period ``h`` under zero-order hold.

    ``step(u) -> y``: advance one period with u held, return y at the end of it.
    ``simulate(u_seq) -> y_seq``: ``y_seq[k] = y(k·h)`` from the current state with
    ``u_seq[k]`` held over ``[k·h, (k+1)·h)``; does not change the state.
    ``reset(u0)``: steady state at constant u0 (delay line filled with u0); integrating
    processes (a pole at s = 0) have none, they are set to the zero state instead.
    Raises ``ValueError`` for improper or malformed transfer functions, a negative or
    non-finite delay, or ``h ≤ 0``.
    """

    step: Callable[[float], float]

    def __init__(self, num: Sequence[float] | float, den: Sequence[float] | float,
                 delay: float = 0.0, h: float = 0.1) -> None:
        num_p = _as_poly(num, "numerator")
        den_p = _as_poly(den, "denominator")
        if num_p.size > den_p.size:
            raise ValueError(f"improper transfer function: numerator degree {num_p.size - 1} "
                             f"> denominator degree {den_p.size - 1}")
        # cancel common factors s (e.g. s/(s^2+s)): otherwise a spurious integrator
        while num_p.size > 1 and den_p.size > 1 and num_p[-1] == 0.0 and den_p[-1] == 0.0:
            num_p, den_p = num_p[:-1], den_p[:-1]
        try:
            delay = float(delay)
            h = float(h)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"delay and h must be numbers, got {delay!r}, {h!r}") from exc
        if not math.isfinite(delay) or delay < 0.0:
            raise ValueError(f"delay must be finite and ≥ 0, got {delay!r}")
        if not math.isfinite(h) or h <= 0.0:
            raise ValueError(f"sample period h must be finite and > 0, got {h!r}")
        lead = den_p[0]
        self.num: tuple[float, ...] = tuple(float(c) for c in num_p / lead)
        self.den: tuple[float, ...] = tuple(float(c) for c in den_p / lead)
        self.delay = delay
        self.h = h
        self.order = den_p.size - 1
        self.integrating = self.order > 0 and self.den[-1] == 0.0
        self._zeros = np.roots(self.num) if len(self.num) > 1 else np.zeros(0)
        self._poles = np.roots(self.den) if self.order > 0 else np.zeros(0)

        # delay split L = d·h + τ, robust to L/h landing a hair below an integer
        r = delay / h
        if abs(r - round(r)) <= 1e-9 * max(1.0, r):
            self.delay_steps, self.delay_frac = int(round(r)), 0.0
        else:
            self.delay_steps = int(math.floor(r))
            self.delay_frac = max(delay - self.delay_steps * h, 0.0)

        with np.errstate(all="ignore"):   # a non-finite result is refused just below
            self._realise()
            self._discretise()
        self._check_finite()
        n = self.order
        self._x: list[float] = [0.0] * n
        self._buf: deque[float] = deque([0.0] * (self.delay_steps + 1),
                                        maxlen=self.delay_steps + 1)
        self._out: list[float] = [0.0]
        self.step = self._build_step()
        self.reset(0.0)

    # ----------------------------------------------------------------- realisation
    def _realise(self) -> None:
        """Controllable canonical form, diagonally balanced."""
        n = self.order
        a = np.asarray(self.den)
        b = np.zeros(n + 1)
        b[n + 1 - len(self.num):] = self.num
        d = b[0]
        if n == 0:
            self.A = np.zeros((0, 0))
            self.B = np.zeros(0)
            self.C = np.zeros(0)
            self.D = float(d)
            return
        A = np.zeros((n, n))
        A[0, :] = -a[1:]
        A[1:, :-1] = np.eye(n - 1)
        B = np.zeros(n)
        B[0] = 1.0
        C = b[1:] - a[1:] * d
        from scipy.linalg import matrix_balance

        _, (scale, _perm) = matrix_balance(A, permute=False, separate=True)
        self.A = A * (1.0 / scale)[:, None] * scale[None, :]   # S^-1 A S
        self.B = B / scale
        self.C = C * scale
        self.D = float(d)

    def _check_finite(self) -> None:
        """Refuse (ValueError) a process whose realisation or discretisation is not finite.

        Coefficients that overflow when normalised (``den: [1e-300, 1]``) or a pole far
        beyond what the sample period resolves (``den: [10, -1e308]``: e^{p·h} overflows)
        give inf/NaN matrices; such a process cannot be simulated, and is refused when it
        is built rather than at its first step."""
        parts = {"numerator": self.num, "denominator": self.den, "A": self.A, "B": self.B,
                 "C": self.C, "D": self.D, "e^{Ah}": self.Phi, "Gamma0": self.Gamma0,
                 "Gamma1": self.Gamma1}
        bad = [name for name, v in parts.items() if not np.all(np.isfinite(np.asarray(v)))]
        if bad:
            raise ValueError(f"cannot be simulated with h = {self.h:g} s: the discretised "
                             f"model is not finite ({', '.join(bad)}; poles "
                             f"{_short_poles(self._poles)})")

    def _psi(self, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """(e^{Aθ}, ∫_0^θ e^{Aσ}dσ B) from one matrix exponential."""
        n = self.order
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self.A * theta
        M[:n, n] = self.B * theta
        from scipy.linalg import expm

        E = expm(M)
        return E[:n, :n], E[:n, n]

    def _discretise(self) -> None:
        n, h, tau = self.order, self.h, self.delay_frac
        if n == 0:
            self.Phi = np.zeros((0, 0))
            self.Gamma0 = np.zeros(0)
            self.Gamma1 = np.zeros(0)
            return
        self.Phi, _ = self._psi(h)
        if tau > 0.0:
            e_rest, self.Gamma0 = self._psi(h - tau)
            _, psi_tau = self._psi(tau)
            self.Gamma1 = e_rest @ psi_tau
        else:
            _, self.Gamma0 = self._psi(h)
            self.Gamma1 = np.zeros(n)

    def _build_step(self) -> Callable[[float], float]:
        """Generate the unrolled per-step function for these matrices."""
        n = self.order
        frac = self.delay_frac > 0.0
        d = self.delay_steps
        lines = ["def step(u):",
                 "    try:",
                 "        ok = -1.7e308 <= u <= 1.7e308",
                 "    except TypeError:",
                 "        ok = False",
                 "    if not ok:",
                 "        _bad(u)"]
        # buffer holds u_{k-d-1} ... u_{k-1} (length d+1)
        if frac:
            lines.append("    ua = buf[0]")
        lines.append("    ub = buf[1]" if d >= 1 else "    ub = u")
        lines.append("    buf.append(u)")
        if n:
            lines.append("    " + ", ".join(f"x{i}" for i in range(n)) + (",", "")[n > 1]
                         + " = x")
        for i in range(n):
            terms = [f"{_fmt(self.Phi[i, j])}*x{j}" for j in range(n) if self.Phi[i, j] != 0.0]
            if frac and self.Gamma1[i] != 0.0:
                terms.append(f"{_fmt(self.Gamma1[i])}*ua")
            if self.Gamma0[i] != 0.0:
                terms.append(f"{_fmt(self.Gamma0[i])}*ub")
            lines.append(f"    n{i} = " + (" + ".join(terms) if terms else "0.0"))
        if n:
            lines.append("    x[:] = (" + ", ".join(f"n{i}" for i in range(n)) + ",)")
        yterms = [f"{_fmt(self.C[i])}*n{i}" for i in range(n) if self.C[i] != 0.0]
        if self.D != 0.0:
            yterms.append(f"{_fmt(self.D)}*ub")
        lines.append("    y = " + (" + ".join(yterms) if yterms else "0.0"))
        lines.append("    out[0] = y")
        lines.append("    return y")
        src = "\n".join(lines)

        def _bad(u: object) -> None:
            raise ValueError(f"LTIProcess.step: input must be a finite number, got {u!r} "
                             "(state left unchanged)")

        scope: dict[str, Any] = {"x": self._x, "buf": self._buf, "out": self._out, "_bad": _bad}
        exec(compile(src, f"<LTIProcess.step order {n}>", "exec"), scope)  # noqa: S102
        self._step_source = src
        return scope["step"]

    # ----------------------------------------------------------------- state
    @property
    def output(self) -> float:
        """The current output y (at the end of the last step, or after reset)."""
        return self._out[0]

    def reset(self, u0: float = 0.0) -> None:
        """Steady state at constant u0 (delay line full of u0); zero state if integrating."""
        u0 = float(u0)
        if not math.isfinite(u0):
            raise ValueError(f"LTIProcess.reset: u0 must be finite, got {u0!r}")
        n = self.order
        if n and not self.integrating:
            x = np.linalg.solve(self.A, -self.B * u0)
        else:
            x = np.zeros(n)
        self._x[:] = [float(v) for v in x]
        self._buf.clear()
        self._buf.extend([u0] * (self.delay_steps + 1))
        self._out[0] = float(self.C @ x) + self.D * u0 if n else self.D * u0

    def get_state(self) -> tuple[list[float], list[float]]:
        """(x, delay line u_{k-d-1}..u_{k-1}) — a copy, for diagnostics or set_state."""
        return list(self._x), list(self._buf)

    def set_state(self, x: Sequence[float], delay_line: Sequence[float]) -> None:
        """Restore a state taken with ``get_state``."""
        if len(x) != self.order or len(delay_line) != self.delay_steps + 1:
            raise ValueError("set_state: wrong state or delay-line length")
        self._x[:] = [float(v) for v in x]
        self._buf.clear()
        self._buf.extend(float(v) for v in delay_line)
        y = sum(c * v for c, v in zip(self.C, self._x, strict=True)) + self.D * self._buf[0]
        self._out[0] = float(y)

    # ----------------------------------------------------------------- simulation
    def simulate(self, u_seq: Sequence[float] | np.ndarray) -> np.ndarray:
        """Open-loop response ``y_seq[k] = y(k·h)`` from the current state (state unchanged).

        Lifted recursion over blocks of 64 samples: the in-block outputs are one matrix
        product with the Markov parameters, only the block-to-block state update loops.
        """
        u = np.asarray(u_seq, dtype=float).ravel()
        if not np.all(np.isfinite(u)):
            raise ValueError("LTIProcess.simulate: inputs must be finite")
        N = u.size
        if N == 0:
            return np.zeros(0)
        n = self.order
        hist = np.asarray(self._buf, dtype=float)            # u_{-d-1} .. u_{-1}
        v = np.concatenate([hist, u])[1:N + 1]                # v_k = u_{k-d}, k = 0..N-1
        # augmented single-input system: x~ = [x; v_{k-1}]
        m = n + 1
        Pt = np.zeros((m, m))
        Pt[:n, :n] = self.Phi
        Pt[:n, n] = self.Gamma1
        Bt = np.zeros(m)
        Bt[:n] = self.Gamma0
        Bt[n] = 1.0
        Ct = np.zeros(m)
        Ct[:n] = self.C
        Ct[n] = self.D
        xt = np.zeros(m)
        xt[:n] = self._x
        xt[n] = hist[0]
        M = min(_BLOCK, N)
        nb = -(-N // M)
        vp = np.zeros(nb * M)
        vp[:N] = v
        V = vp.reshape(nb, M).T                               # column j = block j
        # O[i] = C~ Pt^i ; markov[i] = C~ Pt^i B~ ; R[:, l] = Pt^{M-1-l} B~
        O = np.empty((M, m))
        powB = np.empty((M, m))                               # Pt^i B~
        row = Ct.copy()
        col = Bt.copy()
        for i in range(M):
            O[i] = row
            powB[i] = col
            row = row @ Pt
            col = Pt @ col
        PM = np.linalg.matrix_power(Pt, M)
        markov = O @ Bt                                  # C~ Pt^i B~, i = 0..M-1
        T = np.zeros((M, M))
        for i in range(1, M):
            T[i, :i] = markov[i - 1::-1][:i]
        R = powB[::-1].T                                      # (m, M)
        RV = R @ V                                            # (m, nb)
        X = np.empty((m, nb))
        for j in range(nb):
            X[:, j] = xt
            xt = PM @ xt + RV[:, j]
        Y = O @ X + T @ V
        return Y.T.reshape(-1)[:N].copy()

    # ----------------------------------------------------------------- frequency domain
    def freqresp(self, w: float | Sequence[float] | np.ndarray) -> np.ndarray | complex:
        """P(jω) exactly, delay included (a scalar for a scalar ω); see :func:`freqresp`."""
        val = freqresp(self.num, self.den, self.delay, w)
        return complex(val) if np.ndim(w) == 0 else val

    @property
    def static_gain(self) -> float:
        """P(0); ``inf`` (signed like the low-frequency gain) for an integrating process."""
        return static_gain(self.num, self.den)

    def phase(self, w: float) -> float:
        """Unwrapped phase of P(jω) in rad for ω > 0 (continuous, starts in (−π, π])."""
        return float(phase(self.num, self.den, self.delay, w))

    def ultimate(self) -> tuple[float, float]:
        """(K_u, ω_u): the lowest ω > 0 where the phase crosses −π, and K_u = 1/|P(jω_u)|.

        Returns ``(inf, inf)`` when the phase never reaches −π (e.g. a first- or second-order
        lag without delay).  For a negative-gain process the phase starts at −π; the point
        returned is then that of −P (a reverse-acting loop), with K_u > 0.
        """
        return ultimate(self.num, self.den, self.delay)

    def __reduce__(self) -> tuple:
        """Pickle/deepcopy by rebuilding from the model and restoring the state."""
        return (_rebuild, (self.num, self.den, self.delay, self.h, self.get_state()))

    def __repr__(self) -> str:
        return (f"LTIProcess(num={list(self.num)}, den={list(self.den)}, delay={self.delay}, "
                f"h={self.h})")


def _rebuild(num: tuple[float, ...], den: tuple[float, ...], delay: float, h: float,
             state: tuple[list[float], list[float]]) -> LTIProcess:
    p = LTIProcess(num, den, delay, h)
    p.set_state(*state)
    return p


__all__ = ["freqresp", "static_gain", "phase", "ultimate", "LTIProcess"]
