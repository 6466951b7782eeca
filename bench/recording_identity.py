"""Are recordings unchanged by a refactor?  Two checks (issue 18: lockstep recordings stay bit-identical).

    .venv/bin/python bench/recording_identity.py fixed OUT.mcap [--no-crc]
        a fixed recording: fixed clock, 3000 synthetic 1 kHz cycles (bench/recorder_cost.py's
        messages), threaded=False, no time-based chunk flushes: its bytes depend only on the code.
        Run it in the same relative path under the old and the new code and ``cmp`` the files
        (``--no-crc`` writes the data-section CRC as 0, as the code before it did).
    .venv/bin/python bench/recording_identity.py fixed OUT.mcap --taps
        the same through the runtime's taps (logs/taps.py: frame_tap, truth_recorder, cycle_recorder,
        their packed paths included): 3000 cycles of python-can Messages and lean Frames, truth
        samples and loop rows, with rows of another shape, values the encoders refuse (data of 12
        bytes, a negative tick), a 3-component wrench, CAN FD frames, events and diagnostics between.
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


def fixed(out: str, crc: bool, taps: bool = False) -> None:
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
    if taps:   # queued before the writer starts (one order, whatever the threads do); errors counted
        rec = Recorder(out, {"a": "b"}, {"config.yaml": "x: 1\n"}, flush_interval_s=1e9, queue_size=1 << 30,
                       on_error=None)
        tapped(rec)
        rec.start()
        rec.close(strict=False)
        print(f"written {rec.written}, encode errors {rec.encode_errors}, dropped {rec.dropped}")
        return
    rec = Recorder(out, {"a": "b"}, {"config.yaml": "x: 1\n"}, threaded=False, flush_interval_s=1e9).start()
    for i in range(3000):
        for k, t, p in cycle_messages(i, T0 + i * 1_000_000):
            rec.put(k, t, p)
        if i % 1000 == 0:
            rec.put("diagnostics", T0 + i * 1_000_000, ((0, "e2e", "ok", "can0", (("c", "0"),)),))
            rec.log_event(T0 + i * 1_000_000, 20, "loop", f"event {i}")
    rec.add_attachment("calibration.yaml", "k: 2\n")
    rec.close()


def tapped(rec) -> None:
    """3000 synthetic lockstep cycles through the runtime's taps (``fixed --taps``)."""
    import can

    from hybrid_hil.drivers.inproc import FdFrame, Frame
    from hybrid_hil.logs.taps import cycle_recorder, frame_tap, truth_recorder
    from hybrid_hil.sim_node.plant import PlantOutputs
    now = [T0]
    stamp = lambda: now[0]  # noqa: E731
    tap = frame_tap(rec, stamp)
    truth = truth_recorder(rec, stamp)
    cycle = cycle_recorder(rec, ("q1", "q2"), (1.0, 0.0))
    counts = (2048, 2051, 2047, 2049, 2050, 2046, 2048, 2052)
    for i in range(3000):
        now[0] = T0 + i * 1_000_000
        f = (i % 997) * 1.37e-3
        c = i & 15
        tap(0.0, Frame(0x080, bytes((c,)), 0.0), False)
        tap(0.0, can.Message(arbitration_id=0x181, data=bytes((0x11, c, 2, 3, i & 255, 5, 6, 7)),
                             is_extended_id=False), True)
        tap(0.0, Frame(0x182, bytes((0x22, c, 9, 8)), 0.0), True)
        if i % 250 == 7:
            tap(0.0, can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_remote_frame=True, dlc=4), True)
            tap(0.0, can.Message(arbitration_id=0x20000091, is_error_frame=True, data=bytes(8)), True)
            tap(0.0, can.Message(arbitration_id=0x183, data=bytes(range(12)), is_extended_id=False), True)
            tap(0.0, FdFrame(0x190, bytes(range(i % 64)), 0.0), False)
        now[0] += 300_000
        out = PlantOutputs(i * 1e-3, 0.3 + f, 0.7 - f, 0.01 * f, -0.02, 0.5, 0.7, 5.0 + f, 0.1 - f, 5.0,
                           i % 3 == 0, 0.7 + 1e-9 * i, False, False)
        truth(0.0, out, (0.4 + f, 0.6) if i % 500 != 3 else (0.4, 0.6, 0.1), None)
        q = (0.3 + f, 0.7) if i % 600 != 11 else (0.3, 0.7, 0.1)
        f_h = (5.0 + f, 0.1) if i % 3 else (5.0 + f, 0.1, -0.25 * f)
        tick = i if i % 800 != 5 else -1
        x_err = (0.0, -f) if i != 1234 else (float("nan"), float("inf"))
        cycle(now[0], (q, (0.4 + f, 0.6), f_h, counts if i % 700 != 9 else counts[:6], tick, (0.0, 0.3),
                       (5.0, 0.0), (0.7, 0.3 + f), (5.0 + f, 0.0), x_err, (-f, 0.0), (0.1, 0.2 * f), (0.3, 0.4),
                       1_000_000, -i, 150_000 + i, 400_000, i % 2))
        tap(0.0, Frame(0x201, bytes((0x55, c, 1, 2, 3, 4, 5, 6)), 0.0), False)
        if i % 1000 == 0:
            rec.put("diagnostics", now[0], ((0, "e2e", "ok", "can0", (("c", "0"),)),))
            rec.log_event(now[0], 20, "loop", f"event {i}")
    rec.add_attachment("calibration.yaml", "k: 2\n")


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
    f.add_argument("--taps", action="store_true", help="through the runtime's taps (logs/taps.py)")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    if args.cmd == "fixed":
        fixed(args.out, crc=not args.no_crc, taps=args.taps)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
