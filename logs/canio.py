"""python-can file I/O for our MCAP recordings (CAN and CAN FD frame topics), and exports.

``MCAPWriter`` / ``MCAPReader`` are python-can ``MessageWriter`` /
``MessageReader`` plugins, so with the entry points (pyproject.toml)::

    [project.entry-points."can.io.message_writer"]
    ".mcap" = "hybrid_hil.logs.canio:MCAPWriter"

    [project.entry-points."can.io.message_reader"]
    ".mcap" = "hybrid_hil.logs.canio:MCAPReader"

``python -m can.logger -f run.mcap`` records a bus into MCAP, ``python -m
can.player run.mcap`` replays one, and ``can.Logger``/``can.LogReader`` pick
them by suffix.  Both take a path or a binary file object (the writer never
seeks, so a pipe works too).  They pass python-can's own format test
harness (``ReaderWriterTest``; tests/logs/test_canio_harness.py).

How frames are filed:

- classic frames on ``can_msgs/msg/Frame`` topics, CAN FD frames (with their
  bit-rate-switch and error-state flags) on ``hil_msgs/msg/CanFdFrame``
  topics: ``/can/rx``, ``/can/tx``, ``/can/fd/rx``, ``/can/fd/tx``;
- the frame's channel (``msg.channel``) is the header frame_id of each frame
  and comes back as ``msg.channel`` (a decimal frame_id as an int, "" as None);
- direction is relative to this recorder: a frame handed to ``MCAPWriter`` by
  ``can.Logger`` was *received* by it, whoever sent it, so by default every
  frame goes to ``rx`` (python-can marks frames of another process on the same
  host ``is_rx=False``: SocketCAN's local loopback; filing by that flag put a
  whole ``can.logger`` session under /can/tx).  ``MCAPWriter(...,
  use_is_rx=True)`` files by ``msg.is_rx`` instead, for frames whose
  direction the caller knows (our own exports do this);
- the timestamp (s, float) becomes the log time in integer ns, chosen so that
  it reads back as the same float;
- a frame that cannot be recorded is counted (``unrecorded``) and reported
  through ``on_error`` (a logged warning): it never ends the recording.

``append=True`` continues a finished recording: its summary is read, the
file is cut at its data end, new chunks follow, and a new summary lists old
and new (the same channels go on, sequence numbers continue).  A file
without a footer (killed, cut) cannot be appended to (ValueError, one line).

``export_frames(log, "run.asc")`` writes the recorded frames through
python-can's own writers (.asc, .blf, .log, .csv, .trc, ...), channel included.
"""
from __future__ import annotations

import logging
import os
import time
from typing import Any, Iterable, Iterator, Literal

import can
from can.io.generic import MessageReader, MessageWriter

from hybrid_hil.logs import ros2
from hybrid_hil.logs.reader import LogReader, ReadReport
from hybrid_hil.logs.recorder import Recorder, RecorderError

FRAME_TYPE = "can_msgs/msg/Frame"
FD_FRAME_TYPE = "hil_msgs/msg/CanFdFrame"
FRAME_TYPES = (FRAME_TYPE, FD_FRAME_TYPE)
log = logging.getLogger(__name__)


def channel_label(channel: Any) -> str:
    """python-can's ``msg.channel`` as a header frame_id: None -> "", else ``str``."""
    return "" if channel is None else str(channel)


def channel_value(frame_id: str) -> Any:
    """A header frame_id back as python-can's channel: "" -> None, decimal -> int, else the string."""
    if frame_id == "":
        return None
    if frame_id.isdigit() and (frame_id == "0" or not frame_id.startswith("0")):
        return int(frame_id)
    return frame_id


def time_ns(timestamp: float) -> int:
    """Integer ns for a python-can timestamp, the one that reads back as the same float (``ns / 1e9``)."""
    n = round(timestamp * 1e9)
    for d in (0, -1, 1, -2, 2, -3, 3):
        if (n + d) / 1e9 == timestamp:
            return n + d
    return n


