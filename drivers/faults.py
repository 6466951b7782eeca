"""Fault injection between the controller and the node: a python-can ``Bus`` that misbehaves on purpose.

``FaultyBus`` wraps any bus.  Each direction (``send``: frames this side puts
on the bus, ``recv``: frames it takes off) has a tuple of ``FaultRule``s; a
frame goes through every rule whose ID set holds its ID, in order, and each
rule can, in this order:

- black it out (while ``blackout()`` returns True, or by position in the
  stream of matching frames: ``blackout_frames = (first, count)``),
- drop it (``drop_rate``, in bursts of ``drop_burst``),
- flip one random bit of its data (``bitflip_rate``),
- duplicate it (``duplicate_rate``),
- swap it with the next matching frame (``reorder_rate``),
- hold it until ``delay_frames`` more matching frames have passed.

On the receive side a ``JunkSpec`` adds random frames (random IDs, DLCs and
payloads): ``per_frame`` of them before each real frame (deterministic, for
lockstep runs) or ``rate_hz`` of them per second of wall time.  ``JunkFlood``
does the same from a thread of its own onto any bus, so every peer sees it.

Everything is seeded (``random.Random(seed)``): the same seed and the same
traffic give the same faults.  Every injected fault is counted per kind,
direction and ID (``counts``), so a test can check that the receivers
rejected and counted exactly what was injected.  A corrupted, duplicated or
junk frame is always a new ``Message``: frames handed over by the inner bus
are never mutated (the in-process bus shares them between receivers).

Driver layer: no clock beyond the junk rate and recv's timeout, no logging, no knowledge of the loop.
"""
from __future__ import annotations

import random
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Annotated, Callable, Iterable

import can

from hybrid_hil.drivers.config import NON_NEGATIVE, PROBABILITY, Range, check_fields

SEND = "send"
RECV = "recv"
DIRECTIONS = (SEND, RECV)
KINDS = ("seen", "blackout", "dropped", "flipped", "duplicated", "reordered", "delayed", "junk",
         "delivered", "delivered_corrupt")
MAX_STD_ID = 0x7FF
MAX_EXT_ID = 0x1FFFFFFF
_DRAIN_LIMIT = 4096


@dataclass(frozen=True)
class FaultRule:
    """The faults applied to the frames of one direction whose arbitration ID is in ``ids``."""

    ids: frozenset[int] | None = None
    """IDs this rule acts on; None: every frame."""
    drop_rate: Annotated[float, PROBABILITY] = 0.0
    """Probability that a frame starts a drop burst."""
    drop_burst: Annotated[int, Range(ge=1)] = 1
    """Frames lost in a row once a drop starts (the first included)."""
    blackout: Callable[[], bool] | None = None
    """While this returns True every matching frame is lost (tick- or time-based windows)."""
    blackout_frames: Annotated[tuple[int, int], Range(ge=0, n=2)] = (0, 0)
    """(first, count): the matching frames numbered first .. first + count - 1 (from 0) are lost."""
    bitflip_rate: Annotated[float, PROBABILITY] = 0.0
    """Probability that one random bit of a frame's data is flipped."""
    duplicate_rate: Annotated[float, PROBABILITY] = 0.0
    reorder_rate: Annotated[float, PROBABILITY] = 0.0
    """Probability that a frame is held back and sent after the next matching frame."""
    delay_frames: Annotated[int, NON_NEGATIVE] = 0
    """Each frame is held until this many further matching frames have passed."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.ids is not None and not isinstance(self.ids, frozenset):
            object.__setattr__(self, "ids", frozenset(self.ids))

    def matches(self, arbitration_id: int) -> bool:
        return self.ids is None or arbitration_id in self.ids


@dataclass(frozen=True)
class JunkSpec:
    """Random frames: IDs uniform in ``id_range`` (minus ``avoid``), DLC 0..8, random payload."""

    per_frame: Annotated[int, NON_NEGATIVE] = 0
    """Junk frames delivered before each real received frame."""
    rate_hz: Annotated[float, NON_NEGATIVE] = 0.0
    """Or: junk frames per second of wall time, delivered at each receive call."""
    id_range: tuple[int, int] = (0, MAX_STD_ID)
    avoid: frozenset[int] = frozenset()
    """IDs junk never uses (e.g. the contract's, for pure foreign traffic)."""
    extended_rate: Annotated[float, PROBABILITY] = 0.0
    """Fraction of junk frames with a random 29-bit ID."""

    def __post_init__(self) -> None:
        check_fields(self)
        lo, hi = self.id_range
        if not 0 <= lo <= hi <= MAX_STD_ID:
            raise ValueError(f"id_range: ({lo}, {hi}) not within 0..0x7FF")
        if not isinstance(self.avoid, frozenset):
            object.__setattr__(self, "avoid", frozenset(self.avoid))
        if len(self.avoid.intersection(range(lo, hi + 1))) > hi - lo:
            raise ValueError("avoid: leaves no ID in id_range")

    @property
    def active(self) -> bool:
        return self.per_frame > 0 or self.rate_hz > 0.0


def random_frame(rng: random.Random, spec: JunkSpec = JunkSpec()) -> can.Message:
    """One junk frame (a fresh Message, timestamped now)."""
    if spec.extended_rate and rng.random() < spec.extended_rate:
        arb, ext = rng.randint(0, MAX_EXT_ID), True
    else:
        lo, hi = spec.id_range
        arb = rng.randint(lo, hi)
        while arb in spec.avoid:
            arb = rng.randint(lo, hi)
        ext = False
    dlc = rng.randint(0, 8)
    return can.Message(timestamp=time.time(), arbitration_id=arb, is_extended_id=ext,
                       data=bytes(rng.getrandbits(8) for _ in range(dlc)))


def flip_bit(msg: can.Message, bit: int) -> can.Message:
    """A copy of `msg` with data bit `bit` (0 = LSB of byte 0) inverted."""
    data = bytearray(msg.data)
    data[bit >> 3] ^= 1 << (bit & 7)
    return _copy(msg, bytes(data))


def _copy(msg: can.Message, data: bytes | None = None) -> can.Message:
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                       channel=msg.channel, dlc=msg.dlc if data is None else len(data),
                       data=bytes(msg.data) if data is None else data, is_fd=msg.is_fd, is_rx=msg.is_rx)


