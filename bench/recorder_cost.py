"""What recording costs: producer-side put(), writer CPU share, loop jitter, bytes/s, replay speed, SIGKILL loss.

    .venv/bin/python bench/recorder_cost.py [--seconds 5] [--kills 5] [--cycles 20000]

First, the lockstep cycle's recording (``--cycles``, no sleeping): what the loop thread pays per
1 kHz cycle (the run's taps: 5 CAN frames through ``frame_tap``, the truth sample, the loop's
six topics) with one ``put`` per message as before and with the ``Recorder.deferred``
producers the runtime uses (logs/taps.py), and the writer's CPU per cycle (encode, chunk,
zstd, write) for puts, for the deferred entries on the general path (expand, encode each,
``Recorder(packed=False)``) and on the packed path (one struct per entry, the default), each the
median of 5 passes; the files hold the same messages.  (The writer's figures here are warm:
everything queued first, then drained in one go; in a run the recorder thread pays more per
cycle, its data and zstd's tables cold: ``--stack``.)

A simulated 1 kHz loop (sleep to the next deadline, then a realistic cycle:
6 CAN frames, joint state, command, wrench, gauges, controller state, loop
timing; diagnostics at 1 Hz) runs once without and once with a Recorder.
Prints medians and percentiles.

    .venv/bin/python bench/recorder_cost.py --stack fig9 [fig7 ...] [--runs 3] [--python A B]

The full stack instead (issue 13's "recording <= 10 % of the cycle"): ``hil run EXP`` with and without
recording, each in a fresh process (``--python``: one interpreter per code base, e.g. this tree's
.venv and a baseline worktree's, run alternately so they share the machine's load).  Per loop cycle:
the process CPU over the loop (what ``speed_x_cpu`` counts) and over the loop *plus the time the
recorder still needs for what the loop queued* (the queue is drained before the loop starts and
waited for after it ends: a recorder that lags the loop is not counted as cheaper), and that split
by thread (loop thread, recorder thread, the rest).  Recording cost = 1 - (CPU speed with recording /
CPU speed without) = 1 - CPU per cycle without / CPU per cycle with, the drained figure; min / median
/ max of the runs.  ``--no-zstd``: the recorded runs with the chunk compressor replaced by a copy
(a CPU experiment, not a valid file): what zstd costs a run, the loop thread's share included.
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hybrid_hil.logs import ros2  # noqa: E402
from hybrid_hil.logs.reader import LogReader  # noqa: E402
from hybrid_hil.logs.recorder import Recorder  # noqa: E402

NAMES = ("q1", "q2")


def cycle_messages(i: int, t: int) -> list[tuple[str, int, tuple]]:
    f = float(i % 1000) * 1e-3
    c = i & 15
    return [
        ("can_tx", t, (0x080, False, False, False, 6, bytes((0x5A, c, i & 255, 0, 0, 0)))),
        ("can_rx", t + 90_000, (0x181, False, False, False, 8, bytes((0x11, c, 2, 3, 4, 5, 6, 7)))),
        ("can_rx", t + 180_000, (0x182, False, False, False, 8, bytes((0x22, c, 9, 8, 7, 6, 5, 4)))),
        ("can_rx", t + 270_000, (0x183, False, False, False, 8, bytes((0x33, c, 1, 1, 2, 2, 3, 3)))),
        ("can_rx", t + 300_000, (0x190, False, False, False, 4, bytes((0x44, c, 0, 1)))),
        ("can_tx", t + 400_000, (0x201, False, False, False, 8, bytes((0x55, c, 1, 2, 3, 4, 5, 6)))),
        ("joint_states", t + 300_000, (NAMES, (0.3 + f, 0.7), (0.01, -0.02), ())),
        ("wrench", t + 300_000, (5.0 + f, 0.1, 0.0, 0.0, 0.0, 0.0)),
        ("gauges", t + 300_000, (2048, 2051, 2047, 2049, 2050, 2046, 2048, 2052)),
        ("controller", t + 350_000, (i, (1.0, 0.0), (0.0, 0.3), (5.0, 0.0), (0.7, 0.3 + f), (5.0 + f, 0.0),
                                     (0.0, -f), (-f, 0.0), (0.1, 0.2), (0.3, 0.4), (0.4, 0.6))),
        ("joint_commands", t + 400_000, (NAMES, (), (), (0.4, 0.6))),
        ("timing", t + 400_000, (i, 1_000_000, 20_000, 150_000, 400_000, 0, 0)),
    ]


def _cycle_inputs(n: int):
    import can

    from hybrid_hil.sim_node.plant import PlantOutputs
    frames = []
    for i in range(16):
        c = i & 15
        frames.append([
            (can.Message(arbitration_id=0x080, data=bytes((0x5A, c, i, 0, 0, 0)), is_extended_id=False), False),
            (can.Message(arbitration_id=0x181, data=bytes((0x11, c, 2, 3, 4, 5, 6, 7)), is_extended_id=False), True),
            (can.Message(arbitration_id=0x182, data=bytes((0x22, c, 9, 8, 7, 6, 5, 4)), is_extended_id=False), True),
            (can.Message(arbitration_id=0x183, data=bytes((0x33, c, 1, 1, 2, 2, 3, 3)), is_extended_id=False), True),
            (can.Message(arbitration_id=0x201, data=bytes((0x55, c, 1, 2, 3, 4, 5, 6)), is_extended_id=False), False),
        ])
    outs = [PlantOutputs(i * 1e-3, 0.3, 0.7 + i * 1e-6, 0.01, -0.02, 0.0, 0.7, 5.0 + (i % 100) * 1e-3, 0.1, 5.0,
                         True, 0.7, False, False) for i in range(1000)]
    return frames, outs


def lockstep_cycle_cost(cycles: int, passes: int = 5) -> dict:
    """Loop-thread and writer-thread cost of one lockstep cycle's recording, old puts vs deferred."""
    from hybrid_hil.logs.taps import cycle_recorder, frame_tap, truth_recorder
    frames, outs = _cycle_inputs(cycles)
    sel = (1.0, 0.0)
    clock = time.perf_counter
    import inspect
    modes = ("put", "deferred") + (("packed",) if "packed" in inspect.signature(Recorder).parameters else ())
    res: dict = {k: [] for m in modes for k in (m, "writer_" + m)}
    with tempfile.TemporaryDirectory() as d:
        for p in range(passes):
            for mode in modes:
                t_ns = [1_700_000_000_000_000_000]
                stamp = lambda: t_ns[0]  # noqa: E731
                kw = {} if len(modes) == 2 else {"packed": mode == "packed"}   # "deferred": the general path
                rec = Recorder(os.path.join(d, f"{mode}{p}.mcap"), {"bench": "1"}, queue_size=1 << 30,
                               flush_interval_s=1e9, **kw)
                if mode == "put":
                    put = rec.put

                    def tap(t, msg, is_rx):   # the frame tap before Recorder.deferred
                        put("can_rx" if is_rx else "can_tx", stamp(),
                            (msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id, msg.is_error_frame,
                             msg.dlc, msg.data))

                    def truth(t, out, tau, node):
                        put("sim_truth", stamp(), ((out.wrist_force_Hx, out.wrist_force_Hy, 0.0, 0.0, 0.0, 0.0),
                                                   (out.q1, out.q2), (out.q1d, out.q2d), tau, out.surface_x,
                                                   out.in_contact))

                    def cycle(ts, row):
                        (q, tau, f_h, counts, tick, x_d, f_d, x_c, f_c, x_err, f_err, tau_p, tau_f,
                         period_ns, lateness_ns, compute_ns, latency_ns, missed) = row
                        put("joint_states", ts, (NAMES, q, (), ()))
                        put("joint_commands", ts, (NAMES, (), (), tau))
                        put("wrench", ts, (f_h[0], f_h[1], 0.0, 0.0, 0.0, 0.0))
                        put("gauges", ts, counts)
                        put("controller", ts, (tick, sel, x_d, f_d, x_c, f_c,
                                               tuple((1 - s) * e for s, e in zip(sel, x_err)),
                                               tuple(s * e for s, e in zip(sel, f_err)), tau_p, tau_f, tau))
                        put("timing", ts, (tick, period_ns, lateness_ns, compute_ns, latency_ns, missed, 0))
                else:
                    tap = frame_tap(rec, stamp)
                    truth = truth_recorder(rec, stamp)
                    cycle = cycle_recorder(rec, NAMES, sel)
                counts = (2048, 2051, 2047, 2049, 2050, 2046, 2048, 2052)
                a = clock()
                for i in range(cycles):
                    t_ns[0] += 1_000_000
                    fr = frames[i & 15]
                    tap(0.0, fr[0][0], False)
                    for msg, is_rx in fr[1:4]:
                        tap(0.0, msg, is_rx)
                    truth(0.0, outs[i % 1000], (0.4, 0.6), None)
                    f = float(i % 1000) * 1e-3
                    cycle(t_ns[0], ((0.3 + f, 0.7), (0.4, 0.6), (5.0 + f, 0.1), counts, i, (0.0, 0.3), (5.0, 0.0),
                                    (0.7, 0.3 + f), (5.0 + f, 0.0), (0.0, -f), (-f, 0.0), (0.1, 0.2), (0.3, 0.4),
                                    1_000_000, 0, 150_000, 400_000, 0))
                    tap(0.0, fr[4][0], False)
                res[mode].append((clock() - a) / cycles * 1e6)
                a = clock()
                rec.start()    # the writer thread drains what the loop queued, then close() finishes the file
                rec.close()
                res["writer_" + mode].append((clock() - a) / cycles * 1e6)
                res["messages_" + mode] = rec.written
        def stream(mode):
            return [(m.topic, m.log_time, m.data) for m in LogReader(os.path.join(d, f"{mode}0.mcap"), decode=False)]
        same = all(stream(m) == stream("put") for m in modes[1:])
    res["same"] = same
    return res


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q / 100 * len(s)))]


