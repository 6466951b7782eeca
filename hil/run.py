"""``hil run``: one experiment, against a bus or the embedded simulated rig, recorded to MCAP."""
from __future__ import annotations

import gc
import json
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.bus import open_bus
from hybrid_hil.drivers.errors import HilError
from hybrid_hil.hil.session import select_bus, start_live
from hybrid_hil.drivers.ports import ControllerPort, Request
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import (DEFAULT_EXPERIMENT, Experiment, experiment_text, load_experiment,
                                      overrides_to_metadata, shipped_experiments)
from hybrid_hil.hil.cyclelog import columns
from hybrid_hil.hil.loop import (ControlLoop, LoopResult, StartupInterrupted, StopRequest, apply_realtime,
                                 install_signal_handlers)
from hybrid_hil.hil.summary import format_table, run_metrics, timing_stats
from hybrid_hil.logs.taps import frame_tap, truth_recorder


def _overrides(args) -> list[str]:
    sets = list(args.set)
    if args.preset:
        sets.append(f"preset={args.preset}")
    if args.rate is not None:
        sets.append(f"rate_hz={args.rate}")
    if args.duration is not None:
        sets.append(f"duration_s={args.duration}")
    if args.clock:
        sets.append(f"clock={args.clock}")
    if args.calibration:
        sets.append(f"calibration={args.calibration}")
    if args.tare:
        sets.append("tare_at_start=true")
    if getattr(args, "fd", None):
        sets.append("bus.fd=true")      # the FD cycle and the FD bus budget (drivers/contract.py)
    if getattr(args, "frame_deadline", None) is not None:
        sets.append(f"limits.frame_wait_fraction={args.frame_deadline}")
    if getattr(args, "device", None):
        sets.append(f"device={args.device}")
    return sets


EXIT_RECORDING_INCOMPLETE = 4
"""``hil run``'s exit status when the run completed but its recording did not (messages dropped in a
wall-clock run, or the file could not be written): 0 completed and recorded, 3 safe stop (wins over 4)."""


def _default_out(exp: Experiment) -> str:
    """``runs/NAME-YYYYmmdd-HHMMSS.mcap``; the recorder makes it unique (``-2``, ``-3``, ... created exclusively)."""
    return str(Path("runs") / f"{exp.name}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")


class StatusLine(threading.Thread):
    """The live status line and the 1 Hz diagnostics, off the loop thread."""

    def __init__(self, loop: ControlLoop, port: ControllerPort, recorder, quiet: bool) -> None:
        super().__init__(name="hil-status", daemon=True)
        self.loop, self.port, self.recorder, self.quiet = loop, port, recorder, quiet
        self.done = threading.Event()

    def _recording(self) -> str:
        rec = self.recorder
        if rec is None:
            return ""
        if rec.error is not None:
            return "REC STOPPED  "
        return f"rec dropped={rec.dropped}  " if rec.dropped else ""

    def run(self) -> None:
        last_diag = 0.0
        last_t, last_cycles = time.perf_counter(), 0
        rate = 0.0
        while not self.done.wait(0.25):
            live = self.loop.live
            now = time.perf_counter()
            cycles = live["cycles"]
            if now > last_t:
                rate = (cycles - last_cycles) / (now - last_t)   # cycles per wall second
            last_t, last_cycles = now, cycles
            if not self.quiet:
                fault = self.loop.stop_reason or (self.port.status.fault.name.lower() if self.port.status.fault else "")
                sys.stderr.write(f"\r t={live['t']:7.3f} s  rate={rate:7.1f} Hz  late={live['late']}  "
                                 f"missed={live['missed']}  F_err={live['f_err']:+7.3f} N  "
                                 f"Y_err={live['x_err'] * 1e3:+7.3f} mm  e2e={self.port.rejected}  "
                                 f"{self._recording()}"
                                 f"{('fault: ' + fault) if fault else ''}   ")
                sys.stderr.flush()
            if self.recorder is not None and now - last_diag >= 1.0:
                last_diag = now
                try:
                    self.recorder.put("diagnostics", self.loop.stamp_ns(), diagnostics(self.port, self.recorder))
                except Exception:   # noqa: BLE001 - a failing recorder is the loop's safe stop, not this thread's
                    pass
        if not self.quiet:
            sys.stderr.write("\n")


