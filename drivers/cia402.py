"""CiA 402 device profile: the same experiments over standard CANopen drives.

A joint is a CiA 402 servo drive in **cyclic synchronous torque** (CST, 0x6060 = 10), the wrist a
CiA 401 analogue-input node publishing its 8 gauge-pair ADC counts (0x6401:1-8).  Per SYNC:

    host  -> SYNC (0x080, no data)
    drive -> TPDO1 (0x180 + id, synchronous):   position actual value 0x6064 (INT32, increments)
    wrist -> TPDO1/TPDO2 (0x180/0x280 + id):     0x6401:1-4 / 0x6401:5-8 (INT16 counts)
    host  -> RPDO1 (0x200 + id, synchronous):   target torque 0x6071 (INT16, per mille of 0x6076)

and, only when they change, RPDO2 (0x300 + id) controlword 0x6040 and TPDO2 (0x280 + id)
statusword 0x6041 (event-driven, transmission type 255).  Keeping the control- and statusword off
the synchronous frames is what lets 1 kHz fit the bus: 7 frames, 665 bits a cycle with worst-case
stuffing (``cycle_bits``), against 745 bits with both words in every frame (940 Hz at 70 % load).

What this module holds (pure, no I/O): the power state machine's words (statusword decoding,
controlword commands), the PDO layouts and their struct codecs compiled once from a mapping (the
way the native contract's codecs are compiled from the DBC), unit conversion through each drive's
factors, and the bus budget.  ``drivers/cia402_port.py`` is the host driver over a python-can bus
(canopen for NMT and SDO configuration at start-up, these codecs on the cycle path);
``sim_node/cia402.py`` is the simulated rig as CANopen nodes.  The object dictionaries are the
shipped EDS files in ``drivers/eds/``.

Unlike the native contract, CANopen frames carry no CRC, alive counter or tick: a frame of the
wrong length is rejected and counted, a missing TPDO shows as a missing sample, a drive that stops
answering as a missing heartbeat, and the drives' faults arrive as EMCY and statusword.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum
from importlib import resources

from hybrid_hil.drivers.errors import HilError

MODE_CST = 10
"""0x6060 modes of operation: cyclic synchronous torque."""
CST_SUPPORTED_BIT = 1 << 9
"""0x6502 supported drive modes: bit 9 = cst."""
COB_NMT, COB_SYNC, COB_EMCY, COB_TPDO1, COB_TPDO2, COB_RPDO1, COB_RPDO2, COB_SDO_TX, COB_SDO_RX, COB_HEARTBEAT = (
    0x000, 0x080, 0x080, 0x180, 0x280, 0x200, 0x300, 0x580, 0x600, 0x700)
NMT_STATE = {0x00: "INITIALISING", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}
NMT_CODE = {"OPERATIONAL": 0x01, "STOPPED": 0x02, "PRE-OPERATIONAL": 0x80, "RESET NODE": 0x81,
            "RESET COMMUNICATION": 0x82}
"""NMT command specifiers (CiA 301), sent to node 0 (all) or one node."""


class Cia402Error(HilError):
    """A drive or an object dictionary that cannot be used as configured (names the object)."""


class PowerState(IntEnum):
    """The CiA 402 power drive system state machine (statusword bits 0-3, 5, 6)."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# (mask, value) of the statusword per state, CiA 402-2 table "state coding"
_STATE_CODING = (
    (0x004F, 0x0000, PowerState.NOT_READY_TO_SWITCH_ON),
    (0x004F, 0x0040, PowerState.SWITCH_ON_DISABLED),
    (0x006F, 0x0021, PowerState.READY_TO_SWITCH_ON),
    (0x006F, 0x0023, PowerState.SWITCHED_ON),
    (0x006F, 0x0027, PowerState.OPERATION_ENABLED),
    (0x006F, 0x0007, PowerState.QUICK_STOP_ACTIVE),
    (0x004F, 0x000F, PowerState.FAULT_REACTION_ACTIVE),
    (0x004F, 0x0008, PowerState.FAULT),
)
STATUSWORD = {state: value for _, value, state in _STATE_CODING}
"""The statusword a device reports in each state (bit 4 voltage enabled added by the device)."""


