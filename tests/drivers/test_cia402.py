"""The CiA 402 profile's pure parts: state machine, statusword, PDO codecs, bus budget, EDS files."""
import configparser
import re

import canopen
import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.cia402 import (STATUSWORD, Cia402Config, Controlword, DriveSpec, PdoLayout, PowerState,
                                       command_towards, cycle_bits, decode_statusword, drive_layouts, eds_path,
                                       frame_bits, max_rate_hz, next_state, EDS_DRIVE, EDS_WRIST,
                                       REQUIRED_DRIVE_OBJECTS, REQUIRED_WRIST_OBJECTS, check_object_dictionary,
                                       Cia402Error)
from hybrid_hil.drivers.cia402_port import interpolation_period

S = PowerState
C = Controlword

# CiA 402-2's transitions: (from, controlword, to)
TRANSITIONS = [
    (S.SWITCH_ON_DISABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),          # 2
    (S.READY_TO_SWITCH_ON, C.SWITCH_ON, S.SWITCHED_ON),                # 3
    (S.SWITCHED_ON, C.ENABLE_OPERATION, S.OPERATION_ENABLED),          # 4
    (S.OPERATION_ENABLED, C.DISABLE_OPERATION, S.SWITCHED_ON),         # 5
    (S.SWITCHED_ON, C.SHUTDOWN, S.READY_TO_SWITCH_ON),                 # 6
    (S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),   # 7
    (S.READY_TO_SWITCH_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),        # 7
    (S.OPERATION_ENABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),           # 8
    (S.OPERATION_ENABLED, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),    # 9
    (S.SWITCHED_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),          # 10
    (S.SWITCHED_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),               # 10
    (S.OPERATION_ENABLED, C.QUICK_STOP, S.QUICK_STOP_ACTIVE),          # 11
    (S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),    # 12
    (S.FAULT_REACTION_ACTIVE, C.SHUTDOWN, S.FAULT),                    # 14
    (S.FAULT, C.FAULT_RESET, S.SWITCH_ON_DISABLED),                    # 15
    (S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION, S.OPERATION_ENABLED),    # 16
]


@pytest.mark.parametrize("before, word, after", TRANSITIONS)
def test_every_state_machine_transition(before, word, after):
    assert next_state(before, int(word)) == after


def test_a_fault_stays_until_fault_reset():
    for word in (C.SHUTDOWN, C.SWITCH_ON, C.ENABLE_OPERATION, C.QUICK_STOP, C.DISABLE_VOLTAGE):
        assert next_state(S.FAULT, int(word)) == S.FAULT
    assert command_towards(S.FAULT, S.OPERATION_ENABLED) is None      # the host never enables out of a fault


@pytest.mark.parametrize("state", list(S))
def test_statusword_round_trip_with_the_other_bits_set(state):
    word = STATUSWORD[state]
    assert decode_statusword(word) == state
    assert decode_statusword(word | 0x0200 | 0x0400 | 0x0080) == state   # remote, target reached, warning
    if state in (S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE):
        assert decode_statusword(word | 0x0010) == state                  # voltage enabled


def test_the_host_walks_a_drive_up_to_operation_enabled_and_down_by_quick_stop():
    state, words = S.SWITCH_ON_DISABLED, []
    while (w := command_towards(state, S.OPERATION_ENABLED)) is not None:
        words.append(w)
        state = next_state(state, int(w))
    assert state == S.OPERATION_ENABLED and words == [C.SHUTDOWN, C.SWITCH_ON, C.ENABLE_OPERATION]
    assert command_towards(S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED) == C.QUICK_STOP


@given(st.lists(st.sampled_from([0x60640020, 0x60710010, 0x60410010, 0x64010110, 0x60600008]), min_size=1,
                max_size=3), st.data())
def test_pdo_codec_round_trip(words, data):
    lay = PdoLayout.from_mapping_words(0x181, 1, words)
    codec = lay.codec()
    assert codec.size == lay.size == sum(w & 0xFF for w in words) // 8
    values = []
    for index, _, bits in lay.entries:
        signed = index in (0x6064, 0x6071, 0x6401, 0x6060)
        lo, hi = (-(1 << bits - 1), (1 << bits - 1) - 1) if signed else (0, (1 << bits) - 1)
        values.append(data.draw(st.integers(lo, hi)))
    assert list(codec.unpack(codec.pack(*values))) == values


def test_bus_budget_for_the_cia402_framing():
    cfg = Cia402Config()
    # SYNC (0 B), 2 x torque RPDO (2 B), 2 x position TPDO (4 B), 2 x wrist TPDO (8 B)
    assert cycle_bits(cfg) == frame_bits(0) + 2 * frame_bits(2) + 2 * frame_bits(4) + 2 * frame_bits(8) == 665
    top = max_rate_hz(cfg)
    assert 1000 < top < 1020          # heartbeats of 4 nodes at 100 Hz included
    three = Cia402Config(drives=(DriveSpec(1), DriveSpec(2), DriveSpec(4)), wrist_node_id=3)
    assert max_rate_hz(three) < 1000  # a third drive no longer fits 1 kHz


