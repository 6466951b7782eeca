"""Issue 12's robustness grid, a representative subset (the whole grid: bench/robustness.py).

The default preset on surfaces and rigs its model does not know (the controller's ``model`` stays
Appendix A's: Kr 9e5), offline harness (hil/offline.py: the shipped experiment files, the corrected
plant in lockstep) with the stack's sensed-force noise.  Per point: no safe stop (controller fault
or |^C F| beyond the experiments' 60 N limit), Fig 8 never out of contact while the surface moves
at constant speed, Fig 9 never out of contact.
"""
from dataclasses import replace

import numpy as np
import pytest

from hybrid_hil.hil.offline import STACK_FORCE_NOISE, experiment, run_offline
from hybrid_hil.sim_node.plant import FrictionParams, PlantParams

FORCE_LIMIT = 60.0


def plant_at(kr: float, friction: float = 1.0, mass: float = 1.0) -> PlantParams:
    base = PlantParams()
    fr = base.friction
    return replace(base, Kr=kr, I1_coeffs=tuple(mass * c for c in base.I1_coeffs), M2=base.M2 * mass,
                   M3=base.M3 * mass,
                   friction=FrictionParams(tau_c=tuple(friction * x for x in fr.tau_c),
                                           tau_s=tuple(friction * x for x in fr.tau_s),
                                           viscous=fr.viscous, stick_band=fr.stick_band))


def check_point(rate, kr, friction=1.0, mass=1.0, seed=0, which=("fig8", "fig9")):
    plant = plant_at(kr, friction, mass)
    for name in which:
        exp = experiment(name)
        run = run_offline("default", exp, rate, plant_params=plant, force_noise=STACK_FORCE_NOISE, seed=seed)
        assert not run.fault.any(), f"{name}: controller fault"
        assert np.abs(run.f_C).max() <= FORCE_LIMIT, f"{name}: safe stop on the force limit"
        if name == "fig8":
            s = exp.surface
            m = (run.t >= s.ramp_start + s.ramp_accel_time) & (run.t <= s.ramp_end - s.ramp_accel_time)
            lost = np.count_nonzero(~run.contact[m])
            assert lost == 0, f"fig8: {lost} ticks out of contact at constant speed"
        else:
            assert run.summary()["contact_lost_s"] == 0.0, "fig9: out of contact"


@pytest.mark.parametrize("kr, seed", [(3e6, 0), (3e6, 1)])
def test_1khz_on_a_surface_three_times_stiffer_than_the_model(kr, seed):
    """Before the stiffness and damping_adaptive stages: Fig 8 out of contact ~1 s, Fig 9 ~1.4 s."""
    check_point(1000.0, kr, seed=seed)


def test_1khz_soft_surface_light_rig():
    check_point(1000.0, 3e5, friction=0.7, mass=0.8)


@pytest.mark.parametrize("kr", [3e5, 3e6])
def test_120hz_soft_and_stiff_surfaces(kr):
    check_point(120.0, kr)


def test_120hz_friction_above_the_model_heavy_rig():
    """Friction x1.3, masses x1.2: friction_ff_slow feeds 1.15 x the model's friction forward."""
    check_point(120.0, 9e5, friction=1.3, mass=1.2, which=("fig9",))


@pytest.mark.parametrize("rate", [250.0, 500.0])
def test_250_and_500hz_stiff_surface(rate):
    check_point(rate, 3e6)


@pytest.mark.parametrize("friction, mass, seed", [(1.3, 1.2, 0), (1.0, 0.8, 4), (1.0, 1.2, 0)])
def test_1khz_friction_and_masses_off_the_model(friction, mass, seed):
    """Fig 8 at the model's stiffness with friction or masses off the model: before motion_gains
    the hand bounced off the receding surface for 24-59 ms at constant speed (the ~60 Hz contact
    mode, which sliding joints leave to the controller's damping; docs/controller.md)."""
    check_point(1000.0, 9e5, friction=friction, mass=mass, seed=seed, which=("fig8",))


@pytest.mark.xfail(strict=True, reason="1 kHz, Kr 3e6, friction x1.3, wrist seed 3: Fig 8 bounces off for 0.67 s "
                                       "at constant speed (12 of the grid's 162 1 kHz points, all at Kr 3e6: the "
                                       "~400 Hz hand mode, undamped in the plant, driven by the encoders' "
                                       "quantization while the joints slide); docs/controller.md")
def test_1khz_stiff_surface_friction_above_the_model():
    check_point(1000.0, 3e6, friction=1.3, seed=3, which=("fig8",))
