"""Start-up split of a warm ``hil run fig7 --duration 0.1``: where the wall second goes.

    .venv/bin/python bench/startup.py [--runs 5] [--experiment fig7] [--duration 0.1]
                                      [--baseline DIR] [--bytecode {as-is,compiled,source}]

1. The whole command as a user runs it (a fresh interpreter each time, numba's cache warm):
   wall time and CPU time (user + sys of the child), min/median/max of ``--runs``.
2. The split, measured in a fresh interpreter per run that times each phase of
   ``hil run`` by wrapping the functions that do it (nothing in the package changes):
   interpreter start (to the child's first statement), imports (``hybrid_hil.hil.cli``, then
   ``hybrid_hil.hil.run`` and what it pulls in), config (experiment load), recorder start, rig
   build (the simulated node; numba loads its cached kernels here), calibration (the fixture
   programme + fit), tare, the loop, recording close; "other" is the rest of ``main``
   (argument parsing, bus choice, run description, summary); exit: from ``main``'s return to
   the process's end (module teardown, atexit).  Median per phase over the runs.

``--baseline DIR``: a second checkout (e.g. ``git worktree add /tmp/base eec33a5`` with its own
``.venv``) measured in the same minutes: its runs alternate with this tree's, so both see the
same load; the ratio of the medians is the figure that survives a noisy machine.

``--bytecode``: ``as-is`` runs whatever ``__pycache__`` holds (with PYTHONDONTWRITEBYTECODE=1 in
the environment, as on the team's machine, the package's own modules are compiled from source on
every run: ~56 modules); ``compiled`` writes the package's ``.pyc`` first (``compileall``: what a
normal install, or any run without PYTHONDONTWRITEBYTECODE, leaves behind); ``source`` deletes
the package's ``.pyc`` first (numba's cache files in ``__pycache__`` are kept).  The same mode
is applied to both trees.
``--identity``: instead of timing, run ``hil run EXP --duration 0.5`` for fig7, fig8 and fig9 in
both trees and compare the recordings (bench/recording_identity.py's streams: every message after
the loop starts) and their attachments (config.yaml, calibration.yaml but its ``date:`` line).
The machine is shared: the load (``os.getloadavg``) is printed beside the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = ("hil", "drivers", "sim_node", "logs")

CHILD = r"""
import json, sys, time
T = {"t0": time.perf_counter()}
import hybrid_hil.hil.cli as cli
T["cli"] = time.perf_counter()
import hybrid_hil.hil.run as run
T["imports"] = time.perf_counter()
phases = {}

def timed(owner, name, key):
    fn = getattr(owner, name)
    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            phases[key] = phases.get(key, 0.0) + time.perf_counter() - t
    setattr(owner, name, wrapper)

import hybrid_hil.hil.rig as rig
import hybrid_hil.hil.calibrate as calibrate
import hybrid_hil.hil.loop as loop
import hybrid_hil.logs.recorder as recorder
timed(run, "load_experiment", "config")
timed(rig.EmbeddedRig, "__init__", "rig")
timed(calibrate, "calibrate_embedded", "calibration")
timed(calibrate, "collect_no_load", "tare")
timed(loop.ControlLoop, "run", "loop")
timed(recorder.Recorder, "start", "recorder_start")
timed(recorder.Recorder, "close", "recording_close")
rc = cli.main(sys.argv[1:])
T["end"] = time.perf_counter()
out = {"t0": T["t0"], "end": T["end"], "import_cli": T["cli"] - T["t0"], "import_run": T["imports"] - T["cli"],
       **phases, "main": T["end"] - T["imports"]}
print("SPLIT " + json.dumps(out), file=sys.stderr)
sys.exit(rc)
"""

PHASES = ("interpreter", "import_cli", "import_run", "config", "recorder_start", "rig", "calibration", "tare",
          "loop", "recording_close", "other", "exit", "wall")


def cmd(exp: str, duration: float, out: str) -> list[str]:
    return ["run", exp, "--duration", str(duration), "--out", out, "--quiet", "--json"]


def python_of(tree: Path) -> str:
    return str(tree / ".venv" / "bin" / "python")


def set_bytecode(tree: Path, mode: str) -> None:
    if mode == "compiled":
        subprocess.run([python_of(tree), "-m", "compileall", "-q", *[str(tree / d) for d in PACKAGE_DIRS]],
                       check=True, capture_output=True)
    elif mode == "source":
        for d in PACKAGE_DIRS:
            for pyc in (tree / d).rglob("__pycache__/*.pyc"):
                pyc.unlink()


def run_child(py: str, argv: list[str], cwd: Path) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the child: user + sys from its own rusage (wait4), the completed process)."""
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        t = time.perf_counter()
        p = subprocess.Popen([py, *argv], stdout=fo, stderr=fe, cwd=cwd)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0)
        fe.seek(0)
        r = subprocess.CompletedProcess(p.args, p.returncode, fo.read(), fe.read())
    if r.returncode != 0:
        raise SystemExit(f"{py} {' '.join(argv)} failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    return wall, usage.ru_utime + usage.ru_stime, r


def split_of(r: subprocess.CompletedProcess, t_start: float, t_stop: float) -> dict:
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("SPLIT ")][-1]
    s = json.loads(line[6:])
    # perf_counter is CLOCK_MONOTONIC on Linux: the parent's and the child's readings compare
    s["interpreter"] = s.pop("t0") - t_start
    s["exit"] = t_stop - s.pop("end")
    s["other"] = s["main"] - sum(s.get(k, 0.0) for k in ("config", "recorder_start", "rig", "calibration", "tare",
                                                         "loop", "recording_close"))
    s["wall"] = t_stop - t_start
    return s