def test_experiment_refuses_a_rate_the_cia402_framing_cannot_carry():
    from hybrid_hil.drivers.config import ConfigError
    from hybrid_hil.hil.experiment import load_experiment
    assert load_experiment("fig7", ["device=cia402", "rate_hz=1000"]).device == "cia402"
    with pytest.raises(ConfigError, match="CiA 402 framing"):
        load_experiment("fig7", ["device=cia402", "rate_hz=1040"])
    load_experiment("fig7", ["rate_hz=1040"])                 # the native contract carries it
    with pytest.raises(ConfigError, match="node IDs must differ"):
        load_experiment("fig7", ["device=cia402", "cia402.wrist_node_id=1"])


def test_torque_units_and_saturation():
    d = DriveSpec(1, 1e-5, rated_torque=2.0, max_torque_permille=3000)
    assert d.torque_to_units(1.0) == 500 and d.torque_to_units(-0.001) == -0 and d.torque_to_units(100.0) == 3000


@pytest.mark.parametrize("period, expected", [(1e-3, (1, -3)), (1 / 60, (167, -4)), (1 / 120, (83, -4)),
                                              (4e-3, (4, -3)), (0.1, (1, -1))])
def test_interpolation_period(period, expected):
    assert interpolation_period(period) == expected


@pytest.mark.parametrize("name, required", [(EDS_DRIVE, REQUIRED_DRIVE_OBJECTS), (EDS_WRIST, REQUIRED_WRIST_OBJECTS)])
def test_eds_files_load_in_canopen_and_have_every_object_the_profile_needs(name, required):
    od = canopen.import_od(eds_path(name), 5)
    check_object_dictionary(od, required, name)
    assert od[0x1018][2].default in (0x401, 0x402)
    for layout in drive_layouts(5).values() if name == EDS_DRIVE else ():
        for index, sub, bits in layout.entries:
            var = od[index] if sub == 0 else od[index][sub]
            assert var.pdo_mappable and len(var) == bits


def test_a_missing_object_is_refused_naming_it():
    od = canopen.import_od(eds_path(EDS_DRIVE), 1)
    del od[0x6502]
    with pytest.raises(Cia402Error, match=r"0x6502 \(supported drive modes\) missing"):
        check_object_dictionary(od, REQUIRED_DRIVE_OBJECTS, "drive node 1")


DATA_TYPES = {0x1, 0x2, 0x3, 0x4, 0x5, 0x6, 0x7, 0x8, 0x9}
ACCESS = {"ro", "wo", "rw", "rwr", "rww", "const"}


@pytest.mark.parametrize("name", [EDS_DRIVE, EDS_WRIST])
def test_eds_files_pass_a_cia306_syntax_check(name):
    """CiA 306: the sections, the object lists and each object's keys, as an EDS checker reads them."""
    eds = configparser.ConfigParser(strict=True, interpolation=None)   # strict: no duplicate sections/keys
    eds.optionxform = str
    eds.read(eds_path(name))
    for section, keys in (("FileInfo", ("FileName", "EDSVersion", "FileVersion", "FileRevision")),
                          ("DeviceInfo", ("VendorName", "ProductName", "Granularity", "NrOfRXPDO", "NrOfTXPDO")),
                          ("DummyUsage", ()), ("Comments", ("Lines",))):
        assert eds.has_section(section), section
        for key in keys:
            assert eds.has_option(section, key), f"{section}.{key}"
    assert eds["FileInfo"]["EDSVersion"] == "4.0"
    listed = []
    for group in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        sec = eds[group]
        n = int(sec["SupportedObjects"])
        entries = [sec[str(k)] for k in range(1, n + 1)]
        assert len(sec) == n + 1, f"{group}: SupportedObjects={n} but {len(sec) - 1} entries"
        for e in entries:
            index = int(e, 16)
            if group == "MandatoryObjects":
                assert index in (0x1000, 0x1001, 0x1018)
            elif group == "ManufacturerObjects":
                assert 0x2000 <= index < 0x6000
            else:
                assert not 0x2000 <= index < 0x6000
        listed += entries
    assert {"0x1000", "0x1001", "0x1018"} <= set(listed)
    object_sections = {s for s in eds.sections() if re.fullmatch(r"[0-9A-F]{4}(sub[0-9A-F]+)?", s)}
    assert {s for s in object_sections if "sub" not in s} == {f"{int(e, 16):04X}" for e in listed}
    for s in object_sections:
        sec = eds[s]
        assert sec.get("ParameterName"), s
        otype = int(sec["ObjectType"], 16)
        if otype == 0x7:
            assert int(sec["DataType"], 16) in DATA_TYPES, s
            assert sec["AccessType"] in ACCESS, s
            assert sec["PDOMapping"] in ("0", "1"), s
            assert "DefaultValue" in sec, s
        else:
            assert otype in (0x8, 0x9) and "sub" not in s, s
            subs = [x for x in object_sections if x.startswith(s + "sub")]
            assert int(sec["SubNumber"]) == len(subs), s
            if eds[s + "sub0"]["ParameterName"] == "Highest sub-index supported":
                assert int(eds[s + "sub0"]["DefaultValue"], 0) == len(subs) - 1, s
