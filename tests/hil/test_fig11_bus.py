"""``hil run fig11``: the peg-in-hole task on the bus (the 3-joint node a real peer), recorded and replayed."""
import json

import pytest

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.hil import cli
from hybrid_hil.logs.reader import LogReader
from hybrid_hil.logs.replay import load, summarize

# a short seeded run: the true hole 1.9 mm to the search's side, so the corner finds it after ~0.6 mm
SHORT = ["--set", "hole_offset=-0.0019", "--set", "seed=5"]


def _run(capsys, *argv):
    rc = cli.main(["run", "fig11", "--quiet", "--json", *argv])
    out = capsys.readouterr()
    return rc, json.loads(out.out.strip().splitlines()[-1]), out.err


# the tests that read `inserted` share one worker under `-n N --dist loadgroup`: its two fig11 runs
# (the module's most expensive set-up) are then made once per suite, not once per worker
INSERTED = pytest.mark.xdist_group("fig11-inserted")


@pytest.fixture(scope="module")
def inserted(tmp_path_factory):
    """Two runs of the same seeded insertion: one recorded, one not."""
    import io
    from contextlib import redirect_stderr, redirect_stdout
    d = tmp_path_factory.mktemp("fig11")
    out = []
    for extra in (["--out", str(d / "run.mcap")], ["--no-record"]):
        buf = io.StringIO()
        with redirect_stdout(buf), redirect_stderr(io.StringIO()):
            rc = cli.main(["run", "fig11", "--quiet", "--json", *SHORT, *extra])
        out.append((rc, json.loads(buf.getvalue().strip().splitlines()[-1])))
    return d / "run.mcap", out


@INSERTED
def test_hil_run_fig11_inserts_to_the_set_depth(inserted):
    _, runs = inserted
    rc, s = runs[0]
    assert rc == 0 and s["status"] == "completed"
    m = s["metrics"]
    assert m["success"] and m["task_status"] == "done"
    assert m["final_depth_mm"] >= m["depth_goal_mm"] - 0.1
    assert m["peak_sensed_force_N"] < 60.0
    assert m["max_wall_pen_um"] < 2.5          # 10 % of the 25 um clearance
    names = [p.split(" ", 1)[1] for p in s["phases"]]
    assert names == ["approach", "touch", "search", "upright", "insert", "hold", "done"]
    # every frame went over the 3-joint FD cycle, E2E-checked, none rejected
    assert s["e2e"]["SensorsFD3"]["ok"] >= s["cycles"] and s["counters"]["e2e_errors"] == 0
    assert "JointEncoders" not in s["e2e"] or s["e2e"]["JointEncoders"]["ok"] == 0


@INSERTED
def test_the_seeded_lockstep_run_is_deterministic(inserted):
    _, ((_, a), (_, b)) = inserted
    keys = ("final_depth_mm", "time_to_depth_s", "insert_time_s", "peak_sensed_force_N", "max_wall_pen_um")
    assert {k: a["metrics"][k] for k in keys} == {k: b["metrics"][k] for k in keys}
    assert a["cycles"] == b["cycles"]


@INSERTED
def test_the_recording_and_its_replay_show_the_task(inserted, tmp_path):
    from hybrid_hil.hil.replay import hooks
    rep0 = load(inserted[0], hooks=hooks())
    assert rep0.experiment.name == "fig11" and rep0.experiment.settle_s == 0.0
    path, ((_, s),) = inserted[0], inserted[1][:1]
    rep = rep0
    assert {"task", "peg_truth", "controller", "wrench", "canfd_rx", "canfd_tx"} <= set(rep.messages)
    summ = summarize(rep)
    assert summ["experiment_error"] is None and summ["experiment"]["name"] == "fig11"
    assert summ["metrics"] == {}             # no 2-DOF figure metrics for a task: its own, below
    task = summ["task"]
    for k in ("success", "final_depth_mm", "time_to_depth_s", "insert_time_s", "max_wall_pen_um"):
        assert task[k] == pytest.approx(s["metrics"][k], rel=1e-9, abs=1e-9), k
    assert task["phases"][-1].endswith("hold")
    ticks = [p[0] for _, p in rep.messages["task"]]
    assert ticks == [p[0] for _, p in rep.messages["controller"]]   # the loop's tick, cycle by cycle
    # the moment is recorded (the wrench's Mz) and the controller state has 3 task DOFs
    assert any(abs(p[5]) > 0.0 for _, p in rep.messages["wrench"])
    assert len(rep.messages["controller"][0][1][1]) == 3
    # S as each phase set it (approach / hold: position; touch..upright: force along X; insert: all force)
    assert {tuple(p[1]) for _, p in rep.messages["controller"]} == {(0, 0, 0), (1, 0, 0), (1, 1, 1)}
    rc = cli.main(["replay", str(path), "--plot", str(tmp_path)])
    assert rc == 0 and (tmp_path / "fig11.png").stat().st_size > 10_000
    rc = cli.main(["replay", str(path), "--csv", str(tmp_path / "csv")])
    assert rc == 0
    peg = (tmp_path / "csv" / "peg_truth.csv").read_text().splitlines()
    assert peg[0].startswith("t [s],tip_x [m]") and len(peg) > s["cycles"]
    assert (tmp_path / "csv" / "task.csv").read_text().splitlines()[-1].endswith(",hold")


