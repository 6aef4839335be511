"""MSE, fit percent, chordal distance and the two nu-gaps, against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from identification.metrics import (
    bode,
    chordal,
    chordal_nugap,
    fit_percent,
    mse,
    vinnicombe_nugap,
    winding_number,
)
from identification.models import Model


def m(num, den, delay=0.0):
    return Model(tuple(map(float, num)), tuple(map(float, den)), float(delay))


def test_mse_and_fit_percent():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    yhat = y + np.array([0.1, -0.1, 0.1, -0.1])
    assert mse(y, yhat) == pytest.approx(0.01)
    assert fit_percent(y, yhat) == pytest.approx(100 * (1 - 0.2 / np.sqrt(5.0)))
    assert fit_percent(y, y) == 100.0


def test_chordal_distance_values():
    assert chordal(1.0, -1.0) == pytest.approx(1.0)
    assert chordal(1.0, 1.0) == 0.0
    assert chordal(0.0, 1.0) == pytest.approx(1 / np.sqrt(2))
    assert chordal(np.inf, 1.0) == pytest.approx(1 / np.sqrt(2))


def test_gain_mismatch_closed_form():
    # P1 = k1/(s+1), P2 = k2/(s+1): kappa(w) = |k1-k2| r / sqrt((1+k1^2 r^2)(1+k2^2 r^2)),
    # r = 1/|jw+1| <= 1: the sup is at w = 0 when k1 k2 >= 1... here k1=2, k2=1 -> max at
    # r^2 = 1/(k1 k2) (interior) giving |k1-k2|/(k1+k2) = 1/3
    k, w = chordal_nugap(m([2], [1, 1]), m([1], [1, 1]))
    assert k == pytest.approx(1 / 3, abs=1e-9)
    assert 1 / np.abs(1j * w + 1) ** 2 == pytest.approx(0.5, rel=1e-4)


def test_pure_delay_difference_reaches_ripple_maximum():
    # P1 = e^{-s}, P2 = e^{-1.5s}: kappa = |1 - e^{-0.5jw}|/2, max 1 at w = 2 pi (ripple)
    k, w = chordal_nugap(m([1], [0.001, 1], 1.0), m([1], [0.001, 1], 1.5))
    assert k == pytest.approx(1.0, abs=2e-3)


def test_delay_mismatch_on_lag_process_is_found_between_grid_points():
    p1 = m([1], [40000, 400, 1], 1.0)
    p2 = m([1], [40000, 400, 1], 1.3)
    k, w = chordal_nugap(p1, p2)
    ws = np.linspace(1e-4, 2, 400001)
    dense = chordal(p1.freqresp(ws), p2.freqresp(ws)).max()
    assert k >= dense - 1e-9
    assert k == pytest.approx(dense, rel=1e-5)


def test_vinnicombe_equals_chordal_when_winding_condition_holds():
    p1, p2 = m([2], [1, -1]), m([1], [1, 1])  # one unstable: condition holds (see reference)
    wno, gmin = winding_number(p1, p2)
    assert wno == -1 and gmin > 0.1
    assert vinnicombe_nugap(p1, p2) == pytest.approx(chordal_nugap(p1, p2)[0])
    assert vinnicombe_nugap(p1, p2) == pytest.approx(3 / np.sqrt(10), abs=1e-9)


def test_vinnicombe_is_one_when_winding_condition_fails():
    # 0.5/(s+1) vs 0.5/(s-1): g = 1 - 0.25/(s+1)^2 has no RHP zeros/poles, eta(P2) = 1
    p1, p2 = m([0.5], [1, 1]), m([0.5], [1, -1])
    assert chordal_nugap(p1, p2)[0] == pytest.approx(0.8, abs=1e-9)
    assert vinnicombe_nugap(p1, p2) == 1.0
    assert vinnicombe_nugap(p2, p1) == 1.0


def test_integrators_with_delays():
    # 1/s vs 1.1/s: kappa = 0.1 w / sqrt((w^2+1)(w^2+1.21)), max at w^2 = sqrt(1.21) = 1.1
    p1, p2 = m([1], [1, 0]), m([1.1], [1, 0])
    want = 0.1 * np.sqrt(1.1) / np.sqrt(2.1 * 2.31)
    assert vinnicombe_nugap(p1, p2) == pytest.approx(want, rel=1e-6)
    # integrator vs a stable near-integrator, both delayed: condition holds, no ripple loss
    p3 = m([1], [1, 0], 1.0)
    p4 = m([1.1], [1, 0.01], 1.2)
    assert vinnicombe_nugap(p3, p4) == pytest.approx(chordal_nugap(p3, p4)[0])
    assert 0 < vinnicombe_nugap(p3, p4) < 1


def test_identical_models_have_zero_gap():
    p = m([1, 2], [1, 0.4, 1], 0.7)
    assert chordal_nugap(p, p)[0] == pytest.approx(0.0, abs=1e-12)
    assert vinnicombe_nugap(p, p) == pytest.approx(0.0, abs=1e-12)


def test_bode_phase_includes_delay_continuously():
    b = bode(m([1], [1, 1], 2.0), w=np.array([0.1, 1.0, 10.0]))
    assert b["mag"][1] == pytest.approx(1 / np.sqrt(2))
    assert b["phase_deg"][1] == pytest.approx(-45.0 - np.degrees(2.0))
    assert b["phase_deg"][2] == pytest.approx(-np.degrees(np.arctan(10.0)) - np.degrees(20.0))
