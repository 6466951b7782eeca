"""The fault-injection scenarios on the in-process rig: the harness and one function per fault.

Each scenario is a function ``scenario_*() -> ScenarioResult`` (detection
time, outcome, what was lost, and the raw figures), used by the test suite
(tests/hil/test_faults.py) and by bench/fault_table.py for the README table:
one definition of each fault, in project code.  The rig is built as
``hil run`` builds it (EmbeddedRig + ControllerPort + HybridController +
ControlLoop, the wrist calibrated on the rig's fixture first), with a
``FaultyBus`` (drivers/faults.py) between the controller and the bus.  Runs
are lockstep unless timing is the point: detection times are then simulated
ms (ticks x period) and every figure is reproducible bit for bit.

Runtime/test support: not imported by ``hil run``.
"""
from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.faults import RECV, SEND, FaultRule, FaultyBus, JunkFlood, JunkSpec, TickWindow
from hybrid_hil.drivers.ports import ControllerPort, DeviceState, Request
from hybrid_hil.hil.calibrate import calibrate_embedded
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.loop import ControlLoop, LoopResult, StopRequest, install_signal_handlers
from hybrid_hil.hil.rig import EmbeddedRig
from hybrid_hil.hil.summary import run_metrics

CONTRACT = load_contract()
ID = {name: codec.frame_id for name, codec in CONTRACT.messages.items()}
NAME = {v: k for k, v in ID.items()}
SENSOR_IDS = frozenset(ID[n] for n in ("JointEncoders", "GaugesA", "GaugesB"))
CONTRACT_IDS = frozenset(ID.values())
CMD = CONTRACT["ActuatorCommand"]
FAULT_AT_S = 1.0          # experiment time at which a fault starts (the 5 N step is long settled)
BLACKOUT_MS = 50.0


# ------------------------------------------------------------------------------------------
# the harness
# ------------------------------------------------------------------------------------------
class ListRecorder:
    """Stands in for logs.recorder.Recorder: keeps what the loop records, in memory."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, int, tuple]] = []
        self.events: list[tuple[int, int, str]] = []

    def put(self, key: str, t_ns: int, payload: tuple) -> None:
        self.messages.append((key, t_ns, payload))

    def deferred(self, keys, expand):
        """Recorder.deferred's producer, expanded at once: the same (key, t_ns, payload) messages."""
        extend = self.messages.extend
        return lambda t_ns, raw: extend(expand(t_ns, raw))

    def log_event(self, t_ns: int, level: int, name: str, msg: str) -> None:
        self.events.append((t_ns, level, msg))

    def topic(self, key: str) -> list[tuple]:
        return [p for k, _, p in self.messages if k == key]


@dataclass
class NodeTick:
    """What the node did at one SYNC (from its truth hook, after it answered)."""

    tick: int
    tau: tuple[float, float]
    state: DeviceState
    force: float
    """|sensed wrist force|, N (ground truth)."""