@INSERTED
def test_rerun_of_a_task_run_is_refused_with_one_line(inserted, capsys):
    path = inserted[0]
    rc = cli.main(["replay", str(path), "--rerun"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "task run" in err[0]


def test_a_phase_timeout_is_the_safe_stop_named_after_the_phase(capsys, tmp_path):
    path = tmp_path / "t.mcap"
    rc, s, _ = _run(capsys, "--set", "strategy.phases.touch.timeout_s=0.05", "--out", str(path))
    assert rc == 3
    assert s["status"] == "safe_stop: phase touch timed out after 0.05 s"
    stop = [e for e in s["events"] if e.startswith("safe stop")]
    assert len(stop) == 1 and "phase touch timed out" in stop[0]
    # zero torque + disable on the bus, and the recording closed with the event in it
    c = load_contract()
    tx = [(m.data) for m in LogReader(path) if m.key == "canfd_tx"]
    cmds = [c["ActuatorCommand3"].unpack(d[5]) for d in tx if d[0] == c["ActuatorCommand3"].frame_id]
    en, _, t1, t2, t3 = cmds[-1]
    assert en == 0 and (t1, t2, t3) == (0.0, 0.0, 0.0)
    requests = [c["DeviceControl"].unpack(d[5])[0] for d in tx if d[0] == c["DeviceControl"].frame_id]
    assert requests[-1] == 2    # disable
    rep = load(path)
    assert rep.report.complete
    assert any("phase touch timed out" in p[2] for _, p in rep.messages["events"])
    assert summarize(rep)["task"]["status"].startswith("safe stop: phase touch timed out")


def test_running_out_of_time_before_the_task_ends_is_a_safe_stop(capsys):
    rc, s, _ = _run(capsys, "--duration", "0.3", "--no-record")
    assert rc == 3
    assert s["speed_x_cpu"] > 0 and set(s) >= {"speed_x_realtime", "speed_x_cpu"}   # as every hil run --json
    assert s["status"] == "safe_stop: duration_s (0.3 s) reached in phase approach before the task ended"
    assert s["metrics"]["success"] is False


def test_a_rate_over_the_bus_budget_is_refused_with_one_line(capsys):
    rc = cli.main(["run", "fig11", "--rate", "5000", "--no-record", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("hil: error: fig11.yaml: rate_hz: bus budget: 5000 Hz of the 3-joint cycle")


@pytest.mark.parametrize("argv, word", [(["--clock", "wall"], "lockstep"), (["--preset", "paper"], "--preset"),
                                        (["--live"], "--live"), (["-i", "virtual", "-c", "x"], "embedded"),
                                        (["--bitrate", "500000"], "--bitrate"), (["--bus-option", "x=1"], "--bus-option"),
                                        (["--live-rate", "5"], "--live-rate"), (["--live-host", "0.0.0.0"], "--live-host")])
def test_the_task_refuses_what_it_cannot_run(capsys, argv, word):
    rc = cli.main(["run", "fig11", *argv, "--no-record", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and word in err[0]


def test_hil_sweep_runs_a_task_study(tmp_path, capsys):
    """A study over the task (its points as `hil run fig11` runs them): completed rows with the task's metrics."""
    study = tmp_path / "holes.yaml"
    study.write_text("experiment: fig11\nbounds: {max_wall_pen_um: 2.5}\n"
                     "points:\n  - {hole_offset: -0.0019, seed: 1}\n  - {hole_offset: -0.0015, seed: 2}\n")
    rc = cli.main(["sweep", str(study), "--workers", "1", "--out", str(tmp_path / "out"), "--quiet", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0
    rows = out["rows"]
    assert [r["status"] for r in rows] == ["completed", "completed"]
    assert all(r["success"] and r["within_bounds"] and r["final_depth_mm"] >= 9.9 for r in rows)
    assert cli.main(["sweep", "fig11-holes", "--dry-run"]) == 0


# ------------------------------------------------------------------------------------------
# review: bad input to the task is one line and exit 2 (before any rig starts), never ignored
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sets, expect", [
    (["strategy.phases.nosuch.timeout_s=1"],
     "strategy.phases.nosuch: no such phase (the task's phases: approach, touch, search, upright, insert, hold)"),
    (["strategy.phases=5"], "strategy.phases: expected a list, got int 5"),
    # the strategy replaced, then one phase set (found by the fuzz test: was a KeyError traceback)
    (["strategy=null", "strategy.phases.approach=1"],
     "strategy.phases.touch: missing after the overrides (the task's phases: approach, touch, search"),
    (["strategy.phases.touch.timeout_s=nan"], "strategy.phases[1].timeout_s: nan is not a finite number"),
    (["depth_goal=-0.01"], "depth_goal: must be finite and > 0, got -0.01"),
    (["depth_goal=0.03"], "depth_goal: 0.03 m is not inside the hole (sim.peg.hole_depth = 0.025 m)"),
    (["duration_s=0"], "duration_s: must be finite and in (0, 1e+07], got 0.0"),
    (["duration_s=-1"], "duration_s: must be finite and in (0, 1e+07], got -1.0"),
    (["duration_s=1e-5"], "duration_s: 1e-05 s is shorter than one control period (1/1000 s)"),
    (["seed=-1"], "seed: must be >= 0, got -1"),
    (["wrist.seed=-1"], "wrist.seed: set by the task's top-level seed (--set seed=N); give it there"),
    (["controller.rate_hz=500"], "controller.rate_hz: set by the task's top-level rate_hz"),
    (["controller.selection=[1, 1, 1]"], "controller.selection: set by each phase's selection"),
    (["strategy.phases.touch.controller.selection=[1, 1, 1]"], "strategy.phases.touch.controller.selection: set by"),
    (["controller.stages.stiffness.memory_s=garbage"], "controller.stages.stiffness.memory_s: expected a number"),
    # a true hole turned onto the peg's start (was: "no_load_samples: load 0 saturates gauge 0" from the tare)
    (["hole_tilt=1.5"], "start.pose: the peg would start in contact with the block"),
    (["hole_tilt=-0.5"], "start.pose: the peg would start in contact with the block"),
    (["start.pose=[0.001, 0.005, 0.0]"], "start.pose: the peg would start in contact with the block"),
])
def test_bad_task_values_are_one_line(capsys, sets, expect):
    argv = ["run", "fig11", "--no-record", "--quiet"]
    for s in sets:
        argv += ["--set", s]
    rc = cli.main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and len(err) == 1 and err[0].startswith("hil: error: fig11.yaml: "), (rc, err)
    assert expect in err[0], err[0]


def test_the_shipped_task_and_a_changed_rate_still_load():
    from hybrid_hil.hil.fig11 import load_task
    assert load_task("fig11").controller.rate_hz == 1000.0
    task = load_task("fig11", ["rate_hz=2000", "strategy.phases.touch.timeout_s=0.5"])
    assert task.rate_hz == 2000.0 and task.strategy.phases[1].timeout_s == 0.5
    assert task.controller_params((1, 0, 0)).rate_hz == 2000.0


# ------------------------------------------------------------------------------------------
# review: an exception in the strategy or in the 3-joint node mid-run is the one safe stop
# ------------------------------------------------------------------------------------------
def _assert_safe_stopped(path, reason):
    c = load_contract()
    tx = [m.data for m in LogReader(path) if m.key == "canfd_tx"]
    cmds = [c["ActuatorCommand3"].unpack(d[5]) for d in tx if d[0] == c["ActuatorCommand3"].frame_id]
    en, _, t1, t2, t3 = cmds[-1]
    assert en == 0 and (t1, t2, t3) == (0.0, 0.0, 0.0)
    requests = [c["DeviceControl"].unpack(d[5])[0] for d in tx if d[0] == c["DeviceControl"].frame_id]
    assert requests[-1] == 2    # disable
    rep = load(path)
    assert rep.report.complete
    assert summarize(rep)["task"]["status"].startswith(f"safe stop: {reason}")


def test_an_exception_in_the_strategy_mid_run_is_the_safe_stop(capsys, tmp_path, monkeypatch):
    from hybrid_hil.hil import taskloop
    orig, n = taskloop.StrategyTask.step, [0]

    def step(self, *a):
        n[0] += 1
        if n[0] == 60:
            raise RuntimeError("injected strategy fault")
        return orig(self, *a)
    monkeypatch.setattr(taskloop.StrategyTask, "step", step)
    path = tmp_path / "s.mcap"
    rc, s, _ = _run(capsys, "--out", str(path))
    assert rc == 3 and s["cycles"] == 59
    assert s["status"] == "safe_stop: exception in the control cycle: RuntimeError: injected strategy fault"
    stop = [e for e in s["events"] if e.startswith("safe stop")]
    assert len(stop) == 1
    # the last cycles name every DOF of the task: F = (Fx, Fy, M), X = (x, y, theta), tau = (tau1..3)
    import re
    cyc = re.findall(r"F=\(([^)]*)\) X=\(([^)]*)\) tau=\(([^)]*)\)", stop[0])
    assert len(cyc) == 5 and all(len(part.split(",")) == 3 for c in cyc for part in c)
    _assert_safe_stopped(path, "exception in the control cycle: RuntimeError: injected strategy fault")


def test_an_exception_in_the_3_joint_node_mid_run_is_the_safe_stop(capsys, tmp_path, monkeypatch):
    from hybrid_hil.hil import taskloop
    from hybrid_hil.sim_node import node3
    armed, n = [False], [0]
    orig_truth = taskloop.PegTruthLog.__call__

    def truth(self, *a):
        armed[0] = self.armed
        return orig_truth(self, *a)
    orig_sense = node3.SimNode3._sense

    def sense(self, *a, **k):
        if armed[0]:
            n[0] += 1
            if n[0] == 100:
                raise RuntimeError("injected node fault")
        return orig_sense(self, *a, **k)
    monkeypatch.setattr(taskloop.PegTruthLog, "__call__", truth)
    monkeypatch.setattr(node3.SimNode3, "_sense", sense)
    path = tmp_path / "n.mcap"
    rc, s, _ = _run(capsys, "--out", str(path))
    assert rc == 3 and s["status"].startswith("safe_stop: device fault") and s["cycles"] < 200
    _assert_safe_stopped(path, "device fault")
    # the node's own exception is in the recording (its failure hook), not lost
    assert any("injected node fault" in p[2] for _, p in load(path).messages["events"])


def test_sigint_mid_run_is_the_safe_stop_exit_3(capsys, tmp_path, monkeypatch):
    """Ctrl-C during `hil run fig11` (the signal itself, through the handlers the task's main installs)."""
    import os
    import signal
    from hybrid_hil.hil import taskloop
    orig, n = taskloop.StrategyTask.step, [0]

    def step(self, *a):
        n[0] += 1
        if n[0] == 80:
            os.kill(os.getpid(), signal.SIGINT)
        return orig(self, *a)
    monkeypatch.setattr(taskloop.StrategyTask, "step", step)
    before = signal.getsignal(signal.SIGINT)
    path = tmp_path / "i.mcap"
    rc, s, _ = _run(capsys, "--out", str(path))
    assert rc == 3 and s["status"] == "safe_stop: SIGINT received" and s["cycles"] < 200
    _assert_safe_stopped(path, "SIGINT received")
    assert signal.getsignal(signal.SIGINT) is before     # the handlers are given back


def test_a_task_file_by_path_runs_as_the_shipped_task(capsys, tmp_path):
    """A copy of fig11.yaml to edit is a task (it was read as an experiment: 'depth_goal: unknown key')."""
    from importlib import resources
    from hybrid_hil.hil.fig11 import is_task, is_task_file
    text = resources.files("hybrid_hil.hil.tasks").joinpath("fig11.yaml").read_text()
    path = tmp_path / "mytask.yaml"
    path.write_text(text.replace("timeout_s: 3.0", "timeout_s: 0.04", 1))    # the approach's timeout
    assert is_task(str(path)) and is_task_file(path)
    assert not is_task_file(tmp_path / "none.yaml") and not is_task("fig7")
    rc = cli.main(["run", str(path), "--quiet", "--json", "--no-record"])
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 3 and s["status"] == "safe_stop: phase approach timed out after 0.04 s"
    study = tmp_path / "st.yaml"
    study.write_text("experiment: mytask.yaml\npoints:\n  - {hole_offset: 0.001}\n")
    assert cli.main(["sweep", str(study), "--dry-run"]) == 0
    study.write_text("experiment: mytask.yaml\npoints:\n  - {strategy.phases.nope.timeout_s: 1}\n")
    assert cli.main(["sweep", str(study), "--dry-run"]) == 2
    assert "strategy.phases.nope: no such phase" in capsys.readouterr().err


def test_hil_run_fig11_schema_is_the_task_files(capsys):
    """`hil run fig11 --schema` printed the experiment file's schema, which refuses the task's own file."""
    import jsonschema
    import yaml
    from importlib import resources

    from tests.hil.test_config import _yaml12
    assert cli.main(["run", "fig11", "--schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["title"].startswith("hybrid-hil task file") and set(schema["required"]) == {"controller", "strategy"}
    data = _yaml12(yaml.safe_load(resources.files("hybrid_hil.hil.tasks").joinpath("fig11.yaml").read_text()))
    jsonschema.validate(data, schema)
    for key, bad in (("depth_goal", -0.01), ("seed", -1), ("duration_s", 0)):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**data, key: bad}, schema)


@INSERTED
@pytest.mark.parametrize("fraction", [0.0, 0.001, 0.02, 0.35, 0.7, 0.999])
def test_replay_of_a_cut_task_recording_reports_the_cut(inserted, tmp_path, capsys, fraction):
    """A fig11 recording cut at a byte offset (a killed run): the complete chunks replayed with the task's
    view, the loss named; nothing readable: one line and exit 2 (bad input); never a traceback."""
    data = inserted[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * fraction)])
    rc = cli.main(["replay", str(cut), "--plot", str(tmp_path / "plots"), "--csv", str(tmp_path / "csv")])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    if rc == 2:
        assert fraction < 0.01 and out.err.startswith("hil replay: nothing readable in ")
        return
    assert rc == 0 and "no footer" in out.err
    rep = load(cut)
    assert not rep.report.complete
    assert fraction < 0.3 or rep.messages.get("task")
    if rep.messages.get("task"):
        assert "task (Fig 11):" in out.out and (tmp_path / "plots" / "fig11.png").is_file()
        n = len(rep.messages["task"])
        assert len((tmp_path / "csv" / "task.csv").read_text().splitlines()) == n + 1


def test_a_torque_the_contract_cannot_carry_is_the_safe_stop_at_once(capsys, tmp_path, monkeypatch):
    """A NaN torque out of the controller was dropped by the encoder (an event) and the run went on, without
    commands, until the device's watchdog tripped; now the first such command is the one safe stop."""
    import math
    from hybrid_hil.hil.controller import HybridController
    orig, n = HybridController.step, [0]

    def step(self, *a, **k):
        out = orig(self, *a, **k)
        n[0] += 1
        return out._replace(tau=(math.nan,) * len(out.tau)) if n[0] >= 100 else out
    monkeypatch.setattr(HybridController, "step", step)
    path = tmp_path / "nan.mcap"
    rc, s, _ = _run(capsys, "--out", str(path))
    assert rc == 3 and s["cycles"] == 99
    assert s["status"] == "safe_stop: command not sent: encode ActuatorCommand3: ActuatorCommand3.Tau1: nan is not finite"
    _assert_safe_stopped(path, "command not sent: encode ActuatorCommand3")


@pytest.mark.parametrize("name, sets, expect", [
    ("fig11", ["controller.tau_limit=[100, 200, 60]"],
     "fig11.yaml: controller.tau_limit[2]: 60 N.m is beyond what ActuatorCommand3.Tau3 carries (|Tau3| <= 52.4287 N.m)"),
    ("fig11", ["strategy.phases.insert.controller.tau_limit=[100, 200, 60]"],
     "fig11.yaml: strategy.phases.insert.controller.tau_limit[2]: 60 N.m is beyond"),
    ("fig7", ["controller.tau_limit=[1000, 100]"],
     "fig7.yaml: controller.tau_limit[0]: 1000 N.m is beyond what ActuatorCommand.Tau1 carries"),
])
def test_a_torque_limit_beyond_the_command_frame_is_refused(capsys, name, sets, expect):
    argv = ["run", name, "--no-record", "--quiet"]
    for s in sets:
        argv += ["--set", s]
    rc = cli.main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and len(err) == 1 and expect in err[0], err


def _silence_the_node_after(monkeypatch, when):
    """The 3-joint node stops answering (its frames read and dropped) once ``when(node)`` holds."""
    from hybrid_hil.sim_node import node3
    orig = node3.SimNode3.pump

    def pump(self):
        if when(self):
            while self.port.bus.recv_frame(0.0) is not None:
                pass
            return 0
        return orig(self)
    monkeypatch.setattr(node3.SimNode3, "pump", pump)


def test_a_dead_3_joint_node_mid_run_is_the_safe_stop(capsys, tmp_path, monkeypatch):
    """The peer falls silent 150 cycles into the run: sensor frames missing, the one safe stop."""
    from hybrid_hil.hil import taskloop
    cycles = [0]
    orig = taskloop.StrategyTask.step

    def step(self, *a):
        cycles[0] += 1
        return orig(self, *a)
    monkeypatch.setattr(taskloop.StrategyTask, "step", step)
    _silence_the_node_after(monkeypatch, lambda node: cycles[0] >= 150)
    path = tmp_path / "dead.mcap"
    rc, s, _ = _run(capsys, "--out", str(path))
    assert rc == 3 and s["status"].startswith("safe_stop: sensor frames missing for"), s["status"]
    assert 150 <= s["cycles"] < 200
    _assert_safe_stopped(path, "sensor frames missing for")


def test_a_node_dead_during_the_fixture_calibration_is_one_line_at_once(capsys, monkeypatch):
    """It waited 120 s of wall time (about a million lockstep SYNCs into silence) for the fixture."""
    _silence_the_node_after(monkeypatch, lambda node: node.tick >= 150)
    rc = cli.main(["run", "fig11", "--no-record", "--quiet"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("hil: error: calibration: the device went silent (no sensor frames for the last 500 "
                             "SYNCs, 0.5 s at 1000 Hz")


def test_a_node_dead_during_the_tare_is_one_line_at_once(capsys, monkeypatch):
    from hybrid_hil.hil import calibrate
    taring = [False]
    orig = calibrate.collect_no_load

    def collect(*a, **k):
        taring[0] = True
        return orig(*a, **k)
    monkeypatch.setattr(calibrate, "collect_no_load", collect)
    _silence_the_node_after(monkeypatch, lambda node: taring[0])
    rc = cli.main(["run", "fig11", "--no-record", "--quiet"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and [line for line in err if "error" in line] == err[-1:], err   # (after the calibration's line)
    assert err[-1].startswith("hil: error: tare: the device went silent (no sensor frames for the last 500 SYNCs")


@pytest.mark.parametrize("which, reason", [(0, "contact force not finite (nan, "), (2, "moment not finite (nan)")])
def test_a_nan_sensed_wrench_is_not_below_the_tasks_limits(capsys, monkeypatch, which, reason):
    import math
    from hybrid_hil.hil.controller import HybridController
    orig, n = HybridController.step, [0]

    def step(self, *a, **k):
        out = orig(self, *a, **k)
        n[0] += 1
        if n[0] != 100:
            return out
        f = list(out.f_C)
        f[which] = math.nan
        return out._replace(f_C=tuple(f))
    monkeypatch.setattr(HybridController, "step", step)
    rc, s, _ = _run(capsys, "--no-record")
    assert rc == 3 and s["status"].startswith(f"safe_stop: {reason}"), s["status"]
