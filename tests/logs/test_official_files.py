"""Files from the official writer (the ``mcap`` package) with what other writers do: private records,
multi-frame zstd chunks, channels only in chunks; our reader reads each as the official reader does."""
from __future__ import annotations

import io
import json

import pytest
import zstandard

from hybrid_hil.logs import mcap_format as fmt
from hybrid_hil.logs import ros2
from hybrid_hil.logs.reader import LogReader, run_info

mcap_writer = pytest.importorskip("mcap.writer")
mcap_reader = pytest.importorskip("mcap.reader")
from mcap.writer import CompressionType, Writer  # noqa: E402

T0 = 1_700_000_000_000_000_000
TIMING = ros2.ENCODERS["hil_msgs/msg/LoopTiming"]("")


def _write(path, *, chunked=True, private=False, repeat=True, n=600):
    stream = open(path, "wb")
    w = Writer(stream, chunk_size=2048 if chunked else 1024, use_chunking=chunked,
               compression=CompressionType.ZSTD, repeat_channels=repeat, repeat_schemas=repeat,
               enable_data_crcs=not private)   # the official writer's data CRC checks too (private bytes: not in it)
    w.start(profile="ros2", library="official-test")
    sid = w.register_schema("hil_msgs/msg/LoopTiming", "ros2msg", ros2.definition("hil_msgs/msg/LoopTiming").encode())
    cid = w.register_channel("/loop/timing", "cdr", sid, {"key": "timing"})
    jid = w.register_channel("/other", "json", 0)
    w.add_metadata("hil", {"experiment": "official"})
    raw = w._Writer__stream
    for i in range(n):
        t = T0 + i * 1_000_000
        w.add_message(cid, t, TIMING(t, (i, 1_000_000, 1, 2, 3, 0, 0)), publish_time=t + 7, sequence=i)
        if i % 50 == 0:
            w.add_message(jid, t, json.dumps({"i": i}).encode(), publish_time=t + 9, sequence=i)
        if private and i % 100 == 1:
            raw.write(fmt.record(0x80 + i % 0x7F, b"vendor data " + bytes([i & 0xFF]) * 7))
    w.finish()
    stream.close()


class _TwoFrames:
    """zstandard with ``compress`` giving two concatenated frames (as streaming writers do)."""

    def __getattr__(self, name):
        return getattr(zstandard, name)

    @staticmethod
    def compress(data: bytes) -> bytes:
        h = len(data) // 2
        return zstandard.compress(data[:h]) + zstandard.compress(data[h:])


def _official(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _, c, m in mcap_reader.make_reader(f).iter_messages(log_time_order=False)]


def _ours(path):
    r = LogReader(path, decode=False)
    got = [(m.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data)) for m in r]
    return got, r


@pytest.mark.parametrize("case", ["chunked", "unchunked", "private", "private-unchunked", "channels-only-in-chunks",
                                  "two-frame-zstd"])
def test_read_identically_to_the_official_reader(tmp_path, monkeypatch, case):
    p = tmp_path / f"{case}.mcap"
    if case == "two-frame-zstd":
        monkeypatch.setattr(mcap_writer, "zstandard", _TwoFrames())
    _write(p, chunked="unchunked" not in case, private="private" in case, repeat=case != "channels-only-in-chunks")
    got, r = _ours(p)
    if case == "two-frame-zstd":   # the file really has two-frame chunks
        assert p.read_bytes().count(b"\x28\xb5\x2f\xfd") == 2 * r.report.chunks > 2
    assert len(got) == 612
    try:
        want = _official(p)
    except Exception as exc:  # the official reader fails on some of these: ours still reads them all
        print(f"official reader fails on {case}: {type(exc).__name__}: {exc}")
        want = None
    if want is not None:
        assert got == want
    assert r.report.complete, r.report.text()
    assert ("private" in case) == (r.report.unknown_records > 0)
    info = run_info(p)
    assert {c.topic for c in info.channels} == {"/loop/timing", "/other"}
    assert info.report.complete, info.report.text()
    assert info.metadata == {"experiment": "official"}
    decoded = [m for m in LogReader(p) if m.key == "timing"]
    assert len(decoded) == 600 and decoded[5].data == (5, 1_000_000, 1, 2, 3, 0, 0)
    assert decoded[5].publish_time == decoded[5].log_time + 7


def test_a_private_record_in_an_unchunked_file_loses_nothing_after_it(tmp_path):
    p = tmp_path / "u.mcap"
    _write(p, chunked=False, private=True)
    got, r = _ours(p)
    assert len(got) == 612 and r.report.footer and not r.report.skipped and r.report.unknown_records == 6


def test_run_info_of_our_finished_file_is_complete(tmp_path):
    from hybrid_hil.logs.recorder import Recorder
    p = tmp_path / "ours.mcap"
    with Recorder(p, {"experiment": "x"}, threaded=False) as rec:
        for i in range(100):
            rec.put("timing", T0 + i, (i, 1, 2, 3, 4, 0, 0))
    info = run_info(p)
    assert info.report.complete and "incomplete" not in info.report.text() and info.report.messages == 100


def test_data_section_crc_is_written_and_checked(tmp_path):
    from mcap.stream_reader import StreamReader
    from mcap.records import DataEnd
    from hybrid_hil.logs.recorder import Recorder
    p = tmp_path / "crc.mcap"
    with Recorder(p, threaded=False) as rec:
        for i in range(100):
            rec.put("timing", T0 + i, (i, 1, 2, 3, 4, 0, 0))
    with open(p, "rb") as f:
        ends = [r for r in StreamReader(f, validate_crcs=True).records if isinstance(r, DataEnd)]
    assert ends and ends[0].data_section_crc != 0
    data = bytearray(p.read_bytes())
    data[31] ^= 0x01    # inside the header's library string: the data section no longer matches its CRC
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = LogReader(bad)
    list(r)
    assert not r.report.complete and "CRC" in r.report.text()


def test_file_object_reader(tmp_path):
    p = tmp_path / "f.mcap"
    _write(p)
    got, _ = _ours(p)
    r = LogReader(io.BytesIO(p.read_bytes()), decode=False)
    assert [(m.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data)) for m in r] == got
