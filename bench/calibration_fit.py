"""Figures of the wrist calibration at default settings (sim_node/wrist.py + drivers/calibration.py).

    .venv/bin/python bench/calibration_fit.py [--wrists 20] [--fit 48] [--val 16] [--samples 30]

For each of N simulated wrists (WristParams(seed=i), all else default) it
fits a calibration on default_load_set(n_fit) with ``samples`` samples per
load and prints, over the wrists: the load-set condition number, the
validation error per axis (RMS and max, % of full scale), the relative
Frobenius error of C against the true calibration, the bias error, and the
per-call cost of the two per-cycle paths (counts_from_planar, apply_planar).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from hybrid_hil.drivers.calibration import AXES, check_quality, fit, nominal_calibration
from hybrid_hil.drivers.loadsets import default_load_set
from hybrid_hil.sim_node.wrist import WristParams, WristSensor


def _pct(a, q):
    return np.percentile(np.asarray(a), q, axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wrists", type=int, default=20)
    ap.add_argument("--fit", type=int, default=48)
    ap.add_argument("--val", type=int, default=16)
    ap.add_argument("--samples", type=int, default=30)
    args = ap.parse_args()

    conds, vrms, vmax, relf, berr, fails = [], [], [], [], [], 0
    for i in range(args.wrists):
        s = WristSensor(WristParams(seed=i))
        ls = default_load_set(n_fit=args.fit, n_validation=args.val, seed=1000 + i)
        g = np.stack([s.samples(w, args.samples) for w in ls.fit])
        vg = np.stack([s.samples(w, args.samples) for w in ls.validation])
        cal = fit(g, ls.fit, validation_samples=vg, validation_wrenches=ls.validation, date="2000-01-01")
        r = cal.report
        conds.append(r.condition_number)
        vrms.append(r.validation.rms_pct)
        vmax.append(r.validation.max_pct)
        ct = s.true_calibration()
        relf.append(np.linalg.norm(cal.C - ct) / np.linalg.norm(ct))
        berr.append(np.max(np.abs(cal.b - s.true_no_load_counts())))
        fails += bool(check_quality(r, 1.0))

    print(f"default wrist (12-bit, noise 1.5 counts RMS, cross-talk 1 %, gain error 2 %, bias +/-50 counts, "
          f"hand weight on); {args.wrists} wrists, {args.fit} fit + {args.val} validation loads x "
          f"{args.samples} samples")
    print(f"load-set condition number [W/FS, 1]: median {np.median(conds):.3f}")
    print("validation error, % of full scale   " + "  ".join(f"{a:>6}" for a in AXES))
    for q in (50, 95):
        print(f"  RMS  p{q:<2}                          " + "  ".join(f"{v:6.3f}" for v in _pct(vrms, q)))
    for q in (50, 95, 100):
        print(f"  max  p{q:<3}                         " + "  ".join(f"{v:6.3f}" for v in _pct(vmax, q)))
    print(f"C vs true_calibration, relative Frobenius: median {np.median(relf):.2e}, max {np.max(relf):.2e}")
    print(f"b vs true no-load counts, max |error|: median {np.median(berr):.3f} counts")
    print(f"wrists failing check_quality(1 % FS): {fails}/{args.wrists}")

    s = WristSensor(WristParams())
    ls = default_load_set(n_fit=args.fit, n_validation=0)
    fitted = fit(np.stack([s.samples(w, args.samples) for w in ls.fit]), ls.fit, date="2000-01-01")
    one = np.array([fitted.apply_planar(s.counts_from_planar(20.0, 0.0)) for _ in range(5000)])
    print(f"per-cycle (one sample) sensed-force noise, fitted calibration: std Fx {one[:, 0].std():.3f} N, "
          f"Fy {one[:, 1].std():.3f} N")
    cal = nominal_calibration()
    off = cal.apply(s.samples(np.zeros(6), 500)).mean(axis=0)
    print("nominal_calibration() un-tared, no load, wrist seed 0: " +
          ", ".join(f"{a} {v:+.2f}" for a, v in zip(AXES, off)) + "  (N, N*m: bias + hand weight; tare it)")
    g = s.counts_from_planar(10.0, -5.0)
    for name, fn in (("WristSensor.counts_from_planar", lambda: s.counts_from_planar(10.0, -5.0)),
                     ("Calibration.apply_planar (tuple)", lambda: cal.apply_planar(g))):
        per = []
        for _ in range(15):
            t0 = time.perf_counter()
            for _ in range(2000):
                fn()
            per.append((time.perf_counter() - t0) / 2000 * 1e6)
        print(f"{name}: median {np.median(per):.2f} us/call, p90 {np.percentile(per, 90):.2f} us")


if __name__ == "__main__":
    main()