def run_loop(seconds: float, rec: Recorder | None, payloads: list) -> dict:
    """A 1 kHz sleep-to-deadline loop; returns lateness and put-cost samples."""
    period = 1_000_000
    n = int(seconds * 1000)
    late: list[int] = []
    put_cost: list[float] = []
    t_start = time.monotonic_ns() + 5_000_000
    cpu0 = time.process_time()
    for i in range(n):
        deadline = t_start + i * period
        now = time.monotonic_ns()
        if deadline > now:
            time.sleep((deadline - now) / 1e9)
        woke = time.monotonic_ns()
        late.append(woke - deadline)
        if rec is not None:
            t = time.time_ns()
            msgs = payloads[i % len(payloads)]
            a = time.perf_counter_ns()
            put = rec.put
            for key, dt, p in msgs:
                put(key, t + dt, p)
            if i % 1000 == 999:
                put("diagnostics", t, ((0, "e2e", "ok", "can0", (("corrupt", "0"), ("lost", "0"))),))
            b = time.perf_counter_ns()
            put_cost.append((b - a) / len(msgs) / 1000)
    return {"late": late, "put": put_cost, "cpu": time.process_time() - cpu0, "n": n}


def thread_cpu(thread: threading.Thread) -> float:
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def kill_child(path: str) -> str:
    return f"""
import os, sys, time
sys.path.insert(0, {os.path.dirname(os.path.dirname(os.path.abspath(__file__)))!r})
from bench.recorder_cost import cycle_messages
from hybrid_hil.logs.recorder import Recorder
rec = Recorder({path!r}, {{"bench": "sigkill"}}).start()
print("ready", flush=True)
t0 = time.monotonic_ns()
i = 0
while True:
    deadline = t0 + i * 1_000_000
    now = time.monotonic_ns()
    if deadline > now:
        time.sleep((deadline - now) / 1e9)
    t = time.time_ns()
    for key, dt, p in cycle_messages(i, t):
        rec.put(key, t, p)
    i += 1
"""


