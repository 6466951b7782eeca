"""The bulk (column) path of ``hil replay`` against the tuple path it replaced (issue 13).

``LogReader.collect_columns`` must give ``collect``'s messages, order, types and report, and
``summarize`` over the columns must print what it printed over the decoded tuples (main's
``_arrays`` and the per-frame E2E loop, kept here as the reference), bit for bit: for every
shipped experiment's recording, cut and damaged copies of them, hand-built files with mixed
shapes, undecodable and orphan messages, and random frame streams for the E2E counts.
"""
from __future__ import annotations

import json
import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hil.logs import chunkwalk, columns, replay, ros2
from hybrid_hil.logs import mcap_format as fmt
from hybrid_hil.logs.reader import LogReader

can = pytest.importorskip("can")
pytest.importorskip("hybrid_hil.hil.experiment")
from hybrid_hil.drivers.contract import load_contract  # noqa: E402
from hybrid_hil.drivers.e2e import E2EReceiver  # noqa: E402
from hybrid_hil.hil.cli import main as hil_main  # noqa: E402
from hybrid_hil.hil.replay import hooks  # noqa: E402

HOOKS = hooks()
RUNS = {   # every shipped experiment family (long enough for its metric windows), CAN FD, CiA 402, the task
    "fig7": ["fig7", "--duration", "0.5"], "fig8": ["fig8", "--duration", "3"], "fig9": ["fig9", "--duration", "1.1"],
    "fig10": ["fig10", "--duration", "0.6"], "fig7-fd": ["fig7", "--fd", "--duration", "0.5"],
    "cia402": ["fig7", "--device", "cia402", "--duration", "0.5"], "fig11": ["fig11", "--duration", "0.4"],
}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("cols")
    out = {}
    for name, args in RUNS.items():
        p = d / f"{name}.mcap"
        rc = hil_main(["run", *args, "--quiet", "--json", "--out", str(p)])
        assert rc in ((0, 3) if name == "fig11" else (0,)) and p.stat().st_size > 0   # fig11: cut short, exit 3
        out[name] = p
    return out


def _reference_e2e(rep):
    """main's e2e_from_frames: every recorded frame through an E2EReceiver, in file order."""
    contract = load_contract()
    out = {}
    for direction in ("rx", "tx"):
        receivers = {}
        unknown = 0
        frames = [(cid, rtr, ext, err, data) for _, (cid, rtr, ext, err, _dlc, data)
                  in rep.messages.get(f"can_{direction}", ())]
        frames += [(cid, False, ext, err, data) for _, (cid, ext, err, _brs, _esi, data)
                   in rep.messages.get(f"canfd_{direction}", ())]
        for cid, rtr, ext, err, data in frames:
            if rtr or err or ext:
                continue
            codec = contract.by_id.get(cid)
            if codec is None:
                unknown += 1
                continue
            rx = receivers.get(cid)
            if rx is None:
                rx = receivers[cid] = E2EReceiver(codec)
            rx.classify(data)
        if receivers or unknown:
            d = {contract.by_id[cid].name: r.as_dict() for cid, r in sorted(receivers.items())}
            if unknown:
                d["unknown_ids"] = {"frames": unknown}
            out[direction] = d
    return out


def _reference_load(path):
    """main's load: the decoded tuples of ``collect``, arrays from them (no columns)."""
    r = LogReader(path)
    msgs = r.collect()
    rep = replay.Replay(str(path), r.report, r.metadata, r.attachments, msgs,
                        {k: ty for k, (ty, _) in r.group_types.items()},
                        {k: topic for k, (_, topic) in r.group_types.items()}, t0_ns=r.report.first_time or 0)
    rep.hooks = HOOKS
    rep.experiment, rep.experiment_error = replay._experiment(rep)
    rep.arrays = replay._arrays(rep)
    assert not rep.columns
    return rep


def _json(s) -> str:
    return json.dumps(s, default=replay._json_default)


