"""ROS 2 message definitions and precompiled CDR codecs for the recorded topics.

Every recorded message is a ROS 2 message serialised as XCDR1 little-endian
CDR (what rmw/Fast-DDS puts on the wire and rosbag2 stores): a 4-byte
encapsulation header ``00 01 00 00``, then the fields in order, each primitive
aligned to its own size *relative to the end of that header*; strings are a
uint32 length (including the NUL) + bytes + NUL; sequences are a uint32 count
+ elements; fixed arrays are the elements only.

mcap-ros2-support's dynamic writer walks the parsed definition per message
(~15-25 us); here each topic's layout is turned once into a ``struct.Struct``
(cached per sequence-length shape, which is constant in a run), so encoding a
message is one ``pack`` call (~1 us).  Decoders are the mirror image and
return the same plain tuples the runtime hands in (see logs/topics.py).

``definition(type)`` gives the ``ros2msg`` schema text the ROS 2 way: the
type's own definition, then for each dependency a line of 80 '=' and
``MSG: pkg/Type`` and its definition, so Foxglove, PlotJuggler and
``ros2 bag`` can decode our own ``hil_msgs`` types without installing them.
"""
from __future__ import annotations

import inspect
import operator
import struct
from functools import lru_cache
from typing import Any, Callable, Sequence

from hybrid_hil.drivers.errors import HilError

CDR_LE_HEADER = b"\x00\x01\x00\x00"
_NS = 1_000_000_000

# --------------------------------------------------------------------------
# Message definitions (.msg text).  Standard types are copied verbatim from
# their ROS 2 packages (comments trimmed); hil_msgs are this project's own.
# --------------------------------------------------------------------------

MSG_DEFS: dict[str, str] = {
    "builtin_interfaces/msg/Time": """\
int32 sec
uint32 nanosec
""",
    "std_msgs/msg/Header": """\
builtin_interfaces/Time stamp
string frame_id
""",
    "can_msgs/msg/Frame": """\
std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data
""",
    "sensor_msgs/msg/JointState": """\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
""",
    "geometry_msgs/msg/Vector3": """\
float64 x
float64 y
float64 z
""",
    "geometry_msgs/msg/Wrench": """\
Vector3 force
Vector3 torque
""",
    "geometry_msgs/msg/WrenchStamped": """\
std_msgs/Header header
Wrench wrench
""",
    "rcl_interfaces/msg/Log": """\
byte DEBUG=10
byte INFO=20
byte WARN=30
byte ERROR=40
byte FATAL=50
builtin_interfaces/Time stamp
uint8 level
string name
string msg
string file
string function
uint32 line
""",
    "diagnostic_msgs/msg/KeyValue": """\
string key
string value
""",
    "diagnostic_msgs/msg/DiagnosticStatus": """\
byte OK=0
byte WARN=1
byte ERROR=2
byte STALE=3
byte level
string name
string message
string hardware_id
KeyValue[] values
""",
    "diagnostic_msgs/msg/DiagnosticArray": """\
std_msgs/Header header
DiagnosticStatus[] status
""",
    "hil_msgs/msg/GaugeCounts": """\
# Raw strain-gauge readings of the wrist sensor, one per voltage-divider pair
# (the paper's wrist has 8), in ADC counts, before calibration.
std_msgs/Header header
int32[] counts
""",
    "hil_msgs/msg/ControllerState": """\
# State of the hybrid controller (Raibert & Craig 1981, eqs 15-16) at one cycle.
# Task-space arrays have N entries in the constraint frame {C}; joint arrays one per joint.
std_msgs/Header header
uint64 tick
float64[] selection   # diagonal of S: 1 = force controlled, 0 = position controlled
float64[] x_d         # position setpoint in {C}, m
float64[] f_d         # force setpoint in {C}, N
float64[] x           # measured position in {C}, m
float64[] f           # measured force in {C}, N
float64[] x_e         # position error (I - S)(x_d - x) in {C}, m
float64[] f_e         # force error S (f_d - f) in {C}, N
float64[] tau_p       # position-loop joint torques, N*m or N
float64[] tau_f       # force-loop joint torques (incl. feed-forward J^T F_d), N*m or N
float64[] tau         # total commanded joint torques, N*m or N
""",
    "hil_msgs/msg/LoopTiming": """\
# Timing of one control cycle, nanoseconds.
std_msgs/Header header
uint64 tick
int64 period_ns        # start of this cycle minus start of the previous one
int64 lateness_ns      # actual minus scheduled start of this cycle
int64 compute_ns       # sensor frames in -> command computed
int64 sync_to_cmd_ns   # SYNC sent -> actuator command sent
uint32 missed_frames   # expected frames that did not arrive this cycle
uint32 late_frames     # frames that arrived after this cycle's deadline
""",
    "hil_msgs/msg/SimTruth": """\
# Ground truth of the simulated node at one plant step.
std_msgs/Header header
geometry_msgs/Wrench wrench   # true wrench at the wrist, sensor frame {H}, N and N*m
float64[] position            # true joint positions, rad / m
float64[] velocity            # true joint velocities, rad/s / m/s
float64[] effort              # joint torques applied to the plant, N*m / N
float64 surface_position      # base-frame X of the reaction surface plane, m
bool contact                  # hand touching the surface
""",
    "hil_msgs/msg/WrenchReference": """\
# A known load applied during calibration, sensor frame {H}.
std_msgs/Header header
string label
geometry_msgs/Wrench wrench
""",
    "hil_msgs/msg/TaskState": """\
# The task-level strategy's phase in force at one control cycle (hil/strategy.py, Fig 11).
std_msgs/Header header
uint64 tick
uint32 phase          # index of the phase in the strategy
string name           # the phase's name
""",
    "hil_msgs/msg/PegTruth": """\
# Ground truth of the simulated peg-in-hole rig (sim_node/peg.py) at one SYNC, base frame {B}.
std_msgs/Header header
float64[3] tip              # the peg's tip x, y (m) and the peg's angle (rad)
float64 depth               # the tip's depth along the hole's axis from its mouth, m (> 0: inside)
float64 lateral             # the tip across the hole's axis, m
float64 tilt                # the peg's angle to the hole's axis, rad
uint32 contacts             # contacts touching
float64 wall_penetration    # largest wall/side penetration within the last period, m
float64 normal_force        # largest single-contact normal force within the last period, N
float64 contact_force       # largest |net contact force| on the peg within the last period, N
""",
    "hil_msgs/msg/CanFdFrame": """\
# A CAN FD frame (ros2_socketcan_msgs/FdFrame plus the FD flags); header.frame_id is the CAN channel.
std_msgs/Header header
uint32 id
bool is_extended
bool is_error
bool brs  # bit rate switch: the data phase ran at the data bit rate
bool esi  # error state indicator: the sender was error passive
uint8 len  # data length in bytes (0..64)
uint8[] data
""",
}

