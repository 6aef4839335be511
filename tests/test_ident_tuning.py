"""AMIGO rules by hand, FOTD equivalents, MIGO optimality and its M-circle constraint."""

from __future__ import annotations

import numpy as np
import pytest

from identification.models import Model
from identification.tuning import (
    CENTRE,
    RADIUS,
    STEP_METHOD,
    STEP_METHOD_INTEGRATING,
    _controller,
    _wgrid,
    amigo,
    fotd_equivalent,
    fotd_from_step,
    migo,
    sensitivity_peak,
    tune,
    ultimate_point,
)


def test_amigo_fotd_hand_values():
    r = amigo({"Kp": 1.0, "T": 1.0, "L": 1.0})
    # PI: K = 0.15 + (0.35 - 1/4) = 0.25; Ti = 0.35 + 13/(1 + 12 + 7) = 1.0
    assert r["pi"]["K"] == pytest.approx(0.25) and r["pi"]["Ti"] == pytest.approx(1.0)
    # PID: K = 0.2 + 0.45 = 0.65; Ti = 1.2/1.1; Td = 0.5/1.3
    assert r["pid"]["K"] == pytest.approx(0.65)
    assert r["pid"]["Ti"] == pytest.approx(1.2 / 1.1)
    assert r["pid"]["Td"] == pytest.approx(0.5 / 1.3)
    assert r["pi"]["b"] == 0.0  # tau = 0.5
    assert amigo({"Kp": 1.0, "T": 0.5, "L": 2.0})["pi"]["b"] == 1.0


def test_amigo_integrating_hand_values():
    r = amigo({"Kv": 2.0, "L": 0.5})
    assert r["pi"]["K"] == pytest.approx(0.35) and r["pi"]["Ti"] == pytest.approx(6.7)
    assert r["pid"]["K"] == pytest.approx(0.45) and r["pid"]["Ti"] == pytest.approx(4.0)
    assert r["pid"]["Td"] == pytest.approx(0.25)


def test_fotd_equivalents():
    assert fotd_equivalent(Model((2.0,), (1.0, 0.5), 1.0)) == {
        "Kp": 4.0, "T": 2.0, "L": 1.0, "method": "fotd"}
    fo = fotd_equivalent(Model((1.0,), (1.0, 0.0), 1.0))
    assert fo["method"] == "fotd integrating" and fo["Kv"] == 1.0
    # e^{-s}/(1+200s)^2: the step-response FOTD (AMIGO's own), by hand: the inflection at
    # t = 200 s with y = 1 - 2/e and slope 1/(200 e): the tangent crosses zero at
    # 200 (3 - e); 63.2 % is reached at 2.14619 * 200 s (1 - (1 + x) e^{-x} = 1 - 1/e)
    fo = fotd_equivalent(Model((1.0,), (40000.0, 400.0, 1.0), 1.0))
    assert fo["method"] == STEP_METHOD
    assert fo["Kp"] == pytest.approx(1.0)
    assert fo["L"] == pytest.approx(1.0 + 200 * (3 - np.e), rel=1e-5)
    assert fo["T"] == pytest.approx(1.0 + 200 * 2.146193 - fo["L"], rel=1e-5)
    # 0.5/(s(s+0.5)) e^{-s}: Kv = 1, lag 2 s counted as delay
    fo = fotd_equivalent(Model((0.5,), (1.0, 0.5, 0.0), 1.0))
    assert fo["Kv"] == pytest.approx(1.0) and fo["L"] == pytest.approx(3.0)


def test_ultimate_point_of_fotd():
    # 1/(s+1) e^{-s}: phase -arctan(w) - w = -pi at w_u = 2.0288; K_u = sqrt(1 + w_u^2)
    ku, wu = ultimate_point(Model((1.0,), (1.0, 1.0), 1.0))
    assert wu == pytest.approx(2.028757838, rel=1e-6)
    assert ku == pytest.approx(np.sqrt(1 + wu**2), rel=1e-6)


def _outside(m, K, Ti, Td=0.0, slack=0.0):
    w = _wgrid(m)
    loop = _controller(w, K, Ti, Td) * m.freqresp(w)
    return np.min(np.abs(loop - CENTRE)) >= RADIUS - slack


