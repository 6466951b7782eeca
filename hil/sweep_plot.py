"""``hil sweep --plot``: one metric of a study over one axis (a line) or two (a heat map), as a PNG.

The points of the study's other axes combine per cell by ``agg``: ``worst``
(the larger value, or the smaller for *_fraction metrics), ``median`` or
``mean``.  Every sampled value is a marker (a line's points; a heat map's
cells, annotated); points that do not form a grid (random samples) are drawn
as a scatter coloured by the metric.  Failed points have no metric and are
left out (the count is in the title).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_hil.hil.study import StudyError
from hybrid_hil.hil.sweep_table import lower_is_worse, metric_columns


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _agg(values: list[float], how: str, metric: str) -> float:
    if how == "median":
        return float(np.median(values))
    if how == "mean":
        return float(np.mean(values))
    return float(min(values) if lower_is_worse(metric) else max(values))


def _order(values: list[Any]) -> list[Any]:
    uniq: list[Any] = []
    for v in values:
        if v not in uniq:
            uniq.append(v)
    return sorted(uniq) if all(_num(v) for v in uniq) else uniq


def plot_metric(rows: list[dict], metric: str, axes: list[str], *, x: str | None = None, y: str | None = None,
                log_axes: set[str] = frozenset(), out: Path | None = None, out_dir: Path = Path("."),
                agg: str = "worst") -> Path:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise StudyError("--plot needs matplotlib: pip install 'hybrid-hil[sweep]'") from None
    if not axes:
        axes = sorted({k for r in rows for k in r} - set(metric_columns(rows, None)) - {"point", "status", "reason",
                      "within_bounds", "violations", "overrides", "recording", "exit", "metric_error"})
    known = metric_columns(rows, None)
    if metric not in known:
        raise StudyError(f"--plot {metric}: no such metric in the results (metrics: {', '.join(k for k in known if k not in axes)})")
    x = x or axes[0]
    for name, a in (("--x", x), ("--y", y)):
        if a is not None and a not in axes:
            raise StudyError(f"{name} {a}: not an axis of the study (axes: {', '.join(axes)})")
    if y is not None and y == x:
        raise StudyError(f"--y {y}: the same axis as --x")
    good = [r for r in rows if _num(r.get(metric))]
    if not good:
        raise StudyError(f"--plot {metric}: no point has a value of it")
    left_out = len(rows) - len(good)
    others = [a for a in axes if a not in (x, y)]
    how = f"{agg} over {', '.join(others)}" if others else ""
    title = f"{metric}{f' ({how})' if how else ''}{f'; {left_out} point(s) without a value' if left_out else ''}"
    fig, ax = plt.subplots(figsize=(7.0, 4.8))
    xs = _order([r[x] for r in good])
    numeric_x = all(_num(v) for v in xs)
    if y is None:
        cells = {v: [r[metric] for r in good if r[x] == v] for v in xs}
        pos = xs if numeric_x else list(range(len(xs)))
        ax.plot(pos, [_agg(cells[v], agg, metric) for v in xs], "-o", label=agg)
        raw_x = [pos[xs.index(r[x])] for r in good]
        ax.plot(raw_x, [r[metric] for r in good], ".", color="0.5", alpha=0.5, label="points")
        if not numeric_x:
            ax.set_xticks(pos, [str(v) for v in xs])
        if x in log_axes and numeric_x and min(xs) > 0:
            ax.set_xscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(metric)
        ax.grid(True, alpha=0.3)
        ax.legend()
    else:
        ys = _order([r[y] for r in good])
        grid = {(a, b): [r[metric] for r in good if r[x] == a and r[y] == b] for a in xs for b in ys}
        if all(grid.values()) and len(xs) * len(ys) <= 400:
            z = np.array([[_agg(grid[(a, b)], agg, metric) for a in xs] for b in ys])
            mesh = ax.pcolormesh(np.arange(len(xs) + 1) - 0.5, np.arange(len(ys) + 1) - 0.5, z, cmap="viridis",
                                 shading="flat")
            for j in range(len(ys)):
                for i in range(len(xs)):
                    ax.text(i, j, f"{z[j, i]:.3g}", ha="center", va="center", fontsize=7,
                            color="w" if z[j, i] < np.nanmean(z) else "k")
            ax.set_xticks(range(len(xs)), [f"{v:.4g}" if _num(v) else str(v) for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:.4g}" if _num(v) else str(v) for v in ys])
        else:   # not a grid (random samples): every point where it was sampled
            if not (numeric_x and all(_num(v) for v in ys)):
                raise StudyError(f"--plot: {x} x {y} is neither a grid nor numeric: cannot draw it")
            mesh = ax.scatter([r[x] for r in good], [r[y] for r in good], c=[r[metric] for r in good],
                              cmap="viridis", s=30, edgecolors="k", linewidths=0.3)
            if x in log_axes:
                ax.set_xscale("log")
            if y in log_axes:
                ax.set_yscale("log")
        fig.colorbar(mesh, ax=ax, label=metric)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    if out is None:
        safe = lambda s: "".join(c if c.isalnum() or c in "-_." else "_" for c in s)  # noqa: E731
        out = out_dir / f"{safe(metric)}-{safe(x)}{'-' + safe(y) if y else ''}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
