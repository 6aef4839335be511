"""Logs never lie: an aborted, cut or frozen record is refused by replay, with the reason and
the position; live records (noisy, quantised) are not."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from identification.cli import add_replay_arguments, replay_main
from identification.experiment import Experiment
from identification.readers import read_log
from identification.readers.csv_log import write_csv
from identification.readers.record import (
    HELD_CODE,
    FlaggedRecord,
    check_record,
    held_threshold,
    longest_run,
)
from identification.synthetic import relay_experiment
from plc_runtime.io.can.recorder import ExperimentRecorder, ExperimentTap

SIGMA = 0.01
FROZEN = 65


@pytest.fixture(scope="module")
def live() -> Experiment:
    d = relay_experiment([1.0], [10.0, 1.0], 2.0, h=0.1, design="Rel2Ch2", noise_sigma=SIGMA,
                         seed=4)
    e = Experiment.from_dict(d)
    return Experiment(e.t, e.u, e.y)


def frozen_tail(e: Experiment, n: int = FROZEN) -> Experiment:
    """The module died: the last ``n`` samples hold the value before (u goes on)."""
    y = e.y.copy()
    y[-n:] = y[-n - 1]
    return Experiment(e.t, e.u, y)


def quantised(e: Experiment, q: float) -> Experiment:
    return Experiment(e.t, e.u, np.round(e.y / q) * q)


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_replay_arguments(p)
    return p.parse_args(argv)


def replay(tmp_path, log, *extra: str) -> tuple[int, dict | None]:
    out = tmp_path / "r.json"
    out.unlink(missing_ok=True)
    rc = replay_main(_parse([str(log), "--models", "fotd,sotd", "--no-bode", "--json",
                             str(out), *extra]))
    return rc, json.loads(out.read_text()) if out.exists() else None


def csv_log(tmp_path, e: Experiment, meta: dict | None = None, name: str = "experiment"):
    path = tmp_path / f"{name}.csv"
    write_csv(str(path), e)
    if meta is not None:
        (tmp_path / f"{name}.meta.json").write_text(json.dumps(meta))
    return path


# --- held samples ---------------------------------------------------------------------------
def test_a_frozen_tail_is_refused_with_its_time_and_sample_index(tmp_path, live, capsys):
    rec = frozen_tail(live)
    rc, res = replay(tmp_path, csv_log(tmp_path, rec))
    err = capsys.readouterr().err
    first = live.samples - FROZEN - 1                  # the last live sample starts the run
    assert rc == 2 and res is None
    assert "record refused" in err and "frozen tail" in err
    assert f"ends in {FROZEN + 1} identical samples" in err
    assert f"(sample {first})" in err and f"t = {live.t[first]:.6g} s" in err
    assert "--accept-flagged" in err


def test_accept_flagged_identifies_a_frozen_record_and_keeps_the_flag(tmp_path, live):
    rc, res = replay(tmp_path, csv_log(tmp_path, frozen_tail(live)), "--accept-flagged")
    assert rc == 0
    assert HELD_CODE in {f["code"] for f in res["flags"]}
    record = res["experiment"]["record"]
    assert record["status"] == "held" and record["held_run"]["tail"] is True
    assert record["held_run"]["samples"] == FROZEN + 1


def test_held_samples_inside_the_record_are_refused_with_both_ends(live):
    y = live.y.copy()
    y[200:240] = y[199]
    flags = check_record(Experiment(live.t, live.u, y))
    assert [f.code for f in flags] == [HELD_CODE]
    assert "from t = 19.9 s (sample 199) to t = 23.9 s" in flags[0].message


def test_a_noisy_live_record_is_not_refused(tmp_path, live):
    assert check_record(Experiment(live.t, live.u, live.y)) == []
    rc, res = replay(tmp_path, csv_log(tmp_path, live))
    assert rc == 0 and res["experiment"]["record"]["status"] == "ok"


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0, 5.0])
def test_a_quantised_live_record_is_not_refused(live, k):
    """Quantisation to k noise sigmas makes runs of repeats; they are the record's own."""
    rec = quantised(live, k * SIGMA)
    run = longest_run(rec)
    assert run is not None and run.length >= 2       # the quantisation does repeat samples
    assert check_record(rec) == []


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0])
def test_a_frozen_tail_of_a_quantised_record_is_refused(live, k):
    flags = check_record(frozen_tail(quantised(live, k * SIGMA)))
    assert [f.code for f in flags] == [HELD_CODE]


def test_a_noise_free_record_at_rest_is_not_judged():
    """A noise-free plant is exactly constant until it responds: not a held sensor."""
    d = relay_experiment([1.0], [10.0, 1.0], 2.0, h=0.1, design="Rel2Ch0", noise_sigma=0.0)
    e = Experiment.from_dict(d)
    assert e.y[0] == e.y[10]
    assert check_record(Experiment(e.t, e.u, e.y)) == []


def test_the_threshold_follows_the_repeat_statistics():
    assert held_threshold(2000, 1 / 2001, 0.5) == 16          # float noise: no repeats
    assert held_threshold(2000, 0.3, 0.3) < held_threshold(2000, 0.3, 0.8)
    assert held_threshold(10, 1e-6, 0.5) == 5                   # the floor


