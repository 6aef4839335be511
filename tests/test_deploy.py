"""Deployment: package data, ``softplc init`` / ``softplc check``, a bus that is loud when
it is missing (warning at once, summary at the end, exit 4)."""

import logging
from pathlib import Path

import pytest
import yaml

from identification.can_protocol import data_dir, default_dbc
from plc_runtime.apps.cli import EXIT_NO_IO, main
from plc_runtime.apps.deploy import shipped_files

ROOT = Path(__file__).resolve().parents[1]


def test_package_data_is_the_configs_folder_found_by_importlib_resources():
    assert default_dbc().is_file()
    names = {p.name for p in shipped_files()}
    shipped = {p.name for p in (ROOT / "configs").iterdir()
               if p.suffix in (".yaml", ".dbc", ".eds", ".st")}
    assert names == shipped and "double_tank.yaml" in names and "softplc.dbc" in names
    assert data_dir().resolve() == (ROOT / "configs").resolve()   # an editable install


def test_the_runtime_and_the_worker_share_one_crc_and_one_dbc():
    from identification.readers import can_log
    from plc_runtime.io.can import codec

    assert codec.crc8_j1850 is __import__("identification.can_protocol",
                                           fromlist=["x"]).crc8_j1850
    assert codec.DEFAULT_DBC == default_dbc()
    assert not hasattr(can_log, "DEFAULT_DBC")      # no second copy of the path


def test_init_writes_the_configurations_and_keeps_existing_files(tmp_path, capsys):
    assert main(["init", str(tmp_path)]) == 0
    written = {p.name for p in (tmp_path / "configs").iterdir()}
    assert {p.name for p in shipped_files()} == written
    (tmp_path / "configs" / "double_tank.yaml").write_text("mine\n")
    assert main(["init", str(tmp_path)]) == 0
    assert (tmp_path / "configs" / "double_tank.yaml").read_text() == "mine\n"
    assert "kept existing" in capsys.readouterr().out
    assert main(["init", str(tmp_path), "--force"]) == 0
    assert "runtime:" in (tmp_path / "configs" / "double_tank.yaml").read_text()


def test_init_into_an_unwritable_place_is_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["init", str(blocker)]) == 2
    assert "cannot write" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "configs").glob("*.yaml")
                                        if not p.name.startswith("io_node")))
def test_every_shipped_runtime_configuration_checks_valid(name, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(["check", f"configs/{name}"]) == 0, capsys.readouterr().err
    assert f"configs/{name}: valid" in capsys.readouterr().out


def test_check_names_the_key_and_exits_2(tmp_path, capsys):
    cfg = yaml.safe_load((ROOT / "configs" / "deploy_socketcan_dbc.yaml").read_text())
    cfg["io"][0]["inputs"][0]["timeout"] = "0.3"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "io[0].inputs[0].timeout: must be a number" in err


def test_a_missing_bus_is_loud_and_the_run_exits_4(tmp_path, capsys, caplog):
    """socketcan can0 does not exist here: the deployment configuration's run warns at once,
    prints a summary at the end and exits 4 (EXIT_NO_IO, documented in the README)."""
    cfg = yaml.safe_load((ROOT / "configs" / "deploy_socketcan_dbc.yaml").read_text())
    cfg["io"][0]["bus"] = {"interface": "socketcan", "channel": "softplc_no_such_can9"}
    cfg["runtime"].update({"duration": 0.5, "out": str(tmp_path / "out")})
    path = tmp_path / "nocan.yaml"
    path.write_text(yaml.safe_dump(cfg))
    with caplog.at_level(logging.WARNING):
        code = main(["run", str(path)])
    assert code == EXIT_NO_IO == 4
    assert any("cannot open bus" in r.getMessage() for r in caplog.records)
    err = capsys.readouterr().err
    assert "I/O never came up: driver can_io: bus socketcan:softplc_no_such_can9 never opened" \
        in err


@pytest.mark.parametrize("name", ["io_node_double_tank.yaml", "io_node_double_tank_canopen.yaml"])
def test_io_node_configurations_check_valid(name, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(["check", f"configs/{name}"]) == 0, capsys.readouterr().err
    assert "valid (I/O node:" in capsys.readouterr().out


def test_a_bad_canopen_io_node_key_is_exit_2(tmp_path, capsys):
    cfg = yaml.safe_load((ROOT / "configs" / "io_node_double_tank_canopen.yaml").read_text())
    cfg["inputs"][0]["chanel"] = 3
    path = tmp_path / "node.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert main(["check", str(path)]) == 2
    assert "inputs[0].chanel: unknown key" in capsys.readouterr().err
