"""E2E: AUTOSAR Profile 1 (1A, data-ID mode BOTH) bit for bit against an independent implementation,
and the receiver's classification and counting of every frame class."""
import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.e2e import AliveCounter, E2EReceiver, FrameStatus, crc8, p01_crc

CONTRACT = load_contract()
CODEC = CONTRACT["Sync"]
NAMES = sorted(CONTRACT.messages)

p01 = pytest.importorskip("e2e.p01", reason="autosar-e2e (the test extra) is the independent Profile 1 reference")


def frame(counter, tick=7):
    return CODEC.pack(counter, tick)


def test_crc8_check_values():
    assert crc8(b"123456789") == 0x4B                        # catalogue CRC-8/SAE-J1850
    assert crc8(b"123456789", init=0, xor_out=0) == 0x37     # the bare J1850 register that Profile 1 chains


def test_the_dbc_states_profile_and_data_id_mode():
    for name in NAMES:
        codec = CONTRACT[name]
        assert (codec.e2e_profile, codec.e2e_data_id_mode) == ("P01", "BOTH"), name
        attrs = CONTRACT.database.get_message_by_name(name).dbc.attributes
        assert "E2EProfile" in attrs and "E2EDataIDMode" in attrs and "E2EDataID" in attrs


@pytest.mark.parametrize("name", NAMES)
@given(body=st.binary(min_size=64, max_size=64), counter=st.integers(0, 14))
def test_every_frame_we_send_passes_the_independent_profile1_check(name, body, counter):
    """Our CRC equals autosar-e2e's e2e_p01_protect (DATAID_BOTH), and its check accepts our frames."""
    codec = CONTRACT[name]
    data = bytearray(body[:codec.length])
    data[1] = (data[1] & 0xF0) | counter
    ours = p01_crc(codec.data_id, bytes(data))
    ref = bytearray(data)
    p01.e2e_p01_protect(ref, codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH, increment_counter=False)
    assert ref[0] == ours
    data[0] = ours
    assert p01.e2e_p01_check(bytearray(data), codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH)
    assert codec.crc_ok(bytes(data))
    # and a frame the reference protected is one our receiver takes
    assert E2EReceiver(codec).classify(bytes(ref)) == FrameStatus.OK


@pytest.mark.parametrize("name", NAMES)
@given(body=st.binary(min_size=64, max_size=64))
def test_the_compiled_crc_is_the_byte_loop_and_the_reference(name, body):
    """The codec's unrolled one-pass CRC (and the CRC pack writes) equal the byte loop and autosar-e2e's."""
    codec = CONTRACT[name]
    data = bytes(body[:codec.length])
    ref = bytearray(data)
    p01.e2e_p01_protect(ref, codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH, increment_counter=False)
    assert codec.crc(data) == p01_crc(codec.data_id, data) == ref[0]
    assert codec.crc_ok(bytes(ref)) and codec.crc_ok(data) == (data[0] == ref[0])


def test_packed_cycle_frames_pass_the_independent_check():
    enc = CONTRACT["JointEncoders"]
    for k in range(40):
        data = enc.pack(k, k & 1023, 0.1 * (k % 7), -0.3)
        assert p01.e2e_p01_check(bytearray(data), enc.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH)
        assert data[1] & 15 == k % 15


def test_the_counter_runs_0_to_14_as_profile1_protect_increments_it():
    ours = AliveCounter()
    ref = bytearray(CODEC.length)
    ref[1] = 14                    # the reference increments before protecting: starts at 0
    for _ in range(40):
        p01.e2e_p01_protect(ref, CODEC.data_id)
        assert ours.next() == ref[1] & 15


