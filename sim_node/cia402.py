"""The simulated rig as CANopen nodes: each joint a CiA 402 drive, the wrist a CiA 401 sensor node.

The nodes are python canopen ``LocalNode``s with the shipped EDS object dictionaries
(``drivers/eds/``): their SDO servers take the host's configuration (mode of operation, the
interpolation period, rated and max torque, the PDO mappings, heartbeat producer and consumer
times), NMT moves them between PRE-OPERATIONAL and OPERATIONAL.  What canopen leaves to a device
(../shared/cia402-notes.md) is done here: the CiA 402 power state machine (controlword ->
statusword), the SYNC consumer that samples and transmits the synchronous TPDOs with the codecs
compiled from the mapping the host wrote, the event-driven statusword TPDO, EMCY, the heartbeat
producer and the consumer heartbeat that faults a drive whose host falls silent.

Behind the nodes is the same simulated device as the native profile's: a ``SimNode`` (plant,
wrist, encoders, its command watchdog and limits) on a private in-process bus, driven through
the native contract.  So physics, noise and faults are identical whichever profile the host
speaks; this module is only the CANopen face.  A drive's target torque acts as soon as it
arrives (the native node's zero-order hold), so the two profiles give the same run; a real drive
latches synchronous RPDOs at the next SYNC, one period later.

Time: heartbeats and the consumer heartbeat count in SYNC periods in lockstep (simulated time, as
the native node's status frames do) and in wall time on the wall clock.
"""
from __future__ import annotations

import struct
import threading
import time
import uuid

import can

from hybrid_hil.drivers.cia402 import (COB_EMCY, COB_HEARTBEAT, COB_NMT, COB_SYNC, EDS_DRIVE, EDS_WRIST, MODE_CST,
                                       STATUSWORD, Cia402Config, PdoLayout, PowerState, eds_path, next_state)
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, Port, Request
from hybrid_hil.sim_node.config import SimConfig
from hybrid_hil.sim_node.node import SimNode

EMCY_HEARTBEAT = 0x8130
EMCY_DEVICE = 0x5000
NMT_OPERATIONAL = 0x05


def _network_over(port: Port):
    """A canopen Network whose sends go through our Port (counted, tapped); we feed it frames."""
    import canopen

    class PortNetwork(canopen.Network):
        def send_message(self, can_id, data, remote=False):  # noqa: ARG002
            port.send_raw(can_id, bytes(data))

        def send_periodic(self, can_id, data, period, remote=False):  # noqa: ARG002
            return _NoTask()                  # heartbeats are produced by the rig's own clock

    net = PortNetwork()
    net.bus = port.bus
    return net


class _NoTask:
    def stop(self) -> None:
        pass

    def update(self, data) -> None:  # noqa: ARG002
        pass


class SimDrive:
    """One CiA 402 drive's device side: its object dictionary, state machine and PDO buffers."""

    def __init__(self, node_id: int, network) -> None:
        import canopen
        self.id = node_id
        self.node = canopen.LocalNode(node_id, canopen.import_od(eds_path(EDS_DRIVE), node_id))
        self.node.add_write_callback(self._on_write)
        network.add_node(self.node)
        self.state = PowerState.SWITCH_ON_DISABLED
        self.last_word = 0
        self.target_units = 0
        self.torque_fresh = False
        self.status_dirty = True

    def _on_write(self, index, subindex, od, data):  # noqa: ARG002
        import canopen
        if index == 0x6060:
            (mode,) = struct.unpack("<b", data)
            if mode != MODE_CST:
                raise canopen.SdoAbortedError(0x06090030)   # value range of parameter exceeded
            self.node.set_data(0x6061, 0, data)

    def rated(self) -> float:
        return self.node.sdo[0x6076].raw * 1e-3

    def control(self, word: int) -> None:
        rising_reset = word & 0x80 and not self.last_word & 0x80
        self.last_word = word
        if self.state == PowerState.FAULT:
            if rising_reset:
                self.state = PowerState.SWITCH_ON_DISABLED
                self.status_dirty = True
            return
        new = next_state(self.state, word)
        if new != self.state:
            self.state = new
            self.status_dirty = True

    def fault(self) -> None:
        if self.state != PowerState.FAULT:
            self.state = PowerState.FAULT
            self.status_dirty = True

    def statusword(self) -> int:
        word = STATUSWORD[self.state]
        if self.state in (PowerState.SWITCHED_ON, PowerState.OPERATION_ENABLED, PowerState.QUICK_STOP_ACTIVE):
            word |= 0x0010                   # voltage enabled
        return word


def _layout(node, comm: int, mapping: int) -> PdoLayout:
    sdo = node.sdo
    n = sdo[mapping][0].raw
    return PdoLayout.from_mapping_words(sdo[comm][1].raw & 0x7FF, sdo[comm][2].raw,
                                        [sdo[mapping][k].raw for k in range(1, n + 1)])


