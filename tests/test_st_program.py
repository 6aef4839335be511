"""The `st` program type, `softplc st check`, and the ST compiler's errors and semantics."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from function_blocks.st import STError, STRuntimeError, compile_source
from plc_runtime.apps.cli import main
from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]


def test_runtime_demo_in_st_equals_the_python_demo():
    """configs/runtime_demo_st.yaml (PiLoop in ST, with the library PID) drives the same
    plant to the same values as the Python pid_loop of configs/runtime_demo.yaml."""
    py = build_executor(load_config(ROOT / "configs/runtime_demo.yaml"))
    st = build_executor(load_config(ROOT / "configs/runtime_demo_st.yaml"))
    py.run()
    st.run()
    assert st.image["u"] == py.image["u"] and st.image["y"] == py.image["y"]
    assert abs(st.image["y"] - 0.5) < 0.1  # it did control (setpoint 0.5 at the end)
    assert st.image["blinks"] >= 10  # TON/CTU ran: 60 s of 1 s on / 1 s off


BLOCK = """
FUNCTION_BLOCK Scale
VAR_INPUT  x : LREAL; k : LREAL := 2.0; dt : LREAL; END_VAR
VAR_OUTPUT y : LREAL; n : DINT; END_VAR
y := k * x;
n := n + 1;
END_FUNCTION_BLOCK
"""


def config(tmp_path, program: str, st_text: str = BLOCK) -> Path:
    (tmp_path / "b.st").write_text(st_text)
    p = tmp_path / "c.yaml"
    p.write_text(textwrap.dedent(f"""
        runtime: {{clock: sim, duration: 1.0, seed: 1, handoff: none}}
        image:
          - {{name: a, type: REAL, direction: memory, initial: 1.5}}
          - {{name: b, type: REAL, direction: memory, initial: 0.0}}
          - {{name: c, type: INT, direction: memory, initial: 0}}
          - {{name: f, type: BOOL, direction: memory, initial: false}}
        tasks:
          - name: main
            interval: 0.1
            programs:
              - {program}
        """))
    return p


def test_st_program_maps_inputs_outputs_and_settings(tmp_path):
    p = config(tmp_path, "{type: st, source: b.st, block: Scale, inputs: {x: a}, "
                         "outputs: {y: b, n: c}, set: {k: 3}}")
    ex = build_executor(load_config(p))
    ex.run()
    assert ex.image["b"] == 4.5 and ex.image["c"] == 10


@pytest.mark.parametrize("program,where,reason", [
    ("{type: st, source: b.st, block: Nope}", "programs[0].block", "not declared"),
    ("{type: st, source: x.st, block: Scale}", "programs[0].source", "no such file"),
    ("{type: st, source: b.st, block: Scale, inputs: {q: a}}", "inputs.q", "no VAR_INPUT"),
    ("{type: st, source: b.st, block: Scale, inputs: {x: zz}}", "inputs.x", "not a declared"),
    ("{type: st, source: b.st, block: Scale, outputs: {y: f}}", "outputs.y", "cannot be wired"),
    ("{type: st, source: b.st, block: Scale, set: {k: yes}}", "set.k", "must be float"),
    ("{type: st, source: b.st, block: Scale, inputs: {dt: a}}", "inputs.dt", "cycle time"),
])
def test_st_program_config_errors_name_the_key(tmp_path, program, where, reason):
    with pytest.raises(ConfigError) as exc:
        build_executor(load_config(config(tmp_path, program)))
    assert where in str(exc.value) and reason in str(exc.value)


def test_st_syntax_error_is_a_config_error_with_file_and_line(tmp_path):
    bad = BLOCK.replace("y := k * x;", "y := k * ;")
    with pytest.raises(ConfigError) as exc:
        build_executor(load_config(config(tmp_path, "{type: st, source: b.st, block: Scale}",
                                          bad)))
    assert "b.st:5" in str(exc.value) and "syntax" in str(exc.value)


@pytest.mark.parametrize("body,construct", [
    ("p : POINTER TO LREAL;", "POINTER"),
    ("r : REFERENCE TO INT;", "REFERENCE"),
    ("x AT %IX0.0 : BOOL;", "AT located variable"),
])
def test_unsupported_declarations_name_the_construct(body, construct):
    src = f"FUNCTION_BLOCK F\nVAR\n{body}\nEND_VAR\nEND_FUNCTION_BLOCK\n"
    with pytest.raises(STError) as exc:
        compile_source(src, "u.st")
    assert exc.value.file == "u.st" and exc.value.line and construct in str(exc.value)


def test_unsupported_statement_names_file_line_construct():
    src = "FUNCTION_BLOCK F\nVAR x : INT; END_VAR\nx := 1;\nlbl: x := 2;\nJMP lbl;\n" \
          "END_FUNCTION_BLOCK\n"
    with pytest.raises(STError) as exc:
        compile_source(src, "j.st")
    assert str(exc.value).startswith("j.st:4:1: JMP/label")


def test_type_errors_are_reported():
    src = "FUNCTION_BLOCK F\nVAR i : INT; r : LREAL; END_VAR\ni := r;\nEND_FUNCTION_BLOCK\n"
    with pytest.raises(STError, match=r"t.st:3:6: assignment: LREAL to INT needs a conversion"):
        compile_source(src, "t.st")


SEMANTICS = """
TYPE Pair : STRUCT a : LREAL; b : DINT; END_STRUCT END_TYPE
FUNCTION Twice : LREAL
VAR_INPUT v : LREAL; END_VAR
Twice := 2.0 * v;
END_FUNCTION
FUNCTION_BLOCK S
VAR_INPUT k : DINT; x : LREAL; END_VAR
VAR_OUTPUT
    q : DINT; m : DINT; z : LREAL; lim : LREAL; sel_out : LREAL; mx : LREAL; conv : INT;
    s : STRING; loops : DINT; rep : DINT; sq : LREAL; w : INT; p2 : Pair; c : DINT;
