"""Real-time factor of the simulated plant (simulated s per wall s) at its 48 kHz step.

    .venv/bin/python bench/plant_rtf.py [--runs 7] [--sim 2.0]
    NUMBA_DISABLE_JIT=1 .venv/bin/python bench/plant_rtf.py --sim 0.05 --runs 3   # pure Python

Cases: the hand in free space and the hand in contact (preloaded 5 N against the
default surface at x = 0.70 m, joints in stiction and then driven), each with
advance() called per 1 ms (a CAN-rate node) and per 1/60 s (one servo period).
Prints the median and the min/max over the runs; the first call's numba compile
is done before timing.
"""
from __future__ import annotations

import argparse
import statistics
import time

from hybrid_hil.sim_node.plant import ArmPlant
from hybrid_hil.sim_node.surface import SurfaceScenario


def _run(contact: bool, chunk: float, sim: float) -> float:
    if contact:
        plant = ArmPlant()
        tau = plant.place_touching(0.30, preload=5.0)
        tau = (tau[0] + 0.5, tau[1] + 6.0)        # push harder: the arm moves, the hand rings
    else:
        plant = ArmPlant(surface=SurfaceScenario(offset=100.0))
        plant.reset((0.2, 0.6), qd=(0.2, 0.05))
        tau = (6.0, 5.0)
    n = round(sim / chunk)
    t0 = time.perf_counter()
    for _ in range(n):
        plant.advance(tau, chunk)
    wall = time.perf_counter() - t0
    if contact:
        assert plant.outputs().in_contact
    return n * chunk / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--sim", type=float, default=2.0, help="simulated seconds per run")
    args = ap.parse_args()
    _run(True, 1e-3, 1e-3)                         # compile (or load the cache) first
    print(f"plant real-time factor at {ArmPlant().params.step_hz} Hz, "
          f"{args.runs} runs of {args.sim} s simulated")
    for contact in (False, True):
        for chunk, label in ((1e-3, "1 ms"), (1 / 60, "1/60 s")):
            r = [_run(contact, chunk, args.sim) for _ in range(args.runs)]
            print(f"  {'contact' if contact else 'free   '}  advance per {label:6s}: "
                  f"median {statistics.median(r):8.1f}x   (min {min(r):.1f}, max {max(r):.1f})")


if __name__ == "__main__":
    main()
