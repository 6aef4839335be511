"""The next-generation relay experiment: noise → relay → chirp (Hansson et al., II-A)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output
from function_blocks.chirp import Chirp
from function_blocks.lowpass import X_DEFAULT, LowPass
from function_blocks.relay import RAMP_START, Relay
from function_blocks.variance import VarianceEstimator

IDLE, NOISE, RELAY, CHIRP, DONE, ABORT = "IDLE", "NOISE", "RELAY", "CHIRP", "DONE", "ABORT"
PHASES = (IDLE, NOISE, RELAY, CHIRP, DONE, ABORT)
NOISE_FREE_REL = 1e-9   # σ_η <= 1e-9·max(|y0|, 1) counts as noise free
NOISE_FREE_HYST = 1e-3  # hysteresis of a noise-free run: 1e-3·max(|y0|, 1)
DRIFT_SIGNIFICANCE = 3.0  # follow the estimated drift only when |a| > 3·(its std error)
SW1_LOW_FACTOR = 0.7  # predicted low level after switch 1 = this × (relay start → switch 1)
_INF = math.inf

_DESIGN_RE = re.compile(r"^\s*rel(\d+)ch(\d+(?:\.\d+)?)\s*$", re.IGNORECASE)
_AUTO_RE = re.compile(r"^\s*relauto\s*$", re.IGNORECASE)
DRIFT_CLEAR = 1.0   # the noise phase may end when |a|/se <= 1 (no drift to speak of) ...
DRIFT_KNOWN = 10.0  # ... or >= 10 (a drift, known to 10 %: extrapolated over the experiment)


@dataclass(frozen=True)
class Design:
    """Experiment design: ``switches`` relay switches, then a chirp of ``chirp_length``·T_period.

    The paper's names: ``Rel2Ch0``, ``Rel2Ch2``, ``Rel3Ch0`` (``Design.parse`` / ``str``).
    A chirp needs T_period, hence at least two switches. ``RelAuto`` (``auto``): relay
    switches until the identification reports the model certain (input ``certain``), the
    time limit or ``max_switches``; ``switches`` is then the minimum before it may stop (1).
    """

    switches: int
    chirp_length: float = 0.0
    auto: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.switches, int) or isinstance(self.switches, bool):
            raise ValueError(f"Design: switches must be an int, got {self.switches!r}")
        if self.switches < 1:
            raise ValueError(f"Design: switches must be >= 1, got {self.switches}")
        c = float(self.chirp_length)
        if not (0.0 <= c < _INF):
            raise ValueError(f"Design: chirp_length must be finite and >= 0, got {c}")
        if c > 0.0 and self.switches < 2:
            raise ValueError("Design: a chirp needs T_period, i.e. at least 2 relay switches")
        object.__setattr__(self, "chirp_length", c)

    @classmethod
    def parse(cls, text: str | Design) -> Design:
        """``"Rel2Ch2"`` → Design(2, 2.0); a Design passes through; ValueError otherwise."""
        if isinstance(text, Design):
            return text
        if _AUTO_RE.match(str(text)):
            return cls(1, 0.0, auto=True)
        m = _DESIGN_RE.match(str(text))
        if not m:
            raise ValueError(f"Design: {text!r} is not of the form 'Rel<N>Ch<x>' (e.g. Rel2Ch2)")
        return cls(int(m.group(1)), float(m.group(2)))

    def __str__(self) -> str:
        if self.auto:
            return "RelAuto"
        return f"Rel{self.switches}Ch{self.chirp_length:g}"


def _real(v: Any) -> bool:
    """A real number (int or float, NaN and inf included), not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    return _real(v) and math.isfinite(v)


