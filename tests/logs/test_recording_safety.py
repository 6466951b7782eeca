"""Nothing recorded is lost without saying so (issue 10): exclusive files, back-pressure, drops, disk full, damage."""
from __future__ import annotations

import errno
import io
import os
import resource
import signal
import struct
import subprocess
import sys
import threading
import time
import tracemalloc

import pytest

from hybrid_hil.logs import replay
from hybrid_hil.logs.mcap_format import MAGIC, Opcode
from hybrid_hil.logs.reader import LogReader
from hybrid_hil.logs.recorder import Recorder, RecorderError
from hybrid_hil.logs.writer import create_exclusive

T0 = 1_700_000_000_000_000_000
TIMING = (7, 1_000_000, 2_000, 150_000, 210_000, 0, 0)


# -- two runs, one name -----------------------------------------------------------

def test_an_existing_file_is_never_truncated(tmp_path):
    p = tmp_path / "run.mcap"
    p.write_bytes(b"precious")
    with pytest.raises(RecorderError, match="exists"):
        Recorder(p).start()
    assert p.read_bytes() == b"precious"


def test_unique_picks_the_next_free_name_exclusively(tmp_path):
    p = tmp_path / "fig9-20260101-000000.mcap"
    a = Recorder(p, unique=True).start()
    b = Recorder(p, unique=True).start()
    a.close()
    b.close()
    assert a.path == str(p) and b.path == str(tmp_path / "fig9-20260101-000000-2.mcap")
    assert LogReader(a.path).scan_info().report.complete and LogReader(b.path).scan_info().report.complete


def test_concurrent_creators_of_one_name_get_distinct_files(tmp_path):
    p = str(tmp_path / "same-second.mcap")
    got: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(8)

    def make() -> None:
        barrier.wait()
        f, path = create_exclusive(p, unique=True)
        f.close()
        with lock:
            got.append(path)

    threads = [threading.Thread(target=make) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(got)) == 8


def test_hil_run_default_name_is_unique(tmp_path, monkeypatch):
    """Two runs in the same second: the second gets NAME-TIME-2.mcap, both files complete."""
    from hybrid_hil.hil import run as run_mod
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(run_mod.time, "strftime", lambda *a: "20260101-000000")
    from hybrid_hil.hil.cli import main
    for _ in range(2):
        assert main(["run", "--duration", "0.05", "--quiet", "--json"]) == 0
    files = sorted(os.listdir(tmp_path / "runs"))
    assert files == ["fig9-20260101-000000-2.mcap", "fig9-20260101-000000.mcap"]
    for f in files:
        assert LogReader(tmp_path / "runs" / f).scan_info().report.complete


# -- a full queue -------------------------------------------------------------------

class SlowFile(io.RawIOBase):
    """A file that takes its time (a slow disk): the writer falls behind the producer."""

    def __init__(self, delay_s: float) -> None:
        self.buf = bytearray()
        self.delay_s = delay_s
        self.mode = "wb"

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        threading.Event().wait(self.delay_s)
        self.buf += bytes(b)
        return len(b)


def test_backpressure_loses_nothing(tmp_path):
    rec = Recorder(SlowFile(0.002), queue_size=8, backpressure=True, chunk_size=1024, batch=4).start()
    for i in range(3000):
        rec.put("timing", T0 + i, TIMING)
    rec.close()
    assert rec.dropped == 0 and rec.written == 3000 and rec.waits > 0 and rec.complete


def test_without_backpressure_drops_are_counted_recorded_and_reported(tmp_path, capsys):
    p = tmp_path / "wall.mcap"
    f = SlowFile(0.002)
    rec = Recorder(f, queue_size=8, chunk_size=1024, batch=4).start()
    for i in range(3000):
        rec.put("timing", T0 + i, TIMING)
    rec.close()
    assert rec.dropped > 0 and not rec.complete and "dropped" in rec.incomplete_reason()
    p.write_bytes(bytes(f.buf))
    r = LogReader(p)
    n = sum(1 for m in r if m.key == "timing")
    assert n == rec.written - sum(1 for _ in LogReader(p, topics=["events"]))
    assert r.metadata["hil.close"]["dropped"] == str(rec.dropped)
    assert r.report.recorder_dropped == rec.dropped and not r.report.complete
    assert "INCOMPLETE" in r.report.text() and "nothing lost" not in r.report.text()
    assert replay.main([str(p)]) == 0
    out = capsys.readouterr()
    assert "nothing lost" not in out.out + out.err and f"dropped {rec.dropped}" in out.out + out.err


