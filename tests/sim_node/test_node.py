"""The simulated device node as a peer on a python-can bus, seen from the controller's drivers.

Everything the controller side checks comes through frames (drivers.ports.ControllerPort
on an InProcessBus pair); the node's plant truth and a twin of its wrist model say
what the frames must carry.  Lockstep runs are driven cooperatively (node.pump()),
so they are deterministic; the wall clock is tested with a fake clock (exact) and
once with the real one and a background thread.
"""
import dataclasses
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid

import numpy as np
import pytest

from hybrid_hil.drivers.arm import jacobian
from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.loadsets import default_load_set
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, EStopReason, EventKind, FaultCode, Request
from hybrid_hil.hil.cli import main as hil_main
from hybrid_hil.drivers.config import ConfigError
from hybrid_hil.hil.sim import load_sim_config
from hybrid_hil.sim_node.config import FaultKnobs, FixtureParams, NodeParams, SimConfig
from hybrid_hil.sim_node.encoders import quantize
from hybrid_hil.sim_node.node import SimNode
from hybrid_hil.sim_node.plant import ArmPlant
from hybrid_hil.sim_node.wrist import WristSensor

C = load_contract()
SENSOR_IDS = {C[n].frame_id for n in ("JointEncoders", "GaugesA", "GaugesB")}


def sim_with(**parts) -> SimConfig:
    return dataclasses.replace(SimConfig(), **parts)


class Bench:
    """A controller (ControllerPort) and a SimNode on one in-process channel, driven in lockstep."""

    def __init__(self, sim: SimConfig = SimConfig(), clock=None) -> None:
        channel = f"test-node-{uuid.uuid4().hex}"
        self.cbus = InProcessBus(channel)
        self.nbus = InProcessBus(channel)
        self.truth = []          # (t, PlantOutputs, tau) per SYNC, from the node's truth hook
        self.rx = []             # (id, data) of every frame the controller received
        kw = {"heartbeat": "sim"} if clock is None else {"clock": clock}   # pumped: heartbeat in simulated time
        self.node = SimNode(self.nbus, sim, truth=lambda t, out, tau, node: self.truth.append((t, out, tau)), **kw)
        self.port = ControllerPort(self.cbus, tap=self._tap)
        self.tick = 0

    def _tap(self, t, msg, is_rx):
        if is_rx:
            self.rx.append((msg.arbitration_id, bytes(msg.data)))

    def settle(self) -> None:
        while self.node.pump() + self.port.drain():
            pass

    def sync(self) -> bool:
        """SYNC this tick; True when its encoder and gauge frames are in."""
        self.port.send_sync(self.tick)
        self.settle()
        got = self.port.encoders.has(self.tick) and self.port.wrist.has(self.tick)
        self.tick += 1
        return got

    def command(self, tau=(0.0, 0.0), enable=True) -> None:
        self.port.send_command(self.tick - 1, tau[0], tau[1], enable)
        self.settle()

    def cycle(self, tau=(0.0, 0.0), enable=True) -> bool:
        got = self.sync()
        self.command(tau, enable)
        return got

    def request(self, request: Request) -> None:
        self.port.request(request)
        self.settle()

    def close(self) -> None:
        self.node.stop()
        self.cbus.shutdown()
        self.nbus.shutdown()


@pytest.fixture
def bench():
    made = []

    def make(sim: SimConfig = SimConfig(), clock=None) -> Bench:
        b = Bench(sim, clock)
        made.append(b)
        return b
    yield make
    for b in made:
        b.close()


def push_torque(node: SimNode, fx: float) -> tuple[float, float]:
    """J^T (fx, 0): joint forces pushing the hand into the surface (+X) with fx N."""
    out = node.plant.outputs()
    j = jacobian(out.q1, out.q2, node.config.plant.geometry.link_offset)
    return float(j[0, 0] * fx), float(j[0, 1] * fx)


