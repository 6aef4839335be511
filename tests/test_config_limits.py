"""Bounded configuration loading: every hostile file is one
ConfigError line naming the file, never a traceback, a blow-up or a silent last-wins."""

from __future__ import annotations

import time

import pytest

from plc_runtime.config.loader import MAX_BYTES, MAX_DEPTH
from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import MAX_ERROR_CHARS, ConfigError, load_config

GOOD = """\
runtime: {clock: sim, duration: 1.0}
image:
  - {name: x, type: INT, direction: memory, initial: 0}
tasks:
  - name: t
    interval: 0.01
    programs:
      - {type: increment, var: x}
"""


def error_of(tmp_path, content: str | bytes) -> str:
    p = tmp_path / "c.yaml"
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        build_executor(load_config(p))
    msg = str(exc.value)
    assert msg.startswith(str(p) + ":"), msg
    assert "\n" not in msg and len(msg) <= MAX_ERROR_CHARS, msg
    return msg


def test_the_good_file_loads(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(GOOD)
    assert load_config(p).tasks[0].name == "t"


def test_alias_bomb_is_refused_quickly(tmp_path):
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, 10):
        prev = f"*a{i - 1}"
        lines.append(f"a{i}: &a{i} [{', '.join([prev] * 9)}]")
    t0 = time.perf_counter()
    msg = error_of(tmp_path, "\n".join(lines) + "\ntasks: [*a9]\n")
    assert time.perf_counter() - t0 < 5.0
    assert "alias" in msg


def test_a_small_anchor_still_works(tmp_path):
    text = GOOD.replace("runtime: {clock: sim, duration: 1.0}",
                        "runtime: &rt {clock: sim, duration: 1.0}")
    p = tmp_path / "c.yaml"
    p.write_text(text)
    assert load_config(p).runtime.duration == 1.0


def test_recursive_alias_is_refused(tmp_path):
    assert "recursive alias" in error_of(tmp_path, "tasks: &a [*a]\n")


def test_deep_nesting_is_refused(tmp_path):
    deep = "[" * 1000 + "]" * 1000
    assert f"deeper than {MAX_DEPTH}" in error_of(tmp_path, f"tasks: {deep}\n")
    block = "tasks:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 200)) + "  " * 200 + "1\n"
    assert "deeper than" in error_of(tmp_path, block)


def test_non_utf8_is_refused(tmp_path):
    msg = error_of(tmp_path, GOOD.encode() + b"# caf\xe9\n")
    assert "not UTF-8" in msg and "0xe9" in msg


def test_size_limit(tmp_path):
    msg = error_of(tmp_path, GOOD + "#" * (MAX_BYTES + 10) + "\n")
    assert "more than the limit" in msg


@pytest.mark.parametrize("dup", [
    "runtime: {clock: sim}\n",                         # a duplicate top-level key
])
def test_duplicate_top_level_key(tmp_path, dup):
    msg = error_of(tmp_path, GOOD + dup)
    assert "duplicate key 'runtime'" in msg and "line 9" in msg


def test_duplicate_nested_key(tmp_path):
    msg = error_of(tmp_path, GOOD.replace("interval: 0.01", "interval: 0.01\n    interval: 1"))
    assert "duplicate key 'interval'" in msg


@pytest.mark.parametrize("old, new, reason", [
    ("interval: 0.01", "interval: 1.0e+308", "must be <="),
    ("interval: 0.01", "interval: " + "9" * 400, "must be a finite number"),
    ("interval: 0.01", "interval: " + "9" * 5000, "invalid YAML"),
    ("duration: 1.0", "duration: .inf", "must be finite"),
    ("initial: 0}", "initial: " + "9" * 400 + "}", "must be <="),
    ("seed" if False else "clock: sim", "clock: sim, seed: -1", "must be >= 0"),
    ("var: x}", "var: [x]}", "must be a string"),
    ("- {type: increment, var: x}", "- [increment]", "must be a mapping"),
])
def test_huge_numbers_and_wrong_shapes(tmp_path, old, new, reason):
    assert old in GOOD
    assert reason in error_of(tmp_path, GOOD.replace(old, new))


def test_outputs_wrong_shape(tmp_path):
    text = GOOD.replace("interval: 0.01", "interval: 0.01\n    outputs: [[x]]")
    assert "outputs[0]: must be a string" in error_of(tmp_path, text)


def test_huge_value_gives_a_short_line(tmp_path):
    msg = error_of(tmp_path, GOOD.replace("clock: sim", "clock: " + "x" * 500_000))
    assert "must be one of sim, realtime" in msg


def test_task_outputs_must_be_outputs(tmp_path):
    text = GOOD.replace("interval: 0.01", "interval: 0.01\n    outputs: [x]")
    assert "must be output" in error_of(tmp_path, text)


def test_drivers_with_the_same_name_keep_their_own_diagnostics(tmp_path):
    text = """\
runtime: {clock: sim, duration: 1.0, handoff: none}
image:
  - {name: y1, type: REAL, direction: input}
  - {name: u1, type: REAL, direction: output}
  - {name: y2, type: REAL, direction: input}
  - {name: u2, type: REAL, direction: output}
io:
  - {type: sim_plant, plant: {type: tf, num: [1.0], den: [1.0, 1.0]},
     inputs: {y1: y}, outputs: {u1: u}}
  - {type: sim_plant, plant: {type: tf, num: [2.0], den: [1.0, 1.0]},
     inputs: {y2: y}, outputs: {u2: u}}
tasks:
  - {name: t, interval: 0.1}
"""
    p = tmp_path / "c.yaml"
    p.write_text(text)
    report = build_executor(load_config(p)).run()
    assert set(report.drivers) == {"sim_plant@io[0]", "sim_plant@io[1]"}
    steps = [d["steps"] for d in report.drivers.values()]
    assert steps[0] == steps[1] >= 9  # each counted its own steps (not one entry twice)
    assert report.drivers["sim_plant@io[0]"] is not report.drivers["sim_plant@io[1]"]


def test_io_node_configuration_is_loaded_bounded(tmp_path, capsys):
    import argparse

    from plc_runtime.io.can.node import add_arguments
    from plc_runtime.io.can.node import main as node_main

    p = tmp_path / "node.yaml"
    lines = ['a0: &a0 ["x","x","x","x","x","x","x","x","x","x"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 6)]
    p.write_text("\n".join(lines) + "\nplant: [*a5]\n")
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert node_main(parser.parse_args([str(p)])) == 2
    err = capsys.readouterr().err
    assert "alias" in err and len(err.strip().splitlines()) == 1