def test_a_killed_files_overflow_events_still_say_incomplete(tmp_path):
    """No hil.close record (SIGKILL): the recorder's overflow events alone make the file incomplete."""
    f = SlowFile(0.001)
    rec = Recorder(f, queue_size=8, chunk_size=1024, batch=4, flush_interval_s=0.01).start()
    for i in range(2000):
        rec.put("timing", T0 + i, TIMING)
    deadline = time.monotonic() + 20
    while (rec.queued or rec._drops_pending) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)                      # the writer closes the open chunk after flush_interval_s
    data = bytes(f.buf)                  # what a SIGKILL now would leave
    rec.close()
    assert rec.dropped > 0
    p = tmp_path / "killed.mcap"
    p.write_bytes(data)
    r = LogReader(p)
    list(r)
    assert "hil.close" not in r.metadata
    assert r.report.recorder_dropped == rec.dropped and not r.report.complete


# -- disk full ----------------------------------------------------------------------

class FullDisk(io.RawIOBase):
    def __init__(self, room: int) -> None:
        self.room = room
        self.mode = "wb"

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        if len(b) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(b)
        return len(b)


@pytest.mark.parametrize("threaded", [True, False])
def test_disk_full_warns_once_stops_recording_and_the_producer_goes_on(threaded):
    said: list[str] = []
    rec = Recorder(FullDisk(20_000), threaded=threaded, chunk_size=1024, on_error=said.append).start()
    for i in range(5000):
        try:
            rec.put("timing", T0 + i, TIMING)
        except RecorderError:  # pragma: no cover - the point: it must not raise
            pytest.fail("put raised")
    rec.close(strict=False)
    assert len(said) == 1 and "No space left on device" in said[0] and "goes on" in said[0]
    assert rec.error and not rec.complete and rec.dropped > 0
    with pytest.raises(RecorderError, match="No space left"):
        rec2 = Recorder(FullDisk(1000), threaded=threaded, chunk_size=1024, on_error=None).start()
        for i in range(500):
            rec2.put("timing", T0 + i, TIMING)
        rec2.close()


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # writes past the limit fail with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))


def test_hil_run_on_a_full_disk_warns_finishes_prints_the_summary_and_exits_4(tmp_path):
    out = tmp_path / "full.mcap"
    r = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", "--duration", "1", "--quiet",
                        "--out", str(out)], capture_output=True, text=True, timeout=300,
                       preexec_fn=_limit_file_size, cwd=tmp_path)
    assert r.returncode == 4, r.stderr[-2000:]
    assert "hil: warning: recording" in r.stderr and "File too large" in r.stderr
    assert "status" in r.stdout and "completed" in r.stdout and "INCOMPLETE" in r.stdout
    assert "Traceback" not in r.stderr
    rd = LogReader(out)
    assert sum(1 for _ in rd) > 0 and not rd.report.complete


# -- damaged files --------------------------------------------------------------------

def _record(path, n=3000):
    with Recorder(path, {"a": "b"}, threaded=False, chunk_size=4096) as rec:
        for i in range(n):
            rec.put("timing", T0 + i * 1_000_000, (i,) + TIMING[1:])
            rec.put("wrench", T0 + i * 1_000_000, (1.0, 2.0, 0.0, 0.0, 0.0, float(i)))


def _records(data: bytes):
    pos = 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        yield op, pos
        pos += 9 + length
        if op == Opcode.FOOTER:
            break


def test_damaged_schema_name_length_is_one_line_and_every_chunk_is_read(tmp_path, capsys):
    p = tmp_path / "ok.mcap"
    _record(p)
    data = bytearray(p.read_bytes())
    good = sum(1 for _ in LogReader(p))
    for op, pos in _records(bytes(data)):
        if op == Opcode.SCHEMA:
            struct.pack_into("<I", data, pos + 9 + 2, 0xFFFF_FFF0)  # the schema name's length
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = LogReader(bad)
    assert sum(1 for _ in r) == good and not r.report.complete
    assert replay.main([str(bad)]) == 0
    out = capsys.readouterr()
    assert "Traceback" not in out.err and "schema" in out.err
    s = replay.summarize(replay.load(bad))
    assert s["timing"]["cycles"] == 3000


