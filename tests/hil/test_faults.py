"""The fault-injection suite on the in-process rig: every scenario of the issue, and the injector itself.

Each scenario is a function ``scenario_*() -> ScenarioResult`` (detection
time, outcome, what was lost, and the raw figures), used by the tests below
and by bench/fault_table.py for the README table.  The rig is built as
``hil run`` builds it (EmbeddedRig + ControllerPort + HybridController +
ControlLoop, the wrist calibrated on the rig's fixture first), with a
``FaultyBus`` (drivers/faults.py) between the controller and the bus.  Runs
are lockstep unless timing is the point: detection times are then simulated
ms (ticks x period) and every figure is reproducible bit for bit.
"""
from __future__ import annotations

import dataclasses
import math
import os
import signal
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import pytest

from drivers.contract import load_contract
from drivers.faults import RECV, SEND, FaultRule, FaultyBus, JunkFlood, JunkSpec, TickWindow
from drivers.ports import ControllerPort, DeviceState, EStopReason, FaultCode
from hil.calibrate import calibrate_embedded
from hil.controller import HybridController
from hil.experiment import load_experiment
from hil.loop import ControlLoop, LoopResult, StopRequest, install_signal_handlers
from hil.rig import EmbeddedRig
from hil.summary import run_metrics, timing_stats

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

    def __init__(self, experiment: str = "fig7", overrides: tuple[str, ...] = (), *, send_rules=(), recv_rules=(),
                 junk: JunkSpec = JunkSpec(), seed: int = 1, recorder=None, lockstep: bool = True,
                 frame_timeout_s: float = 0.002, sim_changes: Callable | None = None,
                 junk_clock: Callable[[], float] | None = None) -> None:
        sets = list(overrides) + ([] if lockstep else ["clock=wall"])
        self.exp = load_experiment(experiment, sets)
        self.period = 1.0 / self.exp.rate_hz
        self.settle_ticks = round(self.exp.settle_s * self.exp.rate_hz)
        sim = self.exp.sim_config()
        if sim_changes is not None:
            sim = sim_changes(sim)
        self.sim = sim
        self.node_ticks: list[NodeTick] = []
        self.node_rx: list[tuple[int, Any]] = []      # (node tick, ActuatorCommand payload) as the node received it
        self.rig = EmbeddedRig(sim, truth=self._truth, node_tap=self._node_tap)
        self.node = self.rig.node
        self.bus = FaultyBus(self.rig.controller_bus, send_rules=send_rules, recv_rules=recv_rules, junk=junk,
                             seed=seed, clock=junk_clock or time.perf_counter)
        self.bus.enabled = False           # the fixture calibration runs fault-free, as before a session
        self.port = ControllerPort(self.bus)
        self.lockstep = lockstep
        self.idle = self.rig.idle
        self.port.wrist.calibration = calibrate_embedded(sim, self.port, self.idle, self.exp.rate_hz, lockstep)
        self.bus.enabled = True
        self.recorder = recorder
        self.stop = StopRequest()
        self.loop = ControlLoop(self.port, HybridController(self.exp.controller_params()), self.exp,
                                lockstep=lockstep, recorder=recorder, idle=self._idle if lockstep else None,
                                frame_timeout_s=frame_timeout_s if lockstep else 0.0, stop=self.stop,
                                truth_contact=self.rig.contact)
        self.hooks: list[Callable[[int], None]] = []   # called in the loop's thread while it waits (lockstep)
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
        return self.rig.node.pump()

    def _truth(self, t, out, tau, node) -> None:
        self.node_ticks.append(NodeTick(node.tick, tuple(node.tau), node.state,
                                        math.hypot(out.wrist_force_Hx, out.wrist_force_Hy)))

    def _node_tap(self, t: float, msg, is_rx: bool) -> None:
        if is_rx and msg.arbitration_id == CMD.frame_id and len(msg.data) == CMD.length and CMD.crc_ok(bytes(msg.data)):
            self.node_rx.append((self.rig.node.tick, CMD.unpack(bytes(msg.data))))

    # -- running -----------------------------------------------------------------------
    def run(self) -> LoopResult:
        try:
            self.result = self.loop.run()
        finally:
            self.bus.flush()
            self.rig.close()
        return self.result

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
        f"{r.status}; {missed} cycles on held values; Fig 7 metrics within "
        f"{100 * max(rel.values()):.0f} % of the loss-free run",
        f"{dropped} of {seen} sensor frames ({100 * dropped / seen:.2f} %), all counted",
        {"status": r.status, "dropped": dropped, "e2e_lost": counted, "missed_cycles": missed,
         "wrong_sequence": sum(e2e[NAME[i]]["wrong_sequence"] for i in SENSOR_IDS),
         "metrics": m, "baseline": base, "relative_change": rel, "cycles": r.cycles,
         "baseline_cycles": base_result.cycles})
