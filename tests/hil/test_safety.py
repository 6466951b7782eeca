"""Issue 10, safety on every path: exceptions, the node's own failures, calibrations that cannot be
right, a stuck gauge, signals during start-up, every servo rate, bounded memory.

Every exit from the cycle must be the one safe stop: zero torque + disable on the bus, the event
(with its traceback) recorded, the recording closed, the summary printed, a non-zero exit.
"""
from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import numpy as np
import pytest

from hybrid_hil.drivers import calibration as cal_mod
from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, EncoderDriver
from hybrid_hil.hil import run as run_mod
from hybrid_hil.hil.calibrate import calibrate_embedded
from hybrid_hil.hil.cli import main
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.cyclelog import CycleLog, columns
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.rig import EmbeddedRig
from hybrid_hil.hil.scenarios import (Harness, scenario_device_internal_fault, scenario_exception_in_cycle,
                                      scenario_implausible_calibration, scenario_signal_during_calibration,
                                      scenario_stuck_gauge)
from hybrid_hil.logs.reader import read_log
from hybrid_hil.logs.recorder import Recorder
from hybrid_hil.sim_node.node import SimNode
from hybrid_hil.sim_node.plant import ArmPlant, PlantParams, steps_per_tick

ROOT = Path(__file__).resolve().parents[2]
BAD_CAL = ROOT / "tests" / "data" / "bad_calibrations"
CMD = load_contract()["ActuatorCommand"]


class InjectedFault(RuntimeError):
    pass


def _after(n: int, fn):
    """fn for the first n calls, then InjectedFault every call."""
    calls = [0]

    def wrapper(*a, **kw):
        calls[0] += 1
        if calls[0] > n:
            raise InjectedFault(f"injected after {n} calls")
        return fn(*a, **kw)
    return wrapper


@pytest.fixture(scope="module")
def cal_file(tmp_path_factory) -> Path:
    """A calibration fitted on the rig's fixture (so the runs below skip the fixture)."""
    exp = load_experiment("fig7", [])
    sim = exp.sim_config()
    with EmbeddedRig(sim) as rig:
        cal = calibrate_embedded(sim, ControllerPort(rig.controller_bus), rig.idle, exp.rate_hz, rig.lockstep)
    path = tmp_path_factory.mktemp("cal") / "wrist.yaml"
    cal_mod.save(cal, path)
    return path


@pytest.fixture
def node_spy(monkeypatch):
    """Every ActuatorCommand the node decoded, and the nodes built."""
    seen: dict = {"commands": [], "nodes": []}
    on_command = SimNode._on_command
    init = SimNode.__init__

    def spy_command(self, data, t):
        seen["commands"].append(CMD.unpack(data))
        on_command(self, data, t)

    def spy_init(self, *a, **kw):
        init(self, *a, **kw)
        seen["nodes"].append(self)
    monkeypatch.setattr(SimNode, "_on_command", spy_command)
    monkeypatch.setattr(SimNode, "__init__", spy_init)
    return seen


def _stage(monkeypatch, stage: str) -> None:
    """Make one stage of the cycle raise mid-run (after the device is enabled, torque on)."""
    if stage == "controller":
        monkeypatch.setattr(HybridController, "step", _after(600, HybridController.step))
    elif stage == "driver":
        monkeypatch.setattr(EncoderDriver, "_on_frame", _after(600, EncoderDriver._on_frame))
    elif stage == "codec":
        codec = load_contract()["GaugesA"]
        monkeypatch.setattr(codec, "unpack", _after(600, codec.unpack))
    elif stage == "plant":
        # the plant's Python path, and the lockstep node's compiled SYNC answer that integrates it itself
        from hybrid_hil.sim_node import sync_kernel
        monkeypatch.setattr(ArmPlant, "advance_steps", _after(600, ArmPlant.advance_steps))
        monkeypatch.setattr(sync_kernel, "answer_sync", _after(600, sync_kernel.answer_sync))
    elif stage == "recorder":
        # one count over every call into the recorder from the cycle: put() and the deferred
        # producers (the loop's cycle row, the frame and truth taps): ~8 a cycle
        fail = _after(4000, lambda fn, *a: fn(*a))
        put, deferred = Recorder.put, Recorder.deferred

        def failing_deferred(self, keys, expand):
            producer = deferred(self, keys, expand)
            return lambda *a: fail(producer, *a)
        monkeypatch.setattr(Recorder, "put", lambda self, *a: fail(put, self, *a))
        monkeypatch.setattr(Recorder, "deferred", failing_deferred)
    elif stage == "tap":
        frame_tap = run_mod.frame_tap
        monkeypatch.setattr(run_mod, "frame_tap", lambda rec, stamp: _after(3000, frame_tap(rec, stamp)))
    elif stage == "truth":
        truth = run_mod.truth_recorder
        monkeypatch.setattr(run_mod, "truth_recorder", lambda rec, stamp: _after(600, truth(rec, stamp)))
    else:
        raise AssertionError(stage)


