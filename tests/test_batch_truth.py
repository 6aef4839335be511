"""Tunings judged on the true process, batch overrides, the classic rule note."""

from __future__ import annotations

import math

import pytest

from identification.truth import judge_on_truth, load_iae, setpoint_overshoot
from plant_sim import LTIProcess, amigo_batch
from plc_runtime.apps.batch import parse_overrides, summarise


def test_setpoint_overshoot_of_a_pi_on_a_first_order_lag():
    p = LTIProcess([1.0], [1.0, 1.0], 0.0, h=0.001)
    # PI with Ti = T cancels the pole: L = K/(Ti s), a first-order closed loop, no overshoot
    assert setpoint_overshoot(p, {"K": 1.0, "Ti": 1.0}, 20.0) == pytest.approx(0.0, abs=1e-6)
    # an aggressive PI on a lag with delay overshoots; b = 0 removes most of it
    q = LTIProcess([1.0], [1.0, 1.0], 0.5, h=0.01)
    aggressive = setpoint_overshoot(q, {"K": 2.0, "Ti": 0.5}, 40.0)
    gentle = setpoint_overshoot(q, {"K": 2.0, "Ti": 0.5, "b": 0.0}, 40.0)
    assert aggressive > 0.3 and gentle < aggressive
    assert math.isnan(setpoint_overshoot(q, None, 10.0))


def test_judge_on_truth_reports_ms_iae_ratio_and_overshoot():
    entry = amigo_batch()[0]
    process = entry.process()
    ref = load_iae(process, {"K": 0.3, "Ti": 1.0}, 100.0)
    j = judge_on_truth(entry, process, {"K": 0.3, "Ti": 1.0}, ref, 100.0)
    assert j["iae_ratio"] == pytest.approx(1.0)
    assert 1.0 <= j["ms"] < 10 and j["overshoot"] >= 0.0
    bad = judge_on_truth(entry, process, {"K": -1.0, "Ti": 1.0}, ref, 100.0)
    assert all(math.isnan(v) for v in bad.values())


def test_truth_summary_counts_the_criterion_per_tuning():
    def rec(ms, ratio):
        j = {"ms": ms, "iae_load": 1.0, "iae_ratio": ratio, "overshoot": 0.1}
        return {"design": "Rel2Ch0", "best": "sotd", "nugap": {"sotd": 0.01},
                "ratio_experiment_time": 1.0, "experiment_s": 3.0, "tu_true": 1.0,
                "classic_experiment_s": 3.0, "truth_pi": j, "truth_pid": j,
                "truth_classic_pi": j}

    s = summarise([rec(1.4, 1.0), rec(1.7, 1.0), rec(1.5, 1.2), rec(1.3, 1.05)],
                  ["Rel2Ch0"])["Rel2Ch0"]
    assert s["truth_pi"]["both"] == pytest.approx(0.5)
    assert s["truth_pi"]["ms_le_1.6"] == pytest.approx(0.75)
    assert s["truth_pi"]["iae_le_1.1"] == pytest.approx(0.75)


def test_parse_overrides():
    assert parse_overrides(["x=0.1", "noise_min=30", "direction=reverse"]) == {
        "x": 0.1, "noise_min": 30, "direction": "reverse"}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["x"])


def test_classic_result_says_why_amigo_was_not_applied():
    from function_blocks.classic_relay import ClassicRelayAutotuner

    h = 0.02
    p = LTIProcess([1.0], [1.0, 1.0], 0.5, h=h)
    p.reset(0.0)
    at = ClassicRelayAutotuner(noise_samples=20)
    y = p.output
    for _ in range(20000):
        at(h, start=True, y=y, u0=0.0)
        if not at.active:
            break
        y = p.step(at.u)
    res = at.result()
    assert at.done and res["amigo"] is None and res["rule"] == "ziegler-nichols"
    assert "K_p" in res["rule_note"]


def test_batch_runs_on_a_dask_local_cluster(tmp_path, capsys):
    """``softplc batch --dask ADDRESS`` with the address of a LocalCluster on 127.0.0.1."""
    import json

    distributed = pytest.importorskip("distributed")
    from plc_runtime.apps.cli import main

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        out = tmp_path / "b.json"
        code = main(["batch", "--dask", cluster.scheduler_address, "--indices", "28",
                     "--designs", "Rel2Ch0", "--seeds", "1", "--json", str(out)])
        assert code == 0
        data = json.loads(out.read_text())
        (rec,) = data["records"]
        assert "error" not in rec and rec["index"] == 28 and rec["design"] == "Rel2Ch0"
        assert rec["experiment_s"] > 0 and rec["truth_pi"]["ms"] > 1.0


def test_batch_dask_unreachable_scheduler_is_a_clear_error(capsys):
    pytest.importorskip("distributed")
    from plc_runtime.apps.cli import main

    code = main(["batch", "--dask", "tcp://127.0.0.1:1", "--indices", "28",
                 "--designs", "Rel2Ch0", "--seeds", "1"])
    assert code == 2
    assert "--dask: cannot connect" in capsys.readouterr().err
