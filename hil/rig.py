"""The embedded simulated rig: the simulated node as a real peer on an in-process bus.

``hil run`` with no bus named starts one: a python-can ``virtual`` channel
of its own, the controller's bus on one end and the node's on the other.  In
lockstep the node is served cooperatively from the loop's thread (its frames
still go through the bus, encoded, E2E-protected and decoded); on the wall
clock it serves the bus from its own thread, as a separate device would.
"""
from __future__ import annotations

import sys
import time
import uuid

import can

from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.sim_node.config import SimConfig
from hybrid_hil.sim_node.node import SimNode


class EmbeddedRig:
    def __init__(self, sim: SimConfig, truth=None, node_tap=None, fd: bool = False, on_failure=None,
                 node_factory=SimNode) -> None:
        """``node_factory``: the node class (or a partial of one) for another rig, e.g. sim_node/node3.py's."""
        channel = f"hil-rig-{uuid.uuid4().hex[:12]}"
        self.controller_bus = InProcessBus(channel)
        self._node_bus = InProcessBus(channel)
        self.lockstep = sim.node.clock == "lockstep"
        # lockstep: the node runs only inside the loop's cycles, so its heartbeat is defined in simulated
        # time (every status_period_ms of it); on the wall clock it is a device, 100 Hz of wall time
        try:
            self.node = node_factory(self._node_bus, sim, truth=truth, tap=node_tap,
                                     heartbeat="sim" if self.lockstep else "wall", fd=fd, on_failure=on_failure)
        except BaseException:
            self._shutdown_buses()      # no rig to close: the caller never gets one
            raise
        self.fd = fd
        if not self.lockstep:
            # the node thread and the loop share the GIL: hand it over within 0.5 ms, not 5
            sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))
            self.node.start()

    @property
    def idle(self):
        """The loop calls this while it waits for frames: the node's turn, in lockstep."""
        return self.node.pump if self.lockstep else None

    def contact(self) -> bool:
        out = self.node.last_outputs
        return bool(out is not None and out.in_contact)

    def close(self) -> None:
        if not self.lockstep:
            self.node.stop()
        else:
            try:
                self.node.pump()
            except Exception:   # noqa: BLE001 - closing; the node's handlers are guarded anyway
                pass
        time.sleep(0)
        self._shutdown_buses()

    def _shutdown_buses(self) -> None:
        for bus in (self.controller_bus, self._node_bus):
            try:
                bus.shutdown()
            except can.CanError:
                pass

    def __enter__(self) -> "EmbeddedRig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class EmbeddedCia402Rig:
    """The embedded rig as CANopen nodes (``device: cia402``): CiA 402 drives and a CiA 401 wrist.

    The CANopen nodes serve the bus from their own thread in both clocks (the host's SDO client
    waits on them during start-up); in lockstep the physics still advances exactly one period per
    SYNC and the host waits for every TPDO of a SYNC before it commands, so runs stay
    deterministic.  The wrist is calibrated on the rig's fixture through the native contract of the
    device behind the nodes (``calibration_port``): a calibration fixture is not a CANopen device.
    """

    def __init__(self, sim: SimConfig, cia402, truth=None) -> None:
        from hybrid_hil.sim_node.cia402 import Cia402SimRig
        channel = f"hil-rig-{uuid.uuid4().hex[:12]}"
        self.controller_bus = InProcessBus(channel)
        self._node_bus = InProcessBus(channel)
        self.rig = Cia402SimRig(self._node_bus, sim, cia402, truth=truth)
        self.lockstep = sim.node.clock == "lockstep"
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))
        self.calibration_port = self.rig.inner
        self.calibration_idle = self.rig.native.pump
        self.rig.start()

    idle = None

    def contact(self) -> bool:
        out = self.rig.native.last_outputs
        return bool(out is not None and out.in_contact)

    def close(self) -> None:
        self.rig.close()
        for bus in (self.controller_bus, self._node_bus):
            try:
                bus.shutdown()
            except can.CanError:
                pass
