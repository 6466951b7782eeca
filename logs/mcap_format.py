"""The MCAP file format, written once: magic, opcodes, record layouts; encoders and bounds-checked decoders.

MCAP (https://mcap.dev/spec, version 0): a file is ``MAGIC``, records, ``MAGIC``.
Every record is ``opcode (u8) | length (u64) | body``; strings are ``u32 length
| UTF-8``, byte arrays ``u32`` or ``u64 length | bytes``, maps ``u32 byte length
| entries``.  Opcodes 0x80-0xFF are reserved for private records, which a reader
skips like any record it does not know.  This module is the one place the
layouts live (as the mcap package's ``records.py``/``opcode.py``): the writer
(logs/writer.py) builds records with the ``*_record`` functions, the reader
(logs/reader.py) parses bodies with the ``parse_*`` functions.  It does no I/O.

Encoders produce exactly the bytes of the official Python writer (``mcap.records``)
for the same fields.  Decoders take a record *body* (the bytes after opcode and
length) and raise ``FormatError`` when a field runs past its record, never
anything else (a ``struct.error`` is turned into ``FormatError``).
"""
from __future__ import annotations

import struct
import zlib
from enum import IntEnum
from typing import Any, Iterable, Mapping

MAGIC = b"\x89MCAP0\r\n"


class Opcode(IntEnum):
    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


OPCODE_NAMES = {int(o): o.name.lower().replace("_", " ") for o in Opcode}
PRIVATE_MIN = 0x80
"""Opcodes 0x80-0xFF: private records (skipped by readers that do not know them)."""

RECORD_PREFIX = struct.Struct("<BQ")                # opcode, body length
PREFIX_SIZE = RECORD_PREFIX.size                    # 9
MESSAGE_PREFIX = struct.Struct("<BQHIQQ")           # opcode, length, channel id, sequence, log time, publish time
MESSAGE_FIXED = 2 + 4 + 8 + 8                       # a message body's fixed part before its data
MESSAGE_DATA_OFFSET = PREFIX_SIZE + MESSAGE_FIXED   # 31: data starts here in a message record
CHUNK_PREFIX = struct.Struct("<BQQQQI")             # opcode, length, start, end, uncompressed size, crc
CHUNK_FIELDS = struct.Struct("<QQQI")               # a chunk body's fixed part: start, end, uncompressed size, crc
CHUNK_FIXED = CHUNK_FIELDS.size                     # 28: the compression string follows
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_HH = struct.Struct("<HH")


class FormatError(Exception):
    """A record that does not parse (a field runs past its record, bad UTF-8, ...)."""


# -- encoding -------------------------------------------------------------------

