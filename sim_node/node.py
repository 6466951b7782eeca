"""The simulated device node: the arm, its wrist and the surface behind the bus contract.

A real peer on a python-can bus: it answers each SYNC with that tick's
encoder and gauge frames, applies the last valid actuator command as a
zero-order hold, runs the device state machine (boot -> ready -> enabled ->
fault) with a heartbeat, an emergency stop and a command watchdog, and on
request runs the calibration fixture.  The controller cannot tell it from
hardware: everything it learns comes through frames.

Two clocks:
- **lockstep**: each SYNC advances the physics by exactly one control period;
  nothing depends on wall time, so the same seed and config give bit-identical
  frames, as fast as the host allows.
- **wall**: the physics follows real time: it is integrated up to the arrival
  of each SYNC (and of each command, so a torque takes effect when it lands).

The node's own failures (an exception in any of its handlers or its serving
thread, a plant state that is not finite, a truth hook that raises) are one
mechanism: ``_failed`` zeroes the actuators, latches FAULT with fault code
``internal`` (the DBC's FaultCode value table) and reports it at once in
DeviceStatus, so the controller safe-stops on the device fault; the
traceback goes to ``on_failure`` (the embedded rig records it) and stays in
``failure``.

In lockstep on classic CAN the numeric part of a SYNC's answer (the plant's period, its outputs,
the encoders, the wrist's counts, the three sensor frames packed with their E2E counter and CRC)
is one compiled call, sim_node/sync_kernel.py, with the same arithmetic and so the same bytes as
the Python path; the state machine, watchdog, limit checks, fault injection and sends stay here.

Runtime only: the physics is sim_node/plant.py, the sensors sim_node/wrist.py
and sim_node/encoders.py, the frames drivers/ports.py.
"""
from __future__ import annotations

import math
import random
import threading
import time
import traceback
from typing import Callable

import can
import numpy as np

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.ports import (DeviceState, EStopReason, EStopSource, FaultCode, Port, Request,
                           TICK_MASK_ENCODER, TICK_MASK_GAUGE)
from hybrid_hil.sim_node.config import SimConfig
from hybrid_hil.sim_node.encoders import quantize
from hybrid_hil.sim_node import sync_kernel
from hybrid_hil.sim_node.plant import ArmPlant, PlantOutputs
from hybrid_hil.sim_node.wrist import WristSensor

_ENABLED = DeviceState.ENABLED
"""Compared on every SYNC and command: a module constant (an enum member looked up on its class costs ~0.2 us)."""
_K_OK, _K_NOT_FINITE, _K_ENCODE, _K_BAD_TAU = sync_kernel.OK, sync_kernel.NOT_FINITE, sync_kernel.ENCODE, \
    sync_kernel.BAD_TAU
_new_tuple = tuple.__new__       # a PlantOutputs without NamedTuple's generated __new__ (a Python call per SYNC)

TruthHook = Callable[[float, PlantOutputs, tuple[float, float], "SimNode"], None]


class Fixture:
    """The calibration fixture's programme: a sequence of known wrenches, each settled then held."""

    def __init__(self, loads, settle_ticks: int, hold_ticks: int) -> None:
        self.loads = [tuple(float(v) for v in w) for w in loads]
        self.settle = settle_ticks
        self.hold = hold_ticks
        self.index = 0
        self.ticks = 0

    @property
    def done(self) -> bool:
        return self.index >= len(self.loads)

    def current(self) -> tuple[tuple[float, ...], int]:
        """(wrench, phase) at this tick; phase 1 settling, 2 holding, 3 done."""
        if self.done:
            return (0.0,) * 6, 3
        return self.loads[self.index], 1 if self.ticks < self.settle else 2

    def advance(self) -> None:
        if self.done:
            return
        self.ticks += 1
        if self.ticks >= self.settle + self.hold:
            self.index += 1
            self.ticks = 0