# ------------------------------------------------------------------------------------- the answers
def test_each_sync_is_answered_with_that_ticks_encoders_and_gauges(bench):
    b = bench()
    twin = WristSensor(b.node.config.wrist)     # same seed: the same noise stream as the node's wrist
    C_true, no_load = twin.true_calibration(), twin.true_no_load_counts()
    b.request(Request.ENABLE)
    tau = push_torque(b.node, 12.0)
    forces = []
    for k in range(150):
        assert b.cycle(tau if k >= 5 else (0.0, 0.0))
        _, out, _ = b.truth[-1]
        enc, wrist = b.port.encoders, b.port.wrist
        assert enc.tick == k & 1023 and wrist.tick == k & 15
        q1, q2 = quantize(out.q1, out.q2)
        assert enc.q1 == pytest.approx(q1, abs=1e-9) and enc.q2 == pytest.approx(q2, abs=1e-9)
        assert abs(enc.q1 - out.q1) <= 0.5e-5 + 1e-12 and abs(enc.q2 - out.q2) <= 0.5e-6 + 1e-12
        assert wrist.counts == twin.counts_from_planar(out.wrist_force_Hx, out.wrist_force_Hy)
        # through the wrist's true calibration the counts say the plant's sensed force (noise ~0.2 N)
        est = C_true @ (np.asarray(wrist.counts, float) - no_load)
        assert est[0] == pytest.approx(out.wrist_force_Hx, abs=1.0)
        assert est[1] == pytest.approx(out.wrist_force_Hy, abs=1.0)
        forces.append(out.wrist_force_Hx)
    assert abs(forces[0]) < 0.5          # starts just touching
    assert max(forces[-50:]) > 3.0       # and then pushes: the check above saw real loads
    assert b.port.e2e_errors() == 0 and b.port.unknown_frames == 0


def test_plant_time_advances_one_period_per_sync_in_lockstep(bench):
    b = bench(sim_with(node=NodeParams(rate_hz=250.0)))
    for _ in range(10):
        b.sync()
    assert [round(t * 250) for t, _, _ in b.truth] == list(range(1, 11))


# ------------------------------------------------------------------------------------- state machine
def test_state_machine_boot_ready_enabled_fault_ready(bench):
    b = bench()
    st = b.port.status
    assert st.state == DeviceState.BOOT and st.samples == 0     # nothing heard yet
    assert b.node.state == DeviceState.READY
    for _ in range(10):                                          # heartbeat every 10 ms at 1 kHz
        b.cycle((1.0, 5.0))
    assert st.samples >= 1 and st.state == DeviceState.READY and st.fault == FaultCode.NONE
    assert b.node.commands_applied == 0 and b.node.tau == (0.0, 0.0)   # READY ignores commands
    b.request(Request.ENABLE)
    assert st.state == DeviceState.ENABLED
    b.cycle((1.0, 5.0))
    b.sync()
    assert b.truth[-1][2] == (1.0, 5.0)                          # enabled: the command acts
    b.request(Request.DISABLE)
    assert st.state == DeviceState.READY and b.node.tau == (0.0, 0.0)
    b.request(Request.ENABLE)
    b.port.send_estop(EStopReason.OPERATOR)
    b.settle()
    assert st.state == DeviceState.FAULT and st.fault == FaultCode.ESTOP
    b.request(Request.CLEAR_FAULT)
    assert st.state == DeviceState.READY and st.fault == FaultCode.NONE


