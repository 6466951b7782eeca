"""``hil run fig11``: the peg-in-hole task (hil/fig11.py) on the bus: the 3-joint rig, the loop, the strategy.

The same run as every experiment's: the embedded rig (hil/rig.py) with the 3-joint node
(sim_node/node3.py) as a real peer on an in-process CAN FD bus (drivers/contract.py
``CYCLE3_FD``), the wrist calibrated on the rig's fixture and tared against the unloaded hand,
the control loop (hil/loop.py ``ControlLoop``: SYNC -> frames -> step -> command, its monitors,
its one safe stop) and the recorder.  In place of the trajectories the loop is given a
``StrategyTask``: per cycle it reads q1..q3 and (Fx, Fy, Mz) through the drivers
(drivers/arm3_port.py), steps the strategy (hil/strategy.py) on the measured ^C X and ^C F,
rebuilds the N = 3 hybrid controller where a phase's S (or gains) change (re-seeded from the
measured state), and ends the run: ``done`` (the clean end), or a phase past its timeout (the
safe stop, its reason naming the phase).

Recorded besides every run's topics: ``task`` (the phase per cycle; each phase entry is also an
event) and ``peg_truth`` (the peg's pose, the depth, the wall penetration: sim_node/peg.py).
Lockstep only: the 3-joint plant integrates at 200 kHz, slower than real time on a loaded host.
"""
from __future__ import annotations

import functools
import json
import math
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.arm3 import Arm3Kinematics
from hybrid_hil.drivers.arm3_port import ControllerPort3
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import Limits, overrides_to_metadata
from hybrid_hil.hil.fig11 import PegRun, PegTask, _pose_c, _wrench_c, load_task
from hybrid_hil.hil.loop import ControlLoop, StartupInterrupted, StopRequest, install_signal_handlers
from hybrid_hil.hil.strategy import StrategyRunner
from hybrid_hil.hil.summary import timing_stats
from hybrid_hil.sim_node.config import NodeParams, SimConfig
from hybrid_hil.sim_node.node3 import Rig3, SimNode3


class StrategyTask:
    """The loop's task hook (hil/loop.py ``ControlLoop(task=...)``): the strategy in place of trajectories."""

    def __init__(self, task: PegTask, dt: float, joint_q3: tuple[float, float] = (-1.5, 1.5),
                 joint_q1: tuple[float, float] = (-2.0, 2.0), joint_q2: tuple[float, float] = (0.25, 1.4)) -> None:
        self.task = task
        self.kin = Arm3Kinematics(task.model_geometry)
        self.runner = StrategyRunner(task.strategy, dt)
        self.names = tuple(p.name for p in task.strategy.phases)
        p0 = task.strategy.phases[0]
        self.controller = self._build(p0)
        self._sel = (p0.selection, p0.controller)
        self.phase = 0
        self.note = ""
        """An event for the loop to record this cycle ("" none): a phase entered, the task done."""
        self.end = ""
        """"" running, "done", or the safe stop's reason (a phase timed out)."""
        self.limits = (joint_q1, joint_q2, joint_q3)
        self.ticks: list[tuple[float, int]] = []
        """(experiment time, phase index) of every cycle the strategy stepped."""

    @property
    def selection(self) -> tuple[int, ...]:
        """S of the phase in force (what the loop records with the controller's state)."""
        return self.task.strategy.phases[self.phase].selection

    def _build(self, phase) -> HybridController:
        return HybridController(self.task.controller_params(phase.selection, phase.controller), kinematics=self.kin)

    def read(self, port: ControllerPort3):
        return port.joints(), port.task_wrench()

    def step(self, t: float, q, f_h):
        task = self.task
        cmd = self.runner.step(t, _pose_c(self.kin, q, task.frame), _wrench_c(self.kin, q, f_h, task.frame))
        p = task.strategy.phases[cmd.phase]
        self.note = ""
        if cmd.changed:
            self.note = f"phase {p.name}: S = {list(p.selection)} at t = {t:.3f} s"
            if (p.selection, p.controller) != self._sel:
                ctl = self._build(p)
                ctl.reset(q, f_h)
                self.controller = ctl
                self._sel = (p.selection, p.controller)
        if cmd.timed_out:
            self.end = f"phase {p.name} timed out after {p.timeout_s:g} s"
        elif cmd.done:
            self.end = "done"
            self.note = f"task done at t = {t:.3f} s"
        self.phase = cmd.phase
        self.ticks.append((t, cmd.phase))
        return cmd.x_d, cmd.xd_d, cmd.f_d

    def check(self, q, out) -> str:
        """The task's monitors (in place of the 2-DOF experiments' force / workspace / joint checks)."""
        name = self.names[self.phase]
        lim = self.task.limits
        if out.fault:
            return f"controller fault {out.fault} in phase {name}"
        f = math.hypot(out.f_C[0], out.f_C[1])
        if not f <= lim.force_max:       # (a NaN fails this too: never passed as "below the limit")
            if f > lim.force_max:
                return f"contact force {f:.1f} N above the limit {lim.force_max:g} N in phase {name}"
            return f"contact force not finite ({out.f_C[0]!r}, {out.f_C[1]!r}) in phase {name}"
        if not abs(out.f_C[2]) <= lim.moment_max:
            if abs(out.f_C[2]) > lim.moment_max:
                return f"moment {out.f_C[2]:.2f} N m above the limit {lim.moment_max:g} N m in phase {name}"
            return f"moment not finite ({out.f_C[2]!r}) in phase {name}"
        for i, (lo, hi) in enumerate(self.limits):
            if not lo <= q[i] <= hi:
                return f"joint q{i + 1} = {q[i]:.4f} beyond its limits [{lo:g}, {hi:g}] in phase {name}"
        return ""

    def row(self) -> tuple:
        """What the loop's cycle record carries for the task (logs/taps.py ``task_cycle_recorder``):
        the phase's S, its index and its name."""
        p = self.phase
        return (self.task.strategy.phases[p].selection, p, self.names[p])


