"""The controller's stages (hil/control/stages.py, observer.py), each alone with plain numbers,
and the presets that compose them."""
import math
from dataclasses import replace

import numpy as np
import pytest

from hybrid_hil.drivers.arm import hand_rotation, inverse_kinematics, jacobian
from hybrid_hil.hil.control import (ControllerParams, ForceGains, HybridController, PositionGains, RigModel,
                                    make_controller, presets, stage_kinds)
from hybrid_hil.hil.control.stages import Biquad, can_filter
from hybrid_hil.drivers.config import build, to_plain

ORIGIN = (0.0, -0.30)
Q = inverse_kinematics(ORIGIN[0] + 0.7, ORIGIN[1] + 0.3, 0.153)
JT = np.array(jacobian(Q[0], Q[1], 0.153)).T


def bare(stages=None, **kw) -> ControllerParams:
    """The law with unit-friendly gains and the given stages."""
    base = dict(rate_hz=1000.0, position=PositionGains(kp=(100.0, 200.0), ki=(0.0, 0.0), kd=(0.0, 0.0)),
                force=ForceGains(kp=(0.0, 0.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)), stages=stages or {})
    base.update(kw)
    return ControllerParams(**base)


def wrench_h(fx: float, fy: float = 0.0) -> tuple[float, float]:
    """^H F that reads ^C F = (fx, fy) at Q."""
    return tuple(np.array(hand_rotation(Q[0])).T @ np.array([fx, fy]))


def step(c, fx=0.0, f_d=0.0, x_d=(0.0, 0.3), xd=(0.0, 0.0), q=Q):
    return c.step(q, wrench_h(fx), x_d, xd, (f_d, 0.0))


# -- presets ----------------------------------------------------------------------------------

def test_paper_preset_is_the_law_alone_and_default_lists_its_stages_in_order():
    p = presets()
    assert p["paper"].stages == {}
    assert list(p["default"].stages) == ["force_filter", "velocity_filter", "gain_set", "observer", "governor", "stiffness",
                                         "motion_gains", "hold", "damping", "washout", "washout_slow", "inertia_ff",
                                         "friction_ff", "friction_ff_slow", "anti_windup"]
    assert not p["default"].stages["governor"].enabled
    assert not p["default"].stages["observer"].enabled
    # each stage in its servo-rate band; a filter is left out where it could not act (>= 0.45 x rate)
    assert list(make_controller("default").stages) == ["force_filter", "stiffness", "motion_gains", "hold", "damping",
                                                       "inertia_ff", "friction_ff", "anti_windup"]
    assert list(make_controller("default", rate_hz=250.0).stages) == [
        "force_filter", "gain_set", "washout", "inertia_ff", "friction_ff", "anti_windup"]
    assert "velocity_filter" in make_controller("default", rate_hz=500.0).stages
    assert list(make_controller("default", rate_hz=120.0).stages) == ["gain_set", "washout_slow", "inertia_ff",
                                                                      "friction_ff_slow", "anti_windup"]


def test_presets_round_trip_and_a_stage_is_ablated_by_enabled_false():
    for name, p in presets().items():
        assert build(ControllerParams, to_plain(p)) == p, name
    data = to_plain(presets()["default"])
    data["stages"]["damping"]["enabled"] = False
    p = build(ControllerParams, data)
    assert not p.stages["damping"].enabled and "damping" not in HybridController(p).stages
    data["stages"]["hold"] = None
    assert "hold" not in build(ControllerParams, data).stages


def test_experiment_set_ablates_a_stage_and_the_rate_is_the_experiments():
    from hybrid_hil.hil.experiment import load_experiment
    exp = load_experiment("fig9", ["controller.stages.damping.enabled=false", "rate_hz=250"])
    assert not exp.controller_params().stages["damping"].enabled
    p = exp.controller_params()
    assert "washout" in HybridController(p).stages and "hold" not in HybridController(p).stages
    assert "hold" in HybridController(load_experiment("fig9", ["controller.stages.damping.enabled=false"])
                                      .controller_params()).stages
    assert p.rate_hz == 250.0 and HybridController(p).dt == pytest.approx(1 / 250.0)


