"""Replay throughput: `hil replay --json` of a 60 s fig9 recording, messages per second.

    .venv/bin/python bench/replay_speed.py [--duration 60] [--runs 3] [--recording RUN.mcap] [--profile]

Records `hil run fig9 --duration 60` (lockstep, embedded rig) once, unless ``--recording``
names one, then times `hil replay RUN.mcap --json` as a user runs it (a fresh interpreter
each time, the whole command: imports, read, decode, arrays, E2E re-classification of every
frame, metrics, JSON), ``--runs`` times; prints the median, min and max wall time and the
messages per second (messages read / wall time).  ``--profile``: one more replay in this
process under cProfile, the 25 costliest functions.  The machine is shared: quote the load.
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


def record(path: str, duration: float) -> None:
    r = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig9", "--duration", str(duration),
                        "--out", path, "--quiet", "--json"], capture_output=True, text=True, check=True)
    s = json.loads(r.stdout)
    assert s["status"] == "completed" and s["recorder"]["dropped"] == 0, s["status"]


def replay(path: str) -> tuple[float, dict]:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "replay", path, "--json"],
                       capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t
    return wall, json.loads(r.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--recording", help="an existing recording (default: record fig9 of --duration s)")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = a.recording
        if path is None:
            path = os.path.join(tmp, "fig9.mcap")
            t = time.perf_counter()
            record(path, a.duration)
            print(f"recorded fig9 --duration {a.duration:g} in {time.perf_counter() - t:.1f} s: "
                  f"{os.path.getsize(path) / 1e6:.1f} MB")
        walls = []
        n = 0
        for _ in range(a.runs):
            wall, s = replay(path)
            walls.append(wall)
            n = s["read"]["messages"]
            assert s["read"]["complete"], s["read"]["text"]
        med = statistics.median(walls)
        print(f"`hil replay --json`, {n} messages, {a.runs} runs: wall median {med:.2f} s "
              f"(min {min(walls):.2f}, max {max(walls):.2f}): {n / med / 1e3:.0f} k messages/s "
              f"(best {n / min(walls) / 1e3:.0f} k/s); load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        if a.profile:
            import cProfile
            import pstats

            from hybrid_hil.hil.replay import load_run
            from hybrid_hil.logs.replay import summarize
            pr = cProfile.Profile()
            pr.enable()
            summarize(load_run(path))
            pr.disable()
            pstats.Stats(pr).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
