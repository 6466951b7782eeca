"""The fault-injection suite on the in-process rig: every scenario of the issue, and the injector itself.

The scenarios (the harness, one function per fault) live in hybrid_hil.hil.scenarios,
shared with bench/fault_table.py; this file checks what each one must show.
"""
from __future__ import annotations

import signal
import time

import pytest

from hybrid_hil.drivers.faults import RECV, SEND, FaultRule, FaultyBus, JunkFlood, JunkSpec
from hybrid_hil.hil.scenarios import (CONTRACT_IDS, SENSOR_IDS, Harness, _read_recording,  # noqa: F401
                                      scenario_bit_flips, scenario_command_blackout, scenario_controller_silent,
                                      scenario_estop_controller, scenario_estop_device, scenario_junk_flood,
                                      scenario_node_killed, scenario_overforce, scenario_random_loss,
                                      scenario_sensor_blackout, scenario_sigint)

# ------------------------------------------------------------------------------------------
# the injector itself
# ------------------------------------------------------------------------------------------
def _pair(name: str):
    from hybrid_hil.drivers.inproc import InProcessBus
    return InProcessBus(name), InProcessBus(name)


def _frames(n: int, ids=(0x100, 0x101, 0x102)):
    import can
    return [can.Message(arbitration_id=ids[i % len(ids)], data=bytes([i & 255, (i >> 8) & 255, 1, 2, 3, 4, 5, 6]),
                        is_extended_id=False) for i in range(n)]


def _through(rules, n=3000, seed=1, direction=SEND, junk=JunkSpec()):
    """Send n frames through a FaultyBus (rules on `direction`), return (received messages, the FaultyBus)."""
    a, b = _pair(f"fi-{direction}-{seed}-{time.perf_counter_ns()}")
    fb = FaultyBus(a if direction == SEND else b, send_rules=rules if direction == SEND else (),
                   recv_rules=rules if direction == RECV else (), seed=seed, junk=junk)
    out = []
    try:
        for m in _frames(n):
            if direction == SEND:
                fb.send(m)
            else:
                a.send(m)
        rx = b if direction == SEND else fb
        for _ in range(2):   # what came through, then what the injector still held back
            while True:
                m = rx.recv(0.0)
                if m is None:
                    break
                out.append(m)
            fb.flush()
    finally:
        fb.shutdown()
        a.shutdown()
        b.shutdown()
    return out, fb


@pytest.mark.parametrize("direction", [SEND, RECV])
def test_injector_is_seeded_and_reproducible(direction):
    rules = [FaultRule(drop_rate=0.05, drop_burst=3, bitflip_rate=0.05, duplicate_rate=0.05, reorder_rate=0.05)]
    a, fa = _through(rules, seed=7, direction=direction)
    b, fb = _through(rules, seed=7, direction=direction)
    c, fc = _through(rules, seed=8, direction=direction)
    key = lambda ms: [(m.arbitration_id, bytes(m.data)) for m in ms]  # noqa: E731
    assert key(a) == key(b) and fa.counts.as_dict() == fb.counts.as_dict()
    assert key(a) != key(c)


def test_drops_come_in_bursts_and_every_frame_is_accounted():
    out, fb = _through([FaultRule(drop_rate=0.02, drop_burst=4)], n=6000)
    dropped = fb.counts.total("dropped", SEND)
    assert dropped > 0
    assert len(out) + dropped == 6000 == fb.counts.total("seen", SEND)
    sent_index = sorted(m.data[0] | m.data[1] << 8 for m in out)
    gaps = [b - a - 1 for a, b in zip(sent_index, sent_index[1:]) if b - a > 1]
    assert gaps and all(g % 4 == 0 for g in gaps), gaps[:10]   # bursts of 4 (adjacent bursts merge)