def test_rig_model_defaults_are_appendix_a_as_the_simulator_prints_them():
    from hybrid_hil.sim_node.plant import PlantParams
    m, t = RigModel(), PlantParams()
    assert (m.wrist_stiffness, m.surface_stiffness, m.hand_mass) == (t.Kw, t.Kr, t.M3)
    assert m.friction == t.friction.tau_c and m.static_friction == t.friction.tau_s
    assert m.contact_stiffness == pytest.approx(8e5 * 9e5 / 1.7e6)


def test_every_stage_kind_has_params_with_the_common_fields():
    for kind, cls in stage_kinds().items():
        p = cls.Params(kind=kind)
        assert p.enabled and p.active_at(1000.0)
    assert not stage_kinds()["hold"].Params(min_rate_hz=500.0).active_at(499.0)
    assert not stage_kinds()["hold"].Params(max_rate_hz=500.0).active_at(500.0)


# -- force_filter -----------------------------------------------------------------------------

def test_biquad_passes_dc_and_attenuates_the_wrist_mode():
    f = Biquad(1000.0, 100.0)
    f.seed(0.0)
    ys = [f(1.0) for _ in range(200)]
    assert ys[-1] == pytest.approx(1.0, abs=1e-9)
    f.seed(0.0)
    t = np.arange(2000) / 1000.0
    out = np.array([f(x) for x in np.sin(2 * np.pi * 272.0 * t)])
    assert np.abs(out[1000:]).max() < 1.0 / 5.0          # 272 Hz (eq 18) attenuated > 5x
    assert can_filter(100.0, 250.0) and not can_filter(100.0, 120.0)


def test_force_filter_feeds_15b_a_filtered_force_and_reports_the_raw_one():
    c = HybridController(bare({"force_filter": {"cutoff_hz": 50.0}},
                              force=ForceGains(kp=(1.0, 1.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0))))
    c.reset(Q, wrench_h(5.0))
    out = step(c, fx=6.0, f_d=5.0)                      # a 1 N jump: the filter lets little through at once
    assert out.f_C[0] == pytest.approx(6.0)
    kfp_seen = (np.array(out.tau_f) - JT @ np.array([5.0, 0.0]))[1] / (JT @ np.array([-1.0, 0.0]))[1]
    assert 0.0 < kfp_seen < 0.1


# -- gain_set ---------------------------------------------------------------------------------

def test_gain_set_replaces_the_law_gains_in_its_rate_range():
    gs = {"gain_set": {"max_rate_hz": 500.0, "position": {"kp": [1.0, 2.0], "ki": [0.0, 0.0], "kd": [3.0, 4.0]},
                       "force": {"kp": [0.5, 0.5], "ki": [7.0, 7.0], "tau_max": [0.1, 0.1]}}}
    slow = HybridController(bare(gs), rate_hz=120.0)
    assert (slow.kpp, slow.kpd, slow.kfp, slow.kfi, slow.tau_max) == ([1.0, 2.0], [3.0, 4.0], [0.5, 0.5], [7.0, 7.0],
                                                                      [0.1, 0.1])
    fast = HybridController(bare(gs), rate_hz=1000.0)
    assert fast.kpp == [100.0, 200.0] and "gain_set" not in fast.stages


# -- damping ----------------------------------------------------------------------------------

def test_damping_acts_on_the_velocity_relative_to_the_surface():
    k = RigModel().contact_stiffness
    c = HybridController(bare({"damping": {"gain": [1000.0, 0.0], "crossover_hz": 0.0}}))   # no crossover filter
    c.reset(Q, wrench_h(5.0))
    # the hand moves +X by 1 um in one cycle (1 mm/s) with the force unchanged: all of it is relative
    # motion, the estimated surface velocity v_s = v - dF/dt / K follows the hand: no damping
    q1 = inverse_kinematics(ORIGIN[0] + 0.7 + 1e-6, ORIGIN[1] + 0.3, 0.153)
    out = step(c, fx=5.0, f_d=5.0, q=q1)
    assert out.tau_f == pytest.approx(tuple(JT @ np.array([5.0, 0.0])), rel=1e-3)
    # the force rises by K x 1 um: the hand pressed into a standing surface, v_rel = v: -D v along C-X
    c.reset(Q, wrench_h(5.0))
    out = step(c, fx=5.0 + k * 1e-6, f_d=5.0 + k * 1e-6, q=q1)
    f_task = np.linalg.solve(np.array(jacobian(*q1, 0.153)).T, np.array(out.tau_f))
    assert f_task[0] == pytest.approx(5.0 + k * 1e-6 - 1000.0 * 1e-3, abs=2e-3)
    assert c.cycle.v_s[0] == pytest.approx(0.0, abs=1e-6)


