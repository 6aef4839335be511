"""The Autotuner sequencer: phases, the experiment hand-over, predicted time, bad input."""

from __future__ import annotations

import math
import random

import pytest

from function_blocks.autotuner import Autotuner, Design
from plant_sim import amigo_batch
from plant_sim.lti import LTIProcess

META_KEYS = {"h", "y0", "u0", "noise_sigma", "drift", "hysteresis", "relay_high", "relay_low",
             "switch_times", "t_period", "design", "direction", "relay_amplitude", "gamma"}


def fotd(k=1.0, T=1.0, L=0.5, h=0.02):
    p = LTIProcess([k], [T, 1.0], delay=L, h=h)
    p.reset(0.0)
    return p


def run(at, plant, h, u0=0.0, noise=0.0, seed=0, n_max=100000, hook=None):
    """Closed loop: the program applies at.u while active, else u0. Returns the u applied."""
    rng = random.Random(seed)
    y = plant.output
    applied = []
    for k in range(n_max):
        ym = y + noise * rng.gauss(0.0, 1.0)
        if hook is not None:
            ym = hook(k, ym, at)
        at(h, start=True, y=ym, u0=u0)
        u = at.u if at.active else u0
        assert math.isfinite(at.u)
        applied.append(u)
        if not at.active:
            break
        y = plant.step(u)
    return applied


# --- Design ---------------------------------------------------------------------------


def test_design_names():
    for name, sw, ch in [("Rel2Ch0", 2, 0.0), ("Rel2Ch2", 2, 2.0), ("Rel3Ch0", 3, 0.0),
                         ("rel4ch0.5", 4, 0.5)]:
        d = Design.parse(name)
        assert (d.switches, d.chirp_length) == (sw, ch)
    assert str(Design.parse("Rel2Ch2")) == "Rel2Ch2" and str(Design(3, 0.5)) == "Rel3Ch0.5"
    assert Design.parse(Design(2, 2)) == Design(2, 2.0)
    at = Autotuner(design=Design(3, 0.5))  # a Design works as the input too
    at(0.1, start=True, y=0.0)
    assert at.phase == "NOISE" and at.experiment()["meta"]["design"] == "Rel3Ch0.5"
    for bad in ("Rel2", "Ch2", "Rel0Ch0", "Rel1Ch2", "RelxCh2", ""):
        with pytest.raises(ValueError):
            Design.parse(bad)


# --- the phases and the experiment dict -----------------------------------------------


