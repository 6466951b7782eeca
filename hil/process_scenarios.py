"""Process-level fault scenarios: ``hil run`` killed with SIGKILL, interrupted with SIGINT, the node killed.

Shared by the tests (tests/hil/test_process_faults.py) and the fault table (bench/fault_table.py);
each ``scenario_*`` runs the real commands as subprocesses and returns what it measured (a dict).

- the embedded rig: ``hil run`` as a subprocess with its in-process node
  (host, no network): SIGINT -> safe stop and a complete recording; SIGKILL
  -> the recording readable up to at most 0.1 s before the kill;
- the node as its own process: ``hil sim`` and ``hil run`` on python-can's
  ``udp_multicast``, only inside ``../shared/netns/run-in-netns`` (a private
  loopback-only network namespace: nothing can leave the machine).  ``IN_NETNS``
  says whether this process is in such a namespace (``HIL_IN_NETNS=1`` and ``lo``
  the only interface); the scenarios that open udp_multicast refuse otherwise.
  The calling process listens on the group as an observer and timestamps every frame.

Wall-clock runs on a loaded 2-core host stall now and then (tens of ms), so
the limits that are not under test are relaxed (``RELAXED``), and each
scenario's own timeout is the one measured.
"""
from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.ports import DeviceState, FaultCode


def _interfaces() -> set[str]:
    """The network interfaces of this process's own namespace (/proc/net is per namespace; /sys is not)."""
    try:
        with open("/proc/net/dev") as f:
            return {line.split(":", 1)[0].strip() for line in f.readlines()[2:] if ":" in line}
    except OSError:
        return set()


ASKED_NETNS = os.environ.get("HIL_IN_NETNS") == "1"
IN_NETNS = ASKED_NETNS and _interfaces() == {"lo"}
HAVE_MSGPACK = importlib.util.find_spec("msgpack") is not None
HIL = [sys.executable, "-m", "hybrid_hil.hil.cli"]
C = load_contract()
CMD, STATUS, CONTROL = C["ActuatorCommand"], C["DeviceStatus"], C["DeviceControl"]
RELAXED = ["--set", "limits.sensor_timeout_ms=1000", "--set", "limits.status_timeout_ms=3000"]
"""Controller limits that a stall of the loaded host must not trip (not the ones under test)."""
STARTUP_S = 90.0
NETNS = Path(__file__).resolve().parents[1].parent / "shared" / "netns" / "run-in-netns"
"""The private-namespace runner beside the checkout (../shared/netns), where there is one."""


# ------------------------------------------------------------------------------------------
# subprocess helpers
# ------------------------------------------------------------------------------------------
class Proc:
    """A subprocess whose stderr is drained by a thread (so the live status line never blocks it)."""

    def __init__(self, args: list[str], **kw) -> None:
        self.args = args
        self.p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
        self.err = ""
        self.out = ""
        self._lock = threading.Lock()
        self._t_err = threading.Thread(target=self._drain, args=("err", self.p.stderr), daemon=True)
        self._t_out = threading.Thread(target=self._drain, args=("out", self.p.stdout), daemon=True)
        self._t_err.start()
        self._t_out.start()

    def _drain(self, which: str, stream) -> None:
        for chunk in iter(lambda: stream.read(1), ""):
            with self._lock:
                setattr(self, which, getattr(self, which) + chunk)

    def wait_for(self, text: str, timeout: float = STARTUP_S) -> None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            with self._lock:
                if text in self.err or text in self.out:
                    return
            if self.p.poll() is not None:
                break
            time.sleep(0.02)
        self.kill()
        raise AssertionError(f"{' '.join(self.args[2:])}: no {text!r} within {timeout:g} s "
                             f"(rc {self.p.returncode}); stderr: {self.err[-2000:]!r}")

    def finish(self, timeout: float = 60.0) -> int:
        try:
            rc = self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"{' '.join(self.args[2:])}: still running after {timeout:g} s; "
                                 f"stderr: {self.err[-2000:]!r}") from None
        self._t_err.join(5)
        self._t_out.join(5)
        return rc

    def signal(self, sig: int) -> None:
        self.p.send_signal(sig)

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)


