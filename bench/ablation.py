"""Ablation of the default preset: each stage removed in turn, at 1 kHz and 120 Hz.

    .venv/bin/python bench/ablation.py [--rates 1000,120] [--seeds 0,1] [--kr 3e6] [--markdown]

For each servo rate, the stages active there (hil/control/preset_files/default.yaml) and, per
stage, the acceptance metrics with that stage disabled (``stages.NAME.enabled=false``), worst
over the wrist seeds; the first row is the whole preset.  Offline harness (hil/offline.py) with
the stack's sensed-force noise: a ranking of what each stage buys, not the acceptance figures
(those come from the stack: bench/acceptance_table.py).  ``--kr``: the plant's surface stiffness
(the controller's model is not told: the stages that estimate it show what they buy there).
"""
from __future__ import annotations

import argparse

import numpy as np

from hybrid_hil.drivers.config import apply_override, build, to_plain
from hybrid_hil.hil.control import ControllerParams, HybridController, presets
from hybrid_hil.hil.offline import STACK_FORCE_NOISE, experiment, run_offline

COLUMNS = (("fig7_1N", "overshoot_pct", "1N ov %"), ("fig7_10N", "overshoot_pct", "10N ov %"),
           ("fig7_5N", "rise_s", "5N rise s"),
           ("fig8", "max_err_moving_N", "F8 moving N"), ("fig8", "max_err_after_N", "F8 after N"),
           ("fig8", "contact_lost_s", "F8 lost s"), ("fig9", "pos_rms_m", "F9 rms mm"),
           ("fig9", "coupling_m", "F9 coupl mm"), ("fig9", "contact_lost_s", "F9 lost s"),
           ("fig10", "rms_err_N", "F10 rms N"))
SCALE = {"pos_rms_m": 1e3, "coupling_m": 1e3}


def metrics(params: ControllerParams, rate: float, seeds, plant=None) -> dict:
    out = {}
    for name, amp in (("fig7", 1.0), ("fig7", 5.0), ("fig7", 10.0), ("fig8", 0), ("fig9", 0), ("fig10", 0)):
        exp = experiment(name, amp) if name == "fig7" else experiment(name)
        worst = {}
        stop = False
        for seed in seeds:
            kw = {"plant_params": plant} if plant is not None else {}
            run = run_offline(params, exp, rate, force_noise=STACK_FORCE_NOISE, seed=seed, **kw)
            stop |= bool(run.fault.any() or np.abs(run.f_C).max() > 60.0)
            for k, v in run.summary().items():
                worst[k] = max(worst.get(k, -np.inf), v)
        worst["stop"] = stop
        out[exp.name] = worst
    return out


def without(stage: str | None) -> ControllerParams:
    data = to_plain(presets()["default"])
    if stage:
        apply_override(data, f"stages.{stage}.enabled=false")
    return build(ControllerParams, data)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,120")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--kr", type=float, help="the plant's surface stiffness Kr, N/m (default: the printed 9e5)")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    plant = None
    if args.kr is not None:
        from dataclasses import replace

        from hybrid_hil.sim_node.plant import PlantParams
        plant = replace(PlantParams(), Kr=args.kr)
    for rate in (float(r) for r in args.rates.split(",")):
        active = list(HybridController(presets()["default"], rate_hz=rate).stages)
        where = f", plant Kr {args.kr:g} (model 9e5)" if plant is not None else ""
        print(f"\n### default @ {rate:g} Hz{where} (offline, stack noise, worst of seeds {args.seeds}); stages: "
              f"{', '.join(active)}\n")
        print("| removed | " + " | ".join(c[2] for c in COLUMNS) + " | safe stop |")
        print("| --- " * (len(COLUMNS) + 2) + "|")
        for stage in [None] + active:
            m = metrics(without(stage), rate, seeds, plant)
            cells = [f"{m[e][k] * SCALE.get(k, 1.0):.3g}" for e, k, _ in COLUMNS]
            stops = ",".join(e for e in m if m[e]["stop"]) or "-"
            print(f"| {stage or '(none: the preset)'} | " + " | ".join(cells) + f" | {stops} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
