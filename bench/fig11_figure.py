"""The Fig 11 figure: one seeded insertion on the offline harness, drawn in the paper's style.

Raibert & Craig (1981), Fig 11: "The hybrid controller is used for peg-in-hole task".  The
panels: the sensed force along the hole's axis (C-X) and across it (C-Y), the moment about
the plane's normal at the peg's tip, the insertion depth and the peg's tilt against the
hole, over time with the strategy's phases marked.  Forces are low-passed at 12 Hz before
plotting, as the paper's are ("Force trajectories were filtered with a 12 Hz cutoff").

    .venv/bin/python bench/fig11_figure.py [--offset-mm 1.2] [--tilt-deg 0.4] [--seed 3] [--out docs/fig11.png]
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np

from hybrid_hil.hil.fig11 import load_task, run_task


def lowpass(x: np.ndarray, fs: float, fc: float = 12.0) -> np.ndarray:
    """2nd-order Butterworth, forward and backward (zero phase), as a plotting filter."""
    k = math.tan(math.pi * fc / fs)
    q = 1.0 / math.sqrt(2.0)
    n = 1.0 / (1.0 + k / q + k * k)
    b0, b1, b2 = k * k * n, 2 * k * k * n, k * k * n
    a1, a2 = 2 * (k * k - 1) * n, (1 - k / q + k * k) * n

    def run(v):
        y = np.empty_like(v)
        x1 = x2 = v[0]
        y1 = y2 = v[0]
        for i, xi in enumerate(v):
            yi = b0 * xi + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
            x2, x1, y2, y1 = x1, xi, y1, yi
            y[i] = yi
        return y
    return run(run(x)[::-1])[::-1]


def main(argv=None) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offset-mm", type=float, default=1.2)
    ap.add_argument("--tilt-deg", type=float, default=0.4)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", default="docs/fig11.png")
    args = ap.parse_args(argv)
    task = load_task("fig11")
    r = run_task(task, args.offset_mm * 1e-3, math.radians(args.tilt_deg), seed=args.seed)
    m = r.metrics(task.depth_goal)
    fs = task.rate_hz
    t = r.t
    fx, fy, mz = (lowpass(r.f_C[:, i], fs) for i in range(3))
    blk = math.radians(args.tilt_deg)
    fig, ax = plt.subplots(5, 1, figsize=(7.0, 8.5), sharex=True)
    ax[0].plot(t, fx, "k-", lw=1.0, label="sensed")
    ax[0].plot(t, r.f_d[:, 0], "k--", lw=0.8, label="desired")
    ax[0].set_ylabel("$^C f_x$ (N)")
    ax[0].legend(loc="upper left", fontsize=7, frameon=False)
    ax[1].plot(t, fy, "k-", lw=1.0)
    ax[1].set_ylabel("$^C f_y$ (N)")
    ax[2].plot(t, mz, "k-", lw=1.0)
    ax[2].set_ylabel(r"$^C \tau_\theta$ (N m)")
    ax[3].plot(t, r.depth * 1e3, "k-", lw=1.0)
    ax[3].axhline(task.depth_goal * 1e3, color="0.5", lw=0.6, ls=":")
    ax[3].set_ylabel("depth (mm)")
    ax[4].plot(t, np.degrees(r.tilt), "k-", lw=1.0, label="peg tilt to the hole")
    ax[4].plot(t, np.degrees(r.x_C[:, 2] - blk), "k:", lw=0.8, label=r"$\theta$ from the joints")
    ax[4].set_ylabel("tilt (deg)")
    ax[4].set_xlabel("time (s)")
    ax[4].legend(loc="upper right", fontsize=7, frameon=False)
    ends = [tt for tt, _ in r.phases[1:]] + [t[-1]]
    shown = [(t0, name, t1) for (t0, name), t1 in zip(r.phases, ends)
             if name != "done" and not name.startswith("timeout")]
    for i, (t0, name, t1) in enumerate(shown):
        for a in ax:
            a.axvline(t0, color="0.6", lw=0.5)
        # labels on two rows so that short phases do not overprint each other
        ax[0].text(0.5 * (t0 + t1), 1.02 + 0.11 * (i % 2), name, transform=ax[0].get_xaxis_transform(),
                   ha="center", va="bottom", fontsize=7)
    fig.suptitle(f"Fig 11 (offline): peg 15.9 mm, clearance 0.025 mm, hole offset {args.offset_mm:+.2f} mm, "
                 f"tilt {args.tilt_deg:+.2f} deg", fontsize=9, y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 0.965))
    fig.savefig(args.out, dpi=130)
    print(json.dumps({"out": args.out, **m}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
