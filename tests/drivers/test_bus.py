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


# -- which bus: flags, experiment section, python-can's own configuration (issue 15) --------------------
from hybrid_hil.drivers.bus import choose_bus  # noqa: E402


def test_nothing_configured_selects_no_bus():
    choice = choose_bus(parse([]))
    assert choice.kwargs is None and choice.origin == "" and choice.note == ""
    assert choice.announcement("the embedded simulated rig") == ""


def test_environment_selects_a_bus_and_says_so(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "env-chan")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    choice = choose_bus(parse([]))
    assert choice.kwargs == {"interface": "virtual", "channel": "env-chan", "bitrate": 500000}
    assert "CAN_INTERFACE=virtual" in choice.origin and "CAN_CHANNEL=env-chan" in choice.origin
    line = choice.announcement("the embedded simulated rig")
    assert "interface=virtual" in line and "channel=env-chan" in line and "no -i/-c" in line


def test_can_config_json_is_read(monkeypatch):
    monkeypatch.setenv("CAN_CONFIG", '{"interface": "virtual", "channel": "json-chan"}')
    assert choose_bus(parse([])).kwargs == {"interface": "virtual", "channel": "json-chan"}
    monkeypatch.setenv("CAN_CONFIG", "{not json")
    with pytest.raises(BusOpenError, match="CAN_CONFIG"):
        choose_bus(parse([]))


def test_a_channel_without_an_interface_selects_nothing_and_says_so(monkeypatch):
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    choice = choose_bus(parse([]))
    assert choice.kwargs is None and "names no interface" in choice.note
    assert "using the embedded simulated rig" in choice.announcement("the embedded simulated rig")


def test_python_can_config_files_in_its_own_order(monkeypatch, tmp_path):
    import can.util
    first, second = tmp_path / "can.conf", tmp_path / ".canrc"
    first.write_text("[default]\ninterface = virtual\nchannel = from-first\nbitrate = 250000\n")
    second.write_text("[default]\nchannel = from-second\n")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(first), str(second)])
    choice = choose_bus(parse([]))
    # python-can: a later file adds to or replaces values of an earlier one
    assert choice.kwargs == {"interface": "virtual", "channel": "from-second", "bitrate": 250000}
    assert str(first) in choice.origin and str(second) in choice.origin
    # the environment wins over the files, key by key
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert choose_bus(parse([])).kwargs["channel"] == "from-env"


def test_flags_win_and_the_experiment_section_comes_before_python_can(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "env-chan")
    assert choose_bus(parse(["-c", "flag-chan"])).kwargs == {"channel": "flag-chan"}
    assert choose_bus(parse(["-c", "flag-chan"])).origin == "command line"
    section = {"interface": "virtual", "channel": "exp-chan", "bitrate": None, "fd": False, "options": {}}
    choice = choose_bus(parse([]), section)
    assert choice.kwargs == {"interface": "virtual", "channel": "exp-chan"} and choice.origin == "experiment file"


def test_an_unknown_interface_in_the_configuration_is_one_line(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "no_such_interface")
    with pytest.raises(BusOpenError) as exc:
        choose_bus(parse([]))
    assert "\n" not in str(exc.value) and "CAN_INTERFACE=no_such_interface" in str(exc.value)
