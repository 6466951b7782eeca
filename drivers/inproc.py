"""An in-process python-can bus: peers in one process, no copies, no threads of its own.

python-can's ``virtual`` interface deep-copies every message for every
receiver, which costs more than the rest of a lockstep control cycle.  This
bus hands each receiver the same (immutable by convention) ``Message``
through a deque.  It is a real ``BusABC``: ``recv()`` timeouts and filtering
are python-can's own, and it is registered as the python-can interface
``hil_inproc`` so ``-i hil_inproc -c NAME`` works anywhere an interface is named.
Receivers must not mutate the messages they get.

The lean path (``send_frame`` / ``recv_frame``): a peer that knows it sends
a classic (or FD) data frame with a standard ID hands the bus only the ID and
the data bytes; the bus queues a ``Frame`` (arbitration_id, data,
timestamp), a tuple that answers the ``can.Message`` attributes a reader of
such a frame asks (``is_fd``, ``dlc``, ``is_error_frame``, ...), so a frame tap
sees the same fields.  ``recv_frame`` hands queued items over as they are
(``Frame`` or ``can.Message``) and does not filter; ``recv()`` turns a
``Frame`` into the ``can.Message`` python-can would have delivered, so every
other reader of the bus sees python-can's type.  The drivers
(drivers/ports.py) use the lean path on this bus: it spares a ``can.Message``
construction per frame, which costs as much as the frame's codec and E2E
check together.  The bytes, IDs and order on the bus are the same.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import NamedTuple

import can

_channels: dict[str, list["InProcessBus"]] = {}
_channels_lock = threading.Lock()


_new_frame = tuple.__new__      # a Frame without NamedTuple's generated __new__ (a Python call per frame)


class Frame(NamedTuple):
    """A classic CAN data frame with an 11-bit ID on the lean path: what ``can.Message`` would say of it."""

    arbitration_id: int
    data: bytes
    timestamp: float
    is_fd = False
    bitrate_switch = False
    error_state_indicator = False
    is_extended_id = False
    is_error_frame = False
    is_remote_frame = False

    @property
    def dlc(self) -> int:
        return len(self.data)

    def to_message(self, channel: str | None = None) -> can.Message:
        return can.Message(timestamp=self.timestamp, arbitration_id=self.arbitration_id, data=self.data,
                           is_extended_id=False, is_fd=self.is_fd, bitrate_switch=self.bitrate_switch,
                           channel=channel)


class FdFrame(Frame):
    """A CAN FD data frame (bit-rate switch on) with an 11-bit ID on the lean path."""

    __slots__ = ()
    is_fd = True
    bitrate_switch = True


class InProcessBus(can.BusABC):
    def __init__(self, channel: str = "hil", receive_own_messages: bool = False, **kwargs) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel = str(channel)
        self.channel_info = f"in-process channel {self.channel!r}"
        self.receive_own_messages = receive_own_messages
        self._queue: deque[can.Message] = deque()
        self.lean_queue = self._queue
        """The lean path's receive queue itself (``Frame``s and ``can.Message``s, as ``recv_frame`` hands them
        over): a reader on this bus's own thread may pop it directly (drivers/ports.py drains it so)."""
        self._ready = threading.Condition(threading.Lock())
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(self.channel, [])
            self._peers.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        msg.timestamp = time.time()
        msg.channel = self.channel
        for peer in self._peers:
            if peer is self and not self.receive_own_messages:
                continue
            peer._queue.append(msg)
            if peer._waiting:
                with peer._ready:
                    peer._ready.notify()

    def send_frame(self, arbitration_id: int, data: bytes, _kind: type = Frame) -> Frame:
        """The lean send: a classic data frame, standard ID; returns what was queued (for a tap).  The one
        fan-out of both lean sends (``send_fd_frame`` passes ``FdFrame``): one call per frame."""
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        frame = _new_frame(_kind, (arbitration_id, data, time.time()))   # time.time looked up here: patchable
        for peer in self._peers:
            if peer is self and not self.receive_own_messages:
                continue
            peer._queue.append(frame)
            if peer._waiting:
                with peer._ready:
                    peer._ready.notify()
        return frame

    def send_fd_frame(self, arbitration_id: int, data: bytes) -> Frame:
        """The lean send of a CAN FD data frame (bit-rate switch), standard ID."""
        return self.send_frame(arbitration_id, data, FdFrame)

    def recv_frame(self, timeout: float | None = None) -> "Frame | can.Message | None":
        """The lean receive: the next queued item as it is (a ``Frame`` or a ``can.Message``), unfiltered."""
        queue = self._queue
        if queue:
            return queue.popleft()
        if timeout is not None and timeout <= 0.0:
            return None
        return self._wait(timeout)

    _waiting = False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # fast path: a frame is waiting and there is nothing to filter (BusABC.recv would add only
        # its timeout bookkeeping and a level-9 debug log call); anything else is BusABC's own recv
        if self._queue and self._filters is None:
            item = self._queue.popleft()
            return item if item.__class__ is can.Message else self._message(item)
        return super().recv(timeout)

    def _message(self, item) -> can.Message:
        return item.to_message(self.channel) if isinstance(item, Frame) else item

    def _recv_internal(self, timeout: float | None):
        queue = self._queue
        if queue:
            return self._message(queue.popleft()), False
        if timeout is not None and timeout <= 0.0:
            return None, False
        item = self._wait(timeout)
        return (None if item is None else self._message(item)), False

    def _wait(self, timeout: float | None):
        """Block until an item is queued or `timeout` passes; the item, or None."""
        queue = self._queue
        with self._ready:
            self._waiting = True
            try:
                if not queue:
                    self._ready.wait(timeout)
            finally:
                self._waiting = False
        if queue:
            return queue.popleft()
        return None

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            with _channels_lock:
                if self in self._peers:
                    self._peers.remove(self)
                if not self._peers:
                    _channels.pop(self.channel, None)
        super().shutdown()
