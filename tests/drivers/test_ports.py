"""The host drivers on python-can's virtual bus against a peer that sends real frames."""
import random
import time
import uuid

import can
import pytest

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, EventKind, FaultCode

C = load_contract()


class FakeCalibration:
    """Stands in for a fitted calibration: Fx = G1 - G2, Fy = G3 - G4 (counts as newtons)."""

    def apply_planar(self, counts):
        return float(counts[0] - counts[1]), float(counts[2] - counts[3])

    def apply(self, counts):
        return (*self.apply_planar(counts), 0.0, 0.0, 0.0, 0.0)


@pytest.fixture
def buses():
    channel = f"test-{uuid.uuid4()}"
    host = can.Bus(interface="virtual", channel=channel)
    peer = can.Bus(interface="virtual", channel=channel)
    yield host, peer
    host.shutdown()
    peer.shutdown()


class Peer:
    """Sends device frames the way a device would: packed by the contract, counters running."""

    def __init__(self, bus):
        self.bus = bus
        self.counters = {}

    def send(self, name, *payload, counter=None):
        codec = C[name]
        if counter is None:
            counter = self.counters[name] = (self.counters.get(name, -1) + 1) % 15   # Profile 1: 0..14
        self.bus.send(can.Message(arbitration_id=codec.frame_id, data=codec.pack(counter, *payload), is_extended_id=False))

    def cycle(self, tick, q1, q2, gauges):
        self.send("JointEncoders", tick & 1023, q1, q2)
        self.send("GaugesA", tick & 15, *gauges[:4])
        self.send("GaugesB", tick & 15, *gauges[4:])


def test_decoded_values_and_counters(buses):
    host, peer_bus = buses
    port = ControllerPort(host, calibration=FakeCalibration())
    peer = Peer(peer_bus)
    for tick in range(40):
        peer.cycle(tick, 0.001 * tick, 0.5 + 1e-6 * tick, [2048 + tick, 2048, 100, 90, 1, 2, 3, 4])
        assert port.wait_for_tick(tick, deadline=time.perf_counter() + 1.0)
        assert port.encoders.q1 == pytest.approx(0.001 * tick, abs=1e-9)
        assert port.encoders.q2 == pytest.approx(0.5 + 1e-6 * tick, abs=1e-9)
        assert port.wrist.counts == (2048 + tick, 2048, 100, 90, 1, 2, 3, 4)
        assert port.wrist.planar_force() == (float(tick), 10.0)
    e2e = port.e2e_counts()
    assert e2e["JointEncoders"]["ok"] == 40 and e2e["GaugesA"]["ok"] == 40
    assert port.e2e_errors() == 0 and port.unknown_frames == 0


def test_status_and_estop_from_the_device(buses):
    host, peer_bus = buses
    port = ControllerPort(host)
    peer = Peer(peer_bus)
    peer.send("DeviceStatus", int(DeviceState.FAULT), int(FaultCode.WATCHDOG), 3, 1, 25, 1234)
    peer.send("EStop", 1, 3, 1)
    port.poll(1.0)
    port.poll(1.0)
    assert port.status.state == DeviceState.FAULT and port.status.fault == FaultCode.WATCHDOG
    assert port.status.watchdog_trips == 1 and port.status.command_age_ms == 25
    assert port.status.estop
    assert any(e.kind == EventKind.ESTOP for e in port.events)


def test_junk_at_ten_times_the_cycle_rate_changes_nothing(buses):
    host, peer_bus = buses
    port = ControllerPort(host, calibration=FakeCalibration())
    peer = Peer(peer_bus)
    rng = random.Random(7)
    junk = 0
    for tick in range(50):
        peer.cycle(tick, 0.25, 0.6, [2000, 1990, 5, 5, 0, 0, 0, 0])
        for _ in range(10 * 5):  # ten times the five frames of a cycle
            fid = rng.randrange(0x800)
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
            peer_bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            junk += 1
        assert port.wait_for_tick(tick, time.perf_counter() + 1.0)
        assert (port.encoders.q1, port.encoders.q2) == pytest.approx((0.25, 0.6))
        assert port.wrist.planar_force() == (10.0, 0.0)
    port.drain()
    e2e = port.e2e_counts()
    assert e2e["JointEncoders"]["ok"] == 50 and e2e["GaugesB"]["ok"] == 50
    # every junk frame is accounted for: unknown, or rejected by E2E on a known ID
    rejected = port.e2e_errors() + sum(d["repeated"] for d in e2e.values())
    accepted_junk = sum(d["ok"] for d in e2e.values()) - 150
    assert port.unknown_frames + rejected + accepted_junk == junk
    assert accepted_junk == 0, "a random payload passed the CRC and was used"


