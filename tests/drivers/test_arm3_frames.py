"""The 3-joint rig's frames (SensorsFD3, ActuatorCommand3): codecs, E2E through the ports, the bus budget.

(The generic codec properties of every DBC message, the new ones included, are in test_contract.py:
hypothesis round trip against cantools and every single-bit flip caught by the CRC.)"""
import math

import can
import pytest
from hypothesis import given, settings, strategies as st

import cantools

from hybrid_hil.drivers.arm3_port import ControllerPort3
from hybrid_hil.drivers.contract import BusBudgetError, Contract, dbc_path, load_contract
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import Port

C = load_contract()
q = st.integers(-2_000_000, 2_000_000).map(lambda r: r * 1e-6)
counts = st.lists(st.integers(0, 4095), min_size=8, max_size=8)


def test_the_new_frames_are_fd_with_their_own_e2e_data_ids():
    for name, length in (("SensorsFD3", 24), ("ActuatorCommand3", 12)):
        codec = C[name]
        assert codec.length == length and C.database.get_message_by_name(name).is_fd
        assert (codec.e2e_profile, codec.e2e_data_id_mode) == ("P01", "BOTH")
    ids = [c.data_id for c in C.messages.values()]
    assert len(set(ids)) == len(ids)
    sig = {s.name: s for s in C["SensorsFD3"].payload}
    assert all(sig[n].scale == 1e-6 for n in ("Q1", "Q2", "Q3"))   # finer than JointEncoders' q1 (1e-5 rad)
    assert sig["Q3"].unit == "rad"
    tau3 = next(s for s in C["ActuatorCommand3"].payload if s.name == "Tau3")
    assert tau3.unit == "N.m" and tau3.scale <= 1e-4 and tau3.maximum >= 10.0


def test_the_two_joint_frames_are_unchanged():
    """Bit-identical recordings of the 2-DOF runs: their frames' layouts did not move."""
    ref = {"JointEncoders": (385, 8, 4482), "ActuatorCommand": (513, 8, 4610), "SensorsFD": (388, 20, 4485),
           "GaugesA": (386, 8, 4483), "GaugesB": (387, 8, 4484), "Sync": (128, 6, 4225)}
    for name, (fid, length, did) in ref.items():
        assert (C[name].frame_id, C[name].length, C[name].data_id) == (fid, length, did)
    assert C.cycle() == ("Sync", "JointEncoders", "GaugesA", "GaugesB", "ActuatorCommand")
    assert C.cycle(fd=True) == ("Sync", "SensorsFD", "ActuatorCommand")


@settings(max_examples=60, deadline=None)
@given(tick=st.integers(0, 10**6), q1=q, q2=q, q3=q, g=counts, counter=st.integers(0, 1000))
def test_sensors3_from_the_node_side_reach_the_controller_port(tick, q1, q2, q3, g, counter):
    """A SensorsFD3 frame packed as the node does, E2E-checked and decoded by ControllerPort3's drivers."""
    ch = f"t3-{tick}-{counter}"
    node_bus, host_bus = InProcessBus(ch), InProcessBus(ch)
    try:
        port = ControllerPort3(host_bus)
        codec = C["SensorsFD3"]
        node_bus.send(can.Message(arbitration_id=codec.frame_id, is_fd=True, is_extended_id=False,
                                  data=codec.pack(counter, tick & 1023, q1, q2, q3, *g)))
        port.drain()
        assert port.encoders.has(tick) and port.wrist.has(tick)
        assert port.joints() == pytest.approx((q1, q2, q3), abs=1e-12)
        assert port.wrist.counts == tuple(g)
        # the same bytes with one bit flipped: rejected, counted, nothing taken
        bad = bytearray(codec.pack(counter + 1, (tick + 1) & 1023, q1, q2, q3, *g))
        bad[5] ^= 0x10
        node_bus.send(can.Message(arbitration_id=codec.frame_id, is_fd=True, is_extended_id=False, data=bytes(bad)))
        port.drain()
        assert port.rejected == 1 and not port.encoders.has(tick + 1)
    finally:
        node_bus.shutdown()
        host_bus.shutdown()


