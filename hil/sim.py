"""``hil sim``: the simulated device node (sim_node/node.py) as a peer on a bus of its own choosing.

    hil sim -i socketcan -c vcan0 --clock lockstep --rate 1000
    hil sim -i socketcan -c vcan0 --config fig9 --out node.mcap
    hil sim -i socketcan -c vcan0 --config sim.yaml --set faults.drop_rate=0.01 --clock wall

The node (sim_node/node.py) serves the bus from the main thread until
SIGINT / SIGTERM or ``--duration`` seconds of wall time, then closes the bus
and the recording and exits 0.  A controller elsewhere (``hil run -i ... -c
...``, another process, another machine) drives it with SYNCs and commands.

``--config`` takes a shipped experiment name, an experiment YAML (its ``sim``
section is used, placed as ``hil run`` places it: surface times shifted by the
settle, start C-Y from the trajectory, rate and clock from the experiment) or
a bare simulator YAML (the ``sim`` section's keys at the top level).
``--set`` paths are the file's own: ``sim.faults.drop_rate=0.1`` or
``rate_hz=500`` for an experiment, ``faults.drop_rate=0.1`` for a bare file
or none (a leading ``sim.`` is accepted there too).  ``--clock`` and
``--rate`` win over both.

``--out`` records, as ``hil run`` does, every frame the node receives and
sends (can_rx / can_tx) and the plant's ground truth per SYNC (sim_truth),
stamped with the epoch clock so the file lines up with the controller's.
"""
from __future__ import annotations

import dataclasses
import math
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from hybrid_hil.drivers.errors import UsageError
from hybrid_hil.drivers.config import ConfigError, apply_override, build, parse_yaml, to_plain
from hybrid_hil.sim_node.config import SimConfig

RECV_ERRORS_FATAL = 50
"""Receive errors in a row (nothing received in between) after which the bus counts as gone."""
LIVE_EVERY_S = 1.0


def load_sim_config(config: str | None = None, overrides=(), clock: str | None = None,
                    rate_hz: float | None = None) -> tuple[SimConfig, str | None, str]:
    """(the node's SimConfig, the source YAML text or None, a one-word description of the source).

    ConfigError (one line naming the file and the key path) on anything wrong.
    """
    from hybrid_hil.hil.experiment import Experiment, experiment_from_text, experiment_text

    text, source = (None, "defaults")
    data: dict = {}
    if config:
        text, source = experiment_text(config)
        data = parse_yaml(text, source)
    # an experiment has keys of its own (sim, rate_hz, trajectory, ...); a bare file only the sim section's
    exp_keys = {f.name for f in dataclasses.fields(Experiment)}
    if any(k in exp_keys for k in data):
        sim = experiment_from_text(text, source, list(overrides)).sim_config(external=True)   # a device of its own
    else:
        for assignment in overrides:
            key = assignment.split("=", 1)[0].strip()
            apply_override(data, assignment[4:] if key.startswith("sim.") else assignment)
        try:
            sim = build(SimConfig, data)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    node = sim.node
    try:
        if clock is not None:
            node = dataclasses.replace(node, clock=clock)
        if rate_hz is not None:
            node = dataclasses.replace(node, rate_hz=float(rate_hz))
    except ValueError as exc:
        raise ConfigError(f"--rate: {str(exc).splitlines()[0]}") from None
    return dataclasses.replace(sim, node=node), text, source


def _cia402_section(config: str | None, overrides):
    """The ``cia402:`` section (node IDs, heartbeats) of the --config experiment, as ``hil run`` reads it;
    the defaults for no config or a bare sim file (was: always the defaults, the file's section ignored)."""
    from hybrid_hil.drivers.cia402 import Cia402Config
    from hybrid_hil.hil.experiment import Experiment, experiment_from_text, experiment_text
    if not config:
        return Cia402Config()
    text, source = experiment_text(config)
    data = parse_yaml(text, source)
    if not any(f.name in data for f in dataclasses.fields(Experiment)):   # (load_sim_config's rule)
        return Cia402Config()
    return experiment_from_text(text, source, list(overrides)).cia402


def _where(kwargs: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in kwargs.items())


