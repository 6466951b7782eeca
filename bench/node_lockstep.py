"""Real-time factor of the simulated node in lockstep (simulated seconds per wall second).

    .venv/bin/python bench/node_lockstep.py [--runs 7] [--sim 2.0] [--rate 1000]

The node (sim_node/node.py) alone on an InProcessBus, answering the SYNCs of a
minimal driver loop (drivers.ports.ControllerPort: SYNC, wait for the tick's
encoder and gauge frames with the node pumped cooperatively, send the
command; no controller).  The hand is in contact and pushed with about 8 N
through J^T F so the wrist and the surface are loaded.  Printed:

- loop:      simulated s / CPU s of the whole loop (driver + bus + node)
- node only: simulated s / CPU s spent inside the node (its pump() calls)
- plant:     ArmPlant.advance alone, one servo period per call, same torques

CPU time (``time.process_time``; the bench is one thread), so a machine shared with other jobs
stretches it little; ``--wall`` times wall-clock seconds instead.

median and min/max over the runs; numba's compile (or cache load) is done first, and the time the
first node of the process spends loading its compiled SYNC answer (sim_node/sync_kernel.py: its
tables and the first call, i.e. numba's on-disk cache, or the compile when there is none) is printed.
"""
from __future__ import annotations

import argparse
import statistics
import time
import uuid

from hybrid_hil.drivers.arm import jacobian
from hybrid_hil.drivers.inproc import InProcessBus
from hybrid_hil.drivers.ports import ControllerPort, Request
from hybrid_hil.sim_node.config import NodeParams, SimConfig
from hybrid_hil.sim_node.node import SimNode
from hybrid_hil.sim_node.plant import ArmPlant


def _push(plant: ArmPlant, fx: float) -> tuple[float, float]:
    out = plant.outputs()
    j = jacobian(out.q1, out.q2, plant.params.geometry.link_offset)
    return float(j[0, 0] * fx), float(j[0, 1] * fx)


_timer = time.process_time


def run_node(rate: float, sim_s: float) -> tuple[float, float]:
    """(loop RTF, node-only RTF) of one run."""
    sim = SimConfig(node=NodeParams(rate_hz=rate))
    channel = f"bench-{uuid.uuid4().hex}"
    cbus, nbus = InProcessBus(channel), InProcessBus(channel)
    node = SimNode(nbus, sim, heartbeat="sim")   # pumped in lockstep: heartbeat in simulated time
    port = ControllerPort(cbus)
    clock = time.perf_counter
    timer = _timer
    spent = [0.0]
    pump_node = node.pump

    def pump() -> int:
        t = timer()
        n = pump_node()
        spent[0] += timer() - t
        return n

    try:
        port.request(Request.ENABLE)
        pump()
        tau = _push(node.plant, 8.0)
        n = round(sim_s * rate)
        spent[0] = 0.0
        t0 = timer()
        for tick in range(n):
            port.send_sync(tick)
            if not port.wait_for_tick(tick, clock() + 1.0, clock, pump):
                raise RuntimeError(f"tick {tick}: no answer")
            port.send_command(tick, tau[0], tau[1], True)
        pump()
        wall = timer() - t0
    finally:
        cbus.shutdown()
        nbus.shutdown()
    if not node.last_outputs.in_contact or node.commands_applied != n:
        raise RuntimeError("bench: the node lost contact or missed commands")
    return n / rate / wall, n / rate / spent[0]


def run_plant(rate: float, sim_s: float) -> float:
    plant = ArmPlant()
    plant.place_touching(0.30)
    tau = _push(plant, 8.0)
    period = 1.0 / rate
    n = round(sim_s * rate)
    t0 = _timer()
    for _ in range(n):
        plant.advance(tau, period)
    return n * period / (_timer() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--sim", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--rate", type=float, default=1000.0, help="servo (SYNC) rate, Hz")
    ap.add_argument("--wall", action="store_true", help="time wall-clock seconds, not CPU seconds")
    args = ap.parse_args()
    global _timer
    if args.wall:
        _timer = time.perf_counter
    build, spent = SimNode._build_kernel, []

    def timed_build(self) -> None:
        t = time.perf_counter()
        build(self)
        spent.append(time.perf_counter() - t)
    SimNode._build_kernel = timed_build
    run_node(args.rate, 0.02)                 # compile / load the numba cache, warm the codecs
    SimNode._build_kernel = build
    loops, nodes, plants = [], [], []
    for _ in range(args.runs):
        loop, node = run_node(args.rate, args.sim)
        loops.append(loop)
        nodes.append(node)
        plants.append(run_plant(args.rate, args.sim))
    print(f"node in lockstep at {args.rate:g} Hz servo, plant at {ArmPlant().params.step_hz} Hz, "
          f"{args.runs} runs of {args.sim:g} s simulated (in contact, ~8 N push)")
    for label, r in (("loop (driver + bus + node)", loops), ("node only (time in pump)", nodes),
                     ("plant alone (advance/period)", plants)):
        print(f"  {label:30s} median {statistics.median(r):7.1f}x real time ({'wall' if args.wall else 'CPU'})   (min {min(r):.1f}, max {max(r):.1f})")
    if spent:
        print(f"  the first node's compiled SYNC answer: tables + first call {spent[0] * 1e3:.1f} ms wall "
              f"(numba's cache load; a compile when sim_node/__pycache__ has none)")
    per_cycle = 1e6 / (statistics.median(loops) * args.rate)
    print(f"  loop cycle: median {per_cycle:.1f} us {'wall' if args.wall else 'CPU'} per {1e3 / args.rate:g} ms simulated")


if __name__ == "__main__":
    main()
