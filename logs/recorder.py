"""The MCAP recorder: everything the run does goes into one self-describing .mcap file.

The control loop must never wait on the disk, so ``Recorder.put`` only appends
``(key, t_ns, payload)`` to a bounded queue (a deque with a capacity check:
~0.2 us, thread-safe, never blocks); a writer thread encodes (logs/ros2.py)
and writes.  If the queue is full the message is dropped and counted, and
once the queue has room again the writer records an event saying how many
messages of which topics were lost and when.

File layout (MCAP profile "ros2", messages "cdr", schemas "ros2msg"):

- header, then the ``hil`` metadata record and the attachments (config,
  calibration, ...) at the very start, so even a killed run's file describes
  itself;
- schema and channel records outside chunks, written when a topic first
  appears (before any chunk that uses them, so a file-order reader always
  knows them);
- zstd chunks of ~64 KiB, each followed by its message indexes; a chunk is
  also closed when it is ``flush_interval_s`` (50 ms) old, and every chunk is
  written to the OS at once, so a SIGKILL loses at most ~50 ms of messages
  plus what was still queued (a few ms);
- on ``close()``: a ``hil.close`` metadata record (counters), data end, the
  summary (schemas, channels, statistics, chunk/attachment/metadata indexes,
  summary offsets) and the footer.

The writer is our own (on top of ``mcap.records`` for the rare records):
mcap's ``Writer.add_message`` costs ~8 us a message in Python, ours ~1 us,
which matters at ~12 messages per 1 kHz cycle.
"""
from __future__ import annotations

import atexit
import os
import platform
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections import deque
from importlib import metadata as _importlib_metadata
from typing import Any, Callable, Mapping

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.opcode import Opcode

from hybrid_hil.logs import ros2
from hybrid_hil.logs.topics import ATTACHMENT_CALIBRATION, ATTACHMENT_CONFIG, METADATA_NAME, TOPICS, Topic

MAGIC = b"\x89MCAP0\r\n"
PROFILE = "ros2"
_MSG_HDR = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_CHUNK_HDR = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc
_MSG_FIXED = 2 + 4 + 8 + 8


class RecorderError(RuntimeError):
    """The recording file could not be written (the message says why in one line)."""


def package_version() -> str:
    try:
        return _importlib_metadata.version("hybrid-hil")
    except _importlib_metadata.PackageNotFoundError:
        return "unknown"


def git_commit(cwd: str | None = None) -> str:
    """``<sha>`` or ``<sha>-dirty`` of the source tree, or "unknown" (no git, not a repo)."""
    cwd = cwd or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{sha}-dirty" if dirty else sha


def run_description(config_yaml: str | bytes | None = None, calibration: str | bytes | None = None,
                    experiment: str | None = None, extra: Mapping[str, Any] | None = None,
                    version: str | None = None, commit: str | None = None,
                    ) -> tuple[dict[str, str], dict[str, bytes]]:
    """The standard ``(metadata, attachments)`` for ``Recorder``: package version, git commit, host,
    python and library versions, start time, plus ``experiment``/``extra``; the config YAML and the
    calibration file as attachments ``config.yaml`` and ``calibration.yaml``."""
    meta = {
        "package": "hybrid-hil",
        "version": version if version is not None else package_version(),
        "git_commit": commit if commit is not None else git_commit(),
        "host": platform.node(),
        "python": platform.python_version(),
        "python_can": _dist_version("python-can"),
        "mcap": _dist_version("mcap"),
        "start_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "argv": " ".join(sys.argv),
    }
    if experiment is not None:
        meta["experiment"] = experiment
    for k, v in (extra or {}).items():
        meta[str(k)] = str(v)
    att: dict[str, bytes] = {}
    if config_yaml is not None:
        att[ATTACHMENT_CONFIG] = config_yaml.encode() if isinstance(config_yaml, str) else bytes(config_yaml)
    if calibration is not None:
        att[ATTACHMENT_CALIBRATION] = calibration.encode() if isinstance(calibration, str) else bytes(calibration)
    return meta, att


