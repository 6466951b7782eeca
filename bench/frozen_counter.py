"""The frozen-alive-counter fault (issue 10) in both clocks: detection time and what it costs.

    .venv/bin/python bench/frozen_counter.py [--repeats 3]

fig7 at 1 kHz on the embedded rig; at experiment time 0.3 s (torque enabled, in contact) the node's
E2E counters freeze (faults.freeze_counter switched on from its truth hook).  Quotes, per clock, the
ticks (= simulated ms in lockstep, wall ms on the wall clock) from the freeze to the safe stop, the
stop reason, the frames classified REPEATED, and the wall time the lockstep loop spent between the
freeze and the stop (before the fix it crawled at about 4 cycles per second, with torque on).
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from hybrid_hil.drivers.ports import ControllerPort
from hybrid_hil.hil.calibrate import calibrate_embedded
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.loop import ControlLoop
from hybrid_hil.hil.rig import EmbeddedRig


def run(clock: str) -> dict:
    exp = load_experiment("fig7", [f"clock={clock}", "duration_s=1.5"])
    freeze_tick = round(exp.settle_s * exp.rate_hz) + round(0.3 * exp.rate_hz)
    seen = {"armed": False, "at": None, "wall": None}

    def truth(t, out, tau, node) -> None:
        if seen["armed"] and seen["at"] is None and node.tick >= freeze_tick:
            seen["at"], seen["wall"], seen["state"] = node.tick, time.perf_counter(), node.state.name
            node.config = dataclasses.replace(node.config,
                                              faults=dataclasses.replace(node.config.faults, freeze_counter=True))

    rig = EmbeddedRig(exp.sim_config(), truth=truth)
    try:
        port = ControllerPort(rig.controller_bus)
        port.wrist.calibration = calibrate_embedded(exp.sim_config(), port, rig.idle, exp.rate_hz, rig.lockstep)
        seen["armed"] = True
        loop = ControlLoop(port, HybridController(exp.controller_params()), exp, lockstep=rig.lockstep,
                           idle=rig.idle, frame_timeout_s=0.5 if rig.lockstep else 0.0, truth_contact=rig.contact)
        result = loop.run()
        t_end = time.perf_counter()
    finally:
        rig.close()
    if seen["at"] is None:      # the run ended before the freeze (a host stall on the wall clock)
        return {"ticks": None, "status": result.status, "timeout_ms": exp.limits.sensor_timeout_ms}
    return {"ticks": loop.tick - seen["at"], "status": result.status, "state_at_freeze": seen["state"],
            "repeated": port.counters()["e2e_repeated"], "wall_ms": (t_end - seen["wall"]) * 1e3,
            "timeout_ms": exp.limits.sensor_timeout_ms}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    for clock in ("lockstep", "wall"):
        every = [run(clock) for _ in range(a.repeats)]
        for r in every:
            print(f"{clock}: {r}")
        rs = [r for r in every if r["ticks"] is not None]
        if not rs:
            print(f"{clock}: no run reached the freeze")
            continue
        print(f"{clock}: freeze -> safe stop {statistics.median(r['ticks'] for r in rs):.0f} ticks "
              f"(min {min(r['ticks'] for r in rs)}, max {max(r['ticks'] for r in rs)}; sensor timeout "
              f"{rs[0]['timeout_ms']:g} ms = {rs[0]['timeout_ms']:g} ticks at 1 kHz), wall time freeze -> stop "
              f"median {statistics.median(r['wall_ms'] for r in rs):.1f} ms, reason: {rs[0]['status']}")


if __name__ == "__main__":
    main()
