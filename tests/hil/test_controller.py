import math
import re

import numpy as np
import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.arm import ArmGeometry, hand_position, hand_rotation, inverse_kinematics, jacobian
from hybrid_hil.drivers.config import build, to_plain
from hybrid_hil.hil.controller import (ConstraintFrame, ControllerParams, Fault, ForceGains, HybridController,
                                       PositionGains, make_controller, presets)

ORIGIN = (0.0, -0.30)


def bare(**kw) -> ControllerParams:
    """Paper structure, no additions, unit-friendly gains."""
    base = dict(rate_hz=1000.0, position=PositionGains(kp=(100.0, 200.0), ki=(0.0, 0.0), kd=(0.0, 0.0)),
                force=ForceGains(kp=(0.0, 0.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0)))
    base.update(kw)
    return ControllerParams(**base)


def q_at(cx, cy, l=0.153, origin=ORIGIN):
    return inverse_kinematics(origin[0] + cx, origin[1] + cy, l)


def test_at_rest_on_setpoint_gives_zero():
    c = HybridController(bare())
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.7, 0.3), (0.0, 0.0), (0.0, 0.0))
    assert out.fault == 0
    assert out.x_C == pytest.approx((0.7, 0.3), abs=1e-12)
    assert out.tau == pytest.approx((0.0, 0.0), abs=1e-9)


def test_force_feed_forward_is_J_transpose_Fd():
    c = HybridController(bare())
    q = q_at(0.7, 0.1)
    c.reset(q, (0.0, 0.0))
    # sensed force equals the desired one: only the feed-forward J^T S F_d remains (15b)
    f_b = np.array([7.0, 0.0])
    f_h = hand_rotation(q[0]).T @ f_b
    out = c.step(q, tuple(f_h), (0.0, 0.1), (0.0, 0.0), (7.0, 0.0))
    expected = jacobian(q[0], q[1], 0.153).T @ f_b
    assert out.tau == pytest.approx(tuple(expected), abs=1e-9)
    assert out.f_C == pytest.approx((7.0, 0.0), abs=1e-9)
    assert out.f_err == pytest.approx((0.0, 0.0), abs=1e-9)


def test_force_error_pushes_into_the_surface():
    p = bare(force=ForceGains(kp=(0.5, 0.5), ki=(0.0, 0.0), tau_max=(1.0, 1.0)))
    c = HybridController(p)
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (4.0, 0.0))
    j = jacobian(q[0], q[1], 0.153)
    f_cart = np.linalg.solve(j.T, np.array(out.tau))   # the force these torques exert statically
    assert f_cart[0] == pytest.approx(4.0 * 1.5, rel=1e-9)  # (1 + Kfp) F_d with equal joint gains
    assert f_cart[1] == pytest.approx(0.0, abs=1e-9)


def test_position_error_maps_through_J_inverse():
    k = 300.0
    c = HybridController(bare(position=PositionGains(kp=(k, k), ki=(0.0, 0.0), kd=(0.0, 0.0))))
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.0, 0.31), (0.0, 0.0), (0.0, 0.0))
    q_e = np.array(out.tau) / k           # (15a) with equal gains: tau = k q_e
    dx = jacobian(q[0], q[1], 0.153) @ q_e   # (14a): J q_e = X_e
    assert dx == pytest.approx((0.0, 0.01), abs=1e-9)
    assert out.x_err == pytest.approx((-0.7, 0.01), abs=1e-9)   # dX of every DOF, selected or not


def test_selection_ignores_the_other_subspace():
    c = HybridController(bare(force=ForceGains(kp=(1.0, 1.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0))))
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    # a position error along the force-controlled C-X and a force error along the position-controlled C-Y
    f_h = hand_rotation(q[0]).T @ np.array([0.0, 3.0])
    out = c.step(q, tuple(f_h), (0.5, 0.3), (0.0, 0.0), (0.0, 0.0))
    assert out.tau == pytest.approx((0.0, 0.0), abs=1e-9)


def test_selection_all_position_and_all_force():
    q = q_at(0.6, 0.2)
    for sel in ((0, 0), (1, 1), (0, 1)):
        c = HybridController(bare(selection=sel, force=ForceGains(kp=(1.0, 1.0), ki=(0.0, 0.0), tau_max=(1.0, 1.0))))
        c.reset(q, (0.0, 0.0))
        out = c.step(q, (0.0, 0.0), (0.61, 0.21), (0.0, 0.0), (2.0, 3.0))
        j = jacobian(q[0], q[1], 0.153)
        s = np.diag(sel).astype(float)
        q_e = np.linalg.solve(j, (np.eye(2) - s) @ np.array([0.01, 0.01]))
        tau_f = j.T @ (s @ np.array([2.0, 3.0])) * 2.0   # feed-forward + Kfp = 1
        assert out.tau == pytest.approx(tuple(np.array([100.0, 200.0]) * q_e + tau_f), abs=1e-9)