def read_recording(path) -> dict:
    from hybrid_hil.logs.reader import read_log
    msgs, reader = read_log(path)
    rep = reader.report
    tx = [m.data for m in msgs.get("can_tx", [])]
    cmds = [CMD.unpack(bytes(d[5])) for d in tx if d[0] == CMD.frame_id]
    controls = [CONTROL.unpack(bytes(d[5])) for d in tx if d[0] == CONTROL.frame_id]
    return {"report": rep, "events": [m.data[2] for m in msgs.get("events", [])], "commands": cmds,
            "controls": controls, "controller": msgs.get("controller", []), "last_time": rep.last_time}


# ------------------------------------------------------------------------------------------
# the embedded rig: hil run as its own process, its node inside it
# ------------------------------------------------------------------------------------------
def scenario_sigint_embedded(tmp: Path) -> dict:
    out = tmp / "sigint.mcap"
    p = Proc(HIL + ["run", "fig7", "--duration", "60", "--out", str(out)])
    p.wait_for("wrist calibrated")
    # mid-run: the recording carries 200 controller states (a loaded host may take seconds for that)
    from hybrid_hil.logs.reader import LogReader
    t_end = time.monotonic() + STARTUP_S
    while time.monotonic() < t_end and p.p.poll() is None:
        if sum(1 for _ in LogReader(out, topics=["controller"])) >= 200:
            break
        time.sleep(0.1)
    t_sig = time.perf_counter()
    p.signal(signal.SIGINT)
    rc = p.finish()
    exit_s = time.perf_counter() - t_sig
    log = read_recording(out)
    return {"rc": rc, "stdout": p.out, "stderr": p.err, "log": log, "exit_s": exit_s}


def scenario_sigkill_embedded(tmp: Path, after_s: float = 1.0) -> dict:
    out = tmp / "sigkill.mcap"
    # wall clock: the recording's stamps are epoch time, comparable with the kill's
    p = Proc(HIL + ["run", "fig7", "--clock", "wall", "--duration", "60", "--out", str(out), "--quiet",
                    "--set", "sim.node.watchdog_ms=1000"] + RELAXED)
    # --quiet prints nothing before the loop: wait for the recording to carry controller states
    t_end = time.monotonic() + STARTUP_S
    from hybrid_hil.logs.reader import LogReader
    while time.monotonic() < t_end and p.p.poll() is None:
        if out.exists() and out.stat().st_size > 200_000:
            if any(True for _ in LogReader(out, topics=["controller"])):
                break
        time.sleep(0.1)
    assert p.p.poll() is None, f"hil run ended before the kill: {p.err[-2000:]}"
    time.sleep(after_s)
    t_kill = time.time_ns()
    p.p.send_signal(signal.SIGKILL)
    rc = p.finish()
    log = read_recording(out)
    return {"rc": rc, "t_kill_ns": t_kill, "log": log, "stderr": p.err,
            "gap_s": (t_kill - log["last_time"]) / 1e9 if log["last_time"] else None}


