"""The simulated arm plant of eqs (5)-(11), (18): behaviour tests."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hil.drivers.arm import hand_position, jacobian
from hybrid_hil.sim_node.encoders import EncoderParams, quantize
from hybrid_hil.sim_node.plant import NO_FRICTION, ArmPlant, FrictionParams, PlantParams
from hybrid_hil.sim_node.surface import SurfaceScenario

FAR = SurfaceScenario(offset=100.0)   # a surface the hand never reaches


def _base_force(out) -> np.ndarray:
    """The sensed force ^H F rotated into {B}."""
    c, s = math.cos(out.q1), math.sin(out.q1)
    return np.array([c * out.wrist_force_Hx - s * out.wrist_force_Hy,
                     s * out.wrist_force_Hx + c * out.wrist_force_Hy])


def _peak_hz(x: np.ndarray, fs: float) -> float:
    """Spectral peak with a Hann window, 16x zero padding and parabolic interpolation."""
    x = (x - x.mean()) * np.hanning(len(x))
    nfft = 16 * len(x)
    mag = np.abs(np.fft.rfft(x, nfft))
    i = int(np.argmax(mag[1:])) + 1
    a, b, c = np.log(mag[i - 1:i + 2])
    return (i + 0.5 * (a - c) / (a - 2 * b + c)) * fs / nfft


# ----------------------------------------------------------------------- eq (18)
@pytest.mark.parametrize("kr, expected_hz", [(9e5, 272.5), (1e6, 280.0)])
def test_tap_rings_at_eq18_frequency(kr, expected_hz):
    params = PlantParams(Kr=kr)
    plant = ArmPlant(params)
    tau = plant.place_touching(0.45, preload=5.0)   # off the C-Y = 0.30 symmetry: both joints loaded
    plant.advance(tau, 0.01)
    assert plant.outputs().stuck1 and plant.outputs().stuck2
    plant.tap((2e-3, 0.0))
    fs, n = 12000, 6000
    f = np.empty(n)
    for i in range(n):
        plant.advance(tau, 1.0 / fs)
        f[i] = plant.outputs().wrist_force_Hx
    out = plant.outputs()
    assert out.stuck1 and out.stuck2, "the tap must not break the joints loose"
    assert np.ptp(f) > 0.5, "the tap must excite the hand"
    fn = math.sqrt((kr + params.Kw) / params.M3) / (2 * math.pi)
    assert fn == pytest.approx(expected_hz, rel=3e-3)
    assert _peak_hz(f, fs) == pytest.approx(fn, rel=0.01)


def test_tap_ring_is_not_numerically_damped():
    plant = ArmPlant()
    tau = plant.place_touching(0.30, preload=5.0)
    plant.tap((2e-3, 0.0))
    e0 = plant.energy()
    plant.advance(tau, 2.0)
    assert plant.outputs().stuck1 and plant.outputs().stuck2
    assert plant.energy() == pytest.approx(e0, rel=1e-3)


# ----------------------------------------------------------------------- statics
def test_place_touching_zero_and_preloaded():
    plant = ArmPlant()
    plant.place_touching(0.30)
    out = plant.outputs()
    assert (out.hand_x, out.hand_y) == pytest.approx((0.70, 0.0), abs=1e-12)
    assert out.contact_force == 0.0 and not out.in_contact
    assert (out.wrist_force_Hx, out.wrist_force_Hy) == (0.0, 0.0)
    tau = plant.place_touching(0.30, preload=8.0)
    out = plant.outputs()
    assert out.contact_force == pytest.approx(8.0, rel=1e-9)
    assert _base_force(out) == pytest.approx([8.0, 0.0], abs=1e-9)
    plant.advance(tau, 0.5)
    assert plant.outputs().contact_force == pytest.approx(8.0, rel=1e-6)


def test_held_torque_gives_jacobian_force_within_friction_band():
    fr = FrictionParams()
    plant = ArmPlant()
    plant.place_touching(0.45)
    q = plant.state
    j = jacobian(q.q1, q.q2, 0.153)
    f_target = 30.0
    tau = j.T @ np.array([f_target, 0.0])       # tau = J^T F, eq (15b)'s feed-forward
    plant.advance(tuple(tau), 1.0)              # moves in, rings down into stiction
    fs = []
    for _ in range(2400):                        # 0.2 s at 12 kHz, many ring periods
        plant.advance(tuple(tau), 1 / 12000)
        out = plant.outputs()
        assert out.stuck1 and out.stuck2
        fs.append(_base_force(out))
    f_mean = np.mean(fs, axis=0)
    qf = plant.state
    jf = jacobian(qf.q1, qf.q2, 0.153)
    resid = tau - jf.T @ f_mean                  # what static friction holds
    assert abs(resid[0]) <= fr.tau_s[0] + 1e-6
    assert abs(resid[1]) <= fr.tau_s[1] + 1e-6
    # The force error the band allows, |J^-T resid| <= |J^-T| tau_s: far below the 30 N.
    bound = np.abs(np.linalg.inv(jf.T)) @ np.array(fr.tau_s)
    assert np.all(np.abs(f_mean - [f_target, 0.0]) <= bound + 1e-6)
    assert f_mean[0] > 20.0 and abs(f_mean[1]) < 0.1    # frictionless surface: no tangential load


# ----------------------------------------------------------------------- eqs (5)-(8) structure
def test_wrist_coupling_terms_of_eqs_5_to_8():
    params = PlantParams(friction=NO_FRICTION, step_hz=48000)
    plant = ArmPlant(params, FAR)
    q1, q2, w1, w2 = 0.4, 0.6, 2e-5, -3e-5
    plant.reset((q1, q2), hand_offset_H=(w1, w2))
    h = 1.0 / params.step_hz
    plant.advance((1.5, -2.0), h)
    s = plant.state
    kw, l = params.Kw, 0.153
    # the arm's own share of eq (5)'s I1: the hand's M3 (q2^2 + l^2) is carried by its own coordinates
    assert s.q1d / h == pytest.approx((1.5 + q2 * kw * w2 + l * kw * w1) / params.arm_I1(q2), rel=1e-9)
    assert s.q2d / h == pytest.approx((-2.0 + kw * w1) / params.M2, rel=1e-9)
    # Hand, eqs (7)-(8) with f_x = 0: M3 wdd = -Kw w  (in {B}: -Kw R w).
    c, sn = math.cos(q1), math.sin(q1)
    assert s.hand_vx / h == pytest.approx(-kw * (c * w1 - sn * w2) / params.M3, rel=1e-9)
    assert s.hand_vy / h == pytest.approx(-kw * (sn * w1 + c * w2) / params.M3, rel=1e-9)


@pytest.mark.parametrize("q2", [0.45, 0.60, 0.90])
def test_joint_1_feels_eq5_whole_inertia_and_joint_2_feels_m2_plus_m3(q2):
    # Eq (5) divides by I1(q2), the whole joint-1 inertia with the hand; eq (6) by M2 + M3.
    # A stiff wrist (the hand as good as rigid), no friction, free space, from rest.
    params = PlantParams(friction=NO_FRICTION, Kw=1e8)
    plant = ArmPlant(params, FAR)
    plant.reset((0.3, q2))
    T = 0.04
    plant.advance((10.0, 0.0), T)
    assert 2 * (plant.state.q1 - 0.3) / T ** 2 == pytest.approx(10.0 / params.I1(q2), rel=2e-3)
    assert params.I1(q2) - params.arm_I1(q2) == pytest.approx(params.M3 * (q2 ** 2 + 0.153 ** 2), rel=1e-12)
    plant.reset((0.3, q2))
    plant.advance((0.0, 5.0), T)
    assert 2 * (plant.state.q2 - q2) / T ** 2 == pytest.approx(5.0 / (params.M2 + params.M3), rel=2e-3)


def test_arm_share_of_I1_must_stay_positive():
    with pytest.raises(ValueError, match="without the hand"):
        PlantParams(I1_coeffs=(0.05, 0.0, 0.1), M3=0.58)


def test_centrifugal_term_pushes_a_spinning_arm_out():
    # Frictionless, no wrist load at first: q2dd = 1/2 I1'(q2) q1d^2 / M2; after that the
    # total angular momentum about joint 1 (arm + hand) is conserved.
    params = PlantParams(friction=NO_FRICTION)
    plant = ArmPlant(params, FAR)
    plant.reset((0.0, 0.8), qd=(2.0, 0.0))
    h = 1.0 / params.step_hz
    plant.advance((0.0, 0.0), h)
    c = params.arm_I1_coeffs()
    di1 = c[1] + 2 * c[2] * 0.8
    assert plant.state.q2d / h == pytest.approx(0.5 * di1 * 4.0 / params.M2, rel=1e-9)

    def ang_mom(s):
        return params.arm_I1(s.q2) * s.q1d + params.M3 * (s.hand_x * s.hand_vy - s.hand_y * s.hand_vx)

    l0 = ang_mom(plant.state)
    plant.advance((0.0, 0.0), 0.5)
    s = plant.state
    assert ang_mom(s) == pytest.approx(l0, rel=1e-4)
    assert params.arm_I1(s.q2) * s.q1d < 0.99 * params.arm_I1(0.8) * 2.0   # the hand took its share
    assert s.q2 > 0.8


# ----------------------------------------------------------------------- energy
def test_energy_drift_below_1_percent_over_10_s():
    plant = ArmPlant(PlantParams(friction=NO_FRICTION), FAR)
    plant.reset((0.3, 0.7), qd=(0.4, -0.05), hand_offset_H=(1e-5, -2e-5))
    e0 = plant.energy()
    worst = 0.0
    for _ in range(100):
        plant.advance((0.0, 0.0), 0.1)
        worst = max(worst, abs(plant.energy() - e0) / e0)
    assert plant.time == pytest.approx(10.0)
    assert worst < 0.01


# ----------------------------------------------------------------------- stick-slip
@settings(max_examples=40, deadline=None)
@given(st.floats(-0.999, 0.999), st.floats(-0.999, 0.999))
def test_force_below_static_friction_never_moves(a1, a2):
    fr = FrictionParams()
    plant = ArmPlant(PlantParams(), FAR)
    plant.reset((0.2, 0.6))
    plant.advance((a1 * fr.tau_s[0], a2 * fr.tau_s[1]), 0.05)
    s = plant.state
    assert (s.q1, s.q2, s.q1d, s.q2d) == (0.2, 0.6, 0.0, 0.0)
    assert s.stuck1 and s.stuck2


@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_force_above_static_friction_breaks_away_then_stops(joint, sign):
    fr = FrictionParams()
    plant = ArmPlant(PlantParams(), FAR)
    plant.reset((0.2, 0.6))
    tau = [0.0, 0.0]
    tau[joint] = sign * 1.05 * fr.tau_s[joint]
    plant.advance(tuple(tau), 0.05)
    s = plant.state
    q, qd = (s.q1, s.q1d) if joint == 0 else (s.q2, s.q2d)
    q0 = 0.2 if joint == 0 else 0.6
    assert sign * (q - q0) > 0 and sign * qd > 0
    assert not (s.stuck1 if joint == 0 else s.stuck2)
    # Let go: Coulomb friction brings it to an exact stop, and it stays there.
    plant.advance((0.0, 0.0), 0.3)
    s = plant.state
    assert (s.q1d, s.q2d) == (0.0, 0.0) and s.stuck1 and s.stuck2
    frozen = (s.q1, s.q2)
    plant.advance((0.0, 0.0), 0.1)
    assert (plant.state.q1, plant.state.q2) == frozen


def test_sliding_between_coulomb_and_static_keeps_sliding():
    # tau_c < tau < tau_s: a stuck joint holds, a joint already sliding keeps going.
    fr = FrictionParams()
    tau2 = 0.5 * (fr.tau_c[1] + fr.tau_s[1])
    plant = ArmPlant(PlantParams(), FAR)
    plant.reset((0.2, 0.6))
    plant.advance((0.0, tau2), 0.1)
    assert plant.state.q2d == 0.0
    plant.reset((0.2, 0.6), qd=(0.0, 0.01))
    plant.advance((0.0, tau2), 0.1)
    assert plant.state.q2d > 0.01


def test_breakaway_slides_with_the_static_level_inside_the_band_then_coulomb():
    # Eq (11): for small qdot the friction is min(tau_s, |tau|) = tau_s once tau exceeds it;
    # outside the band the Coulomb level tau_c.
    fr = FrictionParams()
    params = PlantParams()
    plant = ArmPlant(params, FAR)
    plant.reset((0.2, 0.6))
    h = 1.0 / params.step_hz
    plant.advance((0.0, -6.0), h)
    assert plant.state.q2d == pytest.approx(h * (-6.0 + fr.tau_s[1]) / params.M2, rel=1e-12)
    plant.reset((0.2, 0.6))
    plant.advance((7.0, 0.0), h)
    assert plant.state.q1d == pytest.approx(h * (7.0 - fr.tau_s[0]) / params.arm_I1(0.6), rel=1e-12)
    plant.reset((0.2, 0.6), qd=(0.0, -2e-3))     # outside the band: Coulomb
    plant.advance((0.0, -6.0), h)
    assert plant.state.q2d == pytest.approx(-2e-3 + h * (-6.0 + fr.tau_c[1]) / params.M2, rel=1e-12)


def test_velocity_crossing_zero_stops_the_joint_exactly():
    # No stick band: only the zero-crossing rule can stop the joint (no chatter about 0).
    params = PlantParams(friction=FrictionParams(stick_band=0.0))
    plant = ArmPlant(params, FAR)
    plant.reset((0.2, 0.6), qd=(0.0, 0.05))
    plant.advance((0.0, 0.0), 0.2)               # Coulomb stops it after ~0.1 s
    s = plant.state
    assert s.q2d == 0.0 and s.stuck2
    assert s.q2 == pytest.approx(0.6 + 0.05 ** 2 / (2 * 3.5 / params.M2), rel=0.02)


def test_slow_joint_inside_the_band_is_brought_to_rest_by_bounded_friction():
    # No impulsive stop: inside the band the friction is tau_s, so a joint at 0.5 mm/s pushed
    # on by 1 N decelerates at (tau_s - 1 N) / M2 and comes to rest after v M2 / (tau_s - 1 N).
    params = PlantParams()
    fr = params.friction
    plant = ArmPlant(params, FAR)
    v0 = 5e-4
    plant.reset((0.2, 0.6), qd=(0.0, v0))        # 0.5 mm/s < the 1 mm/s band
    h = 1.0 / params.step_hz
    plant.advance((0.0, 1.0), h)
    assert plant.state.q2d == pytest.approx(v0 - h * (fr.tau_s[1] - 1.0) / params.M2, rel=1e-12)
    t_stop = v0 * params.M2 / (fr.tau_s[1] - 1.0)
    n = 1
    while not plant.state.stuck2:
        plant.advance((0.0, 1.0), h)
        n += 1
    assert n * h == pytest.approx(t_stop, rel=0.05)   # (the hand, riding on the wrist spring, pulls a little)
    assert plant.state.q2d == 0.0
    plant.advance((0.0, 1.0), 0.05)              # and it stays at rest
    assert plant.state.q2d == 0.0 and plant.state.stuck2
    plant.reset((0.2, 0.6), qd=(0.0, 2e-3))      # outside the band: Coulomb deceleration only
    plant.advance((0.0, 1.0), h)
    assert plant.state.q2d == pytest.approx(2e-3 - h * (fr.tau_c[1] - 1.0) / params.M2, rel=1e-12)


def _net_forces(params: PlantParams, s, tau) -> tuple[float, float]:
    """The net generalized forces without friction at state s (eqs 5-6, the kernel's order)."""
    l, kw = params.geometry.link_offset, params.Kw
    c, sn = math.cos(s.q1), math.sin(s.q1)
    fx = kw * (s.hand_x - (s.q2 * c + l * sn))
    fy = kw * (s.hand_y - (s.q2 * sn - l * c))
    a = params.arm_I1_coeffs()
    di1 = a[1] + 2 * a[2] * s.q2
    f1 = tau[0] + (l * c - s.q2 * sn) * fx + (s.q2 * c + l * sn) * fy - di1 * s.q1d * s.q2d
    f2 = tau[1] + c * fx + sn * fy + 0.5 * di1 * s.q1d ** 2
    return f1, f2


def _check_friction_step(params: PlantParams, plant: ArmPlant, tau) -> tuple[float, float]:
    """Advance one integration step; assert the friction it applied is within its level; return it."""
    fr = params.friction
    h = 1.0 / params.step_hz
    s0 = plant.state
    f = _net_forces(params, s0, tau)
    plant.advance(tau, h)
    s1 = plant.state
    out = []
    for i, (v0, v1, m) in enumerate(((s0.q1d, s1.q1d, params.arm_I1(s0.q2)), (s0.q2d, s1.q2d, params.M2))):
        implied = m * (v1 - v0) / h - f[i]
        band = fr.stick_band / math.hypot(s0.q2, params.geometry.link_offset) if i == 0 else fr.stick_band
        coulomb = abs(v0) >= band and v0 * v1 > 0.0     # outside the band all step long
        level = fr.tau_c[i] if coulomb else fr.tau_s[i]
        assert abs(implied) <= level * (1 + 1e-9) + 1e-9, (i, v0, v1, f[i], implied, level)
        out.append(implied)
    return out[0], out[1]


@settings(max_examples=200, deadline=None)
@given(st.floats(-3e-3, 3e-3), st.floats(-3e-3, 3e-3), st.floats(-12.0, 12.0), st.floats(-10.0, 10.0),
       st.floats(-3e-5, 3e-5), st.floats(-3e-5, 3e-5), st.booleans())
def test_friction_never_exceeds_its_level_in_any_step(v1, v2, t1, t2, w1, w2, zero):
    params = PlantParams()
    plant = ArmPlant(params, FAR)
    plant.reset((0.3, 0.6), qd=(0.0, 0.0) if zero else (v1, v2), hand_offset_H=(w1, w2))
    for _ in range(3):
        _check_friction_step(params, plant, (t1, t2))


def test_friction_within_its_level_through_a_contact_transient():
    # Pushed into the surface and let go: sliding, stopping, the wrist ringing, sticking.
    params = PlantParams()
    plant = ArmPlant(params)
    tau = plant.place_touching(0.45, preload=2.0)
    worst = [0.0, 0.0]
    stops = 0
    for k in range(4800):                                  # 0.1 s at 48 kHz
        push = (tau[0] - 7.0, tau[1] + 9.0) if k < 1200 else tau
        was = plant.state.stuck2
        b = _check_friction_step(params, plant, push)
        worst = [max(worst[0], abs(b[0])), max(worst[1], abs(b[1]))]
        stops += plant.state.stuck2 and not was
    assert stops >= 1 and worst[1] > params.friction.tau_c[1]   # it slid, and stuck again


def test_bounded_band_sliding_reads_eq11_literally():
    # band_sliding = "bounded": a joint sliding inside the band feels min(tau_s, |tau|), so with
    # nothing applied it coasts; the default ("static") brings it to rest against tau_s.
    h = 1.0 / 48000
    for mode, coasts in (("static", False), ("bounded", True)):
        params = PlantParams(friction=FrictionParams(band_sliding=mode))
        plant = ArmPlant(params, FAR)
        plant.reset((0.2, 0.6), qd=(0.0, 5e-4))
        for _ in range(480):                    # 10 ms
            _check_friction_step(params, plant, (0.0, 0.0))
        assert (plant.state.q2d == pytest.approx(5e-4, rel=1e-3)) == coasts
        assert (plant.state.q2d == 0.0) != coasts
    plant = ArmPlant(PlantParams(friction=FrictionParams(band_sliding="bounded")), FAR)
    plant.reset((0.2, 0.6), qd=(0.0, 5e-4))
    plant.advance((0.0, -1.0), h)                 # against the motion: friction |tau| adds to it
    assert plant.state.q2d == pytest.approx(5e-4 - h * 2.0 / PlantParams().M2, rel=1e-9)
    with pytest.raises(ValueError, match="band_sliding"):
        FrictionParams(band_sliding="literal")


def test_actuator_reading_holds_the_wrist_load_at_rest():
    # stick_force = "actuator": the paper's |tau| as the actuator torque alone.  A stuck joint
    # with its actuator below tau_s holds a wrist load beyond tau_s; the net reading lets go.
    for reading, moves in (("net", True), ("actuator", False)):
        params = PlantParams(friction=FrictionParams(stick_force=reading))
        plant = ArmPlant(params, FAR)
        plant.reset((0.0, 0.6), hand_offset_H=(1e-5, 0.0))     # the wrist pulls joint 2 with 8 N
        plant.advance((0.0, 0.0), 1.0 / params.step_hz)
        assert (plant.state.q2d != 0.0) == moves
    with pytest.raises(ValueError, match="stick_force"):
        FrictionParams(stick_force="both")


# ----------------------------------------------------------------------- convergence
def _trajectory(step_hz: int) -> np.ndarray:
    plant = ArmPlant(PlantParams(friction=NO_FRICTION, step_hz=step_hz), SurfaceScenario(offset=0.80))
    plant.reset((0.1, 0.75), qd=(0.3, 0.4), hand_offset_H=(2e-5, 1e-5))
    plant.advance((2.0, 5.0), 0.05)            # hand reaches the surface at x = 0.80 m on the way
    s = plant.state
    return np.array([s.q1, s.q2, s.hand_x, s.hand_y])


def test_halving_the_step_converges_at_first_order_or_better():
    ref = _trajectory(384000)
    errs = [np.max(np.abs(_trajectory(hz) - ref)) for hz in (12000, 24000, 48000)]
    assert errs[0] > 0.0
    assert errs[1] < 0.7 * errs[0]
    assert errs[2] < 0.7 * errs[1]


# ----------------------------------------------------------------------- API
def test_time_counts_whole_steps():
    plant = ArmPlant()
    for _ in range(3):
        plant.advance((0.0, 0.0), 1 / 60)
    for _ in range(5):
        plant.advance((0.0, 0.0), 1 / 80)
    assert plant.time == pytest.approx(3 / 60 + 5 / 80, abs=1e-15)
    plant.advance((0.0, 0.0), 0.0)
    plant.reset((0.1, 0.5))
    assert plant.time == 0.0


@pytest.mark.parametrize("tau, duration, match", [
    ((0.0, 0.0), 1e-5, "whole number"),
    ((0.0, 0.0), -0.01, "duration"),
    ((0.0, 0.0), float("nan"), "duration"),
    ((0.0,), 0.01, "tau"),
    ((0.0, float("inf")), 0.01, "tau"),
    ("ab", 0.01, "tau"),
])
def test_advance_rejects_bad_arguments(tau, duration, match):
    with pytest.raises(ValueError, match=match):
        ArmPlant().advance(tau, duration)


@pytest.mark.parametrize("kwargs, match", [
    (dict(q=(0.0,)), "q:"),
    (dict(q=(0.0, float("nan"))), "q:"),
    (dict(q=(0.0, 0.5), qd=(1.0, 2.0, 3.0)), "qd"),
    (dict(q=(0.0, 0.5), hand_offset_H=None), "hand_offset_H"),
])
def test_reset_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArmPlant().reset(**kwargs)


def test_reset_places_hand_and_stuck_flags():
    plant = ArmPlant()
    plant.reset((0.3, 0.5), qd=(0.0, 0.2), hand_offset_H=(1e-4, 0.0))
    s = plant.state
    lx, ly = hand_position(0.3, 0.5, 0.153)
    assert (s.hand_x - lx, s.hand_y - ly) == pytest.approx((1e-4 * math.cos(0.3), 1e-4 * math.sin(0.3)))
    assert s.stuck1 and not s.stuck2
    assert plant.outputs().wrist_force_Hx == pytest.approx(-8e5 * 1e-4)


@pytest.mark.parametrize("kwargs, match", [
    (dict(step_hz=0), "step_hz"),
    (dict(step_hz=48000.0), "step_hz"),
    (dict(M3=-1.0), "M3"),
    (dict(Kr=float("nan")), "Kr"),
    (dict(I1_coeffs=(1.0, 2.0)), "I1_coeffs"),
    (dict(I1_coeffs=(0.1, -5.0, 1.0)), "I1_coeffs"),
])
def test_plant_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlantParams(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(tau_s=(1.0, 1.0)), "tau_s"),
    (dict(tau_c=(1.0,)), "tau_c"),
    (dict(viscous=(-1.0, 0.0)), "viscous"),
    (dict(stick_band=-1.0), "stick_band"),
])
def test_friction_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FrictionParams(**kwargs)