@pytest.mark.parametrize("stage", ["controller", "driver", "codec", "plant", "recorder", "tap", "truth"])
def test_an_exception_at_any_stage_is_the_safe_stop(stage, cal_file, node_spy, monkeypatch, capsys, tmp_path):
    out = tmp_path / "run.mcap"
    _stage(monkeypatch, stage)
    rc = main(["run", "fig7", "--duration", "0.5", "--calibration", str(cal_file), "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert rc != 0
    summary = json.loads(captured.out)
    assert summary["status"].startswith("safe_stop: ")
    assert summary["cycles"] < 1000                                  # it stopped mid-run
    # on the bus: the last command the device got is disabled with zero torque, and it applies zero
    enable, _, tau1, tau2 = node_spy["commands"][-1]
    assert (enable, tau1, tau2) == (0, 0.0, 0.0)
    assert any(c[0] == 1 and (c[2], c[3]) != (0.0, 0.0) for c in node_spy["commands"])  # torque was on before
    node = node_spy["nodes"][-1]
    assert node.tau == (0.0, 0.0) and node.state in (DeviceState.READY, DeviceState.FAULT)
    # the recording: readable, closed, with the event and its traceback
    msgs, reader = read_log(out)
    assert reader.report.complete and reader.report.clean_close
    events = [m.data[2] for m in msgs.get("events", [])]
    assert any(e.startswith("safe stop: ") for e in events)
    assert any("Traceback" in e and "InjectedFault" in e for e in events), events
    assert "Traceback" not in captured.err


@pytest.mark.parametrize("stage", ["controller", "decode", "hook"])
def test_exception_in_the_cycle_scenarios(stage):
    f = scenario_exception_in_cycle(stage).figures
    assert f["status"].startswith("safe_stop: exception in the control cycle: InjectedFault")
    assert f["stop_tick"] == f["fault_tick"]                       # the same cycle
    assert f["zero_on_bus"] and f["node_tau"] == (0.0, 0.0) and f["traceback_recorded"]


def test_the_nodes_own_failure_zeroes_its_actuators_and_reports_an_internal_fault():
    f = scenario_device_internal_fault().figures
    assert f["node_state"] == "FAULT" and f["node_fault"] == "INTERNAL" and f["node_tau"] == (0.0, 0.0)
    assert f["status_fault_seen"] == "INTERNAL"                     # in DeviceStatus, on the bus
    assert f["status"] == "safe_stop: device fault: internal" and f["stop_tick"] - f["fault_tick"] <= 1
    assert f["zero_on_bus"]
    assert f["failures"] and "Traceback" in f["failures"][0] and "not finite" in f["failures"][0]


@pytest.mark.parametrize("c_y, starts", [(0.305, False), (0.2, False), (0.3008, True)])
def test_a_device_started_away_from_the_trajectory_gets_no_torque(c_y, starts, cal_file, node_spy, capsys):
    """The hand 5 mm or 10 cm from the trajectory's start along the position-controlled C-Y (a device
    started elsewhere): the position servo would drive it there at full torque (on the embedded rig
    5 mm ends in a 100+ N safe stop); refused at the first enabled cycle, before any torque is sent.
    0.8 mm (inside limits.start_tolerance_m) starts."""
    rc = main(["run", "fig7", "--duration", "0.2", "--calibration", str(cal_file), "--no-record", "--json",
               "--set", f"sim.start.c_y={c_y}"])
    summary = json.loads(capsys.readouterr().out)
    torque_sent = any(c[0] == 1 and (c[2], c[3]) != (0.0, 0.0) for c in node_spy["commands"])
    if starts:
        assert rc == 0 and summary["status"] == "completed" and torque_sent
        return
    assert rc == 3 and summary["status"].startswith("safe_stop: start pose: the hand is "), summary["status"]
    assert "along C-Y (limits.start_tolerance_m = 0.001 m)" in summary["status"]
    assert summary["cycles"] == 0 and not torque_sent
    enable, _, tau1, tau2 = node_spy["commands"][-1]
    assert (enable, tau1, tau2) == (0, 0.0, 0.0) and node_spy["nodes"][-1].tau == (0.0, 0.0)


def test_a_plant_that_cannot_be_integrated_is_refused_at_load(capsys):
    # the issue's NaN plant: M3 = 1e-9 puts the hand's mode far beyond what 48 kHz integrates
    rc = main(["run", "fig7", "--set", "sim.plant.M3=1e-9", "--no-record", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "step_hz" in err[0] and err[0].startswith("hil: error: ")


# ------------------------------------------------------------------------------------------
# calibrations that cannot be right
# ------------------------------------------------------------------------------------------
def test_good_calibrations_pass_the_design_check(cal_file):
    cal_mod.check_design(cal_mod.nominal_calibration())
    cal_mod.check_design(cal_mod.load(cal_file))
    from hybrid_hil.sim_node.wrist import WristParams, WristSensor
    for seed in range(6):
        w = WristSensor(WristParams(seed=seed))
        cal_mod.check_design(cal_mod.Calibration.from_arrays(w.true_calibration(), w.true_no_load_counts()))


@pytest.mark.parametrize("scale, ok", [(1e-3, False), (0.3, False), (0.34, True), (2.9, True), (3.1, False),
                                       (4.45, False), (1e3, False)])
def test_per_axis_sensitivity_within_3x_of_the_design(scale, ok):
    n = cal_mod.nominal_calibration()
    c = np.array(n.C)
    c[3] *= scale                                     # one axis (Mx) off by `scale`
    cal = cal_mod.Calibration.from_arrays(c, n.b, full_scale=n.full_scale)
    if ok:
        cal_mod.check_design(cal)
    else:
        with pytest.raises(cal_mod.CalibrationError, match="^matrix: Mx sensitivity"):
            cal_mod.check_design(cal)


@pytest.mark.parametrize("name, text", [
    ("matrix_1000x_too_small", "Fx sensitivity 1000x smaller than the design's"),
    ("matrix_all_zeros", "all zeros"), ("matrix_rank_deficient", "rank-deficient (rank 5 of 6)"),
    ("matrix_ill_conditioned", "condition number"), ("bias_outside_the_adc", "outside the ADC")])
def test_the_issues_bad_calibration_files_are_refused_in_one_line(name, text, capsys, tmp_path):
    path = BAD_CAL / f"{name}.yaml"
    rc = main(["run", "fig7", "--calibration", str(path), "--no-record", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"hil: error: {path}: ") and text in err[0], err
    # the same in hil calibrate --tare
    rc = main(["calibrate", "--tare", "--calibration", str(path), "--out", str(tmp_path / "t.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and text in err[0], err
    assert not (tmp_path / "t.yaml").exists()


def test_tare_refuses_a_result_that_cannot_be_right():
    n = cal_mod.nominal_calibration()
    with pytest.raises(cal_mod.CalibrationError, match="^bias: gauge"):
        # no-load counts at the ADC's rail imply a bias outside it once a known wrench is taken off
        cal_mod.tare(n, np.full((10, 8), 4000.0), known_wrench=(-90.0, 0, 0, 0, 0, 0), counts_range=(0, 4095))
    t = cal_mod.tare(n, np.full((10, 8), 2050.0))
    assert t.bias == (2050.0,) * 8


@pytest.mark.parametrize("kind", ["1000x too small", "all zeros", "Fx sign flipped"])
def test_the_plausibility_monitor_stops_a_run_on_a_calibration_that_cannot_be_right(kind):
    # on main the 1000x calibration let the true force reach 68 N against the 60 N limit, 'completed'
    f = scenario_implausible_calibration(kind).figures
    assert f["status"].startswith("safe_stop: sensor fault: implausible wrench")
    assert f["peak_N"] < 20.0 < f["limit_N"] and f["zero_on_bus"]


def test_plausibility_and_stuck_gauge_monitors_stay_quiet_on_healthy_runs():
    h = Harness(("duration_s=2.5",), experiment="fig10")
    assert h.run().status == "completed"
    h = Harness(experiment="fig7", overrides=("preset=paper", "rate_hz=60"))
    assert h.run().status == "completed"


# ------------------------------------------------------------------------------------------
# a stuck gauge
# ------------------------------------------------------------------------------------------
def test_a_gauge_stuck_mid_run_is_a_sensor_fault_within_the_stated_time():
    r = scenario_stuck_gauge(2)
    f = r.figures
    assert f["status"].startswith("safe_stop: sensor fault: gauge 2 stuck")
    assert 0 < r.detection_ms <= f["stuck_ms"] and f["zero_on_bus"]


@pytest.mark.parametrize("gauge", [0, 3, 6])
def test_the_stuck_gauge_knob_is_detected(gauge, cal_file, capsys):
    rc = main(["run", "fig7", "--duration", "0.5", "--calibration", str(cal_file), "--no-record", "--json",
               "--set", f"sim.faults.stuck_gauge={gauge}"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 3 and summary["status"].startswith(f"safe_stop: sensor fault: gauge {gauge} stuck")
    assert summary["cycles"] <= 60


# ------------------------------------------------------------------------------------------
# signals during start-up and calibration (a real process: handlers, footer, no stray output)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_calibration_is_a_clean_safe_stop(signum, tmp_path):
    f = scenario_signal_during_calibration(tmp_path / "run.mcap", signum).figures
    name = signal.Signals(signum).name
    assert f["alive_at_signal"] and f["rc"] == 3, f["stderr"]
    assert f["summary"]["status"] == f"safe_stop: {name} received" and f["summary"]["cycles"] == 0
    assert f["stderr"].strip() == "", f["stderr"]          # no traceback, no stray warnings
    log = f["recording"]
    assert log["complete"] and log["clean_close"] and log["footer"]
    assert any(e.startswith(f"safe stop: {name} received") for e in log["events"])


# ------------------------------------------------------------------------------------------
# every servo rate in 10..1048 Hz
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rate", [10, 61, 700, 999, 1048])
def test_awkward_servo_rates_run(rate, cal_file, capsys):
    rc = main(["run", "fig7", "--rate", str(rate), "--duration", "0.5", "--calibration", str(cal_file),
               "--no-record", "--json"])
    summary = json.loads(capsys.readouterr().out)
    n = round(0.5 * rate) + round(0.5 * rate)            # settle 0.5 s + duration
    assert "exception" not in summary["status"]
    assert summary["status"] == "completed" and summary["cycles"] == n, summary["status"]
    assert rc == 0


def test_every_integer_rate_has_a_whole_number_of_equal_steps_per_tick():
    p = PlantParams()
    for rate in range(10, 1049):
        n = steps_per_tick(p.step_hz, rate)
        assert n * rate >= p.step_hz and (n - 1) * rate < p.step_hz
        plant = ArmPlant(p, tick_hz=rate)
        plant.advance((0.0, 0.0), 1.0 / rate)          # one period: exactly n steps, no error
        assert plant.steps == n
    plant = ArmPlant(p, tick_hz=1000.0)
    assert plant.step_rate == 48000.0                  # the shipped rates keep 48 kHz exactly
    assert ArmPlant(p, tick_hz=700.0).step_rate == 48300.0


def test_lockstep_at_an_awkward_rate_is_deterministic():
    a = Harness(("rate_hz=700", "duration_s=0.3"))
    b = Harness(("rate_hz=700", "duration_s=0.3"))
    ra, rb = a.run(), b.run()
    assert ra.status == rb.status == "completed"
    assert np.array_equal(ra.arrays["tau"], rb.arrays["tau"]) and np.array_equal(ra.arrays["f"], rb.arrays["f"])


@pytest.mark.parametrize("step_hz, text", [(100, "too slow"), (3000, "too slow"), (20_000_000, "above")])
def test_plant_step_rates_that_cannot_work_are_refused_at_load(step_hz, text, capsys):
    rc = main(["run", "fig7", "--set", f"sim.plant.step_hz={step_hz}", "--no-record", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "step_hz" in err[0] and text in err[0], err


# ------------------------------------------------------------------------------------------
# bounded memory: the per-cycle log
# ------------------------------------------------------------------------------------------
def _rows(n: int) -> list[tuple]:
    rng = np.random.default_rng(1)
    out = []
    for i in range(n):
        v = tuple(float(x) for x in rng.normal(size=2))
        out.append((i * 1e-3, i, v, v, (math.nan, 0.5), v, v, bool(i % 3), i, -i, 2 * i, 3 * i, i % 2))
    return out


@pytest.mark.parametrize("in_memory", [1 << 30, 0])
def test_the_cycle_log_gives_back_exactly_its_rows(in_memory):
    rows = _rows(1050)
    log = CycleLog(2, chunk=100, in_memory_bytes=in_memory)
    for r in rows:
        log.add(r)
    assert len(log.rows) < 100 and len(log) == 1050          # memory: under one chunk of tuples
    assert log.last(3) == rows[-3:]
    got, want = log.arrays(), columns(rows, 2)
    assert set(got) == set(want)
    for k in want:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape
        assert np.array_equal(got[k], want[k], equal_nan=want[k].dtype.kind == "f"), k
    assert isinstance(got["t"], np.memmap) == (in_memory == 0)


def test_a_run_spilled_in_small_chunks_is_bit_identical():
    a, b = Harness(("duration_s=1.0",)), Harness(("duration_s=1.0",))
    b.loop.cycle_chunk = 64
    ra, rb = a.run(), b.run()
    assert ra.cycles == rb.cycles == 1500
    for k in ("t", "tick", "x", "f", "x_d", "f_d", "tau", "contact", "missed"):   # all but wall-clock timing
        assert np.array_equal(ra.arrays[k], rb.arrays[k], equal_nan=True), k
    assert a.metrics() == b.metrics()