# -- friction_ff ------------------------------------------------------------------------------

def test_friction_feed_forward_along_the_asked_joint_rate():
    m = RigModel(friction=(2.0, 3.0))
    c = HybridController(bare({"friction_ff": {"band": [0.01, 0.005]}}, model=m))
    c.reset(Q, (0.0, 0.0))
    # C-Y at 0.1 m/s asked: full Coulomb level along the joint rate J^-1 (0, 0.1), no other term
    out = step(c, xd=(0.0, 0.1))
    qdd = np.linalg.solve(np.array(jacobian(*Q, 0.153)), np.array([0.0, 0.1]))
    kd0 = out.tau_p   # kd = 0, no position error: tau_p is the feed-forward alone
    assert kd0 == pytest.approx(tuple(np.array([2.0, 3.0]) * np.clip(qdd / np.array([0.01, 0.005]), -1, 1)))
    c.reset(Q, (0.0, 0.0))
    assert step(c).tau_p == pytest.approx((0.0, 0.0), abs=1e-12)     # nothing asked: nothing fed forward


def test_friction_feed_forward_needs_a_friction_level_per_joint():
    with pytest.raises(ValueError, match="^stages.friction_ff.model.friction:"):
        bare({"friction_ff": {}}, model=RigModel(friction=(1.0, 2.0, 3.0)))


# -- anti_windup ------------------------------------------------------------------------------

def test_anti_windup_bounds_both_integral_terms():
    p = bare({"anti_windup": {"integral_limit": [0.5, 0.5], "position_integral_limit": [0.2, 0.3]}},
             position=PositionGains(kp=(0.0, 0.0), ki=(10.0, 10.0), kd=(0.0, 0.0)),
             force=ForceGains(kp=(0.0, 0.0), ki=(1000.0, 1000.0), tau_max=(1.0, 1.0)))
    c = HybridController(p)
    c.reset(Q, (0.0, 0.0))
    for _ in range(2000):
        out = step(c, f_d=50.0, x_d=(0.0, 0.35))
    ff = JT @ np.array([50.0, 0.0])
    # at Q the C-X force error is joint 2's alone, the C-Y position error joint 1's alone
    assert np.abs(np.array(out.tau_f) - ff) == pytest.approx((0.0, 0.5))
    assert np.abs(out.tau_p) == pytest.approx((0.2, 0.0))


# -- hold -------------------------------------------------------------------------------------

def hold_params(**hold) -> ControllerParams:
    h = dict(kp=[0.5, 0.5], ki=[0.0, 0.0], error_band=0.6, velocity_band=0.002, release_s=0.02)
    h.update(hold)
    return bare({"hold": h}, force=ForceGains(kp=(2.0, 2.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)))


def _p_gain(c, f_meas, f_d, xd_y=0.0):
    """The Kfp in use on joint 2, from tau_f = J^T F_d + Kfp J^T (F_d - F) (no I, no damping)."""
    out = step(c, fx=f_meas, f_d=f_d, xd=(0.0, xd_y))
    te = JT @ np.array([f_d - f_meas, 0.0])
    return float((np.array(out.tau_f) - JT @ np.array([f_d, 0.0]))[1] / te[1])


def test_hold_blends_gains_by_the_force_error():
    c = HybridController(hold_params())
    hold = c.stages["hold"]
    c.reset(Q, wrench_h(4.9))
    for _ in range(30):                     # from reset the blend releases from the main gains
        _p_gain(c, 4.9, 5.0)
    w = 0.1 / 0.6                           # 0.1 N error on the hold filter (seeded at 4.9 N)
    assert _p_gain(c, 4.9, 5.0) == pytest.approx(w * 2.0 + (1 - w) * 0.5)
    assert hold.weight == pytest.approx(w)
    c.reset(Q, wrench_h(3.0))
    assert _p_gain(c, 3.0, 5.0) == pytest.approx(2.0)      # 2 N error: the main gains
    assert hold.weight == 1.0