def decode_statusword(word: int) -> PowerState:
    for mask, value, state in _STATE_CODING:
        if word & mask == value:
            return state
    return PowerState.NOT_READY_TO_SWITCH_ON


class Controlword(IntEnum):
    """Device control commands (controlword bits 0-3, 7)."""

    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    ENABLE_OPERATION = 0x000F
    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    DISABLE_OPERATION = 0x0007
    FAULT_RESET = 0x0080


def next_state(state: PowerState, word: int) -> PowerState:
    """The device side of the state machine: the state after controlword `word` (CiA 402-2 transitions)."""
    cmd = word & 0x8F
    if state in (PowerState.FAULT,):
        return PowerState.SWITCH_ON_DISABLED if cmd & 0x80 else state          # 15: fault reset
    if state == PowerState.FAULT_REACTION_ACTIVE:
        return PowerState.FAULT                                                 # 14
    if cmd & 0x02 == 0:                                                         # disable voltage
        return PowerState.SWITCH_ON_DISABLED if state != PowerState.NOT_READY_TO_SWITCH_ON else state
    if cmd & 0x04 == 0:                                                         # quick stop (bit 2 low)
        if state == PowerState.OPERATION_ENABLED:
            return PowerState.QUICK_STOP_ACTIVE                                 # 11
        if state == PowerState.QUICK_STOP_ACTIVE:
            return state
        return PowerState.SWITCH_ON_DISABLED if state != PowerState.NOT_READY_TO_SWITCH_ON else state  # 7, 10
    low = cmd & 0x0F
    if low & 0x07 == 0x06:                                                      # shutdown: 2, 6, 8
        return PowerState.READY_TO_SWITCH_ON if state in (
            PowerState.SWITCH_ON_DISABLED, PowerState.SWITCHED_ON, PowerState.OPERATION_ENABLED,
            PowerState.READY_TO_SWITCH_ON) else state
    if low == 0x07:                                                             # switch on 3, disable op 5
        return PowerState.SWITCHED_ON if state in (
            PowerState.READY_TO_SWITCH_ON, PowerState.OPERATION_ENABLED, PowerState.SWITCHED_ON) else state
    if low == 0x0F:                                                             # enable operation 4, 16
        if state in (PowerState.SWITCHED_ON, PowerState.QUICK_STOP_ACTIVE, PowerState.OPERATION_ENABLED):
            return PowerState.OPERATION_ENABLED
        if state == PowerState.READY_TO_SWITCH_ON:
            return PowerState.SWITCHED_ON      # a drive may go 2 -> 3 -> 4 one step at a time
    return state


def command_towards(state: PowerState, target: PowerState) -> int | None:
    """The host's next controlword to move a drive from `state` towards `target`; None when there."""
    if state == target:
        return None
    if state in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE):
        return None                            # a fault is cleared only on request (fault_reset)
    if target == PowerState.OPERATION_ENABLED:
        return {PowerState.SWITCH_ON_DISABLED: Controlword.SHUTDOWN,
                PowerState.NOT_READY_TO_SWITCH_ON: None,
                PowerState.READY_TO_SWITCH_ON: Controlword.SWITCH_ON,
                PowerState.SWITCHED_ON: Controlword.ENABLE_OPERATION,
                PowerState.QUICK_STOP_ACTIVE: Controlword.DISABLE_VOLTAGE}.get(state)
    if target == PowerState.SWITCH_ON_DISABLED:
        if state == PowerState.OPERATION_ENABLED:
            return Controlword.QUICK_STOP
        return Controlword.DISABLE_VOLTAGE
    return None


# ---------------------------------------------------------------------------------------------
# PDO layouts and codecs
# ---------------------------------------------------------------------------------------------

