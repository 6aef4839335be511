"""The watchdog stops a runaway ST program mid-scan: the compiled code checks the task's
deadline at every loop back-edge and recursive call; the task faults, its outputs go to
their safe values, the other tasks go on, and ``softplc run`` exits 1 naming the task,
the program and "watchdog". (The wall-time figure is in benchmarks/st_watchdog.py.)"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from function_blocks.st import compile_source
from function_blocks.st.errors import STWatchdogExpired
from function_blocks.st.runtime import WATCHDOG, clock
from plc_runtime.apps.cli import main
from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import load_config

RUNAWAY = """
PROGRAM Runaway
VAR_INPUT x : LREAL; END_VAR
VAR_OUTPUT u : LREAL; n : DINT; END_VAR
u := 5.0;
n := n + 1;
IF n >= 3 THEN
    WHILE TRUE DO
        u := u + x;
    END_WHILE
END_IF
END_PROGRAM
"""

OTHER = """
PROGRAM Counter
VAR_OUTPUT k : DINT; END_VAR
k := k + 1;
END_PROGRAM
"""


def write_config(tmp_path: Path, clock_kind: str = "sim", duration: float = 2.0) -> Path:
    (tmp_path / "runaway.st").write_text(RUNAWAY)
    (tmp_path / "other.st").write_text(OTHER)
    p = tmp_path / "c.yaml"
    p.write_text(textwrap.dedent(f"""
        runtime: {{clock: {clock_kind}, duration: {duration}, seed: 1, handoff: none}}
        image:
          - {{name: u, type: REAL, direction: output, initial: 0.0, safe: -1.0}}
          - {{name: k, type: DINT, direction: memory, initial: 0}}
        tasks:
          - name: fast
            interval: 0.1
            watchdog: {{max_exec_s: 0.05}}
            outputs: [u]
            programs:
              - {{type: st, source: runaway.st, block: Runaway, outputs: {{u: u}},
                  library: false}}
          - name: slow
            interval: 0.2
            outputs: []
            programs:
              - {{type: st, source: other.st, block: Counter, outputs: {{k: k}},
                  library: false}}
        """))
    return p


def test_while_true_trips_the_watchdog_task_faults_outputs_safe_others_go_on(tmp_path):
    ex = build_executor(load_config(write_config(tmp_path)))
    report = ex.run()
    fast, slow = report.tasks
    assert report.faulted
    assert fast["state"] == "FAULT" and fast["watchdog_trips"] == 1
    reason = fast["fault_reason"]
    assert "watchdog" in reason and "st:Runaway" in reason and "WHILE loop" in reason
    assert "runaway.st:8" in reason  # the loop's line
    assert ex.image["u"] == -1.0  # the safe value, not the runaway's 5.0 + ...
    assert slow["state"] == "RUN" and ex.image["k"] == 10  # 2 s of 0.2 s scans, unaffected
    assert WATCHDOG.deadline == math.inf  # not left armed after the stop


def test_softplc_run_exits_1_naming_task_program_and_watchdog(tmp_path, capsys):
    assert main(["run", str(write_config(tmp_path))]) == 1
    err = capsys.readouterr().err
    line = next(ln for ln in err.splitlines() if ln.startswith("softplc run: task fast"))
    assert "watchdog" in line and "st:Runaway" in line


def test_real_time_runaway_is_stopped(tmp_path):
    """Real time: the scan that runs away is cut at the deadline (the run then ends on
    its duration, the task faulted)."""
    ex = build_executor(load_config(write_config(tmp_path, "realtime", 0.6)))
    report = ex.run()
    assert report.tasks[0]["state"] == "FAULT" and ex.image["u"] == -1.0
    assert report.tasks[0]["watchdog_trips"] == 1


@pytest.mark.parametrize("loop", [
    "WHILE TRUE DO i := i + 1; END_WHILE",
    "REPEAT i := i + 1; UNTIL FALSE END_REPEAT",
    "FOR i := 0 TO 10 DO i := 0; END_FOR",
    "WHILE TRUE DO IF i >= 0 THEN CONTINUE; END_IF END_WHILE",
])
def test_every_loop_kind_checks_the_deadline(loop):
    unit = compile_source(f"FUNCTION_BLOCK L\nVAR i : DINT; END_VAR\n{loop}\n"
                          "END_FUNCTION_BLOCK\n", "loop.st")
    fb = unit["L"]()
    WATCHDOG.deadline = clock() + 0.02
    try:
        with pytest.raises(STWatchdogExpired, match="loop.st:3"):
            fb.execute(0.1)
    finally:
        WATCHDOG.deadline = math.inf


def test_recursion_checks_the_deadline():
    unit = compile_source("FUNCTION Down : DINT\nVAR_INPUT n : DINT; END_VAR\n"
                          "Down := Down(n + 1);\nEND_FUNCTION\n"
                          "FUNCTION_BLOCK R\nVAR_OUTPUT y : DINT; END_VAR\ny := Down(0);\n"
                          "END_FUNCTION_BLOCK\n", "rec.st")
    fb = unit["R"]()
    WATCHDOG.deadline = clock() - 1.0  # already passed: the first recursive entry stops
    try:
        with pytest.raises(STWatchdogExpired, match="recursive call of Down"):
            fb.execute(0.1)
    finally:
        WATCHDOG.deadline = math.inf


def test_without_a_deadline_loops_run_to_their_end():
    unit = compile_source("FUNCTION_BLOCK L\nVAR_OUTPUT s : DINT; END_VAR\nVAR i : DINT; "
                          "END_VAR\nFOR i := 1 TO 100000 DO s := s + 1; END_FOR\n"
                          "END_FUNCTION_BLOCK\n", "ok.st")
    fb = unit["L"]()
    fb.execute(0.1)
    assert fb.s == 100000


def test_sigterm_during_the_run_is_a_clean_stop_not_before_the_run(tmp_path, monkeypatch,
                                                                   capsys, caplog):
    """SIGTERM while a scan runs (here: inside the ST program's loop) stops the run cleanly:
    exit 130, the report printed, never "interrupted before the run started"."""
    import signal

    (tmp_path / "t.st").write_text("PROGRAM Term\nVAR_OUTPUT u : LREAL; n : DINT; END_VAR\n"
                                   "u := 5.0; n := n + 1;\n"
                                   "IF n = 2 THEN WHILE TRUE DO u := u + 1.0; END_WHILE END_IF\n"
                                   "END_PROGRAM\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(textwrap.dedent("""
        runtime: {clock: sim, duration: 5.0, seed: 1, handoff: none}
        image:
          - {name: u, type: REAL, direction: output, initial: 0.0, safe: -1.0}
        tasks:
          - name: fast
            interval: 0.1
            programs:
              - {type: st, source: t.st, block: Term, outputs: {u: u}, library: false}
        """))
    import function_blocks.st.runtime as rt

    real_clock = rt.clock
    calls = {"n": 0}

    def clock_then_sigterm() -> float:  # the loop's back-edge check: SIGTERM on the 100th
        calls["n"] += 1
        if calls["n"] == 100:
            signal.raise_signal(signal.SIGTERM)
        return real_clock()

    monkeypatch.setattr(rt, "clock", clock_then_sigterm)
    import function_blocks.st.cache as cache

    monkeypatch.setattr(cache, "_MEMORY", {})
    monkeypatch.setenv("SOFTPLC_ST_CACHE", str(tmp_path / "cache"))  # compiled afresh
    assert main(["run", str(cfg)]) == 130
    out, err = capsys.readouterr()
    assert "before the run started" not in err
    assert "interrupted: shutting down cleanly" in caplog.text
    assert "run ended: interrupted" in out  # the report of the run is printed