def sigkill_gaps(kills: int, run_s: float) -> list[tuple[float, int]]:
    out = []
    for k in range(kills):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "killed.mcap")
            proc = subprocess.Popen([sys.executable, "-c", kill_child(path)], stdout=subprocess.PIPE)
            assert proc.stdout.readline().strip() == b"ready"
            time.sleep(run_s + 0.137 * k)  # vary the phase against the 50 ms flush
            t_kill = time.time_ns()
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            last = 0
            n = 0
            for m in LogReader(path):
                if m.log_time > last:
                    last = m.log_time
                n += 1
            out.append(((t_kill - last) / 1e6, n))
    return out


def dynamic_encoder_cost() -> float | None:
    try:
        from mcap_ros2._dynamic import serialize_dynamic
    except ImportError:
        return None
    enc = serialize_dynamic("sensor_msgs/msg/JointState", ros2.definition("sensor_msgs/msg/JointState"))
    msg = enc["sensor_msgs/msg/JointState"]
    m = {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": ""}, "name": ["q1", "q2"],
         "position": [0.1, 0.2], "velocity": [0.0, 0.0], "effort": [1.0, 2.0]}
    n = 3000
    a = time.perf_counter()
    for _ in range(n):
        msg(m)
    return (time.perf_counter() - a) / n * 1e6