class SimNode:
    """The device node on `bus`.  Call ``service()`` / ``pump()`` to process frames, or ``start()`` a thread.

    The rig it simulates is the 2-joint arm of the paper's figures; a subclass for another rig
    (sim_node/node3.py, Fig 11's 3 joints) overrides ``_make_plant``, ``_sense``, ``_check_limits``
    and the two class attributes below; the state machine, the command handling and its watchdog,
    the heartbeat, the fault knobs and the calibration fixture are shared."""

    command_frame = "ActuatorCommand"
    """The contract's frame that carries this rig's torques."""
    zero_tau: tuple[float, ...] = (0.0, 0.0)

    def __init__(self, bus: can.BusABC, config: SimConfig = SimConfig(), truth: TruthHook | None = None,
                 clock: Callable[[], float] = time.perf_counter, tap=None, heartbeat: str = "wall",
                 fd: bool = False, on_failure: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.on_failure = on_failure
        self.failure = ""
        """The first internal failure's traceback text ("" while healthy)."""
        self.failures = 0
        self.params = config.node
        self.port = Port(bus, load_contract(), tap=tap, fd=fd)
        self.fd = fd
        """CAN FD: the sensors answer each SYNC in one SensorsFD frame instead of three classic ones."""
        self.plant = self._make_plant(config)
        self.wrist = WristSensor(config.wrist)
        if config.faults.stuck_gauge >= 0:
            self.wrist.stuck(config.faults.stuck_gauge, config.faults.stuck_value)
        self.truth = truth
        self.clock = clock
        self.period = 1.0 / self.params.rate_hz
        self.state = DeviceState.BOOT
        self.fault = FaultCode.NONE
        self.tau = self.zero_tau
        self.tick = -1
        self.syncs = 0
        self.watchdog_trips = 0
        self._rejected_at_last_good = 0
        self.commands_applied = 0
        self._last_command_sync = 0
        self._last_command_wall = 0.0
        self._wall_origin: float | None = None
        self._epoch_offset = time.time() - self.clock()
        self._last_status = -math.inf
        self._status_every = max(1, round(self.params.status_period_ms * 1e-3 * self.params.rate_hz))
        if heartbeat not in ("wall", "sim"):
            raise ValueError(f"heartbeat: {heartbeat!r} is not 'wall' or 'sim'")
        self.heartbeat = heartbeat
        """The DeviceStatus cycle: "wall" (every status_period_ms of wall time whenever the node is up, in
        either clock: a standalone node, as a device) or "sim" (every status_period_ms of simulated time,
        i.e. every round(status_period_ms x rate) SYNCs: the embedded lockstep rig, where time stands still
        between SYNCs)."""
        self._rng = random.Random(config.faults.seed)
        knobs = config.faults
        # the frame-level knobs go through _send_with_faults; without them frames go straight out
        self._faults_active = bool(knobs.drop_rate or knobs.corrupt_crc_rate or knobs.duplicate_rate
                                   or knobs.delay_ticks)
        self._drop_left = 0
        self._delayed: list[tuple[int, int, bytes]] = []
        self.fixture: Fixture | None = None
        self.last_outputs: PlantOutputs | None = None
        self.frames_dropped = 0
        self.estops_received = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        port = self.port
        self._cmd_rx = port.listen(self.command_frame, self._guarded(self._on_command))
        port.listen("Sync", self._guarded(self._on_sync))
        port.listen("DeviceControl", self._guarded(self._on_control))
        port.listen("EStop", self._guarded(self._on_estop))
        self._unpack_sync = port.contract["Sync"].unpack
        self._unpack_command = port.contract[self.command_frame].unpack
        self._lockstep = self.params.clock == "lockstep"
        # one control period of the plant in whole integration steps (the plant was built for this rate)
        self._period_steps = self.plant.steps_per_tick
        self._enc = port.contract["JointEncoders"]
        self._ga = port.contract["GaugesA"]
        self._gb = port.contract["GaugesB"]
        self._sfd = port.contract["SensorsFD"]
        self._counters = np.full(3, 14, dtype=np.int64)   # E2E Profile 1 counters: 0..14 (the kernel's too)
        # The compiled SYNC answer (sim_node/sync_kernel.py): the plant's period, its outputs, the
        # sensors and the three frames in one numba call.  This rig's classic-CAN lockstep node only:
        # a subclass with its own sensing (sim_node/node3.py), CAN FD and the wall clock keep the
        # Python path, and so does every SYNC with the calibration fixture running.
        cls = type(self)
        self._compiled = (not fd and self._lockstep and type(self.plant) is ArmPlant
                          and cls._sense is SimNode._sense and cls._check_limits is SimNode._check_limits
                          and cls._send_sensor_frames is SimNode._send_sensor_frames)
        if self._compiled:
            self._build_kernel()
        # boot-up message (CANopen style): one BOOT heartbeat, then READY (or ENABLED for bare peers)
        self.send_status()
        self.state = DeviceState.ENABLED if self.params.auto_enable else DeviceState.READY
        self.send_status()
        self._last_status = self.clock()

    def _build_kernel(self) -> None:
        """The kernel's tables from this node's plant, wrist, encoders and the contract's frames (the DBC),
        and one call on copies of the state: numba compiles (or loads its cache) now, not at the first SYNC."""
        plant = self.plant
        self._kernel_surface = plant.surface
        self._kernel_offset = float(plant.surface.offset)   # a float always: one compiled signature
        self._kF, self._kI = sync_kernel.build_tables(plant, self.wrist, self.config.encoders.resolution,
                                                      (self._enc, self._ga, self._gb))
        self._kout = np.zeros(sync_kernel.O_SIZE)
        self._kframes = np.zeros(3 * sync_kernel.FRAME_BYTES, dtype=np.uint8)
        sync_kernel.answer_sync(0, 0.0, 0.0, 0, 0.0, 0, False, plant._x.copy(), plant._stuck.copy(), plant._p,
                                self._kF, self._kI, self._counters.copy(), self.wrist._stuck_arr,
                                np.zeros(8), np.zeros(sync_kernel.O_SIZE),
                                np.zeros(3 * sync_kernel.FRAME_BYTES, dtype=np.uint8))

    def _make_plant(self, config: SimConfig):
        """The rig's physics, placed where the run starts."""
        # compile (or load from numba's cache) the plant's kernel now, not at the first SYNC
        ArmPlant(config.plant, config.surface).advance_steps((0.0, 0.0), 1)
        # a whole number of equal integration steps per control period, at any servo rate
        plant = ArmPlant(config.plant, config.surface, tick_hz=self.params.rate_hz)
        plant.place_touching(0.30 if config.start.c_y is None else config.start.c_y, config.start.frame_origin,
                             config.start.preload)
        return plant

    # -- the node's own failures ----------------------------------------------------------
    def _guarded(self, handler):
        """``handler`` with every exception turned into the node's internal fault."""
        def run(data: bytes, t: float) -> None:
            try:
                handler(data, t)
            except Exception as exc:   # noqa: BLE001 - the one place a node failure is handled
                self._failed(exc)
        return run

    def _failed(self, exc: BaseException) -> None:
        """Zero the actuators, latch FAULT (internal), report it; keep and pass on the traceback."""
        self.tau = self.zero_tau
        self.fixture = None
        self.failures += 1
        first = not self.failure
        if first:
            self.failure = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        try:
            if self.state != DeviceState.FAULT:
                self.state = DeviceState.FAULT
                self.fault = FaultCode.INTERNAL
            self.send_status()
        except Exception:   # noqa: BLE001 - the torque is zero; the controller's timeouts are the backstop
            pass
        if first and self.on_failure is not None:
            try:
                self.on_failure(f"device internal fault: {type(exc).__name__}: {exc}\n{self.failure}")
            except Exception:   # noqa: BLE001
                pass

    # -- the state machine --------------------------------------------------------------
    def _enter_fault(self, code: FaultCode) -> None:
        self.tau = self.zero_tau
        if self.state != DeviceState.FAULT:
            self.state = DeviceState.FAULT
            self.fault = code
            self.send_status()

    def emergency_stop(self, reason: EStopReason = EStopReason.DEVICE_FAULT) -> None:
        """The device's own emergency stop: zero torque, latch, tell the controller."""
        self._enter_fault(FaultCode.ESTOP)
        self.port.send("EStop", int(EStopSource.DEVICE), int(reason), 1)

    def _on_control(self, data: bytes, t: float) -> None:
        request, argument = self.port.contract["DeviceControl"].unpack(data)
        if request == Request.ENABLE and self.state == DeviceState.READY:
            self.state = DeviceState.ENABLED
            self._rejected_at_last_good = self._rejected_commands()
            self._last_command_sync = self.syncs
            self._last_command_wall = self._frame_time(t)
        elif request == Request.DISABLE and self.state in (DeviceState.ENABLED, DeviceState.CALIBRATING):
            self.state = DeviceState.READY
            self.tau = self.zero_tau
            self.fixture = None
        elif request == Request.CLEAR_FAULT and self.state == DeviceState.FAULT:
            # only an explicit request clears a latched fault, and it lands in READY, not ENABLED
            self.state = DeviceState.READY
            self.fault = FaultCode.NONE
            self.tau = self.zero_tau
        elif request == Request.START_CALIBRATION and self.state == DeviceState.READY:
            from hybrid_hil.drivers.loadsets import default_load_set
            fx = self.config.fixture
            fit, validation = default_load_set(n_fit=fx.loads, n_validation=fx.validation_loads, seed=fx.seed)
            self.fixture = Fixture(list(fit) + list(validation), fx.settle_ticks, fx.hold_ticks)
            self.state = DeviceState.CALIBRATING
        elif request == Request.STOP_CALIBRATION and self.state == DeviceState.CALIBRATING:
            self.fixture = None
            self.state = DeviceState.READY
        self.send_status()

    def _on_estop(self, data: bytes, t: float) -> None:
        source, reason, active = self.port.contract["EStop"].unpack(data)
        if active and source != EStopSource.DEVICE:
            self.estops_received += 1
            self._enter_fault(FaultCode.ESTOP)

    def _on_command(self, data: bytes, t: float) -> None:
        cmd = self._unpack_command(data)       # (enable, tick, tau1, ..., tauN)
        c = self._cmd_rx.counts                 # _rejected_commands(), inline: once per command
        self._rejected_at_last_good = c[2] + c[3] + c[4]
        if self.state != _ENABLED:
            return
        if not self._lockstep:
            arrived = self._frame_time(t)
            self._advance_wall(arrived)   # the old torque acts until this command lands
            if self.state != _ENABLED:
                return             # the watchdog tripped before it landed: the fault stays latched
            self._last_command_wall = arrived
        self._last_command_sync = self.syncs
        self.tau = cmd[2:] if cmd[0] else self.zero_tau
        self.commands_applied += 1

    # -- the cycle ----------------------------------------------------------------------
    def _frame_time(self, t: float) -> float:
        """A frame's bus timestamp (epoch s) on the node's clock.

        The watchdog judges the controller by when its frames reached the bus,
        not by when this node got round to them, so a stall of the simulator's
        own thread is not mistaken for a silent controller.
        """
        return t - self._epoch_offset if t else self.clock()

    def _advance_wall(self, reference: float | None = None) -> None:
        now = self.clock()
        ref = now if reference is None else reference
        if self.state == DeviceState.ENABLED:
            deadline = self._last_command_wall + self.params.watchdog_ms * 1e-3
            if ref > deadline:
                # the last torque acts only until the watchdog's deadline, not over the whole silence
                if self._wall_origin is not None:
                    self._integrate_to(deadline)
                self.watchdog_trips += 1
                self._enter_fault(FaultCode.WATCHDOG)
        if self._wall_origin is None:
            self._wall_origin = now
            return
        self._integrate_to(now)

    def _integrate_to(self, t: float) -> None:
        plant = self.plant
        n = round((t - self._wall_origin) * plant.step_rate) - plant.steps
        if n > 0:
            plant.advance_steps(self.tau, n)

    def _on_sync(self, data: bytes, t: float) -> None:
        (tick,) = self._unpack_sync(data)
        self.tick = tick
        self.syncs += 1
        plant = self.plant
        faults = self.config.faults
        if faults.silent_after_s >= 0.0 and plant.time >= faults.silent_after_s:
            return
        fixture = self.fixture
        if self._compiled and fixture is None:
            # physics, watchdog, sensors and frames as below, the numeric part in one compiled call
            out = self._answer_compiled(tick, t, faults.freeze_counter)
        else:
            # physics up to this SYNC
            if not self._lockstep:
                self._advance_wall(self._frame_time(t))
            elif fixture is None:
                plant.advance_steps(self.tau, self._period_steps)   # plant.advance(tau, period), n known
            self._check_commands(t)
            out = plant.outputs()
            ref, phase = self._sense(tick, out, fixture)
            if fixture is not None:
                seq = fixture.index & 15
                self.port.send("CalibRefForce", seq, *(_clamp(v, 163.8) for v in ref[:3]))
                self.port.send("CalibRefMoment", phase, *(_clamp(v, 16.38) for v in ref[3:]))
                fixture.advance()
                if fixture.done:
                    self.fixture = None
                    self.state = DeviceState.READY
                    self.port.send("CalibRefMoment", 3, 0.0, 0.0, 0.0)
        if faults.error_frame_rate and self._rng.random() < faults.error_frame_rate:
            try:
                self.port.bus.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)))
            except (can.CanError, OSError, ValueError):
                pass
        if self.heartbeat == "sim" and self.syncs % self._status_every == 0:
            self.send_status()
        if self.truth is not None:
            self.truth(plant.time, out, self.tau, self)

    def _check_commands(self, t: float) -> None:
        """The command watchdog (zero torque and latch; never resumes by itself) and the E2E error budget."""
        if self.state != _ENABLED:
            return
        if self._lockstep:
            stale = self.syncs - self._last_command_sync > self.params.watchdog_ticks
        else:
            stale = (self._frame_time(t) - self._last_command_wall) * 1e3 > self.params.watchdog_ms
        if stale:
            self.watchdog_trips += 1
            self._enter_fault(FaultCode.WATCHDOG)
        if self.state == _ENABLED \
                and self._rejected_commands() - self._rejected_at_last_good > self.params.max_e2e_errors:
            self._enter_fault(FaultCode.E2E_ERRORS)

    def _answer_compiled(self, tick: int, t: float, freeze: bool) -> PlantOutputs:
        """The lockstep SYNC answer with sim_node/sync_kernel.py: the kernel advances the plant one period
        and packs the three sensor frames; then, as on the Python path and in its order, the watchdog,
        the finite check, the limits, the frames out.  Returns the plant's outputs."""
        plant, wrist = self.plant, self.wrist
        if plant.surface is not self._kernel_surface:
            self._build_kernel()            # a new surface (its direction is in the tables)
        k = wrist._k
        if k + 8 > len(wrist._buf):
            wrist._refill()                 # the noise block the Python path would refill at this draw
            k = 0
        tau1, tau2 = self.tau
        if plant._fixed_surface:
            n = self._period_steps
            xs = self._kernel_offset            # where a fixed surface stands (its position() at any t)
        else:                               # a moving surface: the plant's own chords, then the rest
            plant.advance_steps(self.tau, self._period_steps)
            n = 0
            xs = float(plant.surface.position(plant._k / plant._rate))
        status = sync_kernel.answer_sync(n, tau1, tau2, tick, xs, k, freeze, plant._x, plant._stuck, plant._p,
                                         self._kF, self._kI, self._counters, wrist._stuck_arr, wrist._buf,
                                         self._kout, self._kframes)
        if status == _K_BAD_TAU:
            raise ValueError(f"tau: must be finite, got {self.tau!r}")     # as ArmPlant.advance_steps says it
        plant._k += n
        if status == _K_OK:
            wrist._k = k + 8
        self._check_commands(t)
        o = self._kout.tolist()
        out = _new_tuple(PlantOutputs, (plant._k / plant._rate, o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7],
                                        o[8], o[9] > 0.0, xs, o[10] != 0.0, o[11] != 0.0))
        if status == _K_NOT_FINITE:
            self._check_finite(out)         # raises, with the Python path's message
        self.last_outputs = out
        self._check_limits(out)
        if status == _K_ENCODE:
            # a value the DBC cannot carry: the Python path, which raises the codec's own EncodeError
            q1, q2 = quantize(out.q1, out.q2, self.config.encoders)
            self._send_sensor_frames(tick, q1, q2, wrist.counts_from_planar(out.wrist_force_Hx, out.wrist_force_Hy))
            return out
        b = self._kframes.tobytes()
        if not self._faults_active:
            send = self.port.send_raw
            send(self._enc.frame_id, b[:8])
            send(self._ga.frame_id, b[8:16])
            send(self._gb.frame_id, b[16:])
        else:
            self._send_with_faults(((self._enc.frame_id, b[:8]), (self._ga.frame_id, b[8:16]),
                                    (self._gb.frame_id, b[16:])))
        return out

    def _check_finite(self, out) -> None:
        if not (math.isfinite(out.q1) and math.isfinite(out.q2) and math.isfinite(out.wrist_force_Hx)
                and math.isfinite(out.wrist_force_Hy)):
            raise FloatingPointError(f"plant state not finite at t = {self.plant.time:.6f} s: q = ({out.q1}, {out.q2}), "
                                     f"F = ({out.wrist_force_Hx}, {out.wrist_force_Hy})")

    def _sense(self, tick: int, out: PlantOutputs, fixture: Fixture | None):
        """Check the plant's outputs, sample the sensors at this instant and answer the SYNC; returns the
        fixture's (reference wrench, phase) when one runs, else (None, 0)."""
        self._check_finite(out)
        self.last_outputs = out
        self._check_limits(out)
        q1, q2 = quantize(out.q1, out.q2, self.config.encoders)
        ref, phase = None, 0
        if fixture is not None:
            ref, phase = fixture.current()
            gauges = tuple(int(v) for v in self.wrist.counts(ref))
        else:
            gauges = self.wrist.counts_from_planar(out.wrist_force_Hx, out.wrist_force_Hy)
        self._send_sensor_frames(tick, q1, q2, gauges)
        return ref, phase

    def _rejected_commands(self) -> int:
        c = self._cmd_rx.counts
        return c[2] + c[3] + c[4]   # wrong sequence, corrupt, wrong length

    def _check_limits(self, out: PlantOutputs) -> None:
        if self.state != _ENABLED:
            return
        p = self.params
        if not (p.joint_limits_q1[0] <= out.q1 <= p.joint_limits_q1[1]
                and p.joint_limits_q2[0] <= out.q2 <= p.joint_limits_q2[1]):
            self._enter_fault(FaultCode.JOINT_LIMIT)
        elif math.hypot(out.wrist_force_Hx, out.wrist_force_Hy) > p.force_limit:
            self._enter_fault(FaultCode.OVERFORCE)
            self.port.send("EStop", int(EStopSource.DEVICE), int(EStopReason.SAFETY_MONITOR), 1)

    def _next_counter(self, i: int) -> int:
        if not self.config.faults.freeze_counter:
            self._counters[i] = (self._counters[i] + 1) % 15
        return int(self._counters[i])

    def _send_sensor_frames(self, tick: int, q1: float, q2: float, gauges) -> None:
        if self.fd:
            frames = ((self._sfd.frame_id, self._sfd.pack(self._next_counter(0), tick & TICK_MASK_ENCODER, q1, q2,
                                                           *gauges)),)
            if not self._faults_active:
                self.port.send_raw(*frames[0])
                return
            self._send_with_faults(frames)
            return
        nc = self._next_counter
        g = tick & TICK_MASK_GAUGE
        enc = self._enc.pack(nc(0), tick & TICK_MASK_ENCODER, q1, q2)
        ga = self._ga.pack(nc(1), g, gauges[0], gauges[1], gauges[2], gauges[3])
        gb = self._gb.pack(nc(2), g, gauges[4], gauges[5], gauges[6], gauges[7])
        if not self._faults_active:
            send = self.port.send_raw
            send(self._enc.frame_id, enc)
            send(self._ga.frame_id, ga)
            send(self._gb.frame_id, gb)
            return
        self._send_with_faults(((self._enc.frame_id, enc), (self._ga.frame_id, ga), (self._gb.frame_id, gb)))

    def _send_with_faults(self, frames) -> None:
        f = self.config.faults
        rng = self._rng
        out = []
        for fid, data in frames:
            if self._drop_left > 0:
                self._drop_left -= 1
                self.frames_dropped += 1
                continue
            if f.drop_rate and rng.random() < f.drop_rate:
                self._drop_left = f.drop_burst - 1
                self.frames_dropped += 1
                continue
            if f.corrupt_crc_rate and rng.random() < f.corrupt_crc_rate:
                data = bytes((data[0] ^ 0x5A,)) + data[1:]
            out.append((fid, data))
            if f.duplicate_rate and rng.random() < f.duplicate_rate:
                out.append((fid, data))
        if f.delay_ticks:
            self._delayed.extend((self.syncs + f.delay_ticks, fid, data) for fid, data in out)
            due = [d for d in self._delayed if d[0] <= self.syncs]
            self._delayed = [d for d in self._delayed if d[0] > self.syncs]
            out = [(fid, data) for _, fid, data in due]
        for fid, data in out:
            self.port.send_raw(fid, data)

    def send_status(self) -> None:
        age_ms = 0
        if self.state == DeviceState.ENABLED:
            if self.params.clock == "lockstep":
                age_ms = (self.syncs - self._last_command_sync) * self.period * 1e3
            else:
                age_ms = (self.clock() - self._last_command_wall) * 1e3
        rx_errors = self._rejected_commands()
        self.port.send("DeviceStatus", int(self.state), int(self.fault), rx_errors & 255,
                       self.watchdog_trips & 255, int(min(255, max(0, age_ms))), max(self.tick, 0) & 0xFFFF)

    # -- running ------------------------------------------------------------------------
    def service(self, timeout: float) -> bool:
        """Process at most one frame, waiting up to `timeout`; also keeps the wall-clock heartbeat."""
        before = self.clock()
        if self.params.clock == "wall" and self.state == DeviceState.ENABLED:
            # wake up in time to trip the watchdog on its deadline, not a poll timeout later
            timeout = min(timeout, max(0.0, self._last_command_wall + self.params.watchdog_ms * 1e-3 - before))
        wall_heartbeat = self.heartbeat == "wall"
        if wall_heartbeat:
            # and in time for the next heartbeat, in either clock
            timeout = min(timeout, max(0.0, self._last_status + self.params.status_period_ms * 1e-3 - before))
        got = self.port.poll(timeout)
        if self.params.clock == "wall":
            # silence counts only up to when we started listening: a nothing that came back
            # after this thread was descheduled is not the controller's silence
            if not got and self.state == DeviceState.ENABLED \
                    and (before - self._last_command_wall) * 1e3 > self.params.watchdog_ms:
                self._advance_wall(before)   # a silent controller trips the watchdog too, SYNCs or not
        if wall_heartbeat:
            now = self.clock()
            period = self.params.status_period_ms * 1e-3
            if now - self._last_status >= period:
                # keep the cycle (no drift by the wake-up latency) unless a stall put us a period behind
                self._last_status = self._last_status + period if now - self._last_status < 2 * period else now
                self.send_status()
        return got

    def pump(self) -> int:
        """Process every frame already waiting, without blocking (the cooperative embedded rig)."""
        return self.port.drain()

    def start(self) -> "SimNode":
        """Serve the bus from a background thread until ``stop()``."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="sim-node", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                self.service(0.005)
            except Exception as exc:   # noqa: BLE001 - the wall-clock integration outside a handler
                self._failed(exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None


def _clamp(v: float, limit: float) -> float:
    return limit if v > limit else -limit if v < -limit else v