def test_rotated_constraint_frame():
    ang = 0.4
    frame = ConstraintFrame(origin=(0.1, -0.2), angle=ang)
    c = HybridController(bare(frame=frame))
    q = (0.3, 0.65)
    c.reset(q, (0.0, 0.0))
    f_h = (2.0, -1.0)
    out = c.step(q, f_h, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    r_bc = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    lam = np.array(hand_position(*q, 0.153))
    assert out.x_C == pytest.approx(tuple(r_bc.T @ (lam - np.array([0.1, -0.2]))), abs=1e-12)
    assert out.f_C == pytest.approx(tuple(r_bc.T @ hand_rotation(q[0]) @ np.array(f_h)), abs=1e-12)


def test_velocity_is_finite_difference_over_dt():
    kd = 50.0
    p = bare(position=PositionGains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(kd, kd)), rate_hz=500.0)
    c = HybridController(p)
    q0 = q_at(0.7, 0.3)
    c.reset(q0, (0.0, 0.0))
    dq = (1e-4, 0.0)
    q1 = (q0[0] + dq[0], q0[1] + dq[1])
    out = c.step(q1, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (0.0, 0.0))
    qd = np.array(dq) * 500.0
    j = jacobian(*q1, 0.153)
    xde = np.diag([0.0, 1.0]) @ (-(j @ qd))
    assert out.tau == pytest.approx(tuple(kd * np.linalg.solve(j, xde)), rel=1e-9)


def test_force_integral_is_limited_by_tau_max():
    # 15b: tau'_e = clip(tau_e); a big error grows the integral term at Kfi * tau_max per second
    p = bare(force=ForceGains(kp=(0.0, 0.0), ki=(100.0, 100.0), tau_max=(0.01, 0.02)))
    c = HybridController(p)
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    ff = jacobian(*q, 0.153).T @ np.array([50.0, 0.0])
    for _ in range(100):
        out = c.step(q, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (50.0, 0.0))
    integral = np.array(out.tau_f) - ff
    limit = 100.0 * np.array([0.01, 0.02]) * 100 * 0.001
    assert np.all(np.abs(integral) <= limit + 1e-12)
    assert abs(integral[1]) == pytest.approx(limit[1])   # joint 2 sees a large error


def test_nan_input_faults_with_zero_torque_and_latches_until_reset():
    c = HybridController(bare())
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (math.nan, 0.0), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0))
    assert out.fault == Fault.NONFINITE_INPUT and out.tau == (0.0, 0.0)
    out = c.step(q, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0))
    assert out.fault == Fault.NONFINITE_INPUT and out.tau == (0.0, 0.0)
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (5.0, 0.0))
    assert out.fault == 0 and out.tau != (0.0, 0.0)
    for bad in ((math.inf, 0.0), (0.0, -math.inf)):
        c.reset(q, (0.0, 0.0))
        assert c.step(bad, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (0.0, 0.0)).fault == Fault.NONFINITE_INPUT


def test_singular_jacobian_faults():
    c = HybridController(bare())
    q = (0.2, 1e-4)     # det J = -q2: the hand on the joint-1 axis
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert out.fault == Fault.SINGULAR and out.tau == (0.0, 0.0)


def test_torque_saturates_and_flags():
    c = HybridController(bare(tau_limit=(1.0, 2.0)))
    q = q_at(0.7, 0.3)
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.0, 0.5), (0.0, 0.0), (0.0, 0.0))
    assert out.saturated and out.fault == 0
    assert all(abs(t) <= lim for t, lim in zip(out.tau, (1.0, 2.0)))


def test_anti_windup_holds_the_integrators_while_saturated():
    def run(aw):
        p = bare(tau_limit=(1.0, 2.0), stages={"anti_windup": {}} if aw else {},
                 position=PositionGains(kp=(100.0, 200.0), ki=(100.0, 100.0), kd=(0.0, 0.0)))
        c = HybridController(p)
        q = q_at(0.7, 0.3)
        c.reset(q, (0.0, 0.0))
        for _ in range(200):
            out = c.step(q, (0.0, 0.0), (0.0, 0.5), (0.0, 0.0), (0.0, 0.0))
        return out
    wound, held = run(False), run(True)
    assert abs(held.tau_p[0]) < abs(wound.tau_p[0])


vals = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@given(q1=st.floats(-3.0, 3.0), q2=st.floats(-1.5, 1.5), f=st.tuples(vals, vals), x=st.tuples(vals, vals),
       xd=st.tuples(vals, vals), fd=st.tuples(vals, vals), preset=st.sampled_from(["paper", "default"]))