def test_params_are_frozen_and_overridable():
    p = PlantParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.Kw = 1.0  # type: ignore[misc]
    q = dataclasses.replace(p, Kr=1e6, friction=FrictionParams(viscous=(0.1, 1.0)))
    assert q.Kr == 1e6 and q.friction.viscous == (0.1, 1.0)


def test_viscous_friction_slows_a_sliding_joint():
    base = FrictionParams(tau_c=(0.0, 0.0), tau_s=(0.0, 0.0))
    v = []
    for b in (0.0, 20.0):
        plant = ArmPlant(PlantParams(friction=dataclasses.replace(base, viscous=(0.0, b))), FAR)
        plant.reset((0.0, 0.6), qd=(0.0, 0.1))
        plant.advance((0.0, 0.0), 0.1)
        v.append(plant.state.q2d)
    assert v[0] == pytest.approx(0.1, rel=1e-2)
    assert v[1] == pytest.approx(0.1 * math.exp(-20.0 / 7.26 * 0.1), rel=0.05)  # M2 + M3 rides along


# ----------------------------------------------------------------------- pure-Python fallback
_SCRIPT = """
import json
from hybrid_hil.sim_node.plant import ArmPlant
from hybrid_hil.sim_node.surface import SurfaceScenario
p = ArmPlant(surface=SurfaceScenario(kind="ramp", ramp_start=0.0, ramp_end=0.01, ramp_velocity=0.05))
tau = p.place_touching(0.40, preload=3.0)
p.advance((tau[0] + 6.5, tau[1] + 8.0), 0.02)
print(json.dumps([list(p.state), p.energy()]))
"""


