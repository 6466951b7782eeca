"""Thin drivers over a python-can ``Bus``: the controller's and the device's side of the contract.

Each driver owns one slice of the contract (encoders, wrist gauges, actuator
command, SYNC, status) and keeps the latest decoded values; a ``Port`` owns
the bus, hands every received frame to the driver of its ID, and turns bus
trouble into typed ``BusEvent``s.  Nothing in the receive path raises:
unknown IDs are counted and ignored, bad frames are classified by the E2E
receiver and counted, python-can errors become events that the loop acts on.

A ``tap`` callable, when given, sees every frame in both directions
(``tap(timestamp_s, msg, is_rx)``): that is how the recorder gets the raw
traffic without the drivers knowing about MCAP.  ``msg`` is a ``can.Message``,
or on the in-process bus's lean path (drivers/inproc.py) a ``Frame`` with the
same attributes (``arbitration_id``, ``data``, ``dlc``, ``is_fd``, ...).
"""
from __future__ import annotations

import time
from collections import deque
from enum import IntEnum
from typing import Callable, NamedTuple

import can

from hybrid_hil.drivers.contract import Contract, EncodeError, load_contract
from hybrid_hil.drivers.e2e import AliveCounter, E2EReceiver, FrameStatus

TICK_MASK_ENCODER = 1023   # JointEncoders.Tick and ActuatorCommand.Tick: 10 bits
TICK_MASK_GAUGE = 15       # GaugesA/B.Tick: 4 bits
CAN_ERR_BUSOFF = 0x40      # SocketCAN error-frame class bit (linux/can/error.h)
_OK, _REPEATED, _SYNC = FrameStatus.OK, FrameStatus.REPEATED, FrameStatus.SYNC
_Message = can.Message


class EventKind(IntEnum):
    SEND_ERROR = 1
    RECV_ERROR = 2
    ERROR_FRAME = 3
    BUS_OFF = 4
    ESTOP = 5


class BusEvent(NamedTuple):
    t: float
    kind: EventKind
    detail: str


class DeviceState(IntEnum):
    BOOT = 0
    READY = 1
    ENABLED = 2
    FAULT = 3
    CALIBRATING = 4


class FaultCode(IntEnum):
    NONE = 0
    WATCHDOG = 1
    ESTOP = 2
    E2E_ERRORS = 3
    JOINT_LIMIT = 4
    OVERFORCE = 5
    INTERNAL = 6


class Request(IntEnum):
    NONE = 0
    ENABLE = 1
    DISABLE = 2
    CLEAR_FAULT = 3
    START_CALIBRATION = 4
    STOP_CALIBRATION = 5


class EStopSource(IntEnum):
    CONTROLLER = 0
    DEVICE = 1
    EXTERNAL = 2


class EStopReason(IntEnum):
    NONE = 0
    OPERATOR = 1
    SAFETY_MONITOR = 2
    WATCHDOG = 3
    DEVICE_FAULT = 4


Tap = Callable[[float, can.Message, bool], None]


