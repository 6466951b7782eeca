"""Review (session 4): defects found by an adversarial pass, each pinned by a test (docs/safety.md)."""
from __future__ import annotations

import errno
import os

import pytest

from hybrid_hil.drivers.config import ConfigError
from hybrid_hil.hil.cli import main
from hybrid_hil.hil.experiment import load_experiment
from tests.logs.test_recording_safety import FullDisk   # a disk that fills during the session


# ------------------------------------------------------------------- --set into a list (was: "not a mapping")
def test_set_reaches_a_trajectory_entry_by_index():
    exp = load_experiment("fig9", ["trajectory.force.0.after=30", "trajectory.position[1].amplitude=-0.2"])
    assert exp.trajectory.force[0].after == 30.0 and exp.trajectory.force[0].before == 10.0
    assert exp.trajectory.position[1].amplitude == -0.2 and exp.trajectory.position[1].offset == 0.30


def test_set_index_out_of_range_is_one_line(capsys):
    assert main(["run", "fig9", "--no-record", "--quiet", "--set", "trajectory.force.2.after=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["hil: error: --set trajectory.force.2.after: trajectory.force has 2 entries (index 0..1), no 2"]


def test_set_reaches_a_task_phase_exit_by_index():
    from hybrid_hil.hil.fig11 import load_task
    task = load_task("fig11", ["strategy.phases.touch.exits.0.value=2.5"])
    touch = next(p for p in task.strategy.phases if p.name == "touch")
    assert touch.exits[0].value == 2.5


def test_study_scale_axis_reaches_a_list_entry(tmp_path):
    from hybrid_hil.hil.study import load_study
    p = tmp_path / "study.yaml"
    p.write_text("experiment: fig9\naxes:\n  - {key: trajectory.force.0.after, scale: [0.5, 1.0]}\n")
    study = load_study(str(p))
    assert [list(pt.overrides) for pt in study.points] == [["trajectory.force.0.after=10.0"],
                                                     ["trajectory.force.0.after=20.0"]]


# ------------------------------------------- calibrate: a failed recording took the calibration with it
def test_calibrate_keeps_its_fit_when_the_recording_fails(tmp_path, monkeypatch, capsys):
    """`hil calibrate --sim --record FULL --out OK.yaml`: the fit is good and its file writable: it is written,
    the failed recording is said, and the exit is 4 (completed, recording incomplete; was exit 2, nothing written)."""
    from hybrid_hil.logs import recorder as recorder_mod
    real = recorder_mod.Recorder

    class FullRecorder(real):
        def __init__(self, path, *a, unique=False, **kw):
            super().__init__(FullDisk(4096), *a, **kw)

    monkeypatch.setattr(recorder_mod, "Recorder", FullRecorder)
    out = tmp_path / "wrist.yaml"
    rc = main(["calibrate", "--sim", "--record", str(tmp_path / "cal.mcap"), "--out", str(out)])
    err = capsys.readouterr().err
    assert "Traceback" not in err and "No space left on device" in err
    assert rc == 4 and out.is_file()
    from hybrid_hil.drivers.calibration import load
    load(str(out))


# ------------------------------------------ fig11: wrist.seed / wrist.hand_mass were silently overridden
@pytest.mark.parametrize("assignment, owner", [
    ("wrist.seed=3", "wrist.seed: set by the task's top-level seed (--set seed=N)"),
    ("wrist.hand_mass=1.0", "wrist.hand_mass: set by sim.M3 (the hand's mass)"),
])
def test_task_refuses_wrist_keys_the_task_sets_itself(assignment, owner):
    """On the bus (hil/taskloop.rig_for) the node's wrist takes the task's seed and sim.M3: a task's own
    wrist.seed / wrist.hand_mass never took effect; refused in one line as controller.selection is."""
    from hybrid_hil.hil.fig11 import load_task
    with pytest.raises(ConfigError) as info:
        load_task("fig11", [assignment])
    assert str(info.value) == f"fig11.yaml: {owner}; give it there"


def test_task_seed_is_the_wrist_seed_on_the_bus():
    from hybrid_hil.hil.fig11 import load_task
    from hybrid_hil.hil.taskloop import rig_for
    sim, _rig, _task = rig_for(load_task("fig11", ["seed=7"]))
    assert sim.wrist.seed == 7


# ------------------------------------- replay --rerun: a cut or damaged recording (was: exit 1, nothing said)
@pytest.fixture(scope="module")
def fig7_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("rerun") / "fig7.mcap"
    assert main(["run", "fig7", "--quiet", "--duration", "0.3", "--out", str(path)]) == 0
    return path


def test_rerun_of_a_recording_cut_before_the_run_is_one_line_exit_2(fig7_log, tmp_path, capsys):
    from hybrid_hil.drivers.contract import load_contract
    from hybrid_hil.logs.reader import LogReader
    cmd = load_contract()["ActuatorCommand"]
    data = fig7_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    at = data.find(b"calibration.yaml")            # the fitted calibration's attachment (the chunks' layout
    for extra in range(1000, 200_000, 1000):       # follows the recorder's timing): a cut past it, before the run
        cut.write_bytes(data[:at + extra])
        r = LogReader(str(cut), topics=["/can/tx"])
        enabled = any(m.data[0] == cmd.frame_id and cmd.unpack(bytes(m.data[5]))[0] for m in r)
        if "calibration.yaml" in r.attachments and not enabled:
            break
    else:
        pytest.fail("no cut between the calibration's attachment and the run's first command")
    capsys.readouterr()
    rc = main(["replay", str(cut), "--rerun"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"hil: error: {cut}: no enabled actuator command to compare"), err


def test_rerun_of_a_damaged_recording_compares_up_to_the_gap_and_says_so(fig7_log, tmp_path, capsys):
    """A chunk lost mid-file: the commands after the gap were computed from frames the file lost, so the
    rerun compares the prefix before it (identical) and says why it stopped (was: '0 identical', exit 1)."""
    from hybrid_hil.logs.reader import LogReader
    raw = fig7_log.read_bytes()
    n_rx = sum(1 for _ in LogReader(str(fig7_log), topics=["/can/rx"]))
    bad = tmp_path / "damaged.mcap"
    for pct in range(70, 96, 5):                   # inside the run's cycles (the calibration comes first),
        data = bytearray(raw)                      # where the zeroed bytes take sensor frames with them
        at = len(data) * pct // 100
        data[at:at + 5000] = bytes(5000)
        bad.write_bytes(bytes(data))
        if sum(1 for _ in LogReader(str(bad), topics=["/can/rx"])) < n_rx:
            break
    else:
        pytest.fail("no damage took a sensor frame")
    capsys.readouterr()
    rc = main(["replay", str(bad), "--rerun", "--json"])
    out = capsys.readouterr()
    import json
    res = json.loads(out.out)
    assert rc == 0 and res["commands_compared"] > 0 and res["identical"] == res["commands_compared"]
    assert res["complete_file"] is False and isinstance(res["stopped_at_tick"], int)
    assert "hil: warning:" in out.err and "damaged" in out.err and "Traceback" not in out.err


# ------------------------------------------------- Ctrl-C before the command's own handlers (start of hil)
def test_ctrl_c_while_the_parser_is_built_is_one_line_not_a_traceback(monkeypatch, capsys):
    """SIGINT 0.15-0.3 s after `hil run` starts lands in build_parser's imports (python-can): it was outside
    main's try, a KeyboardInterrupt traceback (exit -2).  Now 'hil: interrupted', exit 130."""
    from hybrid_hil.hil import cli

    def interrupted():
        raise KeyboardInterrupt
    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["run", "fig7"]) == 130
    assert capsys.readouterr().err.strip() == "hil: interrupted"


def test_ctrl_c_whose_keyboardinterrupt_was_swallowed_still_stops_the_run(monkeypatch, capsys):
    """CPython can swallow a KeyboardInterrupt raised inside an import's lock callback ('Exception ignored
    in: <function _get_module_lock.<locals>.cb>'): seen here as SIGINT at 0.25 s, then the run drove the
    rig to completion, exit 0.  The early handler remembers the signal; the run's start-up honours it."""
    import signal as signal_mod
    import time
    from hybrid_hil.hil import cli
    real = cli.build_parser

    def swallowing():
        try:
            os.kill(os.getpid(), signal_mod.SIGINT)
            time.sleep(0.05)
        except KeyboardInterrupt:
            pass                 # what the import machinery's callback did
        return real()
    monkeypatch.setattr(cli, "build_parser", swallowing)
    rc = cli.main(["run", "fig7", "--duration", "0.5", "--no-record", "--quiet"])
    out = capsys.readouterr()
    assert rc == 3 and "SIGINT received" in out.out + out.err, (rc, out.err)
    assert signal_mod.getsignal(signal_mod.SIGINT) is signal_mod.default_int_handler   # put back


# --------------------------------------- --device cia402 --fd: the FD flag was silently ignored (classic PDOs)
def test_cia402_on_can_fd_is_refused_in_one_line(capsys):
    rc = main(["run", "fig7", "--device", "cia402", "--fd", "--no-record", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("hil: error: fig7.yaml: bus.fd: the CiA 402 profile"), err


# ------------------------- hil sim --device cia402: the --config experiment's cia402 section was ignored
def test_sim_cia402_takes_the_experiments_cia402_section(tmp_path, monkeypatch, capsys):
    from hybrid_hil.sim_node import cia402 as sim_cia402
    seen = {}

    class Probe:
        def __init__(self, bus, sim, config, **kw):
            seen["config"] = config
            raise ValueError("probe: stop here")
    monkeypatch.setattr(sim_cia402, "Cia402SimRig", Probe)
    exp = tmp_path / "exp.yaml"
    exp.write_text("rate_hz: 500\ndevice: cia402\ncia402: {wrist_node_id: 5, heartbeat_ms: 20}\n")
    rc = main(["sim", "-i", "virtual", "-c", "review-s4", "--device", "cia402", "--config", str(exp), "--quiet"])
    assert rc == 2 and "probe: stop here" in capsys.readouterr().err
    assert seen["config"].wrist_node_id == 5 and seen["config"].heartbeat_ms == 20


def test_sim_cia402_on_can_fd_is_refused(capsys):
    rc = main(["sim", "-i", "virtual", "-c", "review-s4", "--device", "cia402", "--fd", "--quiet", "--duration", "0.2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("hil: error: --device cia402: "), err


# ------------------------------------------------ hil sweep: a study of 1e8 points hung (memory, time)
@pytest.mark.parametrize("axes, message", [
    ("  - {key: rate_hz, range: {start: 10, stop: 1000, num: 100000000}}\n",
     "axes[0].range.num: 100000000 values: more than the 100000 points a study may have"),
    ("  - {key: rate_hz, range: {start: 10, stop: 1000, step: 1.0e-9}}\n",
     "axes[0].range.step: 1e-09 from 10 to 1000 gives 990000000000 values: more than the 100000 points a study may have"),
    ("  - {key: sim.wrist.seed, random: {low: 0, high: 9, n: 1000000000, seed: 1, integer: true}}\n",
     "axes[0].random.n: 1000000000 values: more than the 100000 points a study may have"),
    ("  - {key: rate_hz, range: {start: 100, stop: 1000, num: 1000}}\n"
     "  - {key: sim.plant.Kr, range: {start: 3.0e5, stop: 3.0e6, num: 1000}}\n",
     "axes: 1000000 points (1000 x 1000): more than the 100000 points a study may have"),
])
def test_a_study_too_large_is_refused_at_once(tmp_path, axes, message):
    from hybrid_hil.hil.study import StudyError, load_study
    p = tmp_path / "big.yaml"
    p.write_text("experiment: fig7\naxes:\n" + axes)
    with pytest.raises(StudyError) as info:
        load_study(str(p))
    assert str(info.value) == f"big.yaml: {message} (split it)"


def test_a_study_that_is_not_a_mapping_names_its_file_once(tmp_path):
    from hybrid_hil.hil.study import StudyError, load_study
    p = tmp_path / "list.yaml"
    p.write_text("- a\n- b\n")
    with pytest.raises(StudyError) as info:
        load_study(str(p))
    assert str(info.value) == "list.yaml: expected a mapping at the top level, got list ['a', 'b']"


# ------------------------ fig11: a hand mass the 3-joint integrator cannot carry ran, then the node failed
@pytest.mark.xfail(strict=True, reason="sim_node/plant3.py (node helper's): Arm3PlantParams has no stiffest-mode "
                   "check like PlantParams' MAX_OMEGA_H; sim.M3=1e-12 runs and the node's plant goes non-finite "
                   "(safe stop 'device fault: internal', exit 3) instead of a one-line refusal at load")
def test_task_hand_mass_the_integrator_cannot_carry_is_refused_at_load():
    from hybrid_hil.hil.fig11 import load_task
    with pytest.raises(ConfigError, match=r"^fig11\.yaml: sim\.(M3|step_hz): "):
        load_task("fig11", ["sim.M3=1e-12"])


# ------------------------------- hil replay --bus --speed 1e-300: an OverflowError traceback from sleep()
@pytest.mark.parametrize("speed", ["1e-300", "1e-9", "inf"])
def test_replay_speed_out_of_range_is_one_line(fig7_log, capsys, speed):
    rc = main(["replay", str(fig7_log), "--bus", "-i", "virtual", "-c", "review-s4", "--speed", speed])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and "Traceback" not in "\n".join(err), err
    assert err[-1].startswith("hil: error: speed: must be finite and >= 0.001"), err


# ------------------- a calibration written over a disk that fills: the previous file was left empty (0 bytes)
def test_a_failed_calibration_write_leaves_the_previous_file_whole(tmp_path, monkeypatch):
    """`hil calibrate --tare --calibration wrist.yaml --out wrist.yaml` on a full disk truncated wrist.yaml to
    0 bytes, then failed: the rig's only calibration gone.  Now the write is all or nothing, and names the file."""
    from hybrid_hil.drivers import calibration as cal_mod
    path = tmp_path / "wrist.yaml"
    cal = cal_mod.nominal_calibration()
    cal_mod.save(cal, path)
    before = path.read_bytes()

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(cal_mod.os, "fsync", full)
    with pytest.raises(OSError) as info:
        cal_mod.save(cal, path)
    assert str(path) in str(info.value) and "No space left on device" in str(info.value)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["wrist.yaml"]


# ----------- an experiment's bus section without an interface: the embedded rig ran, nothing said
def test_a_bus_section_without_interface_says_the_embedded_rig_runs(capsys, monkeypatch):
    """`bus: {channel: can0, bitrate: 1000000}` (interface forgotten) ran the simulator silently, the user
    believing the run was on the rig; python-can's CAN_CHANNEL alone already said so (drivers/bus.py)."""
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    import can.util
    monkeypatch.setattr(can.util, "load_config", lambda *a, **kw: {})
    rc = main(["run", "fig7", "--no-record", "--quiet", "--duration", "0.05", "--set", "bus.channel=can0",
               "--set", "bus.bitrate=1000000"])
    err = capsys.readouterr().err
    assert rc == 0
    assert ("hil: the experiment's bus section (channel=can0, bitrate=1000000) names no interface: no bus "
            "selected; using the embedded simulated rig") in err, err


# ------------- hil replay --bus --direction tx interrupted: the last recorded torque stayed commanded
# (the device held the controller's last enabled ActuatorCommand until its own watchdog)
def test_replaying_commands_onto_a_bus_ends_with_zero_torque(fig7_log):
    from hybrid_hil.drivers.contract import load_contract
    from hybrid_hil.logs.replay import replay_to_bus
    c = load_contract()
    cmd_id = c["ActuatorCommand"].frame_id
    sent, enabled = [], []

    class Bus:
        def send(self, msg, timeout=None):
            sent.append(msg)
            if msg.arbitration_id == cmd_id and c["ActuatorCommand"].unpack(bytes(msg.data))[0]:
                enabled.append(msg)

    def stop():       # interrupted in the middle of the run's enabled commands
        return len(enabled) >= 50
    n = replay_to_bus(fig7_log, Bus(), direction="tx", speed=1000.0, should_stop=stop, sleep=lambda s: None)
    cmds = [m for m in sent if m.arbitration_id == cmd_id]
    before, last = (c["ActuatorCommand"].unpack(bytes(m.data)) for m in cmds[-2:])
    assert len(enabled) == 50 and n == len(sent) - 1 and sent[-1] is cmds[-1]
    assert before[0] == 1 and last[0] == 0 and last[2:] == (0.0, 0.0)   # (unpack: enable, tick, tau1, tau2)
    # the closing command is one a Profile 1 receiver takes: the next alive counter, a valid CRC
    assert cmds[-1].data[1] & 0x0F == ((cmds[-2].data[1] & 0x0F) + 1) % 15
    p01 = pytest.importorskip("e2e.p01")
    assert p01.e2e_p01_check(bytearray(cmds[-1].data), c["ActuatorCommand"].data_id,
                             data_id_mode=p01.E2E_P01_DATAID_BOTH)
