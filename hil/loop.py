"""The fixed-rate control loop: SYNC -> sensor frames -> controller step -> actuator command.

ros2_control's read -> update -> write cycle over the bus contract, with
absolute-deadline scheduling: cycle k starts at t0 + k T whatever happened
before, a cycle that starts late is recorded as late, and a stall longer
than a period skips the ticks it swallowed instead of queueing them.  Each
cycle records its tick, period, lateness, compute time, SYNC -> command
latency and missed frames in preallocated arrays (and hands plain tuples to
the recorder thread when there is one).

The safety monitors run every cycle; any of them tripping is a **safe stop**:
zero torque on the bus, a disable request to the device, the loop latched,
the event recorded with the last cycles.  SIGINT / SIGTERM ask for the same,
and so does an exception raised anywhere in the cycle (controller, drivers,
codecs, the embedded node, the recorder, a tap or hook): the whole cycle runs
inside one ``try``, and every way out of it goes through ``_safe_stop``
(the event then carries the traceback).  ``_safe_stop`` itself cannot be
stopped by a broken tap or recorder: each of its steps is tried on its own.

Monitors that do not trust the calibration alone: a **stuck gauge** (one
gauge's count unchanged for ``limits.stuck_gauge_ms``, at least
``STUCK_MIN_SAMPLES`` samples, while at least half of the others moved: the
counts are compared every ``stride`` samples (stride = samples // 20, so at
least 20 comparisons; 2 at 1 kHz), detection within the limit plus one
stride), and **wrench plausibility** (the planar force through the
calibration against the same counts through the wrist's nominal design, with
the calibration's bias: they must agree within ``limits.plausibility_force_N``
plus half the larger of the two; a matrix 1000x too small, all zeros or with
a flipped sign fails this once the hand pushes 5-10 N).

The per-cycle rows go to a ``CycleLog`` (hil/cyclelog.py): bounded memory
for a run of any length.
"""
from __future__ import annotations

import gc
import math
import os
import signal
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, EStopReason, Request
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.cyclelog import CHUNK, COLUMNS, CycleLog, columns
from hybrid_hil.hil.experiment import Experiment, Limits
from hybrid_hil.logs.taps import cycle_recorder, task_cycle_recorder

NS = 1_000_000_000
_FAULT, _ENABLED = DeviceState.FAULT, DeviceState.ENABLED   # per-cycle compares (enum look-ups cost ~0.2 us each)
STUCK_MIN_SAMPLES = 20
"""A healthy gauge with ~1.5 counts of noise repeats its count with p ~ 0.2: 20 in a row is p ~ 1e-14."""
PLAUSIBILITY_REL = 0.5
"""Wrench plausibility: the two estimates may differ by limits.plausibility_force_N + this x the larger."""


@dataclass
class LoopResult:
    """What a run leaves behind: per-cycle arrays (cut to the cycles run) and the outcome."""

    cycles: int
    status: str
    """"completed", or "safe_stop: <reason>"."""
    stop_reason: str = ""
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)
    e2e: dict[str, dict[str, int]] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    sim_s: float = 0.0
    cpu_s: float = 0.0
    """CPU time of the whole process over the cycles (every thread: loop, recorder, embedded node), s."""


class StopRequest:
    """Set from a signal handler or another thread; read once per cycle (and at start-up checkpoints)."""

    def __init__(self) -> None:
        self.reason = ""

    def __call__(self, reason: str) -> None:
        if not self.reason:
            self.reason = reason

    def check(self) -> None:
        """Raise StartupInterrupted if a stop was asked for (the start-up phases call this each tick)."""
        if self.reason:
            raise StartupInterrupted(self.reason)


class StartupInterrupted(Exception):
    """A stop request (SIGINT / SIGTERM) seen before the loop began: hil run's start-up safe stop."""