def test_hold_gives_way_to_the_main_gains_while_the_trajectory_moves_and_releases_slowly():
    c = HybridController(hold_params(error_band=100.0))
    hold = c.stages["hold"]
    c.reset(Q, wrench_h(4.99))
    for _ in range(30):
        _p_gain(c, 4.99, 5.0)
    assert hold.weight < 1e-3
    assert _p_gain(c, 4.99, 5.0, xd_y=0.01) == pytest.approx(2.0)   # 10 mm/s along C-Y: main gains at once
    _p_gain(c, 4.99, 5.0)
    assert hold.weight == pytest.approx(1.0 - 0.001 / 0.02, abs=1e-3)
    for _ in range(30):
        _p_gain(c, 4.99, 5.0)
    assert _p_gain(c, 4.99, 5.0) == pytest.approx(0.5, abs=1e-3)


def test_hold_integral_is_kept_as_torque_so_a_gain_change_does_not_bump_it():
    p = hold_params(ki=[10.0, 10.0])
    p = replace(p, force=replace(p.force, ki=(200.0, 200.0)))
    c = HybridController(p)
    hold = c.stages["hold"]
    c.reset(Q, wrench_h(4.9))
    ff = JT @ np.array([5.0, 0.0])
    te = JT @ np.array([0.1, 0.0])
    prev = None
    for k in range(60):
        xd = 0.01 if k >= 40 else 0.0        # the main gains (Kfi x 20) come in at k = 40
        out = step(c, fx=4.9, f_d=5.0, xd=(0.0, xd))
        w = hold.weight
        kfp, kfi = w * 2.0 + (1 - w) * 0.5, w * 200.0 + (1 - w) * 10.0
        integ = (np.array(out.tau_f) - ff - kfp * te)[1]
        if prev is not None:
            assert integ - prev == pytest.approx(kfi * te[1] * 0.001, rel=1e-6), k
        prev = integ


@pytest.mark.parametrize("kw, field", [(dict(kp=[1.0], ki=[]), "ki"), (dict(error_band=0.0), "error_band"),
                                       (dict(velocity_band=-1.0), "velocity_band"),
                                       (dict(cutoff_hz=math.nan), "cutoff_hz"),
                                       (dict(release_s=0.0), "release_s"), (dict(kp=[1.0, 1.0, 1.0],
                                                                                  ki=[0.0, 0.0, 0.0]), "kp")])
def test_hold_params_validation(kw, field):
    with pytest.raises(ValueError, match=f"^stages.hold.{field}:"):
        hold_params(**kw)


# -- observer ---------------------------------------------------------------------------------

def observer_params(**obs) -> ControllerParams:
    d = to_plain(presets()["default"])
    d["stages"]["observer"].update(enabled=True, **obs)
    return build(ControllerParams, d)


def test_observer_is_off_in_the_preset_and_never_used_at_1khz():
    assert not presets()["default"].stages["observer"].enabled
    assert "observer" not in make_controller("default", rate_hz=120.0).stages
    c = HybridController(observer_params(), rate_hz=1000.0)
    assert "observer" not in c.stages and c.kpp == [20000.0, 20000.0]


def test_observer_design_sets_15b_gains_and_stabilizes_the_nominal_model():
    c = HybridController(observer_params(), rate_hz=120.0)
    des = c.stages["observer"].design
    k = des.feedback
    assert c.kfp == [pytest.approx(-k[0])] * 2 and c.kfi == [pytest.approx(-k[4])] * 2
    assert -k[4] > 0.0
    ad = np.array(des.ad)
    aa = np.zeros((5, 5))
    aa[:4, :4] = ad[:4, :4]
    aa[4, 0], aa[4, 4] = -1.0 / 120.0, 1.0
    ba = np.zeros((5, 1))
    ba[:4, 0] = des.bd[:4]
    assert np.abs(np.linalg.eigvals(aa - ba @ np.array([k]))).max() < 1.0
    lc = np.outer(des.gain, [1.0, 0.0, 0.0, 0.0, 0.0])
    assert np.abs(np.linalg.eigvals((np.eye(5) - lc) @ ad)).max() < 1.0


