"""RETAIN: atomic stores, warm and cold restarts, damaged stores, SIGKILL, the demo."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from function_blocks.pid import PID
from function_blocks.standard import CTU
from plc_runtime.apps.cli import main as softplc
from plc_runtime.core.retain import (
    Retainer,
    RetainError,
    format_store,
    read_store,
    write_store,
)

ROOT = Path(__file__).resolve().parents[1]


class Loop:
    name = "loop"

    def __init__(self, K: float = 1.0, Ti: float = 10.0) -> None:
        self.pid = PID(K=K, Ti=Ti)
        self.count = CTU(PV=5)
        self._hidden = PID()        # private attributes are not retained


def retainer(path, *programs, interval=0.0, clock=None):
    task = SimpleNamespace(name="control", programs=list(programs))
    kw = {"clock": clock} if clock is not None else {}
    return Retainer(path, [task], interval=interval, **kw)


# --- the file -------------------------------------------------------------------------------
def test_a_store_round_trips_and_is_checked(tmp_path):
    path = tmp_path / "retain.json"
    write_store(path, {"control/loop": {"pid": {"K": 2.5, "Ti": float("inf")}}}, 7)
    data = read_store(path)
    assert data["sequence"] == 7
    assert data["programs"]["control/loop"]["pid"] == {"K": 2.5, "Ti": float("inf")}
    assert "K = 2.5" in format_store(data) and "Ti = inf" in format_store(data)
    assert [p.name for p in tmp_path.iterdir()] == ["retain.json"]   # no temp file left


@pytest.mark.parametrize(("damage", "reason"), [
    (lambda t: t.replace('"K": 2.5', '"K": 3.5'), "checksum mismatch"),
    (lambda t: t[: len(t) // 2], "not JSON"),
    (lambda t: "", "not JSON"),
    (lambda t: json.dumps({"a": 1}), "not a retain store"),
    (lambda t: t.replace('"version": 1', '"version": 9'), "version 9"),
])
def test_a_damaged_store_is_refused_with_the_reason(tmp_path, damage, reason):
    path = tmp_path / "retain.json"
    write_store(path, {"control/loop": {"pid": {"K": 2.5}}}, 1)
    path.write_text(damage(path.read_text()))
    with pytest.raises(RetainError, match=reason):
        read_store(path)


# --- stores: on change, rate-limited, at stop -------------------------------------------------
def test_stores_follow_changes_within_the_rate_limit_and_at_stop(tmp_path):
    now = [0.0]
    loop = Loop()
    r = retainer(tmp_path / "retain.json", loop, interval=1.0, clock=lambda: now[0])
    r.after_scan()                                    # first snapshot: stored
    r.close()
    assert read_store(tmp_path / "retain.json")["sequence"] == 1
    r = retainer(tmp_path / "retain.json", loop, interval=1.0, clock=lambda: now[0])
    r.load()
    r.apply()
    r.start()
    now[0] = 0.5
    r.after_scan()                                    # as restored: unchanged, not stored
    loop.pid.K = 4.0
    now[0] = 1.0
    r.after_scan()                                    # inside the interval: not looked at
    assert r.stats == {**r.stats, "snapshots": 1, "unchanged": 1}
    now[0] = 1.5
    r.after_scan()                                    # changed: stored
    loop.pid.Ti = 7.0
    r.close()                                         # the final store
    data = read_store(tmp_path / "retain.json")
    assert data["programs"]["control/loop"]["pid"]["K"] == 4.0
    assert data["programs"]["control/loop"]["pid"]["Ti"] == 7.0
    assert r.stats["snapshots"] == 3 and r.stats["stores"] + r.stats["superseded"] == 2
    assert data["sequence"] == 3
    assert set(data["programs"]["control/loop"]) == {"pid", "count"}


def test_a_warm_restart_restores_every_retained_value_over_the_initial_ones(tmp_path):
    path = tmp_path / "retain.json"
    first = Loop()
    first.pid.K, first.pid.Ti, first.pid.xi = 3.0, 12.0, 0.75
    first.count.CV = 4
    r = retainer(path, first)
    r.close()
    second = Loop(K=1.0, Ti=99.0)                     # the configuration's initial values
    r2 = retainer(path, second)
    r2.load()
    line = r2.apply()
    assert line.startswith(f"warm restart from {path}")
    assert (second.pid.K, second.pid.Ti, second.pid.xi, second.count.CV) == (3.0, 12.0,
                                                                             0.75, 4)
    assert second.pid.u_max == PID().u_max            # not RETAIN: from the configuration


def test_cold_ignores_the_store(tmp_path):
    path = tmp_path / "retain.json"
    first = Loop(K=3.0)
    retainer(path, first).close()
    second = Loop(K=1.0)
    r = retainer(path, second)
    r.load(cold=True)
    assert r.apply().startswith("cold start") and second.pid.K == 1.0


def test_a_store_that_does_not_match_is_never_half_applied(tmp_path):
    path = tmp_path / "retain.json"
    write_store(path, {"control/loop": {"pid": {"K": 5.0, "Ti": 50.0},
                                        "count": {"CV": "four"}}}, 3)
    loop = Loop(K=1.0, Ti=10.0)
    r = retainer(path, loop)
    with pytest.raises(RetainError, match=r"count\.CV: stored str 'four', declared int"):
        r.load()
    assert (loop.pid.K, loop.pid.Ti) == (1.0, 10.0)   # the good record was not applied either
    write_store(path, {"control/loop": {"pid": {"y_prev": 5.0}}}, 3)
    with pytest.raises(RetainError, match="not declared RETAIN"):
        retainer(path, loop).load()
    write_store(path, {"control/other": {"pid": {"K": 5.0}}}, 3)
    with pytest.raises(RetainError, match="not in this configuration.*--cold"):
        retainer(path, loop).load()


def test_a_block_not_offered_keeps_its_last_record(tmp_path):
    class Session(Loop):
        trial = False

        def retained_blocks(self):
            return {} if self.trial else {"pid": self.pid}

    s = Session(K=2.0)
    r = retainer(tmp_path / "retain.json", s)
    r.after_scan()
    s.trial, s.pid.K = True, 9.0                      # parameters on trial: withheld
    r.close()
    assert read_store(tmp_path / "retain.json")["programs"]["control/loop"]["pid"]["K"] == 2.0


def test_sigkill_at_random_moments_never_leaves_an_unreadable_store(tmp_path):
    """100 writers killed with SIGKILL at random moments, on one store: each store reads
    back, is one tuning, is not older than the last the writer confirmed, and the next
    start resumes from it (the 100-kill figure: benchmarks/retain_kill.py)."""
    spec = importlib.util.spec_from_file_location("retain_kill",
                                                  ROOT / "benchmarks" / "retain_kill.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    counts = bench.kill_campaign(100, tmp_path, seed=7, max_s=0.05)
    assert counts["kills"] == 100
    assert counts["unreadable"] == 0, counts["errors"]
    assert counts["mixed"] == counts["older_than_confirmed"] == 0
    assert counts["newer_than_applied"] == 0 and counts["restart_not_from_store"] == 0
    assert counts["no_store_yet"] < 30 and counts["last_K"] > 0


# --- the command line -----------------------------------------------------------------------
LOOP_CONFIG = {
    "runtime": {"clock": "sim", "duration": 5.0, "retain": "state/retain.json",
                "retain_interval": 0.05},
    "image": [{"name": "y", "type": "REAL", "direction": "input"},
              {"name": "u", "type": "REAL", "direction": "output", "safe": 0.0}],
    "io": [{"type": "sim_plant", "inputs": {"y": "y"}, "outputs": {"u": "u"},
            "plant": {"type": "tf", "num": [1.0], "den": [2.0, 1.0]}}],
    "tasks": [{"name": "control", "interval": 0.1, "programs": [
        {"type": "pid_loop", "pv": "y", "out": "u", "sp": 1.0, "kp": 0.5, "ti": 4.0}]}],
}


def _config(tmp_path, kp=0.5):
    cfg = json.loads(json.dumps(LOOP_CONFIG))
    cfg["tasks"][0]["programs"][0]["kp"] = kp
    (tmp_path / "state").mkdir(exist_ok=True)
    path = tmp_path / "loop.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_run_stores_then_warm_restarts_and_cold_ignores(tmp_path, capsys):
    cfg = _config(tmp_path)
    assert softplc(["run", str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "softplc: cold start: retain store" in err and "not found" in err
    store = tmp_path / "state" / "retain.json"
    assert read_store(store)["programs"]["control/pid_loop"]["pid"]["K"] == 0.5
    cfg = _config(tmp_path, kp=2.0)                   # the configuration changes K...
    assert softplc(["run", str(cfg)]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "restart" in ln]
    assert len(lines) == 1 and lines[0].startswith("softplc: warm restart from ")
    assert read_store(store)["programs"]["control/pid_loop"]["pid"]["K"] == 0.5   # ...kept
    assert softplc(["run", str(cfg), "--cold"]) == 0
    assert "ignored (--cold)" in capsys.readouterr().err
    assert read_store(store)["programs"]["control/pid_loop"]["pid"]["K"] == 2.0


def test_retain_show_prints_the_store_and_refuses_a_damaged_one(tmp_path, capsys):
    path = tmp_path / "retain.json"
    write_store(path, {"control/pid_loop": {"pid": {"K": 0.5, "mode_req": "AUTO"}}}, 2)
    assert softplc(["retain", "show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "checksum ok" in out and "control/pid_loop.pid" in out and "K = 0.5" in out
    assert softplc(["retain", "show", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sequence"] == 2
    path.write_text(path.read_text().replace("0.5", "0.6"))
    assert softplc(["retain", "show", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("softplc retain: error: ")
    assert "checksum mismatch" in err[0]
    assert softplc(["retain", "show", str(tmp_path / "nope.json")]) == 2


def test_run_with_a_damaged_store_is_exit_2_and_starts_nothing(tmp_path, capsys):
    cfg = _config(tmp_path)
    store = tmp_path / "state" / "retain.json"
    store.write_text('{"format": "softplc-retain", "version": 1, "programs": {}, '
                     '"sha256": "00"}')
    assert softplc(["run", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "runtime.retain" in err and "checksum mismatch" in err
    assert store.read_text().endswith('"00"}')        # left as it was


# --- the target: the demo's second run starts from the first run's applied tuning ------------
@pytest.mark.skipif(sys.platform != "linux", reason="the demo's worker pool: forkserver")
def test_the_demo_warm_restarts_from_the_applied_tuning(tmp_path, capsys):
    shutil.copy(ROOT / "configs" / "double_tank.yaml", tmp_path / "demo.yaml")
    cfg = yaml.safe_load((tmp_path / "demo.yaml").read_text())
    cfg["runtime"]["retain"] = "retain.json"
    (tmp_path / "demo.yaml").write_text(yaml.safe_dump(cfg))
    assert softplc(["run", str(tmp_path / "demo.yaml"), "--out", str(tmp_path / "one")]) == 0
    applied = json.loads((tmp_path / "one" / "result.json").read_text())["applied"]
    capsys.readouterr()
    assert softplc(["run", str(tmp_path / "demo.yaml"), "--out", str(tmp_path / "two"),
                    "--duration", "1"]) == 0
    captured = capsys.readouterr()
    assert "softplc: warm restart from" in captured.err
    m = re.search(r"settle initial \(PI K=([0-9.e+-]+), Ti=([0-9.e+-]+)\)", captured.out)
    assert m, captured.out[:500]
    assert float(m.group(1)) == pytest.approx(applied["K"], rel=1e-5)
    assert float(m.group(2)) == pytest.approx(applied["Ti"], rel=1e-5)
    assert applied["K"] != cfg["tasks"][0]["programs"][0]["pid"]["K"]
