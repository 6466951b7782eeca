"""The loop's cost of streaming the live view (``hil run --live``) at 1 kHz.

    .venv/bin/python bench/live_cost.py [--runs 3] [--duration 3] [--clock lockstep|wall]

Lockstep runs of fig7 at 1 kHz on the embedded rig, each recorded by a Recorder with no
file (``path=None``): without a sink, and with the Foxglove live sink (logs/live.py) with one
WebSocket client, in a process of its own as Foxglove is, subscribed to every topic (so the server
really sends); ``--live-rate`` sets the sink's per-topic cap (0: every message, ``hil run``'s default 250).  Runs
alternate (A B A B ...) so drift of this shared, loaded machine hits both alike; it quotes
the median loop wall time per cycle of each and their ratio.  Lockstep waits for a recorder
that falls behind, so any cost the sink puts on the recorder thread shows up here.  Also the
sink's own ``write`` (what the recorder thread pays per message), median of many.
``--clock wall``: the same runs in real time at 1 kHz; it quotes the loop's own figures
(compute and SYNC -> command p50/p99, cycles started more than 10 % late, missed cycles).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp

import numpy as np
import statistics
import struct
import threading
import time

from hybrid_hil.drivers.ports import ControllerPort
from hybrid_hil.hil.calibrate import calibrate_embedded
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.loop import ControlLoop
from hybrid_hil.hil.rig import EmbeddedRig
from hybrid_hil.logs.live import FoxgloveLive
from hybrid_hil.logs.recorder import Recorder


def subscriber_process(url: str, stop, messages) -> None:
    """The client in a process of its own, as Foxglove is: it costs the run's interpreter nothing."""
    counts = {"messages": 0, "bytes": 0}
    t = threading.Thread(target=subscriber, args=(url, stop, counts), daemon=True)
    t.start()
    while t.is_alive():
        t.join(0.1)
        messages.value = counts["messages"]


def subscriber(url: str, stop, counts: dict) -> None:
    from websockets.sync.client import connect
    with connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None) as ws:
        subs = 0
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - server gone
                return
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        subs += 1
                        new.append({"id": subs, "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            else:
                counts["messages"] += 1
                counts["bytes"] += len(frame)
                struct.unpack_from("<IQ", frame, 1)


def one_run(live: bool, duration: float, cal, clock: str = "lockstep", rate_hz: float = 0.0) -> dict:
    exp = load_experiment("fig7", [f"duration_s={duration}", f"clock={clock}"])
    rig = EmbeddedRig(exp.sim_config())
    recorder = Recorder(None, {"experiment": "bench"}, {})
    sink = None
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    got = ctx.Value("q", 0)
    client = None
    if live:
        sink = FoxgloveLive("127.0.0.1", 0, max_rate_hz=rate_hz)
        recorder.add_sink(sink)
        client = ctx.Process(target=subscriber_process, args=(sink.url, stop, got), daemon=True)
        client.start()
        time.sleep(1.0)
    recorder.start()
    try:
        port = ControllerPort(rig.controller_bus)
        port.wrist.calibration = cal
        loop = ControlLoop(port, HybridController(exp.controller_params()), exp, lockstep=rig.lockstep,
                           recorder=recorder, idle=rig.idle, frame_timeout_s=0.5 if rig.lockstep else 0.0,
                           truth_contact=rig.contact)
        result = loop.run()
    finally:
        rig.close()
        recorder.close()
        if sink is not None:
            time.sleep(0.3)
            sink.close()
        stop.set()
        if client is not None:
            client.join(timeout=5.0)
    counts = {"messages": got.value}
    arr = result.arrays
    pc = lambda a, q: float(np.percentile(a, q)) / 1e3 if len(a) else float("nan")  # noqa: E731
    return {"us_per_cycle": result.wall_s / result.cycles * 1e6, "status": result.status,
            "compute_us": (pc(arr["compute_ns"], 50), pc(arr["compute_ns"], 99)),
            "latency_us": (pc(arr["latency_ns"], 50), pc(arr["latency_ns"], 99)),
            "late_pct": 100.0 * float(np.mean(arr["lateness_ns"] > 100_000)) if len(arr["lateness_ns"]) else 0.0,
            "missed": int(np.sum(arr["missed"])),
            "written": recorder.written, "recorder_dropped": recorder.dropped,
            "live": sink.stats() if sink is not None else None, "client": counts}


def write_cost(n: int = 200_000) -> float:
    sink = FoxgloveLive("127.0.0.1", 0, queue_size=n + 1, publish=False)
    try:
        sink.add_channel("/loop/timing", "hil_msgs/msg/LoopTiming", "uint64 tick\n", "cdr")
        data = bytes(64)
        w = sink.write
        t = time.perf_counter_ns()
        for i in range(n):
            w("/loop/timing", i, data)
        return (time.perf_counter_ns() - t) / n
    finally:
        sink.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--clock", choices=("lockstep", "wall"), default="lockstep")
    ap.add_argument("--live-rate", type=float, default=0.0, help="the sink's per-topic cap, Hz (0: every message)")
    a = ap.parse_args()
    exp = load_experiment("fig7", [])
    with EmbeddedRig(exp.sim_config()) as rig:
        port = ControllerPort(rig.controller_bus)
        cal = calibrate_embedded(exp.sim_config(), port, rig.idle, exp.rate_hz, True)

    base, live = [], []
    for i in range(a.runs):
        for flag, into in ((False, base), (True, live)):
            r = one_run(flag, a.duration, cal, a.clock, a.live_rate)
            into.append(r)
            print(f"run {i} live={flag}: {r['us_per_cycle']:.1f} us/cycle, {r['status']}, written {r['written']}, "
                  f"live {r['live']}, client got {r['client']['messages']} messages; compute p50/p99 "
                  f"{r['compute_us'][0]:.0f}/{r['compute_us'][1]:.0f} us, SYNC->cmd p50/p99 "
                  f"{r['latency_us'][0]:.0f}/{r['latency_us'][1]:.0f} us, late {r['late_pct']:.1f} %, "
                  f"missed {r['missed']}")
    mb = statistics.median(r["us_per_cycle"] for r in base)
    ml = statistics.median(r["us_per_cycle"] for r in live)
    print(f"{a.clock} fig7 at 1 kHz, live rate cap {a.live_rate:g} Hz/topic, loop wall time per cycle (median of {a.runs}): "
          f"no sink {mb:.1f} us, live sink + 1 client {ml:.1f} us, ratio {ml / mb:.3f}")
    for name, runs in (("no sink", base), ("live", live)):
        print(f"  {name}: compute p99 median {statistics.median(r['compute_us'][1] for r in runs):.0f} us, "
              f"SYNC->cmd p99 median {statistics.median(r['latency_us'][1] for r in runs):.0f} us, "
              f"late {statistics.median(r['late_pct'] for r in runs):.1f} %, "
              f"missed {statistics.median(r['missed'] for r in runs):.0f}")
    print(f"sink write(): {statistics.median(write_cost() for _ in range(5)):.0f} ns per message "
          f"(median of 5 x 200k; the recorder thread pays this, the loop thread nothing)")


if __name__ == "__main__":
    main()