def _same_summary(path, monkeypatch):
    new = replay.load(path, hooks=HOOKS)
    got = _json(replay.summarize(new))
    ref = _reference_load(path)
    with monkeypatch.context() as m:
        m.setattr(replay, "e2e_from_frames", _reference_e2e)
        want = _json(replay.summarize(ref))
    assert got == want
    for key, arrays in ref.arrays.items():      # the plots' arrays too
        assert new.arrays[key].keys() == arrays.keys()
        for k, a in arrays.items():
            b = new.arrays[key][k]
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    return new, ref


def _same_collect(path, **kw):
    a, b = LogReader(path, **kw), LogReader(path, **kw)
    want = a.collect()
    got = b.collect_columns()
    assert list(got) == list(want)
    assert {k: c.rows() for k, c in got.items()} == want
    assert b.group_types == a.group_types
    assert b.report == a.report
    return got


@pytest.mark.parametrize("name", list(RUNS))
def test_every_shipped_experiment_replays_the_same(recordings, name, monkeypatch):
    path = recordings[name]
    cols = _same_collect(path)
    with monkeypatch.context() as m:        # the compiled walk (long files) from the first record
        m.setattr(columns, "KERNEL_AFTER", -1)
        _same_collect(path)
    with monkeypatch.context() as m:        # a batch per chunk: where chunks close changes nothing
        m.setattr(columns, "_BATCH_BYTES", 1)
        small = _same_collect(path)
        assert all(small[k].uniform == c.uniform for k, c in cols.items())
    new, ref = _same_summary(path, monkeypatch)
    # the big topics are columns, not tuples, on the summary's path
    assert cols["controller"].uniform and cols["timing"].uniform, {
        k: [(p.shape is not None, p.t.size) for p in c._parts] for k, c in cols.items()}
    for key in ("can_rx", "can_tx", "canfd_rx", "canfd_tx"):     # frames for the E2E counts: columns too
        if key in cols:
            assert cols[key].frames() is not None, key
    assert {k: v for k, v in new.messages.items()} == ref.messages     # and the tuples on demand


