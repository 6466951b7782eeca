"""The live view (issue 15): a running ``hil run --live`` serves the recording's topics over the Foxglove
WebSocket protocol; a client speaking the protocol subscribes and decodes what it gets against the
advertised schemas, and it is the recording, byte for byte."""
from __future__ import annotations

import json
import queue
import struct
import subprocess
import sys
import threading
import time

import pytest

websockets_sync = pytest.importorskip("websockets.sync.client")
pytest.importorskip("foxglove")
from mcap_ros2._dynamic import generate_dynamic  # noqa: E402

from hybrid_hil.logs.live import FoxgloveLive  # noqa: E402
from hybrid_hil.logs.topics import TOPICS  # noqa: E402

# foxglove-sdk >= 0.x serves the protocol under the name foxglove.sdk.v1 (Foxglove: wire-identical to
# foxglove.websocket.v1, which it no longer accepts in the handshake); a client offers both, as Foxglove does
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01


def _stderr_lines(proc) -> "queue.Queue[str]":
    q: queue.Queue[str] = queue.Queue()

    def pump():
        for line in proc.stderr:
            q.put(line)
        q.put("")
    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_for_url(lines, proc, timeout=60.0) -> str:
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        try:
            line = lines.get(timeout=0.5)
        except queue.Empty:
            continue
        seen.append(line)
        if "live view on ws://" in line:
            return line.split("live view on ", 1)[1].split()[0]
        if line == "" and proc.poll() is not None:
            break
    raise AssertionError(f"no live-view line on stderr: {''.join(seen)!r}")


