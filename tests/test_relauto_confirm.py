"""RelAuto stops on the first answer whose tuning is certain (certainty.tuning.certain); the
model's nu-gap certainty does not stop it.  With ``relauto.CONFIRM`` on, a certain answer
also needs the previous checkpoint's answer to agree (their chosen models within the sum of
the two bounds), the agreement being the worker's answer to a job that carried the
previous answer."""

from __future__ import annotations

from typing import Any

import pytest

from identification.certainty import checkpoint_agreement
from plc_runtime.programs.relauto import MODEL_KINDS, CheckpointWatch, checkpoint_payload


class Ticket:
    ok = True

    def __init__(self, result: dict[str, Any]) -> None:
        self._result = result

    def done(self) -> bool:
        return True

    def result(self) -> dict[str, Any]:
        return self._result


class Tuner:
    certain = False


def _answer(gain: float, bound: float, certain: bool, *,
            model_certain: bool | None = None) -> dict[str, Any]:
    """An answer whose tuning is ``certain``; its model's nu-gap certainty
    ``model_certain`` (default: the same)."""
    return {"best": "fotd",
            "models": {"fotd": {"num": [gain], "den": [1.0, 1.0], "delay": 0.5}},
            "certainty": {"model": "fotd", "nugap_bound": bound,
                          "certain": certain if model_certain is None else model_certain,
                          "threshold": 0.1,
                          "tuning": {"worst_ms": 1.5 if certain else 2.6, "certain": certain,
                                     "threshold_ms": 2.0}}}


class Recorder:
    """A tuner that has completed checkpoint ``checkpoint``."""

    certain = False
    elapsed_s = 1.0
    checkpoint = 0

    def experiment(self) -> dict[str, Any]:
        return {"t": [0.0], "u": [0.0], "y": [0.0], "meta": {}}


def _worker(answers: list[dict[str, Any]]) -> Any:
    """A worker that gives the next answer, with its agreement when the job carried the
    previous answer (as ``identification.worker.run_job``)."""
    def submit(handoff: Any, payload: dict[str, Any]) -> Ticket:
        answer = dict(answers.pop(0))
        if payload.get("previous") is not None:
            answer["agreement"] = checkpoint_agreement(payload["previous"], answer)
        return Ticket(answer)
    return submit


def _watch(*answers: dict[str, Any]) -> tuple[CheckpointWatch, Recorder]:
    """One answer per checkpoint, each submitted and polled in its own scan."""
    watch = CheckpointWatch(_worker(list(answers)))
    tuner = Recorder()
    for k in range(1, len(answers) + 1):
        tuner.checkpoint = k
        watch.submit_new(object(), tuner, float(k))
        watch.poll(tuner, float(k))
    return watch, tuner


def test_the_first_answer_whose_tuning_is_certain_stops():
    watch, tuner = _watch(_answer(1.0, 0.2, False), _answer(1.0, 0.02, True))
    assert tuner.certain is True
    assert watch.certain_entry is not None and watch.certain_entry["checkpoint"] == 2
    rows = watch.summary()
    assert [r["certain"] for r in rows] == [False, True]
    assert rows[1]["worst_ms"] == 1.5 and rows[1]["threshold_ms"] == 2.0
    assert watch.certain_answer is not None and watch.certain_answer.tuning_certain


def test_a_certain_model_with_an_uncertain_tuning_does_not_stop():
    watch, tuner = _watch(_answer(1.0, 0.01, False, model_certain=True))
    assert tuner.certain is False and watch.certain_result is None


def test_an_answer_without_the_tunings_certainty_is_not_certain():
    answer = _answer(1.0, 0.01, True)
    del answer["certainty"]["tuning"]
    watch, tuner = _watch(answer)
    assert tuner.certain is False and watch.answers[0]["certain"] is False


@pytest.fixture
def confirm(monkeypatch):
    monkeypatch.setattr("plc_runtime.programs.relauto.CONFIRM", True)


def test_with_confirm_the_first_certain_answer_waits_for_a_second_opinion(confirm):
    watch, tuner = _watch(_answer(1.0, 0.02, True))
    assert tuner.certain is False and watch.certain_result is None
    assert watch.answers[0]["certain"] is False


def test_with_confirm_a_certain_answer_that_agrees_with_the_previous_one_stops(confirm):
    watch, tuner = _watch(_answer(1.0, 0.2, False), _answer(1.02, 0.02, True))
    assert tuner.certain is True
    assert watch.certain_entry is not None and watch.certain_entry["checkpoint"] == 2


def test_with_confirm_a_certain_answer_far_from_the_previous_model_does_not_stop(confirm):
    # gain 1.0 vs 2.0: chordal distance 0.33 > 0.05 + 0.05, so one of the bounds is wrong
    watch, tuner = _watch(_answer(1.0, 0.05, True), _answer(2.0, 0.05, True))
    assert tuner.certain is False
    assert [e["certain"] for e in watch.answers] == [False, False]


def test_with_confirm_an_answer_confirms_only_against_the_answer_just_before_it(confirm):
    """Two jobs out at once: the second carried no previous answer (none had arrived), so
    it cannot be confirmed by the first, which arrived meanwhile."""
    answers = [_answer(1.0, 0.02, True), _answer(1.0, 0.02, True), _answer(1.0, 0.02, True)]
    watch = CheckpointWatch(_worker(answers))
    tuner = Recorder()
    for k in (1, 2):
        tuner.checkpoint = k
        watch.submit_new(object(), tuner, float(k))
    watch.poll(tuner, 2.0)
    assert [e["certain"] for e in watch.answers] == [False, False]
    tuner.checkpoint = 3
    watch.submit_new(object(), tuner, 3.0)  # carries the second answer
    watch.poll(tuner, 3.0)
    assert watch.answers[-1]["certain"] is True and tuner.certain is True


def test_a_malformed_answer_is_an_error_entry_and_never_certain():
    watch = CheckpointWatch(lambda handoff, payload: Ticket({"best": "fotd", "tuning": [1]}))
    tuner = Recorder()
    tuner.checkpoint = 1
    watch.submit_new(object(), tuner, 1.0)
    watch.poll(tuner, 1.0)
    assert "malformed worker result" in watch.answers[0]["error"]
    assert tuner.certain is False


def test_every_checkpoint_asks_the_worker_for_all_the_model_kinds():
    """The programs spell the kinds out (no numpy/scipy at import): the models module's."""
    from identification.models import KINDS

    class Recording:
        elapsed_s = 12.5

        def experiment(self) -> dict[str, Any]:
            return {"t": [0.0], "u": [0.0], "y": [0.0], "meta": {}}

    assert MODEL_KINDS == KINDS
    payload = checkpoint_payload(Recording(), None)
    assert payload["models"] == list(KINDS) and payload["meta"]["duration_s"] == 12.5
    assert "threshold_ms" not in payload  # the worker's default
    assert checkpoint_payload(Recording(), None, threshold_ms=1.6)["threshold_ms"] == 1.6
