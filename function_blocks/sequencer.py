"""The next-generation relay experiment: noise → relay → chirp (Hansson et al., II-A)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from function_blocks.base import var_input, var_internal, var_output
from function_blocks.chirp import Chirp
from function_blocks.relay import RAMP_START
from function_blocks.relay_experiment import (  # noqa: F401 - the sequencer's public names
    ABORT,
    CHIRP,
    DONE,
    DRIFT_CLEAR,
    DRIFT_KNOWN,
    DRIFT_SIGNIFICANCE,
    IDLE,
    NOISE,
    NOISE_FREE_HYST,
    NOISE_FREE_REL,
    PHASES,
    RELAY,
    RelayExperiment,
    _finite,
    _real,
)

NOISE_MIN_DEFAULT = 30  # the noise phase's statistical stop from 30 valid samples
SW1_LOW_FACTOR = 1.5  # predicted level after switch 1 = this × t1_eff (see the header)
SW1_GAMMA_REF = 2.0  # the γ SW1_LOW_FACTOR was measured at (high first: scaled, see the header)
SW1_RAMP_SHARE = 0.8  # t1_eff = t1 − this × the ramp's drive deficit (t1 − t1_drive)
FIRST_LEVEL_DEFAULT = "auto"  # high, but low before a chirp at an even switch
CHIRP_AT_DEFAULT = "crossing"  # the chirp starts at crossing N + 1 (the better model)
RAMP_HIT_DEFAULT = 0  # m: the ramp's hit on the raw deviation, m consecutive samples > ε
_INF = math.inf

_DESIGN_RE = re.compile(r"^\s*rel(\d+)ch(\d+(?:\.\d+)?)\s*$", re.IGNORECASE)
_AUTO_RE = re.compile(r"^\s*relauto\s*$", re.IGNORECASE)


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


class Autotuner(RelayExperiment):
    """Experiment sequencer IDLE → NOISE → RELAY → CHIRP → DONE (or ABORT).

    ::

        FUNCTION_BLOCK Autotuner EXTENDS RelayExperiment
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
            noise_min        : INT := 30;   (* >= 3: statistical stop from here on; <= 0:
                                               fixed length noise_samples *)
            direction        : STRING := 'direct';  (* or 'reverse' *)
            y_min, y_max     : REAL := -inf, inf;   (* y outside → ABORT *)
            timeout          : REAL := inf; (* s of total experiment time → ABORT *)
            ramp_time        : REAL := NaN; (* exponential start A0 → Δu; NaN: the
                                               duration of noise_samples scans; <= 0: none *)
            ramp_start       : REAL := 1/64;(* A0/Δu *)
            ramp_hit_samples : INT := 0;    (* m >= 1: the ramp's hit (the freeze of Δu_eff)
                                               on the raw deviation, m consecutive valid
                                               samples beyond ε; <= 0: on the low-passed
                                               signal, the switch itself (see below) *)
            min_hysteresis   : REAL := 0.0; (* ε >= this, always *)
            max_bad_samples  : INT := 3;    (* consecutive NaN/inf y tolerated (held) *)
            chirp_amplitude  : REAL := NaN; (* NaN: the relay's Δu_eff *)
            first_level      : STRING := 'auto';   (* 'high' (u0 + Δu first), 'low'
                                               (u0 − γΔu first) or 'auto' (see below) *)
            chirp_at         : STRING := 'crossing'; (* the chirp starts at crossing N+1,
                                               or at 'switch' N (see below) *)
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
            n_end : INT;  lvl0 : INT;  (* crossings after switch N; first level ±1 *)
            sw_times : ARRAY[*] OF REAL;  t_end_crossing, drift_raw : REAL;
            bad_index, buf_t, buf_u, buf_y, buf_yf, buf_phase : ARRAY[*] OF REAL;
            (* the record: sample indices, t, u, y, yf, phase name per sample *)
            predictions : ARRAY[*] OF REAL;  (* announcements: event, at_s, end_s *)
            auto : BOOL;  auto_stop : STRING;  all_times : ARRAY[*] OF REAL;
            drive_first, t1_drive : REAL;  (* the first level's drive ∫|u − u0|dt to
                                             switch 1; as the time of a step to its final
                                             amplitude (the switch-1 predictor's t1) *)
            t_ramp_hit : REAL;  (* relay time of the ramp's first hit; NaN: none *)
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
    times. Without a chirp (ChX with X = 0), the response to the last level is observed
    until the filtered signal crosses the hysteresis again — crossing N+1, where switch
    N+1 would be (its time is meta ``t_end_crossing``; that level is never applied) — and
    the experiment ends DONE in that scan. So Rel2Ch0 applies high (the ramp), low, high.
    Ending at switch N instead would cut the response to the last level off the record;
    ending at crossing N+1 keeps it, which is what the fit needs. With a chirp
    (``chirp_at`` 'crossing', the default), crossing N+1 starts it: CHIRP from that scan,
    u = u0 + s·A·sin φ, s the direction switch N+1 would have had, A = chirp_amplitude or
    Δu_eff, length chirp_length·T_period (see ``Chirp``), then DONE; T_period is the
    longest time between subsequent switches, the last interval (switch N to crossing
    N+1) included. ``chirp_at`` 'switch' starts the chirp at switch N instead, in place of
    the level switch N would apply, with T_period the longest time between two subsequent
    relay switches 1..N — the paper's definition, and its Fig. 2 ("four relay switches
    and a relative chirp length of four, that is, 4 times the time between switch 2 and
    switch 3") reads that way; it is shorter but loses model quality (below).

    Order of the levels (``first_level``): 'high' ramps to u0 + Δu first, 'low' to
    u0 − γΔu; 'auto' (the default) is high, except that a chirp starting at an even switch
    N (``chirp_at`` 'switch') gets low first, so that the level before the chirp (after
    switch N−1) is the high one. Why: the weak level u0 + Δu is the slow half-period, the
    one that shows the low-frequency response the fit needs; the strong level last, or the
    chirp at switch N, shortens the experiment at a measurably worse model
    (docs/design/experiment_defaults.md).

    Exponential start (``ramp_time`` NaN: the duration of ``noise_samples`` scans, 100 by
    default): the paper's rule — the hysteresis hit during the ramp freezes the amplitude
    applied (Δu_eff, both levels). The hit is decided on the low-passed signal, which lags
    by c/(1 − c) ≈ 49.5 scans at x = 0.01, so a ramp shorter than about twice that lag
    protects nothing; 100 scans is the length that protects a process far more sensitive
    than Δu suits. ``ramp_hit_samples`` = m >= 1 decides the hit on the raw deviation
    instead: m consecutive valid samples beyond ε (m = 2 with ε = 3σ_η: about 2e-4 false
    holds over a 100-scan ramp), m samples back inside release it; the switches stay on the
    low-passed signal. It cuts the amplitude where the low-pass cannot, but the deviation
    before switch 1 is set by how far the ramp grew during the process's own delay, not by
    the detector; so the default stays the paper's hit (m = 0) with 100 scans, and m = 2
    with a shorter ``ramp_time`` is the option for a plant that wants a shorter experiment.

    Noise phase length: ``noise_samples`` (100) is the maximum; from ``noise_min``
    (default 30) valid samples on, the phase ends at the first sample at which the drift
    test is clear either way: |a|/se <= 1 (no drift to speak of) or |a|/se >= 10 (a drift
    known to 10 %, safe to extrapolate); an ambiguous drift keeps collecting to the
    maximum; ``noise_min`` <= 0 is the fixed length. y0 and the drift are latched at the
    relay start; σ_η goes on learning from the one-step difference until switch 1 or
    ``noise_samples`` valid samples in all, and ε = k·σ_η follows it (meta
    ``sigma_samples``): the rest samples themselves add little to the fit, but σ_η from 30
    samples (relative standard error 16 %) would set a different ε and so a different
    record.

    Announced end: ``expected_end_s`` (and meta ``predictions``: event, at_s, end_s) is
    published at the relay start — NaN there, since nothing of the process's time scale has
    been measured yet (RelAuto: its time limit) — and refined at every switch. After switch
    1 the low level is predicted as 1.5 × t1_eff · (1 + 2)/(1 + γ) with the high level
    first (1.5 × t1_eff with the low level first), t1_eff = t1 − 0.8·(t1 − t1_drive): t1
    the relay start → switch 1, t1_drive the time a step to the first level's final
    amplitude would need to apply the drive ∫|u − u0|dt the relay applied to switch 1, so
    t1 − t1_drive is the exponential start's drive deficit, which is not process time.
    The factors 1.5 and 0.8 are the batch medians that hold for the 100- and 50-scan
    ramps and across γ = 1.5–6 (docs/design/experiment_defaults.md).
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

    design: str = var_input("Rel2Ch2")
    first_level: str = var_input(FIRST_LEVEL_DEFAULT)
    chirp_at: str = var_input(CHIRP_AT_DEFAULT)
    noise_min: int = var_input(NOISE_MIN_DEFAULT)
    gamma: float = var_input(2.0)
    ramp_time: float = var_input(math.nan)
    ramp_start: float = var_input(RAMP_START)
    ramp_hit_samples: int = var_input(RAMP_HIT_DEFAULT)
    chirp_amplitude: float = var_input(math.nan)
    certain: bool = var_input(False)
    auto_max_switches: int = var_input(6)
    auto_time_limit: float = var_input(math.nan)
    remaining_s: float = var_output(math.nan)
    expected_end_s: float = var_output(math.nan)
    checkpoint: int = var_output(0)
    chirp: Chirp = var_internal()
    ch_len: float = var_internal(0.0)
    t_chirp: float = var_internal(math.nan)
    pred_next: float = var_internal(math.nan)
    pred_end: float = var_internal(math.nan)
    predictions: list = var_internal()
    auto: bool = var_internal(False)
    auto_stop: str = var_internal("")
    n_end: int = var_internal(1)
    lvl0: int = var_internal(1)
    all_times: list = var_internal()
    drive_first: float = var_internal(0.0)
    t1_drive: float = var_internal(math.nan)
    t_ramp_hit: float = var_internal(math.nan)

    # --- the scan -----------------------------------------------------------------
    def _phase_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        if self.phase == CHIRP:
            self._chirp_scan(dt, t, y)
        else:
            super()._phase_scan(dt, t, y, ok)

    def _announce(self, t: float, event: str) -> None:
        """Publish the expected end (experiment time) and keep it for the report."""
        end = self.t_relay + self.pred_end if self.pred_end == self.pred_end else math.nan
        if self.auto:
            tl = self.auto_time_limit
            end = tl if tl == tl and tl < _INF else math.nan
        self.expected_end_s = end
        self.predictions.append({"event": event, "at_s": t, "end_s": end})

    def _end_crossings(self) -> int:
        return self.n_end

    def _start_level(self) -> int:
        return self.lvl0

    def _relay_shape(self, t: float) -> tuple[float, float, float]:
        """γ and the exponential start; ramp_time NaN: the duration of noise_samples scans
        (the noise phase's length when it runs to its maximum)."""
        tr = self.ramp_time
        if not tr == tr:
            tr = t * self.noise_samples / max(len(self.buf_t), 1)
        return float(self.gamma), tr, float(self.ramp_start)

    def _enter_relay(self, t: float) -> None:
        super()._enter_relay(t)
        self.relay.hit_samples = int(self.ramp_hit_samples)
        self.pred_end = math.nan
        self._announce(t, "relay start")

    def _relay_scan(self, dt: float, t: float, y: float, ok: bool) -> None:
        fresh, dt, trel, _, yf = self._relay_input(dt, t, y, ok)
        r = self.relay
        n_before = r.switches
        if fresh:
            self.drive_first = 0.0
        elif n_before == 0:  # the first level's drive, as applied over the last interval
            self.drive_first += abs(self.u - self.u_op) * dt
        r(dt, y=yf if ok else math.nan, y_raw=y if ok else math.nan, reset=fresh)
        self.relay_high, self.relay_low = r.relay_high, r.relay_low
        if self.auto:
            if self._auto_scan(t, y, yf, r.switches != n_before):
                return
        elif r.switches != n_before:
            # crossing N+1 ends the relay phase: it is not a switch (its level is never
            # applied), but its interval counts for T_period
            self.switches = min(r.switches, self.n_sw)
            self.t_period = r.t_period
            if r.switches == 1:
                self._latch_drive()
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

    def _latch_drive(self) -> None:
        """t1_drive: the time a step to the first level's final amplitude would need to
        apply the drive the relay applied up to switch 1 (= t1 without a ramp)."""
        r = self.relay
        full = r.amp_eff * (1.0 if self.lvl0 > 0 else r.gamma)
        self.t1_drive = self.drive_first / full if full > 0.0 else math.nan
        self.t_ramp_hit = r.t_hit

    def _predict(self, trel: float) -> None:
        """Predicted next switch and end (relay time) from the observed level durations."""
        times = self.relay.switch_times
        c = len(times)
        if c < 1:
            return
        d_low = d_high = math.nan
        if c == 1:  # only the first switch: the low level as a fixed multiple of t1_eff
            t1 = times[0]
            td = self.t1_drive
            if td == td:  # the ramp's drive deficit is not process time
                t1 -= SW1_RAMP_SHARE * (t1 - td)
            d_low = SW1_LOW_FACTOR * t1  # (low first: of its own duration)
            if self.lvl0 > 0:  # high first: the period after switch 1 is held across γ
                d_low *= (1.0 + SW1_GAMMA_REF) / (1.0 + self.relay.gamma)
        for k in range(1, c):  # interval after switch k, at level lvl0·(−1)^k
            if self._low_after(k):
                d_low = times[k] - times[k - 1]
            else:
                d_high = times[k] - times[k - 1]
        tp = self.relay.t_period
        t_last = times[-1]
        first = True
        for k in range(c, self.n_sw + self.n_end):
            d = d_low if self._low_after(k) else d_high
            if not d == d:  # a level not observed yet: area balance, high = γ·low
                d = self.relay.gamma * d_low if d_low == d_low else d_high / self.relay.gamma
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

    def _low_after(self, k: int) -> bool:
        """The relay is at its low level after switch k."""
        return (k % 2 == 1) == (self.lvl0 > 0)

    def _auto_scan(self, t: float, y: float, yf: float, switched: bool) -> bool:
        """RelAuto: every crossing from the second on completes a RelK record (checkpoint
        K = crossings − 1, for the worker); stop when ``certain``, at the time limit or at
        ``auto_max_switches``. True when the experiment ended in this scan."""
        r = self.relay
        if switched:
            if r.switches == 1:
                self._latch_drive()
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
    def _stop(self, phase: str, reason: str, t: float, y: float, yf: float) -> None:
        super()._stop(phase, reason, t, y, yf)
        self.remaining_s = 0.0 if phase == DONE else math.nan

    def _reset(self) -> None:
        super()._reset()
        for name in ("remaining_s", "t_chirp", "pred_next", "pred_end", "t1_drive",
                     "t_ramp_hit"):
            setattr(self, name, math.nan)
        self.predictions, self.all_times = [], []
        self.auto_stop, self.checkpoint, self.expected_end_s = "", 0, math.nan

    def _name_on_error(self) -> None:
        self.design_name = str(self.design)

    def _start_parts(self) -> None:
        self.chirp.cold_start()

    def _check_parameters(self) -> str:
        return (self._check_design() or super()._check_parameters()
                or self._check_relay_values())

    def _check_design(self) -> str:
        """The design, RelAuto's switch limit and the order of the levels; latches them."""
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
        fl, ca = self.first_level, self.chirp_at
        if fl not in ("auto", "high", "low"):
            return f"first_level must be 'auto', 'high' or 'low', got {fl!r}"
        if ca not in ("switch", "crossing"):
            return f"chirp_at must be 'switch' or 'crossing', got {ca!r}"
        self.n_end = 0 if d.chirp_length > 0.0 and ca == "switch" else 1
        if fl == "auto":  # high; low when the chirp replaces an even switch N's level,
            # so that the level before the chirp (after switch N − 1) is the high, weak one
            fl = "low" if self.n_end == 0 and d.switches % 2 == 0 else "high"
        self.lvl0 = -1 if fl == "low" else 1
        return ""

    def _check_relay_values(self) -> str:
        """γ, the time limit, the exponential start and the chirp's amplitude."""
        checks = [
            (lambda: _finite(self.gamma) and self.gamma > 0,
             lambda: f"gamma must be finite and > 0, got {self.gamma!r}"),
            (lambda: _real(self.auto_time_limit) and not self.auto_time_limit <= 0,
             lambda: f"auto_time_limit must be NaN (none) or > 0, got {self.auto_time_limit!r}"),
            (lambda: _real(self.ramp_time) and self.ramp_time != _INF,
             lambda: f"ramp_time must be a number (NaN: the noise phase duration; <= 0: no "
                     f"ramp), not +inf, got {self.ramp_time!r}"),
            (lambda: _real(self.ramp_start),
             lambda: f"ramp_start must be a number, got {self.ramp_start!r}"),
            (lambda: isinstance(self.ramp_hit_samples, int)
             and not isinstance(self.ramp_hit_samples, bool) and self.ramp_hit_samples >= 0,
             lambda: "ramp_hit_samples must be an int >= 0 (0: the hit on the low-passed "
                     f"signal), got {self.ramp_hit_samples!r}"),
            (lambda: _real(self.chirp_amplitude),
             lambda: "chirp_amplitude must be a number (NaN: the relay's amplitude), got "
                     f"{self.chirp_amplitude!r}"),
        ]
        for good, message in checks:
            if not good():
                return message()
        return ""

    # --- the hand-over ------------------------------------------------------------
    def _meta_extra(self) -> dict[str, Any]:
        chirped = self.t_chirp == self.t_chirp
        return {
            "gamma": self.gamma,
            "t_chirp_start": self.t_chirp,
            "chirp_length": self.ch_len,
            "chirp_duration": self.chirp.duration if chirped else 0.0,
            "chirp_amplitude": self.chirp.amplitude if chirped else 0.0,
            "chirp_f_end": self.chirp.f_end if chirped else math.nan,
            "predictions": [dict(p) for p in self.predictions],
            "expected_end_s": self.expected_end_s,
            "auto": self.auto,
            "auto_stop": self.auto_stop,
            "first_level": "low" if self.lvl0 < 0 else "high",
            "chirp_at": "switch" if self.n_end == 0 else "crossing",
            "checkpoint": self.checkpoint,
            "ramp_hit_samples": self.ramp_hit_samples,
            "t_ramp_hit": self.t_ramp_hit,
            "t1_drive": self.t1_drive,
        }


__all__ = ["NOISE_MIN_DEFAULT", "SW1_GAMMA_REF", "SW1_LOW_FACTOR", "SW1_RAMP_SHARE",
           "RAMP_HIT_DEFAULT", "FIRST_LEVEL_DEFAULT", "CHIRP_AT_DEFAULT", "Design", "Autotuner"]