def test_output_is_always_finite_and_within_limits(q1, q2, f, x, xd, fd, preset):
    c = make_controller(preset)
    c.reset((q1, q2), f)
    for k in range(3):
        out = c.step((q1, q2 + 1e-4 * k), f, x, xd, fd)
        assert all(math.isfinite(t) for t in out.tau + out.tau_p + out.tau_f)
        assert all(abs(t) <= lim for t, lim in zip(out.tau, c.params.tau_limit))
        if out.fault:
            assert out.tau == (0.0, 0.0)


class Cartesian3:
    """A 3-DOF Cartesian robot: Lambda(q) = q, J = I, {H} = {B}."""

    n = 3

    def forward(self, q):
        return tuple(q)

    def jacobian(self, q):
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]

    def force_rotation(self, q):
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def test_generic_n_dof_instance():
    p = ControllerParams(rate_hz=100.0, selection=(0, 1, 0), frame=ConstraintFrame(origin=(0.0, 0.0, 0.0)),
                         position=PositionGains(kp=(10.0, 20.0, 30.0), ki=(0.0,) * 3, kd=(0.0,) * 3),
                         force=ForceGains(kp=(0.5, 0.5, 0.5), ki=(0.0,) * 3, tau_max=(1.0,) * 3),
                         tau_limit=(100.0,) * 3)
    c = HybridController(p, kinematics=Cartesian3())
    c.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    out = c.step((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.1, 0.2, 0.3), (0.0, 0.0, 0.0), (0.0, 3.0, 0.0))
    # DOF 2 force-controlled: F_d + Kfp (F_d - F) = 3 + 0.5 * 2; DOFs 1, 3: Kpp * error
    assert out.tau == pytest.approx((1.0, 4.0, 9.0))
    with pytest.raises(ValueError, match="kinematics"):
        HybridController(p)   # the default planar arm has 2 DOFs


@pytest.mark.parametrize("kw, field", [
    (dict(selection=(1, 2)), "selection"),
    (dict(selection=(1, 0, 1)), "frame"),
    (dict(tau_limit=(1.0,)), "tau_limit"),
    (dict(tau_limit=(0.0, 1.0)), "tau_limit"),
    (dict(cond_max=0.5), "cond_max"),
    (dict(rate_hz=-1.0), "rate_hz"),
    (dict(stages={"force_filter": {"cutoff_hz": math.nan}}), "stages.force_filter.cutoff_hz"),
    (dict(stages={"damping": {"gain": [1.0]}}), "stages.damping.gain"),
    (dict(stages={"spring": {}}), "stages.spring.kind"),
])
def test_params_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{re.escape(field)}:"):
        ControllerParams(**kw)


def test_gains_validation():
    with pytest.raises(ValueError, match="^kp:"):
        PositionGains(kp=(-1.0, 1.0))
    with pytest.raises(ValueError, match="^tau_max:"):
        ForceGains(tau_max=(0.1,))


def test_paper_preset_is_appendix_a():
    p = presets()["paper"]
    assert p.rate_hz == 60.0
    assert p.position.kp == (460.0, 1650.0)
    assert p.position.ki == (1.3, 1200.0)
    assert p.position.kd == (30.0, 250.0)
    assert p.force.kp == (0.4, 0.3)
    assert p.force.ki == (240.0, 220.0)
    assert p.force.tau_max == (0.004, 0.1)
    assert p.selection == (1, 0)
    assert p.geometry == ArmGeometry(0.153)
    # no additions: the law alone
    assert p.stages == {}
    assert HybridController(p).stages == {}


def test_presets_round_trip_through_the_config_loader():
    for name, p in presets().items():
        assert build(ControllerParams, to_plain(p)) == p, name
    with pytest.raises(ValueError, match="preset"):
        make_controller("fast")


def test_controller_geometry_may_differ_from_truth():
    q = q_at(0.7, 0.3)
    c = HybridController(bare(geometry=ArmGeometry(0.16)))
    c.reset(q, (0.0, 0.0))
    out = c.step(q, (0.0, 0.0), (0.0, 0.3), (0.0, 0.0), (0.0, 0.0))
    lam = hand_position(*q, 0.16)
    assert out.x_C == pytest.approx((lam[0] - ORIGIN[0], lam[1] - ORIGIN[1]))


def test_rate_is_fixed_at_construction():
    c = make_controller("paper", rate_hz=120.0)
    assert c.dt == pytest.approx(1 / 120.0)
    assert make_controller("paper").dt == pytest.approx(1 / 60.0)
    with pytest.raises(ValueError, match="rate_hz"):
        make_controller("paper", rate_hz=0.0)


# -- acceptance on the simulated rig (hil/offline.py: plant + controller in lockstep) -------------
# Each run is a few tenths of a second (the plant is numba-compiled); the whole block ~3 s.

