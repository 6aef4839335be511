"""The TOZTD in the engineer's form: K (1 + Tz s) e^{-Ls} / ((1 + T1 s)(1 + T2 s)(1 + T3 s)),
or T1 and (wn, zeta) of a complex pair; the model table's T3 column only when needed."""

from __future__ import annotations

import numpy as np
import pytest

from identification.report import model_table, time_constants


def _toztd(k: float, tz: float, den: np.ndarray, delay: float) -> dict:
    return {"num": [k * tz, k], "den": [float(c) for c in den], "delay": delay}


def test_three_real_poles_give_k_t1_t2_t3_tz_l():
    k, t1, t2, t3, tz, delay = 2.0, 10.0, 3.0, 0.5, 1.0, 0.7
    den = np.polymul(np.polymul([t3, 1.0], [t1, 1.0]), [t2, 1.0])  # order does not matter
    p = time_constants(_toztd(k, tz, den, delay))
    for key, want in (("K", k), ("T1", t1), ("T2", t2), ("T3", t3), ("Tz", tz), ("L", delay)):
        assert p[key] == pytest.approx(want, rel=1e-9), key
    assert p["T1"] >= p["T2"] >= p["T3"]
    assert "wn" not in p and "zeta" not in p


def test_a_lag_and_a_complex_pair_give_t1_wn_zeta():
    k, t1, tz, delay = 2.0, 10.0, 1.0, 0.7
    den = np.polymul([t1, 1.0], [1.0, 0.4, 1.0])  # (1 + 10 s)(s^2 + 0.4 s + 1)
    p = time_constants(_toztd(k, tz, den, delay))
    for key, want in (("K", k), ("T1", t1), ("wn", 1.0), ("zeta", 0.2), ("Tz", tz),
                      ("L", delay)):
        assert p[key] == pytest.approx(want, rel=1e-9), key
    assert "T2" not in p and "T3" not in p


def _result(**models: dict) -> dict:
    return {"models": {kind: {**m, "mse": 1e-4, "fit_percent": 95.0}
                       for kind, m in models.items()}}


def test_model_table_has_a_t3_column_only_with_a_toztd():
    fotd = {"num": [2.0], "den": [10.0, 1.0], "delay": 0.7}
    sotd = {"num": [2.0], "den": [30.0, 13.0, 1.0], "delay": 0.7}
    soztd = {"num": [2.0, 2.0], "den": [30.0, 13.0, 1.0], "delay": 0.7}
    den = np.polymul(np.polymul([10.0, 1.0], [3.0, 1.0]), [0.5, 1.0])
    toztd = _toztd(2.0, 1.0, den, 0.7)

    without = model_table(_result(fotd=fotd, sotd=sotd, soztd=soztd))
    assert "T3 [s]" not in without[0]
    with_t3 = model_table(_result(fotd=fotd, sotd=sotd, soztd=soztd, toztd=toztd))
    header = with_t3[0]
    assert "T3 [s]" in header
    row = next(line for line in with_t3 if line.startswith("toztd"))
    end = header.index("T3 [s]") + len("T3 [s]")  # right-aligned: 0.5 ends under the label
    assert row[:end].rstrip().endswith("0.5"), (header, row)
