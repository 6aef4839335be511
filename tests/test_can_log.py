"""Experiment frames -> python-can log files -> Experiment; broken logs; a killed logger."""

import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from identification.errors import LogError
from identification.readers import read_log
from identification.readers.can_log import read_can_log
from plc_runtime.io.can.recorder import ExperimentRecorder, ExperimentTap

ROOT = Path(__file__).resolve().parent.parent
META = {"h": 0.05, "y0": 0.12, "u0": 3.0, "noise_sigma": 0.01, "hysteresis": 0.02,
        "relay_high": 4.0, "relay_low": 2.0, "switch_times": [0.5, 1.25], "design": "Rel2Ch2",
        "direction": "reverse", "t_period": 1.5}


def write_experiment(path, start=65500, n=120, **kw):
    """An experiment whose scan counter wraps the 16-bit field (65500 + 120 > 65535)."""
    rec = ExperimentRecorder(path, **kw).start()
    tap = ExperimentTap(rec, h=0.05, design="Rel2Ch2")
    rows = []
    for i in range(n):
        k = start + i
        phase = "IDLE" if i < 5 else ("NOISE" if i < 25 else "RELAY")
        y, u, yf = 0.12 + 0.003 * math.sin(0.3 * i), (4.0 if (i // 10) % 2 else 2.0), 0.12
        tap.update(k, phase, y, u, yf)
        if phase != "IDLE":
            rows.append((y, u, phase))
    tap.finish(start + n - 1, META)
    rec.stop()
    return rows


@pytest.mark.parametrize("ext", [".blf", ".asc", ".csv", ".log", ".trc"])
def test_round_trip(tmp_path, ext):
    path = tmp_path / f"exp{ext}"
    rows = write_experiment(path)
    exp = read_log(path)
    assert exp.samples == len(rows) == 115
    np.testing.assert_allclose(exp.t, 0.05 * np.arange(115), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(exp.u, [r[1] for r in rows])
    np.testing.assert_allclose(exp.y, [r[0] for r in rows], rtol=2.0**-24, atol=0)
    # the scan that leaves NOISE records its sample as NOISE (as the sequencer does)
    assert list(exp.phase[:22]) == ["NOISE"] * 21 + ["RELAY"]
    np.testing.assert_allclose(exp.extra["yf"], 0.12, rtol=2.0**-24)
    m = exp.meta
    assert (m["h"], m["y0"], m["u0"], m["noise_sigma"], m["hysteresis"]) == (
        0.05, 0.12, 3.0, 0.01, 0.02)
    assert (m["relay_high"], m["relay_low"], m["t_period"]) == (4.0, 2.0, 1.5)
    assert m["switch_times"] == [0.5, 1.25]
    assert m["design"] == "Rel2Ch2" and m["direction"] == -1
    assert m["complete"] and not m["aborted"] and m["missing_samples"] == 0


def test_plain_csv_still_goes_to_the_csv_reader(tmp_path):
    path = tmp_path / "plain.csv"
    lines = ["t,u,y"] + [f"{0.1 * k},{1.0 if k % 7 < 3 else 0.0},{0.01 * k}" for k in range(30)]
    path.write_text("\n".join(lines) + "\n")
    exp = read_log(path)
    assert exp.samples == 30 and "complete" not in exp.meta


def test_truncated_blf_names_file_and_byte(tmp_path):
    path = tmp_path / "cut.blf"
    write_experiment(path, n=400)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 37])
    with pytest.raises(LogError, match=r"cut\.blf.*BLF truncated at byte \d+"):
        read_log(path)


def test_corrupted_blf_container(tmp_path):
    path = tmp_path / "bad.blf"
    write_experiment(path, n=400)
    data = bytearray(path.read_bytes())
    data[144 + 40] ^= 0xFF            # inside the first compressed container
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match=r"bad\.blf.*byte 144"):
        read_log(path)


def test_corrupted_asc_data_byte_is_caught_by_the_checksum(tmp_path):
    path = tmp_path / "bad.asc"
    write_experiment(path)
    lines = path.read_text().splitlines()
    idx = next(i for i, line in enumerate(lines) if " 300 " in line and " d 8 " in line)
    fields = lines[idx].split()
    fields[-1] = f"{int(fields[-1], 16) ^ 0x10:02X}"      # flip a bit of the y float
    lines[idx] = " ".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"bad\.asc.*corrupted experiment frame #\d+ .*checksum"):
        read_log(path)


