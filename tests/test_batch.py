"""One case of the batch evaluation, and its closed-loop helpers, on fast processes."""

import math

import pytest

from identification.truth import fotd_equivalent_true, half_rule_true, load_iae
from identification.tuning import fotd_from_step
from plant_sim import LTIProcess, amigo_batch
from plc_runtime.apps.batch import parse_indices, run_case, summarise


def test_fotd_equivalent_of_an_fotd_is_itself():
    p = LTIProcess([2.0], [5.0, 1.0], 1.0, h=0.01)
    fo = fotd_equivalent_true(p)
    assert fo["Kp"] == pytest.approx(2.0, rel=1e-6)
    assert fo["T"] == pytest.approx(5.0, rel=1e-3)
    assert fo["L"] == pytest.approx(1.0, rel=1e-3)


def test_fotd_equivalent_of_an_integrator_with_delay_is_itself():
    p = LTIProcess([0.5], [1.0, 0.0], 2.0, h=0.01)
    fo = fotd_equivalent_true(p)
    assert fo["Kv"] == pytest.approx(0.5, rel=1e-3)
    assert fo["L"] == pytest.approx(2.0, rel=1e-3)


def test_step_response_fotd_recovers_fotd_and_integrator_parameters():
    fo = fotd_from_step([2.0], [5.0, 1.0], 1.0)
    assert fo["Kp"] == pytest.approx(2.0) and fo["L"] == pytest.approx(1.0, rel=1e-3)
    assert fo["T"] == pytest.approx(5.0, rel=2e-3)
    fi = fotd_from_step([0.5], [1.0, 0.0], 2.0)
    assert fi["Kv"] == pytest.approx(0.5, rel=1e-6) and fi["L"] == pytest.approx(2.0, rel=1e-3)


def test_the_batch_reference_and_the_worker_share_one_step_response_fotd():
    import identification.truth as truth
    import identification.tuning as tuning
    from identification.truth import amigo_pi_true

    assert truth.fotd_from_step is tuning.fotd_from_step
    # the truth's reference PI for a high-order process (P4, n = 8: 1/(s+1)^8) is AMIGO on
    # its step-response FOTD, as the worker's suggestion on a model
    entry = next(e for e in amigo_batch() if e.name == "P4 n=8")
    pi, how = amigo_pi_true(entry, entry.process())
    expected = tuning.amigo(fotd_from_step(list(entry.num), list(entry.den), entry.delay))
    assert how == "step response"
    assert pi["K"] == pytest.approx(expected["pi"]["K"])
    assert pi["Ti"] == pytest.approx(expected["pi"]["Ti"])
    assert 1.2 < pi["Ms"] < 1.6


def test_half_rule_of_a_double_lag_and_of_an_integrator_with_lag():
    # 1/(200s+1)^2 e^{-s}: T = 200 + 100, L = 1 + 100 (Skogestad)
    fo = half_rule_true([1.0], [40000.0, 400.0, 1.0], 1.0)
    assert fo["Kp"] == pytest.approx(1.0) and fo["T"] == pytest.approx(300.0, rel=1e-6)
    assert fo["L"] == pytest.approx(101.0, rel=1e-6)
    fi = half_rule_true([1.0], [0.5, 1.0, 0.0], 0.5)  # e^{-0.5s}/(s(0.5s+1))
    assert fi["Kv"] == pytest.approx(1.0) and fi["L"] == pytest.approx(1.0)
    assert half_rule_true([1.0], [1.0, 1.4, 1.0], 0.0) is None  # complex poles


def test_load_iae_of_a_pi_on_a_first_order_lag_matches_the_integral_gain():
    # For a well-damped loop IAE ≈ IE = 1/k_i = Ti/K after a unit load step at the input.
    p = LTIProcess([1.0], [1.0, 1.0], 0.0, h=0.001)
    iae = load_iae(p, {"K": 1.0, "Ti": 1.0}, horizon=30.0)
    assert iae == pytest.approx(1.0, rel=0.02)


def test_load_iae_flags_unusable_parameters():
    p = LTIProcess([1.0], [1.0, 1.0], 1.0, h=0.01)
    assert math.isnan(load_iae(p, None, 10.0))
    assert math.isnan(load_iae(p, {"K": float("nan"), "Ti": 1.0}, 10.0))
    assert load_iae(p, {"K": 50.0, "Ti": 0.1}, 200.0) == math.inf  # unstable loop


