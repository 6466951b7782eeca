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
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    bus = open_bus(None)
    assert "from-env" in str(bus.channel_info) or "virtual" in type(bus).__name__.lower()
    bus.shutdown()


def test_bad_interface_is_one_line():
    with pytest.raises(BusOpenError) as exc:
        open_bus({"interface": "no_such_interface", "channel": "x"})
    assert "\n" not in str(exc.value) and "no_such_interface" in str(exc.value)
