"""E2E receiver: classification and counting of every frame class."""
from hypothesis import given, strategies as st

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.e2e import E2EReceiver, FrameStatus, crc8

CODEC = load_contract()["Sync"]


def frame(counter, tick=7):
    return CODEC.pack(counter, tick)


def test_crc8_check_value():
    assert crc8(b"123456789") == 0x4B  # CRC-8/SAE-J1850 catalogue check value


def test_sequence_ok_repeat_skip_and_wrap():
    rx = E2EReceiver(CODEC, max_delta=3)
    got = [rx.classify(frame(c)) for c in (14, 15, 0, 0, 2, 9, 10)]
    assert got == [FrameStatus.OK, FrameStatus.OK, FrameStatus.OK,  # wrap 15 -> 0 is in sequence
                   FrameStatus.REPEATED, FrameStatus.OK,               # 0 -> 2: one lost
                   FrameStatus.WRONG_SEQUENCE, FrameStatus.OK]         # 2 -> 9 jumps; resync at 9
    assert rx.lost == 1
    d = rx.as_dict()
    assert d["ok"] == 5 and d["repeated"] == 1 and d["wrong_sequence"] == 1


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


@given(st.lists(st.integers(0, 15), min_size=1, max_size=50))
def test_counts_add_up(counters):
    rx = E2EReceiver(CODEC, max_delta=1)
    for c in counters:
        rx.classify(frame(c))
    assert sum(rx.counts) == len(counters)
    consecutive = sum(1 for a, b in zip(counters, counters[1:]) if (b - a) & 15 == 1)
    assert rx.counts[FrameStatus.OK] == 1 + consecutive


def test_a_long_silence_restarts_the_sequence():
    """A new sender session (the controller restarted) begins its counter again: not a repeat."""
    rx = E2EReceiver(CODEC, resync_s=0.5)
    assert rx.classify(frame(0), t=10.0) == FrameStatus.OK
    assert rx.classify(frame(0), t=10.1) == FrameStatus.REPEATED        # a duplicate within the window
    assert rx.classify(frame(0), t=12.0) == FrameStatus.OK              # the same counter after a silence
    assert rx.classify(frame(9), t=12.001) == FrameStatus.WRONG_SEQUENCE
