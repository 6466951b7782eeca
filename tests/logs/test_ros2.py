"""Our struct CDR encoders against the official mcap_ros2 decoder, and our decoders against both."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hil.logs import ros2
from hybrid_hil.logs.topics import TOPICS

mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")
from mcap.records import Schema  # noqa: E402

_factory = mcap_ros2_decoder.DecoderFactory()
_schema_ids: dict[str, int] = {}


def official(type_name: str, data: bytes):
    sid = _schema_ids.setdefault(type_name, len(_schema_ids) + 1)
    schema = Schema(id=sid, name=type_name, encoding="ros2msg", data=ros2.definition(type_name).encode())
    return _factory.decoder_for("cdr", schema)(data)


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


T = 1_712_345_678_123_456_789
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
fvec = st.lists(floats, min_size=0, max_size=5).map(tuple)
frame_ids = st.sampled_from(["", "a", "ab", "abc", "can0", "vcan12", "wrist"])


def test_every_topic_has_codecs_and_schema():
    for t in TOPICS.values():
        assert t.msg_type in ros2.ENCODERS and t.msg_type in ros2.DECODERS
        text = ros2.definition(t.msg_type)
        # dependencies separated the ROS 2 way
        for block in text.split("=" * 80 + "\n")[1:]:
            assert block.startswith("MSG: ")


def test_definition_lists_each_dependency_once():
    text = ros2.definition("diagnostic_msgs/msg/DiagnosticArray")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "diagnostic_msgs/DiagnosticStatus",
                "diagnostic_msgs/KeyValue"):
        assert text.count(f"MSG: {dep}\n") == 1
    with pytest.raises(ValueError, match="type_name"):
        ros2.definition("nope_msgs/msg/Nope")


@settings(max_examples=60, deadline=None)
@given(fid=frame_ids, cid=st.integers(0, 0x1FFFFFFF), rtr=st.booleans(), ext=st.booleans(),
       err=st.booleans(), data=st.binary(min_size=0, max_size=8), t=st.integers(0, 2**31 * 10**9 - 1))
def test_frame(fid, cid, rtr, ext, err, data, t):
    dlc = len(data)
    payload = (cid, rtr, ext, err, dlc, b"" if rtr else data)
    raw = ros2.enc_frame(fid)(t, payload)
    m = official("can_msgs/msg/Frame", raw)
    assert stamp_ns(m.header) == t and m.header.frame_id == fid
    assert (m.id, m.is_rtr, m.is_extended, m.is_error, m.dlc) == (cid, rtr, ext, err, dlc)
    assert bytes(m.data) == (b"" if rtr else data).ljust(8, b"\x00")
    assert ros2.DECODERS["can_msgs/msg/Frame"](raw) == payload


def test_frame_rejects_long_data():
    with pytest.raises(ValueError, match="data"):
        ros2.enc_frame("can0")(0, (1, False, False, False, 9, bytes(9)))


@settings(max_examples=60, deadline=None)
@given(fid=frame_ids, names=st.lists(st.text(min_size=0, max_size=7), max_size=4).map(tuple),
       pos=fvec, vel=fvec, eff=fvec, t=st.integers(0, 2**31 * 10**9 - 1))
def test_joint_state(fid, names, pos, vel, eff, t):
    raw = ros2.enc_joint_state(fid)(t, (names, pos, vel, eff))
    m = official("sensor_msgs/msg/JointState", raw)
    assert stamp_ns(m.header) == t and m.header.frame_id == fid
    assert tuple(m.name) == names
    assert tuple(m.position) == pos and tuple(m.velocity) == vel and tuple(m.effort) == eff
    assert ros2.DECODERS["sensor_msgs/msg/JointState"](raw) == (names, pos, vel, eff)


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, w=st.tuples(*[floats] * 6), t=st.integers(0, 2**31 * 10**9 - 1))
def test_wrench_stamped(fid, w, t):
    raw = ros2.enc_wrench_stamped(fid)(t, w)
    m = official("geometry_msgs/msg/WrenchStamped", raw)
    assert stamp_ns(m.header) == t and m.header.frame_id == fid
    f, tq = m.wrench.force, m.wrench.torque
    assert (f.x, f.y, f.z, tq.x, tq.y, tq.z) == w
    assert ros2.DECODERS["geometry_msgs/msg/WrenchStamped"](raw) == w


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, counts=st.lists(st.integers(-2**31, 2**31 - 1), max_size=10).map(tuple))
def test_gauge_counts(fid, counts):
    raw = ros2.enc_gauge_counts(fid)(T, counts)
    m = official("hil_msgs/msg/GaugeCounts", raw)
    assert tuple(m.counts) == counts and stamp_ns(m.header) == T
    assert ros2.DECODERS["hil_msgs/msg/GaugeCounts"](raw) == counts


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, tick=st.integers(0, 2**64 - 1), arrays=st.lists(fvec, min_size=10, max_size=10))
def test_controller_state(fid, tick, arrays):
    payload = (tick, *arrays)
    raw = ros2.enc_controller_state(fid)(T, payload)
    m = official("hil_msgs/msg/ControllerState", raw)
    assert m.tick == tick and m.header.frame_id == fid
    names = ("selection", "x_d", "f_d", "x", "f", "x_e", "f_e", "tau_p", "tau_f", "tau")
    assert tuple(tuple(getattr(m, n)) for n in names) == tuple(arrays)
    assert ros2.DECODERS["hil_msgs/msg/ControllerState"](raw) == payload


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, tick=st.integers(0, 2**64 - 1), ns=st.tuples(*[st.integers(-2**63, 2**63 - 1)] * 4),
       frames=st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)))
def test_loop_timing(fid, tick, ns, frames):
    payload = (tick, *ns, *frames)
    raw = ros2.enc_loop_timing(fid)(T, payload)
    m = official("hil_msgs/msg/LoopTiming", raw)
    assert (m.tick, m.period_ns, m.lateness_ns, m.compute_ns, m.sync_to_cmd_ns, m.missed_frames,
            m.late_frames) == payload
    assert ros2.DECODERS["hil_msgs/msg/LoopTiming"](raw) == payload


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, w=st.tuples(*[floats] * 6), pos=fvec, vel=fvec, eff=fvec, surface=floats,
       contact=st.booleans())
def test_sim_truth(fid, w, pos, vel, eff, surface, contact):
    payload = (w, pos, vel, eff, surface, contact)
    raw = ros2.enc_sim_truth(fid)(T, payload)
    m = official("hil_msgs/msg/SimTruth", raw)
    f, tq = m.wrench.force, m.wrench.torque
    assert (f.x, f.y, f.z, tq.x, tq.y, tq.z) == w
    assert (tuple(m.position), tuple(m.velocity), tuple(m.effort)) == (pos, vel, eff)
    assert m.surface_position == surface and m.contact == contact
    assert ros2.DECODERS["hil_msgs/msg/SimTruth"](raw) == payload


@settings(max_examples=30, deadline=None)
@given(fid=frame_ids, label=st.text(max_size=20), w=st.tuples(*[floats] * 6))
def test_wrench_reference(fid, label, w):
    raw = ros2.enc_wrench_reference(fid)(T, (label, w))
    m = official("hil_msgs/msg/WrenchReference", raw)
    f, tq = m.wrench.force, m.wrench.torque
    assert m.label == label and (f.x, f.y, f.z, tq.x, tq.y, tq.z) == w and m.header.frame_id == fid
    assert ros2.DECODERS["hil_msgs/msg/WrenchReference"](raw) == (label, w)


@settings(max_examples=30, deadline=None)
@given(level=st.sampled_from([10, 20, 30, 40, 50]), name=st.text(max_size=10), msg=st.text(max_size=40),
       t=st.integers(0, 2**31 * 10**9 - 1))
def test_log(level, name, msg, t):
    raw = ros2.enc_log("")(t, (level, name, msg))
    m = official("rcl_interfaces/msg/Log", raw)
    assert stamp_ns(m) == t and (m.level, m.name, m.msg, m.file, m.function, m.line) == (level, name, msg, "", "", 0)
    assert ros2.DECODERS["rcl_interfaces/msg/Log"](raw) == (level, name, msg)


kv = st.tuples(st.text(max_size=6), st.text(max_size=6))
status = st.tuples(st.integers(0, 3), st.text(max_size=8), st.text(max_size=8), st.text(max_size=5),
                   st.lists(kv, max_size=3).map(tuple))


@settings(max_examples=30, deadline=None)
@given(fid=frame_ids, statuses=st.lists(status, max_size=3).map(tuple))
def test_diagnostic_array(fid, statuses):
    raw = ros2.enc_diagnostic_array(fid)(T, statuses)
    m = official("diagnostic_msgs/msg/DiagnosticArray", raw)
    got = tuple((s.level, s.name, s.message, s.hardware_id, tuple((v.key, v.value) for v in s.values))
                for s in m.status)
    assert got == statuses
    assert ros2.DECODERS["diagnostic_msgs/msg/DiagnosticArray"](raw) == statuses


def test_numpy_inputs_encode_like_floats():
    np = pytest.importorskip("numpy")
    a = ros2.enc_joint_state("")(T, (("q1", "q2"), np.array([0.1, 0.2]), np.zeros(2), [1, 2]))
    b = ros2.enc_joint_state("")(T, (("q1", "q2"), (0.1, 0.2), (0.0, 0.0), (1.0, 2.0)))
    assert a == b


def test_decoders_reject_garbage_with_decode_error():
    good = ros2.enc_joint_state("x")(T, (("q1",), (1.0,), (), ()))
    for typ, dec in ros2.DECODERS.items():
        for bad in (b"", b"\x00\x01\x00\x00", good[:9], b"\x00\x01\x00\x00" + b"\xff" * 40):
            try:
                dec(bad)
            except ros2.DecodeError:
                pass
    with pytest.raises(ros2.DecodeError):
        ros2.DECODERS["sensor_msgs/msg/JointState"](good[:-3])
    assert not math.isnan(ros2.DECODERS["sensor_msgs/msg/JointState"](good)[1][0])


# -- compiled plans (one struct per message shape) give the plain decoders' tuples -----------------

_PLAIN = {"sensor_msgs/msg/JointState": ros2.dec_joint_state, "hil_msgs/msg/ControllerState": ros2.dec_controller_state,
          "hil_msgs/msg/SimTruth": ros2.dec_sim_truth, "diagnostic_msgs/msg/DiagnosticArray": ros2.dec_diagnostic_array,
          "rcl_interfaces/msg/Log": ros2.dec_log, "hil_msgs/msg/CanFdFrame": ros2.dec_fd_frame}


def _fresh(type_name):
    """A decoder with no plans yet (the module's own ones keep theirs)."""
    return ros2._safe(_PLAIN[type_name])


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, shapes=st.lists(st.tuples(st.lists(st.text(max_size=3), max_size=3).map(tuple),
                                                fvec, fvec, fvec), min_size=1, max_size=6))
