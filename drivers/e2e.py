"""End-to-end protection of every frame: AUTOSAR E2E Profile 1, variant 1A (data-ID mode BOTH).

Bit for bit what an AUTOSAR Profile 1 peer configured with ``CRCOffset = 0``,
``CounterOffset = 8``, ``DataIDMode = E2E_P01_DATAID_BOTH`` and the message's
16-bit ``E2EDataID`` sends and accepts (the DBC states profile and mode per
message: attributes ``E2EProfile`` and ``E2EDataIDMode``):

- byte 0 is the CRC: CRC-8/SAE-J1850 (polynomial 0x1D) chained as Profile 1
  chains ``Crc_CalculateCRC8`` over the data ID's low byte, its high byte, then
  bytes 1..DLC-1, and XORs the result with 0xFF.  Each chained call undoes the
  previous call's final XOR, so the net CRC is the J1850 register started at
  0x00 with no final XOR (not the catalogue CRC-8/SAE-J1850, init and xor-out
  0xFF, that this project used before: no Profile 1 peer accepted those frames).
- bits 8-11 (the low nibble of byte 1) are the alive counter, 0..14, one step
  per frame, 14 wrapping to 0; 15 is not a valid Profile 1 counter.

The receiver (``E2EReceiver``) follows Profile 1's check: the counter step
``delta`` from the last valid counter is taken modulo 15; 0 is a repeat (no
new data), 1..MaxDeltaCounter is in sequence (delta - 1 frames lost),
anything more is a wrong sequence, after which the sequence must be seen
again (``sync_frames`` frames in a row, Profile 1's SyncCounter) before a
frame is used.  It classifies every frame it is handed, counts each class,
and never raises.  A frozen or repeating sender therefore delivers nothing:
the driver sees no fresh sample and the loop's sensor timeout trips.
"""
from __future__ import annotations

from enum import IntEnum

_POLY = 0x1D
PROFILE = "P01"
DATA_ID_MODE = "BOTH"
COUNTER_MODULUS = 15
"""Profile 1 counters run 0..14; 15 is invalid."""


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC_TABLE = _make_table()


