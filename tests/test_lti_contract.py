"""One LTI contract: plant_sim.lti and identification agree, integrating case
included (the sign of an integrating process's gain)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from identification.models import Model
from identification.tuning import ultimate_point
from plant_sim import lti
from plant_sim.lti import LTIProcess

CASES = [
    ((1.0,), (1.0, 1.0), 1.0),                 # FOTD
    ((0.1,), (1.0, 0.7, 0.1), 1.5),            # SOTD
    ((0.5,), (1.0, 0.5, 0.0), 1.0),            # integrating, positive gain
    ((-0.5,), (1.0, 0.5, 0.0), 1.0),           # integrating, negative gain
    ((-2.0,), (1.0, 0.5), 0.3),                # negative gain FOTD
    ((0.3, 0.1), (1.0, 0.7, 0.1), 0.8),        # SOZTD
]


@pytest.mark.parametrize(("num", "den", "delay"), CASES)
def test_identification_and_plant_agree(num, den, delay):
    m = Model(num, den, delay)
    p = LTIProcess(num, den, delay, h=0.05)
    w = np.geomspace(1e-3, 1e2, 50)
    np.testing.assert_allclose(m.freqresp(w), p.freqresp(w), rtol=1e-12)
    assert m.static_gain == p.static_gain
    ku_p, wu_p = p.ultimate()
    up = ultimate_point(m)
    if math.isfinite(wu_p):
        assert up is not None
        assert up[0] == pytest.approx(ku_p, rel=1e-9)
        assert up[1] == pytest.approx(wu_p, rel=1e-9)
    else:
        assert up is None


def test_integrating_gain_is_signed():
    assert Model((0.5,), (1.0, 0.5, 0.0)).static_gain == math.inf
    assert Model((-0.5,), (1.0, 0.5, 0.0)).static_gain == -math.inf
    assert lti.static_gain((-1.0,), (1.0, 0.0)) == -math.inf
    # the ultimate point of a negative-gain integrator is that of -P (reverse acting)
    ku, wu = Model((-0.5,), (1.0, 0.5, 0.0), 1.0).ultimate()
    ku2, wu2 = Model((0.5,), (1.0, 0.5, 0.0), 1.0).ultimate()
    assert (ku, wu) == pytest.approx((ku2, wu2))
    # phase of 0.5/(s(s+0.5)) e^{-s} at w: -pi/2 - atan(2w) - w
    w = 0.3
    assert lti.phase((0.5,), (1.0, 0.5, 0.0), 1.0, w) == pytest.approx(
        -math.pi / 2 - math.atan(w / 0.5) - w)