class FoxgloveClient:
    """The protocol's client side, as Foxglove speaks it: advertise -> subscribe -> binary message data."""

    def __init__(self, url: str) -> None:
        # close_timeout: the server need not answer the close handshake at once (websockets waits 10 s)
        self.ws = websockets_sync.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=20, max_size=None,
                                          close_timeout=1).__enter__()
        assert self.ws.subprotocol in SUBPROTOCOLS
        self.channels: dict[int, dict] = {}
        self.subs: dict[int, int] = {}
        self.decoders: dict[int, object] = {}
        self.server_info = None
        self.messages: dict[str, list[tuple[int, bytes, object]]] = {}
        self.advertised_at: dict[int, float] = {}
        self.resubscribed = 0

    def _new_sub(self, cid: int) -> dict:
        self._next_sub = getattr(self, "_next_sub", 0) + 1
        sub_id = self._next_sub
        self.subs[sub_id] = cid
        return {"id": sub_id, "channelId": cid}

    def _send(self, msg: dict) -> None:
        try:
            self.ws.send(json.dumps(msg))
        except Exception:   # noqa: BLE001 - the server is closing at the end of the run
            pass

    def resubscribe_silent(self, after_s: float = 1.0) -> None:
        """A channel advertised over `after_s` ago that sent nothing: subscribe again (counted).

        Seen once in ~12 full-suite runs: one of the run's channels delivered nothing while the
        others streamed; whether the SDK lost the subscription is not traced, so the client (as an
        application would) asks again rather than the test waiting out its timeout."""
        now = time.monotonic()
        got = {cid for cid in self.subs.values() if self.channels[cid]["topic"] in self.messages}
        silent = [cid for cid, t in self.advertised_at.items() if cid not in got and now - t > after_s]
        if silent:
            self.resubscribed += len(silent)
            old = [sid for sid, cid in self.subs.items() if cid in silent]
            self._send({"op": "unsubscribe", "subscriptionIds": old})     # never two subscriptions at once
            for sid in old:
                del self.subs[sid]
            for cid in silent:
                self.advertised_at[cid] = now
            self._send({"op": "subscribe", "subscriptions": [self._new_sub(cid) for cid in silent]})

    def _on_text(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            new = []
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
                self.advertised_at[ch["id"]] = time.monotonic()
                assert ch["schemaEncoding"] == "ros2msg" and ch["encoding"] == "cdr"
                self.decoders[ch["id"]] = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
                new.append(self._new_sub(ch["id"]))
            self._send({"op": "subscribe", "subscriptions": new})

    def _on_binary(self, data: bytes) -> None:
        assert data[0] == OP_MESSAGE_DATA
        sub_id, log_time = struct.unpack_from("<IQ", data, 1)
        payload = data[13:]
        cid = self.subs.get(sub_id)
        if cid is None:
            return          # in flight for a subscription given up (resubscribe_silent)
        ch = self.channels[cid]
        decoded = self.decoders[cid](payload)       # against the advertised schema
        self.messages.setdefault(ch["topic"], []).append((log_time, payload, decoded))

    def run_until(self, done, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done(self):
            self.resubscribe_silent()
            try:
                frame = self.ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:   # noqa: BLE001 - the server went away at the end of the run
                break
            (self._on_text if isinstance(frame, str) else self._on_binary)(frame)

    def __enter__(self) -> "FoxgloveClient":
        return self

    def __exit__(self, *exc) -> None:
        self.ws.close()


def test_a_running_hil_run_serves_the_recording_live(tmp_path):
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        # lockstep (the default): the run's outcome does not hang on this loaded host's scheduling; the
        # client connects while the rig calibrates, before the loop's first message
        [sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig7", "--live", "0",
         "--duration", "4", "--quiet", "--json", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = _stderr_lines(proc)
        url = _wait_for_url(lines, proc)
        assert url.startswith("ws://127.0.0.1:")
        wanted = ("/controller/state", "/loop/timing", "/wrist/wrench", "/joint_states")
        with FoxgloveClient(url) as client:
            client.run_until(lambda c: all(len(c.messages.get(t, ())) >= 200 for t in wanted), timeout=90)
        stdout, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stdout
    summary = json.loads(stdout)
    assert client.server_info is not None
    for t in wanted:
        assert len(client.messages.get(t, ())) >= 200, (t, {k: len(v) for k, v in client.messages.items()})
    # decoded values are the controller's: S of fig7, ticks counting up, finite forces
    states = [d for _, _, d in client.messages["/controller/state"]]
    assert all(list(s.selection) == [1.0, 0.0] for s in states)
    ticks = [s.tick for s in states]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    timing = [d for _, _, d in client.messages["/loop/timing"]]
    assert all(t.period_ns > 0 for t in timing[1:])
    # the same topics, schemas and bytes as the recording
    from mcap.reader import make_reader
    with open(out, "rb") as f:
        reader = make_reader(f)
        summ = reader.get_summary()
        file_channels = {ch.topic: summ.schemas[ch.schema_id] for ch in summ.channels.values()}
        by_time = {}
        for schema, channel, message in reader.iter_messages(topics=["/controller/state"]):
            by_time[message.log_time] = message.data
    for ch in client.channels.values():
        assert ch["topic"] in file_channels
        schema = file_channels[ch["topic"]]
        assert ch["schemaName"] == schema.name and ch["schema"] == schema.data.decode()
    for log_time, payload, _ in client.messages["/controller/state"]:
        assert by_time[log_time] == payload
    live = summary["live"]
    assert live["sent"] + live["dropped"] + live["decimated"] == summary["recorder"]["written"]
    assert live["decimated"] > 0            # 250 Hz a topic of a 1 kHz loop (--live-rate)


def test_the_sink_drops_and_counts_rather_than_blocking():
    live = FoxgloveLive("127.0.0.1", 0, queue_size=10, publish=False)   # nobody takes from the queue
    try:
        live.add_channel("/loop/timing", "hil_msgs/msg/LoopTiming", "uint64 tick\n", "cdr")
        for i in range(1000):
            live.write("/loop/timing", i, b"x" * 16)
        assert live.stats() == {"sent": 0, "dropped": 990, "decimated": 0, "queued": 10}
        assert live.topics == {"/loop/timing": "hil_msgs/msg/LoopTiming"}
    finally:
        live.close()


def test_the_rate_cap_skips_by_log_time_and_never_events():
    live = FoxgloveLive("127.0.0.1", 0, queue_size=100_000, publish=False, max_rate_hz=250.0)
    try:
        for i in range(1000):                       # 1 s of a 1 kHz topic, and of events
            live.write("/loop/timing", i * 1_000_000, b"t")
            live.write("/rosout", i * 1_000_000, b"e")
        s = live.stats()
        assert s["queued"] == 250 + 1000 and s["decimated"] == 750 and s["dropped"] == 0
    finally:
        live.close()


def test_a_port_in_use_is_one_line():
    from hybrid_hil.logs.live import LiveError
    first = FoxgloveLive("127.0.0.1", 0, publish=False)
    try:
        with pytest.raises(LiveError) as exc:
            FoxgloveLive("127.0.0.1", first.port, publish=False)
        assert "\n" not in str(exc.value) and str(first.port) in str(exc.value)
    finally:
        first.close()


def test_the_layout_plots_fields_that_exist():
    from importlib import resources
    import re
    from hybrid_hil.logs import ros2
    layout = json.loads(resources.files("hybrid_hil.logs").joinpath("foxglove_layout.json").read_text())
    by_topic = {t.topic: t.msg_type for t in TOPICS.values()}
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", ())]
    assert len(paths) >= 12
    for path in paths:
        topic, field = re.fullmatch(r"(/[\w/]+)\.(\w+)(?:\[\d+\])?", path).groups()
        assert topic in by_topic, path
        definition = ros2.definition(by_topic[topic]).split("\n===")[0]
        assert re.search(rf"^\S+\s+{field}\b", definition, re.M), path
    # the panels the layout places are the ones it configures
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