def measure(trees: dict[str, Path], a, tmp: str) -> dict[str, dict]:
    res = {name: {"walls": [], "cpus": [], "splits": []} for name in trees}
    for name, tree in trees.items():   # warm numba's cache and the OS's file cache first
        run_child(python_of(tree), ["-m", "hybrid_hil.hil.cli", *cmd(a.experiment, a.duration,
                                                                      f"{tmp}/{name}-warm.mcap")], tree)
    for i in range(a.runs):
        for name, tree in trees.items():
            wall, cpu, r = run_child(python_of(tree), ["-m", "hybrid_hil.hil.cli",
                                                       *cmd(a.experiment, a.duration, f"{tmp}/{name}-w{i}.mcap")], tree)
            assert json.loads(r.stdout)["status"] == "completed"
            res[name]["walls"].append(wall)
            res[name]["cpus"].append(cpu)
    for i in range(a.runs):
        for name, tree in trees.items():
            t = time.perf_counter()
            _, _, r = run_child(python_of(tree), ["-c", CHILD, *cmd(a.experiment, a.duration,
                                                                    f"{tmp}/{name}-s{i}.mcap")], tree)
            res[name]["splits"].append(split_of(r, t, time.perf_counter()))
    return res


def identity(trees: dict[str, Path], tmp: str) -> bool:
    """This tree's recordings against the baseline's: the same streams and attachments."""
    sys.path.insert(0, str(HERE))
    from bench.recording_identity import streams
    from mcap.reader import make_reader

    def attachments(path: str) -> dict:
        with open(path, "rb") as f:
            return {a.name: "\n".join(ln for ln in a.data.decode().splitlines() if not ln.startswith("date:"))
                    for a in make_reader(f).iter_attachments()}
    same = True
    for exp in ("fig7", "fig8", "fig9"):
        paths = {}
        for name, tree in trees.items():
            paths[name] = f"{tmp}/{name}-{exp}-id.mcap"
            run_child(python_of(tree), ["-m", "hybrid_hil.hil.cli", *cmd(exp, 0.5, paths[name])], tree)
        s_ok = streams(paths["this"]) == streams(paths["baseline"])
        a_ok = attachments(paths["this"]) == attachments(paths["baseline"])
        print(f"{exp}: message streams {'identical' if s_ok else 'DIFFER'}, attachments "
              f"{'identical' if a_ok else 'DIFFER'} (but the calibration's date)")
        same = same and s_ok and a_ok
    return same


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--experiment", default="fig7")
    ap.add_argument("--duration", type=float, default=0.1)
    ap.add_argument("--baseline", type=Path, help="a second checkout with its own .venv, measured alongside")
    ap.add_argument("--bytecode", choices=("as-is", "compiled", "source"), default="as-is")
    ap.add_argument("--json", metavar="FILE", help="also write every run's figures as JSON")
    ap.add_argument("--identity", action="store_true", help="compare recordings with --baseline's; no timing")
    a = ap.parse_args()
    trees = {"this": HERE}
    if a.baseline is not None:
        trees["baseline"] = a.baseline.resolve()
    if a.identity:
        if a.baseline is None:
            ap.error("--identity needs --baseline DIR")
        with tempfile.TemporaryDirectory() as tmp:
            sys.exit(0 if identity(trees, tmp) else 1)
    for tree in trees.values():
        set_bytecode(tree, a.bytecode)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        res = measure(trees, a, tmp)
    load1 = os.getloadavg()[0]
    med = statistics.median
    print(f"`hil run {a.experiment} --duration {a.duration}` (warm, recorded), {a.runs} runs per tree, "
          f"bytecode {a.bytecode}; load {load0:.2f} -> {load1:.2f} (1 min average) on {os.cpu_count()} cores")
    for name, r in res.items():
        w, c = r["walls"], r["cpus"]
        print(f"  {name:8s} ({trees[name]}): wall min {min(w):.3f} / median {med(w):.3f} / max {max(w):.3f} s; "
              f"CPU min {min(c):.3f} / median {med(c):.3f} / max {max(c):.3f} s")
    if "baseline" in res:
        for what in ("walls", "cpus"):
            print(f"  this / baseline, median {what[:-1]}: "
                  f"{med(res['this'][what]) / med(res['baseline'][what]):.3f}")
    names = list(res)
    print("split (median of the runs, s): " + "  ".join(f"{n:>9s}" for n in names))
    for k in PHASES:
        vals = [med([s.get(k, 0.0) for s in res[n]["splits"]]) for n in names]
        print(f"  {k:18s} " + "  ".join(f"{v:9.3f}" for v in vals))
    if a.json:
        Path(a.json).write_text(json.dumps({"args": {k: str(v) for k, v in vars(a).items()}, "load": [load0, load1],
                                            "results": res}, indent=1))


if __name__ == "__main__":
    main()
