"""Which bus the commands use, said on stderr when it is not given with -i/-c (issue 15); small CLI items."""
import json

import pytest

from hybrid_hil.hil.cli import build_parser, main


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_bare_hil_prints_help_and_exits_2(capsys):
    rc, out, err = run_cli(capsys)
    assert rc == 2 and "usage: hil" in err and "run" in err


def test_every_sim_option_has_help():
    parser = build_parser()
    sim = parser._subparsers._group_actions[0].choices["sim"]
    for action in sim._actions:
        assert action.help, f"hil sim {action.option_strings or action.dest}: no help text"


def test_run_on_a_bus_named_by_the_environment_says_so(capsys, monkeypatch):
    """CAN_INTERFACE/CAN_CHANNEL select a bus as python-can does; hil run says which, instead of simulating."""
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "hil-test-env-bus")
    rc, out, err = run_cli(capsys, "run", "fig7", "--duration", "0.05", "--no-record", "--json")
    assert "no -i/-c given: using the CAN bus interface=virtual, channel=hil-test-env-bus" in err
    assert "CAN_INTERFACE=virtual" in err and "--embedded" in err
    summary = json.loads(out)
    assert summary["clock"] == "device"            # it drove the bus (nobody answers there), not the rig
    assert rc == 3 and summary["status"].startswith("safe_stop")   # and safe-stopped, nobody answering


def test_embedded_overrides_the_configuration_and_says_so(capsys, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "hil-test-env-bus")
    rc, out, err = run_cli(capsys, "run", "fig7", "--duration", "0.05", "--no-record", "--json", "--embedded")
    assert "--embedded: not using the CAN bus interface=virtual" in err and "embedded simulated rig" in err
    assert rc == 0 and json.loads(out)["clock"] == "lockstep"


def test_embedded_refuses_bus_flags(capsys):
    rc, _, err = run_cli(capsys, "run", "fig7", "--embedded", "-i", "virtual", "-c", "x")
    assert rc == 2 and "hil: error: --embedded" in err and len(err.strip().splitlines()) == 1


def test_a_channel_alone_runs_the_rig_and_says_why(capsys, monkeypatch):
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    rc, out, err = run_cli(capsys, "run", "fig7", "--duration", "0.05", "--no-record", "--json")
    assert rc == 0 and json.loads(out)["clock"] == "lockstep"
    assert "CAN_CHANNEL=vcan0" in err and "names no interface" in err and "embedded simulated rig" in err


def test_sim_takes_its_bus_from_python_can_config_and_says_so(capsys, monkeypatch, tmp_path):
    import can.util
    conf = tmp_path / "can.conf"
    conf.write_text("[default]\ninterface = virtual\nchannel = hil-test-conf-bus\n")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(conf)])
    rc, _, err = run_cli(capsys, "sim", "--duration", "0.2")
    assert rc == 0
    assert "using the CAN bus interface=virtual, channel=hil-test-conf-bus" in err and str(conf) in err


def test_sim_without_any_bus_refuses_naming_the_ways_to_give_one(capsys):
    rc, _, err = run_cli(capsys, "sim", "--duration", "0.2")
    assert rc == 2 and "CAN_INTERFACE" in err and "can.conf" in err


@pytest.mark.parametrize("value,ok", [("0.5", True), ("0.99", False)])
def test_frame_deadline_sets_the_wait_fraction(capsys, value, ok):
    from hybrid_hil.hil.experiment import load_experiment
    from hybrid_hil.hil.run import _overrides
    args = build_parser().parse_args(["run", "fig7", "--frame-deadline", value])
    assert f"limits.frame_wait_fraction={float(value)}" in _overrides(args)
    if ok:
        assert load_experiment("fig7", _overrides(args)).limits.frame_wait_fraction == 0.5
    else:
        rc, _, err = run_cli(capsys, "run", "fig7", "--frame-deadline", value, "--no-record")
        assert rc == 2 and "frame_wait_fraction" in err


def test_sim_live_serves_without_a_file(capsys, tmp_path, monkeypatch):
    pytest.importorskip("foxglove")
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(capsys, "sim", "-i", "virtual", "-c", "hil-test-sim-live", "--live", "0", "--duration", "0.3")
    assert rc == 0 and "live view on ws://127.0.0.1:" in err
    assert "messages served, 0 dropped" in err and "recorded" not in err
    assert list(tmp_path.iterdir()) == []           # --live alone writes no recording


def test_an_fd_run_records_fd_frames_and_reruns_exactly(capsys, tmp_path):
    """hil run --fd on the embedded rig: the 3-frame FD cycle, recorded on /can/fd/*, rerun bit for bit."""
    log = tmp_path / "fd.mcap"
    rc, out, _ = run_cli(capsys, "run", "fig7", "--fd", "--duration", "0.2", "--json", "--out", str(log))
    assert rc == 0
    summary = json.loads(out)
    assert summary["e2e"]["SensorsFD"]["ok"] > 0 and summary["e2e"]["JointEncoders"]["ok"] == 0
    rc, out, _ = run_cli(capsys, "replay", str(log), "--json")
    rep = json.loads(out)
    topics = rep["topics"]
    assert topics["/can/fd/rx"]["count"] > 0 and "/can/rx" not in topics
    assert rep["e2e"]["from_frames"]["rx"]["SensorsFD"]["ok"] == summary["e2e"]["SensorsFD"]["ok"]
    rc, out, _ = run_cli(capsys, "replay", str(log), "--rerun", "--json")
    r = json.loads(out)
    assert rc == 0 and r["commands_compared"] > 100 and r["identical"] == r["commands_compared"]