_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def _dependencies(type_name: str) -> list[str]:
    """Direct non-primitive field types of ``pkg/msg/Type``, as ``pkg/msg/Type``."""
    pkg = type_name.split("/")[0]
    deps: list[str] = []
    for line in MSG_DEFS[type_name].splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line:
            continue
        ftype = line.split()[0].split("[", 1)[0].split("<", 1)[0]
        if ftype in _PRIMITIVES:
            continue
        if "/" in ftype:
            dpkg, dname = ftype.split("/")[0], ftype.split("/")[-1]
        else:
            dpkg, dname = (("std_msgs", ftype) if ftype == "Header" else (pkg, ftype))
        full = f"{dpkg}/msg/{dname}"
        if full not in deps:
            deps.append(full)
    return deps


@lru_cache(maxsize=None)
def definition(type_name: str) -> str:
    """Full ``ros2msg`` schema text of ``type_name`` with its dependencies (ROS 2 convention)."""
    if type_name not in MSG_DEFS:
        raise ValueError(f"type_name: no definition for {type_name!r}")
    order: list[str] = []
    todo = _dependencies(type_name)
    while todo:
        dep = todo.pop(0)
        if dep not in order:
            order.append(dep)
            todo.extend(_dependencies(dep))
    parts = [MSG_DEFS[type_name].rstrip("\n")]
    for dep in order:
        pkg, _, name = dep.split("/")
        parts.append("=" * 80 + f"\nMSG: {pkg}/{name}\n" + MSG_DEFS[dep].rstrip("\n"))
    return "\n".join(parts) + "\n"


# --------------------------------------------------------------------------
# Layout compiler: builds a little-endian struct format with CDR padding.
# --------------------------------------------------------------------------

class _Layout:
    """Accumulates a ``struct`` format; ``off`` is the CDR offset (after the 4-byte header)."""

    __slots__ = ("parts", "off")

    def __init__(self) -> None:
        self.parts = ["<4s"]
        self.off = 0

    def align(self, size: int) -> None:
        pad = -self.off % size
        if pad:
            self.parts.append(f"{pad}x")
            self.off += pad

    def prim(self, code: str, size: int, count: int = 1) -> None:
        if count == 0:
            return
        if size > 1:
            self.align(size)
        self.parts.append(code if count == 1 else f"{count}{code}")
        self.off += size * count

    def blob(self, nbytes: int) -> None:
        """Raw bytes (uint8[N], or a precomputed aligned block)."""
        self.parts.append(f"{nbytes}s")
        self.off += nbytes

    def string(self, nbytes: int) -> None:
        """A CDR string of ``nbytes`` UTF-8 bytes: uint32 length, bytes, NUL (``s`` pads it)."""
        self.prim("I", 4)
        self.blob(nbytes + 1)

    def seq(self, code: str, size: int, n: int) -> None:
        self.prim("I", 4)
        self.prim(code, size, n)

    def header(self, frame_id_len: int) -> None:
        self.prim("i", 4)
        self.prim("I", 4)
        self.string(frame_id_len)

    def compile(self) -> struct.Struct:
        return struct.Struct("".join(self.parts))


