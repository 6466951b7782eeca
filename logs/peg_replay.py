"""``hil replay`` of a task run (``hil run fig11``): the phases, the forces and the moment, the peg's pose and depth.

Reads what hil/taskloop.py records besides every run's topics: ``task`` (the strategy's phase
per cycle, its entries also events) and ``peg_truth`` (the simulated peg: pose, depth, wall
penetration, contact forces).  ``summary`` gives the Fig 11 metrics: success (the run ended
cleanly, ``run completed``, with the true depth at the recorded ``depth_goal``), the insertion
time (from the insert phase's entry to the depth goal), the time to depth, the peak sensed
force |^C F_xy| and moment, the peak single-contact normal force and the largest wall
penetration; ``plot`` draws fig11.png in the style of the paper's Fig 11 (hil/fig11.py's
offline figure, bench/fig11_figure.py).  All times are from the task's first cycle.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from hybrid_hil.logs.metrics import lowpass_zero_phase

INSERT_PHASE = "insert"


def is_task_run(rep) -> bool:
    return "task" in rep.messages and "controller" in rep.messages


def arrays(rep) -> dict[str, Any]:
    """Per-cycle arrays in task time (s from the first cycle): phase, x, f, f_d, and the truth at each cycle."""
    ctl = rep.messages["controller"]
    task = rep.messages["task"]
    t_ns = np.array([t for t, _ in ctl], dtype=np.int64)
    t0 = int(t_ns[0])
    phase_by_t = {t: (p[1], p[2]) for t, p in task}
    names: dict[int, str] = {}
    phase = np.empty(t_ns.size, dtype=np.int64)
    last = 0
    for i, t in enumerate(t_ns):
        if int(t) in phase_by_t:
            last, name = phase_by_t[int(t)]
            names[last] = name
        phase[i] = last
    out: dict[str, Any] = {"t": (t_ns - t0) / 1e9, "phase": phase, "names": names,
                           "x": np.array([p[4] for _, p in ctl], float), "f": np.array([p[5] for _, p in ctl], float),
                           "f_d": np.array([p[3] for _, p in ctl], float)}
    truth = [(t, p) for t, p in rep.messages.get("peg_truth", ()) if t >= t0]
    if truth:
        tt = np.array([t for t, _ in truth], dtype=np.int64)
        i = np.clip(np.searchsorted(tt, t_ns, side="right") - 1, 0, tt.size - 1)
        rows = [p for _, p in truth]
        out["tip"] = np.array([r[0] for r in rows], float)[i]
        for j, k in enumerate(("depth", "lateral", "tilt", "contacts", "wall_pen", "normal_force", "contact_force"),
                              start=1):
            out[k] = np.array([r[j] for r in rows], float)[i]
    return out


def summary(rep) -> dict[str, Any]:
    """The Fig 11 metrics of a recorded task run (module docstring); {} for other runs."""
    if not is_task_run(rep):
        return {}
    a = arrays(rep)
    goal = float(rep.run.get("depth_goal", "nan"))
    events = [p[2] for _, p in rep.messages.get("events", ())]
    completed = any(e == "run completed" for e in events)
    stop = next((e.split(" | ")[0] for e in events if e.startswith("safe stop")), "")
    t, names = a["t"], a["names"]
    entries = [(float(t[i]), names[int(a["phase"][i])]) for i in range(t.size)
               if i == 0 or a["phase"][i] != a["phase"][i - 1]]
    out: dict[str, Any] = {"status": "done" if completed else (stop or "incomplete"),
                           "phases": [f"{tt:.3f} {n}" for tt, n in entries],
                           "peak_sensed_force_N": float(np.max(np.hypot(a["f"][:, 0], a["f"][:, 1]))),
                           "peak_sensed_moment_Nm": float(np.max(np.abs(a["f"][:, 2]))) if a["f"].shape[1] > 2 else 0.0}
    if "depth" in a:
        depth = a["depth"]
        reach = np.nonzero(depth >= goal)[0] if math.isfinite(goal) else np.array([], dtype=int)
        t_goal = float(t[reach[0]]) if reach.size else math.nan
        t_in = next((tt for tt, n in entries if n == INSERT_PHASE), math.nan)
        out.update({
            "success": bool(completed and math.isfinite(goal) and depth[-1] >= goal - 1e-4),
            "depth_goal_mm": goal * 1e3, "final_depth_mm": float(depth[-1]) * 1e3,
            "time_to_depth_s": t_goal, "insert_time_s": t_goal - t_in,
            "peak_normal_force_N": float(np.max(a["normal_force"])),
            "max_wall_pen_um": float(np.max(a["wall_pen"])) * 1e6,
            "final_tilt_deg": math.degrees(float(a["tilt"][-1])),
            "final_lateral_um": float(a["lateral"][-1]) * 1e6})
    return out


def format_lines(s: dict[str, Any]) -> list[str]:
    if not s:
        return []
    out = ["  task (Fig 11):"]
    for k, v in s.items():
        if k == "phases":
            out.append(f"    {'phases':28s} " + ", ".join(v))
        else:
            out.append(f"    {k:28s} {f'{v:.4g}' if isinstance(v, float) else v}")
    return out


def plot(rep, out_dir: str | os.PathLike, plt) -> str | None:
    """fig11.png: ^C f_x with its setpoint, ^C f_y, the moment, the depth and the peg's tilt, phases marked."""
    if not is_task_run(rep):
        return None
    a = arrays(rep)
    t = a["t"]
    fs = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1000.0
    smooth = (lambda v: lowpass_zero_phase(v, fs, 12.0)) if t.size > 30 and fs > 24.0 else (lambda v: v)
    rows = 4 if "depth" in a else 3
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.1 * rows), sharex=True)
    f = a["f"]
    axes[0].plot(t, smooth(f[:, 0]), lw=0.9, label="$^C f_x$ (12 Hz low-pass)")
    axes[0].step(t, a["f_d"][:, 0], where="post", lw=0.7, color="C3", label="$f_{x,d}$")
    axes[0].plot(t, smooth(f[:, 1]), lw=0.9, color="C2", label="$^C f_y$")
    axes[0].set_ylabel("force [N]")
    axes[0].legend(fontsize=7, loc="upper left")
    axes[1].plot(t, smooth(f[:, 2]), lw=0.9, color="C4")
    axes[1].set_ylabel("moment [N m]")
    axes[2].plot(t, a["x"][:, 1] * 1e3, lw=0.9, label="Y (measured, {C})")
    axes[2].set_ylabel("Y [mm]")
    ax_th = axes[2].twinx()
    ax_th.plot(t, np.degrees(a["x"][:, 2]), lw=0.9, color="C1", label="theta")
    ax_th.set_ylabel("theta [deg]", color="C1")
    if rows == 4:
        axes[3].plot(t, a["depth"] * 1e3, lw=0.9, label="depth (truth)")
        goal = float(rep.run.get("depth_goal", "nan"))
        if math.isfinite(goal):
            axes[3].axhline(goal * 1e3, color="C3", lw=0.7, ls="--", label="goal")
        axes[3].set_ylabel("depth [mm]")
        ax_t = axes[3].twinx()
        ax_t.plot(t, np.degrees(a["tilt"]), lw=0.8, color="C1")
        ax_t.set_ylabel("tilt to hole [deg]", color="C1")
        axes[3].legend(fontsize=7, loc="upper left")
    names = a["names"]
    starts = [i for i in range(t.size) if i == 0 or a["phase"][i] != a["phase"][i - 1]]
    for ax in axes:
        for i in starts:
            ax.axvline(t[i], color="0.6", lw=0.6, ls=":")
    for i in starts:
        axes[0].text(t[i], 1.02, names.get(int(a["phase"][i]), "?"), transform=axes[0].get_xaxis_transform(),
                     fontsize=7, rotation=30)
    axes[-1].set_xlabel("t [s] (from the task's first cycle)")
    fig.suptitle(f"{rep.run.get('experiment', 'task')}: peg-in-hole (Fig 11 style)", y=0.995)
    fig.tight_layout()
    path = os.path.join(os.fspath(out_dir), "fig11.png")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