def test_sequence_ok_repeat_skip_and_wrap():
    rx = E2EReceiver(CODEC, max_delta=3, sync_frames=1)
    got = [rx.classify(frame(c)) for c in (13, 14, 0, 0, 2, 9, 10, 11)]
    assert got == [FrameStatus.OK, FrameStatus.OK, FrameStatus.OK,   # wrap 14 -> 0 is in sequence
                   FrameStatus.REPEATED, FrameStatus.OK,                # 0 -> 2: one lost
                   FrameStatus.WRONG_SEQUENCE,                          # 2 -> 9 jumps
                   FrameStatus.SYNC, FrameStatus.OK]                    # seen in sequence again, then used
    assert rx.lost == 1
    d = rx.as_dict()
    assert d["ok"] == 5 and d["repeated"] == 1 and d["wrong_sequence"] == 1 and d["sync"] == 1


def test_counter_15_is_invalid_in_profile1():
    data = bytearray(frame(0))
    data[1] = (data[1] & 0xF0) | 15
    data[0] = p01_crc(CODEC.data_id, bytes(data))     # CRC right, counter not a Profile 1 counter
    assert E2EReceiver(CODEC).classify(bytes(data)) == FrameStatus.CORRUPT


def test_corrupt_and_wrong_length_are_rejected_and_counted():
    rx = E2EReceiver(CODEC)
    good = frame(1)
    bad = bytearray(good)
    bad[3] ^= 0x10
    assert rx.classify(bytes(bad)) == FrameStatus.CORRUPT
    assert rx.classify(good[:-1]) == FrameStatus.WRONG_LENGTH
    assert rx.classify(good + b"\x00") == FrameStatus.WRONG_LENGTH
    assert rx.classify(good) == FrameStatus.OK
    assert rx.counts[FrameStatus.CORRUPT] == 1 and rx.counts[FrameStatus.WRONG_LENGTH] == 2


@given(st.binary(min_size=0, max_size=64))
def test_classify_never_raises(data):
    rx = E2EReceiver(CODEC)
    assert rx.classify(data) in set(FrameStatus)
    assert sum(rx.counts) == 1


@given(st.lists(st.integers(0, 14), min_size=1, max_size=50))
def test_counts_add_up(counters):
    rx = E2EReceiver(CODEC, max_delta=1, sync_frames=0)
    for c in counters:
        rx.classify(frame(c))
    assert sum(rx.counts) == len(counters)
    consecutive = sum(1 for a, b in zip(counters, counters[1:]) if (b - a) % 15 == 1)
    assert rx.counts[FrameStatus.OK] == 1 + consecutive


def test_a_frozen_sender_never_delivers_however_long_the_silence():
    """issue 10: repeats are never taken for a new session, so a frozen counter yields no fresh sample."""
    rx = E2EReceiver(CODEC, resync_s=0.5)
    assert rx.classify(frame(4), t=10.0) == FrameStatus.OK
    for k in range(1, 50):
        assert rx.classify(frame(4), t=10.0 + 0.6 * k) == FrameStatus.REPEATED
    assert rx.counts[FrameStatus.OK] == 1


@given(st.integers(0, 14), st.integers(0, 14), st.integers(4, 60))
def test_a_sender_alternating_two_counters_never_delivers_after_the_first_pair(a, b, n):
    rx = E2EReceiver(CODEC, max_delta=3, sync_frames=1)
    seq = [a, b] * n
    got = [rx.classify(frame(c)) for c in seq]
    assert FrameStatus.OK not in got[2:]


def test_a_long_silence_then_a_jump_is_a_new_session():
    """A new sender session (the controller restarted) begins its counter again: not a wrong sequence."""
    rx = E2EReceiver(CODEC, resync_s=0.5)
    assert rx.classify(frame(0), t=10.0) == FrameStatus.OK
    assert rx.classify(frame(0), t=10.1) == FrameStatus.REPEATED        # a duplicate within the window
    assert rx.classify(frame(7), t=12.0) == FrameStatus.OK              # a jump after a silence
    assert rx.classify(frame(7), t=13.0) == FrameStatus.REPEATED        # the same counter after a silence
    assert rx.classify(frame(8), t=13.001) == FrameStatus.OK
    assert rx.classify(frame(1), t=13.002) == FrameStatus.WRONG_SEQUENCE