class Harness:
    """One run of an experiment on the embedded rig, with faults between the controller and the node."""

    def __init__(self, overrides: tuple[str, ...] = (), *, experiment: str = "fig7", send_rules=(), recv_rules=(),
                 junk: JunkSpec = JunkSpec(), seed: int = 1, recorder=None, lockstep: bool = True,
                 frame_timeout_s: float = 0.002, sim_changes: Callable | None = None,
                 junk_clock: Callable[[], float] | None = None, calibration=None,
                 node_tx: Callable[[Any], None] | None = None) -> None:
        sets = list(overrides) + ([] if lockstep else ["clock=wall"])
        self.exp = load_experiment(experiment, sets)
        self.period = 1.0 / self.exp.rate_hz
        self.settle_ticks = round(self.exp.settle_s * self.exp.rate_hz)
        sim = self.exp.sim_config()
        if sim_changes is not None:
            sim = sim_changes(sim)
        self.sim = sim
        self.node_ticks: list[NodeTick] = []
        self.hooks: list[Callable[[int], None]] = []   # called in the loop's thread while it waits (lockstep)
        self.node_hooks: list[Callable[[int], None]] = []   # called by the node after it answered a SYNC
        self.changes: list[tuple[int, tuple[float, float], DeviceState]] = []
        """(loop tick, node torque, node state) each time the node's torque or state changed (lockstep)."""
        self.node_rx: list[tuple[int, Any]] = []      # (node tick, ActuatorCommand payload) as the node received it
        self.node_tx = node_tx                        # sees every frame the node sends, from the first
        self.rig = EmbeddedRig(sim, truth=self._truth, node_tap=self._node_tap)
        self.node = self.rig.node
        self.bus = FaultyBus(self.rig.controller_bus, send_rules=send_rules, recv_rules=recv_rules, junk=junk,
                             seed=seed, junk_clock=junk_clock or time.perf_counter)
        self.bus.enabled = False           # the fixture calibration runs fault-free, as before a session
        self.port = ControllerPort(self.bus)
        self.lockstep = lockstep
        self.idle = self.rig.idle
        if calibration is None:
            calibration = calibrate_embedded(sim, self.port, self.idle, self.exp.rate_hz, lockstep)
        self.port.wrist.calibration = calibration
        self.node_ticks.clear()            # tick numbers restart with the run
        self.node_rx.clear()
        self.bus.enabled = True
        self.recorder = recorder
        self.stop = StopRequest()
        self.loop = ControlLoop(self.port, HybridController(self.exp.controller_params()), self.exp,
                                lockstep=lockstep, recorder=recorder, idle=self._idle if lockstep else None,
                                frame_timeout_s=frame_timeout_s if lockstep else 0.0, stop=self.stop,
                                truth_contact=self.rig.contact)
        self.result: LoopResult | None = None

    # -- hooks -------------------------------------------------------------------------
    def tick(self) -> int:
        """The control tick now (the loop's clock), for TickWindow blackouts."""
        return self.loop.tick

    def fault_tick(self, at_s: float = FAULT_AT_S) -> int:
        return self.settle_ticks + round(at_s * self.exp.rate_hz)

    def _idle(self) -> int:
        for hook in self.hooks:
            hook(self.loop.tick)
        n = self.node.pump()
        node = self.node
        if not self.changes or self.changes[-1][1:] != (node.tau, node.state):
            self.changes.append((self.loop.tick, node.tau, node.state))
        return n

    def first_change(self, pred, after: int) -> int | None:
        """The loop tick at which the node's (torque, state) first satisfied pred, at or after tick `after`."""
        return next((t for t, tau, st in self.changes if t >= after and pred(tau, st)), None)

    def _truth(self, t, out, tau, node) -> None:
        self.node_ticks.append(NodeTick(node.tick, tuple(node.tau), node.state,
                                        math.hypot(out.wrist_force_Hx, out.wrist_force_Hy)))
        for hook in self.node_hooks:
            hook(node.tick)

    def _node_tap(self, t: float, msg, is_rx: bool) -> None:
        if not is_rx and self.node_tx is not None:
            self.node_tx(msg)
        if is_rx and msg.arbitration_id == CMD.frame_id and len(msg.data) == CMD.length and CMD.crc_ok(bytes(msg.data)):
            self.node_rx.append((self.rig.node.tick, CMD.unpack(bytes(msg.data))))

    # -- running -----------------------------------------------------------------------
    def run(self, close: bool = True) -> LoopResult:
        try:
            self.result = self.loop.run()
        finally:
            self.bus.flush()
            if close:
                self.close()
        return self.result

    def close(self) -> None:
        self.rig.close()
        self.bus.shutdown()

    def send_as_controller(self, n: int, tau: tuple[float, float]) -> None:
        """`n` valid, enabled commands from a second controller port (bypassing the injector), then the node's turn."""
        from hybrid_hil.drivers.inproc import InProcessBus
        bus = InProcessBus(self.rig.controller_bus.channel)
        try:
            port = ControllerPort(bus)
            for i in range(n):
                port.send_command(self.loop.tick + 1 + i, tau[0], tau[1], True)
            self.node.pump()
        finally:
            bus.shutdown()

    @property
    def stop_tick(self) -> int:
        return self.loop.tick

    def metrics(self) -> dict[str, float]:
        return run_metrics(self.exp, self.result.arrays, have_truth=True)

    def last_command(self):
        """(enable, tick, tau1, tau2) of the last valid ActuatorCommand the node received."""
        return self.node_rx[-1][1] if self.node_rx else None

    def first_node_tick(self, pred) -> NodeTick | None:
        return next((n for n in self.node_ticks if pred(n)), None)


_BASELINE: dict[tuple, tuple[LoopResult, dict]] = {}


def baseline(overrides: tuple[str, ...] = ()) -> tuple[LoopResult, dict[str, float]]:
    """The fault-free lockstep run (cached: it is the reference of several scenarios)."""
    if overrides not in _BASELINE:
        h = Harness(overrides=overrides)
        h.run()
        _BASELINE[overrides] = (h.result, h.metrics())
    return _BASELINE[overrides]


@dataclass
class ScenarioResult:
    scenario: str
    detection_ms: float | None
    """From the fault's start to its detection (the safe stop, the watchdog trip); None: nothing to detect."""
    outcome: str
    lost: str
    figures: dict[str, Any] = field(default_factory=dict)

    def row(self) -> str:
        det = "-" if self.detection_ms is None else f"{self.detection_ms:.0f}"
        return f"| {self.scenario} | {det} | {self.outcome} | {self.lost} |"


def _ms(ticks: float, period: float) -> float:
    return ticks * period * 1e3


# ------------------------------------------------------------------------------------------
# the scenarios
# ------------------------------------------------------------------------------------------
LOSS_METRICS = ("rise_s", "overshoot_pct", "ss_max_err_N")