def to_payload(msg: can.Message, channel: Any = None) -> tuple[str, tuple]:
    """(``"can"`` or ``"canfd"``, payload tuple) of a python-can Message (logs/topics.py layouts).

    ``channel`` (a frame_id string) is appended as the 7th item when given."""
    data = bytes(msg.data)
    if msg.is_fd:
        p: tuple = (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.bitrate_switch,
                    msg.error_state_indicator, data)
        kind = "canfd"
    else:
        if len(data) > 8:
            raise ValueError(f"data: classic CAN frame (id 0x{msg.arbitration_id:X}) with {len(data)} bytes")
        p = (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame, msg.dlc, data)
        kind = "can"
    return kind, (p + (channel,) if channel is not None else p)


def to_message(t_ns: int, payload: tuple, is_rx: bool = True, channel: Any = None, fd: bool = False) -> can.Message:
    if fd:
        cid, ext, err, brs, esi, data = payload[:6]
        return can.Message(timestamp=t_ns / 1e9, arbitration_id=cid, is_extended_id=ext, is_error_frame=err,
                           is_fd=True, bitrate_switch=brs, error_state_indicator=esi, dlc=len(data), data=data,
                           is_rx=is_rx, channel=channel)
    cid, rtr, ext, err, dlc, data = payload[:6]
    return can.Message(timestamp=t_ns / 1e9, arbitration_id=cid, is_extended_id=ext, is_remote_frame=rtr,
                       is_error_frame=err, dlc=dlc, data=data, is_rx=is_rx, channel=channel)


class MCAPWriter(MessageWriter):
    """Writes CAN and CAN FD frames into an MCAP file (python-can ``MessageWriter`` / ``Listener``).

    ``file``: a path (created or truncated, as python-can's writers do) or a
    binary file object (closed by ``stop``).  ``channel``: the channel label
    for frames whose ``msg.channel`` is None (default: none).  ``use_is_rx``:
    file by ``msg.is_rx`` rather than as received (see the module docstring).
    Extra ``metadata`` (dict) goes into the file's ``hil`` record.
    ``append=True`` continues a finished file (see the module docstring).
    """

    def __init__(self, file: Any, append: bool = False, channel: Any = None,
                 metadata: dict[str, str] | None = None, use_is_rx: bool = False, **kwargs: Any) -> None:
        if append and not isinstance(file, (str, os.PathLike)):
            raise ValueError("append: appending needs a path (the summary at the end is read and rewritten)")
        if not isinstance(file, (str, os.PathLike)) and "b" not in getattr(file, "mode", "b"):
            raise ValueError("file: MCAP is binary: open the file with 'wb'")
        meta = {"writer": "hybrid_hil.logs.canio.MCAPWriter", **(metadata or {})}
        self._rec = Recorder(file, meta, threaded=False, overwrite=True, append=append,
                             on_error=self._recording_failed)
        try:
            self._rec.start()
        except RecorderError as exc:
            raise ValueError(f"file: {exc}") from None
        self.path = self._rec.path
        self.file = self._rec.file
        self._default_channel = None if channel is None else channel_label(channel)
        self.use_is_rx = use_is_rx
        self.unrecorded = 0
        """Frames that could not be recorded (counted, reported through ``on_error``)."""

    def on_message_received(self, msg: can.Message) -> None:
        try:
            ch = self._default_channel if msg.channel is None else channel_label(msg.channel)
            kind, payload = to_payload(msg, "" if ch is None else ch)
            tx = self.use_is_rx and not msg.is_rx
            self._rec.put(f"{kind}_{'tx' if tx else 'rx'}", time_ns(msg.timestamp), payload)
        except Exception as exc:  # one frame must never end a recording (a Notifier thread dies on a raise)
            self.unrecorded += 1
            self.on_error(exc)

    def on_error(self, exc: Exception) -> None:
        """A frame that could not be recorded: logged (the first ten, then every 1000th), never raised."""
        if self.unrecorded <= 10 or self.unrecorded % 1000 == 0:
            log.warning("MCAPWriter: frame %d not recorded: %s", self.unrecorded, exc)

    def _recording_failed(self, msg: str) -> None:
        log.error("MCAPWriter: %s", msg)

    def log_event(self, message: str, timestamp: float | None = None) -> None:
        """A comment, as an INFO event on /rosout (python-can writers' ``log_event``)."""
        t = time.time() if timestamp is None else timestamp
        self._rec.log_event(time_ns(t), ros2.INFO, "comment", str(message))

    def file_size(self) -> int:
        f = self._rec._file
        return 0 if f is None else f.offset

    def stop(self) -> None:
        self._rec.close()


