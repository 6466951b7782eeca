"""The hil command end to end on the embedded rig: run, calibrate, replay, rerun; bad input."""
import json

import numpy as np
import pytest

from hybrid_hil.hil.cli import main


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_version_and_list(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "hybrid-hil" in capsys.readouterr().out
    rc, out, _ = run_cli(capsys, "run", "--list")
    assert rc == 0 and "fig9" in out and "fig7-10n" in out


def test_run_json_summary(capsys):
    rc, out, _ = run_cli(capsys, "run", "fig7", "--duration", "0.4", "--json", "--no-record")
    assert rc == 0
    summary = json.loads(out)
    assert summary["status"] == "completed" and summary["cycles"] == 900
    assert set(summary["metrics"]) >= {"rise_s", "overshoot_pct", "ss_max_err_N", "contact_lost_s"}
    assert summary["timing"]["missed_cycles"] == 0 and summary["counters"]["e2e_errors"] == 0


def test_recording_replays_and_reruns_exactly(capsys, tmp_path):
    log = tmp_path / "run.mcap"
    rc, _, _ = run_cli(capsys, "run", "fig7", "--duration", "0.3", "--quiet", "--out", str(log))
    assert rc == 0 and log.is_file()
    rc, out, _ = run_cli(capsys, "replay", str(log), "--json")
    assert rc == 0
    summary = json.loads(out)
    assert summary["topics"]["/controller/state"]["count"] == 800
    rc, out, _ = run_cli(capsys, "replay", str(log), "--rerun", "--json")
    result = json.loads(out)
    assert rc == 0 and result["commands_compared"] >= 790
    assert result["identical"] == result["commands_compared"] and result["max_abs_difference"] == 0.0


def test_calibration_file_makes_the_sensed_wrench_the_true_one(capsys, tmp_path):
    from hybrid_hil.logs.reader import LogReader
    cal = tmp_path / "wrist.yaml"
    rc, out, _ = run_cli(capsys, "calibrate", "--out", str(cal), "--no-record")
    assert rc == 0 and cal.is_file()
    log = tmp_path / "run.mcap"
    rc, _, _ = run_cli(capsys, "run", "fig7", "--duration", "0.6", "--quiet", "--calibration", str(cal),
                       "--out", str(log))
    assert rc == 0
    sensed, truth = {}, {}
    for m in LogReader(log, topics=["/wrist/wrench", "/sim/truth"]):
        (sensed if m.topic == "/wrist/wrench" else truth)[m.log_time] = m.data
    common = sorted(set(sensed) & set(truth))
    assert len(common) > 500
    s = np.array([sensed[t][:2] for t in common])
    tr = np.array([truth[t][0][:2] for t in common])
    err = s - tr
    full_scale = 100.0   # N, the wrist's force full scale
    # per-sample noise is ~0.2 N; the calibration error itself is what averages out
    assert np.all(np.abs(err.mean(axis=0)) < 0.005 * full_scale)
    assert np.all(np.sqrt((err ** 2).mean(axis=0)) < 0.5)


def test_bad_experiment_and_calibration_are_one_line_errors(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rate_hz: fast\n")
    rc, out, err = run_cli(capsys, "run", str(bad), "--no-record")
    assert rc == 2 and err.strip().count("\n") == 0
    assert err.startswith("hil: error: bad.yaml: rate_hz: expected a number")
    badcal = tmp_path / "cal.yaml"
    badcal.write_text("matrix: [[1, 2]]\n")
    rc, out, err = run_cli(capsys, "run", "fig7", "--calibration", str(badcal), "--no-record")
    assert rc == 2 and err.startswith("hil: error:") and err.strip().count("\n") == 0
    rc, out, err = run_cli(capsys, "run", "fig7", "-i", "no_such_interface", "-c", "x", "--no-record")
    assert rc == 2 and "cannot open CAN bus" in err
