"""The bus contract: hybrid_hil.dbc loaded with cantools, and fast codecs derived from it.

The DBC is the single source of truth for IDs, layouts, scaling, units and
ranges.  cantools parses it (and is the reference codec in the tests); for the
control cycle we derive one compiled pack/unpack pair per message from the
same signal definitions, because cantools' general encoder costs tens of
microseconds a frame and the cycle has five frames to spare them on.

Layering follows cantools: ``Contract`` (the database) holds ``MessageCodec``s
(messages), which hold the DBC's signals.  Nothing here does I/O beyond
reading the DBC once.

Every message starts with the E2E header of AUTOSAR E2E Profile 1, variant
1A (byte 0: ``CRC``, bits 8-11: ``Counter`` 0..14; the DBC's ``E2EProfile``
and ``E2EDataIDMode`` attributes say so per message, see drivers/e2e.py).
``pack`` takes the counter (any integer: it is taken modulo 15, so a running
frame count will do) and the *payload* signals (every signal after CRC and
Counter, in DBC order), and fills in the CRC.  ``unpack`` returns the payload signals in the same order,
in physical units; it does not check the CRC (the E2E receiver does).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Callable

import cantools

from hybrid_hil.drivers import e2e
from hybrid_hil.drivers.errors import HilError

DBC_FILE = "hybrid_hil.dbc"
HEADER_SIGNALS = ("CRC", "Counter")


class EncodeError(HilError, ValueError):
    """A value that the contract cannot carry (out of range, NaN, wrong count)."""


class BusBudgetError(HilError, ValueError):
    """A control rate the contract's cycle cannot carry within the bus-load limit (one line)."""


@dataclass(frozen=True)
class SignalSpec:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    choices: dict[int, str]