def test_blackout_by_count_and_by_switch():
    from hybrid_hil.drivers.faults import Switch
    out, fb = _through([FaultRule(ids=frozenset({0x101}), blackout_frames=(10, 5))], n=300)
    idx = [m.data[0] | m.data[1] << 8 for m in out if m.arbitration_id == 0x101]
    lost = sorted(set(range(1, 300, 3)) - set(idx))
    assert lost == list(range(1 + 3 * 10, 1 + 3 * 15, 3)) and fb.counts.total("blackout") == 5
    sw = Switch()
    a, b = _pair(f"fi-switch-{time.perf_counter_ns()}")
    bus = FaultyBus(a, send_rules=[FaultRule(blackout=sw)])
    try:
        frames = _frames(30)
        for i, m in enumerate(frames):
            sw.on = 10 <= i < 20
            bus.send(m)
        got = [m.data[0] for m in iter(lambda: b.recv(0.0), None)]
    finally:
        bus.shutdown()
        a.shutdown()
        b.shutdown()
    assert got == list(range(10)) + list(range(20, 30))


def test_bit_flips_change_exactly_one_bit_and_never_mutate_the_original():
    import can
    flipped = 0
    out, fb = _through([FaultRule(bitflip_rate=0.1)], n=2000)
    sent = {(m.arbitration_id, i): bytes(m.data) for i, m in enumerate(_frames(2000))}
    for i, m in enumerate(out):   # nothing dropped or reordered: out[i] is frame i
        ref = sent[(m.arbitration_id, i)]
        diff = sum(bin(x ^ y).count("1") for x, y in zip(ref, bytes(m.data)))
        assert diff in (0, 1)
        flipped += diff
    assert flipped == fb.counts.total("flipped") == fb.counts.total("delivered_corrupt") > 100
    # the injector corrupts a copy: a frame handed to it is never changed
    a, b = _pair(f"fi-copy-{time.perf_counter_ns()}")
    bus = FaultyBus(a, send_rules=[FaultRule(bitflip_rate=1.0)])
    try:
        msg = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
        bus.send(msg)
        got = b.recv(0.0)
    finally:
        bus.shutdown()
        a.shutdown()
        b.shutdown()
    assert bytes(msg.data) == bytes(8) and got is not msg and sum(bin(x).count("1") for x in bytes(got.data)) == 1


def test_duplicate_reorder_delay():
    out, fb = _through([FaultRule(duplicate_rate=1.0)], n=10)
    assert [m.data[0] for m in out] == [i for i in range(10) for _ in (0, 1)]
    out, fb = _through([FaultRule(reorder_rate=1.0)], n=10)
    assert [m.data[0] for m in out] == [1, 0, 3, 2, 5, 4, 7, 6, 9, 8]
    out, fb = _through([FaultRule(delay_frames=3)], n=10, direction=RECV)
    assert [m.data[0] for m in out] == list(range(10)) and fb.counts.total("delayed", RECV) == 10


def test_delay_holds_frames_back():
    a, b = _pair(f"fi-delay-{time.perf_counter_ns()}")
    bus = FaultyBus(a, send_rules=[FaultRule(delay_frames=2)])
    try:
        seen = []
        for m in _frames(5):
            bus.send(m)
            seen.append([x.data[0] for x in iter(lambda: b.recv(0.0), None)])
        bus.flush()
        seen.append([x.data[0] for x in iter(lambda: b.recv(0.0), None)])
    finally:
        bus.shutdown()
        a.shutdown()
        b.shutdown()
    assert seen == [[], [], [0], [1], [2], [3, 4]]


def test_junk_per_frame_and_avoid():
    out, fb = _through([], n=100, direction=RECV, junk=JunkSpec(per_frame=3, avoid=frozenset(range(0x100, 0x200))))
    junk = [m for m in out if not (m.arbitration_id in (0x100, 0x101, 0x102) and len(m.data) == 8 and m.data[2] == 1)]
    assert len(out) == 400 and len(junk) == 300 == fb.counts.total("junk", RECV)
    assert not any(0x100 <= m.arbitration_id < 0x200 for m in junk)
    assert all(len(m.data) <= 8 and 0 <= m.arbitration_id <= 0x7FF for m in junk)


