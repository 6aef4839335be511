"""Autotuner blocks one by one: hand-computed values, then the relay in closed loop."""

from __future__ import annotations

import math
import random

import pytest

from function_blocks.autotuner import (
    Autotuner,
    Chirp,
    LowPass,
    Relay,
    VarianceEstimator,
    lowpass_coefficient,
)
from plant_sim import amigo_batch

# --- VarianceEstimator ----------------------------------------------------------------


def feed(fb, values, dt=1.0, **kw):
    for v in values:
        fb(dt, y=v, **kw)
    return fb


def test_variance_hand_computed():
    # e = [2, -1, 4]: mean 5/3, Var = (1/9 + 64/9 + 49/9)/2 = 19/3, σ_η = √(19/6)
    est = feed(VarianceEstimator(n_ready=4), [1.0, 3.0, 2.0, 6.0])
    assert est.sigma == pytest.approx(math.sqrt(19.0 / 6.0), rel=1e-12)
    assert est.drift == pytest.approx(5.0 / 3.0, rel=1e-12)
    assert est.mean == pytest.approx(3.0)
    # least squares on t = 0..3: Σ(t−1.5)(y−3) = 7, Σ(t−1.5)² = 5
    assert est.drift_ls == pytest.approx(1.4, rel=1e-12)
    assert est.t_mean == pytest.approx(1.5)
    assert est.n == 4 and est.skipped == 0 and est.ready


def test_variance_drift_uses_dt():
    est = feed(VarianceEstimator(), [0.0, 1.0, 2.0, 3.0], dt=0.5)
    assert est.drift == pytest.approx(2.0) and est.drift_ls == pytest.approx(2.0)
    assert est.sigma == pytest.approx(0.0, abs=1e-12)  # a pure ramp has no noise


def test_variance_ready_after_n():
    est = VarianceEstimator(n_ready=3)
    est(1.0, y=0.0)
    est(1.0, y=1.0)
    assert not est.ready
    est(1.0, y=0.0)
    assert est.ready


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_variance_skips_bad_and_breaks_the_chain(bad):
    # differences 3−1 = 2, (gap), 6−2 = 4: Var[e] = 2 → σ_η = 1; drift = 6/2
    est = feed(VarianceEstimator(), [1.0, 3.0, bad, 2.0, 6.0])
    assert est.skipped == 1 and est.n == 4
    assert est.sigma == pytest.approx(1.0)
    assert est.drift == pytest.approx(3.0)
    assert math.isfinite(est.mean)


def test_variance_statistics_with_drift():
    rng = random.Random(3)
    a, h, s = 0.02, 0.5, 0.1
    est = VarianceEstimator(n_ready=4000)
    for k in range(4000):
        est(h, y=1.0 + a * k * h + rng.gauss(0.0, s))
    assert est.sigma == pytest.approx(s, rel=0.05)        # σ_η unaffected by the drift
    assert est.drift == pytest.approx(a, abs=3 * math.sqrt(2) * s / (4000 * h))
    assert est.drift_ls == pytest.approx(a, abs=3 * s * math.sqrt(12 / 4000**3) / h)


def test_variance_reset():
    est = feed(VarianceEstimator(), [1.0, 5.0, 2.0])
    est(1.0, y=7.0, reset=True)
    assert est.n == 1 and est.mean == 7.0 and math.isnan(est.sigma)


# --- LowPass --------------------------------------------------------------------------


def test_lowpass_coefficient_and_steps():
    c = 0.99 / 1.01
    assert lowpass_coefficient(0.01) == pytest.approx(c)
    lp = LowPass()
    lp(1.0, y=1.0)
    assert lp.yf == 1.0  # initialised on the first sample
    lp(1.0, y=0.0)
    assert lp.yf == pytest.approx(c)
    lp(1.0, y=0.0)
    assert lp.yf == pytest.approx(c * c)
    assert lowpass_coefficient(1.0) == 0.0
    assert lowpass_coefficient(5.0) == 0.0           # clamped to x <= 1
    assert 0.0 < lowpass_coefficient(0.0) < 1.0       # clamped to x >= 1e-6, never frozen
    assert lowpass_coefficient(math.nan) == pytest.approx(c)


