"""identification.truth: the references on the true process and the scoring on it, outside
the runtime (the batch and the benchmarks import them from here)."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from identification.truth import (
    amigo_pi_step,
    amigo_pi_true,
    judge_on_truth,
    load_iae,
    truth_reference,
)
from identification.tuning import amigo, fotd_from_step
from plant_sim import LTIProcess, amigo_batch


def test_the_reference_is_amigo_on_the_step_response_fotd_and_its_horizon():
    entry = amigo_batch()[0]
    process = entry.process()
    _, wu = process.ultimate()
    tu = 2 * math.pi / wu
    ref = truth_reference(entry, process, tu)
    expected = amigo(fotd_from_step(list(entry.num), list(entry.den), entry.delay))["pi"]
    assert ref.pi == expected
    assert ref.horizon == max(40 * tu, 10 * expected["Ti"])
    assert (ref.pi_ms_rule, ref.reduction) == amigo_pi_true(entry, process)
    assert ref.reduction == "step response"


def test_an_unstable_process_has_no_step_response_pi():
    with pytest.raises(ValueError):
        amigo_pi_step([1.0], [1.0, -1.0], 0.1)


def test_a_unusable_tuning_scores_nan_and_an_unstable_loop_inf():
    process = LTIProcess([1.0], [1.0, 1.0], 0.5, h=0.01)
    assert math.isnan(load_iae(process, {"K": float("nan"), "Ti": 1.0}, 10.0))
    assert math.isnan(load_iae(process, None, 10.0))
    assert load_iae(process, {"K": 50.0, "Ti": 0.1}, 50.0) == math.inf

    class Entry:
        num, den, delay = (1.0,), (1.0, 1.0), 0.5

    judged = judge_on_truth(Entry(), process, {"K": 1.0, "Ti": 1.0}, 2.0, 30.0)
    assert judged["iae_ratio"] == pytest.approx(judged["iae_load"] / 2.0)
    assert 1.0 < judged["ms"] < 3.0


def test_the_scoring_module_does_not_import_the_runtime():
    code = ("import sys, identification.truth as t; "
            "print(any(m.startswith('plc_runtime') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