def _string_seq_block(names: Sequence[str], off: int) -> tuple[bytes, int]:
    """Encode a ``string[]`` starting at CDR offset ``off`` (4-aligned): (bytes, new offset)."""
    out = bytearray(struct.pack("<I", len(names)))
    pos = off + 4
    for s in names:
        b = s.encode()
        pad = -pos % 4
        out += b"\x00" * pad
        out += struct.pack("<I", len(b) + 1) + b + b"\x00"
        pos += pad + 4 + len(b) + 1
    return bytes(out), pos


class _Buf:
    """General CDR writer for the rare, variable-shaped messages (events, diagnostics)."""

    __slots__ = ("b",)

    def __init__(self) -> None:
        self.b = bytearray(CDR_LE_HEADER)

    def _align(self, size: int) -> None:
        pad = -(len(self.b) - 4) % size
        if pad:
            self.b += b"\x00" * pad

    def u8(self, v: int) -> None:
        self.b.append(v & 0xFF)

    def pack(self, code: str, size: int, v: Any) -> None:
        self._align(size)
        self.b += struct.pack("<" + code, v)

    def string(self, s: str) -> None:
        enc = s.encode()
        self.pack("I", 4, len(enc) + 1)
        self.b += enc + b"\x00"

    def header(self, t_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(t_ns, _NS)
        self.pack("i", 4, sec)
        self.pack("I", 4, nsec)
        self.string(frame_id)

    def f64s(self, values: Sequence[float]) -> None:
        self._align(8)
        self.b += struct.pack(f"<{len(values)}d", *values)


# --------------------------------------------------------------------------
# Encoders.  Each is ``make_encoder(frame_id)`` -> ``encode(t_ns, payload) -> bytes``;
# the payload layouts are documented in logs/topics.py.
# --------------------------------------------------------------------------

Encoder = Callable[[int, tuple], bytes]
Decoder = Callable[[bytes], tuple]


def _frame_id(frame_id: str) -> tuple[int, bytes]:
    b = frame_id.encode()
    return len(b) + 1, b


@lru_cache(maxsize=64)
def _frame_packer(frame_id: str) -> tuple[Callable, int, bytes]:
    flen, fid = _frame_id(frame_id)
    lay = _Layout()
    lay.header(flen - 1)
    lay.prim("I", 4)
    lay.prim("?", 1, 1)
    lay.prim("?", 1, 1)
    lay.prim("?", 1, 1)
    lay.prim("B", 1)
    lay.blob(8)
    return lay.compile().pack, flen, fid


def enc_frame(frame_id: str) -> Encoder:
    """can_msgs/msg/Frame from (id, is_rtr, is_extended, is_error, dlc, data[, channel]).

    ``channel`` (optional 7th item, str; None = absent) overrides the header
    frame_id for that frame (python-can's ``msg.channel``)."""
    pack, flen, fid = _frame_packer(frame_id)
    H = CDR_LE_HEADER

    def encode(t_ns: int, p: tuple) -> bytes:
        if len(p[5]) > 8:
            raise ValueError(f"data: {len(p[5])} bytes, can_msgs/Frame holds at most 8")
        if len(p) > 6 and p[6] is not None:
            pk, fl, fi = _frame_packer(str(p[6]))
            return pk(H, t_ns // _NS, t_ns % _NS, fl, fi, p[0], p[1], p[2], p[3], p[4], p[5])
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, p[0], p[1], p[2], p[3], p[4], p[5])

    return encode


def enc_fd_frame(frame_id: str) -> Encoder:
    """hil_msgs/msg/CanFdFrame from (id, is_extended, is_error, brs, esi, data[, channel])."""

    def encode(t_ns: int, p: tuple) -> bytes:
        data = bytes(p[5])
        if len(data) > 64:
            raise ValueError(f"data: {len(data)} bytes, a CAN FD frame holds at most 64")
        b = _Buf()
        b.header(t_ns, frame_id if len(p) < 7 or p[6] is None else str(p[6]))
        b.pack("I", 4, p[0])
        for flag in (p[1], p[2], p[3], p[4]):
            b.u8(1 if flag else 0)
        b.u8(len(data))
        b.pack("I", 4, len(data))
        b.b += data
        return bytes(b.b)

    return encode


def enc_joint_state(frame_id: str) -> Encoder:
    """sensor_msgs/msg/JointState from (names, position, velocity, effort)."""
    flen, fid = _frame_id(frame_id)
    cache: dict[tuple, tuple[Callable[..., bytes], bytes]] = {}
    H = CDR_LE_HEADER

    def build(names: tuple, n1: int, n2: int, n3: int) -> tuple[Callable[..., bytes], bytes]:
        lay = _Layout()
        lay.header(flen - 1)
        lay.align(4)
        block, _ = _string_seq_block(names, lay.off)
        lay.blob(len(block))
        for n in (n1, n2, n3):
            lay.seq("d", 8, n)
        return lay.compile().pack, block

    def encode(t_ns: int, p: tuple) -> bytes:
        names, pos, vel, eff = p
        key = (tuple(names), len(pos), len(vel), len(eff))
        entry = cache.get(key)
        if entry is None:
            entry = cache[key] = build(*key)
        pack, block = entry
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, block,
                    key[1], *pos, key[2], *vel, key[3], *eff)

    return encode


