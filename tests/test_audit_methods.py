"""The audit's methods: the stiction shape test on the CV and the stickband it needs, the
damped-mode test for aggressive loops without setpoint steps and the models refuting it,
the process identified from routine load responses, the Harris index's delay, the
suggestion's M_s guarantee, the steps left out of the identification where the CV
reaches a limit, a faster PI confirmed by the load responses, and the slow recovery a
sluggish verdict needs, Ti against the load responses' T + L, and the stickband of a
loop that never rests."""

from __future__ import annotations

import numpy as np
import pytest

from identification.audit import indices as ix
from identification.audit.closed_loop import (
    MS_TARGET,
    identify_closed_loop,
    step_windows,
    suggest_pi,
)
from identification.audit.routine import identify_routine
from identification.audit.simulate import LoopCase, good_tuning, make_case, simulate_loop
from identification.audit.verdict import (
    DEFAULT,
    _busy,
    _by_acf,
    _cycling_valve,
    _damping,
    _slow_cycle,
    _sticky,
    audit_loop,
)
from identification.models import Model
from identification.tuning import sensitivity_peak

NUM, DEN, L = (1.0 / 60,), (1.0, 1.0 / 60), 8.0
LOADS = [(1800.0 * k, 4.0 * (-1) ** k) for k in range(1, 8)]


def _audit(case: LoopCase) -> dict:
    rec = simulate_loop(case)
    return audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])


def test_cv_shape_tells_a_triangular_cv_from_a_sinusoidal_one():
    t = np.arange(20000.0)
    phase = (t % 200) / 200
    triangle = np.where(phase < 0.5, 4 * phase - 1, 3 - 4 * phase)
    sine = np.sin(2 * np.pi * t / 200)
    tri = ix.cv_shape(triangle, 200, 1, 0.1)
    sin = ix.cv_shape(sine, 200, 1, 0.1)
    assert tri["half_cycles"] > 150 and sin["half_cycles"] > 150
    assert tri["si"] > 0.6 > 0.4 > sin["si"]
    assert tri["coverage"] > 0.9
    # below the noise floor nothing is judged
    assert ix.cv_shape(0.01 * sine, 200, 1, 0.1)["half_cycles"] == 0


@pytest.mark.parametrize("noise", [0.02, 0.1])
def test_a_sticky_valves_limit_cycle_is_stiction(noise):
    K, Ti = good_tuning(Model(NUM, DEN, L))
    case = LoopCase("stiction", NUM, DEN, L, K, Ti, noise=noise, stiction=(4.0, 1.5),
                    load_steps=[(1800.0 * k, 3.0 * (-1) ** k) for k in range(1, 8)])
    res = _audit(case)
    assert res["verdict"] == "stiction", res["reason"]
    assert res["indices"]["cv_shape"]["si"] > 0.6
    assert res["suggested"]["action"].startswith("service the valve")


def test_the_same_loop_with_a_good_valve_is_ok():
    K, Ti = good_tuning(Model(NUM, DEN, L))
    res = _audit(LoopCase("ok", NUM, DEN, L, K, Ti, noise=0.1, load_steps=LOADS))
    assert res["verdict"] == "ok", res["reason"]
    assert res["indices"]["delay_source"] == "cross-correlation"
    assert res["indices"]["routine"]["confidence"] == "high"


def test_a_poorly_damped_loop_without_setpoint_steps_is_aggressive():
    K, Ti = good_tuning(Model(NUM, DEN, L))
    case = LoopCase("aggressive", NUM, DEN, L, 3 * K, 0.4 * Ti, noise=0.2, load_steps=LOADS)
    assert sensitivity_peak(case.process(), case.K, case.Ti) > 3.5
    res = _audit(case)
    assert res["verdict"] == "aggressive", res["reason"]
    assert res["indices"]["setpoint_steps"] == 0
    assert res["suggested"]["action"].startswith("autotune with the relay experiment")