def test_joint_state_plans_decode_every_shape_as_the_plain_decoder(fid, shapes):
    dec = _fresh("sensor_msgs/msg/JointState")
    enc = ros2.enc_joint_state(fid)
    for payload in shapes * 2:               # each shape twice: the second one takes the plan
        raw = enc(T, payload)
        assert dec(raw) == ros2.dec_joint_state(raw) == payload


def test_same_length_other_counts_is_not_read_with_the_wrong_plan():
    dec = _fresh("sensor_msgs/msg/JointState")
    enc = ros2.enc_joint_state("")
    states, commands = (("q1", "q2"), (0.3, 0.7), (), ()), (("q1", "q2"), (), (), (0.4, 0.6))
    a, b = enc(T, states), enc(T, commands)
    assert len(a) == len(b)
    for _ in range(3):
        assert dec(a) == states and dec(b) == commands


@settings(max_examples=40, deadline=None)
@given(fid=frame_ids, tick=st.integers(0, 2**63), seqs=st.lists(fvec, min_size=10, max_size=10))
def test_controller_state_plan_gives_the_plain_tuple(fid, tick, seqs):
    dec = _fresh("hil_msgs/msg/ControllerState")
    payload = (tick, *seqs)
    raw = ros2.enc_controller_state(fid)(T, payload)
    assert dec(raw) == dec(raw) == ros2.dec_controller_state(raw) == payload