def diagnostics(port: ControllerPort, recorder) -> tuple:
    values = [(f"e2e.{name}.{cls}", str(n)) for name, d in port.e2e_counts().items() for cls, n in d.items() if n]
    values += [(k, str(v)) for k, v in port.counters().items()]
    level = 1 if port.rejected or port.send_errors or port.error_frames else 0
    return ((level, "hil/bus", "bus and E2E counters", "controller", tuple(values)),)


def controller_port(exp: Experiment, bus, tap, fd: bool = False):
    """The host's drivers of the experiment's device profile over `bus` (the loop sees one interface)."""
    if exp.device == "cia402":
        from hybrid_hil.drivers.cia402_port import Cia402ControllerPort
        return Cia402ControllerPort(bus, exp.cia402, 1.0 / exp.rate_hz, tap=tap)
    return ControllerPort(bus, tap=tap, fd=fd)


def _user_errors() -> tuple[type[BaseException], ...]:
    """What the CLI prints as one line: HilError, and OSError (a file or device the OS refused)."""
    return (HilError, OSError)


def _freeze_startup_heap() -> None:
    """Move what start-up built (the modules, numba's registries and kernels, the rig) out of the
    collector's reach: the loop's collect-then-freeze (hil/loop.py) then scans only what calibration
    made (~10^3 objects) instead of the whole heap (~10^5), and no later pass rescans it either."""
    gc.freeze()


def _in_background(fn):
    """Start ``fn()`` on a daemon thread; the returned callable waits for its result (or raises its error)."""
    box: dict = {}

    def work() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:   # noqa: BLE001 - handed to whoever asks for the result
            box["error"] = exc
    thread = threading.Thread(target=work, name="hil-describe", daemon=True)
    thread.start()

    def result():
        thread.join()
        if "error" in box:
            raise box["error"]
        return box["value"]
    return result