def test_one_case_end_to_end_gives_a_complete_record():
    entry = amigo_batch()[68 - 1]  # P6, integrating, fast
    rec = run_case(entry.index, "Rel2Ch0", 0, 0.01)
    for key in ("index", "design", "seed", "nugap", "vinnicombe", "experiment_s",
                "classic_experiment_s", "iae_identified", "iae_true_model", "iae_classic"):
        assert key in rec, key
    assert rec["switches"] == 2 and not rec["aborted"] and not rec["classic_aborted"]
    assert set(rec["nugap"]) == {"fotd", "sotd", "soztd", "toztd"}
    for m in rec["nugap"]:
        assert 0.0 <= rec["nugap"][m] <= rec["vinnicombe"][m] + 1e-9 <= 1.0 + 1e-9
    assert 0 < rec["experiment_s"] < rec["classic_experiment_s"]
    assert math.isfinite(rec["iae_true_model"]) and rec["iae_true_model"] > 0
    summary = summarise([rec], ["Rel2Ch0"])
    assert summary["Rel2Ch0"]["cases"] == 1 and summary["errors"] == 0


def test_summary_table_has_a_column_per_model_kind_aligned_with_its_values(capsys):
    from plc_runtime.apps.batch import print_summary

    nugap = {"fotd": 0.125, "sotd": 0.25, "soztd": 0.375, "toztd": 0.5}
    records = [{"design": "Rel2Ch0", "best": "toztd", "nugap": nugap,
                "ratio_experiment_time": 0.9}]
    summary = summarise(records, ["Rel2Ch0"])
    assert summary["Rel2Ch0"]["nugap_median"] == nugap
    print_summary(summary, ["Rel2Ch0"], 1.0)
    lines = capsys.readouterr().out.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("design") and "FOTD" in line)
    header, row = lines[head], lines[head + 1]
    for kind, value in nugap.items():
        end = header.index(f" {kind.upper()} ") + 1 + len(kind)  # right-aligned columns
        assert row[end - 5:end] == f"{value:.3f}", (kind, header, row)


def test_indices_parse_and_reject_out_of_range():
    assert parse_indices("1-3,41") == [1, 2, 3, 41]
    with pytest.raises(ValueError, match="outside"):
        parse_indices("0-2")


def test_summary_time_ratio_leaves_out_aborted_experiments_and_counts_them():
    def rec(ratio, aborted=False, classic_aborted=False):
        return {"design": "Rel3Ch0", "best": "sotd", "nugap": {"sotd": 0.01},
                "ratio_experiment_time": ratio, "aborted": aborted,
                "classic_aborted": classic_aborted}

    # the classic tuner timed out twice (its "duration" is the timeout): those tiny ratios
    # must not pull the median down
    records = [rec(1.2), rec(1.3), rec(1.4), rec(0.01, classic_aborted=True),
               rec(0.02, classic_aborted=True), rec(5.0, aborted=True)]
    s = summarise(records, ["Rel3Ch0"])["Rel3Ch0"]
    assert s["experiment_time_ratio_median"] == pytest.approx(1.3)
    assert s["experiment_time_ratio_cases"] == 3
    assert s["aborted"] == 1 and s["classic_aborted"] == 2 and s["cases"] == 6


def test_a_dead_worker_process_is_an_error_record_not_the_end_of_the_batch():
    import concurrent.futures as cf
    from concurrent.futures.process import BrokenProcessPool

    from plc_runtime.apps.batch import run_batch

    class DeadPool(cf.Executor):
        def submit(self, fn, *args, **kwargs):
            f = cf.Future()
            f.set_exception(BrokenProcessPool("a child process terminated abruptly"))
            return f

    records = run_batch([1, 2], ["Rel2Ch0"], 1, 0.01, None, executor=DeadPool(),
                        progress=False)
    assert [(r["index"], r["design"], r["seed"]) for r in records] == [
        (1, "Rel2Ch0", 0), (2, "Rel2Ch0", 0)]
    assert all("BrokenProcessPool" in r["error"] for r in records)
    assert summarise(records, ["Rel2Ch0"])["errors"] == 2
