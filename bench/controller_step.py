"""Cost of one ``HybridController.step`` for the 2-DOF arm: median and p99 microseconds per call.

    .venv/bin/python bench/controller_step.py [--n 20000] [--compare OLD_CONTROLLER.py]

Per preset (default at 1 kHz and 120 Hz, paper at 60 Hz) on a fixed in-contact input (the
hand at C = (0, 0.30) m, 4.9 N sensed, F_d 5 N, a small joint jitter so the velocity and the
stages work).  ``--compare`` also times another implementation of the same API (a file that
defines ``presets()`` and ``HybridController``, e.g. the pre-stage controller.py from git:
``git show 82875d1:hil/controller.py > /tmp/old.py``) in the same run, interleaved, so the ratio
survives a loaded machine.
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time

from hybrid_hil.hil.control import HybridController, presets

CASES = (("default", 1000.0), ("default", 120.0), ("paper", 60.0))


def _inputs(k: int):
    q = (0.2204, 0.6831 + 1e-6 * (k % 3))
    return q, (4.9, 0.1), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0)


def time_steps(ctl, n: int) -> list[float]:
    ctl.reset((0.2204, 0.6831), (0.0, 0.0))
    step = ctl.step
    inputs = [_inputs(k) for k in range(3)]
    out = []
    clock = time.perf_counter
    for k in range(n):
        a = inputs[k % 3]
        t0 = clock()
        step(*a)
        out.append(clock() - t0)
    return out


def _stats(samples: list[float]) -> tuple[float, float]:
    s = sorted(samples)
    return statistics.median(s) * 1e6, s[int(len(s) * 0.99)] * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--compare", help="another controller module (file) to time in the same run")
    args = ap.parse_args(argv)
    other = None
    if args.compare:
        spec = importlib.util.spec_from_file_location("other_controller", args.compare)
        other = importlib.util.module_from_spec(spec)
        sys.modules["other_controller"] = other
        spec.loader.exec_module(other)
    print("| preset @ rate | this: median / p99 us | " + ("compared: median / p99 us | ratio |" if other else ""))
    for preset, rate in CASES:
        new = HybridController(presets()[preset], rate_hz=rate)
        rounds_new, rounds_old = [], []
        for _ in range(5):      # interleaved rounds: both see the same machine load
            rounds_new += time_steps(new, args.n // 5)
            if other:
                rounds_old += time_steps(other.HybridController(other.presets()[preset], rate_hz=rate), args.n // 5)
        m, p = _stats(rounds_new)
        line = f"| {preset} @ {rate:g} Hz | {m:.1f} / {p:.1f} |"
        if other:
            mo, po = _stats(rounds_old)
            line += f" {mo:.1f} / {po:.1f} | {m / mo:.2f} |"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