@dataclass
class _LoopSpec:
    """What ControlLoop reads of an experiment, for a task (its S and limits come from the strategy)."""

    name: str
    rate_hz: float
    duration_s: float
    selection: tuple[int, ...] = (0, 0, 0)
    settle_s: float = 0.0
    trajectory: object = None
    limits: Limits = field(default_factory=Limits)


class PegTruthLog:
    """The node's truth hook for the peg rig: every SYNC's truth into the recorder (``peg_truth``) and, once
    armed (the loop running), into arrays for the run's metrics."""

    def __init__(self, recorder, stamp, block_angle: float) -> None:
        self.put = recorder.put if recorder is not None else None
        self.stamp = stamp
        self.block_angle = block_angle
        self.armed = False
        self.rows: list[tuple] = []

    def __call__(self, t, out, tau, node) -> None:
        wall, net, normal = node.last_stats
        tilt = out.tip[2] - self.block_angle
        if self.put is not None:
            self.put("peg_truth", self.stamp(), (out.tip, out.depth, out.lateral, tilt, out.contacts, wall, normal, net))
        if self.armed:
            self.rows.append((node.tick, out.depth, out.lateral, tilt, out.contacts, wall, net, normal))


def rig_for(task: PegTask) -> tuple[SimConfig, Rig3, PegTask]:
    """The embedded rig of ``hil run``: the node's config, the 3-joint rig, and the task with its true hole."""
    task_h = task.with_hole(task.hole_offset, task.hole_tilt)
    wrist = replace(task.wrist, seed=task.seed, hand_mass=task.sim.M3)
    sim = SimConfig(wrist=wrist, node=NodeParams(clock="lockstep", rate_hz=task.rate_hz))
    rig = Rig3(plant=task_h.sim, start_tip=task.start_tip(), encoder_resolution=task.encoder_resolution)
    return sim, rig, task_h


def task_metrics(task: PegTask, result, strategy: StrategyTask, truth: PegTruthLog) -> dict:
    """The run's Fig 11 metrics (hil/fig11.py ``PegRun.metrics``) from the loop's cycles and the rig's truth."""
    a = result.arrays
    if not strategy.ticks or a["t"].size == 0 or not truth.rows:
        return {}
    rows = np.array(truth.rows, dtype=float)
    by_tick = {int(r[0]): i for i, r in enumerate(rows)}
    ticks = a["tick"]
    idx = np.array([by_tick.get(int(k) & 0xFFFFFFFF, -1) for k in ticks])
    ok = idx >= 0
    idx = idx[ok]
    t = a["t"][ok]
    tmap = dict(strategy.ticks)
    phase = np.array([tmap.get(float(tt), 0) for tt in t], dtype=np.int64)
    status = "done" if result.status == "completed" else result.status
    run = PegRun(t=t, phase=phase, x_C=a["x"][ok], f_C=a["f"][ok], x_d=a["x_d"][ok], f_d=a["f_d"][ok],
                 tau=a["tau"][ok], depth=rows[idx, 1], lateral=rows[idx, 2], tilt=rows[idx, 3],
                 contacts=rows[idx, 4].astype(np.int64), wall_pen=rows[idx, 5], contact_force=rows[idx, 6],
                 normal_force=rows[idx, 7], status=status, phases=list(strategy.runner.transitions),
                 phase_names=strategy.names, hole=(task.hole_offset, task.hole_tilt))
    m = run.metrics(task.depth_goal)
    m["depth_goal_mm"] = task.depth_goal * 1e3
    m["task_status"] = m.pop("status")      # ("status" is the run's: completed / safe_stop, e.g. in hil sweep's table)
    return m


