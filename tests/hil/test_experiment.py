"""Experiment files: the shipped runs load, overrides apply, bad values are refused with key paths."""
import pytest

from hybrid_hil.drivers.config import ConfigError
from hybrid_hil.hil.experiment import load_experiment, shipped_experiments
from hybrid_hil.hil.trajectory import Sinusoid, Step


def test_shipped_experiments_load_and_describe_the_paper():
    names = shipped_experiments()
    assert {"fig7", "fig7-1n", "fig7-10n", "fig8", "fig9", "fig10"} <= set(names)
    for name in names:
        exp = load_experiment(name)
        assert exp.controller_params().selection == (1, 0)
    fig9 = load_experiment("fig9")
    force, y = fig9.trajectory.force[0], fig9.trajectory.position[1]
    assert isinstance(force, Step) and (force.before, force.after, force.at) == (10.0, 20.0, 1.0)   # eq (17a)
    assert isinstance(y, Sinusoid)
    assert y.value_at(0.0) == pytest.approx(0.0) and y.value_at(4 / 3) == pytest.approx(0.60)    # eq (17b)
    assert load_experiment("fig8").sim.surface.ramp_velocity == pytest.approx(0.0065)


def test_overrides_and_derived_rig_config():
    exp = load_experiment("fig8", ["rate_hz=120", "sim.plant.Kr=3e6", "preset=paper"])
    assert exp.rate_hz == 120 and exp.sim.plant.Kr == 3e6
    sim = exp.sim_config()
    assert sim.node.rate_hz == 120
    # the surface's times are experiment time; the rig's clock includes the tare's ticks and the settle
    assert exp.tare_enabled() and not exp.tare_enabled(external=True)
    assert exp.plant_time_offset() == pytest.approx(exp.tare_samples / 120 + exp.settle_s)
    assert sim.surface.ramp_start == pytest.approx(exp.sim.surface.ramp_start + exp.plant_time_offset())
    assert exp.sim_config(external=True).surface.ramp_start == pytest.approx(exp.sim.surface.ramp_start + exp.settle_s)
    off = load_experiment("fig8", ["tare_at_start=false"])
    assert not off.tare_enabled() and off.plant_time_offset() == off.settle_s
    assert sim.start.c_y == pytest.approx(0.30)
    params = exp.controller_params()
    assert params.rate_hz == 120 and params.position.kp == (460.0, 1650.0)


@pytest.mark.parametrize("override, message", [
    ("rate_hz=2000", "rate_hz: 2000 Hz needs more than 70% of a 1 Mbit/s"),
    ("selection=[1, 2]", "selection: entries must be 0 or 1"),
    ("sim.plant.Kr=-1", "sim.plant.Kr: must be finite and >= 0"),
    ("limits.joint_q1=[1, 0]", "limits.joint_q1: lower bound"),
    ("trajectory.force=[]", "trajectory"),
    ("preset=fast", "preset: 'fast' is not one of"),
    ("unknown_key=1", "unknown_key: unknown key"),
])
def test_bad_values_are_refused_with_the_key_path(override, message):
    with pytest.raises(ConfigError) as exc:
        load_experiment("fig9", [override])
    assert message in str(exc.value) and str(exc.value).startswith("fig9.yaml: ")
    assert "\n" not in str(exc.value)


def test_unknown_experiment_lists_the_shipped_ones(tmp_path):
    with pytest.raises(ConfigError, match="shipped: .*fig9"):
        load_experiment("fig99")
    bad = tmp_path / "bad.yaml"
    bad.write_text("rate_hz: [1000\n")
    with pytest.raises(ConfigError, match="bad.yaml: line"):
        load_experiment(str(bad))


def test_overrides_metadata_round_trip_keeps_values_with_spaces():
    from hybrid_hil.drivers.config import ConfigError
    from hybrid_hil.hil.experiment import overrides_from_metadata, overrides_to_metadata
    sets = ["sim.surface={kind: ramp, ramp_velocity: 0.01}", "frame.origin=[0.0, -0.1325]", "rate_hz=120"]
    text = overrides_to_metadata(sets)
    assert isinstance(text, str) and overrides_from_metadata(text) == sets
    assert overrides_from_metadata("") == [] and overrides_to_metadata([]) == "[]"
    assert overrides_from_metadata("rate_hz=120 preset=paper") == ["rate_hz=120", "preset=paper"]  # old files
    exp = load_experiment("fig8", overrides_from_metadata(text))
    assert exp.sim.surface.ramp_velocity == 0.01 and exp.frame.origin == (0.0, -0.1325)
    for bad in ("[1, 2]", "[not json"):
        with pytest.raises(ConfigError, match="overrides"):
            overrides_from_metadata(bad)