def test_lockstep_watchdog_latches_until_clear_fault_then_enable(bench):
    b = bench(sim_with(node=NodeParams(watchdog_ticks=5)))
    st = b.port.status
    b.request(Request.ENABLE)
    tau = (0.5, 6.0)
    for _ in range(3):
        b.cycle(tau)
    for _ in range(5):                       # five SYNCs without a command: still within the watchdog
        b.sync()
        assert b.node.state == DeviceState.ENABLED and b.node.tau == tau
    b.sync()                                 # the sixth: tripped
    assert st.state == DeviceState.FAULT and st.fault == FaultCode.WATCHDOG and st.watchdog_trips == 1
    assert b.node.tau == (0.0, 0.0)
    b.sync()
    assert b.truth[-1][2] == (0.0, 0.0)      # the physics runs with zero torque now
    for _ in range(5):                       # good commands do not clear it
        b.cycle(tau)
        assert b.node.tau == (0.0, 0.0) and st.state == DeviceState.FAULT
    b.request(Request.ENABLE)                # nor does ENABLE alone
    assert st.state == DeviceState.FAULT and st.fault == FaultCode.WATCHDOG
    b.request(Request.CLEAR_FAULT)
    assert st.state == DeviceState.READY and st.fault == FaultCode.NONE and st.watchdog_trips == 1
    b.cycle(tau)
    assert b.node.tau == (0.0, 0.0)          # READY: still no torque
    b.request(Request.ENABLE)
    b.cycle(tau)
    assert st.state == DeviceState.ENABLED and b.node.tau == tau


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_wall_watchdog_trips_on_a_silent_controller_and_the_torque_stops_at_its_deadline(bench, monkeypatch):
    clock = FakeClock(1.0)
    # the node judges frames by their bus timestamps (epoch): put the bus on the fake clock too
    monkeypatch.setattr(time, "time", lambda: 1.7e9 + clock.t)
    sim = sim_with(node=NodeParams(clock="wall", watchdog_ms=30.0))
    b = bench(sim, clock)
    st = b.port.status
    tau = (0.0, 10.0)
    b.request(Request.ENABLE)
    clock.t = 1.001
    b.sync()                                  # the physics clock starts at the first SYNC
    clock.t = 1.002
    b.command(tau)
    clock.t = 1.010
    b.sync()
    clock.t = 1.011
    b.command(tau)                            # the last command
    clock.t = 1.040
    b.node.service(0.0)
    assert b.node.state == DeviceState.ENABLED                    # 29 ms: not yet
    clock.t = 1.5                             # silence: no SYNC, no command
    b.node.service(0.0)
    b.settle()
    assert st.state == DeviceState.FAULT and st.fault == FaultCode.WATCHDOG and st.watchdog_trips == 1
    assert b.node.tau == (0.0, 0.0)
    # the command's torque acted until the deadline (1.011 + 0.030 s) and not a step longer
    ref = ArmPlant(sim.plant, sim.surface)
    ref.place_touching(0.30)
    for n, u in ((48, (0.0, 0.0)), (1920 - 48, tau), (round(0.499 * 48000) - 1920, (0.0, 0.0))):
        ref.advance(u, n / 48000)
    assert b.node.plant.state == ref.state
    clock.t = 1.6
    b.cycle(tau)                              # a later good command: still latched
    assert b.node.tau == (0.0, 0.0) and st.state == DeviceState.FAULT


def test_wall_node_waits_for_frames_no_longer_than_its_watchdog_deadline(bench, monkeypatch):
    """A silent controller trips the watchdog on its deadline, not a poll timeout later: service()
    shortens its wait to the deadline (the wall-clock test in tests/hil/test_faults.py sees the same,
    plus the OS's scheduling)."""
    clock = FakeClock(1.0)
    monkeypatch.setattr(time, "time", lambda: 1.7e9 + clock.t)
    # (the heartbeat's own wake-ups far apart, so that only the watchdog shortens the wait)
    sim = sim_with(node=NodeParams(clock="wall", watchdog_ms=30.0, status_period_ms=1000.0))
    b = bench(sim, clock)
    b.request(Request.ENABLE)
    clock.t = 1.001
    b.sync()
    clock.t = 1.002
    b.command((0.0, 10.0))                   # the last command: deadline 1.032
    assert b.node.state == DeviceState.ENABLED
    waits = []
    poll = b.node.port.poll
    monkeypatch.setattr(b.node.port, "poll", lambda timeout: waits.append(timeout) or poll(0.0))
    clock.t = 1.020
    b.node.service(0.005)                    # the deadline further than the poll timeout: the timeout
    clock.t = 1.030
    b.node.service(0.005)                    # 2 ms to the deadline: waits 2 ms, not 5
    assert waits[0] == pytest.approx(0.005) and waits[1] == pytest.approx(0.002, abs=1e-6)   # (epoch floats: ~0.2 us)
    clock.t = 1.0321                         # woken just past it: the watchdog trips on this call
    b.node.service(0.005)
    assert b.node.state == DeviceState.FAULT and b.node.fault == FaultCode.WATCHDOG


