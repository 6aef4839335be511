"""The report shows exactly the models it reports: a reduced FOTD labelled as reduced with its
own fit, degenerate structures in their simpler form, a double pole as two equal lags."""

from __future__ import annotations

import numpy as np
import pytest

from identification.models import Model, simulate
from identification.report import model_table, simpler_form, time_constants
from plc_runtime.programs.session_report import model_curves


def test_a_critically_damped_pair_is_two_equal_lags_not_a_complex_pair():
    T = 16.38
    p = time_constants({"num": [0.04 / T**2], "den": [1.0, 2.0 / T, 1.0 / T**2],
                        "delay": 0.0})
    assert "zeta" not in p and "wn" not in p
    assert p["T1"] == pytest.approx(T, rel=1e-9) and p["T2"] == pytest.approx(T, rel=1e-9)
    # a genuinely complex pair stays one
    q = time_constants({"num": [1.0], "den": [1.0, 0.4, 1.0], "delay": 0.0})
    assert q["zeta"] == pytest.approx(0.2)


def test_a_negligible_lag_or_zero_gives_the_simpler_form():
    p = {"K": 0.038, "T1": 16.4, "T2": 16.4, "T3": 1.0e-7, "L": 0.0}
    assert simpler_form("toztd", p, 0.1)[0] == "sotd"
    name, q, why = simpler_form("toztd", {**p, "Tz": 2.0}, 0.1)
    assert name == "soztd" and "T3" not in q and q["Tz"] == 2.0 and "T3" in why[0]
    assert simpler_form("soztd", {"K": 1.0, "T1": 3.0, "T2": 1.0, "Tz": 1e-4}, 0.1)[0] == "sotd"
    # nothing negligible, or no sampling interval known: unchanged
    assert simpler_form("toztd", {**p, "T3": 0.5}, 0.1) == ("toztd", {**p, "T3": 0.5}, [])
    assert simpler_form("toztd", p, None)[0] == "toztd"


def _result() -> dict:
    T = 16.38
    sotd = {"num": [0.038 / T**2], "den": [1.0, 2.0 / T, 1.0 / T**2], "delay": 0.0}
    den = np.polymul(sotd["den"], [1e-7, 1.0])
    toztd = {"num": [0.038 / T**2], "den": list(den), "delay": 0.0}
    fotd = {"num": [0.04 / 34.0], "den": [1.0, 1 / 34.0], "delay": 5.4,
            "reduction": {"from": "sotd"}}
    models = {"fotd": fotd, "sotd": sotd, "toztd": toztd}
    return {"models": {k: {**m, "mse": 1e-6, "fit_percent": 80.0} for k, m in models.items()},
            "experiment": {"h": 0.1}, "units": {"y": "m", "u": "V"}}


def test_model_table_marks_the_reduction_and_the_simpler_forms():
    lines = model_table(_result())
    text = "\n".join(lines)
    assert "T3 [s]" not in lines[0]  # the only third lag is negligible
    assert any(line.startswith("fotd*") for line in lines)
    assert "fotd*: reduced from the sotd" in text
    assert "toztd = sotd: T3 = 1e-07 s < 0.1 h" in text
    assert "complex poles" not in text and "critically damped" in text
    row = next(line for line in lines if line.startswith("toztd"))
    assert row.split()[1:4] == ["0.038", "16.38", "16.38"]


def test_each_curve_is_the_reported_model_with_its_own_fit():
    h = 0.1
    t = np.arange(0.0, 120.0, h)
    u = np.where((t > 10) & (t < 60), 1.0, 0.0) + 9.0
    true = Model((0.04 / 16.0**2,), (1.0, 2.0 / 16.0, 1.0 / 16.0**2), 1.0, "sotd")
    y = simulate(true, u - u[0], h) + 0.15
    res = _result()
    res["models"]["sotd"] = {"num": list(true.num), "den": list(true.den), "delay": 1.0,
                             "offset": 0.15, "drift": 0.0}
    fotd = res["models"]["fotd"]
    curves = model_curves({"t": list(t), "u": list(u), "y": list(y)}, res["models"])
    assert curves["sotd"]["fit_percent"] == pytest.approx(100.0, abs=1e-6)
    assert curves["sotd"]["label"].startswith("SOTD model, fit 100.0 %")
    # the reduced FOTD: its own response with its own least-squares offset, labelled
    own = simulate(Model(tuple(fotd["num"]), tuple(fotd["den"]), fotd["delay"]),
                   u - u[0], h)
    assert np.allclose(curves["fotd"]["y"] - own, np.mean(y - own))
    assert "reduced from the SOTD" in curves["fotd"]["label"]
    fit = 100 * (1 - np.sqrt(np.mean((y - curves["fotd"]["y"]) ** 2)) / np.std(y))
    assert curves["fotd"]["fit_percent"] == pytest.approx(fit)
    assert f"fit {fit:.1f} %" in curves["fotd"]["label"]
    assert "toztd" not in curves  # no offset in this result: not drawn as if fitted