def apply_realtime(warn: Callable[[str], None]) -> list[str]:
    """SCHED_FIFO, frozen gc, locked memory, each where permitted; one warning per thing refused."""
    done = []
    gc.collect()
    gc.freeze()
    gc.disable()
    done.append("gc frozen")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(80, os.sched_get_priority_max(os.SCHED_FIFO))))
        done.append("SCHED_FIFO")
    except (PermissionError, OSError, AttributeError) as exc:
        warn(f"--realtime: SCHED_FIFO not permitted ({exc}); running at normal priority")
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(3) != 0:  # MCL_CURRENT | MCL_FUTURE
            raise OSError(os.strerror(ctypes.get_errno()))
        done.append("memory locked")
    except (OSError, AttributeError) as exc:
        warn(f"--realtime: mlockall not permitted ({exc}); memory may page")
    return done


def _fmt(values, spec: str) -> str:
    """Comma-separated components of one recorded vector (the safe stop's last cycles)."""
    return ",".join(format(v, spec) for v in values)


class ControlLoop:
    """Runs one experiment over a ControllerPort.  Construct, then ``run()``."""

    cycle_chunk = CHUNK
    """Rows per chunk of the per-cycle log (hil/cyclelog.py)."""

    def __init__(self, port: ControllerPort, controller: HybridController, experiment: Experiment, *,
                 lockstep: bool, recorder=None, idle: Callable[[], int] | None = None,
                 frame_timeout_s: float = 0.5, stop: StopRequest | None = None,
                 truth_contact: Callable[[], bool] | None = None,
                 design: "cal_mod.Calibration | None" = None, task=None) -> None:
        self.port = port
        self.controller = controller
        self.exp = experiment
        self.limits: Limits = experiment.limits
        self.lockstep = lockstep
        self.recorder = recorder
        self.idle = idle
        self.frame_timeout_s = frame_timeout_s
        self.stop = stop or StopRequest()
        self.truth_contact = truth_contact
        self.design = design
        """The wrist's nominal design (drivers.calibration.nominal_calibration) for the plausibility monitor."""
        self.task = task
        """A task-level strategy in place of the trajectories (hil/taskloop.py ``StrategyTask``): it reads
        the joints and the wrench from the port (``read``), gives each cycle's setpoints (``step``), its
        controller and S (``controller``, ``selection``: a phase change may rebuild it), an event to
        record (``note``), its own monitors (``check``) and its part of the cycle's record (``row``: S,
        the phase; logs/taps.py ``task_cycle_recorder``), and ends the run
        (``end``: "done", or a phase's timeout: the safe stop, named after the phase; running out of
        ``duration_s`` before either is a safe stop too, naming ``names[phase]``)."""
        self.period = 1.0 / experiment.rate_hz
        self.period_ns = round(self.period * NS)
        self.tick = 0
        self._k = 0
        self.stopped = False
        self.stop_reason = ""
        self.events: list[str] = []
        # read by the status-line thread; plain stores, nothing else on the cycle
        self.live = {"t": 0.0, "cycles": 0, "late": 0, "missed": 0, "f_err": 0.0, "x_err": 0.0}
        self._t0_ns = time.time_ns()

    # -- time --------------------------------------------------------------------------
    def stamp_ns(self) -> int:
        """The recording's clock: simulated time in lockstep, the epoch clock on the wall."""
        if self.lockstep:
            return self._t0_ns + self.tick * self.period_ns
        return time.time_ns()

    # -- the run -----------------------------------------------------------------------
    def run(self) -> LoopResult:
        # A gen-2 collection over the interpreter's heap (numba, numpy, ...) stalls for tens of
        # ms: freeze what exists and pause the collector for the run (the cycle makes no cycles).
        gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            return self._run()
        finally:
            if gc_was_enabled:
                gc.enable()

    def _run(self) -> LoopResult:
        exp = self.exp
        n_dof = len(exp.selection)
        log = CycleLog(n_dof, chunk=self.cycle_chunk)
        self._log = log
        clock = time.perf_counter
        cpu_start = time.process_time()
        wall_start = clock()
        k = 0
        try:
            k = self._cycles(log, wall_start)
        except BaseException as exc:   # every way out of the cycle ends in the one safe stop
            self._safe_stop(f"exception in the control cycle: {type(exc).__name__}: "
                            f"{str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": "),
                            detail=traceback.format_exc())
            if not isinstance(exc, Exception):
                raise                  # KeyboardInterrupt / SystemExit: stopped safely, then on their way
            k = self._k
        wall = clock() - wall_start
        cpu = time.process_time() - cpu_start
        try:
            cut = log.arrays()
        except OSError as exc:
            self._event(40, f"the per-cycle log is lost: {exc}")
            cut = columns([], n_dof)
        port = self.port
        return LoopResult(cycles=k, status="completed" if not self.stopped else f"safe_stop: {self.stop_reason}",
                          stop_reason=self.stop_reason, arrays=cut, counters=port.counters(),
                          e2e=port.e2e_counts(), events=list(self.events), wall_s=wall, sim_s=k * self.period,
                          cpu_s=cpu)

    def _cycles(self, cyc: CycleLog, wall_start: float) -> int:
        """The cycles; returns how many ran.  An exception here is the caller's safe stop."""
        exp = self.exp
        n_dof = len(exp.selection)
        settle_ticks = round(exp.settle_s * exp.rate_hz)
        n_cycles = settle_ticks + round(exp.duration_s * exp.rate_hz)
        port, ctl, lim = self.port, self.controller, self.limits
        traj = exp.trajectory
        sel = exp.selection
        task = self.task
        rec = self.recorder
        names = ("q1", "q2")[:n_dof] if n_dof <= 2 else tuple(f"q{i + 1}" for i in range(n_dof))
        # one queue entry per cycle; the recorder thread builds the six messages (logs/taps.py)
        put_cycle = cycle_recorder(rec, names, sel) if rec is not None else None
        if task is not None and rec is not None:
            put_cycle = task_cycle_recorder(rec, names)     # S per phase, and the phase (logs/taps.py)
        clock = time.perf_counter
        period = self.period
        lockstep = self.lockstep
        wait_budget = period * lim.frame_wait_fraction
        sensor_timeout_ticks = max(1, math.ceil(lim.sensor_timeout_ms * 1e-3 * exp.rate_hz))
        status_timeout_ticks = max(1, math.ceil(lim.status_timeout_ms * 1e-3 * exp.rate_hz))
        e2e_window_ticks = max(1, round(lim.e2e_window_s * exp.rate_hz))
        truth_contact = self.truth_contact
        # monitors that do not trust the calibration alone (module docstring)
        wrist = port.wrist
        stuck_samples = max(STUCK_MIN_SAMPLES, math.ceil(lim.stuck_gauge_ms * 1e-3 * exp.rate_hz))
        stuck_stride = max(1, stuck_samples // STUCK_MIN_SAMPLES)   # compare every stride-th sample (cost)
        stuck_checks = math.ceil(stuck_samples / stuck_stride)
        stuck_k = 0
        stuck_run = [0] * 8            # checks in a row each gauge's count equalled the one a stride before
        stuck_moving = [0] * 8         # ... of which at least half of the others moved
        snap = None
        ref_x = ref_y = None
        ref_x0 = ref_y0 = 0.0
        if wrist.calibration is not None:
            ref_x, ref_x0, ref_y, ref_y0 = _planar_terms(cal_mod.design_reference(wrist.calibration, self.design))
        plaus_abs = lim.plausibility_force_N

        log = cyc.add
        # enable the device; the loop waits for it to report ENABLED (and asks again if need be)
        port.request(Request.ENABLE)
        enable_sent_tick = 0
        enable_retry_ticks = max(1, round(0.02 * exp.rate_hz))
        last_tau = (0.0,) * n_dof
        x_c = f_c = x_d = f_d = (math.nan,) * n_dof
        q = (math.nan, math.nan)
        f_h = (0.0, 0.0)
        last_good_tick = 0
        last_status_samples = port.status.samples
        last_status_tick = 0
        e2e_marks: deque[tuple[int, int]] = deque()
        e2e_base = port.e2e_errors()
        self._encode_errors0 = getattr(port, "encode_errors", 0)
        enabled = False
        start_checked = task is not None       # a task's strategy approaches from where the peg is
        start_tol = lim.start_tolerance_m
        next_start = wall_start
        prev_start = wall_start
        k = 0
        tick = 0
        late = missed_total = 0
        while k < n_cycles:
            self._k = k
            # ---- schedule: absolute deadlines; a stall skips ticks rather than queueing them
            if not lockstep:
                now = clock()
                if now < next_start:
                    if next_start - now > 0.0004:
                        time.sleep(next_start - now - 0.0003)
                    while clock() < next_start:
                        time.sleep(0)   # yield the GIL: the rig's node and the recorder share it
                    start = clock()
                else:
                    start = now
                    behind = int((now - next_start) / period)
                    if behind:
                        tick += behind
                        next_start += behind * period
                lateness = start - next_start
                if lateness > 0.1 * period:
                    late += 1
            else:
                start = clock()
                lateness = 0.0
            self.tick = tick
            t_exp = (tick - settle_ticks) * period
            if self.stop.reason:
                self._safe_stop(self.stop.reason)
                break
            # ---- read
            port.send_sync(tick)
            t_sync = clock()
            deadline = (t_sync + self.frame_timeout_s) if lockstep else (next_start + wait_budget)
            got = port.wait_for_tick(tick, deadline, clock, self.idle)
            t_in = clock()
            reason = ""
            if got:
                if task is None:
                    q = (port.encoders.q1, port.encoders.q2)
                    f_h = wrist.planar_force()
                else:
                    q, f_h = task.read(port)
                last_good_tick = tick
                missed = 0
                counts = wrist.counts
                # ---- sensor monitors: a stuck gauge, and the wrench against the design
                stuck_k += 1
                if stuck_k >= stuck_stride:              # every stride-th sample, against the one a stride ago
                    stuck_k = 0
                    if snap is not None:
                        same = [a == b for a, b in zip(counts, snap)]
                        moved = same.count(False) >= 4   # at least half of the others moved
                        for i, eq in enumerate(same):
                            if eq:
                                stuck_run[i] += 1
                                if moved:
                                    stuck_moving[i] += 1
                            elif stuck_run[i]:
                                stuck_run[i] = stuck_moving[i] = 0
                        worst = max(stuck_run)
                        if worst >= stuck_checks:
                            i = stuck_run.index(worst)
                            if 2 * stuck_moving[i] >= worst:   # the others moved in most of those checks
                                reason = (f"sensor fault: gauge {i} stuck at {counts[i]} counts for "
                                          f"{worst * stuck_stride} samples ({worst * stuck_stride * period * 1e3:.0f} ms)"
                                          f" while the others moved")
                    snap = counts
                if ref_x is not None and not reason:
                    rx, ry = ref_x0, ref_y0
                    for i, c in ref_x:
                        rx += c * counts[i]
                    for i, c in ref_y:
                        ry += c * counts[i]
                    dx, dy = rx - f_h[0], ry - f_h[1]
                    big = max(rx * rx + ry * ry, f_h[0] * f_h[0] + f_h[1] * f_h[1])
                    lim_d = plaus_abs + PLAUSIBILITY_REL * math.sqrt(big)
                    if dx * dx + dy * dy > lim_d * lim_d:
                        reason = (f"sensor fault: implausible wrench: the calibration gives "
                                  f"({f_h[0]:.1f}, {f_h[1]:.1f}) N, the wrist's design ({rx:.1f}, {ry:.1f}) N "
                                  f"from the same counts")
            else:
                missed = 1
                missed_total += 1
            if port.status.samples != last_status_samples:
                last_status_samples = port.status.samples
                last_status_tick = tick
            # ---- monitors (any -> safe stop)
            if reason:
                pass
            elif tick - last_good_tick >= sensor_timeout_ticks:
                reason = f"sensor frames missing for {(tick - last_good_tick) * period * 1e3:.0f} ms"
            elif port.status.estop:
                reason = "emergency stop from the device"
            elif port.status.state == _FAULT and port.status.samples:
                reason = f"device fault: {port.status.fault.name.lower()}"
            elif tick - last_status_tick >= status_timeout_ticks:
                reason = f"device heartbeat missing for {(tick - last_status_tick) * period * 1e3:.0f} ms"
            else:
                errs = port.e2e_errors() - e2e_base
                e2e_marks.append((tick, errs))
                while e2e_marks and e2e_marks[0][0] <= tick - e2e_window_ticks:
                    e2e_marks.popleft()
                if errs - e2e_marks[0][1] > lim.e2e_errors_max:
                    reason = f"{errs - e2e_marks[0][1]} E2E errors within {lim.e2e_window_s:g} s"
            if not enabled and not reason:
                if got and port.status.state == _ENABLED:
                    ctl.reset(q, f_h)   # references re-seeded from the measured state
                    enabled = True
                elif tick - enable_sent_tick >= status_timeout_ticks:
                    reason = (f"the device did not enable within {lim.status_timeout_ms:g} ms "
                              f"(it reports {port.status.state.name.lower()}"
                              f"{', fault ' + port.status.fault.name.lower() if port.status.fault else ''})")
                elif tick % enable_retry_ticks == enable_retry_ticks - 1:
                    port.request(Request.ENABLE)   # a lost request is sent again
            # ---- update
            if not enabled:
                # not enabled yet (no sample, or the device not yet enabled): zero torque, no step
                port.send_command(tick, 0.0, 0.0, False)
                if reason:
                    self._safe_stop(reason)
                    break
                prev_start = start
                next_start += period
                tick += 1
                continue
            if not got and not reason:
                # no sample this tick: hold the last command (the device would too) and do not step
                # the controller on a stale sample (its finite differences would see 0, then 2 steps)
                port.send_command(tick, last_tau[0], last_tau[1], True, *last_tau[2:])
                t_cmd = clock()
                log((t_exp, tick, x_c, f_c, x_d, f_d, last_tau,
                     truth_contact() if truth_contact is not None else False,
                     int((start - prev_start) * NS), int(lateness * NS), 0, int((t_cmd - t_sync) * NS), 1))
                prev_start = start
                next_start += period
                tick += 1
                k += 1
                continue
            if task is None:
                te = t_exp if t_exp > 0.0 else 0.0
                x_d, xd_d, f_d = traj.sample(te)
                if t_exp < 0.0:
                    xd_d = (0.0,) * n_dof
            else:
                x_d, xd_d, f_d = task.step(t_exp, q, f_h)
                if task.note:
                    self._event(20, task.note)
                if task.end:
                    if reason:
                        pass
                    elif task.end == "done":
                        self._k = k
                        self._finish_cleanly()
                        break
                    else:
                        reason = task.end
                if reason:
                    self._safe_stop(reason)
                    break
                if task.controller is not ctl:   # the phase's S (or gains) differ: rebuilt and re-seeded
                    ctl = self.controller = task.controller
            out = ctl.step(q, f_h, x_d, xd_d, f_d)
            x_c, f_c = out.x_C, out.f_C
            if not start_checked and not reason:
                start_checked = True
                reason = _start_mismatch(x_d, x_c, sel, start_tol)
            if not reason:
                if task is not None:
                    reason = task.check(q, out)
                elif out.fault:
                    reason = f"controller fault {out.fault}"
                elif not math.hypot(*f_c) <= lim.force_max:    # (a NaN fails this too)
                    reason = (f"contact force {math.hypot(*f_c):.1f} N above the limit {lim.force_max:g} N"
                              if math.hypot(*f_c) > lim.force_max else f"contact force not finite {tuple(f_c)!r}")
                elif not (lim.workspace_x[0] <= x_c[0] <= lim.workspace_x[1]
                          and lim.workspace_y[0] <= x_c[1] <= lim.workspace_y[1]):
                    reason = f"hand at C ({x_c[0]:.3f}, {x_c[1]:.3f}) m outside the workspace box"
                elif not (lim.joint_q1[0] <= q[0] <= lim.joint_q1[1] and lim.joint_q2[0] <= q[1] <= lim.joint_q2[1]):
                    reason = f"joint beyond its limits: q = ({q[0]:.4f} rad, {q[1]:.4f} m)"
            if reason:
                self._safe_stop(reason)
                break
            # ---- write
            tau = last_tau = out.tau
            if not port.send_command(tick, tau[0], tau[1], enabled, *tau[2:]) and self._unencodable(port):
                # a torque the contract cannot carry (NaN, beyond the DBC's range) is never sent: not a
                # bus hiccup for the device's watchdog to notice cycles later, the one safe stop now
                self._safe_stop(f"command not sent: {self._unencodable(port)}")
                break
            t_cmd = clock()
            # ---- bookkeeping (one tuple per cycle; the recorder thread does the encoding)
            period_ns = int((start - prev_start) * NS)
            lateness_ns = int(lateness * NS)
            compute_ns = int((t_cmd - t_in) * NS)
            latency_ns = int((t_cmd - t_sync) * NS)
            log((t_exp, tick, x_c, f_c, x_d, f_d, tau, truth_contact() if truth_contact is not None else False,
                 period_ns, lateness_ns, compute_ns, latency_ns, missed))
            if put_cycle is not None:
                row = (q, tau, f_h, wrist.counts, tick, x_d, f_d, x_c, f_c, out.x_err, out.f_err, out.tau_p,
                       out.tau_f, period_ns, lateness_ns, compute_ns, latency_ns, missed)
                put_cycle(self.stamp_ns(), row if task is None else row + task.row())
            live = self.live
            live["t"] = t_exp
            live["late"] = late
            live["missed"] = missed_total
            live["f_err"] = out.f_err[0]
            live["x_err"] = out.x_err[1] if n_dof > 1 else 0.0
            live["cycles"] = k + 1
            prev_start = start
            next_start += period
            tick += 1
            k += 1
        else:
            self._k = k
            if task is None:
                self._finish_cleanly()
            else:          # the task's own end is "done" or a phase's timeout: running out of time is neither
                self._safe_stop(f"duration_s ({exp.duration_s:g} s) reached in phase {task.names[task.phase]} "
                                f"before the task ended")
        self._k = k
        return k

    def emergency_stop(self) -> None:
        """The operator's emergency stop: the device is told at once; the loop stops at its next cycle."""
        self.port.send_command(self.tick, 0.0, 0.0, False)
        self.port.send_estop(EStopReason.OPERATOR)
        self.stop("emergency stop (operator)")

    def _finish_cleanly(self) -> None:
        """End of the run: zero torque, disable; not a fault."""
        self.port.send_command(self.tick + 1, 0.0, 0.0, False)
        self.port.request(Request.DISABLE)
        self._event(20, "run completed")

    def _unencodable(self, port) -> str:
        """The port's last encode error since the loop began ("" none: a failed send was the bus's)."""
        if getattr(port, "encode_errors", 0) <= self._encode_errors0:
            return ""
        ev = next((e for e in reversed(port.events) if e.detail.startswith("encode ")), None)
        return ev.detail if ev is not None else "a torque the contract cannot encode"

    def _safe_stop(self, reason: str, detail: str = "") -> None:
        """Zero torque, disable, latch, record the event with the last cycles (and a traceback, if any).

        The one way out of the cycle other than completion.  Each step is tried
        on its own, so a broken tap, codec or recorder cannot keep torque on:
        a send that raises is retried once without the port's tap.
        """
        self.stopped = True
        if not self.stop_reason:
            self.stop_reason = reason
        notes = self._zero_and_disable()
        log = getattr(self, "_log", None)
        rows = log.last(5) if log is not None else []
        try:
            # every DOF (a 3-joint task's theta, Mz and tau3 too; the 2-DOF text is unchanged)
            last = "; ".join(f"t={r[0]:.4f} F=({_fmt(r[3], '.2f')}) X=({_fmt(r[2], '.4f')}) "
                             f"tau=({_fmt(r[6], '.2f')})" for r in rows)
        except (TypeError, ValueError, IndexError):
            last = ""
        msg = f"safe stop: {reason}" + (f" | last cycles: {last}" if last else "")
        if notes:
            msg += " | " + "; ".join(notes)
        if detail:
            msg += "\n" + detail.rstrip()
        self._event(40, msg)
        if self.idle is not None:
            try:
                self.idle()   # let the embedded peer see the zero command and the disable now
            except Exception:   # noqa: BLE001 - the peer's own failure; the command is on the bus
                pass

    def _zero_and_disable(self) -> list[str]:
        """Zero torque + disable on the bus; what could not be done, as notes."""
        port = self.port
        notes = []
        for what, send in (("zero command", lambda: port.send_command(self.tick, 0.0, 0.0, False)),
                           ("disable request", lambda: port.request(Request.DISABLE))):
            try:
                send()
                continue
            except Exception as exc:   # noqa: BLE001
                first = exc
            port.tap = None            # the tap (the recorder) may be what fails: the bus first
            try:
                send()
                notes.append(f"{what} sent without the frame tap ({type(first).__name__}: {first})")
            except Exception as exc:   # noqa: BLE001
                notes.append(f"{what} could not be sent ({type(exc).__name__}: {exc}); the device's "
                             f"watchdog is the backstop")
        return notes

    def _event(self, level: int, msg: str) -> None:
        self.events.append(msg)
        if self.recorder is not None:
            try:
                self.recorder.log_event(self.stamp_ns(), level, "loop", msg)
            except Exception as exc:   # noqa: BLE001 - the event stays in the summary
                self.events.append(f"the event could not be recorded: {type(exc).__name__}: {exc}")


def _start_mismatch(x_d, x_c, selection, tolerance: float) -> str:
    """The hand's measured ^C X against the trajectory's start along the position-controlled DOFs (S = 0):
    the reason not to apply the first torque, or "" (a NaN position fails too)."""
    for i, s in enumerate(selection):
        if s:
            continue
        d = abs(x_d[i] - x_c[i])
        if not d <= tolerance:
            return (f"start pose: the hand is {d * 1e3:.1f} mm from the trajectory's start along C-{'XYZ'[i] if i < 3 else i}"
                    f" (limits.start_tolerance_m = {tolerance:g} m): move it there, or start the trajectory "
                    f"where it is")
    return ""


def _planar_terms(cal: "cal_mod.Calibration"):
    """(Fx terms, Fx offset, Fy terms, Fy offset) of wrench = C (g - b), each term (gauge, coefficient),
    zeros left out: the design's matrix is sparse (Fx from 2 gauges, Fy from 2), so this costs 4 products."""
    c = cal.C
    off = c @ cal.b

    def terms(row):
        big = float(np.max(np.abs(row)))
        return tuple((i, float(v)) for i, v in enumerate(row) if abs(v) > 1e-9 * big)
    return terms(c[0]), -float(off[0]), terms(c[1]), -float(off[1])


def _columns(rows: list[tuple], n_dof: int) -> dict[str, np.ndarray]:
    """The per-cycle tuples as one array per column (hil/cyclelog.py)."""
    return columns(rows, n_dof)


def install_signal_handlers(stop: StopRequest) -> dict:
    """SIGINT / SIGTERM -> safe stop, then a clean exit with the recording complete.

    Returns the handlers it replaced ({signum: handler}), for the caller to put back.
    """
    def handler(signum, frame):  # noqa: ARG001
        stop(f"{signal.Signals(signum).name} received")
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        previous[signum] = signal.getsignal(signum)
        signal.signal(signum, handler)
    from hybrid_hil.hil import PENDING_SIGNALS
    if PENDING_SIGNALS:     # a Ctrl-C before these handlers whose KeyboardInterrupt was lost (hil/cli.py)
        stop(PENDING_SIGNALS[0])
        PENDING_SIGNALS.clear()
    return previous
