"""The schema's pair and dict kinds, and the canopen_io / hmi / log declarations built on them."""

from __future__ import annotations

import pytest

from plc_runtime.config.schema import ConfigError, Key, Section

PAIRS = Section("t", (Key("r", "pair", None, "a range"),))
TABLE = Section("t", (Key("users", "dict", {}, "users", section=Section("u", (
    Key("role", "string", "viewer", "role", choices=("viewer", "operator")),))),
    Key("units", "dict", {}, "units", item="string")))


def test_a_pair_is_two_finite_numbers_as_floats():
    assert PAIRS.check({"r": [0, 2.5]}, "f:")["r"] == (0.0, 2.5)
    assert PAIRS.check({}, "f:")["r"] is None
    for bad in ([1], [1, 2, 3], [True, 1], [0, float("inf")], [0, 10**400], "0..1", [0, "1"]):
        with pytest.raises(ConfigError, match=r"^f:r: must be \[low, high\] \(two finite "):
            PAIRS.check({"r": bad}, "f:")


def test_a_dict_checks_each_value_under_its_name():
    out = TABLE.check({"users": {"ann": {}}, "units": {"level": "m"}}, "f:x")
    assert out == {"users": {"ann": {"role": "viewer"}}, "units": {"level": "m"}}
    with pytest.raises(ConfigError, match=r"^f:x.users.ann.rol: unknown key \(allowed: role\)"):
        TABLE.check({"users": {"ann": {"rol": "x"}}}, "f:x")
    with pytest.raises(ConfigError, match=r"^f:x.units.level: must be a string, got int 3"):
        TABLE.check({"units": {"level": 3}}, "f:x")
    with pytest.raises(ConfigError, match=r"^f:x.units: must be a mapping, got list"):
        TABLE.check({"units": ["m"]}, "f:x")


def test_the_log_option_is_checked_against_its_declaration():
    from plc_runtime.io.can.recorder import parse_log_option

    assert parse_log_option("a.blf", "p.log") == ("a.blf", False)
    assert parse_log_option({"bus": True}, "p.log") == ("experiment.blf", True)
    with pytest.raises(ConfigError, match=r"^p.log.fiel: unknown key \(allowed: bus, file\)"):
        parse_log_option({"fiel": "x.blf"}, "p.log")
    with pytest.raises(ConfigError, match=r"^p.log.file: bus publishing needs the file"):
        parse_log_option({"file": None, "bus": True}, "p.log")


def test_canopen_channel_ranges_and_scales_keep_their_relations(tmp_path):
    from plc_runtime.io.canopen.settings import parse_canopen_io

    def node(**channel):
        return {"nodes": [{"node_id": 5, "inputs": [{"var": "y", "channel": 1, **channel}]}]}

    spec = parse_canopen_io(node(range=[0, 1], scale={"eng": [0, 5]}), "t", tmp_path)
    ch = spec.nodes[0].inputs[0]
    assert ch.plausible == (0.0, 1.0) and ch.scale.eng == (0.0, 5.0)
    assert ch.scale.raw == (-32767.0, 32767.0) and ch.timeout == 0.5
    assert spec.consumer_ms == 350 and spec.master_ms == 100 and spec.heartbeat_timeout == 0.35
    for change, match in (
            ({"range": [1, 0]}, r"inputs\[0\].range: low must be <= high, got \[1, 0\]"),
            ({"range": [0, float("nan")]}, r"inputs\[0\].range: must be \[low, high\]"),
            ({"scale": {"eng": [1, 1]}}, r"inputs\[0\].scale: raw and eng must each span"),
            ({"scale": {"offset": 1}}, r"inputs\[0\].scale.offset: unknown key"),
            ({"timeout": 0}, r"inputs\[0\].timeout: must be > 0")):
        with pytest.raises(ConfigError, match=r"^t.nodes\[0\]." + match):
            parse_canopen_io(node(**change), "t", tmp_path)
    with pytest.raises(ConfigError, match=r"^t.nodes: at least one node is needed"):
        parse_canopen_io({"nodes": []}, "t", tmp_path)
    with pytest.raises(ConfigError, match=r"^t.nodes: missing required key"):
        parse_canopen_io({}, "t", tmp_path)


def test_the_simulated_canopen_module_checks_its_declared_keys():
    from plc_runtime.io.canopen.slave import CanopenSlave

    tank = {"type": "double_tank", "operating_level": 0.15}
    slave = CanopenSlave({"node_id": 5, "plant": tank}, "m")
    assert [(c, n) for c, n, _ in slave.inputs] == [(1, "level_lower"), (2, "level_upper")]
    assert [c for c, _ in slave.outputs] == [1]
    for cfg, match in (
            ({"node_id": 5, "protocol": "dbc"}, r"^m.protocol: must be one of canopen"),
            ({"node_id": 5, "outputs": []}, r"^m.outputs: exactly one output"),
            ({"node_id": 5, "inputs": [{"channel": 1}]}, r"^m.inputs\[0\].output: missing"),
            ({"node_id": 5, "hh": 1}, r"^m.hh: unknown key"),
            ({"node_id": 5, "outputs": [{"channel": 1, "scale": {"raw": [0, 40000]}}]},
             r"^m.outputs\[0\].scale.raw: must lie in the INTEGER16 range")):
        with pytest.raises(ConfigError, match=match):
            CanopenSlave({"plant": tank, **cfg}, "m")
    with pytest.raises(ConfigError, match=r"^m.plant.type: must be one of tf, batch"):
        CanopenSlave({"node_id": 5}, "m")


def test_the_driver_and_the_simulated_module_refuse_an_eds_with_the_same_message(tmp_path):
    import re

    from identification.can_protocol import data_file
    from plc_runtime.io.canopen.settings import parse_canopen_io
    from plc_runtime.io.canopen.slave import CanopenSlave

    text = re.sub(r"\[6444(sub[0-9A-Fa-f]+)?\][^\[]*", "", data_file("cia401_io.eds").read_text())
    (tmp_path / "my.eds").write_text(text)
    lacks = "my.eds lacks 0x6444 (analogue output error value)"
    with pytest.raises(ConfigError) as driver:
        parse_canopen_io({"nodes": [{"node_id": 5, "eds": "my.eds",
                                     "outputs": [{"var": "u", "channel": 1}]}]}, "t", tmp_path)
    with pytest.raises(ConfigError) as module:
        CanopenSlave({"node_id": 5, "eds": "my.eds", "plant": {"type": "tf", "num": [1],
                                                                "den": [1, 1]}}, "m",
                     base=tmp_path)
    assert str(driver.value) == f"t.nodes[0].eds: {lacks}"
    assert str(module.value) == f"m.eds: {lacks}"