def test_wall_watchdog_with_a_real_clock_and_a_node_thread(bench):
    sim = sim_with(node=NodeParams(clock="wall", watchdog_ms=150.0))
    b = bench(sim)
    port, st = b.port, b.port.status
    b.node.start()
    try:
        port.request(Request.ENABLE)
        deadline = time.perf_counter() + 5.0
        while st.state != DeviceState.ENABLED and time.perf_counter() < deadline:
            port.poll(0.01)
        assert st.state == DeviceState.ENABLED
        for tick in range(40):                # SYNCs and commands every 2 ms
            port.send_sync(tick)
            port.wait_for_tick(tick, time.perf_counter() + 0.05)
            port.send_command(tick, 0.0, 2.0, True)
            time.sleep(0.002)
        port.drain()
        assert st.state == DeviceState.ENABLED and st.watchdog_trips == 0
        t_last = time.perf_counter()
        while st.state != DeviceState.FAULT and time.perf_counter() < t_last + 5.0:
            port.poll(0.01)
        t_fault = time.perf_counter()
    finally:
        b.node.stop()
    assert st.state == DeviceState.FAULT and st.fault == FaultCode.WATCHDOG
    assert t_fault - t_last >= 0.150 * 0.95    # never before its time
    assert b.node.tau == (0.0, 0.0)


def test_emergency_stop_from_the_controller_latches(bench):
    b = bench()
    st = b.port.status
    b.request(Request.ENABLE)
    b.cycle((0.5, 3.0))
    b.port.send_estop(EStopReason.OPERATOR)
    b.settle()
    assert st.state == DeviceState.FAULT and st.fault == FaultCode.ESTOP and b.node.estops_received == 1
    assert b.node.tau == (0.0, 0.0)
    b.port.send_estop(EStopReason.OPERATOR, active=False)   # releasing the button does not re-arm it
    b.request(Request.ENABLE)
    for _ in range(5):
        b.cycle((0.5, 3.0))
    assert st.state == DeviceState.FAULT and b.node.tau == (0.0, 0.0)
    b.request(Request.CLEAR_FAULT)
    b.request(Request.ENABLE)
    b.cycle((0.5, 3.0))
    assert st.state == DeviceState.ENABLED and b.node.tau == (0.5, 3.0)


def test_overforce_faults_and_the_device_sends_an_emergency_stop(bench):
    b = bench(sim_with(node=NodeParams(force_limit=4.0)))
    b.request(Request.ENABLE)
    tau = push_torque(b.node, 20.0)
    for _ in range(100):
        b.cycle(tau)
        if b.port.status.state == DeviceState.FAULT:
            break
    assert b.port.status.fault == FaultCode.OVERFORCE
    assert b.port.status.estop and b.port.status.estop_reason == EStopReason.SAFETY_MONITOR
    assert any(e.kind == EventKind.ESTOP for e in b.port.events)


def test_rejected_commands_in_a_row_fault_the_node(bench):
    b = bench(sim_with(node=NodeParams(max_e2e_errors=3)))
    b.request(Request.ENABLE)
    codec = C["ActuatorCommand"]
    for k in range(4):
        b.sync()
        data = bytearray(codec.pack(k, 1, b.tick - 1, 1.0, 1.0))
        data[0] ^= 0xFF
        b.port.send_raw(codec.frame_id, bytes(data))
        b.settle()
    b.sync()
    assert b.port.status.state == DeviceState.FAULT and b.port.status.fault == FaultCode.E2E_ERRORS
    assert b.port.status.e2e_errors == 4


