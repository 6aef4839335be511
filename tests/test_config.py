"""Configuration validation: every error names the file, the key path and the reason."""

import textwrap

import pytest

from plc_runtime.config.registry import BuildContext, build_executor, register_program
from plc_runtime.config.schema import (
    ConfigError,
    check_keys,
    get_float,
    get_int,
    get_str,
    load_config,
    parse_config,
)

GOOD = """
runtime: {clock: sim, duration: 1.0, seed: 3, handoff: none}
image:
  - {name: x, type: INT, direction: memory, initial: 0}
  - {name: u, type: REAL, direction: output, initial: 0.0, safe: 0.5}
tasks:
  - name: main
    interval: 0.01
    watchdog: {max_exec_s: 0.005, max_consecutive_overruns: 3}
    programs:
      - {type: increment, var: x}
"""


def write(tmp_path, text: str):
    p = tmp_path / "c.yaml"
    p.write_text(textwrap.dedent(text))
    return p


def error_of(tmp_path, text: str) -> str:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        build_executor(load_config(p))
    return str(exc.value)


def test_good_config_parses_into_typed_objects(tmp_path):
    cfg = load_config(write(tmp_path, GOOD))
    assert cfg.runtime.clock == "sim" and cfg.runtime.duration == 1.0 and cfg.runtime.seed == 3
    assert [v.name for v in cfg.image] == ["x", "u"] and cfg.image[1].safe == 0.5
    t = cfg.tasks[0]
    assert t.interval == 0.01 and t.overrun == "skip" and t.priority == 0
    assert t.watchdog.max_exec_s == 0.005 and t.watchdog.max_consecutive_overruns == 3
    assert t.programs[0].type == "increment" and t.programs[0].params == {"var": "x"}
    ex = build_executor(cfg)
    ex.run()
    assert ex.image["x"] == 100


@pytest.mark.parametrize("old,new,where,reason", [
    ("seed: 3", "seed: 3, colour: red", "runtime.colour", "unknown key"),
    ("interval: 0.01", "interval: fast", "tasks[0].interval", "must be a number"),
    ("interval: 0.01", "interval: -1", "tasks[0].interval", "must be > 0"),
    ("max_exec_s: 0.005", "max_exec_s: 0.005, max_exec: 1", "tasks[0].watchdog.max_exec",
     "unknown key"),
    ("max_consecutive_overruns: 3", "max_consecutive_overruns: 2.5",
     "tasks[0].watchdog.max_consecutive_overruns", "must be an integer"),
    ("clock: sim", "clock: wall", "runtime.clock", "must be one of sim, realtime"),
    ("initial: 0}", "initial: 0.5}", "image[0].initial", "must be a INT value"),
    ("type: INT", "type: WORD", "image[0].type", "must be one of"),
    ("safe: 0.5", "safe: hot", "image[1].safe", "must be a REAL value"),
    ("var: x", "var: nope", "tasks[0].programs[0].var", "no image variable 'nope'"),
    ("var: x", "var: x, step: 2", "tasks[0].programs[0].step", "unknown key"),
    ("type: increment", "type: incremnt", "tasks[0].programs[0].type",
     "unknown program type 'incremnt' (known: "),
    ("duration: 1.0", "duration: .inf", "runtime.duration", "must be finite"),
    ("interval: 0.01", "interval: 1.0e-12", "tasks[0].interval", "must be at least 1 ns"),
    ("interval: 0.01", "interval: 1e-3", "tasks[0].interval", "write 1.0e-3"),
    ("handoff: none", "handoff: spool, spool: /proc/no/such/spool", "runtime.spool",
     "cannot create the spool directory"),
])
def test_errors_name_file_key_and_reason(tmp_path, old, new, where, reason):
    assert old in GOOD
    msg = error_of(tmp_path, GOOD.replace(old, new))
    assert msg.startswith(f"{tmp_path / 'c.yaml'}:{where}: "), msg
    assert reason in msg
    assert "\n" not in msg


def test_unknown_program_type_lists_known_names(tmp_path):
    msg = error_of(tmp_path, GOOD.replace("type: increment", "type: nope"))
    assert "increment" in msg and "pid_loop" in msg


def test_structure_errors(tmp_path):
    assert "missing required key" in error_of(tmp_path, "runtime: {clock: sim}\n")
    assert "tasks: at least one task" in error_of(tmp_path, "tasks: []\n")
    assert "the file is empty" in error_of(tmp_path, "")
    msg = error_of(tmp_path, GOOD + "io:\n  - {type: sim_plant, task: other}\n")
    assert ":io[0].task: no task 'other'" in msg
    msg = error_of(tmp_path, GOOD.replace("name: main", "name: main\n    name2: x"))
    assert "tasks[0].name2: unknown key" in msg


def test_yaml_boolean_key_gets_a_hint(tmp_path):
    msg = error_of(tmp_path, GOOD.replace("var: x", "var: x, on: 1"))
    assert "tasks[0].programs[0]" in msg and "quote it" in msg


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_config(tmp_path / "none.yaml")
    p = write(tmp_path, "tasks: [\n  {name: a\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: invalid YAML at line"):
        load_config(p)


def test_factory_errors_carry_the_path(tmp_path):
    def make_picky(params, where, build: BuildContext):
        check_keys(params, {"gain"}, where, required={"gain"})
        get_float(params, "gain", where, min=0.0)
        raise AssertionError("not reached")

    register_program("picky_test", make_picky, replace=True)
    text = GOOD.replace("{type: increment, var: x}", "{type: picky_test, gain: -2}")
    msg = error_of(tmp_path, text)
    assert msg.endswith("tasks[0].programs[0].gain: must be >= 0.0, got -2")

    def make_sloppy(params, where):  # 2-argument factory; raises a bare ValueError
        raise ValueError("gain is weird")

    register_program("sloppy_test", make_sloppy, replace=True)
    msg = error_of(tmp_path, GOOD.replace("{type: increment, var: x}", "{type: sloppy_test}"))
    assert "tasks[0].programs[0]: ValueError: gain is weird" in msg


def test_helpers():
    d = {"a": 1, "b": True, "c": "x", "n": None}
    assert get_float(d, "a", "f:s") == 1.0
    with pytest.raises(ConfigError, match=r"^f:s\.b: must be a number, got bool True$"):
        get_float(d, "b", "f:s")
    assert get_float(d, "missing", "f:s", 2.5) == 2.5
    assert get_float(d, "n", "f:s", allow_none=True) is None
    with pytest.raises(ConfigError, match=r"f:s\.a: must be <= 0"):
        get_int(d, "a", "f:s", max=0)
    with pytest.raises(ConfigError, match=r"f:s\.c: must be one of y, z"):
        get_str(d, "c", "f:s", choices=("y", "z"))
    with pytest.raises(ConfigError, match=r"f:s\.zz: missing required key"):
        get_str(d, "zz", "f:s")
    with pytest.raises(ConfigError, match=r"f:s: must be a mapping"):
        check_keys([1], {"a"}, "f:s")


def test_parse_config_without_a_file():
    cfg = parse_config({"tasks": [{"name": "t", "interval": 1}]}, "inline")
    assert cfg.tasks[0].interval == 1.0 and cfg.runtime.clock == "sim"
    with pytest.raises(ConfigError, match=r"^inline:tasks\[0\]\.interval: missing"):
        parse_config({"tasks": [{"name": "t"}]}, "inline")