@pytest.mark.parametrize("noise", [0.02, 0.1])
def test_load_responses_identify_the_process_without_setpoint_steps(noise):
    K, Ti = good_tuning(Model(NUM, DEN, L))
    rec = simulate_loop(LoopCase("ok", NUM, DEN, L, K, Ti, noise=noise, load_steps=LOADS))
    got = identify_routine(rec["pv"], rec["cv"], rec["sp"] - rec["pv"], 1.0, K, Ti,
                           ix.noise_sigma(rec["pv"]))
    assert got is not None and got["confidence"] == "high" and got["counted"] >= 3
    # the residence time T + L = 68 s, the gain 1 and, for the PI AMIGO gives, a ki ratio
    # near 1 and its M_s near the true 1.3
    assert got["residence_median"] == pytest.approx(68.0, rel=0.15)
    gains = [m["num"][0] / m["den"][1] for m in got["models"]]
    assert float(np.median(gains)) == pytest.approx(1.0, rel=0.25)
    assert 0.5 < got["ki_ratio"] < 2.5
    assert got["Ms_median"] < 1.6


def test_a_load_steps_onset_and_a_second_step_in_the_window_are_fitted():
    # one window holding two load changes: the fit finds both and the process
    from identification.audit.routine import fit_load_window

    case = LoopCase("ok", NUM, DEN, L, *good_tuning(Model(NUM, DEN, L)), noise=0.02,
                    duration=1500.0, load_steps=[(300.0, 4.0), (900.0, -3.0)])
    rec = simulate_loop(case)
    u, y = rec["cv"] - rec["cv"][:100].mean(), rec["pv"] - rec["pv"][:100].mean()
    model, rms, snr = fit_load_window(u, y, 1.0, 310.0, "fotd", 0.02)
    assert rms < 1.5 and snr > 5
    assert model.delay == pytest.approx(8.0, abs=2.0)
    assert 1 / model.den[1] == pytest.approx(60.0, rel=0.1)


@pytest.mark.parametrize("noise", [0.02, 0.1])
def test_a_sluggish_loop_without_setpoint_steps_is_sluggish_from_its_load_responses(noise):
    K, Ti = good_tuning(Model(NUM, DEN, L))
    res = _audit(LoopCase("sluggish", NUM, DEN, L, 0.25 * K, 4 * Ti, noise=noise,
                          load_steps=LOADS))
    assert res["verdict"] == "sluggish", res["reason"]
    assert "load responses" in res["reason"]
    assert res["indices"]["routine"]["confidence"] == "high"
    assert res["suggested"]["action"].startswith("autotune with the relay experiment")


def test_damping_ratio_from_the_acf_peak():
    # a second-order mode with damping zeta: ACF one period on = exp(-2 pi zeta / sqrt(1-z^2))
    for zeta in (0.1, 0.3, 0.5):
        peak = np.exp(-2 * np.pi * zeta / np.sqrt(1 - zeta**2))
        assert _damping(float(peak)) == pytest.approx(zeta, rel=1e-6)


def test_harris_index_uses_the_identified_delay_when_steps_identify_the_process():
    num, den, delay = (2.0 / (80 * 20),), (1.0, 100 / 1600, 1 / 1600), 10.0
    case = LoopCase("sluggish", num, den, delay, 0.1, 200.0, noise=0.05,
                    sp_steps=[(1000.0, 5.0), (6000.0, -5.0), (11000.0, 5.0)])
    rec = simulate_loop(case)
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"], K=0.1, Ti=200.0)
    assert res["indices"]["delay_source"] == "model"
    # the dead time plus the hold's sample, or more: an FOTD of the set carries part of
    # the second lag as apparent delay
    assert 11 <= res["indices"]["delay_samples"] <= 20
    assert res["verdict"] == "sluggish"


def test_a_suggestion_never_exceeds_the_target_on_the_model_set():
    # models far apart (a delay of 2 s to 40 s): AMIGO on the best, detuned, cannot keep
    # every member below the target; the suggestion is the robust PI over the set or none
    models = [Model((1 / 30,), (1.0, 1 / 30), d) for d in (2.0, 10.0, 40.0)]
    sug = suggest_pi(models, models[0], (1.0, 30.0))
    if sug is not None:
        assert sug["Ms_worst"] <= MS_TARGET * (1 + 1e-6)
        assert max(sensitivity_peak(m, sug["K"], sug["Ti"]) for m in models) \
            <= MS_TARGET * (1 + 1e-6)
        assert "robust" in sug["method"] or "AMIGO" in sug["method"]
    # one model: AMIGO, within the target
    one = suggest_pi(models[1:2], models[1], (1.0, 30.0))
    assert one is not None and one["Ms_worst"] <= MS_TARGET