# ------------------------------------------------------------------------------------- ZOH
def test_the_applied_torque_is_the_last_valid_command(bench):
    b = bench()
    b.request(Request.ENABLE)
    codec = C["ActuatorCommand"]
    applied = []

    def step():
        b.sync()
        applied.append(b.truth[-1][2])

    b.command((0.2, 7.0))
    step()
    # a corrupt command, a wrong-length one and a repeated counter: none of them is used
    bad = bytearray(codec.pack(9, 1, b.tick - 1, -3.0, -3.0))
    bad[0] ^= 1
    b.port.send_raw(codec.frame_id, bytes(bad))
    b.port.send_raw(codec.frame_id, codec.pack(10, 1, b.tick - 1, -3.0, -3.0)[:7])
    b.settle()
    step()
    last_counter = b.port._counters["ActuatorCommand"].value
    b.port.send_raw(codec.frame_id, codec.pack(last_counter, 1, b.tick - 1, -4.0, -4.0))
    b.settle()
    step()
    step()                                                # no command at all: held
    b.command((0.1, 5.0))
    step()
    b.port.send("ActuatorCommand", 0, b.tick - 1, 9.0, 9.0)   # Enable=0 is zero torque, whatever it carries
    b.settle()
    step()
    assert applied == [(0.2, 7.0)] * 4 + [(0.1, 5.0), (0.0, 0.0)]
    # and the plant integrated exactly those held torques
    ref = ArmPlant()
    ref.place_touching(0.30)
    for u in applied:
        ref.advance(u, 1e-3)
    assert b.node.plant.state == ref.state


# ------------------------------------------------------------------------------------- determinism
def _scripted_run(sim: SimConfig, n: int = 200) -> tuple[list, tuple]:
    b = Bench(sim)
    try:
        b.request(Request.ENABLE)
        for k in range(n):
            b.cycle((0.3 * math.sin(k / 10.0), 8.0 + 2.0 * math.cos(k / 7.0)))
        return b.rx, b.node.plant.state
    finally:
        b.close()


def test_lockstep_runs_are_bit_identical_for_the_same_seed_and_config():
    sim = sim_with(faults=FaultKnobs(seed=7, drop_rate=0.02, duplicate_rate=0.03, corrupt_crc_rate=0.02))
    a_frames, a_state = _scripted_run(sim)
    b_frames, b_state = _scripted_run(sim)
    assert len(a_frames) > 600
    assert a_frames == b_frames and a_state == b_state
    other = dataclasses.replace(sim, wrist=dataclasses.replace(sim.wrist, seed=1))
    c_frames, _ = _scripted_run(other)
    assert c_frames != a_frames          # the seed does reach the frames


# ------------------------------------------------------------------------------------- the fixture
def test_fixture_programme_publishes_each_load_settling_then_holding(bench):
    fx = FixtureParams(loads=12, validation_loads=2, settle_ticks=2, hold_ticks=3, seed=5)
    b = bench(sim_with(fixture=fx))
    twin = WristSensor(b.node.config.wrist)
    fit, val = default_load_set(n_fit=12, n_validation=2, seed=5)
    loads = list(fit) + list(val)
    b.request(Request.START_CALIBRATION)
    assert b.port.status.state == DeviceState.CALIBRATING
    f_id, m_id = C["CalibRefForce"].frame_id, C["CalibRefMoment"].frame_id
    t0 = b.node.plant.time
    seen = []
    for _ in range(len(loads) * 5):
        n = len(b.rx)
        assert b.sync()
        refs = [(i, d) for i, d in b.rx[n:] if i in (f_id, m_id)]
        (fi, fd), (mi, md) = refs[:2]              # this tick's force and moment, in that order
        assert (fi, mi) == (f_id, m_id)
        seq, *force = C["CalibRefForce"].unpack(fd)
        phase, *moment = C["CalibRefMoment"].unpack(md)
        seen.append((seq, phase))
        assert force + moment == pytest.approx(list(loads[seq]), abs=0.003)
        assert b.port.wrist.counts == tuple(int(v) for v in twin.counts(loads[seq]))
    assert seen == [(i & 15, 1 if j < 2 else 2) for i in range(len(loads)) for j in range(5)]
    assert len(refs) == 3 and C["CalibRefMoment"].unpack(refs[2][1]) == (3, 0.0, 0.0, 0.0)   # done
    assert b.port.calib_ref.phase == 3 and b.node.state == DeviceState.READY
    assert b.node.plant.time == t0                 # the fixture holds the arm
    b.sync()
    assert b.port.status.state == DeviceState.READY and b.node.plant.time > t0