def enc_wrench_stamped(frame_id: str) -> Encoder:
    """geometry_msgs/msg/WrenchStamped from (fx, fy, fz, mx, my, mz)."""
    flen, fid = _frame_id(frame_id)
    lay = _Layout()
    lay.header(flen - 1)
    lay.prim("d", 8, 6)
    pack = lay.compile().pack
    H = CDR_LE_HEADER

    def encode(t_ns: int, p: tuple) -> bytes:
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, *p)

    return encode


def enc_gauge_counts(frame_id: str) -> Encoder:
    """hil_msgs/msg/GaugeCounts from (count_1, ..., count_n)."""
    flen, fid = _frame_id(frame_id)
    cache: dict[int, Callable[..., bytes]] = {}
    H = CDR_LE_HEADER

    def encode(t_ns: int, p: tuple) -> bytes:
        n = len(p)
        pack = cache.get(n)
        if pack is None:
            lay = _Layout()
            lay.header(flen - 1)
            lay.seq("i", 4, n)
            pack = cache[n] = lay.compile().pack
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, n, *p)

    return encode


def enc_controller_state(frame_id: str) -> Encoder:
    """hil_msgs/msg/ControllerState from (tick, S, x_d, f_d, x, f, x_e, f_e, tau_p, tau_f, tau)."""
    flen, fid = _frame_id(frame_id)
    cache: dict[tuple, Callable[..., bytes]] = {}
    H = CDR_LE_HEADER

    def encode(t_ns: int, p: tuple) -> bytes:
        tick, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = p
        key = (len(a0), len(a1), len(a2), len(a3), len(a4), len(a5), len(a6), len(a7), len(a8), len(a9))
        pack = cache.get(key)
        if pack is None:
            lay = _Layout()
            lay.header(flen - 1)
            lay.prim("Q", 8)
            for n in key:
                lay.seq("d", 8, n)
            pack = cache[key] = lay.compile().pack
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, tick,
                    key[0], *a0, key[1], *a1, key[2], *a2, key[3], *a3, key[4], *a4,
                    key[5], *a5, key[6], *a6, key[7], *a7, key[8], *a8, key[9], *a9)

    return encode


def enc_loop_timing(frame_id: str) -> Encoder:
    """hil_msgs/msg/LoopTiming from (tick, period_ns, lateness_ns, compute_ns, sync_to_cmd_ns, missed, late)."""
    flen, fid = _frame_id(frame_id)
    lay = _Layout()
    lay.header(flen - 1)
    lay.prim("Q", 8)
    lay.prim("q", 8, 4)
    lay.prim("I", 4, 2)
    pack = lay.compile().pack
    H = CDR_LE_HEADER

    def encode(t_ns: int, p: tuple) -> bytes:
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, *p)

    return encode


def enc_sim_truth(frame_id: str) -> Encoder:
    """hil_msgs/msg/SimTruth from ((fx, fy, fz, mx, my, mz), position, velocity, effort, surface_position, contact)."""
    flen, fid = _frame_id(frame_id)
    cache: dict[tuple, Callable[..., bytes]] = {}
    H = CDR_LE_HEADER

    def encode(t_ns: int, p: tuple) -> bytes:
        w, pos, vel, eff, surface, contact = p
        key = (len(pos), len(vel), len(eff))
        pack = cache.get(key)
        if pack is None:
            lay = _Layout()
            lay.header(flen - 1)
            lay.prim("d", 8, 6)
            for n in key:
                lay.seq("d", 8, n)
            lay.prim("d", 8)
            lay.prim("?", 1)
            pack = cache[key] = lay.compile().pack
        return pack(H, t_ns // _NS, t_ns % _NS, flen, fid, *w,
                    key[0], *pos, key[1], *vel, key[2], *eff, surface, contact)

    return encode