# --- status: aborted, incomplete -----------------------------------------------------------
def test_an_aborted_csv_record_is_refused_with_the_reason(tmp_path, live, capsys):
    meta = {"h": 0.1, "done": False, "aborted": True,
            "abort_reason": "sensor fault for 2.0 s"}
    rc, res = replay(tmp_path, csv_log(tmp_path, live, meta))
    err = capsys.readouterr().err
    assert rc == 2 and res is None
    assert "the experiment aborted: sensor fault for 2.0 s" in err
    rc, res = replay(tmp_path, csv_log(tmp_path, live, meta), "--accept-flagged")
    assert rc == 0 and res["experiment"]["record"]["status"] == "aborted"
    assert "record_aborted" in {f["code"] for f in res["flags"]}


def test_an_unfinished_csv_record_is_incomplete(tmp_path, live, capsys):
    path = csv_log(tmp_path, live, {"h": 0.1, "done": False, "aborted": False})
    rc, _ = replay(tmp_path, path)
    assert rc == 2 and "did not finish" in capsys.readouterr().err
    rc, res = replay(tmp_path, path, "--allow-incomplete")
    assert rc == 0 and res["experiment"]["record"]["status"] == "incomplete"


def test_allow_incomplete_does_not_accept_an_aborted_record(tmp_path, live):
    path = csv_log(tmp_path, live, {"h": 0.1, "aborted": True, "abort_reason": "bounds"})
    rc, res = replay(tmp_path, path, "--allow-incomplete")
    assert rc == 2 and res is None


def _blf(path, e: Experiment, aborted: bool, end: bool = True) -> None:
    rec = ExperimentRecorder(path).start()
    tap = ExperimentTap(rec, h=0.1, design="Rel2Ch2")
    for k in range(e.samples):
        tap.update(k, "NOISE" if k < 20 else "RELAY", float(e.y[k]), float(e.u[k]))
    if end:
        tap.finish(e.samples, {"h": 0.1, "abort_reason": "sensor fault: input stale 6.5 s"},
                   aborted=aborted)
    rec.stop()


def test_an_aborted_can_log_carries_its_reason_and_is_refused(tmp_path, live, capsys):
    path = tmp_path / "experiment.blf"
    _blf(path, live, aborted=True)
    with pytest.raises(FlaggedRecord, match="aborted: sensor fault: input stale 6.5 s"):
        read_log(path)
    exp = read_log(path, accept=("record_aborted",))
    assert exp.meta["aborted"] is True
    assert exp.meta["abort_reason"] == "sensor fault: input stale 6.5 s"
    rc, res = replay(tmp_path, path)
    assert rc == 2 and res is None
    assert "experiment aborted: sensor fault" in capsys.readouterr().err


def test_a_completed_can_log_replays(tmp_path, live):
    path = tmp_path / "experiment.blf"
    _blf(path, live, aborted=False)
    rc, res = replay(tmp_path, path)
    assert rc == 0 and res["experiment"]["record"]["status"] == "ok"


def test_a_can_log_without_its_end_needs_allow_incomplete(tmp_path, live, capsys):
    path = tmp_path / "cut.blf"
    _blf(path, live, aborted=False, end=False)
    rc, _ = replay(tmp_path, path)
    assert rc == 2 and "no END event" in capsys.readouterr().err
    rc, res = replay(tmp_path, path, "--allow-incomplete")
    assert rc == 0 and res["experiment"]["record"]["status"] == "incomplete"
    assert "record_incomplete" in {f["code"] for f in res["flags"]}


def test_the_killed_module_shape_aborted_and_frozen_names_both(tmp_path, live, capsys):
    """The field failure: the module is killed, its input holds, the experiment aborts on
    the stale input; the log says aborted and ends frozen.  Both reasons are given."""
    path = tmp_path / "experiment.blf"
    _blf(path, frozen_tail(live), aborted=True)
    rc, res = replay(tmp_path, path)
    err = capsys.readouterr().err
    assert rc == 2 and res is None
    assert "experiment aborted" in err and "frozen tail" in err


def test_an_aborted_session_logs_replay_as_refused_with_the_reason(tmp_path, capsys):
    """End to end: a session whose experiment aborts in its relay phase (y above y_max)
    writes experiment.blf and experiment.csv; replay refuses both, naming the abort
    reason the sequencer gave."""
    from plc_runtime.config.registry import build_executor
    from tests.test_autotune_session import session_config

    out = tmp_path / "run"
    cfg = session_config(out, handoff="none", classic=False,
                         autotune={"design": "Rel2Ch2", "relay_amplitude": 0.5,
                                   "noise_samples": 50, "y_max": 1.2})
    executor = build_executor(cfg)
    executor.run()
    reason = executor.tasks[0].programs[0].experiments["new"]["meta"]["abort_reason"]
    assert reason
    capsys.readouterr()
    for name in ("experiment.blf", "experiment.csv"):
        rc, res = replay(tmp_path, out / name)
        err = capsys.readouterr().err
        assert rc == 2 and res is None, name
        assert f"the experiment aborted: {reason}" in err, (name, err)