def _dist_version(name: str) -> str:
    try:
        return _importlib_metadata.version(name)
    except _importlib_metadata.PackageNotFoundError:
        return "unknown"


def media_type(name: str) -> str:
    low = name.lower()
    for suffix, mt in ((".yaml", "application/yaml"), (".yml", "application/yaml"), (".json", "application/json"),
                       (".txt", "text/plain"), (".dbc", "text/plain"), (".csv", "text/csv"),
                       (".png", "image/png")):
        if low.endswith(suffix):
            return mt
    return "application/octet-stream"


class McapFile:
    """A minimal, fast, crash-tolerant MCAP writer (single thread; ``Recorder`` drives it).

    Messages go into an in-memory chunk; ``add_message`` closes it when it
    reaches ``chunk_size`` bytes, ``maybe_flush`` when it is older than
    ``flush_interval_s``.  Every record is written to the OS as soon as it is
    complete (no user-space buffering), so a killed process leaves every
    complete chunk readable in file order.
    """

    def __init__(self, path: str, library: str, chunk_size: int = 64 * 1024, flush_interval_s: float = 0.05,
                 zstd_level: int = 3) -> None:
        if chunk_size < 1024:
            raise ValueError(f"chunk_size: {chunk_size} below 1024 bytes")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s: {flush_interval_s} must be > 0")
        try:
            self._f = open(path, "wb", buffering=0)
        except OSError as exc:
            raise RecorderError(f"cannot create {path}: {exc.strerror or exc}") from None
        self.path = path
        self.chunk_size = chunk_size
        self.flush_interval_s = flush_interval_s
        self._cctx = zstandard.ZstdCompressor(level=zstd_level)
        self.offset = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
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
        self._finished = False
        self._write(MAGIC)
        self._record(Header(profile=PROFILE, library=library))

    # -- low level ---------------------------------------------------------
    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                n = self._f.write(view)
                view = view[n:]
        except OSError as exc:
            raise RecorderError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self.offset += len(data)

    def _record(self, rec: Any) -> int:
        """Write one non-chunk record now; returns its (offset, length)."""
        b = RecordBuilder()
        rec.write(b)
        data = b.end()
        start = self.offset
        self._write(data)
        return start, len(data)

    # -- records -----------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        s = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas.append(s)
        self._record(s)
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        cid = len(self._channels) + 1
        c = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                    metadata=dict(metadata))
        self._channels.append(c)
        self._record(c)
        self.channel_counts[cid] = 0
        return cid

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        off, length = self._record(Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}))
        self._metadata_indexes.append(MetadataIndex(offset=off, length=length, name=name))

    def add_attachment(self, name: str, data: bytes, log_time: int, media: str | None = None) -> None:
        mt = media or media_type(name)
        off, length = self._record(Attachment(create_time=log_time, log_time=log_time, name=name,
                                              media_type=mt, data=data))
        self._attachment_indexes.append(AttachmentIndex(offset=off, length=length, log_time=log_time,
                                                        create_time=log_time, data_size=len(data), name=name,
                                                        media_type=mt))

    def add_message(self, cid: int, seq: int, t: int, data: bytes) -> None:
        buf = self._buf
        off = len(buf)
        if off == 0:
            self._c_start = self._c_end = t
            self._c_opened = time.monotonic()
        elif t < self._c_start:
            self._c_start = t
        elif t > self._c_end:
            self._c_end = t
        buf += _MSG_HDR.pack(5, _MSG_FIXED + len(data), cid, seq, t, t) + data
        idx = self._idx.get(cid)
        if idx is None:
            self._idx[cid] = [t, off]
        else:
            idx += (t, off)
        if len(buf) >= self.chunk_size:
            self.close_chunk()

    def maybe_flush(self, now: float) -> None:
        if self._buf and now - self._c_opened >= self.flush_interval_s:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Compress the open chunk and write it and its message indexes in one write."""
        buf = self._buf
        if not buf:
            return
        records = bytes(buf)
        comp = self._cctx.compress(records)
        body_len = 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(comp)
        head = _CHUNK_HDR.pack(6, body_len, self._c_start, self._c_end, len(records), zlib.crc32(records))
        chunk = b"".join((head, b"\x04\x00\x00\x00zstd", struct.pack("<Q", len(comp)), comp))
        chunk_start = self.offset
        index_offsets: dict[int, int] = {}
        parts = [chunk]
        pos = chunk_start + len(chunk)
        for cid, entries in self._idx.items():
            n = len(entries)
            rec = struct.pack(f"<BQHI{n}Q", 7, 6 + 8 * n, cid, 8 * n, *entries)
            index_offsets[cid] = pos
            pos += len(rec)
            parts.append(rec)
            self.channel_counts[cid] += n // 2
            self.message_count += n // 2
        self._write(b"".join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._c_start, message_end_time=self._c_end, chunk_start_offset=chunk_start,
            chunk_length=len(chunk), message_index_offsets=index_offsets,
            message_index_length=pos - chunk_start - len(chunk), compression="zstd",
            compressed_size=len(comp), uncompressed_size=len(records)))
        if self.start_time is None or self._c_start < self.start_time:
            self.start_time = self._c_start
        self.end_time = max(self.end_time, self._c_end)
        self.chunk_count += 1
        self._buf = bytearray()
        self._idx = {}

    def finish(self) -> None:
        """Close the chunk, write data end, summary and footer, close the file."""
        if self._finished:
            return
        self._finished = True
        try:
            self.close_chunk()
            self._record(DataEnd(data_section_crc=0))
            summary_start = self.offset
            b = RecordBuilder()
            offsets: list[SummaryOffset] = []

            def group(opcode: Opcode, records: list) -> None:
                if not records:
                    return
                start = b.count
                for r in records:
                    r.write(b)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=b.count - start))

            group(Opcode.SCHEMA, self._schemas)
            group(Opcode.CHANNEL, self._channels)
            group(Opcode.STATISTICS, [Statistics(
                message_count=self.message_count, schema_count=len(self._schemas),
                channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
                metadata_count=len(self._metadata_indexes), chunk_count=self.chunk_count,
                message_start_time=self.start_time or 0, message_end_time=self.end_time,
                channel_message_counts=dict(self.channel_counts))])
            group(Opcode.CHUNK_INDEX, self._chunk_indexes)
            group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
            group(Opcode.METADATA_INDEX, self._metadata_indexes)
            summary_offset_start = summary_start + b.count
            for o in offsets:
                o.write(b)
            summary = b.end()
            footer_fields = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
            crc = zlib.crc32(footer_fields, zlib.crc32(summary))
            self._write(summary)
            self._record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                summary_crc=crc))
            self._write(MAGIC)
        finally:
            self._f.close()

    def abandon(self) -> None:
        """Close the file without a summary (what a crash leaves; for tests)."""
        self._finished = True
        self._f.close()


class _NoFile:
    """Stands in for McapFile when the recorder has no file (path None): the sinks get everything."""

    def __init__(self) -> None:
        self._ids = 0

    def _next(self, *args, **kwargs) -> int:
        self._ids += 1
        return self._ids

    add_schema = add_channel = _next

    def _nothing(self, *args, **kwargs) -> None:
        return None

    add_metadata = add_attachment = add_message = maybe_flush = close_chunk = finish = abandon = _nothing


class _Channel:
    __slots__ = ("cid", "encode", "seq", "topic")

    def __init__(self, cid: int, encode: Callable[[int, tuple], bytes], topic: Topic) -> None:
        self.cid = cid
        self.encode = encode
        self.seq = 0
        self.topic = topic


class Recorder:
    """Records the run to ``path`` (MCAP, ros2 profile) without ever blocking the caller.

    ``metadata`` goes into the ``hil`` metadata record and ``attachments``
    (name -> bytes or str) into attachments, both at the start of the file
    (see ``run_description`` for the standard set).  ``frame_ids`` overrides
    the header frame_id per topic key (e.g. ``{"can_rx": "vcan0"}``).

    ``threaded=False`` encodes and writes inside ``put`` (tests, lockstep
    simulation).  ``queue_size`` is in messages: the default holds ~5 s of a
    1 kHz run at 12 messages a cycle.
    """

    def __init__(self, path: str | os.PathLike | None, metadata: Mapping[str, Any] | None = None,
                 attachments: Mapping[str, bytes | str] | None = None, *, threaded: bool = True,
                 queue_size: int = 65536, chunk_size: int = 64 * 1024, flush_interval_s: float = 0.05,
                 frame_ids: Mapping[str, str] | None = None, topics: Mapping[str, Topic] = TOPICS,
                 batch: int = 256, poll_s: float = 0.005, zstd_level: int = 3) -> None:
        if queue_size < 1:
            raise ValueError(f"queue_size: {queue_size} must be >= 1")
        if batch < 1:
            raise ValueError(f"batch: {batch} must be >= 1")
        for k in (frame_ids or {}):
            if k not in topics:
                raise ValueError(f"frame_ids: unknown topic key {k!r}")
        self.path = os.fspath(path) if path is not None else None   # None: no file, only the sinks
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.attachments: dict[str, bytes] = {}
        for name, data in (attachments or {}).items():
            if not isinstance(data, (bytes, bytearray, memoryview, str)):
                raise ValueError(f"attachments: {name!r} is {type(data).__name__}, not bytes or str")
            self.attachments[str(name)] = data.encode() if isinstance(data, str) else bytes(data)
        self.threaded = threaded
        self.capacity = queue_size
        self._topics = dict(topics)
        self._frame_ids = {k: (frame_ids or {}).get(k, t.frame_id) for k, t in self._topics.items()}
        self._chunk_size = chunk_size
        self._flush_interval = flush_interval_s
        self._zstd_level = zstd_level
        self._batch = batch
        self._poll = poll_s
        self._q: deque = deque()
        self._ctrl: deque = deque()
        self._lock = threading.Lock()
        self._sync_lock = threading.Lock()  # threaded=False: one drainer at a time
        self._file: McapFile | None = None
        self._thread: threading.Thread | None = None
        self._channels: dict[str, _Channel] = {}
        self._schema_ids: dict[str, int] = {}
        self._state = "new"  # new -> open -> closing -> closed
        self._accepting = True  # put() queues (False once closing)
        self._sync = False  # put() drains at once (threaded=False and open)
        self.written = 0
        self.dropped = 0
        self.encode_errors = 0
        self.queue_high_water = 0
        self._drops_pending: dict[str, int] = {}
        self._drop_t0 = 0
        self._drop_t1 = 0
        self._error_keys: set[str] = set()
        self._error: BaseException | None = None
        self._sinks: list = []
        self.sink_errors = 0

    # -- sinks (the live view) ----------------------------------------------
    def add_sink(self, sink) -> None:
        """Attach a sink: ``sink.add_channel(topic, schema_name, schema_text, encoding)`` once per topic,
        then ``sink.write(topic, log_time_ns, data)`` for every message after encoding, both on the
        recorder's thread.  A sink that raises is detached and counted in ``sink_errors``."""
        for ch in self._channels.values():
            if not self._sink_call(sink, "add_channel", ch.topic.topic, ch.topic.msg_type,
                                   ros2.definition(ch.topic.msg_type), "cdr"):
                return
        self._sinks.append(sink)

    def _sink_call(self, sink, method: str, *args) -> bool:
        try:
            getattr(sink, method)(*args)
            return True
        except Exception:  # noqa: BLE001 - a sink never stops the recording
            self.sink_errors += 1
            if sink in self._sinks:
                self._sinks.remove(sink)
            return False

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> "Recorder":
        if self._state != "new":
            raise RuntimeError("Recorder.start: already started")
        f = _NoFile() if self.path is None else McapFile(
            self.path, library=f"hybrid-hil {package_version()}", chunk_size=self._chunk_size,
            flush_interval_s=self._flush_interval, zstd_level=self._zstd_level)
        self._file = f
        now = time.time_ns()
        f.add_metadata(METADATA_NAME, self.metadata)
        for name, data in self.attachments.items():
            f.add_attachment(name, data, now)
        self._state = "open"
        self._sync = not self.threaded
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="hil-recorder", daemon=True)
            self._thread.start()
        atexit.register(self._atexit)  # an interpreter that exits without close() still gets a footer
        return self

    def _atexit(self) -> None:
        try:
            self.close()
        except RecorderError:
            pass

    def close(self) -> None:
        """Drain the queue, write the summary and footer.  Idempotent."""
        if self._state in ("closing", "closed"):
            return
        self._accepting = False
        self._sync = False
        if self._state == "new":
            self._state = "closed"
            return
        atexit.unregister(self._atexit)
        self._state = "closing"
        if self._thread is not None:
            self._thread.join()
        else:
            with self._sync_lock:
                self._drain(unbounded=True)
        f = self._file
        assert f is not None
        try:
            self._report_drops(force=True)
            f.add_metadata(METADATA_NAME + ".close", {
                "written": str(self.written), "dropped": str(self.dropped),
                "encode_errors": str(self.encode_errors), "queue_high_water": str(self.queue_high_water),
                "queue_capacity": str(self.capacity),
                "stop_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
            f.finish()
        except Exception as exc:
            f.abandon()
            if self._error is None:
                self._error = exc
        finally:
            self._state = "closed"
        if self._error is not None:
            raise RecorderError(f"recording {self.path} failed: {self._error}") from None

    def __enter__(self) -> "Recorder":
        if self._state == "new":
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- producer side -----------------------------------------------------
    def put(self, key: str, t_ns: int, payload: tuple) -> None:
        """Queue one message (see logs/topics.py for ``key`` and ``payload``).  Never blocks.

        Raises ValueError for an unknown key; a full queue (or a closed
        recorder) drops the message and counts it in ``dropped``.
        """
        if key not in self._topics:
            raise ValueError(f"key: unknown topic key {key!r} (see logs/topics.py)")
        q = self._q
        if self._accepting and len(q) < self.capacity:
            q.append((key, t_ns, payload))
            if self._sync:
                with self._sync_lock:
                    self._drain(unbounded=True)
        else:
            self._drop(key, t_ns)

    def log_event(self, t_ns: int, level: int, name: str, msg: str) -> None:
        """An event or fault on /rosout (levels ros2.DEBUG..FATAL); events may exceed the capacity by 1024."""
        q = self._q
        if self._accepting and len(q) < self.capacity + 1024:
            q.append(("events", t_ns, (int(level), str(name), str(msg))))
            if self._sync:
                with self._sync_lock:
                    self._drain(unbounded=True)
        else:
            self._drop("events", t_ns)

    def add_attachment(self, name: str, data: bytes | str, t_ns: int | None = None) -> None:
        """Attach a file later in the run (written by the writer thread, in order)."""
        raw = data.encode() if isinstance(data, str) else bytes(data)
        t = time.time_ns() if t_ns is None else t_ns
        self._ctrl.append(lambda f: f.add_attachment(name, raw, t))
        if self._sync:
            with self._sync_lock:
                self._drain(unbounded=True)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        d = {str(k): str(v) for k, v in data.items()}
        self._ctrl.append(lambda f: f.add_metadata(name, d))
        if self._sync:
            with self._sync_lock:
                self._drain(unbounded=True)

    def _drop(self, key: str, t_ns: int) -> None:
        with self._lock:
            self.dropped += 1
            if not self._drops_pending:
                self._drop_t0 = t_ns
            self._drop_t1 = t_ns
            self._drops_pending[key] = self._drops_pending.get(key, 0) + 1

    @property
    def queued(self) -> int:
        return len(self._q)

    def status(self) -> tuple:
        """This recorder's diagnostic status tuple (appended to every /diagnostics message)."""
        level = 1 if (self.dropped or self.encode_errors) else 0
        return (level, "recorder", "dropping" if self.dropped else ("encode errors" if self.encode_errors else "ok"),
                self.path, (("written", str(self.written)), ("dropped", str(self.dropped)),
                            ("encode_errors", str(self.encode_errors)), ("queued", str(len(self._q))),
                            ("queue_high_water", str(self.queue_high_water)), ("queue_capacity", str(self.capacity))))

    # -- writer side -------------------------------------------------------
    def _channel(self, key: str) -> _Channel:
        topic = self._topics[key]
        f = self._file
        assert f is not None
        sid = self._schema_ids.get(topic.msg_type)
        if sid is None:
            sid = self._schema_ids[topic.msg_type] = f.add_schema(
                topic.msg_type, "ros2msg", ros2.definition(topic.msg_type).encode())
        cid = f.add_channel(topic.topic, "cdr", sid, {"key": key})
        ch = self._channels[key] = _Channel(cid, ros2.ENCODERS[topic.msg_type](self._frame_ids[key]), topic)
        for sink in list(self._sinks):
            self._sink_call(sink, "add_channel", topic.topic, topic.msg_type, ros2.definition(topic.msg_type), "cdr")
        return ch

    def _write_one(self, key: str, t_ns: int, payload: tuple) -> None:
        ch = self._channels.get(key)
        if ch is None:
            ch = self._channel(key)
        if key == "diagnostics":
            payload = tuple(payload) + (self.status(),)
        try:
            data = ch.encode(t_ns, payload)
        except Exception as exc:  # a bad payload must not kill the recording
            self.encode_errors += 1
            if not self.threaded:
                raise ValueError(f"{key}: cannot encode payload: {exc}") from None
            if key not in self._error_keys:
                self._error_keys.add(key)
                self._write_event(t_ns, ros2.ERROR, f"cannot encode {key} payload (first of possibly many): {exc}")
            return
        self._file.add_message(ch.cid, ch.seq, t_ns, data)
        ch.seq += 1
        self.written += 1
        if self._sinks:
            for sink in list(self._sinks):
                self._sink_call(sink, "write", ch.topic.topic, t_ns, data)

    def _write_event(self, t_ns: int, level: int, msg: str) -> None:
        ch = self._channels.get("events") or self._channel("events")
        data = ch.encode(t_ns, (level, "recorder", msg))
        self._file.add_message(ch.cid, ch.seq, t_ns, data)
        ch.seq += 1
        self.written += 1
        for sink in list(self._sinks):
            self._sink_call(sink, "write", ch.topic.topic, t_ns, data)

    def _report_drops(self, force: bool = False) -> None:
        if not self._drops_pending or (not force and len(self._q) > self.capacity // 2):
            return
        with self._lock:
            pending, self._drops_pending = self._drops_pending, {}
            t0, t1 = self._drop_t0, self._drop_t1
        n = sum(pending.values())
        detail = ", ".join(f"{k} {v}" for k, v in sorted(pending.items()))
        self._write_event(t1, ros2.WARN, f"queue overflow: dropped {n} messages ({detail}) "
                                         f"between t={t0} ns and t={t1} ns")

    def _drain(self, unbounded: bool = False) -> int:
        """Handle queued messages (at most ``batch`` unless unbounded); returns how many."""
        f = self._file
        ctrl = self._ctrl
        while ctrl:
            ctrl.popleft()(f)
        q = self._q
        n = len(q)
        if n > self.queue_high_water:
            self.queue_high_water = n
        if not unbounded and n > self._batch:
            n = self._batch
        pop = q.popleft
        write = self._write_one
        done = 0
        while done < n or (unbounded and q):
            try:
                key, t_ns, payload = pop()
            except IndexError:
                break
            write(key, t_ns, payload)
            done += 1
        if self._drops_pending:
            self._report_drops()
        f.maybe_flush(time.monotonic())
        return done

    def _run(self) -> None:
        sleep = time.sleep
        try:
            while True:
                if self._drain():
                    sleep(0)  # let the control loop take the GIL between batches
                elif self._state == "closing":
                    if not self._q and not self._ctrl:
                        break
                else:
                    sleep(self._poll)
        except BaseException as exc:  # disk full, ...: stop recording, keep the loop running
            self._error = exc
            with self._lock:
                self.dropped += len(self._q)
                self._q.clear()
            self._accepting = False  # close() still finishes (or abandons) the file and reports it