def string(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def str_map(d: Mapping[str, str]) -> bytes:
    body = b"".join(string(k) + string(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def record(op: int, body: bytes) -> bytes:
    return RECORD_PREFIX.pack(op, len(body)) + body


def header_record(profile: str, library: str) -> bytes:
    return record(Opcode.HEADER, string(profile) + string(library))


def footer_fields(summary_start: int, summary_offset_start: int) -> bytes:
    """The footer's bytes up to (not including) its CRC: the summary CRC covers them too."""
    return struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)


def footer_record(summary_start: int, summary_offset_start: int, summary_crc: int) -> bytes:
    return footer_fields(summary_start, summary_offset_start) + _U32.pack(summary_crc)


def schema_record(sid: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(Opcode.SCHEMA, _U16.pack(sid) + string(name) + string(encoding) + _U32.pack(len(data)) + data)


def channel_record(cid: int, schema_id: int, topic: str, message_encoding: str,
                   metadata: Mapping[str, str]) -> bytes:
    return record(Opcode.CHANNEL, _HH.pack(cid, schema_id) + string(topic) + string(message_encoding)
                  + str_map(metadata))


def message_record(cid: int, seq: int, log_time: int, publish_time: int, data: bytes) -> bytes:
    return MESSAGE_PREFIX.pack(Opcode.MESSAGE, MESSAGE_FIXED + len(data), cid, seq, log_time, publish_time) + data


def chunk_record(start: int, end: int, records: bytes, compression: str, compressed: bytes) -> bytes:
    """A chunk holding ``records`` (uncompressed), stored as ``compressed`` with ``compression``."""
    comp = string(compression)
    body_len = CHUNK_FIXED + len(comp) + 8 + len(compressed)
    return b"".join((CHUNK_PREFIX.pack(Opcode.CHUNK, body_len, start, end, len(records), zlib.crc32(records)),
                     comp, _U64.pack(len(compressed)), compressed))


def message_index_record(cid: int, entries: list[int]) -> bytes:
    """``entries`` is flat: log_time, offset, log_time, offset, ..."""
    n = len(entries)
    return struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 6 + 8 * n, cid, 8 * n, *entries)


def chunk_index_record(start: int, end: int, chunk_start_offset: int, chunk_length: int,
                       message_index_offsets: Mapping[int, int], message_index_length: int, compression: str,
                       compressed_size: int, uncompressed_size: int) -> bytes:
    offs = b"".join(struct.pack("<HQ", cid, off) for cid, off in message_index_offsets.items())
    return record(Opcode.CHUNK_INDEX, struct.pack("<QQQQ", start, end, chunk_start_offset, chunk_length)
                  + _U32.pack(len(offs)) + offs + _U64.pack(message_index_length) + string(compression)
                  + struct.pack("<QQ", compressed_size, uncompressed_size))


def attachment_record(log_time: int, create_time: int, name: str, media_type: str, data: bytes) -> bytes:
    body = struct.pack("<QQ", log_time, create_time) + string(name) + string(media_type) + _U64.pack(len(data)) + data
    return record(Opcode.ATTACHMENT, body + _U32.pack(zlib.crc32(body)))


def attachment_index_record(offset: int, length: int, log_time: int, create_time: int, data_size: int,
                            name: str, media_type: str) -> bytes:
    return record(Opcode.ATTACHMENT_INDEX, struct.pack("<QQQQQ", offset, length, log_time, create_time, data_size)
                  + string(name) + string(media_type))


def statistics_record(message_count: int, schema_count: int, channel_count: int, attachment_count: int,
                      metadata_count: int, chunk_count: int, message_start_time: int, message_end_time: int,
                      channel_message_counts: Mapping[int, int]) -> bytes:
    counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in channel_message_counts.items())
    return record(Opcode.STATISTICS, struct.pack("<QHIIIIQQ", message_count, schema_count, channel_count,
                                                 attachment_count, metadata_count, chunk_count,
                                                 message_start_time, message_end_time)
                  + _U32.pack(len(counts)) + counts)


def metadata_record(name: str, metadata: Mapping[str, str]) -> bytes:
    return record(Opcode.METADATA, string(name) + str_map(metadata))


def metadata_index_record(offset: int, length: int, name: str) -> bytes:
    return record(Opcode.METADATA_INDEX, struct.pack("<QQ", offset, length) + string(name))


def summary_offset_record(group_opcode: int, group_start: int, group_length: int) -> bytes:
    return record(Opcode.SUMMARY_OFFSET, struct.pack("<BQQ", group_opcode, group_start, group_length))


def data_end_record(data_section_crc: int) -> bytes:
    return record(Opcode.DATA_END, _U32.pack(data_section_crc))


# -- decoding (record bodies) ---------------------------------------------------

def _need(buf: Any, end: int, what: str) -> None:
    if end > len(buf):
        raise FormatError(f"{what} runs past its record")


def parse_string(buf: Any, p: int, what: str = "string") -> tuple[str, int]:
    _need(buf, p + 4, what)
    n = _U32.unpack_from(buf, p)[0]
    p += 4
    _need(buf, p + n, what)
    try:
        return bytes(buf[p:p + n]).decode(), p + n
    except UnicodeDecodeError:
        raise FormatError(f"{what} is not UTF-8") from None


def parse_map(buf: Any, p: int, what: str = "map") -> tuple[dict[str, str], int]:
    _need(buf, p + 4, what)
    n = _U32.unpack_from(buf, p)[0]
    p += 4
    end = p + n
    _need(buf, end, what)
    out: dict[str, str] = {}
    while p < end:
        k, p = parse_string(buf, p, what)
        v, p = parse_string(buf, p, what)
        out[k] = v
    if p != end:
        raise FormatError(f"{what} entries overrun its length")
    return out, p


def _u(st: struct.Struct, buf: Any, p: int, what: str) -> tuple:
    _need(buf, p + st.size, what)
    return st.unpack_from(buf, p)


def parse_header(body: Any) -> tuple[str, str]:
    profile, p = parse_string(body, 0, "header profile")
    library, _ = parse_string(body, p, "header library")
    return profile, library


def parse_schema(body: Any) -> tuple[int, str, str, bytes]:
    (sid,) = _u(_U16, body, 0, "schema id")
    name, p = parse_string(body, 2, "schema name")
    enc, p = parse_string(body, p, "schema encoding")
    (n,) = _u(_U32, body, p, "schema data length")
    _need(body, p + 4 + n, "schema data")
    return sid, name, enc, bytes(body[p + 4:p + 4 + n])


def parse_channel(body: Any) -> tuple[int, int, str, str, dict[str, str]]:
    cid, sid = _u(_HH, body, 0, "channel ids")
    topic, p = parse_string(body, 4, "channel topic")
    enc, p = parse_string(body, p, "channel message encoding")
    meta, p = parse_map(body, p, "channel metadata")
    return cid, sid, topic, enc, meta


def parse_chunk(body: Any) -> tuple[int, int, int, int, str, Any]:
    """(start, end, uncompressed size, uncompressed crc, compression, compressed records view)."""
    start, end, usize, crc = _u(CHUNK_FIELDS, body, 0, "chunk header")
    comp, p = parse_string(body, CHUNK_FIXED, "chunk compression")
    (n,) = _u(_U64, body, p, "chunk data length")
    p += 8
    _need(body, p + n, "chunk data")
    return start, end, usize, crc, comp, body[p:p + n]


def parse_attachment(body: Any) -> tuple[int, int, str, str, bytes, int, int]:
    """(log time, create time, name, media type, data, stored crc, computed crc)."""
    log_time, create_time = _u(struct.Struct("<QQ"), body, 0, "attachment times")
    name, p = parse_string(body, 16, "attachment name")
    mt, p = parse_string(body, p, "attachment media type")
    (n,) = _u(_U64, body, p, "attachment data length")
    p += 8
    _need(body, p + n + 4, "attachment data")
    data = bytes(body[p:p + n])
    crc = _U32.unpack_from(body, p + n)[0]
    return log_time, create_time, name, mt, data, crc, zlib.crc32(body[:p + n])


def parse_metadata(body: Any) -> tuple[str, dict[str, str]]:
    name, p = parse_string(body, 0, "metadata name")
    data, _ = parse_map(body, p, "metadata map")
    return name, data


def parse_statistics(body: Any) -> int:
    """The message count."""
    return _u(_U64, body, 0, "statistics")[0]


def parse_statistics_full(body: Any) -> tuple[int, int, int, int, int, int, int, int, dict[int, int]]:
    """(message count, schema count, channel count, attachment count, metadata count, chunk count,
    message start time, message end time, channel message counts)."""
    st = struct.Struct("<QHIIIIQQ")
    fields = _u(st, body, 0, "statistics")
    (n,) = _u(_U32, body, st.size, "statistics channel counts")
    p = st.size + 4
    _need(body, p + n, "statistics channel counts")
    counts: dict[int, int] = {}
    for q in range(p, p + n - n % 10, 10):
        cid, c = struct.unpack_from("<HQ", body, q)
        counts[cid] = c
    return (*fields, counts)


def parse_data_end(body: Any) -> int:
    return _u(_U32, body, 0, "data end")[0]


def parse_footer(body: Any) -> tuple[int, int, int]:
    return _u(struct.Struct("<QQI"), body, 0, "footer")


def iter_records(buf: Any, start: int = 0, end: int | None = None) -> Iterable[tuple[int, int, int]]:
    """(opcode, body start, body end) of each record in ``buf[start:end]``; FormatError on an overrun."""
    n = len(buf) if end is None else end
    p = start
    while p + PREFIX_SIZE <= n:
        op, length = RECORD_PREFIX.unpack_from(buf, p)
        e = p + PREFIX_SIZE + length
        if e > n:
            raise FormatError("record runs past the end of its chunk")
        yield op, p + PREFIX_SIZE, e
        p = e
    if p != n:
        raise FormatError("trailing bytes at the end of a chunk")