class FaultCounts:
    """Injected faults per (direction, kind) and arbitration ID."""

    def __init__(self) -> None:
        self._c: dict[tuple[str, str], Counter] = {(d, k): Counter() for d in DIRECTIONS for k in KINDS}

    def add(self, direction: str, kind: str, arbitration_id: int, n: int = 1) -> None:
        self._c[(direction, kind)][arbitration_id] += n

    def by_id(self, kind: str, direction: str) -> dict[int, int]:
        return dict(self._c[(direction, kind)])

    def total(self, kind: str, direction: str | None = None, ids: Iterable[int] | None = None) -> int:
        dirs = DIRECTIONS if direction is None else (direction,)
        want = None if ids is None else set(ids)
        return sum(n for d in dirs for i, n in self._c[(d, kind)].items() if want is None or i in want)

    def as_dict(self) -> dict[str, dict[str, int]]:
        """direction -> kind -> total (kinds with nothing counted left out)."""
        return {d: {k: sum(self._c[(d, k)].values()) for k in KINDS if self._c[(d, k)]} for d in DIRECTIONS}


class _Stage:
    """One rule's state: its RNG draws, burst, frame numbering and held frames."""

    __slots__ = ("rule", "index", "burst_left", "held", "swap")

    def __init__(self, rule: FaultRule) -> None:
        self.rule = rule
        self.index = 0
        self.burst_left = 0
        self.held: deque = deque()
        self.swap: tuple | None = None