def _task_overrides(args) -> list[str]:
    sets = list(args.set)
    if args.rate is not None:
        sets.append(f"rate_hz={args.rate}")
    if args.duration is not None:
        sets.append(f"duration_s={args.duration}")
    return sets


def main(args) -> int:
    """``hil run TASK`` (the CLI's run, for a name under hil/tasks)."""
    from hybrid_hil.drivers.errors import UsageError
    refused = [f"--{o} {v}" for o, v in (("clock", "wall"), ("device", "cia402")) if getattr(args, o, None) == v]
    refused += [f"--{o.replace('_', '-')}" for o in ("interface", "channel", "bitrate", "bus_option")
                if getattr(args, o, None)]
    if refused:
        raise UsageError(f"hil run {args.experiment}: {', '.join(refused)}: the 3-joint task runs on the embedded "
                         f"rig, in lockstep, only")
    ignored = [f"--{o.replace('_', '-')}" for o in ("preset", "calibration", "live", "frame_deadline")
               if getattr(args, o, None) is not None]
    ignored += [f"--{o.replace('_', '-')}" for o, default in (("live_host", "127.0.0.1"), ("live_rate", 250.0))
                if getattr(args, o, default) != default]
    if ignored:
        raise UsageError(f"hil run {args.experiment}: {', '.join(ignored)}: not for a task (its controller is the "
                         f"task file's, the wrist is calibrated on the rig's fixture, lockstep has no deadline, "
                         f"no live view yet)")
    if getattr(args, "realtime", False):
        from hybrid_hil.hil.loop import apply_realtime
        apply_realtime(lambda m: print(f"hil: warning: {m}", file=sys.stderr))
    task = load_task(args.experiment, _task_overrides(args))
    stop = StopRequest()
    previous = install_signal_handlers(stop)
    try:
        return _session(args, task, stop)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _session(args, task: PegTask, stop: StopRequest) -> int:
    out_path = None if args.no_record else (args.out if args.out is not None else _default_out_path(task))
    summary = run_bus(task, out_path, stop=stop, unique=not args.out, overrides=_task_overrides(args),
                      source=args.experiment, status_line=not (args.quiet or args.json), verbose=not args.json)
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        from hybrid_hil.hil.summary import format_table
        print(format_table(summary))
        print("  phases                 " + ", ".join(summary["phases"]))
    if summary["status"] != "completed":
        return 3
    return 4 if summary["incomplete"] else 0


def _default_out_path(task: PegTask) -> str:
    from hybrid_hil.hil.run import _default_out
    return _default_out(task)


