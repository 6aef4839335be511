"""The classic Åström–Hägglund relay autotuner: the baseline the new experiment must beat."""

from __future__ import annotations

import math
from typing import Any

from function_blocks.base import var_input, var_internal, var_output
from function_blocks.relay_experiment import DONE, RELAY, RelayExperiment


def ziegler_nichols(ku: float, tu: float) -> dict[str, dict[str, float]]:
    """Ziegler–Nichols from the ultimate point: PI 0.45K_u, T_u/1.2; PID 0.6K_u, T_u/2, T_u/8."""
    return {"pi": {"K": 0.45 * ku, "Ti": tu / 1.2},
            "pid": {"K": 0.6 * ku, "Ti": tu / 2.0, "Td": tu / 8.0}}


def amigo_ultimate(ku: float, tu: float, kappa: float) -> dict[str, dict[str, float]]:
    """AMIGO's ultimate-point rules, κ = 1/(K_p·K_u) (Åström & Hägglund 2006)."""
    return {"pi": {"K": 0.16 * ku, "Ti": tu / (1.0 + 4.5 * kappa)},
            "pid": {"K": (0.3 - 0.1 * kappa ** 4) * ku, "Ti": 0.6 * tu / (1.0 + 2.0 * kappa),
                    "Td": 0.15 * (1.0 - kappa) * tu / (1.0 - 0.95 * kappa)}}


