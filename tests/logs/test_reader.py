"""The reader on cut and damaged files: replays every complete chunk, says what was lost, never raises."""
from __future__ import annotations

import io
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hil.logs.reader import LogReader, read_log, read_messages, run_info
from hybrid_hil.logs.recorder import McapFile, Recorder

mcap_reader = pytest.importorskip("mcap.reader")
from mcap.exceptions import EndOfFile  # noqa: E402
from mcap.records import Message  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402

T0 = 1_700_000_000_000_000_000
N = 600


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A small-chunked recording, its bytes, every message in file order, and its chunk extents."""
    path = tmp_path_factory.mktemp("rd") / "full.mcap"
    with Recorder(path, {"experiment": "cut"}, {"config.yaml": "x: 1\n"}, threaded=False,
                  chunk_size=2048, flush_interval_s=60) as rec:
        for i in range(N):
            t = T0 + i * 1_000_000
            rec.put("can_rx", t, (0x181, False, False, False, 8, i.to_bytes(8, "little")))
            rec.put("timing", t, (i, 1_000_000, i, 0, 0, 0, 0))
    data = path.read_bytes()
    full = [(m.key, m.log_time, m.data) for m in LogReader(path)]
    with open(path, "rb") as f:
        chunks = sorted(mcap_reader.make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    # messages of each chunk, in file order
    extents = []
    k = 0
    for c in chunks:
        # mcap's own stream reader on just this chunk record counts its messages
        one = data[c.chunk_start_offset:c.chunk_start_offset + c.chunk_length]
        n = 0
        try:
            for rec in StreamReader(io.BytesIO(one), skip_magic=True).records:
                n += isinstance(rec, Message)
        except EndOfFile:  # (it expects a footer)
            pass
        extents.append((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, k, k + n))
        k += n
    assert k == len(full) == 2 * N
    return path, data, full, extents


def expected_after_cut(extents, cut):
    """Messages that must survive a cut at ``cut``: those of every chunk that ends before it."""
    n = 0
    for _, end, _, hi in extents:
        if end <= cut:
            n = hi
    return n


def test_full_file_is_complete(recorded):
    path, data, full, extents = recorded
    r = LogReader(path)
    assert len(list(r)) == 2 * N and r.report.complete and r.report.expected_messages == 2 * N
    assert len(extents) > 10


@settings(max_examples=80, deadline=None)
@given(frac=st.floats(0.0, 1.0))
def test_cut_at_any_offset_keeps_every_complete_chunk(recorded, tmp_path_factory, frac):
    path, data, full, extents = recorded
    cut = int(frac * len(data))
    p = tmp_path_factory.mktemp("cut") / "cut.mcap"
    p.write_bytes(data[:cut])
    r = LogReader(p)
    got = [(m.key, m.log_time, m.data) for m in r]  # must not raise
    rep = r.report
    if cut < len(data):
        assert not rep.footer
        assert got == full[:len(got)]  # a prefix, in file order, decoded right
        assert len(got) == expected_after_cut(extents, cut)  # loses only the unfinished chunk
        assert rep.good_until + rep.lost_tail_bytes == cut or cut < 8
        assert not rep.corrupt_chunks and not rep.undecodable
        assert rep.text()
    else:
        assert rep.complete and got == full


def test_many_cuts_sweep(recorded, tmp_path):
    path, data, full, extents = recorded
    p = tmp_path / "cut.mcap"
    for cut in list(range(0, 200, 7)) + list(range(200, len(data), max(1, len(data) // 150))):
        p.write_bytes(data[:cut])
        r = LogReader(p)
        got = list(r)
        assert len(got) == expected_after_cut(extents, cut), cut
        if cut >= 8:
            assert r.report.valid_magic and "no footer" in r.report.text()


def test_metadata_survives_a_cut_after_it(recorded, tmp_path):
    path, data, full, extents = recorded
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[:extents[0][1] - 5])  # inside the first chunk
    info = run_info(p)
    assert info.metadata["experiment"] == "cut" and info.config_yaml == "x: 1\n"
    assert info.closing is None and not info.report.footer


def test_a_damaged_chunk_is_skipped_and_the_rest_read(recorded, tmp_path):
    path, data, full, extents = recorded
    damaged = bytearray(data)
    start3, end3, lo3, hi3 = extents[3]
    mid = (start3 + end3) // 2  # inside chunk 3's compressed records
    damaged[mid:mid + 16] = bytes(16)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(damaged))
    r = LogReader(p)
    got = [(m.key, m.log_time, m.data) for m in r]
    assert got == full[:lo3] + full[hi3:]
    assert r.report.corrupt_chunks == 1 and not r.report.complete
    assert "corrupt chunk" in r.report.text()


def test_a_smashed_record_header_resyncs_on_the_next_chunk(recorded, tmp_path):
    path, data, full, extents = recorded
    damaged = bytearray(data)
    start4, end4, lo4, hi4 = extents[4]
    # overwrite the end of chunk 3's message indexes and chunk 4's record header
    damaged[start4 - 20:start4 + 40] = b"\xee" * 60
    p = tmp_path / "smashed.mcap"
    p.write_bytes(bytes(damaged))
    r = LogReader(p)
    got = [(m.key, m.log_time, m.data) for m in r]
    assert got == full[:lo4] + full[hi4:]
    assert r.report.skipped and r.report.lost_bytes > 0


def test_random_garbage_never_raises(recorded, tmp_path):
    path, data, full, extents = recorded
    rng = random.Random(1)
    p = tmp_path / "g.mcap"
    for _ in range(40):
        d = bytearray(data)
        for _ in range(rng.randint(1, 6)):
            i = rng.randrange(len(d))
            d[i:i + rng.randint(1, 30)] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 30)))
        p.write_bytes(bytes(d[:rng.randint(0, len(d))]))
        r = LogReader(p)
        got = [(m.key, m.log_time, m.data) for m in r]
        assert all(g in full for g in got[:50])
        assert r.report.text()


def test_not_mcap_and_empty(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"")
    r = LogReader(p)
    assert list(r) == [] and "empty" in r.report.text()
    p.write_bytes(b"hello world, this is not an mcap file at all")
    r = LogReader(p)
    assert list(r) == [] and "not an MCAP file" in r.report.text()
    with pytest.raises(OSError):
        list(LogReader(tmp_path / "missing.mcap"))


def test_topic_filter_and_raw(recorded):
    path, data, full, extents = recorded
    got = list(LogReader(path, topics=["timing"]))
    assert len(got) == N and {m.topic for m in got} == {"/loop/timing"}
    got = list(LogReader(path, topics=["/can/rx"], decode=False))
    assert len(got) == N and isinstance(got[0].data, bytes)


def test_read_messages_returns_the_report_and_read_log_groups(recorded):
    path, data, full, extents = recorded
    gen = read_messages(path)
    n = 0
    try:
        while True:
            next(gen)
            n += 1
    except StopIteration as stop:
        report = stop.value
    assert n == 2 * N and report.complete
    by_topic, r = read_log(path)
    assert len(by_topic["can_rx"]) == N and by_topic["timing"][5].data[0] == 5


def test_file_without_summary_from_abandon(tmp_path):
    p = tmp_path / "a.mcap"
    f = McapFile(str(p), library="t")
    sid = f.add_schema("hil_msgs/msg/GaugeCounts", "ros2msg", b"")
    cid = f.add_channel("/wrist/gauges", "cdr", sid, {})
    from hybrid_hil.logs.ros2 import enc_gauge_counts
    f.add_message(cid, 0, T0, enc_gauge_counts("")(T0, (1, 2, 3)))
    f.close_chunk()
    f.add_message(cid, 1, T0 + 1, enc_gauge_counts("")(T0 + 1, (4, 5, 6)))  # never closed
    f.abandon()
    r = LogReader(p)
    assert [m.data for m in r] == [(1, 2, 3)] and not r.report.footer and r.report.lost_tail_bytes == 0


# --------------------------------------------------------------------------
# python-can integration (logs/canio.py)
# --------------------------------------------------------------------------

can = pytest.importorskip("can")
from hybrid_hil.logs import canio  # noqa: E402


def sample_frames(n=20):
    out = []
    for i in range(n):
        out.append(can.Message(timestamp=1_700_000_000.0 + i * 0.001, arbitration_id=0x181 + (i % 3),
                               is_extended_id=(i % 5 == 0), data=bytes([i, 1, 2, 3, 4, 5, 6, 7])[:1 + i % 8],
                               is_rx=(i % 4 != 0)))
    out.append(can.Message(timestamp=1_700_000_001.0, arbitration_id=0x7FF, is_remote_frame=True, dlc=4,
                           is_extended_id=False))
    return out


def same(a, b):
    return (abs(a.timestamp - b.timestamp) < 1e-6 and a.arbitration_id == b.arbitration_id
            and a.is_extended_id == b.is_extended_id and a.is_remote_frame == b.is_remote_frame
            and a.dlc == b.dlc and bytes(a.data) == bytes(b.data))


def test_can_io_reader_yields_the_frames_written(tmp_path):
    p = tmp_path / "bus.mcap"
    sent = sample_frames()
    assert canio.write_frames(p, sent, channel="vcan0") == len(sent)
    got = list(canio.MCAPReader(p))
    assert len(got) == len(sent) and all(same(a, b) for a, b in zip(sent, got))
    assert [m.is_rx for m in got] == [m.is_rx for m in sent]
    rx = list(canio.MCAPReader(p, direction="rx"))
    assert len(rx) == sum(m.is_rx for m in sent)
    with pytest.raises(ValueError, match="direction"):
        canio.MCAPReader(p, direction="up")
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n cut")   # append is implemented (issue 17): not to a cut file
    with pytest.raises(ValueError, match="append"):
        canio.MCAPWriter(tmp_path / "x.mcap", append=True)
    # CAN FD frames have their own topic and type now (issue 17); a classic frame cannot hold 9 bytes
    assert canio.to_payload(can.Message(arbitration_id=1, is_fd=True, data=bytes(12)))[0] == "canfd"
    bad = can.Message(arbitration_id=1, data=bytes(8))
    bad.data = bytearray(9)
    with pytest.raises(ValueError, match="data"):
        canio.to_payload(bad)


def test_can_logger_and_logreader_dispatch_by_suffix(tmp_path, monkeypatch):
    from can.io import logger as can_logger
    from can.io import player as can_player
    monkeypatch.setitem(can_logger.MESSAGE_WRITERS, ".mcap", canio.MCAPWriter)
    monkeypatch.setitem(can_player.MESSAGE_READERS, ".mcap", canio.MCAPReader)
    p = tmp_path / "bus.mcap"
    sent = sample_frames()
    with can.Logger(p) as w:
        for m in sent:
            w(m)
    with can.LogReader(p) as r:
        got = list(r)
    assert all(same(a, b) for a, b in zip(sent, got)) and len(got) == len(sent)


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_export_through_python_can_writers(tmp_path, suffix):
    p = tmp_path / "bus.mcap"
    sent = sample_frames()
    canio.write_frames(p, sent)
    out = tmp_path / f"bus{suffix}"
    assert canio.export_frames(p, out) == len(sent)
    back = list(can.LogReader(out))
    assert len(back) == len(sent)
    assert [m.arbitration_id for m in back] == [m.arbitration_id for m in sent]
    assert [bytes(m.data) for m in back if not m.is_remote_frame] == [bytes(m.data) for m in sent
                                                                       if not m.is_remote_frame]
    with pytest.raises(ValueError, match="out"):
        canio.export_frames(p, tmp_path / "bus.nope")


def _fake_dist(tmp_path):
    """A dist-info carrying exactly the entry-point lines the project's pyproject gets."""
    d = tmp_path / "site" / "hil_canio_probe-0.0.dist-info"
    d.mkdir(parents=True)
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: hil-canio-probe\nVersion: 0.0\n")
    (d / "entry_points.txt").write_text(
        '[can.io.message_writer]\n.mcap = hybrid_hil.logs.canio:MCAPWriter\n\n'
        '[can.io.message_reader]\n.mcap = hybrid_hil.logs.canio:MCAPReader\n')
    return tmp_path / "site"


