"""The Fig 11 acceptance study: N seeded peg-in-hole runs, offline (hil/fig11.py) or through the bus (--bus).

Each run draws the true hole's lateral offset (uniform +-study.offset_max, 2 mm) and tilt
(uniform +-study.tilt_max, 1 deg) against the nominal {C} the strategy uses, and a wrist
noise seed; the task (hil/tasks/fig11.yaml) runs plant + controller + strategy with no bus, or
with ``--bus`` as ``hil run fig11`` does (hil/taskloop.py ``run_bus``: the 3-joint node a peer on
the in-process CAN FD bus, the wrist calibrated on the fixture and tared, the control loop,
lockstep; not recorded unless ``--record DIR``).
Prints one line per run, the summary (success rate, insertion time median / max, longest
jam, peak forces, largest wall penetration) and writes JSON with --json.

    .venv/bin/python bench/fig11_study.py [--runs 50] [--seed 11] [--json out.json] [--set KEY=VALUE ...]
    .venv/bin/python bench/fig11_study.py --bus [--record DIR] ...
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

from hybrid_hil.hil.fig11 import draw_holes, load_task, run_task


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="fig11")
    ap.add_argument("--runs", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--bus", action="store_true", help="through the bus path (hil run fig11's), not offline")
    ap.add_argument("--record", metavar="DIR", help="--bus: record each run to DIR/run-NN.mcap")
    args = ap.parse_args(argv)
    task = load_task(args.task, args.set)
    st = task.study
    draws = draw_holes(st, args.runs, args.seed)
    rows = []
    t0 = time.perf_counter()
    for i, (off, tilt, seed) in enumerate(draws):
        if args.bus:
            import dataclasses
            import os
            from hybrid_hil.hil.taskloop import run_bus
            out = os.path.join(args.record, f"run-{i:02d}.mcap") if args.record else None
            summary = run_bus(dataclasses.replace(task, hole_offset=off, hole_tilt=tilt, seed=seed), out,
                              source=args.task)
            m = dict(summary["metrics"])
            if not m:      # stopped before a cycle ran: a failure with no figures
                m = dict.fromkeys(("time_to_depth_s", "insert_time_s", "longest_jam_s", "peak_sensed_force_N",
                                   "peak_contact_force_N", "peak_normal_force_N", "max_wall_pen_um"), math.nan)
                m.update(success=False, hole_offset_mm=off * 1e3, hole_tilt_deg=math.degrees(tilt))
            m["status"] = m.pop("task_status", summary["status"])
        else:
            m = run_task(task, off, tilt, seed=seed).metrics(task.depth_goal)
        m["run"] = i
        m["noise_seed"] = seed
        rows.append(m)
        print(f"{i:3d} offset {off * 1e3:+6.3f} mm tilt {math.degrees(tilt):+6.3f} deg: "
              f"{'ok  ' if m['success'] else 'FAIL'} t_depth {m['time_to_depth_s']:6.3f} s "
              f"jam {m['longest_jam_s']:5.3f} s F {m['peak_sensed_force_N']:5.1f} N "
              f"Fc {m['peak_contact_force_N']:6.1f} N N {m['peak_normal_force_N']:6.1f} N pen {m['max_wall_pen_um']:5.2f} um  {m['status']}",
              flush=True)
    wall = time.perf_counter() - t0
    ok = [m for m in rows if m["success"]]
    times = [m["time_to_depth_s"] for m in ok]
    ins = [m["insert_time_s"] for m in ok]
    summary = {
        "harness": ("bus (hil run fig11's path: the 3-joint node on the in-process CAN FD bus, lockstep)"
                    if args.bus else "offline (plant + controller + strategy, no bus)"),
        "runs": len(rows), "successes": len(ok), "success_rate": len(ok) / len(rows),
        "time_to_depth_median_s": statistics.median(times) if times else math.nan,
        "time_to_depth_max_s": max(times) if times else math.nan,
        "insert_time_median_s": statistics.median(ins) if ins else math.nan,
        "insert_time_max_s": max(ins) if ins else math.nan,
        "longest_jam_s": max(m["longest_jam_s"] for m in rows),
        "peak_sensed_force_N": max(m["peak_sensed_force_N"] for m in rows),
        "force_limit_N": task.limits.force_max,
        "peak_contact_force_N": max(m["peak_contact_force_N"] for m in rows),
        "peak_normal_force_N": max(m["peak_normal_force_N"] for m in rows),
        "max_wall_pen_um": max(m["max_wall_pen_um"] for m in rows),
        "clearance_um": task.sim.peg.clearance * 1e6,
        "failures": [{"run": m["run"], "status": m["status"], "offset_mm": m["hole_offset_mm"],
                      "tilt_deg": m["hole_tilt_deg"]} for m in rows if not m["success"]],
        "wall_s": wall,
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": summary, "runs": rows}, fh, indent=1)
    accept = (summary["success_rate"] >= st.success_rate and summary["longest_jam_s"] <= st.jam_limit_s
              and summary["peak_sensed_force_N"] < task.limits.force_max
              and summary["max_wall_pen_um"] <= 0.1 * summary["clearance_um"])
    print("acceptance:", "met" if accept else "NOT met")
    return 0 if accept else 1


if __name__ == "__main__":
    sys.exit(main())
