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


def test_a_command_the_contract_cannot_encode_is_the_safe_stop_at_once(monkeypatch):
    """A torque that cannot be encoded (NaN here) is never sent: the run stopped only when the device's
    watchdog noticed the missing commands; now it is the one safe stop on that cycle, naming the signal."""
    import math
    orig, n = HybridController.step, [0]

    def step(self, *a, **k):
        out = orig(self, *a, **k)
        n[0] += 1
        return out._replace(tau=(out.tau[0], math.nan)) if n[0] == 120 else out
    monkeypatch.setattr(HybridController, "step", step)
    _, res, node = run()
    assert res.status == "safe_stop: command not sent: encode ActuatorCommand: ActuatorCommand.Tau2: nan is not finite"
    assert node.tau == (0.0, 0.0) and node.state == DeviceState.READY
    assert res.counters["send_errors"] == 1


def test_a_failed_send_on_the_bus_is_counted_not_a_stop(monkeypatch):
    """A transient bus error (the frame encoded, the bus refused it) stays the device watchdog's business."""
    import can
    from hybrid_hil.drivers.inproc import InProcessBus
    orig, n = InProcessBus.send_frame, [0]

    def send_frame(self, fid, data):
        if fid == 0x201:
            n[0] += 1
            if n[0] == 120:
                raise can.CanOperationError("transmit buffer full")
        return orig(self, fid, data)
    monkeypatch.setattr(InProcessBus, "send_frame", send_frame)
    _, res, _ = run()
    assert res.status == "completed" and res.counters["send_errors"] == 1


def test_a_nan_sensed_force_is_not_below_the_force_limit(monkeypatch):
    """hypot(nan) > limit is False: a NaN force passed the monitor; now it is the safe stop."""
    import math
    orig, n = HybridController.step, [0]

    def step(self, *a, **k):
        out = orig(self, *a, **k)
        n[0] += 1
        return out._replace(f_C=(math.nan, out.f_C[1])) if n[0] == 120 else out
    monkeypatch.setattr(HybridController, "step", step)
    _, res, node = run()
    assert res.status.startswith("safe_stop: contact force not finite (nan, ")
    assert node.tau == (0.0, 0.0)