def stack_child(exp: str, record: bool, no_zstd: bool = False) -> None:
    """One ``hil run EXP`` in this process; prints its per-cycle CPU split as JSON (``--stack``).
    ``no_zstd``: the chunk compressor replaced by a plain copy (a CPU experiment: the file's chunks
    then claim zstd and are not; what compression costs a run)."""
    import contextlib
    import io
    import json

    from hybrid_hil.hil import cli
    from hybrid_hil.hil import loop as loop_mod
    from hybrid_hil.logs import recorder as rec_mod
    from hybrid_hil.logs import writer as writer_mod
    if no_zstd:
        class Copy:
            def compress(self, b):
                return bytes(b)
        orig_init = writer_mod.McapFile.__init__

        def init(self, *a, **k):
            orig_init(self, *a, **k)
            self._cctx = Copy()
        writer_mod.McapFile.__init__ = init
    drains = [0]
    orig_drain = rec_mod.Recorder._drain

    def drain(self, unbounded=False):
        try:
            return orig_drain(self, unbounded)
        finally:
            drains[0] += 1
    rec_mod.Recorder._drain = drain

    def settle(rec) -> None:
        """Until the writer has handled everything queued (two more drains after the queue is empty)."""
        if rec is None or rec._thread is None:
            return
        while rec.queued:
            time.sleep(0.001)
        n = drains[0]
        while drains[0] < n + 2 and rec._thread.is_alive():
            time.sleep(0.001)

    res: dict = {}
    orig_run = loop_mod.ControlLoop.run

    def run(self):
        rec = self.recorder
        settle(rec)
        th = rec._thread if rec is not None else None
        p0, m0 = time.process_time(), time.thread_time()
        r0 = thread_cpu(th) if th is not None else 0.0
        try:
            return orig_run(self)
        finally:
            res["loop_window"] = time.process_time() - p0
            settle(rec)
            res["drained"] = time.process_time() - p0
            res["loop_thread"] = time.thread_time() - m0
            res["recorder_thread"] = (thread_cpu(th) - r0) if th is not None and th.is_alive() else 0.0
    loop_mod.ControlLoop.run = run
    with tempfile.TemporaryDirectory() as d:
        out = io.StringIO()
        args = ["run", exp, "--json"] + (["--out", os.path.join(d, "r.mcap")] if record else ["--no-record"])
        with contextlib.redirect_stdout(out):
            try:
                cli.main(args)
            except SystemExit:
                pass
    summary = json.loads(out.getvalue().strip().splitlines()[-1])
    assert summary["status"] == "completed", summary["status"]
    if record:
        assert summary["recorder"]["dropped"] == 0
    res["cycles"] = summary["cycles"]
    res["speed_x_cpu"] = summary["speed_x_cpu"]
    print(json.dumps(res))