def test_observer_estimate_settles_on_a_constant_force():
    c = HybridController(observer_params(), rate_hz=120.0)
    c.reset(Q, (0.0, 0.0))
    for _ in range(240):
        step(c, fx=4.0, f_d=4.0)
    x = c.stages["observer"].x[0]
    assert x[0] == pytest.approx(4.0, abs=0.05)
    assert abs(x[1]) < 1e-3


def test_observer_params_validation():
    with pytest.raises(ValueError, match="force_noise"):
        observer_params(force_noise=0.0)
    with pytest.raises(ValueError, match="joint_inertia"):
        RigModel(joint_inertia=(3.5, -1.0))


# -- washout ----------------------------------------------------------------------------------

def test_washout_damps_a_velocity_step_and_lets_a_steady_speed_through():
    c = HybridController(bare({"washout": {"gain": [500.0, 0.0], "washout_hz": 2.0}}))
    x = 0.7
    c.reset(inverse_kinematics(ORIGIN[0] + x, ORIGIN[1] + 0.3, 0.153), wrench_h(5.0))
    forces = []
    for k in range(3000):          # the hand moves +C-X at 10 mm/s from the first cycle on
        x += 1e-5
        q = inverse_kinematics(ORIGIN[0] + x, ORIGIN[1] + 0.3, 0.153)
        out = c.step(q, wrench_h(5.0), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0))
        jt = np.array(jacobian(*q, 0.153)).T
        forces.append(np.linalg.solve(jt, np.array(out.tau_f))[0] - 5.0)
    assert forces[1] == pytest.approx(-500.0 * 0.01, rel=0.05)      # at once: -D v along C-X
    assert abs(forces[-1]) < 0.01 * 5.0                             # 1.5 s later (2 Hz washout): gone


# -- inertia_ff -------------------------------------------------------------------------------

def test_inertia_feed_forward_is_the_model_inertia_times_the_asked_joint_acceleration():
    m = RigModel(joint_inertia=(2.0, 7.0), I1_coeffs=())
    c = HybridController(bare({"inertia_ff": {}}, model=m))
    c.reset(Q, (0.0, 0.0))
    assert step(c, xd=(0.0, 0.0)).tau_p == pytest.approx((0.0, 0.0), abs=1e-12)
    out = step(c, xd=(0.0, 0.01))            # C-Y speed from 0 to 10 mm/s in one cycle
    qdd = np.linalg.solve(np.array(jacobian(*Q, 0.153)), np.array([0.0, 0.01])) / 0.001
    assert out.tau_p == pytest.approx(tuple(np.array([2.0, 7.0]) * qdd), rel=1e-9)


def test_inertia_feed_forward_of_the_polar_arm_uses_eq5_and_its_velocity_terms():
    c = HybridController(bare({"inertia_ff": {}}))
    c.reset(Q, (0.0, 0.0))
    step(c, xd=(0.0, 0.2))
    out = step(c, xd=(0.0, 0.2))             # steady C-Y speed: no joint acceleration to first order
    w = np.linalg.solve(np.array(jacobian(*Q, 0.153)), np.array([0.0, 0.2]))
    c0, c1, c2 = RigModel().I1_coeffs
    di1 = c1 + 2 * c2 * Q[1]
    assert out.tau_p == pytest.approx((di1 * w[0] * w[1], -0.5 * di1 * w[0] ** 2), rel=1e-6)


# -- prefilter --------------------------------------------------------------------------------

def test_prefilter_smooths_the_force_reference_and_reports_the_raw_error():
    c = HybridController(bare({"prefilter": {"cutoff_hz": 5.0}}))
    c.reset(Q, wrench_h(0.0))
    step(c, fx=0.0, f_d=0.0)
    out = step(c, fx=0.0, f_d=10.0)
    assert out.f_err[0] == pytest.approx(10.0)
    f_task = np.linalg.solve(JT, np.array(out.tau_f))[0]       # J^T S F_d: the filtered reference
    assert 0.0 < f_task < 0.1