def main(args) -> int:
    from hybrid_hil.drivers.bus import choose_bus, open_bus

    choice = choose_bus(args)        # flags, else python-can's own configuration (drivers/bus.py)
    bus_kwargs = choice.kwargs
    if bus_kwargs is None:
        raise UsageError("hil sim needs a bus (a standalone node is a peer): give -i/--interface and -c/--channel "
                         "(e.g. -i socketcan -c vcan0), or name one in python-can's configuration (CAN_INTERFACE "
                         "and CAN_CHANNEL, or ~/can.conf); hil run without a bus embeds its own node"
                         + (f" [{choice.note}]" if choice.note else ""))
    if choice.origin != "command line":
        print(f"hil: {choice.announcement('')}", file=sys.stderr)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration: must be a positive number of seconds, got {args.duration:g}")
    sim, text, source = load_sim_config(args.config, args.set, args.clock, args.rate)
    cia402 = _cia402_section(args.config, args.set) if getattr(args, "device", None) == "cia402" else None
    if cia402 is not None and bus_kwargs.get("fd"):
        raise UsageError("--device cia402: the CiA 402 profile's cycle is classic CAN PDOs (drivers/cia402.py); "
                         "--fd is the hybrid_hil device's cycle")
    quiet = args.quiet
    say = (lambda m: None) if quiet else (lambda m: print(m, file=sys.stderr, flush=True))  # noqa: E731

    stop = {"reason": ""}

    def on_signal(signum, frame):  # noqa: ARG001
        stop["reason"] = stop["reason"] or f"{signal.Signals(signum).name} received"

    installed = []
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            installed.append((sig, signal.signal(sig, on_signal)))
    recorder = None
    bus = None
    node = None
    live = None
    try:
        if args.out or getattr(args, "live", None) is not None:
            from hybrid_hil.hil.session import start_live
            from hybrid_hil.logs.taps import frame_tap, truth_recorder
            from hybrid_hil.logs.recorder import Recorder, run_description
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            effective = yaml.safe_dump(to_plain(sim), sort_keys=False)
            meta, att = run_description(
                config_yaml=text if text is not None else effective,
                extra={"role": "sim_node", "source": source, "overrides": " ".join(args.set),
                       "clock": sim.node.clock, "rate_hz": sim.node.rate_hz, "bus": _where(bus_kwargs)})
            att["sim_config.yaml"] = effective.encode()
            channel = str(bus_kwargs.get("channel", "can0"))
            recorder = Recorder(args.out or None, meta, att, frame_ids={"can_rx": channel, "can_tx": channel})
            live = start_live(args, recorder)     # --live: the node's topics in Foxglove (logs/live.py)
            recorder.start()
        bus = open_bus(None, **bus_kwargs)
        from hybrid_hil.sim_node.node import SimNode
        stamp = time.time_ns
        truth = truth_recorder(recorder, stamp) if recorder is not None else None
        tap = frame_tap(recorder, stamp) if recorder is not None else None
        try:
            if getattr(args, "device", None) == "cia402":
                from hybrid_hil.sim_node.cia402 import Cia402SimRig
                node = Cia402SimRig(bus, sim, cia402, truth=truth, tap=tap)
            else:
                node = SimNode(bus, sim, truth=truth, tap=tap, fd=bool(bus_kwargs.get("fd")))
        except ValueError as exc:   # a config the models refuse (e.g. no start pose on that surface)
            raise ConfigError(f"{source}: sim: {str(exc).splitlines()[0]}") from None
        failure = _serve(node, sim, args.duration, stop, say, quiet, _where(bus_kwargs))
    finally:
        for sig, old in installed:
            signal.signal(sig, old)
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - closing is best effort; the run is over
                pass
        if recorder is not None:
            recorder.close(strict=False)   # a failed recording is reported below; the summary still printed
        if live is not None:
            live.close()
    if node is not None:
        say(_summary(node, stop["reason"] or failure or "duration reached", recorder, args.out)
            + (f"; live view: {live.sent} messages served, {live.dropped} dropped" if live is not None else ""))
    if failure:
        print(f"hil: error: {failure}", file=sys.stderr)
        return 2
    incomplete = recorder.incomplete_reason() if recorder is not None else None
    if incomplete:
        print(f"hil: warning: {incomplete}", file=sys.stderr)
        return 4   # as hil run: the node served its run, the recording is incomplete
    return 0


def _serve(node, sim: SimConfig, duration: float | None, stop: dict, say, quiet: bool, where: str) -> str:
    """The node's loop; returns "" on a normal end, else what went wrong (one line)."""
    from hybrid_hil.drivers.ports import EventKind

    wall = sim.node.clock == "wall"
    # wall clock: the heartbeat and the watchdog run between frames, so wake often
    timeout = min(0.005, sim.node.status_period_ms * 0.5e-3) if wall else 0.05
    clock = time.monotonic
    start = clock()
    t_end = start + duration if duration is not None else math.inf
    live = not quiet and sys.stderr.isatty()
    next_live = start + LIVE_EVERY_S
    events = node.port.events
    last_event = events[-1] if events else None
    recv_errors = 0
    say(f"hil sim: node up on {where}: {sim.node.clock} clock at {sim.node.rate_hz:g} Hz, "
        f"state {node.state.name.lower()}; Ctrl-C stops it")
    service = node.service
    while not stop["reason"]:
        got = service(timeout)
        now = clock()
        if now >= t_end:
            break
        if got:
            recv_errors = 0
        elif events and events[-1] is not last_event:
            last_event = events[-1]
            if last_event.kind == EventKind.RECV_ERROR:
                recv_errors += 1
                if recv_errors >= RECV_ERRORS_FATAL:
                    return f"bus receive failed {recv_errors} times in a row: {last_event.detail}"
                time.sleep(0.01)
        if live and now >= next_live:
            next_live = now + LIVE_EVERY_S
            sys.stderr.write(f"\r  t_sim={node.plant.time:9.3f} s  syncs={node.syncs}  state={node.state.name.lower()}"
                             f"  fault={node.fault.name.lower()}  tau=({node.tau[0]:+.3f}, {node.tau[1]:+.3f})"
                             f"  rejected={node.port.rejected}   ")
            sys.stderr.flush()
    if live:
        sys.stderr.write("\n")
    return ""


def _summary(node, reason: str, recorder, out: str | None) -> str:
    p = node.port
    text = (f"hil sim: stopped ({reason}): {node.syncs} SYNCs, {node.plant.time:.3f} s simulated, "
            f"state {node.state.name.lower()}, fault {node.fault.name.lower()}, "
            f"{node.watchdog_trips} watchdog trips, {p.frames_received} frames in, {p.frames_sent} out, "
            f"{p.rejected} rejected, {p.send_errors} send errors")
    if recorder is not None and out:
        text += f"; recorded {recorder.written} messages to {out}"
        if recorder.dropped:
            text += f" ({recorder.dropped} dropped)"
    return text
