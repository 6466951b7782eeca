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
    c = drive(st, 2.5 * st.k0, fresh=True)
    expect = 1.2 / 2.5
    assert st.scale == pytest.approx(expect, rel=0.05)
    assert c.kfp == pytest.approx([3.0 * st.scale, 3.0 * st.scale])
    assert law.kfp == [3.0, 3.0]                    # the law's own gains untouched
    c = drive(st, 0.5 * st.k0, fresh=True)
    assert st.scale == 1.0 and c.kfp == [3.0, 3.0]
    c = drive(st, 10.0 * st.k0, fresh=True)                     # clamped at max_ratio, scale at min_scale
    assert st.k[0] == pytest.approx(4.0 * st.k0)
    assert st.scale == pytest.approx(max(0.3, 1.2 / 4.0))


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
