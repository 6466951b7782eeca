"""Per-cycle cost of each stage of the default preset: ``step`` with the stage and without it.

    .venv/bin/python bench/stage_cost.py [--n 20000] [--rounds 5] [--rates 1000,120] [--compare-yaml OLD.yaml]
                                         [--compare-rev REV]
    .venv/bin/python bench/stage_cost.py --numba-call     # a numba kernel's call cost from Python

For each servo rate: the median microseconds per ``HybridController.step`` of the whole preset,
then per active stage the median with that stage disabled (``enabled: false``) and the difference
(the stage's cost).  Rounds interleaved so the differences survive a loaded machine; same fixed
in-contact input as bench/controller_step.py.  ``--compare-yaml``: another default preset (e.g.
``git show REV:hil/control/preset_files/default.yaml > /tmp/old.yaml``), built with this code, timed
in the same rounds: the cost of a preset change on the same law.  ``--compare-rev REV``: the
controller package at REV (bench/controller_step.py's copy, today's presets), whole and with each
stage off, in the same rounds.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from controller_step import from_revision, time_steps  # noqa: E402

from hybrid_hil.hil.control import HybridController  # noqa: E402
from hybrid_hil.hil.offline import preset_params  # noqa: E402


def numba_call(n: int) -> int:
    """Median us per call of an njit kernel with 1, 8 and 24 float arguments and a 1- or 7-float tuple
    back (the hold stage's arithmetic needs ~24 in and 7 out), and the same body as plain Python."""
    import time

    import numba

    def small(a):
        return a * 2.0

    def mid(a, b, c, d, e, f, g, h):
        return a * b + c * d - e * f + g * h

    def big(a, b, c, d, e, f, g, h, i, j, k, l, m, n_, o, p, q, r, s, t, u, v, w, x):
        y = a * b + c * d - e * f + g * h
        return (y + i * j, y - k * l, m * n_ + o, p * q + r, s * t, u * v, w * x)

    args = {small: (1.5,), mid: (1.5,) * 8, big: (1.5,) * 24}
    clock = time.perf_counter
    print("| kernel | numba njit, us | plain Python, us |\n| --- | --- | --- |")
    for fn, a in args.items():
        jit = numba.njit(cache=False)(fn)
        jit(*a)
        res = []
        for f in (jit, fn):
            samples = []
            for _ in range(n):
                t0 = clock()
                f(*a)
                samples.append(clock() - t0)
            res.append(statistics.median(samples) * 1e6)
        print(f"| {fn.__name__}: {len(a)} floats in | {res[0]:.2f} | {res[1]:.2f} |")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--rates", default="1000,120")
    ap.add_argument("--rounds", type=int, default=5,
                    help="interleaved rounds the steps are split into (more: finer interleaving on a loaded machine)")
    ap.add_argument("--compare-yaml", help="another preset file to time against the shipped default")
    ap.add_argument("--compare-rev", help="also hil/control as of this git revision (today's presets), its "
                                          "stages ablated the same way, in the same rounds")
    ap.add_argument("--numba-call", action="store_true",
                    help="only: what one call of a numba kernel costs from Python with a hook's argument count")
    args = ap.parse_args(argv)
    if args.numba_call:
        return numba_call(args.n)
    rev = from_revision(args.compare_rev) if args.compare_rev else None
    other = None
    if args.compare_yaml:
        from hybrid_hil.drivers.config import build, parse_yaml
        from hybrid_hil.hil.control import ControllerParams
        with open(args.compare_yaml) as fh:
            data = parse_yaml(fh.read(), args.compare_yaml)
        data.pop("description", None)
        other = build(ControllerParams, data)
    for rate in (float(r) for r in args.rates.split(",")):
        full = HybridController(preset_params("default"), rate_hz=rate)
        names = list(full.stages)
        ctls = {None: full}
        if other is not None:
            ctls["(compared preset)"] = HybridController(other, rate_hz=rate)
        for name in names:
            ctls[name] = HybridController(preset_params("default", [f"stages.{name}.enabled=false"]), rate_hz=rate)
        if rev is not None:
            ctls[("rev", None)] = rev.make("default", rate)
            for name in names:
                ctls[("rev", name)] = rev.make("default", rate, (f"stages.{name}.enabled=false",))
        samples = {k: [] for k in ctls}
        for _ in range(args.rounds):
            for k, c in ctls.items():
                samples[k] += time_steps(c, args.n // args.rounds)
        med = {k: statistics.median(v) * 1e6 for k, v in samples.items()}
        print(f"\n### default @ {rate:g} Hz: step median {med[None]:.1f} us")
        if other is not None:
            print(f"compared preset ({args.compare_yaml}): {med['(compared preset)']:.1f} us, "
                  f"ratio {med[None] / med['(compared preset)']:.2f}")
        print()
        if rev is None:
            print("| stage | step without it, us | the stage's cost, us |\n| --- | --- | --- |")
            for name in names:
                print(f"| {name} | {med[name]:.1f} | {med[None] - med[name]:.1f} |")
            continue
        r0 = med[("rev", None)]
        print(f"{rev.name}: step median {r0:.1f} us, ratio {med[None] / r0:.2f}\n")
        print(f"| stage | step without it, us | the stage's cost, us | {rev.name}: without it | its cost |\n"
              "| --- | --- | --- | --- | --- |")
        for name in names:
            print(f"| {name} | {med[name]:.1f} | {med[None] - med[name]:.1f} | {med[('rev', name)]:.1f} | "
                  f"{r0 - med[('rev', name)]:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
