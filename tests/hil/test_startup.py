"""What `hil run` does at start-up (issue 13): only the modules its experiment needs, and the cyclic
collector back as it was after every command.  The time itself is bench/startup.py's, not a test's."""
import gc
import json
import subprocess
import sys

import pytest

from hybrid_hil.hil.cli import main

THREE_JOINT = ("hybrid_hil.hil.fig11", "hybrid_hil.hil.strategy", "hybrid_hil.hil.taskloop",
               "hybrid_hil.drivers.arm3", "hybrid_hil.sim_node.plant3", "hybrid_hil.sim_node.peg")


def test_an_experiment_run_imports_none_of_the_3_joint_rig():
    code = ("import json, sys\n"
            "from hybrid_hil.hil.cli import main\n"
            "rc = main(['run', 'fig7', '--duration', '0.05', '--no-record', '--json'])\n"
            "print(json.dumps({'rc': rc, 'mods': sorted(sys.modules)}))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["rc"] == 0
    assert not set(THREE_JOINT) & set(got["mods"]), set(THREE_JOINT) & set(got["mods"])


def test_task_names_are_told_from_experiments_as_before(tmp_path):
    from hybrid_hil.hil import fig11, tasks
    assert fig11.is_task is tasks.is_task and fig11.is_task_file is tasks.is_task_file
    assert tasks.is_task("fig11") and not tasks.is_task("fig7") and not tasks.is_task(None)
    task_file = tmp_path / "mine.yaml"
    task_file.write_text("strategy: {phases: {}}\n")
    assert tasks.is_task(str(task_file)) and tasks.is_task_file(task_file)
    (tmp_path / "exp.yaml").write_text("duration_s: 1\n")
    (tmp_path / "bad.yaml").write_text("a: [\n")
    assert not tasks.is_task(str(tmp_path / "exp.yaml")) and not tasks.is_task(str(tmp_path / "bad.yaml"))
    assert not tasks.is_task(str(tmp_path / "none.yaml"))


@pytest.mark.parametrize("enabled", [True, False])
@pytest.mark.parametrize("argv", [["run", "fig7", "--duration", "0.05", "--no-record", "--json"],
                                  ["run", "no-such-experiment"],
                                  ["run", "--list"]])
def test_the_collector_is_as_it_was_after_a_command(capsys, enabled, argv):
    was = gc.isenabled()
    (gc.enable if enabled else gc.disable)()
    try:
        rc = main(argv)
        assert gc.isenabled() is enabled, (argv, rc)
    finally:
        (gc.enable if was else gc.disable)()
    capsys.readouterr()


def test_the_collector_is_on_for_the_other_commands(tmp_path, capsys, monkeypatch):
    """`hil run` / `hil calibrate` start up without cyclic collections; every other command runs with
    the collector on (a `hil sim` node or a replay may run for long)."""
    seen = {}
    import hybrid_hil.hil.replay as replay

    def fake_main(args):
        seen["enabled"] = gc.isenabled()
        return 0
    monkeypatch.setattr(replay, "main", fake_main)
    assert gc.isenabled()
    assert main(["replay", str(tmp_path / "x.mcap")]) == 0
    assert seen["enabled"] is True
