"""Lockstep speed of the full stack at 1 kHz servo: node, bus, controller, recorder.

    .venv/bin/python bench/lockstep_speed.py [--runs 5]

`hil run fig9` (2.667 s + 0.5 s settle at 1 kHz, lockstep, embedded rig) with and without the
MCAP recorder; simulated seconds per wall second of the loop (the live calibration before the
run is not counted).  Median of the runs.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile


def speed(record: bool, tmp: str, i: int = 0) -> float:
    out = ["--out", f"{tmp}/run{i}.mcap"] if record else ["--no-record"]   # recordings are never overwritten
    r = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig9", "--json", *out],
                       capture_output=True, text=True, timeout=600, check=True)
    s = json.loads(r.stdout)
    assert s["status"] == "completed", s["status"]
    if record:
        assert s["recorder"]["dropped"] == 0
    return s["speed_x_realtime"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for record in (False, True):
            xs = [speed(record, tmp, i) for i in range(a.runs)]
            print(f"full stack, lockstep 1 kHz, {'with' if record else 'without'} the recorder: "
                  f"median {statistics.median(xs):.1f}x real time (runs {', '.join(f'{x:.1f}' for x in xs)})")


if __name__ == "__main__":
    main()
