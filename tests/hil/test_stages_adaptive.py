"""The adaptive stages (hil/control/stages_adaptive.py): the online contact-stiffness estimate and
the Kfp schedule on it, alone on plain numbers, and in closed loop on a surface the model does not know."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from hybrid_hil.hil.control import ControllerParams, ForceGains, HybridController, PositionGains, make_controller
from hybrid_hil.hil.control.stages_adaptive import StiffnessParams

RATE = 1000.0


def law_with(**stiffness) -> HybridController:
    p = ControllerParams(rate_hz=RATE, position=PositionGains(kp=(100.0, 200.0), ki=(0.0, 0.0), kd=(0.0, 0.0)),
                         force=ForceGains(kp=(3.0, 3.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)),
                         stages={"stiffness": stiffness})
    return HybridController(p)


def cycle(f, x, v_s=None, kfp=(3.0, 3.0)):
    return SimpleNamespace(f_c=[f, 0.0], x_c=[x, 0.3], v_s=v_s, kfp=list(kfp))


def drive(st, k_true, seconds=2.0, v_s=None, f0=10.0, amp=10e-6, hz=3.0, x_noise=0.0, f_noise=0.0, seed=0,
          fresh=False):
    """The hand along S moved by a slow sinusoid against a surface of stiffness k_true (F = f0 + k dx);
    ``fresh``: the stage re-seeded from the first sample first (as the law's reset does)."""
    rng = np.random.default_rng(seed)
    if fresh:
        st.reset(cycle(f0, 0.7))
    c = None
    for k in range(int(seconds * RATE)):
        dx = amp * math.sin(2.0 * math.pi * hz * k / RATE)
        x = 0.7 + dx + x_noise * rng.standard_normal()
        f = f0 + k_true * dx + f_noise * rng.standard_normal()
        c = cycle(f, x, v_s)
        st.schedule(c)
    return c


@pytest.mark.parametrize("k_true", [2.18e5, 4.24e5, 6.32e5])
def test_estimate_converges_to_the_contact_stiffness_with_a_quantized_encoder_and_a_noisy_gauge(k_true):
    st = law_with(exponent=0.0).stages["stiffness"]
    assert st.k[0] == pytest.approx(st.k0)          # the prior: the model's Kw Kr / (Kw + Kr)
    drive(st, k_true, x_noise=0.3e-6, f_noise=0.17, fresh=True)
    assert st.excited[0]
    assert st.k[0] == pytest.approx(k_true, rel=0.08)
    assert st.k[1] == st.k0 and not st.excited[1]    # a position DOF keeps the prior


def test_estimate_is_frozen_while_the_surface_moves_and_out_of_contact():
    st = law_with(exponent=0.0).stages["stiffness"]
    drive(st, 6.0e5, v_s=[0.0065, 0.0], fresh=True)  # Fig 8's table: dF = K (dx - dx_s) does not give K
    assert st.k[0] == st.k0 and not st.excited[0]
    drive(st, 6.0e5, f0=0.0, amp=1e-7)              # no force: not in contact
    assert st.k[0] == st.k0 and not st.excited[0]
    drive(st, 6.0e5)                                # still surface: it learns
    assert st.k[0] == pytest.approx(6.0e5, rel=0.05)
    k_learnt = st.k[0]
    drive(st, 2.0e5, v_s=[-0.01, 0.0])              # the surface moves again: the estimate holds
    assert st.k[0] == k_learnt


def test_without_motion_along_s_the_estimate_stays_at_the_prior():
    st = law_with(exponent=0.0).stages["stiffness"]
    drive(st, 6.0e5, amp=0.2e-6, f_noise=0.17, fresh=True)   # below min_motion (1.5 um RMS band-passed)
    assert st.k[0] == st.k0 and not st.excited[0]


def test_kfp_is_scaled_down_on_a_stiffer_surface_and_never_raised_on_a_softer_one():
    law = law_with(deadband=0.2, exponent=1.0, min_scale=0.3)
    st = law.stages["stiffness"]
    c = drive(st, 1.6 * st.k0, fresh=True)
    expect = 1.2 / 1.6
    assert st.scale == pytest.approx(expect, rel=0.05)
    assert c.kfp == pytest.approx([3.0 * st.scale, 3.0 * st.scale])
    assert law.kfp == [3.0, 3.0]                    # the law's own gains untouched
    c = drive(st, 0.5 * st.k0, fresh=True)
    assert st.scale == 1.0 and c.kfp == [3.0, 3.0]
    c = drive(st, 10.0 * st.k0, fresh=True)         # clamped at the wrist's Kw: no series stiffness is above it
    assert st.k[0] == pytest.approx(law.params.model.wrist_stiffness)
    assert st.scale == pytest.approx(max(0.3, 1.2 * st.k0 / law.params.model.wrist_stiffness))


def test_reset_returns_to_the_prior():
    st = law_with().stages["stiffness"]
    drive(st, 6.0e5, fresh=True)
    assert st.excited[0] and st.scale < 1.0
    st.reset(SimpleNamespace(f_c=[5.0, 0.0], x_c=[0.7, 0.3]))
    assert st.k == [st.k0, st.k0] and st.excited == [False, False] and st.scale == 1.0


@pytest.mark.parametrize("kw, field", [({"highpass_hz": 0.0}, "highpass_hz"), ({"lowpass_hz": 0.4}, "lowpass_hz"),
                                       ({"min_ratio": 1.5}, "max_ratio"), ({"max_ratio": 0.9}, "max_ratio"),
                                       ({"min_scale": 1.5}, "min_scale"), ({"exponent": -1.0}, "exponent"),
                                       ({"memory_s": float("nan")}, "memory_s")])
def test_params_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        StiffnessParams(**kw)


def test_in_the_default_preset_at_1khz_only():
    assert "stiffness" in make_controller("default", rate_hz=1000.0).stages
    assert "stiffness" not in make_controller("default", rate_hz=120.0).stages
    assert "stiffness" not in make_controller("paper").stages


def test_closed_loop_estimate_finds_a_surface_the_model_does_not_know(monkeypatch):
    """Kr = 3e6 (the model says 9e5): over the 5 N step of Fig 7 the estimate lands on Kw Kr / (Kw + Kr)."""
    from dataclasses import replace

    from hybrid_hil.hil import offline
    from hybrid_hil.sim_node.plant import PlantParams
    made = []

    class Keep(HybridController):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

    monkeypatch.setattr(offline, "HybridController", Keep)
    plant = replace(PlantParams(), Kr=3e6)
    run = offline.run_offline("default", offline.experiment("fig7", 5.0), 1000.0, plant_params=plant,
                              force_noise=offline.STACK_FORCE_NOISE, seed=0)
    st = made[-1].stages["stiffness"]
    truth = plant.Kw * plant.Kr / (plant.Kw + plant.Kr)
    assert made[-1].params.model.surface_stiffness == 9e5
    assert st.excited[0] and st.k[0] == pytest.approx(truth, rel=0.1)
    assert st.scale < 1.0
    assert run.summary()["contact_lost_s"] == 0.0


# -- damping_adaptive ---------------------------------------------------------------------------

def damping_law(extra=None, **damping) -> HybridController:
    stages = dict(extra or {})
    stages["damping"] = {"kind": "damping_adaptive", "gain": [3000.0, 0.0], "crossover_hz": 10.0, **damping}
    p = ControllerParams(rate_hz=RATE, position=PositionGains(kp=(100.0, 200.0), ki=(0.0, 0.0), kd=(0.0, 0.0)),
                         force=ForceGains(kp=(3.0, 3.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)), stages=stages)
    return HybridController(p)


def dcycle(vel, f):
    return SimpleNamespace(vel=[vel, 0.0], f=[f, 0.0], f_c=[f, 0.0], x_c=[0.7, 0.3], f_ff=[5.0, 0.0], v_s=None)


def test_adaptive_damping_without_an_estimate_and_averaging_is_the_damping_stage():
    ours = damping_law(velocity_average=1).stages["damping"]
    p = ControllerParams(rate_hz=RATE, stages={"damping": {"gain": [3000.0, 0.0], "crossover_hz": 10.0}})
    stock = HybridController(p).stages["damping"]
    rng = np.random.default_rng(1)
    c0 = dcycle(0.0, 5.0)
    ours.reset(c0)
    stock.reset(c0)
    for _ in range(200):
        v, f = 1e-3 * rng.standard_normal(), 5.0 + 0.3 * rng.standard_normal()
        a, b = dcycle(v, f), dcycle(v, f)
        ours.task_force(a)
        stock.task_force(b)
        assert a.f_ff == pytest.approx(b.f_ff, rel=1e-12, abs=1e-12)
        assert a.v_s[0] == pytest.approx(b.v_s[0], rel=1e-12, abs=1e-15)     # along S (the force DOF)


def test_central_difference_takes_out_the_nyquist_chatter_and_passes_a_steady_speed():
    st = damping_law(velocity_average=2, crossover_hz=0.0001).stages["damping"]
    st.reset(dcycle(0.0, 5.0))
    out = []
    for k in range(20):                              # the encoder quantum: +/-1 mm/s, every other sample
        c = dcycle(1e-3 if k % 2 else -1e-3, 5.0)
        st.task_force(c)
        out.append(c.f_ff[0])
    assert out[-1] == pytest.approx(5.0, abs=1e-6) and out[-2] == pytest.approx(5.0, abs=1e-6)
    for _ in range(5):
        c = dcycle(2e-3, 5.0)
        st.task_force(c)
    assert c.f_ff[0] == pytest.approx(5.0 - 3000.0 * 2e-3, rel=1e-3)     # (v_s ~ 0: crossover far below)


def test_averaging_is_scheduled_on_the_stiffness_stage_scale():
    law = damping_law({"stiffness": {"deadband": 0.1, "exponent": 2.0}}, velocity_average=2,
                      average_from_scale=0.6)
    st, est = law.stages["damping"], law.stages["stiffness"]
    assert st._est is est

    def chatter_force(scale):
        est.scale = scale
        st.reset(dcycle(0.0, 5.0))
        for k in range(10):
            c = dcycle(1e-3 if k % 2 else -1e-3, 5.0)
            st.task_force(c)
        return c.f_ff[0] - 5.0

    raw = chatter_force(1.0)                         # a surface like the model's: the raw velocity
    assert abs(raw) > 2.0
    assert chatter_force(0.6) == pytest.approx(0.0, abs=0.05)   # stiff: the average, no chatter
    half = chatter_force(0.8)
    assert abs(half) == pytest.approx(0.5 * abs(raw), rel=0.1)


def test_adaptive_damping_reads_the_estimated_stiffness_for_the_surface_velocity():
    law = damping_law({"stiffness": {}}, velocity_average=1, crossover_hz=0.0)
    st, est = law.stages["damping"], law.stages["stiffness"]
    st.reset(dcycle(0.0, 5.0))
    est.k[0] = 2.0 * est.k0
    c = dcycle(0.0, 5.0 - 2.0 * est.k0 * 1e-3 * 1e-3)    # dF = -K v dt: a surface receding at 1 mm/s
    st.task_force(c)
    assert c.v_s[0] == pytest.approx(1e-3, rel=1e-6)


@pytest.mark.parametrize("kw, field", [({"velocity_average": 0}, "velocity_average"),
                                       ({"velocity_average": 5}, "velocity_average"),
                                       ({"average_from_scale": 1.0}, "average_from_scale"),
                                       ({"gain": (-1.0, 0.0)}, "gain")])
def test_adaptive_damping_params_validation(kw, field):
    from hybrid_hil.hil.control.stages_adaptive import AdaptiveDampingParams
    with pytest.raises(ValueError, match=field):
        AdaptiveDampingParams(**kw)


def test_scheduled_averaging_without_the_stiffness_stage_is_the_raw_velocity():
    """Ablating the estimator leaves the damping at the model's stiffness (scale 1), not always averaged."""
    st = damping_law(velocity_average=2, average_from_scale=0.6).stages["damping"]
    assert st._est is None
    st.reset(dcycle(0.0, 5.0))
    for k in range(10):
        c = dcycle(1e-3 if k % 2 else -1e-3, 5.0)
        st.task_force(c)
    assert abs(c.f_ff[0] - 5.0) > 2.0
    always = damping_law(velocity_average=2).stages["damping"]
    always.reset(dcycle(0.0, 5.0))
    for k in range(10):
        c = dcycle(1e-3 if k % 2 else -1e-3, 5.0)
        always.task_force(c)
    assert abs(c.f_ff[0] - 5.0) < 0.05


def test_the_scalar_path_and_the_general_path_give_the_same_estimate():
    """The one-force-DOF path (installed at bind) against the general per-DOF loop, same signals."""
    from hybrid_hil.hil.control.stages_adaptive import ContactStiffness
    fast = law_with(deadband=0.1, exponent=2.3).stages["stiffness"]
    slow = law_with(deadband=0.1, exponent=2.3).stages["stiffness"]
    assert fast.schedule.__func__ is ContactStiffness._schedule1
    rng = np.random.default_rng(3)
    for st in (fast, slow):
        st.reset(cycle(10.0, 0.7))
    for k in range(3000):
        dx = 10e-6 * math.sin(2.0 * math.pi * 3.0 * k / RATE)
        f = 10.0 + 1.5 * st.k0 * dx + 0.17 * rng.standard_normal()
        vs = [0.002 if 1000 <= k < 1200 else 0.0, 0.0]
        a, b = cycle(f, 0.7 + dx, vs), cycle(f, 0.7 + dx, vs)
        fast.schedule(a)
        ContactStiffness.schedule(slow, b)
        assert fast.k == slow.k and fast.scale == slow.scale and a.kfp == b.kfp
    assert fast.excited[0] and fast.scale < 1.0


@pytest.mark.parametrize("kw", [{"velocity_average": 2, "average_from_scale": 0.6}, {"velocity_average": 2},
                                {"velocity_average": 1, "average_from_scale": 0.6}, {"velocity_average": 1}])
def test_damping_scalar_path_and_general_path_agree(kw):
    from hybrid_hil.hil.control.stages_adaptive import AdaptiveDamping
    laws = [damping_law({"stiffness": {}}, **kw) for _ in range(2)]
    fast, slow = (lw.stages["damping"] for lw in laws)
    assert fast.task_force.__func__ is AdaptiveDamping._task_force1
    rng = np.random.default_rng(5)
    for st in (fast, slow):
        st.reset(dcycle(0.0, 5.0))
    for k in range(400):
        scale = 1.0 if k < 200 else 0.5
        for lw in laws:
            lw.stages["stiffness"].scale = scale
            lw.stages["stiffness"].k[0] = 4e5 if k < 300 else 6e5
        v, f = 1e-3 * rng.standard_normal(), 5.0 + 0.3 * rng.standard_normal()
        a, b = dcycle(v, f), dcycle(v, f)
        fast.task_force(a)
        AdaptiveDamping.task_force(slow, b)
        assert a.f_ff == b.f_ff and a.v_s[0] == b.v_s[0]