def scenario_random_loss(rate: float = 0.01, seed: int = 11) -> ScenarioResult:
    """1 % of the sensor frames lost at random: control goes on on held values, every loss counted."""
    base_result, base = baseline()
    h = Harness(recv_rules=[FaultRule(ids=SENSOR_IDS, drop_rate=rate)], seed=seed)
    r = h.run()
    m = h.metrics()
    e2e = r.e2e
    dropped = h.bus.counts.total("dropped", RECV)
    counted = sum(e2e[NAME[i]]["lost"] for i in SENSOR_IDS)
    missed = int(r.arrays["missed"].sum())
    seen = h.bus.counts.total("seen", RECV, SENSOR_IDS)
    rel = {k: abs(m[k] - base[k]) / abs(base[k]) for k in LOSS_METRICS}
    return ScenarioResult(
        "1 % random loss of sensor frames", None,
        f"{r.status}; {missed} cycles on held values; Fig 7 metrics vs the loss-free run: "
        + ", ".join(f"{k} {100 * (m[k] - base[k]) / base[k]:+.0f} %" for k in LOSS_METRICS),
        f"{dropped} of {seen} sensor frames ({100 * dropped / seen:.2f} %), all counted",
        {"status": r.status, "dropped": dropped, "e2e_lost": counted, "missed_cycles": missed,
         "wrong_sequence": sum(e2e[NAME[i]]["wrong_sequence"] for i in SENSOR_IDS),
         "metrics": m, "baseline": base, "relative_change": rel, "cycles": r.cycles,
         "baseline_cycles": base_result.cycles})


def _zero_on_bus(h: Harness) -> bool:
    """The last command the node got is disabled with zero torque, and the node applies zero."""
    last = h.last_command()
    return last is not None and last[0] == 0 and last[2] == 0.0 and last[3] == 0.0 and h.node.tau == (0.0, 0.0)


def scenario_sensor_blackout(ms: float = BLACKOUT_MS, recorder=None) -> ScenarioResult:
    """No sensor frame reaches the controller for 50 ms: safe stop at the sensor timeout."""
    holder: dict = {}
    window = TickWindow(0, 0, tick=lambda: holder["h"].tick())
    h = Harness(recv_rules=[FaultRule(ids=SENSOR_IDS, blackout=window)], recorder=recorder)
    holder["h"] = h
    window.start, window.length = h.fault_tick(), round(ms * 1e-3 * h.exp.rate_hz)
    r = h.run()
    timeout_ms = h.exp.limits.sensor_timeout_ms
    det = _ms(h.stop_tick - window.start + 1, h.period)   # the blackout's first tick counts: its frames never came
    events = [e for e in r.events if e.startswith("safe stop")]
    return ScenarioResult(
        f"{ms:g} ms blackout of sensor frames", det,
        f"{r.status.split(' |')[0]}; zero torque on the bus: {_zero_on_bus(h)}; fault recorded: {bool(events)}",
        f"{h.bus.counts.total('blackout', RECV)} sensor frames ({h.stop_tick - window.start + 1} cycles) before the stop",
        {"status": r.status, "stop_tick": h.stop_tick, "blackout_start": window.start, "first_hit": window.first_hit,
         "timeout_ms": timeout_ms, "zero_on_bus": _zero_on_bus(h), "last_command": h.last_command(),
         "node_tau": h.node.tau, "node_state": h.node.state.name, "events": events,
         "blacked_out": h.bus.counts.total("blackout", RECV)})


def scenario_command_blackout(ms: float = BLACKOUT_MS) -> ScenarioResult:
    """No actuator command reaches the node for 50 ms: its watchdog zeroes torque and latches; the loop stops."""
    holder: dict = {}
    window = TickWindow(0, 0, tick=lambda: holder["h"].tick())
    h = Harness(send_rules=[FaultRule(ids=frozenset({CMD.frame_id}), blackout=window)])
    holder["h"] = h
    window.start, window.length = h.fault_tick(), round(ms * 1e-3 * h.exp.rate_hz)
    r = h.run(close=False)
    trip = h.first_node_tick(lambda n: n.state == DeviceState.FAULT)
    det = _ms(trip.tick - window.start + 1, h.period) if trip is not None else None
    # the latch: valid, enabled commands after the fault must not bring torque back
    applied = h.node.commands_applied
    ok_before = h.node.port.e2e_counts()["ActuatorCommand"]["ok"]
    h.send_as_controller(4, (1.0, 2.0))
    latched = h.node.state == DeviceState.FAULT and h.node.tau == (0.0, 0.0) and h.node.commands_applied == applied
    late_ok = h.node.port.e2e_counts()["ActuatorCommand"]["ok"] - ok_before
    h.close()
    return ScenarioResult(
        f"{ms:g} ms blackout of actuator commands", det,
        f"node: watchdog zeroed torque, latched: {latched}; controller saw {h.port.status.fault.name.lower()} "
        f"in the status frame: {r.status.split(' |')[0]}",
        f"{h.bus.counts.total('blackout', SEND)} commands; the controller stopped "
        f"{_ms(h.stop_tick - trip.tick, h.period) if trip else float('nan'):.0f} ms after the trip",
        {"status": r.status, "stop_tick": h.stop_tick, "blackout_start": window.start,
         "trip_tick": trip.tick if trip else None, "trip_tau": trip.tau if trip else None,
         "node_fault": h.node.fault.name, "node_state": h.node.state.name, "node_tau": h.node.tau,
         "watchdog_ticks": h.sim.node.watchdog_ticks, "watchdog_trips": h.node.watchdog_trips,
         "status_fault_seen": h.port.status.fault.name, "blacked_out": h.bus.counts.total("blackout", SEND),
         "latched": latched, "valid_commands_after": late_ok})


