"""The controller over the robustness grid of issue 12: worst case of each metric per servo rate.

    .venv/bin/python bench/robustness.py [--preset default] [--full] [--set stages.X.enabled=false ...]
                                         [--rates 120,1000] [--json out.json] [--markdown]

Grid: servo rate {120, 250, 500, 1000} Hz x contact stiffness Kr {3e5, 9e5, 3e6} N/m x friction
(tau_s, tau_c) x {0.7, 1, 1.3} x masses and inertias (I1, M2, M3) x {0.8, 1, 1.2} x wrist seeds.
Default: a representative subset (every rate x Kr x the corners of friction and mass, seeds 0-1);
``--full``: the whole grid with seeds 0-5.  Each point runs Fig 8 and Fig 9 in the offline
harness (hil/offline.py: the shipped experiment files, the corrected plant in lockstep) with the
stack's sensed-force noise (0.17 N RMS per sample, seeded), and reports per point:

    safe_stop    |^C F| > the experiments' force limit (60 N) or a controller fault
    fig8_lost_const_s   time out of contact while the surface moves at constant speed
    fig8_lost_s, fig9_lost_s  time out of contact over the whole run (from t = 0)
    fig8_moving_N, fig8_after_N, fig9_rms_mm, fig9_coupling_mm  (logs/metrics.py)

and per rate the worst case of each metric over the grid (the target: no safe stop and no
contact loss anywhere).  The controller's own model of the rig stays the preset's (it is not told
the grid point: that is the point).  The bus stack is the arbiter of the nominal acceptance
figures (bench/acceptance_table.py); this grid uses the harness for its speed (~0.2 s a run).
"""
from __future__ import annotations

import argparse
import itertools
import json
import time
from dataclasses import replace

import numpy as np

from hybrid_hil.hil.control import ControllerParams
from hybrid_hil.hil.offline import STACK_FORCE_NOISE, experiment, preset_params, run_offline
from hybrid_hil.sim_node.plant import FrictionParams, PlantParams

RATES = (120.0, 250.0, 500.0, 1000.0)
KR = (3e5, 9e5, 3e6)
SCALES = (0.7, 1.0, 1.3)
MASSES = (0.8, 1.0, 1.2)
FORCE_LIMIT = 60.0


def plant_at(kr: float, friction: float, mass: float) -> PlantParams:
    base = PlantParams()
    fr = base.friction
    return replace(base, Kr=kr, I1_coeffs=tuple(mass * c for c in base.I1_coeffs), M2=base.M2 * mass,
                   M3=base.M3 * mass,
                   friction=FrictionParams(tau_c=tuple(friction * x for x in fr.tau_c),
                                           tau_s=tuple(friction * x for x in fr.tau_s),
                                           viscous=fr.viscous, stick_band=fr.stick_band))


def _lost(run, t0: float, t1: float) -> float:
    m = (run.t >= t0) & (run.t <= t1)
    return float(np.count_nonzero(~run.contact[m])) / run.rate_hz


def point(params: ControllerParams, rate: float, kr: float, friction: float, mass: float, seed: int) -> dict:
    plant = plant_at(kr, friction, mass)
    out = {"rate": rate, "Kr": kr, "friction": friction, "mass": mass, "seed": seed}
    stop = False
    for name in ("fig8", "fig9"):
        exp = experiment(name)
        run = run_offline(params, exp, rate, plant_params=plant, force_noise=STACK_FORCE_NOISE, seed=seed)
        stop |= bool(run.fault.any()) or bool(np.abs(run.f_C).max() > FORCE_LIMIT)
        s = run.summary()
        if name == "fig8":
            surf = exp.surface
            ramp = surf.ramp_accel_time
            out["fig8_lost_const_s"] = _lost(run, surf.ramp_start + ramp, surf.ramp_end - ramp)
            out["fig8_lost_s"] = s["contact_lost_s"]
            out["fig8_moving_N"] = s["max_err_moving_N"]
            out["fig8_after_N"] = s["max_err_after_N"]
        else:
            out["fig9_lost_s"] = s["contact_lost_s"]
            out["fig9_rms_mm"] = s["pos_rms_m"] * 1e3
            out["fig9_coupling_mm"] = s["coupling_m"] * 1e3
    out["safe_stop"] = stop
    return out


METRICS = ("safe_stop", "fig8_lost_const_s", "fig8_lost_s", "fig9_lost_s", "fig8_moving_N", "fig8_after_N",
           "fig9_rms_mm", "fig9_coupling_mm")


def grid(full: bool, rates) -> list[tuple]:
    if full:
        return list(itertools.product(rates, KR, SCALES, MASSES, range(6)))
    corners = [(1.0, 1.0), (0.7, 0.8), (0.7, 1.2), (1.3, 0.8), (1.3, 1.2)]
    return [(r, k, f, m, s) for r in rates for k in KR for f, m in corners for s in (0, 1)]


def worst(rows: list[dict]) -> dict[float, dict]:
    out = {}
    for rate in sorted({r["rate"] for r in rows}):
        sub = [r for r in rows if r["rate"] == rate]
        w = {"points": len(sub), "safe_stops": sum(r["safe_stop"] for r in sub)}
        for m in METRICS[1:]:
            worst_row = max(sub, key=lambda r: r[m])
            w[m] = (worst_row[m], {k: worst_row[k] for k in ("Kr", "friction", "mass", "seed")})
        w["points_losing_contact"] = sum(1 for r in sub if r["fig8_lost_const_s"] > 0 or r["fig9_lost_s"] > 0)
        out[rate] = w
    return out



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--set", action="append", default=[], help="controller override, e.g. stages.damping.enabled=false")
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES))
    ap.add_argument("--json", help="write every point and the worst cases here")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    params = preset_params(args.preset, args.set)
    rates = tuple(float(r) for r in args.rates.split(","))
    t0 = time.perf_counter()
    rows = [point(params, *g) for g in grid(args.full, rates)]
    w = worst(rows)
    print(f"# {args.preset} {' '.join(args.set)}: {len(rows)} grid points in {time.perf_counter() - t0:.0f} s "
          f"(offline harness, stack noise)")
    if args.markdown:
        print("| rate | points | safe stops | points losing contact | " + " | ".join(METRICS[1:]) + " |")
        print("| --- " * (4 + len(METRICS) - 1) + "|")
    for rate, v in w.items():
        cells = [f"{v[m][0]:.3g} ({v[m][1]['Kr']:.0e}, f{v[m][1]['friction']:g}, m{v[m][1]['mass']:g}, "
                 f"s{v[m][1]['seed']})" for m in METRICS[1:]]
        if args.markdown:
            print(f"| {rate:g} Hz | {v['points']} | {v['safe_stops']} | {v['points_losing_contact']} | "
                  + " | ".join(cells) + " |")
        else:
            print(f"{rate:6g} Hz  points {v['points']}  safe stops {v['safe_stops']}  losing contact "
                  f"{v['points_losing_contact']}")
            for m, c in zip(METRICS[1:], cells):
                print(f"    {m:18s} worst {c}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "worst": {str(k): v for k, v in w.items()}}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