class Port:
    """A bus, the drivers that listen on it, and the bookkeeping common to both sides."""

    def __init__(self, bus: can.BusABC, contract: Contract | None = None, tap: Tap | None = None,
                 fd: bool = False) -> None:
        self.bus = bus
        self.contract = contract or load_contract()
        self.tap = tap
        self.fd = fd
        """CAN FD: every frame goes out as an FD frame with bit-rate switch, and the FD cycle is used."""
        self.unknown_frames = 0
        self.frames_received = 0
        self.frames_sent = 0
        self.send_errors = 0
        self.encode_errors = 0
        """Frames our own values could not be encoded into (NaN, out of the DBC's range): never transient."""
        self.error_frames = 0
        self.rejected = 0
        self.repeated = 0
        self.echoes = 0
        self._sent_ids: set[int] = set()
        self.events: deque[BusEvent] = deque(maxlen=4096)
        self._handlers: dict[int, Callable[[bytes, float], None]] = {}
        self._receivers: dict[int, E2EReceiver] = {}
        self._counters: dict[str, AliveCounter] = {}
        self._tx: dict[str, tuple] = {}
        """name -> (codec.pack, frame_id, AliveCounter): one look-up per frame sent."""
        # The lean path of the in-process bus (drivers/inproc.py): frames as (id, bytes, timestamp)
        # tuples instead of a can.Message each; any other bus, or a port that dispatches frames its
        # own way, goes through python-can's Message and BusABC as before.
        lean = type(self).dispatch is Port.dispatch and hasattr(bus, "recv_frame")
        self._recv_frame = bus.recv_frame if lean else None
        self._send_frame = (bus.send_fd_frame if fd else bus.send_frame) if lean else None
        self._queue = bus.lean_queue if lean else None
        """The lean path's receive queue (what ``recv_frame`` pops): drained here without a call per frame."""

    # -- wiring -------------------------------------------------------------
    def listen(self, name: str, handler: Callable[[bytes, float], None]) -> E2EReceiver:
        codec = self.contract[name]
        receiver = E2EReceiver(codec)
        self._receivers[codec.frame_id] = receiver

        def checked(data: bytes, t: float, _classify=receiver.classify, _h=handler, _rx=receiver,
                    _counts=receiver.counts, _n=codec.length, _crc=codec.crc) -> None:
            # E2EReceiver.classify's usual case inline (the right length, the next valid counter, not
            # re-synchronising, CRC good: OK); every other frame is classified by classify() itself
            if len(data) == _n and not _rx.syncing:
                last = _rx.last_counter
                c = data[1] & 15
                if last is not None and c != 15 and (c == last + 1 or c == 0 and last == 14) and _crc(data) == data[0]:
                    _rx.last_counter = c
                    if t is not None:
                        _rx.last_t = t
                    _counts[0] += 1          # FrameStatus.OK
                    _h(data, t)
                    return
            status = _classify(data, t)
            if status is _OK:
                _h(data, t)
            elif status is _REPEATED:
                self.repeated += 1       # no new data (a duplicate, or a frozen sender): not used
            elif status is not _SYNC:
                self.rejected += 1
        self._handlers[codec.frame_id] = checked
        return receiver

    def e2e_counts(self) -> dict[str, dict[str, int]]:
        return {self.contract.by_id[fid].name: rx.as_dict() for fid, rx in self._receivers.items()}

    def e2e_errors(self) -> int:
        """Frames rejected so far (corrupt, wrong length, wrong sequence)."""
        return self.rejected

    # -- receive ------------------------------------------------------------
    def dispatch(self, msg: can.Message) -> None:
        """Hand one received frame to its driver; count what is not ours."""
        self.frames_received += 1
        if self.tap is not None:
            self.tap(msg.timestamp, msg, True)
        if msg.is_error_frame:
            self.error_frames += 1
            busoff = bool(msg.arbitration_id & CAN_ERR_BUSOFF)
            self.events.append(BusEvent(msg.timestamp, EventKind.BUS_OFF if busoff else EventKind.ERROR_FRAME,
                                        f"error frame 0x{msg.arbitration_id:X} {bytes(msg.data).hex()}"))
            return
        handler = None if msg.is_extended_id or msg.is_remote_frame else self._handlers.get(msg.arbitration_id)
        if handler is None:
            if msg.arbitration_id in self._sent_ids and not msg.is_extended_id:
                self.echoes += 1          # our own frame back (udp_multicast loops every frame back)
            else:
                self.unknown_frames += 1
            return
        handler(bytes(msg.data), msg.timestamp)

    def _take(self, frame) -> None:
        """Dispatch one item of the lean path's queue: a ``Frame``, or a ``can.Message`` a python-can peer sent."""
        if frame.__class__ is _Message:
            self.dispatch(frame)
            return
        self.frames_received += 1
        tap = self.tap
        if tap is not None:
            tap(frame[2], frame, True)
        handler = self._handlers.get(frame[0])
        if handler is None:
            if frame[0] in self._sent_ids:
                self.echoes += 1
            else:
                self.unknown_frames += 1
            return
        handler(frame[1], frame[2])

    def poll(self, timeout: float) -> bool:
        """Receive and dispatch at most one frame; False when none came within `timeout`."""
        try:
            msg = self.bus.recv(timeout) if self._recv_frame is None else self._recv_frame(timeout)
        except (can.CanError, OSError, ValueError) as exc:
            self.events.append(BusEvent(time.time(), EventKind.RECV_ERROR, str(exc).splitlines()[0] if str(exc) else type(exc).__name__))
            return False
        if msg is None:
            return False
        if self._recv_frame is None:
            self.dispatch(msg)
        else:
            self._take(msg)
        return True

    def drain(self) -> int:
        """Dispatch every frame already waiting; return how many."""
        recv = self._recv_frame
        if recv is None:
            n = 0
            while self.poll(0.0):
                n += 1
            return n
        # the lean path: the in-process bus's queue cannot fail, so no poll() or recv_frame() per frame
        n = 0
        queue, take, handlers = self._queue, self._take, self._handlers
        while queue:
            frame = queue.popleft()
            n += 1
            # _take(frame) inline for a Frame with a driver (the usual case): count, tap, hand over
            handler = None if frame.__class__ is _Message else handlers.get(frame[0])
            if handler is None:
                take(frame)
                continue
            self.frames_received += 1
            tap = self.tap
            if tap is not None:
                tap(frame[2], frame, True)
            handler(frame[1], frame[2])
        return n

    # -- send ---------------------------------------------------------------
    def _tx_entry(self, name: str) -> tuple:
        codec = self.contract[name]
        counter = self._counters.get(name)
        if counter is None:
            counter = self._counters[name] = AliveCounter()
        entry = self._tx[name] = (codec.pack, codec.frame_id, counter)
        return entry

    def send(self, name: str, *payload) -> bool:
        """Encode and send one frame; False (and an event) on any failure."""
        pack, frame_id, counter = self._tx.get(name) or self._tx_entry(name)
        c = counter.value + 1            # AliveCounter.next() inline: 0..14, 14 wraps to 0
        counter.value = c = 0 if c == 15 else c
        try:
            data = pack(c, *payload)
        except (EncodeError, TypeError, ValueError, OverflowError) as exc:
            self.send_errors += 1
            self.encode_errors += 1
            self.events.append(BusEvent(time.time(), EventKind.SEND_ERROR, f"encode {name}: {exc}"))
            return False
        return self.send_raw(frame_id, data)

    def send_raw(self, frame_id: int, data: bytes) -> bool:
        send_frame = self._send_frame
        try:
            if send_frame is not None:
                msg = send_frame(frame_id, data)        # the lean path: the queued Frame
            else:
                msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=self.fd,
                                  bitrate_switch=self.fd)
                self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as exc:
            self.send_errors += 1
            self.events.append(BusEvent(time.time(), EventKind.SEND_ERROR,
                                        f"send 0x{frame_id:X}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"))
            return False
        self.frames_sent += 1
        if frame_id not in self._sent_ids:
            self._sent_ids.add(frame_id)
        if self.tap is not None:
            self.tap(msg[2] if send_frame is not None else time.time(), msg, False)   # a Frame: its send time
        return True

    def counters(self) -> dict[str, int]:
        return {"frames_received": self.frames_received, "frames_sent": self.frames_sent,
                "unknown_frames": self.unknown_frames, "echoed_frames": self.echoes, "send_errors": self.send_errors,
                "error_frames": self.error_frames, "e2e_errors": self.e2e_errors(), "e2e_repeated": self.repeated}