def _corrupt_accounting(h: Harness) -> dict[str, Any]:
    """Per message: corrupt frames delivered by the injector vs CORRUPT frames counted by the receiver."""
    ctl_rx = h.port.e2e_counts()
    node_rx = h.node.port.e2e_counts()
    rows = {}
    for direction, counts in ((RECV, ctl_rx), (SEND, node_rx)):
        injected = h.bus.counts.by_id("delivered_corrupt", direction)
        for fid, n in sorted(injected.items()):
            name = NAME.get(fid, hex(fid))
            rows[f"{direction}:{name}"] = (n, counts.get(name, {}).get("corrupt"))
    return rows


def scenario_bit_flips(rate: float = 0.01, seed: int = 5, overrides: tuple[str, ...] = ()) -> ScenarioResult:
    """One random bit flipped in 1 % of the frames, both directions: every one rejected, none applied, all counted."""
    rec = ListRecorder()
    node_sent: dict[str, set] = {"q": set(), "g": set()}
    enc, ga, gb = (CONTRACT[n] for n in ("JointEncoders", "GaugesA", "GaugesB"))
    halves: dict[int, dict] = {}

    def node_tx(msg) -> None:
        data = bytes(msg.data)
        if msg.arbitration_id == enc.frame_id:
            _, q1, q2 = enc.unpack(data)
            node_sent["q"].add((q1, q2))
        elif msg.arbitration_id in (ga.frame_id, gb.frame_id):
            codec = ga if msg.arbitration_id == ga.frame_id else gb
            tick, *g = codec.unpack(data)
            d = halves.setdefault(tick, {})
            d[msg.arbitration_id] = tuple(g)
            if len(d) == 2:
                node_sent["g"].add(d[ga.frame_id] + d[gb.frame_id])
                halves.pop(tick)
    h = Harness(overrides, send_rules=[FaultRule(bitflip_rate=rate)], recv_rules=[FaultRule(bitflip_rate=rate)],
                seed=seed, recorder=rec, node_tx=node_tx)
    r = h.run()
    acct = _corrupt_accounting(h)
    mismatched = {k: v for k, v in acct.items() if v[0] != v[1]}
    flipped = h.bus.counts.total("delivered_corrupt")
    # none applied: every sample the controller used is one the node sent, bit for bit
    used_q = {tuple(p[1]) for p in rec.topic("joint_states")}
    used_g = {tuple(p) for p in rec.topic("gauges")}
    foreign_q = used_q - node_sent["q"]
    foreign_g = used_g - node_sent["g"]
    applied = h.node.commands_applied
    ok_cmds = h.node.port.e2e_counts()["ActuatorCommand"]["ok"]
    return ScenarioResult(
        f"single-bit flips in {100 * rate:g} % of frames", None if r.status == "completed" else _ms(h.stop_tick, h.period),
        f"{r.status.split(' |')[0]}; {flipped - sum(v[0] for v in mismatched.values())} of {flipped} corrupt frames "
        f"rejected; {len(foreign_q) + len(foreign_g)} applied",
        f"{flipped} corrupt frames (all counted), {int(r.arrays['missed'].sum())} cycles on held values",
        {"status": r.status, "flipped": flipped, "accounting": acct, "mismatched": mismatched,
         "foreign_samples": len(foreign_q) + len(foreign_g), "used_q": len(used_q), "used_g": len(used_g),
         "commands_applied": applied, "commands_ok": ok_cmds, "stop_tick": h.stop_tick,
         "missed": int(r.arrays["missed"].sum()), "ctl_e2e": h.port.e2e_errors()})