def test_lowpass_variance_ratio_is_x():
    rng = random.Random(5)
    lp = LowPass(x=0.04)
    out = []
    for _ in range(40000):
        lp(1.0, y=rng.gauss(0.0, 1.0))
        out.append(lp.yf)
    tail = out[1000:]
    m = sum(tail) / len(tail)
    var = sum((v - m) ** 2 for v in tail) / len(tail)
    assert var == pytest.approx(0.04, rel=0.15)


@pytest.mark.parametrize("sigma", [0.0, -1.0])
def test_lowpass_noise_free_is_pass_through(sigma):
    lp = LowPass(sigma=sigma)
    for v in (1.0, 5.0, -2.0):
        lp(1.0, y=v)
        assert lp.yf == v
    assert lp.c == 0.0


def test_lowpass_holds_bad_samples():
    lp = LowPass()
    lp(1.0, y=2.0)
    lp(1.0, y=math.nan)
    lp(1.0, y=math.inf)
    assert lp.yf == 2.0 and lp.skipped == 2


# --- Relay ----------------------------------------------------------------------------


def test_relay_exponential_ramp_law():
    # A(t) = Δu·(1/64)^(1 − t/T_r): with T_r = 6 the amplitude doubles every second
    r = Relay(amplitude=1.0, ramp_time=6.0, hysteresis=0.1, u0=0.5)
    us = [r(1.0, y=0.0).u for _ in range(9)]
    assert us[:7] == pytest.approx([0.5 + 2.0 ** (k - 6) for k in range(7)], rel=1e-12)
    assert us[7:] == [1.5, 1.5] and not r.ramping and r.switches == 0


def test_relay_levels_switching_and_period():
    r = Relay(amplitude=1.0, gamma=2.0, hysteresis=0.1, u0=10.0, n_switches=4)
    ys = [0.0, 0.05, 0.2, 0.0, -0.05, -0.2, 0.0, 0.0, 0.3, -0.3]
    us = [r(1.0, y=v).u for v in ys]
    assert us == [11.0, 11.0, 8.0, 8.0, 8.0, 11.0, 11.0, 11.0, 8.0, 11.0]
    assert r.switch_times == [2.0, 5.0, 8.0, 9.0]
    assert r.switches == 4 and r.done
    assert r.t_period == 3.0  # longest of (5−2, 8−5, 9−8), counted from switch 1
    assert (r.relay_high, r.relay_low) == (11.0, 8.0)


def test_relay_done_after_n_and_period_nan_before_two():
    r = Relay(amplitude=1.0, hysteresis=0.1, n_switches=2)
    r(1.0, y=0.0)
    r(1.0, y=1.0)
    assert r.switches == 1 and not r.done and math.isnan(r.t_period)
    r(1.0, y=-1.0)
    assert r.done and r.t_period == 1.0


def test_relay_ramp_cut_short_reduces_amplitude():
    r = Relay(amplitude=1.0, gamma=2.0, ramp_time=6.0, hysteresis=0.1, u0=0.0)
    for _ in range(3):
        r(1.0, y=0.0)  # t = 0, 1, 2: A = 1/64, 1/32, 1/16
    r(1.0, y=0.5)  # t = 3: the hysteresis is hit while ramping
    assert r.amp_eff == pytest.approx(1.0 / 16.0)
    assert r.u == pytest.approx(-2.0 / 16.0)
    r(1.0, y=-0.5)
    assert r.u == pytest.approx(1.0 / 16.0)
    assert (r.relay_high, r.relay_low) == pytest.approx((1.0 / 16.0, -1.0 / 8.0))


