"""The motion_gains stage (hil/control/stages_motion.py): 15b's Kfp, Kfi and 15a's Kpd scheduled on the
surface's motion, alone on plain numbers, with the adaptive damping it scales, and in closed loop on Fig 8."""
from types import SimpleNamespace

import numpy as np
import pytest

from hybrid_hil.hil.control import ControllerParams, ForceGains, HybridController, PositionGains, make_controller
from hybrid_hil.hil.control.stages_motion import MotionGains, MotionGainsParams

RATE = 1000.0


def law_with(extra=None, **motion) -> HybridController:
    stages = {"motion_gains": motion}
    stages.update(extra or {})
    p = ControllerParams(rate_hz=RATE, position=PositionGains(kp=(100.0, 200.0), ki=(0.0, 0.0), kd=(30.0, 40.0)),
                         force=ForceGains(kp=(3.0, 3.0), ki=(200.0, 100.0), tau_max=(1.0, 1.0)), stages=stages)
    return HybridController(p)


def cycle(v_s, kfp=(3.0, 3.0), kfi=(200.0, 100.0)):
    return SimpleNamespace(v_s=v_s, kfp=list(kfp), kfi=list(kfi), qde=[0.1, -0.2], tau_p=[1.0, 2.0])


def test_weight_follows_the_surface_speed_along_the_force_dof_and_releases_over_release_s():
    st = law_with(speed_low=0.002, speed_high=0.004, release_s=0.01).stages["motion_gains"]
    st.reset(cycle(None))
    st.schedule(cycle(None))                    # no surface-velocity estimate: still
    assert st.weight == 0.0
    st.schedule(cycle([0.001, 0.5]))            # the position DOF's entry is not a surface speed
    assert st.weight == 0.0
    st.schedule(cycle([-0.003, 0.0]))           # halfway, either sign
    assert st.weight == pytest.approx(0.5)
    st.schedule(cycle([0.0065, 0.0]))           # Fig 8's table: fully in at once
    assert st.weight == 1.0
    for k in range(5):                          # the surface stops: back over 10 ms
        st.schedule(cycle([0.0, 0.0]))
        assert st.weight == pytest.approx(1.0 - 0.1 * (k + 1))
    for _ in range(10):
        st.schedule(cycle([0.0, 0.0]))
    assert st.weight == 0.0
    st.schedule(cycle([0.01, 0.0]))
    st.reset(cycle(None))
    assert st.weight == 0.0


def test_kfp_is_capped_at_kp_scale_of_the_laws_gain_and_kfi_scaled_while_moving():
    law = law_with(kp_scale=0.5, ki_scale=0.8)
    st = law.stages["motion_gains"]
    st.reset(cycle(None))
    c = cycle([0.0, 0.0])
    st.schedule(c)                              # still: the gains as given
    assert c.kfp == [3.0, 3.0] and c.kfi == [200.0, 100.0]
    c = cycle([0.01, 0.0])
    st.schedule(c)
    assert c.kfp == pytest.approx([1.5, 1.5]) and c.kfi == pytest.approx([160.0, 80.0])
    c = cycle([0.01, 0.0], kfp=(1.2, 2.0))      # an earlier schedule (a stiff surface) already lower: kept
    st.schedule(c)
    assert c.kfp == pytest.approx([1.2, 1.5])
    assert law.kfp == [3.0, 3.0] and law.kfi == [200.0, 100.0]      # the law's own gains untouched


def test_the_position_loops_d_term_is_scaled_while_moving():
    law = law_with(kd_scale=0.25)
    st = law.stages["motion_gains"]
    st.reset(cycle(None))
    c = cycle([0.0, 0.0])
    st.schedule(c)
    st.joint_torque(c)
    assert c.tau_p == [1.0, 2.0]
    c = cycle([0.01, 0.0])
    st.schedule(c)
    st.joint_torque(c)
    # tau_p - (1 - 0.25) Kpd qdot_e
    assert c.tau_p == pytest.approx([1.0 - 0.75 * 30.0 * 0.1, 2.0 + 0.75 * 40.0 * 0.2])


@pytest.mark.parametrize("kw, field", [({"kp_scale": 1.5}, "kp_scale"), ({"ki_scale": -0.1}, "ki_scale"),
                                       ({"kd_scale": 2.0}, "kd_scale"), ({"speed_high": 0.001}, "speed_high"),
                                       ({"release_s": 0.0}, "release_s"), ({"speed_low": float("nan")}, "speed_low")])
def test_params_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        MotionGainsParams(**kw)


def test_in_the_default_preset_at_1khz_only_and_the_damping_reads_it():
    law = make_controller("default", rate_hz=1000.0)
    assert isinstance(law.stages["motion_gains"], MotionGains)
    assert law.stages["damping"]._motion is law.stages["motion_gains"]
    assert "motion_gains" not in make_controller("default", rate_hz=120.0).stages
    assert "motion_gains" not in make_controller("paper").stages


# -- the adaptive damping's motion scale -----------------------------------------------------------

