"""Wrist calibration: 8 raw strain-gauge counts -> the 6-axis sensed wrench.

The paper (experiments section) ran "an automatic calibration procedure ...
to find the relationship between strain-gauge readings and applied forces"
before each session; the readings are then "transformed into measurements of
force given in the hand coordinate system {H}".  Here that relationship is
the ATI form

    wrench = C (g - b)         C: 6x8, b: 8 gauge counts, g: 8 raw counts

with the wrench (Fx, Fy, Fz, Mx, My, Mz) in N and N*m, in the sensor frame,
by the project's sign convention: the wrench the wrist applies to the hand.

The fit regresses the gauges on the known loads (the loads are exact, the
gauges noisy), g_k = S w_k + b for every load k, solving for S (8x6) and b
jointly by least squares with a constant column, and takes C = pinv(S).
Loads are normalized by full scale, so the condition number of [W / FS, 1]
says how well the load set excites every axis against the bias; an
ill-posed set is refused, naming the axes it misses.

Pure: no I/O except ``save`` / ``load`` of the calibration YAML file.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from datetime import date as _date, datetime, timezone
from pathlib import Path

import numpy as np
import yaml

from hybrid_hil.drivers.config import parse_yaml, read_text, short_repr
from hybrid_hil.drivers.errors import HilError
from hybrid_hil.drivers.wrist_design import AXES, DESIGN, N_GAUGES, nominal_sensitivity

DEFAULT_FULL_SCALE = DESIGN.full_scale
UNITS = {"force": "N", "moment": "N*m"}
FORMAT_VERSION = 1
COUNTS_RANGE_12BIT = (0, 4095)


class CalibrationError(HilError, ValueError):
    """A calibration, load set or calibration file that cannot be used; the message is one line."""


# --------------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AxisErrors:
    """Per-axis residuals (estimated - applied) over a set of loads."""

    rms: tuple[float, ...]        # N or N*m, per axis Fx..Mz
    max: tuple[float, ...]        # max |residual|, N or N*m
    rms_pct: tuple[float, ...]    # % of full scale
    max_pct: tuple[float, ...]    # % of full scale


@dataclass(frozen=True)
class FitReport:
    """Fit statistics stored with a calibration."""

    condition_number: float       # of the FS-normalized load matrix [W / FS, 1]
    sensitivity_condition: float  # of the fitted S diag(FS): how well the gauges resolve the axes
    n_loads: int
    n_samples: int                # samples averaged per load
    fit: AxisErrors
    validation: AxisErrors | None
    outliers: tuple[int, ...]             # fit-set load indices whose residual stands far above the rest
    validation_outliers: tuple[int, ...]
    gauge_rms_counts: tuple[float, ...]   # per-gauge residual of g = S w + b on the fit set, counts
    sample_std_counts: tuple[float, ...]  # per-gauge sample std within a load (noise), counts
    dead_gauges: tuple[int, ...]          # 0-based gauges whose sensitivity is ~0 (stuck / open)


def _as_rows(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in a)


@dataclass(frozen=True)
class Calibration:
    """wrench = C (g - b).  Fields are plain tuples (exact equality, hashable); arrays are cached."""

    matrix: tuple[tuple[float, ...], ...]          # C, 6 rows of 8
    bias: tuple[float, ...]                        # b, 8 counts
    full_scale: tuple[float, ...] = DEFAULT_FULL_SCALE
    sensor_id: str = "wrist"
    date: str = "1970-01-01"                       # ISO 8601
    report: FitReport | None = None
    fit_loads: tuple[tuple[float, ...], ...] = ()          # the load set used (K x 6)
    validation_loads: tuple[tuple[float, ...], ...] = ()
    _c: np.ndarray = field(init=False, repr=False, compare=False)
    _b: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = np.array(self.matrix, dtype=float) if len(self.matrix) else np.zeros((0, 0))
        if c.shape != (6, N_GAUGES):
            raise CalibrationError(f"matrix: expected 6x8, got {'x'.join(map(str, c.shape))}")
        b = np.array(self.bias, dtype=float)
        if b.shape != (N_GAUGES,):
            raise CalibrationError(f"bias: expected 8 numbers, got {b.size}")
        check_full_scale(self.full_scale)
        if not np.all(np.isfinite(c)):
            raise CalibrationError("matrix: contains NaN or inf")
        if not np.all(np.isfinite(b)):
            raise CalibrationError("bias: contains NaN or inf")
        try:
            datetime.fromisoformat(self.date)
        except (TypeError, ValueError):
            raise CalibrationError(f"date: not an ISO 8601 date: {short_repr(self.date)}") from None
        c.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "_c", c)
        object.__setattr__(self, "_b", b)
        # planar fast path: Fx = sum a_i g_i + a_off (the offset folds in -C b)
        with np.errstate(over="ignore", invalid="ignore"):
            off = c @ b
        if not np.all(np.isfinite(off)):
            raise CalibrationError("matrix, bias: C b overflows")
        object.__setattr__(self, "_px", tuple(float(v) for v in c[0]) + (-float(off[0]),))
        object.__setattr__(self, "_py", tuple(float(v) for v in c[1]) + (-float(off[1]),))

    @classmethod
    def from_arrays(cls, matrix, bias, **kw) -> "Calibration":
        c = np.asarray(matrix, dtype=float)
        b = np.asarray(bias, dtype=float)
        if c.ndim != 2:
            raise CalibrationError(f"matrix: expected 6x8, got shape {c.shape}")
        return cls(matrix=_as_rows(c), bias=tuple(float(v) for v in b.ravel()), **kw)

    @property
    def C(self) -> np.ndarray:
        """The 6x8 matrix (read-only view)."""
        return self._c

    @property
    def b(self) -> np.ndarray:
        """The 8 bias counts (read-only view)."""
        return self._b

    def sensitivity(self) -> np.ndarray:
        """S = pinv(C) (8x6): the counts per unit wrench this calibration implies."""
        return np.linalg.pinv(self._c)

    def apply(self, counts) -> np.ndarray:
        """wrench = C (g - b): counts (8,) -> (6,), or (n, 8) -> (n, 6)."""
        g = np.asarray(counts, dtype=float)
        if g.shape[-1:] != (N_GAUGES,) or g.ndim > 2:
            raise CalibrationError(f"apply: expected 8 gauge counts (or n x 8), got shape {g.shape}")
        return (g - self._b) @ self._c.T

    def apply_planar(self, *counts) -> tuple[float, float]:
        """Per-cycle path: (Fx, Fy) in N from 8 counts, given as 8 arguments or one sequence.

        Plain floats, no allocation beyond the result tuple.
        """
        if len(counts) == 1:
            counts = counts[0]
        try:
            g0, g1, g2, g3, g4, g5, g6, g7 = counts
        except (TypeError, ValueError):
            raise CalibrationError(f"apply_planar: expected 8 gauge counts, got {counts!r}") from None
        a0, a1, a2, a3, a4, a5, a6, a7, ax = self._px
        d0, d1, d2, d3, d4, d5, d6, d7, dy = self._py
        return (ax + a0 * g0 + a1 * g1 + a2 * g2 + a3 * g3 + a4 * g4 + a5 * g5 + a6 * g6 + a7 * g7,
                dy + d0 * g0 + d1 * g1 + d2 * g2 + d3 * g3 + d4 * g4 + d5 * g5 + d6 * g6 + d7 * g7)


# --------------------------------------------------------------------------------------------
# load-set checks
# --------------------------------------------------------------------------------------------
def _wrenches(wrenches, what: str = "wrenches") -> np.ndarray:
    w = np.asarray(wrenches, dtype=float)
    if w.ndim != 2 or w.shape[1] != 6:
        raise CalibrationError(f"{what}: expected K x 6 wrenches, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise CalibrationError(f"{what}: contains NaN or inf")
    return w


def check_full_scale(full_scale) -> np.ndarray:
    """Full scale per axis as an array: 6 positive finite numbers, CalibrationError otherwise."""
    fs = np.asarray(full_scale, dtype=float)
    if fs.shape != (6,) or not np.all(np.isfinite(fs)) or np.any(fs <= 0):
        raise CalibrationError(f"full_scale: expected 6 positive numbers, got {full_scale}")
    return fs


def _weak_axes(m: np.ndarray, n_axes: int, limit: float) -> tuple[float, list[int]]:
    """Condition number of m and the axes (columns < n_axes) in its weak right singular directions."""
    s, vt = np.linalg.svd(m, full_matrices=False)[1:]
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if cond <= limit:
        return cond, []
    weak = vt[s < s[0] / limit] if s[0] > 0 else vt
    energy = (weak[:, :n_axes] ** 2).sum(axis=0)
    if energy.max() < 1e-9:
        return cond, []
    # 1e-3: names both axes of a collinear pair down to a 1:30 ratio of their loads
    return cond, [j for j in range(n_axes) if energy[j] >= 1e-3 * energy.max()]


def check_load_set(wrenches, full_scale=DEFAULT_FULL_SCALE, *, max_condition: float = 100.0,
                   min_loads: int = 12) -> float:
    """Refuse a load set that cannot determine C and b; return its condition number.

    The test matrix is [W / FS, 1] (K x 7): an axis never loaded, loaded with
    one constant value (indistinguishable from the bias), or always in
    proportion to another axis makes it (near) rank-deficient.
    """
    w = _wrenches(wrenches)
    fs = check_full_scale(full_scale)
    k = w.shape[0]
    if k < min_loads:
        raise CalibrationError(f"load set has {k} loads; at least {min_loads} are needed")
    wn = w / fs
    cond, axes = _weak_axes(np.hstack([wn, np.ones((k, 1))]), 6, max_condition)
    if cond <= max_condition:
        return cond
    if not axes:
        raise CalibrationError(f"load set cannot separate the gauge bias from the loads "
                               f"(condition number {cond:.3g} > {max_condition:g})")
    flat = [AXES[j] for j in axes if np.ptp(wn[:, j]) <= 1e-9]
    dep = [AXES[j] for j in axes if np.ptp(wn[:, j]) > 1e-9]
    parts = []
    if flat:
        parts.append("does not excite " + ", ".join(flat))
    if dep:
        parts.append("does not excite " + ", ".join(dep) + (" independently" if len(dep) > 1 or flat
                                                             else " enough"))
    raise CalibrationError(f"load set {'; '.join(parts)} (condition number {cond:.3g} > {max_condition:g})")


def _mean_samples(samples, k: int, what: str, counts_range) -> tuple[np.ndarray, int, np.ndarray]:
    """(K x 8 means, samples per load, per-gauge within-load std) from K x 8 or K x n x 8."""
    g = np.asarray(samples, dtype=float)
    if g.ndim == 2:
        g = g[:, None, :]
    if g.ndim != 3 or g.shape[0] != k or g.shape[2] != N_GAUGES or g.shape[1] < 1:
        raise CalibrationError(f"{what}: expected {k} x 8 or {k} x n x 8 counts, got shape "
                               f"{np.asarray(samples).shape}")
    if not np.all(np.isfinite(g)):
        raise CalibrationError(f"{what}: contains NaN or inf")
    if counts_range is not None:
        lo, hi = counts_range
        bad = np.argwhere((g <= lo) | (g >= hi))
        if bad.size:
            ld, _, gauge = bad[0]
            raise CalibrationError(f"{what}: load {ld} saturates gauge {gauge} "
                                   f"({g[tuple(bad[0])]:g} counts, ADC range {lo}..{hi})")
    n = g.shape[1]
    std = g.std(axis=1, ddof=1).mean(axis=0) if n > 1 else np.zeros(N_GAUGES)
    return g.mean(axis=1), n, std


def _axis_errors(est: np.ndarray, w: np.ndarray, fs: np.ndarray, outlier_factor: float
                 ) -> tuple[AxisErrors, tuple[int, ...]]:
    e = est - w
    rms = np.sqrt(np.mean(e ** 2, axis=0))
    mx = np.max(np.abs(e), axis=0)
    per_load = np.max(np.abs(e) / fs, axis=1)          # worst axis of each load, fraction of FS
    med = float(np.median(per_load))
    # robust flag: far above the typical load (median), and above round-off
    outl = tuple(int(i) for i in np.nonzero(per_load > max(outlier_factor * med, 1e-9))[0])
    fl = lambda a: tuple(float(x) for x in a)           # noqa: E731
    return AxisErrors(fl(rms), fl(mx), fl(100 * rms / fs), fl(100 * mx / fs)), outl


def _fit_outliers(a: np.ndarray, g: np.ndarray, w: np.ndarray, fs: np.ndarray, factor: float,
                  min_loads: int, max_condition: float) -> tuple[int, ...]:
    """Fit-set loads whose residual stands > factor x the median, found one at a time.

    A bad load drags the least-squares fit towards itself and onto its
    mirror load (a +/- pair shares the same slope), so each round uses
    leave-one-out residuals r_k / (1 - h_k), flags the worst if it stands
    out, refits without it and looks again.  Flagged loads stay in the
    calibration; the report names them.
    """
    active = np.ones(len(w), dtype=bool)
    found: list[int] = []
    while active.sum() > min_loads:
        aa = a[active]
        if np.linalg.cond(aa) > max_condition:
            break
        x, *_ = np.linalg.lstsq(aa, g[active], rcond=None)
        cn = np.linalg.pinv(x[:6].T)                    # pinv(S diag(FS)): wrench / FS per count
        h = np.einsum("ij,jk,ik->i", a, np.linalg.inv(aa.T @ aa), a)
        r = g - a @ x
        r[active] /= np.maximum(1.0 - h[active], 1e-6)[:, None]   # leave-one-out residuals
        per_load = np.max(np.abs(r @ cn.T), axis=1)     # worst axis, fraction of FS
        med = float(np.median(per_load[active]))
        k = int(np.argmax(np.where(active, per_load, -1.0)))
        if not per_load[k] > max(factor * med, 1e-9):
            break
        found.append(k)
        active[k] = False
    return tuple(sorted(found))


def evaluate(cal: Calibration, samples, wrenches, *, outlier_factor: float = 5.0,
             counts_range=COUNTS_RANGE_12BIT) -> tuple[AxisErrors, tuple[int, ...]]:
    """Residuals of ``cal`` on a set of known loads, and the indices of outlier loads."""
    w = _wrenches(wrenches)
    g, _, _ = _mean_samples(samples, w.shape[0], "samples", counts_range)
    return _axis_errors(cal.apply(g), w, np.asarray(cal.full_scale), outlier_factor)


# --------------------------------------------------------------------------------------------
# fit, quality, tare
# --------------------------------------------------------------------------------------------
def _now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def fit(samples, wrenches, *, validation_samples=None, validation_wrenches=None,
        full_scale=DEFAULT_FULL_SCALE, sensor_id: str = "wrist", date: str | None = None,
        max_condition: float = 100.0, max_sensitivity_condition: float = 1e3, min_loads: int = 12,
        outlier_factor: float = 5.0, counts_range=COUNTS_RANGE_12BIT) -> Calibration:
    """Fit C and b from K >= 12 known loads (K x 6, N and N*m) and their counts.

    samples: K x 8, or K x n x 8 (n samples per load, averaged).  Samples at
    the ADC limits (``counts_range``; None skips the check) are refused: a
    clipped gauge would bend the fit.  Optional validation set: same shapes.
    Raises CalibrationError for a load set that does not excite all six axes
    (message names them), for gauges that cannot resolve an axis, or bad input.
    """
    w = _wrenches(wrenches)
    fs = check_full_scale(full_scale)
    cond = check_load_set(w, fs, max_condition=max_condition, min_loads=min_loads)
    k = w.shape[0]
    g, n, std = _mean_samples(samples, k, "samples", counts_range)

    a = np.hstack([w / fs, np.ones((k, 1))])             # K x 7
    x, *_ = np.linalg.lstsq(a, g, rcond=None)            # 7 x 8: g = a x
    sn = x[:6].T                                         # S diag(FS), counts per full scale
    b = x[6].copy()
    s_cond, axes = _weak_axes(sn, 6, max_sensitivity_condition)
    if s_cond > max_sensitivity_condition:
        names = ", ".join(AXES[j] for j in axes) or "some axes"
        raise CalibrationError(f"gauges do not resolve {names} (sensitivity condition number "
                               f"{s_cond:.3g} > {max_sensitivity_condition:g}; dead or stuck gauges?)")
    c = np.linalg.pinv(sn) * fs[:, None]                 # C = pinv(S) = diag(FS) pinv(S diag(FS))

    gauge_rms = np.sqrt(np.mean((g - a @ x) ** 2, axis=0))
    row = np.linalg.norm(sn, axis=1)
    dead = tuple(int(i) for i in np.nonzero(row < 0.05 * np.median(row))[0])

    fit_err, _ = _axis_errors((g - b) @ c.T, w, fs, outlier_factor)
    outl = _fit_outliers(a, g, w, fs, outlier_factor, min_loads, max_condition)
    val_err, val_outl, vloads = None, (), ()
    if (validation_samples is None) != (validation_wrenches is None):
        raise CalibrationError("validation: give both validation_samples and validation_wrenches, or neither")
    if validation_wrenches is not None:
        vw = _wrenches(validation_wrenches, "validation_wrenches")
        if vw.shape[0] < 1:
            raise CalibrationError("validation_wrenches: empty")
        vg, _, _ = _mean_samples(validation_samples, vw.shape[0], "validation_samples", counts_range)
        val_err, val_outl = _axis_errors((vg - b) @ c.T, vw, fs, outlier_factor)
        vloads = _as_rows(vw)

    report = FitReport(
        condition_number=cond, sensitivity_condition=s_cond, n_loads=k, n_samples=n,
        fit=fit_err, validation=val_err, outliers=outl, validation_outliers=val_outl,
        gauge_rms_counts=tuple(float(v) for v in gauge_rms),
        sample_std_counts=tuple(float(v) for v in std), dead_gauges=dead)
    return Calibration.from_arrays(c, b, full_scale=tuple(float(v) for v in fs), sensor_id=sensor_id,
                                   date=date or _now_iso(), report=report, fit_loads=_as_rows(w),
                                   validation_loads=vloads)


def check_quality(report: FitReport | None, threshold_pct: float = 1.0) -> list[str]:
    """What fails the quality bar: axes whose max |error| exceeds threshold_pct of full scale.

    Uses the validation set (the fit set only when there is none: optimistic),
    and adds "gauge <i> (no response)" for dead gauges.  Empty list = good.
    A calibration without a report (nominal) fails every axis.
    """
    if report is None:
        return list(AXES)
    err = report.validation if report.validation is not None else report.fit
    bad = [AXES[j] for j in range(6) if not err.max_pct[j] <= threshold_pct]
    return bad + [f"gauge {i} (no response)" for i in report.dead_gauges]


def tare(cal: Calibration, no_load_samples, known_wrench=None, *, date: str | None = None,
         counts_range=COUNTS_RANGE_12BIT, check: bool = True, design: "Calibration | None" = None) -> Calibration:
    """Re-measure b from samples (n x 8 or 8) taken under a known wrench (default zero).

    b' = mean(g) - S w_known with S = pinv(C), so that C (mean(g) - b') = w_known.
    C, the fit report and the load set are kept; the date becomes the tare's.
    ``check``: refuse a result that cannot be right for the wrist's design (``check_design``).
    """
    g = np.asarray(no_load_samples, dtype=float)
    if g.ndim == 1:
        g = g[None, :]
    mean, _, _ = _mean_samples(g[None], 1, "no_load_samples", counts_range)
    w0 = np.zeros(6) if known_wrench is None else np.asarray(known_wrench, dtype=float)
    if w0.shape != (6,) or not np.all(np.isfinite(w0)):
        raise CalibrationError(f"known_wrench: expected 6 finite numbers, got {known_wrench}")
    b = mean[0] - cal.sensitivity() @ w0
    out = Calibration.from_arrays(cal.C, b, full_scale=cal.full_scale, sensor_id=cal.sensor_id,
                                  date=date or _now_iso(), report=cal.report, fit_loads=cal.fit_loads,
                                  validation_loads=cal.validation_loads)
    if check:
        check_design(out, design, counts_range=counts_range)
    return out


def nominal_calibration(params=None) -> Calibration:
    """The uncalibrated default: C = pinv(S_nominal) of the wrist design, b = midscale.

    ``params``: the wrist's design (drivers/wrist_design.py; the design itself when
    None), or anything with its fields.  No bias or gain correction and no
    hand-weight tare: tare() it before use.
    """
    p = DESIGN if params is None else params
    c = np.linalg.pinv(nominal_sensitivity(p))
    return Calibration.from_arrays(c, np.full(N_GAUGES, float(p.midscale)),
                                   full_scale=tuple(float(v) for v in p.full_scale),
                                   sensor_id="nominal", date="1970-01-01")


# --------------------------------------------------------------------------------------------
# plausibility against the sensor's design
# --------------------------------------------------------------------------------------------
DESIGN_FACTOR = 3.0
"""Per-axis sensitivity allowed within 1/3..3x of the design's.  Gauge factor, bonding and
amplifier gains put a real wrist within tens of % of its design (the simulated one within
~3 %); the smallest unit mistake, lbf for N, is 4.45x, and mN, N*mm or counts-per-mV are
1000x: 3x passes every sensor built to the design and refuses every unit error."""

_DEFAULT_DESIGN: "Calibration | None" = None


def _design(design: "Calibration | None") -> "Calibration":
    global _DEFAULT_DESIGN
    if design is not None:
        return design
    if _DEFAULT_DESIGN is None:
        _DEFAULT_DESIGN = nominal_calibration()
    return _DEFAULT_DESIGN


def check_design(cal: Calibration, design: "Calibration | None" = None, *, factor: float = DESIGN_FACTOR,
                 counts_range=COUNTS_RANGE_12BIT) -> None:
    """Refuse a calibration that cannot be right for the wrist's design (``nominal_calibration()``).

    One line naming what is wrong: the matrix all zeros; an axis whose
    sensitivity (the norm of its row of C, wrench per count) is outside
    1/factor..factor of the design's; a matrix of rank < 6; a condition number
    (of C normalized by full scale) above factor^2 times the design's (what
    the per-axis band alone allows on the design); a bias outside the ADC's
    counts.  Raises CalibrationError.
    """
    ref = _design(design)
    c, c0 = cal.C, ref.C
    if not np.any(c):
        raise CalibrationError("matrix: all zeros (no gauge reaches any axis)")
    ratio = np.linalg.norm(c, axis=1) / np.linalg.norm(c0, axis=1)
    for j, r in enumerate(ratio):
        if not 1.0 / factor <= r <= factor:
            how = "zero" if r == 0.0 else (f"{1.0 / r:.4g}x smaller than the design's" if r < 1.0
                                           else f"{r:.4g}x larger than the design's")
            raise CalibrationError(f"matrix: {AXES[j]} sensitivity {how}; a wrist of this design is within "
                                   f"1/{factor:g}..{factor:g}x")
    fs = np.asarray(cal.full_scale, dtype=float)
    cn = c / fs[:, None]
    sv = np.linalg.svd(cn, compute_uv=False)
    rank = int(np.sum(sv > sv[0] * 1e-9))
    if rank < 6:
        raise CalibrationError(f"matrix: rank-deficient (rank {rank} of 6): it cannot resolve all six axes")
    cond = float(sv[0] / sv[-1])
    fs0 = np.asarray(ref.full_scale, dtype=float)
    bound = factor ** 2 * float(np.linalg.cond(c0 / fs0[:, None]))
    if cond > bound:
        raise CalibrationError(f"matrix: condition number {cond:.3g} above {bound:.3g} ({factor:g}^2 x the "
                               f"design's): the axes are nearly dependent")
    if counts_range is not None:
        lo, hi = counts_range
        bad = [i for i, v in enumerate(cal.bias) if not lo <= v <= hi]
        if bad:
            raise CalibrationError(f"bias: gauge {bad[0]} at {cal.bias[bad[0]]:g} counts, outside the ADC's "
                                   f"{lo}..{hi}")


def design_reference(cal: Calibration, design: "Calibration | None" = None) -> Calibration:
    """The design's matrix with ``cal``'s bias: a wrench estimate that does not trust ``cal``'s C.

    The run-time plausibility monitor compares ``cal.apply_planar(g)`` with
    ``design_reference(cal).apply_planar(g)`` on the same counts.
    """
    ref = _design(design)
    return Calibration.from_arrays(ref.C, cal.b, full_scale=cal.full_scale, sensor_id="design-reference",
                                   date=cal.date)


# --------------------------------------------------------------------------------------------
# YAML file
# --------------------------------------------------------------------------------------------
def _errors_dict(e: AxisErrors | None):
    if e is None:
        return None
    return {"rms": list(e.rms), "max": list(e.max), "rms_pct": list(e.rms_pct), "max_pct": list(e.max_pct)}


def to_dict(cal: Calibration) -> dict:
    """The file's content as plain Python types (floats stay Python floats: exact repr)."""
    r = cal.report
    fit_d = None if r is None else {
        "condition_number": r.condition_number,
        "sensitivity_condition": r.sensitivity_condition,
        "n_loads": r.n_loads,
        "n_samples": r.n_samples,
        "fit_errors": _errors_dict(r.fit),
        "validation_errors": _errors_dict(r.validation),
        "outliers": list(r.outliers),
        "validation_outliers": list(r.validation_outliers),
        "gauge_rms_counts": list(r.gauge_rms_counts),
        "sample_std_counts": list(r.sample_std_counts),
        "dead_gauges": list(r.dead_gauges),
    }
    return {
        "version": FORMAT_VERSION,
        "sensor_id": cal.sensor_id,
        "date": cal.date,
        "units": dict(UNITS),
        "full_scale": list(cal.full_scale),
        "matrix": [list(row) for row in cal.matrix],
        "bias": list(cal.bias),
        "fit": fit_d,
        "load_set": {"fit": [list(w) for w in cal.fit_loads],
                     "validation": [list(w) for w in cal.validation_loads]},
    }


