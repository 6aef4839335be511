"""Codec: round trip, resolution claim, checksum, bad frames."""

import math

import can
import numpy as np
import pytest

from plc_runtime.io.can.codec import (
    AliveCounter,
    AliveTracker,
    FrameCodec,
    FrameError,
    crc8_j1850,
)


@pytest.fixture(scope="module")
def codec():
    return FrameCodec()


def test_crc8_j1850_check_value():
    # The catalogued check value of CRC-8/SAE-J1850 for b"123456789".
    assert crc8_j1850(b"123456789") == 0x4B


def test_every_frame_is_11_bit_with_checksum(codec):
    for msg in codec.db.messages:
        assert not msg.is_extended_frame
        assert msg.length == 8
        assert "Checksum" in [s.name for s in msg.signals]
        frame = codec.encode(msg.name, {})
        assert frame.is_extended_id is False
        assert codec.decode(frame).name == msg.name


def test_round_trip_and_resolution_far_below_noise(codec):
    # Tank levels in m (0..0.3 m, noise ~1e-3 m) and batch outputs (|y| <= 10, sigma 0.01):
    # float32 error is at most 2^-24 relative, i.e. < 2e-8 m and < 6e-7 absolute.
    rng = np.random.default_rng(1)
    for value in np.concatenate([rng.uniform(0, 0.3, 200), rng.uniform(-10, 10, 200)]):
        frame = codec.encode("IO_AI1", {"PV": value, "AliveCounter": 5, "NodeId": 1})
        got = codec.decode(frame).signals
        assert abs(got["PV"] - value) <= abs(value) * 2.0**-24
        assert abs(got["PV"] - value) < 1e-3 * 0.01   # < 1 % of the smallest noise sigma
        assert got["AliveCounter"] == 5 and got["NodeId"] == 1


def test_scaled_integer_signals_round_trip(codec):
    frame = codec.encode("EXP_Y", {"ScanCounter": 65535, "Phase": 3, "Value": -1.5})
    sig = codec.decode(frame).signals
    assert (sig["ScanCounter"], sig["Phase"], sig["Value"]) == (65535, 3, -1.5)


def test_checksum_detects_every_single_bit_flip(codec):
    frame = codec.encode("PLC_AO1", {"CV": 0.25, "AliveCounter": 1, "NodeId": 0})
    for bit in range(64):
        data = bytearray(frame.data)
        data[bit // 8] ^= 1 << (bit % 8)
        bad = can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False, data=data)
        with pytest.raises(FrameError) as err:
            codec.decode(bad)
        assert err.value.kind == "bad_checksum"


def test_checksum_covers_the_identifier(codec):
    frame = codec.encode("IO_AI1", {"PV": 1.0, "NodeId": 1})
    moved = can.Message(arbitration_id=codec.frame_id("IO_AI2"), is_extended_id=False,
                        data=frame.data)
    with pytest.raises(FrameError, match="bad_checksum"):
        codec.decode(moved)


def test_bad_dlc_and_unknown_id(codec):
    frame = codec.encode("IO_AI1", {"PV": 1.0})
    short = can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False,
                        data=frame.data[:7])
    with pytest.raises(FrameError) as err:
        codec.decode(short)
    assert err.value.kind == "bad_dlc"
    with pytest.raises(FrameError) as err:
        codec.decode(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)))
    assert err.value.kind == "unknown_id"
    with pytest.raises(FrameError) as err:   # same number as IO_AI1 but 29-bit
        codec.decode(can.Message(arbitration_id=0x101, is_extended_id=True, data=frame.data))
    assert err.value.kind == "unknown_id"


def test_non_finite_value_is_not_encoded(codec):
    with pytest.raises(ValueError, match="non-finite"):
        codec.encode("PLC_AO1", {"CV": math.nan})


def test_alive_counter_and_tracker():
    counter = AliveCounter()
    seq = [counter.next() for _ in range(18)]
    assert seq == list(range(16)) + [0, 1]
    tracker = AliveTracker()
    assert tracker.accept("m", 3)
    assert not tracker.accept("m", 3)          # repeat rejected
    assert tracker.accept("m", 4) and tracker.gaps == 0
    assert tracker.accept("m", 7) and tracker.gaps == 1   # two frames lost: accepted, counted
    assert tracker.accept("m", 8) and tracker.accept("m", 9)