# ---------------------------------------------------------------------------
# The controller's drivers
# ---------------------------------------------------------------------------

class EncoderDriver:
    """Joint encoders: the latest q1 (rad), q2 (m) and the tick (mod 1024) they were sampled at."""

    __slots__ = ("_unpack", "tick", "q1", "q2", "t", "samples")

    def __init__(self, port: Port) -> None:
        self._unpack = port.contract["JointEncoders"].unpack
        self.tick = -1
        self.q1 = self.q2 = float("nan")
        self.t = 0.0
        self.samples = 0
        port.listen("JointEncoders", self._on_frame)

    def _on_frame(self, data: bytes, t: float) -> None:
        self.tick, self.q1, self.q2 = self._unpack(data)
        self.t = t
        self.samples += 1

    def has(self, tick: int) -> bool:
        return self.tick == (tick & TICK_MASK_ENCODER)

    def set_sample(self, tick: int, q1: float, q2: float, t: float) -> None:
        """A sample that came in another frame (SensorsFD on CAN FD)."""
        self.tick, self.q1, self.q2 = tick, q1, q2
        self.t = t
        self.samples += 1


class WristDriver:
    """Wrist strain gauges: the 8 raw counts of the latest complete tick, and the wrench through a calibration.

    A sample is complete when GaugesA and GaugesB of the same tick have both
    arrived; until then the previous complete sample stays current.
    """

    __slots__ = ("_unpack_a", "_unpack_b", "_half_a", "_half_b", "tick", "counts", "t", "samples", "calibration")

    def __init__(self, port: Port, calibration=None) -> None:
        self._unpack_a = port.contract["GaugesA"].unpack
        self._unpack_b = port.contract["GaugesB"].unpack
        self._half_a: tuple = (-1,)
        self._half_b: tuple = (-2,)
        self.tick = -1
        self.counts: tuple[int, ...] = (0,) * 8
        self.t = 0.0
        self.samples = 0
        self.calibration = calibration
        port.listen("GaugesA", self._on_a)
        port.listen("GaugesB", self._on_b)

    def _on_a(self, data: bytes, t: float) -> None:
        self._half_a = self._unpack_a(data)
        self._complete(t)

    def _on_b(self, data: bytes, t: float) -> None:
        self._half_b = self._unpack_b(data)
        self._complete(t)

    def _complete(self, t: float) -> None:
        a, b = self._half_a, self._half_b
        if a[0] == b[0] and a[0] != self.tick:
            self.tick = a[0]
            self.counts = a[1:] + b[1:]
            self.t = t
            self.samples += 1

    def has(self, tick: int) -> bool:
        return self.tick == (tick & TICK_MASK_GAUGE)

    def new_cycle(self) -> None:
        """A SYNC went out: the held sample and halves are of earlier ticks (their 4-bit tick may alias)."""
        self.tick = -1
        self._half_a = (-1,)
        self._half_b = (-2,)

    def set_sample(self, tick: int, counts: tuple, t: float) -> None:
        """A complete sample that came in one frame (SensorsFD on CAN FD); `tick` is the SYNC's, any width."""
        self.tick = tick & TICK_MASK_GAUGE
        self.counts = counts
        self.t = t
        self.samples += 1

    def planar_force(self) -> tuple[float, float]:
        """(Fx, Fy) in {H}, N, through the calibration (the controller's per-cycle input)."""
        if self.calibration is None:
            raise RuntimeError("WristDriver: no calibration loaded")
        return self.calibration.apply_planar(self.counts)

    def wrench(self):
        """The 6-axis wrench (Fx, Fy, Fz, Mx, My, Mz) in the sensor frame, N and N*m."""
        if self.calibration is None:
            raise RuntimeError("WristDriver: no calibration loaded")
        return self.calibration.apply(self.counts)


