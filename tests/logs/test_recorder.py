"""The recorder: every topic through a real file, self-description, overflow accounting, crash safety."""
from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from hybrid_hil.logs import ros2
from hybrid_hil.logs.reader import LogReader, run_info
from hybrid_hil.logs.recorder import Recorder, RecorderError, run_description
from hybrid_hil.logs.topics import TOPICS

mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

T0 = 1_700_000_000_000_000_000

SAMPLES = {
    "can_rx": (0x181, False, False, False, 8, bytes(range(1, 9))),
    "can_tx": (0x201, False, True, False, 3, b"\x01\x02\x03"),
    "canfd_rx": (0x18FF_0001, True, False, True, False, bytes(range(64))),
    "canfd_tx": (0x123, False, False, False, True, bytes(range(12))),
    "joint_states": (("q1", "q2"), (0.25, 0.5), (-0.1, 0.2), (1.5, -2.5)),
    "joint_commands": (("q1", "q2"), (), (), (3.0, -4.0)),
    "wrench": (1.0, -2.0, 0.0, 0.0, 0.0, 0.125),
    "gauges": (2048, 2050, 1999, 4095, 0, 1, 2, 3),
    "controller": (7, (1.0, 0.0), (0.0, 0.3), (5.0, 0.0), (0.7, 0.29), (4.5, 0.1), (0.0, 0.01),
                   (0.5, 0.0), (0.1, 0.2), (0.3, 0.4), (0.4, 0.6)),
    "timing": (7, 1_000_123, 2_345, 150_000, 210_000, 1, 0),
    "events": (40, "e2e", "JointEncoders: CRC mismatch"),
    "diagnostics": ((0, "e2e", "ok", "can0", (("JointEncoders.corrupt", "0"), ("lost", "2"))),),
    "sim_truth": ((5.0, 0.1, 0.0, 0.0, 0.0, 0.0), (0.3, 0.7), (0.0, 0.01), (1.0, 2.0), 0.7, True),
    "calib_ref": ("2 kg on +x", (19.6, 0.0, 0.0, 0.0, 0.0, 0.0)),
    "task": (7, 4, "insert"),
    "peg_truth": ((0.80, -0.153, 0.004), 0.0031, -1.2e-5, 0.0021, 2, 4.5e-7, 61.5, 40.25),
}


def test_samples_cover_every_topic():
    assert set(SAMPLES) == set(TOPICS)


def record_samples(path, **kw):
    meta, att = run_description("experiment: fig7\n", b"gauge_matrix: [1, 2]\n", experiment="fig7",
                                version="9.9.9", commit="abc123")
    with Recorder(path, meta, att, **kw) as rec:
        for i, (key, payload) in enumerate(SAMPLES.items()):
            rec.put(key, T0 + i * 1000, payload)
    return rec