def test_relay_trigger_on_the_first_ramp_scan_uses_the_start_amplitude():
    r = Relay(amplitude=1.0, ramp_time=6.0, hysteresis=0.1)
    r(1.0, y=0.5)  # already outside the band at t = 0: never a full-amplitude step
    assert r.amp_eff == pytest.approx(1.0 / 64.0) and r.u == pytest.approx(-2.0 / 64.0)


def test_relay_raw_hit_holds_the_ramp_and_the_switch_keeps_the_held_amplitude():
    # T_r = 6: A doubles every scan. y (the filtered signal) stays inside the band; y_raw
    # leaves it at t = 2 and 3: the second sample beyond ε holds the ramp at the amplitude
    # applied so far, A(2) (as a switch during the ramp takes the previous scan's A)
    r = Relay(amplitude=1.0, gamma=2.0, ramp_time=6.0, hysteresis=0.1, hit_samples=2)
    raw = [0.0, 0.0, 0.2, 0.2, 0.2, 0.2]
    us = [r(1.0, y=0.0, y_raw=v).u for v in raw]
    assert us[:3] == pytest.approx([2.0 ** (k - 6) for k in range(3)], rel=1e-12)
    assert us[3:] == pytest.approx([2.0 ** -4] * 3, rel=1e-12)  # held: the clock stands
    assert r.ramping and r.ramp_held and r.t_hit == 3.0 and r.switches == 0
    r(1.0, y=0.5, y_raw=0.5)  # switch 1 on y: the held amplitude becomes Δu_eff
    assert r.switches == 1 and not r.ramping and not r.ramp_held
    assert r.amp_eff == pytest.approx(2.0 ** -4) and r.u == pytest.approx(-2.0 * 2.0 ** -4)


def test_relay_raw_hit_needs_m_consecutive_valid_samples_and_releases():
    r = Relay(amplitude=1.0, ramp_time=6.0, hysteresis=0.1, hit_samples=2)
    r(1.0, y=0.0, y_raw=0.0)
    r(1.0, y=0.0, y_raw=0.2)   # one sample beyond: no hit
    r(1.0, y=0.0, y_raw=0.0)   # back inside: the count restarts
    r(1.0, y=0.0, y_raw=0.2)
    assert not r.ramp_held and math.isnan(r.t_hit)
    r(1.0, y=0.0, y_raw=math.nan)  # neither counts nor resets
    r(1.0, y=0.0, y_raw=0.2)       # the second valid sample beyond: held
    assert r.ramp_held and r.t_hit == 5.0
    held = r.u
    r(1.0, y=0.0, y_raw=0.05)
    assert r.ramp_held and r.u == held
    r(1.0, y=0.0, y_raw=0.05)      # m samples back inside: the ramp goes on from there
    assert not r.ramp_held and r.u == pytest.approx(2.0 * held, rel=1e-12)
    assert r.t_hit == 5.0          # the first hit's time stays


def test_relay_raw_hit_follows_the_ramps_level_and_direction():
    # the ramp to the low level: a hit is a deviation below −ε; reverse action mirrors
    r = Relay(amplitude=1.0, ramp_time=6.0, hysteresis=0.1, hit_samples=1, start_level=-1)
    r(1.0, y=0.0, y_raw=0.2)
    assert not r.ramp_held
    r(1.0, y=0.0, y_raw=-0.2)
    assert r.ramp_held
    r = Relay(amplitude=1.0, ramp_time=6.0, hysteresis=0.1, hit_samples=1,
              direction="reverse")
    r(1.0, y=0.0, y_raw=-0.2)
    assert r.ramp_held


def test_relay_without_hit_samples_ignores_the_raw_measurement():
    r = Relay(amplitude=1.0, ramp_time=6.0, hysteresis=0.1)
    us = [r(1.0, y=0.0, y_raw=5.0).u for _ in range(9)]
    assert us[:7] == pytest.approx([2.0 ** (k - 6) for k in range(7)], rel=1e-12)
    assert not r.ramp_held and math.isnan(r.t_hit)


