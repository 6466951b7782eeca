"""The fault-injection table for the README: every scenario, its detection time, outcome and what was lost.

    .venv/bin/python bench/fault_table.py               # everything (the netns part needs root + msgpack)
    .venv/bin/python bench/fault_table.py --no-process  # the in-process rig only
    .venv/bin/python bench/fault_table.py --json

The in-process scenarios are project code (hybrid_hil.hil.scenarios, shared with
tests/hil/test_faults.py); the process-level ones are tests/hil/test_process_faults.py's
(they drive hil run and hil sim as processes): lockstep ones give simulated ms and are
bit-reproducible; the process-level ones (hil run / hil sim as processes,
udp_multicast inside ../shared/netns/run-in-netns) and the junk-flood timing
are wall-clock figures on this host, so they are medians over --repeat runs.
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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hybrid_hil.hil import scenarios as F  # noqa: E402
from hybrid_hil.hil import process_scenarios as P  # noqa: E402


def _row(scenario: str, det, outcome: str, lost: str) -> dict:
    return {"scenario": scenario, "detection_ms": det, "outcome": outcome, "lost": lost}


def in_process_rows(tmp: Path, only: set[str] | None = None) -> list[dict]:
    rows = []
    for name, fn in (("random_loss", F.scenario_random_loss), ("sensor_blackout", F.scenario_sensor_blackout),
                     ("command_blackout", F.scenario_command_blackout), ("bit_flips", F.scenario_bit_flips),
                     ("junk_flood", F.scenario_junk_flood),
                     ("junk_flood_all_ids", lambda: F.scenario_junk_flood(foreign_only=False)),
                     ("node_killed", F.scenario_node_killed), ("estop_controller", F.scenario_estop_controller),
                     ("estop_device", F.scenario_estop_device), ("overforce", F.scenario_overforce),
                     ("sigint", lambda: F.scenario_sigint(tmp / "sigint.mcap")),
                     # issue 10: exceptions, the node's own failure, sensors and calibrations that cannot be right
                     ("exception_controller", lambda: F.scenario_exception_in_cycle("controller")),
                     ("exception_decode", lambda: F.scenario_exception_in_cycle("decode")),
                     ("exception_hook", lambda: F.scenario_exception_in_cycle("hook")),
                     ("device_internal", F.scenario_device_internal_fault),
                     ("stuck_gauge", F.scenario_stuck_gauge),
                     ("calibration_1000x", F.scenario_implausible_calibration),
                     ("calibration_zero", lambda: F.scenario_implausible_calibration("all zeros")),
                     ("calibration_sign", lambda: F.scenario_implausible_calibration("Fx sign flipped"))):
        if only is not None and name not in only:
            continue
        r = fn()
        rows.append({**_row(r.scenario, r.detection_ms, r.outcome, r.lost), "key": name, "clock": "lockstep"})
    if only is not None and "controller_silent" not in only:
        return rows
    trips = [F.scenario_controller_silent().figures["trip_ms"] for _ in range(3)]
    r = F.scenario_controller_silent()
    trips.append(r.figures["trip_ms"])
    med = statistics.median(t for t in trips if t is not None)
    rows.append({**_row(r.scenario, med, f"node torque zero {med:.0f} ms (median of {len(trips)}; "
                                          f"{min(trips):.0f}-{max(trips):.0f}) after the last command, watchdog "
                                          f"{r.figures['watchdog_ms']:g} ms; fault watchdog, latched", "nothing"),
                 "key": "controller_silent", "clock": "wall"})
    return rows


def startup_signal_rows(tmp: Path) -> list[dict]:
    """hil run as a process (embedded rig, no network): SIGTERM / SIGINT while it calibrates."""
    import signal
    rows = []
    for signum in (signal.SIGTERM, signal.SIGINT):
        r = F.scenario_signal_during_calibration(tmp / f"startup-{signum}.mcap", signum)
        rows.append({**_row(r.scenario, r.detection_ms, r.outcome, r.lost), "key": f"startup_{signum}",
                     "clock": "wall"})
    return rows


def loss_ensemble(seeds=range(1, 9)) -> dict:
    """Fig 7 metrics with 1 % loss over several injector seeds vs the loss-free run."""
    base = F.baseline()[1]
    per = [F.scenario_random_loss(seed=s).figures for s in seeds]
    out = {"baseline": base, "seeds": list(seeds)}
    for k in F.LOSS_METRICS:
        vals = [f["metrics"][k] for f in per]
        rel = [abs(v - base[k]) / base[k] for v in vals]
        out[k] = {"median": statistics.median(vals), "min": min(vals), "max": max(vals),
                  "max_rel_change": max(rel), "seeds_within_20pct": sum(r <= 0.2 for r in rel)}
    return out


def junk_timing(repeat: int = 3, rate_hz: float = 1000.0, duration: float = 2.0) -> dict:
    """Wall clock, embedded rig (node thread): timing with and without a 10 kHz junk flood thread."""
    from hybrid_hil.drivers.faults import JunkFlood, JunkSpec
    from hybrid_hil.drivers.inproc import InProcessBus
    from hybrid_hil.hil.summary import timing_stats
    cal = F.Harness(("duration_s=0.2",)).port.wrist.calibration
    out = {}
    for flood_on in (False, True):
        runs = []
        for _ in range(repeat):
            h = F.Harness((f"rate_hz={rate_hz}", f"duration_s={duration}", "limits.sensor_timeout_ms=1000",
                           "limits.status_timeout_ms=3000", "sim.node.watchdog_ms=1000"),
                          lockstep=False, calibration=cal)
            src = InProcessBus(h.rig.controller_bus.channel)
            flood = JunkFlood(src, 10_000.0, seed=4, spec=JunkSpec(avoid=F.CONTRACT_IDS))
            if flood_on:
                flood.start()
            try:
                r = h.run(close=False)
            finally:
                flood.stop()
                src.shutdown()
                h.close()
            ts = timing_stats(r.arrays, h.period, False)
            ts.update(status=r.status, junk_hz=flood.achieved_hz, junk_sent=flood.sent)
            runs.append(ts)
        keys = [k for k in runs[0] if isinstance(runs[0][k], (int, float))]
        out["flood" if flood_on else "clean"] = {k: statistics.median(r[k] for r in runs) for k in keys}
        out["flood" if flood_on else "clean"]["status"] = [r["status"] for r in runs]
    return out


def process_rows(repeat: int) -> list[dict]:
    """Run inside the namespace (or re-run this script there)."""
    if not P.IN_NETNS:
        if not P.NETNS.exists():
            return [{"scenario": "process-level", "error": "no run-in-netns"}]
        res = subprocess.run(["bash", str(P.NETNS), "--", sys.executable, __file__, "--process-only", "--json",
                              "--repeat", str(repeat)], cwd=ROOT, env={**os.environ, "HIL_IN_NETNS": "1"},
                             capture_output=True, text=True, timeout=1200)
        if res.returncode != 0:
            return [{"scenario": "process-level", "error": res.stderr.strip()[-500:]}]
        return json.loads(res.stdout)["process"]
    rows = []
    tmp = Path(tempfile.mkdtemp())

    def d(name: str) -> Path:
        (tmp / name).mkdir()
        return tmp / name
    k = [P.scenario_sigkill_with_node_process(d(f"k{i}"), watchdog_ms=200.0) for i in range(repeat)]
    det = statistics.median(r["detection_ms"] for r in k if r["detection_ms"] is not None)
    gap = max(r["gap_s"] for r in k)
    rows.append(_row("hil run killed with SIGKILL (node its own process)", det,
                     f"node fault watchdog, torque zero {det:.0f} ms after the last command (watchdog 200 ms "
                     f"configured); latched: {all(r['latched'] for r in k)}",
                     f"MCAP readable to {1e3 * gap:.0f} ms before the kill (worst of {repeat})"))
    n = [P.scenario_node_killed_process(d(f"n{i}")) for i in range(repeat)]
    det = statistics.median(r["detection_ms"] for r in n if r["detection_ms"] is not None)
    rows.append(_row("the node killed mid-run (its own process)", det,
                     f"safe stop: sensor frames missing (timeout {n[0]['sensor_timeout_ms']:g} ms configured), "
                     f"zero command, exit 3", "nothing: recording complete" if all(
                         r["log"]["report"].complete for r in n) else "recording incomplete"))
    s = [P.scenario_sigint_with_node_process(d(f"s{i}")) for i in range(repeat)]
    det = statistics.median(r["stop_ms"] for r in s if r["stop_ms"] is not None)
    rows.append(_row("SIGINT during a run (node its own process)", det,
                     "safe stop, zero command, node disabled (ready, no fault), exit 3",
                     "nothing: recording closed and complete" if all(
                         r["log"]["report"].complete and r["log"]["report"].clean_close for r in s)
                     else "recording incomplete"))
    e = [P.scenario_sigkill_embedded(d(f"e{i}")) for i in range(repeat)]
    gap = max(r["gap_s"] for r in e)
    rows.append(_row("hil run killed with SIGKILL (embedded rig)", None, "the process and its node die",
                     f"MCAP readable to {1e3 * gap:.0f} ms before the kill (worst of {repeat})"))
    i = [P.scenario_sigint_embedded(d(f"i{j}")) for j in range(repeat)]
    rows.append(_row("SIGINT during a run (embedded rig, lockstep)", None,
                     f"safe stop, exit {i[0]['rc']}, process gone {1e3 * statistics.median(r['exit_s'] for r in i):.0f}"
                     f" ms after the signal", "nothing: recording closed and complete" if all(
                         r["log"]["report"].complete for r in i) else "recording incomplete"))
    return rows


def fmt(v) -> str:
    return "-" if v is None else f"{v:.0f}" if isinstance(v, (int, float)) else str(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-process", action="store_true", help="skip the process-level scenarios")
    ap.add_argument("--process-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--repeat", type=int, default=3, help="wall-clock scenarios: runs per figure (median)")
    ap.add_argument("--only", help="comma-separated row keys (e.g. stuck_gauge,device_internal,startup): "
                                   "just those in-process rows, no ensemble, no timing, no process rows")
    args = ap.parse_args()
    only = set(args.only.split(",")) if args.only else None
    out: dict = {}
    t0 = time.perf_counter()
    if not args.process_only:
        with tempfile.TemporaryDirectory() as tmp:
            out["in_process"] = in_process_rows(Path(tmp), only)
            if only is None or "startup" in only:
                out["in_process"] += startup_signal_rows(Path(tmp))
        if only is None:
            out["loss_ensemble"] = loss_ensemble()
            out["junk_timing"] = junk_timing(args.repeat)
    if not args.no_process and only is None:
        out["process"] = process_rows(args.repeat)
    out["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(out, default=str))
        return 0
    print("| scenario | detection time (ms) | outcome | lost |")
    print("| --- | --- | --- | --- |")
    for r in out.get("in_process", []) + out.get("process", []):
        if "error" in r:
            print(f"| {r['scenario']} | - | not run: {r['error']} | - |")
            continue
        print(f"| {r['scenario']} | {fmt(r['detection_ms'])} | {r['outcome']} | {r['lost']} |")
    if "loss_ensemble" in out:
        le = out["loss_ensemble"]
        print(f"\n1 % loss over injector seeds {le['seeds'][0]}..{le['seeds'][-1]} vs the loss-free run "
              f"({', '.join(f'{k} {v:.4g}' for k, v in le['baseline'].items())}):")
        for k in F.LOSS_METRICS:
            d = le[k]
            print(f"  {k}: median {d['median']:.4g} (min {d['min']:.4g}, max {d['max']:.4g}), worst change "
                  f"{100 * d['max_rel_change']:.0f} %, {d['seeds_within_20pct']}/{len(le['seeds'])} seeds within 20 %")
    if "junk_timing" in out:
        jt = out["junk_timing"]
        print("\njunk flood timing (wall clock, embedded rig at 1 kHz, medians of the runs; flood from a thread):")
        for k in ("compute_median_us", "compute_p99_us", "sync_to_cmd_median_us", "sync_to_cmd_p99_us",
                  "lateness_p99_us", "on_time_fraction", "missed_cycles", "junk_hz"):
            print(f"  {k:24s} clean {jt['clean'].get(k, float('nan')):10.3f}   flood {jt['flood'].get(k, float('nan')):10.3f}")
        print(f"  status: clean {jt['clean']['status']}, flood {jt['flood']['status']}")
    print(f"\n({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
