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

import io
import mmap
import operator
import os
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, BinaryIO, Iterable, Iterator, NamedTuple

import numpy as np
import zstandard

from hybrid_hil.logs import mcap_format as fmt
from hybrid_hil.logs import ros2
from hybrid_hil.logs.mcap_format import MAGIC, FormatError, Opcode
from hybrid_hil.logs.topics import ATTACHMENT_CALIBRATION, ATTACHMENT_CONFIG, METADATA_NAME, TOPIC_BY_NAME, TOPICS

_REC = fmt.RECORD_PREFIX
_MSG = fmt.MESSAGE_PREFIX
_DATA = fmt.MESSAGE_DATA_OFFSET
_U64 = struct.Struct("<Q")
_CHUNK_MARKERS = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4", b"\x00\x00\x00\x00")
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL = Opcode.HEADER, Opcode.FOOTER, Opcode.SCHEMA, Opcode.CHANNEL
_OP_MESSAGE, _OP_CHUNK, _OP_ATTACHMENT = Opcode.MESSAGE, Opcode.CHUNK, Opcode.ATTACHMENT
_OP_STATISTICS, _OP_METADATA, _OP_DATA_END = Opcode.STATISTICS, Opcode.METADATA, Opcode.DATA_END
MAX_CHUNK_BYTES = 1 << 30
"""A chunk that claims to decompress to more than this is damage (bounded memory)."""
_READ_PIECE = 1 << 20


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
    publish_time: int = 0
    """ns, the message's publish time (our recorder writes the log time)."""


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
    unknown_records: int = 0
    """Private (0x80-0xFF) or unknown records skipped, as the MCAP spec asks."""
    first_time: int | None = None
    last_time: int | None = None
    expected_messages: int | None = None
    """Message count from the summary's statistics, if the file has one."""
    filtered: bool = False
    """Only some topics were read (the summary's count is then not comparable)."""
    scanned: bool = False
    """Chunks were not decompressed (``scan_info``): ``messages`` is the summary's count."""
    recorder_dropped: int = 0
    """Messages the recorder itself dropped during the run (its ``hil.close`` counters or overflow events)."""
    recorder_encode_errors: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Nothing lost: finished file, no damage, every message decoded, nothing dropped while recording."""
        return (self.footer and not self.skipped and not self.corrupt_chunks and not self.undecodable
                and not self.orphans and not self.lost_tail_bytes and not self.problems
                and not self.recorder_dropped and not self.recorder_encode_errors
                and (self.expected_messages is None or self.filtered or self.scanned
                     or self.expected_messages == self.messages))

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
            if self.unknown_records:
                lines.append(f"  {self.unknown_records} private/unknown record(s) skipped (MCAP spec)")
            return "\n".join(lines)
        if not self.valid_magic:
            lines.append("  not an MCAP file (bad or missing magic): nothing readable")
        if not self.footer:
            lines.append("  no footer: the recording did not finish (killed or cut); read every complete chunk")
        if self.recorder_dropped:
            lines.append(f"  INCOMPLETE: the recorder dropped {self.recorder_dropped} message(s) during the run "
                         "(queue overflow or write failure); they are not in the file")
        if self.recorder_encode_errors:
            lines.append(f"  the recorder could not encode {self.recorder_encode_errors} message(s)")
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
        if self.unknown_records:
            lines.append(f"  {self.unknown_records} private/unknown record(s) skipped (MCAP spec)")
        if (self.expected_messages is not None and not self.filtered and not self.scanned
                and self.expected_messages != self.messages):
            lines.append(f"  summary says {self.expected_messages} messages, read {self.messages}")
        lines.extend(f"  {p}" for p in self.problems)
        return "\n".join(lines)


_Bad = FormatError


def _open_buffer(source: Any) -> tuple[Any, int, Any]:
    """(buffer, size, closer) for a path or a binary file object: an mmap where the file has one."""
    if isinstance(source, (str, os.PathLike)):
        fh = open(source, "rb")
        owned = True
    else:
        fh = source
        owned = False
    try:
        fileno = fh.fileno()
        size = os.fstat(fileno).st_size
        base = fh.tell() if not owned else 0
        if base == 0 and size > 0:
            mm = mmap.mmap(fileno, 0, access=mmap.ACCESS_READ)

            def close_mm() -> None:
                mm.close()
                if owned:
                    fh.close()
            return mm, size, close_mm
    except (AttributeError, OSError, io.UnsupportedOperation, ValueError):
        pass
    data = fh.read()
    if isinstance(data, str):
        if owned:
            fh.close()
        raise ValueError("file: an MCAP file must be opened in binary mode ('rb')")
    if owned:
        fh.close()
    return data, len(data), (lambda: None)


class LogReader:
    """Reads an MCAP recording in file order; iterate it for ``LogMessage``s.

    ``path``: a path or a binary file object (read from where it stands).
    ``topics`` restricts to topic names or keys.  ``decode=False`` yields raw
    CDR bytes.  After iterating, ``report``, ``metadata`` (name -> dict),
    ``attachments`` (name -> bytes) and ``channels`` are filled in.
    """

    def __init__(self, path: str | os.PathLike | BinaryIO, topics: Iterable[str] | None = None,
                 decode: bool = True, validate_crc: bool = True, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> None:
        self._source = path
        self.path = os.fspath(path) if isinstance(path, (str, os.PathLike)) else str(getattr(path, "name", "<file>"))
        self._want = None if topics is None else set(topics)
        self.decode = decode
        self.validate_crc = validate_crc
        self.max_chunk_bytes = max_chunk_bytes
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
        self._data_end_at = -1
        self._data_crc = 0
        self._event_drops = 0
        self._event_cids: set[int] = set()
        self._collecting: dict[str, list] | None = None
        self._columns: Any = None
        self._slots: dict[int, Any] = {}
        self.group_types: dict[str, tuple[str, str]] = {}

    def __iter__(self) -> Iterator[LogMessage]:
        return self._scan(skip_chunks=False)

    def messages(self) -> Iterator[LogMessage]:
        return self._scan(skip_chunks=False)

    def collect(self) -> dict[str, list[tuple[int, Any]]]:
        """Every readable message, grouped by topic key (or topic name for a foreign topic), in file
        order: ``{key: [(log_time, payload), ...]}``; ``report`` and the rest as iterating fills
        them.  The bulk path of ``hil replay`` (no ``LogMessage`` per message); ``group_types``
        gives each key's (msg_type, topic)."""
        groups: dict[str, list] = {}
        self._collecting = groups
        self._slots = {}
        self.group_types = {}
        try:
            for m in self._scan(skip_chunks=False):   # messages outside chunks (rare) come here
                k = m.key or m.topic
                groups.setdefault(k, []).append((m.log_time, m.data))
                self.group_types[k] = (m.msg_type, m.topic)
        finally:
            self._collecting = None
        for k in [k for k, v in groups.items() if not v]:   # a channel whose every message was undecodable
            del groups[k]
            self.group_types.pop(k, None)
        rep = self.report
        first = operator.itemgetter(0)
        for v in groups.values():
            lo, hi = min(map(first, v)), max(map(first, v))
            if rep.first_time is None or lo < rep.first_time:
                rep.first_time = lo
            if rep.last_time is None or hi > rep.last_time:
                rep.last_time = hi
        return groups

    def collect_columns(self) -> dict[str, Any]:
        """``collect`` as columns (logs/columns.py): ``{key: KeyColumns}`` in the same order, with the same
        messages, times and payloads (``KeyColumns.rows()`` is ``collect``'s list), the same report; no
        Python object per message.  ``group_types`` as ``collect``'s."""
        from hybrid_hil.logs.columns import ColumnCollector
        col = self._columns = ColumnCollector(self)
        try:
            for _ in self._scan(skip_chunks=False):   # messages outside chunks go to the collector too
                pass
            cols, self.group_types = col.finish()
        finally:
            self._columns = None
        rep = self.report
        for c in cols.values():
            lo, hi = int(c.t.min()), int(c.t.max())
            if rep.first_time is None or lo < rep.first_time:
                rep.first_time = lo
            if rep.last_time is None or hi > rep.last_time:
                rep.last_time = hi
        return cols

    def _columns_chunk(self, records: bytes) -> None:
        """``_inner`` for ``collect_columns``: the records walked (logs/columns.walk), the message offsets
        handed to the collector, the other records handled in file order."""
        from hybrid_hil.logs.columns import KERNEL_AFTER, WALK_ERRORS, walk
        col = self._columns
        base = col.add_chunk(records)
        offs, ops, err = walk(records, kernel=col.walked > KERNEL_AFTER)
        col.walked += offs.size
        try:
            other = np.flatnonzero(ops != 5)
            start = 0
            for i in other.tolist():   # a channel may change what the messages so far are: sort them out first
                if i > start:
                    col.offs.append(offs[start:i] + base)
                col.flush()
                base = col.add_chunk(records)
                p = int(offs[i])
                self._chunk_record(int(ops[i]), records, p, p + 9 + _U64.unpack_from(records, p + 1)[0],
                                   self.report)
                start = i + 1
            if offs.size > start:
                col.offs.append(offs[start:] + base)
            if err:
                raise FormatError(WALK_ERRORS[err])
        finally:
            col.maybe_flush()

    def _slot(self, cid: int) -> Any:
        """(list, decoder, is_event) of a channel for ``collect``; None: not wanted; False: no channel."""
        ch = self.channels.get(cid)
        if ch is None:
            return False
        if not self._wanted[cid]:
            slot = None
        else:
            k = ch.key or ch.topic
            slot = (self._collecting.setdefault(k, []), self._decoders[cid], cid in self._event_cids)
            self.group_types[k] = (ch.msg_type, ch.topic)
        self._slots[cid] = slot
        return slot

    def _collect_chunk(self, records: bytes) -> None:
        """``_inner`` for ``collect``: each message appended to its key's list, decoded."""
        p = 0
        n = len(records)
        unpack_msg = _MSG.unpack_from
        unpack_rec = _REC.unpack_from
        rep = self.report
        slots = self._slots
        data_off = _DATA
        count = 0
        try:
            while p + 9 <= n:
                op, length = unpack_rec(records, p)
                end = p + 9 + length
                if end > n:
                    raise FormatError("record runs past the end of its chunk")
                if op == 5:  # Opcode.MESSAGE
                    if length < 22:
                        raise FormatError("message record shorter than its header")
                    _, _, cid, _seq, t, _pub = unpack_msg(records, p)
                    slot = slots.get(cid, False)
                    if slot is False:
                        slot = self._slot(cid)
                        if slot is False:
                            rep.orphans += 1
                            p = end
                            continue
                    if slot is not None:
                        out, dec, is_event = slot
                        data = records[p + data_off:end]
                        if dec is not None:
                            try:
                                data = dec(data)
                            except ros2.DecodeError:
                                rep.undecodable += 1
                                p = end
                                continue
                            if is_event:
                                self._recorder_event(data)
                        out.append((t, data))
                        count += 1
                else:
                    self._chunk_record(op, records, p, end, rep)
                p = end
            if p != n:
                raise FormatError("trailing bytes at the end of a chunk")
        finally:
            rep.messages += count     # first_time / last_time: collect() folds them in at the end

    def scan_info(self) -> "LogReader":
        """Read only metadata, attachments, schemas and channels.

        Chunks are skipped (not decompressed) when the file's summary lists the
        channels; a file without one (cut, or a writer that defines channels
        only inside chunks) has its chunks opened for their schema and channel
        records, messages counted but not decoded."""
        for _ in self._scan(skip_chunks=True):
            pass
        if self.report.chunks and (not self.report.footer or not self.channels):
            for _ in self._scan(skip_chunks=False, count_only=True):
                pass
        return self

    # -- records -----------------------------------------------------------
    def _on_schema(self, body: Any) -> None:
        sid, name, enc, data = fmt.parse_schema(body)
        self.schemas[sid] = (name, enc, data)

    def _on_channel(self, body: Any) -> None:
        cid, sid, topic, enc, meta = fmt.parse_channel(body)
        if cid in self.channels and self.channels[cid].topic == topic:
            return  # the summary repeats the channels of the data section
        schema = self.schemas.get(sid)
        msg_type = schema[0] if schema is not None else ""
        key = meta.get("key")
        known = TOPICS.get(key) if key else TOPIC_BY_NAME.get(topic)
        if schema is None and sid != 0 and known is not None and known.topic == topic:
            # the schema record was lost (damaged): our own channels say their type by their key
            msg_type = known.msg_type
            self.report.problems.append(f"schema {sid} of {topic} lost: typed {msg_type} from the channel's key")
        key = known.key if known is not None and known.msg_type == msg_type and known.topic == topic else None
        self.channels[cid] = ChannelInfo(cid, topic, msg_type, enc, meta, key)
        self._slots.pop(cid, None)
        dec = ros2.DECODERS.get(msg_type) if (self.decode and enc == "cdr") else None
        self._decoders[cid] = dec
        if key == "events":
            self._event_cids.add(cid)
        want = self._want
        self._wanted[cid] = want is None or topic in want or (key is not None and key in want)

    def _on_attachment(self, body: Any) -> None:
        _lt, _ct, name, mt, data, crc, computed = fmt.parse_attachment(body)
        if self.validate_crc and crc and computed != crc:
            raise FormatError(f"attachment {name!r} fails its CRC")
        self.attachments[name] = data
        self.attachment_types[name] = mt

    def _on_metadata(self, body: Any) -> None:
        name, data = fmt.parse_metadata(body)
        self.metadata[name] = data
        if name == METADATA_NAME + ".close":
            self.report.clean_close = True
            rep = self.report
            for k, attr in (("dropped", "recorder_dropped"), ("encode_errors", "recorder_encode_errors")):
                try:
                    setattr(rep, attr, max(getattr(rep, attr), int(data.get(k, "0"))))
                except ValueError:
                    rep.problems.append(f"hil.close: {k} is not a number: {data.get(k)!r}")

    def _decompress(self, comp: str, raw: Any, usize: int) -> bytes:
        """The chunk's records, at most ``usize`` bytes read (never more memory than the real content)."""
        if usize > self.max_chunk_bytes:
            raise FormatError(f"chunk claims {usize} uncompressed bytes (over the {self.max_chunk_bytes} limit)")
        if comp == "":
            return bytes(raw)
        if comp == "zstd":
            try:
                reader = self._dctx.stream_reader(bytes(raw), read_across_frames=True)
                pieces = []
                got = 0
                while got <= usize:
                    piece = reader.read(min(_READ_PIECE, usize + 1 - got))
                    if not piece:
                        break
                    pieces.append(piece)
                    got += len(piece)
                return b"".join(pieces)
            except zstandard.ZstdError as exc:
                raise FormatError(f"chunk does not decompress: {exc}") from None
        if comp == "lz4":
            try:
                import lz4.frame  # type: ignore
            except ImportError:
                raise FormatError("lz4 chunk and the lz4 package is not installed") from None
            try:
                d = lz4.frame.LZ4FrameDecompressor()
                return d.decompress(bytes(raw), max_length=usize + 1)
            except RuntimeError as exc:
                raise FormatError(f"chunk does not decompress: {exc}") from None
        raise FormatError(f"unknown chunk compression {comp!r}")

    def _chunk_records(self, body: Any) -> bytes:
        _start, _end, usize, crc, comp, raw = fmt.parse_chunk(body)
        records = self._decompress(comp, raw, usize)
        if len(records) != usize:
            raise FormatError(f"chunk decompresses to {len(records)}{'+' if len(records) > usize else ''} bytes, "
                              f"header says {usize}")
        if self.validate_crc and crc and zlib.crc32(records) != crc:
            raise FormatError("chunk fails its CRC")
        return records

    def _recorder_event(self, payload: tuple) -> None:
        """The recorder's own overflow events: a file without hil.close still says what was dropped."""
        if payload[1] == "recorder" and payload[2].startswith("queue overflow: dropped "):
            try:
                self._event_drops += int(payload[2].split()[3])
            except (IndexError, ValueError):
                return
            if self._event_drops > self.report.recorder_dropped:
                self.report.recorder_dropped = self._event_drops

    def _message(self, cid: int, seq: int, t: int, pub: int, data: bytes) -> LogMessage | None:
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
            if cid in self._event_cids:
                self._recorder_event(payload)
        else:
            payload = data
        rep.messages += 1
        if rep.first_time is None or t < rep.first_time:
            rep.first_time = t
        if rep.last_time is None or t > rep.last_time:
            rep.last_time = t
        return LogMessage(ch.topic, t, payload, ch.key, ch.msg_type, seq, pub)

    def _inner(self, records: bytes, count_only: bool = False) -> Iterator[LogMessage]:
        p = 0
        n = len(records)
        unpack_msg = _MSG.unpack_from
        unpack_rec = _REC.unpack_from
        message = self._message
        rep = self.report
        data_off = _DATA
        while p + 9 <= n:
            op, length = unpack_rec(records, p)
            end = p + 9 + length
            if end > n:
                raise FormatError("record runs past the end of its chunk")
            if op == 5:  # Opcode.MESSAGE
                if length < 22:
                    raise FormatError("message record shorter than its header")
                if count_only:
                    rep.messages += 1
                else:
                    _, _, cid, seq, t, pub = unpack_msg(records, p)
                    m = message(cid, seq, t, pub, records[p + data_off:end])
                    if m is not None:
                        yield m
            else:
                self._chunk_record(op, records, p, end, rep)
            p = end
        if p != n:
            raise FormatError("trailing bytes at the end of a chunk")

    def _chunk_record(self, op: int, records: Any, p: int, end: int, rep) -> None:
        """A record inside a chunk that is not a message: a schema, a channel, or one counted as unknown."""
        if op == _OP_SCHEMA:
            self._on_schema(memoryview(records)[p + 9:end])
        elif op == _OP_CHANNEL:
            self._on_channel(memoryview(records)[p + 9:end])
        elif op >= fmt.PRIVATE_MIN or op > _OP_DATA_END:
            rep.unknown_records += 1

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
                        except (FormatError, struct.error, ValueError, UnicodeDecodeError, MemoryError):
                            pass
                        finally:
                            view.release()
                i = buf.find(marker, i + 1)
        return min(found) if found else None

    # -- the scan ----------------------------------------------------------
    def _scan(self, skip_chunks: bool, count_only: bool = False) -> Iterator[LogMessage]:
        rep = self.report = ReadReport(self.path, filtered=self._want is not None)
        self._event_drops = 0
        buf, size, close = _open_buffer(self._source)
        rep.file_size = size
        if size == 0:
            rep.problems.append("empty file")
            close()
            return
        try:
            yield from self._walk(buf, size, skip_chunks, count_only)
        finally:
            close()

    def _walk(self, buf: Any, n: int, skip_chunks: bool, count_only: bool = False) -> Iterator[LogMessage]:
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
            if op == 0 or end > n:
                # A cut record at the end, or garbage: look for a later sound chunk.
                nxt = self._resync(buf, pos + 1)
                if nxt is None:
                    break
                rep.skipped.append((pos, nxt, "unreadable record header" if end <= n
                                    else f"record claims {length} bytes, more than the rest of the file"))
                pos = nxt
                continue
            if op > _OP_DATA_END:
                rep.unknown_records += 1  # private (0x80-0xFF) or a newer record: skip it, as the spec says
                pos = end
                rep.good_until = pos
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
                        if self._columns is not None:
                            self._columns_chunk(records)
                        elif self._collecting is not None and not count_only:
                            self._collect_chunk(records)
                        else:
                            yield from self._inner(records, count_only)
                elif op == _OP_MESSAGE:
                    if end < pos + _DATA:
                        raise FormatError("message record shorter than its header")
                    if count_only:
                        rep.messages += 1
                    elif self._columns is not None:     # as a chunk of one record
                        self._columns_chunk(bytes(buf[pos:end]))
                    elif not skip_chunks:
                        _, _, cid, seq, t, pub = _MSG.unpack_from(buf, pos)
                        m = self._message(cid, seq, t, pub, bytes(buf[pos + _DATA:end]))
                        if m is not None:
                            yield m
                elif op == _OP_SCHEMA or op == _OP_CHANNEL:
                    if self._columns is not None:   # the messages so far, with the channels they had
                        self._columns.flush()
                    if op == _OP_SCHEMA:
                        self._on_schema(body)
                    else:
                        self._on_channel(body)
                elif op == _OP_METADATA:
                    self._on_metadata(body)
                elif op == _OP_ATTACHMENT:
                    self._on_attachment(body)
                elif op == _OP_HEADER:
                    self.profile, self.library = fmt.parse_header(body)
                    rep.header = True
                elif op == _OP_STATISTICS:
                    rep.expected_messages = fmt.parse_statistics(body)
                elif op == _OP_DATA_END:
                    rep.data_end = True
                    self._data_end_at = pos
                    self._data_crc = fmt.parse_data_end(body)
                elif op == _OP_FOOTER:
                    if buf[end:end + 8] == MAGIC:
                        rep.footer = True
                        end += 8
                    else:
                        rep.problems.append("footer without the closing magic")
            except (FormatError, struct.error, ValueError, UnicodeDecodeError, MemoryError) as exc:
                if op == _OP_CHUNK:
                    rep.corrupt_chunks += 1
                # its length may be damaged too: go on at the next sound chunk if there is one
                body.release()
                nxt = self._resync(buf, pos + 1)
                nxt = end if nxt is None or nxt > end else nxt
                rep.skipped.append((pos, nxt, f"{fmt.OPCODE_NAMES.get(op, op)} record: {exc}"))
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
        if (self.validate_crc and self._data_crc and self._data_end_at > 0 and not rep.skipped
                and zlib.crc32(memoryview(buf)[:self._data_end_at]) != self._data_crc):
            rep.problems.append("data section fails its CRC (data end record)")
        if skip_chunks:
            rep.scanned = True
            rep.messages = rep.expected_messages or 0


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
