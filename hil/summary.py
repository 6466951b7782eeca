"""The end-of-run summary: the replay metrics of the run's experiment, and timing percentiles.

The metric functions are logs/metrics.py's (the same ones ``hil replay``
prints); this module only decides which family fits an experiment, from the
shape of its trajectories, and pulls their parameters out of the config.

A long run's columns come back from hil/cyclelog.py as memory-mapped files;
their summary is computed block by block (logs/streaming.py: the same floats
as the whole-array functions, bit for bit, with a few blocks in memory and
the pages read dropped again) so that the end of a 1 h run does not hold the
hour's columns at once (issue 10).  fig7's metrics (crossing searches) are
still taken on whole arrays.
"""
from __future__ import annotations

import math

import numpy as np

from hybrid_hil.hil.experiment import Experiment
from hybrid_hil.hil.trajectory import Ramp, Sinusoid, Step
from hybrid_hil.logs import metrics, streaming


def metric_family(exp: Experiment) -> tuple[str | None, dict[str, float]]:
    """("fig7" | "fig8" | "fig9" | "fig10" | None, parameters) for this experiment."""
    if len(exp.selection) != 2 or tuple(exp.selection) != (1, 0):
        return None, {}
    force, pos_y = exp.trajectory.force[0], exp.trajectory.position[1]
    surface = exp.sim.surface
    if isinstance(pos_y, Sinusoid) and isinstance(force, Step):
        return "fig9", {"step_at": force.at}
    if surface.kind == "ramp":
        return "fig8", {"motion_start": surface.ramp_start, "motion_end": surface.ramp_end}
    if isinstance(force, Step):
        return "fig7", {"step_at": force.at, "amplitude": force.after}
    if isinstance(force, Ramp):
        return "fig10", {"ramp_t0": force.t0, "ramp_t1": force.t1}
    return None, {}


def blockwise_default(arrays: dict[str, np.ndarray]) -> bool:
    """Whether the summary goes block by block: the columns are memory-mapped (a long run)."""
    return isinstance(arrays.get("t"), np.memmap)


def _source(arrays: dict[str, np.ndarray], have_truth: bool) -> streaming.ColumnSource:
    cols = {"t": (arrays["t"], None), "force_x": (arrays["f"], 0), "force_x_d": (arrays["f_d"], 0),
            "pos_y": (arrays["x"], arrays["x"].shape[1] - 1), "pos_y_d": (arrays["x_d"], arrays["x_d"].shape[1] - 1)}
    if have_truth:
        cols["contact"] = (arrays["contact"], None)
    return streaming.ColumnSource(cols)


def run_metrics(exp: Experiment, arrays: dict[str, np.ndarray], have_truth: bool,
                windows: dict | None = None, blockwise: bool | None = None) -> dict[str, float]:
    """The run's acceptance metrics; ``windows`` (a dict) receives each metric's [t0, t1], experiment time.

    ``blockwise``: over blocks of the columns (the same floats, bounded memory); None: when
    the columns are memory-mapped.
    """
    t = arrays["t"]
    if t.size < 10:
        return {}
    family, params = metric_family(exp)
    if blockwise is None:
        blockwise = blockwise_default(arrays)
    if blockwise and family is None:
        src = _source(arrays, have_truth)
        end = float(src.read("t", src.n - 1, src.n)[0])
        if windows is not None:
            windows.update(force_rms_err_N=[0.0, end], pos_rms_err_m=[0.0, end])
        return {"force_rms_err_N": streaming.tracking_rms_blocks(src, "force_x", "force_x_d", 0.0, None),
                "pos_rms_err_m": streaming.tracking_rms_blocks(src, "pos_y", "pos_y_d", 0.0, None)}
    if blockwise and family in streaming.STREAMED:
        try:
            return streaming.summarize_blocks(family, _source(arrays, have_truth), windows=windows, **params)
        except metrics.MetricError as exc:
            return {"error": str(exc)}
    run = metrics.RunArrays(t=t, force_x=arrays["f"][:, 0], force_x_d=arrays["f_d"][:, 0],
                            pos_y=arrays["x"][:, -1], pos_y_d=arrays["x_d"][:, -1],
                            contact=arrays["contact"] if have_truth else None)
    if family is None:
        if windows is not None:
            windows.update(force_rms_err_N=[0.0, float(t[-1])], pos_rms_err_m=[0.0, float(t[-1])])
        return {"force_rms_err_N": metrics.tracking_rms(t, run.force_x, run.force_x_d, 0.0, None),
                "pos_rms_err_m": metrics.tracking_rms(t, run.pos_y, run.pos_y_d, 0.0, None)}
    try:
        return metrics.summarize(family, run, windows=windows, **params)
    except metrics.MetricError as exc:
        return {"error": str(exc)}