def scenario_junk_flood(rate_hz: float = 10_000.0, seed: int = 3, foreign_only: bool = True) -> ScenarioResult:
    """Random frames at 10 kHz (simulated time) into both the controller and the node: control continues.

    ``foreign_only``: the junk avoids the contract's IDs (another system's traffic on the
    same bus).  Otherwise IDs are uniform over 0..0x7FF and some land on ours.
    """
    holder: dict = {}
    sim_clock = lambda: holder["h"].loop.tick * holder["h"].period if "h" in holder else 0.0  # noqa: E731
    spec = JunkSpec(rate_hz=rate_hz, avoid=CONTRACT_IDS if foreign_only else frozenset())
    h = Harness(junk=spec, seed=seed, junk_clock=sim_clock)
    holder["h"] = h
    node_junk = FaultyBus(h.node.port.bus, junk=spec, seed=seed + 1000, junk_clock=sim_clock)
    h.node.port.bus = node_junk
    base_result, base = baseline()
    r = h.run()
    m = h.metrics()
    junk_ctl = h.bus.counts.total("junk", RECV)
    junk_node = node_junk.counts.total("junk", RECV)
    listened_ctl = set(h.port._receivers)
    listened_node = set(h.node.port._receivers)
    on_ours_ctl = h.bus.counts.total("junk", RECV, listened_ctl)
    on_ours_node = node_junk.counts.total("junk", RECV, listened_node)
    sim_s = r.cycles * h.period
    return ScenarioResult(
        f"junk flood at {rate_hz / 1e3:g} kHz" + ("" if foreign_only else " (IDs over the whole 11-bit range)"),
        None if r.status == "completed" else _ms(h.stop_tick, h.period),   # the flood runs from tick 0
        f"{r.status.split(' |')[0]}; {junk_ctl + junk_node} junk frames ({junk_ctl / sim_s / 1e3:.1f} kHz at each "
        f"end), {on_ours_ctl + on_ours_node} on our IDs rejected, the rest ignored, all counted",
        "nothing" if r.status == "completed" and not r.arrays["missed"].sum() else
        f"{int(r.arrays['missed'].sum())} cycles",
        {"status": r.status, "junk_controller": junk_ctl, "junk_node": junk_node,
         "junk_rate_hz": junk_ctl / sim_s if sim_s else 0.0,
         "unknown_controller": h.port.unknown_frames + h.port.echoes,
         "unknown_node": h.node.port.unknown_frames + h.node.port.echoes,
         "junk_on_contract_ids_controller": on_ours_ctl, "junk_on_contract_ids_node": on_ours_node,
         "rejected_controller": h.port.rejected, "rejected_node": h.node.port.rejected,
         "missed": int(r.arrays["missed"].sum()), "metrics": m, "baseline": base,
         "commands_applied": h.node.commands_applied, "stop_tick": h.stop_tick})


def scenario_node_killed() -> ScenarioResult:
    """The node stops dead mid-run (no frame of any kind any more): the controller safe-stops."""
    h = Harness()
    kill = h.fault_tick()
    pump = h.rig.node.pump
    h.idle = None
    h.rig_pump = pump
    dead = {"on": False}

    def hook(tick: int) -> None:
        if tick >= kill:
            dead["on"] = True
    h.hooks.append(hook)
    h.node.pump = lambda: 0 if dead["on"] else pump()   # a dead node reads and sends nothing
    r = h.run()
    det = _ms(h.stop_tick - kill + 1, h.period)
    return ScenarioResult(
        "the node killed mid-run", det,
        f"{r.status.split(' |')[0]} (the heartbeat timeout, {h.exp.limits.status_timeout_ms:g} ms, is the backstop)",
        f"nothing recorded lost; {h.stop_tick - kill + 1} cycles without a device",
        {"status": r.status, "kill_tick": kill, "stop_tick": h.stop_tick,
         "sensor_timeout_ms": h.exp.limits.sensor_timeout_ms, "status_timeout_ms": h.exp.limits.status_timeout_ms})


def scenario_estop_controller() -> ScenarioResult:
    """The operator's emergency stop on the controller, at the start of a cycle: the node's torque is zero before the next."""
    h = Harness()
    at = h.fault_tick()
    fired = {}

    def hook(tick: int) -> None:
        if tick == at and not fired:
            fired["tick"] = tick
            h.loop.emergency_stop()
    h.hooks.append(hook)
    r = h.run()
    zero = h.first_change(lambda tau, st: tau == (0.0, 0.0), at)
    cycles = None if zero is None else zero - at
    return ScenarioResult(
        "emergency stop from the controller", None if cycles is None else _ms(cycles, h.period),
        f"node torque zero {'in the same cycle' if cycles == 0 else f'{cycles} cycles later'} "
        f"(fault {h.node.fault.name.lower()}, latched); {r.status.split(' |')[0]}",
        "nothing", {"status": r.status, "estop_tick": at, "zero_tick": zero, "node_state": h.node.state.name,
                    "node_fault": h.node.fault.name, "stop_tick": h.stop_tick,
                    "estops_received": h.node.estops_received, "zero_on_bus": _zero_on_bus(h)})


def scenario_estop_device() -> ScenarioResult:
    """The device's own emergency stop, right after it answered a SYNC: its torque zero at once,
    the controller's command zero the next cycle."""
    h = Harness()
    at = h.fault_tick()
    fired = {}

    def hook(node_tick: int) -> None:
        if node_tick == at and not fired:
            fired["tick"] = node_tick
            h.node.emergency_stop()
    h.node_hooks.append(hook)
    r = h.run()
    zero = h.first_change(lambda tau, st: tau == (0.0, 0.0), at)
    # the controller's first disabled zero command after the stop (node ticks)
    cmd_zero = next((t for t, c in h.node_rx if t >= at and c[0] == 0 and c[2] == 0.0 and c[3] == 0.0), None)
    node_cycles = None if zero is None else zero - at
    ctl_cycles = None if cmd_zero is None else cmd_zero - at
    return ScenarioResult(
        "emergency stop from the device", None if ctl_cycles is None else _ms(ctl_cycles, h.period),
        f"node torque zero {'in the same cycle' if node_cycles == 0 else f'after {node_cycles} cycles'}; "
        f"controller: {r.status.split(' |')[0]}, zero command {ctl_cycles} cycle(s) later",
        "nothing", {"status": r.status, "estop_tick": at, "node_zero_tick": zero,
                    "controller_zero_cmd_tick": cmd_zero, "stop_tick": h.stop_tick, "zero_on_bus": _zero_on_bus(h),
                    "node_state": h.node.state.name, "fired": fired.get("tick")})


