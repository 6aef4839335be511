"""``softplc st check`` on any file: the shipped library's own sources, a user block named
like a library block (an error naming both places), errors at the offending token's line
and column, pragmas noted and never quoted."""

from __future__ import annotations

import pytest

from function_blocks.st import STError, compile_files, compile_source, library_files
from plc_runtime.apps.cli import main


@pytest.mark.parametrize("path", library_files(), ids=lambda p: p.name)
def test_st_check_accepts_every_library_source(path, capsys):
    assert main(["st", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{path}: ok (") and "no POUs" not in out  # its own POUs listed


def test_a_user_block_named_like_a_library_block_names_both_places(tmp_path, capsys):
    mine = tmp_path / "mine.st"
    mine.write_text("FUNCTION_BLOCK Relay\nVAR_OUTPUT u : LREAL; END_VAR\nu := 1.0;\n"
                    "END_FUNCTION_BLOCK\n")
    assert main(["st", "check", str(mine)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"softplc st: error: {mine}:1:1:")
    assert "shipped library's FUNCTION_BLOCK Relay (relay.st:" in err
    assert "library: false" in err
    # the explicit way: without the library the own block compiles
    assert main(["st", "check", "--no-library", str(mine)]) == 0
    assert compile_files([mine])["Relay"]().execute(0.1) is None


def test_a_name_declared_twice_in_user_code_names_the_first_place():
    src = "FUNCTION F1 : INT\nF1 := 1;\nEND_FUNCTION\nFUNCTION F1 : INT\nF1 := 2;\nEND_FUNCTION\n"
    with pytest.raises(STError, match=r"d.st:4:1: declaration: F1 is declared twice "
                                      r"\(first at d.st:1:1\)"):
        compile_source(src, "d.st")


@pytest.mark.parametrize("body,where", [
    ("x := y;", (4, 6)),                          # unknown name: at y
    ("x := 1.5;", (4, 6)),                        # LREAL to INT: at the value
    ("x := BYTE#300;", (4, 6)),                   # literal out of range
    ("IF x THEN x := 1; END_IF", (4, 4)),         # condition not BOOL
    ("x := x + ;", (4, 10)),                      # syntax error: at the ';'
])
def test_errors_name_the_offending_tokens_line_and_column(body, where):
    src = f"FUNCTION_BLOCK F\nVAR x : INT; END_VAR\n\n{body}\nEND_FUNCTION_BLOCK\n"
    with pytest.raises(STError) as exc:
        compile_source(src, "e.st")
    assert (exc.value.line, exc.value.column) == where, str(exc.value)
    assert str(exc.value).startswith(f"e.st:{where[0]}:{where[1]}: ")


def test_pragmas_are_a_note_on_stderr_not_an_error(tmp_path, capsys):
    f = tmp_path / "p.st"
    f.write_text("{attribute 'qualified_only'}\nFUNCTION_BLOCK P\nVAR\n"
                 "  {attribute 'hide' := 'a very long pragma text that must not be quoted'}\n"
                 "  x : INT;\nEND_VAR\nx := 1;\nEND_FUNCTION_BLOCK\n")
    assert main(["st", "check", "--no-library", str(f)]) == 0
    err = capsys.readouterr().err
    assert f"{f}:1:1: note: pragma {{attribute ...}} ignored" in err
    assert f"{f}:4:3: note:" in err
    assert "very long pragma" not in err and "qualified_only" not in err


def test_a_binary_file_is_one_error_line(tmp_path, capsys):
    f = tmp_path / "bin.st"
    f.write_bytes(b"\xff\xfe\x00garbage")
    assert main(["st", "check", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not UTF-8" in err


def test_the_same_text_at_another_path_names_that_path(tmp_path, capsys, monkeypatch):
    """The generated code holds the file's path (errors, ST_FILE): a copy of a file is
    compiled for its own path, not served from the other one's cache."""
    src = "FUNCTION_BLOCK Same\nVAR_OUTPUT y : INT; END_VAR\ny := 1;\nEND_FUNCTION_BLOCK\n"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for d in ("a", "b"):
        (tmp_path / d / "same.st").write_text(src)
    monkeypatch.chdir(tmp_path)
    for path in ("a/same.st", "b/same.st", str(tmp_path / "a" / "same.st")):
        assert main(["st", "check", "--no-library", path]) == 0
        assert capsys.readouterr().out.startswith(f"{path}: ok (FUNCTION_BLOCK Same)")
        assert compile_files([path])["Same"].ST_FILE == path
