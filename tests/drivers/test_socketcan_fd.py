"""The FD bus contract on a real SocketCAN FD interface: vcan1 with MTU 72 (CANFD_MTU), two sockets.

Runs inside ../shared/vcan/run-in-vm; the test sets vcan1's MTU to 72 itself where it may (root in the
VM) and skips, saying why, where there is no vcan1 or its MTU cannot carry FD frames.
"""
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.socketcan

from tests.vcan import require_vcan  # noqa: E402

require_vcan()

import can  # noqa: E402

from hybrid_hil.drivers.contract import load_contract  # noqa: E402
from hybrid_hil.drivers.ports import ControllerPort  # noqa: E402
from hybrid_hil.sim_node.config import SimConfig  # noqa: E402
from hybrid_hil.sim_node.node import SimNode  # noqa: E402

C = load_contract()
DEV = "vcan1"


def _fd_capable() -> bool:
    mtu = Path(f"/sys/class/net/{DEV}/mtu")
    if not mtu.exists():
        return False
    if int(mtu.read_text()) < 72:
        for cmd in (["ip", "link", "set", DEV, "down"], ["ip", "link", "set", DEV, "mtu", "72"],
                    ["ip", "link", "set", DEV, "up"]):
            subprocess.run(cmd, capture_output=True, timeout=10)
    return int(mtu.read_text()) >= 72


def test_the_fd_cycle_over_socketcan_fd():
    if not _fd_capable():
        pytest.skip(f"{DEV} missing or its MTU cannot be set to 72 (CAN FD) here")
    cbus = can.Bus(interface="socketcan", channel=DEV, fd=True)
    nbus = can.Bus(interface="socketcan", channel=DEV, fd=True)
    seen = []
    try:
        node = SimNode(nbus, SimConfig(), heartbeat="sim", fd=True)
        port = ControllerPort(cbus, fd=True, tap=lambda t, msg, rx: seen.append((rx, msg.is_fd, msg.arbitration_id,
                                                                                 len(msg.data))))
        got = 0
        for tick in range(50):
            port.send_sync(tick)
            for _ in range(200):
                node.service(0.01)
                port.drain()
                if port.encoders.has(tick) and port.wrist.has(tick):
                    got += 1
                    break
        assert got == 50
        fd_rx = [s for s in seen if s[0] and s[2] == C["SensorsFD"].frame_id]
        assert len(fd_rx) >= 50 and all(is_fd and n == 20 for _, is_fd, _, n in fd_rx)
        assert all(is_fd for rx, is_fd, *_ in seen if not rx)      # everything we sent went out as FD
        assert port.e2e_counts()["SensorsFD"]["ok"] >= 50 and port.rejected == 0
    finally:
        cbus.shutdown()
        nbus.shutdown()
