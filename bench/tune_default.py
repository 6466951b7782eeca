"""Tuning aid for the ``default`` controller preset: runs the offline acceptance experiments.

    .venv/bin/python bench/tune_default.py [--preset default] [--rate 1000] [--set force.kp=[2,2]] ...

Prints every acceptance metric (hil/offline.py, logs/metrics.py) per experiment, with the
stack's sensed-force noise (0.17 N RMS) unless --noise says otherwise; the acceptance figures
themselves come from the stack (hil run ... --json, tests/hil/test_acceptance.py).
``--set`` paths are the controller's (ControllerParams: ``stages.damping.enabled=false`` ablates a
stage).  The contact observer stage (hil/control/observer.py, off in the preset) at 120 Hz:

    .venv/bin/python bench/tune_default.py --rate 120 --noise 0.18 --set stages.observer.enabled=true \
        --set stages.gain_set.force.tau_max=[1,1]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from hybrid_hil.hil.control import ControllerParams
from hybrid_hil.hil.offline import STACK_FORCE_NOISE, preset_params, run_all



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--rate", type=float, action="append")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--noise", type=float, default=STACK_FORCE_NOISE,
                    help="sensed-force noise, N RMS per sample (default: the bus stack's, 0.17)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--only", action="append", help="experiment names to run (fig7_1N ... fig10)")
    ap.add_argument("--timing", action="store_true", help="also time HybridController.step (median, p99)")
    args = ap.parse_args(argv)
    params = preset_params(args.preset, args.set)
    allres = {}
    for rate in args.rate or [None]:
        t0 = time.perf_counter()
        res = run_all(params, rate, force_noise=args.noise, only=args.only)
        allres[str(rate or params.rate_hz)] = res
        if not args.json:
            print(f"# {args.preset} @ {rate or params.rate_hz:g} Hz ({time.perf_counter() - t0:.1f} s)")
            for k, v in res.items():
                print(f"  {k:9s} " + "  ".join(f"{a}={b:.4g}" for a, b in v.items()))
    if args.timing:
        print(step_timing(params))
    if args.json:
        json.dump(allres, sys.stdout, indent=1)
    return 0


def step_timing(params: ControllerParams, n: int = 20000) -> str:
    """Median and 99th percentile of one controller step, in microseconds."""
    from hybrid_hil.hil.control import HybridController
    c = HybridController(params)
    q = (0.2204, 0.6831)
    c.reset(q, (0.0, 0.0))
    samples = []
    for k in range(n):
        qk = (q[0], q[1] + 1e-6 * (k % 3))
        t0 = time.perf_counter()
        c.step(qk, (4.9, 0.1), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0))
        samples.append(time.perf_counter() - t0)
    samples.sort()
    return (f"step: median {samples[n // 2] * 1e6:.1f} us, p99 {samples[int(n * 0.99)] * 1e6:.1f} us "
            f"({n} steps, N = {params.n})")


if __name__ == "__main__":
    raise SystemExit(main())
