"""Reading recordings back, robust to truncated and corrupt files.

mcap's indexed reader needs the summary at the end of the file, which a
killed run never wrote, and its stream reader raises on the first cut or
damaged record.  This reader walks the file in order itself: every record
that is complete and sound is used; a chunk whose CRC or decompression fails
is skipped and counted; after damage it resynchronises on the next chunk; and
at the end ``report`` says what was lost (bytes after the last complete
record, skipped regions, whether the footer was there).  It never raises on a
bad file (only ``OSError`` if the file cannot be opened at all).

Messages are decoded with our struct decoders (logs/ros2.py) into the same
plain tuples the runtime recorded (layouts in logs/topics.py).
"""
from __future__ import annotations

import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator, NamedTuple

import zstandard

from hybrid_hil.logs import ros2
from hybrid_hil.logs.topics import ATTACHMENT_CALIBRATION, ATTACHMENT_CONFIG, METADATA_NAME, TOPIC_BY_NAME

MAGIC = b"\x89MCAP0\r\n"
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<BQHIQQ")
_CHUNK = struct.Struct("<QQQI")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK_MARKERS = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4", b"\x00\x00\x00\x00")
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_ATTACHMENT, _OP_STATISTICS, _OP_METADATA, _OP_DATA_END = 9, 11, 12, 15


class LogMessage(NamedTuple):
    topic: str
    log_time: int
    """ns, the time the runtime gave ``Recorder.put`` (also the header stamp)."""
    data: Any
    """The decoded payload tuple (logs/topics.py), or the raw CDR bytes if the type is not ours."""
    key: str | None
    """Our topic key (logs/topics.py) or None for a foreign topic."""
    msg_type: str
    sequence: int


@dataclass
class ChannelInfo:
    id: int
    topic: str
    msg_type: str
    message_encoding: str
    metadata: dict[str, str]
    key: str | None