def test_phases_and_experiment_dict_noise_free():
    h = 0.02
    at = Autotuner(design="Rel2Ch2", noise_samples=50, noise_min=0, ramp_time=0.1, u0=0.0,
                   chirp_at="crossing", first_level="high")  # the chirp after crossing 3
    assert at.phase == "IDLE" and not at.active
    seen = []
    p = fotd(h=h)
    p.reset(0.5)
    y = p.output
    for _ in range(10000):
        at(h, start=True, y=y, u0=0.5)
        if not seen or seen[-1] != at.phase:
            seen.append(at.phase)
        if not at.active:
            break
        y = p.step(at.u)
    assert seen == ["NOISE", "RELAY", "CHIRP", "DONE"]
    assert at.done and not at.aborted and at.switches == 2 and at.remaining_s == 0.0
    exp = at.experiment()
    assert set(exp) == {"t", "u", "y", "yf", "phase", "meta"}
    n = len(exp["t"])
    assert all(len(exp[k]) == n for k in ("u", "y", "yf", "phase"))
    assert exp["t"][0] == 0.0
    assert all(b - a == pytest.approx(h) for a, b in zip(exp["t"], exp["t"][1:], strict=False))
    assert exp["phase"][:50] == ["NOISE"] * 50 and exp["u"][:50] == [0.5] * 50
    m = exp["meta"]
    assert META_KEYS <= set(m)
    assert m["h"] == pytest.approx(h) and m["design"] == "Rel2Ch2" and m["u0"] == 0.5
    # noise free: the documented hysteresis floor and a pass-through filter
    assert m["noise_free"] and m["hysteresis"] == pytest.approx(1e-3 * max(abs(m["y0"]), 1))
    relay = [k for k, ph in enumerate(exp["phase"]) if ph == "RELAY"]
    assert all(exp["yf"][k] == pytest.approx(exp["y"][k], abs=1e-12) for k in relay)
    # chirp: u = u0 + s·A·sin(t·ω(t)) = u0 + s·A·sin(2π f_end t²/T_c) from switch 2
    t2 = m["t_end_crossing"]  # the chirp starts at crossing 3, after two switches
    assert t2 > m["switch_times"][1] and len(m["switch_times"]) == 2
    assert m["chirp_at"] == "crossing" and m["first_level"] == "high"
    assert m["t_chirp_start"] == t2 and m["chirp_duration"] == pytest.approx(2 * m["t_period"])
    fe, tc, a = m["chirp_f_end"], m["chirp_duration"], m["chirp_amplitude"]
    assert fe == pytest.approx(1 / (4 * m["t_period"])) and a == m["relay_amplitude"]
    chirp = [k for k, ph in enumerate(exp["phase"]) if ph == "CHIRP"]
    assert exp["u"][chirp[0]] == 0.5
    # the chirp goes the way switch 3 would have gone: away from the last relay level
    sgn = -1.0 if exp["u"][chirp[0] - 1] > 0.5 else 1.0
    for k in chirp[:-1]:
        tt = exp["t"][k] - t2
        assert exp["u"][k] == pytest.approx(
            0.5 + sgn * a * math.sin(2 * math.pi * fe * tt * tt / tc))
    assert exp["t"][-1] - t2 == pytest.approx(tc, abs=h)
    # done stays until the next start edge; holding start does not restart
    at(h, start=True, y=y, u0=0.5)
    assert at.done and at.phase == "DONE"
    at(h, start=False, y=y, u0=0.5)
    at(h, start=True, y=y, u0=0.5)
    assert at.phase == "NOISE" and not at.done and len(at.experiment()["t"]) == 1


@pytest.mark.parametrize("first_level, levels", [
    ("auto", (1.0, -2.0, 1.0)),   # Ch0: high first (the weak level last)
    ("low", (-2.0, 1.0, -2.0)),
    ("high", (1.0, -2.0, 1.0)),
])
def test_rel2ch0_ends_at_the_third_crossing_and_holds_the_level(first_level, levels):
    h = 0.02
    at = Autotuner(design="Rel2Ch0", noise_samples=20, ramp_time=0.0, first_level=first_level)
    applied = run(at, fotd(h=h), h)
    exp = at.experiment()
    assert at.done and exp["phase"][-1] == "RELAY" and at.switches == 2
    m = exp["meta"]
    assert m["first_level"] == ("low" if first_level == "low" else "high")
    assert exp["t"][-1] == m["t_end_crossing"] > m["switch_times"][1]
    # the first level, the other after switch 1, the first again after switch 2, observed
    # until crossing 3; the final scan computes no new output, so the third level change
    # is never applied
    t, u = exp["t"], exp["u"]
    k1, k2 = t.index(m["switch_times"][0]), t.index(m["switch_times"][1])
    relay = [k for k, ph in enumerate(exp["phase"]) if ph == "RELAY"]
    assert u[relay[0]] == levels[0] and u[k1] == levels[1] and u[k2] == levels[2]
    assert u[-1] == u[-2] == levels[2]
    assert applied[-1] == 0.0  # the program got the output back


