"""The 3-joint node (sim_node/node3.py) as a peer of the host's 3-joint drivers on an in-process FD bus."""
import math
import uuid

import pytest

from hybrid_hil.drivers.arm3_port import ControllerPort3
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import DeviceState, FaultCode, Request
from hybrid_hil.sim_node.config import NodeParams, SimConfig
from hybrid_hil.sim_node.node3 import Rig3, SimNode3


@pytest.fixture
def pair():
    ch = f"n3-{uuid.uuid4().hex[:8]}"
    node_bus, host_bus = InProcessBus(ch), InProcessBus(ch)
    made = []

    def make(rig=Rig3(), **node):
        sim = SimConfig(node=NodeParams(clock="lockstep", rate_hz=1000.0, **node))
        n = SimNode3(node_bus, sim, rig=rig, heartbeat="sim")
        h = ControllerPort3(host_bus)
        made.append(n)
        return n, h
    yield make
    node_bus.shutdown()
    host_bus.shutdown()


def _cycle(node, host, tick, tau=None):
    host.send_sync(tick)
    node.pump()
    host.drain()
    if tau is not None:
        host.send_command(tick, *tau[:2], True, tau[2])
        node.pump()


def test_each_sync_is_answered_with_the_quantized_joints_and_the_gauges(pair):
    rig = Rig3(encoder_resolution=(1e-5, 1e-6, 1e-5))
    node, host = pair(rig)
    for tick in range(3):
        _cycle(node, host, tick)
        assert host.encoders.has(tick) and host.wrist.has(tick)
    q = node.last_outputs.q
    want = tuple(round(v / r) * r for v, r in zip(q, rig.encoder_resolution))
    assert host.joints() == pytest.approx(want, abs=1e-9)
    assert len(host.wrist.counts) == 8 and host.rejected == 0
    assert host.e2e_counts()["SensorsFD3"]["ok"] == 3


def test_the_three_torques_act_and_disable_or_the_watchdog_zeroes_all_three(pair):
    node, host = pair(watchdog_ticks=5)
    host.request(Request.ENABLE)
    node.pump()
    assert node.state == DeviceState.ENABLED
    q3_0 = None
    for tick in range(50):
        _cycle(node, host, tick, tau=(0.0, 0.0, 1.5))      # 1.5 N m on the wrist, beyond its 0.345 N m friction
        if q3_0 is None:
            q3_0 = node.last_outputs.q[2]
    assert node.tau == pytest.approx((0.0, 0.0, 1.5), abs=1e-4)
    assert node.last_outputs.q[2] > q3_0 + 1e-4                # the wrist turned the way it was pushed
    host.request(Request.DISABLE)
    node.pump()
    assert node.state == DeviceState.READY and node.tau == (0.0, 0.0, 0.0)
    # enabled again, then silent: the watchdog latches the fault with every joint at zero
    host.request(Request.ENABLE)
    node.pump()
    _cycle(node, host, 60, tau=(1.0, 2.0, 0.5))
    for tick in range(61, 70):
        _cycle(node, host, tick)
    assert node.state == DeviceState.FAULT and node.fault == FaultCode.WATCHDOG
    assert node.tau == (0.0, 0.0, 0.0)


def test_the_wrist_joint_has_its_limits(pair):
    node, host = pair(Rig3(joint_limits_q3=(-0.002, 0.002)))
    host.request(Request.ENABLE)
    node.pump()
    for tick in range(200):
        _cycle(node, host, tick, tau=(0.0, 0.0, 2.0))
        if node.state == DeviceState.FAULT:
            break
    assert node.fault == FaultCode.JOINT_LIMIT and node.tau == (0.0, 0.0, 0.0)
    assert math.isfinite(node.last_outputs.q[2])
