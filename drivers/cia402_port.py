"""The host's CiA 402 drivers: standard CANopen drives and a CANopen wrist behind the loop's port interface.

``Cia402ControllerPort`` offers the control loop exactly what the native ``ControllerPort`` does
(``send_sync``, ``wait_for_tick``, ``send_command``, ``request``, ``encoders``, ``wrist``,
``status``, the counters), so the loop, the controller, the safety monitors and the recording do
not know which profile runs.  Underneath (see ``drivers/cia402.py`` for the frame set):

- start-up (``configure``): python **canopen** for what it is good at: NMT, SDO configuration of
  every node (mode 0x6060 = 10 and its display 0x6061, interpolation period 0x60C2 = the servo
  period, rated and max torque 0x6076/0x6072, the RPDO/TPDO mappings, heartbeat producer 0x1017
  and consumer 0x1016), checking 0x1000 and 0x6502 first.  A refused SDO or a missing object is a
  one-line ``Cia402Error`` naming the node and the object.
- the cycle: struct codecs compiled from the configured mappings (canopen's PDO machinery costs
  ~17x more per cycle, ../shared/cia402-notes.md), on the same ``Port`` as the native drivers, so
  every frame is counted and tapped for the recording.
- the power state machine on the host: ``request(ENABLE)`` walks each drive up to Operation
  Enabled one controlword per SYNC as its statusword confirms each state; ``request(DISABLE)``
  (the safe stop's and the end of a run's) sends quick stop (0x605A decides how the drive stops)
  and then disable voltage; ``request(CLEAR_FAULT)`` sends fault reset.
- supervision: an EMCY, a statusword in Fault, a node's heartbeat missing or reporting a state
  other than OPERATIONAL is a device fault the loop's monitors act on; the host produces its own
  heartbeat (the drives' consumer heartbeat watches it) every ``heartbeat_ms`` of servo ticks.
"""
from __future__ import annotations

import contextlib
import math
import threading
import time

import can

from hybrid_hil.drivers.cia402 import (COB_EMCY, COB_HEARTBEAT, COB_SDO_TX, COB_SYNC, MODE_CST, NMT_CODE, NMT_STATE,
                                       CST_SUPPORTED_BIT, Cia402Config, Cia402Error, Controlword, PowerState,
                                       REQUIRED_DRIVE_OBJECTS, REQUIRED_WRIST_OBJECTS, EDS_DRIVE, EDS_WRIST,
                                       check_object_dictionary, command_towards, decode_statusword,
                                       drive_layouts, eds_path, wrist_layouts)
from hybrid_hil.drivers.ports import DeviceState, EStopReason, FaultCode, Port, Request, WristDriver

EMCY_HEARTBEAT = 0x8130
"""EMCY error code: life guard / heartbeat error (the drive's consumer heartbeat timed out)."""


class _PortNetwork:
    """canopen's Network with its sends through our Port, so SDO/NMT traffic is counted and recorded."""

    def __new__(cls, port: Port):
        import canopen

        class PortNetwork(canopen.Network):
            def send_message(self, can_id, data, remote=False):   # noqa: ARG002 - no remote frames here
                if not port.send_raw(can_id, bytes(data)):
                    raise can.CanOperationError(f"send 0x{can_id:X} failed")

        net = PortNetwork()
        net.bus = port.bus
        return net


class _Encoders:
    __slots__ = ("q", "q1", "q2", "samples", "t")

    def __init__(self, n: int) -> None:
        self.q = [math.nan] * n
        self.q1 = self.q2 = math.nan
        self.samples = 0
        self.t = 0.0


class _Wrist:
    """The CANopen wrist: the 8 gauge counts of the latest complete SYNC, through the calibration."""

    __slots__ = ("counts", "tick", "t", "samples", "calibration")

    def __init__(self, calibration=None) -> None:
        self.counts: tuple[int, ...] = (0,) * 8
        self.tick = -1
        self.t = 0.0
        self.samples = 0
        self.calibration = calibration

    # the same calibrated views as the native wrist driver (they read only counts and calibration)
    planar_force = WristDriver.planar_force
    wrench = WristDriver.wrench