@pytest.mark.parametrize("model", [Model((0.1,), (1.0, 0.7, 0.1), 1.5),
                                   Model((1.0,), (40000.0, 400.0, 1.0), 1.0),
                                   Model((0.3, 0.1), (1.0, 0.7, 0.1), 0.8)])
def test_migo_pi_is_on_the_circle_and_maximal(model):
    r = migo(model)
    assert r is not None
    K, Ti = r["K"], r["Ti"]
    assert _outside(model, K, Ti, slack=1e-9)
    ki = K / Ti
    # a 3 % larger integral gain at the same K violates the constraint
    assert not _outside(model, K, K / (1.03 * ki))
    assert sensitivity_peak(model, K, Ti) <= 1.4 + 1e-6


def test_migo_pid_real_zeros_and_constraint():
    model = Model((0.1,), (1.0, 0.7, 0.1), 1.5)
    r = migo(model, pid=True)
    assert r["Ti"] >= 4 * r["Td"] - 1e-12
    assert _outside(model, r["K"], r["Ti"], r["Td"], slack=1e-9)
    assert r["K"] / r["Ti"] >= migo(model)["K"] / migo(model)["Ti"]


def test_tune_reports_every_tuning_with_ms():
    out = tune(Model((0.1,), (1.0, 0.7, 0.1), 1.5), with_migo=True)
    assert set(out) == {"fotd_equivalent", "amigo_pi", "amigo_pid", "migo_pi", "migo_pid"}
    for name in ("amigo_pi", "amigo_pid", "migo_pi", "migo_pid"):
        assert 1.0 < out[name]["Ms"] < 2.0
    assert "migo_pi" not in tune(Model((1.0,), (1.0, 1.0), 1.0), with_migo=False)


def _brute_force_step_fotd(num, den, delay, horizon):
    """The construction by brute force: a 200,001-sample simulation of the plant's LTI
    process (delay included) and difference quotients."""
    from plant_sim.lti import LTIProcess

    h = horizon / 200000
    p = LTIProcess(num, den, delay, h)
    p.reset(0.0)
    y = p.simulate(np.ones(200001))
    t = np.arange(y.size) * h
    kp = num[-1] / den[-1]
    g = y / kp
    dg = np.gradient(g, h)
    k = int(np.argmax(dg))
    L = t[k] - g[k] / dg[k]
    t63 = t[int(np.argmax(g >= 1 - np.exp(-1)))]
    return kp, t63 - L, L


@pytest.mark.parametrize("num, den, delay, horizon", [
    ([2.5e-5], [1.0, 0.0098, 2.5e-5], 0.76, 3000.0),  # nearly critically damped pair
    ([1.0], [1.0, 0.4, 1.0], 0.3, 40.0),  # an oscillating pair (zeta = 0.2)
    ([-0.5, 1.0], [1.0, 2.0, 1.0], 0.2, 20.0),  # RHP zero: inverse response
    ([2.0], list(np.poly(-np.ones(4))), 1.0, 30.0),  # 2/(s+1)^4 e^{-s}: fourth order
    ([-3.0], [1.0, 3.0, 2.0], 0.5, 20.0),  # negative gain
    ([1.0001, 0.001], [1.0, 1.001, 0.001], 0.2, 20.0),  # a zero nearly cancelling the slow
])                                                     # pole (0.001): fast 63 %, long tail
def test_step_fotd_matches_the_tangent_and_63_percent_construction(num, den, delay, horizon):
    kp, T, L = _brute_force_step_fotd(num, den, delay, horizon)
    fo = fotd_from_step(num, den, delay)
    assert fo["Kp"] == pytest.approx(kp, rel=1e-9)
    assert fo["L"] == pytest.approx(L, rel=2e-3)
    assert fo["T"] == pytest.approx(T, rel=2e-3)


def test_step_fotd_of_an_fotd_and_of_integrating_models_is_exact():
    assert fotd_from_step([2.0], [5.0, 1.0], 1.0) == {
        "Kp": 2.0, "T": 5.0, "L": 1.0, "method": STEP_METHOD}
    # 0.5/(s(s + 0.5)) e^{-s} = K_v/(s(1 + 2 s)): asymptote 1 (t - 1 - 2)
    fo = fotd_from_step([0.5], [1.0, 0.5, 0.0], 1.0)
    assert fo == {"Kv": pytest.approx(1.0), "L": pytest.approx(3.0),
                  "method": STEP_METHOD_INTEGRATING}
    # a zero's time constant shortens it: (1 + 0.5 s)/(s (1 + 2 s)) -> L = 1 + 2 - 0.5
    assert fotd_from_step([0.5, 1.0], [2.0, 1.0, 0.0], 1.0)["L"] == pytest.approx(2.5)