def test_garbage_line_in_can_csv(tmp_path):
    path = tmp_path / "bad.csv"
    write_experiment(path)
    lines = path.read_text().splitlines()
    lines[50] = lines[50][:12]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"bad\.csv:51: unreadable at frame #49"):
        read_log(path)


def test_log_cut_at_a_line_boundary_is_incomplete(tmp_path):
    path = tmp_path / "cut.asc"
    write_experiment(path)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:200]) + "\n")
    with pytest.raises(LogError, match=r"cut\.asc.*no END event"):
        read_log(path)
    exp = read_can_log(str(path), allow_incomplete=True)
    assert exp.meta["complete"] is False and exp.samples > 50


def test_no_experiment_frames(tmp_path):
    path = tmp_path / "empty.blf"
    ExperimentRecorder(path).start().stop()
    with pytest.raises(LogError, match="no experiment samples"):
        read_log(path)


KILLED = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    from plc_runtime.io.can.recorder import ExperimentRecorder
    rec = ExperimentRecorder({path!r}, flush_interval=0.1).start()
    rec.start_experiment(0, 0.002)
    k = 0
    while True:
        rec.sample(k, 0.001 * k, 1.0, 0.0, "RELAY")
        if k % 50 == 0:
            print(k, flush=True)
        k += 1
        time.sleep(0.002)
""")


@pytest.mark.parametrize("ext", [".blf", ".asc", ".csv"])
def test_killed_logger_leaves_a_readable_log(tmp_path, ext):
    path = tmp_path / f"killed{ext}"
    proc = subprocess.Popen([sys.executable, "-c", KILLED.format(root=str(ROOT), path=str(path))],
                            stdout=subprocess.PIPE, text=True)
    try:
        reported = 0
        while reported < 150:
            line = proc.stdout.readline()
            assert line, "logger subprocess died"
            reported = int(line)
        # Samples up to `reported` were enqueued; let several 0.1 s flush periods pass.
        while int(proc.stdout.readline()) < reported + 300:
            pass
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(LogError, match="no END event"):
        read_log(path)
    exp = read_can_log(str(path), allow_incomplete=True)
    assert exp.samples >= reported + 1
    np.testing.assert_allclose(exp.y[: reported + 1], 0.001 * np.arange(reported + 1),
                               rtol=2.0**-24)
    assert exp.meta["missing_samples"] == 0


def test_process_recorder_round_trip(tmp_path):
    from plc_runtime.io.can.recorder import make_recorder
    path = tmp_path / "proc.blf"
    rec = make_recorder(path).start()
    child = rec.pid
    tap = ExperimentTap(rec, h=0.05)
    for k in range(100):
        tap.update(k, "RELAY", 0.01 * k, 1.0 if k % 10 < 5 else 0.0)
    tap.finish(99, META)
    rec.stop()
    assert rec.stats["child_exit"] == 0 and rec.stats["dropped"] == 0
    with pytest.raises(ProcessLookupError):
        os.kill(child, 0)
    exp = read_log(path)
    assert exp.samples == 100 and exp.meta["relay_high"] == 4.0
    np.testing.assert_allclose(exp.y, 0.01 * np.arange(100), rtol=2.0**-24)


def test_process_recorder_drops_a_record_too_big_for_an_atomic_pipe_write(tmp_path):
    """A write above PIPE_BUF may be partial on a full pipe and cut the record stream: such
    a record is dropped and counted, the rest of the log is intact."""
    from plc_runtime.io.can.recorder import make_recorder
    path = tmp_path / "big.blf"
    rec = make_recorder(path).start()
    tap = ExperimentTap(rec, h=0.05, design="Rel2Ch0")
    tap.update(0, "RELAY", 0.0, 1.0)
    rec.text("design", "x" * 8000)
    for k in range(1, 10):
        tap.update(k, "RELAY", 0.01 * k, 1.0)
    tap.finish(9, {"design": "Rel2Ch0"})
    rec.stop()
    assert rec.stats["dropped"] == 1 and rec.stats["child_exit"] == 0
    exp = read_can_log(str(path))
    assert exp.samples == 10 and exp.meta["design"] == "Rel2Ch0" and exp.meta["complete"]


KILLED_PARENT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    from plc_runtime.io.can.recorder import ProcessRecorder
    rec = ProcessRecorder({path!r}).start()
    print(rec.pid, flush=True)
    rec.start_experiment(0, 0.01)
    for k in range(200):
        rec.sample(k, 0.5 * k, 1.0, 0.0, "NOISE")
    print("done", flush=True)
    time.sleep(60)
""")