class FaultyBus(can.BusABC):
    """A python-can bus that injects seeded faults into the traffic of `inner`.

    ``send_rules`` / ``recv_rules``: the FaultRules of each direction;
    ``junk``: random frames mixed into what ``recv`` returns (``junk_clock`` paces
    ``junk.rate_hz``: wall time by default, a simulated clock for lockstep runs).  ``enabled``
    (a plain attribute) switches every fault off and on at run time; held
    frames are still released in order.  ``counts`` holds what was injected.
    """

    def __init__(self, inner: can.BusABC, *, send_rules: Iterable[FaultRule] = (), recv_rules: Iterable[FaultRule] = (),
                 junk: JunkSpec = JunkSpec(), seed: int = 1, own_inner: bool = False,
                 junk_clock: Callable[[], float] = time.perf_counter, **kwargs) -> None:
        self.inner = inner
        self.own_inner = own_inner
        self.seed = seed
        self.rng = random.Random(seed)
        self.junk = junk
        self.junk_clock = junk_clock
        self.enabled = True
        self.counts = FaultCounts()
        self._stages = {SEND: [_Stage(r) for r in send_rules], RECV: [_Stage(r) for r in recv_rules]}
        self._rx_ready: deque[can.Message] = deque()
        self._junk_t0: float | None = None
        self._junk_sent = 0
        self.channel_info = f"faulty({getattr(inner, 'channel_info', inner)})"
        super().__init__(channel=getattr(inner, "channel", None), **kwargs)

    # -- the pipeline -------------------------------------------------------------------
    def _process(self, msg: can.Message, direction: str) -> list[tuple[can.Message, bool]]:
        """The frames (and whether each is corrupt) that leave the fault stages for one frame in."""
        counts = self.counts
        arb = msg.arbitration_id
        frames = [(msg, False)]
        if not self.enabled:
            # faults off: what the stages still hold goes out first, in order; only that release is counted
            released = [f for stage in self._stages[direction] for f in self._release(stage)]
            for m, corrupt in released:
                counts.add(direction, "delivered", m.arbitration_id)
                if corrupt:
                    counts.add(direction, "delivered_corrupt", m.arbitration_id)
            return released + frames
        counts.add(direction, "seen", arb)
        for stage in self._stages[direction]:
            if not stage.rule.matches(arb):
                continue
            out = []
            for m, corrupt in frames:
                out.extend(self._stage(stage, m, corrupt, direction))
            frames = out
            if not frames:
                break
        for m, corrupt in frames:
            counts.add(direction, "delivered", m.arbitration_id)
            if corrupt:
                counts.add(direction, "delivered_corrupt", m.arbitration_id)
        return frames

    def _stage(self, st: _Stage, msg: can.Message, corrupt: bool, direction: str) -> list[tuple[can.Message, bool]]:
        rule, rng, counts, arb = st.rule, self.rng, self.counts, msg.arbitration_id
        index = st.index
        st.index += 1
        first, count = rule.blackout_frames
        if (count and first <= index < first + count) or (rule.blackout is not None and rule.blackout()):
            counts.add(direction, "blackout", arb)
            return []
        if st.burst_left:
            st.burst_left -= 1
            counts.add(direction, "dropped", arb)
            return []
        if rule.drop_rate and rng.random() < rule.drop_rate:
            st.burst_left = rule.drop_burst - 1
            counts.add(direction, "dropped", arb)
            return []
        if rule.bitflip_rate and msg.data and rng.random() < rule.bitflip_rate:
            msg = flip_bit(msg, rng.randrange(8 * len(msg.data)))
            corrupt = True
            counts.add(direction, "flipped", arb)
        out = [(msg, corrupt)]
        if rule.duplicate_rate and rng.random() < rule.duplicate_rate:
            out.append((_copy(msg), corrupt))
            counts.add(direction, "duplicated", arb)
        if rule.reorder_rate and st.swap is None and rng.random() < rule.reorder_rate:
            st.swap = out
            counts.add(direction, "reordered", arb)
            return []
        if st.swap is not None:
            out, st.swap = out + st.swap, None
        if rule.delay_frames:
            counts.add(direction, "delayed", arb, len(out))
            st.held.extend(out)
            out = []
            while len(st.held) > rule.delay_frames:
                out.append(st.held.popleft())
        return out

    @staticmethod
    def _release(st: _Stage) -> list:
        out = list(st.held)
        st.held.clear()
        if st.swap is not None:
            out.extend(st.swap)
            st.swap = None
        return out

    def held(self) -> int:
        """Frames currently held back by delay or reorder stages."""
        return sum(len(s.held) + (len(s.swap) if s.swap else 0) for ss in self._stages.values() for s in ss)

    # -- python-can ---------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        for m, _ in self._process(msg, SEND):
            self.inner.send(m, timeout)

    def _junk_due(self) -> int:
        spec = self.junk
        if not spec.active or not self.enabled:
            return 0
        if spec.rate_hz <= 0.0:
            return 0
        now = self.junk_clock()
        if self._junk_t0 is None:
            self._junk_t0 = now
            return 0
        due = int((now - self._junk_t0) * spec.rate_hz) - self._junk_sent
        return max(0, due)

    def _add_junk(self, n: int, rated: bool) -> None:
        spec, rng = self.junk, self.rng
        for _ in range(n):
            m = random_frame(rng, spec)
            self.counts.add(RECV, "junk", m.arbitration_id)
            self._rx_ready.append(m)
        if rated:
            self._junk_sent += n

    def _recv_internal(self, timeout: float | None):
        ready = self._rx_ready
        n = self._junk_due()
        if n:
            self._add_junk(n, True)
        if ready:
            return ready.popleft(), False
        clock = time.monotonic
        deadline = None if timeout is None else clock() + max(0.0, timeout)
        while True:
            remaining = None if deadline is None else max(0.0, deadline - clock())
            msg = self.inner.recv(remaining)
            if msg is None:
                return None, False
            frames = self._process(msg, RECV)
            if frames and self.junk.per_frame and self.enabled:
                self._add_junk(self.junk.per_frame, False)
            ready.extend(m for m, _ in frames)
            if ready:
                return ready.popleft(), False
            if deadline is not None and clock() >= deadline:
                # frames went in but none came out (dropped or held): take what is already queued
                # behind them, so a lost frame never hides the next one from a zero-timeout poll
                for _ in range(_DRAIN_LIMIT):
                    msg = self.inner.recv(0.0)
                    if msg is None:
                        return None, False
                    ready.extend(m for m, _ in self._process(msg, RECV))
                    if ready:
                        return ready.popleft(), False
                return None, False

    def flush(self) -> None:
        """Release every held frame: sent now on the send side, returned first by recv on the receive side."""
        for direction in DIRECTIONS:
            for st in self._stages[direction]:
                for m, corrupt in self._release(st):
                    self.counts.add(direction, "delivered", m.arbitration_id)
                    if corrupt:
                        self.counts.add(direction, "delivered_corrupt", m.arbitration_id)
                    if direction == SEND:
                        self.inner.send(m)
                    else:
                        self._rx_ready.append(m)

    def fileno(self) -> int:
        raise NotImplementedError("FaultyBus has no file descriptor")

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        if self.own_inner:
            self.inner.shutdown()