def stack_cost(exps: list[str], runs: int, pythons: list[str], no_zstd: bool = False) -> None:
    """``--stack``: recorded vs unrecorded CPU per cycle of ``hil run EXP`` for each interpreter."""
    import json
    print(f"load average at start {os.getloadavg()[0]:.2f}; {runs} runs each, alternating "
          f"{' / '.join(pythons)}; per loop cycle, min / median / max"
          + ("; RECORDED RUNS WITHOUT ZSTD (a CPU experiment)" if no_zstd else ""))
    for exp in exps:
        got: dict = {(py, rec): [] for py in pythons for rec in (False, True)}
        for _ in range(runs):
            for py in pythons:
                for rec in (False, True):
                    r = subprocess.run([py, os.path.abspath(__file__), "--child", exp, "on" if rec else "off"]
                                       + (["nozstd"] if no_zstd else []),
                                       capture_output=True, text=True, timeout=900)
                    if r.returncode:
                        raise SystemExit(f"{py} {exp}: exit {r.returncode}: {r.stderr.strip()[-600:]}")
                    got[(py, rec)].append(json.loads(r.stdout.strip().splitlines()[-1]))

        def us(rows, key):
            return [row[key] / row["cycles"] * 1e6 for row in rows]

        def mmm(xs):
            return f"{min(xs):6.1f} {statistics.median(xs):6.1f} {max(xs):6.1f}"
        for py in pythons:
            off, on = got[(py, False)], got[(py, True)]
            print(f"{exp} {py}")
            print(f"  without recording: {mmm(us(off, 'drained'))} us CPU a cycle "
                  f"(speed_x_cpu {mmm([r['speed_x_cpu'] for r in off])})")
            print(f"  with recording:    {mmm(us(on, 'drained'))} us CPU a cycle, loop and the recorder's drain "
                  f"(over the loop alone {mmm(us(on, 'loop_window'))}; speed_x_cpu {mmm([r['speed_x_cpu'] for r in on])})")
            print(f"    loop thread {mmm(us(on, 'loop_thread'))} (without recording {mmm(us(off, 'loop_thread'))}), "
                  f"recorder thread {mmm(us(on, 'recorder_thread'))}")
            c_off = statistics.median(us(off, "drained"))
            costs = [1 - c_off / c for c in us(on, "drained")]
            print(f"  recording cost 1 - cpu speed on / off: {mmm([100 * c for c in costs])} %  "
                  f"(median: {statistics.median(us(on, 'drained')) - c_off:.1f} us a cycle; "
                  f"over the loop alone {100 * (1 - c_off / statistics.median(us(on, 'loop_window'))):.1f} %)")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


