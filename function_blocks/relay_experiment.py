"""The relay experiment's common front end: noise phase, reference, low-pass, relay, guards.

Both tuners compose the same parts — ``VarianceEstimator`` (noise and drift), ``LowPass``
(switch timing) and ``Relay`` — and share the safety guards and the record. The
next-generation sequencer (``Autotuner``) adds the asymmetric relay with its exponential
start, the chirp, the announced end and RelAuto; the classic tuner adds its symmetric relay
until stationary. Neither declares an input it ignores.
"""

from __future__ import annotations

import math
from typing import Any

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output
from function_blocks.lowpass import X_DEFAULT, LowPass
from function_blocks.relay import Relay
from function_blocks.variance import VarianceEstimator

IDLE, NOISE, RELAY, CHIRP, DONE, ABORT = "IDLE", "NOISE", "RELAY", "CHIRP", "DONE", "ABORT"
PHASES = (IDLE, NOISE, RELAY, CHIRP, DONE, ABORT)
NOISE_FREE_REL = 1e-9   # σ_η <= 1e-9·max(|y0|, 1) counts as noise free
NOISE_FREE_HYST = 1e-3  # hysteresis of a noise-free run: 1e-3·max(|y0|, 1)
DRIFT_SIGNIFICANCE = 3.0  # follow the estimated drift only when |a| > 3·(its std error)
DRIFT_CLEAR = 1.0   # the noise phase may end when |a|/se <= 1 (no drift to speak of) ...
DRIFT_KNOWN = 10.0  # ... or >= 10 (a drift, known to 10 %: extrapolated over the experiment)
_INF = math.inf