class Switch:
    """A blackout window a test opens and closes: ``FaultRule(blackout=sw)``, then ``sw.on = True``."""

    __slots__ = ("on",)

    def __init__(self, on: bool = False) -> None:
        self.on = on

    def __call__(self) -> bool:
        return self.on


class TickWindow:
    """Blacked out while ``start <= tick() < start + length`` (lockstep: a window in control ticks)."""

    __slots__ = ("tick", "start", "length", "first_hit")

    def __init__(self, start: int, length: int, tick: Callable[[], int] | None = None) -> None:
        if length < 0:
            raise ValueError(f"length: must be >= 0, got {length}")
        self.start, self.length = start, length
        self.tick = tick
        self.first_hit: int | None = None

    def __call__(self) -> bool:
        if self.tick is None:
            return False
        t = self.tick()
        inside = self.start <= t < self.start + self.length
        if inside and self.first_hit is None:
            self.first_hit = t
        return inside


class JunkFlood:
    """Random frames onto `bus` at `rate_hz` from a thread of its own (wall clock), seeded.

    Sends in bursts every ``batch_s`` to keep the average rate; ``sent`` and
    ``by_id`` count what went out, ``send_errors`` what the bus refused.
    """

    def __init__(self, bus: can.BusABC, rate_hz: float = 10_000.0, *, seed: int = 1, spec: JunkSpec = JunkSpec(),
                 batch_s: float = 0.001, clock: Callable[[], float] = time.perf_counter) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz: must be > 0, got {rate_hz}")
        if not batch_s > 0.0:
            raise ValueError(f"batch_s: must be > 0, got {batch_s}")
        self.bus, self.rate_hz, self.spec, self.batch_s, self.clock = bus, rate_hz, spec, batch_s, clock
        self.rng = random.Random(seed)
        self.sent = 0
        self.send_errors = 0
        self.by_id: Counter = Counter()
        self.elapsed_s = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> "JunkFlood":
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="junk-flood", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = self.clock()
        rng, spec, bus = self.rng, self.spec, self.bus
        while not self._stop.is_set():
            due = int((self.clock() - t0) * self.rate_hz) - self.sent - self.send_errors
            for _ in range(due):
                m = random_frame(rng, spec)
                try:
                    bus.send(m)
                except (can.CanError, OSError, ValueError):
                    self.send_errors += 1
                    continue
                self.sent += 1
                self.by_id[m.arbitration_id] += 1
            self._stop.wait(self.batch_s)
        self.elapsed_s = self.clock() - t0

    @property
    def achieved_hz(self) -> float:
        return self.sent / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> "JunkFlood":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["FaultRule", "JunkSpec", "FaultyBus", "FaultCounts", "JunkFlood", "Switch", "TickWindow",
           "random_frame", "flip_bit", "SEND", "RECV"]
