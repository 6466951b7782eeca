"""The simulated rig as CANopen nodes, driven by the host's CiA 402 drivers over a bus.

The host configures the nodes over SDO and walks the drives' power state machine by controlword;
everything the host learns comes back by PDO, EMCY and heartbeat frames.
"""
import json
import time
import uuid

import pytest

from hybrid_hil.drivers.calibration import nominal_calibration
from hybrid_hil.drivers.cia402 import Cia402Config, Cia402Error, Controlword, PowerState
from hybrid_hil.drivers.cia402_port import Cia402ControllerPort
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import DeviceState, FaultCode
from hybrid_hil.hil import cli
from hybrid_hil.sim_node.cia402 import Cia402SimRig
from hybrid_hil.sim_node.config import SimConfig

S = PowerState
PERIOD = 1e-3


@pytest.fixture()
def rig_and_port():
    channel = f"t-cia402-{uuid.uuid4().hex}"
    host_bus, node_bus = InProcessBus(channel), InProcessBus(channel)
    frames = []
    rig = Cia402SimRig(node_bus, SimConfig(), Cia402Config()).start()
    port = Cia402ControllerPort(host_bus, Cia402Config(), PERIOD, calibration=nominal_calibration(),
                                tap=lambda t, m, rx: frames.append((m.arbitration_id, bytes(m.data))))
    port.frames = frames
    yield rig, port
    rig.close()
    host_bus.shutdown()
    node_bus.shutdown()


def cycles(port, n, start=0, enable=False):
    for k in range(start, start + n):
        port.send_sync(k)
        assert port.wait_for_tick(k, time.perf_counter() + 2.0), f"tick {k}: no TPDOs"
        port.send_command(k, 0.0, 0.0, enable)
        time.sleep(0.001)
    return start + n


def send_word(port, word):
    for i in range(len(port.config.drives)):
        cob, codec = port._control_out[i]
        port.send_raw(cob, codec.pack(int(word)))


def wait_states(port, state, k):
    end = time.monotonic() + 2.0
    while not all(s == state for s in port.drive_state) and time.monotonic() < end:
        k = cycles(port, 1, k)
    assert all(s == state for s in port.drive_state), port.drive_state
    return k


