"""``softplc check`` finds what ``softplc run`` would: every referenced file, every input.

Each broken file is one case: ``check`` exits 2 with one line ``softplc check: error:
FILE:key.path: reason`` and no traceback; ``run`` refuses the same file with exit 2
before anything starts.  Paths are relative to the file that names them.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from plc_runtime.apps.cli import main

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture
def site(tmp_path: Path) -> Path:
    """A copy of the shipped configurations, DBC and EDS (as ``softplc init`` writes)."""
    d = tmp_path / "configs"
    d.mkdir()
    for f in CONFIGS.iterdir():
        if f.suffix in (".yaml", ".dbc", ".eds", ".st"):
            shutil.copyfile(f, d / f.name)
    return d


def edit(path: Path, old: str, new: str) -> Path:
    text = path.read_text(encoding="utf-8")
    assert old in text, f"{old!r} not in {path.name}"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def name_eds(site: Path, eds: str) -> Path:
    """double_tank_canopen.yaml with its node naming ``eds``."""
    return edit(site / "double_tank_canopen.yaml", "      - node_id: 5\n",
                f"      - node_id: 5\n        eds: {eds}\n")


def refused(capsys, command: str, path: Path, *extra: str) -> str:
    """Run ``softplc COMMAND PATH``: exit 2 and one error line; returns the line."""
    code = main([command, str(path), *extra])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"softplc {command}: error: "), err
    assert "Traceback" not in err
    return lines[0]


def without_section(eds_text: str, index: str) -> str:
    """The EDS text without object ``index`` (its section and its sub-index sections)."""
    return re.sub(rf"\[{index}(sub[0-9A-Fa-f]+)?\][^\[]*", "", eds_text)


# --- EDS ---------------------------------------------------------------------------------
def test_a_binary_eds_is_refused(site, capsys):
    (site / "my.eds").write_bytes(bytes(range(256)) * 4)
    cfg = name_eds(site, "my.eds")
    line = refused(capsys, "check", cfg)
    assert "io[0].nodes[0].eds: my.eds: not a readable EDS" in line


def test_a_text_that_is_no_eds_is_refused(site, capsys):
    (site / "my.eds").write_text("hello world\n")
    line = refused(capsys, "check", name_eds(site, "my.eds"))
    assert "my.eds: not a readable EDS" in line


def test_an_eds_without_0x6401_is_refused_by_check_and_run(site, capsys):
    text = (site / "cia401_io.eds").read_text()
    (site / "my.eds").write_text(without_section(text, "6401"))
    cfg = name_eds(site, "my.eds")
    for command in ("check", "run"):
        line = refused(capsys, command, cfg)
        assert "my.eds lacks 0x6401 (read analogue input 16-bit)" in line


def test_an_eds_without_the_mapped_channel_is_refused(site, capsys):
    cfg = name_eds(site, "cia401_io.eds")
    edit(cfg, "channel: 2,", "channel: 4,")
    text = without_section((site / "cia401_io.eds").read_text(), "6401sub4")
    text = text.replace("ParameterName=Number of analogue input 16-bit\nObjectType=0x7\n"
                        "DataType=0x0005\nAccessType=ro\nDefaultValue=4",
                        "ParameterName=Number of analogue input 16-bit\nObjectType=0x7\n"
                        "DataType=0x0005\nAccessType=ro\nDefaultValue=3")
    (site / "cia401_io.eds").write_text(text)
    assert "object 0x6401 (analog inputs) has no sub-index 4" in refused(capsys, "check", cfg)


def test_an_eds_without_pdo_mapping_objects_is_refused(site, capsys):
    text = (site / "cia401_io.eds").read_text()
    (site / "my.eds").write_text(without_section(text, "1A00"))
    assert "lacks 0x1A00 (TPDO1 mapping)" in refused(capsys, "check",
                                                            name_eds(site, "my.eds"))


def test_a_missing_eds_is_an_error_not_the_shipped_one(site, capsys):
    """``eds: sub/cia401_io.eds`` that does not exist used to fall back, by file name, to
    the shipped EDS: now check and run refuse it, naming the path looked for."""
    cfg = name_eds(site, "sub/cia401_io.eds")
    for command in ("check", "run"):
        line = refused(capsys, command, cfg)
        assert "io[0].nodes[0].eds: EDS file 'sub/cia401_io.eds' not found" in line
        assert str(site / "sub" / "cia401_io.eds") in line


def test_an_eds_is_relative_to_the_configuration_not_the_working_directory(
        site, capsys, monkeypatch, tmp_path):
    (site / "mine").mkdir()
    shutil.copyfile(site / "cia401_io.eds", site / "mine" / "module.eds")
    cfg = name_eds(site, "mine/module.eds")
    monkeypatch.chdir(tmp_path)           # not the configuration's directory
    assert main(["check", str(cfg)]) == 0, capsys.readouterr().err


# --- io-node configurations --------------------------------------------------------------
@pytest.mark.parametrize("config", ["double_tank_can.yaml", "double_tank_canopen.yaml"])
def test_a_missing_io_node_file_is_refused(site, capsys, config):
    cfg = site / config
    edit(cfg, "io_node: io_node_double_tank", "io_node: nosuch_io_node_double_tank")
    for command in ("check", "run"):
        line = refused(capsys, command, cfg)
        assert "io[0].system.io_node:" in line and "file not found" in line


def test_a_typo_inside_the_io_node_file_is_refused(site, capsys):
    edit(site / "io_node_double_tank.yaml", "command_timeout:", "comand_timeout:")
    for command in ("check", "run"):
        line = refused(capsys, command, site / "double_tank_can.yaml")
        assert "io[0].system.io_node:" in line
        assert "io_node_double_tank.yaml:comand_timeout: unknown key" in line


def test_a_typo_inside_the_canopen_io_node_file_is_refused(site, capsys):
    edit(site / "io_node_double_tank_canopen.yaml", "speedup:", "speedop:")
    for command in ("check", "run"):
        line = refused(capsys, command, site / "double_tank_canopen.yaml")
        assert "io_node_double_tank_canopen.yaml:speedop: unknown key" in line


def test_the_io_node_eds_is_checked_too(site, capsys):
    node = edit(site / "io_node_double_tank_canopen.yaml", "node_id: 5\n",
                "node_id: 5\neds: nosuch.eds\n")
    line = refused(capsys, "check", site / "double_tank_canopen.yaml")
    assert "io_node_double_tank_canopen.yaml:eds: EDS file 'nosuch.eds' not found" in line
    assert "nosuch.eds' not found" in refused(capsys, "check", node)
    assert "nosuch.eds' not found" in refused(capsys, "io-node", node, "--duration", "0.1")


def test_the_io_node_must_serve_the_node_the_driver_expects(site, capsys):
    edit(site / "io_node_double_tank_canopen.yaml", "node_id: 5\n", "node_id: 6\n")
    line = refused(capsys, "check", site / "double_tank_canopen.yaml")
    assert "io[0].nodes: the io-node the system starts is node 6" in line


def test_an_io_node_of_the_other_protocol_is_refused(site, capsys):
    edit(site / "double_tank_can.yaml", "io_node: io_node_double_tank.yaml",
         "io_node: io_node_double_tank_canopen.yaml")
    assert "is a canopen io-node; this driver speaks dbc" in refused(
        capsys, "check", site / "double_tank_can.yaml")


@pytest.mark.parametrize("bus, key", [
    ("interface: yes", "bus.interface"),
    ("interface: null", "bus.interface"),
    ("interface: " + "x" * 1_000_000, "bus.interface"),
])
def test_the_io_node_bus_is_typed(site, capsys, bus, key):
    node = edit(site / "io_node_double_tank.yaml", "interface: remote", bus)
    for command, extra in (("check", ()), ("io-node", ("--duration", "0.1"))):
        line = refused(capsys, command, node, *extra)
        assert f"io_node_double_tank.yaml:{key}:" in line
        assert len(line) < 500


def test_a_remote_bus_needs_a_url_channel(site, capsys):
    node = edit(site / "io_node_double_tank.yaml", 'channel: "ws://127.0.0.1:54701/"',
                "channel: 1")
    line = refused(capsys, "check", node)
    assert "bus.channel: interface remote needs the server's URL" in line


def test_the_runtime_bus_is_typed_the_same(site, capsys):
    cfg = edit(site / "can_io.yaml", "interface: socketcan", "interface: null")
    assert "io[0].bus.interface: must name a python-can interface" in refused(
        capsys, "check", cfg)


# --- DBC ---------------------------------------------------------------------------------
def test_the_dbc_is_relative_to_the_configuration(site, capsys, monkeypatch, tmp_path):
    cfg = site / "can_io.yaml"
    assert "dbc: softplc.dbc" in cfg.read_text()
    monkeypatch.chdir(tmp_path)
    assert main(["check", str(cfg)]) == 0, capsys.readouterr().err
    assert f"DBC {site / 'softplc.dbc'}" in capsys.readouterr().out
    (site / "softplc.dbc").unlink()
    assert "io[0].dbc:" in refused(capsys, "check", cfg)


def test_the_io_node_dbc_is_relative_to_its_file(site, capsys, tmp_path, monkeypatch):
    (site / "proto").mkdir()
    shutil.copyfile(site / "softplc.dbc", site / "proto" / "node.dbc")
    node = edit(site / "io_node_double_tank.yaml", "node_id: 1", "dbc: proto/node.dbc\nnode_id: 1")
    monkeypatch.chdir(tmp_path)
    assert main(["check", str(node)]) == 0, capsys.readouterr().err
    edit(node, "dbc: proto/node.dbc", "dbc: proto/gone.dbc")
    assert "io_node_double_tank.yaml:dbc:" in refused(capsys, "check", node)


# --- plants ------------------------------------------------------------------------------
@pytest.mark.parametrize("den", ["[10, -1.0e+308]", "[1.0e-300, 1]"])
def test_a_plant_that_cannot_be_simulated_is_refused_at_load(site, capsys, den):
    cfg = edit(site / "runtime_demo.yaml", "den: [10.0, 1.0]", f"den: {den}")
    for command in ("check", "run"):
        line = refused(capsys, command, cfg)
        assert "io[0].plant: cannot be simulated with h = 0.1 s" in line


def test_the_lti_process_refuses_a_non_finite_discretisation():
    from plant_sim.lti import LTIProcess

    with pytest.raises(ValueError, match="cannot be simulated"):
        LTIProcess([1.0], [10.0, -1e308], 0.0, 0.1)
    assert LTIProcess([1.0], [10.0, 1.0], 0.5, 0.1).step(1.0) >= 0.0


# --- any input ---------------------------------------------------------------------------
def test_a_binary_file_is_one_line(tmp_path, capsys):
    path = tmp_path / "bin.yaml"
    path.write_bytes(bytes(range(256)))
    assert "not UTF-8 text" in refused(capsys, "check", path)


@pytest.mark.parametrize("text", ["[1, 2", "- a\n- b\n", "tasks: 3\n", "plant: 3\n", ""])
def test_other_broken_files_are_one_line(tmp_path, capsys, text):
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    assert str(path) in refused(capsys, "check", path)


def test_a_directory_and_a_missing_file_are_one_line(tmp_path, capsys):
    assert "is a directory" in refused(capsys, "check", tmp_path)
    assert "file not found" in refused(capsys, "check", tmp_path / "none.yaml")


def test_a_closed_stdout_is_not_a_traceback():
    """``softplc check FILE | head -0``: the reader goes away before the report."""
    cmd = (f"{sys.executable} -m plc_runtime check configs/double_tank_can.yaml | head -c 0; "
           f"exit ${{PIPESTATUS[0]}}")
    proc = subprocess.run(["bash", "-c", cmd], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 0


def test_every_shipped_configuration_still_checks_valid(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    for path in sorted(CONFIGS.glob("*.yaml")):
        assert main(["check", str(path.relative_to(ROOT))]) == 0, capsys.readouterr().err
        out = capsys.readouterr().out
        assert "valid" in out
        if "system:" in yaml.safe_dump(yaml.safe_load(path.read_text())):
            assert "starts:" in out          # the io-node it starts was checked too

