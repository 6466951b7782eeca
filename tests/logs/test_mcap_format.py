"""logs/mcap_format.py: every encoder gives the official writer's bytes (mcap.records), every decoder inverts it
and raises only FormatError on truncated bodies (hypothesis)."""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hil.logs import mcap_format as fmt

records = pytest.importorskip("mcap.records")
from mcap.data_stream import RecordBuilder  # noqa: E402

u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFF_FFFF)
u64 = st.integers(0, 2**64 - 1)
text = st.text(max_size=20)
blob = st.binary(max_size=64)
smap = st.dictionaries(text, text, max_size=4)


def official(rec) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return bytes(b.end())


@settings(max_examples=60, deadline=None)
@given(text, text)
def test_header(profile, library):
    assert fmt.header_record(profile, library) == official(records.Header(profile=profile, library=library))
    assert fmt.parse_header(fmt.header_record(profile, library)[9:]) == (profile, library)


@settings(max_examples=60, deadline=None)
@given(u16, text, text, blob)
def test_schema(sid, name, enc, data):
    mine = fmt.schema_record(sid, name, enc, data)
    assert mine == official(records.Schema(id=sid, name=name, encoding=enc, data=data))
    assert fmt.parse_schema(mine[9:]) == (sid, name, enc, data)


@settings(max_examples=60, deadline=None)
@given(u16, u16, text, text, smap)
def test_channel(cid, sid, topic, enc, meta):
    mine = fmt.channel_record(cid, sid, topic, enc, meta)
    assert mine == official(records.Channel(id=cid, topic=topic, message_encoding=enc, metadata=meta, schema_id=sid))
    assert fmt.parse_channel(mine[9:]) == (cid, sid, topic, enc, meta)


@settings(max_examples=60, deadline=None)
@given(u16, u32, u64, u64, blob)
def test_message(cid, seq, lt, pt, data):
    assert fmt.message_record(cid, seq, lt, pt, data) == official(records.Message(
        channel_id=cid, sequence=seq, log_time=lt, publish_time=pt, data=data))


@settings(max_examples=40, deadline=None)
@given(u64, u64, text, text, blob)
def test_attachment(lt, ct, name, mt, data):
    mine = fmt.attachment_record(lt, ct, name, mt, data)
    assert mine == official(records.Attachment(log_time=lt, create_time=ct, name=name, media_type=mt, data=data))
    got = fmt.parse_attachment(mine[9:])
    assert got[:5] == (lt, ct, name, mt, data) and got[5] == got[6]


@settings(max_examples=40, deadline=None)
@given(text, smap)
def test_metadata(name, meta):
    mine = fmt.metadata_record(name, meta)
    assert mine == official(records.Metadata(name=name, metadata=meta))
    assert fmt.parse_metadata(mine[9:]) == (name, meta)


@settings(max_examples=40, deadline=None)
@given(u64, u64, u64, u64, st.dictionaries(u16, u64, max_size=5), u64, text, u64, u64)
def test_chunk_index(a, b, c, d, offs, mil, comp, cs, us):
    assert fmt.chunk_index_record(a, b, c, d, offs, mil, comp, cs, us) == official(records.ChunkIndex(
        message_start_time=a, message_end_time=b, chunk_start_offset=c, chunk_length=d,
        message_index_offsets=offs, message_index_length=mil, compression=comp, compressed_size=cs,
        uncompressed_size=us))


