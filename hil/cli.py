"""The ``hil`` command: run, sim, calibrate, replay, sweep.

Each subcommand's work lives in its own module and is imported only when
that subcommand runs, so ``hil --help`` stays instant.  Every anticipated
failure (a bad config, a bus that will not open, a corrupt file) ends as one
``hil: error: ...`` line and exit status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from hybrid_hil.drivers.errors import HilError, UsageError
from hybrid_hil.hil import PENDING_SIGNALS, __version__


def build_parser() -> argparse.ArgumentParser:
    from hybrid_hil.drivers.bus import add_bus_arguments

    parser = argparse.ArgumentParser(
        prog="hil", description="Hybrid position/force control (Raibert & Craig 1981) over CAN, hardware in the loop.")
    parser.add_argument("--version", action="version", version=f"hybrid-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="run an experiment: the controller against a bus, or the embedded simulated rig")
    run.add_argument("experiment", nargs="?", default=None,
                     help="a shipped experiment or task name (see --list; fig11: the 3-joint peg-in-hole task) "
                          "or an experiment / task YAML file")
    run.add_argument("--list", action="store_true", help="list the shipped experiments and tasks and exit")
    run.add_argument("--schema", action="store_true",
                     help="print the experiment file's JSON Schema (for editors; with a task: the "
                     "task file's) and exit")
    run.add_argument("--preset", choices=("paper", "default"), help="controller preset")
    run.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a config key (repeatable)")
    run.add_argument("--rate", type=float, help="control rate, Hz (same as --set rate_hz=...)")
    run.add_argument("--duration", type=float, help="run length, s")
    run.add_argument("--clock", choices=("lockstep", "wall"), help="embedded rig's clock")
    run.add_argument("--out", help="MCAP recording path (default: runs/<experiment>-<time>.mcap)")
    run.add_argument("--no-record", action="store_true", help="do not record an MCAP file")
    run.add_argument("--calibration", help="wrist calibration YAML (from hil calibrate)")
    run.add_argument("--tare", action="store_true", help="re-measure the gauge bias with no load before starting")
    run.add_argument("--realtime", action="store_true", help="SCHED_FIFO, frozen gc, locked memory where permitted")
    run.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    run.add_argument("--quiet", action="store_true", help="no live status line")
    run.add_argument("--frame-deadline", type=float, metavar="FRACTION",
                     help="wall clock: wait for a tick's sensor frames until this fraction of the period "
                          "(0.05..0.95, default 0.8; same as --set limits.frame_wait_fraction=...)")
    run.add_argument("--embedded", action="store_true",
                     help="run against the embedded simulated rig even when python-can's configuration "
                          "(CAN_INTERFACE, ~/can.conf, ...) or the experiment names a bus")
    run.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                     help="serve the recording's topics live over the Foxglove WebSocket protocol on "
                          "127.0.0.1:PORT (default 8765); open it in Foxglove: Open connection")
    run.add_argument("--live-host", default="127.0.0.1", metavar="HOST",
                     help="address --live listens on (default 127.0.0.1; 0.0.0.0 for every interface)")
    run.add_argument("--live-rate", type=float, default=250.0, metavar="HZ",
                     help="--live: at most this many messages a second per topic (default 250; 0: every "
                          "message; the recording keeps them all)")
    run.add_argument("--device", choices=("hybrid_hil", "cia402"),
                     help="device profile: this project's DBC contract (default) or CANopen CiA 402 drives "
                          "(same as --set device=...)")
    add_bus_arguments(run)

    sim = sub.add_parser("sim", help="run the simulated device node as a peer on a bus")
    sim.add_argument("--config", help="experiment or simulator YAML (its sim section is used)")
    sim.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                     help="override a key of the --config file (repeatable), e.g. sim.faults.drop_rate=0.01")
    sim.add_argument("--clock", choices=("lockstep", "wall"), default=None,
                     help="lockstep: each SYNC advances the physics one period (default); "
                          "wall: the physics follows real time")
    sim.add_argument("--rate", type=float, help="control rate the lockstep clock advances by, Hz")
    sim.add_argument("--duration", type=float, help="stop after this many seconds of wall time")
    sim.add_argument("--out", help="MCAP recording of the node's traffic and ground truth")
    sim.add_argument("--quiet", action="store_true", help="no start-up line, live line or summary on stderr")
    sim.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                     help="serve the node's topics live over the Foxglove WebSocket protocol on 127.0.0.1:PORT "
                          "(default 8765)")
    sim.add_argument("--live-host", default="127.0.0.1", metavar="HOST", help="address --live listens on")
    sim.add_argument("--live-rate", type=float, default=250.0, metavar="HZ",
                     help="--live: at most this many messages a second per topic (default 250; 0: all)")
    sim.add_argument("--device", choices=("hybrid_hil", "cia402"), default="hybrid_hil",
                     help="present the rig as this project's DBC device, or as CANopen nodes: a CiA 402 drive per "
                          "joint (node IDs 1, 2) and a CiA 401 wrist (node 3)")
    add_bus_arguments(sim)

    cal = sub.add_parser("calibrate", help="fit the wrist calibration (8 gauge pairs -> 6-axis wrench)")
    cal.add_argument("--sim", action="store_true", help="against the in-process simulated node (default with no bus)")
    cal.add_argument("--interactive", action="store_true", help="real rig: prompt for each load of --load-set")
    cal.add_argument("--load-set", help="load-set YAML (weights at orientations, or wrenches)")
    cal.add_argument("--from-log", metavar="LOG.mcap", help="fit offline from a recording with gauge frames and references")
    cal.add_argument("--tare", action="store_true", help="only re-measure the bias of --calibration with no load")
    cal.add_argument("--calibration", help="existing calibration (for --tare)")
    cal.add_argument("--out", default="calibration.yaml", help="calibration file to write")
    cal.add_argument("--force", action="store_true", help="write even when validation error exceeds the threshold")
    cal.add_argument("--threshold", type=float, default=1.0, help="validation error limit, %% of full scale (default 1)")
    cal.add_argument("--samples", type=int, default=20, help="samples averaged per load")
    cal.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE")
    cal.add_argument("--json", action="store_true")
    cal.add_argument("--record", metavar="LOG.mcap", help="MCAP recording of the session (default runs/calibrate-<time>.mcap)")
    cal.add_argument("--no-record", action="store_true", help="do not record an MCAP file")
    add_bus_arguments(cal)

    rep = sub.add_parser("replay", help="summarise, export or re-drive a recorded MCAP log")
    rep.add_argument("log", help="the .mcap file")
    rep.add_argument("--json", action="store_true", help="summary and metrics as one JSON object")
    rep.add_argument("--plot", metavar="DIR", help="write PNG plots")
    rep.add_argument("--csv", metavar="DIR", help="write one CSV per topic")
    rep.add_argument("--export", metavar="FILE", help="write the CAN frames as .asc, .blf or .log")
    rep.add_argument("--rerun", action="store_true", help="feed the recorded sensor frames through the controller offline")
    rep.add_argument("--bus", action="store_true", help="replay the recorded frames onto the bus given by -i/-c/-b")
    rep.add_argument("--direction", choices=("rx", "tx", "both"), default="rx",
                     help="with --bus: the frames the recorder received (rx, default), sent (tx), or both")
    rep.add_argument("--speed", type=float, default=1.0, help="with --bus: replay speed factor (default 1)")
    add_bus_arguments(rep)

    sw = sub.add_parser("sweep", help="a parameter study: many lockstep runs on every core or a Ray cluster")
    sw.add_argument("study", nargs="?", default=None, help="a study YAML file or a shipped study (see --list)")
    sw.add_argument("--list", action="store_true", help="list the shipped studies and exit")
    sw.add_argument("--workers", type=int, help="local worker processes (default: every core); with --ray: "
                                                "the local Ray instance's CPUs")
    sw.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="run the points as Ray tasks: on the cluster at ADDRESS (auto, host:port, "
                         "ray://host:10001), or alone: a local Ray instance")
    sw.add_argument("--out", help="results folder (default runs/sweep-<study>)")
    sw.add_argument("--resume", action="store_true", help="continue the study in --out: skip its finished points")
    sw.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                    help="override a config key of every point (repeatable)")
    sw.add_argument("--experiment", help="run the study on this experiment instead of the study's own")
    sw.add_argument("--dry-run", action="store_true", help="validate and print the points' overrides; run nothing")
    sw.add_argument("--by", metavar="AXIS", help="report the worst cases per value of this axis")
    sw.add_argument("--plot", metavar="METRIC", help="draw METRIC over one or two axes (PNG)")
    sw.add_argument("--x", metavar="AXIS", help="plot: the x axis (default: the study's first axis)")
    sw.add_argument("--y", metavar="AXIS", help="plot: a second axis: a heat map")
    sw.add_argument("--agg", choices=("worst", "median", "mean"), default="worst",
                    help="plot: how the points of the other axes combine (default worst)")
    sw.add_argument("--plot-file", metavar="PNG", help="plot: the file (default <out>/<metric>-<x>[-<y>].png)")
    sw.add_argument("--json", action="store_true", help="print the rows and worst cases as one JSON object")
    sw.add_argument("--quiet", action="store_true", help="no progress line")
    return parser


def main(argv: list[str] | None = None) -> int:
    # SIGINT until the command installs its own handlers (hil/loop.py): a KeyboardInterrupt, as Python's
    # own, and remembered, in case CPython swallows it inside an import (hil/__init__.py PENDING_SIGNALS)
    early = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, _early_interrupt) if early else None
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130
    finally:
        if early:
            signal.signal(signal.SIGINT, previous)
        PENDING_SIGNALS.clear()


def _early_interrupt(signum, frame):  # noqa: ARG001
    PENDING_SIGNALS.append("SIGINT received")
    raise KeyboardInterrupt


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        _refuse_empty_paths(args)
        if args.command == "run" and args.schema:
            return _print_schema(args.experiment)
        if args.command == "run":
            from hybrid_hil.hil.tasks import is_task
            if not args.list and is_task(args.experiment):
                from hybrid_hil.hil.taskloop import main as task_main
                return task_main(args)   # a task-level strategy on the 3-joint rig (Fig 11)
            with _collector_paused():
                from hybrid_hil.hil.run import main as run_main
                return run_main(args)
        if args.command == "sim":
            from hybrid_hil.hil.sim import main as sim_main
            return sim_main(args)
        if args.command == "calibrate":
            with _collector_paused():
                from hybrid_hil.hil.calibrate import main as cal_main
                return cal_main(args)
        if args.command == "replay":
            from hybrid_hil.hil.replay import main as replay_main
            return replay_main(args)
        if args.command == "sweep":
            from hybrid_hil.hil.sweep import main as sweep_main
            return sweep_main(args, parser.parse_args)   # each point's `hil run` is parsed by this parser
    except BrokenPipeError:
        # the reader of our output went away (| head): not an error of ours
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except HilError as exc:
        return _one_line(exc)
    except OSError as exc:   # a file or device the OS refused: its own message names it
        return _one_line(exc)
    parser.error(f"unknown command {args.command}")
    return 2


class _collector_paused:
    """No cyclic collections while `hil run` / `hil calibrate` start up, the collector back as it was after.

    The imports and the rig build the heap up to ~10^5 objects (numba's registries are most of it) and
    each automatic gen-2 pass rescans all of it (~0.1-0.2 s of CPU of a short `hil run`); reference
    counting still frees everything that is not a cycle.  hil/run.py freezes the start-up heap once the
    device is up; the loop pauses the collector for the run itself (hil/loop.py)."""

    def __enter__(self) -> None:
        import gc
        self.was_enabled = gc.isenabled()
        gc.disable()

    def __exit__(self, *exc) -> None:
        import gc
        if self.was_enabled:
            gc.enable()


PATH_OPTIONS = ("out", "record", "calibration", "config", "load_set", "from_log", "plot", "csv", "export")


def _refuse_empty_paths(args: argparse.Namespace) -> None:
    """An empty path (``--out ""``) is a mistake, not a request for the default."""
    for name in PATH_OPTIONS:
        if getattr(args, name, None) == "":
            raise UsageError(f"--{name.replace('_', '-')}: empty path")


def _print_schema(name: str | None = None) -> int:
    """The experiment file's JSON Schema, or a task file's where ``name`` is a task (``hil run fig11 --schema``)."""
    import json
    from hybrid_hil.drivers.config import json_schema
    from hybrid_hil.hil.fig11 import PegTask, is_task
    if is_task(name):
        print(json.dumps(json_schema(PegTask, "hybrid-hil task file (hil/tasks)"), indent=1))
        return 0
    from hybrid_hil.hil.experiment import Experiment
    print(json.dumps(json_schema(Experiment, "hybrid-hil experiment file"), indent=1))
    return 0


def _one_line(exc: BaseException) -> int:
    text = str(exc).strip().splitlines()
    print(f"hil: error: {text[0] if text else type(exc).__name__}", file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
