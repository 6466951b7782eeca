"""Start-up split of a warm ``hil run fig7 --duration 0.1``: where the wall second goes.

    .venv/bin/python bench/startup.py [--runs 5] [--experiment fig7] [--duration 0.1]

1. The whole command as a user runs it (a fresh interpreter each time, numba's cache warm):
   wall time, min/median/max of ``--runs``.
2. The split, measured in a fresh interpreter per run that times each phase of
   ``hil run`` by wrapping the functions that do it (nothing in the package changes):
   interpreter start, imports (``hybrid_hil.hil.run`` and what it pulls in), config
   (experiment load), recorder start, rig build (the simulated node; numba loads its cached
   kernel here), calibration (the fixture programme + fit), the loop, recording close; "other"
   is the rest (argument parsing, summary, exit).  Median per phase over the runs.
The machine is shared: quote the load (``uptime``) beside the figures.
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

CHILD = r"""
import json, sys, time
T = {"t0": time.perf_counter()}
import hybrid_hil.hil.cli as cli
T["cli"] = time.perf_counter()
import hybrid_hil.hil.run as run
T["imports"] = time.perf_counter()
phases = {}

def timed(owner, name, key):
    fn = getattr(owner, name)
    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            phases[key] = phases.get(key, 0.0) + time.perf_counter() - t
    setattr(owner, name, wrapper)

import hybrid_hil.hil.rig as rig
import hybrid_hil.hil.calibrate as calibrate
import hybrid_hil.hil.loop as loop
import hybrid_hil.logs.recorder as recorder
timed(run, "load_experiment", "config")
timed(rig.EmbeddedRig, "__init__", "rig")
timed(calibrate, "calibrate_embedded", "calibration")
timed(loop.ControlLoop, "run", "loop")
timed(recorder.Recorder, "start", "recorder_start")
timed(recorder.Recorder, "close", "recording_close")
rc = cli.main(sys.argv[1:])
T["end"] = time.perf_counter()
out = {"import_cli": T["cli"] - T["t0"], "import_run": T["imports"] - T["cli"], **phases,
       "main": T["end"] - T["imports"]}
print("SPLIT " + json.dumps(out), file=sys.stderr)
sys.exit(rc)
"""


def cmd(exp: str, duration: float, out: str) -> list[str]:
    return ["run", exp, "--duration", str(duration), "--out", out, "--quiet", "--json"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--experiment", default="fig7")
    ap.add_argument("--duration", type=float, default=0.1)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        # warm numba's cache and the OS's file cache first
        subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", *cmd(a.experiment, a.duration,
                                                                          f"{tmp}/warm.mcap")],
                       capture_output=True, check=True)
        walls = []
        for i in range(a.runs):
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli",
                                *cmd(a.experiment, a.duration, f"{tmp}/w{i}.mcap")],
                               capture_output=True, text=True, check=True)
            walls.append(time.perf_counter() - t)
            assert json.loads(r.stdout)["status"] == "completed"
        splits = []
        for i in range(a.runs):
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-c", CHILD, *cmd(a.experiment, a.duration, f"{tmp}/s{i}.mcap")],
                               capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t
            line = [ln for ln in r.stderr.splitlines() if ln.startswith("SPLIT ")][-1]
            s = json.loads(line[6:])
            inner = s["import_cli"] + s["import_run"] + s["main"]
            s["interpreter+exit"] = wall - inner
            s["other"] = s["main"] - sum(s.get(k, 0.0) for k in ("config", "recorder_start", "rig", "calibration",
                                                                 "loop", "recording_close"))
            s["wall"] = wall
            splits.append(s)
    print(f"`hil run {a.experiment} --duration {a.duration}` (warm, recorded), {a.runs} runs: wall "
          f"min {min(walls):.3f} s, median {statistics.median(walls):.3f} s, max {max(walls):.3f} s")
    print(f"load: {os.getloadavg()[0]:.2f} (1 min average) on {os.cpu_count()} cores")
    print("split (median of the runs, s):")
    for k in ("interpreter+exit", "import_cli", "import_run", "config", "recorder_start", "rig", "calibration",
              "loop", "recording_close", "other", "wall"):
        vals = [s.get(k, 0.0) for s in splits]
        print(f"  {k:18s} {statistics.median(vals):.3f}")


if __name__ == "__main__":
    main()
