"""The readers of a worker's result parse it once: the typed accessors they read, and the
same report from the mapping and from its parse."""

from __future__ import annotations

import copy
import json

import pytest

from identification.cli import format_table, refused_flags, summary_row
from identification.models import KINDS
from identification.report import annotate, flag_lines, json_safe, model_table, quality_flags
from identification.result import IdentifyResult, as_result
from identification.synthetic import relay_experiment
from identification.worker import run_job
from plc_runtime.programs.session_report import model_curves, summary_text

TRUE = ([1.0], [10.0, 7.0, 1.0], 1.0)


@pytest.fixture(scope="module")
def result():
    exp = relay_experiment(*TRUE, h=0.1, design="Rel2Ch2", noise_sigma=0.01, seed=1)
    answer = run_job({"experiment": exp, "models": list(KINDS), "true_model": list(TRUE)})
    return json_safe(annotate(answer, units={"y": "m", "u": "V"})), exp


def test_the_accessors_read_what_the_worker_wrote(result):
    d, _ = result
    answer = IdentifyResult.from_dict(d)
    for kind, m in answer.models.items():
        raw = d["models"][kind]
        assert m.vinnicombe == raw["vinnicombe"] and m.offset == raw["offset"]
        assert m.parameters == raw["parameters"]
        assert (m.reduction is not None) == ("reduction" in raw)
        rules = [n for n, t in raw["tunings"].items() if t is None or "K" in t]
        assert list(m.rules) == rules and "fotd_equivalent" not in m.rules
        assert all((m.rules[n] is None) == (raw["tunings"][n] is None) for n in rules)
    assert answer.units == d["units"]
    assert [(f.code, f.message) for f in answer.flags] == [
        (f["code"], f["message"]) for f in d["flags"]]
    assert answer.offset_fixed is bool(d["nuisance"]["offset_fixed"])
    rec = answer.record
    assert (rec.samples, rec.h, rec.duration) == (
        d["experiment"]["samples"], d["experiment"]["h"], d["experiment"]["duration"])
    assert answer.certainty is not None and answer.certainty.has_verdict
    assert as_result(answer) is answer


def test_a_tuning_with_null_gains_parses_as_not_finite_and_round_trips(result):
    d = copy.deepcopy(result[0])
    d["tuning"]["pi"]["K"] = None
    answer = IdentifyResult.from_dict(d)
    assert answer.tuning is not None and answer.tuning.pi is not None
    assert not answer.tuning.pi.finite
    assert answer.to_dict() == d
    codes = [f["code"] for f in quality_flags(d)]
    assert "pi_not_finite" in codes


def test_each_report_is_the_same_from_the_mapping_and_from_its_parse(result):
    d, exp = result
    answer = IdentifyResult.from_dict(d)
    assert format_table(d) == format_table(answer)
    assert model_table(d) == model_table(answer)
    assert flag_lines(d) == flag_lines(answer)
    assert quality_flags(d) == quality_flags(answer)
    assert refused_flags(d, frozenset()) == refused_flags(answer, frozenset())
    reply = {"ok": True, "result": d}
    assert summary_row("a.csv", "a", reply, False) == summary_row(
        "a.csv", "a", {"ok": True, "result": answer}, False)
    curves = model_curves(exp, d["models"])
    typed = model_curves(exp, answer.models)
    assert set(curves) == set(typed) and curves
    assert all(curves[k]["label"] == typed[k]["label"] for k in curves)
    assert "best model: " + str(d["best"]) in summary_text(d)


def test_annotate_writes_parameters_and_flags_from_the_typed_models(result):
    d = json.loads(json.dumps(result[0]))
    for m in d["models"].values():
        del m["parameters"]
    del d["flags"]
    annotate(d)
    assert all(m["parameters"] == result[0]["models"][k]["parameters"]
               for k, m in d["models"].items())
    assert d["flags"] == result[0]["flags"]


def test_a_flagged_result_is_refused_by_its_codes(result):
    d = copy.deepcopy(result[0])
    d["flags"] = [{"code": "poor_fit", "message": "fits only 30 %"},
                  {"code": "record_incomplete", "message": "cut short"}]
    assert [f["code"] for f in refused_flags(d, frozenset({"record_incomplete"}))] == [
        "poor_fit"]
    assert refused_flags(d, frozenset({"*"})) == []
    row = summary_row("a.csv", "a", {"ok": True, "result": d}, frozenset())
    assert row["status"] == "refused" and row["flags"] == ["fits only 30 %", "cut short"]
