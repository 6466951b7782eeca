"""The MCAP file writer: records in file order, zstd chunks, summary and footer (the format: logs/mcap_format.py).

``McapFile`` is single-threaded and knows nothing of topics, queues or runs
(``logs/recorder.py`` feeds it).  Messages go into an in-memory chunk;
``add_message`` closes it when it reaches ``chunk_size`` bytes, ``maybe_flush``
when it is older than ``flush_interval_s``.  Every record is handed to the OS
as soon as it is complete (no user-space buffering), so a killed process
leaves every complete chunk readable in file order.  The writer never seeks:
it takes a path or any binary file object with ``write`` (a pipe too).

A path is created exclusively (``open(path, "xb")``): an existing file is never
truncated (``overwrite=True`` allows it; ``unique=True`` picks ``NAME-2.mcap``,
``NAME-3.mcap``, ... atomically instead).  Every failure to create or write
is a ``RecorderError`` with one line saying why.

Our own writer rather than ``mcap.writer.Writer``: its ``add_message`` costs
~8 us a message in Python, ours ~1 us, which matters at ~12 messages per 1 kHz
cycle.  The bytes are the official writer's for the same records (the
encoders in mcap_format.py are checked against ``mcap.records``), plus the
data-section CRC, which the official Go/C++ writers write too.
"""
from __future__ import annotations

import os
import struct
import time
import zlib
from typing import BinaryIO, Mapping

import zstandard

from hybrid_hil.drivers.errors import HilError
from hybrid_hil.logs import mcap_format as fmt
from hybrid_hil.logs.mcap_format import Opcode


_PACK_PREFIX = fmt.MESSAGE_PREFIX.pack
_FIXED = fmt.MESSAGE_FIXED


class RecorderError(HilError, RuntimeError):
    """The recording file could not be created or written (the message says why in one line)."""


def media_type(name: str) -> str:
    low = name.lower()
    for suffix, mt in ((".yaml", "application/yaml"), (".yml", "application/yaml"), (".json", "application/json"),
                       (".txt", "text/plain"), (".dbc", "text/plain"), (".csv", "text/csv"),
                       (".png", "image/png")):
        if low.endswith(suffix):
            return mt
    return "application/octet-stream"


def create_exclusive(path: str, unique: bool = False, overwrite: bool = False) -> tuple[BinaryIO, str]:
    """Open a new file for writing; never truncates one that exists unless ``overwrite``.

    ``unique``: if ``path`` exists, try ``stem-2.ext``, ``stem-3.ext``, ... (each
    with ``O_EXCL``, so two processes never get the same file).  Returns the
    unbuffered file and the path actually created.
    """
    stem, ext = os.path.splitext(path)
    for i in range(1, 10000):
        cand = path if i == 1 else f"{stem}-{i}{ext}"
        try:
            return open(cand, "wb" if overwrite else "xb", buffering=0), cand
        except FileExistsError:
            if not unique:
                raise RecorderError(f"cannot create {path}: the file exists (choose another name or remove it)") \
                    from None
        except OSError as exc:
            raise RecorderError(f"cannot create {cand}: {exc.strerror or exc}") from None
    raise RecorderError(f"cannot create {path}: 9999 files of that name exist")