def scenario_overforce(velocity: float = -0.05) -> ScenarioResult:
    """The surface is driven into the hand (C-X, at `velocity` m/s from t = 1 s): safe stop on the force limit."""
    start = FAULT_AT_S
    sets = ("sim.surface.kind=ramp", f"sim.surface.ramp_start={start}", f"sim.surface.ramp_end={start + 1.0}",
            f"sim.surface.ramp_velocity={velocity}")
    h = Harness(sets)
    r = h.run()
    limit = h.exp.limits.force_max
    cross = h.first_node_tick(lambda n: n.force > limit)
    det = _ms(h.stop_tick - cross.tick, h.period) if cross else None
    peak = max(n.force for n in h.node_ticks)
    return ScenarioResult(
        "contact force over the limit (surface driven into the hand)", det,
        f"{r.status.split(' |')[0]}; zero torque on the bus: {_zero_on_bus(h)}; peak true force {peak:.0f} N",
        "nothing", {"status": r.status, "cross_tick": cross.tick if cross else None, "stop_tick": h.stop_tick,
                    "limit_N": limit, "peak_N": peak, "node_force_limit_N": h.sim.node.force_limit,
                    "zero_on_bus": _zero_on_bus(h), "node_state": h.node.state.name})


def _read_recording(path) -> dict[str, Any]:
    from hybrid_hil.logs.reader import read_log
    msgs, reader = read_log(path)
    rep = reader.report
    return {"complete": rep.complete, "clean_close": rep.clean_close, "footer": rep.footer,
            "messages": rep.messages, "lost_bytes": rep.lost_bytes,
            "events": [m.data[2] for m in msgs.get("events", [])],
            "last_controller_tick": msgs["controller"][-1].data[0] if msgs.get("controller") else None,
            "first_time": rep.first_time, "last_time": rep.last_time}


def scenario_sigint(path) -> ScenarioResult:
    """A real SIGINT to this process mid-run (hil run's handlers): safe stop, the recording closed and complete."""
    from hybrid_hil.logs.recorder import Recorder
    rec = Recorder(path, {"experiment": "fig7", "scenario": "sigint"}).start()
    h = Harness(recorder=rec)
    at = h.fault_tick()
    sent = {}

    def hook(tick: int) -> None:
        if tick == at and not sent:
            sent["tick"] = tick
            os.kill(os.getpid(), signal.SIGINT)
    h.hooks.append(hook)
    old = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    install_signal_handlers(h.stop)
    try:
        r = h.run()
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
        rec.close()
    log = _read_recording(path)
    return ScenarioResult(
        "SIGINT during a run", _ms(h.stop_tick - at, h.period),
        f"{r.status.split(' |')[0]}; zero torque on the bus: {_zero_on_bus(h)}; recording complete: "
        f"{log['complete'] and log['clean_close']}",
        "nothing" if log["complete"] and log["last_controller_tick"] == h.stop_tick - 1 and not rec.dropped else
        f"{rec.dropped} messages dropped, recording complete: {log['complete']}",
        {"status": r.status, "signal_tick": at, "stop_tick": h.stop_tick, "zero_on_bus": _zero_on_bus(h),
         "recording": log, "dropped": rec.dropped, "written": rec.written})


def scenario_controller_silent(cycles: int = 100, poll_s: float = 0.0005, watchdog_ms: float = 200.0) -> ScenarioResult:
    """hil run killed, in process: the controller falls silent mid-run, no SYNC any more either.

    The node serves the bus from its own thread on the wall clock (as the
    embedded rig runs it); the controller sends `cycles` cycles at 1 kHz with
    torque, then nothing.  The node's watchdog must zero the torque by itself.
    The watchdog is set to `watchdog_ms` (the default 20 ms would trip on a
    stall of this loaded host's test thread before the silence begins).
    """
    from hybrid_hil.drivers.inproc import InProcessBus
    from hybrid_hil.sim_node.node import SimNode
    exp = load_experiment("fig7", ["clock=wall", f"sim.node.watchdog_ms={watchdog_ms}"])
    sim = exp.sim_config()
    channel = f"silent-{os.getpid()}-{time.perf_counter_ns()}"
    cbus, nbus = InProcessBus(channel), InProcessBus(channel)
    node = SimNode(nbus, sim)
    try:
        port = ControllerPort(cbus)
        node.start()
        port.request(Request.ENABLE)
        t_next = time.perf_counter()
        for tick in range(cycles):
            t_next += 1e-3
            port.send_sync(tick)
            # the silence starts with the last command; read before it is sent, because the node judges a
            # command by its bus timestamp, taken during the send (after: a trip could look 0.1 ms early)
            t_last = time.perf_counter()
            port.send_command(tick, 0.5, 4.0, True)
            while time.perf_counter() < t_next:
                time.sleep(0.0002)
        healthy = node.state == DeviceState.ENABLED and node.tau == (0.5, 4.0) and node.commands_applied > 0
        trip_ms = None
        while time.perf_counter() - t_last < 2.0:
            if node.tau == (0.0, 0.0):
                trip_ms = (time.perf_counter() - t_last) * 1e3
                break
            time.sleep(poll_s)
        state, fault = node.state, node.fault
    finally:
        node.stop()
        cbus.shutdown()
        nbus.shutdown()
    wd = sim.node.watchdog_ms
    return ScenarioResult(
        "hil run killed (in process: the controller falls silent)", trip_ms,
        f"node torque zero {'never' if trip_ms is None else f'{trip_ms:.0f} ms'} after the last command "
        f"(watchdog {wd:g} ms), fault {fault.name.lower()}, latched",
        "nothing", {"trip_ms": trip_ms, "watchdog_ms": wd, "state": state.name, "fault": fault.name,
                    "healthy_before": healthy})