@settings(max_examples=60, deadline=None)
@given(tick=st.integers(0, 10**6), tau=st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-50, 50)),
       enable=st.booleans())
def test_command3_round_trip_and_disable_zeroes_every_joint(tick, tau, enable):
    ch = f"c3-{tick}-{enable}"
    host_bus, node_bus = InProcessBus(ch), InProcessBus(ch)
    try:
        port = ControllerPort3(host_bus)
        seen = []
        node = Port(node_bus)
        node.listen("ActuatorCommand3", lambda data, t: seen.append(C["ActuatorCommand3"].unpack(data)))
        assert port.send_command(tick, tau[0], tau[1], enable, tau[2])
        node.drain()
        en, tk, t1, t2, t3 = seen[0]
        assert (en, tk) == (int(enable), tick & 1023)
        want = tau if enable else (0.0, 0.0, 0.0)
        assert (t1, t2) == pytest.approx(want[:2], abs=0.5e-3 + 1e-9)
        assert t3 == pytest.approx(want[2], abs=0.5e-4 + 1e-9)
        assert node.rejected == 0
    finally:
        host_bus.shutdown()
        node_bus.shutdown()


def test_budget_of_the_three_joint_cycle():
    assert C.cycle(fd=True, joints=3) == ("Sync", "SensorsFD3", "ActuatorCommand3")
    load = C.check_budget(1000.0, fd=True, joints=3)
    assert load == pytest.approx(C.bus_load(1000.0, fd=True, joints=3)) and load < 0.70
    top = C.max_rate_hz(fd=True, joints=3)
    assert C.bus_load(top, fd=True, joints=3) == pytest.approx(0.70)
    with pytest.raises(BusBudgetError) as e:
        C.check_budget(5000.0, fd=True, joints=3)
    msg = str(e.value)
    assert "\n" not in msg and "5000 Hz" in msg and "3-joint" in msg and f"at most {math.floor(top)} Hz" in msg
    # classic CAN has no frames for the third joint: one line
    with pytest.raises(BusBudgetError, match="CAN FD only"):
        C.check_budget(100.0, fd=False, joints=3)


def test_an_over_budget_contract_is_refused_with_one_line():
    """The budget is recomputed from the DBC: the same rate on the same bus, frames made wider -> refused."""
    text = open(dbc_path()).read()
    wide = text.replace("BO_ 389 SensorsFD3: 24 DEVICE", "BO_ 389 SensorsFD3: 64 DEVICE") \
               .replace("BO_ 514 ActuatorCommand3: 12 CONTROLLER", "BO_ 514 ActuatorCommand3: 64 CONTROLLER")
    assert wide != text
    widened = Contract(cantools.database.load_string(wide, database_format="dbc"))
    assert C.check_budget(1000.0, fd=True, joints=3, data_bitrate=2_000_000) < 0.70
    with pytest.raises(BusBudgetError) as e:
        widened.check_budget(1000.0, fd=True, joints=3, data_bitrate=2_000_000)
    assert "\n" not in str(e.value) and "above the 70% limit" in str(e.value)


def test_the_budgets_at_most_rate_is_a_rate_that_passes():
    """The refusal's 'at most N Hz' was the rounded maximum (3358 Hz, itself refused); now it passes."""
    import math
    import re

    from hybrid_hil.drivers.contract import BusBudgetError, load_contract
    c = load_contract()
    for fd, joints in ((True, 3), (True, 2), (False, 2)):
        top = c.max_rate_hz(fd=fd, joints=joints)
        with pytest.raises(BusBudgetError) as err:
            c.check_budget(math.floor(top) + 1, fd=fd, joints=joints)
        said = int(re.search(r"at most (\d+) Hz", str(err.value)).group(1))
        assert said == math.floor(top)
        c.check_budget(said, fd=fd, joints=joints)      # no error