def test_a_setpoint_step_whose_response_reaches_a_cv_limit_is_not_fitted():
    # a tight PI's proportional kick drives the CV to its limit on the larger steps: the
    # loop is not linear there, and those steps are left out of the identification
    K, Ti = good_tuning(Model(NUM, DEN, L))
    case = LoopCase("ok", NUM, DEN, L, 3 * K, Ti, noise=0.02, cv0=50.0,
                    sp_steps=[(1000.0, 5.0), (4000.0, 30.0), (8000.0, -30.0),
                              (11000.0, 5.0)])
    rec = simulate_loop(case)
    usable = (rec["cv"] > 0.5) & (rec["cv"] < 99.5)
    assert not usable.all()
    wins = step_windows(rec["sp"], rec["pv"], rec["cv"], 1.0, 0.02, 1200.0, usable=usable)
    assert [w.start + 30 for w in wins] == [1000, 11000]
    assert all(usable[w.start: w.stop].all() for w in wins)
    # every step saturating: no model, and the reason says so
    sat = usable.copy()
    sat[990:1100] = sat[10990:11100] = False
    cl = identify_closed_loop(rec["sp"], rec["pv"], rec["cv"], 1.0, 3 * K, Ti, 0.02, sat)
    assert cl is not None and cl["best"] is None and "limit" in cl["reason"]


def test_a_faster_pi_the_load_responses_do_not_confirm_is_not_suggested():
    # a sluggish loop much slower than its process: its setpoint steps do not show the
    # lag and the delay, and their models ask for a PI with M_s above 3 on the true
    # process; the load responses show the process, and the suggestion is withheld
    case = make_case("sluggish", 3062, with_sp_steps=True)
    rec = simulate_loop(case)
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    sug = res["suggested"]
    assert "K" not in sug
    assert sug["action"].startswith("autotune with the relay experiment")
    assert "load responses" in sug["action"]


def test_a_faster_pi_the_load_responses_confirm_is_suggested():
    case = make_case("sluggish", 3076, with_sp_steps=True)
    rec = simulate_loop(case)
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    assert res["verdict"] == "sluggish"
    sug = res["suggested"]
    assert sug["action"].startswith("retune: K")
    assert res["model"]["confirmation"]["Ms_median"] <= MS_TARGET
    assert sensitivity_peak(case.process(), sug["K"], sug["Ti"]) <= 1.6


def test_a_few_load_responses_shaped_like_triangles_are_not_a_sticky_valves_cycle():
    # a well-tuned loop's load responses: a handful of non-sinusoidal half cycles of the
    # error, fewer than a limit cycle of min_cycles periods shows
    case = make_case("ok", 2005)
    res = _audit(case)
    shp = res["indices"]["shape"]
    assert shp["nonsine"] >= 0.45 and 6 <= shp["half_cycles"] < 16
    assert res["verdict"] == "ok", res["reason"]


def test_an_irregular_sticky_valve_cycle_with_many_half_cycles_is_stiction():
    # loads and noise make a sticky valve's cycle irregular (Thornhill's regularity below
    # 0.8); with the half cycles of 8 periods or more shaped like a sticky valve's, it is
    # still the valve
    res = _audit(make_case("stiction", 3000))
    osc, shp = res["indices"]["oscillation"], res["indices"]["shape"]
    assert 0.65 < osc["regularity"] < 0.8 and shp["half_cycles"] >= 16
    assert res["verdict"] == "stiction", res["reason"]


