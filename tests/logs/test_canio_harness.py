"""python-can's own format harness (``ReaderWriterTest``, vendored from python-can 4.6.1) on the .mcap format.

Switches as for python-can's closest built-in format, BLF (binary, CAN FD),
but stricter: the channel must be preserved.  Comments are checked by
``test_log_event_is_recorded`` (the harness looks for comments as literal text
in the file, which a compressed binary format cannot pass; python-can's BLF
test switches them off for the same reason).  Append is on, as for BLF.
"""
from __future__ import annotations

import io
import logging

import can
import pytest

from hybrid_hil.logs.canio import MCAPReader, MCAPWriter
from hybrid_hil.logs.reader import LogReader

from .pycan import rw_harness


class TestMcapFileFormat(rw_harness.ReaderWriterTest):
    """Tests hybrid_hil's MCAPWriter and MCAPReader with python-can's harness."""

    def _setup_instance(self):
        super()._setup_instance_helper(
            MCAPWriter,
            MCAPReader,
            binary_file=True,
            check_remote_frames=True,
            check_error_frames=True,
            check_fd=True,
            check_comments=False,
            test_append=True,
            allowed_timestamp_delta=0.0,
            preserves_channel=True,
        )


def test_the_harness_checks_what_we_claim():
    t = TestMcapFileFormat("test_path_like_explicit_stop")
    assert t.preserves_channel and t.allowed_timestamp_delta == 0.0
    assert any(m.is_fd and m.bitrate_switch for m in t.original_messages)
    assert any(m.is_fd and m.error_state_indicator for m in t.original_messages)
    assert {0, 42, "vcan0", "awesome_channel"} <= {m.channel for m in t.original_messages}


def test_append_continues_a_finished_file_and_refuses_a_cut_one(tmp_path):
    from mcap.reader import make_reader
    p = tmp_path / "a.mcap"
    with MCAPWriter(p) as w:
        for i in range(300):
            w(can.Message(timestamp=i * 1e-3, arbitration_id=1, data=[i & 255]))
    with MCAPWriter(p, append=True) as w:
        for i in range(300, 500):
            w(can.Message(timestamp=i * 1e-3, arbitration_id=2, data=[i & 255], is_fd=i % 2 == 0))
    got = list(MCAPReader(p))
    assert [m.arbitration_id for m in got] == [1] * 300 + [2] * 200
    r = LogReader(p)
    msgs = [m for m in r]
    assert r.report.complete and r.report.expected_messages == 500, r.report.text()
    rx = [m.sequence for m in msgs if m.topic == "/can/rx"]
    assert rx == list(range(len(rx)))                 # one channel, the sequence goes on
    with open(p, "rb") as f:                          # the official reader agrees, summary and all
        rd = make_reader(f, validate_crcs=True)
        assert rd.get_summary().statistics.message_count == 500
        assert sum(1 for _ in rd.iter_messages()) == 500
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[:-100])
    with pytest.raises(ValueError, match="no footer"):
        MCAPWriter(cut, append=True)
    with pytest.raises(ValueError, match="path"):
        MCAPWriter(io.BytesIO(), append=True)
    new = tmp_path / "new.mcap"                       # append to nothing: a new file
    with MCAPWriter(new, append=True) as w:
        w(can.Message(arbitration_id=7))
    assert [m.arbitration_id for m in MCAPReader(new)] == [7]


def test_log_event_is_recorded(tmp_path):
    p = tmp_path / "c.mcap"
    with MCAPWriter(p) as w:
        w.log_event("start of test", timestamp=12.5)
        w(can.Message(timestamp=13.0, arbitration_id=2))
    ev = [m for m in LogReader(p) if m.key == "events"]
    assert [(e.log_time, e.data) for e in ev] == [(12_500_000_000, (20, "comment", "start of test"))]


def test_text_mode_file_is_refused_in_one_line(tmp_path):
    with open(tmp_path / "t.mcap", "w") as f, pytest.raises(ValueError, match="binary"):
        MCAPWriter(f)


def test_a_pipe_like_stream_works(tmp_path):
    """The writer never seeks: a write-only, unseekable stream gets a complete file."""
    class Pipe(io.RawIOBase):
        def __init__(self):
            self.data = bytearray()
            self.mode = "wb"

        def writable(self):
            return True

        def seekable(self):
            return False

        def write(self, b):
            self.data += bytes(b)
            return len(b)

    pipe = Pipe()
    with MCAPWriter(pipe) as w:
        for i in range(100):
            w(can.Message(timestamp=i * 1e-3, arbitration_id=i, data=[i]))
    r = MCAPReader(io.BytesIO(bytes(pipe.data)))
    assert [m.arbitration_id for m in r] == list(range(100)) and r.report.complete


def test_an_unrecordable_frame_is_counted_reported_and_never_stops_can_logger(tmp_path, caplog):
    """A virtual bus with frames 1, FD 2, an impossible one and 3: the logger records all it can."""
    p = tmp_path / "n.mcap"
    bus_tx = can.Bus(interface="virtual", channel="harness-n", receive_own_messages=False)
    bus_rx = can.Bus(interface="virtual", channel="harness-n")
    logger = can.Logger(str(p))
    assert isinstance(logger, MCAPWriter)
    notifier = can.Notifier(bus_rx, [logger], timeout=0.01)
    try:
        bus_tx.send(can.Message(arbitration_id=1, data=[1]))
        bus_tx.send(can.Message(arbitration_id=2, is_fd=True, bitrate_switch=True, data=range(12)))
        bad = can.Message(arbitration_id=3, data=[3])
        bad.data = bytearray(range(9))   # a classic frame with 9 bytes: cannot be recorded
        with caplog.at_level(logging.WARNING):
            logger.on_message_received(bad)
        bus_tx.send(can.Message(arbitration_id=4, data=[4]))
        import time
        deadline = time.monotonic() + 5
        while logger._rec.written < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        notifier.stop()
        logger.stop()
        bus_tx.shutdown()
        bus_rx.shutdown()
    got = list(MCAPReader(p))
    assert [m.arbitration_id for m in got] == [1, 2, 4]
    assert got[1].is_fd and got[1].bitrate_switch and len(got[1].data) == 12
    assert logger.unrecorded == 1 and "not recorded" in caplog.text
