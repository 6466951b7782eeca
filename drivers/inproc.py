"""An in-process python-can bus: peers in one process, no copies, no threads of its own.

python-can's ``virtual`` interface deep-copies every message for every
receiver, which costs more than the rest of a lockstep control cycle.  This
bus hands each receiver the same (immutable by convention) ``Message``
through a deque.  It is a real ``BusABC``: ``recv()`` timeouts and filtering
are python-can's own, and it is registered as the python-can interface
``hil_inproc`` so ``-i hil_inproc -c NAME`` works anywhere an interface is named.
Receivers must not mutate the messages they get.
"""
from __future__ import annotations

import threading
import time
from collections import deque

import can

_channels: dict[str, list["InProcessBus"]] = {}
_channels_lock = threading.Lock()


class InProcessBus(can.BusABC):
    def __init__(self, channel: str = "hil", receive_own_messages: bool = False, **kwargs) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel = str(channel)
        self.channel_info = f"in-process channel {self.channel!r}"
        self.receive_own_messages = receive_own_messages
        self._queue: deque[can.Message] = deque()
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

    _waiting = False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # fast path: a frame is waiting and there is nothing to filter (BusABC.recv would add only
        # its timeout bookkeeping and a level-9 debug log call); anything else is BusABC's own recv
        if self._queue and self._filters is None:
            return self._queue.popleft()
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None):
        queue = self._queue
        if queue:
            return queue.popleft(), False
        if timeout is not None and timeout <= 0.0:
            return None, False
        with self._ready:
            self._waiting = True
            try:
                if not queue:
                    self._ready.wait(timeout)
            finally:
                self._waiting = False
        if queue:
            return queue.popleft(), False
        return None, False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            with _channels_lock:
                if self in self._peers:
                    self._peers.remove(self)
                if not self._peers:
                    _channels.pop(self.channel, None)
        super().shutdown()
