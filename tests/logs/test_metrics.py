import math

import numpy as np
import pytest

from hybrid_hil.logs.metrics import (MetricError, RunArrays, coupling, lowpass_zero_phase, overshoot_pct, rise_time_10_90,
                          steady_state_max_error, summarize, time_out_of_contact, tracking_max, tracking_rms)

FS = 1000.0


def _t(duration=2.0, fs=FS):
    return np.arange(0.0, duration, 1.0 / fs)


def test_first_order_step_rise_time_is_2_197_tau():
    tau = 0.05
    t = _t()
    y = np.where(t >= 0.5, 1.0 - np.exp(-(t - 0.5) / tau), 0.0)
    assert rise_time_10_90(t, y, 0.0, 1.0) == pytest.approx(math.log(9.0) * tau, rel=2e-3)
    assert overshoot_pct(t, y, 0.0, 1.0) == 0.0


def test_second_order_step_overshoot_is_known():
    zeta, wn = 0.3, 40.0
    t = _t()
    wd = wn * math.sqrt(1 - zeta ** 2)
    tt = np.clip(t - 0.2, 0.0, None)
    y = 1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * tt))
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))   # 37.2 %
    assert overshoot_pct(t, 2.0 * y, 0.0, 2.0) == pytest.approx(expected, rel=1e-3)
    # a falling step mirrors it
    assert overshoot_pct(t, 5.0 - 2.0 * y, 5.0, 3.0) == pytest.approx(expected, rel=1e-3)


def test_lowpass_passes_dc_and_attenuates_high_frequency():
    t = _t(4.0)
    x = 3.0 + np.sin(2 * np.pi * 2.0 * t) + np.sin(2 * np.pi * 120.0 * t)
    y = lowpass_zero_phase(x, FS, 12.0)
    mid = slice(1000, 3000)
    slow = 3.0 + np.sin(2 * np.pi * 2.0 * t)
    # |H|^2 at 2 Hz ~ 1; at 120 Hz (10 fc) ~ 1e-4; zero phase: no lag of the 2 Hz part
    assert np.max(np.abs(y[mid] - slow[mid])) < 2e-3
    # at the cutoff the magnitude is |H|^2 = 1/2
    z = lowpass_zero_phase(np.sin(2 * np.pi * 12.0 * t), FS, 12.0)
    assert np.max(np.abs(z[mid])) == pytest.approx(0.5, rel=0.02)


def test_lowpass_is_zero_phase_and_starts_without_transient():
    t = _t(2.0)
    y = lowpass_zero_phase(np.full_like(t, 5.0), FS)
    assert np.allclose(y, 5.0)
    step = (t >= 1.0).astype(float)
    f = lowpass_zero_phase(step, FS)
    # zero phase: the 50 % point sits on the step
    i = int(np.argmin(np.abs(f - 0.5)))
    assert abs(t[i] - 1.0) <= 2.0 / FS


def test_lowpass_rejects_bad_cutoff():
    with pytest.raises(MetricError, match="fc"):
        lowpass_zero_phase(np.zeros(10), 60.0, 40.0)


def test_steady_state_and_tracking():
    t = _t()
    y = np.where(t > 1.5, 1.0 + 0.2 * np.sin(40 * t), 0.0)
    assert steady_state_max_error(t, y, 1.0, window=0.4) == pytest.approx(0.2, abs=1e-3)
    e = np.sin(2 * np.pi * t)
    assert tracking_rms(t, e, 0.0, 0.0, 1.0) == pytest.approx(1 / math.sqrt(2), rel=1e-2)
    assert tracking_max(t, e, 0.0) == pytest.approx(1.0, abs=1e-4)


def test_coupling_removes_the_trend_and_sees_the_bump():
    t = _t()
    trend = 0.002 + 0.01 * t
    bump = np.where((t > 1.0) & (t < 1.1), 0.0007 * np.sin(np.pi * (t - 1.0) / 0.1), 0.0)
    assert coupling(t, trend, 1.0) == pytest.approx(0.0, abs=1e-9)
    assert coupling(t, trend + bump, 1.0) == pytest.approx(0.0007, rel=1e-3)


