"""Bus-contract figures: frames and bits per cycle, the highest rate at 70 % of 1 Mbit/s, codec cost.

    .venv/bin/python bench/contract_figures.py

Codec cost is one whole cycle's worth of work on each side: the controller packs
SYNC + command and unpacks + E2E-checks the encoder and both gauge frames; the
device the reverse.  Median and p99 of many repetitions (this machine is noisy).

The embedded rig's lockstep node packs its three frames in its compiled SYNC answer
(sim_node/sync_kernel.py): ``device side, compiled`` times that kernel's call with no plant steps
(the outputs, encoders, eight gauge counts, three packs and CRCs, numba's call overhead included)
plus the Python unpack + E2E of SYNC and command.
"""
import statistics
import time

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.e2e import E2EReceiver

C = load_contract()


def cycle_cost(repeats: int = 20000) -> tuple[list[float], list[float]]:
    sync, enc, ga, gb, cmd = (C[n] for n in C.CYCLE)
    frames = {
        "enc": enc.pack(1, 5, 0.2, 0.7), "ga": ga.pack(1, 5, 2000, 2001, 2002, 2003),
        "gb": gb.pack(1, 5, 2004, 2005, 2006, 2007), "sync": sync.pack(1, 5), "cmd": cmd.pack(1, 1, 5, 1.5, -2.5),
    }
    rx = {n: E2EReceiver(c, max_delta=14) for n, c in (("enc", enc), ("ga", ga), ("gb", gb), ("sync", sync), ("cmd", cmd))}
    host, dev = [], []
    clock = time.perf_counter_ns
    for i in range(repeats):
        t0 = clock()
        sync.pack(i, i)
        for n, codec in (("enc", enc), ("ga", ga), ("gb", gb)):
            rx[n].classify(frames[n])
            codec.unpack(frames[n])
        cmd.pack(i, 1, i & 1023, 1.234, -5.678)
        t1 = clock()
        rx["sync"].classify(frames["sync"])
        sync.unpack(frames["sync"])
        enc.pack(i, i & 1023, 0.12345, 0.654321)
        ga.pack(i, i & 15, 2000, 2001, 2002, 2003)
        gb.pack(i, i & 15, 2004, 2005, 2006, 2007)
        rx["cmd"].classify(frames["cmd"])
        cmd.unpack(frames["cmd"])
        t2 = clock()
        host.append((t1 - t0) / 1e3)
        dev.append((t2 - t1) / 1e3)
    return host, dev


def compiled_device_cost(repeats: int = 20000) -> list[float]:
    """The device side with the compiled SYNC answer: unpack + E2E of SYNC and command, the kernel (n = 0)."""
    import uuid
    from hybrid_hil.drivers.inproc import InProcessBus
    from hybrid_hil.sim_node import sync_kernel as sk
    from hybrid_hil.sim_node.config import SimConfig
    from hybrid_hil.sim_node.node import SimNode
    sync, cmd = C["Sync"], C["ActuatorCommand"]
    bus = InProcessBus(f"bench-{uuid.uuid4().hex}")
    try:
        node = SimNode(bus, SimConfig(), heartbeat="sim")
        p, w = node.plant, node.wrist
        w._refill()
        fs, fc = sync.pack(1, 5), cmd.pack(1, 1, 5, 1.5, -2.5)
        rs, rc = E2EReceiver(sync, max_delta=14), E2EReceiver(cmd, max_delta=14)
        out = []
        clock = time.perf_counter_ns
        xs = p.surface.offset
        for i in range(repeats):
            t0 = clock()
            rs.classify(fs)
            sync.unpack(fs)
            rc.classify(fc)
            cmd.unpack(fc)
            sk.answer_sync(0, 1.5, -2.5, i, xs, 0, False, p._x, p._stuck, p._p, node._kF, node._kI, node._counters,
                           w._stuck_arr, w._buf, node._kout, node._kframes)
            node._kframes.tobytes()
            out.append((clock() - t0) / 1e3)
    finally:
        bus.shutdown()
    return out


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p / 100 * len(xs)))]


def main() -> None:
    print("frame            DLC  bits (worst-case stuffing)")
    for name in C.CYCLE:
        m = C[name]
        print(f"  {name:15s} {m.length}    {m.bits_worst_case()}")
    bits = C.bits_per_cycle()
    bg = C.background_bits_per_second()
    print(f"frames per cycle: {len(C.CYCLE)}, bits per cycle: {bits}; heartbeat adds {bg:.0f} bit/s")
    print(f"highest control rate at 70 % of 1 Mbit/s classic CAN: {C.max_rate_hz():.0f} Hz")
    print(f"bus load at 1 kHz: {(bits * 1000 + bg) / 1e6:.1%}")
    print("CAN FD (--fd; 1 Mbit/s nominal, bit-rate switch):")
    for name in C.cycle(fd=True):
        m = C[name]
        print(f"  {name:15s} {m.length:2d}   {C.frame_time_s(name, fd=True) * 1e6:.1f} us at 5 Mbit/s data")
    for data in (2_000_000, 5_000_000, 8_000_000):
        print(f"  data phase {data / 1e6:.0f} Mbit/s: {len(C.cycle(fd=True))} frames, cycle "
              f"{C.cycle_time_s(True, data_bitrate=data) * 1e6:.1f} us (classic {C.cycle_time_s() * 1e6:.1f} us), "
              f"highest rate at 70 %: {C.max_rate_hz(fd=True, data_bitrate=data):.0f} Hz, load at 1 kHz "
              f"{1000 * C.cycle_time_s(True, data_bitrate=data) + C.background_load(True, data_bitrate=data):.1%}")
    host, dev = cycle_cost()
    print(f"codec cost per cycle, controller side (pack 2, unpack+E2E 3): median {statistics.median(host):.2f} us, "
          f"p99 {pct(host, 99):.2f} us")
    print(f"codec cost per cycle, device side (unpack+E2E 2, pack 3):     median {statistics.median(dev):.2f} us, "
          f"p99 {pct(dev, 99):.2f} us")
    comp = compiled_device_cost()
    print(f"codec cost per cycle, device side, compiled (unpack+E2E 2, the SYNC kernel without plant steps): "
          f"median {statistics.median(comp):.2f} us, p99 {pct(comp, 99):.2f} us")
    t = time.perf_counter()
    for i in range(2000):
        C.database.encode_message(C["ActuatorCommand"].frame_id, {"CRC": 0, "Counter": 1, "Enable": 1, "Tick": 5,
                                                                  "Tau1": 1.5, "Tau2": -2.5})
    print(f"(for comparison: cantools encode_message of one frame: {(time.perf_counter() - t) / 2000 * 1e6:.1f} us)")


if __name__ == "__main__":
    main()