def test_washout_of_the_position_in_two_stages_passes_a_steady_ramp():
    c = HybridController(bare({"washout": {"gain": [-1000.0, 0.0], "signal": "position", "order": 2,
                                           "washout_hz": 4.0}}))
    x = 0.7
    c.reset(inverse_kinematics(ORIGIN[0] + x, ORIGIN[1] + 0.3, 0.153), wrench_h(5.0))
    forces = []
    for k in range(3000):          # the hand recedes along C-X at 6.5 mm/s (Fig 8's table)
        x += 6.5e-6
        q = inverse_kinematics(ORIGIN[0] + x, ORIGIN[1] + 0.3, 0.153)
        out = c.step(q, wrench_h(5.0), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0))
        forces.append(np.linalg.solve(np.array(jacobian(*q, 0.153)).T, np.array(out.tau_f))[0] - 5.0)
    assert max(abs(f) for f in forces) < 1000.0 * 6.5e-3 / (2 * math.pi * 4.0)    # under one washout's offset
    assert abs(forces[-1]) < 1e-3                   # and gone in steady state: +K x a step, not a ramp


def test_velocity_filter_smooths_the_velocity_the_position_loop_damps():
    p = bare({"velocity_filter": {"cutoff_hz": 50.0}},
             position=PositionGains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(100.0, 100.0)))
    c = HybridController(p)
    assert "velocity_filter" in c.stages
    assert "velocity_filter" not in HybridController(p, rate_hz=100.0).stages    # 50 Hz >= 0.45 x 100
    c.reset(Q, (0.0, 0.0))
    q1 = inverse_kinematics(ORIGIN[0] + 0.7, ORIGIN[1] + 0.3 + 1e-5, 0.153)
    raw = HybridController(bare(position=PositionGains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(100.0, 100.0))))
    raw.reset(Q, (0.0, 0.0))
    a, b = c.step(q1, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (0.0, 0.0)), \
        raw.step(q1, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (0.0, 0.0))
    assert 0.0 < abs(a.tau_p[0]) < 0.1 * abs(b.tau_p[0])    # a 1-sample velocity spike, mostly filtered out


# -- governor ---------------------------------------------------------------------------------

def test_governor_scales_kfp_down_while_the_force_rings_and_not_on_a_reference_step():
    g = {"governor": {"band_hz": 150.0, "level": 0.4, "min_scale": 0.33, "recover_s": 2.0}}
    p = bare(g, force=ForceGains(kp=(3.0, 3.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)))
    c = HybridController(p)
    gov = c.stages["governor"]
    c.reset(Q, wrench_h(10.0))
    for k in range(300):                     # 10 N with a 3 N, 400 Hz ring (aliased at 1 kHz)
        step(c, fx=10.0 + 3.0 * math.sin(2 * math.pi * 400.0 * k / 1000.0), f_d=10.0)
    assert gov.scale == pytest.approx(0.33)
    for k in range(3000):                    # quiet: back to 1 over recover_s
        step(c, fx=10.0, f_d=10.0)
    assert gov.scale == 1.0
    c.reset(Q, wrench_h(10.0))
    for k in range(10):
        step(c, fx=10.0, f_d=10.0)
    for k in range(300):                     # the same ring right after a 10 N reference step: gated
        step(c, fx=10.0 + 3.0 * math.sin(2 * math.pi * 400.0 * k / 1000.0), f_d=20.0)
    assert gov.scale == 1.0


def test_friction_breakaway_feeds_part_of_the_static_excess_while_the_joint_is_at_rest():
    m = RigModel(friction=(2.0, 3.0), static_friction=(4.0, 5.0))
    c = HybridController(bare({"friction_ff": {"band": [0.01, 0.005], "breakaway": 0.5}}, model=m))
    c.reset(Q, (0.0, 0.0))
    out = step(c, xd=(0.0, 0.1))      # at rest (no measured motion), C-Y asked at 0.1 m/s
    qdd = np.linalg.solve(np.array(jacobian(*Q, 0.153)), np.array([0.0, 0.1]))
    level = np.array([3.0, 4.0])      # Coulomb + half the excess
    assert out.tau_p == pytest.approx(tuple(level * np.clip(qdd / np.array([0.01, 0.005]), -1, 1)))
