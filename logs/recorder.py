"""The recorder: everything the run does goes into one self-describing .mcap file, off the loop thread.

The control loop must not wait on the disk, so ``Recorder.put`` only appends
``(key, t_ns, payload)`` to a bounded queue (a deque with a capacity check:
~0.2 us, thread-safe); ``Recorder.deferred`` producers append the caller's raw
tuple as it is (one entry for several messages: the loop's cycle row, a CAN
frame, the plant's truth) and the writer thread builds the payloads from it.
A writer thread encodes (logs/ros2.py) and hands the
bytes to the file writer (logs/writer.py; the format itself: logs/mcap_format.py)
and to any attached sinks (``add_sink``: the live view).

When the queue is full:

- ``backpressure=True`` (a lockstep run: the simulated clock can wait) makes
  ``put`` wait until the writer has made room: nothing is dropped;
- otherwise (wall clock) the message is dropped and counted in ``dropped``;
  once the queue has room again the writer records an event saying how many
  messages of which topics were lost and when, and ``complete`` is False.

If the file cannot be written (disk full, ...), the recording stops: the
writer calls ``on_error`` once with a one-line reason (default: a warning on
stderr), every later message is counted as dropped, the caller's run goes
on, and ``close()`` raises ``RecorderError`` (or ``close(strict=False)``
returns quietly and ``error`` says why).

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
- on ``close()``: a ``hil.close`` metadata record (counters), data end (with
  the data-section CRC), the summary (schemas, channels, statistics,
  chunk/attachment/metadata indexes, summary offsets) and the footer.

``path=None`` records no file (``--live --no-record``): messages are still
encoded for the sinks.
"""
from __future__ import annotations

import atexit
import os
import platform
import subprocess
import sys
import threading
import time
from collections import deque
from importlib import metadata as _importlib_metadata
from typing import Any, BinaryIO, Callable, Mapping, Protocol

from hybrid_hil.logs import mcap_format as fmt
from hybrid_hil.logs import ros2
from hybrid_hil.logs.topics import ATTACHMENT_CALIBRATION, ATTACHMENT_CONFIG, METADATA_NAME, TOPICS, Topic
from hybrid_hil.logs.writer import McapFile, RecorderError, media_type  # noqa: F401  (re-exported)

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"


class Sink(Protocol):
    """Receives every recorded message after encoding, on the recorder thread (``Recorder.add_sink``)."""

    def add_channel(self, topic: str, schema_name: str, schema_text: str, encoding: str) -> None: ...

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None: ...


