"""SocketCAN on vcan0: our frames on the wire as candump sees them, and cansend's frames decoded.

Runs inside ../shared/vcan/run-in-vm (see .ci/run); skipped where there is no vcan0.
"""
import shutil
import subprocess
import time

import pytest

pytestmark = pytest.mark.socketcan

from tests.vcan import require_vcan  # noqa: E402

require_vcan()

import can  # noqa: E402

from hybrid_hil.drivers.contract import load_contract  # noqa: E402
from hybrid_hil.drivers.ports import ControllerPort  # noqa: E402

C = load_contract()


def test_our_frames_appear_in_candump():
    assert shutil.which("candump"), "can-utils missing"
    dump = subprocess.Popen(["candump", "-L", "-n", "3", "vcan0"], stdout=subprocess.PIPE, text=True)
    time.sleep(0.5)
    bus = can.Bus(interface="socketcan", channel="vcan0")
    try:
        port = ControllerPort(bus)
        port.send_sync(123456)
        port.send_command(123456, 1.5, -2.25, True)
        port.send_command(123457, 0.0, 0.0, False)
        out, _ = dump.communicate(timeout=30)
    finally:
        bus.shutdown()
    lines = [line.split()[-1] for line in out.strip().splitlines()]
    assert len(lines) == 3, out
    ids = [int(line.split("#")[0], 16) for line in lines]
    assert ids == [C["Sync"].frame_id, C["ActuatorCommand"].frame_id, C["ActuatorCommand"].frame_id]
    payloads = [bytes.fromhex(line.split("#")[1]) for line in lines]
    assert C["Sync"].unpack(payloads[0]) == (123456,)
    assert C["ActuatorCommand"].unpack(payloads[1]) == (1, 123456 & 1023, 1.5, -2.25)
    assert all(C.by_id[i].crc_ok(p) for i, p in zip(ids, payloads))


def test_cansend_frames_decode():
    bus = can.Bus(interface="socketcan", channel="vcan0")
    try:
        port = ControllerPort(bus)
        enc = C["JointEncoders"].pack(0, 77, 0.31416, 0.654321)
        bad = bytearray(C["JointEncoders"].pack(1, 78, 1.0, 1.0))
        bad[5] ^= 1
        for data in (enc, bytes(bad)):
            subprocess.run(["cansend", "vcan0", f"{C['JointEncoders'].frame_id:03X}#{data.hex().upper()}"],
                           check=True, timeout=30)
        subprocess.run(["cansend", "vcan0", "7FF#DEADBEEF"], check=True, timeout=30)
        deadline = time.monotonic() + 20
        while port.frames_received < 3 and time.monotonic() < deadline:
            port.poll(0.5)
    finally:
        bus.shutdown()
    assert port.encoders.tick == 77
    assert port.encoders.q1 == pytest.approx(0.31416, abs=1e-9)
    assert port.encoders.q2 == pytest.approx(0.654321, abs=1e-9)
    counts = port.e2e_counts()["JointEncoders"]
    assert counts["ok"] == 1 and counts["corrupt"] == 1
    assert port.unknown_frames == 1
