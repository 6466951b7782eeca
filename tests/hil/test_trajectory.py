import math

import pytest
from hypothesis import given, strategies as st

from hybrid_hil.drivers.config import ConfigError, build
from hybrid_hil.hil.trajectory import (Constant, Ramp, Segment, Sequence, Sinusoid, Step, TaskTrajectory, from_mapping,
                            rate, value)

finite = st.floats(-1e3, 1e3, allow_nan=False)


def test_constant_and_step():
    c = Constant(value=0.3)
    assert value(c, -1.0) == 0.3 and rate(c, 5.0) == 0.0
    s = Step(before=10.0, after=20.0, at=1.0)   # eq (17a)
    assert value(s, 0.999) == 10.0
    assert value(s, 1.0) == 20.0
    assert rate(s, 1.0) == 0.0


def test_ramp_holds_outside_and_has_constant_rate():
    r = Ramp(start_value=2.0, end_value=12.0, t0=0.5, t1=2.5)   # Fig 10
    assert value(r, 0.0) == 2.0 and value(r, 3.0) == 12.0
    assert value(r, 1.5) == pytest.approx(7.0)
    assert rate(r, 1.5) == pytest.approx(5.0)
    assert rate(r, 0.4) == 0.0 and rate(r, 2.5) == 0.0


def test_sinusoid_is_eq17b():
    y = Sinusoid(offset=0.30, amplitude=-0.30, omega=0.75 * math.pi)
    assert value(y, 0.0) == pytest.approx(0.0)
    assert value(y, 4.0 / 3.0) == pytest.approx(0.60)
    assert rate(y, 0.0) == pytest.approx(0.0)
    # rate(t) is d value / dt
    t, h = 0.7, 1e-6
    assert rate(y, t) == pytest.approx((value(y, t + h) - value(y, t - h)) / (2 * h), rel=1e-6)


@given(a=finite, b=finite, w=st.floats(0, 50), phi=finite, t=st.floats(-10, 10))
def test_sinusoid_rate_matches_numeric_derivative(a, b, w, phi, t):
    y = Sinusoid(offset=a, amplitude=b, omega=w, phase=phi)
    h = 1e-5
    num = (value(y, t + h) - value(y, t - h)) / (2 * h)
    assert rate(y, t) == pytest.approx(num, abs=1e-4 * (1 + abs(b) * w * w))


def test_sequence_hands_over_at_start_times():
    seq = Sequence(segments=(Segment(0.0, Constant(value=1.0)),
                             Segment(1.0, Ramp(start_value=1.0, end_value=3.0, t0=1.0, t1=2.0)),
                             Segment(2.0, Constant(value=0.0))))
    assert value(seq, -1.0) == 1.0          # before the first start: the first segment
    assert value(seq, 0.5) == 1.0
    assert value(seq, 1.5) == pytest.approx(2.0)
    assert rate(seq, 1.5) == pytest.approx(2.0)
    assert value(seq, 2.0) == 0.0 and rate(seq, 2.5) == 0.0


@pytest.mark.parametrize("make, field", [
    (lambda: Ramp(t0=1.0, t1=1.0), "t1"),
    (lambda: Sinusoid(omega=-1.0), "omega"),
    (lambda: Constant(value=math.nan), "value"),
    (lambda: Step(at=math.inf), "at"),
    (lambda: Sequence(segments=()), "segments"),
    (lambda: Sequence(segments=(Segment(1.0), Segment(0.5))), "segments"),
    (lambda: Constant(kind="step"), "kind"),
])
def test_validation_names_the_field(make, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        make()


def test_yaml_loader_builds_tagged_union():
    data = {"position": [{"kind": "constant"}, {"kind": "sinusoid", "offset": 0.3, "amplitude": -0.3,
                                                 "omega": 2.356}],
            "force": [{"kind": "sequence", "segments": [
                {"start": 0.0, "shape": {"kind": "constant", "value": 10.0}},
                {"start": 1.0, "shape": {"kind": "step", "before": 10.0, "after": 20.0, "at": 1.0}}]},
                {"kind": "constant"}]}
    tt = build(TaskTrajectory, data)
    x_d, xd_d, f_d = tt.sample(1.2)
    assert f_d == (20.0, 0.0)
    assert x_d[1] == pytest.approx(0.3 - 0.3 * math.cos(2.356 * 1.2))
    with pytest.raises(ConfigError, match="kind"):
        build(TaskTrajectory, {"position": [{"kind": "spiral"}, {"kind": "constant"}],
                               "force": [{"kind": "constant"}, {"kind": "constant"}]})


def test_from_mapping_matches_loader():
    m = {"kind": "sequence", "segments": [{"start": 0.0, "shape": {"kind": "ramp", "start_value": 0.0,
                                                                    "end_value": 1.0, "t0": 0.0, "t1": 1.0}}]}
    tr = from_mapping(m)
    assert value(tr, 0.25) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="kind"):
        from_mapping({"kind": "bogus"})


def test_task_trajectory_needs_matching_lengths():
    with pytest.raises(ValueError, match="^force:"):
        TaskTrajectory(position=(Constant(),), force=(Constant(), Constant()))
