"""Where one lockstep control cycle's wall time goes: py-spy samples of ``hil run``, split by layer.

    .venv/bin/python bench/cycle_split.py [fig9] [--record] [--duration S] [--rate 2000] [--raw FILE]

Runs ``hil run EXP --json`` (``--no-record`` unless ``--record``) under ``py-spy record -f raw``
(the ``profile`` extra: ``pip install -e '.[profile]'``), keeps the samples of the loop thread
inside ``ControlLoop._run`` and gives each to the innermost frame of the project (or of
python-can) on its stack:

  controller  hil/control/, hil/controller.py, hil/trajectory.py, drivers/arm.py
  loop        hil/loop.py, hil/cyclelog.py (the loop's own bookkeeping and monitors)
  bus         drivers/ports.py, drivers/inproc.py, python-can (can.Message, BusABC)
  codec       drivers/contract.py pack/unpack
  e2e         drivers/e2e.py (classification, CRC)
  node        sim_node/ except plant.py (state machine, wrist, encoders)
  plant       sim_node/plant.py, sim_node/sync_kernel.py (the compiled SYNC answer: plant, sensors, the
              three frames packed) and the numba kernels under them
  recording   logs/ (taps, Recorder.put on the loop thread)
  other       anything else (numpy, builtins called from no project frame)

The shares times the run's own CPU time per cycle (1 ms / speed_x_cpu; wall time where the run does
not report CPU time) give microseconds per cycle; a loaded machine stretches every share alike, so
the split survives it better than the absolute figure (the machine's load is printed).  py-spy
samples without pausing the process (``--nonblocking``).  ``--raw`` re-reads a py-spy raw file instead of
running (the speed is then not known: shares only).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

CATEGORIES = (
    ("plant", ("sim_node/plant.py", "sim_node/sync_kernel.py")),
    ("node", ("sim_node/",)),
    ("e2e", ("drivers/e2e.py",)),
    ("codec", ("drivers/contract.py",)),
    ("bus", ("drivers/ports.py", "drivers/inproc.py", "drivers/link.py", "/can/")),
    ("controller", ("hil/control/", "hil/controller.py", "hil/trajectory.py", "drivers/arm.py")),
    ("recording", ("logs/",)),
    ("loop", ("hil/loop.py", "hil/cyclelog.py")),
)
ORDER = ("controller", "loop", "bus", "codec", "e2e", "node", "plant", "recording", "other")


def _category(frame: str) -> str | None:
    # "function (path:line)"; the path is what follows the last " (".
    path = frame.rsplit(" (", 1)[-1]
    if path.startswith("<string>"):     # source compiled at run time: the DBC's codecs (drivers/contract.py)
        return "codec" if frame.startswith(("pack ", "unpack ")) else None
    if "numba" in path and "plant" in frame:
        return "plant"
    for name, keys in CATEGORIES:
        if any(k in path for k in keys):
            return name
    return None


def split(raw_lines, functions: dict | None = None) -> tuple[dict[str, int], int]:
    """(samples per category inside ControlLoop._run, total of those); `functions` collects the
    samples per innermost project function (its self time, callees outside the project included)."""
    counts = dict.fromkeys(ORDER, 0)
    total = 0
    for line in raw_lines:
        stack, _, n = line.rstrip("\n").rpartition(" ")
        if not stack or "ControlLoop._run (" not in stack:
            continue
        frames = stack.split(";")
        # only the part of the stack under _run
        for i, f in enumerate(frames):
            if f.startswith("ControlLoop._run ("):
                frames = frames[i:]
                break
        cat = "loop" if len(frames) == 1 else None
        where = frames[-1]
        for f in reversed(frames):
            cat = _category(f)
            if cat is not None:
                where = f
                break
        counts[cat or "other"] += int(n)
        if functions is not None:
            key = where.split(":")[0] + ")"
            functions[key] = functions.get(key, 0) + int(n)
        total += int(n)
    return counts, total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", nargs="?", default="fig9")
    ap.add_argument("--record", action="store_true", help="record to MCAP (default --no-record)")
    ap.add_argument("--duration", type=float, help="hil run --duration (longer: more samples)")
    ap.add_argument("--rate", type=int, default=2000, help="py-spy samples per second")
    ap.add_argument("--raw", help="a py-spy raw file to split instead of running")
    ap.add_argument("--functions", type=int, default=0, metavar="N", help="also list the N costliest functions")
    a = ap.parse_args()
    us_per_cycle = None
    if a.raw:
        with open(a.raw) as fh:
            lines = fh.readlines()
    else:
        spy = shutil.which("py-spy") or os.path.join(os.path.dirname(sys.executable), "py-spy")
        if not os.path.exists(spy):
            print("bench/cycle_split.py: py-spy not found (pip install -e '.[profile]')", file=sys.stderr)
            return 2
        with tempfile.TemporaryDirectory() as tmp:
            raw = os.path.join(tmp, "raw.txt")
            out = ["--out", os.path.join(tmp, "run.mcap")] if a.record else ["--no-record"]
            cmd = [spy, "record", "--nonblocking", "-r", str(a.rate), "-f", "raw", "-o", raw, "--",
                   sys.executable, "-m", "hybrid_hil.hil.cli", "run", a.experiment, "--json", *out,
                   *(["--duration", str(a.duration)] if a.duration else [])]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            if r.returncode != 0:
                print(r.stderr, file=sys.stderr)
                return 1
            s = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("{")))  # py-spy talks too
            # CPU time per cycle where the run reports it (a loaded machine stretches wall time)
            speed = s.get("speed_x_cpu") or s["speed_x_realtime"]
            us_per_cycle = 1e6 / s["rate_hz"] / speed
            with open(raw) as fh:
                lines = fh.readlines()
        print(f"hil run {a.experiment} {'recording' if a.record else '--no-record'}: {speed:.2f}x real time "
              f"({'CPU' if s.get('speed_x_cpu') else 'wall'}) under py-spy ({us_per_cycle:.1f} us per cycle), "
              f"load average {os.getloadavg()[0]:.2f}")
    functions: dict[str, int] = {}
    counts, total = split(lines, functions)
    if not total:
        print("no samples inside ControlLoop._run", file=sys.stderr)
        return 1
    for cat in ORDER:
        share = counts[cat] / total
        us = f"{share * us_per_cycle:7.1f} us" if us_per_cycle else ""
        print(f"  {cat:11s} {100 * share:5.1f} %  {us}")
    print(f"  ({total} samples in the loop)")
    for key, n in sorted(functions.items(), key=lambda kv: -kv[1])[:a.functions]:
        us = f"{n / total * us_per_cycle:7.1f} us" if us_per_cycle else ""
        print(f"    {100 * n / total:5.1f} %  {us}  {key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
