"""Reaction-surface scenarios (eq 9) and how the plant follows them."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hil.sim_node.plant import ArmPlant, PlantParams
from hybrid_hil.sim_node.surface import SurfaceScenario, SurfaceSegment

FIG8 = SurfaceScenario(kind="ramp")   # defaults: 0.65 cm/s from 1 s to 3 s


def test_fixed_surface_defaults():
    s = SurfaceScenario()
    assert s.direction() == pytest.approx((1.0, 0.0))
    for t in (0.0, 1.0, 100.0):
        assert s.position(t) == 0.70 and s.velocity(t) == 0.0
    assert s.is_fixed() and s.breakpoints() == () and s.max_linear_span() == math.inf


def test_fig8_ramp():
    assert FIG8.position(0.5) == 0.70
    assert FIG8.position(2.0) == pytest.approx(0.70 + 0.0065)
    assert FIG8.position(3.0) == pytest.approx(0.70 + 0.013)
    assert FIG8.position(9.0) == pytest.approx(0.70 + 0.013)
    assert (FIG8.velocity(0.99), FIG8.velocity(1.0), FIG8.velocity(2.9), FIG8.velocity(3.0)) == (0.0, 0.0065, 0.0065, 0.0)
    assert FIG8.breakpoints() == (1.0, 3.0)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 5.0))
def test_velocity_is_the_derivative_of_position(t):
    sc = SurfaceScenario(kind="sequence", segments=(
        SurfaceSegment("ramp", 0.5, 2.0, velocity=-0.01),
        SurfaceSegment("sinusoid", 1.0, 4.0, amplitude=2e-3, frequency=1.5, phase=0.3),
    ))
    eps = 1e-6
    if any(abs(t - b) < 2 * eps for b in sc.breakpoints()):
        return
    fd = (sc.position(t + eps) - sc.position(t - eps)) / (2 * eps)
    assert sc.velocity(t) == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_sequence_sums_segments_and_is_continuous():
    segs = (SurfaceSegment("ramp", 1.0, 2.0, velocity=0.01),
            SurfaceSegment("ramp", 3.0, 3.5, velocity=-0.02),
            SurfaceSegment("sinusoid", 0.0, 0.5, amplitude=1e-3, frequency=0.5))
    sc = SurfaceScenario(kind="sequence", offset=0.6, segments=segs)
    assert sc.position(0.0) == 0.6
    assert sc.position(0.5) == pytest.approx(0.6 + 1e-3)          # quarter period, then held
    assert sc.position(2.5) == pytest.approx(0.6 + 1e-3 + 0.01)
    assert sc.position(10.0) == pytest.approx(0.6 + 1e-3 + 0.01 - 0.01)
    ts = np.linspace(0, 4, 4001)
    xs = np.array([sc.position(t) for t in ts])
    assert np.max(np.abs(np.diff(xs))) < 1e-4                     # no jumps
    assert sc.max_linear_span() == pytest.approx(1 / (64 * 0.5))


def test_sinusoid_starts_at_offset():
    sc = SurfaceScenario(kind="sinusoid", sin_amplitude=1e-3, sin_frequency=2.0, sin_phase=1.0)
    assert sc.position(0.0) == pytest.approx(0.70)
    assert sc.position(0.5) == pytest.approx(0.70)                # one period later
    assert sc.velocity(0.0) == pytest.approx(1e-3 * 4 * math.pi * math.cos(1.0))


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="wobble"), "kind"),
    (dict(kind="ramp", ramp_start=2.0, ramp_end=1.0), "ramp_end"),
    (dict(offset=float("nan")), "offset"),
    (dict(sin_frequency=-1.0), "sin_frequency"),
    (dict(kind="sequence"), "segments"),
    (dict(kind="sequence", segments=[SurfaceSegment()]), "segments"),
])
def test_scenario_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SurfaceScenario(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="step"), "kind"),
    (dict(start=1.0, end=0.5), "end"),
    (dict(velocity=float("inf")), "velocity"),
    (dict(frequency=-2.0), "frequency"),
])
def test_segment_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SurfaceSegment(**kwargs)


def test_scenario_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        FIG8.offset = 0.5  # type: ignore[misc]


# ----------------------------------------------------------------------- the plant on a moving surface
def test_plant_reports_scenario_position():
    plant = ArmPlant(surface=FIG8)
    for _ in range(150):
        plant.advance((0.0, 0.0), 1 / 60)
        assert plant.outputs().surface_x == FIG8.position(plant.time)


def test_receding_surface_unloads_a_held_hand():
    # Joints held by stiction, hand preloaded: the force falls with the series spring Kr Kw/(Kr+Kw).
    sc = SurfaceScenario(kind="ramp", ramp_start=0.1, ramp_end=0.2, ramp_velocity=5e-5)
    p = PlantParams()
    plant = ArmPlant(p, sc)
    tau = plant.place_touching(0.30, preload=10.0)
    plant.advance(tau, 0.3)
    out = plant.outputs()
    assert out.stuck1 and out.stuck2
    f = []
    for _ in range(600):
        plant.advance(tau, 1 / 12000)
        f.append(plant.outputs().contact_force)
    k_series = p.Kr * p.Kw / (p.Kr + p.Kw)
    assert np.mean(f) == pytest.approx(10.0 - k_series * 5e-6, abs=0.05)


def test_surface_pushing_in_loads_the_hand():
    sc = SurfaceScenario(kind="ramp", ramp_start=0.0, ramp_end=0.1, ramp_velocity=-1e-4)
    plant = ArmPlant(surface=sc)
    tau = plant.place_touching(0.30, preload=2.0)
    plant.advance(tau, 0.1)
    f = []
    for _ in range(600):
        plant.advance(tau, 1 / 12000)
        f.append(plant.outputs().contact_force)
    k_series = 9e5 * 8e5 / 1.7e6
    assert np.mean(f) == pytest.approx(2.0 + k_series * 1e-5, abs=0.05)


@pytest.mark.parametrize("scenario", [
    SurfaceScenario(kind="ramp", ramp_start=0.0123, ramp_end=0.0371, ramp_velocity=-0.02),
    SurfaceScenario(kind="sinusoid", sin_amplitude=2e-5, sin_frequency=40.0),
])
def test_call_granularity_does_not_change_the_motion(scenario):
    def run(chunk: float, n: int):
        plant = ArmPlant(surface=scenario)
        tau = plant.place_touching(0.35, preload=4.0)
        for _ in range(n):
            plant.advance(tau, chunk)
        return plant.outputs()

    # One call or 50: the plant cuts its calls at the ramp's corners and into chords of the
    # sine, so the results agree to within one step of surface motion (breakpoints snap to steps).
    a = run(0.05, 1)
    b = run(0.001, 50)
    assert abs(a.contact_force - 4.0) > 1.0            # the surface did act
    assert a.hand_x == pytest.approx(b.hand_x, abs=1e-6)
    assert a.contact_force == pytest.approx(b.contact_force, abs=0.2)


def test_tilted_surface_push_is_along_its_normal():
    sc = SurfaceScenario(normal_angle=math.pi - 0.3, offset=0.68)
    plant = ArmPlant(surface=sc)
    tau = plant.place_touching(0.35, preload=6.0)
    plant.advance(tau, 0.2)
    out = plant.outputs()
    assert out.stuck1 and out.stuck2
    assert out.contact_force == pytest.approx(6.0, rel=1e-6)
    c, s = math.cos(out.q1), math.sin(out.q1)
    fb = (c * out.wrist_force_Hx - s * out.wrist_force_Hy, s * out.wrist_force_Hx + c * out.wrist_force_Hy)
    assert fb == pytest.approx((6.0 * math.cos(0.3), -6.0 * math.sin(0.3)), abs=1e-6)
    assert out.hand_y == pytest.approx(0.05, abs=1e-4)


def test_place_touching_rejects_a_surface_parallel_to_x():
    plant = ArmPlant(surface=SurfaceScenario(normal_angle=-math.pi / 2, offset=-0.3))
    with pytest.raises(ValueError, match="surface"):
        plant.place_touching(0.3)
    with pytest.raises(ValueError, match="preload"):
        ArmPlant().place_touching(0.3, preload=-1.0)


def test_ramp_with_acceleration_phases_is_a_trapezoid():
    """A numerically controlled table: speed builds up and dies down linearly over accel_time."""
    s = SurfaceScenario(kind="ramp", offset=0.7, ramp_start=1.0, ramp_end=3.0, ramp_velocity=0.0065,
                        ramp_accel_time=0.05)
    assert s.velocity(0.99) == 0.0 and s.velocity(3.01) == 0.0
    assert s.velocity(1.025) == pytest.approx(0.0065 / 2)
    assert s.velocity(2.0) == pytest.approx(0.0065)
    assert s.velocity(2.975) == pytest.approx(0.0065 / 2)
    # distance = area of the trapezoid; continuous position, no jump anywhere
    assert s.position(3.5) - 0.7 == pytest.approx(0.0065 * (2.0 - 0.05))
    ts = [1.0 + i * 1e-4 for i in range(20001)]
    xs = [s.position(t) for t in ts]
    steps = [b - a for a, b in zip(xs, xs[1:])]
    assert max(steps) <= 0.0065 * 1e-4 * (1 + 1e-9)
    # the plant cuts its chords at the phase changes
    assert {1.0, 1.05, 2.95, 3.0} <= set(s.breakpoints())


def test_acceleration_time_is_validated():
    with pytest.raises(ValueError, match="accel_time"):
        SurfaceScenario(kind="ramp", ramp_start=1.0, ramp_end=1.05, ramp_accel_time=0.05)
    with pytest.raises(ValueError, match="accel_time"):
        SurfaceScenario(kind="ramp", ramp_accel_time=-1.0)


# ----------------------------------------------------------------------- the time shift (one function)
_KINDS = {
    "fixed": SurfaceScenario(offset=0.6),
    "ramp": SurfaceScenario(kind="ramp", offset=0.6, ramp_start=0.4, ramp_end=1.2, ramp_velocity=0.01,
                            ramp_accel_time=0.05),
    "sinusoid": SurfaceScenario(kind="sinusoid", offset=0.6, sin_amplitude=0.01, sin_frequency=2.0,
                                sin_phase=0.3),
    "sequence": SurfaceScenario(kind="sequence", offset=0.6, segments=(
        SurfaceSegment("ramp", 0.1, 0.5, velocity=-0.02),
        SurfaceSegment("sinusoid", 0.3, 2.0, amplitude=0.005, frequency=1.5, phase=1.0))),
}


@pytest.mark.parametrize("kind", sorted(_KINDS))
@pytest.mark.parametrize("dt", [0.5, 0.25, 1.3])
def test_delayed_is_the_same_motion_later_for_every_kind(kind, dt):
    surf = _KINDS[kind]
    later = surf.delayed(dt)
    for t in [i * 0.01 for i in range(-50, 300)]:
        assert later.position(t + dt) == pytest.approx(surf.position(t), abs=1e-12), t
        assert later.velocity(t + dt) == pytest.approx(surf.velocity(t), abs=1e-12), t
    assert later.position(0.0) == surf.position(0.0) == 0.6      # still where it was at t = 0
    assert later.direction() == surf.direction()
    assert all(b == pytest.approx(a + dt) for a, b in zip(surf.breakpoints(), later.breakpoints()))
    assert surf.delayed(0.0) is surf
    with pytest.raises(ValueError, match="dt"):
        surf.delayed(float("nan"))


def test_sinusoid_surface_under_hil_run_and_offline_agree():
    # The bug this replaces: hil run's shift left the sinusoid unshifted (0.69 m vs 0.71 m at 0.25 s).
    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.sim_node.plant import ArmPlant
    exp = load_experiment("fig9", ["sim.surface={kind: sinusoid, offset: 0.70, sin_amplitude: 0.01, "
                                   "sin_frequency: 1.0}", "tare_at_start=false"])
    rig = exp.sim_config().surface
    assert rig.position(exp.settle_s + 0.25) == pytest.approx(0.71, abs=1e-12)
    assert rig.position(0.25) == pytest.approx(0.70, abs=1e-12)      # still during the settle
    plant = ArmPlant(surface=exp.sim.surface.delayed(exp.settle_s))    # what the offline harness hands
    assert plant.surface.position(exp.settle_s + 0.25) == rig.position(exp.settle_s + 0.25)
