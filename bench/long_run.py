"""Memory of a long lockstep run: peak RSS over time of ``hil run`` at 1 kHz with recording, and drops.

    .venv/bin/python bench/long_run.py --duration 3600            # the 1 h target (~10-20 min of wall time)
    .venv/bin/python bench/long_run.py --duration 600 --json      # 10 simulated minutes

Runs ``hil run EXPERIMENT --duration D --out FILE`` in this process (the
embedded rig, lockstep, 1 kHz, the recorder on; nothing else is loaded), and
a thread samples VmRSS from /proc every ``--every`` wall seconds together with
the loop's simulated time (its live values).  Prints the RSS curve (one
row per simulated minute), the peak, the growth after the first simulated
minute (MB per simulated minute, least squares), and the recorder's
written / dropped counts and the run's status from the JSON summary.
Also the process's VmHWM (its true peak) and, with VmHWM reset just before the
end-of-run summary, the summary's own peak.
Goals (issue 10): peak < 250 MB, flat after the first minute, 0 dropped.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _status_mb(key: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def rss_mb() -> float | None:
    """This process's resident set, MB (VmRSS)."""
    return _status_mb("VmRSS")


def run(experiment: str, duration: float, every: float, out: Path, rate: float) -> dict:
    """``hil run`` in this process (its main on the main thread), RSS sampled by a thread."""
    import contextlib
    import io

    from hybrid_hil.hil import loop as loop_mod
    from hybrid_hil.hil.cli import main as hil_main
    loops = []
    init = loop_mod.ControlLoop.__init__

    def spy(self, *a, **kw):
        init(self, *a, **kw)
        loops.append(self)
    loop_mod.ControlLoop.__init__ = spy
    # the end-of-run summary on its own: VmHWM reset just before run_metrics, read after timing_stats
    from hybrid_hil.hil import run as run_mod
    phase = {}
    metrics_fn, timing_fn = run_mod.run_metrics, run_mod.timing_stats

    def metrics_spy(*a, **kw):
        phase["before_summary_hwm_mb"] = _status_mb("VmHWM")
        phase["before_summary_rss_mb"] = _status_mb("VmRSS")
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
        except OSError:
            pass
        return metrics_fn(*a, **kw)

    def timing_spy(*a, **kw):
        out = timing_fn(*a, **kw)
        phase["summary_peak_mb"] = _status_mb("VmHWM")
        return out
    run_mod.run_metrics, run_mod.timing_stats = metrics_spy, timing_spy
    samples = []   # (wall s, sim t or None, rss MB)
    done = threading.Event()
    t0 = time.monotonic()

    def sample() -> None:
        while not done.wait(every):
            t = loops[-1].live["t"] if loops else None
            samples.append((time.monotonic() - t0, t, rss_mb()))
    th = threading.Thread(target=sample, daemon=True)
    th.start()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = hil_main(["run", experiment, "--duration", str(duration), "--rate", str(rate), "--out", str(out),
                       "--json"])
    done.set()
    th.join()
    run_mod.run_metrics, run_mod.timing_stats = metrics_fn, timing_fn
    # the whole process's peak (VmHWM is reset before the summary; the kernel updates it lazily)
    hwm = max(_status_mb("VmHWM") or 0.0, phase.get("before_summary_hwm_mb") or 0.0,
              phase.get("summary_peak_mb") or 0.0)
    loop_mod.ControlLoop.__init__ = init
    try:
        summary = json.loads(buf.getvalue().strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        summary = {"status": f"no summary (exit {rc})"}
    return {"samples": samples, "summary": summary, "rc": rc, "vmhwm_mb": hwm, "phase": phase, "wall_s": time.monotonic() - t0,
            "recording_bytes": out.stat().st_size if out.exists() else 0}


def analyse(res: dict) -> dict:
    s = [(w, t, r) for w, t, r in res["samples"] if t is not None]
    peak = max((r for _, _, r in res["samples"]), default=float("nan"))
    per_minute = {}
    for w, t, r in s:
        m = int(max(t, 0.0) // 60)
        per_minute[m] = max(per_minute.get(m, 0.0), r)
    after = [(t, r) for _, t, r in s if t >= 60.0]
    slope = float("nan")
    if len(after) >= 3:
        n = len(after)
        mt = sum(t for t, _ in after) / n
        mr = sum(r for _, r in after) / n
        den = sum((t - mt) ** 2 for t, _ in after)
        slope = 60.0 * sum((t - mt) * (r - mr) for t, r in after) / den if den > 0 else float("nan")
    rec = res["summary"].get("recorder") or {}
    return {"peak_rss_mb": peak, "vmhwm_mb": res.get("vmhwm_mb"), **res.get("phase", {}),
            "rss_by_sim_minute_mb": per_minute,
            "slope_mb_per_sim_minute_after_1min": slope,
            "rss_at_1min_mb": per_minute.get(1), "rss_last_mb": s[-1][2] if s else None,
            "written": rec.get("written"), "dropped": rec.get("dropped"), "status": res["summary"].get("status"),
            "cycles": res["summary"].get("cycles"), "wall_s": res["wall_s"], "rc": res["rc"],
            "recording_mb": res["recording_bytes"] / 1e6, "speed_x_realtime": res["summary"].get("speed_x_realtime")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds (default 1 h)")
    ap.add_argument("--experiment", default="fig9")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--every", type=float, default=1.0, help="RSS sampling period, wall s")
    ap.add_argument("--keep", help="keep the recording at this path (default: a temporary file, deleted)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep) if args.keep else Path(tmp) / "long.mcap"
        res = run(args.experiment, args.duration, args.every, out, args.rate)
    a = analyse(res)
    if args.json:
        print(json.dumps({"analysis": a, "samples": res["samples"]}))
        return 0
    print(f"hil run {args.experiment} --duration {args.duration:g} --rate {args.rate:g} (lockstep, recording): "
          f"{a['status']}, {a['cycles']} cycles, {a['wall_s']:.0f} s wall, "
          f"{a['speed_x_realtime'] or float('nan'):.1f}x real time, recording {a['recording_mb']:.0f} MB")
    print("simulated minute | peak RSS in it (MB)")
    for m, r in sorted(a["rss_by_sim_minute_mb"].items()):
        print(f"{m:16d} | {r:8.1f}")
    print(f"peak RSS {a['peak_rss_mb']:.1f} MB sampled, {a['vmhwm_mb'] or float('nan'):.1f} MB VmHWM "
          f"(goal < 250): before the summary {a.get('before_summary_hwm_mb') or float('nan'):.1f} MB, "
          f"the summary alone {a.get('before_summary_rss_mb') or float('nan'):.1f} -> "
          f"{a.get('summary_peak_mb') or float('nan'):.1f} MB; growth after the first minute "
          f"{a['slope_mb_per_sim_minute_after_1min']:+.2f} MB per simulated minute (goal: flat); "
          f"messages written {a['written']}, dropped {a['dropped']} (goal 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