def test_stickband_counts_the_cv_travelling_while_the_pv_stands_still():
    rng = np.random.default_rng(3)
    n = 20000
    t = np.arange(n, dtype=float)
    ramp = 50 + 3 * np.abs(((t / 1500) % 2) - 1)  # the CV ramps to and fro
    still = 50 + 0.05 * rng.standard_normal(n)  # the PV does not follow
    moving = 50 + 2 * (ramp - 50) + 0.05 * rng.standard_normal(n)  # the PV follows
    stuck = ix.stickband(ramp, still, 0.05, 1.0, 60)["share"]
    linear = ix.stickband(ramp, moving, 0.05, 1.0, 60)["share"]
    assert stuck > 0.8 and linear < 0.05


def test_an_irregular_sticky_cycle_is_stiction_by_the_stickband():
    # a sticky valve under loads and noise whose cycle the oscillation tests miss
    case = make_case("stiction", 2003)
    res = _audit(case)
    assert res["verdict"] == "stiction", res["reason"]
    assert "PV-OP plot" in res["reason"]
    assert res["indices"]["stickband"]["share"] > 0.08
    assert res["suggested"]["action"].startswith("service the valve")


@pytest.mark.parametrize("seed", [1014, 2025, 3004])
def test_good_loops_stay_below_the_stickband_threshold(seed):
    rec = simulate_loop(make_case("ok", seed))
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    assert res["indices"]["stickband"]["share"] < 0.06


@pytest.mark.parametrize("seed", [2003, 2028])
def test_a_sluggish_loop_busy_with_its_loads_is_sluggish(seed):
    # no setpoint step, and load responses whose models find the PI fine or disagree
    case = make_case("sluggish", seed)
    assert not case.sp_steps
    res = _audit(case)
    assert res["verdict"] == "sluggish", res["reason"]
    assert res["indices"]["idle"]["active_share"] > 0.7
    # the activity alone calls it sluggish; where the load responses' models are near
    # their agreement limits (numpy and scipy versions move them), they may already have
    busy = _busy(res["indices"]["idle"], DEFAULT)
    assert busy is not None and busy[0] == "sluggish" and "still moving" in busy[1]
    assert "still moving" in res["reason"] or "load responses" in res["reason"]


@pytest.mark.parametrize("seed", [1014, 2028, 3004])
def test_good_loops_rest_between_their_loads(seed):
    rec = simulate_loop(make_case("ok", seed))
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    assert res["verdict"] == "ok", res["reason"]
    assert res["indices"]["idle"]["active_share"] < 0.6


def test_a_long_correlation_time_in_ti_alone_does_not_make_a_good_loop_sluggish():
    # a good PI on a lag-dominant process: the error stays correlated for > 2.2 Ti, but
    # the loop is quiet between its loads and its CV does not creep
    rec = simulate_loop(make_case("ok", 2018))
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    ind = res["indices"]
    assert ind["oscillation"]["half_time"] > 2.2 * ind["controller"]["Ti"]
    assert ind["idle"]["active_share"] < 0.3 and ind["stickband"]["share"] < 0.08
    assert res["verdict"] == "ok", res["reason"]


def test_a_sluggish_loop_creeping_back_is_sluggish_by_its_correlation_time():
    case = make_case("sluggish", 3007)
    res = _audit(case)
    assert res["verdict"] == "sluggish", res["reason"]
    assert res["indices"]["idle"]["active_share"] >= 0.3


@pytest.mark.parametrize("seed", [2025, 2138, 4050])
def test_a_good_loop_whose_load_responses_look_sticky_needs_the_stickband(seed):
    # a train of load steps makes the error's half cycles triangular or square: the shape
    # test alone would call it stiction; the PV moves with the CV (no stickband)
    res = _audit(make_case("ok", seed))
    ind = res["indices"]
    assert _sticky(ind["horch"]["oddness"], ind["shape"], 1.0, DEFAULT)
    assert ind["stickband"]["share"] < DEFAULT.stiction_stickband
    assert res["verdict"] == "ok", res["reason"]