class McapFile:
    """A minimal, fast, crash-tolerant MCAP writer (single thread; ``Recorder`` drives it).

    ``target``: a path (created exclusively, see ``create_exclusive``) or a
    binary file object (written from where it stands, never seeked; closed by
    ``finish`` unless ``close_file=False``).
    """

    def __init__(self, target: str | os.PathLike | BinaryIO, library: str, profile: str = "",
                 chunk_size: int = 64 * 1024, flush_interval_s: float = 0.05, zstd_level: int = 3,
                 unique: bool = False, overwrite: bool = False, close_file: bool = True,
                 data_crc: bool = True, append: bool = False) -> None:
        if chunk_size < 1024:
            raise ValueError(f"chunk_size: {chunk_size} below 1024 bytes")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s: {flush_interval_s} must be > 0")
        appending = append and isinstance(target, (str, os.PathLike)) and os.path.isfile(target) \
            and os.path.getsize(target) > 0
        if appending:
            self.path = os.fspath(target)
            try:
                self._f = open(self.path, "r+b", buffering=0)
            except OSError as exc:
                raise RecorderError(f"cannot append to {self.path}: {exc.strerror or exc}") from None
            self._close_file = True
        elif isinstance(target, (str, os.PathLike)):
            self._f, self.path = create_exclusive(os.fspath(target), unique=unique, overwrite=overwrite or append)
            self._close_file = True
        else:
            if not hasattr(target, "write"):
                raise RecorderError(f"cannot write to a {type(target).__name__}: not a path or a binary file object")
            if "b" not in getattr(target, "mode", "b"):
                raise RecorderError("cannot write MCAP to a text-mode file: open it with 'wb'")
            self._f = target
            self.path = str(getattr(target, "name", "<file object>"))
            self._close_file = close_file
        self.chunk_size = chunk_size
        self.flush_interval_s = flush_interval_s
        self._cctx = zstandard.ZstdCompressor(level=zstd_level)
        self._data_crc = 0 if data_crc else None
        self.offset = 0
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self.schema_count = 0
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time: int | None = None
        self.end_time = 0
        self.chunk_count = 0
        self._buf = bytearray()
        self._idx: dict[int, list[int]] = {}
        self._c_start = 0
        self._c_end = 0
        self._c_opened = 0.0
        self.finished = False
        self.closed = False
        self._schema_keys: dict[tuple[str, str, bytes], int] = {}
        self._channel_keys: dict[tuple[str, str, int, tuple], int] = {}
        if appending:
            self._reopen()
        else:
            self._write(fmt.MAGIC)
            self._write(fmt.header_record(profile, library))

    @property
    def file(self) -> BinaryIO:
        return self._f

    def _reopen(self) -> None:
        """Append: take the finished file's summary, cut it off at its data end, go on writing there.

        Only a finished file (footer and summary) can be continued: its chunk,
        attachment and metadata indexes, schemas, channels and counts come from
        the summary; the new summary lists the old records and the new ones."""
        f = self._f
        where = f"cannot append to {self.path}"
        try:
            data = f.read()
        except OSError as exc:
            raise RecorderError(f"{where}: {exc.strerror or exc}") from None
        tail = len(fmt.MAGIC) + fmt.PREFIX_SIZE + 20
        if len(data) < 8 + tail or data[:8] != fmt.MAGIC or data[-8:] != fmt.MAGIC:
            raise RecorderError(f"{where}: not a finished MCAP file (no footer); write a new file")
        try:
            footer = data[-tail:-8]
            if footer[0] != fmt.Opcode.FOOTER:
                raise fmt.FormatError("no footer record")
            summary_start, summary_offset_start, _crc = fmt.parse_footer(footer[fmt.PREFIX_SIZE:])
            data_end = summary_start - (fmt.PREFIX_SIZE + 4)
            if summary_start == 0 or data_end < 8 or data[data_end] != fmt.Opcode.DATA_END:
                raise fmt.FormatError("the file has no summary after its data end")
            end = summary_offset_start or (len(data) - tail)
            stats = None
            for op, b0, b1 in fmt.iter_records(data, summary_start, end):
                body = memoryview(data)[b0:b1]
                raw = bytes(data[b0 - fmt.PREFIX_SIZE:b1])
                if op == fmt.Opcode.SCHEMA:
                    sid, name, enc, sdata = fmt.parse_schema(body)
                    self._schemas.append(raw)
                    self._schema_keys[(name, enc, sdata)] = sid
                    self.schema_count = max(self.schema_count, sid)
                elif op == fmt.Opcode.CHANNEL:
                    cid, sid, topic, enc, meta = fmt.parse_channel(body)
                    self._channels.append(raw)
                    self._channel_keys[(topic, enc, sid, tuple(sorted(meta.items())))] = cid
                    self.channel_counts.setdefault(cid, 0)
                elif op == fmt.Opcode.STATISTICS:
                    stats = fmt.parse_statistics_full(body)
                elif op == fmt.Opcode.CHUNK_INDEX:
                    self._chunk_indexes.append(raw)
                elif op == fmt.Opcode.ATTACHMENT_INDEX:
                    self._attachment_indexes.append(raw)
                elif op == fmt.Opcode.METADATA_INDEX:
                    self._metadata_indexes.append(raw)
        except (fmt.FormatError, struct.error, IndexError) as exc:
            raise RecorderError(f"{where}: its summary does not parse ({exc}); write a new file") from None
        if stats is None:
            raise RecorderError(f"{where}: its summary has no statistics; write a new file")
        n, _sc, _cc, _ac, _mc, chunks, t0, t1, counts = stats
        self.message_count, self.chunk_count = n, chunks
        self.start_time, self.end_time = (t0, t1) if n else (None, 0)
        self.channel_counts.update(counts)
        try:
            f.seek(data_end)
            f.truncate()
        except OSError as exc:
            raise RecorderError(f"{where}: {exc.strerror or exc}") from None
        self.offset = data_end
        if self._data_crc is not None:
            self._data_crc = zlib.crc32(memoryview(data)[:data_end])

    # -- low level ---------------------------------------------------------
    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                n = self._f.write(view)
                if n is None:  # a non-blocking raw stream that took nothing: try again
                    continue
                view = view[n:]
        except OSError as exc:
            raise RecorderError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        if self._data_crc is not None:
            self._data_crc = zlib.crc32(data, self._data_crc)
        self.offset += len(data)

    def _record(self, data: bytes) -> tuple[int, int]:
        """Write one non-chunk record now; returns its (offset, length)."""
        start = self.offset
        self._write(data)
        return start, len(data)

    # -- records -----------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        known = self._schema_keys.get((name, encoding, bytes(data)))
        if known is not None:   # a file we append to already has it
            return known
        self.schema_count += 1
        sid = self.schema_count
        rec = fmt.schema_record(sid, name, encoding, data)
        self._schemas.append(rec)
        self._record(rec)
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        known = self._channel_keys.get((topic, message_encoding, schema_id, tuple(sorted(metadata.items()))))
        if known is not None:   # a file we append to already has it: its messages go on in the same channel
            return known
        cid = max(self.channel_counts, default=0) + 1
        rec = fmt.channel_record(cid, schema_id, topic, message_encoding, dict(metadata))
        self._channels.append(rec)
        self._record(rec)
        self.channel_counts[cid] = 0
        return cid

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        off, length = self._record(fmt.metadata_record(name, {str(k): str(v) for k, v in data.items()}))
        self._metadata_indexes.append(fmt.metadata_index_record(off, length, name))

    def add_attachment(self, name: str, data: bytes, log_time: int, media: str | None = None) -> None:
        mt = media or media_type(name)
        off, length = self._record(fmt.attachment_record(log_time, log_time, name, mt, data))
        self._attachment_indexes.append(fmt.attachment_index_record(off, length, log_time, log_time, len(data),
                                                                    name, mt))

    def add_message(self, cid: int, seq: int, t: int, data: bytes, publish_time: int | None = None) -> None:
        self.add_record(cid, t, _PACK_PREFIX(5, _FIXED + len(data), cid, seq, t,
                                             t if publish_time is None else publish_time) + data)

    def add_record(self, cid: int, t: int, rec: bytes) -> None:
        """One message record already packed (``fmt.message_record`` bytes, log time ``t``): the file is
        the same as ``add_message`` of its fields would make."""
        buf = self._buf
        off = len(buf)
        if off == 0:
            self._c_start = self._c_end = t
            self._c_opened = time.monotonic()
        elif t < self._c_start:
            self._c_start = t
        elif t > self._c_end:
            self._c_end = t
        buf += rec
        idx = self._idx.get(cid)
        if idx is None:
            self._idx[cid] = [t, off]
        else:
            idx.append(t)
            idx.append(off)
        if len(buf) >= self.chunk_size:
            self.close_chunk()

    def add_records(self, blob: bytes, t: int, cids: tuple[int, ...], starts: tuple[int, ...]) -> None:
        """Message records of one log time ``t`` packed back to back in ``blob`` (record i on channel
        ``cids[i]`` starts at ``starts[i]``; ``starts[0]`` is 0): one append while the chunk does not
        fill, else one record at a time, so a chunk closes after the same record as with
        ``add_message`` per message."""
        buf = self._buf
        off = len(buf)
        if off + len(blob) >= self.chunk_size:
            ends = starts[1:] + (len(blob),)
            for cid, a, b in zip(cids, starts, ends):
                self.add_record(cid, t, blob[a:b])
            return
        if off == 0:
            self._c_start = self._c_end = t
            self._c_opened = time.monotonic()
        elif t < self._c_start:
            self._c_start = t
        elif t > self._c_end:
            self._c_end = t
        buf += blob
        index = self._idx
        for cid, a in zip(cids, starts):
            idx = index.get(cid)
            if idx is None:
                index[cid] = [t, off + a]
            else:
                idx.append(t)
                idx.append(off + a)

    def maybe_flush(self, now: float) -> None:
        if self._buf and now - self._c_opened >= self.flush_interval_s:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Compress the open chunk and write it and its message indexes in one write."""
        records = self._buf
        if not records:
            return
        comp = self._cctx.compress(records)
        chunk = fmt.chunk_record(self._c_start, self._c_end, records, "zstd", comp)
        chunk_start = self.offset
        index_offsets: dict[int, int] = {}
        parts = [chunk]
        pos = chunk_start + len(chunk)
        for cid, entries in self._idx.items():
            rec = fmt.message_index_record(cid, entries)
            index_offsets[cid] = pos
            pos += len(rec)
            parts.append(rec)
            self.channel_counts[cid] += len(entries) // 2
            self.message_count += len(entries) // 2
        self._buf = bytearray()
        self._idx = {}
        self._write(b"".join(parts))
        self._chunk_indexes.append(fmt.chunk_index_record(
            self._c_start, self._c_end, chunk_start, len(chunk), index_offsets, pos - chunk_start - len(chunk),
            "zstd", len(comp), len(records)))
        if self.start_time is None or self._c_start < self.start_time:
            self.start_time = self._c_start
        self.end_time = max(self.end_time, self._c_end)
        self.chunk_count += 1

    def finish(self) -> None:
        """Close the chunk, write data end, summary and footer, close the file (if ours)."""
        if self.finished:
            return
        self.finished = True
        try:
            self.close_chunk()
            self._record(fmt.data_end_record(self._data_crc or 0))
            summary_start = self.offset
            parts: list[bytes] = []
            offsets: list[bytes] = []
            count = 0

            def group(opcode: Opcode, records: list[bytes]) -> None:
                nonlocal count
                if not records:
                    return
                start = count
                for r in records:
                    parts.append(r)
                    count += len(r)
                offsets.append(fmt.summary_offset_record(opcode, summary_start + start, count - start))

            group(Opcode.SCHEMA, self._schemas)
            group(Opcode.CHANNEL, self._channels)
            group(Opcode.STATISTICS, [fmt.statistics_record(
                self.message_count, self.schema_count, len(self._channels), len(self._attachment_indexes),
                len(self._metadata_indexes), self.chunk_count, self.start_time or 0, self.end_time,
                self.channel_counts)])
            group(Opcode.CHUNK_INDEX, self._chunk_indexes)
            group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
            group(Opcode.METADATA_INDEX, self._metadata_indexes)
            summary_offset_start = summary_start + count
            summary = b"".join(parts + offsets)
            crc = zlib.crc32(fmt.footer_fields(summary_start, summary_offset_start), zlib.crc32(summary))
            self._write(summary)
            self._write(fmt.footer_record(summary_start, summary_offset_start, crc))
            self._write(fmt.MAGIC)
            flush = getattr(self._f, "flush", None)
            if flush is not None:
                try:
                    flush()
                except OSError as exc:
                    raise RecorderError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        finally:
            self._close()

    def _close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._close_file:
            try:
                self._f.close()
            except OSError:
                pass

    def abandon(self) -> None:
        """Close the file without a summary (what a crash or a full disk leaves)."""
        self.finished = True
        self._close()


__all__ = ["McapFile", "RecorderError", "create_exclusive", "media_type"]
