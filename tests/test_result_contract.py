"""The typed hand-off: IdentifyJob and IdentifyResult, their JSON round trip against
result.schema.json, and the parse errors a malformed answer gets."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import jsonschema
import pytest

from identification.errors import JobError
from identification.models import KINDS
from identification.report import annotate, json_safe
from identification.result import (
    KNOWN_KINDS,
    IdentifyJob,
    IdentifyResult,
    ResultError,
    result_schema,
)
from identification.synthetic import relay_experiment
from identification.worker import run_job

TRUE = ([1.0], [10.0, 7.0, 1.0], 1.0)


@pytest.fixture(scope="module")
def worker_result():
    exp = relay_experiment(*TRUE, h=0.1, design="Rel2Ch2", noise_sigma=0.01, seed=1)
    return json_safe(run_job({"experiment": exp, "models": list(KINDS),
                              "true_model": list(TRUE)}))


def test_known_kinds_are_the_models_kinds():
    assert KNOWN_KINDS == KINDS


def test_a_worker_result_round_trips_exactly_and_follows_the_schema(worker_result):
    typed = IdentifyResult.from_dict(worker_result)
    back = typed.to_dict()
    assert back == worker_result
    assert json.dumps(back) == json.dumps(worker_result)  # the key order too
    assert IdentifyResult.from_dict(json.loads(typed.to_json())).to_dict() == worker_result
    annotated = annotate(json.loads(json.dumps(back)))
    jsonschema.Draft202012Validator(result_schema()).validate(annotated)


def test_typed_fields_read_what_the_worker_wrote(worker_result):
    typed = IdentifyResult.from_dict(worker_result)
    assert typed.best == worker_result["best"]
    assert set(typed.models) == set(KINDS)
    best = typed.best_model
    assert best is not None and best.den == tuple(worker_result["models"][typed.best]["den"])
    assert best.nugap_bound == worker_result["models"][typed.best]["uncertainty"]["nugap_bound"]
    assert typed.certain is worker_result["certainty"]["certain"]
    assert typed.tuning is not None and typed.tuning.pi is not None
    assert typed.tuning.pi.K == worker_result["tuning"]["pi"]["K"]
    assert typed.tuning.pi.method == worker_result["tuning"]["pi_method"]
    assert best.gain == pytest.approx(1.0, rel=0.1)


def test_a_replaced_field_is_written_back_and_the_rest_kept(worker_result):
    typed = IdentifyResult.from_dict(worker_result)
    assert typed.tuning is not None and typed.tuning.pi is not None
    pi = dataclasses.replace(typed.tuning.pi, K=0.123)
    changed = dataclasses.replace(typed, tuning=dataclasses.replace(typed.tuning, pi=pi))
    out = changed.to_dict()
    assert out["tuning"]["pi"]["K"] == 0.123
    assert out["tuning"]["pi"]["Ti"] == worker_result["tuning"]["pi"]["Ti"]
    assert out["tuning"]["pid"] == worker_result["tuning"]["pid"]
    assert out["models"] == worker_result["models"]


def test_a_minimal_answer_parses_and_round_trips():
    d = {"best": "fotd", "tuning": {"pi": {"K": 0.8, "Ti": 6.0}}}
    typed = IdentifyResult.from_dict(d)
    assert typed.models == {} and typed.certainty is None and not typed.certain
    assert typed.tuning is not None and typed.tuning.pi is not None
    assert (typed.tuning.pi.K, typed.tuning.pi.Td, typed.tuning.pi.b) == (0.8, 0.0, 1.0)
    assert typed.tuning.pid is None
    assert typed.to_dict() == d


@pytest.mark.parametrize("bad, key", [
    (["not", "a", "mapping"], "not a mapping"),
    (None, "NoneType"),
    ({"best": "fotd", "tuning": ["pi"]}, "'tuning' is a list"),
    ({"best": 3}, "'best' is a int"),
    ({"models": {"fotd": {"num": "x", "den": [1.0, 1.0], "delay": 0.0}}}, "model 'fotd'"),
    ({"tuning": {"pi": {"K": "fast", "Ti": 1.0}}}, "K and Ti"),
])
def test_a_malformed_answer_is_a_result_error_naming_the_problem(bad, key):
    with pytest.raises(ResultError, match=key):
        IdentifyResult.from_dict(bad)


def test_a_job_round_trips_and_rejects_what_the_worker_cannot_do():
    exp = {"t": [0.0, 1.0], "u": [0.0, 1.0], "y": [0.0, 0.5]}
    job = IdentifyJob.from_payload({"experiment": exp, "models": "fotd, sotd",
                                    "true_model": {"num": [1], "den": [1, 1]}})
    assert job.models == ("fotd", "sotd")
    assert job.true_model == ((1.0,), (1.0, 1.0), 0.0)
    assert IdentifyJob.from_payload(job.to_payload()) == job
    assert job.options() == {"models": ("fotd", "sotd"), "true_model": ([1.0], [1.0, 1.0], 0.0)}
    assert IdentifyJob.from_payload("run.blf").log == "run.blf"
    assert IdentifyJob.from_payload(exp).experiment is exp  # a bare experiment dict
    with pytest.raises(JobError, match="unknown models"):
        IdentifyJob.from_payload({"experiment": exp, "models": ["fotd", "pade"]})
    with pytest.raises(JobError, match="true_model must be"):
        IdentifyJob.from_payload({"experiment": exp, "true_model": [1, 2]})
    with pytest.raises(JobError, match="payload must be"):
        IdentifyJob.from_payload(42)


def test_the_contract_module_imports_no_numpy():
    code = ("import sys, identification.result; "
            "print('numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