def run_bus(task: PegTask, out_path: str | None = None, stop: StopRequest | None = None, unique: bool = False,
            overrides=(), source: str = "fig11", status_line: bool = False, verbose: bool = False) -> dict:
    """One run of ``task`` on the embedded 3-joint rig (module docstring); returns the run's summary.

    ``out_path``: the MCAP recording (None: not recorded).  A user-fixable start-up error (HilError,
    OSError) is raised after the safe stop, as ``hil run`` does."""
    from hybrid_hil.hil.calibrate import calibrate_embedded, collect_no_load
    from hybrid_hil.hil.rig import EmbeddedRig
    from hybrid_hil.hil.run import StatusLine, _first_line, _startup_safe_stop, _user_errors
    from hybrid_hil.logs.taps import frame_tap
    from importlib import resources

    stop = stop or StopRequest()
    warnings: list[str] = []

    def warn(m: str) -> None:
        warnings.append(m)
        print(f"hil: warning: {m}", file=sys.stderr)
    recorder = None
    rig = port = result = None
    user_error: BaseException | None = None
    holder: dict = {}
    stamp = lambda: holder["loop"].stamp_ns() if "loop" in holder else time.time_ns()  # noqa: E731
    sim, rig3, task_h = rig_for(task)
    truth = None
    strategy = None
    try:
        if out_path:
            from hybrid_hil.logs.recorder import Recorder, run_description
            Path(out_path).parent.mkdir(parents=True, exist_ok=True)
            shipped = resources.files("hybrid_hil.hil.tasks").joinpath(f"{source}.yaml")
            text = shipped.read_text() if shipped.is_file() else Path(source).read_text()
            meta, att = run_description(config_yaml=text, experiment=task.name,
                                        extra={"overrides": overrides_to_metadata(overrides), "kind": "task",
                                               "rate_hz": task.rate_hz, "clock": "lockstep",
                                               "depth_goal": task.depth_goal, "tare": "on (200 samples)"})
            recorder = Recorder(out_path, meta, att, backpressure=True, unique=unique, on_error=warn,
                                frame_ids={"can_rx": "can0", "can_tx": "can0"})
            recorder.start()
            out_path = recorder.path
        stop.check()
        tap = frame_tap(recorder, stamp) if recorder is not None else None
        truth = PegTruthLog(recorder, stamp, task_h.sim.peg.block_angle)
        rig = EmbeddedRig(sim, truth=truth, fd=True,
                          on_failure=lambda text: recorder.log_event(stamp(), 40, "sim_node", text) if recorder else None,
                          node_factory=functools.partial(SimNode3, rig=rig3))
        port = ControllerPort3(rig.controller_bus, tap=tap)
        design = cal_mod.nominal_calibration(sim.wrist)
        t_cal = time.perf_counter()
        # the paper's automatic calibration on the rig's fixture (all six axes: Mz is used), then the tare
        calibration = calibrate_embedded(sim, port, rig.idle, task.rate_hz, True, stop=stop)
        cal_mod.check_design(calibration, design)
        if verbose:
            print(f"hil: wrist calibrated on the rig's fixture in {time.perf_counter() - t_cal:.2f} s", file=sys.stderr)
        port.wrist.calibration = calibration
        calibration = cal_mod.tare(calibration, collect_no_load(port, rig.idle, 200, True, task.rate_hz, stop=stop),
                                   design=design)
        port.wrist.calibration = calibration
        if recorder is not None:
            recorder.add_attachment("calibration.yaml", cal_mod.dumps(calibration))
        stop.check()
        strategy = StrategyTask(task, 1.0 / task.rate_hz, joint_q3=rig3.joint_limits_q3)
        spec = _LoopSpec(name=task.name, rate_hz=task.rate_hz, duration_s=task.duration_s)
        node = rig.node
        loop = ControlLoop(port, strategy.controller, spec, lockstep=True, recorder=recorder, idle=rig.idle, stop=stop,
                           truth_contact=lambda: bool(node.last_outputs is not None and node.last_outputs.contacts),
                           frame_timeout_s=0.5, design=design, task=strategy)
        holder["loop"] = loop
        status = StatusLine(loop, port, recorder, quiet=not status_line)
        status.start()
        truth.armed = True
        try:
            result = loop.run()
        finally:
            status.done.set()
            status.join(timeout=1.0)
    except BaseException as exc:   # start-up failed or was interrupted: the same safe stop
        if isinstance(exc, StartupInterrupted):
            reason, detail = str(exc), ""
        elif isinstance(exc, _user_errors()):
            reason, detail = f"start-up refused: {_first_line(exc)}", ""
            user_error = exc
        else:
            reason, detail = f"exception during start-up: {_first_line(exc)}", traceback.format_exc()
        result = _startup_safe_stop(port, recorder, stamp, reason, detail, 3)
        if not isinstance(exc, Exception):
            raise
    finally:
        if rig is not None:
            try:
                rig.close()
            except Exception as exc:   # noqa: BLE001
                warn(f"closing the embedded rig: {_first_line(exc)}")
        if recorder is not None:
            try:
                recorder.close(strict=False)
            except Exception as exc:   # noqa: BLE001
                warn(f"the recording did not close cleanly: {_first_line(exc)}")
    if user_error is not None:
        raise user_error
    incomplete = recorder.incomplete_reason() if recorder is not None else None
    if incomplete:
        warn(incomplete)
    metrics = task_metrics(task, result, strategy, truth) if strategy is not None and truth is not None else {}
    return {
        "experiment": task.name, "preset": "task", "rate_hz": task.rate_hz, "clock": "lockstep",
        "status": result.status, "cycles": result.cycles, "metrics": metrics, "windows": {},
        "phases": [f"{tt:.3f} {n}" for tt, n in strategy.runner.transitions] if strategy is not None else [],
        "hole": {"offset_mm": task.hole_offset * 1e3, "tilt_deg": math.degrees(task.hole_tilt)},
        "timing": timing_stats(result.arrays, 1.0 / task.rate_hz, lockstep=True),
        "speed_x_realtime": (result.sim_s / result.wall_s) if result.wall_s > 0 else None,
        "speed_x_cpu": (result.sim_s / result.cpu_s) if result.cpu_s > 0 else None,   # as hil run's (lockstep)
        "e2e": result.e2e, "counters": result.counters, "events": result.events,
        "recording": out_path, "warnings": warnings, "incomplete": incomplete,
        "recorder": {"written": recorder.written, "dropped": recorder.dropped, "complete": recorder.complete,
                     "error": recorder.error} if recorder is not None else None,
    }