def test_entry_point_lines_resolve_and_can_player_plays_an_mcap(tmp_path):
    import os
    import subprocess
    import sys
    site = _fake_dist(tmp_path)
    p = tmp_path / "bus.mcap"
    canio.write_frames(p, sample_frames(10))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.getcwd()]))
    probe = ("import can; from can.io import player, logger; player._update_reader_plugins();"
             "logger._update_writer_plugins();"
             "print(player.MESSAGE_READERS['.mcap'].__name__, logger.MESSAGE_WRITERS['.mcap'].__name__)")
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["MCAPReader", "MCAPWriter"], out.stderr
    out = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "probe", "-v", "-v", "-v",
                          str(p)], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("ID: ") == 11 or out.stdout.count("Timestamp") == 11, out.stdout


def _grouped_by_iteration(reader):
    out = {}
    for m in reader:
        out.setdefault(m.key or m.topic, []).append((m.log_time, m.data))
    return out


def test_collect_is_iteration_grouped_with_the_same_report_on_damaged_files(recorded, tmp_path):
    """collect() (the bulk path of hil replay) against iterating: cut, damaged, garbled, filtered."""
    path, data, full, extents = recorded
    rng = random.Random(7)
    p = tmp_path / "x.mcap"
    variants = [data, data[:len(data) // 2], data[:extents[5][0] + 30]]
    for _ in range(12):
        d = bytearray(data)
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(d))
            d[i:i + 20] = bytes(rng.randrange(256) for _ in range(20))
        variants.append(bytes(d[:rng.randint(len(d) // 2, len(d))]))
    for v in variants:
        p.write_bytes(v)
        for topics in (None, ["timing"]):
            a, b = LogReader(p, topics=topics), LogReader(p, topics=topics)
            grouped = a.collect()
            assert grouped == _grouped_by_iteration(b)
            assert a.report == b.report
            assert all(grouped.values())                  # no empty group
            assert set(a.group_types) == set(grouped)
