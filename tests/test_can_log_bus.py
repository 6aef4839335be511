"""``log: {bus: true}`` publishes the experiment frames on the bus as well
as to the file; simulated-time logs carry simulated timestamps; replay takes u/y from named
I/O signals of any capture (``--u PLC_AO1.CV --y IO_AI1.PV``)."""

import json
from pathlib import Path

import can
import numpy as np
import pytest
import yaml

from identification.readers.can_log import read_can_log
from plc_runtime.apps.cli import main
from plc_runtime.io.can.codec import FrameCodec

ROOT = Path(__file__).resolve().parents[1]


def test_log_bus_true_publishes_the_experiment_on_the_can_bus(tmp_path):
    cfg = yaml.safe_load((ROOT / "configs" / "double_tank.yaml").read_text())
    channel = "log_bus_test"
    cfg["io"].append({"type": "can_io", "bus": {"interface": "virtual", "channel": channel},
                      "outputs": [{"var": "pump", "message": "PLC_AO1", "signal": "CV"}]})
    session = cfg["tasks"][0]["programs"][0]
    session["log"] = {"file": "experiment.blf", "bus": True}
    session["classic"] = False
    path = tmp_path / "bus.yaml"
    path.write_text(yaml.safe_dump(cfg))
    listener = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
        frames = []
        while (msg := listener.recv(0)) is not None:
            frames.append(msg)
    finally:
        listener.shutdown()
    codec = FrameCodec()
    names = [codec.decode(f).name for f in frames]
    exp = read_can_log(str(tmp_path / "out" / "experiment.blf"))
    assert names.count("EXP_Y") == len(exp.t)            # every sample also on the bus
    assert "EXP_EVENT" in names and "PLC_AO1" in names
    # simulated time: the file's timestamps span the experiment's simulated duration
    stamps = [m.timestamp for m in can.LogReader(str(tmp_path / "out" / "experiment.blf"))]
    assert max(stamps) - min(stamps) == pytest.approx(exp.t[-1], rel=0.05, abs=1.0)


def test_log_bus_true_without_a_can_driver_is_a_config_error(tmp_path, capsys):
    cfg = yaml.safe_load((ROOT / "configs" / "double_tank.yaml").read_text())
    cfg["tasks"][0]["programs"][0]["log"] = {"file": "experiment.blf", "bus": True}
    path = tmp_path / "nobus.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert main(["check", str(path)]) == 2
    assert "programs[0].log.bus: true needs a can_io driver" in capsys.readouterr().err


def _capture(path: Path, K=2.0, T=5.0, h=0.1, n=600, seed=0):
    """A capture like can_logger's on a DBC I/O run: PLC_AO1 every scan, IO_AI1 after it."""
    rng = np.random.default_rng(seed)
    codec = FrameCodec()
    a = np.exp(-h / T)
    y, t0 = 0.0, 1000.0
    with can.Logger(str(path)) as log:
        for k in range(n):
            u = 1.0 if (k // 100) % 2 else -1.0                  # square wave, 10 s halves
            t = t0 + k * h
            log.on_message_received(codec.encode("IO_AI1", {"PV": y + rng.normal(0, 1e-3),
                                                            "NodeId": 1,
                                                            "AliveCounter": k % 16}, t))
            log.on_message_received(codec.encode("PLC_AO1", {"CV": u, "NodeId": 0,
                                                             "AliveCounter": k % 16},
                                                 t + 0.001))
            y = a * y + (1 - a) * K * u


def test_replay_takes_u_and_y_from_named_io_signals(tmp_path, capsys):
    cap = tmp_path / "capture.blf"
    _capture(cap)
    exp = read_can_log(str(cap), u="PLC_AO1.CV", y="IO_AI1.PV")
    assert len(exp.t) == 600 and exp.meta["h"] == pytest.approx(0.1, abs=1e-3)
    out = tmp_path / "r.json"
    code = main(["replay", str(cap), "--u", "PLC_AO1.CV", "--y", "IO_AI1.PV",
                 "--models", "fotd", "--json", str(out)])
    assert code == 0, capsys.readouterr().err
    fotd = json.loads(out.read_text())["models"]["fotd"]
    gain = fotd["num"][-1] / fotd["den"][-1]
    assert gain == pytest.approx(2.0, rel=0.02)                  # K of the capture
    assert fotd["den"][0] / fotd["den"][-1] == pytest.approx(5.0, rel=0.05)   # T


def test_replay_with_an_unknown_signal_names_it(tmp_path, capsys):
    cap = tmp_path / "capture.blf"
    _capture(cap, n=50)
    assert main(["replay", str(cap), "--u", "PLC_AO1.XX", "--y", "IO_AI1.PV"]) == 2
    assert "--u 'PLC_AO1.XX': expected MESSAGE.SIGNAL" in capsys.readouterr().err