def test_junk_flood_thread_sends_at_its_rate():
    """On the flood's own clock (injected, stepped by the test): rate x elapsed frames, no more, no fewer.

    No wall-clock timing: the test waits (generously) for the thread to catch up with
    each clock step, then checks the exact count the rate allows.
    """
    now, reads = [0.0], [0]
    a, b = _pair(f"fi-flood-{time.perf_counter_ns()}")

    def clock() -> float:
        reads[0] += 1
        return now[0]

    def settled(target: int) -> int:
        t_end = time.monotonic() + 10.0
        while (flood.sent < target or reads[0] < 2) and time.monotonic() < t_end:   # 2: t0 and one batch read
            time.sleep(0.002)
        time.sleep(0.02)   # a few more batches: nothing beyond the target may go out
        return flood.sent

    try:
        with JunkFlood(a, 5000.0, seed=2, clock=clock) as flood:
            assert settled(0) == 0
            now[0] = 0.1
            assert settled(500) == 500            # 5000 Hz x 0.1 s
            now[0] = 0.3
            assert settled(1500) == 1500          # 5000 Hz x 0.3 s
        n = sum(1 for _ in iter(lambda: b.recv(0.0), None))
    finally:
        a.shutdown()
        b.shutdown()
    assert n == flood.sent == 1500 and sum(flood.by_id.values()) == n
    assert flood.achieved_hz == pytest.approx(5000.0)


@pytest.mark.parametrize("kwargs, text", [
    ({"drop_rate": 1.5}, "drop_rate"), ({"drop_burst": 0}, "drop_burst"), ({"delay_frames": -1}, "delay_frames"),
    ({"bitflip_rate": -0.1}, "bitflip_rate"), ({"blackout_frames": (-1, 2)}, "blackout_frames")])
def test_bad_rules_are_refused_with_the_field_named(kwargs, text):
    with pytest.raises(ValueError, match=text):
        FaultRule(**kwargs)


def test_disabled_injector_passes_everything_uncounted():
    a, b = _pair(f"fi-off-{time.perf_counter_ns()}")
    bus = FaultyBus(a, send_rules=[FaultRule(drop_rate=1.0)])
    bus.enabled = False
    try:
        for m in _frames(20):
            bus.send(m)
        n = sum(1 for _ in iter(lambda: b.recv(0.0), None))
    finally:
        bus.shutdown()
        a.shutdown()
        b.shutdown()
    assert n == 20 and bus.counts.total("seen") == 0


# ------------------------------------------------------------------------------------------
# the scenarios
# ------------------------------------------------------------------------------------------
def test_random_loss_control_continues_on_held_values_and_every_loss_is_counted():
    r = scenario_random_loss()
    f = r.figures
    assert f["status"] == "completed" and f["cycles"] == f["baseline_cycles"]
    assert f["dropped"] > 0.5 * 0.01 * 7500
    assert f["e2e_lost"] == f["dropped"] and f["wrong_sequence"] == 0   # every loss counted, exactly
    assert 0 < f["missed_cycles"] <= f["dropped"]


def test_random_loss_holds_the_last_values():
    h = Harness(recv_rules=[FaultRule(ids=SENSOR_IDS, drop_rate=0.01)], seed=11)
    r = h.run()
    a = r.arrays
    missed = [i for i in range(1, r.cycles) if a["missed"][i]]
    assert missed
    for i in missed:   # a cycle without a complete sample runs on the previous one
        assert (a["x"][i] == a["x"][i - 1]).all() and (a["f"][i] == a["f"][i - 1]).all()


@pytest.mark.xfail(strict=True, reason=(
    "not met for every seed: with the loop holding the last command on a missed tick (and the first tick's "
    "sample fresh, not aliased from the calibration's last SYNC), seeds 1-5, 8, 11, 12 stay within 20 % on every "
    "Fig 7 metric, seeds 6, 7, 9, 10 do not (overshoot and ss_max_err +22 % to +31 %): on this stick-slip "
    "plant one lost gauge frame moves a max-type metric that much"))
def test_random_loss_keeps_fig7_metrics_within_20pct_for_every_seed():
    # seeds 1-10, the ones known to miss first: "every seed" is the same check in any order, and
    # the strict xfail then costs one scenario rather than six
    for seed in (6, 7, 9, 10, 1, 2, 3, 4, 5, 8):
        f = scenario_random_loss(seed=seed).figures
        assert all(v <= 0.20 for v in f["relative_change"].values()), (seed, f["relative_change"])