def crc8(data: bytes, init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8 with the SAE-J1850 polynomial; the defaults give the catalogue CRC-8/SAE-J1850
    (check value of b"123456789" 0x4B), ``init=0, xor_out=0`` the register Profile 1 uses."""
    crc = init
    t = CRC_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ xor_out


def crc8_prefix(data_id: int) -> int:
    """Profile 1 (mode BOTH): the CRC register after the data ID's two bytes, low byte first
    (computed once per message, so each frame only runs over its own bytes)."""
    t = CRC_TABLE
    crc = t[data_id & 0xFF]
    return t[crc ^ ((data_id >> 8) & 0xFF)]


def crc8_continue(register: int, data: bytes, start: int) -> int:
    """Finish the Profile 1 CRC from `register` over data[start:]."""
    t = CRC_TABLE
    crc = register
    for i in range(start, len(data)):
        crc = t[crc ^ data[i]]
    return crc


def p01_crc(data_id: int, data: bytes) -> int:
    """The Profile 1 CRC of a whole frame (byte 0 excluded), for tools and tests."""
    return crc8_continue(crc8_prefix(data_id), data, 1)


class FrameStatus(IntEnum):
    """How a received frame was classified (Profile 1's check status in brackets)."""

    OK = 0
    """CRC good, counter one ahead or within the allowed gap, some frames lost (OK, OKSOMELOST)."""
    REPEATED = 1
    """CRC good, same counter as the last valid frame: a duplicate or a frozen sender, not used (REPEATED)."""
    WRONG_SEQUENCE = 2
    """CRC good, counter jumped beyond the allowed gap: not used; the sequence must be seen again (WRONGSEQUENCE)."""
    CORRUPT = 3
    """CRC mismatch, or the invalid counter 15: not used (WRONGCRC)."""
    WRONG_LENGTH = 4
    """DLC differs from the contract: not used."""
    SYNC = 5
    """CRC good and in sequence again after a wrong sequence, but not yet ``sync_frames`` in a row: not used (SYNC)."""


_OK, _REPEATED, _WRONG_SEQUENCE, _CORRUPT, _WRONG_LENGTH, _SYNC = (
    FrameStatus.OK, FrameStatus.REPEATED, FrameStatus.WRONG_SEQUENCE, FrameStatus.CORRUPT,
    FrameStatus.WRONG_LENGTH, FrameStatus.SYNC)


class E2EReceiver:
    """Classifies the frames of one message and counts each class.

    ``max_delta`` is the largest counter step still accepted (Profile 1's
    MaxDeltaCounter): 1 accepts only consecutive frames; the default 3 accepts
    up to two lost frames in between, and counts them in ``lost``.
    ``sync_frames`` in-sequence frames must follow a wrong sequence before a
    frame is used again (so a sender alternating between two counters never
    delivers).  After ``resync_s`` without a valid frame (frame timestamps), a
    counter *jump* is taken as a new sender session, not a wrong sequence; the
    *same* counter is a repeat however long the silence (a frozen sender is not
    a new session; a restarted one that happens to resume on the old counter
    loses one frame).
    """

    __slots__ = ("codec", "max_delta", "resync_s", "sync_frames", "last_counter", "last_t", "syncing",
                 "counts", "lost")

    def __init__(self, codec, max_delta: int = 3, resync_s: float = 0.5, sync_frames: int = 1) -> None:
        if not 1 <= max_delta <= 14:
            raise ValueError(f"max_delta: {max_delta} outside 1..14")
        if sync_frames < 0:
            raise ValueError(f"sync_frames: {sync_frames} below 0")
        self.codec = codec
        self.max_delta = max_delta
        self.resync_s = resync_s
        self.sync_frames = sync_frames
        self.last_counter: int | None = None
        self.last_t = 0.0
        self.syncing = 0
        """In-sequence frames still needed before one is used (after a wrong sequence)."""
        self.counts = [0] * len(FrameStatus)
        self.lost = 0

    def classify(self, data: bytes, t: float | None = None) -> FrameStatus:
        """Classify one frame; `t` (its timestamp, s) lets a long silence start a new session."""
        codec = self.codec
        if len(data) != codec.length:
            status = _WRONG_LENGTH
        elif (counter := data[1] & 15) == 15 or codec.crc(data) != data[0]:
            status = _CORRUPT
        else:
            last = self.last_counter
            if last is None:
                status = _OK
                self.syncing = 0
            else:
                delta = counter - last
                if delta < 0:
                    delta += 15
                if delta == 1 and not self.syncing:
                    status = _OK                   # the usual case: the next frame, in sequence
                elif delta == 0:
                    status = _REPEATED
                elif t is not None and delta > self.max_delta and t - self.last_t > self.resync_s:
                    status = _OK                   # a new sender session after a silence
                    self.syncing = 0
                elif delta > self.max_delta:
                    status = _WRONG_SEQUENCE
                    self.syncing = self.sync_frames
                elif self.syncing:
                    status = _SYNC
                    self.syncing -= 1
                else:
                    status = _OK
                    self.lost += delta - 1
            if status is not _REPEATED:
                self.last_counter = counter
                if t is not None:
                    self.last_t = t
        self.counts[status] += 1
        return status

    def reset(self) -> None:
        self.last_counter = None
        self.syncing = 0

    def as_dict(self) -> dict[str, int]:
        d = {s.name.lower(): self.counts[s] for s in FrameStatus}
        d["lost"] = self.lost
        return d


class AliveCounter:
    """The sender's side: the Profile 1 counter of one message (0..14, wrapping 14 -> 0)."""

    __slots__ = ("value",)

    def __init__(self) -> None:
        self.value = 14

    def next(self) -> int:
        v = self.value + 1
        self.value = 0 if v == 15 else v
        return self.value