def test_auto_first_level_puts_the_high_level_before_the_chirp():
    h = 0.02
    for design, first, n_end in (("Rel2Ch0", "high", 1), ("Rel3Ch0", "high", 1),
                                 ("Rel2Ch2", "low", 0), ("Rel3Ch2", "high", 0),
                                 ("Rel4Ch1", "low", 0), ("RelAuto", "high", 1)):
        at = Autotuner(design=design, noise_samples=20, ramp_time=0.0, chirp_at="switch")
        run(at, fotd(h=h), h)
        m = at.experiment()["meta"]
        assert at.done and m["first_level"] == first, design
        assert m["chirp_at"] == ("switch" if n_end == 0 else "crossing"), design


def test_chirp_at_switch_replaces_the_last_level_and_takes_t_period_between_switches():
    h = 0.02
    at = Autotuner(design="Rel2Ch2", noise_samples=20, ramp_time=0.0, chirp_at="switch")
    run(at, fotd(h=h), h)
    exp = at.experiment()
    m = exp["meta"]
    assert at.done and len(m["switch_times"]) == 2 and m["chirp_at"] == "switch"
    assert m["first_level"] == "low"  # so that the level before the chirp is the high one
    t1, t2 = m["switch_times"]
    assert m["t_end_crossing"] != m["t_end_crossing"]  # no crossing 3: NaN
    # T_period: the longest interval between two subsequent relay switches (the paper's)
    assert m["t_period"] == pytest.approx(t2 - t1)
    assert m["t_chirp_start"] == t2 and m["chirp_duration"] == pytest.approx(2 * (t2 - t1))
    chirp = [k for k, ph in enumerate(exp["phase"]) if ph == "CHIRP"]
    # low (the ramp), high after switch 1; the chirp starts at u0 and goes down, the way
    # switch 2 goes (from the high level)
    relay = [k for k, ph in enumerate(exp["phase"]) if ph == "RELAY"]
    assert exp["u"][relay[0]] == -2.0
    assert exp["u"][chirp[0] - 1] == 1.0 and exp["u"][chirp[0]] == 0.0
    assert exp["u"][chirp[1]] < 0.0


def test_the_default_chirp_starts_at_crossing_n_plus_1_after_the_high_first_level():
    h = 0.02
    at = Autotuner(design="Rel2Ch2", noise_samples=20, ramp_time=0.0)  # the defaults
    run(at, fotd(h=h), h)
    m = at.experiment()["meta"]
    assert m["chirp_at"] == "crossing" and m["first_level"] == "high"
    t1, t2, t3 = m["switch_times"] + [m["t_end_crossing"]]
    assert at.done and t3 > t2 and m["t_chirp_start"] == t3
    assert m["t_period"] == pytest.approx(max(t2 - t1, t3 - t2))


@pytest.mark.parametrize("key, value", [("first_level", "weak"), ("chirp_at", 3)])
def test_bad_first_level_or_chirp_at_aborts_at_start(key, value):
    at = Autotuner(design="Rel2Ch2", **{key: value})
    at(0.1, start=True, y=0.0, u0=0.0)
    assert at.aborted and key in at.abort_reason


def test_reverse_acting_process():
    h = 0.02
    at = Autotuner(design="Rel3Ch0", noise_samples=20, ramp_time=0.0, direction="reverse")
    run(at, fotd(k=-2.0, h=h), h)
    exp = at.experiment()
    assert at.done and at.switches == 3
    k1 = exp["t"].index(exp["meta"]["switch_times"][0])
    assert exp["y"][k1] < -exp["meta"]["hysteresis"]  # went down on the high level


def test_noisy_batch_model_and_snapshot():
    entry = amigo_batch()[24]  # P2, T = 0.2
    h = entry.h
    p = entry.process(h)
    p.reset(1.0)
    at = Autotuner(design="Rel3Ch2", noise_samples=100)
    run(at, p, h, u0=1.0, noise=0.01, seed=4)
    m = at.experiment()["meta"]
    assert at.done and not m["noise_free"]
    assert m["noise_sigma"] == pytest.approx(0.01, rel=0.25)
    assert m["hysteresis"] == pytest.approx(3 * m["noise_sigma"])
    assert m["y0"] == pytest.approx(1.0, abs=0.01)
    snap = at.snapshot()
    other = Autotuner()
    other.restore(snap)
    assert other.experiment()["meta"]["switch_times"] == m["switch_times"]


