"""The in-process bus's lean path: Frame tuples carry what a can.Message says of a data frame, mix with
can.Messages on one bus, and python-can readers of the bus still get can.Messages."""
import uuid

import can
import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.inproc import FdFrame, Frame, InProcessBus
from hybrid_hil.drivers.ports import ControllerPort, Port

TAP_FIELDS = ("arbitration_id", "is_remote_frame", "is_extended_id", "is_error_frame", "dlc", "is_fd",
              "bitrate_switch", "error_state_indicator")


@pytest.fixture
def pair():
    channel = f"t-{uuid.uuid4().hex}"
    a, b = InProcessBus(channel), InProcessBus(channel)
    yield a, b
    a.shutdown()
    b.shutdown()


@given(fid=st.integers(0, 0x7FF), data=st.binary(max_size=8), fd=st.booleans())
def test_a_frame_answers_as_the_message_it_stands_for(fid, data, fd):
    frame = (FdFrame if fd else Frame)(fid, data, 12.5)
    msg = frame.to_message("ch")
    assert isinstance(msg, can.Message)
    for name in TAP_FIELDS:
        assert getattr(frame, name) == getattr(msg, name), name
    assert bytes(frame.data) == bytes(msg.data) and msg.timestamp == 12.5 and msg.channel == "ch"


def test_lean_and_message_frames_mix_in_order_and_recv_gives_messages(pair):
    a, b = pair
    a.send_frame(0x181, b"\x01\x02")
    a.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)))
    a.send_fd_frame(0x184, bytes(20))
    first = b.recv(0.0)
    assert isinstance(first, can.Message) and first.arbitration_id == 0x181 and bytes(first.data) == b"\x01\x02"
    assert not first.is_fd and first.channel == a.channel
    assert b.recv_frame(0.0).is_error_frame            # a can.Message stays one
    last = b.recv_frame(0.0)
    assert isinstance(last, FdFrame) and last.is_fd and last.bitrate_switch and last.dlc == 20
    assert b.recv_frame(0.0) is None and b.recv(0.0) is None


def test_recv_with_filters_sees_lean_frames_as_messages(pair):
    a, b = pair
    b.set_filters([{"can_id": 0x200, "can_mask": 0x7FF}])
    a.send_frame(0x181, b"\x01")
    a.send_frame(0x200, b"\x02")
    msg = b.recv(0.1)
    assert isinstance(msg, can.Message) and msg.arbitration_id == 0x200


def test_a_shut_down_bus_refuses_lean_sends_as_the_port_expects(pair):
    a, _ = pair
    port = Port(a)
    a.shutdown()
    assert port.send("Sync", 1) is False and port.send_errors == 1


def _taps(bus_a, bus_b):
    seen = []

    def tap(t, msg, is_rx):
        seen.append((is_rx, *(getattr(msg, f) for f in TAP_FIELDS), bytes(msg.data)))
    host = ControllerPort(bus_a, tap=tap)
    dev = Port(bus_b, tap=tap)
    got = []
    dev.listen("Sync", lambda data, t: got.append(data))
    for tick in range(20):
        host.send_sync(tick)
        dev.drain()
    return host, seen, got


def test_ports_use_the_lean_path_on_the_inprocess_bus_only_and_see_the_same_frames(pair):
    """The same traffic through the lean path and through python-can's virtual bus: the taps see the
    same fields and bytes, the receiver the same frames."""
    host, lean_seen, lean_got = _taps(*pair)
    assert host._send_frame is not None and host._recv_frame is not None
    channel = f"v-{uuid.uuid4().hex}"
    va, vb = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    try:
        host_v, seen, got = _taps(va, vb)
        assert host_v._send_frame is None and host_v._recv_frame is None
    finally:
        va.shutdown()
        vb.shutdown()
    assert lean_seen == seen and lean_got == got and len(got) == 20
