"""Cost of refusing bad input: each file of the bad-input corpus through ``hil run`` (in process), timed.

    .venv/bin/python bench/bad_input_cost.py [--reps 5]

For every file of tests/data/bad_configs and tests/data/bad_calibrations it
runs ``hil run FILE --no-record --quiet`` (a calibration with fig7), checks
that the answer is exit 2 with one ``hil: error:`` line, and prints the
median and the worst wall time of ``--reps`` runs, and the length of the
error line.  Issue 10's goal: every refusal in under a second, the line
short (the alias bombs must never be expanded into the message).
Timings are wall clock on a shared machine: read the medians.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import time
from pathlib import Path

from hybrid_hil.hil.cli import main as hil

ROOT = Path(__file__).resolve().parents[1]


def _once(argv: list[str]) -> tuple[float, int, str]:
    err = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = hil(argv)
    return time.perf_counter() - t0, rc, err.getvalue().strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    cases = [(p, ["run", str(p), "--no-record", "--quiet"])
             for p in sorted((ROOT / "tests/data/bad_configs").glob("*.yaml"))]
    cases += [(p, ["run", "fig7", "--calibration", str(p), "--no-record", "--quiet"])
              for p in sorted((ROOT / "tests/data/bad_calibrations").glob("*.yaml"))]
    _once(cases[0][1])   # imports, numba cache
    worst = 0.0
    print(f"{'file':50s} {'median ms':>10s} {'max ms':>8s} {'line':>5s}  ok")
    for path, argv in cases:
        runs = [_once(argv) for _ in range(args.reps)]
        times = [r[0] for r in runs]
        rc, line = runs[-1][1], runs[-1][2]
        ok = rc == 2 and len(line.splitlines()) == 1 and line.startswith("hil: error: ")
        worst = max(worst, max(times))
        print(f"{path.parent.name + '/' + path.name:50s} {1e3 * statistics.median(times):10.1f} "
              f"{1e3 * max(times):8.1f} {len(line):5d}  {'yes' if ok else 'NO: ' + line[:60]}")
    print(f"worst single refusal: {1e3 * worst:.1f} ms over {len(cases)} files x {args.reps} runs")


if __name__ == "__main__":
    main()
