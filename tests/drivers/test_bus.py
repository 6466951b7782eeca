"""Opening a bus from flags, config sections, python-can's environment."""
import argparse

import pytest

from hybrid_hil.drivers.bus import BusOpenError, add_bus_arguments, bus_kwargs_from_args, open_bus


def parse(argv):
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p.parse_args(argv)


def test_flags_are_python_can_names():
    args = parse(["-i", "socketcan", "-c", "vcan0", "-b", "1000000", "--bus-option", "receive_own_messages=true"])
    assert bus_kwargs_from_args(args) == {"interface": "socketcan", "channel": "vcan0", "bitrate": 1000000,
                                          "receive_own_messages": True}
    assert bus_kwargs_from_args(parse([])) is None


def test_open_virtual_from_a_section():
    bus = open_bus({"interface": "virtual", "channel": "t-sec", "bitrate": None})
    assert bus.channel_info
    bus.shutdown()


def test_environment_variables_fill_what_is_not_given(monkeypatch):
    """Interface AND channel come from python-can's environment: the bus is a virtual one, on that channel."""
    import can
    from can.interfaces.virtual import VirtualBus

    channel = f"from-env-{id(monkeypatch)}"
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    bus = open_bus(None)
    peer = can.Bus(interface="virtual", channel=channel)   # a peer on the channel named only in the environment
    try:
        assert isinstance(bus, VirtualBus)
        peer.send(can.Message(arbitration_id=0x123, data=b"env", is_extended_id=False))
        got = bus.recv(2.0)
        assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"env"
    finally:
        peer.shutdown()
        bus.shutdown()


def test_bad_interface_is_one_line():
    with pytest.raises(BusOpenError) as exc:
        open_bus({"interface": "no_such_interface", "channel": "x"})
    assert "\n" not in str(exc.value) and "no_such_interface" in str(exc.value)
