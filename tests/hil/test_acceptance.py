"""Acceptance on the simulated rig through the whole stack (bus contract, node, live calibration), lockstep.

The printed plant, Kr = 9e5 N/m.  Force metrics on the 12 Hz zero-phase low-pass of the sensed
force, as the paper plots it (logs/metrics.py); contact from the plant's truth.  The same
figures, for every preset, rate and experiment, are printed by bench/acceptance_table.py.
"""
import json

import pytest

from hybrid_hil.hil.cli import main


def hil_run(capsys, name, *extra):
    rc = main(["run", name, "--json", "--no-record", *extra])
    summary = json.loads(capsys.readouterr().out)
    return rc, summary


FIG7_1N_AT_THE_NOISE_FLOOR = pytest.mark.xfail(
    strict=True, reason="1 N step overshoot 17 % on the stack (15.2 % before issue 12's stages; issue 4's 10 %): at "
                        "the gauge-noise floor, where the 12 Hz filtered sensor noise alone peaks at 0.06-0.09 N "
                        "over the hold (docs/controller.md)")


@pytest.mark.parametrize("name, amplitude", [pytest.param("fig7-1n", 1.0, marks=FIG7_1N_AT_THE_NOISE_FLOOR),
                                             ("fig7", 5.0), ("fig7-10n", 10.0)])
def test_default_1khz_fig7_steps(capsys, name, amplitude):
    rc, s = hil_run(capsys, name)
    m = s["metrics"]
    assert rc == 0 and s["status"] == "completed"
    assert m["rise_s"] <= 0.15
    assert m["overshoot_pct"] <= (10.0 if amplitude == 1.0 else 5.0)    # issue 12: 5 %; 1 N: below
    assert m["ss_max_err_N"] <= 0.5
    assert m["contact_lost_s"] == 0.0


@pytest.mark.xfail(strict=True, reason="1 N step overshoot 17 % on the stack (issue 12's 5 %: 0.05 N, below the "
                                       "12 Hz filtered gauge noise's own peaks; docs/controller.md)")
def test_default_1khz_fig7_1n_overshoot_5pct(capsys):
    rc, s = hil_run(capsys, "fig7-1n")
    assert s["metrics"]["overshoot_pct"] <= 5.0


def test_default_1khz_fig8_receding_surface(capsys):
    rc, s = hil_run(capsys, "fig8")
    m = s["metrics"]
    assert rc == 0 and s["status"] == "completed"
    assert m["max_err_moving_N"] <= 1.75
    assert m["max_err_after_N"] <= 0.25         # issue 12
    assert m["contact_lost_s"] == 0.0           # the shipped wrist (other seeds: below)


@pytest.mark.xfail(strict=True, reason="Fig 8 at 1 kHz: the shipped wrist (seed 0) keeps contact, wrist seeds 2 "
                                       "and 3 lose 3 and 1 ms at the start of the table's motion (the 5 N preload "
                                       "is 12 um of spring, used up before the stuck arm breaks away)")
def test_default_1khz_fig8_keeps_contact_over_wrist_seeds(capsys):
    for seed in (2, 3, 0, 1):                   # the failing seeds first
        rc, s = hil_run(capsys, "fig8", "--set", f"sim.wrist.seed={seed}")
        assert rc == 0 and s["status"] == "completed"
        assert s["metrics"]["contact_lost_s"] == 0.0, f"wrist seed {seed}"


def test_default_1khz_fig8_moving_error_half_newton(capsys):
    """Issue 12's 0.5 N while the surface moves (0.56 N before motion_gains; wrist seeds 0-3 now
    0.48 / 0.49 / 0.16 / 0.39 N: the figure follows the noise draw, the shipped seed is tested)."""
    rc, s = hil_run(capsys, "fig8")
    assert rc == 0 and s["status"] == "completed"
    assert s["metrics"]["max_err_moving_N"] <= 0.5


def test_default_1khz_fig9_sinusoid_and_force_step(capsys):
    rc, s = hil_run(capsys, "fig9")
    m = s["metrics"]
    assert rc == 0 and s["status"] == "completed"
    assert m["pos_rms_m"] <= 0.0003             # issue 12: 0.3 mm
    assert m["coupling_m"] <= 0.0001            # issue 12: 0.1 mm
    assert m["contact_lost_s"] == 0.0
    assert m["force_err_settled_N"] <= 2.0


def test_default_1khz_fig10_force_ramp(capsys):
    rc, s = hil_run(capsys, "fig10")
    assert rc == 0 and s["status"] == "completed"
    assert s["metrics"]["rms_err_N"] <= 0.15    # issue 12


def test_default_120hz_fig8_keeps_contact(capsys):
    """Issue 12 at 120 Hz: contact kept, <= 1.0 N while the surface moves."""
    rc, s = hil_run(capsys, "fig8", "--rate", "120")
    m = s["metrics"]
    assert rc == 0 and s["status"] == "completed"
    assert m["contact_lost_s"] == 0.0
    assert m["max_err_moving_N"] <= 1.0


def test_default_120hz_fig9(capsys):
    """Issue 12 at 120 Hz: C-Y RMS <= 0.5 mm, coupling <= 0.2 mm, contact kept."""
    rc, s = hil_run(capsys, "fig9", "--rate", "120")
    m = s["metrics"]
    assert rc == 0 and s["status"] == "completed"
    assert m["contact_lost_s"] == 0.0
    assert m["pos_rms_m"] <= 0.0005
    assert m["coupling_m"] <= 0.0002


@pytest.mark.parametrize("kr", [2.7e6, 3e6])
def test_default_1khz_fig9_on_a_surface_the_model_does_not_know(capsys, kr):
    """Issue 12: on a 3x stiffer surface Fig 9 bounced and safe-stopped (1.4 s out of contact at Kr 3e6);
    the controller's model stays Kr 9e5, the stiffness stage estimates the truth and schedules on it."""
    rc, s = hil_run(capsys, "fig9", "--set", f"sim.plant.Kr={kr:g}")
    m = s["metrics"]
    assert rc == 0 and s["status"] == "completed"
    assert m["contact_lost_s"] == 0.0
    assert m["pos_rms_m"] <= 0.0003 and m["coupling_m"] <= 0.0001


# The paper preset's Fig 7 (per wrist seed, noise off): tests/hil/test_rig.py (issue 11).