class MessageCodec:
    """One DBC message: its identity and a compiled pack/unpack for its payload."""

    def __init__(self, message: "cantools.database.can.Message") -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.cycle_time_ms: int | None = message.cycle_time
        attrs = message.dbc.attributes if message.dbc else {}
        if "E2EDataID" not in attrs:
            raise ValueError(f"DBC message {self.name}: no E2EDataID attribute")
        self.data_id: int = int(attrs["E2EDataID"].value)
        self.e2e_profile, self.e2e_data_id_mode = _e2e_mode(message)
        if (self.e2e_profile, self.e2e_data_id_mode) != (e2e.PROFILE, e2e.DATA_ID_MODE):
            raise ValueError(f"DBC message {self.name}: E2E {self.e2e_profile} mode {self.e2e_data_id_mode} "
                             f"is not implemented (only {e2e.PROFILE} mode {e2e.DATA_ID_MODE})")
        specs = []
        for sig in message.signals:
            if sig.byte_order != "little_endian":
                raise ValueError(f"DBC signal {self.name}.{sig.name}: only Intel byte order is supported")
            if sig.is_multiplexer or sig.multiplexer_ids:
                raise ValueError(f"DBC signal {self.name}.{sig.name}: multiplexing is not supported")
            specs.append(SignalSpec(
                name=sig.name, start=sig.start, length=sig.length, signed=sig.is_signed,
                scale=float(sig.scale), offset=float(sig.offset),
                minimum=float(sig.minimum) if sig.minimum is not None else -math.inf,
                maximum=float(sig.maximum) if sig.maximum is not None else math.inf,
                unit=sig.unit or "",
                choices={int(k): str(v) for k, v in (sig.choices or {}).items()}))
        names = tuple(s.name for s in specs)
        if names[:2] != HEADER_SIGNALS or specs[0].start != 0 or specs[0].length != 8 \
                or specs[1].start != 8 or specs[1].length != 4:
            raise ValueError(f"DBC message {self.name}: must start with CRC 0|8 and Counter 8|4")
        self.signals: tuple[SignalSpec, ...] = tuple(specs)
        self.payload: tuple[SignalSpec, ...] = tuple(specs[2:])
        self.payload_names: tuple[str, ...] = names[2:]
        self._crc_table_prefix = e2e.crc8_prefix(self.data_id)
        # bounds on each payload signal's raw integer, so a value that rounds onto the DBC's limit is accepted
        self.raw_bounds: tuple[tuple[int, int], ...] = tuple(
            (math.ceil(round((s.minimum - s.offset) / s.scale, 6)), math.floor(round((s.maximum - s.offset) / s.scale, 6)))
            for s in self.payload)
        """(lowest, highest) raw value of each payload signal (the compiled pack's range check; sim_node/sync_kernel.py
        packs with the same bounds)."""
        self.pack: Callable[..., bytes] = self._compile_pack()
        self.crc: Callable[[bytes], int] = self._compile_crc()
        """The Profile 1 CRC of a frame of exactly ``length`` bytes (the E2E receiver checks the length first)."""
        self.unpack: Callable[[bytes], tuple] = self._compile_unpack()

    # The compiled functions are built from the DBC's signals as source text
    # (as namedtuple and dataclasses do): one expression per signal, the
    # DBC's numbers as constants, no per-call loops or calls beyond round(),
    # so a frame packs or unpacks in about a microsecond.  Every rewrite here
    # is exact: ``v - 0.0`` is ``v`` and ``r * scale + 0.0`` is ``r * scale`` for
    # scale > 0 (IEEE 754, -0.0 included); the masks left out are those of
    # raw values already inside them.  tests/drivers/test_contract.py checks
    # both against cantools' encode/decode over every signal's range.
    def _compile_pack(self) -> Callable[..., bytes]:
        args = [f"v{i}" for i in range(len(self.payload))]
        lines = [f"def pack(counter, {', '.join(args)}):", "    w = (counter % 15) << 8"]
        env: dict = {"_isfinite": math.isfinite, "_round": round, "_T": e2e.CRC_TABLE,
                     "_prefix": self._crc_table_prefix, "EncodeError": EncodeError}
        for i, s in enumerate(self.payload):
            v = args[i]
            lo, hi = self.raw_bounds[i]
            mask = (1 << s.length) - 1
            if s.scale == 1.0 and s.offset == 0.0:
                lines.append(f"    r = {v} if {v}.__class__ is int else _round({v})")
            else:
                x = f"({v} - {s.offset!r})" if s.offset != 0.0 else v
                # round() refuses NaN (ValueError) and infinities (OverflowError): no check on the happy path
                lines.append("    try:")
                lines.append(f"        r = _round({x} / {s.scale!r})")
                lines.append("    except (ValueError, OverflowError):")
                lines.append(f"        if not _isfinite({v}):")
                lines.append(f"            raise EncodeError(f'{self.name}.{s.name}: {{{v}!r}} is not finite') from None")
                lines.append("        raise")
            lines.append(f"    if not ({lo} <= r <= {hi}):")
            lines.append(f"        raise EncodeError(f'{self.name}.{s.name}: {{{v}!r}} outside "
                         f"[{s.minimum!r}, {s.maximum!r}] {s.unit}')")
            raw = "r" if 0 <= lo and hi <= mask else f"(r & {mask})"
            lines.append(f"    w |= {raw} << {s.start}")
        # byte 0 is still zero in w: the CRC (one unrolled table pass over bytes 1..) goes in there
        lines.append(f"    b = w.to_bytes({self.length}, 'little')")
        lines.append(f"    return (w | {_crc_expression(self.length, 'b')}).to_bytes({self.length}, 'little')")
        ns: dict = {}
        exec("\n".join(lines), env, ns)  # noqa: S102 - source built from the DBC above
        return ns["pack"]

    def _compile_crc(self) -> Callable[[bytes], int]:
        """The Profile 1 CRC of a frame of this message's length (byte 0 excluded), in one unrolled pass."""
        src = f"def crc(data):\n    return {_crc_expression(self.length, 'data')}"
        ns: dict = {}
        exec(src, {"_T": e2e.CRC_TABLE, "_prefix": self._crc_table_prefix}, ns)  # noqa: S102
        return ns["crc"]

    def _compile_unpack(self) -> Callable[[bytes], tuple]:
        exprs = []
        for s in self.payload:
            mask = (1 << s.length) - 1
            # the topmost signal needs no mask: nothing lies above it
            raw = f"(w >> {s.start})" if s.start + s.length >= 8 * self.length else f"((w >> {s.start}) & {mask})"
            if s.signed:      # two's complement, branch-free: (x ^ half) - half
                half = 1 << (s.length - 1)
                raw = f"(({raw} ^ {half}) - {half})"
            if s.scale == 1.0 and s.offset == 0.0:
                exprs.append(raw)
            elif s.offset == 0.0 and s.scale > 0.0:
                exprs.append(f"{raw} * {s.scale!r}")
            else:
                # multiply by the scale and add the offset, as cantools does, so both agree bit for bit
                exprs.append(f"{raw} * {s.scale!r} + {s.offset!r}")
        src = f"def unpack(data):\n    w = _from_bytes(data, 'little')\n    return ({', '.join(exprs)},)"
        ns: dict = {}
        exec(src, {"_from_bytes": int.from_bytes}, ns)  # noqa: S102
        return ns["unpack"]

    def header(self, data: bytes) -> tuple[int, int]:
        """(crc, counter) of a frame of this message."""
        return data[0], data[1] & 15

    def crc_ok(self, data: bytes) -> bool:
        """The frame's byte 0 is its Profile 1 CRC (a frame of another length is checked byte by byte)."""
        if len(data) == self.length:
            return self.crc(data) == data[0]
        return len(data) > 1 and e2e.crc8_continue(self._crc_table_prefix, data, 1) == data[0]

    def bits_worst_case(self) -> int:
        """Bits on the wire for one classic CAN frame of this message, worst-case stuffing
        (an FD-only message: its FD bits, nominal and data phase together)."""
        if self.length > 8:
            return sum(fd_frame_bits_worst_case(self.length))
        return frame_bits_worst_case(self.length)