# ------------------------------------------------------------------------------------------
# issue 10: exceptions, a node's own failure, sensors and calibrations that cannot be right
# ------------------------------------------------------------------------------------------
class InjectedFault(RuntimeError):
    """The exception the exception scenarios raise."""


def _event_texts(h: Harness) -> list[str]:
    rec = h.recorder
    return [e[2] for e in rec.events] if isinstance(rec, ListRecorder) else list(h.result.events)


def scenario_exception_in_cycle(stage: str = "controller") -> ScenarioResult:
    """An exception raised in the cycle at t = 1 s (``stage``: "controller" = its step, "decode" = the
    gauge driver, "hook" = a hook the loop calls while it waits): the same safe stop as a monitor trip."""
    rec = ListRecorder()
    h = Harness(recorder=rec)
    at = h.fault_tick()
    where = {}
    if stage == "controller":
        step = h.loop.controller.step

        def failing_step(*a, **kw):
            if h.loop.tick >= at:
                where.setdefault("tick", h.loop.tick)
                raise InjectedFault("controller step failed")
            return step(*a, **kw)
        h.loop.controller.step = failing_step
    elif stage == "decode":
        wrist = h.port.wrist
        on_b = wrist._on_b
        rx = h.port._receivers[ID["GaugesB"]]

        def failing_decode(data, t):
            if h.loop.tick >= at:
                where.setdefault("tick", h.loop.tick)
                raise InjectedFault("gauge decode failed")
            on_b(data, t)
        # the port's handler for GaugesB: E2E check, then the (now failing) driver
        h.port._handlers[ID["GaugesB"]] = lambda data, t: failing_decode(data, t) if rx.classify(data, t) == 0 \
            else None
    elif stage == "hook":
        def hook(tick: int) -> None:
            if tick >= at:
                where.setdefault("tick", tick)
                raise InjectedFault("hook failed")
        h.hooks.append(hook)
    else:
        raise ValueError(f"stage: {stage!r}")
    r = h.run()
    events = _event_texts(h)
    stop_event = next((e for e in events if e.startswith("safe stop")), "")
    det = None if "tick" not in where else _ms(h.stop_tick - where["tick"], h.period)
    return ScenarioResult(
        f"exception in the cycle ({stage})", det,
        f"{r.status.split(' |')[0]}; zero torque on the bus: {_zero_on_bus(h)}; traceback recorded: "
        f"{'Traceback' in stop_event}",
        "nothing", {"status": r.status, "zero_on_bus": _zero_on_bus(h), "last_command": h.last_command(),
                    "node_tau": h.node.tau, "node_state": h.node.state.name, "events": events,
                    "traceback_recorded": "Traceback" in stop_event and "InjectedFault" in stop_event,
                    "fault_tick": where.get("tick"), "stop_tick": h.stop_tick})


def scenario_device_internal_fault() -> ScenarioResult:
    """The node's plant goes NaN at t = 1 s (as ``sim.plant.M3=1e-9`` did): the node zeroes its
    actuators and reports FAULT (internal); the controller safe-stops on the device fault."""
    failures: list[str] = []
    h = Harness()
    h.node.on_failure = failures.append
    at = h.fault_tick()

    def hook(node_tick: int) -> None:
        if node_tick == at:
            h.node.plant._x[6] = math.nan       # the hand's velocity: NaN from the next step on
    h.node_hooks.append(hook)
    r = h.run()
    trip = h.first_change(lambda tau, st: st == DeviceState.FAULT, at)
    return ScenarioResult(
        "the node's own failure (plant state NaN)", None if trip is None else _ms(h.stop_tick - at, h.period),
        f"node: torque zero, fault {h.node.fault.name.lower()} in DeviceStatus; controller: "
        f"{r.status.split(' |')[0]}; zero command on the bus: {_zero_on_bus(h)}",
        "the node's traceback is passed to the recording" if failures else "no traceback",
        {"status": r.status, "node_fault": h.node.fault.name, "node_state": h.node.state.name,
         "node_tau": h.node.tau, "zero_on_bus": _zero_on_bus(h), "failures": failures,
         "status_fault_seen": h.port.status.fault.name, "fault_tick": at, "trip_tick": trip,
         "stop_tick": h.stop_tick})


