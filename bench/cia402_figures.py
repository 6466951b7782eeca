"""CiA 402 profile figures: bus budget, per-cycle codec cost on the host, lockstep speed vs the native contract.

    .venv/bin/python bench/cia402_figures.py
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time

from hybrid_hil.drivers.cia402 import (Cia402Config, DriveSpec, cycle_bits, drive_layouts, heartbeat_bits_per_s,
                                       max_rate_hz, wrist_layouts)


def codec_cost_us(n: int = 20000) -> float:
    """Host side per cycle: pack 2 torque RPDOs, unpack 2 position TPDOs and 2 wrist TPDOs (struct codecs)."""
    cfg = Cia402Config()
    d1, d2 = (drive_layouts(d.node_id) for d in cfg.drives)
    w = wrist_layouts(cfg.wrist_node_id)
    tq1, tq2 = d1["rpdo_torque"].codec(), d2["rpdo_torque"].codec()
    p1, p2 = d1["tpdo_position"].codec(), d2["tpdo_position"].codec()
    ga, gb = w["tpdo_gauges_a"].codec(), w["tpdo_gauges_b"].codec()
    fp1, fp2, fga, fgb = p1.pack(22035), p2.pack(683075), ga.pack(1, 2, 3, 4), gb.pack(5, 6, 7, 8)
    spec = cfg.drives[0]
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            tq1.pack(spec.torque_to_units(0.123))
            tq2.pack(spec.torque_to_units(4.56))
            p1.unpack(fp1)
            p2.unpack(fp2)
            ga.unpack(fga)
            gb.unpack(fgb)
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def speed(device: str) -> float:
    out = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig9", "--json", "--no-record",
                          "--device", device], capture_output=True, text=True, check=True).stdout
    return json.loads(out)["speed_x_realtime"]


def main() -> None:
    cfg = Cia402Config()
    three = Cia402Config(drives=(DriveSpec(1), DriveSpec(2), DriveSpec(4)), wrist_node_id=3)
    print(f"frames per cycle: 7 (SYNC, 2 torque RPDOs, 2 position TPDOs, 2 wrist TPDOs); "
          f"{cycle_bits(cfg)} bits with worst-case stuffing; heartbeats {heartbeat_bits_per_s(cfg) / 1e3:.1f} kbit/s")
    print(f"highest servo rate at 70 % of 1 Mbit/s: {max_rate_hz(cfg):.0f} Hz (2 drives); "
          f"{max_rate_hz(three):.0f} Hz (3 drives)")
    print(f"host codec cost per cycle (struct codecs): {codec_cost_us():.2f} us (median of 5)")
    runs = {d: [speed(d) for _ in range(3)] for d in ("hybrid_hil", "cia402")}
    for d, v in runs.items():
        print(f"fig9 lockstep, no recording, {d}: {min(v):.1f} / {statistics.median(v):.1f} / {max(v):.1f}x real time")


if __name__ == "__main__":
    main()