class Autotuner(FunctionBlock):
    """Experiment sequencer IDLE → NOISE → RELAY → CHIRP → DONE (or ABORT).

    ::

        FUNCTION_BLOCK Autotuner
        VAR_INPUT
            start        : BOOL;            (* rising edge starts an experiment *)
            abort        : BOOL;            (* operator abort (level); blocks a start *)
            y            : REAL;            (* measurement latched this scan *)
            sensor_fault : BOOL;            (* TRUE → ABORT *)
            u0           : REAL;            (* controller output at the start = operating point *)
            design       : STRING := 'Rel2Ch2';  (* or a Design *)
            relay_amplitude  : REAL := 1.0; (* Δu *)
            gamma            : REAL := 2.0; (* low level u0 − γΔu *)
            hysteresis_factor: REAL := 3.0; (* ε = k·σ_η *)
            x                : REAL := 0.01;(* low-pass σ_des²/σ_η² *)
            noise_samples    : INT := 100;  (* valid samples of the noise phase (maximum) *)
            noise_min        : INT := 0;    (* >= 3: statistical stop from here on; <= 0:
                                               fixed length noise_samples *)
            direction        : STRING := 'direct';  (* or 'reverse' *)
            y_min, y_max     : REAL := -inf, inf;   (* y outside → ABORT *)
            timeout          : REAL := inf; (* s of total experiment time → ABORT *)
            ramp_time        : REAL := NaN; (* exponential start A0 → Δu; NaN: the
                                               duration of noise_samples scans; <= 0: none *)
            ramp_start       : REAL := 1/64;(* A0/Δu *)
            min_hysteresis   : REAL := 0.0; (* ε >= this, always *)
            max_bad_samples  : INT := 3;    (* consecutive NaN/inf y tolerated (held) *)
            chirp_amplitude  : REAL := NaN; (* NaN: the relay's Δu_eff *)
            certain          : BOOL := FALSE; (* RelAuto: the worker reports the model
                                               certain → DONE in this scan *)
            auto_max_switches: INT := 6;    (* RelAuto: DONE at crossing max + 1 *)
            auto_time_limit  : REAL := NaN; (* RelAuto: s; DONE at the first crossing after
                                               it (NaN: none) *)
            u_min, u_max     : REAL := -inf, inf;   (* output clamp *)
        END_VAR
        VAR_OUTPUT
            u : REAL;  active : BOOL;  phase : STRING;  (* IDLE NOISE RELAY CHIRP DONE ABORT *)
            done, aborted : BOOL;  abort_reason : STRING;  switches : INT;
            t_period, remaining_s, elapsed_s : REAL;  (* s; remaining_s NaN until known *)
            y0, noise_sigma, drift, hysteresis, relay_high, relay_low : REAL;
            noise_free : BOOL;  bad_samples : INT;
            expected_end_s : REAL;  (* announced end of the experiment, s from the start *)
            checkpoint : INT;       (* RelAuto: complete RelK records so far (K) *)
        END_VAR
        VAR
            est : VarianceEstimator;  lp : LowPass;  relay : Relay;  chirp : Chirp;
            start_prev : BOOL;  n_sw : INT;  ch_len : REAL;  design_name : STRING;
            u_op, t_relay, t_chirp : REAL;  relay_fresh : BOOL;  ramp_used : REAL;
            bad_consec : INT;  drift_diff, pred_next, pred_end : REAL;
            sw_times : ARRAY[*] OF REAL;  t_end_crossing, drift_raw : REAL;
            bad_index, buf_t, buf_u, buf_y, buf_yf, buf_phase : ARRAY[*] OF REAL;
            (* the record: sample indices, t, u, y, yf, phase name per sample *)
            predictions : ARRAY[*] OF REAL;  (* announcements: event, at_s, end_s *)
            auto : BOOL;  auto_stop : STRING;  all_times : ARRAY[*] OF REAL;
        END_VAR

    Time: the start scan is t = 0, each later scan adds its dt; one sample per active scan
    is recorded (t, u computed in that scan, y latched in that scan, yf, phase).

    NOISE: u = u0; the estimator collects ``noise_samples`` valid y (σ_η, drift a, mean);
    the low-pass runs on y. RELAY starts on the next scan, at t_r: the reference is
    y_ref(t) = y0 + a·(t − t_r) with y0 = mean(y) + a·(t_r − t̄) (t̄: mean time of the noise
    samples), i.e. the least-squares line through the noise phase extrapolated; a is the
    estimator's ``drift_ls``, set to 0 unless it exceeds 3 standard errors (the paper's
    statistical test; meta ``drift_estimated`` keeps the raw value; the paper's Σe/Σh is
    in meta ``drift_diff``: same mean, ~4×
    the scatter at n = 100, too much to extrapolate over a whole experiment); hysteresis
    ε = max(k·σ_η, min_hysteresis). The low-pass is re-initialised and run on the
    deviation y − y_ref (yf = y_ref + filtered deviation), so a drift is not lagged into a
    false switch. Noise free (σ_η NaN or <= 1e-9·max(|y0|, 1), e.g. a clean
    simulation): ε = max(1e-3·max(|y0|, 1), min_hysteresis) and the low-pass is a
    pass-through. The relay (see ``Relay``) counts a switch at every level change after the
    ramp start. "N relay switches" (the paper's RelN): the relay output changes level N
    times, and the response to the last level is observed until the filtered signal
    crosses the hysteresis again — crossing N+1, where switch N+1 would be (its time is
    meta ``t_end_crossing``; that level is never applied). So Rel2 applies high (the
    ramp), low, high. At crossing N+1: Ch0 → DONE in that scan; otherwise CHIRP from that
    scan, with u = u0 + s·A·sin φ, s the direction switch N+1 would have had, A =
    chirp_amplitude or Δu_eff, length chirp_length·T_period (see ``Chirp``), then DONE.
    T_period is the longest time between subsequent switches, the last interval (switch N
    to crossing N+1) included. Ending at switch N instead would cut the response to the
    last level off the record; ending at crossing N+1 keeps it, which is what the fit needs.

    Noise phase length (issue 11): ``noise_samples`` is the maximum. With ``noise_min`` >= 3
    the phase ends earlier, at the first valid sample n >= noise_min at which the drift test
    is clear either way: |a|/se <= 1 (no drift to speak of) or |a|/se >= 10 (a drift known
    to 10 %, safe to extrapolate); an ambiguous drift keeps collecting to the maximum. σ_η's
    relative standard error for white noise is ≈ 0.87/√n (0.16 at n = 30), which the
    hysteresis tolerates. The default is the fixed length: measured on the batch (10 hard
    processes × 3 seeds, BENCHMARKS.md "Experiment (issue 11)") noise_min = 30 cut the time
    by ~16 % but doubled the best-model ν-gap median of Rel2Ch0 (0.070 → 0.143): the rest
    before the excitation is information for the fit, not only for σ_η. RelAuto, which stops
    on the model's certainty, is the design to combine with a short noise phase.

    Announced end: ``expected_end_s`` (and meta ``predictions``: event, at_s, end_s) is
    published at the relay start — NaN there, since nothing of the process's time scale has
    been measured yet (RelAuto: its time limit) — and refined at every switch. After switch
    1 the low level is predicted as 0.7 × (relay start → switch 1), from the batch.
    Predicted time: from switch 2 on, remaining_s = predicted end − t, where each remaining
    level (up to crossing N+1) lasts as long as the last observed one of the same level;
    before a high level has been observed (switches 1→2 give only the low one) it is taken
    as γ × the low one (the area balance of a stationary oscillation of an integrating
    process); T_period grows with the predicted intervals, and the chirp adds
    chirp_length·T_period. Once crossing N+1 is seen the rest (the chirp) is known exactly.
    The prediction made at switch 2 guesses the last level's duration: the tests bound its
    error by 30 % of the remaining time on model 41 (Rel2Ch2, Rel3Ch2).

    RelAuto (``design: RelAuto``): the relay keeps switching; every crossing k+1 >= 2
    completes a RelK record (``checkpoint`` = k; meta switch_times = the first k switches,
    t_end_crossing = that crossing), which the program hands to the identification worker
    without waiting. ``certain`` TRUE (set by the program from the worker's answer) ends the
    experiment DONE in that scan; otherwise it ends DONE at the first crossing after
    ``auto_time_limit`` or at crossing ``auto_max_switches`` + 1 (meta ``auto_stop`` says
    which). The scan never waits for the worker.

    Final scan (DONE or ABORT): active goes FALSE in that scan, no new output is computed
    (u holds the previous value; a program must not apply u while not active); the sample
    of that scan is still recorded (phase = the phase it ended in). ``done`` stays TRUE until
    the next start. A start edge while active, or while ``abort`` is TRUE, is ignored.

    ABORT (abort_reason says which): invalid parameters at start, sensor_fault, abort,
    y outside [y_min, y_max], more than ``max_bad_samples`` consecutive non-finite y, and
    t >= timeout (e.g. a process that never leaves the hysteresis band). A single non-finite
    y is recorded as it came (meta ``bad_indices`` lists those samples, for the worker to
    mask), counted in ``bad_samples``; the filter holds and no switching decision is made
    on it. No exception is raised in the scan for bad input; u is clamped to [u_min, u_max].
    """

    END_CROSSINGS = 1  # the relay phase ends at hysteresis crossing N + 1 (see above)

    # VAR_INPUT
    start: bool = var_input(False)
    abort: bool = var_input(False)
    y: float = var_input(math.nan)
    sensor_fault: bool = var_input(False)
    u0: float = var_input(0.0)
    design: str = var_input("Rel2Ch2")
    relay_amplitude: float = var_input(1.0)
    gamma: float = var_input(2.0)
    hysteresis_factor: float = var_input(3.0)
    x: float = var_input(X_DEFAULT)
    noise_samples: int = var_input(100)
    noise_min: int = var_input(0)
    direction: str = var_input("direct")
    y_min: float = var_input(-_INF)
    y_max: float = var_input(_INF)
    timeout: float = var_input(_INF)
    ramp_time: float = var_input(math.nan)
    ramp_start: float = var_input(RAMP_START)
    min_hysteresis: float = var_input(0.0)
    max_bad_samples: int = var_input(3)
    chirp_amplitude: float = var_input(math.nan)
    u_min: float = var_input(-_INF)
    u_max: float = var_input(_INF)
    certain: bool = var_input(False)
    auto_max_switches: int = var_input(6)
    auto_time_limit: float = var_input(math.nan)
    # VAR_OUTPUT
    u: float = var_output(0.0)
    active: bool = var_output(False)
    phase: str = var_output(IDLE)
    done: bool = var_output(False)
    aborted: bool = var_output(False)
    abort_reason: str = var_output("")
    switches: int = var_output(0)
    t_period: float = var_output(math.nan)
    remaining_s: float = var_output(math.nan)
    elapsed_s: float = var_output(0.0)
    y0: float = var_output(math.nan)
    noise_sigma: float = var_output(math.nan)
    drift: float = var_output(math.nan)
    hysteresis: float = var_output(math.nan)
    relay_high: float = var_output(math.nan)
    relay_low: float = var_output(math.nan)
    noise_free: bool = var_output(False)
    bad_samples: int = var_output(0)
    expected_end_s: float = var_output(math.nan)
    checkpoint: int = var_output(0)
    # VAR
    est: VarianceEstimator = var_internal()
    lp: LowPass = var_internal()
    relay: Relay = var_internal()
    chirp: Chirp = var_internal()
    start_prev: bool = var_internal(False)
    n_sw: int = var_internal(2)
    ch_len: float = var_internal(0.0)
    design_name: str = var_internal("")
    u_op: float = var_internal(0.0)
    t_relay: float = var_internal(math.nan)
    t_chirp: float = var_internal(math.nan)
    relay_fresh: bool = var_internal(False)
    ramp_used: float = var_internal(math.nan)
    bad_consec: int = var_internal(0)
    drift_diff: float = var_internal(math.nan)
    pred_next: float = var_internal(math.nan)
    pred_end: float = var_internal(math.nan)
    sw_times: list = var_internal()
    t_end_crossing: float = var_internal(math.nan)
    drift_raw: float = var_internal(math.nan)
    bad_index: list = var_internal()
    predictions: list = var_internal()
    auto: bool = var_internal(False)
    auto_stop: str = var_internal("")
    all_times: list = var_internal()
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
        yf = self.lp.yf
        if self.sensor_fault:
            return self._stop(ABORT, "sensor fault flag set", t, y, yf)
        if self.abort:
            return self._stop(ABORT, "operator abort", t, y, yf)
        if ok:
            self.bad_consec = 0
            if y < self.y_min or y > self.y_max:
                return self._stop(
                    ABORT, f"y = {y:g} outside [y_min, y_max] = [{self.y_min:g}, {self.y_max:g}]",
                    t, y, yf)
        else:
            self.bad_samples += 1
            self.bad_consec += 1
            self.bad_index.append(len(self.buf_t))
            if self.bad_consec > self.max_bad_samples:
                return self._stop(
                    ABORT, f"y not finite for {self.bad_consec} consecutive scans "
                    f"(max_bad_samples = {self.max_bad_samples})", t, y, yf)
        if t >= self.timeout:
            return self._stop(
                ABORT, f"timeout: {t:g} s >= {self.timeout:g} s in phase {self.phase} "
                f"after {self.switches} switches", t, y, yf)
        phase = self.phase
        if phase == NOISE:
            self._noise_scan(dt, t, y, ok)
        elif phase == RELAY:
            self._relay_scan(dt, t, y, ok)
        else:
            self._chirp_scan(dt, t, y)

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
        """The statistical stop of the noise phase (see the header): from ``noise_min``
        valid samples on, as soon as the drift test is clear either way."""
        est, nm = self.est, self.noise_min
        if nm <= 0 or est.n < nm or est.n_e < 2:
            return False
        a, se = est.drift_ls, est.drift_se
        if not (a == a and se == se and se > 0.0):
            return True  # noise free (or no slope yet): nothing more to learn
        z = abs(a) / se
        return z <= DRIFT_CLEAR or z >= DRIFT_KNOWN

    def _announce(self, t: float, event: str) -> None:
        """Publish the expected end (experiment time) and keep it for the report."""
        end = self.t_relay + self.pred_end if self.pred_end == self.pred_end else math.nan
        if self.auto:
            tl = self.auto_time_limit
            end = tl if tl == tl and tl < _INF else math.nan
        self.expected_end_s = end
        self.predictions.append({"event": event, "at_s": t, "end_s": end})

    def _enter_relay(self, t: float) -> None:
        est = self.est
        sigma, a = est.sigma, est.drift_ls
        if not a == a:
            a = 0.0
        # Follow the drift only if it is significant (|a| > 3 standard errors): a noise
        # estimate of the slope, extrapolated over a long experiment, would walk the
        # reference away (measured: batch model 21, T = 1000 s, timed out without this).
        self.drift_raw, se = a, est.drift_se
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
        tr = self.ramp_time
        if not tr == tr:
            # the duration of a full-length noise phase (noise_samples scans)
            tr = t * self.noise_samples / max(len(self.buf_t), 1)
        self.t_relay, self.y0, self.drift, self.noise_sigma = t, y0, a, sigma
        self.hysteresis, self.noise_free, self.ramp_used = eps, noise_free, tr
        lp = self.lp
        lp.sigma = 0.0 if noise_free else math.nan
        lp(0.0, y=0.0, reset=True)
        lp.reset = False
        r = self.relay
        r.y0, r.drift, r.hysteresis, r.u0 = y0, a, eps, self.u_op
        r.amplitude, r.gamma, r.direction, r.n_switches = (
            float(self.relay_amplitude), float(self.gamma), self.direction,
            self.n_sw + self.END_CROSSINGS)
        r.ramp_time, r.ramp_start = tr, float(self.ramp_start)
        self.relay_fresh = False
        self.pred_end = math.nan
        self._announce(t, "relay start")

    def _relay_input(self, dt: float, t: float, y: float,
                     ok: bool) -> tuple[bool, float, float, float, float]:
        """One relay scan's input: enter the relay on its first scan, then the low-pass on
        the deviation from the drift-following reference. (fresh, dt, t_rel, ref, yf)."""
        fresh = self.relay_fresh
        if fresh:
            self._enter_relay(t)
            dt = 0.0
        trel = t - self.t_relay
        ref = self.y0 + self.drift * trel
        lp = self.lp
        lp(dt, y=(y - ref) if ok else math.nan)
        return fresh, dt, trel, ref, ref + lp.yf

    def _relay_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        fresh, dt, trel, _, yf = self._relay_input(dt, t, y, ok)
        r = self.relay
        n_before = r.switches
        r(dt, y=yf if ok else math.nan, reset=fresh)
        self.relay_high, self.relay_low = r.relay_high, r.relay_low
        if self.auto:
            if self._auto_scan(t, y, yf, r.switches != n_before):
                return
        elif r.switches != n_before:
            # crossing N+1 ends the relay phase: it is not a switch (its level is never
            # applied), but its interval counts for T_period
            self.switches = min(r.switches, self.n_sw)
            self.t_period = r.t_period
            if r.switches <= self.n_sw:
                self.sw_times.append(t)
            else:
                self.t_end_crossing = t
            if r.done:
                if self.ch_len > 0.0:
                    return self._enter_chirp(t, y, yf)
                return self._stop(DONE, "", t, y, yf)
            self._predict(trel)
            self._announce(t, f"switch {self.switches}")
        elif self.switches >= 1 and trel > self.pred_next:
            self._predict(trel)
        if self.switches >= 1 and self.pred_end == self.pred_end:
            self.remaining_s = max(self.pred_end - trel, 0.0)
        self._record(t, self._clamp(r.u), y, yf, RELAY)

    def _predict(self, trel: float) -> None:
        """Predicted next switch and end (relay time) from the observed level durations."""
        times = self.relay.switch_times
        c = len(times)
        if c < 1:
            return
        d_low = d_high = math.nan
        if c == 1:  # only the first switch: the low level as a fixed fraction of its time
            d_low = SW1_LOW_FACTOR * times[0]
        for k in range(1, c):  # interval after switch k; odd k: low level
            if k % 2:
                d_low = times[k] - times[k - 1]
            else:
                d_high = times[k] - times[k - 1]
        tp = self.relay.t_period
        t_last = times[-1]
        first = True
        for k in range(c, self.n_sw + self.END_CROSSINGS):
            d = d_low if k % 2 else d_high
            if not d == d:  # no high level observed yet: area balance, γ·(low duration)
                d = self.relay.gamma * d_low
            t_next = t_last + d
            if first:
                t_next = max(t_next, trel)
                self.pred_next = t_next
                first = False
            gap = t_next - t_last
            tp = gap if not tp == tp or gap > tp else tp
            t_last = t_next
        if first:
            self.pred_next = _INF
        self.pred_end = t_last + self.ch_len * tp

    def _auto_scan(self, t: float, y: float, yf: float, switched: bool) -> bool:
        """RelAuto: every crossing from the second on completes a RelK record (checkpoint
        K = crossings − 1, for the worker); stop when ``certain``, at the time limit or at
        ``auto_max_switches``. True when the experiment ended in this scan."""
        r = self.relay
        if switched:
            self.all_times.append(t)
            self.t_period = r.t_period
            n = r.switches
            self.switches = n
            if n >= 2:
                self.checkpoint = n - 1
                self.sw_times = self.all_times[:-1]
                self.t_end_crossing = t
            tl = self.auto_time_limit
            reason = ""
            if n > self.n_sw:
                reason = f"auto_max_switches = {self.n_sw}"
            elif n >= 2 and tl == tl and t >= tl:
                reason = f"time limit {tl:g} s"
            if reason:
                self.switches = n - 1
                self.auto_stop = reason
                self._stop(DONE, "", t, y, yf)
                return True
            self._announce(t, f"switch {n}")
        if self.certain and self.checkpoint >= 1:
            self.auto_stop = f"certain at checkpoint {self.checkpoint}"
            self._stop(DONE, "", t, y, yf)
            return True
        tl = self.auto_time_limit
        if tl == tl:
            self.remaining_s = max(tl - t, 0.0)
        return False

    def _enter_chirp(self, t: float, y: float, yf: float) -> None:
        r = self.relay
        amp = self.chirp_amplitude
        if not (amp == amp and 0.0 < amp < _INF):
            amp = r.amp_eff
        ch = self.chirp
        ch.u0, ch.amplitude, ch.t_period = self.u_op, amp, r.t_period
        ch.chirp_length, ch.sign, ch.reset = self.ch_len, (1.0 if r.level > 0 else -1.0), True
        ch(0.0)
        ch.reset = False
        self.t_chirp = t
        self.phase = CHIRP
        if ch.done:  # invalid T_period: nothing to sweep
            return self._stop(DONE, "", t, y, yf)
        self.remaining_s = ch.duration
        self._record(t, self._clamp(ch.u), y, yf, CHIRP)

    def _chirp_scan(self, dt: float, t: float, y: float) -> None:
        lp = self.lp
        ref = self.y0 + self.drift * (t - self.t_relay)
        lp(dt, y=(y - ref))
        yf = ref + lp.yf
        ch = self.chirp
        ch(dt)
        if ch.done:
            return self._stop(DONE, "", t, y, yf)
        self.remaining_s = max(ch.duration - ch.t, 0.0)
        self._record(t, self._clamp(ch.u), y, yf, CHIRP)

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
        self.remaining_s = 0.0 if phase == DONE else math.nan

    def _begin(self) -> bool:
        """Validate the parameters and latch the operating point; False → ABORT."""
        self.done = self.aborted = False
        self.abort_reason = ""
        self.elapsed_s = 0.0
        self.switches = self.bad_samples = self.bad_consec = 0
        for name in ("t_period", "remaining_s", "y0", "noise_sigma", "drift", "hysteresis",
                     "relay_high", "relay_low", "t_relay", "t_chirp", "ramp_used",
                     "pred_next", "pred_end", "drift_raw"):
            setattr(self, name, math.nan)
        self.noise_free = False
        self.drift_diff = math.nan
        self.buf_t, self.buf_u, self.buf_y, self.buf_yf, self.buf_phase = [], [], [], [], []
        self.sw_times = []
        self.t_end_crossing = math.nan
        self.bad_index = []
        self.predictions, self.all_times = [], []
        self.auto_stop, self.checkpoint, self.expected_end_s = "", 0, math.nan
        problem = self._check_parameters()
        if problem:
            self.design_name = str(self.design)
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
        self.chirp.cold_start()
        self.active = True
        self.phase = NOISE
        self._clamp(self.u_op)
        return True

    def _check_parameters(self) -> str:
        try:
            d = Design.parse(self.design)
        except (ValueError, TypeError) as exc:
            return f"invalid design: {exc}"
        self.n_sw, self.ch_len, self.design_name = d.switches, d.chirp_length, str(d)
        self.auto = d.auto
        if d.auto:
            m = self.auto_max_switches
            if not (isinstance(m, int) and not isinstance(m, bool) and m >= 1):
                return f"auto_max_switches must be an int >= 1, got {m!r}"
            self.n_sw = m
        # lazily, in order: a check may only compare values the earlier ones have validated
        # (an eager list would raise a TypeError in the scan for, e.g., u0 = None)
        checks = [
            (lambda: _finite(self.u0), lambda: f"u0 must be finite, got {self.u0!r}"),
            (lambda: _finite(self.relay_amplitude) and self.relay_amplitude > 0,
             lambda: f"relay_amplitude must be finite and > 0, got {self.relay_amplitude!r}"),
            (lambda: _finite(self.gamma) and self.gamma > 0,
             lambda: f"gamma must be finite and > 0, got {self.gamma!r}"),
            (lambda: _finite(self.hysteresis_factor) and self.hysteresis_factor >= 0,
             lambda: "hysteresis_factor must be finite and >= 0, got "
                     f"{self.hysteresis_factor!r}"),
            (lambda: isinstance(self.noise_samples, int) and self.noise_samples >= 3,
             lambda: f"noise_samples must be an int >= 3, got {self.noise_samples!r}"),
            (lambda: isinstance(self.noise_min, int) and not isinstance(self.noise_min, bool)
             and (self.noise_min <= 0 or self.noise_min >= 3),
             lambda: f"noise_min must be an int, <= 0 (fixed length) or >= 3, got "
                     f"{self.noise_min!r}"),
            (lambda: _real(self.auto_time_limit) and not self.auto_time_limit <= 0,
             lambda: f"auto_time_limit must be NaN (none) or > 0, got {self.auto_time_limit!r}"),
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
            # used only later in the experiment (relay entry, chirp): checked here, so that
            # a wrong type aborts at the start instead of raising in the middle of it
            (lambda: _real(self.x), lambda: f"x must be a number, got {self.x!r}"),
            (lambda: _real(self.ramp_time) and self.ramp_time != _INF,
             lambda: f"ramp_time must be a number (NaN: the noise phase duration; <= 0: no "
                     f"ramp), not +inf, got {self.ramp_time!r}"),
            (lambda: _real(self.ramp_start),
             lambda: f"ramp_start must be a number, got {self.ramp_start!r}"),
            (lambda: _real(self.min_hysteresis),
             lambda: f"min_hysteresis must be a number, got {self.min_hysteresis!r}"),
            (lambda: _real(self.chirp_amplitude),
             lambda: "chirp_amplitude must be a number (NaN: the relay's amplitude), got "
                     f"{self.chirp_amplitude!r}"),
        ]
        for good, message in checks:
            if not good():
                return message()
        return ""

    # --- the hand-over ------------------------------------------------------------
    def experiment(self) -> dict[str, Any]:
        """The recorded experiment (also of an aborted or running one): lists and meta."""
        t = list(self.buf_t)
        n = len(t)
        r = self.relay
        h = (t[-1] - t[0]) / (n - 1) if n >= 2 else math.nan
        times = list(self.sw_times)
        meta = {
            "h": h,
            "y0": self.y0,
            "u0": self.u_op,
            "noise_sigma": self.noise_sigma,
            "drift": self.drift,
            "drift_estimated": self.drift_raw,
            "drift_diff": self.drift_diff,
            "hysteresis": self.hysteresis,
            "relay_high": self.relay_high,
            "relay_low": self.relay_low,
            "switch_times": times,
            "t_end_crossing": self.t_end_crossing,
            "t_period": self.t_period,
            "design": self.design_name,
            "direction": self.direction,
            "relay_amplitude": (r.amp_eff if times else float(self.relay_amplitude)
                                if _real(self.relay_amplitude) else math.nan),
            "relay_amplitude_requested": self.relay_amplitude,
            "gamma": self.gamma,
            "hysteresis_factor": self.hysteresis_factor,
            "x": self.x,
            "noise_free": self.noise_free,
            "noise_samples": self.noise_samples,
            "t_relay_start": self.t_relay,
            "ramp_time": self.ramp_used,
            "t_chirp_start": self.t_chirp,
            "chirp_length": self.ch_len,
            "chirp_duration": self.chirp.duration if self.t_chirp == self.t_chirp else 0.0,
            "chirp_amplitude": self.chirp.amplitude if self.t_chirp == self.t_chirp else 0.0,
            "chirp_f_end": self.chirp.f_end if self.t_chirp == self.t_chirp else math.nan,
            "bad_samples": self.bad_samples,
            "bad_indices": list(self.bad_index),
            "noise_samples_used": self.est.n,
            "noise_min": self.noise_min,
            "predictions": [dict(p) for p in self.predictions],
            "expected_end_s": self.expected_end_s,
            "auto": self.auto,
            "auto_stop": self.auto_stop,
            "checkpoint": self.checkpoint,
            "done": self.done,
            "aborted": self.aborted,
            "abort_reason": self.abort_reason,
        }
        return {"t": t, "u": list(self.buf_u), "y": list(self.buf_y), "yf": list(self.buf_yf),
                "phase": list(self.buf_phase), "meta": meta}
