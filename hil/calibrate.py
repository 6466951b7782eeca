"""``hil calibrate``: the automatic calibration procedure, over the bus.

The paper ran "an automatic calibration procedure ... before an experimental
session to find the relationship between strain-gauge readings and applied
forces".  Here the known loads come from
- the simulated node's fixture, live on the bus (``--sim``, or an external
  node / rig with ``-i/-c``): the node holds the arm, applies each wrench of its
  programme and publishes it (CalibRefForce/CalibRefMoment); we collect the
  gauge frames of the holding phase, average, fit;
- a real rig, interactively (``--interactive --load-set FILE``): apply each
  load, confirm, we average the gauge frames;
- a recording (``--from-log LOG.mcap``) holding gauge frames and references.
The fit itself is drivers/calibration.py.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, Request
from hybrid_hil.drivers.errors import UsageError
from hybrid_hil.sim_node.config import FixtureParams


PHASES = {0: "idle", 1: "settling", 2: "holding", 3: "done"}
TRIM = 2


@dataclass
class Collected:
    wrenches: np.ndarray     # K x 6
    samples: list[np.ndarray]  # K arrays of n x 8
    ticks: int


SILENT_S = 0.5
"""The fixture programme ends with an error when no sensor frames answered this long of SYNCs."""


def collect_fixture(port: ControllerPort, idle=None, rate_hz: float = 1000.0, lockstep: bool = True,
                    timeout_s: float = 120.0, max_samples: int | None = None, recorder=None, stop=None) -> Collected:
    """Run the device's fixture programme and return each held load with its gauge samples.

    SYNCs drive the node as in a run; a load is one run of holding-phase
    ticks with the same LoadSeq.  Ends when the device reports phase 3 (done).
    ``stop``: a hil.loop.StopRequest checked every tick (SIGINT / SIGTERM end the fixture
    programme: the device is told to stop calibrating, then StartupInterrupted is raised).
    """
    port.request(Request.START_CALIBRATION)
    period = 1.0 / rate_hz
    clock = time.perf_counter
    t_end = clock() + timeout_s
    loads: list[tuple[tuple[float, ...], list[tuple[int, ...]]]] = []
    current_seq = None
    tick = 0
    next_start = clock()
    started = False
    silent, silent_max = 0, max(10, int(round(SILENT_S * rate_hz)))
    while True:
        if stop is not None and stop.reason:
            port.request(Request.STOP_CALIBRATION)
            stop.check()
        if clock() > t_end:
            raise UsageError(f"calibration: the fixture did not finish within {timeout_s:g} s "
                             f"({len(loads)} loads collected)")
        if not lockstep:
            while clock() < next_start:
                time.sleep(max(0.0, min(0.0005, next_start - clock())))
            next_start += period
        port.send_sync(tick)
        deadline = clock() + (0.5 if lockstep else 0.8 * period)
        got = port.wait_for_tick(tick, deadline, clock, idle)
        # a device that stopped answering: said at once, not after timeout_s of SYNCs into silence
        # (in lockstep a silent peer's tick is missed at once: 120 s of wall time was ~10^6 SYNCs)
        silent = 0 if got else silent + 1
        if silent >= silent_max:
            raise UsageError(f"calibration: the device went silent (no sensor frames for the last {silent} "
                             f"SYNCs, {silent / rate_hz:g} s at {rate_hz:g} Hz; {len(loads)} loads collected)")
        # this SYNC's reference frames follow its gauge frames: wait for them too, so a
        # sample is only ever filed under the reference of its own SYNC
        ref = port.calib_ref
        while ref.gauge_tick != (tick & 15) or ref.samples == 0:
            if idle is not None:
                # the references are already queued behind the gauge frames: take them before
                # giving the idle peer a turn (a turn with nothing to do is a wasted drain)
                if port.poll(0.0) or idle():
                    continue
                break   # the lockstep peer is idle and nothing is queued: no reference for this SYNC
            if not port.poll(max(0.0, min(0.05, deadline - clock()))) and clock() >= deadline:
                break
        got = got and ref.gauge_tick == (tick & 15)
        if ref.samples and ref.phase == 3 and started:
            break
        if recorder is not None and got:
            # the reference first: a log reader files each gauge sample under the reference before it
            t_ns = time.time_ns()
            if ref.wrench is not None:
                recorder.put("calib_ref", t_ns, (f"load{ref.seq}-{PHASES.get(ref.phase, ref.phase)}", ref.wrench))
            recorder.put("gauges", t_ns, port.wrist.counts)
        if got and ref.wrench is not None and ref.phase == 2:
            started = True
            if ref.seq != current_seq:
                loads.append((ref.wrench, []))
                current_seq = ref.seq
            samples = loads[-1][1]
            if max_samples is None or len(samples) < max_samples:
                samples.append(port.wrist.counts)
        elif ref.phase == 1:
            current_seq = None if ref.seq != current_seq else current_seq
        if port.status.state == DeviceState.FAULT and port.status.samples:
            raise UsageError(f"calibration: the device faulted ({port.status.fault.name.lower()})")
        tick += 1
    if not loads:
        raise UsageError("calibration: the device sent no reference loads (does it have a fixture?)")
    return _collected(loads, tick)


def _collected(loads, ticks: int) -> Collected:
    """Each held load's samples, trimmed: on a real bus a reference frame can be late by a
    tick, so each hold's first and last TRIM samples are dropped and a sample of the
    neighbouring load is never averaged in."""
    trimmed = [(w, s[TRIM:-TRIM] if len(s) > 4 * TRIM else s) for w, s in loads]
    return Collected(np.array([w for w, _ in trimmed], float), [np.array(s, float) for _, s in trimmed], ticks)


def fit_collected(data: Collected, n_validation: int, sensor_id: str = "sim-wrist") -> cal_mod.Calibration:
    """Fit on the first loads and validate on the last `n_validation` (the fixture's order)."""
    k = len(data.samples)
    n_fit = k - n_validation
    if n_fit < 12:
        raise cal_mod.CalibrationError(f"calibration: only {n_fit} fit loads collected (need >= 12)")
    n = min(len(s) for s in data.samples)
    g = np.stack([s[:n] for s in data.samples])           # K x n x 8
    kwargs = {}
    if n_validation:
        kwargs = {"validation_samples": g[n_fit:], "validation_wrenches": data.wrenches[n_fit:]}
    return cal_mod.fit(g[:n_fit], data.wrenches[:n_fit], sensor_id=sensor_id, **kwargs)


def calibrate_embedded(sim_config, port: ControllerPort, idle, rate_hz: float, lockstep: bool,
                       recorder=None, stop=None) -> cal_mod.Calibration:
    data = collect_fixture(port, idle, rate_hz, lockstep, recorder=recorder, stop=stop)
    return fit_collected(data, sim_config.fixture.validation_loads)


def report_lines(cal: cal_mod.Calibration) -> list[str]:
    r = cal.report
    if r is None:
        return ["no fit report (nominal calibration)"]
    lines = [f"loads {r.n_loads} x {r.n_samples} samples, condition number {r.condition_number:.2f}, "
             f"sensitivity condition {r.sensitivity_condition:.1f}"]
    lines.append("axis   fit rms %FS  fit max %FS  val rms %FS  val max %FS")
    for j, axis in enumerate(cal_mod.AXES):
        v = r.validation
        lines.append(f"{axis:5s}  {r.fit.rms_pct[j]:11.3f}  {r.fit.max_pct[j]:11.3f}  "
                     f"{(v.rms_pct[j] if v else float('nan')):11.3f}  {(v.max_pct[j] if v else float('nan')):11.3f}")
    if r.outliers or r.validation_outliers:
        lines.append(f"outlier loads: fit {list(r.outliers)}, validation {list(r.validation_outliers)}")
    return lines


def _summary_dict(cal: cal_mod.Calibration, wall_s: float, path: str | None, written: bool, failing) -> dict:
    r = cal.report
    d = {"written": written, "path": path, "wall_s": round(wall_s, 3), "failing_axes": list(failing)}
    if r is not None:
        d.update({"condition_number": r.condition_number, "n_loads": r.n_loads, "n_samples": r.n_samples,
                  "fit_rms_pct": dict(zip(cal_mod.AXES, r.fit.rms_pct)),
                  "validation_max_pct": dict(zip(cal_mod.AXES, r.validation.max_pct)) if r.validation else None,
                  "validation_rms_pct": dict(zip(cal_mod.AXES, r.validation.rms_pct)) if r.validation else None})
    return d


def main(args) -> int:
    import signal

    from hybrid_hil.hil.loop import StartupInterrupted, StopRequest, install_signal_handlers

    t0 = time.perf_counter()
    # SIGINT / SIGTERM from here on end the session cleanly: the fixture is told to stop, the
    # recording is closed with its footer, nothing is written, exit 3 (as hil run's start-up)
    stop = StopRequest()
    previous = install_signal_handlers(stop)
    try:
        return _main(args, t0, stop)
    except StartupInterrupted as exc:
        print(f"hil: calibration interrupted ({exc}); nothing written", file=sys.stderr)
        return 3
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _main(args, t0: float, stop) -> int:
    from hybrid_hil.drivers.bus import bus_kwargs_from_args, open_bus
    from hybrid_hil.hil.experiment import load_experiment

    if args.samples < 1:
        raise UsageError(f"--samples: must be >= 1, got {args.samples}")
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise UsageError(f"--threshold: must be a positive % of full scale, got {args.threshold:g}")
    if args.sim or args.from_log:
        bus_kwargs = bus_kwargs_from_args(args)
    else:   # flags, else python-can's own configuration, said on stderr (drivers/bus.py)
        from hybrid_hil.hil.session import select_bus
        bus_kwargs = select_bus(args, fallback="the in-process simulated node", opt_out="--sim")
    if args.tare:
        return _tare(args, bus_kwargs)
    if args.from_log:
        return _finish(args, _from_log(args.from_log), t0)
    if args.interactive:
        return _finish(args, _interactive(args, bus_kwargs), t0)
    exp = load_experiment(None, args.set)
    sim = exp.sim_config()
    recorder = _recorder(args)
    tap = None
    if recorder is not None:
        from hybrid_hil.logs.taps import frame_tap
        tap = frame_tap(recorder, time.time_ns)
    try:
        if bus_kwargs is None or args.sim:
            from hybrid_hil.hil.rig import EmbeddedRig
            with EmbeddedRig(sim) as rig:
                port = ControllerPort(rig.controller_bus, tap=tap)
                cal = calibrate_embedded(sim, port, rig.idle, exp.rate_hz, rig.lockstep, recorder=recorder,
                                         stop=stop)
        else:
            bus = open_bus(None, **bus_kwargs)
            try:
                port = ControllerPort(bus, tap=tap)
                data = collect_fixture(port, None, exp.rate_hz, lockstep=False, recorder=recorder, stop=stop)
                cal = fit_collected(data, FixtureParams().validation_loads, sensor_id="wrist")
            finally:
                bus.shutdown()
        if recorder is not None:
            recorder.add_attachment("calibration.yaml", cal_mod.dumps(cal))
    finally:
        if recorder is not None:
            recorder.close(strict=False)   # a failed recording must not take the fit with it: said below
    rc = _finish(args, cal, t0)
    incomplete = recorder.incomplete_reason() if recorder is not None else None
    if incomplete:
        print(f"hil: warning: {incomplete}", file=sys.stderr)
        return rc or 4                    # as hil run: completed, the recording incomplete
    return rc


def _recorder(args):
    """Every calibration session leaves an MCAP of its frames and references (default runs/calibrate-*.mcap)."""
    if getattr(args, "no_record", False):
        return None
    from pathlib import Path
    from hybrid_hil.logs.recorder import Recorder, run_description
    path = args.record or str(Path("runs") / f"calibrate-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    meta, att = run_description(experiment="calibrate", extra={"session": "calibrate"})
    rec = Recorder(path, meta, att, unique=not args.record).start()   # a default name is made unique
    args.record = rec.path
    return rec


def _finish(args, cal: cal_mod.Calibration, t0: float) -> int:
    failing = cal_mod.check_quality(cal.report, args.threshold)
    write = not failing or args.force
    if write:
        cal_mod.save(cal, args.out)
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(_summary_dict(cal, wall, args.out, write, failing)))
    else:
        for line in report_lines(cal):
            print(line)
        if write:
            print(f"calibration written to {args.out} ({wall:.2f} s)")
    if not write:
        print(f"hil: error: validation error above {args.threshold:g} % FS on {', '.join(failing)}; "
              f"not written (use --force to write anyway)", file=sys.stderr)
        return 3
    return 0


def _tare(args, bus_kwargs) -> int:
    if not args.calibration:
        raise UsageError("calibrate --tare needs --calibration FILE (the calibration whose bias to re-measure)")
    cal = cal_mod.load(args.calibration)
    from hybrid_hil.drivers.bus import open_bus
    from hybrid_hil.hil.experiment import load_experiment
    exp = load_experiment(None, args.set)
    if bus_kwargs is None or args.sim:
        from hybrid_hil.hil.rig import EmbeddedRig
        with EmbeddedRig(exp.sim_config()) as rig:
            counts = collect_no_load(ControllerPort(rig.controller_bus), rig.idle, args.samples, rig.lockstep, exp.rate_hz)
    else:
        bus = open_bus(None, **bus_kwargs)
        try:
            counts = collect_no_load(ControllerPort(bus), None, args.samples, False, exp.rate_hz)
        finally:
            bus.shutdown()
    new = cal_mod.tare(cal, counts)
    cal_mod.save(new, args.out)
    print(f"tare: bias re-measured from {len(counts)} samples; written to {args.out}")
    return 0


def collect_no_load(port: ControllerPort, idle, n: int, lockstep: bool, rate_hz: float, stop=None) -> np.ndarray:
    """n gauge samples with no load on the hand (the device disabled, at rest); ``stop`` as collect_fixture's."""
    out = []
    tick = 0
    clock = time.perf_counter
    t_end = clock() + max(10.0, 20 * n / rate_hz)
    silent, silent_max = 0, max(10, int(round(SILENT_S * rate_hz)))
    while len(out) < n:
        if stop is not None:
            stop.check()
        if clock() > t_end:
            raise UsageError(f"tare: only {len(out)} of {n} gauge samples arrived")
        port.send_sync(tick)
        if port.wait_for_tick(tick, clock() + (0.5 if lockstep else 1.0 / rate_hz), clock, idle):
            out.append(port.wrist.counts)
            silent = 0
        else:
            silent += 1
            if silent >= silent_max:    # as collect_fixture's: said at once, not after t_end
                raise UsageError(f"tare: the device went silent (no sensor frames for the last {silent} SYNCs, "
                                 f"{silent / rate_hz:g} s at {rate_hz:g} Hz; {len(out)} of {n} samples)")
        if not lockstep:
            time.sleep(1.0 / rate_hz)
        tick += 1
    return np.array(out, float)


def _interactive(args, bus_kwargs) -> cal_mod.Calibration:
    from hybrid_hil.drivers.bus import open_bus
    from hybrid_hil.drivers.loadsets import load_load_set
    if not args.load_set:
        raise UsageError("calibrate --interactive needs --load-set FILE")
    if bus_kwargs is None:
        raise UsageError("calibrate --interactive talks to a real rig: name its bus with -i/-c")
    loads = load_load_set(args.load_set)
    everything = list(loads.fit) + list(loads.validation)
    bus = open_bus(None, **bus_kwargs)
    try:
        port = ControllerPort(bus)
        samples = []
        for i, w in enumerate(everything):
            prompt = (f"load {i + 1}/{len(everything)}: apply F = ({w[0]:.2f}, {w[1]:.2f}, {w[2]:.2f}) N, "
                      f"M = ({w[3]:.3f}, {w[4]:.3f}, {w[5]:.3f}) N*m, then press Enter")
            print(prompt, file=sys.stderr, flush=True)
            if sys.stdin.readline() == "":
                raise UsageError(f"calibration: input ended at load {i + 1}")
            samples.append(collect_no_load(port, None, args.samples, False, 1000.0))
    finally:
        bus.shutdown()
    data = Collected(np.array(everything, float), samples, 0)
    return fit_collected(data, len(loads.validation), sensor_id="wrist")


def _from_log(path: str) -> cal_mod.Calibration:
    from hybrid_hil.logs.reader import read_messages
    refs: list[tuple[float, ...]] = []
    samples: list[list] = []
    last_label = None
    for msg in read_messages(path):
        topic, payload = msg.topic, msg.data
        if topic == "/calibration/reference":
            label, wrench = payload
            if label != last_label:
                refs.append(tuple(wrench))
                samples.append([])
                last_label = label
        elif topic == "/wrist/gauges" and samples and last_label and last_label.endswith("holding"):
            samples[-1].append(tuple(payload))
    keep = [(w, s) for w, s in zip(refs, samples) if s]
    if len(keep) < 12:
        raise cal_mod.CalibrationError(f"{path}: only {len(keep)} held loads with gauge samples in the log (need >= 12)")
    data = _collected(keep, 0)
    return fit_collected(data, max(0, min(FixtureParams().validation_loads, len(keep) - 12)))

