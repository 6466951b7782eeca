"""Acceptance metrics of the experiments: pure functions on numpy arrays.

Used by ``hil replay``, by ``hil run``'s summary, by the offline harness
(hil/offline.py) and by the tests.  Every function takes plain arrays (time t in
s, a signal, its setpoint) and returns floats; nothing here reads files.

Definitions (the project's, see also notes in each function):

- Force metrics are taken on ``lowpass_zero_phase(force, fs, 12.0)``, the 12 Hz
  zero-phase low-pass the paper used for its plots (a 2nd-order Butterworth
  biquad run forward then backward: zero phase, magnitude |H|^2).
- rise time: first crossing of 10 % to first crossing of 90 % of the way from y0 to y1.
- overshoot: max excursion beyond y1 after the step, in % of |y1 - y0|.
- steady-state max error: max |y - y1| over the whole hold after the rise (the paper's
  "maximum force error in the steady state"), from the end of the rise to the end of the
  record.  The rise ends when y first reaches y1 (overshoot and limit cycles count); a
  response that approaches y1 without reaching it ends its rise one rise time after its
  90 % crossing (``hold_start``).  ``steady_state_max_error`` also takes any other window.
- coupling: how much a step in one loop disturbs another signal's error e(t):
  max |e(t) - L(t)| for t in (t_step, t_step + 0.3 s], L the least-squares line
  fitted to e over [t_step - 0.2 s, t_step] and extrapolated.  Removing the
  trend takes out the slowly varying tracking error the step did not cause.
- time out of contact: total time the contact flag is false (or the force is
  below a threshold) within a window.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from hybrid_hil.drivers.errors import HilError


class MetricError(HilError, ValueError):
    """Arrays that cannot give the metric asked for (empty window, mismatched lengths, ...)."""


def _arrays(*arrays: Any) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=float) for a in arrays]
    n = out[0].shape
    for a in out:
        if a.ndim != 1:
            raise MetricError(f"expected 1-D arrays, got shape {a.shape}")
        if a.shape != n:
            raise MetricError(f"arrays differ in length: {n[0]} vs {a.shape[0]}")
    if n[0] == 0:
        raise MetricError("empty arrays")
    return out


def _window(t: np.ndarray, t0: float | None, t1: float | None) -> np.ndarray:
    lo = -math.inf if t0 is None else t0
    hi = math.inf if t1 is None else t1
    mask = (t >= lo) & (t <= hi)
    if not mask.any():
        raise MetricError(f"no samples in the window [{lo}, {hi}] s")
    return mask


# -- filtering -------------------------------------------------------------------------

def butter2_lowpass_coeffs(fs: float, fc: float) -> tuple[tuple[float, float, float], tuple[float, float]]:
    """2nd-order Butterworth low-pass by the bilinear transform with pre-warping.

    Returns ((b0, b1, b2), (a1, a2)) of y[n] = b0 x[n] + b1 x[n-1] + b2 x[n-2] - a1 y[n-1] - a2 y[n-2].
    """
    if not (fs > 0 and math.isfinite(fs)):
        raise MetricError(f"fs: must be a positive sample rate, got {fs!r}")
    if not (0 < fc < fs / 2):
        raise MetricError(f"fc: must lie in (0, fs/2 = {fs / 2:g}) Hz, got {fc!r}")
    k = math.tan(math.pi * fc / fs)
    q = 1.0 / math.sqrt(2.0)
    norm = 1.0 / (1.0 + k / q + k * k)
    b0 = k * k * norm
    return (b0, 2.0 * b0, b0), (2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm)


def _biquad(x: np.ndarray, b: tuple[float, float, float], a: tuple[float, float]) -> np.ndarray:
    b0, b1, b2 = b
    a1, a2 = a
    y = np.empty_like(x)
    # start in the steady state of the first sample (no start-up transient)
    x1 = x2 = float(x[0])
    y1 = y2 = float(x[0])
    for i, xi in enumerate(x.tolist()):
        yi = b0 * xi + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
        x2, x1 = x1, xi
        y2, y1 = y1, yi
        y[i] = yi
    return y


def lowpass_zero_phase(x: Any, fs: float, fc: float = 12.0) -> np.ndarray:
    """2nd-order Butterworth low-pass run forward and backward (zero phase, |H|^2).

    Each pass starts in the steady state of its first sample, so a signal that
    begins (or ends) at a constant level has no edge transient.
    """
    (xa,) = _arrays(x)
    b, a = butter2_lowpass_coeffs(fs, fc)
    y = _biquad(xa, b, a)
    return _biquad(y[::-1].copy(), b, a)[::-1].copy()


def sample_rate(t: Any) -> float:
    """The sample rate of a uniformly sampled time vector, Hz (median spacing)."""
    (ta,) = _arrays(t)
    if ta.size < 2:
        raise MetricError("need at least two samples for a sample rate")
    dt = float(np.median(np.diff(ta)))
    if not dt > 0:
        raise MetricError("time must increase")
    return 1.0 / dt


# -- step response -----------------------------------------------------------------------

def _first_crossing(t: np.ndarray, y: np.ndarray, level: float, rising: bool) -> float:
    hit = (y >= level) if rising else (y <= level)
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        raise MetricError(f"signal never reaches {level:.6g}")
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    # linear interpolation between the samples either side of the crossing
    ya, yb = y[i - 1], y[i]
    frac = (level - ya) / (yb - ya) if yb != ya else 0.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def rise_time_10_90(t: Any, y: Any, y0: float, y1: float, t_step: float | None = None) -> float:
    """Time from the first 10 % crossing to the first 90 % crossing of y0 -> y1, s.

    Only samples at or after ``t_step`` are looked at (all when None).
    """
    ta, ya = _arrays(t, y)
    if y1 == y0:
        raise MetricError("y1 equals y0: no step")
    if t_step is not None:
        m = _window(ta, t_step, None)
        ta, ya = ta[m], ya[m]
    rising = y1 > y0
    t10 = _first_crossing(ta, ya, y0 + 0.1 * (y1 - y0), rising)
    t90 = _first_crossing(ta, ya, y0 + 0.9 * (y1 - y0), rising)
    return t90 - t10


def overshoot_pct(t: Any, y: Any, y0: float, y1: float, t_step: float | None = None,
                  t_end: float | None = None) -> float:
    """Peak excursion beyond y1 (in the step's direction) in % of |y1 - y0|; 0 when none."""
    ta, ya = _arrays(t, y)
    if y1 == y0:
        raise MetricError("y1 equals y0: no step")
    m = _window(ta, t_step, t_end)
    excess = (ya[m] - y1) * (1.0 if y1 > y0 else -1.0)
    return max(0.0, float(excess.max())) / abs(y1 - y0) * 100.0


def steady_state_max_error(t: Any, y: Any, setpoint: Any, window: float | None = 0.5,
                           t_end: float | None = None, t_start: float | None = None) -> float:
    """max |y - setpoint| over [t_start, t_end] (t_end: end of record when None).

    Without ``t_start``: over the last ``window`` seconds before ``t_end``.
    ``setpoint`` is an array like y, or a scalar.
    """
    ta, ya = _arrays(t, y)
    sp = np.broadcast_to(np.asarray(setpoint, dtype=float), ya.shape)
    end = float(ta[-1]) if t_end is None else t_end
    start = t_start if t_start is not None else end - (window if window is not None else math.inf)
    m = _window(ta, start, end)
    return float(np.abs(ya[m] - sp[m]).max())


def hold_start(t: Any, y: Any, y0: float, y1: float, t_step: float | None = None) -> float:
    """The end of the rise of y0 -> y1, where the hold begins, s (module docstring).

    The first crossing of y1 at or after ``t_step``; when y never reaches y1, the 90 %
    crossing plus one 10-90 % rise time.
    """
    ta, ya = _arrays(t, y)
    if y1 == y0:
        raise MetricError("y1 equals y0: no step")
    if t_step is not None:
        m = _window(ta, t_step, None)
        ta, ya = ta[m], ya[m]
    rising = y1 > y0
    try:
        return _first_crossing(ta, ya, y1, rising)
    except MetricError:
        t10 = _first_crossing(ta, ya, y0 + 0.1 * (y1 - y0), rising)
        t90 = _first_crossing(ta, ya, y0 + 0.9 * (y1 - y0), rising)
        return min(t90 + (t90 - t10), float(ta[-1]))


# -- tracking ------------------------------------------------------------------------------

def tracking_rms(t: Any, y: Any, setpoint: Any, t0: float | None = None, t1: float | None = None) -> float:
    """RMS of y - setpoint over [t0, t1]."""
    ta, ya = _arrays(t, y)
    sp = np.broadcast_to(np.asarray(setpoint, dtype=float), ya.shape)
    m = _window(ta, t0, t1)
    e = ya[m] - sp[m]
    return float(np.sqrt(np.mean(e * e)))


def tracking_max(t: Any, y: Any, setpoint: Any, t0: float | None = None, t1: float | None = None) -> float:
    """max |y - setpoint| over [t0, t1]."""
    ta, ya = _arrays(t, y)
    sp = np.broadcast_to(np.asarray(setpoint, dtype=float), ya.shape)
    m = _window(ta, t0, t1)
    return float(np.abs(ya[m] - sp[m]).max())


def coupling(t: Any, error: Any, t_step: float, before: float = 0.2, after: float = 0.3) -> float:
    """Disturbance of ``error`` by a step at t_step (module docstring).

    max |e(t) - L(t)| for t in (t_step, t_step + after], L the least-squares line
    of e over [t_step - before, t_step], extrapolated.
    """
    ta, ea = _arrays(t, error)
    pre = _window(ta, t_step - before, t_step)
    if pre.sum() < 2:
        raise MetricError("coupling: fewer than two samples before the step")
    post = (ta > t_step) & (ta <= t_step + after)
    if not post.any():
        raise MetricError("coupling: no samples after the step")
    slope, icpt = np.polyfit(ta[pre] - t_step, ea[pre], 1)
    resid = ea[post] - (icpt + slope * (ta[post] - t_step))
    return float(np.abs(resid).max())


def time_out_of_contact(t: Any, contact: Any | None = None, force: Any | None = None,
                        threshold: float = 0.0, t0: float | None = None, t1: float | None = None) -> float:
    """Total time out of contact within [t0, t1], s.

    From the ``contact`` flag (truthy = in contact) when given, else from
    ``force`` <= ``threshold``.  Each sample stands for the interval to the next
    one (the last for the median spacing).
    """
    (ta,) = _arrays(t)
    if contact is not None:
        (ca,) = _arrays(contact)
        out = ca == 0
    elif force is not None:
        (fa,) = _arrays(force)
        out = fa <= threshold
    else:
        raise MetricError("time_out_of_contact: give contact or force")
    if out.shape != ta.shape:
        raise MetricError(f"arrays differ in length: {ta.shape[0]} vs {out.shape[0]}")
    m = _window(ta, t0, t1)
    dt = np.diff(ta, append=ta[-1] + (np.median(np.diff(ta)) if ta.size > 1 else 0.0))
    return float(dt[m & out].sum())


# -- per-experiment acceptance summary ------------------------------------------------

@dataclass(frozen=True)
class RunArrays:
    """What a run gives the summary: time from the experiment's t = 0 (settle phase at t < 0).

    ``force_x`` / ``force_y``: the sensed force in {C} (N); ``pos_x`` / ``pos_y``:
    the hand position in {C} (m); ``*_d``: the setpoints; ``contact``: the plant's
    truth flag where known (None: judged from raw force_x <= 0).
    """

    t: np.ndarray
    force_x: np.ndarray
    force_x_d: np.ndarray
    pos_y: np.ndarray
    pos_y_d: np.ndarray
    contact: np.ndarray | None = None
    surface_x: np.ndarray | None = None


def summarize(experiment: str, run: RunArrays | Mapping[str, Any], windows: dict | None = None,
              **params: float) -> dict[str, float]:
    """The acceptance metrics of one experiment, as a flat dict of floats.

    ``windows``: a dict to fill with each metric's window, [t0, t1] in experiment time (s),
    as the metric was taken (for --json output and the README's definitions).

    experiment: "fig7", "fig8", "fig9" or "fig10".  ``params`` may give
    ``step_at`` / ``amplitude`` (fig7), ``motion_start`` / ``motion_end`` (fig8),
    ``step_at`` (fig9), ``ramp_t0`` / ``ramp_t1`` (fig10), ``settle`` (the time
    after a step from which "settled" errors are counted, default 0.5 s).

    Metrics (force on the 12 Hz zero-phase low-pass):
      fig7: rise_s, overshoot_pct (from step_at), ss_max_err_N (the whole hold after the
            rise: from ``hold_start`` to the end), contact_lost_s
      fig8: max_err_moving_N (motion window less ``edge`` = 0.1 s at each end of
            the ramp, where the paper too excepts the accelerations: "Force errors
            do not exceed 1.75 Nt except at the ends of the ramp"),
            max_err_moving_incl_edges_N, max_err_after_N (from motion_end +
            settle to the end), contact_lost_s (whole run from t = 0)
      fig9: pos_rms_m, pos_max_m (whole run from t = 0), coupling_m (force step
            into the C-Y error), force_err_settled_N (max from step_at + settle),
            contact_lost_s
      fig10: rms_err_N (from t = 0), max_err_N, contact_lost_s
    """
    if not isinstance(run, RunArrays):
        run = RunArrays(**run)
    t = np.asarray(run.t, dtype=float)
    fs = sample_rate(t)
    fx = lowpass_zero_phase(run.force_x, fs, 12.0) if fs > 24.0 else np.asarray(run.force_x, float)
    fxd = np.asarray(run.force_x_d, dtype=float)
    # contact is judged from the first contact at or after t = 0 on (fig7 starts just touching, at 0 N)
    if run.contact is not None:
        flag = np.asarray(run.contact) != 0
    else:
        flag = np.asarray(run.force_x, dtype=float) > 0.0
    first = np.flatnonzero(flag & (t >= 0.0))
    t_first = float(t[first[0]]) if first.size else 0.0
    contact_lost = time_out_of_contact(t, contact=flag, t0=t_first)
    settle = params.get("settle", 0.5)
    end = float(t[-1])
    out: dict[str, float] = {}
    win: dict[str, list[float]] = {}
    if experiment == "fig7":
        t_step = params.get("step_at", 0.2)
        amp = params.get("amplitude", float(fxd[-1]))
        y0 = float(np.median(fxd[(t < t_step) & (t >= 0.0)])) if np.any((t < t_step) & (t >= 0)) else 0.0
        out["rise_s"] = rise_time_10_90(t, fx, y0, amp, t_step=t_step)
        out["overshoot_pct"] = overshoot_pct(t, fx, y0, amp, t_step=t_step)
        hold = hold_start(t, fx, y0, amp, t_step=t_step)
        out["ss_max_err_N"] = steady_state_max_error(t, fx, fxd, t_start=hold)
        win.update(rise_s=[t_step, end], overshoot_pct=[t_step, end], ss_max_err_N=[hold, end])
    elif experiment == "fig8":
        m0, m1 = params.get("motion_start", 1.0), params.get("motion_end", 3.0)
        edge = params.get("edge", 0.1)
        out["max_err_moving_N"] = tracking_max(t, fx, fxd, m0 + edge, m1 - edge)
        out["max_err_moving_incl_edges_N"] = tracking_max(t, fx, fxd, m0, m1 + edge)
        out["max_err_after_N"] = tracking_max(t, fx, fxd, m1 + settle, None)
        win.update(max_err_moving_N=[m0 + edge, m1 - edge], max_err_moving_incl_edges_N=[m0, m1 + edge],
                   max_err_after_N=[m1 + settle, end])
    elif experiment == "fig9":
        t_step = params.get("step_at", 1.0)
        out["pos_rms_m"] = tracking_rms(t, run.pos_y, run.pos_y_d, 0.0, None)
        out["pos_max_m"] = tracking_max(t, run.pos_y, run.pos_y_d, 0.0, None)
        e = np.asarray(run.pos_y, float) - np.asarray(run.pos_y_d, float)
        out["coupling_m"] = coupling(t, e, t_step)
        out["force_err_settled_N"] = tracking_max(t, fx, fxd, t_step + settle, None)
        win.update(pos_rms_m=[0.0, end], pos_max_m=[0.0, end], coupling_m=[t_step - 0.2, t_step + 0.3],
                   force_err_settled_N=[t_step + settle, end])
    elif experiment == "fig10":
        out["rms_err_N"] = tracking_rms(t, fx, fxd, 0.0, None)
        out["max_err_N"] = tracking_max(t, fx, fxd, 0.0, None)
        win.update(rms_err_N=[0.0, end], max_err_N=[0.0, end])
    else:
        raise MetricError(f"experiment: {experiment!r} is not one of 'fig7', 'fig8', 'fig9', 'fig10'")
    out["contact_lost_s"] = contact_lost
    win["contact_lost_s"] = [t_first, end]
    if windows is not None:
        windows.update({k: [float(a), float(b)] for k, (a, b) in win.items()})
    return out

