"""CiA 402 over SocketCAN vcan0: `hil sim --device cia402` and `hil run --device cia402` as two processes.

Runs inside ../shared/vcan/run-in-vm (see .ci/run); skipped where there is no vcan0.  candump
records the bus; the traffic must hold what CiA 301/402 specify for this set-up: NMT commands,
SDO requests and responses, SYNC, the synchronous PDOs, the event-driven control/status words
and every node's heartbeat.  The VM emulates its CPU (20-40x slower), so the servo rate is 50 Hz
and the safety timeouts are widened for the run (the monitors themselves are tested on the host).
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

STARTUP_S = 600.0


def _lines(stream, q):
    for line in stream:
        q.put(line)
    q.put("")


def _ids(path) -> dict[int, list[bytes]]:
    ids: dict[int, list[bytes]] = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) < 3 or "#" not in parts[2]:
            continue
        cob, _, data = parts[2].partition("#")
        ids.setdefault(int(cob, 16), []).append(bytes.fromhex(data))
    return ids


def test_cia402_host_and_simulated_drives_as_two_processes_on_vcan0(tmp_path):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONUNBUFFERED="1")
    dump = open(tmp_path / "candump.log", "w")
    candump = subprocess.Popen(["candump", "-L", "vcan0"], stdout=dump, stderr=subprocess.DEVNULL)
    # --config fig7: the drives start where fig7's trajectory does (a device elsewhere is refused at enable)
    sim = subprocess.Popen([sys.executable, "-m", "hybrid_hil.hil.cli", "sim", "--device", "cia402", "-i", "socketcan",
                            "-c", "vcan0", "--clock", "lockstep", "--rate", "50", "--config", "fig7"],
                           stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    lines: "queue.Queue[str]" = queue.Queue()
    seen: list[str] = []
    threading.Thread(target=_lines, args=(sim.stderr, lines), daemon=True).start()
    try:
        end = time.monotonic() + STARTUP_S
        while time.monotonic() < end:
            line = lines.get(timeout=STARTUP_S)
            seen.append(line)
            if "node up" in line or line == "":
                break
        assert "node up" in seen[-1], "".join(seen)
        run = subprocess.run(
            [sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig7", "--device", "cia402", "-i", "socketcan",
             "-c", "vcan0", "--rate", "50", "--duration", "0.4", "--no-record", "--json",
             "--set", "settle_s=0.2", "--set", "limits.sensor_timeout_ms=2000",
             "--set", "limits.status_timeout_ms=4000", "--set", "cia402.consumer_timeout_ms=5000",
             "--set", "cia402.sdo_timeout_s=5"],
            capture_output=True, text=True, env=env, timeout=STARTUP_S)
        assert run.returncode == 0, run.stderr[-2000:] + run.stdout[-2000:]
        assert '"status": "completed"' in run.stdout
        # the emulated node integrates its plant in pure Python (~0.1 s a SYNC here): let it answer
        # every SYNC it was sent before it is stopped
        end = time.monotonic() + 300
        while time.monotonic() < end:
            dump.flush()
            ids = _ids(tmp_path / "candump.log")
            if len(ids.get(0x181, ())) >= len(ids.get(0x080, ())) > 0:
                break
            time.sleep(1.0)
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=120)
        except subprocess.TimeoutExpired:
            sim.kill()
        time.sleep(0.5)
        candump.terminate()
        candump.wait(timeout=30)
        dump.close()
    ids = _ids(tmp_path / "candump.log")
    assert bytes((0x80, 0)) in ids[0x000] and bytes((0x01, 0)) in ids[0x000]        # NMT pre-op, start
    assert all(len(d) == 8 for d in ids[0x601] + ids[0x581])                          # SDO, expedited
    assert any(d[0] == 0x2F and d[1:3] == bytes((0x60, 0x60)) and d[4] == 10 for d in ids[0x601])  # 0x6060 = 10
    n_sync = len(ids[0x080])
    assert n_sync >= 30 and all(d == b"" for d in ids[0x080])
    for cob, size in ((0x181, 4), (0x182, 4), (0x183, 8), (0x283, 8), (0x201, 2), (0x202, 2)):
        assert len(ids[cob]) >= n_sync - 1 and all(len(d) == size for d in ids[cob]), hex(cob)
    assert ids[0x301] and ids[0x281]                                                  # controlword, statusword
    assert any(int.from_bytes(d, "little") & 0x6F == 0x27 for d in ids[0x281])        # operation enabled
    for node in (0x701, 0x702, 0x703, 0x77F):
        assert ids[node], hex(node)
    assert bytes((0x05,)) in ids[0x701]                                               # heartbeat OPERATIONAL