def test_relay_reverse_acting_mirrors():
    r = Relay(amplitude=1.0, hysteresis=0.1, direction="reverse")
    assert r(1.0, y=0.5).u == 1.0  # y above: not a trigger for reverse action
    assert r(1.0, y=-0.5).u == -2.0
    assert r(1.0, y=0.5).u == 1.0


def test_relay_follows_the_drift_reference():
    a = 0.05
    ys = [a * k for k in range(50)]  # a pure drift, no deviation
    r = feed(Relay(hysteresis=0.1, drift=a), ys)
    assert r.switches == 0
    r = feed(Relay(hysteresis=0.1, drift=0.0), ys)
    assert r.switches == 1  # without the drift reference it would switch on the drift


def test_relay_nan_makes_no_decision():
    r = Relay(hysteresis=0.1)
    r(1.0, y=math.nan)
    r(1.0, y=math.inf)
    assert r.switches == 0 and r.u == 1.0


# --- Chirp ----------------------------------------------------------------------------


def test_chirp_frequency_profile():
    dt, tp, length, amp, u0 = 0.01, 1.0, 2.0, 0.5, 3.0
    ch = Chirp(u0=u0, amplitude=amp, t_period=tp, chirp_length=length)
    ts, phis, us = [], [], []
    while True:
        ch(dt)
        if ch.done:
            break
        ts.append(ch.t)
        phis.append(ch.phi)
        us.append(ch.u)
    tc, f_end = length * tp, 1.0 / (4.0 * tp)
    assert ch.duration == pytest.approx(tc) and ch.f_end == pytest.approx(f_end)
    assert len(ts) == 200 and us[0] == u0  # samples on [0, T_c), starts exactly at u0
    for k in range(1, len(ts) - 1):
        f_inst = (phis[k + 1] - phis[k - 1]) / (ts[k + 1] - ts[k - 1]) / (2 * math.pi)
        # u = u0 + A sin(t·ω(t)), ω(t) = 2π f_end t/T_c: f_inst = 2 f_end t/T_c
        assert f_inst == pytest.approx(2 * f_end * ts[k] / tc, rel=1e-9, abs=1e-12)
        omega = 2 * math.pi * f_end * ts[k] / tc
        assert us[k] == pytest.approx(u0 + amp * math.sin(ts[k] * omega))
    # the phase advances by 2π·f_end·T_c = π for Ch2: up to u0 + A and back to u0, no jump
    assert phis[-1] == pytest.approx(math.pi, rel=0.02)
    assert max(us) == pytest.approx(u0 + amp, rel=1e-3)
    assert us[-1] == pytest.approx(u0, abs=2 * math.pi * dt / tc * amp)  # one dt before T_c
    assert max(abs(us[k + 1] - us[k]) for k in range(len(us) - 1)) < 0.02
    held = ch.u
    ch(dt)
    assert ch.done and ch.u == held


def test_chirp_sign_and_invalid_period():
    ch = Chirp(u0=1.0, amplitude=1.0, t_period=1.0, chirp_length=4.0, sign=-1.0)
    for _ in range(201):
        ch(0.01)
    # t = 2 of T_c = 4: f = 2·f_end·t/T_c = 0.25 Hz, φ = 2π·0.25·4/4 = π/2, u = 1 − sin(π/2)
    assert ch.f == pytest.approx(0.25, rel=1e-9)
    assert ch.u == pytest.approx(1.0 - math.sin(math.pi / 2), rel=1e-9)
    for bad in (math.nan, 0.0, -1.0, math.inf):
        ch = Chirp(u0=2.0, t_period=bad)
        ch(0.1)
        assert ch.done and ch.u == 2.0


# --- the relay in closed loop: batch model 41 -----------------------------------------


