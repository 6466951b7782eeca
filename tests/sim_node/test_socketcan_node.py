"""`hil sim` as its own process on SocketCAN vcan0, a controller in this one.

Runs inside ../shared/vcan/run-in-vm (see .ci/run); skipped where there is no vcan0.
The VM emulates its CPU (20-40x slower than the host; importing numba alone takes
~30 s there), so the timeouts are generous and the run is short.  The plant runs
as pure Python in both processes (NUMBA_DISABLE_JIT=1: the same results, and it
saves numba's ~20 s compile in each of them); the node's sensor frames must be
bit-identical to those of an in-process node fed the same SYNCs and commands.
"""
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest

pytestmark = pytest.mark.socketcan

from tests.vcan import require_vcan  # noqa: E402

require_vcan()

os.environ.setdefault("NUMBA_DISABLE_JIT", "1")   # before numba is imported (see the docstring)

import can  # noqa: E402
import numba  # noqa: E402

from hybrid_hil.drivers.arm import jacobian  # noqa: E402
from hybrid_hil.drivers.contract import load_contract  # noqa: E402
from hybrid_hil.drivers.inproc import InProcessBus  # noqa: E402
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, FaultCode, Request  # noqa: E402
from hybrid_hil.sim_node.config import NodeParams, SimConfig  # noqa: E402
from hybrid_hil.sim_node.node import SimNode  # noqa: E402

C = load_contract()
SENSOR_IDS = {C[n].frame_id for n in ("JointEncoders", "GaugesA", "GaugesB")}
RATE = 100.0
CYCLES = 50
STARTUP_S = 600.0      # python + numpy + numba imports in the VM: ~60 s measured, noisy
FRAME_S = 30.0


def torques(plant_outputs, n: int) -> list[tuple[float, float]]:
    """Rest for 5 cycles, then push the hand into the surface with ~10 N (J^T F) and wobble."""
    o = plant_outputs
    j = jacobian(o.q1, o.q2, 0.153)
    out = []
    for k in range(n):
        f = 0.0 if k < 5 else 10.0 + 2.0 * ((k % 7) - 3)
        out.append((round(float(j[0, 0] * f), 3), round(float(j[0, 1] * f), 3)))
    return out


def reference_frames(sim: SimConfig, taus) -> list[tuple[int, bytes]]:
    """The sensor frames an in-process node sends for ENABLE, then SYNC k + command k for each tau."""
    cbus, nbus = InProcessBus("ref-socketcan-node"), InProcessBus("ref-socketcan-node")
    frames = []
    try:
        node = SimNode(nbus, sim)
        port = ControllerPort(cbus, tap=lambda t, m, rx: rx and frames.append((m.arbitration_id, bytes(m.data))))
        port.request(Request.ENABLE)
        node.pump()
        for k, tau in enumerate(taus):
            port.send_sync(k)
            node.pump()
            port.drain()
            port.send_command(k, tau[0], tau[1], True)
            node.pump()
        port.drain()
    finally:
        cbus.shutdown()
        nbus.shutdown()
    return [f for f in frames if f[0] in SENSOR_IDS]


def _lines(stream, q: "queue.Queue[str]") -> None:
    for line in stream:
        q.put(line)
    q.put("")


def _wait_line(q: "queue.Queue[str]", needle: str, timeout: float, seen: list[str]) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            line = q.get(timeout=max(0.1, end - time.monotonic()))
        except queue.Empty:
            break
        seen.append(line)
        if needle in line:
            return True
        if line == "":
            return False
    return False


def test_hil_sim_process_on_vcan0_answers_a_controller_and_exits_0_on_sigint():
    sim = SimConfig(node=NodeParams(rate_hz=RATE))
    probe = SimNode(InProcessBus("probe-socketcan-node"), sim)
    taus = torques(probe.plant.outputs(), CYCLES)
    probe.port.bus.shutdown()
    expected = reference_frames(sim, taus)

    bus = can.Bus(interface="socketcan", channel="vcan0")      # open first: nothing the node sends is missed
    frames: list[tuple[int, bytes]] = []
    port = ControllerPort(bus, tap=lambda t, m, rx: rx and frames.append((m.arbitration_id, bytes(m.data))))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if numba.config.DISABLE_JIT else "0", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "hybrid_hil.hil.cli", "sim", "-i", "socketcan", "-c", "vcan0",
                             "--clock", "lockstep", "--rate", f"{RATE:g}"],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    lines: "queue.Queue[str]" = queue.Queue()
    seen: list[str] = []
    threading.Thread(target=_lines, args=(proc.stderr, lines), daemon=True).start()
    try:
        assert _wait_line(lines, "node up", STARTUP_S, seen), "".join(seen)
        assert "lockstep clock at 100 Hz" in seen[-1]
        st = port.status
        port.request(Request.ENABLE)
        end = time.monotonic() + FRAME_S
        while st.state != DeviceState.ENABLED and time.monotonic() < end:
            port.poll(0.1)
        assert st.state == DeviceState.ENABLED, f"no ENABLED status: {st.state!r}"

        for k, tau in enumerate(taus):
            port.send_sync(k)
            assert port.wait_for_tick(k, time.perf_counter() + FRAME_S), f"tick {k}: no answer"
            assert 0.5 < port.encoders.q2 < 1.0 and abs(port.encoders.q1) < 1.0
            port.send_command(k, tau[0], tau[1], True)
        # the heartbeat follows each SYNC at 100 Hz; let the last ones in
        end = time.monotonic() + FRAME_S
        while st.tick != CYCLES - 1 and time.monotonic() < end:
            port.poll(0.1)
        assert st.state == DeviceState.ENABLED and st.fault == FaultCode.NONE and st.e2e_errors == 0
        got = [f for f in frames if f[0] in SENSOR_IDS]
        assert len(got) == 3 * CYCLES
        assert got == expected                     # lockstep: bit-identical to the in-process node
        assert port.e2e_errors() == 0 and all(d["lost"] == 0 for d in port.e2e_counts().values())

        # the controller goes quiet but keeps SYNCing: the watchdog (20 SYNCs) latches a fault
        for k in range(CYCLES, CYCLES + 21):
            port.send_sync(k)
            assert port.wait_for_tick(k, time.perf_counter() + FRAME_S)
        end = time.monotonic() + FRAME_S
        while st.state != DeviceState.FAULT and time.monotonic() < end:
            port.poll(0.1)
        assert st.state == DeviceState.FAULT and st.fault == FaultCode.WATCHDOG and st.watchdog_trips == 1

        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 0, "".join(seen)
        assert _wait_line(lines, "stopped", 10, seen), "".join(seen)
        assert "SIGINT received" in seen[-1] and f"{CYCLES + 21} SYNCs" in seen[-1], seen[-1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        bus.shutdown()