class CalibrationRefDriver:
    """The calibration fixture's reference wrench; complete when force and moment share a LoadSeq.

    The device sends a SYNC's reference frames right after that SYNC's gauge frames, so the
    gauge tick current when a reference completes (``gauge_tick``, mod 16) names the SYNC the
    reference belongs to: a sample is paired with its own load, whatever the bus delays.
    """

    __slots__ = ("_force", "_moment", "_unpack_f", "_unpack_m", "_wrist", "wrench", "phase", "seq", "t",
                 "samples", "gauge_tick")

    def __init__(self, port: Port, wrist: "WristDriver | None" = None) -> None:
        self._wrist = wrist
        self.gauge_tick = -1
        self._unpack_f = port.contract["CalibRefForce"].unpack
        self._unpack_m = port.contract["CalibRefMoment"].unpack
        self._force: tuple | None = None
        self._moment: tuple | None = None
        self.wrench: tuple[float, ...] | None = None
        self.phase = 0
        self.seq = -1
        self.t = 0.0
        self.samples = 0
        port.listen("CalibRefForce", self._on_force)
        port.listen("CalibRefMoment", self._on_moment)

    def _on_force(self, data: bytes, t: float) -> None:
        self._force = self._unpack_f(data)
        self.t = t

    def _on_moment(self, data: bytes, t: float) -> None:
        self._moment = self._unpack_m(data)
        f, m = self._force, self._moment
        if f is not None:
            self.seq = f[0]
            self.phase = m[0]
            self.wrench = f[1:] + m[1:]
            self.t = t
            self.samples += 1
            self.gauge_tick = self._wrist.tick if self._wrist is not None else -1