# ------------------------------------------------------------------------------------------
# the node as its own process (udp_multicast in a private network namespace)
# ------------------------------------------------------------------------------------------
class Observer:
    """Listens on the group from the test process: every sound frame, timestamped on arrival (epoch s)."""

    def __init__(self, group: str) -> None:
        import can
        if not IN_NETNS:
            raise RuntimeError("udp_multicast only inside the private namespace (run-in-netns)")
        self.bus = can.Bus(interface="udp_multicast", channel=group)
        self.frames: list[tuple[float, int, bytes]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            codec = C.by_id.get(msg.arbitration_id)
            data = bytes(msg.data)
            if codec is not None and len(data) == codec.length and codec.crc_ok(data):
                self.frames.append((time.time(), msg.arbitration_id, data))

    def of(self, codec, since: float = 0.0) -> list[tuple[float, tuple]]:
        return [(t, codec.unpack(d)) for t, fid, d in list(self.frames) if fid == codec.frame_id and t >= since]

    def wait(self, pred, timeout: float) -> bool:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if pred():
                return True
            time.sleep(0.005)
        return False

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.bus.shutdown()


def _start_pair(group: str, node_sets: list[str], run_args: list[str], out: Path | None):
    """hil sim and hil run on `group`; returns (node, run, observer) once commands with torque flow."""
    if not IN_NETNS:
        raise RuntimeError("udp_multicast only inside the private namespace (run-in-netns)")
    obs = Observer(group)
    node = Proc(HIL + ["sim", "-i", "udp_multicast", "-c", group, "--clock", "wall", "--rate", "200",
                       "--config", "fig7", "--quiet"] + [a for s in node_sets for a in ("--set", s)])
    assert obs.wait(lambda: obs.of(STATUS), STARTUP_S), f"node never sent a heartbeat: {node.err[-2000:]}"
    run = Proc(HIL + ["run", "fig7", "-i", "udp_multicast", "-c", group, "--rate", "200", "--duration", "60",
                      "--quiet"] + (["--out", str(out)] if out else ["--no-record"]) + RELAXED + run_args)
    ok = obs.wait(lambda: sum(1 for _, c in obs.of(CMD) if c[0] == 1 and c[3] != 0.0) >= 100, STARTUP_S)
    if not ok:
        run.kill()
        node.kill()
        obs.close()
        raise AssertionError(f"the run never got going: run {run.err[-1500:]!r} node {node.err[-1500:]!r}")
    return node, run, obs


def scenario_sigkill_with_node_process(tmp: Path, watchdog_ms: float = 200.0) -> dict:
    group = "239.74.163.21"
    out = tmp / "ext-sigkill.mcap"
    node, run, obs = _start_pair(group, [f"sim.node.watchdog_ms={watchdog_ms}"], [], out)
    try:
        time.sleep(0.5)
        t_kill = time.time()
        run.p.send_signal(signal.SIGKILL)
        run.finish()
        tripped = obs.wait(lambda: any(s[0] == DeviceState.FAULT for _, s in obs.of(STATUS, t_kill)), 5.0)
        time.sleep(0.3)   # the latch: still faulted, no torque comes back
        cmds = obs.of(CMD)
        t_last_cmd = cmds[-1][0]
        fault = [(t, s) for t, s in obs.of(STATUS, t_kill) if s[0] == DeviceState.FAULT]
        later = obs.of(STATUS, fault[0][0] + 0.05) if fault else []
    finally:
        node.signal(signal.SIGINT)
        node.finish(30)
        obs.close()
    log = read_recording(out)
    return {"tripped": tripped, "fault": FaultCode(fault[0][1][1]).name if fault else None,
            "detection_ms": (fault[0][0] - t_last_cmd) * 1e3 if fault else None, "watchdog_ms": watchdog_ms,
            "latched": bool(later) and all(s[0] == DeviceState.FAULT for _, s in later),
            "node_summary": node.err.strip().splitlines()[-1:] if node.err.strip() else [],
            "gap_s": (t_kill * 1e9 - log["last_time"]) / 1e9 if log["last_time"] else None,
            "log": log, "t_kill": t_kill, "t_last_cmd": t_last_cmd}


def scenario_node_killed_process(tmp: Path) -> dict:
    group = "239.74.163.22"
    out = tmp / "ext-nodekill.mcap"
    node, run, obs = _start_pair(group, ["sim.node.watchdog_ms=1000"],
                                 ["--set", "limits.sensor_timeout_ms=100"], out)
    try:
        time.sleep(0.5)
        t_kill = time.time()
        node.p.send_signal(signal.SIGKILL)
        node.finish()
        rc = run.finish(60)
        disable = [t for t, c in obs.of(CONTROL, t_kill) if c[0] == 2]
        zero = [t for t, c in obs.of(CMD, t_kill) if c[0] == 0 and c[2] == 0.0 and c[3] == 0.0]
    finally:
        run.kill()
        obs.close()
    log = read_recording(out)
    return {"rc": rc, "stdout": run.out, "stderr": run.err,
            "detection_ms": (disable[0] - t_kill) * 1e3 if disable else None,
            "zero_command": bool(zero), "log": log, "sensor_timeout_ms": 100.0}


def scenario_sigint_with_node_process(tmp: Path) -> dict:
    group = "239.74.163.23"
    out = tmp / "ext-sigint.mcap"
    node, run, obs = _start_pair(group, ["sim.node.watchdog_ms=1000"], [], out)
    try:
        time.sleep(0.5)
        t_sig = time.time()
        run.signal(signal.SIGINT)
        rc = run.finish(60)
        obs.wait(lambda: any(s[0] == DeviceState.READY for _, s in obs.of(STATUS, t_sig)), 2.0)
        states = [s[0] for _, s in obs.of(STATUS, t_sig)]
        zero = [t for t, c in obs.of(CMD, t_sig) if c[0] == 0 and c[2] == 0.0 and c[3] == 0.0]
    finally:
        node.signal(signal.SIGINT)
        node.finish(30)
        obs.close()
    log = read_recording(out)
    return {"rc": rc, "stdout": run.out, "stderr": run.err, "log": log, "node_states": states,
            "stop_ms": (zero[0] - t_sig) * 1e3 if zero else None}
