"""End to end with the product's blocks: the Autotuner on a plant_sim process, identified."""

from __future__ import annotations

import pytest

autotuner = pytest.importorskip("function_blocks.autotuner")
lti = pytest.importorskip("plant_sim.lti")

from identification.identify import identify  # noqa: E402


def _run(num, den, delay, h, design="Rel2Ch2"):
    plant = lti.LTIProcess(num, den, delay, h)
    plant.reset(0.0)
    at = autotuner.Autotuner()
    y = plant.output
    for k in range(200_000):
        at(h, start=(k == 0), y=y, u0=0.0, design=design)
        if at.done or at.aborted:
            break
        y = plant.step(at.u)
    assert at.done and not at.aborted
    return at.experiment()


def test_noise_free_autotuner_experiment_recovers_sotd_exactly():
    num, den, delay = (0.1,), (1.0, 0.7, 0.1), 1.53  # fractional delay: 1.53 = 30.6 h
    exp = _run(num, den, delay, 0.05)
    res = identify(exp, models=("sotd",), true_model=(num, den, delay), with_bode=False)
    m = res["models"]["sotd"]
    assert m["num"][0] == pytest.approx(0.1, rel=1e-3)
    assert m["den"][1] == pytest.approx(0.7, rel=1e-3)
    assert m["den"][2] == pytest.approx(0.1, rel=1e-3)
    assert m["delay"] == pytest.approx(delay, rel=1e-3)
    assert m["nugap"] < 1e-3
    assert res["experiment"]["samples"] == len(exp["t"])