def _stderr_warning(msg: str) -> None:
    try:
        sys.stderr.write(f"hil: warning: {msg}\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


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


class _Deferred:
    """The queue tag of a ``Recorder.deferred`` producer: the topic keys it fills, its expander, and
    (``records``) the factory of its packed path, ``fast`` once built (see ``Recorder.deferred``)."""

    __slots__ = ("keys", "expand", "records", "fast")

    def __init__(self, keys: tuple[str, ...], expand: Callable[[int, Any], Any],
                 records: Callable[..., Any] | None = None) -> None:
        self.keys = keys
        self.expand = expand
        self.records = records
        self.fast: Callable[[int, Any], int] | None = None


class _Probe:
    """Stands in for the file while a packed path is checked: keeps the records it is given."""

    def __init__(self) -> None:
        self.out: list[tuple[int, int, bytes]] = []

    def add_record(self, cid: int, t: int, rec: bytes) -> None:
        self.out.append((cid, t, bytes(rec)))

    def add_records(self, blob: bytes, t: int, cids: tuple[int, ...], starts: tuple[int, ...]) -> None:
        ends = starts[1:] + (len(blob),)
        self.out.extend((cid, t, bytes(blob[a:b])) for cid, a, b in zip(cids, starts, ends))


def _entries_messages(entries: Any) -> int:
    """How many messages queue entries hold (a deferred entry holds one per key of its producer)."""
    return sum(1 if e[0].__class__ is str else len(e[0].keys) for e in entries)


class _Channel:
    __slots__ = ("cid", "encode", "seq", "topic", "key")

    def __init__(self, cid: int, encode: Callable[[int, tuple], bytes], topic: Topic, key: str) -> None:
        self.cid = cid
        self.encode = encode
        self.seq = 0
        self.topic = topic
        self.key = key


class Recorder:
    """Records the run to ``path`` (MCAP, ros2 profile), off the caller's thread.

    ``path``: a file path (created exclusively; ``unique=True`` picks a free
    ``NAME-2.mcap`` ... if it exists, ``overwrite=True`` truncates instead,
    ``append=True`` continues a finished recording), a
    binary file object, or None (no file: only the sinks get the messages).
    ``metadata`` goes into the ``hil`` metadata record and ``attachments``
    (name -> bytes or str) into attachments, both at the start of the file
    (see ``run_description`` for the standard set).  ``frame_ids`` overrides
    the header frame_id per topic key (e.g. ``{"can_rx": "vcan0"}``).

    ``threaded=False`` encodes and writes inside ``put`` (tests, python-can's
    logger).  ``queue_size`` is in queue entries (one per ``put``, one per
    ``deferred`` entry, which may hold several messages): the default holds
    ~8 s of a 1 kHz run (the loop's cycle row, the frames, the truth: ~8 entries
    a cycle).  ``backpressure=True``: a full queue makes ``put`` (and a
    deferred producer) wait for the writer instead of dropping (for simulated clocks).
    ``on_error(msg)`` is called once, on the writer thread, when the
    recording stops for good (default: a warning on stderr).
    ``packed=False``: no packed paths for the deferred producers (``deferred``; the same file, slower:
    for tests and benches that compare the two).
    """

    def __init__(self, path: str | os.PathLike | BinaryIO | None, metadata: Mapping[str, Any] | None = None,
                 attachments: Mapping[str, bytes | str] | None = None, *, threaded: bool = True,
                 queue_size: int = 65536, chunk_size: int = 64 * 1024, flush_interval_s: float = 0.05,
                 frame_ids: Mapping[str, str] | None = None, topics: Mapping[str, Topic] = TOPICS,
                 batch: int = 256, poll_s: float = 0.005, zstd_level: int = 3, backpressure: bool = False,
                 unique: bool = False, overwrite: bool = False, append: bool = False,
                 on_error: Callable[[str], None] | None = _stderr_warning, packed: bool = True) -> None:
        if queue_size < 1:
            raise ValueError(f"queue_size: {queue_size} must be >= 1")
        if batch < 1:
            raise ValueError(f"batch: {batch} must be >= 1")
        for k in (frame_ids or {}):
            if k not in topics:
                raise ValueError(f"frame_ids: unknown topic key {k!r}")
        if path is None or isinstance(path, (str, os.PathLike)):
            self.path: str | None = None if path is None else os.fspath(path)
            self._target: Any = self.path
        else:
            self._target = path
            self.path = str(getattr(path, "name", "<file object>"))
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.attachments: dict[str, bytes] = {}
        for name, data in (attachments or {}).items():
            if not isinstance(data, (bytes, bytearray, memoryview, str)):
                raise ValueError(f"attachments: {name!r} is {type(data).__name__}, not bytes or str")
            self.attachments[str(name)] = data.encode() if isinstance(data, str) else bytes(data)
        self.threaded = threaded
        self.packed = packed
        self.capacity = queue_size
        self.backpressure = backpressure
        self.on_error = on_error
        self._topics = dict(topics)
        self._frame_ids = {k: (frame_ids or {}).get(k, t.frame_id) for k, t in self._topics.items()}
        self._chunk_size = chunk_size
        self._flush_interval = flush_interval_s
        self._zstd_level = zstd_level
        self._unique = unique
        self._overwrite = overwrite
        self._append = append
        self._batch = batch
        self._poll = poll_s
        self._q: deque = deque()
        self._ctrl: deque = deque()
        self._lock = threading.Lock()
        self._sync_lock = threading.Lock()  # threaded=False: one drainer at a time
        self._room = threading.Event()      # set by the writer after it took messages off the queue
        self._file: McapFile | None = None
        self._thread: threading.Thread | None = None
        self._channels: dict[str, _Channel] = {}
        self._schema_ids: dict[str, int] = {}
        self._sinks: list[Any] = []
        self._state = "new"  # new -> open -> closing -> closed
        self._accepting = True  # put() queues (False once closing, or once the recording failed)
        self._sync = False  # put() drains at once (threaded=False and open)
        self.written = 0
        self.dropped = 0
        self.encode_errors = 0
        self.sink_errors = 0
        self.queue_high_water = 0
        self.waits = 0
        """How many times ``put`` waited for room (backpressure)."""
        self.wait_s = 0.0
        self._drops_pending: dict[str, int] = {}
        self._drop_t0 = 0
        self._drop_t1 = 0
        self._error_keys: set[str] = set()
        self._error: BaseException | None = None
        self._notified = False

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> "Recorder":
        if self._state != "new":
            raise RuntimeError("Recorder.start: already started")
        if self._target is not None:
            f = McapFile(self._target, library=f"hybrid-hil {package_version()}", profile=PROFILE,
                         chunk_size=self._chunk_size, flush_interval_s=self._flush_interval,
                         zstd_level=self._zstd_level, unique=self._unique, overwrite=self._overwrite,
                         append=self._append)
            self._file = f
            self.path = f.path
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

    @property
    def file(self) -> BinaryIO | None:
        """The open file object the recording goes to (None without a file)."""
        return None if self._file is None else self._file.file

    @property
    def error(self) -> str | None:
        """Why the recording stopped early (one line), or None."""
        return None if self._error is None else f"recording {self.path} failed: {self._error}"

    @property
    def complete(self) -> bool:
        """Every message put was recorded: no drops, no encode errors, no write failure."""
        return self._error is None and not self.dropped and not self.encode_errors

    def incomplete_reason(self) -> str | None:
        """One line saying what the recording lacks, or None when ``complete``."""
        parts = []
        if self._error is not None:
            parts.append(f"stopped early ({self._error})")
        if self.dropped:
            parts.append(f"{self.dropped} messages dropped")
        if self.encode_errors:
            parts.append(f"{self.encode_errors} messages could not be encoded")
        return None if not parts else f"recording {self.path or '(no file)'} incomplete: " + ", ".join(parts)

    def _atexit(self) -> None:
        try:
            self.close()
        except RecorderError:
            pass

    def close(self, strict: bool = True) -> None:
        """Drain the queue, write the summary and footer.  Idempotent.

        Raises ``RecorderError`` if the recording failed (``strict=False``: never
        raises; see ``error``)."""
        if self._state in ("closing", "closed"):
            return
        self._accepting = False
        self._sync = False
        self._room.set()
        if self._state == "new":
            self._state = "closed"
            return
        atexit.unregister(self._atexit)
        self._state = "closing"
        if self._thread is not None:
            self._thread.join()
        else:
            with self._sync_lock:
                try:
                    self._drain(unbounded=True)
                except Exception as exc:
                    self._fail(exc)
        f = self._file
        try:
            if self._error is None:
                self._report_drops(force=True)
            if f is not None and self._error is None:
                f.add_metadata(METADATA_NAME + ".close", {
                    "written": str(self.written), "dropped": str(self.dropped),
                    "encode_errors": str(self.encode_errors), "queue_high_water": str(self.queue_high_water),
                    "queue_capacity": str(self.capacity), "backpressure_waits": str(self.waits),
                    "stop_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
                f.finish()
        except Exception as exc:
            if self._error is None:
                self._error = exc
                self._notify()
        finally:
            if f is not None and not f.finished:
                f.abandon()
            self._state = "closed"
        if self._error is not None and strict:
            raise RecorderError(self.error) from None

    def __enter__(self) -> "Recorder":
        if self._state == "new":
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sinks -------------------------------------------------------------
    def add_sink(self, sink: Sink) -> None:
        """Attach a sink: ``sink.add_channel(topic, schema_name, schema_text, encoding)`` once per topic
        (for the topics already seen at once), then ``sink.write(topic, log_time_ns, data)`` for every
        message after encoding, both on the recorder thread.  A sink that raises is detached (counted in
        ``sink_errors``, an event recorded); it never stops the recording."""
        def attach(_f: Any) -> None:
            for ch in self._channels.values():
                if not self._sink_call(sink, "add_channel", ch.topic.topic, ch.topic.msg_type,
                                       ros2.definition(ch.topic.msg_type), MESSAGE_ENCODING):
                    return
            self._sinks.append(sink)
        if self._state == "new":
            self._sinks.append(sink)
            return
        self._ctrl.append(attach)
        if self._sync:
            self._sync_drain()

    def _sink_call(self, sink: Any, method: str, *args: Any) -> bool:
        try:
            getattr(sink, method)(*args)
            return True
        except Exception as exc:
            self.sink_errors += 1
            if sink in self._sinks:
                self._sinks.remove(sink)
            self._write_event(args[1] if method == "write" else 0, ros2.ERROR,
                              f"sink {type(sink).__name__} detached: {method} raised {type(exc).__name__}: {exc}")
            return False

    # -- producer side -----------------------------------------------------
    def put(self, key: str, t_ns: int, payload: tuple) -> None:
        """Queue one message (see logs/topics.py for ``key`` and ``payload``).

        Raises ValueError for an unknown key.  A full queue waits for the writer
        (``backpressure``) or drops the message and counts it in ``dropped``; a
        closed or failed recorder drops and counts.
        """
        if key not in self._topics:
            raise ValueError(f"key: unknown topic key {key!r} (see logs/topics.py)")
        q = self._q
        if self._accepting and (len(q) < self.capacity or (self.backpressure and self._wait_room())):
            q.append((key, t_ns, payload))
            if self._sync:
                self._sync_drain()
        else:
            self._drop(key, t_ns)

    def deferred(self, keys: tuple[str, ...] | list[str],
                 expand: Callable[[int, Any], Any]) -> Callable[[int, Any], None]:
        """A cheaper producer: ``put(t_ns, raw)`` queues ``raw`` as it is, one queue entry, and the
        writer thread turns it into messages with ``expand(t_ns, raw)`` -> an iterable of
        ``(key, t_ns, payload)`` (each key one of ``keys``, in the order to record).

        For the loop's per-cycle row (six topics from one tuple) and the frame and truth taps: the
        tuple building moves off the caller's thread, the file is the same as with one ``put``
        per message in that order.  ``raw`` must not change after the call (the writer reads it
        later).  Queue capacity counts entries, so a full queue waits or drops a whole entry;
        a dropped entry counts one dropped message per key in ``keys``; an ``expand`` that
        raises counts ``len(keys)`` encode errors (an event says so, once per producer).

        ``expand.records`` (optional) packs an entry's MCAP message records in one go instead of
        ``expand`` + one encode and one ``add_message`` per message: once the entry's channels
        exist, the writer calls ``records(file, channels, frame_ids, t_ns, raw)`` with a sample
        entry; it returns ``fast(t_ns, raw)`` (or None: not for this shape), which hands the
        packed records to ``file.add_record`` / ``file.add_records``, advances the channels'
        ``seq`` and returns how many messages it wrote, or 0 for an entry it does not take (that
        entry goes through ``expand`` with its errors).  ``fast`` is used only after its records
        for the sample are checked byte for byte against ``expand`` and the encoders, and never
        with sinks attached."""
        keys = tuple(keys)
        for k in keys:
            if k not in self._topics:
                raise ValueError(f"key: unknown topic key {k!r} (see logs/topics.py)")
        tag = _Deferred(keys, expand, getattr(expand, "records", None) if self.packed else None)
        q = self._q
        cap = self.capacity
        backpressure = self.backpressure
        append = q.append

        def put(t_ns: int, raw: Any) -> None:
            if self._accepting and (len(q) < cap or (backpressure and self._wait_room())):
                append((tag, t_ns, raw))
                if self._sync:
                    self._sync_drain()
            else:
                for k in keys:
                    self._drop(k, t_ns)
        return put

    def _sync_drain(self) -> None:
        """threaded=False: write what is queued now; a file that cannot be written stops the recording."""
        with self._sync_lock:
            try:
                self._drain(unbounded=True)
            except RecorderError as exc:
                self._fail(exc)

    def _wait_room(self) -> bool:
        """Wait until the queue has room (backpressure); False if the recorder stopped accepting meanwhile."""
        if self._thread is None or threading.current_thread() is self._thread:
            return True  # synchronous, or the writer itself (a sink): never wait on ourselves
        t0 = time.perf_counter()
        self.waits += 1
        q = self._q
        room = self._room
        while len(q) >= self.capacity:
            room.clear()
            if len(q) < self.capacity:
                break
            if not self._accepting or not self._thread.is_alive():
                self.wait_s += time.perf_counter() - t0
                return False
            room.wait(0.01)
        self.wait_s += time.perf_counter() - t0
        return self._accepting

    def log_event(self, t_ns: int, level: int, name: str, msg: str) -> None:
        """An event or fault on /rosout (levels ros2.DEBUG..FATAL); events may exceed the capacity by 1024."""
        q = self._q
        if self._accepting and len(q) < self.capacity + 1024:
            q.append(("events", t_ns, (int(level), str(name), str(msg))))
            if self._sync:
                self._sync_drain()
        else:
            self._drop("events", t_ns)

    def add_attachment(self, name: str, data: bytes | str, t_ns: int | None = None) -> None:
        """Attach a file later in the run (written by the writer thread, in order)."""
        raw = data.encode() if isinstance(data, str) else bytes(data)
        t = time.time_ns() if t_ns is None else t_ns
        self._ctrl.append(lambda f: f.add_attachment(name, raw, t) if f is not None else None)
        if self._sync:
            self._sync_drain()

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        d = {str(k): str(v) for k, v in data.items()}
        self._ctrl.append(lambda f: f.add_metadata(name, d) if f is not None else None)
        if self._sync:
            self._sync_drain()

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
                self.path or "", (("written", str(self.written)), ("dropped", str(self.dropped)),
                                  ("encode_errors", str(self.encode_errors)), ("queued", str(len(self._q))),
                                  ("queue_high_water", str(self.queue_high_water)),
                                  ("queue_capacity", str(self.capacity))))

    # -- writer side -------------------------------------------------------
    def _channel(self, key: str) -> _Channel:
        topic = self._topics[key]
        f = self._file
        text = ros2.definition(topic.msg_type)
        cid = 0
        if f is not None:
            sid = self._schema_ids.get(topic.msg_type)
            if sid is None:
                sid = self._schema_ids[topic.msg_type] = f.add_schema(topic.msg_type, SCHEMA_ENCODING, text.encode())
            cid = f.add_channel(topic.topic, MESSAGE_ENCODING, sid, {"key": key})
        ch = self._channels[key] = _Channel(cid, ros2.ENCODERS[topic.msg_type](self._frame_ids[key]), topic, key)
        if f is not None:
            ch.seq = f.channel_counts.get(cid, 0)   # 0, or where an appended-to file's channel left off
        for sink in list(self._sinks):
            self._sink_call(sink, "add_channel", topic.topic, topic.msg_type, text, MESSAGE_ENCODING)
        return ch

    def _emit(self, ch: _Channel, t_ns: int, data: bytes) -> None:
        if self._file is not None:
            self._file.add_message(ch.cid, ch.seq, t_ns, data)
        ch.seq += 1
        self.written += 1
        if self._sinks:
            for sink in list(self._sinks):
                self._sink_call(sink, "write", ch.topic.topic, t_ns, data)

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
        self._emit(ch, t_ns, data)

    def _write_deferred(self, tag: _Deferred, t_ns: int, raw: Any) -> None:
        try:
            items = tag.expand(t_ns, raw)
            if items.__class__ is not tuple:
                items = tuple(items)
        except Exception as exc:  # a bad row must not kill the recording
            self.encode_errors += len(tag.keys)
            if not self.threaded:
                raise ValueError(f"{'/'.join(tag.keys)}: cannot expand the deferred entry: {exc}") from None
            name = "+".join(tag.keys)
            if name not in self._error_keys:
                self._error_keys.add(name)
                self._write_event(t_ns, ros2.ERROR, f"cannot expand {name} entry (first of possibly many): {exc}")
            return
        # _write_one and _emit inlined: this is most of what a lockstep run records
        if self._sinks:
            for key, t, payload in items:
                self._write_one(key, t, payload)
            return
        channels = self._channels
        f = self._file
        add = f.add_message if f is not None else None
        written = 0
        try:
            for key, t, payload in items:
                ch = channels.get(key)
                if ch is None or key == "diagnostics":
                    self._write_one(key, t, payload)
                    continue
                try:
                    data = ch.encode(t, payload)
                except Exception:
                    self._write_one(key, t, payload)   # the same error path (counted, an event)
                    continue
                if add is not None:
                    add(ch.cid, ch.seq, t, data)
                ch.seq += 1
                written += 1
        finally:   # a write that fails (disk full) stops the recording: what was written is counted
            self.written += written
        if tag.records is not None and self._file is not None:
            self._install_fast(tag, t_ns, raw)

    def _install_fast(self, tag: _Deferred, t_ns: int, raw: Any) -> None:
        """Build ``tag``'s packed path once its channels exist, checked on the entry just written: its
        records must be the bytes that ``expand`` and the encoders give, else the producer stays on
        the general path.  An entry that does not encode, or that the packer does not take, is no
        sample: the next one is tried."""
        channels = self._channels
        keys = tag.keys
        if any(k not in channels or k == "diagnostics" for k in keys):
            return
        twins = {k: _Channel(channels[k].cid, channels[k].encode, channels[k].topic, k) for k in keys}
        for k, ch in twins.items():
            ch.seq = channels[k].seq
        try:
            expected = []
            for key, t, payload in tag.expand(t_ns, raw):
                ch = twins[key]
                expected.append((ch.cid, t, fmt.message_record(ch.cid, ch.seq, t, t, ch.encode(t, payload))))
                ch.seq += 1
        except Exception:
            return
        for k, ch in twins.items():
            ch.seq = channels[k].seq
        frame_ids = tuple(self._frame_ids[k] for k in keys)
        factory = tag.records
        probe = _Probe()
        try:
            fast = factory(probe, tuple(twins[k] for k in keys), frame_ids, t_ns, raw)
            n = 0 if fast is None else fast(t_ns, raw)
            if fast is not None and not n:
                return                     # not taken (a value the packer refuses): try the next entry
            tag.records = None             # one build per producer
            if n == len(expected) and probe.out == expected:
                tag.fast = factory(self._file, tuple(channels[k] for k in keys), frame_ids, t_ns, raw)
        except Exception:   # a packed path that cannot be built: the general one stays (the same file)
            tag.records = None
            tag.fast = None

    def _write_event(self, t_ns: int, level: int, msg: str) -> None:
        ch = self._channels.get("events") or self._channel("events")
        self._emit(ch, t_ns, ch.encode(t_ns, (level, "recorder", msg)))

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
        if self._error is not None:  # the recording stopped: nothing more goes to the file
            self._ctrl.clear()
            return 0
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
        deferred = self._write_deferred
        sinks = self._sinks
        done = 0
        packed = 0
        try:
            while done < n or (unbounded and q):
                try:
                    key, t_ns, payload = pop()
                except IndexError:
                    break
                done += 1
                if key.__class__ is not str:
                    fast = key.fast   # the packed path (most of a lockstep run), else expand + encode
                    if fast is not None and not sinks:
                        m = fast(t_ns, payload)
                        if m:
                            packed += m
                            continue
                if packed:   # written is exact wherever it is read (the recorder's own diagnostics)
                    self.written += packed
                    packed = 0
                if key.__class__ is str:
                    write(key, t_ns, payload)
                else:
                    deferred(key, t_ns, payload)
        finally:
            self.written += packed
        if done:
            self._room.set()
        if self._drops_pending:
            self._report_drops()
        if f is not None:
            f.maybe_flush(time.monotonic())
        return done

    def _fail(self, exc: BaseException) -> None:
        """The file cannot be written: stop recording (later messages are dropped and counted), say so once."""
        self._error = exc
        self._accepting = False
        with self._lock:
            self.dropped += _entries_messages(self._q)
            self._q.clear()
        self._room.set()
        if self._file is not None:
            self._file.abandon()
        self._notify()

    def _notify(self) -> None:
        if self._notified or self.on_error is None:
            return
        self._notified = True
        try:
            self.on_error(f"{self.error}; the run goes on without recording")
        except Exception:
            pass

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
            self._fail(exc)