def test_sensor_blackout_safe_stops_at_the_timeout_with_zero_torque_and_the_fault_recorded(tmp_path):
    from hybrid_hil.logs.recorder import Recorder
    path = tmp_path / "blackout.mcap"
    rec = Recorder(path, {"scenario": "sensor blackout"}).start()
    try:
        r = scenario_sensor_blackout(recorder=rec)
    finally:
        rec.close()
    f = r.figures
    assert f["status"] == "safe_stop: sensor frames missing for 20 ms"
    assert r.detection_ms == f["timeout_ms"] == 20.0                       # lockstep: exactly the timeout
    assert f["zero_on_bus"] and f["node_tau"] == (0.0, 0.0) and f["node_state"] == "READY"
    assert f["first_hit"] == f["blackout_start"]
    log = _read_recording(path)
    assert log["complete"] and any(e.startswith("safe stop: sensor frames missing") for e in log["events"])


def test_command_blackout_trips_the_node_watchdog_which_latches_and_the_controller_stops():
    r = scenario_command_blackout()
    f = r.figures
    assert f["node_fault"] == "WATCHDOG" and f["watchdog_trips"] == 1 and f["trip_tau"] == (0.0, 0.0)
    assert f["trip_tick"] - f["blackout_start"] == f["watchdog_ticks"]    # the 21st SYNC without a command
    assert f["status"] == "safe_stop: device fault: watchdog" and f["status_fault_seen"] == "WATCHDOG"
    assert f["stop_tick"] - f["trip_tick"] <= 1                             # seen in the status frame at once
    assert f["latched"] and f["valid_commands_after"] >= 2                  # valid commands came, and were ignored
    assert f["node_tau"] == (0.0, 0.0) and f["node_state"] == "FAULT"


def _assert_corrupt_accounting(f):
    assert f["flipped"] > 0 and not f["mismatched"], f["mismatched"]     # every corrupt frame counted as corrupt
    assert f["foreign_samples"] == 0                                       # none applied (values bit for bit)
    assert f["commands_applied"] == f["commands_ok"]                       # the node applied only sound commands


def test_bit_flips_all_rejected_none_applied_all_counted_default_limits():
    r = scenario_bit_flips()
    f = r.figures
    _assert_corrupt_accounting(f)
    # 1 % of ~3.1 frames a cycle is ~31 rejected frames/s: above the E2E monitor's 20 per 1 s, a safe stop
    assert f["status"].startswith("safe_stop: 21 E2E errors within 1 s")


def test_bit_flips_all_rejected_none_applied_all_counted_full_run():
    r = scenario_bit_flips(overrides=("limits.e2e_errors_max=1000",))
    f = r.figures
    _assert_corrupt_accounting(f)
    assert f["status"] == "completed" and f["flipped"] > 100


def test_junk_flood_foreign_ids_control_continues_untouched():
    r = scenario_junk_flood()
    f = r.figures
    assert f["status"] == "completed" and f["missed"] == 0
    assert 9_900 <= f["junk_rate_hz"] <= 10_000
    assert f["unknown_controller"] == f["junk_controller"] and f["unknown_node"] == f["junk_node"]
    assert f["rejected_controller"] == f["rejected_node"] == 0
    assert f["metrics"] == f["baseline"]            # lockstep: bit-identical to the flood-free run


def test_junk_flood_over_all_ids_every_frame_accounted_and_fail_safe():
    r = scenario_junk_flood(foreign_only=False)
    f = r.figures
    assert f["junk_on_contract_ids_controller"] > 0
    assert f["unknown_controller"] + f["rejected_controller"] == f["junk_controller"]
    assert f["unknown_node"] + f["rejected_node"] == f["junk_node"]
    assert f["rejected_controller"] == f["junk_on_contract_ids_controller"]   # none got through
    assert f["status"] == "completed" or f["status"].startswith("safe_stop: 21 E2E errors")


