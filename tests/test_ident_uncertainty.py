"""The uncertainty / certainty contract, nesting, the reduced FOTD, the reason."""

from __future__ import annotations

import numpy as np
import pytest

from identification.certainty import CERTAIN_THRESHOLD
from identification.identify import identify
from identification.synthetic import relay_experiment

LAG2 = ([1.0], [400.0, 40.0, 1.0], 1.0)  # e^{-s}/(1 + 20 s)^2: lag-dominated


def _run(true, sigma, seed=0, design="Rel2Ch2", h=0.5):
    exp = relay_experiment(*true, h=h, design=design, noise_sigma=sigma, seed=seed)
    return identify(exp, true_model=true, with_bode=False)


def test_result_contract_keys():
    res = _run(LAG2, 0.01)
    for kind, m in res["models"].items():
        u = m["uncertainty"]
        assert u["level"] == 0.95 and isinstance(u["method"], str) and u["method"]
        assert 0.0 <= u["nugap_bound"] <= 1.0, kind
        assert set(u["param_std"]) >= {"b0", "a0", "L"}
        assert all(np.isfinite(v) and v >= 0 for v in u["param_std"].values())
    c = res["certainty"]
    assert c["model"] == res["best"]
    assert c["nugap_bound"] == res["models"][res["best"]]["uncertainty"]["nugap_bound"]
    assert c["base_threshold"] == CERTAIN_THRESHOLD
    assert c["threshold"] == pytest.approx(CERTAIN_THRESHOLD * c["chordal_scale"])
    assert c["chordal_scale"] == pytest.approx(1.0, abs=1e-3)  # gain 1: unscaled
    assert c["certain"] is (c["nugap_bound"] <= c["threshold"])
    assert res["best_reason"].startswith(res["best"])


def test_bound_grows_with_the_noise_and_covers_the_truth():
    quiet, noisy = _run(LAG2, 0.002), _run(LAG2, 0.05)
    b_quiet = quiet["certainty"]["nugap_bound"]
    b_noisy = noisy["certainty"]["nugap_bound"]
    assert b_noisy > 3 * b_quiet
    for res in (quiet, noisy):
        best = res["models"][res["best"]]
        assert best["nugap"] <= best["uncertainty"]["nugap_bound"]


def test_richer_models_never_fit_worse_than_the_nested_simpler_one():
    # a first-order process: the SOTD and SOZTD contain the FOTD optimum
    res = _run(([1.0], [0.5, 1.0], 0.2), 0.01, h=0.01, design="Rel2Ch0")
    f = {k: m["fit_optimum"]["mse"] for k, m in res["models"].items()}
    assert f["sotd"] <= f["fotd"] * (1 + 1e-3)
    assert f["soztd"] <= f["sotd"] * (1 + 1e-3)
    assert res["nesting"]["ok"]
    assert res["models"][res["best"]]["nugap"] < 0.05


def test_reported_fotd_of_a_lag_dominated_process_keeps_the_gain():
    res = _run(LAG2, 0.01)
    fotd = res["models"]["fotd"]
    gain = fotd["num"][0] / fotd["den"][1]
    assert gain == pytest.approx(1.0, rel=0.3)  # not the near-integrator of the MSE optimum
    assert fotd["reduction"]["from"] == res["best"]
    assert fotd["nugap"] < 0.1


def test_no_drift_or_initial_state_on_a_stationary_record():
    res = _run(LAG2, 0.01, design="Rel2Ch0")
    assert res["nuisance"]["drift"] is False and res["nuisance"]["initial_state"] is False
    for m in res["models"].values():
        assert m["drift"] == 0.0


def test_bound_is_the_sum_of_its_reported_parts():
    from identification.uncertainty import STRUCTURE

    res = _run(LAG2, 0.01)
    u = res["models"][res["best"]]["uncertainty"]
    share = max(0.0, 1 - (1 + u["white_tolerance"]) / u["inflation"])
    assert u["structure_part"] == pytest.approx(STRUCTURE * share * u["chordal_scale"])
    assert u["variance_part"] > 0
    assert u["nugap_bound"] == pytest.approx(min(1.0, u["variance_part"] + u["structure_part"]))
    assert "variance_part" not in res["models"]["fotd"]["uncertainty"]  # a reduction
    for m in res["models"].values():  # the others: at least their own parts
        v = m["uncertainty"]
        if "variance_part" not in v:
            continue
        assert v["nugap_bound"] >= min(1.0, v["variance_part"] + v["structure_part"]) - 1e-12


def test_fotd_of_an_integrating_model_keeps_the_sign_of_its_gain():
    # 2 e^{-0.5 s} / (s (s + 2)): Re P < 0 at low frequency although the gain is positive
    from identification.metrics import chordal_nugap
    from identification.models import Model
    from identification.reduce import reduce_to_fotd

    m = Model((2.0,), (1.0, 2.0, 0.0), 0.5, "sotd")
    red, dist = reduce_to_fotd(m, [(1e3, 1e3, 1.0)], 1e6)
    assert red.num[-1] > 0
    assert dist < 0.12 and chordal_nugap(red, m)[0] < 0.12  # a wrong sign is > 0.6


def test_fotd_floor_of_a_double_lag_does_not_depend_on_the_delay():
    # e^{-Ls}/(1 + s)^2: a delay common to both cancels in |P1 - P2|, so the best FOTD's
    # chordal distance is the same for every L (0.0608: the batch P2 family's floor)
    from identification.models import Model
    from identification.reduce import reduce_to_fotd

    dists = []
    for L in (0.1, 1.0, 5.0):
        m = Model((1.0,), (1.0, 2.0, 1.0), L, "sotd")
        dists.append(reduce_to_fotd(m, [(1.0, 1.5, L + 0.5)], 1e6)[1])
    assert dists == pytest.approx([0.0608] * 3, abs=1.5e-3)


def test_a_double_lag_gets_the_critically_damped_sotd_when_the_free_pair_buys_nothing():
    from identification.structure import BIC_TIE

    res = _run(LAG2, 0.01)
    s = res["models"]["sotd"]
    dmp = s["damping"]
    assert isinstance(dmp["reason"], str) and dmp["reason"]
    if dmp["critically_damped"]:
        _, a1, a0 = s["den"]
        assert a1 * a1 == pytest.approx(4 * a0, rel=1e-9)  # a double real pole
        assert dmp["bic_gain_of_the_complex_pair"] <= BIC_TIE
        assert s["fit_optimum"]["mse"] <= res["models"]["fotd"]["fit_optimum"]["mse"] * 1.001
    else:
        assert dmp["bic_gain_of_the_complex_pair"] > BIC_TIE
    assert s["nugap"] < 0.03


def test_a_resonant_process_keeps_its_complex_pole_pair():
    # e^{-0.5 s} / (s^2 + 0.6 s + 1): zeta 0.3, the resonance is in the record
    res = _run(([1.0], [1.0, 0.6, 1.0], 0.5), 0.01, h=0.05)
    s = res["models"]["sotd"]
    assert s["damping"]["critically_damped"] is False
    _, a1, a0 = s["den"]
    assert a1 * a1 < 4 * a0
    assert s["nugap"] < 0.05