def test_numba_and_pure_python_agree():
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, cwd=root, capture_output=True,
                       text=True, timeout=120, check=True)
    py_state, py_energy = json.loads(r.stdout)
    p = ArmPlant(surface=SurfaceScenario(kind="ramp", ramp_start=0.0, ramp_end=0.01, ramp_velocity=0.05))
    tau = p.place_touching(0.40, preload=3.0)
    p.advance((tau[0] + 6.5, tau[1] + 8.0), 0.02)
    s = list(p.state)
    assert s[8:] == py_state[8:]
    assert s[:8] == pytest.approx(py_state[:8], rel=1e-9, abs=1e-12)
    assert p.energy() == pytest.approx(py_energy, rel=1e-9)
    assert s[3] != 0.0   # the run did something


# ----------------------------------------------------------------------- encoders
def test_encoder_quantization():
    assert quantize(0.1234567, 0.6543214) == pytest.approx((0.12346, 0.654321), abs=1e-15)
    q1, q2 = quantize(-0.3, 0.7, EncoderParams(resolution=(0.25, 0.5)))
    assert (q1, q2) == (-0.25, 0.5)
    with pytest.raises(ValueError, match="resolution"):
        EncoderParams(resolution=(1e-5, 0.0))
    with pytest.raises(ValueError, match="resolution"):
        EncoderParams(resolution=(1e-5,))
