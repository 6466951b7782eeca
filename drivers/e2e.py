"""End-to-end protection of every frame, in the manner of AUTOSAR E2E profile 1.

Byte 0 of a frame is CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xor-out 0xFF)
over the message's 16-bit data ID (low byte first) and bytes 1..DLC-1.  Bits
8-11 are a 4-bit alive counter that the sender increments per frame.  A CRC
with more than one term in its polynomial detects every single-bit error,
and mixing the data ID in catches a frame that lands on the wrong ID.

The receiver (``E2EReceiver``) classifies every frame it is handed and counts
each class; it never raises.
"""
from __future__ import annotations

from enum import IntEnum

_POLY = 0x1D


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC_TABLE = _make_table()


def crc8(data: bytes, init: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 of `data` (check value of b"123456789" is 0x4B)."""
    crc = init
    t = CRC_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ 0xFF


def crc8_prefix(data_id: int) -> int:
    """The CRC register after the data ID's two bytes (so each frame skips them)."""
    t = CRC_TABLE
    crc = t[0xFF ^ (data_id & 0xFF)]
    return t[crc ^ ((data_id >> 8) & 0xFF)]


def crc8_continue(register: int, data: bytes, start: int) -> int:
    """Finish the CRC from `register` over data[start:]."""
    t = CRC_TABLE
    crc = register
    for i in range(start, len(data)):
        crc = t[crc ^ data[i]]
    return crc ^ 0xFF


class FrameStatus(IntEnum):
    """How a received frame was classified."""

    OK = 0
    """CRC good, counter one ahead (or within the allowed gap: some frames lost)."""
    REPEATED = 1
    """CRC good, same counter as the last frame: a duplicate, not used."""
    WRONG_SEQUENCE = 2
    """CRC good, counter jumped beyond the allowed gap: not used; the counter resynchronises."""
    CORRUPT = 3
    """CRC mismatch: not used."""
    WRONG_LENGTH = 4
    """DLC differs from the contract: not used."""


class E2EReceiver:
    """Classifies the frames of one message and counts each class.

    ``max_delta`` is the largest counter step still accepted (AUTOSAR's
    MaxDeltaCounter): 1 accepts only consecutive frames; the default 3 accepts
    up to two lost frames in between, and counts them in ``lost``.
    """

    __slots__ = ("codec", "max_delta", "resync_s", "last_counter", "last_t", "counts", "lost")

    def __init__(self, codec, max_delta: int = 3, resync_s: float = 0.5) -> None:
        if not 1 <= max_delta <= 14:
            raise ValueError(f"max_delta: {max_delta} outside 1..14")
        self.codec = codec
        self.max_delta = max_delta
        self.resync_s = resync_s
        """After this long without a good frame the counter starts afresh (a new sender session)."""
        self.last_counter: int | None = None
        self.last_t = 0.0
        self.counts = [0] * len(FrameStatus)
        self.lost = 0

    def classify(self, data: bytes, t: float | None = None) -> FrameStatus:
        """Classify one frame; `t` (its timestamp, s) lets a long silence restart the sequence."""
        codec = self.codec
        if len(data) != codec.length:
            status = FrameStatus.WRONG_LENGTH
        elif not codec.crc_ok(data):
            status = FrameStatus.CORRUPT
        else:
            counter = data[1] & 15
            last = self.last_counter
            self.last_counter = counter
            if t is not None:
                # a sender that restarted (a new controller session) begins its counter again
                if last is not None and t - self.last_t > self.resync_s:
                    last = None
                self.last_t = t
            if last is None:
                status = FrameStatus.OK
            else:
                delta = (counter - last) & 15
                if delta == 0:
                    status = FrameStatus.REPEATED
                elif delta <= self.max_delta:
                    status = FrameStatus.OK
                    self.lost += delta - 1
                else:
                    status = FrameStatus.WRONG_SEQUENCE
        self.counts[status] += 1
        return status

    def reset(self) -> None:
        self.last_counter = None

    def as_dict(self) -> dict[str, int]:
        d = {s.name.lower(): self.counts[s] for s in FrameStatus}
        d["lost"] = self.lost
        return d


class AliveCounter:
    """The sender's side: the 4-bit counter of one message."""

    __slots__ = ("value",)

    def __init__(self) -> None:
        self.value = 15

    def next(self) -> int:
        self.value = (self.value + 1) & 15
        return self.value