def enc_wrench_reference(frame_id: str) -> Encoder:
    """hil_msgs/msg/WrenchReference from (label, (fx, fy, fz, mx, my, mz))."""

    def encode(t_ns: int, p: tuple) -> bytes:
        label, w = p
        b = _Buf()
        b.header(t_ns, frame_id)
        b.string(label)
        b.f64s(tuple(w))
        return bytes(b.b)

    return encode


def enc_task_state(frame_id: str) -> Encoder:
    """hil_msgs/msg/TaskState from (tick, phase, name)."""

    def encode(t_ns: int, p: tuple) -> bytes:
        tick, phase, name = p
        b = _Buf()
        b.header(t_ns, frame_id)
        b.pack("Q", 8, tick)
        b.pack("I", 4, phase)
        b.string(name)
        return bytes(b.b)

    return encode


def enc_peg_truth(frame_id: str) -> Encoder:
    """hil_msgs/msg/PegTruth from ((x, y, angle), depth, lateral, tilt, contacts, wall_pen, normal_f, contact_f)."""

    def encode(t_ns: int, p: tuple) -> bytes:
        tip, depth, lateral, tilt, contacts, wall, normal, net = p
        b = _Buf()
        b.header(t_ns, frame_id)
        b.f64s((tip[0], tip[1], tip[2], depth, lateral, tilt))
        b.pack("I", 4, contacts)
        b.f64s((wall, normal, net))
        return bytes(b.b)

    return encode


def enc_log(frame_id: str) -> Encoder:
    """rcl_interfaces/msg/Log from (level, name, msg); file/function/line left empty (no header, so frame_id unused)."""

    def encode(t_ns: int, p: tuple) -> bytes:
        level, name, msg = p
        b = _Buf()
        sec, nsec = divmod(t_ns, _NS)
        b.pack("i", 4, sec)
        b.pack("I", 4, nsec)
        b.u8(int(level))
        b.string(name)
        b.string(msg)
        b.string("")
        b.string("")
        b.pack("I", 4, 0)
        return bytes(b.b)

    return encode


def enc_diagnostic_array(frame_id: str) -> Encoder:
    """diagnostic_msgs/msg/DiagnosticArray from ((level, name, message, hardware_id, ((key, value), ...)), ...)."""

    def encode(t_ns: int, p: tuple) -> bytes:
        b = _Buf()
        b.header(t_ns, frame_id)
        b.pack("I", 4, len(p))
        for level, name, message, hardware_id, values in p:
            b.u8(int(level))
            b.string(name)
            b.string(message)
            b.string(hardware_id)
            b.pack("I", 4, len(values))
            for k, v in values:
                b.string(str(k))
                b.string(str(v))
        return bytes(b.b)

    return encode


# --------------------------------------------------------------------------
# Decoders: bytes -> the same payload tuple (the header stamp is the log time,
# so it is not repeated in the tuple).
# --------------------------------------------------------------------------

class DecodeError(HilError, ValueError):
    """A message whose bytes do not fit its schema."""


_U32 = struct.Struct("<I").unpack_from


@lru_cache(maxsize=256)
def _arr(code: str, n: int) -> Callable:
    return struct.Struct(f"<{n}{code}").unpack_from


class _Rd:
    """Sequential CDR reader (offsets relative to after the 4-byte header)."""

    __slots__ = ("d", "p")

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[1] != 1:
            raise DecodeError("not little-endian CDR (encapsulation header)")
        self.d = data
        self.p = 4

    def _al(self, size: int) -> None:
        self.p += -(self.p - 4) % size

    def prim(self, code: str, size: int, n: int = 1) -> tuple:
        if size > 1:
            self._al(size)
        v = _arr(code, n)(self.d, self.p)
        self.p += size * n
        return v

    def u32(self) -> int:
        self._al(4)
        v = _U32(self.d, self.p)[0]
        self.p += 4
        return v

    def string(self) -> str:
        n = self.u32()
        s = bytes(self.d[self.p:self.p + n])
        if len(s) != n:
            raise DecodeError("string runs past the end of the message")
        self.p += n
        return s[:-1].decode() if n else ""

    def seq(self, code: str, size: int) -> tuple:
        n = self.u32()
        if n == 0:
            return ()
        if n * size > len(self.d) - self.p:  # a count beyond the data: corrupt
            raise DecodeError("sequence runs past the end of the message")
        return self.prim(code, size, n)

    def header(self) -> None:
        self.p += 8  # stamp (== log time)
        self.string()