END_VAR
VAR arr : ARRAY[-2..2] OF LREAL := [1.0, 2.0, 3.0]; p1 : Pair; i : DINT; edge : R_TRIG;
    cnt : CTU; END_VAR
q := -7 / 2;                 (* truncation towards zero: -3 *)
m := -7 MOD 2;               (* sign of the dividend: -1 *)
z := x / 0.0;                (* IEEE: inf *)
lim := LIMIT(MN := 0.0, IN := x, MX := 1.0);
sel_out := SEL(x > 0.0, 10.0, 20.0);
mx := MAX(1.0, x, 3.0) + MUX(1, 5.0, 6.0, 7.0);
conv := LREAL_TO_INT(2.5) + REAL_TO_INT(-2.5);   (* 3 + -3 *)
s := CONCAT('k=', DINT_TO_STRING(k), ' ', BOOL_TO_STRING(x > 0.0));
FOR i := 2 TO -2 BY -1 DO
    loops := loops + 1;
    IF i = -1 THEN EXIT; END_IF;
END_FOR;
REPEAT rep := rep + 1; UNTIL rep >= 3 END_REPEAT;
WHILE FALSE DO rep := 100; END_WHILE;
sq := SQRT(-1.0) + Twice(arr[k - 2]);
CASE k OF
    0: w := 10;
    1, 2: w := 20;
    3..5: w := 30;
ELSE
    w := 40;
END_CASE;
p1.a := x; p1.b := k;
p2 := p1;                    (* structures are values: a copy *)
p1.a := 99.0;
edge(CLK := x > 0.0);
cnt(CU := edge.Q, R := FALSE, PV := 5, CV => c);
END_FUNCTION_BLOCK
"""


def test_semantics_of_the_compiled_code():
    fb = compile_source(SEMANTICS, "sem.st")["S"]()
    fb(0.1, k=1, x=2.0)
    # SEL(TRUE, IN0, IN1) = IN1
    assert (fb.q, fb.m, fb.z, fb.lim, fb.sel_out) == (-3, -1, math.inf, 1.0, 20.0)
    assert fb.mx == 3.0 + 6.0 and fb.conv == 0
    assert fb.s == "k=1 TRUE" and fb.loops == 4 and fb.rep == 3
    assert math.isnan(fb.sq) and fb.w == 20
    assert fb.p2.a == 2.0 and fb.p2.b == 1 and fb.c == 1
    fb(0.1, k=4, x=-1.0)
    assert fb.w == 30 and fb.c == 1 and fb.sel_out == 10.0
    fb(0.1, k=2, x=1.0)
    assert fb.c == 2 and fb.sq != fb.sq  # SQRT(-1) is NaN whatever arr[2] is


def test_array_index_out_of_bounds_is_a_runtime_error_not_a_wrap():
    src = ("FUNCTION_BLOCK A\nVAR_INPUT k : DINT; END_VAR\nVAR_OUTPUT v : LREAL; END_VAR\n"
           "VAR arr : ARRAY[1..3] OF LREAL; END_VAR\nv := arr[k];\nEND_FUNCTION_BLOCK\n")
    fb = compile_source(src, "a.st")["A"]()
    fb(0.1, k=3)
    with pytest.raises(STRuntimeError, match=r"a.st:5: index 0 of arr outside its bounds"):
        fb(0.1, k=0)


def test_softplc_st_check(tmp_path, capsys):
    good = tmp_path / "good.st"
    good.write_text(BLOCK)
    bad = tmp_path / "bad.st"
    bad.write_text(BLOCK.replace("n := n + 1;", "n := n + 1.5;"))
    assert main(["st", "check", str(good)]) == 0
    assert "FUNCTION_BLOCK Scale" in capsys.readouterr().out
    assert main(["st", "check", str(good), str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:6:6: assignment: LREAL to DINT needs a conversion" in err


def test_double_tank_st_is_the_demo_with_st_blocks():
    """configs/double_tank_st.yaml is configs/double_tank.yaml plus `blocks: st` (nothing
    else may drift); benchmarks/st_equivalence.py --demo shows they give the same tuning."""
    import yaml

    py = yaml.safe_load((ROOT / "configs/double_tank.yaml").read_text())
    st = yaml.safe_load((ROOT / "configs/double_tank_st.yaml").read_text())
    session = st["tasks"][0]["programs"][0]
    assert session.pop("blocks") == "st"
    assert st == py
    build_executor(load_config(ROOT / "configs/double_tank_st.yaml"))  # it builds
