"""issue 10, frozen alive counters: a sender whose E2E counter freezes (or repeats) delivers no fresh
sample, and the loop's sensor timeout trips within the timeout, in both clocks (in lockstep in ticks).

The node's ``faults.freeze_counter`` is switched on mid-run (at experiment time FREEZE_AT_S, torque
enabled and in contact) from the node's truth hook, as the node's own firmware would freeze.
"""
from __future__ import annotations

import dataclasses
import math

import pytest

from hybrid_hil.drivers.contract import load_contract
from hybrid_hil.drivers.ports import ControllerPort
from hybrid_hil.hil.calibrate import calibrate_embedded
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.loop import ControlLoop
from hybrid_hil.hil.rig import EmbeddedRig

FREEZE_AT_S = 0.05


def run_with_freeze(clock: str):
    exp = load_experiment("fig7", [f"clock={clock}", "duration_s=1.5"])
    settle = round(exp.settle_s * exp.rate_hz)
    freeze_tick = settle + round(FREEZE_AT_S * exp.rate_hz)
    seen = {"armed": False, "frozen_at": None, "enabled_at_freeze": None}

    def truth(t, out, tau, node) -> None:
        if seen["armed"] and seen["frozen_at"] is None and node.tick >= freeze_tick:
            seen["frozen_at"] = node.tick
            seen["enabled_at_freeze"] = node.state.name
            node.config = dataclasses.replace(node.config,
                                              faults=dataclasses.replace(node.config.faults, freeze_counter=True))

    enc_id = load_contract()["JointEncoders"].frame_id
    seen["enc_sent_before_freeze"] = 0

    def node_tap(t, msg, is_rx) -> None:
        if not is_rx and msg.arbitration_id == enc_id and seen["frozen_at"] is None:
            seen["enc_sent_before_freeze"] += 1

    rig = EmbeddedRig(exp.sim_config(), truth=truth, node_tap=node_tap)
    try:
        port = ControllerPort(rig.controller_bus)
        port.wrist.calibration = calibrate_embedded(exp.sim_config(), port, rig.idle, exp.rate_hz, rig.lockstep)
        seen["armed"] = True              # after the fixture calibration: the run's ticks start at 0
        loop = ControlLoop(port, HybridController(exp.controller_params()), exp, lockstep=rig.lockstep,
                           idle=rig.idle, frame_timeout_s=0.5 if rig.lockstep else 0.0,
                           truth_contact=rig.contact)
        result = loop.run()
        if not rig.lockstep:
            import time
            time.sleep(0.05)          # the node thread sees the zero command and the disable
    finally:
        rig.close()
    return exp, result, loop, port, seen, rig.node


@pytest.mark.parametrize("clock", ["lockstep", "wall"])
def test_a_frozen_counter_is_a_sensor_fault_within_the_sensor_timeout(clock):
    exp, result, loop, port, seen, node = run_with_freeze(clock)
    timeout_ticks = math.ceil(exp.limits.sensor_timeout_ms * 1e-3 * exp.rate_hz)
    if clock == "wall" and seen["frozen_at"] is None:
        pytest.skip(f"the wall-clock run ended before the freeze (a host stall): {result.status}")
    assert seen["frozen_at"] is not None and seen["enabled_at_freeze"] == "ENABLED"
    # no frame sent after the freeze was used (the controller may still have been behind at the freeze)
    assert port.e2e_counts()["JointEncoders"]["ok"] <= seen["enc_sent_before_freeze"]
    detected = loop.tick - seen["frozen_at"]
    if clock == "lockstep":
        # exact in simulated time: the sensor monitor, at its timeout
        assert result.status.startswith("safe_stop: sensor frames missing"), result.status
        assert timeout_ticks - 1 <= detected <= timeout_ticks + 1, detected
    else:
        # on the wall clock a loaded host may let another monitor (the device's watchdog) trip first, and
        # skip ticks: the run still stops, within a tolerant bound of the sensor timeout
        assert result.status.startswith("safe_stop:"), result.status
        assert detected <= 10 * timeout_ticks, detected
    # the frames after the freeze were repeats (not used, not counted as corrupt or out of sequence)
    e2e = port.e2e_counts()
    assert e2e["JointEncoders"]["corrupt"] == 0 and e2e["JointEncoders"]["wrong_sequence"] == 0
    if clock == "lockstep":
        assert e2e["JointEncoders"]["repeated"] >= timeout_ticks - 2
        assert port.counters()["e2e_repeated"] >= 3 * (timeout_ticks - 2)
    else:
        assert e2e["JointEncoders"]["repeated"] >= 1
    # and the node ends with zero torque, disabled
    assert node.tau == (0.0, 0.0) and node.state.name == "READY"