# --- the predicted experiment time ----------------------------------------------------


def predicted_end(design, index=41, noise=0.002, at_switch=2):
    entry = amigo_batch()[index - 1]
    h = entry.h
    p = entry.process(h)
    p.reset(0.0)
    at = Autotuner(design=design, noise_samples=100)
    preds = {}
    rng = random.Random(2)
    y = p.output
    while True:
        at(h, start=True, y=y + noise * rng.gauss(0.0, 1.0), u0=0.0)
        if at.switches >= 2 and at.switches not in preds:
            preds[at.switches] = (at.elapsed_s, at.elapsed_s + at.remaining_s)
        if not at.active:
            break
        y = p.step(at.u)
    assert at.done
    return preds, at.elapsed_s, h


def test_remaining_time_is_nan_until_known():
    # nothing of the process's time scale is known before the first switch
    h = 0.02
    at = Autotuner(design="Rel2Ch2", noise_samples=20, ramp_time=0.0)
    p = fotd(h=h)
    y = p.output
    while at.switches < 1:
        at(h, start=True, y=y, u0=0.0)
        if at.switches < 1:
            assert math.isnan(at.remaining_s) and math.isnan(at.expected_end_s)
        y = p.step(at.u)
    assert at.remaining_s > 0 and at.expected_end_s > at.elapsed_s


def test_prediction_after_switch_two_rel2ch2_model41():
    preds, end, h = predicted_end("Rel2Ch2")
    t2, pred = preds[2]
    # at switch 2 the last (high) level's duration is still a guess (γ·low)
    assert abs(pred - end) <= 0.30 * (end - t2)


def test_prediction_rel3ch2_model41():
    preds, end, h = predicted_end("Rel3Ch2")
    t2, pred2 = preds[2]
    assert abs(pred2 - end) <= 0.30 * (end - t2)
    t3, pred3 = preds[3]
    # after switch 3 every level has been seen once: closer than at switch 2
    assert abs(pred3 - end) <= abs(pred2 - end) + h


# --- bad input ------------------------------------------------------------------------


def test_single_nan_is_held_and_counted():
    h = 0.02
    at = Autotuner(design="Rel2Ch0", noise_samples=20, ramp_time=0.0)

    def hook(k, y, at):
        return math.nan if k in (5, 40, 41, 60) else y  # NOISE and RELAY

    run(at, fotd(h=h), h, hook=hook)
    exp = at.experiment()
    assert at.done and at.bad_samples == 4 and exp["meta"]["bad_samples"] == 4
    assert exp["meta"]["bad_indices"] == [5, 40, 41, 60]
    assert math.isnan(exp["y"][5]) and math.isfinite(exp["yf"][5])  # recorded as it came
    assert all(math.isfinite(u) for u in exp["u"])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None])
def test_bad_y_for_too_many_scans_aborts(bad):
    h = 0.02
    at = Autotuner(design="Rel2Ch0", noise_samples=20, ramp_time=0.0, max_bad_samples=3)

    def hook(k, y, at):
        return bad if k >= 30 else y

    applied = run(at, fotd(h=h), h, hook=hook)
    assert at.aborted and at.phase == "ABORT" and not at.active and not at.done
    assert "not finite for 4 consecutive" in at.abort_reason
    assert len(applied) == 34 and applied[-1] == 0.0