def test_killed_runtime_leaves_a_closed_log_with_the_process_recorder(tmp_path):
    path = tmp_path / "parent_killed.blf"
    proc = subprocess.Popen([sys.executable, "-c",
                             KILLED_PARENT.format(root=str(ROOT), path=str(path))],
                            stdout=subprocess.PIPE, text=True)
    try:
        child = int(proc.stdout.readline())
        assert proc.stdout.readline().strip() == "done"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
    import time
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:       # the orphaned child drains and exits on EOF
        try:
            state = Path(f"/proc/{child}/stat").read_text().split(")")[-1].split()[0]
        except FileNotFoundError:
            break
        if state == "Z":
            break
        time.sleep(0.02)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("recorder child still running 10 s after its parent was killed")
    exp = read_can_log(str(path), allow_incomplete=True)
    assert exp.samples == 200                  # everything enqueued before the kill
    np.testing.assert_allclose(exp.y, 0.5 * np.arange(200), rtol=2.0**-24)


def test_replay_of_a_truncated_can_log_exits_2_without_result(tmp_path, capsys):
    import argparse

    from identification.cli import add_replay_arguments, replay_main
    path = tmp_path / "cut.blf"
    write_experiment(path, n=400)
    path.write_bytes(path.read_bytes()[:-100])
    parser = argparse.ArgumentParser()
    add_replay_arguments(parser)
    out = tmp_path / "result.json"
    assert replay_main(parser.parse_args([str(path), "--json", str(out)])) == 2
    assert "cut.blf" in capsys.readouterr().err and not out.exists()


def test_tuning_result_frames(tmp_path):
    import can

    from plc_runtime.io.can.codec import FrameCodec
    path = tmp_path / "tune.asc"
    rec = ExperimentRecorder(path).start()
    rec.tuning_result({"K": 2.5, "Ti": 40.0, "Td": 0.0, "b": 1.0, "junk": 3.0})
    rec.stop()
    codec = FrameCodec()
    got = [codec.decode(m).signals for m in can.LogReader(str(path))]
    assert [(g["ParamId"], g["Value"]) for g in got] == [(1, 2.5), (2, 40.0), (3, 0.0), (4, 1.0)]
    assert [g["AliveCounter"] for g in got] == [0, 1, 2, 3]


def test_round_trip_of_a_real_autotuner_experiment(tmp_path):
    """t, u, y, phase and meta of the log equal the sequencer's own experiment()."""
    from function_blocks.autotuner import Autotuner
    from plant_sim.lti import LTIProcess

    h = 0.02
    plant = LTIProcess([1.0], [1.0, 1.0], delay=0.5, h=h)
    plant.reset(0.5)
    y = plant.output
    at = Autotuner(design="Rel2Ch2", noise_samples=50, ramp_time=0.1, u0=0.0)
    path = tmp_path / "real.blf"
    rec = ExperimentRecorder(path).start()
    tap = ExperimentTap(rec, h=h, design="Rel2Ch2")
    cycle = 70000                       # wraps the 16-bit scan counter on the way
    for _ in range(5000):
        at(h, start=True, y=y, u0=0.5)
        tap.update(cycle, at.phase, y, at.u, at.buf_yf[-1] if at.buf_yf else math.nan)
        if not at.active:
            break
        y = plant.step(at.u)
        cycle += 1
    ref = at.experiment()
    tap.finish(cycle, ref["meta"], aborted=at.aborted)
    rec.stop()
    exp = read_log(path)
    assert at.done and exp.samples == len(ref["t"])
    assert list(exp.phase) == ref["phase"]
    np.testing.assert_allclose(exp.t, ref["t"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(exp.u, ref["u"], rtol=2.0**-24, atol=0)
    np.testing.assert_allclose(exp.y, ref["y"], rtol=2.0**-24, atol=0)
    np.testing.assert_allclose(exp.meta["switch_times"], ref["meta"]["switch_times"],
                               rtol=0, atol=1e-9)
    for key in ("y0", "u0", "hysteresis", "relay_high", "relay_low", "t_period"):
        assert exp.meta[key] == pytest.approx(ref["meta"][key], rel=2.0**-24), key


def test_process_recorder_that_cannot_start_raises_again_and_leaves_no_process(tmp_path):
    from plc_runtime.io.can.recorder import ProcessRecorder

    rec = ProcessRecorder(tmp_path / "exp.nosuchformat")     # the child cannot open it
    for _ in range(2):   # a second start() tries again instead of returning a dead recorder
        with pytest.raises(RuntimeError, match="did not start"):
            rec.start(timeout=30.0)
        assert rec.pid is None
    rec.stop()
