"""Lockstep speed of the full stack at 1 kHz servo (node, bus, codecs, E2E, controller, recorder),
against the bare plant measured in the same run.

    .venv/bin/python bench/lockstep_speed.py [--runs 3] [--experiments fig7 fig8 fig9 fig10] [--baseline DIR]

Each experiment is run as ``hil run EXP --json`` (embedded rig, lockstep) with and without the MCAP
recorder; ``wall`` is its ``speed_x_realtime`` (simulated seconds per wall second of the loop, the
calibration before the run not counted), ``cpu`` its ``speed_x_cpu`` (simulated seconds per CPU second
of the whole process over the loop: loop, recorder and node threads together; a machine shared with
other jobs stretches wall time but hardly CPU time).  Right before each run the bare plant
(``ArmPlant.advance`` of one 1 ms period, the rig's plant and integration step, in contact) is timed
in this process for 0.3 s of CPU: ``ratio`` = stack cpu speed / plant cpu speed, the share of a cycle
the physics alone takes (the plant's own cpu speed is printed too).  min / median / max of the runs.

``--baseline DIR``: a second checkout (e.g. ``git worktree add /tmp/base REV``) with its own ``.venv``;
each run of this tree is paired with a run of DIR's code right before it (same experiment, same
recorder setting, same minute), and a ``base`` row and the paired speed-up (median of this tree's cpu
speed / the baseline's, per pair) are printed: on a machine shared with other jobs the pairs see the
same load.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

def plant_speed(seconds: float = 0.3) -> float:
    from hybrid_hil.sim_node.config import SimConfig
    from hybrid_hil.sim_node.plant import ArmPlant
    sim = SimConfig()
    plant = ArmPlant(sim.plant, sim.surface, tick_hz=1000.0)
    plant.place_touching(0.30)
    plant.advance((0.0, 0.0), 0.001)    # the numba kernel compiled / loaded
    n = 0
    t0 = time.process_time()
    while True:
        for _ in range(100):
            plant.advance((0.1, 2.0), 0.001)
        n += 100
        cpu = time.process_time() - t0
        if cpu >= seconds:
            return n * 0.001 / cpu


def stack_speed(exp: str, record: bool, tmp: str, i: int, python: str = sys.executable) -> tuple[float, float]:
    tag = "" if python == sys.executable else "base-"
    out = ["--out", os.path.join(tmp, f"{tag}{exp}-{i}.mcap")] if record else ["--no-record"]
    r = subprocess.run([python, "-m", "hybrid_hil.hil.cli", "run", exp, "--json", *out],
                       capture_output=True, text=True, timeout=900, cwd=os.path.dirname(os.path.dirname(python))
                       if python != sys.executable else None)
    if r.returncode != 0:
        raise SystemExit(f"hil run {exp}: exit {r.returncode}: {r.stderr.strip()[-400:]}")
    s = json.loads(r.stdout)
    assert s["status"] == "completed", s["status"]
    if record:
        assert s["recorder"]["dropped"] == 0
    return s["speed_x_realtime"], s["speed_x_cpu"]


def _mmm(xs: list[float]) -> str:
    return f"{min(xs):6.1f} {statistics.median(xs):6.1f} {max(xs):6.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--experiments", nargs="+", default=["fig7", "fig8", "fig9", "fig10"])
    ap.add_argument("--baseline", metavar="DIR", help="a checkout with its own .venv, run paired with this tree")
    a = ap.parse_args()
    base_py = None
    if a.baseline:
        base_py = os.path.join(os.path.abspath(a.baseline), ".venv", "bin", "python")
        if not os.path.exists(base_py):
            raise SystemExit(f"--baseline: no {base_py}")
    print(f"load average at start {os.getloadavg()[0]:.2f}; {a.runs} runs each; speeds min / median / max")
    print(f"{'experiment':10s} {'recorder':9s} {'wall x real time':>20s} {'cpu x real time':>20s} "
          f"{'ratio to the plant':>24s} {'plant cpu x':>20s}")
    with tempfile.TemporaryDirectory() as tmp:
        for exp in a.experiments:
            for record in (False, True):
                xs, cs, ratios, ps = [], [], [], []
                bxs, bcs, bratios, bps, pairs = [], [], [], [], []
                for i in range(a.runs):
                    if base_py is not None:
                        p = plant_speed()
                        x, c = stack_speed(exp, record, tmp, i, base_py)
                        bxs.append(x)
                        bcs.append(c)
                        bps.append(p)
                        bratios.append(c / p)
                    p = plant_speed()
                    x, c = stack_speed(exp, record, tmp, i)
                    xs.append(x)
                    cs.append(c)
                    ps.append(p)
                    ratios.append(c / p)
                    if base_py is not None:
                        pairs.append(c / bcs[-1])
                rec = 'on' if record else 'off'
                if base_py is not None:
                    print(f"{exp:10s} {rec + ' base':9s} {_mmm(bxs):>20s} {_mmm(bcs):>20s} "
                          f"{_mmm([100 * r for r in bratios]) + ' %':>24s} {_mmm(bps):>20s}")
                print(f"{exp:10s} {rec:9s} {_mmm(xs):>20s} {_mmm(cs):>20s} "
                      f"{_mmm([100 * r for r in ratios]) + ' %':>24s} {_mmm(ps):>20s}"
                      + (f"   x{statistics.median(pairs):.2f} the baseline (paired cpu)" if pairs else ""),
                      flush=True)
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