def test_chunk_claiming_2_to_the_40_bytes(tmp_path, capsys):
    p = tmp_path / "ok.mcap"
    _record(p)
    data = bytearray(p.read_bytes())
    chunks = [pos for op, pos in _records(bytes(data)) if op == Opcode.CHUNK]
    assert len(chunks) > 4
    total = sum(1 for _ in LogReader(p))
    victim = chunks[2]
    struct.pack_into("<Q", data, victim + 9 + 16, 1 << 40)        # uncompressed size
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    tracemalloc.start()
    r = LogReader(bad)
    n = sum(1 for _ in r)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50e6
    assert r.report.corrupt_chunks == 1 and 0 < total - n < total / 4
    assert "2^40" not in r.report.text() and str(1 << 40) in r.report.text()
    # a chunk record whose *length* claims 2^40 bytes: resync on the next sound chunk
    data2 = bytearray(p.read_bytes())
    struct.pack_into("<Q", data2, victim + 1, 1 << 40)
    bad.write_bytes(bytes(data2))
    r = LogReader(bad)
    n2 = sum(1 for _ in r)
    assert 0 < total - n2 < total / 4 and r.report.skipped
    assert replay.main([str(bad)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "more than the rest of the file" in err


def test_magic_constant_is_the_spec():
    assert MAGIC == b"\x89MCAP0\r\n"


# -- sinks (the live view) and no file ------------------------------------------------

class ListSink:
    def __init__(self) -> None:
        self.channels: list[tuple[str, str, str, str]] = []
        self.messages: list[tuple[str, int, bytes]] = []
        self.threads: set[str] = set()

    def add_channel(self, topic: str, schema_name: str, schema_text: str, encoding: str) -> None:
        self.channels.append((topic, schema_name, schema_text, encoding))

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self.messages.append((topic, log_time_ns, data))
        self.threads.add(threading.current_thread().name)


@pytest.mark.parametrize("with_file", [True, False])
def test_sinks_get_every_message_after_encoding_on_the_recorder_thread(tmp_path, with_file):
    from hybrid_hil.logs import ros2
    early, late = ListSink(), ListSink()
    rec = Recorder(tmp_path / "s.mcap" if with_file else None)
    rec.add_sink(early)
    rec.start()
    for i in range(100):
        rec.put("timing", T0 + i, TIMING)
    while rec.queued:
        threading.Event().wait(0.005)
    rec.add_sink(late)
    for i in range(100, 150):
        rec.put("wrench", T0 + i, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        rec.put("timing", T0 + i, TIMING)
    rec.close()
    assert rec.complete and rec.written == 200
    assert [c[:2] for c in early.channels] == [("/loop/timing", "hil_msgs/msg/LoopTiming"),
                                               ("/wrist/wrench", "geometry_msgs/msg/WrenchStamped")]
    assert early.channels[0][2] == ros2.definition("hil_msgs/msg/LoopTiming") and early.channels[0][3] == "cdr"
    assert len(early.messages) == 200 and {m[0] for m in late.messages} == {"/loop/timing", "/wrist/wrench"}
    assert {c[0] for c in late.channels} == {"/loop/timing", "/wrist/wrench"} and len(late.messages) == 100
    assert early.threads == {"hil-recorder"}
    assert ros2.DECODERS["hil_msgs/msg/LoopTiming"](early.messages[0][2]) == TIMING
    if with_file:
        got = [(m.topic, m.log_time, bytes(m.data)) for m in LogReader(rec.path, decode=False)]
        assert got == early.messages
    else:
        assert rec.path is None and not os.listdir(tmp_path)


def test_a_failing_sink_is_detached_and_the_recording_goes_on(tmp_path):
    class Bad(ListSink):
        def write(self, topic, log_time_ns, data):
            raise ConnectionError("client went away")

    rec = Recorder(tmp_path / "b.mcap", threaded=False)
    bad, good = Bad(), ListSink()
    rec.add_sink(bad)
    rec.add_sink(good)
    rec.start()
    for i in range(10):
        rec.put("timing", T0 + i, TIMING)
    rec.close()
    assert rec.sink_errors == 1 and len(good.messages) >= 10
    events = [m.data[2] for m in LogReader(rec.path) if m.key == "events"]
    assert any("detached" in e and "client went away" in e for e in events)