from hybrid_hil.hil.offline import experiment, run_offline  # noqa: E402


@pytest.fixture(scope="module")
def default_1k():
    out = {}
    for name, amp in (("fig7", 1.0), ("fig7", 5.0), ("fig7", 10.0), ("fig8", 0.0), ("fig9", 0.0), ("fig10", 0.0)):
        exp = experiment(name, amp) if name == "fig7" else experiment(name)
        out[exp.name] = run_offline("default", exp, 1000.0)
    return out


@pytest.mark.parametrize("amp", [1.0, 5.0, 10.0])
def test_acceptance_default_fig7_steps(default_1k, amp):
    s = default_1k[f"fig7_{amp:g}N"].summary()
    assert s["rise_s"] <= 0.15
    assert s["overshoot_pct"] <= 10.0
    assert s["ss_max_err_N"] <= 0.5
    assert s["contact_lost_s"] == 0.0


def test_acceptance_default_fig8_moving_surface(default_1k):
    run = default_1k["fig8"]
    s = run.summary()
    assert s["max_err_moving_N"] <= 1.75
    assert s["max_err_after_N"] <= 0.5
    # Known limit (not the target "never lost"): the surface's velocity step at t = 1 s takes
    # the hand off within 1.3 ms, faster than any 1 kHz servo can move the 7 kg arm.  Contact
    # must come back within 30 ms and hold from then on.
    lost = np.flatnonzero(~run.contact & (run.t >= 0.0))
    assert lost.size == 0 or (run.t[lost].min() >= 1.0 and run.t[lost].max() <= 1.03)


def test_acceptance_default_fig9_sinusoid_and_force_step(default_1k):
    s = default_1k["fig9"].summary()
    assert s["pos_rms_m"] <= 0.005
    assert s["coupling_m"] <= 0.001
    assert s["force_err_settled_N"] <= 2.0
    assert s["contact_lost_s"] == 0.0


def test_acceptance_default_fig10_force_ramp(default_1k):
    s = default_1k["fig10"].summary()
    assert s["rms_err_N"] <= 0.35
    assert s["contact_lost_s"] == 0.0


def test_acceptance_default_fault_free_and_unsaturated(default_1k):
    for name, run in default_1k.items():
        assert not run.fault.any(), name
        assert not run.saturated.any(), name


def test_paper_preset_at_60hz_fig7():
    run = run_offline("paper", experiment("fig7", 5.0), fine_hz=4800.0)
    s = run.summary()
    assert s["ss_max_err_N"] < 1.0
    # eq (18): the wrist-hand oscillation at sqrt((Kr + Kw) / M3) / 2 pi = 272 Hz rides on the
    # sensed force (plant truth at 4.8 kHz, after the step has settled)
    m = run.fine_t > 1.0
    x = run.fine_force[m] - run.fine_force[m].mean()
    spec = np.abs(np.fft.rfft(x))
    freq = np.fft.rfftfreq(x.size, 1.0 / 4800.0)
    assert 265.0 < freq[int(np.argmax(spec[freq > 100.0])) + int(np.sum(freq <= 100.0))] < 280.0


def test_default_at_120hz_stays_stable_with_its_low_rate_gains():
    c = make_controller("default", rate_hz=120.0)
    assert "gain_set" in c.stages and c.kpp == [4400.0, 4400.0]
    s = run_offline("default", experiment("fig9"), 120.0).summary()
    assert s["coupling_m"] <= 0.001
    assert s["pos_rms_m"] <= 0.005


# -- 120 Hz (default preset, simulated rig, noise-free harness; the stack's figures: test_acceptance.py) -----

@pytest.fixture(scope="module")
def default_120():
    return {name: run_offline("default", experiment(name), 120.0) for name in ("fig8", "fig9")}


def test_default_120hz_fig8_keeps_contact(default_120):
    run = default_120["fig8"]
    assert run.summary()["contact_lost_s"] == 0.0
    assert not run.fault.any()


@pytest.mark.xfail(strict=True, reason="120 Hz Fig 8, issue 4's bounds: 1.78 N moving, 1.2 N after the stop "
                                       "(noise-free harness; docs/controller.md)")
def test_acceptance_default_120hz_fig8(default_120):
    s = default_120["fig8"].summary()
    assert s["max_err_moving_N"] <= 1.75
    assert s["max_err_after_N"] <= 0.5


def test_acceptance_default_120hz_fig9(default_120):
    """Issue 12 at 120 Hz: C-Y RMS <= 0.5 mm, coupling <= 0.2 mm, contact kept."""
    s = default_120["fig9"].summary()
    assert s["contact_lost_s"] == 0.0
    assert s["pos_rms_m"] <= 0.0005
    assert s["coupling_m"] <= 0.0002
    assert s["force_err_settled_N"] <= 2.0