def test_sensor_fault_operator_abort_and_bounds():
    h = 0.02
    for kw, reason in [({"sensor_fault": True}, "sensor fault"), ({"abort": True}, "operator")]:
        at = Autotuner(noise_samples=20, ramp_time=0.0)
        p = fotd(h=h)
        for k in range(60):
            at(h, start=True, y=p.output, u0=0.0, **(kw if k == 40 else {}))
            p.step(at.u if at.active else 0.0)
        assert at.aborted and reason in at.abort_reason and at.phase == "ABORT"
        assert len(at.experiment()["t"]) == 41 and math.isfinite(at.u)
    at = Autotuner(noise_samples=20, ramp_time=0.0, y_max=0.1)
    run(at, fotd(h=h), h)
    assert at.aborted and "outside [y_min, y_max]" in at.abort_reason
    assert max(at.experiment()["y"]) > 0.1 >= max(at.experiment()["y"][:-1])


def test_abort_blocks_start_and_start_while_active_ignored():
    at = Autotuner(noise_samples=20)
    at(0.1, start=True, abort=True, y=0.0)
    assert at.phase == "IDLE" and not at.active
    at(0.1, start=False, abort=False, y=0.0)
    at(0.1, start=True, y=0.0)
    assert at.active and at.phase == "NOISE"
    at(0.1, start=False, y=0.0)
    at(0.1, start=True, y=0.0)
    assert at.elapsed_s == pytest.approx(0.2)  # no restart


def test_never_crossing_the_hysteresis_times_out():
    h = 0.1
    dead = LTIProcess([1e-9], [1.0, 1.0], h=h)  # the output does not move
    dead.reset(0.0)
    at = Autotuner(noise_samples=20, timeout=30.0)
    run(at, dead, h, noise=0.01, seed=1)
    assert at.aborted and at.abort_reason.startswith("timeout") and "RELAY" in at.abort_reason
    assert at.experiment()["t"][-1] == pytest.approx(30.0, abs=h)


def test_zero_noise_constant_signal_and_drift_only():
    at = Autotuner(noise_samples=10, timeout=5.0)
    for _ in range(12):
        at(0.1, start=True, y=2.5, u0=0.0)
    assert at.noise_free and at.noise_sigma == 0.0
    assert at.hysteresis == pytest.approx(2.5e-3)
    assert at.lp.c == 0.0  # pass-through
    at = Autotuner(noise_samples=10, min_hysteresis=0.2)
    for k in range(12):
        at(0.1, start=True, y=0.01 * k, u0=0.0)
    assert at.noise_free and at.hysteresis == 0.2 and at.drift == pytest.approx(0.1)


@pytest.mark.parametrize("kw, text", [
    ({"relay_amplitude": 0.0}, "relay_amplitude"),
    ({"relay_amplitude": math.nan}, "relay_amplitude"),
    ({"gamma": -1.0}, "gamma"),
    ({"design": "Rel2Chx"}, "invalid design"),
    ({"direction": "sideways"}, "direction"),
    ({"noise_samples": 1}, "noise_samples"),
    ({"y_min": 1.0, "y_max": 0.0}, "y_min < y_max"),
    ({"timeout": 0.0}, "timeout"),
    ({"u_max": -1.0}, "u_min <= u0 <= u_max"),
])
def test_invalid_parameters_abort_at_start(kw, text):
    at = Autotuner(**kw)
    at(0.1, start=True, y=0.0, u0=0.0)
    assert at.aborted and text in at.abort_reason and not at.active
    assert math.isfinite(at.u)


def test_nonfinite_u0_aborts_and_output_is_clamped():
    at = Autotuner()
    at(0.1, start=True, y=0.0, u0=math.nan)
    assert at.aborted and "u0" in at.abort_reason and math.isfinite(at.u)
    h = 0.02
    at = Autotuner(design="Rel3Ch2", noise_samples=20, ramp_time=0.0, u_min=-0.5, u_max=0.8)
    run(at, fotd(h=h), h)
    us = at.experiment()["u"]
    assert at.done and min(us) == -0.5 and max(us) == 0.8