class StatusDriver:
    """The device's heartbeat and state, and emergency stops from the device side."""

    __slots__ = ("_unpack", "_unpack_estop", "state", "fault", "e2e_errors", "watchdog_trips",
                 "command_age_ms", "tick", "t", "samples", "estop", "estop_reason", "_port")

    def __init__(self, port: Port) -> None:
        self._port = port
        self._unpack = port.contract["DeviceStatus"].unpack
        self._unpack_estop = port.contract["EStop"].unpack
        self.state = DeviceState.BOOT
        self.fault = FaultCode.NONE
        self.e2e_errors = self.watchdog_trips = self.command_age_ms = 0
        self.tick = -1
        self.t = 0.0
        self.samples = 0
        self.estop = False
        self.estop_reason = EStopReason.NONE
        port.listen("DeviceStatus", self._on_status)
        port.listen("EStop", self._on_estop)

    def _on_status(self, data: bytes, t: float) -> None:
        state, fault, self.e2e_errors, self.watchdog_trips, self.command_age_ms, self.tick = self._unpack(data)
        self.state = DeviceState(state) if state in DeviceState._value2member_map_ else DeviceState.FAULT
        self.fault = FaultCode(fault) if fault in FaultCode._value2member_map_ else FaultCode.INTERNAL
        self.t = t
        self.samples += 1

    def _on_estop(self, data: bytes, t: float) -> None:
        source, reason, active = self._unpack_estop(data)
        if active and source != EStopSource.CONTROLLER:
            self.estop = True
            self.estop_reason = EStopReason(reason) if reason in EStopReason._value2member_map_ else EStopReason.NONE
            self._port.events.append(BusEvent(t, EventKind.ESTOP, f"emergency stop from {EStopSource(source).name.lower() if source in EStopSource._value2member_map_ else source}"))