def damping_law(motion=None, stiffness=True, **damping) -> HybridController:
    stages = {}
    if stiffness:
        stages["stiffness"] = {}
    stages["motion_gains"] = dict(motion or {})
    stages["damping"] = {"kind": "damping_adaptive", "gain": [3000.0, 0.0], "crossover_hz": 0.0001, **damping}
    p = ControllerParams(rate_hz=RATE, position=PositionGains(kp=(100.0, 200.0), ki=(0.0, 0.0), kd=(0.0, 0.0)),
                         force=ForceGains(kp=(3.0, 3.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)), stages=stages)
    return HybridController(p)


def dcycle(vel, f):
    return SimpleNamespace(vel=[vel, 0.0], f=[f, 0.0], f_c=[f, 0.0], x_c=[0.7, 0.3], f_ff=[5.0, 0.0], v_s=None)


def damping_force(law, weight, k_ratio=1.0, v=2e-3):
    st, mo = law.stages["damping"], law.stages["motion_gains"]
    st.reset(dcycle(0.0, 5.0))
    if "stiffness" in law.stages:
        est = law.stages["stiffness"]
        est.k[0] = k_ratio * est.k0
    for _ in range(5):
        mo.weight = weight
        c = dcycle(v, 5.0)
        st.task_force(c)
    return c.f_ff[0] - 5.0


def test_damping_is_scaled_by_the_motion_weight_and_on_a_stiffer_surface():
    law = damping_law(velocity_average=1, motion_stage="motion_gains", motion_gain_scale=0.6,
                      motion_stiffness_exponent=1.5)
    still = damping_force(law, 0.0)
    assert still == pytest.approx(-3000.0 * 2e-3, rel=1e-3)             # v_s ~ 0: the crossover far below
    assert damping_force(law, 1.0) == pytest.approx(0.6 * still, rel=1e-9)
    assert damping_force(law, 0.5) == pytest.approx(0.8 * still, rel=1e-9)
    assert damping_force(law, 1.0, k_ratio=0.5) == pytest.approx(0.6 * still, rel=1e-9)   # softer: not scheduled
    assert damping_force(law, 1.0, k_ratio=1.5) == pytest.approx(0.6 * 1.5 ** 1.5 * still, rel=1e-9)
    plain = damping_law(velocity_average=1)                             # no motion_stage: unchanged
    assert damping_force(plain, 1.0) == pytest.approx(still, rel=1e-12)
    assert plain.stages["damping"]._motion is None


@pytest.mark.parametrize("kw", [{"velocity_average": 2, "average_from_scale": 0.6}, {"velocity_average": 1}])
def test_damping_scalar_path_and_general_path_agree_with_the_motion_scale(kw):
    from hybrid_hil.hil.control.stages_adaptive import AdaptiveDamping
    laws = [damping_law(motion_stage="motion_gains", motion_gain_scale=0.65, motion_stiffness_exponent=1.3,
                        crossover_hz=10.0, **kw) for _ in range(2)]
    fast, slow = (lw.stages["damping"] for lw in laws)
    assert fast.task_force.__func__ is AdaptiveDamping._task_force1
    rng = np.random.default_rng(7)
    for st in (fast, slow):
        st.reset(dcycle(0.0, 5.0))
    for k in range(600):
        for lw in laws:
            lw.stages["stiffness"].scale = 1.0 if k < 200 else 0.5
            lw.stages["stiffness"].k[0] = 4e5 if k < 300 else 6e5
            lw.stages["motion_gains"].weight = 0.0 if k < 100 else min(1.0, (k - 100) / 50.0)
        v, f = 1e-3 * rng.standard_normal(), 5.0 + 0.3 * rng.standard_normal()
        a, b = dcycle(v, f), dcycle(v, f)
        fast.task_force(a)
        AdaptiveDamping.task_force(slow, b)
        assert a.f_ff == b.f_ff and a.v_s[0] == b.v_s[0]


# -- closed loop ---------------------------------------------------------------------------------

def _fig8_lost_at_constant_speed(overrides, mass, seed):
    from hybrid_hil.hil.offline import STACK_FORCE_NOISE, experiment, preset_params, run_offline
    from tests.hil.test_robustness import plant_at
    exp = experiment("fig8")
    run = run_offline(preset_params("default", overrides), exp, 1000.0, plant_params=plant_at(9e5, 1.0, mass),
                      force_noise=STACK_FORCE_NOISE, seed=seed)
    s = exp.surface
    m = (run.t >= s.ramp_start + s.ramp_accel_time) & (run.t <= s.ramp_end - s.ramp_accel_time)
    return float(np.count_nonzero(~run.contact[m])) / 1000.0


def test_fig8_keeps_contact_at_constant_speed_with_masses_off_the_model_and_loses_it_without_the_stage():
    """Kr 9e5, masses x1.2, wrist seed 0 (bench/robustness.py's grid): the hand bounced off the
    receding surface on the ~60 Hz contact mode while the joints slid."""
    assert _fig8_lost_at_constant_speed([], 1.2, 0) == 0.0
    assert _fig8_lost_at_constant_speed(["stages.motion_gains.enabled=false",
                                         "stages.damping.motion_stage="], 1.2, 0) > 0.01