@settings(max_examples=40, deadline=None)
@given(st.lists(u64, max_size=5), u16, u32, u32, u32, u32, u64, u64, st.dictionaries(u16, u64, max_size=5))
def test_statistics_and_indexes(_, sc, cc, ac, mc, chc, st_, et, counts):
    n = sum(counts.values()) % 2**64
    assert fmt.statistics_record(n, sc, cc, ac, mc, chc, st_, et, counts) == official(records.Statistics(
        message_count=n, schema_count=sc, channel_count=cc, attachment_count=ac, metadata_count=mc,
        chunk_count=chc, message_start_time=st_, message_end_time=et, channel_message_counts=counts))
    assert fmt.parse_statistics(fmt.statistics_record(n, sc, cc, ac, mc, chc, st_, et, counts)[9:]) == n
    assert fmt.metadata_index_record(st_, et, "x") == official(records.MetadataIndex(offset=st_, length=et, name="x"))
    assert fmt.attachment_index_record(st_, et, 1, 2, 3, "n", "m") == official(records.AttachmentIndex(
        offset=st_, length=et, log_time=1, create_time=2, data_size=3, name="n", media_type="m"))
    assert fmt.summary_offset_record(3, st_, et) == official(records.SummaryOffset(group_opcode=3, group_start=st_,
                                                                                   group_length=et))
    assert fmt.data_end_record(cc) == official(records.DataEnd(data_section_crc=cc))
    assert fmt.footer_record(st_, et, cc) == official(records.Footer(summary_start=st_, summary_offset_start=et,
                                                                     summary_crc=cc))


@settings(max_examples=40, deadline=None)
@given(st.lists(u64, max_size=6).map(lambda v: v[: len(v) // 2 * 2]), u16)
def test_message_index(entries, cid):
    pairs = [(entries[i], entries[i + 1]) for i in range(0, len(entries), 2)]
    assert fmt.message_index_record(cid, entries) == official(records.MessageIndex(channel_id=cid, records=pairs))


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["schema", "channel", "attachment", "metadata", "header", "chunk"]), st.data())
def test_truncated_bodies_raise_format_error_only(kind, data):
    full = {"schema": fmt.schema_record(1, "n", "e", b"abc"),
            "channel": fmt.channel_record(1, 1, "/t", "cdr", {"k": "v"}),
            "attachment": fmt.attachment_record(1, 2, "a", "m", b"xyz"),
            "metadata": fmt.metadata_record("m", {"a": "b"}),
            "header": fmt.header_record("p", "l"),
            "chunk": fmt.chunk_record(1, 2, b"records", "", b"records")}[kind][9:]
    cut = data.draw(st.integers(0, len(full) - 1))
    parse = {"schema": fmt.parse_schema, "channel": fmt.parse_channel, "attachment": fmt.parse_attachment,
             "metadata": fmt.parse_metadata, "header": fmt.parse_header, "chunk": fmt.parse_chunk}[kind]
    with pytest.raises(fmt.FormatError):
        parse(full[:cut])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.lists(st.tuples(st.integers(1, 5), st.binary(max_size=300)), min_size=1, max_size=6),
                          u64), min_size=1, max_size=60))
def test_packed_records_make_the_file_add_message_makes(entries):
    """McapFile.add_record / add_records (the recorder's packed path) against add_message per message:
    the same bytes, chunks closing after the same record (1 KiB chunks: many close inside a group)."""
    import io

    from hybrid_hil.logs.writer import McapFile

    class Kept(io.BytesIO):
        def close(self):
            if not self.closed:
                out.append(self.getvalue())
            super().close()
    out: list[bytes] = []
    for packed in (False, True):
        f = McapFile(Kept(), "test", chunk_size=1024, flush_interval_s=1e9)
        sid = f.add_schema("s", "x", b"")
        assert [f.add_channel(f"/t{c}", "cdr", sid, {}) for c in range(1, 6)] == [1, 2, 3, 4, 5]
        seq: dict[int, int] = {}
        for msgs, t in entries:
            recs = []
            for cid, data in msgs:
                s = seq[cid] = seq.get(cid, -1) + 1
                if packed:
                    recs.append((cid, fmt.message_record(cid, s, t, t, data)))
                else:
                    f.add_message(cid, s, t, data)
            if len(recs) == 1:
                f.add_record(recs[0][0], t, recs[0][1])
            elif recs:
                starts = tuple(sum(len(r) for _, r in recs[:i]) for i in range(len(recs)))
                f.add_records(b"".join(r for _, r in recs), t, tuple(c for c, _ in recs), starts)
        f.finish()
    assert out[0] == out[1]