@pytest.mark.parametrize("name", ["fig7", "fig7-fd", "fig11"])
def test_cut_and_damaged_recordings_replay_the_same(recordings, name, tmp_path, monkeypatch):
    data = recordings[name].read_bytes()
    rng = random.Random(name)
    variants = [data[:int(len(data) * f)] for f in (0.2, 0.55, 0.9)]
    for _ in range(4):
        d = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(d) - 40)
            d[i:i + rng.randint(1, 30)] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 30)))
        variants.append(bytes(d[:rng.randint(len(d) // 2, len(d))]))
    for i, v in enumerate(variants):
        p = tmp_path / f"v{i}.mcap"
        p.write_bytes(v)
        _same_collect(p)
        _same_collect(p, validate_crc=False)        # damage that reaches the record walk and the decoders
        with monkeypatch.context() as m:              # the compiled walk from the first record
            m.setattr(columns, "KERNEL_AFTER", -1)
            _same_collect(p, validate_crc=False)
        _same_collect(p, topics=["controller", "/can/rx"])
        if LogReader(p).collect():
            _same_summary(p, monkeypatch)


# -- hand-built files: shapes, undecodable and orphan messages, channels mid-chunk ---------------------------

_SCHEMAS = {"controller": "hil_msgs/msg/ControllerState", "gauges": "hil_msgs/msg/GaugeCounts",
            "joint_states": "sensor_msgs/msg/JointState", "can_rx": "can_msgs/msg/Frame",
            "timing": "hil_msgs/msg/LoopTiming", "sim_truth": "hil_msgs/msg/SimTruth",
            "canfd_rx": "hil_msgs/msg/CanFdFrame", "events": "rcl_interfaces/msg/Log"}
_TOPIC = {"controller": "/controller/state", "gauges": "/wrist/gauges", "joint_states": "/joint_states",
          "can_rx": "/can/rx", "timing": "/loop/timing", "sim_truth": "/sim/truth", "canfd_rx": "/can/fd/rx",
          "events": "/rosout"}
_KEYS = list(_SCHEMAS)


def _payload(key: str, i: int, n: int):
    f = [0.5 * i + k for k in range(n)]
    if key == "controller":
        return (i, *([tuple(f)] * 7), *([tuple(f[:2])] * 3))
    if key == "gauges":
        return tuple(range(i, i + n))
    if key == "joint_states":
        return (tuple(f"q{k}" for k in range(n)), tuple(f), (), tuple(f[:1]))
    if key == "can_rx":
        return (0x100 + n, False, n == 3, False, n, bytes(range(i % 200, i % 200 + n)))
    if key == "timing":
        return (i, 1_000_000 + n, i, 3, 4, n, 0)
    if key == "sim_truth":
        return (tuple(f[:1] * 6), tuple(f), tuple(f), tuple(f), 0.25 * i, i % 3 == 0)
    if key == "canfd_rx":
        return (0x200, False, False, True, False, bytes(range(n * 4)))
    return (20, "loop", f"event {i} {'x' * n}")


def _build(ops, cut: int | None = None) -> bytes:
    """An MCAP file from ops: ('msg', key, i, n) | ('bad', key, how) | ('orphan',) | ('chan', key) | ('chunk',)
    | ('loose', key, i, n); channels of keys first used are defined at their first message, in the chunk."""
    enc = {k: ros2.ENCODERS[t]("x") for k, t in _SCHEMAS.items()}
    out = [fmt.MAGIC, fmt.header_record("ros2", "test")]
    recs: list[bytes] = []
    cid_of: dict[str, int] = {}
    t = 1_000
    seq = 0

    def chan(key):
        if key not in cid_of:
            cid_of[key] = len(cid_of) + 1
            recs.append(fmt.schema_record(cid_of[key], _SCHEMAS[key], "ros2msg", b""))
            recs.append(fmt.channel_record(cid_of[key], cid_of[key], _TOPIC[key], "cdr", {"key": key}))
        return cid_of[key]

    def flush():
        if recs:
            body = b"".join(recs)
            out.append(fmt.chunk_record(0, 0, body, "", body))
            recs.clear()

    for op in ops:
        t += 1000
        seq += 1
        if op[0] in ("msg", "loose"):
            _, key, i, n = op
            cid = chan(key)
            rec = fmt.message_record(cid, seq, t, t, enc[key](t, _payload(key, i, n)))
            if op[0] == "loose":
                flush()
                out.append(rec)
            else:
                recs.append(rec)
        elif op[0] == "bad":
            _, key, how = op
            cid = chan(key)
            good = enc[key](t, _payload(key, 1, 2))
            data = {0: good[:len(good) // 2], 1: good[:1] + b"\x00" + good[2:], 2: good[:12] + b"\xff\xff\xff\x7f"
                    + good[16:]}[how]
            recs.append(fmt.message_record(cid, seq, t, t, data))
        elif op[0] == "orphan":
            recs.append(fmt.message_record(99, seq, t, t, b"\x00\x01\x00\x00"))
        elif op[0] == "foreign":
            recs.append(fmt.schema_record(50, "other_msgs/msg/Thing", "ros2msg", b""))
            recs.append(fmt.channel_record(50, 50, "/other", "cdr", {}))
            recs.append(fmt.message_record(50, seq, t, t, b"\x00\x01\x00\x00abcd"))
        elif op[0] == "chunk":
            flush()
    flush()
    data = b"".join(out)
    return data if cut is None else data[:cut]


_op = st.one_of(
    st.tuples(st.just("msg"), st.sampled_from(_KEYS), st.integers(0, 500), st.integers(1, 4)),
    st.tuples(st.just("msg"), st.sampled_from(_KEYS), st.integers(0, 500), st.just(2)),
    st.tuples(st.just("bad"), st.sampled_from(_KEYS), st.integers(0, 2)),
    st.tuples(st.just("loose"), st.sampled_from(_KEYS), st.integers(0, 500), st.integers(1, 3)),
    st.tuples(st.sampled_from(["orphan", "chunk", "foreign"])),
)


@settings(max_examples=40)
@given(st.lists(_op, min_size=1, max_size=120), st.lists(st.tuples(st.sampled_from(_KEYS), st.integers(1, 3)),
                                                         max_size=3), st.integers(0, 3))
def test_hand_built_files_collect_the_same(tmp_path_factory, ops, runs, cut):
    # long runs of one shape (the bulk path) between the random ops
    for key, n in runs:
        ops = ops + [("msg", key, i, n) for i in range(40)]
    data = _build(ops)
    if cut:
        data = data[:len(data) * cut // 4]
    p = tmp_path_factory.mktemp("hb") / "h.mcap"
    p.write_bytes(data)
    _same_collect(p)
    _same_collect(p, topics=["controller", "/can/rx", "gauges"])


def test_a_hand_built_file_with_every_oddity_replays_the_same(tmp_path, monkeypatch):
    ops = [("msg", k, i, 2) for i in range(50) for k in _KEYS]
    ops += [("bad", k, h) for k in _KEYS for h in range(3)] + [("orphan",), ("foreign",), ("chunk",)]
    ops += [("msg", "controller", i, 3) for i in range(30)] + [("msg", "gauges", i, 6) for i in range(30)]
    ops += [("loose", "timing", 7, 2), ("msg", "joint_states", 3, 1)]
    p = tmp_path / "odd.mcap"
    p.write_bytes(_build(ops))
    cols = _same_collect(p)
    assert not cols["controller"].uniform and LogReader(p).collect() and LogReader(p).report is not None
    r = LogReader(p)
    r.collect_columns()
    assert r.report.undecodable > 0 and r.report.orphans == 1
    _same_summary(p, monkeypatch)


# -- the pieces -------------------------------------------------------------------------------------------

_record = st.one_of(
    st.tuples(st.integers(0, 255), st.binary(max_size=40)).map(lambda t: fmt.record(t[0], t[1])),
    st.tuples(st.integers(1, 9), st.binary(max_size=30)).map(
        lambda t: fmt.message_record(t[0], 1, 2, 3, t[1])),
    st.binary(min_size=1, max_size=12),                          # garbage / a cut record
    st.tuples(st.integers(0, 255), st.integers(0, 2 ** 64 - 1)).map(lambda t: struct.pack("<BQ", *t)),
)


@settings(max_examples=200)
@given(st.lists(_record, max_size=30))
def test_walk_kernel_equals_the_python_walk(parts):
    records = b"".join(parts)
    want = columns.walk_py(records)
    arr = np.frombuffer(records, dtype=np.uint8)
    kernel = getattr(chunkwalk.walk_kernel, "py_func", chunkwalk.walk_kernel)    # (plain under NUMBA_DISABLE_JIT)
    for got in (kernel(arr), chunkwalk.walk_kernel(arr), columns.walk(records, kernel=True)):
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]) and got[2] == want[2]
        assert got[0].dtype == want[0].dtype and got[1].dtype == want[1].dtype


_CONTRACT = load_contract()
_CODECS = [c for c in _CONTRACT.messages.values()]


@settings(max_examples=150)
@given(st.sampled_from(_CODECS), st.lists(st.tuples(st.sampled_from(["next", "same", "jump", "crc", "len", "c15"]),
                                                    st.integers(0, 14)), max_size=80), st.booleans())
def test_bulk_e2e_counts_equal_frame_by_frame(codec, steps, in_sequence):
    """_classify_all against E2EReceiver.classify, frame by frame (repeats, jumps, bad CRCs, lengths)."""
    counter = 3
    frames = []
    for what, k in steps:
        if in_sequence and what != "len":
            what = "next"
        if what == "next":
            counter = (counter + 1) % 15
        elif what == "jump":
            counter = (counter + k) % 15
        payload = bytearray(random.Random(k).randbytes(codec.length))
        payload[1] = (payload[1] & 0xF0) | (15 if what == "c15" else counter)
        payload[0] = codec.crc(bytes(payload))
        if what == "crc":
            payload[0] ^= 1 << (k % 8)
        if what == "len":
            payload = payload[:max(0, codec.length - 1 - k % 3)] if k % 2 else payload + b"\x00"
        frames.append(bytes(payload))
    want = E2EReceiver(codec)
    for f in frames:
        want.classify(f)
    width = max([2] + [len(f) for f in frames])
    data = np.zeros((len(frames), width), dtype=np.uint8)
    for i, f in enumerate(frames):
        data[i, :len(f)] = np.frombuffer(f, dtype=np.uint8)
    got = E2EReceiver(codec)
    replay._classify_all(got, codec, data, np.array([len(f) for f in frames], dtype=np.int64))
    assert got.as_dict() == want.as_dict()