# ------------------------------------------------------------------------------------- fault knobs
def _faulty(bench, n=60, **knobs):
    b = bench(sim_with(faults=FaultKnobs(seed=3, **knobs)))
    got = [b.sync() for _ in range(n)]
    return b, got, b.port.e2e_counts()


SENSORS = ("JointEncoders", "GaugesA", "GaugesB")


def test_knob_drop_shows_as_lost_frames_and_missing_ticks(bench):
    b, got, e2e = _faulty(bench, drop_rate=0.15, drop_burst=2)
    assert b.node.frames_dropped > 0 and not all(got)
    received = sum(e2e[m]["ok"] + e2e[m]["wrong_sequence"] for m in SENSORS)
    assert received == 3 * 60 - b.node.frames_dropped
    assert sum(e2e[m]["lost"] for m in SENSORS) > 0


def test_knob_duplicate_shows_as_repeated_frames_and_costs_no_tick(bench):
    b, got, e2e = _faulty(bench, duplicate_rate=0.3)
    assert all(got)
    assert sum(e2e[m]["repeated"] for m in SENSORS) > 5
    assert sum(e2e[m]["corrupt"] + e2e[m]["wrong_sequence"] for m in SENSORS) == 0


def test_knob_corrupt_crc_shows_as_corrupt_frames(bench):
    b, got, e2e = _faulty(bench, corrupt_crc_rate=0.2)
    assert sum(e2e[m]["corrupt"] for m in SENSORS) > 5 and not all(got)
    assert b.port.e2e_errors() == sum(e2e[m]["corrupt"] + e2e[m]["wrong_sequence"] for m in SENSORS)


def test_knob_freeze_counter_makes_every_frame_after_the_first_a_repeat(bench):
    b, got, e2e = _faulty(bench, freeze_counter=True)
    for m in SENSORS:
        assert e2e[m]["ok"] == 1 and e2e[m]["repeated"] == 59
    assert got == [True] + [False] * 59 and b.port.encoders.samples == 1


def test_knob_stuck_gauge_freezes_one_gauge_only(bench):
    b = bench(sim_with(faults=FaultKnobs(stuck_gauge=3, stuck_value=1234)))
    b.request(Request.ENABLE)
    tau = push_torque(b.node, 15.0)
    seen = set()
    for _ in range(60):
        assert b.cycle(tau)
        counts = b.port.wrist.counts
        assert counts[3] == 1234
        seen.add(counts[2])
    assert len(seen) > 5                                   # its neighbour still moves
    e2e = b.port.e2e_counts()
    assert all(e2e[m]["ok"] == 60 and e2e[m]["corrupt"] == e2e[m]["repeated"] == 0 for m in SENSORS)


def test_knob_delay_makes_the_sensor_frames_arrive_ticks_late(bench):
    b, got, e2e = _faulty(bench, n=30, delay_ticks=2)
    assert not any(got)
    assert b.port.encoders.tick == 27 and b.port.encoders.samples == 28
    assert all(e2e[m]["ok"] == 28 and e2e[m]["lost"] == 0 for m in SENSORS)