@dataclass
class ReadReport:
    """What reading a file found and what it lost."""

    path: str
    file_size: int = 0
    valid_magic: bool = False
    header: bool = False
    footer: bool = False
    """The footer and closing magic were found: the writer finished the file."""
    data_end: bool = False
    clean_close: bool = False
    """The recorder's closing ``hil.close`` metadata record was found."""
    good_until: int = 0
    """Offset just after the last complete, sound record."""
    lost_tail_bytes: int = 0
    """Bytes after the last complete record (a cut file: the unfinished chunk)."""
    skipped: list[tuple[int, int, str]] = field(default_factory=list)
    """(start, end, reason) of regions skipped inside the file (corruption)."""
    chunks: int = 0
    corrupt_chunks: int = 0
    messages: int = 0
    undecodable: int = 0
    orphans: int = 0
    """Messages on a channel whose channel record was lost."""
    first_time: int | None = None
    last_time: int | None = None
    expected_messages: int | None = None
    """Message count from the summary's statistics, if the file has one."""
    problems: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Nothing lost: finished file, no damage, every message decoded."""
        return (self.footer and not self.skipped and not self.corrupt_chunks and not self.undecodable
                and not self.orphans and not self.lost_tail_bytes
                and (self.expected_messages is None or self.expected_messages == self.messages))

    @property
    def lost_bytes(self) -> int:
        return self.lost_tail_bytes + sum(e - s for s, e, _ in self.skipped)

    def text(self) -> str:
        """A short human summary, one fact a line."""
        lines = [f"{self.path}: {self.file_size} bytes, {self.messages} messages in {self.chunks} chunks"]
        if self.first_time is not None and self.last_time is not None:
            lines.append(f"  time span {(self.last_time - self.first_time) / 1e9:.3f} s")
        if self.complete:
            lines.append("  complete (footer present, nothing lost)")
            return "\n".join(lines)
        if not self.valid_magic:
            lines.append("  not an MCAP file (bad or missing magic): nothing readable")
        if not self.footer:
            lines.append("  no footer: the recording did not finish (killed or cut); read every complete chunk")
        if self.lost_tail_bytes:
            lines.append(f"  lost {self.lost_tail_bytes} bytes after offset {self.good_until} (incomplete record)")
        for s, e, why in self.skipped:
            lines.append(f"  skipped {e - s} bytes at {s}..{e}: {why}")
        if self.corrupt_chunks:
            lines.append(f"  {self.corrupt_chunks} corrupt chunk(s) skipped")
        if self.undecodable:
            lines.append(f"  {self.undecodable} message(s) could not be decoded")
        if self.orphans:
            lines.append(f"  {self.orphans} message(s) on channels whose definition was lost")
        if self.expected_messages is not None and self.expected_messages != self.messages:
            lines.append(f"  summary says {self.expected_messages} messages, read {self.messages}")
        lines.extend(f"  {p}" for p in self.problems)
        return "\n".join(lines)


class _Bad(Exception):
    """A record that does not parse."""


def _string(buf: Any, p: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, p)[0]
    p += 4
    if p + n > len(buf):
        raise _Bad("string runs past its record")
    return bytes(buf[p:p + n]).decode(), p + n


def _map(buf: Any, p: int) -> tuple[dict[str, str], int]:
    n = _U32.unpack_from(buf, p)[0]
    p += 4
    end = p + n
    if end > len(buf):
        raise _Bad("map runs past its record")
    out: dict[str, str] = {}
    while p < end:
        k, p = _string(buf, p)
        v, p = _string(buf, p)
        out[k] = v
    return out, p


class LogReader:
    """Reads an MCAP recording in file order; iterate it for ``LogMessage``s.

    ``topics`` restricts to topic names or keys.  ``decode=False`` yields raw
    CDR bytes.  After iterating, ``report``, ``metadata`` (name -> dict),
    ``attachments`` (name -> bytes) and ``channels`` are filled in.
    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[str] | None = None, decode: bool = True,
                 validate_crc: bool = True) -> None:
        self.path = os.fspath(path)
        self._want = None if topics is None else set(topics)
        self.decode = decode
        self.validate_crc = validate_crc
        self.report = ReadReport(self.path)
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.attachment_types: dict[str, str] = {}
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self.profile = ""
        self.library = ""
        self._decoders: dict[int, Any] = {}
        self._wanted: dict[int, bool] = {}
        self._dctx = zstandard.ZstdDecompressor()

    def __iter__(self) -> Iterator[LogMessage]:
        return self._scan(skip_chunks=False)

    def messages(self) -> Iterator[LogMessage]:
        return self._scan(skip_chunks=False)

    def scan_info(self) -> "LogReader":
        """Read only metadata, attachments, schemas and channels (chunks are skipped, not decompressed)."""
        for _ in self._scan(skip_chunks=True):
            pass
        return self

    # -- records -----------------------------------------------------------
    def _on_schema(self, body: Any) -> None:
        sid = _U16.unpack_from(body, 0)[0]
        name, p = _string(body, 2)
        enc, p = _string(body, p)
        n = _U32.unpack_from(body, p)[0]
        data = bytes(body[p + 4:p + 4 + n])
        if len(data) != n:
            raise _Bad("schema data runs past its record")
        self.schemas[sid] = (name, enc, data)

    def _on_channel(self, body: Any) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, p = _string(body, 4)
        enc, p = _string(body, p)
        meta, p = _map(body, p)
        msg_type = self.schemas.get(sid, ("", "", b""))[0]
        known = TOPIC_BY_NAME.get(topic)
        key = meta.get("key") or (known.key if known is not None and known.msg_type == msg_type else None)
        self.channels[cid] = ChannelInfo(cid, topic, msg_type, enc, meta, key)
        dec = ros2.DECODERS.get(msg_type) if (self.decode and enc == "cdr") else None
        self._decoders[cid] = dec
        want = self._want
        self._wanted[cid] = want is None or topic in want or (key is not None and key in want)

    def _on_attachment(self, body: Any) -> None:
        p = 16
        name, p = _string(body, p)
        mt, p = _string(body, p)
        n = _U64.unpack_from(body, p)[0]
        p += 8
        data = bytes(body[p:p + n])
        if len(data) != n:
            raise _Bad("attachment data runs past its record")
        crc = _U32.unpack_from(body, p + n)[0]
        if self.validate_crc and crc and zlib.crc32(body[:p + n]) != crc:
            raise _Bad(f"attachment {name!r} fails its CRC")
        self.attachments[name] = data
        self.attachment_types[name] = mt

    def _on_metadata(self, body: Any) -> None:
        name, p = _string(body, 0)
        data, _ = _map(body, p)
        self.metadata[name] = data
        if name == METADATA_NAME + ".close":
            self.report.clean_close = True

    def _chunk_records(self, body: Any) -> bytes:
        start, end, usize, crc = _CHUNK.unpack_from(body, 0)
        comp, p = _string(body, 28)
        n = _U64.unpack_from(body, p)[0]
        p += 8
        raw = body[p:p + n]
        if len(raw) != n:
            raise _Bad("chunk data runs past its record")
        try:
            if comp == "zstd":
                records = self._dctx.decompress(raw, max_output_size=usize)
            elif comp == "":
                records = bytes(raw)
            elif comp == "lz4":
                try:
                    import lz4.frame  # type: ignore
                except ImportError:
                    raise _Bad("lz4 chunk and the lz4 package is not installed") from None
                records = lz4.frame.decompress(bytes(raw))
            else:
                raise _Bad(f"unknown chunk compression {comp!r}")
        except zstandard.ZstdError as exc:
            raise _Bad(f"chunk does not decompress: {exc}") from None
        if len(records) != usize:
            raise _Bad(f"chunk decompresses to {len(records)} bytes, header says {usize}")
        if self.validate_crc and crc and zlib.crc32(records) != crc:
            raise _Bad("chunk fails its CRC")
        return records

    def _message(self, cid: int, seq: int, t: int, data: bytes) -> LogMessage | None:
        ch = self.channels.get(cid)
        rep = self.report
        if ch is None:
            rep.orphans += 1
            return None
        if not self._wanted[cid]:
            return None
        dec = self._decoders[cid]
        if dec is not None:
            try:
                payload: Any = dec(data)
            except ros2.DecodeError:
                rep.undecodable += 1
                return None
        else:
            payload = data
        rep.messages += 1
        if rep.first_time is None or t < rep.first_time:
            rep.first_time = t
        if rep.last_time is None or t > rep.last_time:
            rep.last_time = t
        return LogMessage(ch.topic, t, payload, ch.key, ch.msg_type, seq)

    def _inner(self, records: bytes) -> Iterator[LogMessage]:
        p = 0
        n = len(records)
        unpack_msg = _MSG.unpack_from
        message = self._message
        while p + 9 <= n:
            op, length = _REC.unpack_from(records, p)
            end = p + 9 + length
            if end > n:
                raise _Bad("record runs past the end of its chunk")
            if op == _OP_MESSAGE:
                _, _, cid, seq, t, _pub = unpack_msg(records, p)
                m = message(cid, seq, t, records[p + 31:end])
                if m is not None:
                    yield m
            elif op == _OP_SCHEMA:
                self._on_schema(memoryview(records)[p + 9:end])
            elif op == _OP_CHANNEL:
                self._on_channel(memoryview(records)[p + 9:end])
            p = end
        if p != n:
            raise _Bad("trailing bytes at the end of a chunk")

    def _resync(self, buf: Any, start: int) -> int | None:
        """Offset of the first sound chunk record at or after ``start`` (CRC checked), or None."""
        n = len(buf)
        found: list[int] = []
        for marker in _CHUNK_MARKERS[:2]:
            i = buf.find(marker, start + 37)
            while i >= 0:
                cand = i - 37
                if buf[cand] == _OP_CHUNK:
                    length = _U64.unpack_from(buf, cand + 1)[0]
                    if cand + 9 + length <= n:
                        view = memoryview(buf)[cand + 9:cand + 9 + length]
                        try:
                            self._chunk_records(view)
                            found.append(cand)
                            break
                        except (_Bad, struct.error, ValueError, UnicodeDecodeError):
                            pass
                        finally:
                            view.release()
                i = buf.find(marker, i + 1)
        return min(found) if found else None

    # -- the scan ----------------------------------------------------------
    def _scan(self, skip_chunks: bool) -> Iterator[LogMessage]:
        rep = self.report = ReadReport(self.path)
        with open(self.path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            rep.file_size = size
            if size == 0:
                rep.problems.append("empty file")
                return
            mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                yield from self._walk(mm, size, skip_chunks)
            finally:
                mm.close()

    def _walk(self, buf: Any, n: int, skip_chunks: bool) -> Iterator[LogMessage]:
        rep = self.report
        if n < 8 or buf[:8] != MAGIC:
            rep.lost_tail_bytes = n
            return
        rep.valid_magic = True
        pos = 8
        rep.good_until = pos
        while pos < n:
            if n - pos < 9:
                break
            op, length = _REC.unpack_from(buf, pos)
            end = pos + 9 + length
            if not 1 <= op <= 0x0F or end > n:
                # A cut record at the end, or garbage: look for a later sound chunk.
                nxt = self._resync(buf, pos + 1)
                if nxt is None:
                    break
                rep.skipped.append((pos, nxt, "unreadable record header" if end <= n or not 1 <= op <= 0x0F
                                    else "record longer than the rest of the file"))
                pos = nxt
                continue
            body = memoryview(buf)[pos + 9:end]
            try:
                if op == _OP_CHUNK:
                    rep.chunks += 1
                    if not skip_chunks:
                        try:
                            records = self._chunk_records(body)
                        finally:
                            body.release()
                        yield from self._inner(records)
                elif op == _OP_MESSAGE:
                    _, _, cid, seq, t, _pub = _MSG.unpack_from(buf, pos)
                    m = None if skip_chunks else self._message(cid, seq, t, bytes(buf[pos + 31:end]))
                    if m is not None:
                        yield m
                elif op == _OP_SCHEMA:
                    self._on_schema(body)
                elif op == _OP_CHANNEL:
                    self._on_channel(body)
                elif op == _OP_METADATA:
                    self._on_metadata(body)
                elif op == _OP_ATTACHMENT:
                    self._on_attachment(body)
                elif op == _OP_HEADER:
                    self.profile, p = _string(body, 0)
                    self.library, _ = _string(body, p)
                    rep.header = True
                elif op == _OP_STATISTICS:
                    rep.expected_messages = _U64.unpack_from(body, 0)[0]
                elif op == _OP_DATA_END:
                    rep.data_end = True
                elif op == _OP_FOOTER:
                    if buf[end:end + 8] == MAGIC:
                        rep.footer = True
                        end += 8
                    else:
                        rep.problems.append("footer without the closing magic")
            except (_Bad, struct.error, ValueError, UnicodeDecodeError) as exc:
                if op == _OP_CHUNK:
                    rep.corrupt_chunks += 1
                # its length may be damaged too: go on at the next sound chunk if there is one
                body.release()
                nxt = self._resync(buf, pos + 1)
                nxt = end if nxt is None or nxt > end else nxt
                rep.skipped.append((pos, nxt, f"{_OPNAMES.get(op, op)} record: {exc}"))
                pos = nxt
                continue
            finally:
                body.release()
            pos = end
            rep.good_until = pos
            if rep.footer:
                break
        if pos < n and not rep.footer:
            rep.lost_tail_bytes = n - pos
        elif rep.footer and pos < n:
            rep.problems.append(f"{n - pos} bytes after the footer ignored")
        if skip_chunks:
            rep.messages = 0


_OPNAMES = {1: "header", 2: "footer", 3: "schema", 4: "channel", 5: "message", 6: "chunk", 7: "message index",
            8: "chunk index", 9: "attachment", 10: "attachment index", 11: "statistics", 12: "metadata",
            13: "metadata index", 14: "summary offset", 15: "data end"}


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None,
                  decode: bool = True) -> Iterator[LogMessage]:
    """Every readable message in file order; the generator's return value is the ``ReadReport``."""
    r = LogReader(path, topics=topics, decode=decode)
    yield from r
    return r.report


