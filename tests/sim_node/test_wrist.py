"""The simulated Maltese-cross wrist (sim_node/wrist.py)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybrid_hil.sim_node.config import SimConfig
from hybrid_hil.sim_node.plant import PlantParams
from hybrid_hil.sim_node.wrist import (AXES, SPARSITY, WristParams, WristSensor, hand_wrench, load_share,
                            nominal_sensitivity)

# Craig, Introduction to Robotics: which gauges (1-based) each axis is computed from.
CRAIG = {"Fx": (3, 7), "Fy": (1, 5), "Fz": (2, 4, 6, 8), "Mx": (4, 8), "My": (2, 6), "Mz": (1, 3, 5, 7)}
FS = np.array(WristParams().full_scale)
QUIET = dict(noise_rms=0.0)


def test_nominal_pseudo_inverse_has_craigs_sparse_pattern():
    c = np.linalg.pinv(nominal_sensitivity())
    big = np.abs(c).max()
    for row, axis in enumerate(AXES):
        used = {j + 1 for j in range(8) if abs(c[row, j]) > 1e-9 * big}
        assert used == set(CRAIG[axis]), axis
        # gauges of one axis contribute with equal weight (symmetry of the cross)
        mags = np.abs(c[row, [g - 1 for g in CRAIG[axis]]])
        np.testing.assert_allclose(mags, mags[0], rtol=1e-12)
    assert np.array_equal(SPARSITY, np.abs(c) > 1e-9 * big)


def test_load_share_carries_the_wrench():
    # The web loads add back up to the applied wrench (statics of the hub).
    r = 0.04
    a = load_share(r)
    rng = np.random.default_rng(3)
    for _ in range(5):
        w = rng.normal(size=6)
        f = a @ w
        fx = fy = fz = mx = my = mz = 0.0
        for i in range(4):
            ux, uy = [(1, 0), (0, 1), (-1, 0), (0, -1)][i]
            tx, ty = -uy, ux
            ft, fzi = f[2 * i], f[2 * i + 1]
            fx += ft * tx
            fy += ft * ty
            fz += fzi
            mz += r * ft
            mx += r * uy * fzi
            my -= r * ux * fzi
        np.testing.assert_allclose([fx, fy, fz, mx, my, mz], w, atol=1e-12)


def test_full_scale_uses_about_70_percent_of_the_range():
    p = WristParams()
    s = WristSensor(p)
    worst = np.abs(s.true_sensitivity()) @ FS + np.abs(s.true_bias() - p.midscale)
    assert np.all(worst > 0.6 * p.midscale) and np.all(worst < 0.8 * p.midscale)
    # nominal design: exactly range_use at the worst gauge of each bending plane
    nom = np.abs(nominal_sensitivity(p)) @ FS + p.bias_range
    assert nom[0::2].max() == pytest.approx(0.7 * p.midscale)
    assert nom[1::2].max() == pytest.approx(0.7 * p.midscale)
    # every corner of the full-scale box stays off the ADC limits
    rng = np.random.default_rng(0)
    for _ in range(200):
        g = s.counts(rng.choice([-1.0, 1.0], 6) * FS)
        assert g.min() > 0 and g.max() < p.counts_max


def test_counts_quantized_and_rounded_to_nearest():
    p = WristParams(**QUIET)
    s = WristSensor(p)
    rng = np.random.default_rng(1)
    for _ in range(50):
        w = rng.uniform(-0.5, 0.5, 6) * FS
        g = s.counts(w)
        assert g.dtype.kind == "i" and g.shape == (8,)
        exact = s.true_no_load_counts() + s.true_sensitivity() @ w
        assert np.all(np.abs(g - exact) <= 0.5 + 1e-9)
    # a force sweep finer than one count moves the count in unit steps only
    fx = np.linspace(0.0, 2.0, 400)
    g2 = np.array([s.counts([f, 0, 0, 0, 0, 0])[2] for f in fx])
    steps = np.diff(g2)
    assert set(np.unique(steps)) <= {-1, 0, 1} and np.count_nonzero(steps) >= 8


@pytest.mark.parametrize("bits", [12, 10])
def test_saturation_at_adc_limits(bits):
    p = WristParams(adc_bits=bits, crosstalk=0.0, **QUIET)    # no cross-talk: gauge 1 stays put
    s = WristSensor(p)
    hi = 2 ** bits - 1
    g = s.counts([1e5, 1e5, 1e5, 1e4, 1e4, 1e4])
    assert g.max() == hi and g.min() == 0          # both rails hit, nothing beyond
    gp = s.counts_from_planar(-1e6, 0.0)
    assert max(gp) == hi and min(gp) == 0
    assert gp[2] == hi and gp[6] == 0               # Fx gauges 3, 7 rail opposite ways
    assert gp[0] == s.counts_from_planar(0.0, 0.0)[0]   # Fy gauge untouched


def test_adc_bits_limited_by_the_bus_frame():
    with pytest.raises(ValueError, match="^adc_bits"):
        WristParams(adc_bits=13)
    with pytest.raises(ValueError, match="^noise_rms"):
        WristParams(noise_rms=-1.0)
    with pytest.raises(ValueError, match="^full_scale"):
        WristParams(full_scale=(1.0, 2.0))
    with pytest.raises(ValueError, match="^bias_range"):
        WristParams(bias_range=2000.0)


def test_seeded_determinism_and_reseed():
    a, b = WristSensor(WristParams(seed=7)), WristSensor(WristParams(seed=7))
    c = WristSensor(WristParams(seed=8))
    assert np.array_equal(a.true_sensitivity(), b.true_sensitivity())
    assert np.array_equal(a.true_bias(), b.true_bias())
    assert not np.allclose(a.true_sensitivity(), c.true_sensitivity())
    w = [10.0, -20.0, 5.0, 1.0, -0.5, 0.3]
    seq_a = [a.counts(w) for _ in range(600)]       # crosses a noise-block refill
    seq_b = [b.counts(w) for _ in range(600)]
    assert all(np.array_equal(x, y) for x, y in zip(seq_a, seq_b))
    assert len({tuple(x) for x in seq_a}) > 10       # the noise is there
    a.reseed(7)
    assert all(np.array_equal(a.counts(w), x) for x in seq_a[:50])
    a.reseed(99)
    assert not all(np.array_equal(a.counts(w), x) for x in seq_a[:50])


@settings(max_examples=40, deadline=None)
@given(st.floats(-150, 150), st.floats(-150, 150), st.integers(0, 2 ** 31))
def test_planar_path_matches_full_path(fx, fy, seed):
    p = WristParams(seed=seed)
    a, b = WristSensor(p), WristSensor(p)
    for _ in range(3):
        full = a.counts([fx, fy, 0, 0, 0, 0])
        fast = b.counts_from_planar(fx, fy)
        assert isinstance(fast, tuple) and all(isinstance(v, int) for v in fast)
        assert tuple(int(v) for v in full) == fast


def test_noise_level():
    s = WristSensor(WristParams())
    g = s.samples(np.zeros(6), 4000).astype(float)
    std = g.std(axis=0)
    assert np.all(np.abs(std - np.sqrt(1.5 ** 2 + 1 / 12)) < 0.15)   # Gaussian + quantization
    q = WristSensor(WristParams(**QUIET)).samples(np.zeros(6), 20)
    assert np.all(q == q[0])


def test_stuck_gauge():
    p = WristParams(seed=3)
    s, ref = WristSensor(p), WristSensor(p)
    s.stuck(2, 1000)
    w = [40.0, -30.0, 0, 0, 0, 0]
    g, r = s.counts(w), ref.counts(w)
    assert g[2] == 1000 and r[2] != 1000
    assert np.array_equal(np.delete(g, 2), np.delete(r, 2))
    gp, rp = s.counts_from_planar(40.0, -30.0), ref.counts_from_planar(40.0, -30.0)
    assert gp[2] == 1000 and gp[:2] + gp[3:] == rp[:2] + rp[3:]
    s.stuck(2, None)
    assert np.array_equal(s.counts(w), ref.counts(w))
    for bad in [(8, 5), (-1, 5), (0, 5000), (0, -1), (0, 2.5)]:
        with pytest.raises(ValueError, match="^stuck"):
            s.stuck(*bad)


def test_true_matrices():
    s = WristSensor(WristParams())
    c, sen = s.true_calibration(), s.true_sensitivity()
    np.testing.assert_allclose(c @ sen, np.eye(6), atol=1e-12)
    nom = nominal_sensitivity()
    rel = np.linalg.norm(sen - nom) / np.linalg.norm(nom)
    assert 0.005 < rel < 0.06                       # gain error + cross-talk, a few %
    assert np.all(np.abs(s.true_bias() - 2048) <= 50)
    ideal = WristSensor(WristParams(crosstalk=0.0, gain_error=0.0, bias_range=0.0))
    np.testing.assert_array_equal(ideal.true_sensitivity(), nominal_sensitivity(ideal.params))
    np.testing.assert_array_equal(ideal.true_bias(), np.full(8, 2048.0))


def test_hand_weight_is_a_constant_sensed_wrench():
    p = WristParams(**QUIET)
    s = WristSensor(p)
    m, g = PlantParams().M3, p.gravity        # one hand: the plant's M3 unless given
    rx, ry, _ = p.hand_com
    # gravity along -z: the wrist holds the hand up, Fz = +m g; the CoM offset gives Mx, My
    np.testing.assert_allclose(s.hand_wrench(), [0, 0, m * g, ry * m * g, -rx * m * g, 0], atol=1e-12)
    read = s.true_calibration() @ (s.counts(np.zeros(6)) - s.true_bias())
    np.testing.assert_allclose(read, s.hand_wrench(), atol=0.5)
    assert read[2] == pytest.approx(m * g, abs=0.5)
    off = WristSensor(WristParams(hand_weight=False, **QUIET))
    assert np.array_equal(hand_wrench(off.params), np.zeros(6))
    np.testing.assert_allclose(off.true_no_load_counts(), off.true_bias())


def test_the_rig_weighs_the_plants_hand():
    # One value of the hand mass: the rig's wrist takes the plant's M3, overrides included.
    assert SimConfig().wrist.hand_mass == PlantParams().M3 == 0.58
    sim = SimConfig(plant=PlantParams(M3=0.7))
    assert sim.wrist.hand_mass == 0.7
    assert WristSensor(sim.wrist).hand_wrench()[2] == pytest.approx(0.7 * 9.81)
    assert SimConfig(wrist=WristParams(hand_mass=0.4)).wrist.hand_mass == 0.4
