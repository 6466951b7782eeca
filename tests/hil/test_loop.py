"""The control loop against the embedded simulated rig (the node a real peer on an in-process bus)."""
import numpy as np
import pytest

from hybrid_hil.drivers.calibration import nominal_calibration
from hybrid_hil.drivers.ports import ControllerPort, DeviceState
from hybrid_hil.hil.controller import HybridController
from hybrid_hil.hil.experiment import load_experiment
from hybrid_hil.hil.loop import ControlLoop, StopRequest
from hybrid_hil.hil.rig import EmbeddedRig


def run(name="fig7", overrides=(), stop_at=None, **loop_kwargs):
    exp = load_experiment(name, ["duration_s=0.3", "settle_s=0.1", *overrides])
    sim = exp.sim_config()
    rig = EmbeddedRig(sim)
    port = ControllerPort(rig.controller_bus, calibration=nominal_calibration(sim.wrist))
    stop = StopRequest()
    loop = ControlLoop(port, HybridController(exp.controller_params()), exp, lockstep=rig.lockstep,
                       idle=rig.idle, truth_contact=rig.contact, stop=stop,
                       frame_timeout_s=0.5 if rig.lockstep else 0.0, **loop_kwargs)
    if stop_at is not None:
        # ask for a stop from "another thread" when the run reaches stop_at cycles
        original = port.send_sync

        def send_sync(tick):
            if tick == stop_at:
                stop("SIGINT received")
            return original(tick)
        port.send_sync = send_sync
    result = loop.run()
    node = rig.node
    rig.close()
    return exp, result, node


def test_lockstep_run_completes_every_cycle_on_its_tick():
    exp, res, node = run()
    n = round((exp.duration_s + exp.settle_s) * exp.rate_hz)
    assert res.status == "completed" and res.cycles == n
    a = res.arrays
    assert np.array_equal(a["tick"], np.arange(n))
    assert a["missed"].sum() == 0
    assert res.e2e["JointEncoders"]["ok"] >= n and res.counters["e2e_errors"] == 0
    assert np.all(np.isfinite(a["tau"])) and np.all(np.isfinite(a["f"]))
    # the node applied the commands and was disabled at the end
    assert node.commands_applied >= n - 1
    assert node.state == DeviceState.READY and node.tau == (0.0, 0.0)
    # t = 0 at the end of the settle phase
    assert a["t"][0] == pytest.approx(-exp.settle_s) and a["t"][-1] == pytest.approx(exp.duration_s - 1e-3)


def test_lockstep_is_deterministic():
    _, r1, _ = run()
    _, r2, _ = run()
    assert np.array_equal(r1.arrays["tau"], r2.arrays["tau"])
    assert np.array_equal(r1.arrays["f"], r2.arrays["f"])


def test_stop_request_is_a_safe_stop_with_zero_torque():
    _, res, node = run(stop_at=150)
    assert res.status == "safe_stop: SIGINT received"
    assert res.cycles == 151   # the request is seen at the start of the next cycle
    assert node.tau == (0.0, 0.0) and node.state == DeviceState.READY
    assert any("safe stop: SIGINT received" in e and "last cycles" in e for e in res.events)


def test_missing_sensor_frames_stop_within_the_timeout():
    # the node falls silent 0.2 s into the rig's clock: the loop must stop after 20 ms of silence
    exp, res, node = run(overrides=["sim.faults.silent_after_s=0.2"])
    assert res.status.startswith("safe_stop: sensor frames missing for 20 ms")
    silent_tick = round(0.2 * exp.rate_hz)
    assert silent_tick + 20 <= res.cycles + 1 <= silent_tick + 22
    assert res.arrays["missed"][-5:].all()


def test_wall_clock_run_keeps_its_schedule():
    # generous timeouts on both sides: this is about the schedule, not about this machine's noise
    _, res, _ = run(overrides=["clock=wall", "limits.sensor_timeout_ms=500", "limits.status_timeout_ms=1000",
                               "sim.node.watchdog_ms=500"])
    assert res.status == "completed"
    a = res.arrays
    assert res.cycles == len(a["t"]) and res.cycles >= 300
    # absolute deadlines: ticks never repeat, skipped ticks only after a stall longer than a period
    assert np.all(np.diff(a["tick"]) >= 1)
    assert np.median(a["period_ns"][1:]) == pytest.approx(1e6, rel=0.05)
