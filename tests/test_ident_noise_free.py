import math

import numpy as np


def test_noise_free_response_of_a_lag_dominated_process_is_identified_not_raised():
    # The relay record of batch process 19 (P1, e^{-s}/(1 + 200 s)) with its noise taken
    # out (y = the exact response to the recorded u): the critically damped SOTD's search
    # runs T past float range; T**2 of a Python float raised OverflowError and identify
    # gave no answer at all. Now the double integrator is refused by the guard and the
    # FOTD (the truth's own structure) is chosen, essentially exact.
    from identification.identify import as_model, identify
    from identification.metrics import chordal_nugap
    from identification.models import simulate
    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import run_experiment

    entry = amigo_batch()[18]
    tu = 2 * math.pi / entry.process().ultimate()[1]
    params = {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
              "timeout": 200 * tu, "design": "Rel2Ch0", "gamma": 2.0}
    exp, _ = run_experiment(19, entry.h, 0.01, 0, params, classic=False, max_time=220 * tu)
    truth = as_model((list(entry.num), list(entry.den), entry.delay))
    exp["y"] = list(simulate(truth, np.asarray(exp["u"]), entry.h))
    res = identify(exp, with_bode=False)
    assert res["best"] == "fotd"
    assert chordal_nugap(as_model(res["models"]["fotd"]), truth)[0] < 1e-3
    assert "infinity" in res["models"]["sotd"]["damping"]["reason"]