_HEADER = ("# Wrist calibration (hybrid-hil): wrench = matrix (g - bias); g = 8 raw gauge counts,\n"
           "# wrench (Fx, Fy, Fz, Mx, My, Mz) in N and N*m in the sensor frame (wrist on hand).\n")


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""libyaml's emitter where PyYAML was built with it: the same text as the pure-Python SafeDumper
(tests/drivers/test_calibration.py compares the two), ~5x faster (a fitted calibration: ~3 ms, not ~14)."""


def dumps(cal: Calibration) -> str:
    # PyYAML writes floats with repr() (shortest string that reads back bit-identically); the
    # representer is Python either way, only the emitter is libyaml's
    return _HEADER + yaml.dump(to_dict(cal), Dumper=_DUMPER, sort_keys=False, default_flow_style=None, width=1000)


def save(cal: Calibration, path) -> None:
    """Write ``cal`` to a YAML file that load() reads back exactly: all or nothing (written beside it,
    then renamed over it), so a write that fails (a full disk) leaves the previous file whole."""
    path = Path(path)
    data = dumps(cal).encode("utf-8")
    if path.exists() and not path.is_file():     # a device or a pipe (/dev/stdout): written in place
        path.write_bytes(data)
        return
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None   # (names the file: ENOSPC has none)


class _Reader:
    """Strict checks of the parsed YAML, each failure one line naming the key."""

    def __init__(self, name: str) -> None:
        self.name = name

    def err(self, key: str, msg: str) -> CalibrationError:
        return CalibrationError(f"{self.name}: {key}: {msg}" if key else f"{self.name}: {msg}")

    def keys(self, d, key: str, required: set[str], optional: set[str]) -> None:
        if not isinstance(d, dict):
            raise self.err(key, f"expected a mapping, got {type(d).__name__}")
        prefix = f"{key}." if key else ""
        for k in d:
            if k not in required and k not in optional:
                raise self.err(f"{prefix}{k}", "unknown key")
        for k in sorted(required):
            if k not in d:
                raise self.err(f"{prefix}{k}", "missing")

    def num(self, v, key: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"expected a number, got {short_repr(v)}")
        f = float(v)
        if not math.isfinite(f):
            raise self.err(key, f"not finite ({short_repr(v)})")
        return f

    def int_(self, v, key: str, lo: int = 0) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise self.err(key, f"expected an integer >= {lo}, got {short_repr(v)}")
        return v

    @staticmethod
    def _shape(v) -> str:
        if not isinstance(v, list):
            return type(v).__name__
        if v and all(isinstance(r, list) for r in v):
            lens = {len(r) for r in v}
            return f"{len(v)}x{lens.pop()}" if len(lens) == 1 else f"{len(v)} rows of unequal length"
        return f"a list of {len(v)}"

    def vec(self, v, key: str, n: int | None) -> tuple[float, ...]:
        if not isinstance(v, list) or (n is not None and len(v) != n):
            raise self.err(key, f"expected {n} numbers, got {self._shape(v)}")
        return tuple(self.num(x, f"{key}[{i}]") for i, x in enumerate(v))

    def mat(self, v, key: str, rows: int | None, cols: int) -> tuple[tuple[float, ...], ...]:
        ok = isinstance(v, list) and all(isinstance(r, list) and len(r) == cols for r in v) \
            and (rows is None or len(v) == rows)
        if not ok:
            want = f"{rows}x{cols}" if rows is not None else f"K x {cols}"
            raise self.err(key, f"expected {want}, got {self._shape(v)}")
        return tuple(tuple(self.num(x, f"{key}[{i}][{j}]") for j, x in enumerate(r)) for i, r in enumerate(v))

    def ints(self, v, key: str) -> tuple[int, ...]:
        if not isinstance(v, list):
            raise self.err(key, f"expected a list of integers, got {type(v).__name__}")
        return tuple(self.int_(x, f"{key}[{i}]") for i, x in enumerate(v))

    def errors(self, d, key: str) -> AxisErrors | None:
        if d is None:
            return None
        self.keys(d, key, {"rms", "max", "rms_pct", "max_pct"}, set())
        return AxisErrors(*(self.vec(d[k], f"{key}.{k}", 6) for k in ("rms", "max", "rms_pct", "max_pct")))


def from_dict(d, name: str = "calibration", *, check: bool = True) -> Calibration:
    """Build a Calibration from parsed YAML, strictly (see load).

    ``check``: also refuse a calibration that cannot be right for the wrist's
    design (``check_design``); off only to inspect such a file.
    """
    r = _Reader(name)
    r.keys(d, "", {"version", "sensor_id", "date", "units", "full_scale", "matrix", "bias"},
           {"fit", "load_set"})
    if d["version"] != FORMAT_VERSION or isinstance(d["version"], bool):
        raise r.err("version", f"expected {FORMAT_VERSION}, got {short_repr(d['version'])}")
    if not isinstance(d["sensor_id"], str) or not d["sensor_id"]:
        raise r.err("sensor_id", f"expected a non-empty string, got {short_repr(d['sensor_id'])}")
    date = d["date"]
    if isinstance(date, (_date, datetime)):                 # an unquoted date in a hand-written file
        date = date.isoformat()
    if not isinstance(date, str):
        raise r.err("date", f"expected an ISO 8601 date, got {short_repr(date)}")
    try:
        datetime.fromisoformat(date)
    except ValueError:
        raise r.err("date", f"not an ISO 8601 date: {short_repr(date)}") from None
    if d["units"] != UNITS:
        raise r.err("units", f"expected {{force: N, moment: N*m}}, got {short_repr(d['units'])}")
    fs = r.vec(d["full_scale"], "full_scale", 6)
    if any(v <= 0 for v in fs):
        raise r.err("full_scale", f"must be positive, got {list(fs)}")
    matrix = r.mat(d["matrix"], "matrix", 6, N_GAUGES)
    bias = r.vec(d["bias"], "bias", N_GAUGES)

    report = None
    fd = d.get("fit")
    if fd is not None:
        r.keys(fd, "fit", {"condition_number", "sensitivity_condition", "n_loads", "n_samples",
                           "fit_errors", "validation_errors", "outliers", "validation_outliers",
                           "gauge_rms_counts", "sample_std_counts", "dead_gauges"}, set())
        fit_err = r.errors(fd["fit_errors"], "fit.fit_errors")
        if fit_err is None:
            raise r.err("fit.fit_errors", "missing")
        report = FitReport(
            condition_number=r.num(fd["condition_number"], "fit.condition_number"),
            sensitivity_condition=r.num(fd["sensitivity_condition"], "fit.sensitivity_condition"),
            n_loads=r.int_(fd["n_loads"], "fit.n_loads", 1),
            n_samples=r.int_(fd["n_samples"], "fit.n_samples", 1),
            fit=fit_err,
            validation=r.errors(fd["validation_errors"], "fit.validation_errors"),
            outliers=r.ints(fd["outliers"], "fit.outliers"),
            validation_outliers=r.ints(fd["validation_outliers"], "fit.validation_outliers"),
            gauge_rms_counts=r.vec(fd["gauge_rms_counts"], "fit.gauge_rms_counts", N_GAUGES),
            sample_std_counts=r.vec(fd["sample_std_counts"], "fit.sample_std_counts", N_GAUGES),
            dead_gauges=r.ints(fd["dead_gauges"], "fit.dead_gauges"),
        )
    fit_loads, val_loads = (), ()
    ls = d.get("load_set")
    if ls is not None:
        r.keys(ls, "load_set", {"fit", "validation"}, set())
        fit_loads = r.mat(ls["fit"], "load_set.fit", None, 6)
        val_loads = r.mat(ls["validation"], "load_set.validation", None, 6)
    try:
        cal = Calibration(matrix=matrix, bias=bias, full_scale=fs, sensor_id=d["sensor_id"], date=date,
                          report=report, fit_loads=fit_loads, validation_loads=val_loads)
        if check:
            check_design(cal)
        return cal
    except CalibrationError as e:
        raise CalibrationError(f"{name}: {e}") from None


def loads(text: str, name: str = "calibration", *, check: bool = True) -> Calibration:
    return from_dict(parse_yaml(text, name, CalibrationError), name, check=check)


def load(path, *, check: bool = True) -> Calibration:
    """Read a calibration YAML file; CalibrationError "<file>: <key>: <what is wrong>" otherwise."""
    return loads(read_text(path, CalibrationError), str(Path(path)), check=check)


__all__ = ["AXES", "AxisErrors", "Calibration", "CalibrationError", "DEFAULT_FULL_SCALE", "DESIGN_FACTOR",
           "FitReport", "check_design", "check_load_set", "check_quality", "design_reference", "dumps", "evaluate",
           "fit", "from_dict", "load", "loads",
           "nominal_calibration", "save", "tare", "to_dict"]