@pytest.mark.parametrize("threaded", [False, True])
def test_every_topic_decodes_with_mcap_ros2_to_the_values_sent(tmp_path, threaded):
    path = tmp_path / "run.mcap"
    rec = record_samples(path, threaded=threaded)
    assert rec.written == len(SAMPLES) and rec.dropped == 0
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        got = {}
        for schema, channel, message, m in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            got[channel.metadata["key"]] = (schema.name, channel.topic, message.log_time, m)
    assert set(got) == set(SAMPLES)
    for i, key in enumerate(SAMPLES):
        schema_name, topic, log_time, m = got[key]
        assert schema_name == TOPICS[key].msg_type and topic == TOPICS[key].topic
        assert log_time == T0 + i * 1000
        stamp = m.stamp if key == "events" else m.header.stamp
        assert stamp.sec * 10**9 + stamp.nanosec == log_time
    s = SAMPLES
    m = got["can_rx"][3]
    assert (m.id, m.is_rtr, m.is_extended, m.is_error, m.dlc, bytes(m.data)) == s["can_rx"]
    m = got["can_tx"][3]
    assert (m.id, m.is_extended, m.dlc, bytes(m.data)[:3]) == (0x201, True, 3, b"\x01\x02\x03")
    m = got["joint_states"][3]
    assert (tuple(m.name), tuple(m.position), tuple(m.velocity), tuple(m.effort)) == s["joint_states"]
    m = got["joint_commands"][3]
    assert tuple(m.effort) == (3.0, -4.0) and list(m.position) == []
    w = got["wrench"][3].wrench
    assert (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z) == s["wrench"]
    assert got["wrench"][3].header.frame_id == "H"
    assert tuple(got["gauges"][3].counts) == s["gauges"]
    m = got["controller"][3]
    assert m.tick == 7 and tuple(m.f_d) == (5.0, 0.0) and tuple(m.tau) == (0.4, 0.6)
    assert tuple(m.selection) == (1.0, 0.0) and tuple(m.x_e) == (0.0, 0.01)
    m = got["timing"][3]
    assert (m.tick, m.period_ns, m.lateness_ns, m.compute_ns, m.sync_to_cmd_ns, m.missed_frames,
            m.late_frames) == s["timing"]
    m = got["events"][3]
    assert (m.level, m.name, m.msg) == s["events"]
    m = got["diagnostics"][3]
    assert [st.name for st in m.status] == ["e2e", "recorder"]
    assert [(v.key, v.value) for v in m.status[0].values] == list(s["diagnostics"][0][4])
    m = got["sim_truth"][3]
    assert m.contact is True and m.surface_position == 0.7 and tuple(m.position) == (0.3, 0.7)
    assert m.wrench.force.x == 5.0
    m = got["calib_ref"][3]
    assert m.label == "2 kg on +x" and m.wrench.force.x == 19.6


def test_our_reader_returns_the_payloads_sent(tmp_path):
    path = tmp_path / "run.mcap"
    record_samples(path, threaded=True)
    r = LogReader(path)
    got = {m.key: m.data for m in r}
    assert r.report.complete and r.report.footer and r.report.clean_close
    for key, payload in SAMPLES.items():
        if key == "diagnostics":
            assert got[key][0] == payload[0] and got[key][1][1] == "recorder"
        else:
            assert got[key] == payload, key


def test_metadata_and_attachments_round_trip(tmp_path):
    path = tmp_path / "run.mcap"
    record_samples(path)
    info = run_info(path)
    assert info.version == "9.9.9" and info.git_commit == "abc123"
    assert info.metadata["experiment"] == "fig7"
    assert info.config_yaml == "experiment: fig7\n"
    assert info.calibration == b"gauge_matrix: [1, 2]\n"
    assert info.closing["written"] == str(len(SAMPLES)) and info.closing["dropped"] == "0"
    assert {c.topic for c in info.channels} == {t.topic for t in TOPICS.values()}
    # and the same through mcap's own (indexed) reader
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        att = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert att["config.yaml"] == ("application/yaml", b"experiment: fig7\n")
    assert meta["hil"]["git_commit"] == "abc123"


def test_default_description_has_version_and_commit():
    meta, att = run_description("x: 1\n")
    assert meta["version"] and meta["git_commit"] and att == {"config.yaml": b"x: 1\n"}


def test_bad_inputs_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match="queue_size"):
        Recorder(tmp_path / "a.mcap", queue_size=0)
    with pytest.raises(ValueError, match="frame_ids"):
        Recorder(tmp_path / "a.mcap", frame_ids={"nope": "x"})
    with pytest.raises(ValueError, match="attachments"):
        Recorder(tmp_path / "a.mcap", attachments={"a": 3})
    with pytest.raises(RecorderError, match="cannot create"):
        Recorder(tmp_path / "no" / "such" / "dir.mcap").start()
    with Recorder(tmp_path / "b.mcap", threaded=False) as rec:
        with pytest.raises(ValueError, match="key"):
            rec.put("no_such_topic", T0, ())
        with pytest.raises(ValueError, match="wrench"):
            rec.put("wrench", T0, (1.0, 2.0))  # 2 of 6 values