class ControllerPort(Port):
    """The controller's side: SYNC master, command sender, and the sensor drivers."""

    def __init__(self, bus: can.BusABC, contract: Contract | None = None, calibration=None, tap: Tap | None = None,
                 fd: bool = False) -> None:
        super().__init__(bus, contract, tap, fd)
        self.encoders = EncoderDriver(self)
        self.wrist = WristDriver(self, calibration)
        self.status = StatusDriver(self)
        self.calib_ref = CalibrationRefDriver(self, self.wrist)
        if fd:
            self._unpack_fd = self.contract["SensorsFD"].unpack
            self.listen("SensorsFD", self._on_sensors_fd)

    def _on_sensors_fd(self, data: bytes, t: float) -> None:
        """CAN FD: the encoders and all eight gauges of one SYNC in one frame."""
        tick, q1, q2, *counts = self._unpack_fd(data)
        self.encoders.set_sample(tick, q1, q2, t)
        self.wrist.set_sample(tick, tuple(counts), t)

    def new_cycle(self) -> None:
        """A SYNC went out: the samples held are of earlier SYNCs.  Without this a sample of a SYNC 16
        (gauges) or 1024 (encoders) ticks back aliases this tick's (e.g. the calibration's last SYNC as
        the run's tick 0, or half of it), and the loop takes it before this tick's frames are in.
        The values stay (held on a missed tick); only their tick is forgotten."""
        self.encoders.tick = -1
        self.wrist.new_cycle()

    def send_sync(self, tick: int) -> bool:
        self.encoders.tick = -1          # new_cycle(), inline: this SYNC's samples are still to come
        self.wrist.new_cycle()
        return self.send("Sync", tick & 0xFFFFFFFF)

    def send_command(self, tick: int, tau1: float, tau2: float, enable: bool) -> bool:
        """The actuator driver: torques answering `tick`; disabled means zero torque on the wire."""
        if not enable:
            tau1 = tau2 = 0.0
        return self.send("ActuatorCommand", 1 if enable else 0, tick & TICK_MASK_ENCODER, tau1, tau2)

    def request(self, request: Request, argument: int = 0) -> bool:
        return self.send("DeviceControl", int(request), argument)

    def send_estop(self, reason: EStopReason = EStopReason.OPERATOR, active: bool = True) -> bool:
        return self.send("EStop", int(EStopSource.CONTROLLER), int(reason), 1 if active else 0)

    def wait_for_tick(self, tick: int, deadline: float, clock=time.perf_counter, idle=None) -> bool:
        """Receive until this tick's encoder and gauge frames are in, or `deadline` (clock time) passes.

        Frames from earlier ticks only overwrite the drivers' latest values,
        which costs a decode; nothing queues up behind a stall.  `idle`, when
        given, is called while nothing is queued: the embedded rig's peer runs
        there (it returns how many frames it processed).  Such a cooperative
        peer has no frames in flight: when it processed none and none is
        queued, it has sent all it will send for this tick, and the tick is
        missed at once rather than at `deadline` (so a peer whose frames are all
        rejected, e.g. a frozen E2E counter, costs the lockstep loop no wall
        time, and its sensor timeout, counted in ticks, trips in ticks).
        """
        enc, wrist = self.encoders, self.wrist
        tick_e, tick_g = tick & TICK_MASK_ENCODER, tick & TICK_MASK_GAUGE     # what has(tick) compares
        poll = self.poll
        queue = self._queue
        if queue is not None:
            # the lean path: the same loop, the queue taken directly (it cannot fail: no poll per frame)
            take, handlers = self._take, self._handlers
            while enc.tick != tick_e or wrist.tick != tick_g:
                if queue:
                    frame = queue.popleft()
                    # _take(frame) inline for a Frame with a driver, as in drain()
                    handler = None if frame.__class__ is _Message else handlers.get(frame[0])
                    if handler is None:
                        take(frame)
                        continue
                    self.frames_received += 1
                    tap = self.tap
                    if tap is not None:
                        tap(frame[2], frame, True)
                    handler(frame[1], frame[2])
                    continue
                if idle is not None:
                    if idle() or queue:
                        continue
                    return False
                remaining = deadline - clock()
                if remaining <= 0.0:
                    return False
                poll(remaining)
            return True
        while enc.tick != tick_e or wrist.tick != tick_g:
            if poll(0.0):
                continue
            if idle is not None:
                if idle():
                    continue
                if not poll(0.0):
                    return False
                continue
            remaining = deadline - clock()
            if remaining <= 0.0:
                return False
            poll(remaining)
        return True