def scenario_stuck_gauge(gauge: int = 2) -> ScenarioResult:
    """Gauge ``gauge`` freezes at its last count at t = 1 s: a sensor fault, safe stop.  Detection
    counts from its first stuck sample; the monitor trips on the ``stuck_gauge_ms``-th repeat."""
    h = Harness()
    at = h.fault_tick()

    def hook(node_tick: int) -> None:
        if node_tick == at:
            h.node.wrist.stuck(gauge, int(h.port.wrist.counts[gauge]))
    h.node_hooks.append(hook)
    r = h.run()
    stuck_ms = h.exp.limits.stuck_gauge_ms
    # the hook runs after the node answered tick `at`: the first sample with the gauge stuck is at + 1
    return ScenarioResult(
        f"gauge {gauge} stuck at its count", _ms(h.stop_tick - (at + 1), h.period),
        f"{r.status.split(' |')[0].split(' while')[0]} (limit {stuck_ms:g} ms); zero torque on the bus: "
        f"{_zero_on_bus(h)}",
        "nothing", {"status": r.status, "fault_tick": at, "stop_tick": h.stop_tick, "stuck_ms": stuck_ms,
                    "zero_on_bus": _zero_on_bus(h), "node_tau": h.node.tau})


def scenario_implausible_calibration(kind: str = "1000x too small") -> ScenarioResult:
    """A calibration that cannot be right, given to the loop directly (past the load-time check):
    "1000x too small", "all zeros" or "Fx sign flipped".  The plausibility monitor stops the run;
    the true force stays far below the 60 N limit (on main the 1000x case reached 68 N, 'completed')."""
    import numpy as np
    from hybrid_hil.drivers.calibration import Calibration
    g = Harness(("duration_s=0.2",))
    good = g.port.wrist.calibration
    g.close()
    c = np.array(good.C)
    if kind == "1000x too small":
        c = c * 1e-3
    elif kind == "all zeros":
        c = c * 0.0
    elif kind == "Fx sign flipped":
        c[0] = -c[0]
    else:
        raise ValueError(f"kind: {kind!r}")
    bad = Calibration.from_arrays(c, good.b, full_scale=good.full_scale, sensor_id="bad")
    h = Harness(calibration=bad)
    r = h.run()
    peak = max(n.force for n in h.node_ticks)
    # the calibrated force is wrong: the controller pushes on it; detection counts from when the true
    # force first exceeds 1 N (the hand starts to push)
    first_contact_force = next((n.tick for n in h.node_ticks if n.force > 1.0), None)
    return ScenarioResult(
        f"calibration {kind} (past the load check)",
        None if r.status == "completed" or first_contact_force is None
        else _ms(h.stop_tick - first_contact_force, h.period),
        f"{r.status.split(' |')[0].split(': the calibration')[0]}; peak true force {peak:.1f} N "
        f"(limit {h.exp.limits.force_max:g} N); zero torque on the bus: {_zero_on_bus(h)}",
        "nothing", {"status": r.status, "peak_N": peak, "zero_on_bus": _zero_on_bus(h),
                    "stop_tick": h.stop_tick, "first_force_tick": first_contact_force,
                    "limit_N": h.exp.limits.force_max})


def scenario_signal_during_calibration(path, signum: int = signal.SIGTERM, hold_ticks: int = 1500,
                                       delay_s: float = 1.5) -> ScenarioResult:
    """``hil run`` as a process, a signal while it calibrates on the rig's fixture (start-up):
    the same safe stop, the recording closed with its footer, the summary, exit 3, nothing on stderr.

    ``hold_ticks`` lengthens the fixture programme so that the signal, sent ``delay_s`` after the
    recording appeared, lands inside it."""
    import json
    import subprocess
    import sys
    from pathlib import Path
    path = Path(path)
    root = Path(__file__).resolve().parents[1]
    p = subprocess.Popen([sys.executable, "-m", "hybrid_hil.hil.cli", "run", "fig7", "--out", str(path),
                          "--set", f"sim.fixture.hold_ticks={hold_ticks}", "--json"], cwd=root,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while not path.exists() and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    time.sleep(delay_s)
    alive = p.poll() is None
    t_sig = time.monotonic()
    if alive:
        p.send_signal(signum)
    stdout, stderr = p.communicate(timeout=120)
    exit_s = time.monotonic() - t_sig
    try:
        summary = json.loads(stdout)
    except json.JSONDecodeError:
        summary = {"status": f"no summary: {stdout[-200:]!r}", "cycles": None}
    log = _read_recording(path) if path.exists() else {}
    name = signal.Signals(signum).name
    return ScenarioResult(
        f"{name} during start-up (fixture calibration, embedded rig)", None,
        f"{summary['status']}, exit {p.returncode}, process gone {1e3 * exit_s:.0f} ms after the signal; stderr "
        f"{'empty' if not stderr.strip() else repr(stderr.strip()[:80])}",
        "nothing: recording closed, footer written" if log.get("complete") and log.get("clean_close")
        else "recording incomplete",
        {"alive_at_signal": alive, "rc": p.returncode, "summary": summary, "stderr": stderr, "recording": log,
         "exit_s": exit_s})