@dataclass
class RunInfo:
    """The self-description of a recording (see recorder.run_description)."""

    metadata: dict[str, str]
    all_metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    channels: list[ChannelInfo]
    report: ReadReport

    @property
    def version(self) -> str | None:
        return self.metadata.get("version")

    @property
    def git_commit(self) -> str | None:
        return self.metadata.get("git_commit")

    @property
    def config_yaml(self) -> str | None:
        b = self.attachments.get(ATTACHMENT_CONFIG)
        return None if b is None else b.decode(errors="replace")

    @property
    def calibration(self) -> bytes | None:
        return self.attachments.get(ATTACHMENT_CALIBRATION)

    @property
    def closing(self) -> dict[str, str] | None:
        """The recorder's closing counters (written, dropped, ...), None if it never closed."""
        return self.all_metadata.get(METADATA_NAME + ".close")


def run_info(path: str | os.PathLike) -> RunInfo:
    """Metadata, attachments and channels of a recording, without decompressing its chunks."""
    r = LogReader(path).scan_info()
    return RunInfo(r.metadata.get(METADATA_NAME, {}), r.metadata, r.attachments, list(r.channels.values()),
                   r.report)


def read_log(path: str | os.PathLike, topics: Iterable[str] | None = None) -> tuple[dict[str, list[LogMessage]], LogReader]:
    """All messages grouped by topic key (or topic name for foreign topics), and the reader (report, metadata)."""
    r = LogReader(path, topics=topics)
    out: dict[str, list[LogMessage]] = {}
    for m in r:
        out.setdefault(m.key or m.topic, []).append(m)
    return out, r


def as_dict(msg_type: str, payload: Any) -> dict[str, Any]:
    """A decoded payload tuple as {field: value}, field names from logs/topics.FIELDS (units dropped)."""
    from hybrid_hil.logs.topics import FIELDS
    names = FIELDS.get(msg_type)
    if names is None:
        raise ValueError(f"msg_type: no field names for {msg_type!r}")
    if msg_type == "hil_msgs/msg/GaugeCounts":
        return {"counts": tuple(payload)}
    if msg_type == "diagnostic_msgs/msg/DiagnosticArray":
        return {"status": payload}
    return {n.split(" [", 1)[0]: v for n, v in zip(names, payload)}