class MCAPReader(MessageReader):
    """Iterates the CAN and CAN FD frames of an MCAP recording as python-can Messages, in file order.

    ``file``: a path or a binary file object (closed by ``stop``).
    ``direction``: "both" (default), "rx" or "tx".  Frames of any topic with
    the can_msgs/msg/Frame or hil_msgs/msg/CanFdFrame schema are read (a topic
    ending in ``/tx`` is sent, any other received); a cut or damaged file
    yields what is readable (see ``report`` afterwards).
    """

    def __init__(self, file: Any, direction: Literal["both", "rx", "tx"] = "both", **kwargs: Any) -> None:
        if direction not in ("both", "rx", "tx"):
            raise ValueError(f"direction: {direction!r} is not one of both, rx, tx")
        if isinstance(file, (str, os.PathLike)):
            self.path = os.fspath(file)
            if not os.path.exists(self.path):
                raise FileNotFoundError(f"{self.path}: no such file")
            self.file = open(self.path, "rb")
        else:
            if "b" not in getattr(file, "mode", "b"):
                raise ValueError("file: MCAP is binary: open the file with 'rb'")
            self.file = file
            self.path = str(getattr(file, "name", "<file object>"))
        self.direction = direction
        self.report: ReadReport | None = None

    def __iter__(self) -> Iterator[can.Message]:
        r = LogReader(self.file, decode=False)
        direction = self.direction
        decoders = {t: ros2.DECODERS[t] for t in FRAME_TYPES}
        frame_id = ros2.header_frame_id
        channels: dict[str, Any] = {}
        for m in r:
            if m.msg_type not in FRAME_TYPES or not isinstance(m.data, (bytes, bytearray, memoryview)):
                continue
            is_rx = not m.topic.endswith("/tx")
            if (direction == "rx" and not is_rx) or (direction == "tx" and is_rx):
                continue
            try:
                payload = decoders[m.msg_type](m.data)
                label = frame_id(m.data)
            except ros2.DecodeError:
                r.report.undecodable += 1
                continue
            ch = channels.get(label)
            if ch is None and label not in channels:
                ch = channels[label] = channel_value(label)
            yield to_message(m.log_time, payload, is_rx=is_rx, channel=ch, fd=m.msg_type == FD_FRAME_TYPE)
        self.report = r.report

    def stop(self) -> None:
        self.file.close()


def frames(log: str | os.PathLike, direction: Literal["both", "rx", "tx"] = "both") -> Iterator[can.Message]:
    """The recorded CAN (and CAN FD) frames as python-can Messages (timestamps in s, as recorded)."""
    r = MCAPReader(log, direction=direction)
    try:
        yield from r
    finally:
        r.stop()


def export_frames(log: str | os.PathLike, out: str | os.PathLike,
                  direction: Literal["both", "rx", "tx"] = "both", **writer_kwargs: Any) -> int:
    """Write the frames of ``log`` to ``out`` through python-can's writer for its suffix
    (.asc, .blf, .log, .csv, .trc, .txt, .mcap); returns the number of frames."""
    suffix = os.path.splitext(os.fspath(out))[1].lower()
    if suffix == ".mcap":
        writer: MessageWriter = MCAPWriter(out, use_is_rx=True, **writer_kwargs)
    else:
        try:
            writer = can.Logger(os.fspath(out), **writer_kwargs)
        except ValueError as exc:
            raise ValueError(f"out: {exc}") from None
    n = 0
    try:
        for msg in frames(log, direction):
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    return n


def write_frames(path: str | os.PathLike, messages: Iterable[can.Message], **kwargs: Any) -> int:
    """Record python-can Messages into an MCAP file; returns how many."""
    n = 0
    kwargs.setdefault("use_is_rx", True)
    with MCAPWriter(path, **kwargs) as w:
        for msg in messages:
            w.on_message_received(msg)
            n += 1
    return n