class ClassicRelayAutotuner(RelayExperiment):
    """Symmetric relay ±d with hysteresis from the noise estimate, until stationary.

    ::

        FUNCTION_BLOCK ClassicRelayAutotuner EXTENDS RelayExperiment
        VAR_INPUT  (* and the front end's: start, abort, y, sensor_fault, u0, noise_samples,
                      noise_min, direction, y_min, y_max, timeout, min_hysteresis,
                      max_bad_samples, u_min, u_max *)
            relay_amplitude   : REAL := 1.0;   (* d *)
            hysteresis_factor : REAL := 3.0;   (* ε = k·σ_η (noise-free floor as Autotuner) *)
            x                 : REAL := 1.0;   (* low-pass; 1 = none (no extra phase lag) *)
            min_switches      : INT := 4;      (* never stationary before *)
            max_switches      : INT := 12;     (* DONE (stationary = FALSE) at this count *)
            tolerance         : REAL := 0.05;  (* relative agreement of periods, amplitudes *)
            process_gain      : REAL := NaN;   (* K_p for AMIGO's κ; NaN: estimate *)
        END_VAR
        VAR_OUTPUT  (* and the front end's: u, active, phase (IDLE NOISE RELAY DONE ABORT),
                       done, aborted, abort_reason, switches, t_period, elapsed_s, y0,
                       noise_sigma, drift, hysteresis, relay_high, relay_low, noise_free,
                       bad_samples *)
            Ku : REAL;  Tu : REAL;  amplitude : REAL;  (* a *)  arg_rad : REAL;
            stationary : BOOL;
        END_VAR
        VAR
            hi, lo : REAL;  (* extremes of y in the current half-period *)
            half_hi, half_lo, half_su, half_sy, half_dt : ARRAY[*] OF REAL;  (* per half *)
            su, sy, sdt : REAL;  periods, amps : ARRAY[*] OF REAL;  kp_est : REAL;
        END_VAR

    It composes the same parts as the ``Autotuner`` through their common front end
    ``RelayExperiment`` (variance estimator, low-pass, relay, the safety aborts and
    ``experiment()``), not the sequencer: the relay is ``Relay`` with γ = 1 and no ramp,
    and it has no design, chirp or ramp inputs to ignore. Its noise phase is the fixed
    ``noise_samples`` (the baseline as it was; ``noise_min`` is available).
    At switch k >= 3 the last full period P_k = t_k − t_{k−2} and the
    peak-to-peak 2a_k of y over it are measured; the oscillation is stationary when
    k >= min_switches and |P_k − P_{k−1}| <= tol·P_k and |a_k − a_{k−1}| <= tol·a_k.
    Then (or at max_switches) T_u = P_k, a = a_k and K_u = 4d/(π·a), the magnitude of the
    relay's describing function (4d/(πa))(√(1 − (ε/a)²) − jε/a): the point found is
    G(jω) = −1/N(a), |G| = 1/K_u at phase ``arg_rad`` = −π + arcsin(ε/a) (ω = 2π/T_u).

    Tuning from (K_u, T_u): Ziegler–Nichols always; AMIGO's ultimate-point rules when
    κ = 1/(K_p·K_u) is available. K_p is ``process_gain`` if given, else estimated as
    (mean y − y_ref)/(mean u − u0) over the last full period, accepted only when
    |mean u − u0| >= 0.1·d. A symmetric relay on a linear process keeps mean u ≈ u0, so
    K_p is usually *not* identifiable from it: then ``result()['rule']`` is
    'ziegler-nichols' and 'amigo' is None. Gains are magnitudes (the action is ``direction``).
    """

    END_CROSSINGS = 0  # it stops at a switch of its own (stationarity or max_switches)

    # VAR_INPUT
    x: float = var_input(1.0)
    min_switches: int = var_input(4)
    max_switches: int = var_input(12)
    tolerance: float = var_input(0.05)
    process_gain: float = var_input(math.nan)
    # VAR_OUTPUT
    Ku: float = var_output(math.nan)
    Tu: float = var_output(math.nan)
    amplitude: float = var_output(math.nan)
    arg_rad: float = var_output(math.nan)
    stationary: bool = var_output(False)
    # VAR
    hi: float = var_internal(-math.inf)  # current half-period
    lo: float = var_internal(math.inf)
    half_hi: list = var_internal()  # per completed half
    half_lo: list = var_internal()
    half_su: list = var_internal()
    half_sy: list = var_internal()
    half_dt: list = var_internal()
    su: float = var_internal(0.0)
    sy: float = var_internal(0.0)
    sdt: float = var_internal(0.0)
    periods: list = var_internal()
    amps: list = var_internal()
    kp_est: float = var_internal(math.nan)

    def _check_parameters(self) -> str:
        # forget the previous run's result first: a start that aborts on its parameters
        # must not report the old K_u, T_u and tuning
        for name in ("Ku", "Tu", "amplitude", "arg_rad", "kp_est"):
            setattr(self, name, math.nan)
        self.stationary = False
        self.design_name = "classic"
        problem = super()._check_parameters()
        if problem:
            return problem
        lo, hi, tol = self.min_switches, self.max_switches, self.tolerance
        if not (isinstance(lo, int) and isinstance(hi, int) and 3 <= lo <= hi):
            return f"need 3 <= min_switches <= max_switches, got {lo!r}, {hi!r}"
        if not (isinstance(tol, (int, float)) and 0.0 < tol < 1.0):
            return f"tolerance must be in (0, 1), got {tol!r}"
        pg = self.process_gain
        if not (isinstance(pg, (int, float)) and not isinstance(pg, bool)):
            return f"process_gain must be a number (NaN: estimate), got {pg!r}"
        self.n_sw = hi
        self.half_hi, self.half_lo, self.half_su, self.half_sy, self.half_dt = [], [], [], [], []
        self.periods, self.amps = [], []
        self._new_half()
        return ""

    def _new_half(self) -> None:
        self.hi, self.lo, self.su, self.sy, self.sdt = -math.inf, math.inf, 0.0, 0.0, 0.0

    def _name_on_error(self) -> None:
        self.design_name = "classic"

    def _meta_extra(self) -> dict[str, Any]:
        return {"gamma": 1.0, "t_chirp_start": math.nan, "chirp_length": 0.0,
                "chirp_duration": 0.0, "chirp_amplitude": 0.0, "chirp_f_end": math.nan}

    def _relay_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        fresh, dt, _, _, yf = self._relay_input(dt, t, y, ok)
        dev = self.lp.yf  # the filtered deviation from the reference
        r = self.relay
        u_prev = self.u
        n_before = r.switches
        r(dt, y=yf if ok else math.nan, reset=fresh)
        self.relay_high, self.relay_low = r.relay_high, r.relay_low
        # per-half-period statistics of the deviation (extremes) and of u, y (means)
        if ok:
            if dev > self.hi:
                self.hi = dev
            if dev < self.lo:
                self.lo = dev
        if n_before >= 1:
            self.su += u_prev * dt
            self.sy += dev * dt
            self.sdt += dt
        if r.switches != n_before:
            self.switches = r.switches
            self.t_period = r.t_period
            self.sw_times.append(t)
            if r.switches >= 2:
                self.half_hi.append(self.hi)
                self.half_lo.append(self.lo)
                self.half_su.append(self.su)
                self.half_sy.append(self.sy)
                self.half_dt.append(self.sdt)
            self._new_half()
            if self._stationary_check():
                return self._stop(DONE, "", t, y, yf)
            if r.done:
                self._evaluate(len(self.periods) - 1)
                return self._stop(DONE, "", t, y, yf)
        self._record(t, self._clamp(r.u), y, yf, RELAY)

    def _stationary_check(self) -> bool:
        times = self.relay.switch_times
        k = len(times)
        if k < 3:
            return False
        self.periods.append(times[-1] - times[-3])
        self.amps.append(0.5 * (max(self.half_hi[-2:]) - min(self.half_lo[-2:])))
        if k < self.min_switches or len(self.periods) < 2:
            return False
        p1, p0 = self.periods[-1], self.periods[-2]
        a1, a0 = self.amps[-1], self.amps[-2]
        tol = self.tolerance
        if abs(p1 - p0) <= tol * p1 and abs(a1 - a0) <= tol * a1:
            self.stationary = True
            self._evaluate(len(self.periods) - 1)
            return True
        return False

    def _evaluate(self, i: int) -> None:
        if i < 0:
            return
        d = float(self.relay_amplitude)
        a, tu = self.amps[i], self.periods[i]
        self.amplitude, self.Tu = a, tu
        self.Ku = 4.0 * d / (math.pi * a) if a > 0.0 else math.nan
        eps = self.hysteresis
        self.arg_rad = -math.pi + math.asin(eps / a) if 0.0 < eps < a else math.nan
        sdt = sum(self.half_dt[-2:])
        if sdt > 0.0:
            du = sum(self.half_su[-2:]) / sdt - self.u_op
            dy = sum(self.half_sy[-2:]) / sdt
            self.kp_est = dy / du if abs(du) >= 0.1 * d else math.nan

    def result(self) -> dict[str, Any]:
        """K_u, T_u, the point's phase, tunings (ZN; AMIGO if κ known), switches, duration."""
        ku, tu = self.Ku, self.Tu
        kp = self.process_gain if self.process_gain == self.process_gain else self.kp_est
        ok = ku == ku and tu == tu and ku > 0 and tu > 0
        zn = ziegler_nichols(ku, tu) if ok else None
        kappa = 1.0 / (abs(kp) * ku) if ok and kp == kp and kp != 0 else math.nan
        amigo = amigo_ultimate(ku, tu, kappa) if kappa == kappa else None
        best: dict[str, Any] = {"pi": None, "pid": None}
        best = amigo or zn or best
        note = ""
        if ok and amigo is None:
            note = ("AMIGO's ultimate-point rule needs the static gain K_p; the symmetric relay "
                    "kept mean u at u0 (|mean u − u0| < 0.1·d), so K_p was not identifiable"
                    if not kp == kp else f"K_p = {kp:g} gives no usable κ")
        return {
            "rule_note": note,
            "Ku": ku, "Tu": tu, "amplitude": self.amplitude, "hysteresis": self.hysteresis,
            "relay_amplitude": self.relay_amplitude, "phase_rad": self.arg_rad,
            "Kp": kp, "kappa": kappa, "stationary": self.stationary,
            "rule": "amigo" if amigo else ("ziegler-nichols" if zn else ""),
            "pi": best["pi"], "pid": best["pid"], "zn": zn, "amigo": amigo,
            "switches": self.switches, "duration_s": self.elapsed_s,
            "done": self.done, "aborted": self.aborted, "abort_reason": self.abort_reason,
        }


__all__ = ["ziegler_nichols", "amigo_ultimate", "ClassicRelayAutotuner"]