@pytest.mark.parametrize("seed", [3011, 4016])
def test_a_damped_mode_the_load_models_refute_is_not_aggressive(seed):
    # the error's ACF peaks one period on (the loads' spacing), but the process the load
    # responses identify gives the PI in use a low M_s
    res = _audit(make_case("ok", seed))
    ind = res["indices"]
    acf = _by_acf(ind, ind["oscillation"], ind["shape"], ind["controller"]["Ti"], DEFAULT)
    assert acf is not None and acf[0] == "aggressive"
    assert ind["routine"]["confidence"] == "high"
    assert ind["routine"]["Ms_median"] <= DEFAULT.ms_refute
    assert res["verdict"] == "ok", res["reason"]


@pytest.mark.parametrize("seed", [2129, 3105])
def test_a_ki_ratio_without_a_slow_recovery_does_not_make_a_good_loop_sluggish(seed):
    res = _audit(make_case("ok", seed))
    ind = res["indices"]
    assert ind["routine"]["ki_ratio"] > DEFAULT.ki_sluggish_routine
    assert ind["idle"]["active_share"] < DEFAULT.creep_active
    assert res["verdict"] == "ok", res["reason"]


@pytest.mark.parametrize("seed", [4010, 16010])
def test_a_sluggish_loops_ti_long_against_the_load_responses_t_plus_l_is_sluggish(seed):
    # no setpoint step; the load responses' models put AMIGO's integral gain near the
    # one in use or disagree on it, but Ti is far beyond the process's T + L
    case = make_case("sluggish", seed)
    assert not case.sp_steps
    res = _audit(case)
    ind = res["indices"]
    assert ind["routine"]["confidence"] == "high"
    assert ind["controller"]["Ti"] > DEFAULT.ti_residence * ind["routine"]["residence_median"]
    assert res["verdict"] == "sluggish", res["reason"]
    assert "integral time Ti" in res["reason"]


@pytest.mark.parametrize("seed", [2087, 3056])
def test_a_good_loop_that_barely_shows_its_load_responses_is_not_sluggish_by_its_ti(seed):
    # the few, small load responses fit a T + L shorter than Ti; CV and PV barely move
    res = _audit(make_case("ok", seed))
    ind = res["indices"]
    assert ind["controller"]["Ti"] > DEFAULT.ti_residence * ind["routine"]["residence_median"]
    assert ind["idle"]["active_share"] < DEFAULT.ti_active
    assert res["verdict"] == "ok", res["reason"]


@pytest.mark.parametrize("seed", [2000, 2023])
def test_a_sticky_valve_that_never_rests_is_stiction(seed):
    res = _audit(make_case("stiction", seed))
    ind = res["indices"]
    assert ind["stickband"]["share"] <= DEFAULT.stickband_share
    assert res["verdict"] == "stiction", res["reason"]
    assert "never rests" in res["reason"]


def test_a_stickband_in_a_loop_that_rests_or_a_busy_loop_without_one_is_not_stiction():
    assert _cycling_valve({"active_share": 0.3}, {"share": 0.07}, DEFAULT) is None
    assert _cycling_valve({"active_share": 0.6}, {"share": 0.03}, DEFAULT) is None
    found = _cycling_valve({"active_share": 0.6}, {"share": 0.06}, DEFAULT)
    assert found is not None and found[0] == "stiction"


@pytest.mark.parametrize("seed", [1021, 17021])
def test_a_slow_stick_slip_cycle_read_as_sluggish_is_stiction(seed):
    res = _audit(make_case("stiction", seed))
    assert res["verdict"] == "stiction", res["reason"]
    assert "not a sluggish PI" in res["reason"]


def test_a_slow_cycle_needs_both_shapes_and_the_stickband():
    ind = {"cv_shape": {"si": 0.8, "half_cycles": 15}, "shape": {"nonsine": 0.8,
                                                                   "half_cycles": 15},
           "stickband": {"share": 0.1}}
    found = _slow_cycle(ind, DEFAULT)
    assert found is not None and found[0] == "stiction"
    for key, sub, value in (("cv_shape", "half_cycles", 8), ("cv_shape", "si", 0.4),
                            ("shape", "half_cycles", 6), ("shape", "nonsine", 0.3),
                            ("stickband", "share", 0.02)):
        changed = {k: dict(v) for k, v in ind.items()}
        changed[key][sub] = value
        assert _slow_cycle(changed, DEFAULT) is None, (key, sub)