def test_near_integrating_sotd_gets_the_integrating_amigo_limit():
    # a0 tiny but not zero (as fitted on process P6 with L1 = 0.1): the slow pole at
    # 4.3e-5 rad/s and the fast lag 1/1.11 s must both be resolved (the old 20,001-sample
    # grid over 10 slow time constants put L at its 11 s sample and T_i at 153 s)
    num, den, delay = [1.10986], [1.0, 1.11046, 4.818e-5], 0.09938
    fo = fotd_from_step(num, den, delay)
    pi = amigo(fo)["pi"]
    kv, L = num[0] / den[1], delay + 1.0 / den[1]  # lag as delay
    assert pi["K"] == pytest.approx(0.35 / (kv * L), rel=0.02)
    assert pi["Ti"] == pytest.approx(13.4 * L, rel=0.02)
    # the worker counts it as integrating (lag as delay): the same PI within 2 %
    worker = amigo(fotd_equivalent(Model(tuple(num), tuple(den), delay)))["pi"]
    assert worker["K"] == pytest.approx(pi["K"], rel=0.02)
    assert worker["Ti"] == pytest.approx(pi["Ti"], rel=0.02)


def test_step_fotd_refuses_what_has_no_fotd():
    for num, den in (([1.0], [1.0, -0.5, 1.0]),  # unstable
                     ([1.0, 0.0], [1.0, 1.0, 1.0]),  # zero static gain
                     ([1.0], [1.0, 0.0, 0.0])):  # double integrator
        with pytest.raises(ValueError, match="step FOTD"):
            fotd_from_step(num, den, 1.0)


def test_unstable_fit_falls_back_to_a_frequency_domain_fotd_and_says_why():
    fo = fotd_equivalent(Model((1.0,), (1.0, -0.05, 1.0), 0.5))
    assert "fallback" in fo["method"] and "unstable" in fo["method"]


def test_top_tuning_falls_back_to_migo_when_amigo_ms_is_poor():
    from identification.tuning import top_tuning

    good = {"K": 1.0, "Ti": 2.0, "Td": 0.0, "b": 0.0, "Ms": 1.3}
    poor = {"K": 9.0, "Ti": 2.0, "Td": 0.5, "b": 0.0, "Ms": 3.1}
    migo_pid = {"K": 2.0, "Ti": 3.0, "Td": 0.4, "b": 1.0, "Ms": 1.35}
    out = top_tuning("sotd", {"amigo_pi": good, "amigo_pid": poor, "migo_pi": None,
                              "migo_pid": migo_pid})
    assert out["pi"] is good and out["pi_method"] == "AMIGO"
    assert out["pid"] is migo_pid and out["pid_method"] == "MIGO"
    out = top_tuning("fotd", {"amigo_pi": poor, "amigo_pid": poor})
    assert out["pi"] is poor and out["pi_method"] == "AMIGO"


def test_delay_free_fotd_is_tuned_not_a_division_by_zero():
    # a first-order lag without delay fits L = 0: the tuning must stay finite
    out = tune(Model((1.0,), (1.0, 1.0), 0.0), with_migo=False)
    for name in ("amigo_pi", "amigo_pid"):
        assert np.isfinite(out[name]["K"]) and out[name]["K"] > 0
        assert np.isfinite(out[name]["Ti"]) and out[name]["Ti"] > 0
        assert out[name]["Ms"] < 1.4


def test_identify_delay_free_first_order_process():
    from identification.identify import identify
    from identification.synthetic import relay_experiment

    res = identify(relay_experiment([1.0], [1.0, 1.0], 0.0, h=0.01, design="Rel2Ch0"),
                   models=("fotd",))
    m = res["models"]["fotd"]
    assert m["den"] == pytest.approx([1.0, 1.0], rel=1e-3)
    assert m["delay"] == pytest.approx(0.0, abs=1e-3)
    assert np.isfinite(res["tuning"]["pi"]["K"])