def main() -> None:
    if len(sys.argv) in (4, 5) and sys.argv[1] == "--child":
        stack_child(sys.argv[2], sys.argv[3] == "on", sys.argv[4:] == ["nozstd"])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--cycles", type=int, default=20000, help="lockstep cycles for the per-cycle cost (0: skip)")
    ap.add_argument("--switch-interval", type=float, default=None,
                    help="sys.setswitchinterval for the run (default: Python's 5 ms)")
    ap.add_argument("--stack", nargs="+", metavar="EXP", help="the full stack's recording cost (see above)")
    ap.add_argument("--runs", type=int, default=3, help="--stack: runs per experiment, interpreter and mode")
    ap.add_argument("--python", nargs="+", default=[sys.executable],
                    help="--stack: interpreters (one per code base: this tree's .venv, a baseline's)")
    ap.add_argument("--no-zstd", action="store_true",
                    help="--stack: the recorded runs with the chunk compressor replaced by a copy (what zstd "
                         "costs a run; the files are not valid)")
    args = ap.parse_args()
    if args.stack:
        stack_cost(args.stack, args.runs, args.python, args.no_zstd)
        return
    if args.switch_interval:
        sys.setswitchinterval(args.switch_interval)
    payloads = [cycle_messages(i, 0) for i in range(1000)]
    if args.cycles:
        c = lockstep_cycle_cost(args.cycles)
        med = {k: statistics.median(v) for k, v in c.items() if isinstance(v, list)}
        print(f"lockstep cycle ({c['messages_deferred'] // args.cycles} messages: 5 frames, truth, 6 loop topics), "
              f"{args.cycles} cycles, median of 5:")
        print(f"  loop thread: {med['put']:.2f} us/cycle with one put per message, "
              f"{med['deferred']:.2f} us/cycle with the deferred producers")
        print(f"  writer thread: {med['writer_put']:.2f} us/cycle (puts), {med['writer_deferred']:.2f} us/cycle "
              f"(deferred: the payloads built there too)"
              + (f", {med['writer_packed']:.2f} us/cycle (deferred, packed: one struct per entry)"
                 if "writer_packed" in med else ""))
        print(f"  same messages in every file: {c['same']}")
        if not args.seconds:
            return

    base = run_loop(args.seconds, None, payloads)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.mcap")
        rec = Recorder(path, {"bench": "1"}, {"config.yaml": "a: 1\n"}).start()
        th = rec._thread
        c0 = thread_cpu(th)
        w0 = time.monotonic()
        res = run_loop(args.seconds, rec, payloads)
        wall = time.monotonic() - w0
        c1 = thread_cpu(th)
        rec.close()
        size = os.path.getsize(path)
        a = time.perf_counter()
        nread = sum(1 for _ in LogReader(path))
        read_s = time.perf_counter() - a
        a = time.perf_counter()
        nraw = sum(1 for _ in LogReader(path, decode=False))
        raw_s = time.perf_counter() - a

    per_cycle = len(payloads[0])
    print(f"1 kHz loop, {res['n']} cycles, {per_cycle} messages/cycle + diagnostics at 1 Hz"
          f" (switch interval {sys.getswitchinterval() * 1e3:g} ms)")
    print(f"put() on the loop thread: median {statistics.median(res['put']):.2f} us/message, "
          f"p99 {pct(res['put'], 99):.2f}, max {max(res['put']):.2f} (perf_counter_ns per cycle / {per_cycle})")
    share = (c1 - c0) / wall
    print(f"writer thread CPU: {share * 100:.1f} % of one core "
          f"({(c1 - c0) / (rec.written or 1) * 1e6:.2f} us/message: encode + chunk + zstd + write)")
    print(f"process CPU: {base['cpu'] / args.seconds * 100:.1f} % without recorder, "
          f"{res['cpu'] / args.seconds * 100:.1f} % with")
    for name, r in (("without recorder", base), ("with recorder   ", res)):
        late = [x / 1000 for x in r["late"]]
        print(f"loop wake-up lateness {name}: median {statistics.median(late):.0f} us, "
              f"p99 {pct(late, 99):.0f} us, p99.9 {pct(late, 99.9):.0f} us, max {max(late):.0f} us")
    print(f"written {rec.written}, dropped {rec.dropped}, queue high water {rec.queue_high_water}")
    print(f"file: {size / wall / 1e3:.1f} kB/s of run ({size / rec.written:.1f} B/message after zstd)")
    print(f"replay: {nread / read_s / 1e3:.0f} k messages/s decoded, {nraw / raw_s / 1e3:.0f} k/s raw")
    dyn = dynamic_encoder_cost()
    if dyn is not None:
        enc = ros2.enc_joint_state("")
        a = time.perf_counter()
        for _ in range(20000):
            enc(1, (NAMES, (0.1, 0.2), (0.0, 0.0), (1.0, 2.0)))
        ours = (time.perf_counter() - a) / 20000 * 1e6
        print(f"JointState encode: ours {ours:.2f} us, mcap_ros2 dynamic {dyn:.1f} us")
    if args.kills:
        gaps = sigkill_gaps(args.kills, 1.0)
        ms = [g for g, _ in gaps]
        print(f"SIGKILL after ~1 s at 1 kHz ({args.kills} runs): gap kill - last recorded message "
              f"median {statistics.median(ms):.1f} ms, max {max(ms):.1f} ms "
              f"(messages kept: {', '.join(str(n) for _, n in gaps)})")


if __name__ == "__main__":
    main()
