"""Speed-up of a 48-point ``hil sweep`` study on 1, 2 and all cores (and optionally a local Ray instance).

The study: Fig 7 (duration 0.3 s, settle 0.2 s) over rate {500, 1000} x Kr {3e5, 9e5, 3e6} x
wrist seed 0..7 = 48 lockstep points.  Each worker count runs the whole study into a fresh
folder; the figure is the study's wall time (validation, pool start, all points, tables).
A model beside it: T(N) = T_fixed + ceil(48 / N) * t_point, with t_point the median wall time
of one point (from the rows) and T_fixed the rest of the 1-worker run, predicts other core
counts.  The machine is shared (other processes load its cores): quote ratios of one run.

    .venv/bin/python bench/sweep_speedup.py [--workers 1,2,4] [--ray] [--repeat R] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

from hybrid_hil.hil.cli import build_parser
from hybrid_hil.hil.sweep import load_study, run_study

STUDY = """
description: "bench: 48 short Fig 7 points"
experiment: fig7
set: [duration_s=0.3, settle_s=0.2]
axes:
  - {key: rate_hz, values: [500, 1000]}
  - {key: sim.plant.Kr, values: [3.0e5, 9.0e5, 3.0e6]}
  - {key: sim.wrist.seed, name: seed, range: {start: 0, stop: 7, step: 1}}
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cores = len(os.sched_getaffinity(0))
    ap.add_argument("--workers", default=",".join(str(n) for n in sorted({1, 2, cores})))
    ap.add_argument("--ray", action="store_true", help="also run it on a local Ray instance with all cores")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of the whole plan, interleaved (medians reported)")
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench48.yaml"
        path.write_text(STUDY)
        t = time.perf_counter()
        study = load_study(str(path))
        t_validate = time.perf_counter() - t
        assert len(study.points) == 48
        runs = []
        plan = [("local", int(n)) for n in a.workers.split(",")] + ([("ray", cores)] if a.ray else [])
        for rnd in range(a.repeat):
            for kind, n in plan:
                out = Path(tmp) / f"{kind}-{n}-{rnd}"
                t = time.perf_counter()
                res = run_study(study, out, build_parser().parse_args, workers=n,
                                ray_address="local" if kind == "ray" else None, quiet=True)
                wall = time.perf_counter() - t
                point_s = [r["wall_s"] for r in res.rows]
                ok = sum(r["status"] == "completed" for r in res.rows)
                runs.append({"executor": kind, "workers": n, "round": rnd, "wall_s": wall, "completed": ok,
                             "point_median_s": statistics.median(point_s), "point_sum_s": sum(point_s),
                             "load_avg_1min": os.getloadavg()[0]})
                print(f"round {rnd} {kind:5s} workers={n:2d}  study {wall:6.1f} s  points {ok}/48  point median "
                      f"{statistics.median(point_s):.2f} s  load {os.getloadavg()[0]:.1f}", flush=True)
    # per configuration: the median over the rounds
    runs_all = runs
    runs = []
    for kind, n in plan:
        mine = [r for r in runs_all if r["executor"] == kind and r["workers"] == n]
        runs.append({"executor": kind, "workers": n, "wall_s": statistics.median(r["wall_s"] for r in mine),
                     "point_median_s": statistics.median(r["point_median_s"] for r in mine),
                     "point_sum_s": statistics.median(r["point_sum_s"] for r in mine), "rounds": len(mine)})
    base = next(r for r in runs if r["executor"] == "local" and r["workers"] == 1) if any(
        r["executor"] == "local" and r["workers"] == 1 for r in runs) else runs[0]
    t_point = base["point_median_s"]
    t_fixed = max(0.0, base["wall_s"] - base["point_sum_s"])
    print(f"\nvalidation of 48 points: {t_validate:.2f} s; cores here: {cores}; "
          f"model: T(N) = {t_fixed:.1f} s + ceil(48/N) x {t_point:.2f} s")
    print(f"{'executor':8s} {'N':>3s} {'wall s':>8s} {'speed-up':>9s} {'efficiency':>10s}")
    for r in runs:
        sp = base["wall_s"] / r["wall_s"]
        r["speedup"], r["efficiency"] = sp, sp / r["workers"]
        print(f"{r['executor']:8s} {r['workers']:3d} {r['wall_s']:8.1f} {sp:9.2f} {sp / r['workers']:10.2f}")
    model = {n: t_fixed + math.ceil(48 / n) * t_point for n in (1, 2, 4, 8, 16, 48)}
    print("model (an idle machine with N free cores, one point per core): " + ", ".join(
        f"N={n}: {model[1] / v:.1f}x" for n, v in model.items()))
    if a.json:
        Path(a.json).write_text(json.dumps({"runs": runs, "all_runs": runs_all, "validate_s": t_validate, "cores": cores,
                                            "t_point_s": t_point, "t_fixed_s": t_fixed,
                                            "model_speedup": {n: model[1] / v for n, v in model.items()}}, indent=1))


if __name__ == "__main__":
    main()
