"""Are recordings unchanged by a refactor?  Two checks (issue 18: lockstep recordings stay bit-identical).

    .venv/bin/python bench/recording_identity.py fixed OUT.mcap [--no-crc]
        a fixed recording: fixed clock, 3000 synthetic 1 kHz cycles (bench/recorder_cost.py's
        messages), threaded=False, no time-based chunk flushes: its bytes depend only on the code.
        Run it in the same relative path under the old and the new code and ``cmp`` the files
        (``--no-crc`` writes the data-section CRC as 0, as the code before it did).
    .venv/bin/python bench/recording_identity.py compare A.mcap B.mcap
        two lockstep ``hil run`` recordings: every message stream after the loop starts, log times
        relative to the first controller state, ignoring what the wall clock measures (loop timing,
        diagnostics, events, calibration frames stamped before the loop).  Exit 1 if they differ.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

WALL = {"/loop/timing", "/diagnostics", "/rosout"}
T0 = 1_700_000_000_000_000_000


def fixed(out: str, crc: bool) -> None:
    time.time_ns = lambda: T0
    time.gmtime = lambda *a: time.struct_time((2026, 1, 1, 0, 0, 0, 3, 1, 0))
    from bench.recorder_cost import cycle_messages
    from hybrid_hil.logs import writer
    from hybrid_hil.logs.recorder import Recorder
    if not crc:
        orig = writer.McapFile.__init__

        def no_crc(self, *a, **k):
            k["data_crc"] = False
            orig(self, *a, **k)
        writer.McapFile.__init__ = no_crc
    rec = Recorder(out, {"a": "b"}, {"config.yaml": "x: 1\n"}, threaded=False, flush_interval_s=1e9).start()
    for i in range(3000):
        for k, t, p in cycle_messages(i, T0 + i * 1_000_000):
            rec.put(k, t, p)
        if i % 1000 == 0:
            rec.put("diagnostics", T0 + i * 1_000_000, ((0, "e2e", "ok", "can0", (("c", "0"),)),))
            rec.log_event(T0 + i * 1_000_000, 20, "loop", f"event {i}")
    rec.add_attachment("calibration.yaml", "k: 2\n")
    rec.close()


def streams(path: str) -> dict:
    from hybrid_hil.logs.reader import LogReader
    msgs = list(LogReader(path))
    t0 = min(m.log_time for m in msgs if m.topic == "/controller/state")
    out: dict = {}
    for m in msgs:
        if m.topic not in WALL and m.log_time >= t0:
            out.setdefault(m.topic, []).append((m.log_time - t0, m.data))
    return out


def compare(a: str, b: str) -> int:
    x, y = streams(a), streams(b)
    same = True
    for t in sorted(set(x) | set(y)):
        ok = x.get(t) == y.get(t)
        same &= ok
        print(f"{t:22s} {len(x.get(t, ())):7d} {len(y.get(t, ())):7d} {'identical' if ok else 'DIFFERENT'}")
    print("IDENTICAL" if same else "DIFFERENT")
    return 0 if same else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fixed")
    f.add_argument("out")
    f.add_argument("--no-crc", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    if args.cmd == "fixed":
        fixed(args.out, crc=not args.no_crc)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
