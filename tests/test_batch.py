"""The AMIGO batch: count, order, numbering, sample entries, suggested sample periods."""

import math

import numpy as np
import pytest

from plant_sim import amigo_batch, batch_entry, suggested_h
from plant_sim.batch import snap_125_down

SERIES = {m * 10.0 ** e for m in (1, 2, 5) for e in range(-4, 1)}


@pytest.fixture(scope="module")
def batch():
    return amigo_batch()


def test_count_order_numbering(batch):
    assert len(batch) == 133
    assert [e.index for e in batch] == list(range(1, 134))
    counts = {}
    for e in batch:
        counts[e.family] = counts.get(e.family, 0) + 1
    assert counts == {"P1": 21, "P2": 21, "P3": 10, "P4": 6, "P5": 9, "P6": 9, "P7": 36,
                      "P8": 11, "P9": 10}
    fams = [e.family for e in batch]
    assert fams == sorted(fams)                     # families contiguous, in order


@pytest.mark.parametrize("index,family,params,num,den,delay", [
    (1, "P1", {"T": 0.02}, (1.0,), (0.02, 1.0), 1.0),
    (21, "P1", {"T": 1000}, (1.0,), (1000.0, 1.0), 1.0),
    (22, "P2", {"T": 0.01}, (1.0,), (1e-4, 0.02, 1.0), 1.0),
    (41, "P2", {"T": 200}, (1.0,), (40000.0, 400.0, 1.0), 1.0),
    (42, "P2", {"T": 500}, (1.0,), (250000.0, 1000.0, 1.0), 1.0),
    (43, "P3", {"T": 0.005}, (1.0,), (2.5e-5, 0.010025, 1.01, 1.0), 0.0),
    (53, "P4", {"n": 3}, (1.0,), (1.0, 3.0, 3.0, 1.0), 0.0),
    (58, "P4", {"n": 8}, (1.0,), (1.0, 8.0, 28.0, 56.0, 70.0, 56.0, 28.0, 8.0, 1.0), 0.0),
    (59, "P5", {"alpha": 0.1}, (1.0,), (1e-6, 0.001111, 0.11211, 1.111, 1.0), 0.0),
    (68, "P6", {"L1": 0.01, "T1": 0.99}, (1.0,), (0.99, 1.0, 0.0), 0.01),
    (76, "P6", {"L1": 1.0, "T1": 0.0}, (1.0,), (1.0, 0.0), 1.0),
    (77, "P7", {"T": 1, "L1": 0.01, "T1": 0.99}, (1.0,), (0.99, 1.99, 1.0), 0.01),
    (112, "P7", {"T": 10, "L1": 1.0, "T1": 0.0}, (10.0,), (10.0, 1.0), 1.0),
    (113, "P8", {"alpha": 0.1}, (-0.1, 1.0), (1.0, 3.0, 3.0, 1.0), 0.0),
    (123, "P8", {"alpha": 1.1}, (-1.1, 1.0), (1.0, 3.0, 3.0, 1.0), 0.0),
    (124, "P9", {"T": 0.1}, (1.0,), (0.01, 0.15, 1.14, 1.0), 0.0),
    (133, "P9", {"T": 1.0}, (1.0,), (1.0, 2.4, 2.4, 1.0), 0.0),
])
def test_sample_entries(batch, index, family, params, num, den, delay):
    e = batch[index - 1]
    assert e.index == index and e.family == family
    assert e.params == params
    assert e.num == pytest.approx(num, rel=1e-12)
    assert e.den == pytest.approx(den, rel=1e-12)
    assert e.delay == delay


def test_p7_inner_loop_is_l1(batch):
    p7 = [e for e in batch if e.family == "P7"]
    assert [(e.params["T"], e.params["L1"]) for e in p7[:10]] == [
        (1, 0.01), (1, 0.02), (1, 0.05), (1, 0.1), (1, 0.3), (1, 0.5), (1, 0.7), (1, 0.9),
        (1, 1.0), (2, 0.01)]


def test_names(batch):
    assert batch[40].name == "P2 T=200"
    assert batch[76].name == "P7 T=1 L1=0.01"
    assert batch[52].name == "P4 n=3"


def test_h_on_series_and_within_bounds(batch):
    for e in batch:
        assert 0.0005 <= e.h <= 1.0
        assert any(math.isclose(e.h, s, rel_tol=1e-12) for s in SERIES), e
        _, wu = e.process().ultimate()
        tu = 2 * math.pi / wu
        # snapped down: never fewer than 100 samples per period, unless clamped at 0.5 ms
        assert e.h <= tu / 100 or e.h == 0.0005
        assert e.h > tu / 100 / 2.5 or e.h == 1.0


def test_h_known_values(batch):
    assert batch[40].h == 0.5        # model 41: T_u = 62.9 s -> 0.629 -> 0.5
    assert batch[52].h == 0.02       # (s+1)^-3: T_u = 3.63 s -> 0.0363 -> 0.02
    assert batch[42].h == 0.0005     # P3 T=0.005: T_u = 31 ms -> clamped at 0.5 ms


def test_snap_and_suggested():
    assert snap_125_down(0.0363) == 0.02
    assert snap_125_down(0.05) == 0.05
    assert snap_125_down(0.0999) == 0.05
    assert snap_125_down(7.0) == 5.0
    assert suggested_h(1e-4) == 0.0005
    assert suggested_h(1e4) == 1.0
    with pytest.raises(ValueError):
        snap_125_down(0.0)


def test_model_41_ultimate(batch):
    ku, wu = batch[40].process().ultimate()
    assert 2 * math.atan(200 * wu) + wu == pytest.approx(math.pi, abs=1e-12)
    assert ku == pytest.approx(1 + (200 * wu) ** 2, rel=1e-12)


def test_process_and_entry_lookup(batch):
    p = batch[0].process()
    assert p.h == batch[0].h and p.delay == 1.0
    assert batch[0].process(h=0.01).h == 0.01
    assert batch_entry(41).name == "P2 T=200"
    with pytest.raises(ValueError):
        batch_entry(0)
    with pytest.raises(ValueError):
        batch_entry(134)
    amigo_batch()[0].params["T"] = -1   # copies: mutation does not leak
    assert amigo_batch()[0].params["T"] == 0.02


def test_every_entry_simulates_consistently(batch):
    u = np.random.default_rng(0).normal(size=1000)
    for e in batch:
        p = e.process()
        y_sim = p.simulate(u)
        y_loop = np.array([p.output] + [p.step(v) for v in u[:-1]])
        scale = max(1.0, float(np.max(np.abs(y_loop))))
        assert np.max(np.abs(y_sim - y_loop)) < 1e-12 * scale, e.name
        p.reset(1.0)                                   # steady state at u0 = 1
        if not p.integrating:
            assert p.step(1.0) == pytest.approx(p.static_gain, rel=1e-9), e.name