def timing_stats(arrays: dict[str, np.ndarray], period_s: float, lockstep: bool,
                 blockwise: bool | None = None) -> dict[str, float]:
    """Timing percentiles of the run; ``blockwise`` as in ``run_metrics`` (exact order statistics)."""
    if arrays["t"].size < 2:
        return {}
    if blockwise if blockwise is not None else blockwise_default(arrays):
        return _timing_blocks(arrays, period_s, lockstep)
    lat = arrays["latency_ns"] / 1e3
    comp = arrays["compute_ns"] / 1e3
    late = arrays["lateness_ns"] / 1e3
    out = {
        "sync_to_cmd_median_us": float(np.median(lat)), "sync_to_cmd_p99_us": float(np.percentile(lat, 99)),
        "compute_median_us": float(np.median(comp)), "compute_p99_us": float(np.percentile(comp, 99)),
        "missed_cycles": int(arrays["missed"].sum()),
    }
    if not lockstep:
        # on time: this tick's sensor frames were in and its command went out before the next
        # cycle's scheduled start (the deadline); the stricter start-jitter figure is beside it
        period_us = period_s * 1e6
        met = (late + lat < period_us) & (arrays["missed"] == 0)
        prompt = late <= 0.1 * period_us
        out.update({"on_time_fraction": float(met.mean()),
                    "start_within_10pct_fraction": float(prompt.mean()),
                    "lateness_median_us": float(np.median(late)), "lateness_p99_us": float(np.percentile(late, 99)),
                    "period_p01_us": float(np.percentile(arrays["period_ns"][1:] / 1e3, 1)),
                    "period_p99_us": float(np.percentile(arrays["period_ns"][1:] / 1e3, 99))})
    return out


def _us(v) -> np.float64:
    return np.float64(v) / 1e3


def _timing_blocks(arrays: dict[str, np.ndarray], period_s: float, lockstep: bool) -> dict[str, float]:
    """``timing_stats`` block by block, one column at a time: the same figures (exact order statistics)."""
    names = ("latency_ns", "compute_ns", "missed") + (() if lockstep else ("lateness_ns", "period_ns"))
    src = streaming.ColumnSource({k: (arrays[k], None) for k in names})
    def column(k):
        return lambda: (src.read(k, i, j) for i, j in src.ranges(1 if k == "period_ns" else 0))
    stats = {k: streaming.OrderStats(column(k)) for k in names if k != "missed"}
    missed = met = prompt = 0
    period_us = period_s * 1e6
    for i, j in src.ranges():
        miss = src.read("missed", i, j, dtype=np.int64)
        missed += int(miss.sum())
        if not lockstep:
            late, lat = src.read("lateness_ns", i, j, np.int64) / 1e3, src.read("latency_ns", i, j, np.int64) / 1e3
            met += int(np.count_nonzero((late + lat < period_us) & (miss == 0)))
            prompt += int(np.count_nonzero(late <= 0.1 * period_us))
    lat, comp = stats["latency_ns"], stats["compute_ns"]
    out = {"sync_to_cmd_median_us": lat.median(_us), "sync_to_cmd_p99_us": lat.percentile(99, _us),
           "compute_median_us": comp.median(_us), "compute_p99_us": comp.percentile(99, _us),
           "missed_cycles": missed}
    if not lockstep:
        n, late, per = src.n, stats["lateness_ns"], stats["period_ns"]
        out.update({"on_time_fraction": met / n, "start_within_10pct_fraction": prompt / n,
                    "lateness_median_us": late.median(_us), "lateness_p99_us": late.percentile(99, _us),
                    "period_p01_us": per.percentile(1, _us), "period_p99_us": per.percentile(99, _us)})
    return out


def format_table(summary: dict) -> str:
    rows = [("experiment", summary["experiment"]), ("preset", summary["preset"]),
            ("rate", f"{summary['rate_hz']:g} Hz ({summary['clock']})"), ("status", summary["status"]),
            ("cycles", str(summary["cycles"]))]
    win = summary.get("windows") or {}
    for k, v in summary.get("metrics", {}).items():
        at = f"  over [{win[k][0]:.4g}, {win[k][1]:.4g}] s" if k in win else ""
        rows.append((k, _fmt(v) + at))
    for k, v in summary.get("timing", {}).items():
        rows.append((k, _fmt(v)))
    if summary.get("speed_x_realtime") is not None:
        rows.append(("speed", f"{summary['speed_x_realtime']:.1f}x real time"))
    rows.append(("e2e rejected", str(summary.get("counters", {}).get("e2e_errors", 0))))
    if summary.get("recording"):
        rows.append(("recording", summary["recording"]))
    rec = summary.get("recorder")
    if rec:
        state = "complete" if rec.get("complete", True) else "INCOMPLETE"
        rows.append(("recorded", f"{rec.get('written')} messages, {rec.get('dropped')} dropped ({state})"
                     + (f": {rec['error']}" if rec.get("error") else "")))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        return f"{v:.4g}"
    return str(v)