def test_bad_payload_in_threaded_mode_is_counted_and_logged_not_fatal(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        rec.put("wrench", T0, (1.0, 2.0))
        rec.put("wrench", T0 + 1, ("x",) * 6)
        rec.put("wrench", T0 + 2, SAMPLES["wrench"])
    assert rec.encode_errors == 2 and rec.written == 2  # the good one + one event
    msgs = list(LogReader(path))
    events = [m.data for m in msgs if m.key == "events"]
    assert len(events) == 1 and events[0][0] == ros2.ERROR and "wrench" in events[0][2]
    assert [m.data for m in msgs if m.key == "wrench"] == [SAMPLES["wrench"]]


def test_overflow_of_a_tiny_queue_is_counted_and_recorded_as_an_event(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, queue_size=10)
    # the writer thread is not running yet, so exactly 10 fit
    for i in range(100):
        rec.put("wrench", T0 + i, SAMPLES["wrench"])
    for i in range(5):
        rec.put("gauges", T0 + 100 + i, SAMPLES["gauges"])
    assert rec.dropped == 95
    rec.start()
    rec.put("wrench", T0 + 200, SAMPLES["wrench"])  # space is back
    rec.close()
    msgs = list(LogReader(path))
    wrenches = [m for m in msgs if m.key == "wrench"]
    assert [m.log_time for m in wrenches] == [T0 + i for i in range(10)] + [T0 + 200]
    events = [m for m in msgs if m.key == "events"]
    assert len(events) == 1
    level, name, text = events[0].data
    assert level == ros2.WARN and name == "recorder"
    assert "dropped 95 messages" in text and "gauges 5" in text and "wrench 90" in text
    assert f"t={T0 + 10} ns" in text and f"t={T0 + 104} ns" in text
    assert run_info(path).closing["dropped"] == "95"


def test_overflow_while_the_writer_runs(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, queue_size=8)
    gate = threading.Event()
    real = rec._write_one

    def slow(*a):
        gate.wait(5)
        real(*a)

    rec._write_one = slow
    rec.start()
    for i in range(200):
        rec.put("wrench", T0 + i, SAMPLES["wrench"])
    gate.set()
    rec.close()
    assert 200 - 8 - 1 <= rec.dropped <= 200 - 8  # all but the queue (and the one being written)
    assert rec.written == 200 - rec.dropped + 1
    events = [m.data for m in LogReader(path) if m.key == "events"]
    assert len(events) == 1 and f"dropped {rec.dropped} messages" in events[0][2]


def test_events_have_a_reserve_beyond_the_capacity(tmp_path):
    rec = Recorder(tmp_path / "run.mcap", queue_size=2)
    for i in range(3):
        rec.put("wrench", T0 + i, SAMPLES["wrench"])
    rec.log_event(T0 + 5, ros2.ERROR, "loop", "fault")
    assert rec.dropped == 1
    rec.start()
    rec.close()
    texts = [m.data[2] for m in LogReader(tmp_path / "run.mcap") if m.key == "events"]
    assert "fault" in texts


def test_chunks_close_by_time_so_an_open_recording_is_readable(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, flush_interval_s=0.05).start()
    try:
        for i in range(5):
            rec.put("wrench", T0 + i, SAMPLES["wrench"])
        deadline = time.monotonic() + 5.0
        n = 0
        while time.monotonic() < deadline:
            time.sleep(0.05)
            n = sum(1 for m in LogReader(path) if m.key == "wrench")
            if n == 5:
                break
        assert n == 5  # far below 64 KiB, yet on disk: the chunk was closed by age
    finally:
        rec.close()


def test_chunk_size_bounds_chunks(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path, threaded=False, chunk_size=4096, flush_interval_s=60) as rec:
        for i in range(2000):
            rec.put("gauges", T0 + i, SAMPLES["gauges"])
    with open(path, "rb") as f:
        summary = mcap_reader.make_reader(f).get_summary()
    sizes = [c.uncompressed_size for c in summary.chunk_indexes]
    assert len(sizes) > 10 and max(sizes) < 4096 + 200
    assert summary.statistics.message_count == 2000


def test_sigkill_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    code = textwrap.dedent(f"""
        import sys, time
        from hybrid_hil.logs.recorder import Recorder
        rec = Recorder({str(path)!r}, {{"experiment": "killed"}}, {{"config.yaml": "a: 1\\n"}}).start()
        i = 0
        print("ready", flush=True)
        while True:
            rec.put("wrench", time.time_ns(), (float(i), 0.0, 0.0, 0.0, 0.0, 0.0))
            i += 1
            time.sleep(0.001)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, cwd=os.getcwd())
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.5)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    r = LogReader(path)
    values = [m.data[0] for m in r if m.key == "wrench"]
    assert not r.report.footer and not r.report.clean_close
    assert len(values) > 10 and values == [float(i) for i in range(len(values))]  # a gap-free prefix
    assert r.metadata["hil"]["experiment"] == "killed" and r.attachments["config.yaml"] == b"a: 1\n"
    assert "no footer" in r.report.text()


def test_exit_without_close_still_writes_the_footer(tmp_path):
    path = tmp_path / "atexit.mcap"
    code = (f"from hybrid_hil.logs.recorder import Recorder\nrec = Recorder({str(path)!r}).start()\n"
            "for i in range(50):\n    rec.put('gauges', 1_700_000_000_000_000_000 + i, (i, i))\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60, cwd=os.getcwd())
    r = LogReader(path)
    assert [m.data for m in r] == [(i, i) for i in range(50)] and r.report.footer and r.report.clean_close


def test_a_failing_disk_stops_recording_but_never_the_caller(tmp_path):
    rec = Recorder(tmp_path / "full.mcap", chunk_size=1024, flush_interval_s=0.001).start()

    def full(data):
        raise RecorderError("cannot write full.mcap: No space left on device")

    rec._file._write = full
    deadline = time.monotonic() + 5
    while rec._error is None and time.monotonic() < deadline:
        rec.put("gauges", T0, (1, 2, 3))  # never raises
        time.sleep(0.002)
    assert rec._error is not None
    rec.put("gauges", T0, (1, 2, 3))
    assert rec.dropped >= 1
    with pytest.raises(RecorderError, match="No space left"):
        rec.close()


# -- deferred producers (one queue entry, payloads built on the writer thread) -------------------

def _stream(path):
    return [(m.topic, m.log_time, m.sequence, m.data) for m in LogReader(path, decode=False)]


def _expand_pair(t_ns, raw):
    a, b = raw
    return (("wrench", t_ns, a), ("gauges", t_ns + 1, b))


@pytest.mark.parametrize("threaded", [False, True])
def test_a_deferred_producer_records_what_the_same_puts_record(tmp_path, threaded):
    def record(path, deferred):
        with Recorder(path, {"a": "b"}, threaded=threaded, flush_interval_s=1e9) as rec:
            put = rec.deferred(("wrench", "gauges"), _expand_pair)
            for i in range(300):
                rec.put("can_rx", T0 + 10 * i, SAMPLES["can_rx"])
                w = (float(i),) + SAMPLES["wrench"][1:]
                if deferred:
                    put(T0 + 10 * i + 5, (w, SAMPLES["gauges"]))
                else:
                    rec.put("wrench", T0 + 10 * i + 5, w)
                    rec.put("gauges", T0 + 10 * i + 6, SAMPLES["gauges"])
        return rec
    a = record(tmp_path / "puts.mcap", False)
    b = record(tmp_path / "deferred.mcap", True)
    assert a.written == b.written == 900 and b.complete
    assert _stream(tmp_path / "puts.mcap") == _stream(tmp_path / "deferred.mcap")


def test_the_taps_record_what_one_put_per_message_records(tmp_path):
    import can

    from hybrid_hil.logs.taps import CYCLE_KEYS, cycle_recorder, frame_tap, truth_recorder
    from hybrid_hil.sim_node.plant import PlantOutputs

    out = PlantOutputs(0.1, 0.3, 0.7, 0.01, -0.02, 0.0, 0.7, 5.0, 0.1, 5.0, True, 0.7, False, False)
    sel = (1.0, 0.0)
    row = ((0.3, 0.7), (0.4, 0.6), (5.0, 0.1), SAMPLES["gauges"], 7, (0.0, 0.3), (5.0, 0.0), (0.7, 0.29),
           (4.5, 0.1), (0.5, 0.01), (0.5, 0.0), (0.1, 0.2), (0.3, 0.4), 1_000_000, 0, 150_000, 210_000, 0)
    frames = [can.Message(arbitration_id=0x181, data=bytes(range(8)), is_extended_id=False),
              can.Message(arbitration_id=0x123, data=bytes(range(12)), is_fd=True, bitrate_switch=True)]

    with Recorder(tmp_path / "taps.mcap", threaded=False) as rec:
        tap = frame_tap(rec, lambda: T0)
        for msg in frames:
            tap(0.0, msg, True)
            tap(0.0, msg, False)
        truth_recorder(rec, lambda: T0 + 1)(0.1, out, (0.4, 0.6), None)
        cycle_recorder(rec, ("q1", "q2"), sel)(T0 + 2, row)
    with Recorder(tmp_path / "puts.mcap", threaded=False) as rec:
        for msg in frames:
            for key in (("canfd_rx", "canfd_tx") if msg.is_fd else ("can_rx", "can_tx")):
                p = ((msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.bitrate_switch,
                      msg.error_state_indicator, msg.data) if msg.is_fd else
                     (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame, msg.dlc,
                      msg.data))
                rec.put(key, T0, p)
        rec.put("sim_truth", T0 + 1, ((5.0, 0.1, 0.0, 0.0, 0.0, 0.0), (0.3, 0.7), (0.01, -0.02), (0.4, 0.6), 0.7,
                                      True))
        q, tau, f_h, counts, tick, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f = row[:13]
        for key, payload in zip(CYCLE_KEYS, (
                (("q1", "q2"), q, (), ()), (("q1", "q2"), (), (), tau), (f_h[0], f_h[1], 0.0, 0.0, 0.0, 0.0), counts,
                (tick, sel, x_d, f_d, x_c, f_c, (0.0, 0.01), (0.5, 0.0), tau_p, tau_f, tau),
                (tick, 1_000_000, 0, 150_000, 210_000, 0, 0))):
            rec.put(key, T0 + 2, payload)
    assert _stream(tmp_path / "taps.mcap") == _stream(tmp_path / "puts.mcap")
    assert len(_stream(tmp_path / "taps.mcap")) == 4 + 1 + 6


def test_a_dropped_deferred_entry_counts_every_message_it_held(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, queue_size=4)
    put = rec.deferred(("wrench", "gauges"), _expand_pair)
    for i in range(10):       # the writer is not running yet: 4 entries fit
        put(T0 + i, (SAMPLES["wrench"], SAMPLES["gauges"]))
    assert rec.dropped == 12
    rec.start()
    rec.close()
    msgs = list(LogReader(path))
    assert sum(m.key == "wrench" for m in msgs) == 4 and sum(m.key == "gauges" for m in msgs) == 4
    events = [m.data[2] for m in msgs if m.key == "events"]
    assert len(events) == 1 and "dropped 12 messages (gauges 6, wrench 6)" in events[0]
    assert run_info(path).closing["dropped"] == "12" and not rec.complete


def test_a_failing_expander_is_counted_not_fatal(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        bad = rec.deferred(("wrench", "gauges"), lambda t, raw: 1 / 0)
        good = rec.deferred(("wrench", "gauges"), _expand_pair)
        bad(T0, None)
        good(T0 + 1, (SAMPLES["wrench"], SAMPLES["gauges"]))
        bad(T0 + 2, None)
    assert rec.encode_errors == 4 and not rec.complete
    msgs = list(LogReader(path))
    assert [m.key for m in msgs] == ["events", "wrench", "gauges"]
    assert "cannot expand wrench+gauges entry" in msgs[0].data[2]


def test_a_deferred_producer_refuses_an_unknown_key(tmp_path):
    rec = Recorder(tmp_path / "run.mcap")
    with pytest.raises(ValueError, match="unknown topic key 'nope'"):
        rec.deferred(("wrench", "nope"), _expand_pair)


# -- the taps' packed path (logs/taps.py, Recorder.deferred's expand.records) -------------------------

def _tapped(rec, cycles=400, errors=True):
    """Synthetic lockstep cycles through the three taps: python-can Messages and lean Frames, truth
    samples, loop rows; now and then a row of another shape, values the encoders refuse, a 3-component
    wrench, a CAN FD frame, an event (bench/recording_identity.py ``fixed --taps`` does 3000).
    ``errors``: also entries the encoders refuse (12 data bytes in a classic frame, a negative tick)."""
    import can

    from hybrid_hil.drivers.inproc import FdFrame, Frame
    from hybrid_hil.logs.taps import cycle_recorder, frame_tap, truth_recorder
    from hybrid_hil.sim_node.plant import PlantOutputs
    now = [T0]
    tap = frame_tap(rec, lambda: now[0])
    truth = truth_recorder(rec, lambda: now[0])
    cycle = cycle_recorder(rec, ("q1", "q2"), (1.0, 0.0))
    counts = SAMPLES["gauges"]
    for i in range(cycles):
        now[0] = T0 + i * 1_000_000
        f = (i % 97) * 1.37e-3
        tap(0.0, Frame(0x080, bytes((i & 15,)), 0.0), False)
        tap(0.0, can.Message(arbitration_id=0x181, data=bytes((1, i & 255, 3)), is_extended_id=False), True)
        if i % 50 == 7:
            tap(0.0, can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_remote_frame=True, dlc=4), True)
            if errors:
                tap(0.0, can.Message(arbitration_id=0x183, data=bytes(range(12)), is_extended_id=False), True)
            tap(0.0, FdFrame(0x190, bytes(range(i % 64)), 0.0), False)
            rec.log_event(now[0], 20, "loop", f"event {i}")
        out = PlantOutputs(i * 1e-3, 0.3 + f, 0.7 - f, 0.01 * f, -0.02, 0.5, 0.7, 5.0 + f, 0.1 - f, 5.0,
                           i % 3 == 0, 0.7, False, False)
        truth(0.0, out, (0.4 + f, 0.6) if i % 90 != 3 else (0.4, 0.6, 0.1), None)
        q = (0.3 + f, 0.7) if i % 60 != 11 else (0.3, 0.7, 0.1)
        f_h = (5.0 + f, 0.1) if i % 3 else (5.0 + f, 0.1, -0.25 * f)
        tick = i if i % 80 != 5 or not errors else -1     # a tick LoopTiming's uint64 cannot hold
        x_err = (0.0, -f) if i != 123 else (float("nan"), float("inf"))
        cycle(now[0], (q, (0.4 + f, 0.6), f_h, counts if i % 70 != 9 else counts[:6], tick, (0.0, 0.3),
                       (5.0, 0.0), (0.7, 0.3 + f), (5.0 + f, 0.0), x_err, (-f, 0.0), (0.1, 0.2 * f), (0.3, 0.4),
                       1_000_000, -i, 150_000 + i, 400_000, i % 2))
        tap(0.0, Frame(0x201, bytes((0x55, i & 15, 1, 2, 3, 4, 5, 6)), 0.0), False)


def _general_entries(monkeypatch):
    """Counts the deferred entries that go the general way (expand, encode, add_message)."""
    from hybrid_hil.logs import recorder as rec_mod
    n = [0]
    orig = rec_mod.Recorder._write_deferred

    def counted(self, tag, t_ns, raw):
        n[0] += 1
        return orig(self, tag, t_ns, raw)
    monkeypatch.setattr(rec_mod.Recorder, "_write_deferred", counted)
    return n


@pytest.mark.parametrize("threaded", [True, False])
def test_the_packed_path_writes_the_general_paths_file_byte_for_byte(tmp_path, monkeypatch, threaded):
    from hybrid_hil.logs import recorder as rec_mod
    monkeypatch.setattr(rec_mod.time, "gmtime", lambda *a: time.struct_time((2026, 1, 1, 0, 0, 0, 3, 1, 0)))
    general = _general_entries(monkeypatch)
    class Kept(io.BytesIO):      # no name: both files say "<file object>" in the recorder's diagnostics
        def close(self):
            if not self.closed:
                files.append(self.getvalue())
            super().close()

    files, counts = [], []
    for packed in (True, False):
        rec = Recorder(Kept(), {"a": "b"}, threaded=threaded, chunk_size=1024, flush_interval_s=1e9,
                       queue_size=1 << 20, packed=packed, on_error=None)
        general[0] = 0
        if threaded:       # queued before the writer starts: one order whatever the threads do
            _tapped(rec)
            rec.start()
        else:              # threaded=False raises on an encode error: none here
            rec.start()
            _tapped(rec, errors=False)
        rec.put("diagnostics", T0, ((0, "e2e", "ok", "can0", ()),))
        rec.close(strict=False)
        counts.append((general[0], rec.written, rec.encode_errors, rec.dropped))
    assert len(files) == 2 and files[0] == files[1]
    (g_packed, *c_packed), (g_general, *c_general) = counts
    assert c_packed == c_general
    assert (c_packed[1] > 0) == threaded and c_packed[2] == 0     # encode errors counted, nothing dropped
    assert g_general > 2000 and g_packed < 0.05 * g_general       # the packed path took nearly every entry
    assert len(files[0]) > 20 * 1024                          # many chunks closed inside cycle rows


def test_a_packed_path_that_disagrees_with_the_encoders_is_not_used(tmp_path):
    def expand(t_ns, raw):
        return (("wrench", t_ns, raw),)

    def wrong(file, chans, frame_ids, t_ns, raw):
        ch = chans[0]

        def fast(t, raw):
            file.add_record(ch.cid, t, b"\x05" + bytes(40))
            ch.seq += 1
            return 1
        return fast
    for name, records in (("wrong", wrong), ("none", None)):
        expand.records = records
        with Recorder(tmp_path / f"{name}.mcap", threaded=False) as rec:
            put = rec.deferred(("wrench",), expand)
            for i in range(50):
                put(T0 + i, (float(i), 0.0, 0.0, 0.0, 0.0, 0.5))
        assert rec.written == 50 and rec.complete
    assert _stream(tmp_path / "wrong.mcap") == _stream(tmp_path / "none.mcap")
    assert [m.data[0] for m in LogReader(tmp_path / "wrong.mcap")] == [float(i) for i in range(50)]


def test_the_packed_path_is_not_used_with_a_sink_and_the_sink_gets_every_message(tmp_path):
    class Sink:
        def __init__(self):
            self.got = []

        def add_channel(self, *a):
            pass

        def write(self, topic, t, data):
            self.got.append((topic, t, bytes(data)))
    sink = Sink()
    rec = Recorder(tmp_path / "run.mcap", queue_size=1 << 20, on_error=None)
    rec.add_sink(sink)
    _tapped(rec, 100)
    rec.start()
    rec.close(strict=False)
    assert [(m.topic, m.log_time, bytes(m.data)) for m in LogReader(tmp_path / "run.mcap", decode=False)] \
        == sink.got and len(sink.got) == rec.written > 1000


def test_a_full_disk_under_the_packed_path_stops_the_recording_and_counts_what_is_lost():
    from tests.logs.test_recording_safety import FullDisk
    said: list[str] = []
    rec = Recorder(FullDisk(30_000), chunk_size=1024, on_error=said.append, queue_size=1 << 20)
    _tapped(rec)
    rec.start()
    rec.close(strict=False)
    assert len(said) == 1 and "No space left on device" in said[0]
    assert rec.error and not rec.complete and rec.dropped > 1000 and 0 < rec.written < 5000
