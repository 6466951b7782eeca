"""hil sweep: study expansion and validation, the local pool against hil run --json, failures, resume, plots."""
import json
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybrid_hil.drivers.errors import HilError
from hybrid_hil.hil.cli import main
from hybrid_hil.hil.study import StudyError, load_study, yaml_scalar
from hybrid_hil.hil.sweep import check_bounds, run_study
from hybrid_hil.hil.sweep_table import CSV_FILE, JOURNAL, PARQUET_FILE, WORST_FILE, Results, read_rows, worst_cases

from .conftest import SWEEP_STUDY, parse_hil_args

# pytest-xdist (-n auto --dist loadgroup): the sweep tests on one worker, so the session's local_sweep
# fixture (8 runs on 2 worker processes) is run once, not once per xdist worker
pytestmark = pytest.mark.xdist_group("sweep")

METRICS = ("rise_s", "overshoot_pct", "ss_max_err_N", "contact_lost_s")


def write(tmp_path, text, name="study.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


# ------------------------------------------------------------------------------------- the study file
def test_axes_expand_as_product_zip_range_random_and_scale(tmp_path):
    study = load_study(write(tmp_path, """
experiment: fig7
axes:
  - {key: rate_hz, values: [500, 1000]}
  - {key: sim.plant.Kr, range: {start: 3.0e5, stop: 3.0e6, num: 3, spacing: log}}
  - {name: friction, scale: [0.5, 1.0], keys: [sim.plant.friction.tau_c, sim.plant.friction.tau_s]}
"""))
    assert len(study.points) == 2 * 3 * 2
    assert study.columns == ["rate_hz", "sim.plant.Kr", "friction"]
    assert [p.values["sim.plant.Kr"] for p in study.points[:6:2]] == [3e5, pytest.approx(3e5 * math.sqrt(10)), 3e6]
    # a scale axis multiplies the experiment's own value (the plant's Appendix A friction)
    half = study.points[0].overrides
    assert "sim.plant.friction.tau_c=[2.5,1.75]" in half and "sim.plant.friction.tau_s=[2.875,2.3]" in half
    zipped = load_study(write(tmp_path, """
experiment: fig7
combine: zip
axes:
  - {key: rate_hz, values: [250, 500, 1000]}
  - {key: sim.wrist.seed, random: {low: 0, high: 1000, n: 3, seed: 7, integer: true}}
"""))
    assert [p.values["rate_hz"] for p in zipped.points] == [250, 500, 1000]
    seeds = [p.values["sim.wrist.seed"] for p in zipped.points]
    assert all(isinstance(s, int) for s in seeds)
    again = load_study(str(tmp_path / "study.yaml"))
    assert [p.values["sim.wrist.seed"] for p in again.points] == seeds   # seeded: the same samples


def test_override_text_reads_back_as_exactly_the_value():
    import yaml
    for v in (3e-05, 1e16, 0.1 + 0.2, 900000.0, -2.5e-300, 7, True, [1.5, 3e-5], "paper"):
        assert yaml.safe_load(yaml_scalar(v)) == v


def test_shipped_studies_are_valid_for_every_point():
    grid = load_study("robustness")
    assert len(grid.points) == 4 * 3 * 3 * 3 * 6 == 648
    assert [a.name for a in grid.axes] == ["rate_hz", "sim.plant.Kr", "friction", "mass", "wrist_seed"]
    assert grid.record == "failures" and "contact_lost_s" in grid.bounds
    gains = load_study("fig8-gains")
    assert len(gains.points) == 25 and gains.experiment == "fig8"
    assert load_study("robustness", experiment="fig8", validate=False).experiment == "fig8"


@pytest.mark.parametrize("body, named", [
    ("experiment: fig7\naxes: [{key: sim.plant.Krr, values: [1.0]}]", "sim.plant.Krr: unknown key"),
    ("experiment: fig7\naxes: [{key: rate_hz, values: []}]", "empty axis"),
    ("experiment: fig7\naxes: [{key: rate_hz, values: [1000, 1.0e6]}]", "point 1 (rate_hz=1000000.0)"),
    ("experiment: fig7\naxes: [{key: sim.plant.Kr, range: {start: 0, stop: 1.0e6, num: 3, spacing: log}}]",
     "log range needs start and stop > 0"),
    ("experiment: fig7\naxes: [{name: f, scale: [0.5], keys: [sim.plant.friction.tau_x]}]", "tau_x: unknown key"),
    ("experiment: fig7\naxes: [{key: sim.plant.friction.tau_s, values: [[1.0, 1.0]]}]", "tau_s: must be >= tau_c"),
    ("experiment: fig7\ncombine: zip\naxes: [{key: rate_hz, values: [500, 1000]}, {key: sim.wrist.seed, values: [1]}]",
     "zip needs axes of one length"),
    ("experiment: fig77\naxes: [{key: rate_hz, values: [500]}]", "fig77: no such experiment"),
    ("experiment: fig7\naxis: [{key: rate_hz, values: [500]}]", "axis: unknown key"),
    ("experiment: fig7\nrecord: some\naxes: [{key: rate_hz, values: [500]}]", "record: 'some'"),
    ("experiment: fig7\naxes: [{key: rate_hz, random: {low: 100, high: 900, n: 3}}]", "needs seed"),
    ("experiment: fig7\naxes: [{key: status, values: [1]}]", "'status' is a column"),
    ("experiment: fig7\naxes: [{key: clock, values: [lockstep, wall]}]", "point 1 (clock=wall): clock: 'wall'"),
])
def test_a_bad_study_fails_at_load_with_one_line_naming_it(tmp_path, capsys, body, named):
    path = write(tmp_path, body)
    with pytest.raises(StudyError) as exc:
        load_study(path)
    assert isinstance(exc.value, HilError)
    text = str(exc.value)
    assert named in text and text.startswith("study.yaml:") and "\n" not in text
    out = tmp_path / "out"
    rc = main(["sweep", path, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("hil: error: study.yaml:") and len(err.strip().splitlines()) == 1
    assert not out.exists()   # nothing ran


def test_bounds_and_worst_cases():
    assert check_bounds({"a": 1.0, "b": 0.5}, {"a": (-math.inf, 2.0), "b": (0.6, math.inf)}) == ["b=0.5 < 0.6"]
    assert check_bounds({}, {"a": (-math.inf, 1.0)}) == ["a not computed"]
    rows = [{"point": 0, "err": 1.0, "on_time_fraction": 0.9}, {"point": 1, "err": 3.0, "on_time_fraction": 0.5},
            {"point": 2, "err": float("nan")}]
    worst = worst_cases(rows, ["err", "on_time_fraction"])
    assert worst["err"][:2] == (3.0, "max") and worst["on_time_fraction"][:2] == (0.5, "min")


# ------------------------------------------------------------------------------------- running
def test_every_row_is_hil_run_json_of_its_point_bit_for_bit(local_sweep, capsys):
    study, out = local_sweep
    rows = read_rows(out)
    assert [r["point"] for r in rows] == list(range(8)) and all(r["status"] == "completed" for r in rows)
    for r in rows:
        rc = main(["run", "fig7", "--json", "--no-record", *[a for s in shlex.split(r["overrides"]) for a in ("--set", s)]])
        summary = json.loads(capsys.readouterr().out)
        assert rc == 0 and summary["status"] == "completed" and summary["cycles"] == r["cycles"]
        assert set(summary["metrics"]) == set(METRICS)
        for m, v in summary["metrics"].items():
            assert r[m] == v, (r["point"], m)     # exact: no tolerance
    # the axis values are the row's, and the row's overrides are the point's
    assert {(r["sim.plant.Kr"], r["friction"], r["seed"]) for r in rows} == {
        (kr, f, s) for kr in (3e5, 9e5) for f in (0.8, 1.2) for s in (0, 1)}
    # a scale axis: the row holds the factor, its overrides the scaled friction of the plant
    assert "sim.plant.friction.tau_c=[4.0,2.8000000000000003]" in rows[0]["overrides"]


def test_csv_parquet_and_worst_hold_the_journal_exactly(local_sweep):
    import csv

    import pyarrow.parquet as pq
    study, out = local_sweep
    rows = read_rows(out)
    with open(out / CSV_FILE) as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 8
    for r, c in zip(rows, table):
        assert int(c["point"]) == r["point"] and c["status"] == "completed"
        assert all(float(c[m]) == r[m] for m in METRICS)
    pt = pq.read_table(out / PARQUET_FILE).to_pylist()
    assert [p["point"] for p in pt] == list(range(8))
    assert all(p[m] == r[m] for p, r in zip(pt, rows) for m in METRICS)
    assert all(p["sim.plant.Kr"] == r["sim.plant.Kr"] for p, r in zip(pt, rows))
    with open(out / WORST_FILE) as fh:
        worst = {w["metric"]: w for w in csv.DictReader(fh)}
    assert float(worst["ss_max_err_N"]["worst"]) == max(r["ss_max_err_N"] for r in rows)


def test_failures_are_rows_and_their_recordings_are_kept(tmp_path):
    study = load_study(write(tmp_path, """
experiment: fig7
set: [duration_s=0.3, settle_s=0.2]
record: failures
points:
  - {limits.force_max: 1.0}
  - {calibration: no-such-calibration.yaml}
  - {rate_hz: 1000}
"""))
    results = run_study(study, tmp_path / "out", parse_hil_args, workers=2, quiet=True)
    rows = {r["point"]: r for r in results.ordered_rows()}
    assert rows[0]["status"] == "safe_stop" and "force" in rows[0]["reason"] and rows[0]["within_bounds"] is False
    assert rows[1]["status"] == "failed" and "no-such-calibration" in rows[1]["reason"]
    assert rows[2]["status"] == "completed" and rows[2]["within_bounds"]
    assert Path(rows[0]["recording"]).stat().st_size > 0          # the safe stop can be replayed
    assert "recording" not in rows[2]
    assert sorted(p.name for p in (tmp_path / "out" / "recordings").iterdir()) == ["point-00000.mcap"]


def test_an_out_folder_with_results_needs_resume(local_sweep):
    study, out = local_sweep
    with pytest.raises(StudyError, match="--resume"):
        Results(out, study, resume=False)


def test_resume_after_a_kill_runs_only_the_missing_points(local_sweep, tmp_path):
    study, reference = local_sweep
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "hybrid_hil.hil.cli", "sweep", str(SWEEP_STUDY), "--out", str(out),
                             "--workers", "1", "--quiet"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / JOURNAL
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if journal.exists() and len(journal.read_text().splitlines()) >= 3:
                break
            if proc.poll() is not None:
                pytest.fail(f"the study ended before it could be killed (rc {proc.returncode})")
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    before = read_rows(out)
    assert 3 <= len(before) < 8
    with open(journal, "a") as fh:
        fh.write('{"point": 7, "torn')      # a row cut by the kill: counted, dropped, its point re-run
    results = run_study(study, out, parse_hil_args, workers=2, resume=True, quiet=True)
    after = read_rows(out)
    assert [r["point"] for r in after] == list(range(8))          # each point exactly once
    assert results.torn == 1
    for r in before:                                              # the finished points were not re-run
        assert next(a for a in after if a["point"] == r["point"]) == r
    ref = {r["point"]: r for r in read_rows(reference)}
    for r in after:
        assert all(r[m] == ref[r["point"]][m] for m in METRICS)
    # a complete study resumed again runs nothing
    again = run_study(study, out, parse_hil_args, workers=2, resume=True, quiet=True)
    assert len(again.rows) == 8 and read_rows(out) == after


def test_plot_line_and_heat_map(local_sweep, capsys):
    study, out = local_sweep
    rc = main(["sweep", "--plot", "ss_max_err_N", "--out", str(out)])
    assert rc == 0 and (out / "ss_max_err_N-sim.plant.Kr.png").stat().st_size > 0
    rc = main(["sweep", str(SWEEP_STUDY), "--out", str(out), "--plot", "rise_s", "--x", "friction", "--y", "seed",
               "--plot-file", str(out / "heat.png")])
    assert rc == 0 and (out / "heat.png").stat().st_size > 0
    capsys.readouterr()
    rc = main(["sweep", "--plot", "no_such_metric", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "no_such_metric" in err and "rise_s" in err


def test_without_pyarrow_the_csv_is_written_and_a_warning_says_why(local_sweep, tmp_path, monkeypatch):
    import shutil
    study, out = local_sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / PARQUET_FILE).unlink()
    monkeypatch.setitem(sys.modules, "pyarrow", None)     # import pyarrow -> ImportError
    results = Results(copy, study, resume=True)
    notes = results.close()
    assert notes and "pyarrow" in notes[0] and "[sweep]" in notes[0]
    assert not (copy / PARQUET_FILE).exists() and len((copy / CSV_FILE).read_text().splitlines()) == 9


def test_a_point_whose_worker_died_runs_again_on_resume(local_sweep, tmp_path):
    study, reference = local_sweep
    ref = read_rows(reference)
    out = tmp_path / "lost"
    out.mkdir()
    lost = {"point": 0, "status": "failed", "reason": "worker lost: BrokenProcessPool", "worker_lost": True,
            "within_bounds": False, "overrides": ref[0]["overrides"]}
    (out / JOURNAL).write_text("".join(json.dumps(r) + "\n" for r in [lost, *ref[1:]]))
    asked = []

    def executor(tasks):            # stands in for the pool: records what it is asked to run
        asked.extend(t["index"] for t in tasks)
        yield from (dict(ref[t["index"]]) for t in tasks)
    results = run_study(study, out, parse_hil_args, resume=True, quiet=True, executor=executor)
    assert asked == [0] and results.lost == 1
    assert read_rows(out) == ref and "worker lost" not in (out / JOURNAL).read_text()


def test_cli_list_dry_run_and_json(local_sweep, capsys):
    study, out = local_sweep
    assert main(["sweep", "--list"]) == 0
    listed = capsys.readouterr().out
    assert "robustness" in listed and "fig8-gains" in listed
    assert main(["sweep", str(SWEEP_STUDY), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 8 and "--set sim.plant.Kr=300000.0" in lines[0] and "--set sim.wrist.seed=0" in lines[0]
    # a complete study resumed: nothing runs, the table comes back as JSON
    assert main(["sweep", str(SWEEP_STUDY), "--out", str(out), "--resume", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["points"] == 8 and [r["point"] for r in got["rows"]] == list(range(8))
    assert got["worst"]["ss_max_err_N"]["value"] == max(r["ss_max_err_N"] for r in read_rows(out))


def test_values_added_to_an_axis_run_alone_on_resume_and_the_grid_is_renumbered(local_sweep, tmp_path):
    import shutil
    study, reference = local_sweep
    out = tmp_path / "grown"
    shutil.copytree(reference, out)
    grown = load_study(write(tmp_path, SWEEP_STUDY.read_text().replace("values: [3.0e5, 9.0e5]",
                                                                        "values: [1.5e5, 3.0e5, 9.0e5]"),
                             name="sweep_study.yaml"))
    assert grown.fingerprint == study.fingerprint and len(grown.points) == 12
    asked = []

    def executor(tasks):
        for t in tasks:
            asked.append(t["index"])
            yield {"point": t["index"], **t["values"], "status": "completed", "within_bounds": True,
                   "overrides": shlex.join(t["overrides"])}
    run_study(grown, out, parse_hil_args, resume=True, quiet=True, executor=executor)
    assert asked == [0, 1, 2, 3]                                   # Kr 1.5e5: the new points only
    rows = read_rows(out)
    assert [r["point"] for r in rows] == list(range(12))
    assert all(r["sim.plant.Kr"] == p.values["sim.plant.Kr"] and r["seed"] == p.values["seed"]
               for r, p in zip(rows, grown.points))
    old = {r["overrides"]: r for r in read_rows(reference)}
    assert all({k: v for k, v in r.items() if k != "point"} == {k: v for k, v in old[r["overrides"]].items()
                                                              if k != "point"} for r in rows[4:])