def _crc_expression(length: int, data: str) -> str:
    """Source of CRC-8 (table ``_T``) from register ``_prefix`` over ``data[1:length]``: the byte loop of
    e2e.crc8_continue unrolled into one expression per frame length, ``_T[.._T[_prefix ^ data[1]].. ^ data[n-1]]``
    (no loop, no call: a third of the byte loop's cost; 63 levels for a 64-byte FD frame, well in the parser's limit)."""
    expr = "_prefix"
    for i in range(1, length):
        expr = f"_T[{expr} ^ {data}[{i}]]"
    return expr


def _e2e_mode(message) -> tuple[str, str]:
    """(profile, data-ID mode) of a message from its DBC attributes (absent: the DBC's defaults, P01 / BOTH)."""
    attrs = message.dbc.attributes if message.dbc else {}

    def value(name: str, default: str) -> str:
        attr = attrs.get(name)
        if attr is None:
            return default
        choices = getattr(attr.definition, "choices", None)
        if isinstance(attr.value, int) and choices:     # an ENUM attribute is stored as its index
            return str(choices[attr.value]) if 0 <= attr.value < len(choices) else str(attr.value)
        return str(attr.value)
    return value("E2EProfile", "P01"), value("E2EDataIDMode", "BOTH")


FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
FD_DATA_BITRATE = 5_000_000
"""The data-phase bit rate assumed for the FD budget when none is given (1 Mbit/s nominal, 5 Mbit/s data)."""