def _real(v: Any) -> bool:
    """A real number (int or float, NaN and inf included), not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    return _real(v) and math.isfinite(v)


class RelayExperiment(FunctionBlock):
    """Common front end of the relay experiments (not used on its own).

    ::

        FUNCTION_BLOCK RelayExperiment
        VAR_INPUT
            start        : BOOL;            (* rising edge starts an experiment *)
            abort        : BOOL;            (* operator abort (level); blocks a start *)
            y            : REAL;            (* measurement latched this scan *)
            sensor_fault : BOOL;            (* TRUE → ABORT *)
            u0           : REAL;            (* controller output at the start = operating point *)
            relay_amplitude  : REAL := 1.0; (* Δu *)
            hysteresis_factor: REAL := 3.0; (* ε = k·σ_η *)
            x                : REAL := 0.01;(* low-pass σ_des²/σ_η² *)
            noise_samples    : INT := 100;  (* valid samples of the noise phase (maximum) *)
            noise_min        : INT := 0;    (* >= 3: statistical stop from here on; <= 0:
                                               fixed length noise_samples *)
            direction        : STRING := 'direct';  (* or 'reverse' *)
            y_min, y_max     : REAL := -inf, inf;   (* y outside → ABORT *)
            timeout          : REAL := inf; (* s of total experiment time → ABORT *)
            min_hysteresis   : REAL := 0.0; (* ε >= this, always *)
            max_bad_samples  : INT := 3;    (* consecutive NaN/inf y tolerated (held) *)
            u_min, u_max     : REAL := -inf, inf;   (* output clamp *)
        END_VAR
        VAR_OUTPUT
            u : REAL;  active : BOOL;  phase : STRING;  (* IDLE NOISE RELAY CHIRP DONE ABORT *)
            done, aborted : BOOL;  abort_reason : STRING;  switches : INT;
            t_period, elapsed_s : REAL;  (* s *)
            y0, noise_sigma, drift, hysteresis, relay_high, relay_low : REAL;
            noise_free : BOOL;  bad_samples : INT;
        END_VAR
        VAR
            est : VarianceEstimator;  lp : LowPass;  relay : Relay;
            start_prev : BOOL;  n_sw : INT;  design_name : STRING;
            u_op, t_relay : REAL;  relay_fresh : BOOL;  ramp_used : REAL;
            bad_consec : INT;  drift_diff : REAL;
            sw_times : ARRAY[*] OF REAL;  t_end_crossing, drift_raw : REAL;
            n_noise : INT;  (* valid samples of the noise phase *)
            bad_index, buf_t, buf_u, buf_y, buf_yf, buf_phase : ARRAY[*] OF REAL;
            (* the record: sample indices, t, u, y, yf, phase name per sample *)
        END_VAR

    The guards (every scan, in this order): sensor_fault, abort, y outside [y_min, y_max],
    more than ``max_bad_samples`` consecutive non-finite y, t >= timeout → ABORT with the
    reason. The noise phase, the drift-following reference, the hysteresis and the relay
    input (the low-pass on the deviation from the reference) are described in the
    ``Autotuner`` header; a subclass sets the relay's shape (``_relay_shape``) and its
    relay scan (``_relay_scan``).
    """

    END_CROSSINGS = 1  # relay switches beyond n_sw the relay block is asked for

    start: bool = var_input(False)
    abort: bool = var_input(False)
    y: float = var_input(math.nan)
    sensor_fault: bool = var_input(False)
    u0: float = var_input(0.0)
    relay_amplitude: float = var_input(1.0)
    hysteresis_factor: float = var_input(3.0)
    x: float = var_input(X_DEFAULT)
    noise_samples: int = var_input(100)
    noise_min: int = var_input(0)
    direction: str = var_input("direct")
    y_min: float = var_input(-_INF)
    y_max: float = var_input(_INF)
    timeout: float = var_input(_INF)
    min_hysteresis: float = var_input(0.0)
    max_bad_samples: int = var_input(3)
    u_min: float = var_input(-_INF)
    u_max: float = var_input(_INF)
    u: float = var_output(0.0)
    active: bool = var_output(False)
    phase: str = var_output(IDLE)
    done: bool = var_output(False)
    aborted: bool = var_output(False)
    abort_reason: str = var_output("")
    switches: int = var_output(0)
    t_period: float = var_output(math.nan)
    elapsed_s: float = var_output(0.0)
    y0: float = var_output(math.nan)
    noise_sigma: float = var_output(math.nan)
    drift: float = var_output(math.nan)
    hysteresis: float = var_output(math.nan)
    relay_high: float = var_output(math.nan)
    relay_low: float = var_output(math.nan)
    noise_free: bool = var_output(False)
    bad_samples: int = var_output(0)
    est: VarianceEstimator = var_internal()
    lp: LowPass = var_internal()
    relay: Relay = var_internal()
    start_prev: bool = var_internal(False)
    n_sw: int = var_internal(2)
    design_name: str = var_internal("")
    u_op: float = var_internal(0.0)
    t_relay: float = var_internal(math.nan)
    relay_fresh: bool = var_internal(False)
    ramp_used: float = var_internal(math.nan)
    bad_consec: int = var_internal(0)
    drift_diff: float = var_internal(math.nan)
    sw_times: list = var_internal()
    t_end_crossing: float = var_internal(math.nan)
    drift_raw: float = var_internal(math.nan)
    n_noise: int = var_internal(0)
    bad_index: list = var_internal()
    buf_t: list = var_internal()
    buf_u: list = var_internal()
    buf_y: list = var_internal()
    buf_yf: list = var_internal()
    buf_phase: list = var_internal()

    # --- the scan -----------------------------------------------------------------
    def execute(self, dt: float) -> None:
        start = bool(self.start)
        edge = start and not self.start_prev
        self.start_prev = start
        if not self.active:
            if edge and not self.abort:
                if not self._begin():
                    return
            else:
                if self.phase == IDLE and _finite(self.u0):
                    self.u = self.u0
                return
        else:
            self.elapsed_s += dt
        t = self.elapsed_s
        y = self.y
        ok = isinstance(y, (int, float)) and y == y and y not in (_INF, -_INF)
        if not ok and not isinstance(y, (int, float)):
            y = math.nan
        reason = self._guard(t, y, ok)
        if reason:
            return self._stop(ABORT, reason, t, y, self.lp.yf)
        self._phase_scan(dt, t, y, ok)

    def _guard(self, t: float, y: float, ok: bool) -> str:
        """The safety checks of one scan: the abort reason, or '' to go on."""
        if self.sensor_fault:
            return "sensor fault flag set"
        if self.abort:
            return "operator abort"
        if ok:
            self.bad_consec = 0
            if y < self.y_min or y > self.y_max:
                return f"y = {y:g} outside [y_min, y_max] = [{self.y_min:g}, {self.y_max:g}]"
        else:
            self.bad_samples += 1
            self.bad_consec += 1
            self.bad_index.append(len(self.buf_t))
            if self.bad_consec > self.max_bad_samples:
                return (f"y not finite for {self.bad_consec} consecutive scans "
                        f"(max_bad_samples = {self.max_bad_samples})")
        if t >= self.timeout:
            return (f"timeout: {t:g} s >= {self.timeout:g} s in phase {self.phase} "
                    f"after {self.switches} switches")
        return ""

    def _phase_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        if self.phase == NOISE:
            self._noise_scan(dt, t, y, ok)
        else:
            self._relay_scan(dt, t, y, ok)

    def _relay_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        raise NotImplementedError  # pragma: no cover - the tuners define it

    def _noise_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        est = self.est
        est(dt, y=y)
        lp = self.lp
        lp(dt, y=y)
        self._record(t, self.u, y, lp.yf, NOISE)
        if est.ready or self._noise_settled():
            self.phase = RELAY
            self.relay_fresh = True

    def _noise_settled(self) -> bool:
        """The statistical stop of the noise phase: from ``noise_min`` valid samples on,
        as soon as the drift test is clear either way (see the Autotuner header)."""
        est, nm = self.est, self.noise_min
        if nm <= 0 or est.n < nm or est.n_e < 2:
            return False
        a, se = est.drift_ls, est.drift_se
        if not (a == a and se == se and se > 0.0):
            return True  # noise free (or no slope yet): nothing more to learn
        z = abs(a) / se
        return z <= DRIFT_CLEAR or z >= DRIFT_KNOWN

    def _end_crossings(self) -> int:
        """Relay switches beyond n_sw the relay block is asked for."""
        return self.END_CROSSINGS

    def _start_level(self) -> int:
        """The relay's first level: +1 high (the default), −1 low."""
        return 1

    def _relay_shape(self, t: float) -> tuple[float, float, float]:
        """(γ, ramp time, ramp start) of the relay: symmetric, no ramp by default."""
        return 1.0, 0.0, 1.0

    def _enter_relay(self, t: float) -> None:
        est = self.est
        sigma, a = est.sigma, est.drift_ls
        if not a == a:
            a = 0.0
        # Follow the drift only if it is significant (|a| > 3 standard errors): a noise
        # estimate of the slope, extrapolated over a long experiment, would walk the
        # reference away (measured: batch model 21, T = 1000 s, timed out without this).
        self.drift_raw, se = a, est.drift_se
        self.n_noise = est.n
        if se == se and abs(a) <= DRIFT_SIGNIFICANCE * se:
            a = 0.0
        t_mid = est.t_mean if est.t_mean == est.t_mean else t
        y0 = est.mean + a * (t - t_mid)
        self.drift_diff = est.drift
        scale = max(abs(y0), 1.0)
        noise_free = not (sigma == sigma and sigma > NOISE_FREE_REL * scale)
        eps = NOISE_FREE_HYST * scale if noise_free else self.hysteresis_factor * sigma
        mh = self.min_hysteresis
        if mh == mh and mh > eps:
            eps = mh
        gamma, tr, r0 = self._relay_shape(t)
        self.t_relay, self.y0, self.drift, self.noise_sigma = t, y0, a, sigma
        self.hysteresis, self.noise_free, self.ramp_used = eps, noise_free, tr
        lp = self.lp
        lp.sigma = 0.0 if noise_free else math.nan
        lp(0.0, y=0.0, reset=True)
        lp.reset = False
        r = self.relay
        r.y0, r.drift, r.hysteresis, r.u0 = y0, a, eps, self.u_op
        r.amplitude, r.gamma, r.direction, r.n_switches = (
            float(self.relay_amplitude), gamma, self.direction,
            self.n_sw + self._end_crossings())
        r.ramp_time, r.ramp_start, r.start_level = tr, r0, self._start_level()
        self.relay_fresh = False

    def _relay_input(self, dt: float, t: float, y: float,
                     ok: bool) -> tuple[bool, float, float, float, float]:
        """One relay scan's input: enter the relay on its first scan, then the low-pass on
        the deviation from the drift-following reference. (fresh, dt, t_rel, ref, yf)."""
        fresh = self.relay_fresh
        if fresh:
            self._enter_relay(t)
            dt = 0.0
        elif self.relay.switches == 0 and self.est.n < self.noise_samples:
            self._refine_hysteresis(dt, y)
        trel = t - self.t_relay
        ref = self.y0 + self.drift * trel
        lp = self.lp
        lp(dt, y=(y - ref) if ok else math.nan)
        return fresh, dt, trel, ref, ref + lp.yf

    def _refine_hysteresis(self, dt: float, y: float) -> None:
        """After a statistical stop of the noise phase: σ_η (only σ_η: y0 and the drift
        stay latched) goes on learning from the one-step difference until switch 1 or
        ``noise_samples`` valid samples in all, and ε follows it. Before switch 1 the
        exponential start moves y by a fraction of ε per scan, which adds little to the
        difference's variance, so ε ends on about as many samples as the fixed-length phase
        (see the Autotuner header: the short phase's cost was the spread of ε, not the
        missing rest samples)."""
        est = self.est
        est(dt, y=y)
        sigma = est.sigma
        if self.noise_free or not (sigma == sigma and sigma > 0.0):
            return
        eps = self.hysteresis_factor * sigma
        mh = self.min_hysteresis
        if mh == mh and mh > eps:
            eps = mh
        self.noise_sigma, self.hysteresis = sigma, eps
        self.relay.hysteresis = eps

    # --- helpers ------------------------------------------------------------------
    def _clamp(self, u: float) -> float:
        lo, hi = self.u_min, self.u_max
        u = hi if u > hi else u
        u = lo if u < lo else u
        self.u = u
        return u

    def _record(self, t: float, u: float, y: float, yf: float, phase: str) -> None:
        self.buf_t.append(t)
        self.buf_u.append(u)
        self.buf_y.append(y)
        self.buf_yf.append(yf)
        self.buf_phase.append(phase)

    def _stop(self, phase: str, reason: str, t: float, y: float, yf: float) -> None:
        """End the experiment in this scan: record its sample, release the output."""
        if self.active:
            self._record(t, self.u, y, yf, self.phase)
        self.active = False
        self.phase = phase
        self.done = phase == DONE
        self.aborted = phase == ABORT
        self.abort_reason = reason

    def _reset(self) -> None:
        """Forget the previous experiment (at every start, before the parameter check)."""
        self.done = self.aborted = False
        self.abort_reason = ""
        self.elapsed_s = 0.0
        self.switches = self.bad_samples = self.bad_consec = 0
        for name in ("t_period", "y0", "noise_sigma", "drift", "hysteresis", "relay_high",
                     "relay_low", "t_relay", "ramp_used", "drift_raw", "drift_diff",
                     "t_end_crossing"):
            setattr(self, name, math.nan)
        self.noise_free = False
        self.n_noise = 0
        self.buf_t, self.buf_u, self.buf_y, self.buf_yf, self.buf_phase = [], [], [], [], []
        self.sw_times = []
        self.bad_index = []

    def _begin(self) -> bool:
        """Validate the parameters and latch the operating point; False → ABORT."""
        self._reset()
        problem = self._check_parameters()
        if problem:
            self._name_on_error()
            self.active = False
            self._stop(ABORT, problem, 0.0, math.nan, math.nan)
            return False
        self.u_op = float(self.u0)
        self.u = self.u_op
        self.est.clear()
        self.est.n_ready = int(self.noise_samples)
        self.lp.cold_start()
        self.lp.x = self.x
        self.relay.cold_start()
        self._start_parts()
        self.active = True
        self.phase = NOISE
        self._clamp(self.u_op)
        return True

    def _name_on_error(self) -> None:
        """The design name reported when the parameters are rejected."""

    def _start_parts(self) -> None:
        """Cold-start a subclass's own parts at the start."""

    def _check_parameters(self) -> str:
        """The common parameter checks, lazily and in order (a check may only compare
        values the earlier ones have validated); '' when all pass."""
        checks = [
            (lambda: _finite(self.u0), lambda: f"u0 must be finite, got {self.u0!r}"),
            (lambda: _finite(self.relay_amplitude) and self.relay_amplitude > 0,
             lambda: f"relay_amplitude must be finite and > 0, got {self.relay_amplitude!r}"),
            (lambda: _finite(self.hysteresis_factor) and self.hysteresis_factor >= 0,
             lambda: "hysteresis_factor must be finite and >= 0, got "
                     f"{self.hysteresis_factor!r}"),
            (lambda: isinstance(self.noise_samples, int) and self.noise_samples >= 3,
             lambda: f"noise_samples must be an int >= 3, got {self.noise_samples!r}"),
            (lambda: isinstance(self.noise_min, int) and not isinstance(self.noise_min, bool)
             and (self.noise_min <= 0 or self.noise_min >= 3),
             lambda: f"noise_min must be an int, <= 0 (fixed length) or >= 3, got "
                     f"{self.noise_min!r}"),
            (lambda: self.direction in ("direct", "reverse"),
             lambda: f"direction must be 'direct' or 'reverse', got {self.direction!r}"),
            (lambda: _real(self.y_min) and _real(self.y_max) and self.y_min < self.y_max,
             lambda: f"need y_min < y_max, got [{self.y_min!r}, {self.y_max!r}]"),
            (lambda: _real(self.timeout) and self.timeout > 0,
             lambda: f"timeout must be > 0, got {self.timeout!r}"),
            (lambda: _real(self.u_min) and _real(self.u_max)
             and self.u_min <= self.u0 <= self.u_max,
             lambda: f"need u_min <= u0 <= u_max, got {self.u_min!r} <= {self.u0!r} <= "
                     f"{self.u_max!r}"),
            (lambda: isinstance(self.max_bad_samples, int) and self.max_bad_samples >= 0,
             lambda: f"max_bad_samples must be an int >= 0, got {self.max_bad_samples!r}"),
            # used only later in the experiment (relay entry): checked here, so that a
            # wrong type aborts at the start instead of raising in the middle of it
            (lambda: _real(self.x), lambda: f"x must be a number, got {self.x!r}"),
            (lambda: _real(self.min_hysteresis),
             lambda: f"min_hysteresis must be a number, got {self.min_hysteresis!r}"),
        ]
        for good, message in checks:
            if not good():
                return message()
        return ""

    # --- the hand-over ------------------------------------------------------------
    def _meta_extra(self) -> dict[str, Any]:
        """A subclass's own meta entries (design, relay shape, chirp, ...)."""
        return {}

    def experiment(self) -> dict[str, Any]:
        """The recorded experiment (also of an aborted or running one): lists and meta."""
        t = list(self.buf_t)
        n = len(t)
        r = self.relay
        h = (t[-1] - t[0]) / (n - 1) if n >= 2 else math.nan
        times = list(self.sw_times)
        meta = {
            "h": h, "y0": self.y0, "u0": self.u_op, "noise_sigma": self.noise_sigma,
            "drift": self.drift, "drift_estimated": self.drift_raw,
            "drift_diff": self.drift_diff, "hysteresis": self.hysteresis,
            "relay_high": self.relay_high, "relay_low": self.relay_low,
            "switch_times": times, "t_end_crossing": self.t_end_crossing,
            "t_period": self.t_period, "design": self.design_name,
            "direction": self.direction,
            "relay_amplitude": (r.amp_eff if times else float(self.relay_amplitude)
                                if _real(self.relay_amplitude) else math.nan),
            "relay_amplitude_requested": self.relay_amplitude,
            "hysteresis_factor": self.hysteresis_factor, "x": self.x,
            "noise_free": self.noise_free, "noise_samples": self.noise_samples,
            "t_relay_start": self.t_relay, "ramp_time": self.ramp_used,
            "bad_samples": self.bad_samples, "bad_indices": list(self.bad_index),
            "noise_samples_used": self.n_noise,
            "sigma_samples": self.est.n, "noise_min": self.noise_min,
        }
        meta.update(self._meta_extra())
        meta.update({"done": self.done, "aborted": self.aborted,
                     "abort_reason": self.abort_reason})
        return {"t": t, "u": list(self.buf_u), "y": list(self.buf_y), "yf": list(self.buf_yf),
                "phase": list(self.buf_phase), "meta": meta}


__all__ = ["IDLE", "NOISE", "RELAY", "CHIRP", "DONE", "ABORT", "PHASES", "NOISE_FREE_REL",
           "NOISE_FREE_HYST", "DRIFT_SIGNIFICANCE", "DRIFT_CLEAR", "DRIFT_KNOWN",
           "RelayExperiment"]
