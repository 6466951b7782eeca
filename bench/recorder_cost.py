"""What recording costs: producer-side put(), writer CPU share, loop jitter, bytes/s, replay speed, SIGKILL loss.

    .venv/bin/python bench/recorder_cost.py [--seconds 5] [--kills 5]

A simulated 1 kHz loop (sleep to the next deadline, then a realistic cycle:
6 CAN frames, joint state, command, wrench, gauges, controller state, loop
timing; diagnostics at 1 Hz) runs once without and once with a Recorder.
Prints medians and percentiles.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--switch-interval", type=float, default=None,
                    help="sys.setswitchinterval for the run (default: Python's 5 ms)")
    args = ap.parse_args()
    if args.switch_interval:
        sys.setswitchinterval(args.switch_interval)
    payloads = [cycle_messages(i, 0) for i in range(1000)]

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