class _Trace(_Rd):
    """An ``_Rd`` that notes where each read was and what each count said (``_Plan`` compiles it)."""

    __slots__ = ("ops",)

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self.ops: list[tuple] = []

    def prim(self, code: str, size: int, n: int = 1) -> tuple:
        if size > 1:
            self._al(size)
        self.ops.append(("p", self.p, code, n, size))
        v = _arr(code, n)(self.d, self.p)
        self.p += size * n
        return v

    def u32(self) -> int:
        self._al(4)
        v = _U32(self.d, self.p)[0]
        self.ops.append(("u", self.p, v))
        self.p += 4
        return v

    def string(self) -> str:
        n = self.u32()
        s = bytes(self.d[self.p:self.p + n])
        if len(s) != n:
            raise DecodeError("string runs past the end of the message")
        if n:
            self.ops.append(("s", self.p, n))
        self.p += n
        return s[:-1].decode() if n else ""


class _Flat:
    """Replays a decoder's reads from one ``struct`` unpack of the whole message (``_Plan``)."""

    __slots__ = ("d", "p", "v", "k", "ops")

    def __init__(self, data: bytes, values: tuple, ops: tuple) -> None:
        self.d = data
        self.p = 4
        self.v = values
        self.k = 0
        self.ops = ops

    def __call__(self, data: bytes) -> "_Flat":   # the decoder's ``R(data)``
        return self

    def prim(self, code: str, size: int, n: int = 1) -> tuple:
        a, b = self.ops[self.k]
        self.k += 1
        return self.v[a:b]

    def u32(self) -> int:
        a = self.ops[self.k][0]
        self.k += 1
        return self.v[a]

    def string(self) -> str:
        if not self.u32():
            return ""
        a = self.ops[self.k][0]
        self.k += 1
        return self.v[a][:-1].decode()

    def seq(self, code: str, size: int) -> tuple:
        return () if not self.u32() else self.prim(code, size)

    def header(self) -> None:
        self.string()


class _M:
    """A value of a plan's unpack, by index (``_Plan.assembler`` runs the decoder over these)."""

    __slots__ = ("i", "text")

    def __init__(self, i: int, text: bool = False) -> None:
        self.i = i
        self.text = text

    def __bool__(self) -> bool:   # a decoder that tests a value computes on it: no builder
        raise TypeError("marker")


def _expr(obj: Any) -> str:
    """Python source building ``obj`` (a decoder's output over ``_M`` markers) from the unpack ``v``."""
    if isinstance(obj, _M):
        return f"v[{obj.i}][:-1].decode()" if obj.text else f"v[{obj.i}]"
    if type(obj) is tuple:
        if not obj:
            return "()"
        if all(type(x) is _M and not x.text for x in obj) and \
                all(b.i == a.i + 1 for a, b in zip(obj, obj[1:])):
            return f"v[{obj[0].i}:{obj[-1].i + 1}]"
        return "(" + ", ".join(_expr(x) for x in obj) + ("," if len(obj) == 1 else "") + ")"
    if isinstance(obj, (str, int, float, bool)) and type(obj) in (str, int, float, bool):
        return repr(obj)
    raise TypeError(f"not a plain output: {type(obj).__name__}")


class _MarkerFlat(_Flat):
    """``_Flat`` over markers: a string is its marker (decoded by the built expression)."""

    __slots__ = ()

    def string(self) -> Any:
        if not self.u32():
            return ""
        a = self.ops[self.k][0]
        self.k += 1
        return self.v[a]


