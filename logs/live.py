"""The live view: the recording's topics served over the Foxglove WebSocket protocol (foxglove-sdk).

A recorder sink (``Recorder.add_sink``): it gets every topic once
(``add_channel(topic, schema_name, schema_text, encoding)``) and every message
after encoding (``write(topic, log_time_ns, data)``), on the recorder's
thread, and serves them, byte for byte, on a Foxglove WebSocket server
(``foxglove.start_server`` on its own ``foxglove.Context``, so nothing else
in the process is published): the same topics, the same ``ros2msg`` schemas
and the same CDR bytes as the MCAP file.  Foxglove (desktop or web: "Open
connection" -> "Foxglove WebSocket" -> ``ws://127.0.0.1:8765``) plots them
live with the shipped layout (logs/foxglove_layout.json).

Nothing here may slow the control loop, not even through the recorder (in
lockstep the loop waits for a recorder that falls behind): ``write`` only
appends to a bounded queue, or drops the message and counts it in
``dropped`` when the queue is full; a publisher thread of its own hands the
queue to the SDK, whose server keeps a bounded backlog per client and drops
the oldest message for a slow client.  ``channels`` are never dropped.  ``max_rate_hz`` caps each
topic's rate (by log time; events and diagnostics are exempt), skipping and counting the rest in
``decimated``: the recording keeps every message, the live view need not.
"""
from __future__ import annotations

import threading
import time
from collections import deque

from hybrid_hil.drivers.errors import HilError

DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 250.0
"""Default cap on each topic's live rate (``--live-rate``): a 1 kHz loop records ~7000 messages a second,
more than a plot needs and enough to cost a wall-clock loop on a small host (bench/live_cost.py)."""
UNDECIMATED = frozenset(("/rosout", "/diagnostics"))


class LiveError(HilError):
    """The live view could not start (foxglove-sdk missing, port in use, ...); one line."""


class FoxgloveLive:
    """A recorder sink serving every recorded message over the Foxglove WebSocket protocol.

    ``port=0`` picks a free port (see ``port`` after construction).  ``queue_size``
    is in messages: at 1 kHz the loop records about ten a cycle, so the default
    holds about 0.4 s of a run before it drops.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *, queue_size: int = 4096,
                 backlog: int = 4096, name: str = "hybrid-hil", poll_s: float = 0.005,
                 publish: bool = True, max_rate_hz: float = 0.0) -> None:
        try:
            import foxglove
        except ImportError:
            raise LiveError("--live needs the foxglove-sdk package: pip install 'hybrid-hil[live]'") from None
        if queue_size < 1:
            raise ValueError(f"queue_size: {queue_size} must be >= 1")
        self._foxglove = foxglove
        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx,
                                                 message_backlog_size=backlog)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own types (port in use, bad host)
            raise LiveError(f"--live: cannot serve on {host}:{port}: {str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}") from None
        self.host = host
        self.port: int = self._server.port
        self.capacity = queue_size
        self.sent = 0
        self.dropped = 0
        self.decimated = 0
        self._min_gap_ns = round(1e9 / max_rate_hz) if max_rate_hz and max_rate_hz > 0 else 0
        """A topic's messages closer than this (log time) to its last one served are skipped and counted in
        ``decimated`` (0: every message); events and diagnostics are never skipped."""
        self._next_ns: dict[str, int] = {}
        self._q: deque = deque()
        self._ctrl: deque = deque()
        self._channels: dict[str, object] = {}
        self.topics: dict[str, str] = {}
        """topic -> schema name, as advertised."""
        self._poll = poll_s
        self._closing = False
        self._thread: threading.Thread | None = None
        if publish:     # False: no publisher thread (the queue only fills: tests of the sink alone)
            self._thread = threading.Thread(target=self._run, name="hil-live", daemon=True)
            self._thread.start()
        self._closed = False

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "", "::") else self.host
        return f"ws://{host}:{self.port}"

    # -- the sink interface (recorder thread): cheap, never blocks ---------------------
    def add_channel(self, topic: str, schema_name: str, schema_text: str, encoding: str) -> None:
        self.topics[topic] = schema_name
        self._ctrl.append((topic, schema_name, schema_text, encoding))

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        gap = self._min_gap_ns
        if gap and topic not in UNDECIMATED:
            nxt = self._next_ns.get(topic, 0)
            if log_time_ns < nxt:
                self.decimated += 1
                return
            self._next_ns[topic] = nxt + gap if log_time_ns - nxt < gap else log_time_ns + gap   # keep the cadence
        q = self._q
        if len(q) < self.capacity and not self._closing:
            q.append((topic, log_time_ns, data))
        else:
            self.dropped += 1

    # -- the publisher thread ------------------------------------------------------------
    def _make_channel(self, topic: str, schema_name: str, schema_text: str, encoding: str) -> None:
        fg = self._foxglove
        schema = fg.Schema(name=schema_name, encoding="ros2msg",
                           data=schema_text.encode() if isinstance(schema_text, str) else bytes(schema_text))
        self._channels[topic] = fg.Channel(topic, schema=schema, message_encoding=encoding, context=self._ctx)

    def _publish(self) -> int:
        ctrl = self._ctrl
        while ctrl:
            self._make_channel(*ctrl.popleft())
        q = self._q
        channels = self._channels
        n = 0
        while q:
            topic, t_ns, data = q.popleft()
            ch = channels.get(topic)
            if ch is None:
                while ctrl:         # its channel was announced after this pass began
                    self._make_channel(*ctrl.popleft())
                ch = channels.get(topic)
                if ch is None:      # a message of a topic never announced: count, skip
                    self.dropped += 1
                    continue
            ch.log(data if data.__class__ is bytes else bytes(data), log_time=t_ns)
            n += 1
            if not n & 63:
                time.sleep(0)   # hand the GIL back now and then: the control loop shares this interpreter
        self.sent += n
        return n

    def _run(self) -> None:
        sleep = time.sleep
        while not self._closing:
            if not self._publish():
                sleep(self._poll)
        self._publish()

    def close(self) -> None:
        """Publish what is queued, then stop the server.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._closing = True
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        try:
            self._server.stop()
        except Exception:  # noqa: BLE001 - stopping is best effort at the end of a run
            pass

    def stats(self) -> dict[str, int]:
        return {"sent": self.sent, "dropped": self.dropped, "decimated": self.decimated, "queued": len(self._q)}
