"""Replay throughput of the reader at another git revision against the working tree's, alternately.

    .venv/bin/python bench/replay_ab.py REV FILE.mcap [--rounds 11]

Loads ``logs/reader.py`` as it was at REV (``git show``) next to the current one and reads FILE with
each in turn, decoded and raw; prints medians (k messages/s) and the ratio new/old.  Alternating in
one process makes the ratio meaningful on a loaded machine where absolute rates are not.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev")
    ap.add_argument("file")
    ap.add_argument("--rounds", type=int, default=11)
    args = ap.parse_args()
    src = subprocess.run(["git", "show", f"{args.rev}:logs/reader.py"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "old_reader.py")
        with open(path, "w") as f:
            f.write(src)
        spec = importlib.util.spec_from_file_location("old_reader", path)
        old = importlib.util.module_from_spec(spec)
        sys.modules["old_reader"] = old
        spec.loader.exec_module(old)
    from hybrid_hil.logs import reader as new
    res: dict[str, list[float]] = {k: [] for k in ("old", "new", "old raw", "new raw")}
    for _ in range(args.rounds):
        for name, mod in (("old", old), ("new", new)):
            for raw in (False, True):
                a = time.perf_counter()
                n = sum(1 for _ in mod.LogReader(args.file, decode=not raw))
                res[name + (" raw" if raw else "")].append(n / (time.perf_counter() - a))
    for k, v in res.items():
        print(f"{k:8s} median {statistics.median(v) / 1e3:6.0f} k messages/s")
    med = {k: statistics.median(v) for k, v in res.items()}
    print(f"new/old: decoded {med['new'] / med['old']:.2f}, raw {med['new raw'] / med['old raw']:.2f}"
          f" ({args.rounds} rounds, {os.getloadavg()[0]:.1f} load average)")


if __name__ == "__main__":
    main()