def test_configure_over_sdo_then_every_state_machine_transition_on_the_bus(rig_and_port):
    rig, port = rig_and_port
    port.configure()
    ids = {fid for fid, _ in port.frames}
    assert {0x000, 0x601, 0x581, 0x602, 0x582, 0x603, 0x583} <= ids                 # NMT, SDO both ways
    assert all(d.node.sdo[0x6061].raw == 10 for d in rig.drives)                       # CST displayed
    assert all(d.node.sdo[0x60C2][1].raw == 1 and d.node.sdo[0x60C2][2].raw == -3 for d in rig.drives)
    assert rig.drives[1].node.sdo[0x1016][1].raw == (0x7F << 16) | 100
    assert all(n.nmt.state == "OPERATIONAL" for n in rig.nodes)
    assert port.drive_state == [S.SWITCHED_ON, S.SWITCHED_ON]                         # ready, no torque
    k = cycles(port, 3)
    assert {0x080, 0x181, 0x182, 0x183, 0x283, 0x201, 0x202} <= {fid for fid, _ in port.frames}
    assert port.encoders.q2 > 0.5 and port.wrist.samples >= 3
    for word, state in ((Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),      # 4
                        (Controlword.DISABLE_OPERATION, S.SWITCHED_ON),            # 5
                        (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),              # 6
                        (Controlword.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),       # 7
                        (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),              # 2
                        (Controlword.SWITCH_ON, S.SWITCHED_ON),                    # 3
                        (Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),       # 4
                        (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),              # 8
                        (Controlword.SWITCH_ON, S.SWITCHED_ON),
                        (Controlword.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),       # 10
                        (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
                        (Controlword.SWITCH_ON, S.SWITCHED_ON),
                        (Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),
                        (Controlword.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED)):      # 9
        send_word(port, word)
        k = wait_states(port, state, k)
        if state == S.OPERATION_ENABLED:
            assert rig.native.state == DeviceState.ENABLED and port.status.state == DeviceState.ENABLED
        else:
            assert rig.native.state == DeviceState.READY
    # quick stop (11) from Operation Enabled: the drive stops, then Switch On Disabled (0x605A = 2)
    for word in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
        send_word(port, word)
        k = cycles(port, 2, k)
    assert port.drive_state == [S.OPERATION_ENABLED] * 2
    send_word(port, Controlword.QUICK_STOP)
    k = wait_states(port, S.SWITCH_ON_DISABLED, k)
    assert rig.native.state == DeviceState.READY and rig.native.tau == (0.0, 0.0)
    # a device fault: every drive to Fault with an EMCY; fault reset (15) lifts it
    for word in (Controlword.SHUTDOWN, Controlword.SWITCH_ON, Controlword.ENABLE_OPERATION):
        send_word(port, word)
        k = cycles(port, 2, k)
    rig.native._enter_fault(FaultCode.OVERFORCE)
    k = wait_states(port, S.FAULT, k)
    assert port.status.state == DeviceState.FAULT and "EMCY 0x5000" in port.status.detail
    assert {0x081, 0x082} <= {fid for fid, _ in port.frames}
    send_word(port, Controlword.FAULT_RESET)
    k = wait_states(port, S.SWITCH_ON_DISABLED, k)
    assert rig.native.state == DeviceState.READY


def test_a_drive_without_cst_or_a_refused_mode_is_one_line_naming_the_object(rig_and_port):
    rig, port = rig_and_port
    rig.drives[0].node.set_data(0x6502, 0, bytes(4))
    with pytest.raises(Cia402Error, match=r"drive node 1: 0x6502 supported drive modes .* lacks cyclic synchronous"):
        port.configure()
    rig.drives[0].node.set_data(0x6502, 0, (1 << 9).to_bytes(4, "little"))
    port.configure()
    with pytest.raises(Cia402Error, match=r"node 1: SDO write of 0x6060 \(modes of operation\) refused"):
        port.sdo_write(1, 0x6060, None, 8)          # cyclic synchronous position: not on this drive
    assert port.sdo_read(1, 0x6061) == 10


def run_fig7(monkeypatch, capsys, inject=None, at=350, duration=0.3, sets=()):
    # at: SYNCs since the nodes came up: the run's tare takes the first 200, the loop enables just after
    if inject is not None:
        original = Cia402SimRig._on_sync

        def on_sync(self, data, t):
            if self.syncs == at:
                inject(self)
            original(self, data, t)
        monkeypatch.setattr(Cia402SimRig, "_on_sync", on_sync)
    rc = cli.main(["run", "fig7", "--device", "cia402", "--duration", str(duration), "--no-record", "--json",
                   "--set", "settle_s=0.2", *(a for s in sets for a in ("--set", s))])
    return rc, json.loads(capsys.readouterr().out)


def test_fig7_over_cia402_completes(monkeypatch, capsys):
    rc, out = run_fig7(monkeypatch, capsys)
    assert rc == 0 and out["status"] == "completed" and out["cycles"] == 500


def _stop_heartbeats(rig):
    rig._heartbeats = lambda: None


def _stop_pdos(rig):
    rig._pdo = None


def _drive_leaves_operation_enabled(rig):
    rig.drives[1].state = S.SWITCH_ON_DISABLED
    rig.drives[1].status_dirty = True


def _device_fault(rig):
    rig.native._enter_fault(FaultCode.JOINT_LIMIT)


@pytest.mark.parametrize("inject, reason", [
    (_device_fault, "device fault: internal"),                       # EMCY + statusword Fault
    (_drive_leaves_operation_enabled, "device fault: internal"),
    (_stop_heartbeats, "device heartbeat missing"),
    (_stop_pdos, "sensor frames missing"),
])
def test_each_cia402_fault_is_a_safe_stop(monkeypatch, capsys, inject, reason):
    # the CANopen nodes serve the bus from their own thread, so in lockstep every SYNC without its
    # TPDOs costs the loop its whole frame wait (0.5 s): a 4-tick sensor timeout (default 20) trips
    # the same monitor in 2 s of waiting rather than 10
    sets = ("limits.sensor_timeout_ms=4",) if inject is _stop_pdos else ()
    rc, out = run_fig7(monkeypatch, capsys, inject, sets=sets)
    assert rc != 0 and out["status"].startswith(f"safe_stop: {reason}"), out["status"]
    assert out["cycles"] < 500


def test_a_silent_host_trips_the_drives_consumer_heartbeat(monkeypatch, capsys):
    sent = Cia402ControllerPort.send_raw
    syncs = [0]

    def no_host_heartbeat(self, fid, data):
        syncs[0] += fid == 0x080
        if fid == 0x700 + self.config.host_node_id and syncs[0] > 350:
            return True
        return sent(self, fid, data)
    monkeypatch.setattr(Cia402ControllerPort, "send_raw", no_host_heartbeat)
    rc, out = run_fig7(monkeypatch, capsys)
    assert rc != 0 and out["status"] == "safe_stop: device fault: watchdog", out["status"]
