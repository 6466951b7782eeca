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
the event recorded with the last cycles.  SIGINT / SIGTERM ask for the same.
"""
from __future__ import annotations

import gc
import math
import os
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hybrid_hil.drivers.ports import ControllerPort, DeviceState, EStopReason, Request
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import Experiment, Limits

NS = 1_000_000_000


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


class StopRequest:
    """Set from a signal handler or another thread; read once per cycle."""

    def __init__(self) -> None:
        self.reason = ""

    def __call__(self, reason: str) -> None:
        if not self.reason:
            self.reason = reason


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


class ControlLoop:
    """Runs one experiment over a ControllerPort.  Construct, then ``run()``."""

    def __init__(self, port: ControllerPort, controller: HybridController, experiment: Experiment, *,
                 lockstep: bool, recorder=None, idle: Callable[[], int] | None = None,
                 frame_timeout_s: float = 0.5, stop: StopRequest | None = None,
                 truth_contact: Callable[[], bool] | None = None) -> None:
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
        self.period = 1.0 / experiment.rate_hz
        self.period_ns = round(self.period * NS)
        self.tick = 0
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
        settle_ticks = round(exp.settle_s * exp.rate_hz)
        n_cycles = settle_ticks + round(exp.duration_s * exp.rate_hz)
        port, ctl, lim = self.port, self.controller, self.limits
        traj = exp.trajectory
        sel = exp.selection
        rec = self.recorder
        put = rec.put if rec is not None else None
        names = ("q1", "q2")[:n_dof] if n_dof <= 2 else tuple(f"q{i + 1}" for i in range(n_dof))
        clock = time.perf_counter
        period = self.period
        lockstep = self.lockstep
        wait_budget = period * lim.frame_wait_fraction
        sensor_timeout_ticks = max(1, math.ceil(lim.sensor_timeout_ms * 1e-3 * exp.rate_hz))
        status_timeout_ticks = max(1, math.ceil(lim.status_timeout_ms * 1e-3 * exp.rate_hz))
        e2e_window_ticks = max(1, round(lim.e2e_window_s * exp.rate_hz))
        truth_contact = self.truth_contact

        rows: list[tuple] = []          # one plain tuple per cycle; arrays are built after the run
        log = rows.append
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
        enabled = False
        wall_start = clock()
        next_start = wall_start
        prev_start = wall_start
        k = 0
        tick = 0
        late = missed_total = 0
        while k < n_cycles:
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
                self._safe_stop(self.stop.reason, rows)
                break
            # ---- read
            port.send_sync(tick)
            t_sync = clock()
            deadline = (t_sync + self.frame_timeout_s) if lockstep else (next_start + wait_budget)
            got = port.wait_for_tick(tick, deadline, clock, self.idle)
            t_in = clock()
            if got:
                q = (port.encoders.q1, port.encoders.q2)
                f_h = port.wrist.planar_force()
                last_good_tick = tick
                missed = 0
            else:
                missed = 1
                missed_total += 1
            if port.status.samples != last_status_samples:
                last_status_samples = port.status.samples
                last_status_tick = tick
            # ---- monitors (any -> safe stop)
            reason = ""
            if tick - last_good_tick >= sensor_timeout_ticks:
                reason = f"sensor frames missing for {(tick - last_good_tick) * period * 1e3:.0f} ms"
            elif port.status.estop:
                reason = "emergency stop from the device"
            elif port.status.state == DeviceState.FAULT and port.status.samples:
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
                if got and port.status.state == DeviceState.ENABLED:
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
                    self._safe_stop(reason, rows)
                    break
                prev_start = start
                next_start += period
                tick += 1
                continue
            if not got and not reason:
                # no sample this tick: hold the last command (the device would too) and do not step
                # the controller on a stale sample (its finite differences would see 0, then 2 steps)
                port.send_command(tick, last_tau[0], last_tau[1], True)
                t_cmd = clock()
                log((t_exp, tick, x_c, f_c, x_d, f_d, last_tau,
                     truth_contact() if truth_contact is not None else False,
                     int((start - prev_start) * NS), int(lateness * NS), 0, int((t_cmd - t_sync) * NS), 1))
                prev_start = start
                next_start += period
                tick += 1
                k += 1
                continue
            te = t_exp if t_exp > 0.0 else 0.0
            x_d, xd_d, f_d = traj.sample(te)
            if t_exp < 0.0:
                xd_d = (0.0,) * n_dof
            out = ctl.step(q, f_h, x_d, xd_d, f_d)
            x_c, f_c = out.x_C, out.f_C
            if not reason:
                if out.fault:
                    reason = f"controller fault {out.fault}"
                elif math.hypot(*f_c) > lim.force_max:
                    reason = f"contact force {math.hypot(*f_c):.1f} N above the limit {lim.force_max:g} N"
                elif not (lim.workspace_x[0] <= x_c[0] <= lim.workspace_x[1]
                          and lim.workspace_y[0] <= x_c[1] <= lim.workspace_y[1]):
                    reason = f"hand at C ({x_c[0]:.3f}, {x_c[1]:.3f}) m outside the workspace box"
                elif not (lim.joint_q1[0] <= q[0] <= lim.joint_q1[1] and lim.joint_q2[0] <= q[1] <= lim.joint_q2[1]):
                    reason = f"joint beyond its limits: q = ({q[0]:.4f} rad, {q[1]:.4f} m)"
            if reason:
                self._safe_stop(reason, rows)
                break
            # ---- write
            tau = last_tau = out.tau
            port.send_command(tick, tau[0], tau[1], enabled)
            t_cmd = clock()
            # ---- bookkeeping (one tuple per cycle; the recorder thread does the encoding)
            period_ns = int((start - prev_start) * NS)
            lateness_ns = int(lateness * NS)
            compute_ns = int((t_cmd - t_in) * NS)
            latency_ns = int((t_cmd - t_sync) * NS)
            log((t_exp, tick, x_c, f_c, x_d, f_d, tau, truth_contact() if truth_contact is not None else False,
                 period_ns, lateness_ns, compute_ns, latency_ns, missed))
            if put is not None:
                ts = self.stamp_ns()
                put("joint_states", ts, (names, q, (), ()))
                put("joint_commands", ts, (names, (), (), tau))
                put("wrench", ts, (f_h[0], f_h[1], 0.0, 0.0, 0.0, 0.0))
                put("gauges", ts, port.wrist.counts)
                put("controller", ts, (tick, sel, x_d, f_d, x_c, f_c,
                                       tuple((1 - s) * e for s, e in zip(sel, out.x_err)),
                                       tuple(s * e for s, e in zip(sel, out.f_err)),
                                       out.tau_p, out.tau_f, tau))
                put("timing", ts, (tick, period_ns, lateness_ns, compute_ns, latency_ns, missed, 0))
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
            self._finish_cleanly()
        wall = clock() - wall_start
        cut = _columns(rows, n_dof)
        return LoopResult(cycles=k, status="completed" if not self.stopped else f"safe_stop: {self.stop_reason}",
                          stop_reason=self.stop_reason, arrays=cut, counters=port.counters(),
                          e2e=port.e2e_counts(), events=list(self.events), wall_s=wall, sim_s=k * period)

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

    def _safe_stop(self, reason: str, rows: list[tuple]) -> None:
        """Zero torque, disable, latch, record the event with the last cycles."""
        port = self.port
        port.send_command(self.tick, 0.0, 0.0, False)
        port.request(Request.DISABLE)
        self.stopped = True
        self.stop_reason = reason
        last = "; ".join(f"t={r[0]:.4f} F=({r[3][0]:.2f},{r[3][-1]:.2f}) X=({r[2][0]:.4f},{r[2][-1]:.4f}) "
                         f"tau=({r[6][0]:.2f},{r[6][-1]:.2f})" for r in rows[-5:])
        self._event(40, f"safe stop: {reason}" + (f" | last cycles: {last}" if last else ""))
        if self.idle is not None:
            self.idle()   # let the embedded peer see the zero command and the disable now

    def _event(self, level: int, msg: str) -> None:
        self.events.append(msg)
        if self.recorder is not None:
            self.recorder.log_event(self.stamp_ns(), level, "loop", msg)


COLUMNS = ("t", "tick", "x", "f", "x_d", "f_d", "tau", "contact",
           "period_ns", "lateness_ns", "compute_ns", "latency_ns", "missed")


def _columns(rows: list[tuple], n_dof: int) -> dict[str, np.ndarray]:
    """The per-cycle tuples as one array per column (vectors as n x N arrays)."""
    if not rows:
        empty = {c: np.zeros(0) for c in COLUMNS}
        for c in ("x", "f", "x_d", "f_d", "tau"):
            empty[c] = np.zeros((0, n_dof))
        return empty
    cols = list(zip(*rows))
    out = {}
    for name, col in zip(COLUMNS, cols):
        if name in ("x", "f", "x_d", "f_d", "tau"):
            out[name] = np.asarray(col, dtype=float).reshape(len(rows), -1)
        elif name == "contact":
            out[name] = np.asarray(col, dtype=bool)
        elif name == "t":
            out[name] = np.asarray(col, dtype=float)
        else:
            out[name] = np.asarray(col, dtype=np.int64)
    return out


def install_signal_handlers(stop: StopRequest) -> None:
    """SIGINT / SIGTERM -> safe stop, then a clean exit with the recording complete."""
    def handler(signum, frame):  # noqa: ARG001
        stop(f"{signal.Signals(signum).name} received")
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