class Cia402SimRig:
    """The CANopen face of a simulated rig on `bus`; the physics is a native SimNode behind it."""

    def __init__(self, bus: can.BusABC, sim: SimConfig, config: Cia402Config, truth=None, tap=None) -> None:
        self.config = config
        self.sim = sim
        self.port = Port(bus, tap=tap)
        self.lockstep = sim.node.clock == "lockstep"
        channel = f"hil-cia402-{uuid.uuid4().hex[:12]}"
        self._inner_host_bus = InProcessBus(channel)
        self._inner_node_bus = InProcessBus(channel)
        self.native = SimNode(self._inner_node_bus, sim, truth=truth)
        self.inner = ControllerPort(self._inner_host_bus)
        self.network = _network_over(self.port)
        self.drives = [SimDrive(d.node_id, self.network) for d in config.drives]
        import canopen
        self.wrist = canopen.LocalNode(config.wrist_node_id,
                                       canopen.import_od(eds_path(EDS_WRIST), config.wrist_node_id))
        self.network.add_node(self.wrist)
        self.nodes = [d.node for d in self.drives] + [self.wrist]
        self._pdo = None                      # compiled on NMT OPERATIONAL from the mapping written
        self._tick = 0
        self.syncs = 0
        self._last_host_heartbeat_sync = 0
        self._last_host_heartbeat_wall = time.perf_counter()
        self._host_heard = False
        self._last_heartbeat_wall = 0.0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.period = 1.0 / sim.node.rate_hz
        for node in self.nodes:
            node.nmt.state = "PRE-OPERATIONAL"
            self.port.send_raw(COB_HEARTBEAT + node.id, b"\x00")   # boot-up
        self._handlers()

    # -- frames ------------------------------------------------------------------------------------
    def _handlers(self) -> None:
        h = self.port._handlers   # the Port's per-ID table; these frames carry no E2E
        h[COB_SYNC] = self._on_sync
        h[COB_NMT] = self._on_nmt
        h[COB_HEARTBEAT + self.config.host_node_id] = self._on_host_heartbeat
        for node in self.nodes:
            h[0x600 + node.id] = (lambda data, t, _id=0x600 + node.id: self.network.notify(_id, data, t))
        for i, d in enumerate(self.drives):
            h[0x200 + d.id] = (lambda data, t, _i=i: self._on_torque(_i, data))
            h[0x300 + d.id] = (lambda data, t, _i=i: self._on_control(_i, data))

    def _on_nmt(self, data: bytes, t: float) -> None:
        self.network.notify(COB_NMT, data, t)
        if all(n.nmt.state == "OPERATIONAL" for n in self.nodes):
            self._compile_pdos()
        else:
            self._pdo = None

    def _compile_pdos(self) -> None:
        pdo = {"drives": [], "wrist": []}
        for d in self.drives:
            rx = _layout(d.node, 0x1400, 0x1600)
            ctl = _layout(d.node, 0x1401, 0x1601)
            pos = _layout(d.node, 0x1800, 0x1A00)
            st = _layout(d.node, 0x1801, 0x1A01)
            for lay, want in ((rx, 0x6071), (ctl, 0x6040), (pos, 0x6064), (st, 0x6041)):
                if [e[0] for e in lay.entries] != [want]:
                    raise ValueError(f"drive {d.id}: PDO mapping {lay.entries} not supported by the simulator")
            pdo["drives"].append((pos.cob_id, pos.codec(), st.cob_id, st.codec(), rx.codec(), ctl.codec()))
        for comm, mapping in ((0x1800, 0x1A00), (0x1801, 0x1A01)):
            lay = _layout(self.wrist, comm, mapping)
            subs = [e[1] for e in lay.entries]
            pdo["wrist"].append((lay.cob_id, lay.codec(), subs))
        self._pdo = pdo
        for d in self.drives:            # event-driven TPDOs go out once on entering OPERATIONAL
            d.status_dirty = True
        self._send_status_changes()

    def _on_host_heartbeat(self, data: bytes, t: float) -> None:  # noqa: ARG002
        self._host_heard = True
        self._last_host_heartbeat_sync = self.syncs
        self._last_host_heartbeat_wall = time.perf_counter()

    def _on_control(self, i: int, data: bytes) -> None:
        if self._pdo is None or len(data) != 2:
            return
        (word,) = struct.unpack("<H", data)
        drive = self.drives[i]
        before = drive.state
        drive.control(word)
        native = self.inner.status
        if drive.state != before:
            if all(d.state == PowerState.OPERATION_ENABLED for d in self.drives):
                self.inner.request(Request.ENABLE)
            elif before == PowerState.OPERATION_ENABLED:
                self.inner.send_command(self._tick, 0.0, 0.0, False)
                self.inner.request(Request.DISABLE)
            if before == PowerState.FAULT and drive.state == PowerState.SWITCH_ON_DISABLED \
                    and native.state == DeviceState.FAULT:
                self.inner.request(Request.CLEAR_FAULT)
            self.native.pump()
            self.inner.drain()
        self._send_status_changes()

    def _on_torque(self, i: int, data: bytes) -> None:
        if self._pdo is None or len(data) != 2:
            return
        drive = self.drives[i]
        (drive.target_units,) = struct.unpack("<h", data)
        drive.torque_fresh = True
        if all(d.torque_fresh for d in self.drives):
            enable = all(d.state == PowerState.OPERATION_ENABLED for d in self.drives)
            taus = [d.target_units * d.rated() * 1e-3 if enable else 0.0 for d in self.drives]
            self.inner.send_command(self._tick, taus[0], taus[1] if len(taus) > 1 else 0.0, enable)
            for d in self.drives:
                d.torque_fresh = False
            self.native.pump()

    def _on_sync(self, data: bytes, t: float) -> None:  # noqa: ARG002
        self.syncs += 1
        tick = self._tick = self.syncs - 1
        # the consumer heartbeat: a drive whose host fell silent faults (its own watchdog, 0x1016)
        self._check_host_heartbeat()
        for d in self.drives:
            if d.state == PowerState.QUICK_STOP_ACTIVE:
                d.state = PowerState.SWITCH_ON_DISABLED   # 0x605A = 2: stopped, then switch-on disabled
                d.status_dirty = True
        self.inner.send_sync(tick)
        self.native.pump()
        self.inner.drain()
        if self.inner.status.state == DeviceState.FAULT and any(d.state != PowerState.FAULT for d in self.drives):
            for d in self.drives:
                d.fault()
                self._emcy(d.id, EMCY_DEVICE)
        pdo = self._pdo
        if pdo is not None:
            enc = self.inner.encoders
            qs = (enc.q1, enc.q2)
            for (cob, codec, _, _, _, _), spec, q in zip(pdo["drives"], self.config.drives, qs):
                self.port.send_raw(cob, codec.pack(round(q / spec.position_unit)))
            counts = self.inner.wrist.counts
            for cob, codec, subs in pdo["wrist"]:
                self.port.send_raw(cob, codec.pack(*(counts[s - 1] for s in subs)))
        self._send_status_changes()
        if self.lockstep:
            every = max(1, round(self.config.heartbeat_ms * 1e-3 / self.period))
            if self.syncs % every == 0:
                self._heartbeats()

    def _check_host_heartbeat(self) -> None:
        if not self._host_heard or not any(d.state == PowerState.OPERATION_ENABLED for d in self.drives):
            return
        limit = self.config.consumer_timeout_ms * 1e-3
        if self.lockstep:
            silent = (self.syncs - self._last_host_heartbeat_sync) * self.period > limit
        else:
            silent = time.perf_counter() - self._last_host_heartbeat_wall > limit
        if silent:
            self.inner.send_command(self._tick, 0.0, 0.0, False)
            self.inner.request(Request.DISABLE)
            for d in self.drives:
                d.fault()
                self._emcy(d.id, EMCY_HEARTBEAT)

    def _emcy(self, node_id: int, code: int) -> None:
        self.port.send_raw(COB_EMCY + node_id, struct.pack("<HB5x", code, 0x11))

    def _send_status_changes(self) -> None:
        pdo = self._pdo
        if pdo is None:
            return
        for d, (_, _, cob, codec, _, _) in zip(self.drives, pdo["drives"]):
            if d.status_dirty:
                d.status_dirty = False
                self.port.send_raw(cob, codec.pack(d.statusword()))

    def _heartbeats(self) -> None:
        for node in self.nodes:
            self.port.send_raw(COB_HEARTBEAT + node.id, bytes((node.nmt._state,)))

    # -- what `hil sim` shows of the device behind the nodes ------------------------------------------
    @property
    def state(self):
        return self.native.state

    @property
    def fault(self):
        return self.native.fault

    @property
    def plant(self):
        return self.native.plant

    @property
    def tau(self):
        return self.native.tau

    @property
    def watchdog_trips(self):
        return self.native.watchdog_trips

    # -- running -----------------------------------------------------------------------------------
    def service(self, timeout: float) -> bool:
        with self._lock:
            got = self.port.poll(timeout)
            if not self.lockstep:
                now = time.perf_counter()
                if (now - self._last_heartbeat_wall) * 1e3 >= self.config.heartbeat_ms:
                    self._last_heartbeat_wall = now
                    self._heartbeats()
                if not got:
                    self._check_host_heartbeat()
            return got

    def pump(self) -> int:
        n = 0
        while self.service(0.0):
            n += 1
        return n

    def start(self) -> "Cia402SimRig":
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="sim-cia402", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            self.service(0.002)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        for bus in (self._inner_host_bus, self._inner_node_bus):
            try:
                bus.shutdown()
            except can.CanError:
                pass
