"""python-can file I/O for our MCAP recordings (can_msgs/msg/Frame topics), and exports.

``MCAPWriter`` / ``MCAPReader`` are python-can ``MessageWriter`` /
``MessageReader`` plugins, so with the entry points (pyproject.toml)::

    [project.entry-points."can.io.message_writer"]
    ".mcap" = "logs.canio:MCAPWriter"

    [project.entry-points."can.io.message_reader"]
    ".mcap" = "logs.canio:MCAPReader"

``python -m can.logger -f run.mcap`` records a bus into MCAP, ``python -m
can.player run.mcap`` replays one, and ``can.Logger``/``can.LogReader`` pick
them by suffix.  Received frames go to /can/rx, sent ones (``is_rx=False``)
to /can/tx, with the frame's timestamp as header stamp and log time.

``export_frames(log, "run.asc")`` writes the recorded frames through
python-can's own writers (.asc, .blf, .log, .csv, .trc, ...).
"""
from __future__ import annotations

import os
from typing import Any, Iterable, Iterator, Literal

import can
from can.io.generic import MessageReader, MessageWriter

from hybrid_hil.logs.reader import LogReader, ReadReport
from hybrid_hil.logs.recorder import Recorder

FRAME_TYPE = "can_msgs/msg/Frame"


def to_payload(msg: can.Message) -> tuple:
    """A python-can Message as our can_rx/can_tx payload tuple (classic CAN)."""
    data = bytes(msg.data)
    if len(data) > 8 or msg.is_fd:
        raise ValueError(f"data: CAN FD frame (id 0x{msg.arbitration_id:X}, {len(data)} bytes) "
                         "does not fit can_msgs/msg/Frame")
    return (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame, msg.dlc, data)


def to_message(t_ns: int, payload: tuple, is_rx: bool = True, channel: Any = None) -> can.Message:
    cid, rtr, ext, err, dlc, data = payload
    return can.Message(timestamp=t_ns / 1e9, arbitration_id=cid, is_extended_id=ext, is_remote_frame=rtr,
                       is_error_frame=err, dlc=dlc, data=data, is_rx=is_rx, channel=channel)


class MCAPWriter(MessageWriter):
    """Writes CAN frames into an MCAP file (python-can ``MessageWriter`` / ``Listener``).

    ``channel`` names the header frame_id (default "can0").  Extra
    ``metadata`` (dict) goes into the file's ``hil`` record.  MCAP files cannot
    be appended to.
    """

    def __init__(self, file: Any, append: bool = False, channel: str = "can0",
                 metadata: dict[str, str] | None = None, **kwargs: Any) -> None:
        if append:
            raise ValueError("append: MCAP recordings cannot be appended to")
        if not isinstance(file, (str, os.PathLike)):
            raise ValueError("file: MCAPWriter needs a path, not an open file object")
        meta = {"writer": "hybrid_hil.logs.canio.MCAPWriter", **(metadata or {})}
        self._rec = Recorder(file, meta, threaded=False, frame_ids={"can_rx": str(channel), "can_tx": str(channel)})
        self._rec.start()
        self.path = os.fspath(file)

    def on_message_received(self, msg: can.Message) -> None:
        self._rec.put("can_rx" if msg.is_rx else "can_tx", int(round(msg.timestamp * 1e9)), to_payload(msg))

    def file_size(self) -> int:
        return os.path.getsize(self.path)

    def stop(self) -> None:
        self._rec.close()


class MCAPReader(MessageReader):
    """Iterates the CAN frames of an MCAP recording as python-can Messages, in file order.

    ``direction``: "both" (default), "rx" or "tx".  Frames of any topic with the
    can_msgs/msg/Frame schema are read; a cut or damaged file yields what is
    readable (see ``report`` afterwards).
    """

    def __init__(self, file: Any, direction: Literal["both", "rx", "tx"] = "both", **kwargs: Any) -> None:
        if direction not in ("both", "rx", "tx"):
            raise ValueError(f"direction: {direction!r} is not one of both, rx, tx")
        if not isinstance(file, (str, os.PathLike)):
            raise ValueError("file: MCAPReader needs a path, not an open file object")
        self.path = os.fspath(file)
        if not os.path.exists(self.path):
            raise FileNotFoundError(f"{self.path}: no such file")
        self.direction = direction
        self.report: ReadReport | None = None

    def __iter__(self) -> Iterator[can.Message]:
        r = LogReader(self.path)
        for m in r:
            if m.msg_type != FRAME_TYPE:
                continue
            is_rx = not m.topic.endswith("/tx")
            if (self.direction == "rx" and not is_rx) or (self.direction == "tx" and is_rx):
                continue
            yield to_message(m.log_time, m.data, is_rx=is_rx)
        self.report = r.report

    def stop(self) -> None:
        pass


def frames(log: str | os.PathLike, direction: Literal["both", "rx", "tx"] = "both") -> Iterator[can.Message]:
    """The recorded CAN frames as python-can Messages (timestamps in s, as recorded)."""
    return iter(MCAPReader(log, direction=direction))


def export_frames(log: str | os.PathLike, out: str | os.PathLike,
                  direction: Literal["both", "rx", "tx"] = "both", **writer_kwargs: Any) -> int:
    """Write the frames of ``log`` to ``out`` through python-can's writer for its suffix
    (.asc, .blf, .log, .csv, .trc, .txt, .mcap); returns the number of frames."""
    suffix = os.path.splitext(os.fspath(out))[1].lower()
    if suffix == ".mcap":
        writer: MessageWriter = MCAPWriter(out, **writer_kwargs)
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
    with MCAPWriter(path, **kwargs) as w:
        for msg in messages:
            w.on_message_received(msg)
            n += 1
    return n
