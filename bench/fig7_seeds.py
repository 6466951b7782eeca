"""Fig 7 (1, 5, 10 N steps) per wrist seed, through the whole stack (lockstep): the issue-11 table.

    .venv/bin/python bench/fig7_seeds.py [--preset paper] [--rate 60] [--seeds 0-5] [--markdown]
                                         [--set KEY=VALUE ...]

Each cell is one ``hil run fig7* --preset P --rate R --json --no-record --set sim.wrist.seed=S``
(the seed draws the wrist's true matrices, its bias and its noise); the row "noise off" adds
``--set sim.wrist.noise_rms=0`` (seed 0).  Extra ``--set`` values go to every run (e.g. to
compare plant readings).  Metrics and their windows: logs/metrics.py.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

EXPERIMENTS = (("fig7-1n", 1.0), ("fig7", 5.0), ("fig7-10n", 10.0))


def run(name: str, preset: str, rate: float, sets: list[str]) -> dict:
    cmd = [sys.executable, "-m", "hybrid_hil.hil.cli", "run", name, "--preset", preset, "--rate", str(rate),
           "--json", "--no-record"]
    for s in sets:
        cmd += ["--set", s]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if not out.stdout.strip():
        return {"status": f"failed: {out.stderr.strip()[-200:]}", "metrics": {}}
    return json.loads(out.stdout)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--rate", type=float, default=60.0)
    ap.add_argument("--seeds", default="0-5")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    rows = [(f"seed {s}", [f"sim.wrist.seed={s}"]) for s in _seeds(args.seeds)]
    rows.append(("noise off", ["sim.wrist.seed=0", "sim.wrist.noise_rms=0"]))
    jobs = [(label, name, sets) for label, sets in rows for name, _ in EXPERIMENTS]
    with ThreadPoolExecutor(args.jobs) as pool:
        res = list(pool.map(lambda j: run(j[1], args.preset, args.rate, j[2] + args.set), jobs))
    table = {(label, name): r for (label, name, _), r in zip(jobs, res)}
    head = " | ".join(f"{name} rise s / OS % / ss N" for name, _ in EXPERIMENTS)
    print(f"# {args.preset} @ {args.rate:g} Hz {' '.join(args.set)}")
    print(f"| wrist | {head} |\n|---|" + "---|" * len(EXPERIMENTS) if args.markdown else f"wrist      {head}")
    for label, _ in rows:
        cells = []
        for name, _ in EXPERIMENTS:
            r = table[(label, name)]
            m = r.get("metrics", {})
            if r.get("status") != "completed" or "rise_s" not in m:
                cells.append(str(r.get("status", "?"))[:40] + (f" {m.get('error', '')}" if m.get("error") else ""))
            else:
                cells.append(f"{m['rise_s']:.3f} / {m['overshoot_pct']:.1f} / {m['ss_max_err_N']:.3f}")
        print(f"| {label} | " + " | ".join(cells) + " |" if args.markdown else f"{label:10s} " + "   ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