def fd_frame_bits_worst_case(length: int) -> tuple[int, int]:
    """CAN FD, 11-bit ID, bit-rate switch: (bits at the nominal rate, bits at the data rate), worst case.

    Nominal phase: SOF, 11 ID bits, RRS, IDE, FDF, res, BRS (17 bits, plus a dynamic stuff bit every
    4 after the first: 4), and after the CRC: its delimiter, ACK, ACK delimiter, 7 EOF and 3 IFS
    (13): 34 bits.  Data phase: ESI, 4 DLC bits and the 8n data bits, dynamically stuffed (one per 4
    bits), the 4-bit stuff count and the CRC (17 bits up to 16 data bytes, else 21) with their fixed
    stuff bits (one per 4 bits, and one before: ceil((4 + crc) / 4))."""
    if length not in FD_LENGTHS:
        raise ValueError(f"{length} bytes is not a CAN FD frame length {FD_LENGTHS}")
    crc = 17 if length <= 16 else 21
    body = 5 + 8 * length
    return 17 + (17 - 1) // 4 + 13, body + body // 4 + 4 + crc + -(-(4 + crc) // 4)


def frame_bits_worst_case(dlc: int) -> int:
    """Classic CAN, 11-bit ID: 47 + 8n bits, plus a stuff bit every 4 bits after the first
    of the 34 + 8n stuffable bits (SOF .. CRC), the usual worst case."""
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