_STRUCT = {(8, True): "b", (8, False): "B", (16, True): "h", (16, False): "H", (32, True): "i", (32, False): "I"}
SIGNED_OBJECTS = {0x6064, 0x606C, 0x6071, 0x6077, 0x6401, 0x6060, 0x6061, 0x605A}


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its COB-ID, transmission type and mapped objects as (index, subindex, bits)."""

    cob_id: int
    transmission_type: int
    entries: tuple[tuple[int, int, int], ...]

    @property
    def size(self) -> int:
        return sum(bits for _, _, bits in self.entries) // 8

    @property
    def synchronous(self) -> bool:
        return 1 <= self.transmission_type <= 240

    def codec(self) -> struct.Struct:
        """A struct compiled once for this mapping (little-endian, CiA 301)."""
        fmt = "<" + "".join(_STRUCT[(bits, index in SIGNED_OBJECTS)] for index, _, bits in self.entries)
        return struct.Struct(fmt)

    @staticmethod
    def from_mapping_words(cob_id: int, transmission_type: int, words: list[int]) -> "PdoLayout":
        """From the 0x16xx / 0x1Axx entries (index << 16 | subindex << 8 | bits)."""
        return PdoLayout(cob_id, transmission_type,
                         tuple(((w >> 16) & 0xFFFF, (w >> 8) & 0xFF, w & 0xFF) for w in words))


def frame_bits(data_bytes: int) -> int:
    """Bits on the wire of one classic 11-bit frame with worst-case stuffing (as the native budget)."""
    return 47 + 8 * data_bytes + (34 + 8 * data_bytes - 1) // 4


@dataclass(frozen=True)
class DriveSpec:
    """One joint's drive: node ID and the factors from its units to the controller's."""

    node_id: int = 1
    position_unit: float = 1e-5
    """rad (rotary) or m (prismatic) per position increment of 0x6064."""
    rated_torque: float = 1.0
    """0x6076 in N*m (rotary) or N (prismatic, rated force): 0x6071 is per mille of it."""
    max_torque_permille: int = 30000
    """0x6072."""

    def __post_init__(self) -> None:
        if not 1 <= self.node_id <= 127:
            raise ValueError(f"node_id: {self.node_id} outside 1..127")
        if not (self.position_unit > 0 and self.rated_torque > 0):
            raise ValueError("position_unit and rated_torque: must be > 0")
        if not 1 <= self.max_torque_permille <= 32767:
            raise ValueError(f"max_torque_permille: {self.max_torque_permille} outside 1..32767")

    def torque_to_units(self, tau: float) -> int:
        """N*m or N -> 0x6071 per mille of the rated torque, rounded, saturated at 0x6072."""
        v = round(tau * 1000.0 / self.rated_torque)
        lim = self.max_torque_permille
        return lim if v > lim else -lim if v < -lim else v


@dataclass(frozen=True)
class Cia402Config:
    """``cia402:`` of an experiment file: the drives (one per joint), the wrist node, the host."""

    drives: tuple[DriveSpec, ...] = (DriveSpec(1, 1e-5, 1.0), DriveSpec(2, 1e-6, 1.0))
    wrist_node_id: int = 3
    host_node_id: int = 0x7F
    """The host's own node ID: its heartbeat is what the drives' consumer heartbeat (0x1016) watches."""
    heartbeat_ms: int = 10
    """0x1017 producer heartbeat of every node (the host's too)."""
    consumer_timeout_ms: int = 100
    """0x1016: a drive that misses the host's heartbeat this long faults (its own watchdog); also
    the host's limit for a node's heartbeat."""
    sdo_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        ids = [d.node_id for d in self.drives] + [self.wrist_node_id, self.host_node_id]
        if len(set(ids)) != len(ids):
            raise ValueError(f"drives/wrist_node_id/host_node_id: node IDs must differ, got {ids}")
        if not 1 <= self.wrist_node_id <= 127 or not 1 <= self.host_node_id <= 127:
            raise ValueError("wrist_node_id, host_node_id: outside 1..127")
        if not 1 <= len(self.drives) <= 6:
            raise ValueError(f"drives: 1 to 6 drives, got {len(self.drives)}")
        if not (1 <= self.heartbeat_ms <= 65535 and self.heartbeat_ms < self.consumer_timeout_ms <= 65535):
            raise ValueError("heartbeat_ms: must be >= 1 and below consumer_timeout_ms (<= 65535)")


def drive_layouts(node_id: int) -> dict[str, PdoLayout]:
    """The PDO set the host configures on every drive (see the module docstring)."""
    return {
        "rpdo_torque": PdoLayout(COB_RPDO1 + node_id, 1, ((0x6071, 0, 16),)),
        "rpdo_control": PdoLayout(COB_RPDO2 + node_id, 255, ((0x6040, 0, 16),)),
        "tpdo_position": PdoLayout(COB_TPDO1 + node_id, 1, ((0x6064, 0, 32),)),
        "tpdo_status": PdoLayout(COB_TPDO2 + node_id, 255, ((0x6041, 0, 16),)),
    }


def wrist_layouts(node_id: int) -> dict[str, PdoLayout]:
    return {
        "tpdo_gauges_a": PdoLayout(COB_TPDO1 + node_id, 1, tuple((0x6401, i, 16) for i in range(1, 5))),
        "tpdo_gauges_b": PdoLayout(COB_TPDO2 + node_id, 1, tuple((0x6401, i, 16) for i in range(5, 9))),
    }


def cycle_bits(config: Cia402Config) -> int:
    """Bits per servo cycle: SYNC, each drive's torque RPDO and position TPDO, the wrist's 2 TPDOs."""
    bits = frame_bits(0)
    for d in config.drives:
        lay = drive_layouts(d.node_id)
        bits += frame_bits(lay["rpdo_torque"].size) + frame_bits(lay["tpdo_position"].size)
    lay = wrist_layouts(config.wrist_node_id)
    return bits + frame_bits(lay["tpdo_gauges_a"].size) + frame_bits(lay["tpdo_gauges_b"].size)


def heartbeat_bits_per_s(config: Cia402Config) -> float:
    nodes = len(config.drives) + 2
    return nodes * frame_bits(1) * 1000.0 / config.heartbeat_ms


def max_rate_hz(config: Cia402Config, bitrate: int = 1_000_000, load: float = 0.70) -> float:
    """The highest servo rate whose cycle and heartbeats fit `load` of the bus."""
    return (bitrate * load - heartbeat_bits_per_s(config)) / cycle_bits(config)


EDS_DRIVE = "hybrid_hil_drive.eds"
EDS_WRIST = "hybrid_hil_wrist.eds"


def eds_path(name: str) -> str:
    """Path of a shipped EDS file (package data of hybrid_hil.drivers)."""
    return str(resources.files("hybrid_hil.drivers").joinpath("eds").joinpath(name))


REQUIRED_DRIVE_OBJECTS = {0x1000: "device type", 0x1017: "producer heartbeat time", 0x6040: "controlword",
                          0x6041: "statusword", 0x6060: "modes of operation", 0x6061: "modes of operation display",
                          0x6064: "position actual value", 0x6071: "target torque", 0x6072: "max torque",
                          0x6076: "motor rated torque", 0x6502: "supported drive modes",
                          0x1400: "RPDO1 communication", 0x1401: "RPDO2 communication",
                          0x1600: "RPDO1 mapping", 0x1601: "RPDO2 mapping", 0x1800: "TPDO1 communication",
                          0x1801: "TPDO2 communication", 0x1A00: "TPDO1 mapping", 0x1A01: "TPDO2 mapping",
                          0x1016: "consumer heartbeat time", 0x60C2: "interpolation time period"}
REQUIRED_WRIST_OBJECTS = {0x1000: "device type", 0x1017: "producer heartbeat time", 0x6401: "analogue inputs 16-bit",
                          0x1800: "TPDO1 communication", 0x1801: "TPDO2 communication",
                          0x1A00: "TPDO1 mapping", 0x1A01: "TPDO2 mapping"}


def check_object_dictionary(od, required: dict[int, str], what: str) -> None:
    """Refuse an object dictionary that lacks an object the profile needs, naming it."""
    for index, name in required.items():
        if index not in od:
            raise Cia402Error(f"{what}: object 0x{index:04X} ({name}) missing from the object dictionary")
