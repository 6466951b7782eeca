"""Replay throughput: `hil replay --json` of a 60 s fig9 recording, messages per wall and per CPU second.

    .venv/bin/python bench/replay_speed.py [--duration 60] [--runs 3] [--recording RUN.mcap ...]
        [--compare /path/to/baseline/worktree] [--check-same] [--profile]

Records `hil run fig9 --duration 60` (lockstep, embedded rig) once, unless ``--recording``
names one or more, then times `hil replay RUN.mcap --json` as a user runs it (a fresh
interpreter each time, the whole command: imports, read, decode, arrays, E2E re-classification of
every frame, metrics, JSON), ``--runs`` times.  Each run's wall time, CPU time (user + system
of the child, from ``wait4``) and peak RSS are measured; it prints the medians and the
throughputs: messages read / median wall seconds and messages read / median CPU seconds.

``--compare DIR``: the same command from another checkout's ``.venv/bin/hil`` (e.g. a
worktree of main), runs alternated with this tree's in the same minutes; also prints the
ratios.  ``--check-same``: the two trees' ``--json`` outputs must be byte-identical (stdout and
stderr).  ``--split``: where one replay's CPU goes, in a fresh interpreter of each tree (process CPU
time of: the imports of the command and of its experiment loader, ``load_run``, ``summarize``
(its first call loads the bus contract: cantools), the JSON), median of ``--runs``.
``--profile``: one more replay in this process under cProfile, the 25 costliest functions.  The machine is shared: quote the load (printed) and prefer the CPU figures.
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

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def record(path: str, duration: float) -> None:
    r = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig9", "--duration", str(duration),
                        "--out", path, "--quiet", "--json"], capture_output=True, text=True, check=True)
    s = json.loads(r.stdout)
    assert s["status"] == "completed" and s["recorder"]["dropped"] == 0, s["status"]


def replay(hil: str, path: str) -> tuple[float, float, float, bytes, bytes]:
    """(wall s, CPU s, peak RSS MB, stdout, stderr) of one ``hil replay PATH --json``."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t = time.perf_counter()
        p = subprocess.Popen([hil, "replay", path, "--json"], stdout=out, stderr=err)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        o, e = out.read(), err.read()
    if p.returncode not in (0,):
        raise SystemExit(f"{hil} replay {path}: exit {p.returncode}\n{e.decode()[-2000:]}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024, o, e


_SPLIT = r"""
import json, sys, time
t0 = time.process_time()
import hybrid_hil.hil.cli, hybrid_hil.hil.replay as hr, hybrid_hil.logs.replay as lr
hr.hooks()            # the experiment loader's imports (hil.experiment: sim_node, numba, ...)
t1 = time.process_time()
rep = hr.load_run(sys.argv[1])
t2 = time.process_time()
s = lr.summarize(rep)
t3 = time.process_time()
json.dumps(s, default=lr._json_default)
t4 = time.process_time()
print(json.dumps({"imports": t1 - t0, "load_run": t2 - t1, "summarize": t3 - t2, "json": t4 - t3}))
"""


def split(python: str, path: str, runs: int) -> dict[str, float]:
    """Median CPU seconds of each phase of one replay in a fresh interpreter of ``python``."""
    got: dict[str, list[float]] = {}
    for _ in range(runs):
        r = subprocess.run([python, "-c", _SPLIT, path], capture_output=True, text=True, check=True)
        for k, v in json.loads(r.stdout.strip().splitlines()[-1]).items():
            got.setdefault(k, []).append(v)
    return {k: statistics.median(v) for k, v in got.items()}


def _line(label: str, n: int, walls: list[float], cpus: list[float], rss: list[float]) -> str:
    w, c = statistics.median(walls), statistics.median(cpus)
    return (f"{label}: {n} messages, {len(walls)} runs: wall median {w:.2f} s (min {min(walls):.2f}, max "
            f"{max(walls):.2f}) -> {n / w / 1e3:.0f} k msg/s; CPU median {c:.2f} s (min {min(cpus):.2f}, max "
            f"{max(cpus):.2f}) -> {n / c / 1e3:.0f} k msg/s; peak RSS median {statistics.median(rss):.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--recording", nargs="+", help="existing recordings (default: record fig9 of --duration s)")
    ap.add_argument("--compare", metavar="DIR", help="a baseline checkout with its own .venv (e.g. main's worktree)")
    ap.add_argument("--check-same", action="store_true", help="with --compare: outputs must be byte-identical")
    ap.add_argument("--split", action="store_true", help="CPU seconds per phase (imports, load, summary, JSON)")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()
    trees = [("this tree", os.path.join(HERE, ".venv", "bin", "hil"))]
    if a.compare:
        trees.append((f"baseline {a.compare}", os.path.join(a.compare, ".venv", "bin", "hil")))
    with tempfile.TemporaryDirectory() as tmp:
        paths = a.recording
        if paths is None:
            paths = [os.path.join(tmp, "fig9.mcap")]
            t = time.perf_counter()
            record(paths[0], a.duration)
            print(f"recorded fig9 --duration {a.duration:g} in {time.perf_counter() - t:.1f} s: "
                  f"{os.path.getsize(paths[0]) / 1e6:.1f} MB")
        for path in paths:
            res = {label: ([], [], []) for label, _ in trees}
            outs: dict[str, tuple[bytes, bytes]] = {}
            n = 0
            loads = []
            for _ in range(a.runs):
                for label, hil in trees:       # alternated: both trees see the same load
                    wall, cpu, rss, o, e = replay(hil, path)
                    loads.append(os.getloadavg()[0])
                    for lst, v in zip(res[label], (wall, cpu, rss)):
                        lst.append(v)
                    outs[label] = (o, e)
                    s = json.loads(o)
                    n = s["read"]["messages"]
            print(f"{path} ({os.path.getsize(path) / 1e6:.1f} MB), load {min(loads):.1f}-{max(loads):.1f} "
                  f"on {os.cpu_count()} cores:")
            for label, _ in trees:
                print("  " + _line(label, n, *res[label]))
            if a.compare:
                mine, base = res[trees[0][0]], res[trees[1][0]]
                print(f"  ratio baseline / this tree: wall {statistics.median(base[0]) / statistics.median(mine[0]):.2f}x,"
                      f" CPU {statistics.median(base[1]) / statistics.median(mine[1]):.2f}x")
                if a.check_same:
                    same = outs[trees[0][0]] == outs[trees[1][0]]
                    print(f"  --json output (stdout, stderr) byte-identical to the baseline's: {same}")
                    if not same:
                        raise SystemExit(1)
        if a.split:
            for label, hil in trees:
                for path in paths:
                    sp = split(os.path.join(os.path.dirname(hil), "python"), path, a.runs)
                    print(f"{label}, {os.path.basename(path)}: CPU per phase (median of {a.runs}): "
                          + ", ".join(f"{k} {v:.3f} s" for k, v in sp.items()) + f"; load {os.getloadavg()[0]:.1f}")
        if a.profile:
            import cProfile
            import pstats

            from hybrid_hil.hil.replay import load_run
            from hybrid_hil.logs.replay import summarize
            pr = cProfile.Profile()
            pr.enable()
            summarize(load_run(paths[0]))
            pr.disable()
            pstats.Stats(pr).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