# ------------------------------------------------------------------------------------- hil sim
def test_hil_sim_without_a_bus_is_one_line_exit_2(capsys):
    assert hil_main(["sim"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a bus" in err[0] and err[0].startswith("hil: error:")


@pytest.mark.parametrize("argv, words", [
    (["--set", "node.watchdog_tick=3"], "watchdog_tick"),
    (["--set", "faults.drop_rate=2"], "drop_rate"),
    (["--rate", "50000"], "rate_hz"),   # any rate the node's range holds runs (whole steps per tick)
    (["--clock", "wall", "--duration", "-1"], "--duration"),
    (["--config", "no-such-file.yaml"], "no-such-file.yaml"),
])
def test_hil_sim_bad_config_is_one_line_exit_2(capsys, argv, words):
    assert hil_main(["sim", "-i", "virtual", "-c", "x", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_sim_config_from_an_experiment_a_bare_file_and_flags(tmp_path):
    sim, text, source = load_sim_config("fig8", ["sim.faults.drop_rate=0.25", "rate_hz=500"])
    assert sim.surface.kind == "ramp" and sim.surface.ramp_start == pytest.approx(1.5)   # + settle
    assert sim.node.rate_hz == 500 and sim.faults.drop_rate == 0.25 and sim.start.c_y == pytest.approx(0.30)
    bare = tmp_path / "sim.yaml"
    bare.write_text("node: {watchdog_ticks: 7}\nfaults: {drop_rate: 0.1}\n")
    sim, text, _ = load_sim_config(str(bare), ["faults.seed=9", "sim.wrist.seed=4"], clock="wall", rate_hz=100)
    assert (sim.node.watchdog_ticks, sim.faults.drop_rate, sim.faults.seed, sim.wrist.seed) == (7, 0.1, 9, 4)
    assert sim.node.clock == "wall" and sim.node.rate_hz == 100 and "watchdog_ticks" in text
    with pytest.raises(ConfigError, match="sim.yaml: node.bogus"):
        load_sim_config(str(bare), ["node.bogus=1"])


def test_hil_sim_serves_a_controller_records_it_and_stops_on_sigint(tmp_path, capsys):
    """`hil sim -i hil_inproc` in this (main) thread, a controller in another; SIGINT ends it with 0."""
    from hybrid_hil.logs.reader import read_log, run_info
    channel = f"test-cli-{uuid.uuid4().hex}"
    out = tmp_path / "node.mcap"
    result = {}

    def controller():
        try:
            from hybrid_hil.drivers import inproc
            deadline = time.monotonic() + 20.0
            while len(inproc._channels.get(channel, ())) < 1 and time.monotonic() < deadline:
                time.sleep(0.01)          # the node's bus has joined the channel
            bus = InProcessBus(channel)
            port = ControllerPort(bus)
            try:
                while port.status.state != DeviceState.ENABLED and time.monotonic() < deadline:
                    port.request(Request.ENABLE)
                    port.poll(0.05)
                    port.drain()
                answered = 0
                for tick in range(30):
                    port.send_sync(tick)
                    answered += port.wait_for_tick(tick, time.perf_counter() + 2.0)
                    port.send_command(tick, 0.0, 4.0, True)
                result["answered"] = answered
                result["q2"] = port.encoders.q2
            finally:
                bus.shutdown()
        finally:
            os.kill(os.getpid(), signal.SIGINT)

    t = threading.Thread(target=controller)
    previous = signal.signal(signal.SIGINT, lambda *a: None)   # a late SIGINT must not hit pytest
    t.start()
    try:
        rc = hil_main(["sim", "-i", "hil_inproc", "-c", channel, "--rate", "500", "--duration", "60",
                       "--out", str(out), "--set", "node.watchdog_ticks=50"])
    finally:
        t.join(30)
        signal.signal(signal.SIGINT, previous)
    err = capsys.readouterr().err
    assert rc == 0, err
    assert result.get("answered") == 30 and 0.5 < result["q2"] < 1.0
    assert "SIGINT received" in err and "30 SYNCs" in err
    msgs, reader = read_log(out)
    assert reader.report.complete
    assert len(msgs["sim_truth"]) == 30
    rx_ids = [m.data[0] for m in msgs["can_rx"]]
    assert rx_ids.count(C["Sync"].frame_id) == 30 and rx_ids.count(C["ActuatorCommand"].frame_id) == 30
    tx_ids = [m.data[0] for m in msgs["can_tx"]]
    assert all(tx_ids.count(i) == 30 for i in SENSOR_IDS)
    info = run_info(out)
    assert info.metadata["role"] == "sim_node" and info.metadata["rate_hz"] == "500.0"
    assert b"watchdog_ticks: 50" in info.attachments["sim_config.yaml"]


def test_hil_sim_as_a_process_exits_0_on_sigterm():
    proc = subprocess.Popen([sys.executable, "-m", "hybrid_hil.hil.cli", "sim", "-i", "virtual", "-c", f"t-{uuid.uuid4().hex}",
                             "--clock", "wall"], stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert "node up" in line, line
        proc.send_signal(signal.SIGTERM)
        rest = proc.stderr.read()
        assert proc.wait(timeout=30) == 0, rest
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "SIGTERM received" in rest


# -- the compiled SYNC answer (sim_node/sync_kernel.py) against the node's Python path ---------------
def _twin_runs(sim: SimConfig, cycles: int, tau=(0.3, 4.0), poke=None):
    """The same run twice, compiled and on the Python path: (frames received, truth, failure's last line) each."""
    runs = []
    for compiled in (True, False):
        b = Bench(sim)
        assert b.node._compiled            # this rig's lockstep node takes the compiled answer ...
        b.node._compiled = compiled        # ... unless told otherwise
        b.port.request(Request.ENABLE)
        b.settle()
        for k in range(cycles):
            if poke is not None:
                poke(k, b.node)
            b.cycle(tau)
        runs.append((b.rx, [(t, tuple(map(repr, out)), tau_) for t, out, tau_ in b.truth],
                     b.node.failure.strip().splitlines()[-1:] if b.node.failure else []))
    return runs


@pytest.mark.parametrize("sim", [
    SimConfig(),
    sim_with(faults=FaultKnobs(stuck_gauge=3, stuck_value=1000, drop_rate=0.05, corrupt_crc_rate=0.05,
                               duplicate_rate=0.05, seed=5)),
    sim_with(surface=dataclasses.replace(SimConfig().surface, kind="ramp", ramp_start=0.01, ramp_end=0.04,
                                         ramp_velocity=0.05, ramp_accel_time=0.005)),
], ids=["default", "faults", "moving-surface"])
def test_the_compiled_sync_answer_sends_the_python_paths_frames(sim):
    compiled, python = _twin_runs(sim, 60)
    assert compiled[0] == python[0]        # every frame, byte for byte, in the same order
    assert compiled[1] == python[1]        # the truth hook's outputs and torques
    assert len(compiled[0]) > 150


def test_the_compiled_answer_follows_the_frozen_counter_and_a_gauge_stuck_mid_run():
    def poke(k, node):
        if k == 20:
            node.wrist.stuck(5, 3000)
        if k == 30:
            node.config = dataclasses.replace(node.config, faults=dataclasses.replace(node.config.faults,
                                                                                        freeze_counter=True))
    compiled, python = _twin_runs(SimConfig(), 45, poke=poke)
    assert compiled == python
    # the frozen counter: the sensor frames repeat their counter, so the controller took no new sample
    enc_id = C["JointEncoders"].frame_id
    counters = [d[1] & 15 for i, d in compiled[0] if i == enc_id]
    assert len(set(counters[-10:])) == 1


@pytest.mark.parametrize("value, error", [(math.nan, "FloatingPointError: plant state not finite"),
                                          (5.3, "EncodeError: JointEncoders.Q1")])
def test_the_compiled_answer_fails_as_the_python_path_does(value, error):
    """A plant state that is not finite, or an encoder value beyond the DBC's signal: the node's internal
    fault, with the same error, on either path."""
    def poke(k, node):
        if k == 10:
            node.plant._x[0] = value
    compiled, python = _twin_runs(sim_with(node=dataclasses.replace(SimConfig().node, joint_limits_q1=(-9.0, 9.0))),
                                  15, poke=poke)
    assert compiled == python
    assert compiled[2] and error in compiled[2][0]
