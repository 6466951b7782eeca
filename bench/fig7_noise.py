"""Paper preset, Fig 7 (5 N, 60 Hz), offline: how the sensed-force noise decides the step (issue 11).

    .venv/bin/python bench/fig7_noise.py [--seeds 0-5] [--noise 0,0.01,0.02,0.05,0.1,0.17]

The offline harness (hil/offline.py: the plant and the paper's controller in one process, the
shipped fig7) with Gaussian noise of the given RMS (N, per axis and sample) on the sensed force,
no bias.  Per noise level: how many seeds meet the acceptance (rise 0.12-0.22 s, overshoot
<= 15 %, ss max error < 1.0 N), and joint 2's torque one tick before the step (the force
integral's random walk while the joints are stuck).
"""
from __future__ import annotations

import argparse

import numpy as np

from hybrid_hil.hil.offline import experiment, run_offline


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-5")
    ap.add_argument("--noise", default="0,0.01,0.02,0.05,0.1,0.17")
    ap.add_argument("--amplitude", type=float, default=5.0)
    args = ap.parse_args(argv)
    a, b = (int(v) for v in args.seeds.split("-"))
    exp = experiment("fig7", args.amplitude)
    print("| noise N RMS | seeds passing | rise s per seed | overshoot % per seed | joint-2 torque before the step, N |")
    print("|---|---|---|---|---|")
    for noise in (float(v) for v in args.noise.split(",")):
        rises, oss, pre, ok = [], [], [], 0
        for seed in range(a, b + 1):
            r = run_offline("paper", exp, 60, force_noise=noise, seed=seed)
            s = r.summary()
            k = int(np.searchsorted(r.t, 0.2)) - 1
            rises.append(s["rise_s"])
            oss.append(s["overshoot_pct"])
            pre.append(float(r.tau[k, 1]))
            ok += 0.12 <= s["rise_s"] <= 0.22 and s["overshoot_pct"] <= 15.0 and s["ss_max_err_N"] < 1.0
            if noise == 0.0:
                break
        n = 1 if noise == 0.0 else b - a + 1
        print(f"| {noise:g} | {ok}/{n} | {' '.join(f'{v:.3f}' for v in rises)} | "
              f"{' '.join(f'{v:.0f}' for v in oss)} | {' '.join(f'{v:+.2f}' for v in pre)} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