def _checkpoint(stop: StopRequest) -> None:
    if stop.reason:
        raise StartupInterrupted(stop.reason)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def main(args) -> int:
    if args.list:
        for name, desc in shipped_experiments().items():
            print(f"{name:10s} {desc}")
        from hybrid_hil.hil.fig11 import shipped_tasks
        for name, desc in shipped_tasks().items():
            print(f"{name:10s} {desc}")   # tasks: `hil run NAME` runs them through hil/taskloop.py
        return 0
    # the recording's description asks git and the installed packages (two subprocesses, ~20 ms):
    # on a thread of its own, so that it overlaps the config load rather than following it
    description = None
    if not args.no_record or getattr(args, "live", None) is not None:
        from hybrid_hil.logs.recorder import git_commit, package_version
        description = _in_background(lambda: {"commit": git_commit(), "version": package_version()})
    exp = load_experiment(args.experiment, _overrides(args))
    # a calibration that cannot be right is refused here, before anything touches the bus
    calibration = cal_mod.load(exp.calibration) if exp.calibration else None
    # SIGINT / SIGTERM are a safe stop from here on, during start-up and calibration too
    stop = StopRequest()
    previous = install_signal_handlers(stop)
    try:
        return _session(args, exp, calibration, stop, description)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _session(args, exp: Experiment, calibration, stop: StopRequest, description=None) -> int:
    bus_kwargs = select_bus(args, exp.bus)
    external = bus_kwargs is not None
    fd = bool(exp.bus.fd or (bus_kwargs or {}).get("fd"))   # CAN FD: the 3-frame cycle (drivers/contract.py)
    # The loop, the embedded node and the recorder are threads of one interpreter: a 0.5 ms
    # GIL switch interval (default 5 ms) keeps a busy recorder from delaying a cycle by 5 ms.
    if exp.clock == "wall" or external:
        sys.setswitchinterval(0.0005)
    warnings: list[str] = []
    warn = lambda m: (warnings.append(m), print(f"hil: warning: {m}", file=sys.stderr))  # noqa: E731
    if args.realtime:
        apply_realtime(warn)

    recorder = None
    out_path = None if args.no_record else (args.out if args.out is not None else _default_out(exp))
    rig = None
    bus = None
    port = None
    result = None
    user_error: BaseException | None = None
    holder = {}
    stamp = lambda: holder["loop"].stamp_ns() if "loop" in holder else time.time_ns()  # noqa: E731

    def device_failure(text: str) -> None:
        """The embedded node's own failure (its traceback) into the recording."""
        if recorder is not None:
            recorder.log_event(stamp(), 40, "sim_node", text)
    live = None
    live_port = getattr(args, "live", None)
    try:
        if out_path or live_port is not None:
            from hybrid_hil.logs.recorder import Recorder, run_description
            if out_path:
                Path(out_path).parent.mkdir(parents=True, exist_ok=True)
            text, _ = experiment_text(args.experiment or DEFAULT_EXPERIMENT)
            meta, att = run_description(config_yaml=text, experiment=exp.name,
                                        **(description() if description is not None else {}),
                                        extra={"overrides": overrides_to_metadata(_overrides(args)), "preset": exp.preset,
                                               "rate_hz": exp.rate_hz, "clock": exp.clock if not external else "device",
                                               "tare": (f"on ({exp.tare_samples} samples, unloaded hand, before the run)"
                                                        if exp.tare_enabled(external) else "off")})
            # lockstep: the simulated clock waits for the recorder rather than drop (back-pressure);
            # the default name is made unique, an explicit --out is never overwritten
            # CAN frames are labelled with the bus's channel (the embedded rig's internal bus: "can0")
            channel = str((bus_kwargs or {}).get("channel") or "can0")
            # --live --no-record: a recorder with no file, only the live view as its sink (logs/live.py)
            recorder = Recorder(out_path or None, meta, att, backpressure=exp.clock == "lockstep" and not external,
                                unique=bool(out_path) and not args.out, on_error=warn,
                                frame_ids={"can_rx": channel, "can_tx": channel})
            live = start_live(args, recorder)
            recorder.start()
            out_path = recorder.path
        _checkpoint(stop)
        # --- the bus and the device
        tap = frame_tap(recorder, stamp) if recorder is not None else None
        design = None
        if external:
            bus = open_bus(None, **bus_kwargs)
            port = controller_port(exp, bus, tap, fd)
            _freeze_startup_heap()
            idle, lockstep, contact = None, False, None
            if calibration is None:
                calibration = cal_mod.nominal_calibration()
                warn("no --calibration given: using the wrist's nominal calibration (run hil calibrate first)")
        else:
            sim = exp.sim_config()
            truth = truth_recorder(recorder, stamp) if recorder is not None else None
            if exp.device == "cia402":
                from hybrid_hil.hil.rig import EmbeddedCia402Rig
                rig = EmbeddedCia402Rig(sim, exp.cia402, truth=truth)
                port = controller_port(exp, rig.controller_bus, tap)
                cal_port, cal_idle = rig.calibration_port, rig.calibration_idle
            else:
                from hybrid_hil.hil.rig import EmbeddedRig
                rig = EmbeddedRig(sim, truth=truth, fd=fd, on_failure=device_failure)
                port = ControllerPort(rig.controller_bus, tap=tap, fd=fd)
                cal_port, cal_idle = port, rig.idle
            idle, lockstep, contact = rig.idle, rig.lockstep, rig.contact
            _freeze_startup_heap()
            design = cal_mod.nominal_calibration(sim.wrist)
            _checkpoint(stop)
            if calibration is None:
                # the paper's automatic calibration before the session, against the rig's fixture
                from hybrid_hil.hil.calibrate import calibrate_embedded
                t_cal = time.perf_counter()
                calibration = calibrate_embedded(sim, cal_port, cal_idle, exp.rate_hz, lockstep, stop=stop)
                cal_mod.check_design(calibration, design)
                if not args.json and not args.quiet:
                    print(f"hil: wrist calibrated on the rig's fixture in {time.perf_counter() - t_cal:.2f} s",
                          file=sys.stderr)
        _checkpoint(stop)
        if exp.device == "cia402":
            port.configure()   # NMT + SDO: modes, period, torque factors, PDO mappings, heartbeats
        port.wrist.calibration = calibration
        if exp.tare_enabled(external):
            # zero the wrist against the unloaded hand (at rest, just touching) before the run;
            # on the embedded rig its ticks are plant time (Experiment.plant_time_offset)
            from hybrid_hil.hil.calibrate import collect_no_load
            calibration = cal_mod.tare(calibration, collect_no_load(port, idle, exp.tare_samples, lockstep,
                                                                    exp.rate_hz, stop=stop), design=design)
            port.wrist.calibration = calibration
        if recorder is not None:
            # the calibration the run used (after the tare): what `hil replay --rerun` rebuilds
            recorder.add_attachment("calibration.yaml", cal_mod.dumps(calibration))
        _checkpoint(stop)
        controller = HybridController(exp.controller_params())
        loop = ControlLoop(port, controller, exp, lockstep=lockstep, recorder=recorder, idle=idle,
                           stop=stop, truth_contact=contact, frame_timeout_s=0.5 if lockstep else 0.0,
                           design=design)
        holder["loop"] = loop
        status = StatusLine(loop, port, recorder, quiet=args.quiet or args.json)
        status.start()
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
        result = _startup_safe_stop(port, recorder, stamp, reason, detail, len(exp.selection))
        if not isinstance(exc, Exception):
            raise
    finally:
        for what, close in (("the embedded rig", rig.close if rig is not None else None),
                            ("the bus", bus.shutdown if bus is not None else None)):
            if close is not None:
                try:
                    close()
                except Exception as exc:   # noqa: BLE001
                    warn(f"closing {what}: {_first_line(exc)}")
        if recorder is not None:
            try:
                recorder.close(strict=False)   # a failed recording is reported below, the summary still printed
            except Exception as exc:   # noqa: BLE001 - the summary still comes, the exit says it
                warn(f"the recording did not close cleanly: {_first_line(exc)}")
        if live is not None:
            try:
                live.close()
            except Exception as exc:   # noqa: BLE001
                warn(f"closing the live view: {_first_line(exc)}")
    if user_error is not None:
        raise user_error      # one line from the CLI, exit 2 (the device was zeroed and disabled first)
    incomplete = recorder.incomplete_reason() if recorder is not None else None
    if incomplete:
        warn(incomplete)
    windows: dict = {}
    summary = {
        "experiment": exp.name, "preset": exp.preset, "rate_hz": exp.rate_hz,
        "clock": "device" if external else exp.clock, "status": result.status, "cycles": result.cycles,
        "metrics": run_metrics(exp, result.arrays, have_truth=not external, windows=windows),
        "windows": windows, "tare": exp.tare_enabled(external),
        "timing": timing_stats(result.arrays, 1.0 / exp.rate_hz, lockstep=not external and exp.clock == "lockstep"),
        "speed_x_realtime": (result.sim_s / result.wall_s) if not external and exp.clock == "lockstep"
        and result.wall_s > 0 else None,
        # simulated s per CPU s of the process over the loop: what a loaded machine changes least
        "speed_x_cpu": (result.sim_s / result.cpu_s) if not external and exp.clock == "lockstep"
        and result.cpu_s > 0 else None,
        "e2e": result.e2e, "counters": result.counters, "events": result.events,
        "recording": out_path, "warnings": warnings,
        "recorder": {"written": recorder.written, "dropped": recorder.dropped, "complete": recorder.complete,
                     "error": recorder.error, "backpressure_waits": recorder.waits}
        if recorder is not None else None,
        "live": live.stats() if live is not None else None,
    }
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        print(format_table(summary))
    if result.status != "completed":
        return 3
    return EXIT_RECORDING_INCOMPLETE if incomplete else 0


def _startup_safe_stop(port, recorder, stamp, reason: str, detail: str, n_dof: int) -> LoopResult:
    """Zero torque + disable (if a bus was open), the event recorded: the loop's safe stop, before the loop."""
    events = []
    if port is not None:
        for send in (lambda: port.send_command(0, 0.0, 0.0, False), lambda: port.request(Request.DISABLE)):
            try:
                send()
            except Exception:   # noqa: BLE001
                port.tap = None
                try:
                    send()
                except Exception as exc:   # noqa: BLE001
                    events.append(f"could not send the zero command / disable: {_first_line(exc)}")
    msg = f"safe stop: {reason}" + (f"\n{detail.rstrip()}" if detail else "")
    events.insert(0, msg)
    if recorder is not None:
        try:
            recorder.log_event(stamp(), 40, "run", msg)
        except Exception as exc:   # noqa: BLE001
            events.append(f"the event could not be recorded: {_first_line(exc)}")
    counters = port.counters() if port is not None else {}
    e2e = port.e2e_counts() if port is not None else {}
    return LoopResult(cycles=0, status=f"safe_stop: {reason}", stop_reason=reason, arrays=columns([], n_dof),
                      counters=counters, e2e=e2e, events=events)