def run_model(design, ramp_time, noise=0.002, seed=1, relay_amplitude=1.0, u0=0.0,
              drift=0.0, noise_samples=100, **kw):
    entry = amigo_batch()[40]
    assert entry.index == 41 and entry.den == (40000.0, 400.0, 1.0) and entry.delay == 1.0
    h = entry.h
    p = entry.process(h)
    p.reset(u0)
    rng = random.Random(seed)
    at = Autotuner(design=design, relay_amplitude=relay_amplitude, ramp_time=ramp_time,
                   noise_samples=noise_samples, **kw)
    y = p.output
    for k in range(40000):
        at(h, start=True, y=y + noise * rng.gauss(0.0, 1.0) + drift * k * h, u0=u0)
        if not at.active:
            break
        y = p.step(at.u)
    return at, h


def relay_levels(exp):
    us = [u for u, ph in zip(exp["u"], exp["phase"], strict=True) if ph == "RELAY"]
    return us, [k for k in range(1, len(us)) if us[k] != us[k - 1]]


def test_model41_configured_switches_and_asymmetry():
    at, h = run_model("Rel3Ch0", ramp_time=2.0, u0=0.3)
    assert at.done and at.switches == 3
    exp = at.experiment()
    m = exp["meta"]
    assert m["relay_amplitude"] == 1.0  # the ramp finished before the hysteresis was hit
    assert m["relay_high"] == pytest.approx(1.3) and m["relay_low"] == pytest.approx(-1.7)
    us, _ = relay_levels(exp)
    after_ramp = [u for u, t in zip(us, exp["t"][100:], strict=False) if t - 50.0 > 2.0]
    assert set(after_ramp) == {1.3, -1.7}
    # the recorded levels change exactly three times; crossing 4 ends the experiment in its
    # scan without applying a fourth level
    changes = [k for k in range(1, len(after_ramp)) if after_ramp[k] != after_ramp[k - 1]]
    assert len(changes) == 3
    sw, t_end = m["switch_times"], m["t_end_crossing"]
    assert len(sw) == 3 and t_end > sw[2] and exp["t"][-1] == t_end
    assert m["t_period"] == max(sw[1] - sw[0], sw[2] - sw[1], t_end - sw[2])


def test_model41_ramp_cut_short():
    at, _ = run_model("Rel2Ch0", ramp_time=2000.0)
    m = at.experiment()["meta"]
    eff = m["relay_amplitude"]
    assert 0.0 < eff < 1.0 and m["relay_amplitude_requested"] == 1.0
    assert m["relay_high"] == pytest.approx(eff) and m["relay_low"] == pytest.approx(-2 * eff)
    # the amplitude is the ramp's value at the last ramp scan: A(t) = (1/64)^(1 − t/2000)
    exp = at.experiment()
    t_first = m["switch_times"][0]
    k = exp["t"].index(t_first)
    t_last_ramp = exp["t"][k - 1] - m["t_relay_start"]
    assert eff == pytest.approx((1.0 / 64.0) ** (1.0 - t_last_ramp / 2000.0), rel=1e-9)


def test_model41_drift_switches_on_deviation_not_drift():
    # a fixed-length noise phase of 400 samples (noise_min = 0): the drift known to 2 %
    base, _ = run_model("Rel3Ch0", ramp_time=2.0, noise_samples=400, noise_min=0)
    # drift of 2 hysteresis widths per 10 s: without the drift reference it would switch
    # within seconds of the relay start, before the process has moved
    drifting, _ = run_model("Rel3Ch0", ramp_time=2.0, noise_samples=400, noise_min=0,
                            drift=1.2e-3)
    mb, md = base.experiment()["meta"], drifting.experiment()["meta"]
    assert md["drift"] == pytest.approx(1.2e-3, rel=0.02)
    tb, td = mb["switch_times"], md["switch_times"]
    assert len(td) == 3
    for a, b in zip(tb, td, strict=True):
        assert b == pytest.approx(a, abs=0.05 * mb["t_period"])
