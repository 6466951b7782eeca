"""Per-cycle cost of each stage of the default preset: ``step`` with the stage and without it.

    .venv/bin/python bench/stage_cost.py [--n 20000] [--rounds 5] [--rates 1000,120] [--compare-yaml OLD.yaml]

For each servo rate: the median microseconds per ``HybridController.step`` of the whole preset,
then per active stage the median with that stage disabled (``enabled: false``) and the difference
(the stage's cost).  Rounds interleaved so the differences survive a loaded machine; same fixed
in-contact input as bench/controller_step.py.  ``--compare-yaml``: another default preset (e.g.
``git show REV:hil/control/preset_files/default.yaml > /tmp/old.yaml``), built with this code, timed
in the same rounds: the cost of a preset change on the same law.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from controller_step import time_steps  # noqa: E402

from hybrid_hil.hil.control import HybridController  # noqa: E402
from hybrid_hil.hil.offline import preset_params  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--rates", default="1000,120")
    ap.add_argument("--rounds", type=int, default=5,
                    help="interleaved rounds the steps are split into (more: finer interleaving on a loaded machine)")
    ap.add_argument("--compare-yaml", help="another preset file to time against the shipped default")
    args = ap.parse_args(argv)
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
        print("| stage | step without it, us | the stage's cost, us |\n| --- | --- | --- |")
        for name in names:
            print(f"| {name} | {med[name]:.1f} | {med[None] - med[name]:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