class _Plan:
    """One message shape of a decoder, compiled: a single ``struct`` for every field the decoder
    reads, and the counts (sequence lengths, string lengths) that shape has.  ``values(data)`` is
    None when a message of the same length has other counts (then the plain decoder reads it)."""

    __slots__ = ("unpack", "ops", "check", "expected", "build")

    def __init__(self, trace: _Trace) -> None:
        fmt = ["<"]
        pos = idx = 0
        ops: list[tuple[int, int]] = []
        check: list[int] = []
        expected: list[int] = []
        for op in trace.ops:
            kind, off = op[0], op[1]
            if off < pos:
                raise DecodeError("reads overlap")       # not a sequential layout: no plan
            if off > pos:
                fmt.append(f"{off - pos}x")
            if kind == "p":
                _, _, code, n, size = op
                fmt.append(f"{n}{code}")
                ops.append((idx, idx + n))
                idx += n
                pos = off + size * n
            elif kind == "u":
                fmt.append("I")
                ops.append((idx, idx + 1))
                check.append(idx)
                expected.append(op[2])
                idx += 1
                pos = off + 4
            else:
                fmt.append(f"{op[2]}s")
                ops.append((idx, idx + 1))
                idx += 1
                pos = off + op[2]
        self.unpack = struct.Struct("".join(fmt)).unpack_from
        self.ops = tuple(ops)
        self.build = None
        self.check = operator.itemgetter(*check) if check else (lambda v: ())
        self.expected = expected[0] if len(expected) == 1 else tuple(expected)

    def compile(self, fn: Callable[..., tuple], trace: _Trace) -> None:
        """``build(v)``: the decoder's output straight from the unpack, when the decoder only
        passes values through (picks, slices, tuples of them); else None and the decoder runs
        over ``_Flat``.  Found by running the decoder once over markers (``_M``) in place of the
        values (the counts are the plan's own, checked on every message)."""
        vals: list[Any] = []
        for op, (a, b) in zip(trace.ops, self.ops):
            if op[0] == "u":
                vals.append(op[2])
            else:
                vals.extend(_M(i, text=op[0] == "s") for i in range(a, b))
        try:
            out = fn(b"\x00\x01\x00\x00", _MarkerFlat(b"", tuple(vals), self.ops))
            self.build = eval(f"lambda v: {_expr(out)}", {})   # noqa: S307 - built here from markers
        except Exception:   # noqa: BLE001 - a decoder that computes on its values: no builder
            self.build = None

    def values(self, data: bytes) -> tuple | None:
        v = self.unpack(data)
        return v if self.check(v) == self.expected else None


_PLANS_MAX = 32
"""Message lengths with compiled plans, per decoder (a run has a handful: one per shape)."""
_SHAPES_MAX = 4
"""Shapes per length (JointState: states and commands have the same length, other sequences)."""


def _safe(fn: Callable[..., tuple], compiled: bool = True) -> Decoder:
    """The decoder as the reader calls it: ``DecodeError`` for bad bytes.  ``compiled``: a plan
    per message shape (``_Plan``: one unpack, then the decoder over those values: the same tuple
    as the plain decoder, which reads any message no plan fits)."""
    plans: dict[int, list[_Plan]] = {}

    def plain(data: bytes) -> tuple:
        try:
            return fn(data)
        except DecodeError:
            raise
        except (struct.error, UnicodeDecodeError, IndexError, ValueError) as exc:
            raise DecodeError(f"{fn.__name__}: {exc}") from None

    # a plan replays the decoder over its own reader: only for decoders that take one (``R``)
    if not compiled or "R" not in inspect.signature(fn).parameters:
        plain.__name__ = fn.__name__
        return plain

    def decode(data: bytes) -> tuple:
        try:
            shapes = plans.get(len(data))
            if shapes is not None and data[1] == 1:
                for plan in shapes:
                    v = plan.values(data)
                    if v is not None:
                        build = plan.build
                        return build(v) if build is not None else fn(data, _Flat(data, v, plan.ops))
            if len(shapes or ()) >= _SHAPES_MAX or (shapes is None and len(plans) >= _PLANS_MAX):
                return fn(data)
            trace = _Trace(data)
            out = fn(data, lambda d: trace)
            try:
                plan = _Plan(trace)
            except (DecodeError, struct.error):
                return out
            plan.compile(fn, trace)
            plans.setdefault(len(data), []).append(plan)
            return out
        except DecodeError:
            raise
        except (struct.error, UnicodeDecodeError, IndexError, ValueError) as exc:
            raise DecodeError(f"{fn.__name__}: {exc}") from None

    decode.__name__ = fn.__name__
    return decode


@lru_cache(maxsize=64)
def _frame_unpack(flen: int) -> Callable:
    lay = _Layout()
    lay.header(flen - 1)
    lay.prim("I", 4)
    lay.prim("?", 1, 1)
    lay.prim("?", 1, 1)
    lay.prim("?", 1, 1)
    lay.prim("B", 1)
    lay.blob(8)
    s = lay.compile()
    return s.unpack_from


def dec_frame(data: bytes, R: Callable | None = None) -> tuple:  # noqa: ARG001 - one struct already
    flen = _U32(data, 12)[0]
    v = _frame_unpack(flen)(data)
    dlc = v[9]
    return (v[5], v[6], v[7], v[8], dlc, b"" if v[6] else v[10][:dlc])