def test_time_out_of_contact_from_flag_and_force():
    t = _t(1.0)
    flag = np.ones_like(t, dtype=bool)
    flag[100:150] = False
    assert time_out_of_contact(t, contact=flag) == pytest.approx(0.05)
    force = np.where(flag, 5.0, 0.0)
    assert time_out_of_contact(t, force=force, threshold=0.0) == pytest.approx(0.05)
    assert time_out_of_contact(t, contact=flag, t0=0.2) == 0.0


def test_errors_name_the_problem():
    with pytest.raises(MetricError, match="length"):
        tracking_rms(np.arange(3.0), np.arange(4.0), 0.0)
    with pytest.raises(MetricError, match="never reaches"):
        rise_time_10_90(_t(), np.zeros(2000), 0.0, 1.0)
    with pytest.raises(MetricError, match="experiment"):
        summarize("fig11", RunArrays(t=_t(), force_x=np.zeros(2000), force_x_d=np.zeros(2000),
                                     pos_y=np.zeros(2000), pos_y_d=np.zeros(2000)))


def test_summary_fig7_on_a_synthetic_run():
    t = _t(2.2) - 0.2
    tau = 0.03
    tt = np.clip(t - 0.2, 0, None)
    f = np.where(t >= 0.2, 5.0 * (1 - np.exp(-tt / tau)), 0.0)
    fd = np.where(t >= 0.2, 5.0, 0.0)
    run = RunArrays(t=t, force_x=f, force_x_d=fd, pos_y=np.full_like(t, 0.3), pos_y_d=np.full_like(t, 0.3),
                    contact=np.ones_like(t, dtype=bool))
    w = {}
    s = summarize("fig7", run, windows=w, step_at=0.2, amplitude=5.0)
    # the 12 Hz zero-phase filter slows the 66 ms rise a little
    assert 0.066 < s["rise_s"] < 0.09
    assert s["overshoot_pct"] < 1.0
    # it never reaches 5 N: the hold starts one rise time after the 90 % crossing, where the
    # exponential is still ~5 e^-4.5 = 0.06 N short
    assert 0.02 < s["ss_max_err_N"] < 0.1
    assert s["contact_lost_s"] == 0.0
    assert set(w) == set(s)
    assert w["rise_s"] == [0.2, pytest.approx(t[-1])] and w["ss_max_err_N"][1] == pytest.approx(t[-1])
    assert 0.2 + 0.066 + 0.066 < w["ss_max_err_N"][0] < 0.2 + 0.25


def test_fig7_steady_state_error_is_over_the_whole_hold_after_the_rise():
    # A step that overshoots by 0.6 N, then a +/-0.3 N limit cycle: the paper's "maximum force
    # error in the steady state" counts the whole hold (0.6 N), not the last 0.5 s (0.3 N).
    t = _t(2.2) - 0.2
    tt = np.clip(t - 0.2, 0, None)
    f = np.where(t >= 0.2, 5.0 * (1 - np.exp(-tt / 0.04)) + 0.6 * np.exp(-(tt - 0.15) / 0.3) * (tt > 0.15)
                 + 0.3 * np.sin(2 * np.pi * 2.0 * tt) * (tt > 1.0), 0.0)
    fd = np.where(t >= 0.2, 5.0, 0.0)
    run = RunArrays(t=t, force_x=f, force_x_d=fd, pos_y=np.zeros_like(t), pos_y_d=np.zeros_like(t))
    w = {}
    s = summarize("fig7", run, windows=w, step_at=0.2, amplitude=5.0)
    assert 0.45 < s["ss_max_err_N"] < 0.62
    fx = lowpass_zero_phase(f, 1000.0, 12.0)
    assert steady_state_max_error(t, fx, fd, window=0.5) < 0.35      # what the last 0.5 s would say
    t_hold = w["ss_max_err_N"][0]
    assert 0.2 < t_hold < 0.5 and fx[np.searchsorted(t, t_hold)] == pytest.approx(5.0, abs=0.05)