def test_computing_decoders_fall_back_to_the_flat_reader_with_the_same_result():
    dec = _fresh("hil_msgs/msg/CanFdFrame")       # bool() and bytes() of its values: no builder
    payload = (0x123, False, False, True, False, bytes(range(12)))
    raw = ros2.enc_fd_frame("can0")(T, payload)
    assert dec(raw) == dec(raw) == payload
    diag = _fresh("diagnostic_msgs/msg/DiagnosticArray")
    d = ((0, "e2e", "ok", "can0", (("lost", "0"), ("corrupt", "1"))),)
    raw = ros2.enc_diagnostic_array("")(T, d)
    assert diag(raw) == diag(raw) == d


def test_a_corrupt_count_is_an_error_with_a_plan_too():
    dec = _fresh("hil_msgs/msg/ControllerState")
    raw = bytearray(ros2.enc_controller_state("C")(T, (7,) + ((1.0, 0.0),) * 10))
    dec(bytes(raw))                                 # the plan of this shape
    raw[28] = 0xFF                                  # the first sequence's count: far beyond the data
    with pytest.raises(ros2.DecodeError):
        dec(bytes(raw))
    with pytest.raises(ros2.DecodeError):
        ros2.DECODERS["hil_msgs/msg/ControllerState"](bytes(raw))


def test_a_decoder_without_a_reader_argument_is_wrapped_plainly():
    def dec_other(data):        # a decoder written the plain way (no R): never given a plan
        return (len(data),)
    dec = ros2._safe(dec_other)
    assert dec(b"\x00\x01\x00\x00abc") == dec(b"\x00\x01\x00\x00abc") == (7,)