def test_junk_flood_wall_clock_thread_every_frame_ignored():
    from hybrid_hil.drivers.inproc import InProcessBus
    cal = Harness(("duration_s=0.2",)).port.wrist.calibration
    h = Harness(("duration_s=0.5", "settle_s=0.1"), lockstep=False, calibration=cal)
    src = InProcessBus(h.rig.controller_bus.channel)
    try:
        with JunkFlood(src, 10_000.0, seed=4, spec=JunkSpec(avoid=CONTRACT_IDS)) as flood:
            h.run(close=False)
        h.port.drain()
        h.node.stop()
        h.node.pump()
    finally:
        src.shutdown()
        h.close()
    assert flood.sent > 50
    assert h.port.unknown_frames == flood.sent and h.node.port.unknown_frames == flood.sent
    assert h.port.rejected == 0 and h.node.port.rejected == 0


def test_node_killed_controller_safe_stops_on_missing_frames():
    r = scenario_node_killed()
    assert r.figures["status"] == "safe_stop: sensor frames missing for 20 ms"
    assert r.detection_ms == r.figures["sensor_timeout_ms"]


def test_estop_from_the_controller_zero_torque_within_one_cycle():
    r = scenario_estop_controller()
    f = r.figures
    assert f["zero_tick"] == f["estop_tick"]                    # before the next cycle begins
    assert f["node_fault"] == "ESTOP" and f["node_state"] == "FAULT" and f["estops_received"] == 1
    assert f["status"] == "safe_stop: emergency stop (operator)" and f["stop_tick"] == f["estop_tick"] + 1


def test_estop_from_the_device_zero_torque_within_one_cycle():
    r = scenario_estop_device()
    f = r.figures
    assert f["node_zero_tick"] == f["estop_tick"]
    assert f["controller_zero_cmd_tick"] - f["estop_tick"] <= 1 and f["zero_on_bus"]
    assert f["status"] == "safe_stop: emergency stop from the device"


def test_contact_force_over_the_limit_safe_stops():
    r = scenario_overforce()
    f = r.figures
    assert f["status"].startswith("safe_stop: contact force") and "above the limit 60 N" in f["status"]
    assert f["cross_tick"] is not None and f["stop_tick"] - f["cross_tick"] <= 1
    assert f["zero_on_bus"] and f["peak_N"] < f["node_force_limit_N"]   # the controller stopped it first


def test_sigint_safe_stop_and_complete_recording(tmp_path):
    before = signal.getsignal(signal.SIGINT)
    r = scenario_sigint(tmp_path / "sigint.mcap")
    f = r.figures
    assert f["status"] == "safe_stop: SIGINT received" and f["stop_tick"] == f["signal_tick"] + 1
    assert f["zero_on_bus"]
    log = f["recording"]
    assert log["complete"] and log["clean_close"] and f["dropped"] == 0
    assert any(e.startswith("safe stop: SIGINT received") for e in log["events"])
    assert log["last_controller_tick"] == f["stop_tick"] - 1     # every cycle run is in the file
    assert signal.getsignal(signal.SIGINT) is before            # the test's own handler is back


def test_controller_silent_node_watchdog_zeroes_torque():
    r = scenario_controller_silent()
    f = r.figures
    assert f["healthy_before"], f
    assert f["trip_ms"] is not None and f["fault"] == "WATCHDOG" and f["state"] == "FAULT"
    assert f["watchdog_ms"] <= f["trip_ms"] <= 1000.0   # never early (the silence timed from before the
    # last send: the node judges it by its bus timestamp); the upper bound here is only "it does trip"


def test_controller_silent_node_watchdog_within_its_time():
    f = scenario_controller_silent().figures
    assert f["healthy_before"] and f["trip_ms"] is not None
    # never early; late only by the OS's scheduling of two threads on a shared machine (stalls of 1-10 ms
    # are normal here: 204.8 ms was seen in CI). That the node wakes on its deadline, not a 5 ms poll
    # later, and that the torque acts until the deadline exactly, are checked on a fake clock:
    # tests/sim_node/test_node.py::test_wall_node_waits_for_frames_no_longer_than_its_watchdog_deadline,
    # ::test_wall_watchdog_trips_on_a_silent_controller_and_the_torque_stops_at_its_deadline
    assert f["watchdog_ms"] <= f["trip_ms"] <= f["watchdog_ms"] + 15.0, f["trip_ms"]
