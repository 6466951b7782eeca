"""The device heartbeat (DeviceStatus) keeps its cycle time whenever the node is up (issue 15).

A standalone node (``hil sim``, or any node served by ``service()``) sends it every status_period_ms of
wall time in either clock, idle or running; the embedded lockstep rig's node (pumped by the loop) every
status_period_ms of simulated time.  Bounds are tolerant of a loaded host: at most one per period of
elapsed time (plus the two boot frames and one of slack), at least a third of that.
"""
import time
import uuid

import pytest

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import ControllerPort
from hybrid_hil.sim_node.config import NodeParams, SimConfig
from hybrid_hil.sim_node.node import SimNode

STATUS_ID = load_contract()["DeviceStatus"].frame_id


def count_status(bus) -> int:
    n = 0
    while (msg := bus.recv(0.0)) is not None:
        n += msg.arbitration_id == STATUS_ID
    return n


def buses():
    channel = f"hb-{uuid.uuid4().hex}"
    return InProcessBus(channel), InProcessBus(channel)


@pytest.mark.parametrize("clock", ["lockstep", "wall"])
def test_a_standalone_node_beats_at_its_period_while_idle(clock):
    sim = SimConfig(node=NodeParams(clock=clock))
    period = sim.node.status_period_ms * 1e-3
    cbus, nbus = buses()
    node = SimNode(nbus, sim)            # heartbeat on the wall clock: a device
    try:
        count_status(cbus)               # the two boot frames
        t0 = time.perf_counter()
        node.start()
        time.sleep(0.6)
        node.stop()
        elapsed = time.perf_counter() - t0
        n = count_status(cbus)
    finally:
        node.stop()
        cbus.shutdown()
        nbus.shutdown()
    expected = elapsed / period
    assert expected / 3 <= n <= expected + 2, (n, expected)


def test_a_standalone_lockstep_node_does_not_beat_per_sync_while_running():
    sim = SimConfig(node=NodeParams(clock="lockstep", rate_hz=1000.0))
    period = sim.node.status_period_ms * 1e-3
    cbus, nbus = buses()
    node = SimNode(nbus, sim)
    port = ControllerPort(cbus)
    try:
        port.drain()
        base = port.status.samples
        node.start()
        t0 = time.perf_counter()
        tick = 0
        while time.perf_counter() - t0 < 0.5:    # SYNCs as fast as this thread can send them
            port.send_sync(tick)
            tick += 1
            port.drain()
            time.sleep(0)
        node.stop()
        elapsed = time.perf_counter() - t0
        port.drain()
        n = port.status.samples - base
        syncs = node.syncs
    finally:
        node.stop()
        cbus.shutdown()
        nbus.shutdown()
    expected = elapsed / period
    assert syncs > 2 * expected              # the SYNC rate is well above the heartbeat's ...
    assert expected / 3 <= n <= expected + 2, (n, expected, syncs)   # ... which keeps its own


def test_the_embedded_lockstep_node_beats_in_simulated_time():
    """Every status_period_ms of simulated time, i.e. every round(period x rate) SYNCs, exactly."""
    from hybrid_hil.hil.rig import EmbeddedRig
    sim = SimConfig(node=NodeParams(clock="lockstep", rate_hz=500.0))
    every = round(sim.node.status_period_ms * 1e-3 * sim.node.rate_hz)
    with EmbeddedRig(sim) as rig:
        port = ControllerPort(rig.controller_bus)
        rig.idle()
        port.drain()
        base = port.status.samples
        time.sleep(0.05)                     # idle wall time is no simulated time: no heartbeat
        rig.idle()
        port.drain()
        assert port.status.samples == base
        for tick in range(10 * every):
            port.send_sync(tick)
            rig.idle()
            port.drain()
        assert port.status.samples - base == 10