class Contract:
    """The whole bus contract: the cantools database and one codec per message."""

    def __init__(self, database: "cantools.database.can.Database") -> None:
        self.database = database
        self.messages: dict[str, MessageCodec] = {m.name: MessageCodec(m) for m in database.messages}
        self.by_id: dict[int, MessageCodec] = {c.frame_id: c for c in self.messages.values()}

    def __getitem__(self, name: str) -> MessageCodec:
        return self.messages[name]

    # Frames of one control cycle: SYNC, the encoders, both gauge frames, the command.
    CYCLE = ("Sync", "JointEncoders", "GaugesA", "GaugesB", "ActuatorCommand")
    # On a CAN FD bus: SYNC, all sensors in one frame, the command (every frame FD, with bit-rate switch).
    CYCLE_FD = ("Sync", "SensorsFD", "ActuatorCommand")
    # The 3-joint rig (Fig 11, q3 the wrist rotation), CAN FD only: SYNC, the three joints and the eight
    # gauges in one frame, the three torques in one frame.  On classic CAN the third joint would need a
    # frame each way (its encoder, its torque): 885 bits a cycle worst case, 775 Hz at most at 70 % of
    # 1 Mbit/s, below the task's 1 kHz (docs/fig11.md); so the 3-joint cycle is FD's.
    CYCLE3_FD = ("Sync", "SensorsFD3", "ActuatorCommand3")
    SENSOR_FRAMES = ("JointEncoders", "GaugesA", "GaugesB")
    SENSOR_FRAMES_FD = ("SensorsFD",)
    SENSOR_FRAMES3_FD = ("SensorsFD3",)

    def cycle(self, fd: bool = False, joints: int = 2) -> tuple[str, ...]:
        if joints == 3:
            if not fd:
                raise BusBudgetError("the 3-joint cycle is CAN FD only (SensorsFD3, ActuatorCommand3): "
                                     "classic CAN has no frames for the third joint")
            return self.CYCLE3_FD
        if joints != 2:
            raise BusBudgetError(f"the contract has cycles for 2 or 3 joints, not {joints}")
        return self.CYCLE_FD if fd else self.CYCLE

    def bits_per_cycle(self, joints: int = 2) -> int:
        return sum(self.messages[n].bits_worst_case() for n in self.cycle(False, joints))

    def background_bits_per_second(self) -> float:
        """Bus use of the frames with their own cycle time (the device heartbeat)."""
        return sum(c.bits_worst_case() * 1000.0 / c.cycle_time_ms
                   for c in self.messages.values() if c.cycle_time_ms)

    def frame_time_s(self, name: str, fd: bool = False, bitrate: float = 1_000_000,
                     data_bitrate: float | None = None) -> float:
        """Worst-case time one frame of `name` occupies the bus (classic, or FD with bit-rate switch)."""
        length = self.messages[name].length
        if not fd:
            return frame_bits_worst_case(length) / bitrate
        nominal, data = fd_frame_bits_worst_case(min(n for n in FD_LENGTHS if n >= length))
        return nominal / bitrate + data / (data_bitrate or FD_DATA_BITRATE)

    def cycle_time_s(self, fd: bool = False, bitrate: float = 1_000_000, data_bitrate: float | None = None,
                     joints: int = 2) -> float:
        return sum(self.frame_time_s(n, fd, bitrate, data_bitrate) for n in self.cycle(fd, joints))

    def background_load(self, fd: bool = False, bitrate: float = 1_000_000,
                        data_bitrate: float | None = None) -> float:
        """Fraction of the bus the frames with their own cycle time take (the heartbeat)."""
        return sum(self.frame_time_s(c.name, fd, bitrate, data_bitrate) * 1000.0 / c.cycle_time_ms
                   for c in self.messages.values() if c.cycle_time_ms)

    def max_rate_hz(self, bitrate: float = 1_000_000, load: float = 0.70, fd: bool = False,
                    data_bitrate: float | None = None, joints: int = 2) -> float:
        """Highest control rate whose worst-case bus load stays at `load` (classic CAN, or CAN FD with the
        FD cycle at `data_bitrate`, default FD_DATA_BITRATE)."""
        if not fd:
            return (bitrate * load - self.background_bits_per_second()) / self.bits_per_cycle(joints)
        return (load - self.background_load(True, bitrate, data_bitrate)) / self.cycle_time_s(True, bitrate,
                                                                                              data_bitrate, joints)

    def bus_load(self, rate_hz: float, fd: bool = False, bitrate: float = 1_000_000,
                 data_bitrate: float | None = None, joints: int = 2) -> float:
        """Worst-case fraction of the bus the cycle at `rate_hz` and the background frames take."""
        return rate_hz * self.cycle_time_s(fd, bitrate, data_bitrate, joints) + self.background_load(
            fd, bitrate, data_bitrate)

    def check_budget(self, rate_hz: float, fd: bool = False, bitrate: float = 1_000_000,
                     data_bitrate: float | None = None, joints: int = 2, load: float = 0.70) -> float:
        """The worst-case bus load of the cycle at `rate_hz` (recomputed from the DBC's frames);
        BusBudgetError, one line, when it exceeds `load`."""
        need = self.bus_load(rate_hz, fd, bitrate, data_bitrate, joints)
        if need > load:
            frames = self.cycle(fd, joints)
            bus = (f"CAN FD bus ({bitrate / 1e6:g} Mbit/s, data {(data_bitrate or FD_DATA_BITRATE) / 1e6:g} Mbit/s)"
                   if fd else f"{bitrate / 1e6:g} Mbit/s classic CAN bus")
            raise BusBudgetError(
                f"bus budget: {rate_hz:g} Hz of the {joints}-joint cycle ({', '.join(frames)}: "
                f"{self.cycle_time_s(fd, bitrate, data_bitrate, joints) * 1e6:.0f} us a cycle worst case) needs "
                f"{need:.0%} of a {bus}, above the {load:.0%} limit "
                f"(at most {math.floor(self.max_rate_hz(bitrate, load, fd, data_bitrate, joints))} Hz)")
        return need


@lru_cache(maxsize=1)
def load_contract() -> Contract:
    """The contract shipped with the package (parsed once per process)."""
    text = resources.files("hybrid_hil.drivers").joinpath(DBC_FILE).read_text()
    return Contract(cantools.database.load_string(text, database_format="dbc"))


def dbc_path() -> str:
    return str(resources.files("hybrid_hil.drivers").joinpath(DBC_FILE))