def test_an_insignificant_drift_is_not_followed():
    """Batch model 21 (e^{-s}/(1+1000s)) at rest, seed 0: the 4 s noise phase gives a slope
    of pure noise; extrapolated over the experiment it walked the reference away and the
    relay timed out. Below 3 standard errors the drift is taken as 0 and the run ends."""
    import numpy as np

    from plant_sim import amigo_batch

    entry = amigo_batch()[21 - 1]
    plant = entry.process()
    plant.reset(0.0)
    rng = np.random.default_rng(0)
    at = Autotuner(design="Rel2Ch0", timeout=800.0)
    y = plant.output + 0.01 * rng.standard_normal()
    for k in range(200_000):
        at(entry.h, start=k == 0, y=y, u0=0.0)
        if not at.active and k > 0:
            break
        y = plant.step(at.u) + 0.01 * rng.standard_normal()
    m = at.experiment()["meta"]
    assert at.done and not at.aborted
    assert m["drift"] == 0.0 and m["drift_estimated"] != 0.0
    assert abs(m["drift_estimated"]) <= 3 * at.est.drift_se


def test_drift_standard_error_is_the_least_squares_formula():
    from function_blocks.autotuner import VarianceEstimator

    ys = [0.0, 0.3, -0.1, 0.4, 0.2, 0.5]
    est = VarianceEstimator(n_ready=3)
    for y in ys:
        est(1.0, y=y)
    e = [b - a for a, b in zip(ys, ys[1:], strict=False)]
    mean_e = sum(e) / len(e)
    sigma = math.sqrt(sum((x - mean_e) ** 2 for x in e) / (len(e) - 1) / 2)
    t = list(range(len(ys)))
    sxx = sum((x - sum(t) / len(t)) ** 2 for x in t)
    assert est.sigma == pytest.approx(sigma)
    assert est.drift_se == pytest.approx(sigma / math.sqrt(sxx))


@pytest.mark.parametrize("kw, text", [
    ({"relay_amplitude": "one"}, "relay_amplitude"),
    ({"x": "0.01"}, "x must be"),
    ({"ramp_time": None}, "ramp_time"),
    ({"ramp_time": math.inf}, "ramp_time"),
    ({"ramp_start": "1/64"}, "ramp_start"),
    ({"min_hysteresis": None}, "min_hysteresis"),
    ({"chirp_amplitude": "big"}, "chirp_amplitude"),
])
def test_parameters_of_the_wrong_type_abort_at_start_and_never_raise(kw, text):
    """Parameters used only at the relay entry or the chirp are checked at the start too:
    a wrong type (e.g. a quoted number in a YAML file) aborts there, with its name, instead
    of raising in the scan in the middle of the experiment; the hand-over still works."""
    h = 0.02
    at = Autotuner(design="Rel2Ch2", noise_samples=20, **kw)
    run(at, fotd(h=h), h)
    assert at.aborted and text in at.abort_reason and not at.active
    assert at.elapsed_s == 0.0 and math.isfinite(at.u)
    meta = at.experiment()["meta"]
    assert meta["aborted"] and meta["abort_reason"] == at.abort_reason


def test_a_missing_u0_aborts_at_start_and_never_raises():
    at = Autotuner()
    at(0.1, start=True, y=0.0, u0=None)
    assert at.aborted and "u0 must be finite" in at.abort_reason and math.isfinite(at.u)


def test_a_new_start_forgets_the_previous_drift_estimate():
    """meta drift_estimated belongs to this experiment: one aborted in its noise phase
    reports none, not the raw drift of the experiment before."""
    h = 0.02
    at = Autotuner(design="Rel2Ch0", noise_samples=20, ramp_time=0.0)
    run(at, fotd(h=h), h, noise=0.01)
    assert at.done and math.isfinite(at.experiment()["meta"]["drift_estimated"])
    at(h, start=False, y=0.0)
    at(h, start=True, y=0.0)
    at(h, start=True, y=0.0, abort=True)
    meta = at.experiment()["meta"]
    assert at.aborted and at.phase == "ABORT" and len(at.experiment()["t"]) == 2
    assert math.isnan(meta["drift_estimated"]) and math.isnan(meta["drift"])


