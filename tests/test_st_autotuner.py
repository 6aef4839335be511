"""The ST Autotuner (autotuner.st, compiled) gives the Python Autotuner's experiment:
same switch times, phases, end, and u, y (bit for bit here; the target is 1e-12
relative). The whole AMIGO batch is checked by benchmarks/st_equivalence.py."""

from __future__ import annotations

import math
import random
import sys
from pathlib import Path

import pytest

from function_blocks.sequencer import Autotuner
from function_blocks.st.blocks import st_autotuner_class
from plant_sim.factory import make_plant

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from st_equivalence import compare_case  # noqa: E402


@pytest.mark.parametrize("design", ["Rel2Ch2", "Rel3Ch0"])
@pytest.mark.parametrize("index", [1, 41, 77, 120])
def test_batch_process_experiment_is_identical(index, design):
    r = compare_case(index, design, seed=0, noise=0.01)
    assert r["equivalent"], r
    assert r["samples"] > 200


def drive(tuner, plant, steps, h, faults=(), nans=(), abort_at=None, gain=1.0,
          certain_from=None):
    """Run a tuner against a plant with scripted faults; returns the experiment."""
    y = plant.reset(0.0)["y"]
    for k in range(steps):
        yk = math.nan if k in nans else y
        if certain_from is not None:
            tuner.certain = k >= certain_from
        tuner(h, start=True, y=yk, u0=0.5, sensor_fault=k in faults, abort=k == abort_at)
        if not tuner.active:
            break
        y = plant.step(gain * (tuner.u - 0.5))["y"]
    return tuner.experiment()


def assert_same_experiment(a, b):
    assert a["t"] == b["t"] and a["phase"] == b["phase"]
    for key in ("u", "y", "yf"):
        for x, z in zip(a[key], b[key], strict=True):
            assert x == z or (x != x and z != z), key
    ma, mb = a["meta"], b["meta"]
    for key, va in ma.items():
        vb = mb[key]
        if key in ("abort_reason", "auto_stop"):  # numbers printed by LREAL_TO_STRING in ST
            assert bool(va) == bool(vb)
            assert va.split(" ")[0] == vb.split(" ")[0]
            continue
        assert va == vb or (va != va and vb != vb), (key, va, vb)


TF = {"type": "tf", "num": [1.0], "den": [5.0, 1.0], "delay": 1.0}


@pytest.mark.parametrize("case", [
    dict(),                                                     # nominal Rel2Ch2
    dict(params=dict(design="Rel3Ch4", direction="reverse"), gain=-1.0),
    dict(noise=0.0),                                            # noise free
    dict(params=dict(ramp_time=0.0, chirp_amplitude=0.3, x=0.05)),
    dict(params=dict(ramp_time=3.0, min_hysteresis=0.05, y_max=0.4)),  # y_max abort
    dict(nans=(150, 151, 300)),                                 # tolerated bad samples
    dict(nans=(150, 151, 152, 153)),                            # too many: abort
    dict(faults=(200,)),                                        # sensor fault
    dict(abort_at=250),                                         # operator abort
    dict(params=dict(timeout=20.0)),                            # timeout
    dict(params=dict(gamma=-1.0)),                              # invalid: abort at start
    dict(params=dict(design="RelXCh2")),
    dict(drift=0.002),                                          # drift followed
    dict(params=dict(noise_min=30)),                            # statistical noise stop
    dict(params=dict(noise_min=30), drift=0.01),
    dict(params=dict(design="RelAuto")),                        # stops at max switches
    dict(params=dict(design="RelAuto", auto_time_limit=40.0)),  # stops at the time limit
    dict(params=dict(design="RelAuto"), certain_from=300),      # the worker is certain
    dict(params=dict(design="RelAuto", auto_max_switches=0)),   # invalid
    dict(params=dict(noise_min=2)),                             # invalid
    dict(params=dict(design="Rel2Ch0", first_level="auto")),    # low level first
    dict(params=dict(first_level="low", ramp_time=3.0)),        # the ramp to the low level
    dict(params=dict(design="Rel3Ch2", chirp_at="switch", first_level="auto")),
    dict(params=dict(chirp_at="switch")),                       # the chirp from switch 2
    dict(params=dict(first_level="weak")),                      # invalid
    dict(params=dict(design="RelAuto", chirp_at="later")),      # invalid
    # the ramp's hit on the raw deviation: a sensitive process (Δu 20× what suits it)
    dict(params=dict(ramp_time=6.0, ramp_hit_samples=2, relay_amplitude=20.0)),
    dict(params=dict(ramp_time=6.0, ramp_hit_samples=2, relay_amplitude=20.0,
                     first_level="low", direction="reverse"), gain=-1.0),
    dict(params=dict(ramp_time=6.0, ramp_hit_samples=3), nans=(60, 61, 62)),
    dict(params=dict(design="RelAuto", ramp_time=6.0, ramp_hit_samples=2,
                     relay_amplitude=20.0)),
    dict(params=dict(ramp_hit_samples=-1)),                     # invalid
    dict(params=dict(design="Rel2Ch0", gamma=4.0)),             # the switch-1 rule at γ ≠ 2
    dict(params=dict(design="Rel3Ch0", gamma=3.0, first_level="low")),
])
def test_scripted_experiments_are_identical(case):
    h = 0.1
    params = dict(case.get("params", {}))
    noise = case.get("noise", 0.01)
    plant_cfg = dict(TF, noise_sigma=noise)
    if "drift" in case:
        plant_cfg["drift"] = case["drift"]
    runs = []
    for cls in (Autotuner, st_autotuner_class()):
        tuner = cls(**params)
        plant = make_plant(plant_cfg, h, seed=3)
        runs.append(drive(tuner, plant, 4000, h, faults=case.get("faults", ()),
                          nans=case.get("nans", ()), abort_at=case.get("abort_at"),
                          gain=case.get("gain", 1.0), certain_from=case.get("certain_from")))
    assert_same_experiment(*runs)
    assert runs[0]["meta"]["done"] or runs[0]["meta"]["aborted"]


def test_full_record_aborts_with_a_reason():
    """PLC-shaped: the record holds AT_CAPACITY samples; a longer experiment is ABORTed."""
    st = st_autotuner_class()(design="Rel2Ch0")
    rng = random.Random(0)
    for _ in range(30005):
        st(0.1, start=True, y=rng.gauss(0.0, 0.01), u0=0.0)  # never switches
        if not st.active:
            break
    assert st.aborted and "experiment record full (AT_CAPACITY = 30000" in st.abort_reason
    assert st.rec_n == 30000 and len(st.experiment()["t"]) == 30000
