"""Frames filed by direction relative to this recorder; the channel carried into exports (issue 15)."""
from __future__ import annotations

import can
import pytest

from hybrid_hil.logs import canio, replay
from hybrid_hil.logs.reader import LogReader
from hybrid_hil.logs.recorder import Recorder

T0 = 1_700_000_000_000_000_000


def test_can_logger_files_frames_of_other_processes_as_received(tmp_path):
    """python-can marks frames another local process sent is_rx=False; for the logger they were received."""
    p = tmp_path / "logger.mcap"
    with canio.MCAPWriter(p) as w:
        for i in range(5):
            w(can.Message(timestamp=i * 0.01, arbitration_id=0x100 + i, data=[i], is_rx=False, channel="vcan0"))
    assert {m.topic for m in LogReader(p)} == {"/can/rx"}
    assert len(list(canio.MCAPReader(p, direction="rx"))) == 5
    with can.Bus(interface="virtual", channel="dir-test", receive_own_messages=False) as tx, \
            can.Bus(interface="virtual", channel="dir-test") as rx:
        assert replay.replay_to_bus(p, tx, direction="rx", sleep=lambda s: None) == 5
        assert sum(1 for _ in iter(lambda: rx.recv(timeout=0), None)) == 5


def test_use_is_rx_files_by_the_flag(tmp_path):
    p = tmp_path / "flag.mcap"
    with canio.MCAPWriter(p, use_is_rx=True) as w:
        w(can.Message(timestamp=0.0, arbitration_id=1, is_rx=True))
        w(can.Message(timestamp=0.1, arbitration_id=2, is_rx=False))
        w(can.Message(timestamp=0.2, arbitration_id=3, is_rx=False, is_fd=True, data=range(16)))
    assert [m.topic for m in LogReader(p)] == ["/can/rx", "/can/tx", "/can/fd/tx"]
    assert [m.arbitration_id for m in canio.MCAPReader(p, direction="tx")] == [2, 3]
    assert [m.arbitration_id for m in canio.MCAPReader(p, direction="both")] == [1, 2, 3]


@pytest.mark.parametrize("direction,want", [("rx", 3), ("tx", 2), ("both", 5)])
def test_hil_replay_bus_direction(tmp_path, direction, want):
    from hybrid_hil.hil.cli import build_parser
    args = build_parser().parse_args(["replay", "x.mcap", "--bus", "--direction", direction, "--speed", "50"])
    assert args.direction == direction and args.speed == 50
    p = tmp_path / "d.mcap"
    with Recorder(p, threaded=False) as rec:
        for i in range(3):
            rec.put("can_rx", T0 + i, (0x181, False, False, False, 1, bytes([i])))
        for i in range(2):
            rec.put("can_tx", T0 + 10 + i, (0x201, False, False, False, 1, bytes([i])))
    with can.Bus(interface="virtual", channel=f"dir-{direction}", receive_own_messages=False) as tx:
        assert replay.replay_to_bus(p, tx, direction=direction, sleep=lambda s: None) == want


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_the_recorded_channel_goes_into_exports(tmp_path, suffix):
    p = tmp_path / "ch.mcap"
    with Recorder(p, threaded=False, frame_ids={"can_rx": "vcan3", "can_tx": "vcan3"}) as rec:
        for i in range(4):
            rec.put("can_rx", T0 + i * 1000, (0x181, False, False, False, 2, bytes([i, 1])))
    assert {m.channel for m in canio.MCAPReader(p)} == {"vcan3"}
    out = tmp_path / f"ch{suffix}"
    assert canio.export_frames(p, out) == 4
    back = list(can.LogReader(out))
    if suffix == ".log":
        assert {m.channel for m in back} == {"vcan3"}
    else:   # ASC/BLF number their channels: python-can maps "vcan3" to its number, not to its default 0/1
        assert {m.channel for m in back} == {3}


def test_frame_tap_files_fd_frames_on_their_own_topic(tmp_path):
    from hybrid_hil.logs.taps import frame_tap
    p = tmp_path / "tap.mcap"
    with Recorder(p, threaded=False) as rec:
        tap = frame_tap(rec, lambda: T0)
        tap(0.0, can.Message(arbitration_id=0x80, data=[1, 2]), True)
        tap(0.0, can.Message(arbitration_id=0x81, is_fd=True, bitrate_switch=True, data=range(20)), False)
    assert rec.complete and [m.topic for m in LogReader(p)] == ["/can/rx", "/can/fd/tx"]
    fd = list(canio.MCAPReader(p, direction="tx"))[0]
    assert fd.is_fd and fd.bitrate_switch and bytes(fd.data) == bytes(range(20))