class _Status:
    """What the loop's monitors read: the drives' common state, a fault, a heartbeat count."""

    __slots__ = ("state", "fault", "estop", "estop_reason", "samples", "t", "e2e_errors", "watchdog_trips",
                 "command_age_ms", "tick", "detail")

    def __init__(self) -> None:
        self.state = DeviceState.BOOT
        self.fault = FaultCode.NONE
        self.estop = False
        self.estop_reason = EStopReason.NONE
        self.samples = 0
        self.t = 0.0
        self.e2e_errors = self.watchdog_trips = self.command_age_ms = 0
        self.tick = -1
        self.detail = ""


class Cia402ControllerPort(Port):
    """The controller's side over CiA 402 drives (one per joint) and a CiA 401 wrist node."""

    def __init__(self, bus: can.BusABC, config: Cia402Config, period_s: float, calibration=None, tap=None) -> None:
        super().__init__(bus, tap=tap)
        self.config = config
        self.period_s = period_s
        n = len(config.drives)
        self.encoders = _Encoders(n)
        self.wrist = _Wrist(calibration)
        self.status = _Status()
        self.calib_ref = None   # a calibration fixture is not part of the CANopen profile
        self.drive_state = [PowerState.NOT_READY_TO_SWITCH_ON] * n
        self.nmt_state = {d.node_id: "" for d in config.drives} | {config.wrist_node_id: ""}
        self._target: PowerState | None = None    # nothing asked yet: the host leaves the drives alone
        self._fault_reset = False
        self._last_word: list[int | None] = [None] * n
        self._word_tick = [0] * n
        self._tick = 0
        self._heard = set()
        self._pos_seen = [0] * n
        self._pos_at_sync = [0] * n
        self._gauges_seen = [0, 0]
        self._gauges_at_sync = [0, 0]
        self._half_a: tuple = (0,) * 4
        self._half_b: tuple = (0,) * 4
        self._heartbeat_every = max(1, round(config.heartbeat_ms * 1e-3 / period_s))
        self._network = None
        self._torque_out = []
        self._control_out = []
        for i, d in enumerate(config.drives):
            lay = drive_layouts(d.node_id)
            self._torque_out.append((lay["rpdo_torque"].cob_id, lay["rpdo_torque"].codec()))
            self._control_out.append((lay["rpdo_control"].cob_id, lay["rpdo_control"].codec()))
            self._handle(lay["tpdo_position"].cob_id, lay["tpdo_position"].codec(), self._on_position(i, d.position_unit))
            self._handle(lay["tpdo_status"].cob_id, lay["tpdo_status"].codec(), self._on_statusword(i))
            self._handle(COB_EMCY + d.node_id, None, self._on_emcy(d.node_id))
            self._handle(COB_HEARTBEAT + d.node_id, None, self._on_heartbeat(d.node_id))
        wl = wrist_layouts(config.wrist_node_id)
        self._handle(wl["tpdo_gauges_a"].cob_id, wl["tpdo_gauges_a"].codec(), self._on_gauges(0))
        self._handle(wl["tpdo_gauges_b"].cob_id, wl["tpdo_gauges_b"].codec(), self._on_gauges(1))
        self._handle(COB_EMCY + config.wrist_node_id, None, self._on_emcy(config.wrist_node_id))
        self._handle(COB_HEARTBEAT + config.wrist_node_id, None, self._on_heartbeat(config.wrist_node_id))

    # -- wiring: a handler per COB-ID, with the frame's length checked against its mapping -----------
    def _handle(self, cob_id: int, codec, handler) -> None:
        size = codec.size if codec is not None else None
        unpack = codec.unpack if codec is not None else None

        def checked(data: bytes, t: float) -> None:
            if size is not None and len(data) != size:
                self.rejected += 1          # a PDO of the wrong length: counted, never used
                return
            handler(unpack(data) if unpack is not None else data, t)
        self._handlers[cob_id] = checked

    def dispatch(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        net = self._network
        if net is not None and not msg.is_error_frame and fid in net.subscribers and fid not in self._handlers:
            self.frames_received += 1
            if self.tap is not None:
                self.tap(msg.timestamp, msg, True)
            net.notify(fid, bytes(msg.data), msg.timestamp)
            return
        super().dispatch(msg)

    def e2e_counts(self) -> dict[str, dict[str, int]]:
        return {}

    # -- receive handlers ---------------------------------------------------------------------------
    def _on_position(self, i: int, unit: float):
        enc = self.encoders

        def on(values, t):
            enc.q[i] = values[0] * unit
            if i == 0:
                enc.q1 = enc.q[0]
            elif i == 1:
                enc.q2 = enc.q[1]
            enc.t = t
            self._pos_seen[i] += 1
            if i == len(enc.q) - 1:
                enc.samples += 1
        return on

    def _on_gauges(self, half: int):
        wrist = self.wrist

        def on(values, t):
            if half == 0:
                self._half_a = values
            else:
                self._half_b = values
            self._gauges_seen[half] += 1
            if self._gauges_seen[0] == self._gauges_seen[1]:
                wrist.counts = tuple(self._half_a) + tuple(self._half_b)
                wrist.tick = self._tick & 15
                wrist.t = t
                wrist.samples += 1
        return on

    def _on_statusword(self, i: int):
        def on(values, t):
            self.drive_state[i] = decode_statusword(values[0])
            self._update_state(t)
        return on

    def _on_emcy(self, node_id: int):
        def on(data: bytes, t: float):
            code = int.from_bytes(data[:2], "little") if len(data) >= 2 else 0
            if code == 0:
                return                       # "error reset / no error"
            self.status.fault = FaultCode.WATCHDOG if code == EMCY_HEARTBEAT else FaultCode.INTERNAL
            self.status.detail = f"EMCY 0x{code:04X} from node {node_id}"
            self.status.state = DeviceState.FAULT
        return on

    def _on_heartbeat(self, node_id: int):
        def on(data: bytes, t: float):
            if not data:
                return
            self.nmt_state[node_id] = NMT_STATE.get(data[0] & 0x7F, f"0x{data[0]:02X}")
            self._heard.add(node_id)
            if len(self._heard) == len(self.nmt_state):
                self._heard.clear()
                self.status.samples += 1     # every node has been heard since the last count
                self.status.t = t
            self._update_state(t)
        return on

    def _update_state(self, t: float) -> None:
        st = self.status
        states = self.drive_state
        if st.state == DeviceState.FAULT and st.fault != FaultCode.NONE and not self._fault_reset:
            return                           # latched (EMCY); only a fault reset lifts it
        if any(s in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE) for s in states):
            st.state, st.fault = DeviceState.FAULT, st.fault or FaultCode.INTERNAL
            st.detail = st.detail or "a drive reports Fault in its statusword"
        elif self.configured and any(v and v != "OPERATIONAL" for v in self.nmt_state.values()):
            st.state, st.fault = DeviceState.FAULT, FaultCode.INTERNAL
            st.detail = "a node left NMT OPERATIONAL"
        elif all(s == PowerState.OPERATION_ENABLED for s in states):
            st.state, st.fault = DeviceState.ENABLED, FaultCode.NONE
            self._fault_reset = False
            self._was_enabled = True
        elif self._was_enabled and self._target == PowerState.OPERATION_ENABLED:
            # a drive left Operation Enabled that nobody asked to leave it: the device failed
            i = next(k for k, s in enumerate(states) if s != PowerState.OPERATION_ENABLED)
            st.state, st.fault = DeviceState.FAULT, FaultCode.INTERNAL
            st.detail = (f"drive node {self.config.drives[i].node_id} left operation enabled "
                         f"(statusword: {states[i].name.lower()})")
        elif all(s in (PowerState.SWITCH_ON_DISABLED, PowerState.READY_TO_SWITCH_ON, PowerState.SWITCHED_ON,
                       PowerState.OPERATION_ENABLED, PowerState.QUICK_STOP_ACTIVE) for s in states):
            st.state, st.fault = DeviceState.READY, FaultCode.NONE
            self._fault_reset = False
        else:
            st.state = DeviceState.BOOT

    configured = False
    _was_enabled = False

    # -- start-up: NMT and SDO ---------------------------------------------------------------------
    def configure(self) -> None:
        """Configure every node over SDO, then start them (NMT OPERATIONAL).  Cia402Error names what failed."""
        import canopen
        cfg = self.config
        with self._sdo_session() as net:
            for node_id, eds, required, what in (
                    [(d.node_id, EDS_DRIVE, REQUIRED_DRIVE_OBJECTS, f"drive node {d.node_id}") for d in cfg.drives]
                    + [(cfg.wrist_node_id, EDS_WRIST, REQUIRED_WRIST_OBJECTS, f"wrist node {cfg.wrist_node_id}")]):
                od = canopen.import_od(eds_path(eds), node_id)
                check_object_dictionary(od, required, what)
                node = net.add_node(canopen.RemoteNode(node_id, od))
                node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_s
            net.nmt.send_command(NMT_CODE["PRE-OPERATIONAL"])
            for d in cfg.drives:
                self._configure_drive(net[d.node_id], d, f"drive node {d.node_id}")
            self._configure_wrist(net[cfg.wrist_node_id], f"wrist node {cfg.wrist_node_id}")
            net.nmt.send_command(NMT_CODE["OPERATIONAL"])
            # power stage on, no torque (Switched On): enabling the run is then one controlword
            self._walk_to(PowerState.SWITCHED_ON)
        # states heard before the start are stale: from now on every node must report OPERATIONAL
        self.nmt_state = dict.fromkeys(self.nmt_state, "")
        self.configured = True

    @contextlib.contextmanager
    def _sdo_session(self):
        """canopen's network over this port, with a thread dispatching the replies the SDO client waits on."""
        if self._network is None:
            self._network = _PortNetwork(self)
        stop = threading.Event()

        def listen() -> None:
            while not stop.is_set():
                self.poll(0.002)
        rx = threading.Thread(target=listen, name="cia402-sdo", daemon=True)
        rx.start()
        try:
            yield self._network
        finally:
            stop.set()
            rx.join(timeout=1.0)

    def sdo_write(self, node_id: int, index: int, subindex: int | None, value) -> None:
        """Write one object of a configured node (outside the cycle); Cia402Error names a refusal."""
        with self._sdo_session() as net:
            self._sdo(net[node_id], f"node {node_id}", index, subindex, value)

    def sdo_read(self, node_id: int, index: int, subindex: int | None = None):
        with self._sdo_session() as net:
            return self._sdo(net[node_id], f"node {node_id}", index, subindex)

    def _walk_to(self, target: PowerState) -> None:
        """Start-up only: controlwords until every drive's statusword shows `target` (or Cia402Error)."""
        steps = {PowerState.SWITCH_ON_DISABLED: Controlword.SHUTDOWN, PowerState.NOT_READY_TO_SWITCH_ON: None,
                 PowerState.READY_TO_SWITCH_ON: Controlword.SWITCH_ON, PowerState.SWITCHED_ON: None}
        deadline = time.perf_counter() + self.config.sdo_timeout_s * 4
        while not all(s == target for s in self.drive_state):
            if time.perf_counter() > deadline:
                states = ", ".join(f"node {d.node_id}: {s.name.lower()}" for d, s in zip(self.config.drives,
                                                                                       self.drive_state))
                raise Cia402Error(f"drives did not reach {target.name.lower()} at start-up ({states}); "
                                  f"0x6041 statusword by TPDO2 expected")
            for i, state in enumerate(self.drive_state):
                word = steps.get(state)
                if word is not None and word != self._last_word[i]:
                    cob, codec = self._control_out[i]
                    self.send_raw(cob, codec.pack(int(word)))
                    self._last_word[i] = word
            time.sleep(0.001)
        self._last_word = [None] * len(self._last_word)

    def _sdo(self, node, what: str, index: int, sub: int | None, value=None):
        import canopen
        name = REQUIRED_DRIVE_OBJECTS.get(index) or REQUIRED_WRIST_OBJECTS.get(index) or ""
        obj = f"0x{index:04X}{'' if sub is None else f':{sub:02X}'}{f' ({name})' if name else ''}"
        try:
            var = node.sdo[index] if sub is None else node.sdo[index][sub]
            if value is None:
                return var.raw
            var.raw = value
        except canopen.SdoAbortedError as exc:
            raise Cia402Error(f"{what}: SDO {'read' if value is None else 'write'} of {obj} refused: {exc}") from None
        except (canopen.SdoCommunicationError, KeyError) as exc:
            raise Cia402Error(f"{what}: SDO {'read' if value is None else 'write'} of {obj} failed: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        return value

    def _map(self, node, what: str, comm: int, mapping: int, layout) -> None:
        cob = self._sdo(node, what, comm, 1)
        self._sdo(node, what, comm, 1, cob | 0x80000000)           # disable while mapping (CiA 301)
        self._sdo(node, what, mapping, 0, 0)
        for k, (index, sub, bits) in enumerate(layout.entries, start=1):
            self._sdo(node, what, mapping, k, (index << 16) | (sub << 8) | bits)
        self._sdo(node, what, mapping, 0, len(layout.entries))
        self._sdo(node, what, comm, 2, layout.transmission_type)
        self._sdo(node, what, comm, 1, layout.cob_id)               # enabled, at the layout's COB-ID

    def _configure_common(self, node, what: str) -> None:
        cfg = self.config
        self._sdo(node, what, 0x1017, None, cfg.heartbeat_ms)

    def _configure_drive(self, node, d, what: str) -> None:
        cfg = self.config
        device_type = self._sdo(node, what, 0x1000, None)
        if device_type & 0xFFFF != 0x0192:
            raise Cia402Error(f"{what}: 0x1000 device type 0x{device_type:08X} is not a CiA 402 drive")
        modes = self._sdo(node, what, 0x6502, None)
        if not modes & CST_SUPPORTED_BIT:
            raise Cia402Error(f"{what}: 0x6502 supported drive modes 0x{modes:08X} lacks cyclic synchronous "
                              f"torque (bit 9)")
        self._sdo(node, what, 0x6060, None, MODE_CST)
        shown = self._sdo(node, what, 0x6061, None)
        if shown != MODE_CST:
            raise Cia402Error(f"{what}: 0x6061 modes of operation display is {shown}, not {MODE_CST} (CST)")
        value, index = interpolation_period(self.period_s)
        self._sdo(node, what, 0x60C2, 1, value)
        self._sdo(node, what, 0x60C2, 2, index)
        self._sdo(node, what, 0x6076, None, round(d.rated_torque * 1000))
        self._sdo(node, what, 0x6072, None, d.max_torque_permille)
        lay = drive_layouts(d.node_id)
        self._map(node, what, 0x1400, 0x1600, lay["rpdo_torque"])
        self._map(node, what, 0x1401, 0x1601, lay["rpdo_control"])
        self._map(node, what, 0x1800, 0x1A00, lay["tpdo_position"])
        self._map(node, what, 0x1801, 0x1A01, lay["tpdo_status"])
        self._sdo(node, what, 0x1016, 1, (cfg.host_node_id << 16) | cfg.consumer_timeout_ms)
        self._configure_common(node, what)

    def _configure_wrist(self, node, what: str) -> None:
        device_type = self._sdo(node, what, 0x1000, None)
        if device_type & 0xFFFF != 0x0191:
            raise Cia402Error(f"{what}: 0x1000 device type 0x{device_type:08X} is not a CiA 401 I/O node")
        lay = wrist_layouts(self.config.wrist_node_id)
        self._map(node, what, 0x1800, 0x1A00, lay["tpdo_gauges_a"])
        self._map(node, what, 0x1801, 0x1A01, lay["tpdo_gauges_b"])
        self._configure_common(node, what)

    def shutdown_nodes(self) -> None:
        """End of session: every node back to PRE-OPERATIONAL (no PDOs)."""
        self.send_raw(0x000, bytes((NMT_CODE["PRE-OPERATIONAL"], 0)))

    # -- the cycle ---------------------------------------------------------------------------------
    def send_sync(self, tick: int) -> bool:
        self._tick = tick
        self._pos_at_sync = list(self._pos_seen)
        self._gauges_at_sync = list(self._gauges_seen)
        ok = self.send_raw(COB_SYNC, b"")
        if tick % self._heartbeat_every == 0:
            self.send_raw(COB_HEARTBEAT + self.config.host_node_id, b"\x05")
        self._drive_state_machine(tick)
        return ok

    def _drive_state_machine(self, tick: int) -> None:
        if self._target is None:
            return
        resend = max(1, round(0.02 / self.period_s))
        for i, state in enumerate(self.drive_state):
            if self._fault_reset and state in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE):
                word = Controlword.FAULT_RESET
            else:
                word = command_towards(state, self._target)
            if word is None:
                continue
            if word != self._last_word[i] or tick - self._word_tick[i] >= resend:
                cob, codec = self._control_out[i]
                self.send_raw(cob, codec.pack(int(word)))
                self._last_word[i] = word
                self._word_tick[i] = tick

    def send_command(self, tick: int, tau1: float, tau2: float, enable: bool, *more: float) -> bool:
        taus = (tau1, tau2) + more
        ok = True
        for (cob, codec), d, tau in zip(self._torque_out, self.config.drives, taus):
            ok &= self.send_raw(cob, codec.pack(d.torque_to_units(tau) if enable else 0))
        return ok

    def request(self, request: Request, argument: int = 0) -> bool:  # noqa: ARG002
        if request == Request.ENABLE:
            self._target = PowerState.OPERATION_ENABLED
            self._was_enabled = False
        elif request == Request.DISABLE:
            self._target = PowerState.SWITCH_ON_DISABLED
        elif request == Request.CLEAR_FAULT:
            self._fault_reset = True
            self._target = PowerState.SWITCH_ON_DISABLED
            self.status.fault = FaultCode.NONE
            self.status.detail = ""
        self._last_word = [None] * len(self._last_word)
        self._drive_state_machine(self._tick)
        return True

    def send_estop(self, reason: EStopReason = EStopReason.OPERATOR, active: bool = True) -> bool:
        """CANopen has no e-stop frame: every drive gets quick stop now."""
        if active:
            self._target = PowerState.SWITCH_ON_DISABLED
            self._last_word = [None] * len(self._last_word)
            self._drive_state_machine(self._tick)
        return True

    def wait_for_tick(self, tick: int, deadline: float, clock=time.perf_counter, idle=None) -> bool:
        """Receive until every drive's position TPDO and both wrist TPDOs of this SYNC are in, or `deadline`."""
        pos_seen, pos_base = self._pos_seen, self._pos_at_sync
        g_seen, g_base = self._gauges_seen, self._gauges_at_sync
        n = len(pos_seen)
        while not (all(pos_seen[i] > pos_base[i] for i in range(n)) and g_seen[0] > g_base[0] and g_seen[1] > g_base[1]):
            if self.poll(0.0):
                continue
            if idle is not None and idle():
                continue
            remaining = deadline - clock()
            if remaining <= 0.0:
                return False
            self.poll(remaining)
        return True


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2: (value, index) with value x 10^index s = the servo period, value <= 255, as exact as possible."""
    best = None
    for index in range(0, -7, -1):
        value = round(period_s / 10.0 ** index)
        if 1 <= value <= 255:
            err = abs(value * 10.0 ** index - period_s)
            if best is None or err < best[0] - 1e-15:
                best = (err, value, index)
    if best is None:
        raise Cia402Error(f"interpolation period {period_s:g} s cannot be written to 0x60C2")
    return best[1], best[2]
