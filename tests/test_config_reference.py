"""docs/CONFIGURATION.md is generated from the schema declarations and kept up to date."""

from __future__ import annotations

from pathlib import Path

from plc_runtime.config.reference import main, render
from plc_runtime.config.schema import RUNTIME, TASK

DOC = Path(__file__).resolve().parents[1] / "docs" / "CONFIGURATION.md"


def test_the_reference_is_up_to_date():
    assert DOC.read_text(encoding="utf-8") == render(), (
        "docs/CONFIGURATION.md is stale: python -m plc_runtime.config.reference "
        "--write docs/CONFIGURATION.md")


def test_every_declared_key_is_in_the_reference():
    text = render()
    for section in (RUNTIME, TASK):
        for key in section.keys:
            assert f"| `{key.name}` |" in text
    assert "## program pid_loop" in text and "`rt_priority`" in text and "`overload`" in text


def test_check_reports_a_stale_file(tmp_path, capsys):
    stale = tmp_path / "C.md"
    stale.write_text("# old\n")
    assert main(["--check", str(stale)]) == 1
    assert "out of date" in capsys.readouterr().err
    assert main(["--write", str(stale)]) == 0 and main(["--check", str(stale)]) == 0


def test_the_plant_declarations_match_the_plant_check():
    from plant_sim.factory import _COMMON, _TYPE_KEYS, COMMON_KEYS, TYPE_KEYS_DECLARED

    assert {k.name for k in COMMON_KEYS} == _COMMON
    for kind, names in _TYPE_KEYS.items():
        assert {k.name for k in TYPE_KEYS_DECLARED[kind]} == names
    assert "### plant type `double_tank`" in render()


def test_every_builtin_driver_declares_its_keys_and_every_key_has_a_meaning():
    from plc_runtime.config.reference import load_declarations
    from plc_runtime.config.registry import BUILTIN_DRIVERS

    sections = load_declarations()
    for name in BUILTIN_DRIVERS:
        assert f"driver {name}" in sections, f"driver {name} validates its keys by hand"
    for title, section in sections.items():
        for key in section.keys:
            assert key.doc.strip(), f"{title}.{key.name} has no meaning in the reference"
    text = render()
    assert "`canopen_io`: validated by" not in text and "`hmi`: validated by" not in text
    for heading in ("## driver canopen_io.heartbeat", "## driver canopen_io.nodes[].inputs[]",
                    "## driver hmi.users", "## driver hmi.web", "## io-node (protocol canopen)",
                    "## log (autotune_session, mapping form)"):
        assert heading in text