def test_send_errors_become_events():
    class BrokenBus(can.BusABC):
        def __init__(self):
            super().__init__(channel="broken")

        def send(self, msg, timeout=None):
            raise can.CanOperationError("Transmit buffer full")

        def _recv_internal(self, timeout):
            return None, False

    bus = BrokenBus()
    port = ControllerPort(bus)
    assert port.send_command(1, 1.0, 2.0, True) is False
    assert port.send_errors == 1 and port.events[-1].kind == EventKind.SEND_ERROR
    assert "Transmit buffer full" in port.events[-1].detail
    # an unencodable command is an event too, not an exception
    assert port.send_command(2, float("nan"), 0.0, True) is False
    assert port.events[-1].kind == EventKind.SEND_ERROR
    bus.shutdown()


def test_error_frames_and_bus_off_are_events(buses):
    host, peer_bus = buses
    port = ControllerPort(host)
    peer_bus.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)))
    peer_bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
    port.poll(1.0)
    port.poll(1.0)
    kinds = [e.kind for e in port.events]
    assert kinds == [EventKind.ERROR_FRAME, EventKind.BUS_OFF]
    assert port.error_frames == 2


def test_disabled_command_sends_zero_torque(buses):
    host, peer_bus = buses
    port = ControllerPort(host)
    port.send_command(5, 12.0, -3.0, enable=False)
    msg = peer_bus.recv(1.0)
    enable, tick, tau1, tau2 = C["ActuatorCommand"].unpack(bytes(msg.data))
    assert (enable, tick, tau1, tau2) == (0, 5, 0.0, 0.0)


# -- the usual case of the E2E check inline in Port.listen's handler, against E2EReceiver.classify alone ----
from hypothesis import given, settings, strategies as st   # noqa: E402

from hybrid_hil.drivers.e2e import E2EReceiver   # noqa: E402
from hybrid_hil.drivers.ports import Port   # noqa: E402

_FRAME_KINDS = st.sampled_from(["next", "next", "next", "repeat", "skip1", "skip2", "jump", "crc", "short", "c15",
                                "gap"])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(_FRAME_KINDS, st.integers(0, 14)), max_size=80), st.integers(0, 3))
def test_the_inline_usual_case_classifies_every_frame_as_the_receiver_does(kinds, sync_frames):
    """Any mix of in-sequence, repeated, lost, out-of-sequence, corrupt, short and counter-15 frames, and
    silences past resync_s: the frames handed on and every count are those of E2EReceiver.classify."""
    with can.Bus(interface="virtual", channel=f"inline-{uuid.uuid4()}") as bus:
        _inline_case(Port(bus, C), kinds, sync_frames)


def _inline_case(port, kinds, sync_frames):
    codec = C["JointEncoders"]
    got = []
    rx = port.listen("JointEncoders", lambda data, t: got.append(data))
    rx.sync_frames = sync_frames
    ref = E2EReceiver(codec, sync_frames=sync_frames)
    want = []
    handler = port._handlers[codec.frame_id]
    counter, t = 0, 0.0
    for kind, arg in kinds:
        t += 1e-3
        step = {"next": 1, "repeat": 0, "skip1": 2, "skip2": 3, "jump": 4 + arg % 10}.get(kind, 1)
        if kind == "gap":
            t += 1.0
            step = 5
        counter = (counter + step) % 15
        data = codec.pack(counter, arg, 0.1, 0.2)
        if kind == "crc":
            data = bytes((data[0] ^ 0x5A,)) + data[1:]
        elif kind == "short":
            data = data[:7]
        elif kind == "c15":        # the invalid counter 15, with a good CRC over it
            body = bytes((0, (data[1] & 0xF0) | 15)) + data[2:]
            data = bytes((codec.crc(body),)) + body[1:]
        handler(data, t)
        if ref.classify(data, t) == 0:
            want.append(data)
    assert got == want
    assert (rx.counts, rx.lost, rx.last_counter, rx.syncing) == (ref.counts, ref.lost, ref.last_counter, ref.syncing)
