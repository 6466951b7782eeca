"""Peak memory of the end-of-run summary over a long per-cycle log (issue 10's leftover), offline.

    .venv/bin/python bench/summary_memory.py --minutes 60          # a 1 h fig9 log, 3.6 M rows
    .venv/bin/python bench/summary_memory.py --minutes 5 10 30 60 --json
    .venv/bin/python bench/summary_memory.py --real 10                 # a real 10 min run, both ways

Each size runs in a fresh child process: a synthetic fig9-like cycle log of
``minutes`` x 60 000 rows (1 kHz, 0.5 s settle; the loop's own t and tick
formula, a sinusoidal C-Y position with noise, a 10 -> 20 N force step with
noise, short losses of contact, random timing columns) is written through
``CycleLog.write_columns`` in blocks, so that ``arrays()`` gives the same
memory-mapped columns a long ``hil run`` gives.  Then VmHWM is reset
(/proc/self/clear_refs) and the summary ``hil run`` prints is computed
(``run_metrics`` + ``timing_stats``); the child reports the RSS before, the
peak RSS during (VmHWM), their difference (the summary's extra peak), with
``--trace`` (a separate pass: tracing inflates RSS) the tracemalloc peak of
the summary (numpy's buffers are traced), and the summary's figures.  Figures in the README's "Memory over a long run".
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _status(key: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def synthetic_log(rows: int, seed: int = 7, block: int = 1 << 16, ns_spread: int = 1):
    """A fig9-like CycleLog of ``rows`` rows, spilled to its column files (memory-mapped at the end).

    ``ns_spread`` > 1 rounds the timing columns to multiples of it (fewer distinct values).
    """
    import numpy as np

    from hybrid_hil.hil.cyclelog import CycleLog
    rng = np.random.default_rng(seed)
    log = CycleLog(2, in_memory_bytes=0)
    settle_ticks, period = 500, 1e-3
    for k0 in range(0, rows, block):
        tick = np.arange(k0, min(rows, k0 + block), dtype=np.int64)
        n = tick.size
        t = (tick - settle_ticks) * period
        pos_d = 0.3 - 0.3 * np.cos(2.356194490192345 * np.maximum(t, 0.0))
        f_d = np.where(t >= 1.0, 20.0, 10.0)
        x = np.column_stack([0.5 + 1e-4 * rng.standard_normal(n), pos_d + 2e-4 * rng.standard_normal(n)])
        f = np.column_stack([f_d + 0.5 * rng.standard_normal(n), 0.1 * rng.standard_normal(n)])
        contact = (t < 0.0) | (rng.random(n) > 1e-4)

        def ns(lo, hi):
            return rng.integers(lo, hi, n) // ns_spread * ns_spread
        log.write_columns({
            "t": t, "tick": tick, "x": x, "f": f, "x_d": np.column_stack([np.full(n, 0.5), pos_d]),
            "f_d": np.column_stack([f_d, np.zeros(n)]), "tau": rng.standard_normal((n, 2)), "contact": contact,
            "period_ns": ns(990_000, 1_010_000), "lateness_ns": ns(0, 200_000),
            "compute_ns": ns(20_000, 90_000), "latency_ns": ns(40_000, 400_000),
            "missed": (rng.random(n) < 1e-5).astype(np.int64)})
    return log


def child(minutes: float, lockstep: bool, trace: bool) -> dict:
    import gc
    import time
    import tracemalloc

    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.hil.summary import run_metrics, timing_stats
    exp = load_experiment("fig9")
    rows = round((minutes * 60.0 + exp.settle_s) * exp.rate_hz)
    arrays = synthetic_log(rows).arrays()
    gc.collect()
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")                      # VmHWM := VmRSS
    before = _status("VmRSS")
    if trace:
        tracemalloc.start()
    t0 = time.process_time()
    windows: dict = {}
    met = run_metrics(exp, arrays, have_truth=True, windows=windows)
    tim = timing_stats(arrays, 1.0 / exp.rate_hz, lockstep=lockstep)
    cpu = time.process_time() - t0
    peak = _status("VmHWM")
    traced = tracemalloc.get_traced_memory()[1] if trace else float("nan")
    tracemalloc.stop()
    return {"minutes": minutes, "rows": rows, "rss_before_mb": before, "rss_peak_mb": peak,
            "extra_peak_mb": peak - before, "tracemalloc_peak_mb": traced / 2**20, "cpu_s": cpu,
            "column_mb": rows * 8 / 2**20, "metrics": met, "windows": windows, "timing": tim}


def lockstep_run(exp):
    """The control loop over the embedded rig, lockstep, no recording: its LoopResult."""
    from hybrid_hil.drivers.calibration import nominal_calibration
    from hybrid_hil.drivers.ports import ControllerPort
    from hybrid_hil.hil.controller import HybridController
    from hybrid_hil.hil.loop import ControlLoop
    from hybrid_hil.hil.rig import EmbeddedRig
    sim = exp.sim_config()
    rig = EmbeddedRig(sim)
    port = ControllerPort(rig.controller_bus, calibration=nominal_calibration(sim.wrist))
    loop = ControlLoop(port, HybridController(exp.controller_params()), exp, lockstep=rig.lockstep,
                       idle=rig.idle, truth_contact=rig.contact, frame_timeout_s=0.5)
    try:
        return loop.run()
    finally:
        rig.close()


def real(minutes: float) -> dict:
    """A real lockstep fig9 run of ``minutes`` (embedded rig, no recording), then its summary both ways.

    The loop's columns come back memory-mapped when long enough (> 64 MB: ~8 simulated
    minutes); the whole-array path (``blockwise=False``, the code before this change) and
    the block-wise one are run on the same columns, each after a VmHWM reset: their
    figures compared for equality and their extra peaks side by side.
    """
    import gc

    import numpy as np

    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.hil.summary import run_metrics, timing_stats
    exp = load_experiment("fig9", [f"duration_s={minutes * 60.0}"])
    result = lockstep_run(exp)
    arrays = result.arrays
    out = {"minutes": minutes, "rows": int(arrays["t"].size), "status": result.status,
           "memory_mapped": isinstance(arrays["t"], np.memmap)}
    for label, blockwise in (("blocks", True), ("whole", False)):     # blocks first: whole keeps pages
        gc.collect()
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        before = _status("VmRSS")
        windows: dict = {}
        fig = {"metrics": run_metrics(exp, arrays, have_truth=True, windows=windows, blockwise=blockwise),
               "windows": windows,
               "timing": timing_stats(arrays, 1.0 / exp.rate_hz, lockstep=True, blockwise=blockwise)}
        out[label] = {"rss_before_mb": before, "extra_peak_mb": _status("VmHWM") - before, **fig}
    out["same_figures"] = all(out["whole"][k] == out["blocks"][k] for k in ("metrics", "windows", "timing"))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[60.0])
    ap.add_argument("--free-run", action="store_true", help="timing figures of a free-running run (more percentiles)")
    ap.add_argument("--trace", action="store_true",
                    help="also trace the summary's Python/numpy allocations (tracemalloc: its own overhead"
                         " inflates the RSS figures, so a separate pass)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--real", type=float, metavar="MINUTES",
                    help="instead: a real lockstep fig9 run of MINUTES, its summary both ways (figures, peaks)")
    ap.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.real is not None:
        print(json.dumps(real(args.real)))
        return 0
    if args.child is not None:
        print(json.dumps(child(args.child, not args.free_run, args.trace)))
        return 0
    out = []
    for m in args.minutes:
        cmd = [sys.executable, __file__, "--child", str(m)] + (["--free-run"] if args.free_run else []) + (["--trace"] if args.trace else [])
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        out.append(json.loads(res.stdout.strip().splitlines()[-1]))
    if args.json:
        print(json.dumps(out))
        return 0
    print("minutes | rows | RSS before (MB) | peak (MB) | extra peak (MB) | tracemalloc peak (MB) | one column (MB)"
          " | CPU s")
    for r in out:
        print(f"{r['minutes']:7g} | {r['rows']} | {r['rss_before_mb']:.1f} | {r['rss_peak_mb']:.1f} | "
              f"{r['extra_peak_mb']:.1f} | {r['tracemalloc_peak_mb']:.1f} | {r['column_mb']:.1f} | {r['cpu_s']:.1f}")
    for r in out:
        print(f"{r['minutes']:g} min: metrics {r['metrics']} timing {r['timing']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
