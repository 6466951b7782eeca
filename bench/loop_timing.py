"""Wall-clock timing of the 1 kHz loop: the node in-process, and as its own process over a bus.

    .venv/bin/python bench/loop_timing.py [--seconds 10] [--runs 3] [--rate 1000]

Cases, each with and without --realtime (SCHED_FIFO + frozen gc + mlockall):
- in-process: `hil run fig7 --clock wall` (the embedded rig's node on its own thread);
- own process: `hil sim -i udp_multicast` and `hil run -i udp_multicast` as two
  processes, linked through an IPv4 multicast group inside ../shared/netns/run-in-netns
  (a private loopback-only network namespace: nothing leaves the machine).  The
  script re-runs itself inside the namespace for this case.

Figures: the fraction of cycles on time (this tick's sensor frames in and its
command sent before the next cycle's scheduled start), the stricter fraction of
cycles that also started within 10 % of a period of their schedule, SYNC ->
command latency median and p99, lateness p99.  The safety timeouts are raised for the bench
(sensor 1 s, watchdog 1 s) so one stall of this shared machine does not end the
run early: the point is the timing distribution over the whole run, not the
monitors (tests cover those).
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

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
NETNS = os.path.join(ROOT, "..", "shared", "netns", "run-in-netns")
GROUP = "239.74.163.2"
RELAX = ["--set", "limits.sensor_timeout_ms=1000", "--set", "limits.status_timeout_ms=2000",
         "--set", "sim.node.watchdog_ms=1000"]
HIL = [sys.executable, "-m", "hybrid_hil.hil.cli"]


def hil_run(extra: list[str], seconds: float, rate: float, realtime: bool) -> dict:
    cmd = HIL + ["run", "fig7", "--json", "--no-record", "--duration", str(seconds), "--rate", str(rate)] + RELAX + extra
    if realtime:
        cmd.append("--realtime")
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds * 10 + 120, cwd=ROOT)
    if out.returncode not in (0, 3) or not out.stdout.strip():
        raise RuntimeError(f"hil run failed ({out.returncode}): {out.stderr.strip()[-500:]}")
    return json.loads(out.stdout)


def in_process(seconds: float, rate: float, realtime: bool) -> dict:
    return hil_run(["--clock", "wall"], seconds, rate, realtime)


def own_process(seconds: float, rate: float, realtime: bool) -> dict:
    bus = ["-i", "udp_multicast", "-c", GROUP]
    with tempfile.TemporaryDirectory() as tmp:
        node_cmd = HIL + ["sim", "--config", "fig7", "--clock", "wall", "--rate", str(rate), "--quiet",
                          "--set", "sim.node.watchdog_ms=1000"] + bus
        node = subprocess.Popen(node_cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            time.sleep(2.0)
            cal = os.path.join(tmp, "wrist.yaml")
            subprocess.run(HIL + ["calibrate", "--no-record", "--out", cal] + bus, cwd=ROOT, check=True,
                           capture_output=True, timeout=300)
            return hil_run(bus + ["--calibration", cal], seconds, rate, realtime)
        finally:
            node.terminate()
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                node.kill()


def figures(summary: dict) -> dict:
    t = summary["timing"]
    return {"status": summary["status"], "cycles": summary["cycles"], "on_time": t.get("on_time_fraction"),
            "prompt": t.get("start_within_10pct_fraction"),
            "lat_med_us": t["sync_to_cmd_median_us"], "lat_p99_us": t["sync_to_cmd_p99_us"],
            "late_p99_us": t.get("lateness_p99_us"), "missed": t["missed_cycles"]}


def report(name: str, runs: list[dict]) -> None:
    on = [r["on_time"] for r in runs]
    prompt = [r["prompt"] for r in runs]
    med = [r["lat_med_us"] for r in runs]
    p99 = [r["lat_p99_us"] for r in runs]
    print(f"{name:34s} on time {statistics.median(on):7.2%} (runs {', '.join(f'{x:.2%}' for x in on)})  "
          f"started within 10 %: {statistics.median(prompt):7.2%}  SYNC->cmd median {statistics.median(med):6.0f} us, p99 {statistics.median(p99):6.0f} us  "
          f"missed {sum(r['missed'] for r in runs)}  statuses {sorted(set(r['status'][:20] for r in runs))}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--case", choices=("all", "in-process", "own-process"), default="all")
    a = ap.parse_args()
    if a.case in ("all", "in-process"):
        for rt in (False, True):
            report(f"in-process{' --realtime' if rt else ''}",
                   [figures(in_process(a.seconds, a.rate, rt)) for _ in range(a.runs)])
    if a.case in ("all", "own-process"):
        if os.environ.get("HIL_IN_NETNS") != "1":
            env = dict(os.environ, HIL_IN_NETNS="1")
            subprocess.run(["bash", NETNS, "--", sys.executable, __file__, "--case", "own-process",
                            "--seconds", str(a.seconds), "--runs", str(a.runs), "--rate", str(a.rate)],
                           env=env, check=True)
            return
        for rt in (False, True):
            report(f"own process (udp_multicast){' --realtime' if rt else ''}",
                   [figures(own_process(a.seconds, a.rate, rt)) for _ in range(a.runs)])


if __name__ == "__main__":
    main()
