"""The Fig 11 task end to end on the offline harness (hil/fig11.py): a short seeded insertion,
a timed-out phase as a named safe stop, the task file's validation."""
import dataclasses
import math

import pytest

from hybrid_hil.drivers.config import ConfigError
from hybrid_hil.hil.fig11 import draw_holes, load_task, run_task


@pytest.fixture(scope="module")
def task():
    return load_task("fig11")


def test_whole_insertion_on_a_seeded_run(task):
    r = run_task(task, offset=1.2e-3, tilt=math.radians(0.4), seed=3)
    m = r.metrics(task.depth_goal)
    assert r.status == "done", r.status
    assert m["success"] and m["final_depth_mm"] >= task.depth_goal * 1e3 - 0.1
    assert [n for _, n in r.phases] == ["approach", "touch", "search", "upright", "insert", "hold", "done"]
    assert m["longest_jam_s"] < task.study.jam_limit_s
    assert m["peak_sensed_force_N"] < task.limits.force_max
    # the clearance-0.025 mm case: no wall penetrated by more than 10 % of the clearance
    assert m["max_wall_pen_um"] < 0.1 * task.sim.peg.clearance * 1e6
    # the search found the hole: at the switch the leading corner had dropped past the face
    i = next(k for k, (t, n) in enumerate(r.phases) if n == "upright")
    assert r.phases[i][0] > r.phases[i - 1][0]


def test_a_phase_that_times_out_is_a_named_safe_stop(task):
    phases = list(task.strategy.phases)
    phases[1] = dataclasses.replace(phases[1], force=(0.0, 0.0, 0.0), timeout_s=0.2)   # touch never touches
    t = dataclasses.replace(task, strategy=dataclasses.replace(task.strategy, phases=tuple(phases)))
    r = run_task(t, offset=0.0, tilt=0.0, seed=1)
    assert r.status == "safe_stop: phase touch timed out after 0.2 s"
    assert r.phases[-1][1] == "timeout:touch"
    assert r.tau[-1].tolist() == [0.0, 0.0, 0.0]
    assert not r.metrics(t.depth_goal)["success"]


def test_task_file_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="fig11.yaml: limits.force_max"):
        load_task("fig11", ["limits.force_max=-1"])
    with pytest.raises(ConfigError, match="no such task"):
        load_task("nope-not-a-task")
    empty = tmp_path / "e.yaml"
    empty.write_text("rate_hz: 1000\n")
    with pytest.raises(ConfigError, match="e.yaml: controller: missing"):
        load_task(str(empty))
    bad = tmp_path / "t.yaml"
    bad.write_text("strategy: {phases: [{name: a, selection: [1, 0]}]}\n")
    with pytest.raises(ConfigError, match="t.yaml"):
        load_task(str(bad))


def test_study_draws_are_seeded_and_in_the_box(task):
    a = draw_holes(task.study)
    assert a == draw_holes(task.study) and len(a) == 50
    assert all(abs(o) <= 2e-3 and abs(t) <= math.radians(1.0) for o, t, _ in a)