# --- the switch-1 prediction and the ramp ------------------------------------------------


@pytest.mark.parametrize("ramp_time", [0.0, 1.0, 2.0])
def test_t1_drive_is_the_ramps_drive_as_step_time(ramp_time):
    """t1_drive = ∫|u − u0| dt to switch 1 / Δu_eff: t1 without a ramp, t1 minus the
    exponential start's deficit T_r·(1 − (1 − r0)/ln(1/r0)) with a finished one."""
    from function_blocks.sequencer import SW1_LOW_FACTOR, SW1_RAMP_SHARE

    h = 0.01
    at = Autotuner(design="Rel2Ch0", noise_samples=20, noise_min=0, ramp_time=ramp_time)
    run(at, fotd(T=2.0, L=1.0, h=h), h, noise=0.01, seed=2)
    m = at.experiment()["meta"]
    t1 = m["switch_times"][0] - m["t_relay_start"]
    r0 = 1.0 / 64.0
    deficit = ramp_time * (1.0 - (1.0 - r0) / math.log(1.0 / r0))
    assert m["relay_amplitude"] == 1.0 and t1 > ramp_time  # the ramp ended before switch 1
    assert m["t1_drive"] == pytest.approx(t1 - deficit, abs=2 * h)
    # the announcement at switch 1 (Rel2Ch0: low, then high = γ·low, to crossing 3)
    t1_eff = t1 - SW1_RAMP_SHARE * (t1 - m["t1_drive"])
    d_low = SW1_LOW_FACTOR * t1_eff
    sw1 = next(p for p in m["predictions"] if p["event"] == "switch 1")
    assert sw1["end_s"] == pytest.approx(m["t_relay_start"] + t1 + 3.0 * d_low, rel=1e-9)


def test_switch1_prediction_hardly_depends_on_the_ramp():
    """The ramp's deficit is not process time: the predicted low level after switch 1
    stays within 15 % between no ramp and a ramp as long as the process's T_u (it was
    0.7·t1, which grows with the ramp)."""
    h = 0.01
    lows = []
    for ramp_time in (0.0, 3.0):
        at = Autotuner(design="Rel2Ch0", noise_samples=20, noise_min=0, ramp_time=ramp_time)
        run(at, fotd(T=2.0, L=1.0, h=h), h, noise=0.01, seed=2)
        m = at.experiment()["meta"]
        t_sw1 = m["switch_times"][0]
        sw1 = next(p for p in m["predictions"] if p["event"] == "switch 1")
        lows.append((sw1["end_s"] - t_sw1) / 3.0)
    assert lows[1] == pytest.approx(lows[0], rel=0.15)


def test_switch1_prediction_holds_at_a_larger_asymmetry():
    """The switch-1 announcement's factor was measured at γ = 2; with the high level first
    the period after switch 1 is held across γ (the low level's share 1/(1 + γ)): at γ = 4
    actual/predicted stays within 0.1 of its value at γ = 2 (the unscaled factor, γ × it
    for the high level, predicts 5/3 of the relay time after switch 1 and misses by 0.24)."""
    h = 0.01
    ratios = []
    for gamma in (2.0, 4.0):
        at = Autotuner(design="Rel2Ch0", gamma=gamma)
        run(at, fotd(T=2.0, L=1.0, h=h), h, noise=0.01, seed=2)
        m = at.experiment()["meta"]
        sw1 = next(p for p in m["predictions"] if p["event"] == "switch 1")
        ratios.append(at.experiment()["t"][-1] / sw1["end_s"])
    assert ratios[1] == pytest.approx(ratios[0], abs=0.1)
