"""AMIGO rules by hand, FOTD equivalents, MIGO optimality and its M-circle constraint."""

from __future__ import annotations

import numpy as np
import pytest

from identification.models import Model
from identification.tuning import (
    CENTRE,
    RADIUS,
    _controller,
    _wgrid,
    amigo,
    fotd_equivalent,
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
    # e^{-s}/(1+200s)^2: the half rule (T = 300, L = 101) beats the ultimate-point match
    fo = fotd_equivalent(Model((1.0,), (40000.0, 400.0, 1.0), 1.0))
    assert fo["method"] == "half rule"
    assert fo["T"] == pytest.approx(300.0) and fo["L"] == pytest.approx(101.0)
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


def test_complex_pair_uses_double_lag_half_rule_when_it_is_more_robust():
    # 1/(s^2 + 0.0098 s + 2.5e-5) e^{-0.76 s}: a nearly critically damped pair, wn = 0.005
    fo = fotd_equivalent(Model((2.5e-5,), (1.0, 0.0098, 2.5e-5), 0.76))
    assert fo["method"] == "half rule"
    assert fo["T"] == pytest.approx(300.0) and fo["L"] == pytest.approx(100.76)


def test_top_tuning_falls_back_to_migo_when_amigo_ms_is_poor():
    from identification.identify import top_tuning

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