def dec_fd_frame(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    cid = r.prim("I", 4)[0]
    ext, err, brs, esi, n = r.prim("B", 1, 5)
    d = r.seq("B", 1)
    return (cid, bool(ext), bool(err), bool(brs), bool(esi), bytes(d)[:n])


def header_frame_id(data: bytes) -> str:
    """The std_msgs/Header frame_id of a stamped message (CAN frames: the channel)."""
    r = _Rd(data)
    r.p += 8
    try:
        return r.string()
    except (struct.error, UnicodeDecodeError) as exc:
        raise DecodeError(f"header frame_id: {exc}") from None


def dec_joint_state(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    names = tuple(r.string() for _ in range(r.u32()))
    return (names, r.seq("d", 8), r.seq("d", 8), r.seq("d", 8))


def dec_wrench_stamped(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    return r.prim("d", 8, 6)


def dec_gauge_counts(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    return r.seq("i", 4)


def dec_controller_state(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    tick = r.prim("Q", 8)[0]
    return (tick,) + tuple(r.seq("d", 8) for _ in range(10))


def dec_loop_timing(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    return r.prim("Q", 8) + r.prim("q", 8, 4) + r.prim("I", 4, 2)


def dec_sim_truth(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    w = r.prim("d", 8, 6)
    pos, vel, eff = r.seq("d", 8), r.seq("d", 8), r.seq("d", 8)
    surface = r.prim("d", 8)[0]
    contact = r.prim("?", 1)[0]
    return (w, pos, vel, eff, surface, contact)


def dec_wrench_reference(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    label = r.string()
    return (label, r.prim("d", 8, 6))


def dec_task_state(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    tick = r.prim("Q", 8)[0]
    phase = r.u32()
    return (tick, phase, r.string())


def dec_peg_truth(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    v = r.prim("d", 8, 6)
    contacts = r.u32()
    w = r.prim("d", 8, 3)
    return (v[:3], v[3], v[4], v[5], contacts, w[0], w[1], w[2])


def dec_log(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.p += 8
    level = r.prim("B", 1)[0]
    return (level, r.string(), r.string())


def dec_diagnostic_array(data: bytes, R: Callable = _Rd) -> tuple:
    r = R(data)
    r.header()
    out = []
    for _ in range(r.u32()):
        level = r.prim("B", 1)[0]
        name, message, hw = r.string(), r.string(), r.string()
        values = tuple((r.string(), r.string()) for _ in range(r.u32()))
        out.append((level, name, message, hw, values))
    return tuple(out)


ENCODERS: dict[str, Callable[[str], Encoder]] = {
    "can_msgs/msg/Frame": enc_frame,
    "hil_msgs/msg/CanFdFrame": enc_fd_frame,
    "sensor_msgs/msg/JointState": enc_joint_state,
    "geometry_msgs/msg/WrenchStamped": enc_wrench_stamped,
    "hil_msgs/msg/GaugeCounts": enc_gauge_counts,
    "hil_msgs/msg/ControllerState": enc_controller_state,
    "hil_msgs/msg/LoopTiming": enc_loop_timing,
    "hil_msgs/msg/SimTruth": enc_sim_truth,
    "hil_msgs/msg/WrenchReference": enc_wrench_reference,
    "hil_msgs/msg/TaskState": enc_task_state,
    "hil_msgs/msg/PegTruth": enc_peg_truth,
    "rcl_interfaces/msg/Log": enc_log,
    "diagnostic_msgs/msg/DiagnosticArray": enc_diagnostic_array,
}
"""ROS 2 type -> encoder factory (takes the header's frame_id)."""

DECODERS: dict[str, Decoder] = {
    "can_msgs/msg/Frame": _safe(dec_frame, compiled=False),
    "hil_msgs/msg/CanFdFrame": _safe(dec_fd_frame),
    "sensor_msgs/msg/JointState": _safe(dec_joint_state),
    "geometry_msgs/msg/WrenchStamped": _safe(dec_wrench_stamped),
    "hil_msgs/msg/GaugeCounts": _safe(dec_gauge_counts),
    "hil_msgs/msg/ControllerState": _safe(dec_controller_state),
    "hil_msgs/msg/LoopTiming": _safe(dec_loop_timing),
    "hil_msgs/msg/SimTruth": _safe(dec_sim_truth),
    "hil_msgs/msg/WrenchReference": _safe(dec_wrench_reference),
    "hil_msgs/msg/TaskState": _safe(dec_task_state),
    "hil_msgs/msg/PegTruth": _safe(dec_peg_truth),
    "rcl_interfaces/msg/Log": _safe(dec_log),
    "diagnostic_msgs/msg/DiagnosticArray": _safe(dec_diagnostic_array),
}
"""ROS 2 type -> decoder (bytes -> payload tuple); raises DecodeError on bad bytes."""

# Log levels of rcl_interfaces/msg/Log.
DEBUG, INFO, WARN, ERROR, FATAL = 10, 20, 30, 40, 50
LEVEL_NAMES = {DEBUG: "DEBUG", INFO: "INFO", WARN: "WARN", ERROR: "ERROR", FATAL: "FATAL"}
